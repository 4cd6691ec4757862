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

import functools
import hashlib
import importlib.util
import json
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
    "TERMINAL",
    "TERMINAL_ROWS",
    "BoundContext",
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
    """

    model: BipedModel
    spec: GaitSpec
    layout: Layout
    points: np.ndarray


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
    lo = np.full((1, c.layout.N + 1), -inf)
    lo[0, 0] = 0.0  # c_0 = 0
    return lo


def _cost_upper(c: BoundContext) -> np.ndarray:
    hi = np.full((1, c.layout.N + 1), inf)
    hi[0, 0] = 0.0
    return hi


def _height_bounds(c: BoundContext) -> tuple[np.ndarray, np.ndarray]:
    """Swing-foot height at the block's points: clearance, lift-off, touch-down, mid-step."""
    spec, L, ti = c.spec, c.layout, c.points
    n = ti.size
    lo = np.full(n, -inf if spec.min_clearance is None else spec.min_clearance)
    hi = np.full(n, inf)
    lo[ti == 0] = -inf  # lift-off: the trailing foot starts on the ground
    last = L.n_points - 1
    lo[ti == last] = hi[ti == last] = 0.0  # touch-down
    if spec.mid_step_clearance is not None:
        times = L.scheme.point_times(L.N)
        mid = int(np.argmin(np.abs(times - 0.5)))
        floor = -inf if spec.min_clearance is None else spec.min_clearance
        lo[ti == mid] = max(floor, spec.mid_step_clearance)
    return lo[None, :], hi[None, :]


def _joint_limits(c: BoundContext, side: int) -> np.ndarray:
    return np.array(
        [[c.spec.joint_limits.get(name, (-inf, inf))[side]] for name in c.model.joint_names]
    ).reshape(-1, 1)


def _friction_upper(c: BoundContext) -> float:
    """Friction-cone rows ``|F_t| - mu F_n <= 0`` (none without a friction coefficient)."""
    return inf if c.spec.mu is None else 0.0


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


