"""Closed-loop hybrid simulation of walking, and its analysis.

=====================================  ===========================================
:mod:`~gaitopt.sim.disturbances`       the disturbance protocol; joint torques,
                                       pushes, parameter faults
:mod:`~gaitopt.sim.reference`          what a controller tracks
:mod:`~gaitopt.sim.plant`              non-ideal actuators, sensors, friction
                                       and impact timing
:mod:`~gaitopt.sim.closed_loop`        plant + controller + reference as CasADi
                                       functions, compiled per structure (cached)
:mod:`~gaitopt.sim.settings`           a run's settings; the status vocabulary
:mod:`~gaitopt.sim.integrators`        RK4 in compiled chunks, adaptive DOP853
:mod:`~gaitopt.sim.events`             the impacts of a run, a hybrid gait's
                                       domain visits
:mod:`~gaitopt.sim.domains`            the contact domains of a hybrid gait as
                                       the simulator steps through them
:mod:`~gaitopt.sim.simulation`         :func:`simulate`: one loop, two integrators
:mod:`~gaitopt.sim.batch`              :func:`rollouts`: many runs, batched in
                                       compiled code
:mod:`~gaitopt.sim.poincare`           limit cycles, Poincare maps
:mod:`~gaitopt.sim.zero_dynamics`      the zero dynamics' restricted map (HZD)
:mod:`~gaitopt.sim.stability`          the stability check of an optimised
                                       gait
:mod:`~gaitopt.sim.metrics`            tracking metrics
=====================================  ===========================================
"""

from typing import TYPE_CHECKING

from .._util.lazy import lazy_exports

# The function closed_loop stays in its module: exported here it would hide the module.
#: Exported name -> (module, attribute), imported on first use: importing one module
#: of the package (``gaitopt.sim.disturbances``) does not load the simulator and SciPy.
_EXPORTS: dict[str, tuple[str, str | None]] = {
    name: (f"{__name__}.{module}", name)
    for module, names in {
        "batch": ("Rollout", "RolloutResult", "rollouts"),
        "closed_loop": ("ClosedLoop", "FallLimits", "LoopStructure"),
        "disturbances": ("Disturbance", "JointTorque", "ParameterFault", "PushForce"),
        "events": ("DomainEvents", "Events"),
        "metrics": ("learning_metrics", "tracking_error", "tracking_metrics"),
        "plant": ("Plant",),
        "poincare": ("LimitCycle", "LimitCycleStatus", "find_limit_cycle", "return_map"),
        "stability": ("poincare_jacobian",),
        "zero_dynamics": ("RestrictedMap", "restricted_map"),
        "reference": (
            "PhaseReference",
            "PostureReference",
            "Reference",
            "TimeReference",
            "reference_from_gait",
        ),
        "settings": ("SimSettings", "SimStatus"),
        "simulation": ("SimResult", "load_sim", "simulate"),
    }.items()
    for name in names
}

if TYPE_CHECKING:  # what static tools see; tests/test_layout.py checks it matches _EXPORTS
    from .batch import Rollout, RolloutResult, rollouts
    from .closed_loop import ClosedLoop, FallLimits, LoopStructure
    from .disturbances import Disturbance, JointTorque, ParameterFault, PushForce
    from .events import DomainEvents, Events
    from .metrics import learning_metrics, tracking_error, tracking_metrics
    from .plant import Plant
    from .poincare import LimitCycle, LimitCycleStatus, find_limit_cycle, return_map
    from .reference import (
        PhaseReference,
        PostureReference,
        Reference,
        TimeReference,
        reference_from_gait,
    )
    from .settings import SimSettings, SimStatus
    from .simulation import SimResult, load_sim, simulate
    from .stability import poincare_jacobian
    from .zero_dynamics import RestrictedMap, restricted_map

__all__ = [
    "ClosedLoop",
    "Disturbance",
    "DomainEvents",
    "Events",
    "FallLimits",
    "JointTorque",
    "LimitCycle",
    "LimitCycleStatus",
    "LoopStructure",
    "ParameterFault",
    "PhaseReference",
    "Plant",
    "PostureReference",
    "PushForce",
    "Reference",
    "RestrictedMap",
    "Rollout",
    "RolloutResult",
    "SimResult",
    "SimSettings",
    "SimStatus",
    "TimeReference",
    "find_limit_cycle",
    "learning_metrics",
    "load_sim",
    "poincare_jacobian",
    "reference_from_gait",
    "restricted_map",
    "return_map",
    "rollouts",
    "simulate",
    "tracking_error",
    "tracking_metrics",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
