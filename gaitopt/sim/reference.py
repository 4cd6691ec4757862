"""References for tracking controllers, built from an optimised gait.

Two kinds, both expressed as the tracking error of the actuated outputs
(``nu`` relative joint angles, ``y = B^T q - y_d``) with its derivatives, for
the control laws of :mod:`controllers`:

:class:`TimeReference`
    ``y_d(tau)``: the gait's actuated angles as a function of the time since
    the last impact (the phase resets at every impact, so each step replays
    the gait). Between knots the reference is the cubic Hermite polynomial
    through the knots' angles and rates (the collocation interpolant for
    Hermite-Simpson), the feedforward torque the quadratic through the gait's
    torques at each interval's start, middle and end. After the nominal
    duration the reference continues along its final tangent.
:class:`PhaseReference`
    ``y_d = b(s(q))``: the HZD virtual constraints, Bezier polynomials in the
    normalised phase ``s = (theta(q) - theta+) / (theta- - theta+)``; the
    phase variable is the gait's (:class:`~gaitopt.spec.HZD`). Its
    feedforward torque is the gait's, by time since the impact.

The numbers (polynomial tables, Bezier coefficients) are inputs of the
compiled closed loop, so one compiled loop serves every gait of the same
structure.

Numbers that change at impacts
------------------------------
A reference may change its numbers at every impact: :func:`~gaitopt.sim.simulate`
calls :meth:`Reference.at_impact` after each impact (when
:attr:`Reference.switching` is true) with the number of the step that begins,
the impact time and the post-impact state. It returns ``None`` (keep the
numbers) or new arrays for some or all of :attr:`Reference.data`, each of
the same shape: they replace the inputs of the compiled loop from that step
on, and the loop is not rebuilt (the structure, :meth:`Reference.structure`,
depends on the shapes only). The batched runner
(:func:`~gaitopt.sim.rollouts`) refuses such references.
:class:`gaitopt.library.LibraryReference` (gait transitions from a gait
library) is one.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .._util.validate import WrongType
from ..controllers.base import ReferenceOutputs
from ..model.bezier import bezier, bezier_derivative
from ..optim.gait import Gait

__all__ = ["PhaseReference", "Reference", "TimeReference", "reference_from_gait"]


class Reference:
    """Common interface (see the module docstring)."""

    kind: str = ""
    gait: Gait
    #: Inputs of the compiled loop: name to numeric array (at the start of a run).
    data: dict[str, np.ndarray]
    #: Whether :meth:`at_impact` may change the numbers (see the module docstring).
    switching: bool = False

    def at_impact(self, step: int, t: float, x_plus: np.ndarray) -> dict[str, np.ndarray] | None:
        """The numbers of the step that begins after an impact (see the module docstring).

        Parameters
        ----------
        step : int
            The step that begins (1 after the first impact; the run starts
            with step 0 and :attr:`data`).
        t : float
            The impact time, s.
        x_plus : (2 nq,) array
            The post-impact state (model labelling).

        Returns
        -------
        dict or None
            New arrays by name (a subset of :attr:`data`'s keys, the same
            shapes), or None to keep the current numbers. This default
            keeps them.
        """
        return None

    @property
    def duration(self) -> float:
        return float(self.gait.duration)

    @property
    def x0(self) -> np.ndarray:
        """The gait's post-impact state (a natural initial state)."""
        return np.asarray(self.gait.x_plus, float)

    @property
    def n_stage(self) -> int:
        """Size of the per-evaluation data the MX wrapper looks up (time-based)."""
        return 0

    def lookup(self, data: dict[str, ca.MX], tau: ca.MX) -> ca.MX:
        """Per-evaluation data at time-since-impact ``tau`` (MX)."""
        return ca.MX(0, 1)

    def outputs(
        self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        """The symbolic tracking error and its derivatives."""
        raise NotImplementedError

    def structure(self) -> str:
        """What the reference's code depends on besides its numbers."""
        return f"{self.kind}:" + ",".join(f"{k}{v.shape}" for k, v in self.data.items())


class TimeReference(Reference):
    """Time-based reference with a phase reset at each impact."""

    kind = "time"

    def __init__(self, model: Any, gait: Gait) -> None:
        _check(model, gait)
        self.gait = gait
        nq = gait.q.shape[0]
        nu = gait.u.shape[0]
        N = gait.intervals
        T = float(gait.duration)
        dt = T / N
        tk = np.arange(N + 1) * dt
        X = gait.state(tk)
        B = model.B  # actuated relative angles: B^T q
        y = B.T @ X[:nq]
        m = B.T @ X[nq:]
        d_y = y[:, 1:] - y[:, :-1]
        a = y[:, :-1]
        b = m[:, :-1]
        c = (3 * d_y / dt - 2 * m[:, :-1] - m[:, 1:]) / dt
        d = (m[:, :-1] + m[:, 1:] - 2 * d_y / dt) / dt**2
        # Feedforward: quadratic through the torques at 0, dt/2 and dt.
        if nu:
            u0 = gait.input(tk[:-1])
            um = gait.input(tk[:-1] + dt / 2)
            u1 = gait.input(tk[1:])
            e = u0
            f = (4 * um - 3 * u0 - u1) / dt
            g = (2 * u1 + 2 * u0 - 4 * um) / dt**2
        else:
            e = f = g = np.zeros((0, N))
        self.nu = nu
        self.data = {
            "table": np.vstack([a, b, c, d, e, f, g]),
            "timing": np.array([dt, T, float(N)]),
        }

    @property
    def n_stage(self) -> int:
        return 7 * self.nu + 2

    def lookup(self, data: dict[str, ca.MX], tau: ca.MX) -> ca.MX:
        table = data["table"]
        ncoef = 7 * self.nu
        dt, T, N = data["timing"][0], data["timing"][1], data["timing"][2]
        tau_c = ca.fmin(ca.fmax(tau, 0), T)
        k = ca.fmin(ca.floor(tau_c / dt), N - 1)
        sigma = tau_c - k * dt
        extra = ca.fmax(tau - T, 0)
        flat = ca.vec(table)
        idx = k * ncoef + ca.DM(np.arange(ncoef))
        return ca.vertcat(flat[idx], sigma, extra)

    def outputs(
        self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        nu = self.nu
        co = [stage[i * nu : (i + 1) * nu] for i in range(7)]
        a, b, c, d, e, f, g = co
        s = stage[7 * nu]
        extra = stage[7 * nu + 1]
        yd = a + b * s + c * s**2 + d * s**3
        vd = b + 2 * c * s + 3 * d * s**2
        ad = 2 * c + 6 * d * s
        H0 = ca.DM(model.B).T
        beyond = extra > 0
        yd = yd + vd * extra
        ad = ca.if_else(beyond, ca.DM.zeros(nu), ad)
        return ReferenceOutputs(
            y=H0 @ q - yd,
            dy=H0 @ dq - vd,
            J=H0,
            bias=-ad,
            u_ff=e + f * s + g * s**2,
        )


class PhaseReference(Reference):
    """HZD reference: Bezier virtual constraints in the gait's phase variable."""

    kind = "phase"

    def __init__(self, model: Any, gait: Gait) -> None:
        _check(model, gait)
        if gait.bezier is None or gait.phase_range is None:
            raise ValueError(
                "gait: a phase-based reference needs an HZD gait (Bezier coefficients)"
            )
        self.gait = gait
        self.nu = gait.bezier.shape[0]
        self.degree = gait.bezier.shape[1] - 1
        self.phase = gait.phase or "hip_position"
        # The feedforward torque: the gait's, by time since the impact.
        self._time = TimeReference(model, gait)
        self.data = {
            "alpha": np.asarray(gait.bezier, float).ravel(order="F"),
            "phase_range": np.asarray(gait.phase_range, float),
            **self._time.data,
        }

    @property
    def n_stage(self) -> int:
        return self._time.n_stage

    def lookup(self, data: dict[str, ca.MX], tau: ca.MX) -> ca.MX:
        return self._time.lookup(data, tau)

    def theta(self, model: Any, q: ca.SX) -> ca.SX:
        """The phase variable (the model's, nominal parameters, the robot's slope)."""
        theta, _ = model.phase_variable(self.phase)(q, ca.DM.zeros(model.nq), model.p_nominal)
        return theta

    def outputs(
        self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        # Differentiate the scalar phase (cheap), then the Bezier polynomials
        # by the chain rule: with s(q), ds = g dq, and the curvature term
        # dq' H dq, d2y/dt2 = H0 ddq - b'(s) (g ddq + dq' H dq) - b''(s) ds^2.
        qs, dqs = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nq)
        r_s = ca.SX.sym("range", 2)
        span = r_s[1] - r_s[0]
        s = (self.theta(model, qs) - r_s[0]) / span
        g = ca.gradient(s, qs)
        sdot = ca.dot(g, dqs)
        curv = ca.jtimes(sdot, qs, dqs)
        phase = ca.Function("phase_terms", [qs, dqs, r_s], [s, g, sdot, curv])
        s, g, sdot, curv = phase(q, dq, data["phase_range"])
        alpha = ca.reshape(data["alpha"], self.nu, self.degree + 1)
        b0 = bezier(alpha, s)
        b1 = bezier_derivative(alpha, s, 1)
        b2 = bezier_derivative(alpha, s, 2)
        H0 = ca.DM(model.B).T
        return ReferenceOutputs(
            y=H0 @ q - b0,
            dy=H0 @ dq - b1 * sdot,
            J=H0 - b1 @ g.T,
            bias=-b1 * curv - b2 * sdot**2,
            u_ff=self._time.outputs(model, q, dq, stage, data).u_ff,
        )


def reference_from_gait(model: Any, gait: Gait, kind: str = "auto") -> Reference:
    """A reference for ``gait``: ``"time"``, ``"phase"`` (HZD gaits), or ``"auto"``
    (phase-based for HZD gaits, time-based otherwise)."""
    if kind == "auto":
        kind = "phase" if gait.bezier is not None else "time"
    if kind == "time":
        return TimeReference(model, gait)
    if kind == "phase":
        return PhaseReference(model, gait)
    raise ValueError(f"kind: must be 'auto', 'time' or 'phase', got {kind!r}")


def _check(model: Any, gait: Gait) -> None:
    if not isinstance(gait, Gait):
        raise WrongType(f"gait: expected a Gait, got {type(gait).__name__}")
    if gait.model_hash != model.hash:
        raise ValueError(
            f"gait: optimised for model {gait.model_hash} of robot "
            f"{getattr(gait.robot, 'name', '?')!r}, not for this model ({model.hash}) of "
            f"robot {model.robot.name!r}"
        )