@dataclass(frozen=True)
class Layout:
    """Where each block of variables and constraints lives, and their bounds (pure numbers)."""

    nq: int
    nu: int
    N: int
    scheme: Scheme
    hzd_degree: int | None
    n_joints: int
    n_slack: int = 0

    # -------------------------------------------------------------- sizes
    @property
    def nx(self) -> int:
        return 2 * self.nq

    @property
    def n_points(self) -> int:
        """Time-ordered points with a state (midpoints included)."""
        return self.scheme.n_points(self.N)

    @property
    def n_xvars(self) -> int:
        """Points whose state is a decision variable."""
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
            return ("y", "dy", "dtheta") if block == "points" else ("dtheta",)
        return ("y", "dtheta")

    # ---------------------------------------------------------- variables
    @cached_property
    def variables(self) -> tuple[Variable, ...]:
        """The decision-variable blocks, in order, with their bounds."""
        nq, nu, ns, N = self.nq, self.nu, self.n_slack, self.N
        out = [
            Variable("X", (self.nx, self.n_xvars), _state_lower, _state_upper),
            Variable(
                "U",
                (nu + ns, self.n_controls),
                lambda c: np.vstack([-_torque_limit(c), np.zeros((ns, 1))]),
                lambda c: np.vstack([_torque_limit(c), np.full((ns, 1), inf)]),
            ),
            Variable("A", (nq, self.n_controls), -inf, inf),
            Variable("T", (1, 1), lambda c: _duration(c)[0], lambda c: _duration(c)[1]),
            Variable("c", (1, N + 1), _cost_lower, _cost_upper),
            Variable("s", (1, 1), lambda c: _step(c)[0], lambda c: _step(c)[1]),
            Variable("impact", (nq + 4, 1), -inf, inf),
        ]
        if self.hzd_degree is not None:
            out += [
                Variable("alpha", (nu, self.hzd_degree + 1), -inf, inf),
                Variable("theta", (2, 1), -inf, inf),
            ]
        return tuple(out)

    @cached_property
    def var_blocks(self) -> list[tuple[str, tuple[int, int]]]:
        return [(v.name, v.shape) for v in self.variables]

    # -------------------------------------------------------- constraints
    def block_points(self, block: str) -> np.ndarray:
        """Indices (in the time-ordered points) of a point block's instances."""
        sch, N = self.scheme, self.N
        if block == "points":
            return sch.collocated_points(N)
        if block == "midpoints":
            return sch.midpoints(N)
        if block == "start":
            return sch.start_points(N)
        raise KeyError(block)

    def _state_rows(self, block: str) -> list[Rows]:
        """Height, joint angles, and the block's virtual-constraint rows."""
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
        rows = [Rows("dynamics", self.nq, 0.0, 0.0), *self._state_rows(block)]
        rows += [
            Rows("normal_force", 1, lambda c: c.spec.min_normal_force, inf),
            Rows("friction", 2, -inf, _friction_upper),
        ]
        if self.n_slack:
            rows.append(Rows("slack", self.n_slack, 0.0, inf))
        if block == "midpoints":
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
        if block == "intervals":
            d = self.scheme.defect_rows(self.nx)
            return (Rows("defects", d, 0.0, 0.0), Rows("cost", 1, 0.0, 0.0))
        if block == "start":
            return tuple(self._state_rows(block))
        if block in ("points", "midpoints"):
            return tuple(self._point_rows(block))
        if block == "impact":
            return (
                Rows("momentum", self.nq + 2, 0.0, 0.0),
                Rows("contact", 2, 0.0, 0.0),
                Rows("periodicity", self.nx, 0.0, 0.0),
            )
        if block == "terminal":
            return TERMINAL
        if block == "hzd":
            rows = [Rows("theta_start", 1, 0.0, 0.0), Rows("theta_end", 1, 0.0, 0.0)]
            if not self.scheme.hzd_rates_at_knots:
                rows.append(Rows("output_rate", self.nu, 0.0, 0.0))
            rows.append(Rows("delta2", 1, -inf, _max_delta2))
            return tuple(rows)
        raise KeyError(block)

    @cached_property
    def con_names(self) -> tuple[str, ...]:
        """The constraint blocks, in order."""
        N = self.N
        names = ["intervals"]
        if self.scheme.start_points(N).size:
            names.append("start")
        names.append("points")
        if self.scheme.midpoints(N).size:
            names.append("midpoints")
        names += ["impact", "terminal"]
        if self.hzd_degree is not None:
            names.append("hzd")
        return tuple(names)

    def n_instances(self, block: str) -> int:
        if block == "intervals":
            return self.N
        if block in ("start", "points", "midpoints"):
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
            ctx = BoundContext(model, spec, self, np.arange(v.shape[1]))
            lbx[v.name], ubx[v.name] = np.empty(v.shape), np.empty(v.shape)
            _fill(lbx[v.name], v.lower, ctx)
            _fill(ubx[v.name], v.upper, ctx)
        lbg, ubg = {}, {}
        for name, shape in self.con_blocks:
            ctx = BoundContext(model, spec, self, self._instance_points[name])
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
            if name in ("start", "points", "midpoints")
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
    ):
        spec = importlib.util.find_spec(name)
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
        "N": spec.intervals,
        "hzd": None if spec.hzd is None else [spec.hzd.bezier_degree, spec.hzd.phase],
        "cost": cost,
        "cot_regularization": spec.cot_regularization if cost == "cost_of_transport" else 0.0,
    }
    return [json.dumps(parts, sort_keys=True)]


def structure_hash(model: BipedModel, spec: GaitSpec) -> str:
    """A short hash of :func:`structure_key` (plus the identity of a callable cost)."""
    h = hashlib.sha256("".join(structure_key(model, spec)).encode())
    if not isinstance(spec.cost, str):
        h.update(str(id(spec.cost)).encode())
    return h.hexdigest()[:24]


