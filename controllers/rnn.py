"""A recurrent Gaussian receptive-field network that learns the uncertainty online.

The paper's compensator (eqs. 14-18, with the adaptive laws of eq. 24 as its
Lyapunov argument, eqs. 25-27, requires them; see the method page of the
docs, docs/method.md):

* inputs ``x`` (``n_in``), chosen by ``inputs``:

  - ``"state"`` (the default): the robot's state ``(q, dq)`` (``n_in = 2
    nq``), the argument of the paper's uncertainty ``delta(x(t))`` (eqs. 13,
    17-18), normalised by the reference gait's operating range, ``x_n = (x -
    mid) / half_range`` per component (``mid`` and ``half_range`` of every
    ``q_i`` and ``dq_i`` over the gait; the half-range is floored at
    :data:`MIN_HALF_RANGE` = (0.05 rad, 0.5 rad/s) so that a nearly constant
    coordinate does not blow up). Along the gait ``x_n`` stays in ``[-1,
    1]``;
  - ``"error"``: the normalised output error and its rate, ``(e / e_scale,
    de/dt / de_scale)`` (``n_in = 2 nu``), kept for comparison. Along a
    tracked gait these inputs stay near 0, every field's activation is
    nearly constant, and the network degenerates into a leaky integrator of
    ``s``: it cannot represent an uncertainty that changes with the gait's
    phase;

* receptive fields ``j = 1..n_R`` with centres ``m_ij``, widths
  ``sigma_ij`` and recurrent gains ``r_j``, fed back by the previous value of
  their own output ``psi_j`` (eq. 15 with the exponent a square, and the
  minus sign eq. 16 lacks):

      Phi_j = exp( -sum_i (x_i + r_j psi_j - m_ij)^2 / sigma_ij^2 );

* the output ``delta_hat = W' Phi`` (``n_R x nu`` weights, eq. 18 with the
  transpose): the estimate of ``+delta``, the uncertainty in the outputs'
  acceleration in the outputs' coordinates (rad/s^2), with the sign
  convention ``d2y/dt2 = A u + b + delta`` (the simulator's diagnostic
  ``delta`` signal, ``J (ddq_plant - ddq_nominal)``, in the same
  coordinates). The adaptive sliding-mode law subtracts it.

*Centres on the gait.* With state inputs the network is fitted to the
reference (:meth:`RecurrentRBF.fitted`, done by
:meth:`AdaptiveSlidingMode.bind <controllers.adaptive_smc.AdaptiveSlidingMode.bind>`
when the closed loop is built): the centres are ``n_R`` points of the gait's
state trajectory evenly spaced in time, ``t_j = j T / (n_R - 1)`` (the first
and the last are the post- and pre-impact states), in normalised
coordinates, and field ``j``'s width is ``width_factor`` times the mean
distance from its centre to its neighbours' (the state moves fastest just
after the impact, where the centres lie furthest apart: a width from the
local spacing leaves no stretch of the gait uncovered), so that neighbouring
fields overlap and every field is active on some stretch of the gait. A
grid or a Latin hypercube in the ``2 nq`` dimensions of the state would put
almost every centre far from the one-dimensional orbit the robot follows (a
grid of 3 points per axis is 3^10 = 59049 fields for the five-link walker,
of which a handful lie near the gait): the rest would never be active and
never learn. The normalisation and the centres are numbers (parameters and
initial states of the compiled loop), not structure: one compiled loop
serves every gait of the same model.

With ``ds/dt = delta - delta_hat - I_hat sat(s / Phi)`` (adaptive law and
compensator, see :mod:`controllers.adaptive_smc`) and the Lyapunov
function of eq. 26, every estimate follows the gradient of ``s' delta_hat``
(the first-order expansion of eq. 20):

    dW/dt = K_w (Phi s' - leak W)     (the corrected eq. 24: dw_l/dt = K_w s_l Phi)
    dm/dt = K_m d(s' delta_hat)/dm        (= K_m Phi_m' W s)
    dsigma/dt = K_sigma d(s' delta_hat)/dsigma
    dr/dt = K_r d(s' delta_hat)/dr.

*Signs.* The printed eq. 24 has ``dW/dt = -K_w s_l W`` and minus signs in
the laws of ``m``, ``sigma`` and ``r``; with ``delta`` entering ``ds/dt``
with a plus sign (as here) the proof (eq. 27) needs the plus signs above: a
positive ``s_l`` means the plant accelerates output ``l`` more than the
model predicts, and ``dw_l/dt = K_w s_l Phi`` raises ``delta_hat_l`` where
the active fields are.

*Where adaptation runs* is ``dead_zone``: with ``dead_zone=False`` (the
default) the network adapts everywhere (inside the boundary layer it keeps
learning the residual); with ``dead_zone=True`` (or ``"outside"``) it adapts
only outside the boundary layer, like the bound ``I_hat``; with
``dead_zone="inside"`` only inside it. Adapting everywhere tracks best, but
in the first ~50 ms after every impact ``s`` is dominated by the transient
that the impact's mismatch (the faulted plant's impact map) starts, not by
``delta``, and the network learns to cancel that repeatable transient as
well: under a leg-mass fault ``delta_hat`` then departs from ``delta`` there
(measured in the docs' method page). ``"inside"`` learns ``delta`` more
faithfully (``s`` inside the layer is ``(Phi / I_hat) (delta - delta_hat)``,
quasi-statically) but tracks worse. The estimates are kept bounded by
projection: centres in ``m_bounds``, widths in ``sigma_bounds``, ``|r_j| <=
r_max``, ``||W|| <= w_max`` (Frobenius), and by the leakage ``-leak K_w W``
(sigma-modification).

*How the defaults were chosen* (five_link, its HZD gait, 1 kHz sampled
adaptive SMC; never on the paper's scenarios A-C): on a +30 % torso-mass
fault from t = 2 s, both shins +40 % from t = 1.5 s, and nominal runs, by
the fraction of ``delta``'s variance that ``delta_hat`` explains from 3 s
after the fault (:func:`~gaitopt.sim.metrics.learning_metrics`), the
post-fault tracking error, and the return of the error to zero on a nominal
run. With ``leak`` = 1e-5, on the torso fault: ``n_fields`` 8, 12, 16
explained 0.986, 0.994, 0.995 (``width_factor`` 1.5); ``width_factor`` 1.0,
1.5, 2.0, 3.0 explained 0.994, 0.994, 0.989, 0.980 (12 fields) while the
tracking error fell from 0.8 to 0.4 mrad; ``k_w`` 3000 and 30000 explained
0.979 and 0.995 (30000 learns the post-impact transient of the shin fault
even more, explaining less of its ``delta``); fixed fields 0.993. The leak
then decided between learning and forgetting: 1e-5 left 3.7e-5 rad of
output error after eight steps of a nominal run from a perturbed start
(what the network learnt from the start's transient decays at ``k_w leak``
= 0.1 /s), 1e-4 left 8e-7 rad; with 1e-4 the torso fault's ``delta`` is
explained to 0.903 (0.974 outside the 50 ms after the impacts), the shin
fault's to 0.22 (0.96 outside them). The error-input network explained 0.42
of the torso fault's ``delta``.

The recurrent term ``phi_j(t - 1)`` of eq. 14 is the previous sample: the
state ``psi`` follows ``dpsi/dt = (Phi - psi) / delay``, which for a sampled
controller with ``delay`` equal to the sample period is exactly
``psi+ = Phi`` (one-sample delay), and a first-order lag for a
continuous-time controller.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from gaitopt._util.validate import integer, interval, number, show

from .base import check_scalar

__all__ = ["MIN_HALF_RANGE", "RecurrentRBF"]

#: Floors of the normalisation's half-ranges of ``q`` (rad) and ``dq`` (rad/s).
MIN_HALF_RANGE = (0.05, 0.5)
#: Points per field at which the gait is sampled to fit the normalisation.
_SAMPLES_PER_FIELD = 50
_INPUTS = ("state", "error")


def _box(rate: ca.SX, x: ca.SX, lo: float, hi: float) -> ca.SX:
    """Projection onto a box: no motion outwards at a bound."""
    out_hi = ca.logic_and(x >= hi, rate > 0)
    out_lo = ca.logic_and(x <= lo, rate < 0)
    return ca.if_else(ca.logic_or(out_hi, out_lo), 0, rate)


class RecurrentRBF:
    """Recurrent RBF compensator (see the module docstring).

    Parameters
    ----------
    n_fields : int
        Number of receptive fields ``n_R`` (>= 1, default 12).
    inputs : {"state", "error"}
        The network's inputs (default ``"state"``: the robot's state,
        normalised by the gait's range; ``"error"``: the output error and
        its rate, normalised by ``e_scale`` and ``de_scale``).
    width_factor : float
        State inputs: a field's initial width is this times the mean
        distance from its centre to its neighbours' (> 0, default 1.5: a
        field's activation is ``exp(-1/1.5^2)`` = 0.64 at a neighbour's
        centre). Clipped into ``sigma_bounds``.
    e_scale, de_scale : float
        Error inputs: normalisation of the output error (rad) and its rate
        (rad/s), > 0 (defaults 0.05 and 0.5).
    width : float
        Error inputs: initial widths ``sigma_ij`` (> 0, in ``sigma_bounds``,
        default 1).
    k_w, k_m, k_sigma, k_r : float
        Adaptation gains (> 0; defaults 10000, 0.5, 0.5, 0.5).
    w_max : float
        Bound of ``||W||`` (> 0, default 100).
    m_bounds, sigma_bounds : (float, float)
        Boxes of the centres and widths, in normalised inputs (defaults
        (-3, 3) and (0.2, 5)).
    r_max : float
        Bound of ``|r_j|`` (> 0, default 1).
    delay : float
        Time constant of the recurrent term, s (> 0, default 1e-3; set it to
        the controller's sample time for an exact one-sample delay).
    leak : float
        Leakage of the weights (sigma-modification), >= 0 (default 1e-4: the
        weights decay at ``k_w leak`` = 1 /s when ``s`` is zero, which
        forgets what a transient taught; see "How the defaults were
        chosen" in the module docstring).
    dead_zone : bool or {"outside", "inside"}
        Where the network adapts: everywhere (default False), only outside
        the sliding-mode law's boundary layer (True or ``"outside"``), or
        only inside it (``"inside"``); bounded by the projections in every
        case.
    adapt_fields : bool
        Adapt the centres, widths and recurrent gains too (default True, as
        in the paper); False adapts the weights only.

    Notes
    -----
    A state-input network must be fitted to the reference gait before it
    runs (:meth:`fitted`); a closed loop does it when it is built (through
    :meth:`Controller.bind <controllers.base.Controller.bind>`), so a
    network given to :func:`~gaitopt.simulate` needs no explicit fitting.
    """

    def __init__(
        self,
        n_fields: int = 12,
        inputs: str = "state",
        width_factor: float = 1.5,
        e_scale: float = 0.05,
        de_scale: float = 0.5,
        width: float = 1.0,
        k_w: float = 10000.0,
        k_m: float = 0.5,
        k_sigma: float = 0.5,
        k_r: float = 0.5,
        w_max: float = 100.0,
        m_bounds: tuple[float, float] = (-3.0, 3.0),
        sigma_bounds: tuple[float, float] = (0.2, 5.0),
        r_max: float = 1.0,
        delay: float = 1e-3,
        leak: float = 1e-4,
        dead_zone: bool | str = False,
        adapt_fields: bool = True,
    ) -> None:
        self.n_fields = integer("n_fields", n_fields, lo=1)
        if not isinstance(inputs, str) or inputs not in _INPUTS:
            raise ValueError(f"inputs: must be one of {_INPUTS}, got {show(inputs)}")
        self.inputs = inputs
        self.width_factor = number("width_factor", width_factor, lo=0.0, lo_open=True)
        self.e_scale = check_scalar("e_scale", e_scale)
        self.de_scale = check_scalar("de_scale", de_scale)
        self.width = number("width", width, lo=0.0, lo_open=True)
        self.k_w = check_scalar("k_w", k_w)
        self.k_m = check_scalar("k_m", k_m)
        self.k_sigma = check_scalar("k_sigma", k_sigma)
        self.k_r = check_scalar("k_r", k_r)
        self.w_max = check_scalar("w_max", w_max)
        self.m_bounds = interval("m_bounds", m_bounds, allow_inf=False)
        slo, shi = interval("sigma_bounds", sigma_bounds, allow_inf=False)
        if not 0 < slo:
            raise ValueError(
                f"sigma_bounds: need 0 < low < high (widths > 0), got {show(sigma_bounds)}"
            )
        if not slo <= self.width <= shi:
            raise ValueError(f"width: must lie in sigma_bounds {sigma_bounds}, got {width}")
        self.sigma_bounds = (slo, shi)
        self.r_max = check_scalar("r_max", r_max)
        self.delay = check_scalar("delay", delay)
        self.leak = check_scalar("leak", leak, allow_zero=True)
        if isinstance(dead_zone, (bool, np.bool_)):
            where = "outside" if dead_zone else "everywhere"
        elif isinstance(dead_zone, str) and dead_zone in ("outside", "inside"):
            where = dead_zone
        else:
            raise ValueError(
                f"dead_zone: must be False, True, 'outside' or 'inside', got {show(dead_zone)}"
            )
        #: Where the network adapts: "everywhere", "outside" or "inside" the layer.
        self.adapt_where = where
        if not isinstance(adapt_fields, (bool, np.bool_)):
            raise ValueError(f"adapt_fields: must be a bool, got {show(adapt_fields)}")
        self.dead_zone: bool | str = dead_zone if isinstance(dead_zone, str) else bool(dead_zone)
        self.adapt_fields = bool(adapt_fields)
        # Set by fitted() (state inputs): normalisation, centres, widths.
        self.mid: np.ndarray | None = None
        self.half_range: np.ndarray | None = None
        self.centres: np.ndarray | None = None
        self.widths: np.ndarray | None = None

    # ------------------------------------------------------------- fitting
    @property
    def is_fitted(self) -> bool:
        """Whether the network is ready to run: error inputs, or fitted to a gait."""
        return self.inputs == "error" or self.centres is not None

    @staticmethod
    def normalisation(model: Any, gait: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(mid, half_range)`` of the gait's states ``(q, dq)`` (``2 nq`` each).

        The gait is sampled densely in time; the half-ranges are floored at
        :data:`MIN_HALF_RANGE` (q, then dq).
        """
        nq = int(model.nq)
        X = RecurrentRBF._gait_states(gait, 400)
        if X.shape[0] != 2 * nq:
            raise ValueError(f"gait: states have {X.shape[0]} rows, the model has 2 nq = {2 * nq}")
        lo, hi = X.min(axis=1), X.max(axis=1)
        floor = np.concatenate([np.full(nq, MIN_HALF_RANGE[0]), np.full(nq, MIN_HALF_RANGE[1])])
        return 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), floor)

    @staticmethod
    def _gait_states(gait: Any, n: int) -> np.ndarray:
        T = float(gait.duration)
        return np.asarray(gait.state(np.linspace(0.0, T, n)), float)

    def normalise(self, x: np.ndarray) -> np.ndarray:
        """Normalised state inputs ``(x - mid) / half_range`` (states in columns)."""
        if self.mid is None or self.half_range is None:
            raise ValueError("RecurrentRBF: not fitted to a gait (use fitted(model, gait))")
        x = np.asarray(x, float)
        if x.ndim == 1:
            return (x - self.mid) / self.half_range
        return (x - self.mid[:, None]) / self.half_range[:, None]

    def fitted(self, model: Any, gait: Any) -> RecurrentRBF:
        """A copy fitted to ``gait`` (state inputs; error inputs: an unchanged copy).

        Normalisation by the gait's range (:meth:`normalisation`), centres at
        ``n_fields`` points of the gait evenly spaced in time, ``t_j = j T /
        (n_R - 1)`` (one field: ``T / 2``), field ``j``'s widths
        ``width_factor`` times the mean distance from its centre to its
        neighbours' (normalised; clipped into ``sigma_bounds``, the centres
        into ``m_bounds``).
        """
        out = copy.copy(self)
        if self.inputs == "error":
            return out
        mid, half = self.normalisation(model, gait)
        nR = self.n_fields
        T = float(gait.duration)
        tc = np.linspace(0.0, T, nR) if nR > 1 else np.array([0.5 * T])
        C = (np.asarray(gait.state(tc), float) - mid[:, None]) / half[:, None]
        C = np.clip(C, *self.m_bounds)
        if nR > 1:
            gaps = np.linalg.norm(np.diff(C, axis=1), axis=0)
            # Each field: the mean distance to its neighbour(s) along the gait.
            spacing = np.r_[gaps[0], 0.5 * (gaps[:-1] + gaps[1:]), gaps[-1]]
        else:
            # One field: as wide as the gait's normalised extent.
            spacing = np.array([np.sqrt(C.shape[0])])
        w = np.clip(self.width_factor * spacing, *self.sigma_bounds)
        out.mid, out.half_range = mid, half
        out.centres = C
        out.widths = np.tile(w[None, :], (C.shape[0], 1))
        return out

    def activations(self, x: np.ndarray) -> np.ndarray:
        """The fields' initial activations ``Phi`` (``n_R`` rows) at states ``x``
        (``2 nq`` rows, one state per column), with the fitted centres and
        widths and no recurrent term."""
        if self.centres is None or self.widths is None:
            raise ValueError("RecurrentRBF: not fitted to a gait (use fitted(model, gait))")
        xn = self.normalise(np.atleast_2d(np.asarray(x, float).T).T)
        a = (xn[:, None, :] - self.centres[:, :, None]) / self.widths[:, :, None]
        return np.exp(-(a**2).sum(axis=0))

    # ---------------------------------------------------------------- sizes
    def n_inputs(self, model: Any) -> int:
        """``2 nq`` (state inputs) or ``2 nu`` (error inputs)."""
        return 2 * int(model.nq) if self.inputs == "state" else 2 * int(model.nu)

    def sizes(self, model: Any) -> dict[str, int]:
        """Sizes of the state blocks ``m``, ``sigma``, ``r``, ``W``, ``psi``."""
        n_in, nR, nu = self.n_inputs(model), self.n_fields, int(model.nu)
        return {"m": n_in * nR, "sigma": n_in * nR, "r": nR, "W": nR * nu, "psi": nR}

    def state_size(self, model: Any) -> int:
        return sum(self.sizes(model).values())

    def initial_state(self, model: Any) -> np.ndarray:
        n_in, nR, nu = self.n_inputs(model), self.n_fields, int(model.nu)
        if self.inputs == "state":
            if self.centres is None or self.widths is None:
                raise ValueError(
                    "RecurrentRBF(inputs='state'): not fitted to a gait; use "
                    "fitted(model, gait), or run it through a closed loop (which binds it)"
                )
            if self.centres.shape != (n_in, nR):
                raise ValueError(
                    f"RecurrentRBF: fitted centres have shape {self.centres.shape}, "
                    f"this model needs {(n_in, nR)}"
                )
            m, sigma = self.centres, self.widths
        else:
            lo, hi = self.m_bounds
            spread = np.linspace(-1.0, 1.0, nR) if nR > 1 else np.zeros(1)
            spread = np.clip(spread, lo, hi)
            m = np.tile(spread[None, :], (n_in, 1))  # along the diagonal of the inputs
            sigma = np.full((n_in, nR), self.width)
        r = np.zeros(nR)
        W = np.zeros((nR, nu))
        psi = np.zeros(nR)
        return np.concatenate(
            [m.ravel(order="F"), sigma.ravel(order="F"), r, W.ravel(order="F"), psi]
        )

    def parameters(self) -> dict[str, np.ndarray]:
        out = {
            "rnn_gains": np.array([self.k_w, self.k_m, self.k_sigma, self.k_r, self.leak]),
            "rnn_bounds": np.array([*self.m_bounds, *self.sigma_bounds, self.r_max, self.w_max]),
            "rnn_scales": np.array([self.e_scale, self.de_scale, self.delay]),
        }
        if self.inputs == "state":
            # Empty until fitted (a closed loop binds the network first).
            out["rnn_mid"] = np.zeros(0) if self.mid is None else np.asarray(self.mid, float)
            out["rnn_half_range"] = (
                np.zeros(0) if self.half_range is None else np.asarray(self.half_range, float)
            )
        return out

    def structure(self) -> str:
        return f"rnn:{self.inputs}:{self.n_fields}:{self.adapt_fields}:{self.adapt_where}"

    # ------------------------------------------------------------ symbolic
    def _unpack(self, z: ca.SX, n_in: int, nu: int) -> dict[str, ca.SX]:
        out = {}
        k = 0
        nR = self.n_fields
        shapes = {"m": (n_in, nR), "sigma": (n_in, nR), "r": (nR, 1), "W": (nR, nu), "psi": (nR, 1)}
        sizes = {name: shape[0] * shape[1] for name, shape in shapes.items()}
        for name, n in sizes.items():
            out[name] = ca.reshape(z[k : k + n], *shapes[name])
            k += n
        return out

    @staticmethod
    def fields(x: ca.SX, m: ca.SX, sigma: ca.SX, r: ca.SX, psi: ca.SX) -> ca.SX:
        """``Phi_j = exp(-sum_i (x_i + r_j psi_j - m_ij)^2 / sigma_ij^2)``."""
        nR = m.shape[1]
        phis = []
        for j in range(nR):
            arg = (x + r[j] * psi[j] - m[:, j]) / sigma[:, j]
            phis.append(ca.exp(-ca.sumsqr(arg)))
        return ca.vertcat(*phis)

    @staticmethod
    def gradients(
        x: ca.SX, m: ca.SX, sigma: ca.SX, r: ca.SX, psi: ca.SX, W: ca.SX, s: ca.SX
    ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
        """``(Phi, delta_hat, d/dm, d/dsigma, d/dr)`` of ``s' delta_hat``, in closed form.

        With ``a_ij = (x_i + r_j psi_j - m_ij) / sigma_ij``, ``b_ij = a_ij /
        sigma_ij`` and ``c_j = (W s)_j Phi_j``: ``d/dm_ij = 2 c_j b_ij``,
        ``d/dsigma_ij = 2 c_j a_ij b_ij`` and ``d/dr_j = -2 c_j psi_j sum_i
        b_ij`` (a third of the operations of automatic differentiation; the
        tests compare the two). The derivatives are column-major vectors.
        """
        nR = m.shape[1]
        phis, gm, gs, gr = [], [], [], []
        for j in range(nR):
            a = (x + r[j] * psi[j] - m[:, j]) / sigma[:, j]
            phis.append(ca.exp(-ca.sumsqr(a)))
        phi = ca.vertcat(*phis)
        delta_hat = W.T @ phi
        c = (W @ s) * phi
        for j in range(nR):
            a = (x + r[j] * psi[j] - m[:, j]) / sigma[:, j]
            b = a / sigma[:, j]
            two_c = 2 * c[j]
            gm.append(two_c * b)
            gs.append(two_c * a * b)
            gr.append(-two_c * psi[j] * ca.sum1(b))
        return phi, delta_hat, ca.vertcat(*gm), ca.vertcat(*gs), ca.vertcat(*gr)

    def network_inputs(
        self, e: ca.SX, de: ca.SX, params: Mapping[str, Any], state: ca.SX | None
    ) -> ca.SX:
        """The normalised inputs ``x``: of the state ``(q, dq)`` or of the error."""
        scales = params["rnn_scales"]
        if self.inputs == "error":
            return ca.vertcat(e / scales[0], de / scales[1])
        if state is None:
            raise ValueError("RecurrentRBF(inputs='state'): the law must pass the state")
        mid, half = params["rnn_mid"], params["rnn_half_range"]
        if mid.numel() != state.numel():
            raise ValueError(
                "RecurrentRBF(inputs='state'): not fitted to a gait; use fitted(model, gait), "
                "or run it through a closed loop (which binds it)"
            )
        return (state - mid) / half

    def evaluate(
        self,
        e: ca.SX,
        de: ca.SX,
        s: ca.SX,
        z: ca.SX,
        gate: ca.SX,
        params: Mapping[str, Any],
        state: ca.SX | None = None,
    ) -> tuple[ca.SX, ca.SX, dict[str, ca.SX]]:
        """``(delta_hat, dz, signals)`` for the error ``e``, its rate, the sliding
        variable ``s`` and (state inputs) the robot's state ``(q, dq)``;
        ``gate`` (0 or 1) switches the adaptation (the dead zone)."""
        nu = e.numel()
        gains, bounds, scales = params["rnn_gains"], params["rnn_bounds"], params["rnn_scales"]
        k_w, k_m, k_s, k_r, leak = (gains[i] for i in range(5))
        m_lo, m_hi, s_lo, s_hi, r_max, w_max = (bounds[i] for i in range(6))
        delay = scales[2]
        x = self.network_inputs(e, de, params, state)
        cur = self._unpack(z, x.numel(), nu)
        phi, delta_hat, g_m, g_s, g_r = self.gradients(
            x, cur["m"], cur["sigma"], cur["r"], cur["psi"], cur["W"], s
        )
        # Weights: K_w Phi s' with leakage, projected onto ||W|| <= w_max.
        dW = k_w * (phi @ s.T - leak * cur["W"])
        W = cur["W"]
        norm2 = ca.sumsqr(W)
        outward = ca.sum1(ca.sum2(W * dW))
        shrink = ca.if_else(ca.logic_and(norm2 >= w_max**2, outward > 0), outward / norm2, 0)
        dW = (dW - shrink * W) * gate
        if self.adapt_fields:
            dm = _box(k_m * g_m * gate, ca.vec(cur["m"]), m_lo, m_hi)
            dsig = _box(k_s * g_s * gate, ca.vec(cur["sigma"]), s_lo, s_hi)
            dr = _box(k_r * g_r * gate, ca.vec(cur["r"]), -r_max, r_max)
        else:
            dm = ca.SX.zeros(cur["m"].numel())
            dsig = ca.SX.zeros(cur["sigma"].numel())
            dr = ca.SX.zeros(cur["r"].numel())
        dpsi = (phi - cur["psi"]) / delay
        dz = ca.vertcat(dm, dsig, dr, ca.vec(dW), dpsi)
        return delta_hat, dz, {"delta_hat": delta_hat, "phi": phi}
