"""The restricted Poincaré map of an HZD gait on its zero dynamics.

Westervelt, Grizzle and Koditschek (IEEE TAC 2003): with ``zeta = sigma^2 /
2`` (``sigma`` the angular momentum about the stance foot just before
impact), the map is ``rho(zeta) = delta^2 zeta - V(theta-)``, stable when ``0
< delta^2 < 1`` and its fixed point ``zeta* = -V(theta-) / (1 - delta^2)`` is
positive. It needs no simulation (and no SciPy): the configurations come from
the virtual constraints, the integral from the phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._util.cache import LRUCache
from .._util.validate import integer
from ..model.bezier import bezier
from ..model.biped import BipedModel
from ..optim.gait import Gait

__all__ = ["RestrictedMap", "restricted_map"]


@dataclass(frozen=True)
class RestrictedMap:
    """The restricted Poincaré map of an HZD gait (see the module docstring).

    Attributes
    ----------
    delta2 : float
        ``delta^2``, the square of the ratio of the angular momenta about the
        stance foot just after and just before impact; the slope of the map.
    V_minus : float
        ``V(theta-) = -int_{theta+}^{theta-} I(theta) m g x_com(theta) dtheta``:
        minus the change of ``zeta = sigma^2 / 2`` over a step on the zero
        dynamics, (kg m^2/s)^2, so that ``zeta-(k+1) = delta^2 zeta-(k) -
        V_minus``.
    zeta_star : float
        The fixed point, ``zeta* = -V_minus / (1 - delta^2)``.
    zeta_gait : float
        ``sigma^2 / 2`` just before impact on the gait itself.
    stable : bool
        ``0 < delta^2 < 1`` and ``zeta* > 0``.
    """

    delta2: float
    V_minus: float
    zeta_star: float
    zeta_gait: float
    stable: bool

    def __call__(self, zeta: float) -> float:
        """``rho(zeta)``: the next pre-impact ``sigma^2 / 2``."""
        return self.delta2 * zeta - self.V_minus


#: Newton steps at most in the restricted map's configuration solve.
_ZD_NEWTON_STEPS = 30
_ZERO_DYNAMICS: LRUCache[tuple[ca.Function, ca.Function]] = LRUCache(16)


def _zero_dynamics_fns(
    model: BipedModel, phase: str, degree: int, n: int
) -> tuple[ca.Function, ca.Function]:
    """Two functions of ``(q, theta, alpha, phase_range)`` mapped over ``n`` phases: a
    Newton step on the virtual constraints ``-> (q_next, residual)``, and the zero
    dynamics there ``-> (integrand, sigma_swing, sigma_stance)`` (see
    :func:`restricted_map`)."""

    def build() -> tuple[ca.Function, ca.Function]:
        nq, nu = model.nq, model.nu
        q = ca.SX.sym("q", nq)
        theta = ca.SX.sym("theta")
        alpha = ca.SX.sym("alpha", nu, degree + 1)
        rng = ca.SX.sym("phase_range", 2)
        th = model.phase_variable(phase)(q, ca.DM.zeros(nq), model.p_nominal)[0]
        s = (th - rng[0]) / (rng[1] - rng[0])
        G = ca.vertcat(ca.DM(model.B).T @ q - bezier(alpha, s), th - theta)
        J = ca.jacobian(G, q)
        args = [q, theta, alpha, rng]
        step = ca.Function("zd_newton", args, [q - ca.solve(J, G), ca.norm_inf(G)])
        # dq/dtheta on the constraint surface: J dq/dtheta = dG/dtheta's complement.
        e_last = ca.DM.zeros(nq)
        e_last[nq - 1] = 1.0
        dq_dth = ca.solve(J, e_last)
        H = model.angular_momentum
        inertia = H(q, dq_dth, ca.DM.zeros(2))
        com = model.com(q, ca.DM.zeros(nq))[0]
        # Clockwise-positive angular momentum about the foot: dsigma/dt = m g x_com.
        integrand = inertia * model.total_mass * model.robot.g * com[0]
        swing = model.points(q=q)["swing_foot"]
        zd = ca.Function("zero_dynamics", args, [integrand, H(q, dq_dth, swing), inertia])
        return step.map(n, "serial"), zd.map(n, "serial")

    return _ZERO_DYNAMICS.get_or_build((model.hash, phase, degree, n), build)


def restricted_map(model: BipedModel, gait: Gait, n_quad: int = 400) -> RestrictedMap:
    """The restricted Poincaré map of an HZD gait on its zero dynamics.

    On the zero dynamics the configuration is a function of the phase,
    ``q = q(theta)`` (the virtual constraints and the phase's definition,
    solved by Newton's method from the gait's own configurations), the angular
    momentum about the stance foot is ``sigma = I(theta) dtheta/dt`` with
    ``I(theta) = H(q(theta), q'(theta))`` (``q'`` from the implicit function
    theorem on the constraints), and only gravity's moment about the foot
    changes it: ``dsigma/dt = m g x_com`` (clockwise positive, like the
    angles). So ``d(sigma^2/2)/dtheta = I(theta) m g x_com(theta)``,
    integrated by the trapezoidal rule on ``n_quad`` intervals; the impact maps
    ``sigma-`` to ``delta sigma-``. The whole map is one CasADi function mapped
    over the phases (built once per model, phase variable, degree and
    ``n_quad``).

    Raises
    ------
    ValueError
        Not an HZD gait, or virtual constraints with no configuration at some
        phase of the step.
    """
    if gait.bezier is None or gait.phase_range is None:
        raise ValueError("gait: the restricted map needs an HZD gait")
    n_quad = integer("n_quad", n_quad, lo=2, hi=100_000)
    nq = model.nq
    phase = gait.phase or "hip_position"
    th_p, th_m = gait.phase_range
    thetas = np.linspace(th_p, th_m, n_quad + 1)
    # Start Newton from the gait's configurations, interpolated in its phase.
    ph = model.phase_variable(phase).map(gait.q.shape[1])
    th_gait = np.asarray(ph(gait.q, np.zeros_like(gait.q), model.p_nominal)[0], float).ravel()
    order = np.argsort(th_gait, kind="stable")
    q0 = np.array([np.interp(thetas, th_gait[order], gait.q[i, order]) for i in range(nq)])
    step, zd = _zero_dynamics_fns(model, phase, gait.bezier.shape[1] - 1, n_quad + 1)
    args = (thetas[None, :], ca.DM(gait.bezier), ca.DM([th_p, th_m]))
    qs = q0
    for _ in range(_ZD_NEWTON_STEPS):
        q_next, res = (np.asarray(v, float) for v in step(qs, *args))
        if not np.all(np.isfinite(q_next)):
            break
        qs = q_next
        if res.max() < 1e-12:
            break
    res = np.asarray(step(qs, *args)[1], float).ravel()
    if not (np.all(np.isfinite(res)) and res.max() < 1e-10):
        k = int(np.argmax(np.where(np.isfinite(res), res, np.inf)))
        raise ValueError(
            f"gait: the virtual constraints have no configuration at phase {thetas[k]:.6g} "
            f"(residual {res[k]:.1e} after {_ZD_NEWTON_STEPS} Newton steps)"
        )
    integrand, sig_swing, sig_stance = (np.asarray(v, float) for v in zd(qs, *args))
    integrand = integrand.ravel()
    dth = thetas[1] - thetas[0]
    dzeta = float(np.sum((integrand[1:] + integrand[:-1]) / 2) * dth)  # zeta- - zeta+
    # delta: the impact conserves the angular momentum about the impacting
    # foot, which becomes the new stance foot, so delta = H(about the swing
    # foot) / H(about the stance foot) just before impact, on Z.
    delta2 = float(sig_swing.ravel()[-1] / sig_stance.ravel()[-1]) ** 2
    V_minus = -dzeta
    zeta_star = -V_minus / (1 - delta2) if delta2 != 1 else np.inf
    # The gait's own pre-impact zeta.
    sig = float(model.angular_momentum(gait.x_minus[:nq], gait.x_minus[nq:], np.zeros(2)))
    return RestrictedMap(
        delta2=delta2,
        V_minus=V_minus,
        zeta_star=zeta_star,
        zeta_gait=0.5 * sig**2,
        stable=bool(0 < delta2 < 1 and zeta_star > 0),
    )
