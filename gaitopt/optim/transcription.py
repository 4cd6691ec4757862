"""The gait NLP: decision-variable layout, constraint blocks, and the CasADi problem.

One NLP serves every gait problem with the same *structure*: the robot's
topology, the scheme, the number of intervals, the Bezier degree and phase,
and the cost. Everything numeric (the robot's masses and lengths, the slope,
step length, speed, duration, bounds, the friction coefficient) enters as an
NLP parameter or as a bound, so compiled NLP functions are generated once
per structure and reused for every speed, slope, torque limit or parameter
sweep.

The dynamics are *implicit*: the accelerations at the control points are
decision variables and the equations of motion ``M(q) a + C(q, dq) dq + G(q)
= B u`` are constraints, as is the impact (``M_e (dq_e+ - dq_e-) = E^T F``,
``E dq_e+ = 0``). No constraint contains the inverse of an inertia matrix,
so exact Hessians stay small. The NLP is assembled from mapped blocks with
block-wise derivatives (:mod:`gaitopt.sparse_nlp`).

Decision variables ``w`` (column-major blocks):

==========  ==================================================================
``X``       states at the state variables' points (``nx x n_xvars``: the
            knots for Hermite-Simpson, every point otherwise)
``U``       torques at the control points, ``nu x n_controls`` (for the cost of
            transport, followed by ``nu`` slacks ``S >= max(0, u * dphi)``, the
            actuators' positive power)
``A``       accelerations at the control points, ``nq x n_controls``
``T``       step duration (fixed durations have equal bounds)
``c``       running cost integral at the knots (``c_0 = 0``), ``1 x (N + 1)``
``s``       step length (distance of the swing foot along the ground)
``impact``  extended post-impact velocities ``dq_e+`` (before relabelling)
            and the ground impulse ``F``, ``nq + 4``
``alpha``   (HZD) Bezier coefficients, ``nu x (M + 1)``
``theta``   (HZD) phase at the start and end of the step
==========  ==================================================================

Constraint blocks ``g`` (in order):

==============  ==============================================================
``intervals``   per interval: collocation defects and ``c_k+1 - c_k - cost_k``
``start``       (Radau) the first point's state constraints
``points``      per control point at a state variable: equations of motion,
                swing-foot height, joint angles, (HZD) outputs ``y`` and
                phase rate, normal force, friction cone (two faces), (cost of
                transport) ``S - u * dphi >= 0``
``midpoints``   (Hermite-Simpson) the same at the interval midpoints, and
                the midpoint state (for the angle and rate bounds)
``impact``      impact equations, then periodicity ``x_0 = (R q_N, R dq+)``
``terminal``    ``s`` is the step length, speed ``s / T``, swing-foot height
                rate at impact, lift-off velocity of the trailing foot,
                impulse normal component and friction cone
``hzd``         (HZD) phase at the start and the end, output rates at start
                (trapezoidal, Radau), and ``delta_zero^2 = (sigma(x_0) /
                sigma(x_N))^2`` (``sigma`` the angular momentum about the
                stance foot) below ``HZD.max_delta2``
==============  ==============================================================

Which points each point block covers, and an interval's stencil, are the
scheme's index maps (:mod:`gaitopt.optim.schemes`). The bounds are declared
once, next to the layout: every variable block is a :class:`Variable` and
every constraint block a sequence of named :class:`Rows`, each with its lower
and upper bound as a number or a function of the spec and the model
(:class:`BoundContext`); :meth:`Layout.bounds` evaluates them and the
symbolic blocks stack their rows by name in the declared order (the terminal
rows: :data:`TERMINAL`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..model.bezier import bezier, bezier_derivative
from ..model.biped import BipedModel
from .schemes import Scheme
from .sparse_nlp import Block, SparseNLP
from .spec import GaitSpec

__all__ = [
    "CYCLE",
    "RESET_TERMINAL",
    "TERMINAL",
    "TERMINAL_ROWS",
    "BoundContext",
    "DomainMesh",
    "Layout",
    "Rows",
    "Transcription",
    "Variable",
    "make_layout",
    "structure_hash",
    "structure_key",
]

#: Version of the NLP layout; part of the cache key of compiled NLPs.
NLP_FORMAT = 4

inf = np.inf


# ------------------------------------------------------------------ bounds
@dataclass(frozen=True)
class BoundContext:
    """What a bound is a function of: the problem's numbers and the block's instances.

    Attributes
    ----------
    model : BipedModel
        The robot (names, leg length).
    spec : GaitSpec
        The gait problem (limits, targets).
    layout : Layout
        The NLP's layout.
    points : numpy.ndarray
        Point blocks: the time-ordered point index of each instance; other
        blocks and variables: ``arange(n_instances)``.
    domain : int
        The index of the domain (:attr:`Layout.mesh`) the block belongs to
        (0 for the blocks of the whole cycle).
    """

    model: BipedModel
    spec: GaitSpec
    layout: Layout
    points: np.ndarray
    domain: int = 0

    @property
    def N(self) -> int:
        """The number of intervals of the block's domain."""
        return self.layout.mesh[self.domain].N


#: A bound: a number, or a function of the :class:`BoundContext` returning an array
#: that broadcasts to ``(rows, instances)`` (a column per row, or a row per instance).
Bound = float | Callable[[BoundContext], Any]


def _fill(out: np.ndarray, bound: Bound, ctx: BoundContext) -> None:
    """Write a bound into ``out`` (rows x instances), broadcasting."""
    out[...] = bound(ctx) if callable(bound) else bound


@dataclass(frozen=True)
class Rows:
    """A named group of rows of a constraint block, with its bounds.

    ``lower <= g <= upper`` for every instance of the block; the row order
    of a block is the order of its :class:`Rows`.
    """

    name: str
    size: int
    lower: Bound
    upper: Bound


@dataclass(frozen=True)
class Variable:
    """A block of decision variables ``(rows, columns)``, with its bounds."""

    name: str
    shape: tuple[int, int]
    lower: Bound
    upper: Bound


def _angle_limits(c: BoundContext) -> list[tuple[float, float]]:
    spec = c.spec
    return [spec.angle_limits.get(n, spec.default_angle_limits) for n in c.model.coordinate_names]


def _state_lower(c: BoundContext) -> np.ndarray:
    nq = c.model.nq
    lo = [a for a, _ in _angle_limits(c)]
    return np.concatenate([lo, -c.spec.velocity_limit * np.ones(nq)])[:, None]


def _state_upper(c: BoundContext) -> np.ndarray:
    nq = c.model.nq
    hi = [b for _, b in _angle_limits(c)]
    return np.concatenate([hi, c.spec.velocity_limit * np.ones(nq)])[:, None]


def _torque_limit(c: BoundContext) -> np.ndarray:
    return np.broadcast_to(np.asarray(c.spec.torque_limit, float), (c.layout.nu,))[:, None]


def _duration(c: BoundContext) -> tuple[float, float]:
    fixed = c.spec.duration_fixed
    return (fixed, fixed) if fixed is not None else c.spec.duration_bounds


def _step(c: BoundContext) -> tuple[float, float]:
    s = c.spec.step_length
    return (s, s) if s is not None else (1e-3, 2 * c.model.leg_length)


def _cost_lower(c: BoundContext) -> np.ndarray:
    lo = np.full((1, c.N + 1), -inf)
    lo[0, 0] = 0.0  # c_0 = 0
    return lo


def _cost_upper(c: BoundContext) -> np.ndarray:
    hi = np.full((1, c.N + 1), inf)
    hi[0, 0] = 0.0
    return hi


def _clearance(c: BoundContext) -> float | None:
    """The swing foot's clearance: the spec's, or with ``spec.hybrid`` its domain's."""
    return c.spec.min_clearance if c.spec.hybrid is None else _hybrid_domain(c).clearance


def _min_normal_force(c: BoundContext) -> float:
    """The least normal force: the spec's, or with ``spec.hybrid`` its domain's."""
    if c.spec.hybrid is None:
        return c.spec.min_normal_force
    return float(_hybrid_domain(c).min_normal_force)


def friction_coefficients(spec: GaitSpec, layout: Layout) -> np.ndarray:
    """The NLP parameters after the robot's: each domain's friction coefficient (the
    spec's ``mu``, 1 where it is ``None`` and the cone is not imposed; with
    ``spec.hybrid`` each domain's ``friction``)."""
    if spec.hybrid is None:
        return np.array([spec.mu if spec.mu is not None else 1.0])
    return np.array([float(d.friction) for d in spec.hybrid.domains])


