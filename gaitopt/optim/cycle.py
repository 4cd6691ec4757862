"""Gaits of several contact domains in one NLP: ``optimize_cycle(model, spec) -> CycleResult``.

Design
------
A gait is a cycle of domains (``spec.hybrid``, a :class:`gaitopt.hybrid.HybridGait`);
the NLP of :mod:`gaitopt.optim.transcription` has, per domain, in the cycle's order:

- its own mesh (``spec.domain_intervals``, else ``spec.intervals`` each) and its own
  free duration ``T_d`` (within ``spec.domain_durations``, else from
  ``MIN_DOMAIN_DURATION`` to ``duration_bounds[1]``);
- states ``X_d`` at the scheme's state points, torques ``U_d`` and accelerations
  ``A_d`` at its control points, and in a contact domain the contact forces ``L_d``
  of its constraint rows beyond the anchor at the control points (the
  transcription is implicit: ``M a + C dq + G = B u + J_c^T lam`` and ``J_c a +
  dJ_c dq = 0`` are constraints, no inverse of an inertia matrix appears);
- the running-cost integral ``c_d`` at its knots;
- path constraints at every control point (:meth:`Layout._point_rows`): the
  dynamics, each contact's normal force ``>= min_normal_force``, its friction cone
  ``|f_t| <= friction f_n`` (two faces), each centre of pressure inside its
  support (``cop - lower >= 0``, ``upper - cop >= 0``), the other contact points'
  heights (a swing contact keeps the domain's clearance but at the first point; a
  point on a link in contact stays above the ground), the joint limits;
- its guard at its last point: a touch-down's contacts at height 0 (the height
  rows' bounds) moving down (``height_rate <= -min_impact_velocity``, the
  ``terminal`` block); a lift-off's contact at the least normal force (the normal
  force row's upper bound at the last point);
- its reset into the next domain's first state (the ``impact`` block): the
  model's impact map (plastic impact into the next contacts; their normal impulses
  ``>= 0`` inside the next domain's friction cone, the released contacts leaving
  the ground) or release map (velocities unchanged), then the relabelling if the
  reset has one. The reset of the last domain into the first closes the cycle:
  periodicity through the final relabelled reset.

The whole cycle (the ``cycle`` block): its advance ``s`` is the sum of the world
anchor's advances along the ground at the resets (the next anchor's position
relative to the current one), ``s / sum T_d`` is the average speed and ``sum T_d``
the duration; ``spec.step_length`` and ``spec.speed`` bound them. The cost is the
sum of the domains' integrals (per ``s`` for the per-distance costs).

The point-foot gait is the one-domain special case: ``spec.hybrid=None`` (or
``HybridGait.point_foot(robot)``) poses exactly today's NLP, the same variables,
order, constraints and numbers (a domain on ``feet[0]`` ended by ``feet[1]``'s
touch-down with an impact and the relabelling is a *pinned* domain: the model's
own dynamics, swing foot and impact, as before), solved by
:func:`gaitopt.optimize_gait`. A cycle of several such steps, or of contact
domains (:meth:`BipedModel.domain`), is solved here, by the same machinery (one
compiled NLP per structure, cached): :func:`gaitopt.optimize_gait` calls
:func:`optimize_cycle` and returns its result as a
:class:`~gaitopt.optim.gait.Gait` (:func:`cycle_gait`: the cycle's arrays
concatenated in cycle time, each domain a :class:`~gaitopt.optim.gait.GaitDomain`
with its contact wrench).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.biped import BipedModel
from .gait import Gait, GaitDomain
from .guess import generic_guess
from .spec import GaitSpec
from .transcription import DomainMesh, Transcription, friction_coefficients, structure_hash

__all__ = ["CycleResult", "Segment", "cycle_gait", "cycle_guess", "optimize_cycle"]


@dataclass(frozen=True)
class Segment:
    """One domain of a solved cycle.

    Attributes
    ----------
    name : str
        The domain's name.
    contacts : tuple of str
        Its contacts (anchor first).
    duration : float
        Its duration, s.
    t, q, dq, ddq : numpy.ndarray
        Times from the domain's start (s) and the angles, rates and accelerations at
        its state points (midpoints reconstructed).
    t_u, u : numpy.ndarray
        Times and torques at its control points.
    lam : numpy.ndarray
        The contact forces of its constraint rows at the control points, N
        (``(0, n)`` for a point foot).
    acc : numpy.ndarray, optional
        The accelerations at the control points (the NLP's own, rad/s^2).
    intervals : int
        Its mesh intervals.
    """

    name: str
    contacts: tuple[str, ...]
    duration: float
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    t_u: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    acc: np.ndarray | None = None
    intervals: int = 0


@dataclass(frozen=True)
class CycleResult:
    """The outcome of :func:`optimize_cycle` (never raised: check ``success``).

    Attributes
    ----------
    status, success, message, cost, iterations, timing
        As a :class:`~gaitopt.optim.gait.Gait`'s.
    spec : GaitSpec
        The problem.
    segments : tuple of Segment
        The domains, in the cycle's order.
    step : float
        The cycle's advance along the ground, m.
    duration : float
        The cycle's duration, s.
    constraint_violation : float
        Largest bound or constraint violation at the solution.
    solver_state : dict
        ``w`` (the NLP's primal point), ``lam_x``, ``lam_g``, ``structure``.
    """

    status: str
    success: bool
    message: str
    cost: float
    iterations: int
    timing: dict[str, float]
    spec: GaitSpec
    segments: tuple[Segment, ...]
    step: float
    duration: float
    constraint_violation: float
    solver_state: dict[str, Any] = field(default_factory=dict, repr=False)


def _domain_spec(spec: GaitSpec, m: DomainMesh, n: int) -> GaitSpec:
    """The one-domain point-foot problem of one step of an ``n``-step cycle."""
    changes: dict[str, Any] = {
        "hybrid": None,
        "domain_intervals": None,
        "domain_durations": None,
        "intervals": m.N,
    }
    if spec.step_length is not None:
        changes["step_length"] = spec.step_length / n
    if spec.duration is not None:
        changes["duration"] = spec.duration / n
    return spec.replace(**changes)


def cycle_guess(
    tr: Transcription, spec: GaitSpec, p_robot: np.ndarray, w: np.ndarray | None = None
) -> np.ndarray:
    """A first point of a cycle's NLP: each point-foot step's generic guess (of the
    step's one-domain problem, :func:`gaitopt.optim.guess.generic_guess`), or ``w``."""
    L = tr.layout
    if w is not None:
        return np.asarray(w, float)
    blocks: dict[str, np.ndarray] = {}
    step = 0.0
    n = sum(m.pinned or m.relabel for m in L.mesh)  # the cycle's steps
    for m in L.mesh:
        sub = _domain_spec(spec, m, max(n, 1))
        one = generic_guess(Transcription(tr.model, sub), sub, p_robot)
        if m.pinned:
            for base in ("X", "U", "A", "T", "c", "impact"):
                blocks[m.key(base)] = one[base]
            step += float(one["s"][0, 0])
        else:
            blocks.update(_contact_blocks(tr, m, one))
            if m.relabel:
                step += float(one["s"][0, 0])
    blocks["s"] = np.array([[step]])
    return L.pack(blocks)


def _contact_blocks(
    tr: Transcription, m: DomainMesh, one: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """A contact domain's guess from a point-foot step's generic guess ``one``: the
    feet held parallel to the ground, the torques and contact forces that balance
    the equations of motion (least squares), and the cost integral."""
    model, sch, L = tr.model, tr.scheme, tr.layout
    nq, N = model.nq, m.N
    T = float(one["T"][0, 0])
    names = list(model.coordinate_names)
    feet = [names.index(f.link) for f in model.robot.feet if f.link in names]
    X, A = one["X"].copy(), one["A"].copy()
    for i in feet:
        X[i] = model.robot.slope
        X[nq + i] = 0.0
        A[i] = 0.0
    Xp = sch.point_states(X, A, T, N)
    Xc = Xp[:, sch.control_points(N)]
    f = tr.contact_domain(m).functions
    B = np.asarray(model.B, float)
    U = np.zeros((L.nu, Xc.shape[1]))
    lam = np.zeros((m.n_lam, Xc.shape[1]))
    for k in range(Xc.shape[1]):
        q, dq, a = Xc[:nq, k], Xc[nq:, k], A[:, k]
        rhs = np.asarray(f["M"](q), float) @ a + np.asarray(f["C"](q, dq), float) @ dq
        rhs += np.asarray(f["G"](q), float).ravel()
        J = np.asarray(f["J_c"](q), float).reshape(m.n_lam, nq)
        sol = np.linalg.lstsq(np.hstack([B, J.T]), rhs, rcond=None)[0]
        U[:, k], lam[:, k] = sol[: L.nu], sol[L.nu :]
    limit = np.broadcast_to(np.asarray(tr.spec.torque_limit, float), (L.nu,))[:, None]
    U = np.clip(U, -limit, limit)
    if L.n_slack:
        dphi = B.T @ Xc[nq:]
        U = np.vstack([U, np.maximum(U * dphi, 0.0) + 1e-3])
    vals = np.asarray(tr.running_cost_function.map(Xc.shape[1])(Xc[:nq], Xc[nq:], U), float)
    out = {
        m.key("X"): X,
        m.key("U"): U,
        m.key("A"): A,
        m.key("T"): np.array([[T]]),
        m.key("c"): sch.cumulative_integral(vals.ravel(), N, T)[None, :],
    }
    if m.n_lam:
        out[m.key("L")] = lam
    return out


def optimize_cycle(model: BipedModel, spec: GaitSpec, w0: np.ndarray | None = None) -> CycleResult:
    """Solve the gait of ``spec``'s cycle of domains in one NLP (see the module docstring).

    Parameters
    ----------
    model : BipedModel
        The robot.
    spec : GaitSpec
        The problem, with ``spec.hybrid`` the cycle.
    w0 : numpy.ndarray, optional
        A starting point of the NLP (a previous result's ``solver_state["w"]``);
        default: :func:`cycle_guess`.
    """
    from .solve import _check_against_model, _solver, _violation, call_solver, solve_outcome

    _check_against_model(model, spec)
    t0 = time.perf_counter()
    key = structure_hash(model, spec)
    tr, solver, compiled = _solver(model, spec, "cold", key)
    L = tr.layout
    p_robot = np.asarray(model.p_nominal, float)
    p = np.concatenate([p_robot, friction_coefficients(spec, L)])
    b = L.bounds(model, spec)
    x0 = np.clip(cycle_guess(tr, spec, p_robot, w0), b["lbx"], b["ubx"])
    t_setup = time.perf_counter() - t0
    args = {"x0": x0, "p": p, **b}
    stats, w, g, cost, lam_x, lam_g, raw = call_solver(solver, args, L.n_w, L.n_g)
    cv = _violation(w, g, b)
    status, success, message = solve_outcome(raw, cv)
    timing = {
        "setup": t_setup,
        "solve": float(stats.get("t_wall_total", time.perf_counter() - t0 - t_setup)),
        "total": time.perf_counter() - t0,
        "compiled": float(compiled),
    }
    blk = L.unpack(w)
    segments = []
    sch = tr.scheme
    for m, d in zip(L.mesh, spec.hybrid.domains if spec.hybrid is not None else ()):
        T = float(blk[m.key("T")][0, 0])
        A = blk[m.key("A")]
        X = sch.point_states(blk[m.key("X")], A, T, m.N)
        with np.errstate(all="ignore"):
            DDQ = sch.accelerations(A, X[L.nq :], m.N, T)
        segments.append(
            Segment(
                name=d.name,
                contacts=tuple(d.contacts),
                duration=T,
                t=sch.point_times(m.N) * T,
                q=X[: L.nq],
                dq=X[L.nq :],
                ddq=DDQ,
                t_u=sch.control_times(m.N) * T,
                u=blk[m.key("U")][: L.nu],
                lam=blk[m.key("L")] if m.n_lam else np.zeros((0, A.shape[1])),
                acc=A,
                intervals=m.N,
            )
        )
    return CycleResult(
        status=status,
        success=success,
        message=message,
        cost=cost,
        iterations=int(stats.get("iter_count", 0)),
        timing=timing,
        spec=spec,
        segments=tuple(segments),
        step=float(blk["s"][0, 0]),
        duration=sum(s.duration for s in segments),
        constraint_violation=cv,
        solver_state={"w": w, "lam_x": lam_x, "lam_g": lam_g, "structure": key, "g": g},
    )


#: The metrics of a point-foot step that a cycle of domains does not have (NaN in
#: :func:`cycle_gait`'s gait), and why.
CYCLE_NAN_METRICS = {
    "min_clearance": "a swing foot's clearance is a point-foot step's (a cycle's swing "
    "points are bounded per domain)",
    "mid_step_height": "as min_clearance",
    "impact_energy_loss": "a cycle may have several impacts, or none",
    "periodicity_residual": "the cycle closes through its last reset inside the NLP",
}


def _forces(model: BipedModel, seg: Segment, controls: np.ndarray) -> np.ndarray:
    """The contact wrench of a segment at its control points, ``(2 n_contacts, n)``."""
    q, dq = seg.q[:, controls], seg.dq[:, controls]
    acc = seg.acc if seg.acc is not None else seg.ddq[:, controls]
    n = q.shape[1]
    stance = model.robot.feet[0].name
    if seg.lam.shape[0] == 0 and tuple(seg.contacts) == (stance,):
        # A pinned point-foot step: the model's own contact force (Newton for the
        # centre of mass), as the transcription bounds it.
        _, Fn, Ft = (np.asarray(v, float) for v in model.contact_force.map(n)(q, dq, acc))
        return np.vstack([Ft.reshape(1, n), Fn.reshape(1, n)])
    wrench = model.domain(seg.contacts).parametric["wrench"]
    p = np.asarray(model.p_nominal, float)
    return np.asarray(wrench.map(n)(q, dq, acc, seg.lam, np.tile(p[:, None], n)), float)


def _last_impulse(model: BipedModel, res: CycleResult) -> np.ndarray:
    """The impulse of the cycle's last reset, ``(t, n)`` per contact struck (N s,
    ground frame); empty for a release."""
    spec = res.spec
    assert spec.hybrid is not None
    seg = res.segments[-1]
    reset = spec.hybrid.resets[-1]
    if reset.kind != "impact":
        return np.zeros(0)
    qN, dqN = seg.q[:, -1], seg.dq[:, -1]
    if seg.lam.shape[0] == 0 and tuple(seg.contacts) == (model.robot.feet[0].name,):
        F = np.asarray(model.impact(qN, dqN)[2], float).ravel()[:2]
        c, s = math.cos(model.robot.slope), math.sin(model.robot.slope)
        return np.array([c * F[0] - s * F[1], s * F[0] + c * F[1]])  # (t, n)
    target = spec.hybrid.reset_targets(model.robot)[-1]
    return np.asarray(model.impact_map(seg.contacts, target)(qN, dqN)[2], float).ravel()


def cycle_gait(model: BipedModel, res: CycleResult) -> Gait:
    """The :class:`~gaitopt.optim.gait.Gait` of a solved (or failed) cycle.

    The segments' arrays concatenated in cycle time (each domain's points in turn,
    a junction's time twice), each domain a :class:`~gaitopt.optim.gait.GaitDomain`
    with its contact wrench at its control points, and the metrics that apply to a
    cycle: ``speed``, ``step_length`` (the cycle's advance), ``duration``,
    ``peak_torque``, ``torque_squared_per_distance``, ``cost_of_transport``
    (positive actuator work over the cycle / (m g advance)), ``min_normal_force``
    (the least normal force of any contact at any control point) and
    ``max_friction_ratio`` (``|f_t| / f_n`` of the contacts with a normal force of
    at least 1e-6 of the weight). :data:`CYCLE_NAN_METRICS` are NaN (a point-foot
    step's: the swing foot's clearance and height, its one impact's energy loss, the
    periodicity residual outside the NLP).
    """
    spec = res.spec
    sch = spec.scheme
    nu = model.nu
    domains, ts, tus = [], [], []
    start = 0.0
    work = usq = 0.0
    forces = []
    finite = bool(np.all(np.isfinite(res.solver_state.get("w", np.zeros(1)))))
    for seg in res.segments:
        controls = sch.control_points(seg.intervals)
        with np.errstate(all="ignore"):
            force = (
                _forces(model, seg, controls)
                if finite
                else np.full((2 * len(seg.contacts), controls.size), np.nan)
            )
        forces.append(force)
        t_u = start + seg.t_u
        domains.append(
            GaitDomain(
                name=seg.name,
                contacts=tuple(seg.contacts),
                start=start,
                duration=seg.duration,
                t_u=t_u,
                force=force,
                intervals=seg.intervals,
            )
        )
        ts.append(start + seg.t)
        tus.append(t_u)
        if nu:
            dphi = np.asarray(model.B, float).T @ seg.dq[:, controls]
            power = np.maximum(seg.u * dphi, 0.0).sum(axis=0)
            work += sch.integrate(power, seg.intervals, seg.duration)
            usq += sch.integrate(np.sum(seg.u**2, axis=0), seg.intervals, seg.duration)
        start += seg.duration
    step, T = res.step, res.duration
    weight = model.total_mass * model.robot.g
    metrics: dict[str, float] = {}
    if finite and res.segments:
        Ft = np.concatenate([f[0::2].ravel() for f in forces])
        Fn = np.concatenate([f[1::2].ravel() for f in forces])
        loaded = Fn >= 1e-6 * weight
        U = np.hstack([s.u for s in res.segments])
        metrics = {
            "speed": step / T,
            "step_length": step,
            "duration": T,
            "peak_torque": float(np.abs(U).max()) if U.size else 0.0,
            "torque_squared_per_distance": usq / step if nu else 0.0,
            "cost_of_transport": work / (weight * step),
            "min_normal_force": float(Fn.min()),
            "max_friction_ratio": float(np.max(np.abs(Ft[loaded]) / Fn[loaded]))
            if loaded.any()
            else math.nan,
        }
        metrics.update(dict.fromkeys(CYCLE_NAN_METRICS, math.nan))
    first, last = res.segments[0], res.segments[-1]
    hybrid = spec.hybrid
    return Gait(
        status=res.status,  # type: ignore[arg-type]
        success=res.success,
        message=res.message,
        cost=res.cost,
        iterations=res.iterations,
        timing=res.timing,
        spec=spec,
        robot=model.robot,
        model_hash=model.hash,
        scheme=sch.name,
        degree=sch.degree,
        intervals=sum(s.intervals for s in res.segments),
        duration=T,
        t=np.concatenate(ts),
        q=np.hstack([s.q for s in res.segments]),
        dq=np.hstack([s.dq for s in res.segments]),
        ddq=np.hstack([s.ddq for s in res.segments]),
        t_u=np.concatenate(tus),
        u=np.hstack([s.u for s in res.segments]).reshape(nu, -1),
        x_minus=np.concatenate([last.q[:, -1], last.dq[:, -1]]),
        x_plus=np.concatenate([first.q[:, 0], first.dq[:, 0]]),
        impulse=_last_impulse(model, res) if finite else np.full(0, np.nan),
        metrics=metrics,
        constraint_violation=res.constraint_violation,
        solver_state=dict(res.solver_state),
        hybrid=hybrid,
        domains=tuple(domains),
    )
