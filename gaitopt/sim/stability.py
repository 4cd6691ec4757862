"""The stability check of an optimised gait (:class:`~gaitopt.optim.spec.StabilityCheck`).

:func:`evaluate` is what :func:`gaitopt.optimize_gait` calls (through the hook
the top-level package registers) for a spec with ``stability=...``:

- HZD gaits: the restricted Poincare map of the zero dynamics
  (:func:`~gaitopt.sim.zero_dynamics.restricted_map`): ``delta_zero^2``, its fixed
  point ``zeta*`` and the gait's own ``zeta``. Stable when ``delta_zero^2 <
  max_radius`` and ``zeta* > 0``.
- Free gaits (and HZD gaits with ``closed_loop=True``): the Poincare map of
  the closed loop under the check's controller, tracking the gait with its
  default reference. With ``method="gait"`` (default) as the simulator runs
  it: its Jacobian by central differences of one-step runs, restricted to the
  section (:func:`poincare_jacobian`), with RK4 at 1 ms for a phase-based
  reference (HZD gaits) and the adaptive integrator (DOP853 at
  :data:`ADAPTIVE_TOL`) for a time-based one, whose end at the gait's
  duration -- where the nominal touchdown is -- makes the fixed-step map
  jump by the RK4 error across it (about 1e-3 on the compass gait), at the gait's
  post-impact state, or -- when the closed loop's first step lands farther
  than :data:`NEWTON_TOL` from it -- at the simulator's own cycle, after at
  most :data:`NEWTON_STEPS` Newton steps from the gait (the message says
  which, with the return residual there). With ``method="cycle"``, Newton's
  method on the adaptive integrator's map
  (:func:`~gaitopt.sim.poincare.find_limit_cycle`) finds the cycle to 1e-10,
  tens of times slower. The verdict is the spectral radius.

A failed evaluation (the closed loop falls within one step, a singular
section, an exception of the simulator) is a report with status ``"error"``,
never an exception.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..model.biped import BipedModel
from ..optim.gait import Gait
from ..optim.spec import StabilityCheck
from ..optim.stability import StabilityReport, StabilityStatus

__all__ = [
    "ADAPTIVE_FD_STEP",
    "ADAPTIVE_TOL",
    "FD_STEP",
    "NEWTON_STEPS",
    "NEWTON_TOL",
    "evaluate",
    "poincare_jacobian",
]

#: Relative step of the central differences of the closed loop's return map (RK4).
FD_STEP = 1e-6
#: The same with the adaptive integrator, and its tolerances (rtol = atol).
ADAPTIVE_FD_STEP, ADAPTIVE_TOL = 1e-5, 1e-10
#: The fast check moves to the closed loop's own cycle (Newton on the RK4 map, at most
#: :data:`NEWTON_STEPS` steps) while its return residual exceeds this.
NEWTON_TOL = 1e-3
NEWTON_STEPS = 4


def _controller(name: str) -> Any:
    from ..controllers import PD, ComputedTorque

    return {"computed-torque": ComputedTorque, "pd": PD}[name]()


def poincare_jacobian(
    model: BipedModel,
    controller: Any,
    gait: Gait,
    eps: float | None = None,
    newton: int = 0,
    tol: float = NEWTON_TOL,
    integrator: str = "auto",
) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """The closed loop's return map near the gait's post-impact state.

    The map is the simulator's, with ``integrator`` ``"rk4"`` (1 ms steps,
    touchdowns located to 1e-10 s), ``"adaptive"`` (DOP853 with
    :data:`ADAPTIVE_TOL`) or ``"auto"`` (default: RK4 for a phase-based
    reference, the adaptive integrator for a time-based one; see the module
    docstring); its Jacobian comes from central differences of
    one-step runs (relative step ``eps``, default :data:`FD_STEP` or
    :data:`ADAPTIVE_FD_STEP`). With ``newton > 0``, up to that many Newton
    steps move the point from the gait's post-impact state towards the closed
    loop's own fixed point while its return residual exceeds ``tol``.

    For a gait of several contact domains (``gait.hybrid``) the map is the one
    :func:`gaitopt.sim.poincare.find_limit_cycle` uses there: on the section
    after the relabelling, in its domain's free coordinates (``jacobian`` is
    theirs), RK4 with 1 ms steps (``integrator`` ``"auto"`` or ``"rk4"``), a
    controller without states.

    Returns
    -------
    eigenvalues : numpy.ndarray
        Of the Jacobian restricted to the section, largest modulus first.
    jacobian : numpy.ndarray
        The full Jacobian ``(n, n)`` (``n`` the plant's and controller's states).
    residual : float
        ``max |P(x) - x|`` at the returned point.
    period : float
        That step's duration, s.
    steps : int
        Newton steps taken.

    Raises
    ------
    RuntimeError
        When a one-step run does not end in a touchdown (a fall).
    """
    from .domains import cycle_for
    from .poincare import _Map
    from .simulation import gait_hybrid, simulate

    reference = gait_reference(model, gait)
    hybrid = gait_hybrid(gait)
    if hybrid is not None and not cycle_for(model, hybrid).point_foot:
        return _hybrid_jacobian(
            model, controller, reference, gait, hybrid, eps, newton, tol, integrator
        )
    ref_map = _Map(model, controller, reference, 1e-10, 1e-10)
    nx = model.nx
    n = ref_map.n
    x0 = np.asarray(gait.x_plus, float)
    x = np.concatenate([x0, controller.initial_state(model)]) if n > nx else x0

    if integrator not in ("auto", "rk4", "adaptive"):
        raise ValueError(f"integrator: must be 'auto', 'rk4' or 'adaptive', got {integrator!r}")
    if integrator == "auto":
        # A time-based reference ends at the gait's duration, where the nominal
        # touchdown is: the reference's acceleration jumps there, and a fixed RK4
        # step that straddles it makes the map jump by its error (1e-3 on the
        # compass gait), which differences cannot take. The adaptive integrator's
        # steps shrink at the kink.
        integrator = "adaptive" if reference.kind == "time" else "rk4"
    if eps is None:
        eps = FD_STEP if integrator == "rk4" else ADAPTIVE_FD_STEP
    # The adaptive integrator's tolerances (simulate's defaults serve RK4, which ignores them).
    tol_run = ADAPTIVE_TOL if integrator == "adaptive" else 1e-10

    def step(state: np.ndarray) -> tuple[np.ndarray, float]:
        run = simulate(
            model,
            controller,
            reference,
            x0=state[:nx],
            z0=state[nx:] if n > nx else None,
            t_final=10.0 * gait.duration,
            max_steps=1,
            integrator=integrator,
            rtol=tol_run,
            atol=tol_run,
        )
        if run.status != "max_steps":
            raise RuntimeError(f"a one-step run did not reach a touchdown: {run.message}")
        out = run.events["x_plus"][:, 0]
        if n > nx:
            out = np.concatenate([out, run.events["z_plus"][:, 0]])
        return out, float(run.events["t"][0])

    def jacobian(state: np.ndarray) -> np.ndarray:
        J = np.zeros((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = eps * max(1.0, abs(state[j]))
            J[:, j] = (step(state + e)[0] - step(state - e)[0]) / (2 * e[j])
        return J

    P, period = step(x)
    J = jacobian(x)
    taken = 0
    while taken < newton and np.abs(P - x).max() > tol:
        trial = x + np.linalg.solve(J - np.eye(n), -(P - x))
        try:
            P_trial, period_trial = step(trial)
        except RuntimeError:
            break  # the Newton step left the basin: keep the last point
        if np.abs(P_trial - trial).max() >= np.abs(P - x).max():
            break
        x, P, period = trial, P_trial, period_trial
        J = jacobian(x)
        taken += 1
    V = ref_map.section_basis(x)
    eig = np.linalg.eigvals(V.T @ J @ V)
    eig = eig[np.argsort(-np.abs(eig))]
    return eig, J, float(np.abs(P - x).max()), period, taken


def _hybrid_jacobian(
    model: BipedModel,
    controller: Any,
    reference: Any,
    gait: Gait,
    hybrid: Any,
    eps: float | None,
    newton: int,
    tol: float,
    integrator: str,
) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """:func:`poincare_jacobian` for a gait of several domains: the map on the
    section's free coordinates (:func:`gaitopt.sim.poincare.find_limit_cycle`),
    RK4 with 1 ms steps; ``jacobian`` is the free coordinates' Jacobian."""
    from .poincare import _HybridMap
    from .reference import step_start_state

    if integrator not in ("auto", "rk4"):
        raise ValueError(
            f"integrator: a gait of several domains runs with 'rk4' (or 'auto'), got {integrator!r}"
        )
    if controller is not None and controller.initial_state(model).size:
        raise ValueError("controller: a gait of several domains needs a controller without states")
    # The section is after the relabelling: the step's start, not the cycle's.
    start = step_start_state(gait)
    pm = _HybridMap(model, controller, reference, hybrid, start, 1e-3)
    eps = FD_STEP if eps is None else eps
    x = start[pm.free]
    P, info = pm(x)
    J = pm.jacobian_fd(x, eps)
    taken = 0
    while taken < newton and np.abs(P - x).max() > tol:
        dx = np.linalg.solve(J - np.eye(pm.n), -(P - x))
        # A full step may leave the map's domain sequence (a fall, a roll): halve it.
        for lam in (1.0, 0.5, 0.25, 0.125):
            trial = x + lam * dx
            try:
                P_trial, info_trial = pm(trial)
            except RuntimeError:
                continue
            if np.abs(P_trial - trial).max() < np.abs(P - x).max():
                break
        else:
            break
        x, P, info = trial, P_trial, info_trial
        J = pm.jacobian_fd(x, eps)
        taken += 1
    V = pm.section_basis(x)
    eig = np.linalg.eigvals(V.T @ J @ V)
    eig = eig[np.argsort(-np.abs(eig))]
    return eig, J, float(np.abs(P - x).max()), float(info["period"]), taken