def _height_bounds(c: BoundContext) -> tuple[np.ndarray, np.ndarray]:
    """Swing-foot height at the block's points: clearance, lift-off, touch-down, mid-step."""
    spec, L, ti = c.spec, c.layout, c.points
    n = ti.size
    clearance = _clearance(c)
    lo = np.full(n, -inf if clearance is None else clearance)
    hi = np.full(n, inf)
    lo[ti == 0] = -inf  # lift-off: the trailing foot starts on the ground
    last = L.scheme.n_points(c.N) - 1
    lo[ti == last] = hi[ti == last] = 0.0  # touch-down
    if spec.mid_step_clearance is not None:
        times = L.scheme.point_times(c.N)
        mid = int(np.argmin(np.abs(times - 0.5)))
        floor = -inf if clearance is None else clearance
        lo[ti == mid] = max(floor, spec.mid_step_clearance)
    return lo[None, :], hi[None, :]


def _hybrid_domain(c: BoundContext) -> Any:
    """The :class:`gaitopt.hybrid.Domain` of the block (contact domains)."""
    assert c.spec.hybrid is not None
    return c.spec.hybrid.domains[c.domain]


def _contact_height_lower(c: BoundContext) -> np.ndarray:
    """Heights of a contact domain's free points: a swing contact keeps the domain's
    clearance but at the first point (it may just have left the ground) and, for a
    touch-down guard's contacts, is on the ground at the last; a point on a link in
    contact stays above the ground."""
    m = c.layout.mesh[c.domain]
    clearance = _hybrid_domain(c).clearance
    ti = c.points
    last = c.layout.scheme.n_points(c.N) - 1
    lo = np.zeros((len(m.free), ti.size))
    for j, swing in enumerate(m.swing):
        if swing:
            lo[j] = -inf if clearance is None else clearance
            lo[j, ti == 0] = -inf
    for j, landing in enumerate(m.landing):
        if landing:
            lo[j, ti == last] = -inf
    for j in m.touchdown:
        lo[j, ti == last] = 0.0
    return lo


def _contact_height_upper(c: BoundContext) -> np.ndarray:
    m = c.layout.mesh[c.domain]
    ti = c.points
    last = c.layout.scheme.n_points(c.N) - 1
    hi = np.full((len(m.free), ti.size), inf)
    for j in m.touchdown:
        hi[j, ti == last] = 0.0
    return hi


def _contact_normal_lower(c: BoundContext) -> float:
    return _min_normal_force(c)


def _contact_normal_upper(c: BoundContext) -> np.ndarray:
    """A liftoff guard's contact has the least normal force at the domain's last point."""
    m = c.layout.mesh[c.domain]
    hi = np.full((m.n_contacts, c.points.size), inf)
    if m.liftoff is not None:
        last = c.layout.scheme.n_points(c.N) - 1
        hi[m.liftoff, c.points == last] = _hybrid_domain(c).min_normal_force
    return hi


def _joint_limits(c: BoundContext, side: int) -> np.ndarray:
    return np.array(
        [[c.spec.joint_limits.get(name, (-inf, inf))[side]] for name in c.model.joint_names]
    ).reshape(-1, 1)


def _friction_upper(c: BoundContext) -> float:
    """Friction-cone rows ``|F_t| - mu F_n <= 0`` (none without a friction coefficient;
    the domains of ``spec.hybrid`` have one each)."""
    return inf if c.spec.mu is None and c.spec.hybrid is None else 0.0


def _max_delta2(c: BoundContext) -> float:
    """The HZD row ``delta_zero^2 <= max_delta2`` (not bounded without one)."""
    hzd = c.spec.hzd
    return inf if hzd is None or hzd.max_delta2 is None else hzd.max_delta2


def _speed(c: BoundContext, default: float) -> float:
    return c.spec.speed if c.spec.speed is not None else default


#: Rows of the ``terminal`` block, in order, with their bounds.
TERMINAL = (
    Rows("step", 1, 0.0, 0.0),  # s is the swing foot's distance at impact
    Rows("speed", 1, lambda c: _speed(c, -inf), lambda c: _speed(c, inf)),
    Rows("height_rate", 1, -inf, lambda c: -c.spec.min_impact_velocity),
    Rows("liftoff", 1, 0.0, inf),  # the trailing foot's normal velocity after impact
    Rows("impulse_normal", 1, 0.0, inf),
    Rows("impulse_friction+", 1, -inf, _friction_upper),
    Rows("impulse_friction-", 1, -inf, _friction_upper),
)
#: Names of the rows of the ``terminal`` block.
TERMINAL_ROWS = tuple(r.name for r in TERMINAL)


#: The rows of a reset's ``terminal`` block in a cycle of several domains: the
#: step and the speed belong to the whole cycle (the ``cycle`` block).
RESET_TERMINAL = tuple(r for r in TERMINAL if r.name not in ("step", "speed"))

#: The shortest duration of a domain of a multi-domain cycle, s.
MIN_DOMAIN_DURATION = 1e-3


def _domain_duration(c: BoundContext) -> tuple[float, float]:
    """A domain's duration: ``spec.domain_durations``, else from
    :data:`MIN_DOMAIN_DURATION` to the cycle's longest."""
    given = c.spec.domain_durations
    if given is not None:
        return given[c.domain]
    return (MIN_DOMAIN_DURATION, _duration(c)[1])


def _cycle_duration(c: BoundContext) -> tuple[float, float]:
    """The cycle's duration: fixed, or within ``duration_bounds``."""
    return _duration(c)


def _cycle_step(c: BoundContext) -> tuple[float, float]:
    """The cycle's advance: given, or up to two leg lengths per step of the cycle."""
    s = c.spec.step_length
    if s is not None:
        return (s, s)
    return (1e-3, 2 * c.model.leg_length * c.layout.n_domains)


#: Rows of the ``cycle`` block (several domains), in order, with their bounds.
CYCLE = (
    Rows("step", 1, 0.0, 0.0),  # s is the sum of the anchor's advances at the resets
    Rows("speed", 1, lambda c: _speed(c, -inf), lambda c: _speed(c, inf)),
    Rows("duration", 1, lambda c: _cycle_duration(c)[0], lambda c: _cycle_duration(c)[1]),
)

#: The per-domain blocks of variables, and of constraints, in their order within a domain.
DOMAIN_VARIABLES = ("X", "U", "A", "L", "T", "c")
DOMAIN_BLOCKS = ("intervals", "start", "points", "midpoints")
#: The blocks of a reset (at the end of each domain).
RESET_BLOCKS = ("impact", "terminal")
#: Every base name of a block (the part before a domain's suffix).
_BASES = {*DOMAIN_VARIABLES, *DOMAIN_BLOCKS, *RESET_BLOCKS, "s", "cycle", "hzd", "alpha", "theta"}


@dataclass(frozen=True)
class DomainMesh:
    """One domain of a cycle as far as the NLP's structure is concerned (no numbers).

    Attributes
    ----------
    name : str
        The domain's name: the suffix of its blocks' names (``X_flat``,
        ``points_flat``, ...); ``""`` for the single domain of a one-domain
        cycle, whose blocks are named as before (``X``, ``points``).
    N : int
        Its number of mesh intervals.
    n_lam : int
        Contact-force variables per control point (the contact domain's
        constraint rows beyond its anchor; 0 for a point foot, whose force
        follows from the accelerations).
    kind : {"pinned", "contact"}
        ``"pinned"``: a point-foot step (the model's own pinned dynamics about
        ``feet[0]``, touch-down of ``feet[1]``, impact and relabelling: today's
        gait); ``"contact"``: a domain of :meth:`BipedModel.domain`, with its
        guard and reset.
    contacts : tuple of str
        The domain's contacts (anchor first).
    free : tuple of str
        The robot's other contact points, in ``robot.contact_points`` order:
        a height row each (contact domains).
    swing : tuple of bool
        Per ``free`` point: whether it keeps the domain's clearance (a swing
        contact) or only stays above the ground (on a link in contact). Points
        on a link that carries two or more of the domain's contacts are held on
        the ground by them and have no row.
    landing : tuple of bool
        Per ``free`` point: on a link that carries two or more of a touch-down
        guard's contacts (but not one of them), so that it reaches the ground with
        them and has no bound at the last point.
    guard : str
        ``"touchdown"`` or ``"liftoff"``.
    guard_contacts : tuple of str
        The guard's contacts.
    reset : str
        ``"impact"`` or ``"release"``.
    relabel : bool
        Whether the reset swaps the legs' labels.
    target : tuple of str
        The next domain's contacts in this domain's labels (``S_plus``).
    released : tuple of str
        The contacts that leave the ground at the reset.
    n_cop : int
        Links with two or more contacts (a centre of pressure each).
    """

    name: str
    N: int
    n_lam: int = 0
    kind: str = "pinned"
    contacts: tuple[str, ...] = ()
    free: tuple[str, ...] = ()
    swing: tuple[bool, ...] = ()
    landing: tuple[bool, ...] = ()
    guard: str = "touchdown"
    guard_contacts: tuple[str, ...] = ()
    reset: str = "impact"
    relabel: bool = True
    target: tuple[str, ...] = ()
    released: tuple[str, ...] = ()
    n_cop: int = 0

    def key(self, base: str) -> str:
        """The name of this domain's block ``base``."""
        return base if not self.name else f"{base}_{self.name}"

    @property
    def pinned(self) -> bool:
        return self.kind == "pinned"

    @property
    def n_contacts(self) -> int:
        return len(self.contacts)

    @property
    def touchdown(self) -> tuple[int, ...]:
        """Indices in :attr:`free` of a touchdown guard's contacts."""
        if self.guard != "touchdown":
            return ()
        return tuple(self.free.index(c) for c in self.guard_contacts)

    @property
    def liftoff(self) -> int | None:
        """Index in :attr:`contacts` of a liftoff guard's contact."""
        return self.contacts.index(self.guard_contacts[0]) if self.guard == "liftoff" else None

    def terminal_rows(self) -> tuple[str, ...]:
        """The rows of a contact domain's ``terminal`` block: the touching-down
        contacts' height rates, and at an impact the next contacts' impulses
        (normal and two friction faces each) and the released contacts' normal
        velocities."""
        rows = ["height_rate"] if self.guard == "touchdown" else []
        if self.reset == "impact":
            rows += ["impulse_normal", "impulse_friction"]
            if self.released:
                rows.append("liftoff")
        return tuple(rows)


