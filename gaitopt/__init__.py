"""gaitopt: a toolbox for planar biped walking research.

Symbolic Lagrangian models (CasADi), generated and cached C code, periodic
gait optimisation, compiled hybrid simulation, robust tracking controllers
and stability analysis. The public API is what the README and the docs
document; this namespace exports the pipeline:

robot and model
    :class:`RobotSpec` (:class:`Link`, :class:`PointMass`, :class:`Contact`),
    :func:`load_robot` (TOML, JSON, URDF), :func:`import_urdf` -> :class:`URDFImport`,
    :func:`build_model` -> :class:`BipedModel`
gaits
    :class:`GaitSpec` (:class:`HZD`, :class:`SolverOptions`, :class:`StabilityCheck`),
    :func:`optimize_gait` -> :class:`Gait` (with a :class:`StabilityReport`),
    :func:`load_gait`,
    :class:`HybridGait` (:class:`Domain`, :class:`Guard`, :class:`Reset`): the cycle of
    contact domains of a gait with feet,
    :func:`check_gait`, :func:`resimulate`
closed loop
    :func:`simulate` -> :class:`SimResult`, :func:`load_sim`,
    :func:`rollouts` (many runs, batched) -> :class:`RolloutResult`, :class:`Rollout`,
    :class:`JointTorque`, :class:`PushForce`, :class:`ParameterFault`, :class:`Plant`,
    :class:`FallLimits`, :class:`SimSettings`, :class:`Events`,
    :func:`reference_from_gait`
stability
    :func:`find_limit_cycle` -> :class:`LimitCycle`, :func:`restricted_map`
libraries
    :func:`generate_library` -> :class:`LibraryReport`, :class:`GaitLibrary`,
    :class:`Grid`; :class:`LibraryReference` (gait transitions in closed loop)
    -> :class:`TransitionReport`

modules the README uses as ``gaitopt.<name>``
    :mod:`controllers` (:mod:`gaitopt.controllers`), :mod:`problems`
    (:mod:`gaitopt.problems`: the preset robots and scenarios), :mod:`codegen`
    (:mod:`gaitopt.model.codegen`), :mod:`plots` (:mod:`gaitopt.viz.plots`),
    :mod:`animation` (:mod:`gaitopt.viz.animation`) and :mod:`experiments`
    (:mod:`gaitopt.apps.experiments`). These are attributes: import them by
    their full names (``from gaitopt.viz import plots``).

Every name is imported on first use (PEP 562), so ``import gaitopt`` costs
almost nothing and loads neither SciPy nor matplotlib; ``gaitopt.simulate``
loads the simulation, ``gaitopt.plots`` matplotlib.
"""

from typing import TYPE_CHECKING, Any

from ._util import hooks as _hooks
from ._util.lazy import lazy_exports
from ._version import __version__

#: Exported name -> (module, attribute; ``None`` for the module itself).
_EXPORTS: dict[str, tuple[str, str | None]] = {
    # robot and model
    "BipedModel": ("gaitopt.model", "BipedModel"),
    "Contact": ("gaitopt.model", "Contact"),
    "Link": ("gaitopt.model", "Link"),
    "PointMass": ("gaitopt.model", "PointMass"),
    "RobotSpec": ("gaitopt.model", "RobotSpec"),
    "build_model": ("gaitopt.model", "build_model"),
    "load_robot": ("gaitopt.model", "load_robot"),
    "URDFImport": ("gaitopt.model.urdf", "URDFImport"),
    "import_urdf": ("gaitopt.model.urdf", "import_urdf"),
    # gaits
    "Domain": ("gaitopt.hybrid", "Domain"),
    "Guard": ("gaitopt.hybrid", "Guard"),
    "HybridGait": ("gaitopt.hybrid", "HybridGait"),
    "Reset": ("gaitopt.hybrid", "Reset"),
    "HZD": ("gaitopt.optim", "HZD"),
    "Gait": ("gaitopt.optim", "Gait"),
    "GaitCheck": ("gaitopt.optim", "GaitCheck"),
    "GaitSpec": ("gaitopt.optim", "GaitSpec"),
    "Resimulation": ("gaitopt.optim", "Resimulation"),
    "SolverOptions": ("gaitopt.optim", "SolverOptions"),
    "StabilityCheck": ("gaitopt.optim", "StabilityCheck"),
    "StabilityReport": ("gaitopt.optim", "StabilityReport"),
    "check_gait": ("gaitopt.optim", "check_gait"),
    "load_gait": ("gaitopt.optim", "load_gait"),
    "optimize_gait": ("gaitopt.optim", "optimize_gait"),
    "resimulate": ("gaitopt.optim", "resimulate"),
    # closed loop and stability
    "Events": ("gaitopt.sim.events", "Events"),
    "FallLimits": ("gaitopt.sim", "FallLimits"),
    "JointTorque": ("gaitopt.sim", "JointTorque"),
    "LimitCycle": ("gaitopt.sim", "LimitCycle"),
    "ParameterFault": ("gaitopt.sim", "ParameterFault"),
    "Plant": ("gaitopt.sim", "Plant"),
    "PushForce": ("gaitopt.sim", "PushForce"),
    "RestrictedMap": ("gaitopt.sim", "RestrictedMap"),
    "Rollout": ("gaitopt.sim", "Rollout"),
    "RolloutResult": ("gaitopt.sim", "RolloutResult"),
    "SimResult": ("gaitopt.sim", "SimResult"),
    "SimSettings": ("gaitopt.sim.settings", "SimSettings"),
    "find_limit_cycle": ("gaitopt.sim", "find_limit_cycle"),
    "load_sim": ("gaitopt.sim", "load_sim"),
    "reference_from_gait": ("gaitopt.sim", "reference_from_gait"),
    "restricted_map": ("gaitopt.sim", "restricted_map"),
    "rollouts": ("gaitopt.sim", "rollouts"),
    "simulate": ("gaitopt.sim", "simulate"),
    # libraries
    "GaitLibrary": ("gaitopt.library", "GaitLibrary"),
    "Grid": ("gaitopt.library", "Grid"),
    "LibraryReference": ("gaitopt.library", "LibraryReference"),
    "LibraryReport": ("gaitopt.library", "LibraryReport"),
    "TransitionReport": ("gaitopt.library", "TransitionReport"),
    "generate_library": ("gaitopt.library", "generate"),
    # modules
    "animation": ("gaitopt.viz.animation", None),
    "codegen": ("gaitopt.model.codegen", None),
    "controllers": ("gaitopt.controllers", None),
    "experiments": ("gaitopt.apps.experiments", None),
    "plots": ("gaitopt.viz.plots", None),
    "problems": ("gaitopt.problems", None),
}

