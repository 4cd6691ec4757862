"""Joint-space PD control of the actuated joints around the reference."""

from __future__ import annotations

import numpy as np

from gaitopt._util.validate import show

from .base import ControlContext, ControlLaw, Controller, check_positive, check_scalar

__all__ = ["PD"]


class PD(Controller):
    """``u = u_ff - Kp y - Kd dy`` on the actuated outputs.

    Parameters
    ----------
    kp : float or array
        Proportional gain(s), N m/rad, > 0 (default 300).
    kd : float or array
        Derivative gain(s), N m s/rad, > 0 (default 30).
    feedforward : bool
        Add the reference's feedforward torque (the gait's torques by the
        time since the impact, for either kind of reference). Default True.
    sample_time : float, optional
        Sample period with zero-order hold, s (> 0); ``None`` for continuous.
    """

    name = "pd"

    def __init__(
        self,
        kp: float | np.ndarray = 300.0,
        kd: float | np.ndarray = 30.0,
        feedforward: bool = True,
        sample_time: float | None = None,
    ) -> None:
        self.kp = check_positive("kp", kp)
        self.kd = check_positive("kd", kd)
        if not isinstance(feedforward, (bool, np.bool_)):
            raise ValueError(
                f"feedforward: must be true or false (a bool), got {show(feedforward)}"
            )
        self.feedforward = bool(feedforward)
        if sample_time is not None:
            sample_time = check_scalar("sample_time", sample_time)
        self.sample_time = sample_time

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        return {"kp": self.kp, "kd": self.kd, "ff": np.array(float(self.feedforward))}

    def law(self, ctx: ControlContext) -> ControlLaw:
        ref = ctx.ref
        kp, kd = ctx.params["kp"], ctx.params["kd"]
        u = ctx.params["ff"] * ref.u_ff - kp * ref.y - kd * ref.dy
        return ControlLaw(u=u, signals={"y": ref.y, "dy": ref.dy})
