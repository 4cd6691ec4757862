"""Poincaré analysis of walking: the return map, limit cycles, stability.

The section is the set of post-impact states (the new swing foot on the
ground). The return map ``P`` takes a post-impact state ``(x, z)`` (robot
and controller states) through one step of the closed loop and its impact to
the next post-impact state. A period-one gait is a fixed point ``P(x*) =
x*``; it is (locally, exponentially) stable when every eigenvalue of the
map's Jacobian restricted to the section lies inside the unit circle.

:func:`find_limit_cycle` solves ``P(x) - x = 0`` by Newton's method. The
Jacobian comes from central finite differences of the map (``"fd"``) or from
the integrator's sensitivities (``"sensitivity"``: the variational equations
along the step, the saltation matrix at the touchdown, and the impact map's
Jacobian). The map is evaluated with the adaptive integrator (DOP853) for
accuracy.

For gaits with hybrid zero dynamics, :func:`restricted_map` (from
:mod:`gaitopt.sim.zero_dynamics`, re-exported here) computes the
one-dimensional restricted Poincaré map on the zero dynamics.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import casadi as ca
import numpy as np

from .._util.progress import Progress, line_sink
from .._util.tables import format_table
from .._util.validate import WrongType, integer, positive, show
from ..controllers.base import Controller
from ..model.biped import BipedModel
from ..model.codegen import FastFunction
from ..optim.gait import Gait
from .closed_loop import closed_loop
from .domains import cycle_for
from .reference import Reference, reference_from_gait, step_start_state
from .settings import SimSettings
from .simulation import gait_hybrid, simulate, state_vector
from .zero_dynamics import RestrictedMap, restricted_map

__all__ = [
    "LIMIT_CYCLE_STATUSES",
    "LimitCycle",
    "LimitCycleStatus",
    "RestrictedMap",
    "find_limit_cycle",
    "restricted_map",
    "return_map",
]

#: The outcome of a limit-cycle search: ``"converged"`` (``max |P(x) - x| <=
#: tol``), ``"not_converged"`` (``max_iter`` Newton iterations without
#: reaching ``tol``) or ``"failed"`` (the return map could not be evaluated:
#: no touchdown, a fall, or a singular Newton system).
LimitCycleStatus = Literal["converged", "not_converged", "failed"]
LIMIT_CYCLE_STATUSES: tuple[str, ...] = get_args(LimitCycleStatus)

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class LimitCycle:
    """A period-one walking gait found on the Poincaré section.

    Attributes
    ----------
    state : array
        The post-impact fixed point ``(q, dq[, z])``.
    period, step_length : float
        Step duration (s) and length (m) on the cycle.
    eigenvalues : array
        Eigenvalues of the return map's Jacobian restricted to the section
        (``n - 1`` of them for ``n`` state entries), largest modulus first.
    stable : bool
        ``max |eigenvalue| < 1``.
    residual : float
        ``max |P(x*) - x*|``.
    jacobian : array
        The return map's Jacobian at the fixed point (full state).
    status : LimitCycleStatus
        ``"converged"``, ``"not_converged"`` or ``"failed"`` (see
        :data:`LimitCycleStatus`).
    message : str
        Why, in words.
    iterations : int
        Newton iterations done.
    method : str
        How the Jacobian was computed (``"fd"`` or ``"sensitivity"``).
    state_names : tuple of str
        A name per entry of ``state`` (the coordinates, ``d`` + a coordinate for
        its velocity, ``z[i]`` for the controller's states); empty if unknown.
    """

    state: np.ndarray
    period: float
    step_length: float
    eigenvalues: np.ndarray
    stable: bool
    residual: float
    jacobian: np.ndarray
    status: LimitCycleStatus
    message: str
    iterations: int = 0
    method: str = "fd"
    info: dict[str, Any] = field(default_factory=dict)
    state_names: tuple[str, ...] = ()

    @property
    def success(self) -> bool:
        return self.status == "converged"

    def summary(self) -> str:
        """The search's outcome, the fixed point and the eigenvalues, as three tables.

        One row per quantity, per state entry (``q`` in rad, ``dq`` in rad/s, then the
        controller's states) and per eigenvalue (real and imaginary parts and modulus,
        largest modulus first): nothing wraps however many entries the state has.
        """
        lam = np.abs(self.eigenvalues)
        rows = [
            ["status", self.status],
            ["message", self.message],
            ["period", f"{self.period:.6f} s"],
            ["step length", f"{self.step_length:.6f} m"],
            ["residual", f"{self.residual:.2e}"],
            ["max |eigenvalue|", f"{lam.max():.6f}" if lam.size else "-"],
            ["stable", "yes" if self.stable else "no"],
            ["Jacobian", self.method],
        ]
        state = np.asarray(self.state, dtype=float).ravel()
        names = list(self.state_names)
        if len(names) != state.size:
            names = [f"x[{i}]" for i in range(state.size)]
        point = format_table(
            ["entry", "value"],
            [[n, float(v)] for n, v in zip(names, state, strict=True)],
            [None, ".6f"],
            title="fixed point (post-impact state):",
        )
        eig = [
            [i + 1, float(np.real(e)), float(np.imag(e)), float(m)]
            for i, (e, m) in enumerate(zip(self.eigenvalues, lam, strict=True))
        ]
        eigen = (
            format_table(
                ["#", "real", "imag", "modulus"],
                eig,
                [None, ".6f", ".6f", ".6f"],
                title="Poincare eigenvalues (on the section, largest modulus first):",
            )
            if eig
            else "Poincare eigenvalues: none (the search failed)"
        )
        return "\n\n".join([format_table(["quantity", "value"], rows), point, eigen])


def _central_differences(
    step: Callable[[np.ndarray], tuple[np.ndarray, Any]],
    x: np.ndarray,
    eps: float,
    column: Callable[[int], None] | None,
) -> np.ndarray:
    """The Jacobian of ``step(x)[0]`` by central differences, a column per entry of
    ``x`` (relative steps ``eps * max(1, |x_j|)``; ``column(j)`` before each)."""
    n = x.size
    J = np.zeros((n, n))
    for j in range(n):
        if column is not None:
            column(j)
        e = np.zeros(n)
        e[j] = eps * max(1.0, abs(x[j]))
        fp, _ = step(x + e)
        fm, _ = step(x - e)
        J[:, j] = (fp - fm) / (2 * e[j])
    return J


class _Map:
    """The return map of one closed loop, evaluated by the adaptive integrator."""

    def __init__(
        self,
        model: BipedModel,
        controller: Controller | None,
        reference: Reference | None,
        rtol: float,
        atol: float,
        disturbances: tuple = (),
        faults: tuple = (),
    ) -> None:
        if not isinstance(model, BipedModel):
            raise WrongType(
                f"model: expected a BipedModel (gaitopt.build_model(robot)), got "
                f"{type(model).__name__}"
            )
        self.model = model
        self.controller = controller
        self.reference = reference
        self.rtol = positive("rtol", rtol, hi=1.0)
        self.atol = positive("atol", atol)
        self.cl = closed_loop(model, controller, reference, disturbances, faults)
        self.n = model.nx + self.cl.nz

    def __call__(self, state: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        nx = self.model.nx
        z0 = state[nx:] if self.cl.nz else None
        sim = simulate(
            self.model,
            self.controller,
            self.reference,
            x0=state[:nx],
            z0=z0,
            t_final=50.0,
            max_steps=1,
            integrator="adaptive",
            rtol=self.rtol,
            atol=self.atol,
        )
        if sim.status != "max_steps":
            raise RuntimeError(f"the return map failed: {sim.message}")
        x_plus = sim.events["x_plus"][:, 0]
        out = np.concatenate([x_plus, sim.events["z_plus"][:, 0]]) if self.cl.nz else x_plus
        return out, {
            "period": float(sim.events["t"][0]),
            "step_length": float(sim.events["step_length"][0]),
        }

    def section_basis(self, state: np.ndarray) -> np.ndarray:
        """Orthonormal basis of the section's tangent space at a post-impact state."""
        nq = self.model.nq
        q = ca.SX.sym("q", nq)
        hgt = self.model.swing_foot(q=q, dq=ca.DM.zeros(nq))["height"]
        grad = np.asarray(ca.Function("g", [q], [ca.gradient(hgt, q)])(state[:nq]), float).ravel()
        normal = np.zeros(self.n)
        normal[:nq] = grad
        _, _, vt = np.linalg.svd(normal[None, :])
        return vt[1:].T

    def jacobian_fd(
        self,
        state: np.ndarray,
        eps: float = 1e-6,
        column: Callable[[int], None] | None = None,
    ) -> np.ndarray:
        """Central differences, a column per state entry (``column(j)`` before each)."""
        return _central_differences(self, state, eps, column)

    def jacobian_sensitivity(self, state: np.ndarray) -> np.ndarray:
        """``D Delta * saltation * Phi``: variational equations along the step."""
        cl = self.cl
        if cl.sampled:
            raise ValueError("jacobian: sensitivities need a continuous-time controller")
        model = self.model
        nq, nx, nz = model.nq, model.nx, cl.nz
        nc = cl.n_cont
        fns = cl.functions()
        data = cl.data()
        dlist = list(data.values())
        X = cl.initial_state(state[:nx], state[nx:] if nz else None)
        p_plant = np.asarray(cl.plant_params()(X, 0.0, data["faults"]), float).ravel()
        rhs = fns["rhs"]
        xs = ca.MX.sym("x", nc)
        ts = ca.MX.sym("t")
        f_mx = rhs(xs, ts, ca.DM(p_plant), *[ca.DM(v) for v in dlist])
        jac = FastFunction(ca.Function("rhs_jac", [xs, ts], [f_mx, ca.jacobian(f_mx, xs)]))
        sw = FastFunction(model.parametric["swing_foot"])
        guard_distance = SimSettings().guard_for(model)

        def aug(t: float, y: np.ndarray) -> np.ndarray:
            f, A = jac(y[:nc], t)
            Phi = y[nc:].reshape(nc, nc, order="F")
            A = A.reshape(nc, nc, order="F")
            return np.concatenate([f, (A @ Phi).ravel(order="F")])

        def touch(t: float, y: np.ndarray) -> float:
            return float(sw(y[:nq], y[nq:nx], p_plant)[0][0])

        touch.terminal = True  # type: ignore[attr-defined]
        y = np.concatenate([X[:nc], np.eye(nc).ravel(order="F")])
        t = 0.0
        armed = True
        # Imported when first needed: scipy.integrate takes half a second to import.
        from scipy.integrate import solve_ivp

        while True:
            touch.direction = -1 if armed else 1  # type: ignore[attr-defined]
            sol = solve_ivp(
                aug, (t, t + 50.0), y, method="DOP853", rtol=self.rtol, atol=self.atol, events=touch
            )
            if not sol.success or sol.status != 1:
                raise RuntimeError("the return map's sensitivities failed: no touchdown")
            y, t = sol.y[:, -1], float(sol.t[-1])
            if not armed:
                armed = True
                continue
            if float(sw(y[:nq], y[nq:nx], p_plant)[2][0]) > guard_distance:
                break
            armed = False
        Phi = y[nc:].reshape(nc, nc, order="F")
        f_minus = jac(y[:nc], t)[0].copy()
        q = ca.SX.sym("q", nq)
        hg = model.parametric["swing_foot"](q=q, dq=ca.DM.zeros(nq), p=ca.DM(p_plant))["height"]
        grad = np.zeros(nc)
        grad[:nq] = np.asarray(ca.Function("gh", [q], [ca.gradient(hg, q)])(y[:nq])).ravel()
        saltation = np.eye(nc) - np.outer(f_minus, grad) / (grad @ f_minus)
        Xm = ca.MX.sym("X", cl.n_X)
        Xp = fns["impact"](Xm, t, ca.DM(data["faults"]))[0]
        Jimp = ca.Function("impact_jac", [Xm], [ca.jacobian(Xp, Xm)])
        X_minus = X.copy()
        X_minus[:nc] = y[:nc]
        D = np.asarray(Jimp(X_minus), float)[:nc, :nc]
        full = D @ saltation @ Phi
        keep = list(range(nx)) + list(range(nx, nx + nz))
        return full[np.ix_(keep, keep)]


def _loop_and_start(
    model: BipedModel, controller: Any, reference: Any, state: Any, name: str
) -> tuple[Reference | None, Any]:
    """Check the closed loop's arguments and resolve the post-impact start state.

    The arguments follow :func:`simulate`: ``(model, controller, reference,
    state)``; a gait as ``reference`` becomes its default reference, a gait as
    ``state`` its post-impact state, and no state the reference's.
    """
    if isinstance(controller, (Gait, np.ndarray, list, tuple)):
        raise WrongType(
            "controller: got a "
            f"{type(controller).__name__}; the argument order changed to (model, controller, "
            f"reference, {name}), as in simulate: pass the initial state or gait as {name}=..."
        )
    if controller is not None and not isinstance(controller, Controller):
        raise WrongType(
            f"controller: expected a Controller or None (passive), got {type(controller).__name__}"
        )
    if isinstance(reference, (np.ndarray, list, tuple)):
        raise WrongType(
            f"reference: got a {type(reference).__name__}; the argument order changed to "
            f"(model, controller, reference, {name}): pass the initial state as {name}=..."
        )
    if isinstance(reference, Gait):
        reference = reference_from_gait(model, reference)
    if isinstance(state, Gait):
        state = step_start_state(state)
    if state is None:
        if reference is None:
            raise ValueError(f"{name}: give a post-impact state (or a reference gait)")
        state = reference.x0
    if isinstance(state, (str, bytes, dict, set)) or not isinstance(
        state, (list, tuple, np.ndarray)
    ):
        raise WrongType(
            f"{name}: must be a post-impact state (an array of numbers) or a Gait, got "
            f"{type(state).__name__} {show(state)}"
        )
    return reference, state


def _start_state(pm: _Map, state: Any, name: str) -> np.ndarray:
    """A post-impact state of the map: ``(x, z)``, or ``x`` alone (the controller's
    initial states added)."""
    nx, n = pm.model.nx, pm.n
    size = np.size(state) if not isinstance(state, (list, tuple)) else None
    if n > nx and (size == nx or (size is None and len(state) == nx)):
        x = state_vector(name, state, nx, f"q, dq: 2 x nq = 2 x {pm.model.nq}")
        return np.concatenate([x, pm.cl.controller.initial_state(pm.model)])  # type: ignore[union-attr]
    what = f"q, dq: 2 x nq = 2 x {pm.model.nq}"
    if n > nx:
        what += f"; or with the controller's {n - nx} states"
    return state_vector(name, state, n, what)


def return_map(
    model: BipedModel,
    controller: Controller | None = None,
    reference: Reference | Gait | None = None,
    state: Any = None,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> np.ndarray:
    """One application of the return map to a post-impact state ``(x[, z])``.

    The arguments follow :func:`~gaitopt.sim.simulation.simulate`: ``state``
    (default: the reference's post-impact state) comes after the closed loop.
    """
    ref, x = _loop_and_start(model, controller, reference, state, "state")
    pm = _Map(model, controller, ref, rtol, atol)
    return pm(_start_state(pm, x, "state"))[0]


def find_limit_cycle(
    model: BipedModel,
    controller: Controller | None = None,
    reference: Reference | Gait | None = None,
    guess: Any = None,
    *,
    jacobian: str = "fd",
    tol: float = 1e-10,
    max_iter: int = 25,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    progress: Progress | None = None,
    hybrid: Any = None,
    h: float = 1e-3,
    eps: float = 1e-6,
) -> LimitCycle:
    """A period-one limit cycle near ``guess`` by Newton's method on the return map.

    The arguments follow :func:`~gaitopt.sim.simulation.simulate`: the
    closed loop first, then the guess (a Gait or an array as ``controller``
    raises :class:`TypeError`: the order changed).

    Parameters
    ----------
    model : BipedModel
    controller, reference : optional
        The closed loop (passive without a controller).
    guess : array or Gait, optional
        A post-impact state ``(q, dq[, z])``, or a gait (its post-impact
        state); default: the reference's gait.
    jacobian : {"fd", "sensitivity"}
        How the map's Jacobian is computed.
    tol : float
        Stop when ``max |P(x) - x| <= tol``.
    max_iter : int
        Newton iterations at most.
    rtol, atol : float
        Tolerances of the integrator.
    progress : bool or callable, optional
        A line per Newton iteration and per Jacobian (its residual, the time so
        far; see :mod:`gaitopt._util.progress`); default none. The Jacobian's
        columns are logged at DEBUG level on this module's logger.

    hybrid : HybridGait, optional
        A gait of several contact domains (default: the reference gait's
        ``hybrid`` when it has domains). Then the section is the post-impact
        state after the relabelling, in the domain it enters; the map's
        coordinates are that domain's free ones (the coordinates its contact
        constraints fix, a flat foot's angle, and their rates left out: they
        are the gait's), ``state`` and ``state_names`` the full state, and
        ``info`` says which (``free``, ``fixed``, ``section_domain``,
        ``ground``: the contacts on the ground on the section, ``off_section``:
        how far the map's image is from the fixed coordinates). The map runs
        with fixed-step RK4 of step ``h`` (s); the Jacobian by central
        differences of relative step ``eps`` (``jacobian="fd"`` only).
    h, eps : float
        See ``hybrid``.

    Returns
    -------
    LimitCycle
        With ``status`` ``"converged"``, ``"not_converged"`` or ``"failed"``;
        a failed search is returned, not raised.
    """
    if hybrid is None:
        hybrid = gait_hybrid(reference)
    reference, guess = _loop_and_start(model, controller, reference, guess, "guess")
    if not isinstance(jacobian, str) or jacobian not in ("fd", "sensitivity"):
        raise ValueError(f"jacobian: must be 'fd' or 'sensitivity', got {show(jacobian)}")
    tol = positive("tol", tol)
    max_iter = integer("max_iter", max_iter, lo=1, hi=1000)
    say = line_sink(progress)
    if hybrid is not None and not cycle_for(model, hybrid).point_foot:
        if jacobian != "fd":
            raise ValueError("jacobian: a hybrid gait of several domains needs 'fd'")
        t1 = time.perf_counter()

        def note(line: str) -> None:
            line = f"limit cycle: {line} ({time.perf_counter() - t1:.1f} s)"
            if say is not None:
                say(line)
            else:
                logger.debug(line)

        g = state_vector("guess", guess, model.nx, f"q, dq: 2 x nq = 2 x {model.nq}")
        return _hybrid_limit_cycle(
            model,
            controller,
            reference,
            hybrid,
            g,
            tol=tol,
            max_iter=max_iter,
            h=h,
            eps=positive("eps", eps, hi=0.1),
            report=note,
        )
    pm = _Map(model, controller, reference, rtol, atol)
    x = _start_state(pm, guess, "guess")
    t0 = time.perf_counter()
    names = (
        *model.coordinate_names,
        *(f"d{n}" for n in model.coordinate_names),
        *(f"z[{i}]" for i in range(pm.n - model.nx)),
    )

    def report(line: str) -> None:
        line = f"limit cycle: {line} ({time.perf_counter() - t0:.1f} s)"
        if say is not None:
            say(line)
        else:
            logger.debug(line)

    def jac(x: np.ndarray, where: str = "") -> np.ndarray:
        if jacobian == "sensitivity":
            report(f"Jacobian{where} by sensitivities ...")
            return pm.jacobian_sensitivity(x)
        report(f"Jacobian{where} by finite differences, {pm.n} columns ...")
        return pm.jacobian_fd(
            x, column=lambda j: logger.debug("limit cycle: Jacobian column %d/%d", j + 1, pm.n)
        )

    nt = _newton(pm, pm.n, x, jac, tol=tol, max_iter=max_iter, report=report, damped=True)
    x, status, message, res, it, info, J = nt
    if status == "failed":
        return _failed(x, res, J, message, it, jacobian, names)
    J = jac(x, " at the fixed point" if status == "converged" else " at the last iterate")
    eig = _section_eigenvalues(pm.section_basis(x), J)
    return _found(x, info, eig, res, J, status, message, it, jacobian, names)


def _section_eigenvalues(V: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The eigenvalues of the return map's Jacobian ``J`` restricted to the section
    (``V``: an orthonormal basis of its tangent space, one column a direction), by
    decreasing modulus."""
    eig = np.linalg.eigvals(V.T @ J @ V)
    return eig[np.argsort(-np.abs(eig))]


def _failed(
    state: np.ndarray,
    res: float,
    J: np.ndarray,
    message: str,
    it: int,
    method: str,
    names: tuple[str, ...],
) -> LimitCycle:
    """The LimitCycle of a failed search (``message``: why), at its last state."""
    return LimitCycle(
        state,
        np.nan,
        np.nan,
        np.zeros(0),
        False,
        res,
        J,
        "failed",
        message,
        it,
        method,
        state_names=names,
    )


def _found(
    state: np.ndarray,
    info: dict[str, float],
    eig: np.ndarray,
    res: float,
    J: np.ndarray,
    status: LimitCycleStatus,
    message: str,
    it: int,
    method: str,
    names: tuple[str, ...],
    extra: dict[str, Any] | None = None,
) -> LimitCycle:
    """The LimitCycle of a search that did not fail (``status`` ``"converged"`` or
    ``"not_converged"``) at ``state``: the period and step length from the map's
    ``info`` (NaN when missing), stable when every eigenvalue ``eig`` is inside the
    unit circle; ``extra`` its :attr:`LimitCycle.info`."""
    return LimitCycle(
        state=state,
        period=info.get("period", np.nan),
        step_length=info.get("step_length", np.nan),
        eigenvalues=eig,
        stable=bool(np.abs(eig).max() < 1.0),
        residual=res,
        jacobian=J,
        status=status,
        message=message,
        iterations=it,
        method=method,
        info={} if extra is None else extra,
        state_names=names,
    )


def _newton(
    pm: Callable[[np.ndarray], tuple[np.ndarray, dict[str, float]]],
    n: int,
    x: np.ndarray,
    jac: Callable[[np.ndarray], np.ndarray],
    *,
    tol: float,
    max_iter: int,
    report: Callable[[str], None],
    damped: bool = False,
) -> tuple[np.ndarray, LimitCycleStatus, str, float, int, dict[str, float], np.ndarray]:
    """Newton's method on the fixed point of the return map ``pm`` (``x -> (P(x),
    info)``, ``n`` coordinates) from ``x``, the Jacobian of ``P`` by ``jac``; with
    ``damped``, no step more than doubles the residual (halved up to 8 times).
    Returns ``(x, status, message, residual, iterations, info, J)``: ``status``
    ``"converged"`` (``|P(x) - x| <= tol``), ``"not_converged"`` or ``"failed"`` (a
    failed map or singular system: ``message`` says why, ``x`` and ``J`` the last
    ones); ``J`` is the last Jacobian computed (NaN before the first)."""
    status: LimitCycleStatus = "not_converged"
    message = f"no convergence in {max_iter} Newton iterations"
    res = np.inf
    it = 0
    info: dict[str, float] = {}
    J = np.full((n, n), np.nan)
    try:
        for it in range(1, max_iter + 1):
            Px, info = pm(x)
            r = Px - x
            res = float(np.abs(r).max())
            report(f"iteration {it}: residual {res:.2e} (tol {tol:.0e})")
            if res <= tol:
                status, message = "converged", f"residual {res:.2e} after {it - 1} Newton steps"
                break
            J = jac(x)
            dx = np.linalg.solve(J - np.eye(n), -r)
            if not damped:
                x = x + dx
                continue
            # Damped Newton: do not let a step more than double the residual.
            lam = 1.0
            for _ in range(8):
                try:
                    trial, _ = pm(x + lam * dx)
                    if np.abs(trial - (x + lam * dx)).max() < 2 * res:
                        break
                except RuntimeError:
                    pass
                lam /= 2
            x = x + lam * dx
    except (RuntimeError, np.linalg.LinAlgError) as exc:
        return x, "failed", str(exc), res, it, info, J
    return x, status, message, res, it, info, J


# ------------------------------------------------------------ hybrid gaits
class _HybridMap:
    """The return map of a hybrid gait of several domains on its section's free
    coordinates (see :func:`find_limit_cycle`).

    The section is the post-impact state at the start of the step, in the domain
    ``section`` that the relabelling reset enters. Its states live on that
    domain's contact manifold: the coordinates the constraint rows involve (the
    stance foot's angle of a flat foot) are fixed there, their rates zero; the
    map's coordinates are the others (``free``). The map runs the closed loop
    (fixed-step RK4, step ``h``) from the section through one relabelling.
    """

    def __init__(
        self,
        model: BipedModel,
        controller: Controller | None,
        reference: Reference | None,
        hybrid: Any,
        x_ref: np.ndarray,
        h: float,
    ) -> None:

        self.model, self.controller, self.reference, self.hybrid = (
            model,
            controller,
            reference,
            hybrid,
        )
        self.h = positive("h", h, hi=0.1)
        cycle = cycle_for(model, hybrid)
        n = len(hybrid.domains)
        enter = [i for i in range(n) if hybrid.resets[i].relabel]
        if not enter:
            raise ValueError("hybrid: the gait has no relabelling reset (no step ends)")
        last = enter[-1]
        self.section = (last + 1) % n
        self.domain_name = cycle.modes[self.section].name
        contacts = cycle.modes[self.section].contacts
        dom = model.domain(contacts)
        nq = model.nq
        Jc = np.asarray(dom.functions["J_c"](x_ref[:nq]), float).reshape(-1, nq)
        fixed = [j for j in range(nq) if np.any(np.abs(Jc[:, j]) > 1e-12)]
        if len(fixed) != Jc.shape[0]:
            raise ValueError(
                f"hybrid: the section's domain {self.domain_name!r} constrains {len(fixed)} "
                f"coordinates by {Jc.shape[0]} rows; the section's free coordinates need as "
                "many coordinates as rows (a foot held flat)"
            )
        self.fixed_q = fixed
        self.free = [j for j in range(2 * nq) if j % nq not in fixed]
        self.x_fixed = np.asarray(x_ref, float).copy()
        self.x_fixed[[nq + j for j in fixed]] = 0.0
        self.n = len(self.free)
        # The section's surface: the contacts left at the relabelling (the previous
        # domain's, mirrored) are on the ground in the post-impact state.
        mirror = model.robot.contact_mirror
        self.ground = tuple(mirror[c] for c in hybrid.domains[last].contacts)
        self.contacts = contacts
        #: The domains a step visits from the section, in order.
        self.sequence = tuple(cycle.modes[(self.section + i) % n].name for i in range(n))

    def embed(self, xi: np.ndarray) -> np.ndarray:
        x = self.x_fixed.copy()
        x[self.free] = xi
        return x

    def __call__(self, xi: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        sim = simulate(
            self.model,
            self.controller,
            self.reference,
            x0=self.embed(xi),
            t_final=50.0,
            max_steps=1,
            h=self.h,
            hybrid=self.hybrid,
            start_domain=self.domain_name,
        )
        if sim.status != "max_steps":
            raise RuntimeError(f"the return map failed: {sim.message}")
        d = sim.domains
        assert d is not None  # a run of several domains records them
        visited = tuple(d.names[k] for k in d.domain[:-1])
        planned = bool(np.all(d.planned[:-1]))
        if visited != self.sequence or not planned:
            raise RuntimeError(
                "the return map changed the sequence of domains: the step from the section "
                f"visited {', '.join(visited)} (the gait's: {', '.join(self.sequence)})"
                + ("" if planned else ", with an unplanned switch")
                + "; the map is not smooth there (a Newton step or difference too large)"
            )
        x_plus = sim.events["x_plus"][:, 0]
        fixed = [j for j in range(x_plus.size) if j not in self.free]
        off = x_plus[fixed] - self.x_fixed[fixed]
        return x_plus[self.free], {
            "period": float(sim.events["t"][0]),
            "step_length": float(sim.events["step_length"][0]),
            "off_section": float(np.abs(off).max()) if off.size else 0.0,
        }

    def section_basis(self, xi: np.ndarray) -> np.ndarray:
        """Orthonormal basis of the section's tangent space in the free coordinates:
        the directions that keep the contacts left at the relabelling on the ground."""
        nq = self.model.nq
        q = ca.SX.sym("q", nq)
        dom = self.model.domain(self.contacts)
        hts = dom.functions["heights"](q, ca.DM.zeros(nq))[0]
        names = list(self.model.robot.contact_points)
        rows = ca.vertcat(*[hts[names.index(c)] for c in self.ground])
        G = np.asarray(
            ca.Function("g", [q], [ca.jacobian(rows, q)])(self.embed(xi)[:nq]), float
        ).reshape(len(self.ground), nq)
        normal = np.zeros((len(self.ground), self.n))
        for k, j in enumerate(self.free):
            if j < nq:
                normal[:, k] = G[:, j]
        _, s, vt = np.linalg.svd(normal)
        rank = int(np.sum(s > 1e-12 * max(s.max(), 1.0)))
        return vt[rank:].T

    def jacobian_fd(
        self, xi: np.ndarray, eps: float = 1e-6, column: Callable[[int], None] | None = None
    ) -> np.ndarray:
        """Central differences of the map, a column per free coordinate."""
        return _central_differences(self, xi, eps, column)


def _hybrid_limit_cycle(
    model: BipedModel,
    controller: Controller | None,
    reference: Reference | None,
    hybrid: Any,
    guess: np.ndarray,
    *,
    tol: float,
    max_iter: int,
    h: float,
    eps: float,
    report: Callable[[str], None],
) -> LimitCycle:
    """Newton's method on a hybrid gait's return map in the section's free coordinates."""
    if guess.size != model.nx:
        raise ValueError(
            f"guess: a hybrid gait's section state is (q, dq): {model.nx} numbers, got "
            f"{guess.size} (controllers with states are not supported here)"
        )
    pm = _HybridMap(model, controller, reference, hybrid, guess, h)
    all_names = (*model.coordinate_names, *(f"d{n}" for n in model.coordinate_names))
    names = tuple(all_names[j] for j in pm.free)

    def jac(x: np.ndarray, where: str = "") -> np.ndarray:
        report(f"Jacobian{where} by finite differences, {pm.n} columns ...")
        return pm.jacobian_fd(x, eps)

    nt = _newton(
        pm, pm.n, guess[pm.free].copy(), jac, tol=tol, max_iter=max_iter, report=report, damped=True
    )
    xi, status, message, res, it, info, J = nt
    if status != "failed":
        try:
            J = jac(xi, " at the fixed point" if status == "converged" else " at the last iterate")
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            status, message = "failed", str(exc)
    if status == "failed":
        return _failed(pm.embed(xi), res, J, message, it, "fd", all_names)
    eig = _section_eigenvalues(pm.section_basis(xi), J)
    extra = {
        "section_domain": pm.domain_name,
        "free": names,
        "fixed": tuple(all_names[j] for j in range(model.nx) if j not in pm.free),
        "ground": pm.ground,
        "off_section": info.get("off_section", np.nan),
        "eps": eps,
        "h": h,
    }
    return _found(pm.embed(xi), info, eig, res, J, status, message, it, "fd", all_names, extra)
