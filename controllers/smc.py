"""Sliding-mode control with a boundary layer (the paper's eq. 9).

In the output space of the reference (``e = y``, the actuated outputs' error;
for a point-foot biped the outputs of its virtual constraints), the sliding
variable is::

    s = de/dt + alpha e  (+ alpha_i int e dt, the paper's eq. 7 with n = 2),

and the law makes ``ds/dt = -rho sat(s / Phi)`` for the nominal model::

    d2e/dt2 = A u + b   (A = J M^-1 B, the decoupling matrix, in place of the
                         paper's g(x); b = J M^-1 (-C dq - G) + bias, its -f)
    u = A^-1 [ -b - alpha de/dt - alpha_i e - rho sat(s / Phi) ].

With an uncertainty ``delta`` in the output acceleration (``d2e/dt2 = A u + b
+ delta``, the sign convention of the whole package: ``delta`` enters with a
plus sign and is what the simulator records as the diagnostic ``delta``),
``ds/dt = delta - rho sat(s / Phi)`` and ``V_s = s's / 2`` (eq. 12) decreases
outside the boundary layer when ``||delta|| < rho`` (eq. 13, printed as
``-||s|| (beta - delta)``, read as ``-||s|| (rho - ||delta||)``). ``sat`` is
applied per output.

*Signs (eq. 9).* The paper prints ``u = g^-1 [-f + x_d^(n) + alpha' E + rho
sgn(s)]``, which gives ``x^(n) = x_d^(n) + alpha' E + rho sgn(s) + delta``
(eq. 11). Its conclusion, ``ds/dt = -rho sgn(s) - delta``, holds only for an
error taken as desired minus actual (``x_d - x``), although the paper defines
``Delta q = q - q_d``. gaitopt's error is actual minus desired (``e = y =
h(q) - h_d``) with ``s = de/dt + alpha e``; with the printed plus signs it
would give ``ds/dt = +rho sgn(s) + 2 alpha de/dt + delta`` and push ``s``
away from zero (no ``rho > 0`` makes ``V_s`` decrease). So the feedback
terms carry a minus sign (``-alpha de/dt - rho sat(s / Phi)``), necessarily,
and ``delta`` enters ``ds/dt`` with a plus sign (the paper's ``-delta`` is
the same quantity in its opposite error convention).

*Boundary layer and the sampled loop's stability limit.* The paper's run
uses ``rho = 1`` (its "error bound") and ``Phi = 0.01``; the default here
keeps ``rho = 1`` but widens the layer to ``Phi = 0.05``. Inside the layer
the law is a linear feedback, ``ds/dt = -(rho / Phi) s + delta``, of gain
``K = rho / Phi`` (``I_hat / Phi`` for the adaptive law). A sampled
controller (period ``T_s``, zero-order hold) turns it into the discrete loop
``s_{k+1} = (1 - T_s K) s_k``, stable only for ``|1 - T_s K| < 1``, that is
``K < 2 / T_s`` (2000 1/s at 1 kHz); beyond it ``s`` chatters at the
layer's edge with growing amplitude. A sampled :class:`SlidingMode`
therefore requires ``max(rho) / phi < 2 / sample_time`` (a ``ValueError``
at construction names ``rho`` and ``phi``). A continuous-time law has the
similar limit of the integrator (RK4: about ``2.8 / h``), which depends on
the simulator's step and is not checked here.

*The joint-space law (a fully actuated contact domain).* The paper writes
eq. 9 for a fully actuated system ``x'' = f + g u`` with ``x`` the joint
angles. On ``seven_link``'s flat foot (the contacts ``st_heel`` and
``st_toe``: the stance foot's angle is fixed) the six other angles are free,
``x = S q``, and six torques drive them. With the context's ``domain`` set to
that domain and the outputs ``y = S (q - q_d)`` of
:func:`controllers.joint_space.joint_space` (``J = S``, ``bias = -x_d''``),
the decoupling is ``A = S A_q = g`` and ``b = S b_q - x_d'' = f - x_d''``,
where ``ddq = A_q u + b_q`` are the domain's constrained accelerations
(:meth:`ControlContext.acceleration
<controllers.base.ControlContext.acceleration>`), so this law is literally::

    u = g^-1 [ -f + x_d'' - alpha (x' - x_d') - rho sat(s / Phi) ],
    s = (x' - x_d') + alpha (x - x_d),

the paper's ``E = Delta q = q - q_d`` restricted to the free coordinates,
with the signs read as above. On point feet (no domain) the same code is the
output-space reading, ``A = J M^-1 B``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .base import ControlContext, ControlLaw, Controller, check_positive, check_scalar
from .computed_torque import decoupling

__all__ = ["SlidingMode", "sat"]


def sat(x: ca.SX) -> ca.SX:
    """Saturation to [-1, 1] (the boundary layer's ``sat``)."""
    return ca.fmin(ca.fmax(x, -1), 1)


class SlidingMode(Controller):
    """Sliding-mode control with a boundary layer (see the module docstring).

    Parameters
    ----------
    alpha : float or array
        Sliding-surface slope, 1/s, > 0 (default 20).
    rho : float or array
        Switching gain: the bound of the output-acceleration uncertainty,
        rad/s^2, > 0 (default 1, as in the paper).
    phi : float
        Boundary-layer thickness, rad/s, > 0 (default 0.05; the paper's run
        uses 0.01, see the module docstring).
    alpha_i : float or array
        Integral term of eq. 7, 1/s^2, >= 0 (default 0: none).
    torque_limit : float, optional
        Saturate ``|u_j|`` at this value, N m.
    sample_time : float, optional
        Sample period with zero-order hold, s. Requires ``max(rho) / phi <
        2 / sample_time`` (the sampled loop's stability limit, see the module
        docstring).
    """

    name = "smc"

    def __init__(
        self,
        alpha: float | np.ndarray = 20.0,
        rho: float | np.ndarray = 1.0,
        phi: float = 0.05,
        alpha_i: float | np.ndarray = 0.0,
        torque_limit: float | None = None,
        sample_time: float | None = None,
    ) -> None:
        self.alpha = check_positive("alpha", alpha)
        self.rho = check_positive("rho", rho)
        self.phi = check_positive("phi", phi)
        if self.phi.size != 1:
            raise ValueError(f"phi: must be a scalar, got shape {self.phi.shape}")
        self.alpha_i = check_positive("alpha_i", alpha_i, allow_zero=True)
        self.torque_limit = (
            None if torque_limit is None else check_scalar("torque_limit", torque_limit)
        )
        if sample_time is not None:
            sample_time = check_scalar("sample_time", sample_time)
        self.sample_time = sample_time
        if self._checks_rho:
            self.check_layer_gain("rho", float(np.max(self.rho)))

    #: Whether ``rho`` is the switching gain (the adaptive law checks its bound).
    _checks_rho = True

    def check_layer_gain(self, field: str, gain: float) -> None:
        """Raise ``ValueError`` unless ``gain / phi < 2 / sample_time`` (sampled laws).

        ``gain / phi`` is the boundary layer's linear feedback gain ``K``;
        the sampled loop ``s_{k+1} = (1 - T_s K) s_k`` is stable only for
        ``K < 2 / T_s``. Continuous-time laws are not checked.
        """
        if self.sample_time is None:
            return
        phi = float(self.phi)
        k = gain / phi
        limit = 2.0 / self.sample_time
        if not k < limit:
            raise ValueError(
                f"{field}, phi: the boundary layer's feedback gain {field}/phi = {gain:g}/{phi:g}"
                f" = {k:g} 1/s must be < 2/sample_time = {limit:g} 1/s (the sampled loop "
                f"s_k+1 = (1 - T_s K) s_k is unstable beyond); lower {field} to below "
                f"{limit * phi:g} or widen phi"
            )

    @property
    def integral(self) -> bool:
        return bool(np.any(self.alpha_i > 0))

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        out = {"alpha": self.alpha, "rho": self.rho, "phi": self.phi, "alpha_i": self.alpha_i}
        if self.torque_limit is not None:
            out["torque_limit"] = np.array(self.torque_limit)
        return out

    def structure(self) -> str:
        return super().structure() + f":int={self.integral}:sat={self.torque_limit is not None}"

    def _nu(self, model: object) -> int:
        return int(model.nu)  # type: ignore[attr-defined]

    def state_size(self, model: object) -> int:
        """The integral of the output error (``nu`` states) when ``alpha_i > 0``."""
        return self._nu(model) if self.integral else 0

    def sliding(self, ctx: ControlContext) -> tuple[ca.SX, ca.SX]:
        """``(s, e_int_rate)``: the sliding variable and the integral state's rate."""
        p = ctx.params
        e, de = ctx.ref.y, ctx.ref.dy
        s = de + p["alpha"] * e
        if self.integral:
            s = s + p["alpha_i"] * ctx.z[: self._nu(ctx.model)]
        return s, e

    def equivalent(self, ctx: ControlContext, robust: ca.SX) -> ca.SX:
        """``A^-1 [-b - alpha de - alpha_i e - robust]`` (the torque for ``ds/dt = -robust``)."""
        p = ctx.params
        ref = ctx.ref
        A, b = decoupling(ctx, ref.J, ref.bias)
        v = -p["alpha"] * ref.dy - robust
        if self.integral:
            v = v - p["alpha_i"] * ref.y
        u = ca.solve(A, v - b)
        if "torque_limit" in p:
            u = ca.fmin(ca.fmax(u, -p["torque_limit"]), p["torque_limit"])
        return u

    def law(self, ctx: ControlContext) -> ControlLaw:
        s, e = self.sliding(ctx)
        robust = ctx.params["rho"] * sat(s / ctx.params["phi"])
        u = self.equivalent(ctx, robust)
        dz = e if self.integral else None
        return ControlLaw(u=u, dz=dz, signals={"y": ctx.ref.y, "dy": ctx.ref.dy, "s": s})