if TYPE_CHECKING:  # what static tools see; tests/test_layout.py checks it matches _EXPORTS
    from . import controllers, problems
    from .apps import experiments
    from .hybrid import Domain, Guard, HybridGait, Reset
    from .library import GaitLibrary, Grid, LibraryReference, LibraryReport, TransitionReport
    from .library import generate as generate_library
    from .model import (
        BipedModel,
        Contact,
        Link,
        PointMass,
        RobotSpec,
        build_model,
        codegen,
        load_robot,
    )
    from .model.urdf import URDFImport, import_urdf
    from .optim import (
        HZD,
        Gait,
        GaitCheck,
        GaitSpec,
        Resimulation,
        SolverOptions,
        StabilityCheck,
        StabilityReport,
        check_gait,
        load_gait,
        optimize_gait,
        resimulate,
    )
    from .sim import (
        FallLimits,
        JointTorque,
        LimitCycle,
        ParameterFault,
        Plant,
        PushForce,
        RestrictedMap,
        Rollout,
        RolloutResult,
        SimResult,
        find_limit_cycle,
        load_sim,
        reference_from_gait,
        restricted_map,
        rollouts,
        simulate,
    )
    from .sim.events import Events
    from .sim.settings import SimSettings
    from .viz import animation, plots

__all__ = [
    "HZD",
    "BipedModel",
    "Contact",
    "Domain",
    "Events",
    "FallLimits",
    "Gait",
    "GaitCheck",
    "GaitLibrary",
    "GaitSpec",
    "Grid",
    "Guard",
    "HybridGait",
    "JointTorque",
    "LibraryReference",
    "LibraryReport",
    "LimitCycle",
    "Link",
    "ParameterFault",
    "Plant",
    "PointMass",
    "PushForce",
    "Reset",
    "Resimulation",
    "RestrictedMap",
    "RobotSpec",
    "Rollout",
    "RolloutResult",
    "SimResult",
    "SimSettings",
    "SolverOptions",
    "StabilityCheck",
    "StabilityReport",
    "TransitionReport",
    "URDFImport",
    "__version__",
    "animation",
    "build_model",
    "check_gait",
    "codegen",
    "controllers",
    "experiments",
    "find_limit_cycle",
    "generate_library",
    "import_urdf",
    "load_gait",
    "load_robot",
    "load_sim",
    "optimize_gait",
    "plots",
    "problems",
    "reference_from_gait",
    "resimulate",
    "restricted_map",
    "rollouts",
    "simulate",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


def _evaluate_stability(model: Any, gait: Any, check: Any) -> Any:
    """The stability check the optimiser calls (:func:`gaitopt.sim.stability.evaluate`),
    lent to it as a hook so that the optimiser imports no layer above it."""
    from .sim.stability import evaluate

    return evaluate(model, gait, check)


_hooks.register("stability", _evaluate_stability)
