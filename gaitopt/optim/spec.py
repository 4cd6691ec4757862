"""Gait problem specifications: frozen, validated, serialisable data.

A :class:`GaitSpec` declares a periodic single-support walking gait: what the
step must achieve (step length, average speed, duration), what it costs,
which bounds hold, how it is transcribed and how Ipopt solves it. Fields that
need the model to be checked (coordinate and joint names) are checked by
:func:`gaitopt.optimize_gait`.

Example
-------
>>> spec = GaitSpec(step_length=0.5, duration=0.6, torque_limit=150.0,
...                 angle_limits={"torso": (-0.3, 0.3)},
...                 joint_limits={"stance_knee": (0.0, 3.0), "swing_knee": (0.0, 3.0)})
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util.validate import (
    WrongType,
    boolean,
    choice,
    integer,
    interval,
    is_number,
    mapping_keys,
    number,
    sequence,
    show,
)
from ..hybrid import HybridGait
from ..model.biped import BipedModel
from .schemes import SCHEMES, Scheme, make_scheme

__all__ = ["COSTS", "HZD", "GaitSpec", "SolverOptions", "StabilityCheck"]

#: Built-in cost functionals.
COSTS = ("torque_squared_per_distance", "torque_squared", "cost_of_transport")
#: The phase variables of :meth:`gaitopt.model.biped.BipedModel.phase_variable`.
PHASES = BipedModel.PHASES
#: Controllers a :class:`StabilityCheck` can name (``gaitopt.controllers``, default gains).
STABILITY_CONTROLLERS = ("computed-torque", "pd")
LINEAR_SOLVERS = ("mumps", "ma27", "ma57", "ma77", "ma86", "ma97", "pardiso", "spral")


@dataclass(frozen=True)
class HZD:
    """Hybrid-zero-dynamics virtual constraints on the actuated coordinates.

    The outputs ``y = B^T q - b(s; alpha)`` vanish along the step, where
    ``B^T q`` are the actuated joints' relative angles, ``b`` is a Bezier
    polynomial of degree ``bezier_degree`` whose coefficients ``alpha`` are
    decision variables, and ``s = (theta(q) - theta_plus) / (theta_minus -
    theta_plus)`` is the normalised phase, monotonic in [0, 1] over the step.

    Parameters
    ----------
    bezier_degree : int
        Degree ``M`` of the Bezier polynomials, 3 to 10 (default 5).
    phase : str
        The phase variable ``theta(q)``: ``"hip_position"`` (default), the
        hip's distance from the stance foot along the ground; or
        ``"stance_leg_angle"``, the angle of the line from the stance foot to
        the hip from the ground normal (positive when the hip is ahead).
    max_delta2 : float, optional
        Upper bound on ``delta_zero^2``, the slope of the restricted Poincare
        map of the zero dynamics (Westervelt, Grizzle and Koditschek, IEEE
        TAC 2003), in (0, 1). On the zero dynamics the angular momentum about
        the stance foot, ``sigma``, is the one velocity left, and the impact
        scales it by ``delta_zero = sigma+ / sigma-``; in the coordinate
        ``zeta = sigma^2 / 2`` the restricted map is ``zeta -> delta_zero^2
        zeta - V_zero(theta-)``, so ``delta_zero^2`` is its eigenvalue. The
        NLP bounds ``(sigma(x+) / sigma(x-))^2`` at its own post- and
        pre-impact states. With the step's periodicity (which makes the gait
        the map's fixed point, ``zeta* = zeta(x-) > 0``) and the
        non-decreasing phase, a bound below 1 is the condition that the fixed
        point exists and is exponentially stable on the zero dynamics.
        ``None`` (default): not bounded (``delta_zero^2`` is still reported,
        ``metrics["hzd_delta2"]``). The bound is a number of the NLP, not its
        structure: one compiled NLP serves every bound.
    """

    bezier_degree: int = 5
    phase: str = "hip_position"
    max_delta2: float | None = None

    def __post_init__(self) -> None:
        degree = integer("hzd.bezier_degree", self.bezier_degree)
        if not 3 <= degree <= 10:
            raise ValueError(f"hzd.bezier_degree: must lie in [3, 10], got {degree}")
        object.__setattr__(self, "bezier_degree", degree)
        if not isinstance(self.phase, str) or self.phase not in PHASES:
            raise ValueError(
                f"hzd.phase: must be one of {', '.join(PHASES)}, got {show(self.phase)}"
            )
        if self.max_delta2 is not None:
            bound = number(
                "hzd.max_delta2", self.max_delta2, lo=0.0, hi=1.0, lo_open=True, hi_open=True
            )
            object.__setattr__(self, "max_delta2", bound)


@dataclass(frozen=True)
class StabilityCheck:
    """How :func:`gaitopt.optimize_gait` evaluates the stability of the gait it found.

    The evaluation is part of the result: ``gait.stability`` (a
    :class:`gaitopt.optim.stability.StabilityReport`), its numbers in
    ``gait.metrics`` (``stability_radius``, ``stability_stable``, ...) and the
    gait file's ``/stability`` group.

    - HZD gaits: the restricted Poincare map of the zero dynamics
      (:func:`gaitopt.restricted_map`): ``delta_zero^2`` and its fixed point,
      compared with the gait's own. It holds for every controller that keeps
      the virtual constraints (output dynamics faster than a step), and costs
      milliseconds. With ``closed_loop=True`` also the eigenvalues below.
    - Free gaits: the eigenvalues of the Poincare map of the closed loop
      under ``controller`` tracking the gait (:func:`gaitopt.find_limit_cycle`
      from the gait's post-impact state).

    Parameters
    ----------
    controller : {"computed-torque", "pd"}
        The closed loop's controller, with its default gains (default
        computed torque).
    closed_loop : bool, optional
        Compute the closed loop's Poincare eigenvalues; ``None`` (default):
        for free gaits only.
    method : {"gait", "cycle"}
        How the closed loop's eigenvalues are found. ``"gait"`` (default):
        the Jacobian of the return map at the gait's post-impact state, by
        central differences of one-step runs of the simulator (RK4 at 1 ms),
        about a second. ``"cycle"``: Newton's method on the return map to the
        closed loop's own cycle near the gait, with the adaptive integrator
        (:func:`gaitopt.find_limit_cycle`), tens of seconds; the two agree to
        about 1e-4 where the controller tracks the gait.
    max_radius : float
        The gait is stable when the spectral radius (``delta_zero^2`` of the
        restricted map, ``max |lambda|`` of the closed loop) is below this, in
        (0, 1] (default 1).
    enforce : bool
        When the gait found is not stable, solve again with what stabilises it
        and return that gait (default False): a free gait is re-solved under
        the HZD restriction ``HZD(bezier_degree, max_delta2=0.9 max_radius)``,
        warm-started from the free gait; an HZD gait with ``max_delta2 = 0.9
        max_radius``. The result's message says so; if that fails too, the
        first gait is returned with its report.
    bezier_degree : int
        The Bezier degree of that HZD restriction, 3 to 10 (default 5).
    """

    controller: str = "computed-torque"
    closed_loop: bool | None = None
    method: str = "gait"
    max_radius: float = 1.0
    enforce: bool = False
    bezier_degree: int = 5

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(
            self,
            "controller",
            choice("stability.controller", self.controller, STABILITY_CONTROLLERS),
        )
        if self.closed_loop is not None:
            s(self, "closed_loop", boolean("stability.closed_loop", self.closed_loop))
        s(self, "method", choice("stability.method", self.method, ("gait", "cycle")))
        radius = number("stability.max_radius", self.max_radius, lo=0.0, hi=1.0, lo_open=True)
        s(self, "max_radius", radius)
        s(self, "enforce", boolean("stability.enforce", self.enforce))
        s(
            self,
            "bezier_degree",
            integer("stability.bezier_degree", self.bezier_degree, lo=3, hi=10),
        )

    def wants_closed_loop(self, hzd: bool) -> bool:
        """Whether the closed loop's eigenvalues are computed for an HZD (or a free) gait."""
        return (not hzd) if self.closed_loop is None else bool(self.closed_loop)