def split_name(block: str) -> tuple[str, str]:
    """``(base, domain name)`` of a block's name (``"points_flat"`` -> ``("points",
    "flat")``; a block of the whole cycle or of a single domain has domain ``""``)."""
    base, _, domain = block.partition("_")
    if base not in _BASES:  # pragma: no cover - a layout bug
        raise KeyError(block)
    return base, domain


@dataclass(frozen=True)
class Layout:
    """Where each block of variables and constraints lives, and their bounds (pure numbers).

    The blocks of each domain of the cycle (:attr:`mesh`), in the domains'
    order, then the cycle's. A one-domain cycle (the point-foot gait) has
    one domain named ``""`` whose blocks keep their plain names.
    """

    nq: int
    nu: int
    N: int
    scheme: Scheme
    hzd_degree: int | None
    n_joints: int
    n_slack: int = 0
    #: The cycle's domains; empty: one domain of ``N`` intervals (the point foot).
    domains: tuple[DomainMesh, ...] = ()

    # -------------------------------------------------------------- sizes
    @property
    def nx(self) -> int:
        return 2 * self.nq

    @cached_property
    def mesh(self) -> tuple[DomainMesh, ...]:
        """The cycle's domains (one, named ``""``, unless :attr:`domains` names several)."""
        return self.domains or (DomainMesh("", self.N),)

    @property
    def n_domains(self) -> int:
        return len(self.mesh)

    @property
    def multi(self) -> bool:
        """Whether the cycle is more than today's point-foot step (several domains, or a
        contact domain): then the ``cycle`` block joins the domains."""
        return len(self.mesh) > 1 or not self.mesh[0].pinned

    def domain_index(self, block: str) -> int:
        """The index of the domain a block belongs to (0 for the cycle's own blocks)."""
        _, name = split_name(block)
        for d, m in enumerate(self.mesh):
            if m.name == name:
                return d
        return 0

    @property
    def n_points(self) -> int:
        """Time-ordered points with a state (midpoints included), of the first domain."""
        return self.scheme.n_points(self.N)

    @property
    def n_xvars(self) -> int:
        """Points whose state is a decision variable (of the first domain)."""
        return self.scheme.n_state_vars(self.N)

    @property
    def n_controls(self) -> int:
        return self.scheme.n_controls(self.N)

    def hzd_rows(self, block: str) -> tuple[str, ...]:
        """Virtual-constraint rows of a point block.

        Hermite-Simpson imposes the outputs and their rates at the knots
        (``y = 0``, ``dy/dt = 0``) and leaves the midpoints free; trapezoidal
        and Radau impose the outputs at every point and their rates only at
        the start (the ``hzd`` block). Either way the discrete problem has as
        many conditions per interval as new unknowns; imposing more makes it
        over-determined. Every point keeps the phase non-decreasing.
        """
        if self.hzd_degree is None:
            return ()
        if self.scheme.hzd_rates_at_knots:
            return ("y", "dy", "dtheta") if split_name(block)[0] == "points" else ("dtheta",)
        return ("y", "dtheta")

    # ---------------------------------------------------------- variables
    def _domain_variables(self, m: DomainMesh) -> list[Variable]:
        nq, nu, ns, N, sch = self.nq, self.nu, self.n_slack, m.N, self.scheme
        nc = sch.n_controls(N)
        out = [
            Variable(m.key("X"), (self.nx, sch.n_state_vars(N)), _state_lower, _state_upper),
            Variable(
                m.key("U"),
                (nu + ns, nc),
                lambda c: np.vstack([-_torque_limit(c), np.zeros((ns, 1))]),
                lambda c: np.vstack([_torque_limit(c), np.full((ns, 1), inf)]),
            ),
            Variable(m.key("A"), (nq, nc), -inf, inf),
        ]
        if m.n_lam:
            out.append(Variable(m.key("L"), (m.n_lam, nc), -inf, inf))
        if self.multi:
            duration = Variable(
                m.key("T"),
                (1, 1),
                lambda c: _domain_duration(c)[0],
                lambda c: _domain_duration(c)[1],
            )
        else:
            duration = Variable("T", (1, 1), lambda c: _duration(c)[0], lambda c: _duration(c)[1])
        out += [duration, Variable(m.key("c"), (1, N + 1), _cost_lower, _cost_upper)]
        return out

    @cached_property
    def variables(self) -> tuple[Variable, ...]:
        """The decision-variable blocks, in order, with their bounds."""
        nq, nu = self.nq, self.nu
        out = [v for m in self.mesh for v in self._domain_variables(m)]
        step = (
            (lambda c: _cycle_step(c)[0], lambda c: _cycle_step(c)[1])
            if self.multi
            else (
                lambda c: _step(c)[0],
                lambda c: _step(c)[1],
            )
        )
        out.append(Variable("s", (1, 1), *step))
        out += [Variable(m.key("impact"), (nq + 4, 1), -inf, inf) for m in self.mesh if m.pinned]
        if self.hzd_degree is not None:
            out += [
                Variable("alpha", (nu, self.hzd_degree + 1), -inf, inf),
                Variable("theta", (2, 1), -inf, inf),
            ]
        return tuple(out)

    @cached_property
    def var_blocks(self) -> list[tuple[str, tuple[int, int]]]:
        return [(v.name, v.shape) for v in self.variables]

    @cached_property
    def _var_domains(self) -> dict[str, int]:
        return {v.name: self.domain_index(v.name) for v in self.variables}

    # -------------------------------------------------------- constraints
    def block_points(self, block: str) -> np.ndarray:
        """Indices (in the time-ordered points of its domain) of a point block's instances."""
        base, _ = split_name(block)
        sch, N = self.scheme, self.mesh[self.domain_index(block)].N
        if base == "points":
            return sch.collocated_points(N)
        if base == "midpoints":
            return sch.midpoints(N)
        if base == "start":
            return sch.start_points(N)
        raise KeyError(block)

    def _state_rows(self, block: str) -> list[Rows]:
        """Height, joint angles, and the block's virtual-constraint rows."""
        m = self.mesh[self.domain_index(block)]
        if not m.pinned:
            return [
                Rows("height", len(m.free), _contact_height_lower, _contact_height_upper),
                Rows(
                    "joints",
                    self.n_joints,
                    lambda c: _joint_limits(c, 0),
                    lambda c: _joint_limits(c, 1),
                ),
            ]
        rows = [
            Rows("height", 1, lambda c: _height_bounds(c)[0], lambda c: _height_bounds(c)[1]),
            Rows(
                "joints",
                self.n_joints,
                lambda c: _joint_limits(c, 0),
                lambda c: _joint_limits(c, 1),
            ),
        ]
        for kind in self.hzd_rows(block):
            if kind == "dtheta":  # a non-decreasing phase
                rows.append(Rows("dtheta", 1, 0.0, inf))
            else:
                rows.append(Rows(kind, self.nu, 0.0, 0.0))
        return rows

    def _point_rows(self, block: str) -> list[Rows]:
        """Equations of motion, state rows, normal force and two friction faces, the
        cost-of-transport slacks; at midpoints (whose states are not variables) also
        the state itself, for its bounds."""
        m = self.mesh[self.domain_index(block)]
        if m.pinned:
            rows = [Rows("dynamics", self.nq, 0.0, 0.0), *self._state_rows(block)]
            rows += [
                Rows("normal_force", 1, _min_normal_force, inf),
                Rows("friction", 2, -inf, _friction_upper),
            ]
        else:
            rows = [Rows("dynamics", self.nq, 0.0, 0.0)]
            if m.n_lam:
                rows.append(Rows("constraint", m.n_lam, 0.0, 0.0))
            rows += self._state_rows(block)
            rows += [
                Rows("normal_force", m.n_contacts, _contact_normal_lower, _contact_normal_upper),
                Rows("friction", 2 * m.n_contacts, -inf, 0.0),
            ]
            if m.n_cop:
                rows.append(Rows("cop", 2 * m.n_cop, 0.0, inf))
        if self.n_slack:
            rows.append(Rows("slack", self.n_slack, 0.0, inf))
        if split_name(block)[0] == "midpoints":
            rows.append(Rows("state", self.nx, _state_lower, _state_upper))
        return rows

    def con_rows(self, block: str) -> tuple[Rows, ...]:
        """The rows of constraint block ``block``, in order, with their bounds."""
        if block not in self._con_rows:
            self._con_rows[block] = self._declare_rows(block)
        return self._con_rows[block]

    @cached_property
    def _con_rows(self) -> dict[str, tuple[Rows, ...]]:
        return {}

    def _declare_rows(self, block: str) -> tuple[Rows, ...]:
        base, _ = split_name(block)
        if base == "intervals":
            d = self.scheme.defect_rows(self.nx)
            return (Rows("defects", d, 0.0, 0.0), Rows("cost", 1, 0.0, 0.0))
        if base == "start":
            return tuple(self._state_rows(block))
        if base in ("points", "midpoints"):
            return tuple(self._point_rows(block))
        m = self.mesh[self.domain_index(block)]
        if base == "impact" and not m.pinned:
            return (Rows("periodicity", self.nx, 0.0, 0.0),)
        if base == "terminal" and not m.pinned:
            sizes = {
                "height_rate": len(m.touchdown),
                "impulse_normal": len(m.target),
                "impulse_friction": 2 * len(m.target),
                "liftoff": len(m.released),
            }
            bounds: dict[str, tuple[Bound, Bound]] = {
                "height_rate": (-inf, lambda c: -c.spec.min_impact_velocity),
                "impulse_normal": (0.0, inf),
                "impulse_friction": (-inf, 0.0),
                "liftoff": (0.0, inf),
            }
            return tuple(Rows(r, sizes[r], *bounds[r]) for r in m.terminal_rows())
        if base == "impact":
            return (
                Rows("momentum", self.nq + 2, 0.0, 0.0),
                Rows("contact", 2, 0.0, 0.0),
                Rows("periodicity", self.nx, 0.0, 0.0),
            )
        if base == "terminal":
            return RESET_TERMINAL if self.multi else TERMINAL
        if base == "cycle":
            return CYCLE
        if base == "hzd":
            rows = [Rows("theta_start", 1, 0.0, 0.0), Rows("theta_end", 1, 0.0, 0.0)]
            if not self.scheme.hzd_rates_at_knots:
                rows.append(Rows("output_rate", self.nu, 0.0, 0.0))
            rows.append(Rows("delta2", 1, -inf, _max_delta2))
            return tuple(rows)
        raise KeyError(block)

    @cached_property
    def con_names(self) -> tuple[str, ...]:
        """The constraint blocks, in order: each domain's, each reset's, the cycle's."""
        names = []
        for m in self.mesh:
            names.append(m.key("intervals"))
            if self.scheme.start_points(m.N).size:
                names.append(m.key("start"))
            names.append(m.key("points"))
            if self.scheme.midpoints(m.N).size:
                names.append(m.key("midpoints"))
        for m in self.mesh:
            names.append(m.key("impact"))
            if m.pinned or m.terminal_rows():
                names.append(m.key("terminal"))
        if self.multi:
            names.append("cycle")
        if self.hzd_degree is not None:
            names.append("hzd")
        return tuple(names)

    def n_instances(self, block: str) -> int:
        base, _ = split_name(block)
        if base == "intervals":
            return self.mesh[self.domain_index(block)].N
        if base in ("start", "points", "midpoints"):
            return int(self.block_points(block).size)
        return 1

    @cached_property
    def con_blocks(self) -> list[tuple[str, tuple[int, int]]]:
        return [
            (name, (sum(r.size for r in self.con_rows(name)), self.n_instances(name)))
            for name in self.con_names
        ]

    def row_labels(self) -> list[str]:
        """A label ``block[instance].rows[i]`` for every row of ``g``, in order."""
        out = []
        for name, (_, n) in self.con_blocks:
            rows = [f"{r.name}[{i}]" for r in self.con_rows(name) for i in range(r.size)]
            out += [f"{name}[{k}].{r}" for k in range(n) for r in rows]
        return out

    # ------------------------------------------------------------- bounds
    def bounds(self, model: BipedModel, spec: GaitSpec) -> dict[str, np.ndarray]:
        """``lbx``, ``ubx``, ``lbg``, ``ubg`` of ``spec``'s NLP, from the declared bounds."""
        lbx, ubx = {}, {}
        for v in self.variables:
            d = self._var_domains[v.name]
            ctx = BoundContext(model, spec, self, np.arange(v.shape[1]), d)
            lbx[v.name], ubx[v.name] = np.empty(v.shape), np.empty(v.shape)
            _fill(lbx[v.name], v.lower, ctx)
            _fill(ubx[v.name], v.upper, ctx)
        lbg, ubg = {}, {}
        for name, shape in self.con_blocks:
            ctx = BoundContext(
                model, spec, self, self._instance_points[name], self.domain_index(name)
            )
            lo, hi = np.empty(shape), np.empty(shape)
            r0 = 0
            for r in self.con_rows(name):
                _fill(lo[r0 : r0 + r.size], r.lower, ctx)
                _fill(hi[r0 : r0 + r.size], r.upper, ctx)
                r0 += r.size
            lbg[name], ubg[name] = lo, hi
        return {
            "lbx": self.pack(lbx),
            "ubx": self.pack(ubx),
            "lbg": self.pack(lbg, "con"),
            "ubg": self.pack(ubg, "con"),
        }

    @cached_property
    def _instance_points(self) -> dict[str, np.ndarray]:
        """Each constraint block's instances: their points (point blocks) or numbers."""
        return {
            name: self.block_points(name)
            if split_name(name)[0] in ("start", "points", "midpoints")
            else np.arange(n)
            for name, (_, n) in self.con_blocks
        }

    # ------------------------------------------------------------ offsets
    @staticmethod
    def _offsets(
        blocks: list[tuple[str, tuple[int, int]]],
    ) -> dict[str, tuple[int, tuple[int, int]]]:
        out = {}
        k = 0
        for name, shape in blocks:
            out[name] = (k, shape)
            k += shape[0] * shape[1]
        return out

    @cached_property
    def var_offsets(self) -> dict[str, tuple[int, tuple[int, int]]]:
        return self._offsets(self.var_blocks)

    @cached_property
    def con_offsets(self) -> dict[str, tuple[int, tuple[int, int]]]:
        return self._offsets(self.con_blocks)

    @property
    def n_w(self) -> int:
        return sum(a * b for _, (a, b) in self.var_blocks)

    @property
    def n_g(self) -> int:
        return sum(a * b for _, (a, b) in self.con_blocks)

    def index(self, name: str) -> np.ndarray:
        """Global indices of variable block ``name``, shaped like the block."""
        k, (a, b) = self.var_offsets[name]
        return np.arange(k, k + a * b).reshape((a, b), order="F")

    def unpack(self, vec: np.ndarray, kind: str = "var") -> dict[str, np.ndarray]:
        """Split a flat vector into named numpy blocks."""
        offsets = self.var_offsets if kind == "var" else self.con_offsets
        return {
            name: np.asarray(vec[k : k + a * b], float).reshape((a, b), order="F")
            for name, (k, (a, b)) in offsets.items()
        }

    def pack(self, blocks: dict[str, Any], kind: str = "var", fill: float = 0.0) -> np.ndarray:
        """Inverse of :meth:`unpack`; scalars broadcast, missing blocks get ``fill``."""
        offsets = self.var_offsets if kind == "var" else self.con_offsets
        vec = np.full(self.n_w if kind == "var" else self.n_g, fill, dtype=float)
        for name, (k, (a, b)) in offsets.items():
            if name in blocks:
                v = np.asarray(blocks[name], float)
                if v.shape != (a, b):
                    v = np.broadcast_to(v, (a, b))
                vec[k : k + a * b] = v.ravel(order="F")
        return vec

    # -------------------------------------------------------- point states
    def point_states(self, X: np.ndarray, A: np.ndarray, T: float) -> np.ndarray:
        """States at every time-ordered point (midpoints reconstructed)."""
        return self.scheme.point_states(X, A, T, self.N)


