"""Computed-torque control: input-output linearisation of the actuated outputs.

For the outputs ``y = h(q, tau)`` of the reference, with
``d2y/dt2 = J ddq + bias`` and the nominal single-support dynamics
``ddq = M^-1 (B u - C dq - G)``,

    d2y/dt2 = A(q) u + b(q, dq, tau),  A = J M^-1 B (the decoupling matrix),
                                       b = J M^-1 (-C dq - G) + bias,

so ``u = A^-1 (v - b)`` with ``v = -Kp y - Kd dy`` makes every output a
decoupled, critically damped (by default) second-order system. For the
underactuated point-foot bipeds ``A`` is ``nu x nu`` and invertible near the
gait; for a fully actuated chain with ``y = q - q_d`` it is the classical
computed-torque law. The law uses the controller's (nominal) model; when the
context has a contact domain (:attr:`ControlContext.domain
<controllers.base.ControlContext.domain>`), ``M^-1 (B u - C dq - G)`` is
replaced by the domain's constrained accelerations (the contact forces solved
for, :meth:`ControlContext.acceleration
<controllers.base.ControlContext.acceleration>`), and in a fully actuated
domain with the joint-space outputs of :mod:`controllers.joint_space` it is
the classical law on the free coordinates.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .base import ControlContext, ControlLaw, Controller, check_positive, check_scalar

__all__ = ["ComputedTorque"]


class ComputedTorque(Controller):
    """Feedback linearisation of the actuated outputs (see the module docstring).

    Parameters
    ----------
    kp : float or array
        Output stiffness, 1/s^2, > 0 (default 400: 20 rad/s).
    kd : float or array
        Output damping, 1/s, > 0 (default 40: critically damped with kp).
    torque_limit : float, optional
        Saturate ``|u_j|`` at this value, N m (> 0); ``None`` for none.
    sample_time : float, optional
        Sample period with zero-order hold, s; ``None`` for continuous.
    """

    name = "computed-torque"

    def __init__(
        self,
        kp: float | np.ndarray = 400.0,
        kd: float | np.ndarray = 40.0,
        torque_limit: float | None = None,
        sample_time: float | None = None,
    ) -> None:
        self.kp = check_positive("kp", kp)
        self.kd = check_positive("kd", kd)
        self.torque_limit = (
            None if torque_limit is None else check_scalar("torque_limit", torque_limit)
        )
        if sample_time is not None:
            sample_time = check_scalar("sample_time", sample_time)
        self.sample_time = sample_time

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        out = {"kp": self.kp, "kd": self.kd}
        if self.torque_limit is not None:
            out["torque_limit"] = np.array(self.torque_limit)
        return out

    def structure(self) -> str:
        return super().structure() + f":sat={self.torque_limit is not None}"

    def law(self, ctx: ControlContext) -> ControlLaw:
        ref = ctx.ref
        v = -ctx.params["kp"] * ref.y - ctx.params["kd"] * ref.dy
        u = linearising_torque(ctx, ref.J, ref.bias, v)
        if "torque_limit" in ctx.params:
            lim = ctx.params["torque_limit"]
            u = ca.fmin(ca.fmax(u, -lim), lim)
        return ControlLaw(u=u, signals={"y": ref.y, "dy": ref.dy})


def decoupling(ctx: ControlContext, J: ca.SX, bias: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(A, b)`` with ``d2y/dt2 = A u + b`` under the controller's model.

    With ``ddq = A_q u + b_q`` from :meth:`ControlContext.acceleration
    <controllers.base.ControlContext.acceleration>`, ``A = J A_q`` is the
    decoupling matrix and ``b = J b_q + bias`` the drift: without a domain
    ``A = J M^-1 B``, ``b = J M^-1 (-C dq - G) + bias`` (one symbolic LDL^T
    factorisation of ``M``); in a contact domain the accelerations are the
    constrained ones, so every law built on this (computed torque, sliding
    mode, adaptive sliding mode) holds the domain's contacts.
    """
    A_q, b_q = ctx.acceleration()
    return J @ A_q, J @ b_q + bias


def linearising_torque(ctx: ControlContext, J: ca.SX, bias: ca.SX, v: ca.SX) -> ca.SX:
    """Torques that give the outputs the acceleration ``v`` under the controller's model
    (``A u + b = v``)."""
    A, b = decoupling(ctx, J, bias)
    return ca.solve(A, v - b)