@dataclass(frozen=True)
class SolverOptions:
    """How Ipopt solves the gait problem.

    Parameters
    ----------
    tol : float
        Ipopt's convergence tolerance (``tol``), > 0 (default 1e-8).
    constr_viol_tol : float
        Ipopt's constraint violation tolerance, > 0 (default 1e-8).
    max_iter : int
        Maximum iterations, >= 1 (default 500).
    max_cpu_time : float
        CPU-time limit in seconds, > 0 (default 60).
    linear_solver : str
        Ipopt's linear solver (default ``"mumps"``; the HSL solvers need
        Ipopt's HSL library).
    compile : {"auto", "yes", "no"}
        Run the NLP functions as compiled C (cached on disk by problem
        structure) or in the CasADi virtual machine. ``"auto"`` (the default)
        compiles when a C compiler is found, in the background: the first
        solve of a structure whose C is not in the cache runs in the virtual
        machine at once, and later solves load the compiled code once it is
        ready. ``"yes"`` compiles first and then solves (the first solve
        waits for the compiler). ``"no"`` never compiles. The environment
        variable ``GAITOPT_NLP_COMPILE`` (``auto``, ``yes`` or ``no``)
        overrides this field for every solve.
    print_level : int
        Ipopt's print level, 0 to 12 (default 0: silent).
    mu_strategy : {"adaptive", "monotone"}
        Ipopt's barrier update (default ``"adaptive"``).
    mu_oracle : {"loqo", "quality-function", "probing"}
        How the adaptive barrier update picks the barrier parameter in a
        solve from the generic guess (default ``"loqo"``; warm starts keep
        Ipopt's ``"quality-function"``). Measured on eight cold-start
        families (the three presets' default gaits, the five_link HZD gait,
        and coarse and fine speed sweeps of five_link and RABBIT): LOQO took
        6 % less wall time in total than Ipopt's default and a third less on
        the five_link default gait (23 iterations instead of 27); probing
        was faster on single gaits but 3.3x slower on a coarse sweep.
    """

    tol: float = 1e-8
    constr_viol_tol: float = 1e-8
    max_iter: int = 500
    max_cpu_time: float = 60.0
    linear_solver: str = "mumps"
    compile: str = "auto"
    print_level: int = 0
    mu_strategy: str = "adaptive"
    mu_oracle: str = "loqo"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "tol", number("solver.tol", self.tol, lo=0.0, lo_open=True))
        s(
            self,
            "constr_viol_tol",
            number("solver.constr_viol_tol", self.constr_viol_tol, lo=0.0, lo_open=True),
        )
        s(self, "max_iter", integer("solver.max_iter", self.max_iter, lo=1))
        s(
            self,
            "max_cpu_time",
            number("solver.max_cpu_time", self.max_cpu_time, lo=0.0, lo_open=True),
        )
        if not isinstance(self.linear_solver, str) or self.linear_solver not in LINEAR_SOLVERS:
            raise ValueError(
                f"solver.linear_solver: must be one of {', '.join(LINEAR_SOLVERS)}, "
                f"got {show(self.linear_solver)}"
            )
        if isinstance(self.compile, (bool, np.bool_)):
            raise WrongType(
                "solver.compile: must be 'auto', 'yes' or 'no' (a string), got "
                f"{show(self.compile)}"
            )
        if not isinstance(self.compile, str) or self.compile not in ("auto", "yes", "no"):
            raise ValueError(
                f"solver.compile: must be 'auto', 'yes' or 'no', got {show(self.compile)}"
            )
        level = integer("solver.print_level", self.print_level)
        if not 0 <= level <= 12:
            raise ValueError(f"solver.print_level: must be an integer in [0, 12], got {level}")
        s(self, "print_level", level)
        if not isinstance(self.mu_strategy, str) or self.mu_strategy not in (
            "adaptive",
            "monotone",
        ):
            raise ValueError(
                "solver.mu_strategy: must be 'adaptive' or 'monotone', "
                f"got {show(self.mu_strategy)}"
            )
        if not isinstance(self.mu_oracle, str) or self.mu_oracle not in (
            "loqo",
            "quality-function",
            "probing",
        ):
            raise ValueError(
                "solver.mu_oracle: must be 'loqo', 'quality-function' or 'probing', "
                f"got {show(self.mu_oracle)}"
            )