@functools.lru_cache(maxsize=1)
def _code_fingerprint() -> str:
    """Hash of the modules that generate the NLP, so that a code change never reuses
    a stale compiled NLP from the cache."""
    h = hashlib.sha256()
    for name in (
        "gaitopt.optim.transcription",
        "gaitopt.optim.sparse_nlp",
        "gaitopt.optim.schemes",
        "gaitopt.optim.solve",
        "gaitopt.model.biped",
        "gaitopt.model.bezier",
        "gaitopt.model.contact",
    ):
        spec = importlib.util.find_spec(name)
        if spec is None and name == "gaitopt.model.contact":  # pragma: no cover
            continue
        assert spec is not None and spec.origin is not None, name
        h.update(Path(spec.origin).read_bytes())
    return h.hexdigest()[:16]


def structure_key(model: BipedModel, spec: GaitSpec) -> list[str]:
    """What the NLP's code depends on (not its numbers)."""
    robot = model.robot.to_dict()
    for link in robot["links"]:
        for k in ("length", "mass", "com", "inertia"):
            link.pop(k, None)
        if "com_normal" in link:  # a parameter, but its presence sizes the parameter vector
            link["com_normal"] = "parameter"
    for pm in robot["point_masses"]:
        pm.pop("mass", None)
        pm.pop("distance", None)
    for k in ("name", "source", "g", "slope"):
        robot.pop(k, None)
    cost = spec.cost if isinstance(spec.cost, str) else "callable"
    parts = {
        "nlp_format": NLP_FORMAT,
        "code": _code_fingerprint(),
        "robot": robot,
        "scheme": spec.transcription,
        "degree": spec.scheme.key_degree,
        "N": spec.domain_mesh()[0],
        "hzd": None if spec.hzd is None else [spec.hzd.bezier_degree, spec.hzd.phase],
        "cost": cost,
        "cot_regularization": spec.cot_regularization if cost == "cost_of_transport" else 0.0,
    }
    domains = cycle_mesh(model, spec)
    if domains:  # a cycle of contact domains (the point-foot gait's key is unchanged)
        parts["cycle"] = [dataclasses.asdict(m) for m in domains]
    return [json.dumps(parts, sort_keys=True)]


