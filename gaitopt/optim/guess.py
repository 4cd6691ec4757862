"""Initial guesses for gait optimisation.

The *generic guess* needs nothing but the spec:

1. a nominal step: the duration ``T0`` (fixed, or ``2.2 sqrt(l/g)`` clipped
   to the bounds, the order of a pendulum leg's half period) and the step
   length ``L0`` (given, or ``speed * T0`` capped at 1.2 leg lengths);
2. the pre-impact posture: legs spread symmetrically by ``asin(L0 / 2l)``,
   knees flexed by 0.25 rad, torso leaning 0.05 rad forward, then projected
   (minimum-norm Newton steps) onto "swing foot on the ground, ``L0`` ahead";
3. the post-impact posture: the relabelled pre-impact posture;
4. angles linear in time between the two, plus a swing-knee flexion bump of
   0.6 rad at mid-step (legs with a knee), rates by differentiation;
5. torques from the inverse dynamics of that motion, by least squares on the
   actuated joints, clipped to the torque limits;
6. for HZD, the Bezier coefficients fitted to the actuated angles against
   the normalised phase.

A previous :class:`~gaitopt.gait.Gait` warm-starts instead: its interpolants
are sampled on the new mesh (any scheme and number of intervals).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .._util.validate import WrongType, show
from ..model.bezier import bezier_fit
from ..model.biped import BipedModel
from .gait import Gait
from .spec import GaitSpec
from .transcription import Transcription

__all__ = ["check_guess", "generic_guess", "guess_from_gait", "nominal_step"]

KNEE_FLEXION = 0.25
SWING_KNEE_BUMP = 0.6
TORSO_LEAN = 0.05


def nominal_step(model: BipedModel, spec: GaitSpec) -> tuple[float, float]:
    """Nominal ``(duration, step_length)`` of the generic guess."""
    ell = model.leg_length
    g = model.robot.g
    lo, hi = spec.duration_bounds
    T_fixed = spec.duration_fixed
    if T_fixed is not None:
        T0 = T_fixed
    else:
        T0 = min(max(2.2 * math.sqrt(ell / g), lo), hi)
    if spec.step_length is not None:
        L0 = spec.step_length
    else:
        L0 = spec.speed * T0  # type: ignore[operator]
        if L0 > 1.2 * ell and T_fixed is None:
            L0 = 1.2 * ell
            T0 = min(max(L0 / spec.speed, lo), hi)  # type: ignore[operator]
            L0 = spec.speed * T0  # type: ignore[operator]
    return T0, L0


def _preferred_posture(model: BipedModel, L0: float) -> np.ndarray:
    robot = model.robot
    idx = {n: i for i, n in enumerate(model.coordinate_names)}
    ell = model.leg_length
    spread = math.asin(min(0.95, L0 / (2 * 0.97 * ell)))
    q = np.zeros(model.nq)
    for name in model.coordinate_names:
        if name not in robot.legs[0] and name not in robot.legs[1]:
            q[idx[name]] = TORSO_LEAN
    for leg, sign in zip(robot.legs, (1.0, -1.0)):
        n = len(leg)
        for i, name in enumerate(leg):  # foot to hip
            bend = 0.0 if n == 1 else KNEE_FLEXION * (0.5 - i / (n - 1))
            q[idx[name]] = sign * spread + bend
    return q


def pre_impact_posture(model: BipedModel, L0: float) -> np.ndarray:
    """A posture with the swing foot on the ground ``L0`` ahead (min-norm projection)."""
    q = _preferred_posture(model, L0)
    qs = ca.SX.sym("q", model.nq)
    sw = model.swing_foot(q=qs, dq=ca.DM.zeros(model.nq))
    c = ca.vertcat(sw["height"], sw["distance"] - L0)
    fc = ca.Function("posture", [qs], [c, ca.jacobian(c, qs)])
    # Keep non-leg links (the torso) nearly where they are.
    weights = np.ones(model.nq)
    leg_links = set(model.robot.legs[0]) | set(model.robot.legs[1])
    for i, name in enumerate(model.coordinate_names):
        if name not in leg_links:
            weights[i] = 0.05
    W = np.diag(weights)
    for _ in range(30):
        r, J = (np.asarray(v, float) for v in fc(q))
        r = r.ravel()
        if np.abs(r).max() < 1e-12:
            break
        JW = J @ W
        q = q - W @ J.T @ np.linalg.solve(JW @ J.T, r)
    return q


def generic_guess(tr: Transcription, spec: GaitSpec, p_robot: np.ndarray) -> dict[str, np.ndarray]:
    """Variable blocks of the generic guess (see the module docstring)."""
    model = tr.model
    L = tr.layout
    T0, L0 = nominal_step(model, spec)
    q_minus = pre_impact_posture(model, L0)
    q_plus = model.R @ q_minus
    tau = tr.scheme.point_times(L.N)
    dqdt_lin = q_minus - q_plus
    bump = np.zeros(model.nq)
    idx = {n: i for i, n in enumerate(model.coordinate_names)}
    swing = model.robot.legs[1]
    if len(swing) > 1:
        for i, name in enumerate(swing):
            bump[idx[name]] = SWING_KNEE_BUMP * (0.5 - i / (len(swing) - 1))
    s = np.sin(np.pi * tau)
    ds = np.pi * np.cos(np.pi * tau)
    dds = -(np.pi**2) * np.sin(np.pi * tau)
    Q = q_plus[:, None] + dqdt_lin[:, None] * tau[None, :] + bump[:, None] * s[None, :]
    DQ = (dqdt_lin[:, None] + bump[:, None] * ds[None, :]) / T0
    DDQ = bump[:, None] * dds[None, :] / T0**2
    U = _least_squares_torques(model, Q, DQ, DDQ, spec, p_robot)
    return _blocks_from_points(tr, np.vstack([Q, DQ]), U, DDQ, T0, L0, p_robot)


def _blocks_from_points(
    tr: Transcription,
    X: np.ndarray,
    U: np.ndarray,
    A: np.ndarray,
    T: float,
    step: float,
    p_robot: np.ndarray,
) -> dict[str, np.ndarray]:
    """Variable blocks from states, torques and accelerations at every time-ordered point."""
    model = tr.model
    L = tr.layout
    nq = model.nq
    if L.n_slack:  # the actuators' positive power
        dphi = model.B.T @ X[nq:]
        U = np.vstack([U, np.maximum(U * dphi, 0.0) + 1e-3])
    controls = tr.scheme.control_points(L.N)
    U, A = U[:, controls], A[:, controls]
    blocks = {
        "X": X[:, tr.scheme.state_points(L.N)],
        "U": U,
        "A": A,
        "T": np.array([[T]]),
        "s": np.array([[step]]),
        "c": _cost_states(tr, X, U, T),
        "impact": impact_block(model, X[:nq, -1], X[nq:, -1]),
    }
    if L.hzd_degree is not None:
        blocks.update(_hzd_blocks(tr, X[:nq], X[nq:], p_robot))
    return blocks


def _cost_states(tr: Transcription, X: np.ndarray, U: np.ndarray, T: float) -> np.ndarray:
    """Running cost integral at the knots, by the scheme's quadrature."""
    model, L, sch = tr.model, tr.layout, tr.scheme
    nq = model.nq
    Xc = X[:, sch.control_points(L.N)]
    n = Xc.shape[1]
    vals = np.asarray(tr.running_cost_function.map(n)(Xc[:nq], Xc[nq:], U), float).ravel()
    return sch.cumulative_integral(vals, L.N, T)[None, :]


