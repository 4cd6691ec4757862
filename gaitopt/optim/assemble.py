"""A :class:`~gaitopt.optim.gait.Gait` from an NLP solution: trajectories and metrics.

:class:`Solution` is what one Ipopt run returns (the primal point, the
constraint values, the outcome); :func:`gait_from_solution` unpacks it by the
transcription's layout, reconstructs the states and accelerations at every
point as the scheme implies, and evaluates the gait's metrics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.bezier import bezier, bezier_derivative
from ..model.biped import BipedModel
from .gait import Gait, SolveStatus
from .spec import GaitSpec
from .transcription import Transcription

__all__ = ["Solution", "gait_from_solution"]


@dataclass(frozen=True)
class Solution:
    """The outcome of one Ipopt run.

    Attributes
    ----------
    w, g : numpy.ndarray
        The primal point and the constraint values there.
    cost : float
        Objective value.
    iterations : int
        Ipopt iterations.
    status : SolveStatus
        Ipopt's return status, mapped.
    success : bool
        ``status`` is "optimal" or "acceptable" and the constraints hold.
    message : str
        Ipopt's status and what it means.
    timing : dict
        ``setup``, ``solve``, ``evaluation``, ``total`` (s), ``compiled`` (0 or 1).
    violation : float
        Largest bound or constraint violation at ``w``.
    solver_state : dict
        ``w``, ``lam_x``, ``lam_g``, ``structure`` (hash), ``mode`` (for warm starts).
    """

    w: np.ndarray
    g: np.ndarray
    cost: float
    iterations: int
    status: SolveStatus
    success: bool
    message: str
    timing: dict[str, float]
    violation: float
    solver_state: dict[str, Any] = field(default_factory=dict, repr=False)


def gait_from_solution(model: BipedModel, spec: GaitSpec, tr: Transcription, sol: Solution) -> Gait:
    """The gait of ``sol``, a solution of ``tr``'s NLP for ``spec``."""
    L = tr.layout
    nq, nu, N = L.nq, L.nu, L.N
    blk = L.unpack(sol.w)
    U, A = blk["U"][:nu], blk["A"]
    T = float(blk["T"][0, 0])
    X = L.point_states(blk["X"], A, T)
    Q, DQ = X[:nq], X[nq:]
    scheme = tr.scheme
    with np.errstate(all="ignore"):
        DDQ = scheme.accelerations(A, DQ, N, T)
        finite = bool(np.all(np.isfinite(sol.w)))
        metrics = _metrics(model, tr, Q, DQ, U, A, T, blk) if finite else {}
    imp = blk["impact"].ravel()
    return Gait(
        status=sol.status,
        success=bool(sol.success),
        message=sol.message,
        cost=sol.cost,
        iterations=sol.iterations,
        timing=sol.timing,
        spec=spec,
        robot=model.robot,
        model_hash=model.hash,
        scheme=scheme.name,
        degree=scheme.degree,
        intervals=N,
        duration=T,
        t=scheme.point_times(N) * T,
        q=Q,
        dq=DQ,
        ddq=DDQ,
        t_u=scheme.control_times(N) * T,
        u=U,
        x_minus=X[:, -1].copy(),
        x_plus=X[:, 0].copy(),
        impulse=imp[nq + 2 :].copy(),
        metrics=metrics,
        constraint_violation=sol.violation,
        bezier=blk.get("alpha"),
        phase_range=None
        if "theta" not in blk
        else (float(blk["theta"][0, 0]), float(blk["theta"][1, 0])),
        phase=None if spec.hzd is None else spec.hzd.phase,
        solver_state=sol.solver_state,
    )


def _metrics(
    model: BipedModel,
    tr: Transcription,
    Q: np.ndarray,
    DQ: np.ndarray,
    U: np.ndarray,
    Ac: np.ndarray,
    T: float,
    blk: dict[str, np.ndarray],
) -> dict[str, float]:
    N = tr.layout.N
    scheme = tr.scheme
    n_pts = Q.shape[1]
    sw = model.swing_foot.map(n_pts)(Q, DQ)
    height = np.asarray(sw[0], float).ravel()
    step = float(np.asarray(sw[2]).ravel()[-1])
    controls = scheme.control_points(N)
    Qc, DQc = Q[:, controls], DQ[:, controls]
    nc = Qc.shape[1]
    usq = np.sum(U**2, axis=0)
    power = U * (model.B.T @ DQc) if model.nu else np.zeros((0, nc))
    positive_work = scheme.integrate(np.sum(np.maximum(power, 0.0), axis=0), N, T)
    weight = model.total_mass * model.robot.g
    grf = model.contact_force.map(nc)(Qc, DQc, Ac)
    Fn = np.asarray(grf[1], float).ravel()
    Ft = np.asarray(grf[2], float).ravel()
    mid = int(np.argmin(np.abs(scheme.point_times(N) - 0.5)))
    imp = model.impact(Q[:, -1], DQ[:, -1])
    q_plus = np.asarray(imp[0], float).ravel()
    dq_plus = np.asarray(imp[1], float).ravel()
    T_minus = float(model.energy(Q[:, -1], DQ[:, -1])[0])
    T_plus = float(model.energy(q_plus, dq_plus)[0])
    metrics = {
        "speed": step / T,
        "step_length": step,
        "duration": T,
        "peak_torque": float(np.abs(U).max()) if U.size else 0.0,
        "torque_squared_per_distance": scheme.integrate(usq, N, T) / step if model.nu else 0.0,
        "cost_of_transport": positive_work / (weight * step),
        "min_normal_force": float(Fn.min()),
        "max_friction_ratio": float(np.max(np.abs(Ft) / np.maximum(Fn, 1e-12))),
        "min_clearance": float(height[1:-1].min()) if n_pts > 2 else 0.0,
        "mid_step_height": float(height[mid]),
        "impact_energy_loss": T_minus - T_plus,
        "periodicity_residual": float(
            np.abs(np.concatenate([Q[:, 0] - q_plus, DQ[:, 0] - dq_plus])).max()
        ),
    }
    if "alpha" in blk:
        alpha = blk["alpha"]
        th_p, th_m = float(blk["theta"][0, 0]), float(blk["theta"][1, 0])
        p_robot = model.p_nominal
        ys = []
        for k in range(n_pts):
            th, _ = tr.phase_numeric(Q[:, k], DQ[:, k], p_robot)
            s = (th - th_p) / (th_m - th_p)
            ys.append(model.B.T @ Q[:, k] - bezier(alpha, s))
        _, dth0 = tr.phase_numeric(Q[:, 0], DQ[:, 0], p_robot)
        dy0 = model.B.T @ DQ[:, 0] - bezier_derivative(alpha, 0.0) * dth0 / (th_m - th_p)
        metrics["hzd_output_error"] = float(np.abs(np.array(ys)).max())
        metrics["hzd_invariance_error"] = float(np.abs(dy0).max())
        # The NLP's delta_zero^2 (HZD.max_delta2): the squared ratio of the angular
        # momenta about the stance foot after and before the impact.
        H = model.angular_momentum
        sigma_plus = float(H(Q[:, 0], DQ[:, 0], np.zeros(2)))
        sigma_minus = float(H(Q[:, -1], DQ[:, -1], np.zeros(2)))
        metrics["hzd_delta2"] = (sigma_plus / sigma_minus) ** 2 if sigma_minus else float("inf")
    return metrics
