"""The settings of a simulation run and the vocabulary of its outcome.

:class:`SimSettings` is a frozen, validated record of how a run integrates
(``h``, ``integrator``, ``chunk``, tolerances) and when it stops
(``max_steps``, ``fall``, ``guard_distance``); :func:`~gaitopt.sim.simulation.simulate`
builds one from its keyword arguments or takes it as ``settings=``.

A run ends with one :data:`SimStatus`:

``"completed"``
    ``t_final`` reached;
``"max_steps"``
    ``max_steps`` impacts reached;
``"fell"``
    the hip below ``fall.hip_height``, a point other than the feet touching
    the ground, a link outside the legs beyond ``fall.torso_angle``, the
    stance foot pulled (negative normal force; with a hybrid gait: the last
    contact on the ground lifting off), or two touchdowns less than
    ``fall.min_step_duration`` apart;
``"diverged"``
    a non-finite state, or the adaptive integrator failed (with a hybrid
    gait also: its contact domains chatter, many switches at one instant);
``"slipped"``
    a hybrid gait's contact wrench outside its domain's friction cone
    ``|t| <= mu n`` (on some link, its contacts' forces summed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from .._util.validate import WrongType, integer, number, positive, show
from .closed_loop import FallLimits

__all__ = ["INTEGRATORS", "SIM_STATUSES", "SimSettings", "SimStatus"]

#: The outcome of a run (see the module docstring).
SimStatus = Literal["completed", "max_steps", "fell", "diverged", "slipped"]
SIM_STATUSES: tuple[str, ...] = get_args(SimStatus)

#: The integrators: fixed-step RK4 in compiled chunks, or SciPy's DOP853.
Integrator = Literal["rk4", "adaptive"]
INTEGRATORS: tuple[str, ...] = get_args(Integrator)


#: Most RK4 steps per compiled call (each call's output buffers hold them all).
MAX_CHUNK = 100_000


@dataclass(frozen=True)
class SimSettings:
    """How a simulation integrates and when it stops.

    Parameters
    ----------
    h : float
        RK4 step, s (> 0); also the sample spacing of the adaptive integrator.
    integrator : {"rk4", "adaptive"}
        ``"rk4"``: fixed-step RK4 in compiled chunks; ``"adaptive"``: SciPy's
        DOP853 with event location (continuous-time controllers only).
    chunk : int
        RK4 steps per compiled call (1 to :data:`MAX_CHUNK`).
    max_steps : int, optional
        Stop after this many impacts (>= 1).
    fall : FallLimits
        When a run counts as a fall (default :class:`FallLimits()`).
    guard_distance : float, optional
        The swing foot must be this far past the stance foot along the ground
        for a touchdown to count, m (>= 0). ``None``: 0 for legs with knees,
        0.1 leg lengths for straight legs (see :meth:`guard_for`).
    event_tol : float
        Tolerance of the impact time, s (in (0, 1)).
    rtol, atol : float
        Tolerances of the adaptive integrator (``rtol`` in (0, 1), ``atol`` > 0).

    Raises
    ------
    ValueError
        For a value of the wrong type (a bool or a string is not a number)
        or out of its range; the message names the field.
    """

    h: float = 1e-3
    integrator: Integrator = "rk4"
    chunk: int = 200
    max_steps: int | None = None
    fall: FallLimits = field(default_factory=FallLimits)
    guard_distance: float | None = None
    event_tol: float = 1e-10
    rtol: float = 1e-10
    atol: float = 1e-10

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "h", positive("h", self.h))
        s(self, "event_tol", positive("event_tol", self.event_tol, hi=1.0))
        s(self, "rtol", positive("rtol", self.rtol, hi=1.0))
        s(self, "atol", positive("atol", self.atol))
        if not isinstance(self.integrator, str) or self.integrator not in INTEGRATORS:
            raise ValueError(
                f"integrator: must be 'rk4' or 'adaptive', got {show(self.integrator)}"
            )
        s(self, "chunk", integer("chunk", self.chunk, lo=1, hi=MAX_CHUNK))
        if self.max_steps is not None:
            s(self, "max_steps", integer("max_steps", self.max_steps, lo=1))
        if self.fall is None:
            s(self, "fall", FallLimits())
        elif not isinstance(self.fall, FallLimits):
            raise WrongType(f"fall: must be a FallLimits(...) or None, got {show(self.fall)}")
        if self.guard_distance is not None:
            s(self, "guard_distance", number("guard_distance", self.guard_distance, lo=0.0))

    def guard_for(self, model: Any) -> float:
        """The guard distance for ``model``, m (resolving the default)."""
        if self.guard_distance is not None:
            return self.guard_distance
        knees = all(len(leg) > 1 for leg in model.robot.legs)
        return 0.0 if knees else 0.1 * model.leg_length

    def hip_min(self, model: Any) -> float:
        """The lowest hip height before a fall for ``model``, m."""
        hip = self.fall.hip_height
        return hip if hip is not None else 0.6 * model.leg_length