def gait_reference(model: BipedModel, gait: Gait) -> Any:
    """The default reference of a gait (phase-based for HZD gaits, time-based otherwise)."""
    from .reference import reference_from_gait

    return reference_from_gait(model, gait)


def evaluate(model: BipedModel, gait: Gait, check: StabilityCheck) -> StabilityReport:
    """The stability report of ``gait`` under ``check`` (see the module docstring).

    Never raises for a failed evaluation: the report's ``status`` is
    ``"error"`` and its message says why.
    """
    t0 = time.perf_counter()
    hzd = gait.bezier is not None
    closed = check.wants_closed_loop(hzd)
    methods = (["restricted_map"] if hzd else []) + (["closed_loop"] if closed else [])
    fields: dict[str, Any] = {"controller": check.controller, "method": "+".join(methods)}
    notes = []
    radius = np.nan
    ok = True
    try:
        if hzd:
            from .zero_dynamics import restricted_map

            rm = restricted_map(model, gait)
            fields.update(delta2=rm.delta2, zeta_star=rm.zeta_star, zeta_gait=rm.zeta_gait)
            radius = abs(rm.delta2)
            ok = bool(rm.zeta_star > 0)
            notes.append(
                f"restricted map: delta^2 = {rm.delta2:.4g}, fixed point zeta* = "
                f"{rm.zeta_star:.5g} (the gait's zeta = {rm.zeta_gait:.5g})"
            )
            if not ok:
                notes.append("the zero dynamics have no fixed point with zeta > 0")
        if closed:
            controller = _controller(check.controller)
            if check.method == "cycle":
                from .poincare import find_limit_cycle

                lc = find_limit_cycle(model, controller, gait)
                if not lc.success:
                    raise RuntimeError(f"no closed-loop cycle near the gait: {lc.message}")
                eig, period, where = lc.eigenvalues, lc.period, f"its cycle ({lc.message})"
            else:
                eig, _, residual, period, steps = poincare_jacobian(
                    model, controller, gait, newton=NEWTON_STEPS
                )
                where = (
                    "the gait's post-impact state"
                    if steps == 0
                    else f"the simulator's cycle, {steps} Newton steps from the gait"
                ) + f" (return residual {residual:.1e})"
            fields.update(eigenvalues=eig, period=period)
            radius = float(np.abs(eig).max()) if eig.size else np.nan
            notes.append(
                f"closed loop under {check.controller}: max |lambda| = {radius:.4g} at {where}"
            )
    except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return StabilityReport(
            status="error",
            message=f"the stability evaluation failed: {type(exc).__name__}: {exc}",
            time=time.perf_counter() - t0,
            radius=float(radius),
            **fields,
        )
    stable = bool(ok and np.isfinite(radius) and radius < check.max_radius)
    verdict: StabilityStatus = "stable" if stable else "unstable"
    below = bool(radius < check.max_radius)
    bound = f"spectral radius {radius:.4g} {'<' if below else '>='} {check.max_radius:g}"
    return StabilityReport(
        status=verdict,
        message=f"{verdict}: {bound}; " + "; ".join(notes),
        stable=stable,
        radius=float(radius),
        time=time.perf_counter() - t0,
        **fields,
    )