def structure_hash(model: BipedModel, spec: GaitSpec) -> str:
    """A short hash of :func:`structure_key` (plus the identity of a callable cost)."""
    h = hashlib.sha256("".join(structure_key(model, spec)).encode())
    if not isinstance(spec.cost, str):
        h.update(str(id(spec.cost)).encode())
    return h.hexdigest()[:24]


_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*")


def _is_point_foot_step(model: BipedModel, hybrid: Any, i: int) -> bool:
    """Whether domain ``i`` of ``hybrid`` is today's point-foot step: on ``feet[0]``
    alone, ended by the touch-down of ``feet[1]``, an impact and the relabelling."""
    stance, swing = (f.name for f in model.robot.feet)
    d, g, r = hybrid.domains[i], hybrid.guards[i], hybrid.resets[i]
    return (
        tuple(d.contacts) == (stance,)
        and g.kind == "touchdown"
        and tuple(g.contacts) == (swing,)
        and r.kind == "impact"
        and r.relabel
    )


def cycle_mesh(model: BipedModel, spec: GaitSpec, *, pinned: bool = True) -> tuple[DomainMesh, ...]:
    """The domains of ``spec``'s cycle (:attr:`Layout.domains`; empty for the one-domain
    point-foot gait, the layout of before).

    With ``pinned=False`` a point-foot step is a contact domain like any other (the
    model's domain on ``feet[0]``, its impact map): the same problem posed through
    the contact path, a check of it.

    Raises
    ------
    ValueError
        For a cycle that does not fit the robot (the message names the field),
        a domain name that cannot name a block, or virtual constraints (HZD)
        over several domains.
    """
    hybrid = spec.hybrid
    if hybrid is None:
        return ()
    hybrid.validate_against(model.robot)
    Ns = spec.domain_mesh()
    n = len(hybrid.domains)
    if pinned and n == 1 and _is_point_foot_step(model, hybrid, 0):
        if spec.domain_durations is not None:
            raise ValueError(
                "domain_durations: the one-domain point-foot cycle (HybridGait.point_foot) "
                "is today's step, whose duration duration_bounds (or duration) bounds; set "
                f"domain_durations=None and duration_bounds={spec.domain_durations[0]}"
            )
        return ()  # today's layout (of spec.domain_mesh()[0] intervals)
    if spec.hzd is not None:
        raise ValueError(
            "hzd: virtual constraints are for the point-foot gait; this hybrid cycle has "
            f"{n} domain{'s' if n > 1 else ''} (set hzd=None)"
        )
    targets = hybrid.reset_targets(model.robot)
    released = hybrid.released(model.robot)
    points = model.robot.contact_points
    out = []
    for i, d in enumerate(hybrid.domains):
        if not _IDENTIFIER.fullmatch(d.name):
            raise ValueError(
                f"hybrid.domains[{i}].name: {d.name!r} must be letters and digits in words "
                f"joined by single underscores (it names the domain's NLP blocks)"
            )
        name = "" if n == 1 else d.name
        if pinned and _is_point_foot_step(model, hybrid, i):
            out.append(DomainMesh(name, Ns[i]))
            continue
        if not hasattr(model, "domain"):  # pragma: no cover - until contact domains land
            raise ValueError(
                f"hybrid.domains[{i}]: contact domain {list(d.contacts)} needs the model's "
                f"contact domains (BipedModel.domain)"
            )
        dom = model.domain(d.contacts)
        held = {points[c].link for c in d.contacts}
        on_link = {link: sum(points[c].link == link for c in d.contacts) for link in held}
        free = tuple(
            c for c in points if c not in d.contacts and on_link.get(points[c].link, 0) < 2
        )
        g = hybrid.guards[i]
        landing_links = {
            points[c].link
            for c in g.contacts
            if g.kind == "touchdown"
            and sum(points[e].link == points[c].link for e in g.contacts) >= 2
        }
        out.append(
            DomainMesh(
                name,
                Ns[i],
                n_lam=dom.n_rows,
                kind="contact",
                contacts=tuple(d.contacts),
                free=free,
                swing=tuple(points[c].link not in held for c in free),
                landing=tuple(
                    points[c].link in landing_links and c not in g.contacts for c in free
                ),
                guard=g.kind,
                guard_contacts=tuple(g.contacts),
                reset=hybrid.resets[i].kind,
                relabel=bool(hybrid.resets[i].relabel),
                target=tuple(targets[i]),
                released=tuple(released[i]),
                n_cop=len(dom.cop_links),
            )
        )
    if spec.mid_step_clearance is not None and all(m.kind == "contact" for m in out):
        names = ", ".join(d.name for d in hybrid.domains)
        raise ValueError(
            "mid_step_clearance: the mid-step height bounds a point-foot step's swing foot; "
            f"this cycle's domains ({names}) are contact domains, whose free points keep "
            "their Domain's clearance; set mid_step_clearance=None"
        )
    return tuple(out)


def make_layout(model: BipedModel, spec: GaitSpec, *, pinned: bool = True) -> Layout:
    """The layout of ``spec``'s NLP for ``model`` (no symbolic work; ``pinned``: as
    :func:`cycle_mesh`)."""
    return Layout(
        nq=model.nq,
        nu=model.nu,
        N=spec.domain_mesh()[0],
        scheme=spec.scheme,
        hzd_degree=None if spec.hzd is None else spec.hzd.bezier_degree,
        n_joints=len(model.joint_names),
        n_slack=model.nu if spec.cost == "cost_of_transport" else 0,
        domains=cycle_mesh(model, spec, pinned=pinned),
    )


