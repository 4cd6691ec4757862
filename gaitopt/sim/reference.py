"""References for tracking controllers, built from an optimised gait.

The kinds below, each expressed as the tracking error of the actuated outputs
(``nu`` relative joint angles, ``y = B^T q - y_d``) with its derivatives, for
the control laws of :mod:`controllers`:

:class:`TimeReference`
    ``y_d(tau)``: the gait's actuated angles as a function of the time since
    the last impact (the phase resets at every impact, so each step replays
    the gait). Between knots the reference is the cubic Hermite polynomial
    through the knots' angles and rates (the collocation interpolant for
    Hermite-Simpson), the feedforward torque the quadratic through the gait's
    torques at each interval's start, middle and end. After the nominal
    duration the reference continues along its final tangent. For a gait of
    several contact domains (``gait.domains``) the step starts where the
    relabelling enters (:func:`step_domains`; :attr:`Reference.x0` is the
    state there), and the knots are the domains' own mesh knots in the
    step's order, each interval inside one domain; in a domain that ends in an
    impact the reference stays in the domain's intervals: past its end (the
    last domain's: the step's) its last interval's polynomials continue, so
    that what it asks for stays smooth while the robot has not struck yet.
:class:`PhaseReference`
    ``y_d = b(s(q))``: the HZD virtual constraints, Bezier polynomials in the
    normalised phase ``s = (theta(q) - theta+) / (theta- - theta+)``; the
    phase variable is the gait's (:class:`~gaitopt.spec.HZD`). Its
    feedforward torque is the gait's, by time since the impact.
:class:`PostureReference`
    ``q_d`` constant: a posture to hold (standing on a flat foot), with a
    constant feedforward torque.

Outputs in a contact domain
---------------------------
With a hybrid gait of several contact domains (``simulate(...,
hybrid=...)``) the closed loop builds one law per domain and asks the
reference for its outputs there (:meth:`Reference.domain_outputs`). With
``outputs="actuated"`` (the default) they are the actuated outputs above in
every domain. With ``outputs="joint"`` (:class:`TimeReference`,
:class:`PostureReference`) a *fully actuated* domain (as many torques as
free coordinates, :func:`controllers.joint_space.joint_space`: on
``seven_link``'s flat foot ``st_heel``, ``st_toe`` the six angles other than
the stance foot's) gets the joint-space outputs ``y = S (q - q_d)``, ``J =
S``, ``bias = -S ddq_d``, with which :class:`~controllers.smc.SlidingMode`
and :class:`~controllers.adaptive_smc.AdaptiveSlidingMode` are the paper's
joint-space laws literally; an under-actuated domain (a foot on its toe or
heel alone: seven angles, six torques) and the point-foot loop keep the
actuated outputs ``y = B^T (q - q_d)``. Both have ``nu`` rows, so the
controller's states carry over a switch between the two.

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

from .._util.validate import WrongType, show
from ..controllers.base import ReferenceOutputs
from ..model.bezier import bezier, bezier_derivative
from ..optim.gait import Gait

__all__ = [
    "OUTPUTS",
    "PhaseReference",
    "PostureReference",
    "Reference",
    "TimeReference",
    "reference_from_gait",
]

#: The kinds of outputs a reference gives in a contact domain (see the module docstring).
OUTPUTS = ("actuated", "joint")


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

    def domain_phase(self, name: str) -> float | None:
        """The phase (s from the step's start) at which the reference's step enters the
        contact domain ``name``, or None (no such domain, or a reference without
        domains: this default). At a planned switch into ``name`` that does not
        relabel the legs, :func:`~gaitopt.sim.simulate` sets the phase to it, so
        that the reference is on the same side of the reset as the robot."""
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

    def lookup(
        self,
        data: dict[str, ca.MX],
        tau: ca.MX,
        domain: str | None = None,
        step: tuple[ca.MX, ca.MX] | None = None,
    ) -> ca.MX:
        """Per-evaluation data at time-since-impact ``tau`` (MX), in the contact
        domain named ``domain`` (None: outside a hybrid gait's modes), as a stage of
        the RK4 step ``step`` (``(tau0, h)``, see :meth:`TimeReference.lookup`)."""
        return ca.MX(0, 1)

    def outputs(
        self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        """The symbolic tracking error and its derivatives."""
        raise NotImplementedError

    def domain_outputs(
        self, model: Any, domain: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        """The symbolic tracking error in a contact domain (a
        :class:`~gaitopt.model.contact.ContactDomain`; see the module docstring).

        The closed loop of a hybrid gait of several domains calls this for each
        domain's law; this default gives :meth:`outputs`, the actuated outputs, in
        every domain. The result must have the same number of outputs in every
        domain (the controller's states carry over the switches).
        """
        return self.outputs(model, q, dq, stage, data)

    def structure(self) -> str:
        """What the reference's code depends on besides its numbers."""
        return f"{self.kind}:" + ",".join(f"{k}{v.shape}" for k, v in self.data.items())


def _outputs_kind(outputs: Any) -> str:
    if not isinstance(outputs, str) or outputs not in OUTPUTS:
        raise ValueError(
            f"outputs: must be one of {', '.join(map(repr, OUTPUTS))}, got {outputs!r}"
        )
    return outputs


#: The joint-space outputs of each fully actuated domain (None: not fully actuated),
#: by the model's hash and the domain's contacts.
_JOINT_SPACES: dict[tuple[str, tuple[str, ...]], Any] = {}


def joint_space_of(model: Any, domain: Any) -> Any:
    """The :class:`~controllers.joint_space.JointSpace` of ``domain`` (a
    ContactDomain), or None when the domain is not fully actuated (or has no
    free coordinates to select); cached."""
    from ..controllers.joint_space import joint_space

    key = (str(model.hash), tuple(domain.contacts))
    if key not in _JOINT_SPACES:
        try:
            _JOINT_SPACES[key] = joint_space(model, domain)
        except ValueError:
            _JOINT_SPACES[key] = None
    return _JOINT_SPACES[key]


class TimeReference(Reference):
    """Time-based reference with a phase reset at each impact.

    Parameters
    ----------
    model : BipedModel
    gait : Gait
    outputs : {"actuated", "joint"}
        The outputs in a contact domain (see the module docstring): the actuated
        outputs everywhere (default), or the joint-space outputs ``y = S (q -
        q_d)`` in a fully actuated domain (the table then interpolates every
        angle of the gait).
    """

    kind = "time"

    def __init__(self, model: Any, gait: Gait, outputs: str = "actuated") -> None:
        _check(model, gait)
        self.outputs_kind = _outputs_kind(outputs)
        self.gait = gait
        nq = gait.q.shape[0]
        nu = gait.u.shape[0]
        N = gait.intervals
        T = float(gait.duration)
        dt = T / N
        #: A gait of several domains: the knots are its domains' (non-uniform), the
        #: step from the relabelling (see :func:`step_samples`).
        self.knotted = bool(getattr(gait, "domains", ()))
        if self.knotted:
            knots, X0, X1, U0, Um, U1, self._x0, starts = step_samples(gait)
            h = np.diff(knots)
        else:
            h = np.full(N, dt)
            tk = np.arange(N + 1) * dt
            X = gait.state(tk)
            X0, X1 = X[:, :-1], X[:, 1:]
            if nu:
                U0, Um, U1 = gait.input(tk[:-1]), gait.input(tk[:-1] + dt / 2), gait.input(tk[1:])
        # Actuated relative angles B^T q, or (joint outputs) every angle.
        B = model.B if self.outputs_kind == "actuated" else np.eye(nq)
        self.ny = B.shape[1]
        y0, y1 = B.T @ X0[:nq], B.T @ X1[:nq]
        m0, m1 = B.T @ X0[nq:], B.T @ X1[nq:]
        d_y = y1 - y0
        a = y0
        b = m0
        c = (3 * d_y / h - 2 * m0 - m1) / h
        d = (m0 + m1 - 2 * d_y / h) / h**2
        # Feedforward: quadratic through the torques at 0, dt/2 and dt.
        if nu:
            e = U0
            f = (4 * Um - 3 * U0 - U1) / h
            g = (2 * U1 + 2 * U0 - 4 * Um) / h**2
        else:
            e = f = g = np.zeros((0, N))
        self.nu = nu
        self.data = {
            "table": np.vstack([a, b, c, d, e, f, g]),
            "timing": np.array([dt, T, float(N)]),
        }
        #: Where the step enters each of its domains, s from its start (a gait of
        #: several domains: :func:`step_samples`' knots at the domains' starts).
        self._domain_starts: dict[str, float] = {}
        #: A domain's column of ``data["windows"]`` (a gait of several domains).
        self._windows: dict[str, int] = {}
        if self.knotted:
            self.data["knots"] = knots
            self.data["windows"] = self._domain_windows(gait, knots)
            self._domain_starts = starts
            for j, i in enumerate(step_domains(gait)):
                self._windows.setdefault(gait.domains[i].name, j)

    @staticmethod
    def _domain_windows(gait: Gait, knots: np.ndarray) -> np.ndarray:
        """Per domain of the step (:func:`step_domains`'s order): the phase (s) where
        the reference's window in the domain ends, and the index of the last interval
        it uses there; ``(2, n)``. A domain that ends in an impact ends its window at
        its own end (past it the robot has not struck yet, and the next domain's knots
        are the motion after the impact: their rates jumped); any other (a release:
        the motion is continuous, and the next domain's torques lift the contact off)
        has the whole step."""
        T, last = float(knots[-1]), knots.size - 2
        assert gait.hybrid is not None  # a gait of several domains
        out = np.empty((2, len(gait.domains)))
        end, k = 0.0, -1
        for j, i in enumerate(step_domains(gait)):
            end += float(gait.domains[i].duration)
            k += int(gait.domains[i].intervals)
            impact = gait.hybrid.resets[i].kind == "impact"
            out[:, j] = (end, k) if impact else (T, last)
        return out

    @property
    def n_stage(self) -> int:
        return 4 * self.ny + 3 * self.nu + 2

    def domain_phase(self, name: str) -> float | None:
        """The step's time at the start of its domain ``name`` (the knot where that
        domain's mesh begins), or None (no domain of that name, or a point-foot gait)."""
        return self._domain_starts.get(name)

    def structure(self) -> str:
        out = super().structure()
        return out if self.outputs_kind == "actuated" else out + ":joint"

    @property
    def x0(self) -> np.ndarray:
        """The gait's post-impact state; of a gait of several domains, the state after
        the relabelling (the step's start)."""
        if self.knotted:
            return self._x0.copy()
        return np.asarray(self.gait.x_plus, float)

    def lookup(
        self,
        data: dict[str, ca.MX],
        tau: ca.MX,
        domain: str | None = None,
        step: tuple[ca.MX, ca.MX] | None = None,
    ) -> ca.MX:
        """The stage data at ``tau``; in the contact domain ``domain`` (a gait of
        several domains) the reference stays in that domain's intervals (see
        :meth:`_domain_windows`): past the window (for the step's last domain, past
        the step's end), its last interval's polynomials continue, so the angles,
        rates, accelerations and torques it asks for stay smooth until the robot
        leaves the domain. With ``step``, ``(tau0, h)``: the
        RK4 step from the phase ``tau0`` of length ``h`` whose stage this is (a gait
        of several domains), the interval is the one of the step's middle (the
        stages of a step that ends on a knot use the interval it ends: the
        acceleration and torque jump there), of a zero-length step the one that
        ends at ``tau0`` (the state's diagnostics before a switch on a knot)."""
        table = data["table"]
        ncoef = 4 * self.ny + 3 * self.nu
        dt, T, N = data["timing"][0], data["timing"][1], data["timing"][2]
        window = self._windows.get(domain) if self.knotted and domain is not None else None
        windowed = window is not None
        # In a domain's window the polynomials continue past the step's end too.
        tau_c = ca.fmax(tau, 0) if windowed else ca.fmin(ca.fmax(tau, 0), T)
        if self.knotted:
            knots = data["knots"]
            inner = knots[1 : knots.shape[0] - 1]
            if step is None:
                k = ca.sum1(ca.le(inner, tau_c))
            else:
                tau0, h = step
                middle = ca.fmin(ca.fmax(tau0 + h / 2, 0), T)
                k = ca.if_else(h > 0, ca.sum1(ca.le(inner, middle)), ca.sum1(ca.lt(inner, tau0)))
            if window is not None:
                k = ca.fmin(k, data["windows"][1, window])
            sigma = tau_c - knots[k]
        else:
            k = ca.fmin(ca.floor(tau_c / dt), N - 1)
            sigma = tau_c - k * dt
        extra = ca.MX(0) if windowed else ca.fmax(tau - T, 0)
        flat = ca.vec(table)
        idx = k * ncoef + ca.DM(np.arange(ncoef))
        return ca.vertcat(flat[idx], sigma, extra)

    def _desired(self, stage: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """``(y_d, dy_d, ddy_d, u_ff)`` at the stage data (``y_d``: the actuated
        angles, or with joint outputs every angle)."""
        nu, ny = self.nu, self.ny
        a, b, c, d = (stage[i * ny : (i + 1) * ny] for i in range(4))
        e, f, g = (stage[4 * ny + i * nu : 4 * ny + (i + 1) * nu] for i in range(3))
        s = stage[4 * ny + 3 * nu]
        extra = stage[4 * ny + 3 * nu + 1]
        yd = a + b * s + c * s**2 + d * s**3
        vd = b + 2 * c * s + 3 * d * s**2
        ad = 2 * c + 6 * d * s
        beyond = extra > 0
        yd = yd + vd * extra
        ad = ca.if_else(beyond, ca.DM.zeros(ny), ad)
        return yd, vd, ad, e + f * s + g * s**2

    def outputs(
        self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        yd, vd, ad, u_ff = self._desired(stage)
        H0 = ca.DM(model.B).T
        if self.outputs_kind == "joint":
            # The table holds every angle: the actuated outputs are B^T (q - q_d).
            yd, vd, ad = H0 @ yd, H0 @ vd, H0 @ ad
        return ReferenceOutputs(
            y=H0 @ q - yd,
            dy=H0 @ dq - vd,
            J=H0,
            bias=-ad,
            u_ff=u_ff,
        )

    def domain_outputs(
        self, model: Any, domain: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        """The joint-space outputs ``y = S (q - q_d)`` in a fully actuated domain with
        ``outputs="joint"``; else the actuated outputs (see the module docstring)."""
        js = None if self.outputs_kind == "actuated" else joint_space_of(model, domain)
        if js is None:
            return self.outputs(model, q, dq, stage, data)
        qd, vd, ad, u_ff = self._desired(stage)
        return js.outputs(q, dq, qd, vd, ad, u_ff)


def step_domains(gait: Gait) -> list[int]:
    """The domains of a gait of several domains in the order a step walks them: from
    the one its (last) relabelling reset enters, round the cycle."""
    n = len(gait.domains)
    hybrid = getattr(gait, "hybrid", None)
    resets = [] if hybrid is None else list(hybrid.resets)
    relabel = [i for i, r in enumerate(resets) if r.relabel]
    first = (relabel[-1] + 1) % n if relabel else 0
    return [(first + i) % n for i in range(n)]


def step_start_state(gait: Gait) -> np.ndarray:
    """The state at the start of a gait's step: a gait of several domains, the first
    state of the domain its relabelling enters (:func:`step_domains`); else its
    post-impact state."""
    if not getattr(gait, "domains", ()) or step_domains(gait)[0] == 0:
        return np.asarray(gait.x_plus, float)  # the first domain's state after the last reset
    first = gait.domains[step_domains(gait)[0]]
    return np.asarray(gait.state(np.array([first.start]))[:, 0], float)


def step_samples(
    gait: Gait,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    dict[str, float],
]:
    """A gait of several domains sampled at its domains' mesh knots, the step from the
    relabelling (:func:`step_domains`): the knot times from the step's start (s), the
    states at each interval's start and end (an interval in one domain: the end state
    before a reset, the next interval's start after it), the torques at each
    interval's start, middle and end, the step's first state, and the time at which
    the step enters each of its domains (s from its start, by name: the knot where
    the domain's mesh begins; a domain visited twice, its first visit)."""
    from ..optim.schemes import make_scheme

    scheme = make_scheme(gait.scheme, gait.degree)
    pts, ctl = gait.domain_slices()
    knots = [0.0]
    X0, X1, U0, Um, U1 = [], [], [], [], []
    starts: dict[str, float] = {}
    t = 0.0
    for i in step_domains(gait):
        dom = gait.domains[i]
        starts.setdefault(dom.name, t)
        Xi, Ui = gait.x[:, pts[i]], gait.u[:, ctl[i]]
        Fi = np.vstack([gait.dq[:, pts[i]], gait.ddq[:, pts[i]]])
        Ni, Ti = int(dom.intervals), float(dom.duration)
        s = np.arange(Ni + 1) / Ni

        def at(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return scheme.interpolate(v, Xi, Ui, Fi, Ni, Ti)  # noqa: B023

        X, U = at(s)
        _, Ui_m = at((s[:-1] + s[1:]) / 2)
        X0.append(X[:, :-1])
        X1.append(X[:, 1:])
        U0.append(U[:, :-1])
        Um.append(Ui_m)
        U1.append(U[:, 1:])
        knots.extend(t + s[1:] * Ti)
        t += Ti
    return (
        np.array(knots),
        np.hstack(X0),
        np.hstack(X1),
        np.hstack(U0),
        np.hstack(Um),
        np.hstack(U1),
        step_start_state(gait),
        starts,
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

    def lookup(
        self,
        data: dict[str, ca.MX],
        tau: ca.MX,
        domain: str | None = None,
        step: tuple[ca.MX, ca.MX] | None = None,
    ) -> ca.MX:
        return self._time.lookup(data, tau, domain, step)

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


class PostureReference(Reference):
    """A posture to hold: ``q_d`` constant, ``dq_d = ddq_d = 0``.

    The actuated outputs are ``y = B^T (q - q_d)``; with ``outputs="joint"`` a
    fully actuated contact domain has the joint-space outputs ``y = S (q -
    q_d)`` (see the module docstring). The numbers (``q_d``, ``u_ff``) are
    inputs of the compiled loop. A posture has no gait: :attr:`x0` is the
    posture at rest, and the controllers that fit numbers to a gait (the
    recurrent compensator) cannot use it.

    Parameters
    ----------
    model : BipedModel
    q_d : array, (nq,)
        The posture, rad (absolute angles).
    u_ff : array, (nu,), optional
        A constant feedforward torque, N m (zeros by default).
    outputs : {"actuated", "joint"}
        The outputs in a contact domain (default ``"joint"``).
    """

    kind = "posture"

    def __init__(self, model: Any, q_d: Any, u_ff: Any = None, outputs: str = "joint") -> None:
        self.outputs_kind = _outputs_kind(outputs)
        nq, nu = int(model.nq), int(model.nu)
        qd = _finite_vector("q_d", q_d, nq, "the model's angles")
        ff = np.zeros(nu) if u_ff is None else _finite_vector("u_ff", u_ff, nu, "its torques")
        self.nq, self.nu = nq, nu
        self.data = {"posture": qd, "u_ff": ff}

    @property
    def duration(self) -> float:
        """A posture lasts: ``inf``."""
        return float("inf")

    @property
    def x0(self) -> np.ndarray:
        """The posture at rest."""
        return np.r_[self.data["posture"], np.zeros(self.nq)]

    def structure(self) -> str:
        return super().structure() + f":{self.outputs_kind}"

    def outputs(
        self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        H0 = ca.DM(model.B).T
        return ReferenceOutputs(
            y=H0 @ (q - data["posture"]),
            dy=H0 @ dq,
            J=H0,
            bias=ca.SX.zeros(self.nu),
            u_ff=data["u_ff"],
        )

    def domain_outputs(
        self, model: Any, domain: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]
    ) -> ReferenceOutputs:
        """``y = S (q - q_d)`` in a fully actuated domain with ``outputs="joint"``;
        else the actuated outputs."""
        js = None if self.outputs_kind == "actuated" else joint_space_of(model, domain)
        if js is None:
            return self.outputs(model, q, dq, stage, data)
        zero = ca.SX.zeros(self.nq)
        return js.outputs(q, dq, data["posture"], zero, zero, data["u_ff"])


def _finite_vector(name: str, value: Any, n: int, what: str) -> np.ndarray:
    a = np.asarray(value) if isinstance(value, (list, tuple, np.ndarray)) else np.asarray(None)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected {n} numbers ({what}), got {show(value)}")
    a = a.astype(float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers ({what}), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: every entry must be finite, got {a.tolist()}")
    return a


def reference_from_gait(
    model: Any, gait: Gait, kind: str = "auto", outputs: str = "actuated"
) -> Reference:
    """A reference for ``gait``: ``"time"``, ``"phase"`` (HZD gaits), or ``"auto"``
    (phase-based for HZD gaits, time-based otherwise); ``outputs`` (time-based
    only): the outputs in a contact domain, see the module docstring."""
    if kind == "auto":
        kind = "phase" if gait.bezier is not None else "time"
    _outputs_kind(outputs)
    if kind == "time":
        return TimeReference(model, gait, outputs)
    if outputs != "actuated":
        raise ValueError(
            f"outputs: {outputs!r} needs a time-based reference (kind='time'); a "
            "phase-based reference has the actuated outputs only"
        )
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
