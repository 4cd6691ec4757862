"""Preset robots, their default gait problems and disturbance scenarios.

>>> from gaitopt import problems
>>> problems.names()
('compass_gait', 'five_link', 'rabbit')
>>> robot = problems.get("compass_gait", slope=0.05, g=9.8)

Each preset module defines ``PARAMETERS`` (the named parameters and their
defaults, SI units) and ``robot(**parameters) -> RobotSpec``.
"""

from __future__ import annotations

from importlib import import_module
from types import ModuleType
from typing import Any

from gaitopt._util.validate import show
from gaitopt.model.robot import RobotSpec
from gaitopt.optim.spec import GaitSpec

from . import scenarios
from ._chain import MID_STEP_CLEARANCE_RATIO, mid_step_clearance

__all__ = [
    "INTERIM",
    "MID_STEP_CLEARANCE_RATIO",
    "default_gait",
    "default_problem",
    "get",
    "mid_step_clearance",
    "module",
    "names",
    "parameters",
    "scenarios",
]

_PRESETS = ("compass_gait", "five_link", "rabbit")
#: Presets whose default gait problem is an interim one (see :func:`names`).
INTERIM = ("seven_link", "seven_link_passive")


def names() -> tuple[str, ...]:
    """Names of the preset robots whose default gait problems are final.

    Every name here has a default gait problem that is optimised, walked 20
    steps under computed torque and found stable by the test suite. The
    presets of :data:`INTERIM` (the seven-link bipeds with feet) are not
    listed. seven_link's default problem is its flat-foot cycle with margins,
    which solves and which the default computed torque walks 20 steps on the
    ideal plant; under the evaluation's plant (torque limit, noise, 1 kHz
    sampling) only computed torque walks it yet. seven_link_passive's pivots on the sole point
    under the ankle, a stopgap: with passive ankles a flat foot is not fully
    actuated. Every function of this module (:func:`get`, :func:`module`,
    :func:`parameters`, :func:`default_gait`, :func:`default_problem`) takes
    those names too.
    """
    return _PRESETS


def module(name: str) -> ModuleType:
    """The module that defines preset ``name``.

    Raises
    ------
    ValueError
        For an unknown name; the message lists the known ones.
    """
    if not isinstance(name, str) or name not in _PRESETS + INTERIM:
        raise ValueError(
            f"name: unknown problem {show(name)}; known problems: {', '.join(_PRESETS + INTERIM)}"
        )
    return import_module(f"{__name__}.{name}")


def parameters(name: str) -> dict[str, Any]:
    """The named parameters of preset ``name`` with their default values."""
    return dict(module(name).PARAMETERS)


def get(name: str, **overrides: Any) -> RobotSpec:
    """The robot description of preset ``name``, with parameters overridden by name.

    Raises
    ------
    ValueError
        For an unknown problem (the message lists the known ones), an unknown
        parameter (it lists the known ones), or a parameter of the wrong type
        or out of range (it names the parameter and its range).

    Examples
    --------
    >>> get("compass_gait", slope=0.05, g=9.8).slope
    0.05
    """
    mod = module(name)
    unknown = sorted(set(overrides) - set(mod.PARAMETERS))
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown parameter of problem {name!r}; "
            f"known parameters: {', '.join(mod.PARAMETERS)}"
        )
    params = {**mod.PARAMETERS, **overrides}
    return mod.robot(**params)


def default_gait(name: str, **changes: Any) -> GaitSpec:
    """The default gait problem (a GaitSpec) of preset ``name``."""
    return module(name).default_gait(**changes)


def default_problem(name: str, **changes: Any) -> tuple[RobotSpec, GaitSpec]:
    """The robot and gait spec of preset ``name``'s default gait problem.

    Some presets solve their default gait on a variant of the robot (the
    compass gait: hip-actuated); ``changes`` override GaitSpec fields.
    """
    mod = module(name)
    robot = get(name, **getattr(mod, "DEFAULT_GAIT_ROBOT", {}))
    return robot, mod.default_gait(**changes)