class Transcription:
    """Builds the symbolic NLP of a gait problem's structure.

    Parameters
    ----------
    model : BipedModel
        The robot model (its parametric functions are used).
    spec : GaitSpec
        Only the structural fields matter here.
    pinned : bool
        Whether today's point-foot steps are pinned domains (default) or contact
        domains (:func:`cycle_mesh`).
    """

    def __init__(self, model: BipedModel, spec: GaitSpec, *, pinned: bool = True) -> None:
        self.model = model
        self.spec = spec
        self.layout = make_layout(model, spec, pinned=pinned)
        self.scheme = self.layout.scheme
        self.n_p_robot = len(model.param_names)
        #: NLP parameters: the robot's parameters, then each domain's friction coefficient.
        self.n_p = self.n_p_robot + self.layout.n_domains

    def _domain(self, block: str) -> tuple[int, DomainMesh]:
        d = self.layout.domain_index(block)
        return d, self.layout.mesh[d]

    def contact_domain(self, m: DomainMesh) -> Any:
        """The model's :class:`~gaitopt.model.contact.ContactDomain` of a contact domain."""
        return self.model.domain(m.contacts)  # type: ignore[attr-defined]

    def reset_map(self, m: DomainMesh) -> Any:
        """The model's reset map at the end of contact domain ``m`` (before relabelling)."""
        how = self.model.impact_map if m.reset == "impact" else self.model.release_map  # type: ignore[attr-defined]
        return how(m.contacts, m.target)

    def free_indices(self, m: DomainMesh) -> list[int]:
        """Indices in ``robot.contact_points`` of a domain's free points."""
        names = list(self.model.robot.contact_points)
        return [names.index(c) for c in m.free]

    # ------------------------------------------------------ symbolic parts
    def _running_cost(self, q: ca.SX, dq: ca.SX, v: ca.SX) -> ca.SX:
        """The cost integrand at one control point; ``v`` is ``(u, S)``."""
        cost = self.spec.cost
        nu = self.model.nu
        u = v[:nu]
        if cost in ("torque_squared_per_distance", "torque_squared"):
            return ca.sumsqr(u)
        if cost == "cost_of_transport":
            return ca.sum1(v[nu:]) + self.spec.cot_regularization * ca.sumsqr(u)
        value = cost(q, dq, u)  # type: ignore[operator]
        value = ca.SX(value) if not isinstance(value, ca.SX) else value
        if value.numel() != 1:
            raise ValueError(f"cost: the callable must return a scalar, got shape {value.shape}")
        return value

    @cached_property
    def phase_function(self) -> ca.Function:
        """``(q, dq, p_robot) -> (theta, rate)``: the model's phase variable of the spec."""
        hzd = self.spec.hzd
        return self.model.phase_variable("hip_position" if hzd is None else hzd.phase)

    @cached_property
    def running_cost_function(self) -> ca.Function:
        """``(q, dq, v) -> L`` (the integrand of the cost; ``v`` is ``(u, S)``)."""
        nq, nv = self.model.nq, self.model.nu + self.layout.n_slack
        q, dq, u = ca.SX.sym("q", nq), ca.SX.sym("dq", nq), ca.SX.sym("v", nv)
        return ca.Function("L", [q, dq, u], [self._running_cost(q, dq, u)], ["q", "dq", "u"], ["L"])

    def total_mass_expr(self, p: Any) -> Any:
        idx = [i for i, n in enumerate(self.model.param_names) if n.endswith(".mass")]
        return sum(p[i] for i in idx)

    def _assemble(self, block: str, exprs: dict[str, Any]) -> ca.SX:
        """A block's rows in the layout's declared order, from expressions by row name."""
        rows = self.layout.con_rows(block)
        if set(exprs) != {r.name for r in rows}:  # pragma: no cover - a layout bug
            raise AssertionError(f"{block}: rows {sorted(exprs)} != {[r.name for r in rows]}")
        return ca.vertcat(*[exprs[r.name] for r in rows])

    def _state_rows(self, x: ca.SX, hz: list[ca.SX], p: ca.SX, block: str) -> dict[str, ca.SX]:
        """Height, joint angles and the block's virtual-constraint rows at a state."""
        model, L = self.model, self.layout
        P = model.parametric
        pr = p[: self.n_p_robot]
        q, dq = x[: L.nq], x[L.nq :]
        _, m = self._domain(block)
        if not m.pinned:
            heights = self.contact_domain(m).parametric["heights"](q=q, dq=dq, p=pr)["height"]
            return {
                "height": ca.vertcat(*[heights[i] for i in self.free_indices(m)]),
                "joints": P["joint_angles"](q=q, p=pr)["angles"],
            }
        rows = {
            "height": P["swing_foot"](q=q, dq=dq, p=pr)["height"],
            "joints": P["joint_angles"](q=q, p=pr)["angles"],
        }
        kinds = L.hzd_rows(block)
        if kinds:
            alpha, theta = hz
            th, dth = self.phase_function(q, dq, pr)
            span = theta[1] - theta[0]
            s = (th - theta[0]) / span
            H0 = ca.DM(model.B).T
            for kind in kinds:
                if kind == "y":
                    rows["y"] = H0 @ q - bezier(alpha, s)
                elif kind == "dy":
                    rows["dy"] = H0 @ dq - bezier_derivative(alpha, s) * dth / span
                else:
                    rows["dtheta"] = dth
        return rows

    def _point_rows(
        self,
        x: ca.SX,
        u: ca.SX,
        a: ca.SX,
        hz: list[ca.SX],
        p: ca.SX,
        block: str,
        lam: ca.SX | None = None,
    ) -> ca.SX:
        model, L = self.model, self.layout
        P = model.parametric
        pr = p[: self.n_p_robot]
        d, m = self._domain(block)
        mu = p[self.n_p_robot + d]
        q, dq = x[: L.nq], x[L.nq :]
        if not m.pinned:
            return self._contact_point_rows(x, u, a, lam, p, block)
        tau = P["inverse_dynamics"](q=q, dq=dq, ddq=a, p=pr)["tau"]
        grf = P["contact_force"](q=q, dq=dq, ddq=a, p=pr)
        Fn, Ft = grf["normal"], grf["tangential"]
        torque, slack = u[: L.nu], u[L.nu :]
        rows = {
            "dynamics": tau - ca.DM(model.B) @ torque,
            **self._state_rows(x, hz, p, block),
            "normal_force": Fn,
            "friction": ca.vertcat(Ft - mu * Fn, -Ft - mu * Fn),
        }
        if L.n_slack:
            rows["slack"] = slack - torque * (ca.DM(model.B).T @ dq)
        if split_name(block)[0] == "midpoints":
            rows["state"] = x
        return self._assemble(block, rows)

    def _contact_point_rows(
        self, x: ca.SX, u: ca.SX, a: ca.SX, lam: ca.SX | None, p: ca.SX, block: str
    ) -> ca.SX:
        """A contact domain's point rows: the implicit constrained dynamics (equations of
        motion with the contact forces ``lam``, the contacts' accelerations), the free
        points' heights, the joints, each contact's normal force and friction faces,
        and each centre of pressure's distances from its support's ends."""
        model, L = self.model, self.layout
        pr = p[: self.n_p_robot]
        d, m = self._domain(block)
        mu = p[self.n_p_robot + d]
        q, dq = x[: L.nq], x[L.nq :]
        torque, slack = u[: L.nu], u[L.nu :]
        D = self.contact_domain(m).parametric
        lam = ca.SX(0, 1) if lam is None else lam
        res = D["residual"](q=q, dq=dq, ddq=a, u=torque, lam=lam, p=pr)
        force = D["wrench"](q=q, dq=dq, ddq=a, lam=lam, p=pr)["force"]
        Ft, Fn = force[0::2], force[1::2]
        rows = {"dynamics": res["dynamics"], **self._state_rows(x, [], p, block)}
        if m.n_lam:
            rows["constraint"] = res["constraint"]
        rows["normal_force"] = Fn
        rows["friction"] = ca.vertcat(
            *[ca.vertcat(Ft[i] - mu * Fn[i], -Ft[i] - mu * Fn[i]) for i in range(m.n_contacts)]
        )
        if m.n_cop:
            cop = D["cop"](q=q, force=force, p=pr)
            rows["cop"] = ca.vertcat(
                *[
                    ca.vertcat(cop["cop"][i] - cop["lower"][i], cop["upper"][i] - cop["cop"][i])
                    for i in range(m.n_cop)
                ]
            )
        if L.n_slack:
            rows["slack"] = slack - torque * (ca.DM(model.B).T @ dq)
        if split_name(block)[0] == "midpoints":
            rows["state"] = x
        return self._assemble(block, rows)

    def _hzd_syms(self) -> list[ca.SX]:
        L = self.layout
        if L.hzd_degree is None:
            return []
        return [ca.SX.sym("alpha", L.nu, L.hzd_degree + 1), ca.SX.sym("theta", 2)]

    @staticmethod
    def _block_fn(name: str, parts: list[ca.SX], p: ca.SX, out: ca.SX) -> ca.Function:
        z = ca.vertcat(*[ca.vec(v) for v in parts])  # the block's stacked local variables
        return ca.Function(name, [z, p], [out], ["z", "p"], ["r"], {"cse": True})

    # ------------------------------------------------------------- blocks
    def blocks(self) -> tuple[list[Block], Block]:
        """The constraint blocks and the objective block: each domain's, each reset's,
        the cycle's (several domains), the HZD boundary conditions (one domain)."""
        L = self.layout
        p = ca.SX.sym("p", self.n_p)
        ix = {name: L.index(name) for name, _ in L.var_blocks}
        hz_idx = [] if L.hzd_degree is None else [ix["alpha"].ravel(order="F"), ix["theta"].ravel()]
        blocks: list[Block] = []
        for m in L.mesh:
            blocks += self._domain_blocks(m, ix, hz_idx, p)
        for d, m in enumerate(L.mesh):
            blocks += self._reset_blocks(m, L.mesh[(d + 1) % L.n_domains], ix, p)
        if L.multi:
            blocks.append(self._cycle_block(ix, p))
        if L.hzd_degree is not None:
            blocks.append(self._hzd_block(ix, hz_idx, p))
        return blocks, self._objective(ix, p)

    def _domain_blocks(
        self, m: DomainMesh, ix: dict[str, np.ndarray], hz_idx: list[np.ndarray], p: ca.SX
    ) -> list[Block]:
        """A domain's collocation intervals and its path constraints at its points."""
        L, sch = self.layout, self.scheme
        nq, nx, N = L.nq, L.nx, m.N
        nu = L.nu + L.n_slack  # the control vector: torques, then slacks
        Lc = self.running_cost_function
        inst = SparseNLP.instances
        X, U, A, Tv, cv = (ix[m.key(b)] for b in ("X", "U", "A", "T", "c"))
        blocks: list[Block] = []

        def fvec(x: ca.SX, a: ca.SX) -> ca.SX:
            return ca.vertcat(x[nq:], a)

        # Intervals: the scheme's defects and quadrature on its stencil.
        T = ca.SX.sym("T")
        c0, c1 = ca.SX.sym("c0"), ca.SX.sym("c1")
        h = T / N
        xcols, ucols = sch.interval_stencil(N)
        xs = [ca.SX.sym(f"x{j}", nx) for j in range(xcols.shape[0])]
        us = [ca.SX.sym(f"u{j}", nu) for j in range(ucols.shape[0])]
        as_ = [ca.SX.sym(f"a{j}", nq) for j in range(ucols.shape[0])]
        xc = sch.control_states(xs, as_, h, fvec)
        d = sch.defect(xs, [fvec(x, a) for x, a in zip(xc, as_)], h)
        cost = sch.quadrature([Lc(x[:nq], x[nq:], u) for x, u in zip(xc, us)], h)
        parts = [*xs, *us, *as_, T, c0, c1]
        k = np.arange(N)
        cols = [X[:, j] for j in xcols]
        cols += [U[:, j] for j in ucols]
        cols += [A[:, j] for j in ucols]
        idx = inst(*cols, Tv.ravel(), cv[:, k], cv[:, k + 1])
        name = m.key("intervals")
        out = self._assemble(name, {"defects": d, "cost": c1 - c0 - cost})
        blocks.append(Block(name, self._block_fn(name, parts, p, out), idx))

        hz = self._hzd_syms()
        # Points with a state variable but no control (Radau's first point).
        name = m.key("start")
        if name in L.con_names:
            x = ca.SX.sym("x", nx)
            out = self._assemble(name, self._state_rows(x, hz, p, name))
            j = sch.state_columns(N, L.block_points(name))
            idx = inst(X[:, j], *hz_idx)
            blocks.append(Block(name, self._block_fn(name, [x, *hz], p, out), idx))

        # Contact forces at the control points (implicit contact domains).
        Lv = ix[m.key("L")] if m.n_lam else None

        # Control points at state variables.
        name = m.key("points")
        x, u, a = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("a", nq)
        pts = L.block_points(name)
        jx, ju = sch.state_columns(N, pts), sch.control_columns(N, pts)
        if Lv is None:
            out = self._point_rows(x, u, a, hz, p, name)
            idx = inst(X[:, jx], U[:, ju], A[:, ju], *hz_idx)
            fn = self._block_fn(name, [x, u, a, *hz], p, out)
        else:
            lam = ca.SX.sym("lam", m.n_lam)
            out = self._point_rows(x, u, a, hz, p, name, lam)
            idx = inst(X[:, jx], U[:, ju], A[:, ju], Lv[:, ju], *hz_idx)
            fn = self._block_fn(name, [x, u, a, lam, *hz], p, out)
        blocks.append(Block(name, fn, idx))

        # Midpoints: controls at states the scheme reconstructs from the knots.
        name = m.key("midpoints")
        if name in L.con_names:
            x0, x1 = ca.SX.sym("x0", nx), ca.SX.sym("x1", nx)
            a0, a1 = ca.SX.sym("a0", nq), ca.SX.sym("a1", nq)
            um, am = ca.SX.sym("um", nu), ca.SX.sym("am", nq)
            xm = sch.midpoint_state(x0, x1, fvec(x0, a0), fvec(x1, a1), T / N)
            kx, ku = sch.midpoint_stencil(N)
            jm = sch.control_columns(N, L.block_points(name))
            cols = [X[:, kx[0]], X[:, kx[1]], A[:, ku[0]], A[:, ku[1]], Tv.ravel(), U[:, jm]]
            if Lv is None:
                out = self._point_rows(xm, um, am, hz, p, name)
                idx = inst(*cols, A[:, jm], *hz_idx)
                fn = self._block_fn(name, [x0, x1, a0, a1, T, um, am, *hz], p, out)
            else:
                lm = ca.SX.sym("lm", m.n_lam)
                out = self._point_rows(xm, um, am, hz, p, name, lm)
                idx = inst(*cols, A[:, jm], Lv[:, jm], *hz_idx)
                fn = self._block_fn(name, [x0, x1, a0, a1, T, um, am, lm, *hz], p, out)
            blocks.append(Block(name, fn, idx))
        return blocks

    def _reset_blocks(
        self, m: DomainMesh, nxt: DomainMesh, ix: dict[str, np.ndarray], p: ca.SX
    ) -> list[Block]:
        """The impact at the end of domain ``m`` into the next domain ``nxt`` (the
        first domain after the last: periodicity), and the guard's conditions."""
        if not m.pinned:
            return self._contact_reset_blocks(m, nxt, ix, p)
        model, L = self.model, self.layout
        nq, nx = L.nq, L.nx
        inst = SparseNLP.instances
        P = model.parametric
        pr = p[: self.n_p_robot]
        xN, x0s = ca.SX.sym("xN", nx), ca.SX.sym("x0", nx)
        imp = ca.SX.sym("imp", nq + 4)
        qN, dqN = xN[:nq], xN[nq:]
        dqe_plus, impulse = imp[: nq + 2], imp[nq + 2 :]
        Me = P["M_e"](q=qN, p=pr)["M_e"]
        E = P["E"](q=qN, p=pr)["E"]
        R = ca.DM(model.R)
        name = m.key("impact")
        out = self._assemble(
            name,
            {
                "momentum": Me @ (dqe_plus - ca.vertcat(dqN, 0, 0)) - E.T @ impulse,
                "contact": E @ dqe_plus,
                "periodicity": x0s - ca.vertcat(R @ qN, R @ dqe_plus[:nq]),
            },
        )
        Xm, Xn, Im = ix[m.key("X")], ix[nxt.key("X")], ix[m.key("impact")]
        idx = inst(Xm[:, -1], Im.ravel(), Xn[:, 0])
        blocks = [Block(name, self._block_fn(name, [xN, imp, x0s], p, out), idx)]

        # Terminal conditions (rows and bounds: TERMINAL; several domains: RESET_TERMINAL).
        svar, T = ca.SX.sym("s"), ca.SX.sym("T")
        sw = P["swing_foot"](q=qN, dq=dqN, p=pr)
        slope = pr[model.param_names.index("slope")]
        mu = p[self.n_p_robot]
        n_ground = ca.vertcat(ca.sin(slope), ca.cos(slope))
        t_ground = ca.vertcat(ca.cos(slope), -ca.sin(slope))
        In = ca.dot(n_ground, impulse)
        It = ca.dot(t_ground, impulse)
        rows = {
            "height_rate": sw["height_rate"],
            "liftoff": ca.dot(n_ground, dqe_plus[nq:]),
            "impulse_normal": In,
            "impulse_friction+": It - mu * In,
            "impulse_friction-": -It - mu * In,
        }
        name = m.key("terminal")
        if L.multi:
            out = self._assemble(name, rows)
            fn = self._block_fn(name, [xN, imp], p, out)
            blocks.append(Block(name, fn, inst(Xm[:, -1], Im.ravel())))
        else:
            rows = {"step": svar - sw["distance"], "speed": svar / T, **rows}
            out = self._assemble(name, rows)
            idx = inst(Xm[:, -1], Im.ravel(), ix["s"].ravel(), ix["T"].ravel())
            blocks.append(Block(name, self._block_fn(name, [xN, imp, svar, T], p, out), idx))
        return blocks

    def _contact_reset_blocks(
        self, m: DomainMesh, nxt: DomainMesh, ix: dict[str, np.ndarray], p: ca.SX
    ) -> list[Block]:
        """A contact domain's reset (the model's impact or release map, then the
        relabelling if the reset has one) into the next domain's first state, and the
        guard's and the impact's conditions (:meth:`DomainMesh.terminal_rows`)."""
        model, L = self.model, self.layout
        nq, nx = L.nq, L.nx
        inst = SparseNLP.instances
        pr = p[: self.n_p_robot]
        xN, x0s = ca.SX.sym("xN", nx), ca.SX.sym("x0", nx)
        qN, dqN = xN[:nq], xN[nq:]
        after = self.reset_map(m).parametric(q=qN, dq=dqN, p=pr)
        q1, dq1 = after["q_plus"], after["dq_plus"]
        if m.relabel:
            R = ca.DM(model.R)
            q1, dq1 = R @ q1, R @ dq1
        name = m.key("impact")
        out = self._assemble(name, {"periodicity": x0s - ca.vertcat(q1, dq1)})
        Xm, Xn = ix[m.key("X")], ix[nxt.key("X")]
        blocks = [Block(name, self._block_fn(name, [xN, x0s], p, out), inst(Xm[:, -1], Xn[:, 0]))]
        kinds = m.terminal_rows()
        if not kinds:
            return blocks
        d = L.mesh.index(m)
        mu = p[self.n_p_robot + (d + 1) % L.n_domains]  # the impulses are the next domain's
        rows: dict[str, ca.SX] = {}
        if "height_rate" in kinds:
            rate = self.contact_domain(m).parametric["heights"](q=qN, dq=dqN, p=pr)["height_rate"]
            free = self.free_indices(m)
            rows["height_rate"] = ca.vertcat(*[rate[free[j]] for j in m.touchdown])
        if "impulse_normal" in kinds:
            imp = after["impulse"]
            It, In = imp[0::2], imp[1::2]
            rows["impulse_normal"] = In
            rows["impulse_friction"] = ca.vertcat(
                *[ca.vertcat(It[i] - mu * In[i], -It[i] - mu * In[i]) for i in range(In.numel())]
            )
        if "liftoff" in kinds:
            rows["liftoff"] = after["v_released"]
        name = m.key("terminal")
        out = self._assemble(name, rows)
        blocks.append(Block(name, self._block_fn(name, [xN], p, out), inst(Xm[:, -1])))
        return blocks

    def _advance(self, m: DomainMesh, xN: ca.SX, pr: ca.SX) -> ca.SX:
        """How far the world anchor moves along the ground at a domain's reset (the
        point foot: the swing foot's distance at its touch-down; a contact domain: the
        next anchor's distance from this one)."""
        nq = self.layout.nq
        q, dq = xN[:nq], xN[nq:]
        if m.pinned:
            return self.model.parametric["swing_foot"](q=q, dq=dq, p=pr)["distance"]
        shift = self.reset_map(m).parametric(q=q, dq=dq, p=pr)["anchor_shift"]
        slope = pr[self.model.param_names.index("slope")]
        return ca.dot(ca.vertcat(ca.cos(slope), -ca.sin(slope)), shift)

    def _cycle_block(self, ix: dict[str, np.ndarray], p: ca.SX) -> Block:
        """The whole cycle: its advance ``s`` (the anchor's advances at the resets), the
        average speed and the total duration (rows and bounds: :data:`CYCLE`)."""
        L = self.layout
        pr = p[: self.n_p_robot]
        n = L.n_domains
        xs = [ca.SX.sym(f"xN{d}", L.nx) for d in range(n)]
        Ts = [ca.SX.sym(f"T{d}") for d in range(n)]
        svar = ca.SX.sym("s")
        total = sum(Ts[1:], Ts[0])
        out = self._assemble(
            "cycle",
            {
                "step": svar
                - sum(
                    (self._advance(m, x, pr) for m, x in zip(L.mesh[1:], xs[1:])),
                    self._advance(L.mesh[0], xs[0], pr),
                ),
                "speed": svar / total,
                "duration": total,
            },
        )
        idx = SparseNLP.instances(
            *[ix[m.key("X")][:, -1] for m in L.mesh],
            ix["s"].ravel(),
            *[ix[m.key("T")].ravel() for m in L.mesh],
        )
        return Block("cycle", self._block_fn("cycle", [*xs, svar, *Ts], p, out), idx)

    def _hzd_block(self, ix: dict[str, np.ndarray], hz_idx: list[np.ndarray], p: ca.SX) -> Block:
        """HZD boundary conditions (one domain)."""
        model, L, sch = self.model, self.layout, self.scheme
        nq, nx = L.nq, L.nx
        P = model.parametric
        pr = p[: self.n_p_robot]
        xN, x0s = ca.SX.sym("xN", nx), ca.SX.sym("x0", nx)
        qN, dqN = xN[:nq], xN[nq:]
        alpha, theta = self._hzd_syms()
        th0, dth0 = self.phase_function(x0s[:nq], x0s[nq:], pr)
        thN, _ = self.phase_function(qN, dqN, pr)
        # delta_zero^2 = (sigma+ / sigma-)^2, sigma the angular momentum about the
        # stance foot (conserved about the impacting foot, which becomes the stance
        # foot after the relabelling).
        origin = ca.DM.zeros(2)
        sig_plus = P["angular_momentum"](q=x0s[:nq], dq=x0s[nq:], about=origin, p=pr)["H"]
        sig_minus = P["angular_momentum"](q=qN, dq=dqN, about=origin, p=pr)["H"]
        rows = {
            "theta_start": theta[0] - th0,
            "theta_end": theta[1] - thN,
            "delta2": (sig_plus / sig_minus) ** 2,
        }
        if not sch.hzd_rates_at_knots:
            rows["output_rate"] = ca.DM(model.B).T @ x0s[nq:] - bezier_derivative(
                alpha, 0.0
            ) * dth0 / (theta[1] - theta[0])
        out = self._assemble("hzd", rows)
        idx = SparseNLP.instances(ix["X"][:, 0], ix["X"][:, -1], *hz_idx)
        return Block("hzd", self._block_fn("hzd", [x0s, xN, alpha, theta], p, out), idx)

    def _objective(self, ix: dict[str, np.ndarray], p: ca.SX) -> Block:
        """The cost: the running costs' integrals over the cycle (per distance)."""
        model, L = self.model, self.layout
        pr = p[: self.n_p_robot]
        svar = ca.SX.sym("s")
        if L.multi:
            cNs = [ca.SX.sym(f"cN{d}") for d in range(L.n_domains)]
            cN = sum(cNs[1:], cNs[0])
        else:
            cNs = [ca.SX.sym("cN")]
            cN = cNs[0]
        if self.spec.cost == "torque_squared_per_distance":
            f = cN / svar
        elif self.spec.cost == "cost_of_transport":
            f = cN / (self.total_mass_expr(pr) * pr[model.param_names.index("g")] * svar)
        else:
            f = cN
        idx = SparseNLP.instances(*[ix[m.key("c")][:, -1] for m in L.mesh], ix["s"].ravel())
        return Block("objective", self._block_fn("objective", [*cNs, svar], p, f), idx)

    def sparse_nlp(self) -> SparseNLP:
        blocks, obj = self.blocks()
        nlp = SparseNLP(self.layout.n_w, self.n_p, blocks, obj)
        expected = [(name, shape) for name, shape in self.layout.con_blocks]
        got = [(b.name, (b.n_rows, b.n_instances)) for b in blocks]
        if expected != got:  # pragma: no cover - a layout bug
            raise AssertionError(f"constraint layout mismatch: {expected} != {got}")
        return nlp

    def phase_numeric(self, q: np.ndarray, dq: np.ndarray, p: np.ndarray) -> tuple[float, float]:
        """Phase and its rate at one state (numbers)."""
        th, rate = self.phase_function(q, dq, p)
        return float(th), float(rate)
