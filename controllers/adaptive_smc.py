"""Adaptive sliding-mode control (the paper's eqs. 23-24), with an optional compensator.

The law of :class:`~gaitopt.controllers.smc.SlidingMode` with the switching gain
replaced by an adaptive estimate ``I_hat`` of the uncertainty bound, and,
with a compensator (the paper's full method: a
:class:`~gaitopt.controllers.rnn.RecurrentRBF`), the estimated uncertainty
``delta_hat`` subtracted::

    u = A^-1 [ -b - alpha de/dt - delta_hat - I_hat sat(s / Phi) ],
    dI_hat/dt = K_I ||s||          outside the boundary layer (||s||_inf > Phi),
              - sigma K_I (I_hat - I_0),                        (sigma-modification)

projected onto ``[0, I_max]``, so that, with ``d2e/dt2 = A u + b + delta``,

    ds/dt = delta - delta_hat - I_hat sat(s / Phi).

*Signs (eqs. 23-24).* The paper prints eq. 23 with ``+alpha' E`` and ``+I_hat
sgn(s)``, and ``ds/dt = -I_hat sgn(s) - (delta - delta_hat)`` after it: the
signs of an error taken as desired minus actual. With gaitopt's ``e = h(q) -
h_d`` and ``s = de/dt + alpha e`` the feedback terms must carry a minus sign
(as for eq. 9, see :mod:`controllers.smc`), ``delta`` enters ``ds/dt`` with
a plus sign, and ``delta_hat`` estimates ``+delta`` in the outputs'
coordinates (rad/s^2, the simulator's diagnostic ``delta`` signal). The
adaptive laws of eq. 24 then need plus signs (``dI_hat/dt = +K_I ||s||``,
``dw_l/dt = +K_w s_l Phi``, see :mod:`controllers.rnn`) for the Lyapunov
function of eq. 26 to decrease.

*Departures.* The paper's pure integrator ``dI/dt = K ||s||`` drifts upward
forever with a boundary layer, since ``s`` never reaches zero; the dead zone
(``dead_zone``) stops the adaptation inside the layer (where the boundary
layer's accuracy is reached anyway), and the sigma-modification (``sigma``)
and the projection onto ``[0, I_max]`` keep the estimate bounded under
persistent disturbances. The compensator has its own ``dead_zone`` (default
False: it adapts everywhere; inside the layer it keeps learning the residual
uncertainty, which is what lowers the error below the boundary layer's), and
its own projections.

*Stability limit.* Inside the boundary layer the law is the linear feedback
``ds/dt = -(I_hat / Phi) s + ...``; a sampled controller (period ``T_s``)
makes it ``s_{k+1} = (1 - T_s I_hat / Phi) s_k``, stable only for ``I_hat /
Phi < 2 / T_s``. Since the projection lets ``I_hat`` reach ``I_max``, a
sampled controller requires ``bound_max / phi < 2 / sample_time`` (a
``ValueError`` at construction names ``bound_max`` and ``phi``); the default
``bound_max`` = 90 with ``phi`` = 0.05 gives 1800 1/s, below the 2000 1/s of
1 kHz.

*The joint-space law.* In a fully actuated contact domain (``seven_link``'s
flat foot), with the context's ``domain`` set and the outputs ``y = S (q -
q_d)`` of :func:`controllers.joint_space.joint_space`, ``A = g`` and ``b = f
- x_d''`` of the free coordinates' ``x'' = f + g u`` (see
:mod:`controllers.smc`), and the law is eq. 23 literally::

    u = g^-1 [ -f + x_d'' - alpha (x' - x_d') - delta_hat - I_hat sat(s / Phi) ],

with the signs read as above. On point feet it is the output-space reading.
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np

from gaitopt._util.validate import show

from .base import ControlContext, ControlLaw, check_scalar
from .rnn import RecurrentRBF
from .smc import SlidingMode, sat

__all__ = ["AdaptiveSlidingMode"]


class AdaptiveSlidingMode(SlidingMode):
    """Adaptive sliding-mode control (see the module docstring).

    Parameters
    ----------
    alpha : float or array
        Sliding-surface slope, 1/s, > 0 (default 20).
    phi : float
        Boundary-layer thickness, > 0 (default 0.05; see
        :mod:`gaitopt.controllers.smc`).
    k_bound : float
        ``K_I``, the bound's adaptation gain, > 0 (default 1000: the bound
        must catch up with a sudden disturbance within a few tens of
        milliseconds, before the walker's light torso deviates).
    bound0 : float
        Initial bound ``I_0``, rad/s^2, >= 0 (default 1, the paper's).
    bound_max : float
        Projection bound ``I_max``, rad/s^2, > ``bound0`` (default 90). A
        sampled controller requires ``bound_max / phi < 2 / sample_time``
        (see the module docstring).
    sigma : float
        sigma-modification, >= 0 (default 1e-4: a leak of ``K_I sigma`` =
        0.1 /s, a 10 s time constant). Without it the bound ratchets up:
        every impact resets the outputs and sends ``s`` out of the layer for
        a moment, and the dead zone only stops the growth inside the layer
        (under the +30 % mass fault it climbed 36 -> 54 over 60 s, heading for
        ``I_max``). Sensor noise does the same more often: with encoder-level
        noise (2e-4 rad, 2e-3 rad/s) and a leak of 0.01 /s the bound climbed
        from 21 to the ceiling in 85 s and the walker fell; with 0.1 /s it
        stays between 7 and 9 over 90 s. The boundary layer must also be
        thicker than the noise floor of ``s``: with 5 times that noise the RMS
        of ``s`` (0.066) exceeds ``Phi = 0.05``, the dead zone never engages
        and the bound reaches its ceiling within a second, whatever the leak.
    dead_zone : bool
        Stop adapting inside the boundary layer (default True).
    compensator : RecurrentRBF, optional
        Learns ``delta_hat`` online (the paper's full method). A state-input
        network is fitted to the reference when the closed loop is built
        (:meth:`bind`), unless it was fitted already.
    alpha_i, torque_limit, sample_time
        As for :class:`~controllers.smc.SlidingMode`.
    """

    name = "adaptive-smc"
    _checks_rho = False  # rho is unused; bound_max is checked instead

    def __init__(
        self,
        alpha: float | np.ndarray = 20.0,
        phi: float = 0.05,
        k_bound: float = 1000.0,
        bound0: float = 1.0,
        bound_max: float = 90.0,
        sigma: float = 1e-4,
        dead_zone: bool = True,
        compensator: RecurrentRBF | None = None,
        alpha_i: float | np.ndarray = 0.0,
        torque_limit: float | None = None,
        sample_time: float | None = None,
    ) -> None:
        super().__init__(
            alpha=alpha,
            rho=1.0,
            phi=phi,
            alpha_i=alpha_i,
            torque_limit=torque_limit,
            sample_time=sample_time,
        )
        self.k_bound = check_scalar("k_bound", k_bound)
        self.bound0 = check_scalar("bound0", bound0, allow_zero=True)
        self.bound_max = check_scalar("bound_max", bound_max)
        if self.bound_max <= self.bound0:
            raise ValueError(f"bound_max: must be > bound0 = {self.bound0}, got {bound_max}")
        self.check_layer_gain("bound_max", self.bound_max)
        self.sigma = check_scalar("sigma", sigma, allow_zero=True)
        if not isinstance(dead_zone, (bool, np.bool_)):
            raise ValueError(f"dead_zone: must be a bool, got {show(dead_zone)}")
        self.dead_zone = bool(dead_zone)
        if compensator is not None and not isinstance(compensator, RecurrentRBF):
            raise ValueError(f"compensator: expected a RecurrentRBF, got {show(compensator)}")
        self.compensator = compensator
        if compensator is not None:
            self.name = "adaptive-smc+rnn"

    def bind(self, model: object, reference: object) -> AdaptiveSlidingMode:
        """A copy whose compensator is fitted to ``reference``'s gait
        (:meth:`RecurrentRBF.fitted <controllers.rnn.RecurrentRBF.fitted>`);
        ``self`` when there is nothing to fit (no compensator, error inputs,
        a compensator fitted already, or no reference)."""
        comp = self.compensator
        if comp is None or comp.is_fitted or reference is None:
            return self
        out = copy.copy(self)
        out.compensator = comp.fitted(model, reference.gait)  # type: ignore[attr-defined]
        return out

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        out = super().parameters
        out.pop("rho")
        out["bound"] = np.array(
            [self.k_bound, self.bound0, self.bound_max, self.sigma, float(self.dead_zone)]
        )
        if self.compensator is not None:
            out.update(self.compensator.parameters())
        return out

    def structure(self) -> str:
        comp = "none" if self.compensator is None else self.compensator.structure()
        return super().structure() + f":dz={self.dead_zone}:{comp}"

    def state_size(self, model: object) -> int:
        n = 1 + super().state_size(model)
        if self.compensator is not None:
            n += self.compensator.state_size(model)
        return n

    def initial_state(self, model: object) -> np.ndarray:
        parts = [np.array([self.bound0]), np.zeros(super().state_size(model))]
        if self.compensator is not None:
            parts.append(self.compensator.initial_state(model))
        return np.concatenate(parts)

    def law(self, ctx: ControlContext) -> ControlLaw:
        p = ctx.params
        nu = self._nu(ctx.model)
        n_int = super().state_size(ctx.model)
        bound = ctx.z[0]
        e, de = ctx.ref.y, ctx.ref.dy
        s = de + p["alpha"] * e
        if n_int:
            s = s + p["alpha_i"] * ctx.z[1 : 1 + n_int]
        k_b, b0, b_max, sig, use_dz = (p["bound"][i] for i in range(5))
        outside = ca.mmax(ca.fabs(s)) > p["phi"]
        gate = ca.if_else(ca.logic_or(outside, use_dz < 0.5), 1, 0)
        dbound = k_b * (gate * ca.norm_2(s) - sig * (bound - b0))
        dbound = ca.if_else(
            ca.logic_or(
                ca.logic_and(bound >= b_max, dbound > 0), ca.logic_and(bound <= 0, dbound < 0)
            ),
            0,
            dbound,
        )
        signals = {"y": e, "dy": de, "s": s, "bound": bound}
        dz = [dbound]
        if n_int:
            dz.append(e)
        delta_hat = ca.SX.zeros(nu)
        if self.compensator is not None:
            zc = ctx.z[1 + n_int :]
            where = self.compensator.adapt_where
            if where == "outside":
                cgate = ca.if_else(outside, 1, 0)
            elif where == "inside":
                cgate = ca.if_else(outside, 0, 1)
            else:
                cgate = ca.SX(1)
            delta_hat, dzc, extra = self.compensator.evaluate(e, de, s, zc, cgate, p, ctx.x)
            dz.append(dzc)
            signals.update(extra)
        robust = bound * sat(s / p["phi"]) + delta_hat
        u = self.equivalent(ctx, robust)
        return ControlLaw(u=u, dz=ca.vertcat(*dz), signals=signals)