@dataclass(frozen=True)
class GaitSpec:
    """A periodic single-support walking gait problem.

    What the step achieves (give at least one of ``step_length`` and
    ``speed``; the slope comes from the robot):

    step_length : float, optional
        Distance along the ground from the stance foot to the swing foot at
        impact, m, > 0.
    speed : float, optional
        Average speed, step length over duration, m/s, > 0.
    duration : float, optional
        Fixed step duration, s, > 0. ``None`` (default) leaves it free
        within ``duration_bounds``; with both ``step_length`` and ``speed``
        given it is their ratio.
    duration_bounds : (float, float)
        Bounds of a free duration, s (default (0.2, 2.0)).

    Cost (``cost``):

    ``"torque_squared_per_distance"`` (default)
        ``(1 / step length) * int sum u_i^2 dt`` (Westervelt et al.).
    ``"torque_squared"``
        ``int sum u_i^2 dt``.
    ``"cost_of_transport"``
        Positive mechanical work of the actuators over ``m g`` times the
        step length. The positive part of each actuator's power is a slack
        variable ``S >= 0, S >= u * dphi`` (exact, and better conditioned
        than a smoothed ``max``), plus ``cot_regularization * int sum u^2
        dt`` in the numerator so the optimum is not impulsive.
    a callable
        ``cost(q, dq, u)`` returning a CasADi scalar integrand; the cost is
        its integral over the step. Not serialisable.

    Bounds:

    torque_limit : float or sequence of float
        ``|u_j| <= limit`` N m, per actuated joint or one for all (default
        150; ``inf`` for none).
    angle_limits : mapping of str to (float, float)
        Absolute-angle bounds by coordinate (link) name, rad; links not
        named get ``default_angle_limits``.
    default_angle_limits : (float, float)
        Default absolute-angle bounds, rad (default (-pi/2, pi/2)).
    velocity_limit : float
        ``|dq_i| <= limit`` rad/s for every link (default 10).
    joint_limits : mapping of str to (float, float)
        Bounds on relative joint angles (child minus parent) by joint name,
        rad; e.g. ``{"stance_knee": (0, 3)}`` keeps a knee from
        hyperextending.
    min_clearance : float or None
        Swing-foot height above the ground at every collocation point but
        the first and last, m (default 0). ``None`` drops the constraint (the
        usual idealisation for walkers without knees, whose swing foot
        touches the ground as the legs pass each other).
    mid_step_clearance : float, optional
        Minimum swing-foot height at mid-step, m. It bounds point-foot steps
        only (the gait of ``hybrid=None``, the steps of ``hybrid`` pinned on
        ``feet[0]``); a ``hybrid`` cycle of contact domains alone refuses it
        (their free points keep each :class:`~gaitopt.hybrid.Domain`'s
        ``clearance``).
    mu : float, optional
        Friction coefficient of the stance foot's cone and of the impact
        impulse (default 0.8; ``None`` for no friction constraint).
    min_normal_force : float
        Lower bound on the stance foot's normal force, N (default 1).
    min_impact_velocity : float
        The swing foot's downward speed at impact is at least this, m/s
        (default 0.01).

    Transcription:

    transcription : {"hermite-simpson", "trapezoidal", "radau"}
        Collocation scheme (default Hermite-Simpson).
    intervals : int
        Number of mesh intervals ``N``, 2 to 500 (default 20).
    degree : int
        Radau degree ``d`` (default 3).
    hzd : HZD, optional
        Virtual constraints; ``None`` (default) for a free trajectory.
    solver : SolverOptions
        Ipopt settings.
    cot_regularization : float
        Weight of the torque-squared term in the cost of transport,
        J / (N^2 m^2 s), >= 0 (default 1e-3).

    Contact phases:

    hybrid : HybridGait, optional
        The cycle of contact domains the gait steps through
        (:class:`gaitopt.hybrid.HybridGait`: domains, guards, resets), each
        domain with its own mesh and free duration, all in one NLP. ``None``
        (default): today's point-foot gait, the one-domain cycle
        ``HybridGait.point_foot(robot)`` (giving that cycle explicitly poses
        the same NLP). With several domains, ``step_length`` is the cycle's
        advance and ``duration`` its total duration.
    domain_intervals : tuple of int, optional
        Mesh intervals of each domain of ``hybrid``, 2 to 500 each, one per
        domain; ``None`` (default): ``intervals`` for every domain.
    domain_durations : tuple of (float, float), optional
        Bounds of each domain's duration, s, one pair per domain of ``hybrid``
        (a heel-toe cycle left free may shrink a phase to nothing); ``None``
        (default): from 1 ms to ``duration_bounds[1]`` each.
        The one-domain point-foot cycle (``HybridGait.point_foot``), which is
        today's step, refuses it: ``duration_bounds`` bounds its duration.

    Result:

    stability : StabilityCheck, optional
        Evaluate the stability of the gait found (and optionally enforce it);
        ``None`` (default) skips it. Not part of the NLP's structure.
    derived : mapping of str to str
        Information only: the fields derived from the robot's size, each with
        how (:func:`gaitopt.optim.defaults.default_spec` fills it). It does not
        change the problem, and two specs that differ only in it are equal.
    """

    step_length: float | None = None
    speed: float | None = None
    duration: float | None = None
    duration_bounds: tuple[float, float] = (0.2, 2.0)
    cost: str | Callable[..., Any] = "torque_squared_per_distance"
    torque_limit: float | tuple[float, ...] = 150.0
    angle_limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    default_angle_limits: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    velocity_limit: float = 10.0
    joint_limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    min_clearance: float | None = 0.0
    mid_step_clearance: float | None = None
    mu: float | None = 0.8
    min_normal_force: float = 1.0
    min_impact_velocity: float = 0.01
    transcription: str = "hermite-simpson"
    intervals: int = 20
    degree: int = 3
    hzd: HZD | None = None
    solver: SolverOptions = field(default_factory=SolverOptions)
    cot_regularization: float = 1e-3
    stability: StabilityCheck | None = None
    hybrid: HybridGait | None = None
    domain_intervals: tuple[int, ...] | None = None
    domain_durations: tuple[tuple[float, float], ...] | None = None
    derived: Mapping[str, str] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        if self.step_length is None and self.speed is None:
            raise ValueError("step_length, speed: give at least one of them")
        if self.step_length is not None:
            s(self, "step_length", number("step_length", self.step_length, lo=0.0, lo_open=True))
        if self.speed is not None:
            s(self, "speed", number("speed", self.speed, lo=0.0, lo_open=True))
        s(
            self,
            "duration_bounds",
            interval("duration_bounds", self.duration_bounds, allow_inf=False),
        )
        if self.duration_bounds[0] <= 0.0:
            raise ValueError(f"duration_bounds: must lie in (0, inf), got {self.duration_bounds}")
        if self.duration is not None:
            s(self, "duration", number("duration", self.duration, lo=0.0, lo_open=True))
            if self.step_length is not None and self.speed is not None:
                implied = self.step_length / self.speed
                if not math.isclose(implied, self.duration, rel_tol=1e-9):
                    raise ValueError(
                        f"duration: {self.duration} s contradicts step_length / speed = "
                        f"{implied:.6g} s; give two of the three"
                    )
        if isinstance(self.cost, str):
            if self.cost not in COSTS:
                raise ValueError(
                    f"cost: must be one of {', '.join(COSTS)} or a callable, got {show(self.cost)}"
                )
        elif callable(self.cost):
            _check_cost_signature(self.cost)
        else:
            raise WrongType(
                f"cost: must be one of {', '.join(COSTS)} or a callable cost(q, dq, u), "
                f"got {show(self.cost)}"
            )
        tl = self.torque_limit
        if is_number(tl) or isinstance(tl, (bool, np.bool_, str)) or tl is None:
            s(
                self,
                "torque_limit",
                number("torque_limit", tl, lo=0.0, lo_open=True, allow_inf=True),
            )
        else:
            vals = sequence(
                "torque_limit",
                tl,
                what="a number > 0 or a list or tuple of them (one per actuated joint)",
            )
            if not vals:
                raise ValueError("torque_limit: must be a number > 0 or a non-empty list, got []")
            s(
                self,
                "torque_limit",
                tuple(
                    number(f"torque_limit[{i}]", v, lo=0.0, lo_open=True, allow_inf=True)
                    for i, v in enumerate(vals)
                ),
            )
        s(self, "angle_limits", self._limits("angle_limits", self.angle_limits))
        s(self, "joint_limits", self._limits("joint_limits", self.joint_limits))
        s(
            self,
            "default_angle_limits",
            interval("default_angle_limits", self.default_angle_limits),
        )
        s(
            self,
            "velocity_limit",
            number("velocity_limit", self.velocity_limit, lo=0.0, lo_open=True, allow_inf=True),
        )
        if self.min_clearance is not None:
            s(self, "min_clearance", number("min_clearance", self.min_clearance, lo=0.0))
        if self.mid_step_clearance is not None:
            s(
                self,
                "mid_step_clearance",
                number("mid_step_clearance", self.mid_step_clearance, lo=0.0),
            )
            if self.min_clearance is None:
                raise ValueError("mid_step_clearance: needs min_clearance (got None)")
        if self.mu is not None:
            s(self, "mu", number("mu", self.mu, lo=0.0, lo_open=True))
        s(self, "min_normal_force", number("min_normal_force", self.min_normal_force, lo=0.0))
        s(
            self,
            "min_impact_velocity",
            number("min_impact_velocity", self.min_impact_velocity, lo=0.0),
        )
        if not isinstance(self.transcription, str) or self.transcription not in SCHEMES:
            raise ValueError(
                f"transcription: must be one of {', '.join(SCHEMES)}, "
                f"got {show(self.transcription)}"
            )
        for key, lo, hi in (("intervals", 2, 500), ("degree", 1, 9)):
            value = getattr(self, key)
            if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
                raise WrongType(f"{key}: must be an integer in [{lo}, {hi}], got {show(value)}")
            if not lo <= value <= hi:
                raise ValueError(f"{key}: must be an integer in [{lo}, {hi}], got {value}")
            s(self, key, int(value))
        if self.hzd is not None:
            s(self, "hzd", _nested("hzd", HZD, self.hzd, optional=True))
        s(self, "solver", _nested("solver", SolverOptions, self.solver))
        s(self, "cot_regularization", number("cot_regularization", self.cot_regularization, lo=0.0))
        if self.stability is not None:
            s(
                self,
                "stability",
                _nested("stability", StabilityCheck, self.stability, optional=True),
            )
        if self.hybrid is not None:
            s(self, "hybrid", _hybrid(self.hybrid))
        if self.domain_intervals is not None:
            s(self, "domain_intervals", self._domain_intervals(self.domain_intervals))
        if self.domain_durations is not None:
            s(self, "domain_durations", self._domain_durations(self.domain_durations))
        s(self, "derived", self._derived(self.derived))

    def _domain_intervals(self, value: Any) -> tuple[int, ...]:
        vals = sequence(
            "domain_intervals", value, what="a list or tuple of integers (one per domain)"
        )
        out = tuple(integer(f"domain_intervals[{i}]", v, lo=2, hi=500) for i, v in enumerate(vals))
        n = 1 if self.hybrid is None else len(self.hybrid.domains)
        if len(out) != n:
            raise ValueError(
                f"domain_intervals: {len(out)} values for {n} domain{'s' if n > 1 else ''} "
                f"of hybrid; give one per domain"
            )
        return out

    def _domain_durations(self, value: Any) -> tuple[tuple[float, float], ...]:
        vals = sequence(
            "domain_durations", value, what="a list or tuple of (low, high) pairs (one per domain)"
        )
        if self.hybrid is None:
            raise ValueError(
                "domain_durations: bounds each domain of a hybrid cycle; without hybrid the "
                "step's duration is bounded by duration_bounds"
            )
        out = []
        for i, v in enumerate(vals):
            lo, hi = interval(f"domain_durations[{i}]", v, allow_inf=False)
            if lo <= 0.0:
                raise ValueError(f"domain_durations[{i}]: must lie in (0, inf), got {(lo, hi)}")
            out.append((lo, hi))
        n = 1 if self.hybrid is None else len(self.hybrid.domains)
        if len(out) != n:
            raise ValueError(
                f"domain_durations: {len(out)} pairs for {n} domain{'s' if n > 1 else ''} "
                f"of hybrid; give one per domain"
            )
        return tuple(out)

    def domain_mesh(self) -> tuple[int, ...]:
        """The number of intervals of each domain of the cycle."""
        if self.domain_intervals is not None:
            return self.domain_intervals
        n = 1 if self.hybrid is None else len(self.hybrid.domains)
        return (self.intervals,) * n

    @staticmethod
    def _derived(value: Any) -> Mapping[str, str]:
        if not isinstance(value, Mapping):
            raise WrongType(f"derived: must be a mapping of field name to text, got {show(value)}")
        fields = [f.name for f in dataclasses.fields(GaitSpec) if f.name != "derived"]
        out = {}
        for key, how in value.items():
            if not isinstance(key, str) or key not in fields:
                raise ValueError(f"derived: {show(key)} is not a GaitSpec field")
            if not isinstance(how, str):
                raise WrongType(f"derived[{key!r}]: must be a string, got {show(how)}")
            out[key] = how
        return _FrozenDict(out)

    @staticmethod
    def _limits(name: str, value: Any) -> Mapping[str, tuple[float, float]]:
        if not isinstance(value, Mapping):
            raise ValueError(f"{name}: must be a mapping of name to (low, high), got {show(value)}")
        out = {}
        for key, rng in value.items():
            if not isinstance(key, str):
                raise ValueError(f"{name}: keys must be names, got {key!r}")
            out[key] = interval(f"{name}[{key!r}]", rng)
        return _FrozenDict(out)

    # --------------------------------------------------------------- derived
    @property
    def scheme(self) -> Scheme:
        """The collocation scheme of ``transcription`` (and ``degree``)."""
        return make_scheme(self.transcription, self.degree)

    @property
    def duration_fixed(self) -> float | None:
        """The fixed duration, if any (given, or step length over speed)."""
        if self.duration is not None:
            return self.duration
        if self.step_length is not None and self.speed is not None:
            return self.step_length / self.speed
        return None

    def replace(self, **changes: Any) -> GaitSpec:
        """A copy with fields changed (validated again).

        Raises
        ------
        ValueError
            For an unknown field (the message lists the fields) or an invalid value.
        """
        known = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(changes) - set(known))
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown GaitSpec field; fields: {', '.join(known)}")
        if "derived" not in changes and self.derived:
            # A field given now is no longer derived from the robot.
            changes["derived"] = {k: v for k, v in self.derived.items() if k not in changes}
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON friendly). A callable cost becomes ``"<callable>"``."""
        d: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "derived":
                if v:  # omitted when empty: the dicts of specs without it are unchanged
                    d[f.name] = dict(v)
                continue
            if f.name in ("hybrid", "domain_intervals", "domain_durations"):
                if v is not None:  # omitted when None, as derived
                    if f.name == "hybrid":
                        d[f.name] = v.to_dict()
                    elif f.name == "domain_durations":
                        d[f.name] = [list(r) for r in v]
                    else:
                        d[f.name] = list(v)
                continue
            if f.name == "cost" and callable(v):
                v = "<callable>"
            elif isinstance(v, (HZD, SolverOptions, StabilityCheck)):
                v = dataclasses.asdict(v)
            elif isinstance(v, Mapping):
                v = {k: list(r) for k, r in v.items()}
            elif isinstance(v, tuple):
                v = list(v)
            d[f.name] = v
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> GaitSpec:
        """Inverse of :meth:`to_dict` (validates every field)."""
        if not isinstance(data, Mapping):
            raise WrongType(f"gait spec: must be a mapping of fields, got {type(data).__name__}")
        data = dict(data)
        mapping_keys("gait spec", data, [f.name for f in dataclasses.fields(cls)])
        if data.get("cost") == "<callable>":
            raise ValueError("cost: a user callable cannot be restored from a file")
        # Pairs and lists are checked (and made tuples) by the constructor; nested
        # specs by _nested (a mapping with their keys).
        return cls(**data)


def _hybrid(value: Any) -> HybridGait:
    """``value`` as a :class:`~gaitopt.hybrid.HybridGait` (an instance, or its plain data)."""
    if isinstance(value, HybridGait):
        return value
    if isinstance(value, Mapping):
        return HybridGait.from_dict(value)
    raise WrongType(
        f"hybrid: must be a gaitopt.hybrid.HybridGait, its plain data (a mapping) or None, "
        f"got {show(value)}"
    )


def _nested(name: str, cls: type, value: Any, *, optional: bool = False) -> Any:
    """``value`` as a ``cls`` (an instance, or a mapping of its fields)."""
    fields = [f.name for f in dataclasses.fields(cls)]
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        mapping_keys(name, value, fields)
        return cls(**value)
    none = " or None" if optional else ""
    article = "an" if cls.__name__[:1] in "AEHIOU" else "a"
    raise WrongType(
        f"{name}: must be {article} {cls.__name__}(...) or a mapping with keys "
        f"{{{', '.join(fields)}}}{none}, got {show(value)}"
    )


def _check_cost_signature(cost: Callable[..., Any]) -> None:
    """Raise unless the callable cost can be called as ``cost(q, dq, u)``."""
    try:
        sig = inspect.signature(cost)
    except (TypeError, ValueError):  # builtins without a signature: checked when built
        return
    try:
        sig.bind(None, None, None)
    except TypeError:
        raise ValueError(
            f"cost: a callable cost must take three arguments cost(q, dq, u), got one with "
            f"signature {sig}"
        ) from None


def check_cost(cost: Any, nq: int, nu: int) -> None:
    """Raise :class:`ValueError` naming ``cost`` unless a callable cost gives a scalar,
    finite CasADi expression of ``(q, dq, u)`` (evaluated once on symbols).

    Built-in (string) costs pass.
    """
    if isinstance(cost, str):
        return
    import casadi as ca

    q, dq, u = ca.SX.sym("q", nq), ca.SX.sym("dq", nq), ca.SX.sym("u", nu)
    try:
        out = cost(q, dq, u)
    except Exception as exc:
        raise ValueError(
            f"cost: the callable raised {type(exc).__name__} on symbolic (q, dq, u) of sizes "
            f"({nq}, {nq}, {nu}): {exc}"
        ) from None
    if isinstance(out, np.ndarray) and out.dtype.kind in "iuf":
        out = ca.DM(out)
    elif is_number(out):
        try:
            out = ca.DM(float(out))
        except OverflowError:  # an int beyond the float range
            out = ca.DM(math.inf)
    if isinstance(out, (bool, np.bool_)) or not (
        is_number(out) or isinstance(out, (ca.SX, ca.MX, ca.DM))
    ):
        raise ValueError(
            f"cost: the callable must return a scalar CasADi expression of (q, dq, u), "
            f"got {type(out).__name__} {show(out)}"
        )
    expr = ca.SX(out) if not isinstance(out, ca.MX) else out
    if expr.shape != (1, 1):
        raise ValueError(
            f"cost: the callable must return a scalar (1 x 1) expression, got shape {expr.shape}"
        )
    if isinstance(expr, ca.MX):
        raise ValueError("cost: the callable must return an SX expression (or a number), got MX")
    try:
        f = ca.Function("cost", [q, dq, u], [expr])
    except RuntimeError:
        raise ValueError(
            "cost: the expression depends on symbols other than its arguments (q, dq, u)"
        ) from None
    if expr.is_constant():
        value = float(f(np.zeros(nq), np.zeros(nq), np.zeros(nu)))
        if not math.isfinite(value):
            raise ValueError(f"cost: the callable returned a constant {value}, not finite")
        return
    # One evaluation at a generic point: an expression that is NaN there is broken.
    point = (0.1 * np.arange(1, nq + 1), 0.2 * np.ones(nq), np.linspace(1.0, 2.0, nu))
    if math.isnan(float(f(*point))):
        raise ValueError(
            "cost: the expression evaluates to NaN at a generic point (q = 0.1 i, dq = 0.2, "
            "u in [1, 2])"
        )


class _FrozenDict(dict):
    """A read-only dict (keeps the spec immutable and hashable by value)."""

    def _ro(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("GaitSpec fields are read-only")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _ro  # type: ignore[assignment]

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(sorted(self.items())))

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuilt from a plain dict (pickling item by item would call __setitem__).
        return (_FrozenDict, (dict(self),))