def make_layout(model: BipedModel, spec: GaitSpec) -> Layout:
    """The layout of ``spec``'s NLP for ``model`` (no symbolic work)."""
    return Layout(
        nq=model.nq,
        nu=model.nu,
        N=spec.intervals,
        scheme=spec.scheme,
        hzd_degree=None if spec.hzd is None else spec.hzd.bezier_degree,
        n_joints=len(model.joint_names),
        n_slack=model.nu if spec.cost == "cost_of_transport" else 0,
    )


class Transcription:
    """Builds the symbolic NLP of a gait problem's structure.

    Parameters
    ----------
    model : BipedModel
        The robot model (its parametric functions are used).
    spec : GaitSpec
        Only the structural fields matter here.
    """

    def __init__(self, model: BipedModel, spec: GaitSpec) -> None:
        self.model = model
        self.spec = spec
        self.layout = make_layout(model, spec)
        self.scheme = self.layout.scheme
        self.n_p_robot = len(model.param_names)
        #: NLP parameters: the robot's parameters, then the friction coefficient.
        self.n_p = self.n_p_robot + 1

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
        self, x: ca.SX, u: ca.SX, a: ca.SX, hz: list[ca.SX], p: ca.SX, block: str
    ) -> ca.SX:
        model, L = self.model, self.layout
        P = model.parametric
        pr = p[: self.n_p_robot]
        mu = p[self.n_p_robot]
        q, dq = x[: L.nq], x[L.nq :]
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
        if block == "midpoints":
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
        """The constraint blocks and the objective block."""
        model, L, sch = self.model, self.layout, self.scheme
        nq, nx, N = L.nq, L.nx, L.N
        nu = L.nu + L.n_slack  # the control vector: torques, then slacks
        p = ca.SX.sym("p", self.n_p)
        Lc = self.running_cost_function
        ix = {name: L.index(name) for name, _ in L.var_blocks}
        hz_idx = [] if L.hzd_degree is None else [ix["alpha"].ravel(order="F"), ix["theta"].ravel()]
        inst = SparseNLP.instances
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
        cols = [ix["X"][:, j] for j in xcols]
        cols += [ix["U"][:, j] for j in ucols]
        cols += [ix["A"][:, j] for j in ucols]
        idx = inst(*cols, ix["T"].ravel(), ix["c"][:, k], ix["c"][:, k + 1])
        out = self._assemble("intervals", {"defects": d, "cost": c1 - c0 - cost})
        blocks.append(Block("intervals", self._block_fn("intervals", parts, p, out), idx))

        hz = self._hzd_syms()
        # Points with a state variable but no control (Radau's first point).
        if "start" in L.con_names:
            x = ca.SX.sym("x", nx)
            out = self._assemble("start", self._state_rows(x, hz, p, "start"))
            j = sch.state_columns(N, L.block_points("start"))
            idx = inst(ix["X"][:, j], *hz_idx)
            blocks.append(Block("start", self._block_fn("start", [x, *hz], p, out), idx))

        # Control points at state variables.
        x, u, a = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("a", nq)
        out = self._point_rows(x, u, a, hz, p, "points")
        pts = L.block_points("points")
        jx, ju = sch.state_columns(N, pts), sch.control_columns(N, pts)
        idx = inst(ix["X"][:, jx], ix["U"][:, ju], ix["A"][:, ju], *hz_idx)
        blocks.append(Block("points", self._block_fn("points", [x, u, a, *hz], p, out), idx))

        # Midpoints: controls at states the scheme reconstructs from the knots.
        if "midpoints" in L.con_names:
            x0, x1 = ca.SX.sym("x0", nx), ca.SX.sym("x1", nx)
            a0, a1 = ca.SX.sym("a0", nq), ca.SX.sym("a1", nq)
            um, am = ca.SX.sym("um", nu), ca.SX.sym("am", nq)
            xm = sch.midpoint_state(x0, x1, fvec(x0, a0), fvec(x1, a1), T / N)
            out = self._point_rows(xm, um, am, hz, p, "midpoints")
            kx, ku = sch.midpoint_stencil(N)
            jm = sch.control_columns(N, L.block_points("midpoints"))
            idx = inst(
                ix["X"][:, kx[0]],
                ix["X"][:, kx[1]],
                ix["A"][:, ku[0]],
                ix["A"][:, ku[1]],
                ix["T"].ravel(),
                ix["U"][:, jm],
                ix["A"][:, jm],
                *hz_idx,
            )
            fn = self._block_fn("midpoints", [x0, x1, a0, a1, T, um, am, *hz], p, out)
            blocks.append(Block("midpoints", fn, idx))

        # Impact and periodicity.
        P = model.parametric
        pr = p[: self.n_p_robot]
        xN, x0s = ca.SX.sym("xN", nx), ca.SX.sym("x0", nx)
        imp = ca.SX.sym("imp", nq + 4)
        qN, dqN = xN[:nq], xN[nq:]
        dqe_plus, impulse = imp[: nq + 2], imp[nq + 2 :]
        Me = P["M_e"](q=qN, p=pr)["M_e"]
        E = P["E"](q=qN, p=pr)["E"]
        R = ca.DM(model.R)
        out = self._assemble(
            "impact",
            {
                "momentum": Me @ (dqe_plus - ca.vertcat(dqN, 0, 0)) - E.T @ impulse,
                "contact": E @ dqe_plus,
                "periodicity": x0s - ca.vertcat(R @ qN, R @ dqe_plus[:nq]),
            },
        )
        idx = inst(ix["X"][:, -1], ix["impact"].ravel(), ix["X"][:, 0])
        blocks.append(Block("impact", self._block_fn("impact", [xN, imp, x0s], p, out), idx))

        # Terminal conditions (rows and bounds: TERMINAL).
        svar = ca.SX.sym("s")
        sw = P["swing_foot"](q=qN, dq=dqN, p=pr)
        slope = pr[model.param_names.index("slope")]
        mu = p[self.n_p_robot]
        n_ground = ca.vertcat(ca.sin(slope), ca.cos(slope))
        t_ground = ca.vertcat(ca.cos(slope), -ca.sin(slope))
        In = ca.dot(n_ground, impulse)
        It = ca.dot(t_ground, impulse)
        out = self._assemble(
            "terminal",
            {
                "step": svar - sw["distance"],
                "speed": svar / T,
                "height_rate": sw["height_rate"],
                "liftoff": ca.dot(n_ground, dqe_plus[nq:]),
                "impulse_normal": In,
                "impulse_friction+": It - mu * In,
                "impulse_friction-": -It - mu * In,
            },
        )
        idx = inst(ix["X"][:, -1], ix["impact"].ravel(), ix["s"].ravel(), ix["T"].ravel())
        blocks.append(
            Block("terminal", self._block_fn("terminal", [xN, imp, svar, T], p, out), idx)
        )

        # HZD boundary conditions.
        if L.hzd_degree is not None:
            alpha, theta = hz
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
            idx = inst(ix["X"][:, 0], ix["X"][:, -1], *hz_idx)
            blocks.append(Block("hzd", self._block_fn("hzd", [x0s, xN, alpha, theta], p, out), idx))

        # Objective.
        cN = ca.SX.sym("cN")
        if self.spec.cost == "torque_squared_per_distance":
            f = cN / svar
        elif self.spec.cost == "cost_of_transport":
            f = cN / (self.total_mass_expr(pr) * pr[model.param_names.index("g")] * svar)
        else:
            f = cN
        obj = Block(
            "objective",
            self._block_fn("objective", [cN, svar], p, f),
            inst(ix["c"][:, -1], ix["s"].ravel()),
        )
        return blocks, obj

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