def impact_block(model: BipedModel, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """The NLP's impact variables ``(dq_e+, F)`` at a pre-impact state."""
    _, dq_plus, impulse, v_lift = (np.asarray(v, float).ravel() for v in model.impact(q, dq))
    return np.concatenate([model.R @ dq_plus, v_lift, impulse])[:, None]


def _least_squares_torques(
    model: BipedModel,
    Q: np.ndarray,
    DQ: np.ndarray,
    DDQ: np.ndarray,
    spec: GaitSpec,
    p_robot: np.ndarray,
) -> np.ndarray:
    n = Q.shape[1]
    if model.nu == 0:
        return np.zeros((0, n))
    inv = model.parametric["inverse_dynamics"].map(n)
    tau = np.asarray(inv(Q, DQ, DDQ, np.repeat(p_robot[:, None], n, axis=1)), float)
    U, *_ = np.linalg.lstsq(model.B, tau, rcond=None)
    limit = np.broadcast_to(np.asarray(spec.torque_limit, float), (model.nu,))
    return np.clip(U, -0.9 * limit[:, None], 0.9 * limit[:, None])


def _hzd_blocks(
    tr: Transcription, Q: np.ndarray, DQ: np.ndarray, p_robot: np.ndarray
) -> dict[str, np.ndarray]:
    model = tr.model
    n = Q.shape[1]
    P = np.repeat(np.asarray(p_robot, float)[:, None], n, axis=1)
    theta = np.asarray(tr.phase_function.map(n)(Q, DQ, P)[0], float).ravel()
    th_plus, th_minus = theta[0], theta[-1]
    s = np.clip((theta - th_plus) / (th_minus - th_plus), 0.0, 1.0)
    alpha = bezier_fit(s, model.B.T @ Q, tr.layout.hzd_degree)  # type: ignore[arg-type]
    return {"alpha": alpha, "theta": np.array([[th_plus], [th_minus]])}


def check_guess(model: BipedModel, guess: object) -> None:
    """Raise :class:`ValueError` naming ``guess`` unless it can warm-start ``model``.

    A guess must be a :class:`~gaitopt.optim.gait.Gait` (or ``None``) of a robot
    with the model's coordinates and actuated joints (another robot's gait
    cannot be sampled on this one's variables; its masses and lengths may
    differ), with arrays of consistent shapes and finite values.
    """
    if guess is None:
        return
    if not isinstance(guess, Gait):
        raise WrongType(
            f"guess: must be a Gait (a previous solution of this robot) or None, got "
            f"{type(guess).__name__} {show(guess)}"
        )
    robot = guess.robot
    coords = tuple(getattr(link, "name", "?") for link in getattr(robot, "links", ()))
    inputs = tuple(
        getattr(link, "joint", "?")
        for link in getattr(robot, "links", ())
        if getattr(link, "actuated", False)
    )
    theirs = getattr(robot, "name", "?")
    ours = model.robot.name
    if coords != tuple(model.coordinate_names) or inputs != tuple(model.input_names):
        raise ValueError(
            f"guess: a gait of robot {theirs!r} (coordinates {', '.join(coords) or 'none'}; "
            f"inputs {', '.join(inputs) or 'none'}) cannot warm-start the model of robot "
            f"{ours!r} (coordinates {', '.join(model.coordinate_names)}; inputs "
            f"{', '.join(model.input_names) or 'none'})"
        )
    nq, nu = model.nq, model.nu

    def arr(name: str) -> np.ndarray:
        try:
            return np.asarray(getattr(guess, name), dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"guess.{name}: must be an array of numbers, got {show(getattr(guess, name))}"
            ) from None

    t, q, dq, ddq, t_u, u = (arr(k) for k in ("t", "q", "dq", "ddq", "t_u", "u"))
    n, m = t.size, t_u.size
    expected = {
        "t": (t, (n,)),
        "q": (q, (nq, n)),
        "dq": (dq, (nq, n)),
        "ddq": (ddq, (nq, n)),
        "t_u": (t_u, (m,)),
        "u": (u, (nu, m)),
        "x_minus": (arr("x_minus").ravel(), (2 * nq,)),
        "x_plus": (arr("x_plus").ravel(), (2 * nq,)),
    }
    for key, (a, shape) in expected.items():
        if a.shape != shape:
            raise ValueError(
                f"guess.{key}: has shape {a.shape}, but the model of robot {ours!r} needs "
                f"{shape} (nq = {nq}, nu = {nu}, {n} state points, {m} control points)"
            )
        bad = np.flatnonzero(~np.isfinite(a.ravel()))
        if bad.size:
            raise ValueError(
                f"guess.{key}: must be finite, got {a.ravel()[bad[0]]} at flat index {bad[0]}"
            )
    if n < 2 or m < 1:
        raise ValueError(f"guess: needs at least 2 state points and 1 control point, got {n}, {m}")
    duration = guess.duration
    if isinstance(duration, (bool, np.bool_)) or not (
        isinstance(duration, (int, float, np.floating, np.integer))
        and math.isfinite(duration)
        and duration > 0
    ):
        raise ValueError(f"guess.duration: must be a finite number > 0 s, got {show(duration)}")
    try:
        x, v = guess.sample(np.array([0.0, 0.5 * duration, float(duration)]))
    except Exception as exc:
        raise ValueError(
            f"guess: its trajectories do not fit its own scheme {guess.scheme!r} with "
            f"{guess.intervals} intervals ({type(exc).__name__}: {exc})"
        ) from None
    if np.shape(x) != (2 * nq, 3) or np.shape(v) != (nu, 3):
        raise ValueError(
            f"guess: sampling its trajectories gave states {np.shape(x)} and torques "
            f"{np.shape(v)}, expected {(2 * nq, 3)} and {(nu, 3)}"
        )
    if guess.bezier is not None:
        b = np.asarray(guess.bezier, dtype=float)
        if b.ndim != 2 or b.shape[0] != nu or not np.all(np.isfinite(b)):
            raise ValueError(
                f"guess.bezier: must be finite numbers of shape ({nu}, M + 1), got shape {b.shape}"
            )
        try:
            pr = np.asarray(guess.phase_range, dtype=float).ravel()
        except (TypeError, ValueError):
            pr = np.zeros(0)
        if pr.shape != (2,) or not np.all(np.isfinite(pr)):
            raise ValueError(
                f"guess.phase_range: must be two finite numbers, got {show(guess.phase_range)}"
            )


def guess_from_gait(
    tr: Transcription, spec: GaitSpec, gait: Gait, p_robot: np.ndarray
) -> dict[str, np.ndarray]:
    """Variable blocks sampled from a previous gait's interpolants on the new mesh."""
    L = tr.layout
    nq = tr.model.nq
    T = spec.duration_fixed or gait.duration
    lo, hi = spec.duration_bounds
    if spec.duration_fixed is None:
        T = min(max(T, lo), hi)
    ts = tr.scheme.point_times(L.N) * gait.duration
    x, u = gait.sample(ts)
    # Accelerations: differentiate the rate interpolant.
    eps = 1e-6 * gait.duration
    ta = np.clip(ts, eps, gait.duration - eps)
    acc = (gait.state(ta + eps)[nq:] - gait.state(ta - eps)[nq:]) / (2 * eps)
    # Rates scale with the duration change.
    ratio = gait.duration / T
    x = x.copy()
    x[nq:] *= ratio
    blocks = _blocks_from_points(
        tr,
        x,
        u,
        acc * ratio**2,
        T,
        gait.metrics.get("step_length", spec.step_length or 0.0),
        p_robot,
    )
    if (
        L.hzd_degree is not None
        and gait.bezier is not None
        and gait.bezier.shape[1] == L.hzd_degree + 1
    ):
        blocks["alpha"] = gait.bezier
        blocks["theta"] = np.asarray(gait.phase_range, float).reshape(2, 1)
    return blocks
