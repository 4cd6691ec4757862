"""Named disturbance and fault scenarios (the paper's experiments and more).

>>> from problems import scenarios
>>> scenarios.names()
('nominal', 'paper-disturbance', 'mass-fault', 'push', 'length-fault', 'com-fault', 'friction')
>>> s = scenarios.get("mass-fault", scale=1.5)

=====================  ========================================================
``nominal``            no disturbance
``paper-disturbance``  the paper's ``tau_d = exp(-0.1 t)`` N m on every actuated
                       joint from t = 2.5 s (scenario A)
``mass-fault``         link 2 (the five-link walker's stance thigh at the time
                       of the fault) becomes 30 % heavier at t = 2.5 s; the
                       controller keeps the nominal model (scenario B;
                       ``scale`` sweeps it)
``push``               50 N forward at the hip for 0.1 s from t = 2.5 s
                       (scenario C)
``length-fault``       the stance thigh (at the time of the fault) 2 % longer
                       from t = 2.5 s; the controller keeps the nominal
                       lengths (``scale`` sweeps it)
``com-fault``          the torso's centre of mass 10 % further from the hip
                       from t = 2.5 s (``scale`` sweeps it)
``friction``           joint friction on every actuated joint from the start:
                       0.2 N m s/rad viscous and 0.2 N m Coulomb (a
                       :class:`~gaitopt.sim.plant.Plant`)
=====================  ========================================================

A scenario may carry a :class:`~gaitopt.sim.plant.Plant` (actuators, sensors,
friction, timing); ``simulate(scenario=...)`` uses it.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gaitopt._util.validate import WrongType, check_depth, number, show
from gaitopt.sim.disturbances import Disturbance, JointTorque, ParameterFault, PushForce
from gaitopt.sim.plant import Plant

__all__ = ["Scenario", "get", "names"]


@dataclass(frozen=True)
class Scenario:
    """Disturbances, faults and plant of one simulation.

    ``disturbances`` may hold any :class:`~gaitopt.sim.disturbances.Disturbance`;
    ``plant`` is a :class:`~gaitopt.sim.plant.Plant` or None (the ideal plant).
    """

    name: str
    description: str
    disturbances: tuple[Disturbance, ...] = ()
    faults: tuple[ParameterFault, ...] = field(default_factory=tuple)
    plant: Plant | None = None

    def __post_init__(self) -> None:
        for key in ("name", "description"):
            if not isinstance(getattr(self, key), str):
                raise WrongType(f"Scenario.{key}: must be a string, got {show(getattr(self, key))}")
        for key, kind in (("disturbances", Disturbance), ("faults", ParameterFault)):
            items = getattr(self, key)
            if not isinstance(items, (list, tuple)):
                raise WrongType(
                    f"Scenario.{key}: must be a list or tuple of {kind.__name__}, got "
                    f"{type(items).__name__} {show(items)}"
                )
            for i, item in enumerate(items):
                if not isinstance(item, kind):
                    raise WrongType(
                        f"Scenario.{key}[{i}]: expected a {kind.__name__}, got {show(item)}"
                    )
            object.__setattr__(self, key, tuple(items))
        if self.plant is not None and not isinstance(self.plant, Plant):
            raise WrongType(
                f"Scenario.plant: expected a Plant or None, got {type(self.plant).__name__}"
            )

    @property
    def event_time(self) -> float:
        """When the first disturbance or fault begins: its first breakpoint
        (``inf`` for none)."""
        times = [b for d in self.disturbances for b in d.breakpoints()]
        times += [b for f in self.faults for b in f.breakpoints()]
        return min(times) if times else math.inf


def _nominal() -> Scenario:
    return Scenario("nominal", "no disturbance")


def _paper(start: float = 2.5, amplitude: float = 1.0, decay: float = 0.1) -> Scenario:
    return Scenario(
        "paper-disturbance",
        f"tau_d = {amplitude} exp(-{decay} t) N m on every actuated joint from t = {start} s",
        disturbances=(JointTorque(start=start, amplitude=amplitude, decay=decay),),
    )


def _mass_fault(
    start: float = 2.5, scale: float = 1.3, param: str = "stance_thigh.mass"
) -> Scenario:
    return Scenario(
        "mass-fault",
        f"{param} x {scale} from t = {start} s (the controller keeps the nominal model)",
        faults=(ParameterFault(param=param, scale=scale, start=start),),
    )


def _push(
    start: float = 2.5, force: float = 50.0, duration: float = 0.1, point: str = "hip"
) -> Scenario:
    return Scenario(
        "push",
        f"{force} N forward at the {point} for {duration} s from t = {start} s",
        disturbances=(PushForce(point=point, force=(force, 0.0), start=start, duration=duration),),
    )


def _length_fault(
    start: float = 2.5, scale: float = 1.02, param: str = "stance_thigh.length"
) -> Scenario:
    return Scenario(
        "length-fault",
        f"{param} x {scale} from t = {start} s (the controller keeps the nominal lengths)",
        faults=(ParameterFault(param=param, scale=scale, start=start),),
    )


def _com_fault(start: float = 2.5, scale: float = 1.1, param: str = "torso.com") -> Scenario:
    return Scenario(
        "com-fault",
        f"{param} x {scale} from t = {start} s (the controller keeps the nominal model)",
        faults=(ParameterFault(param=param, scale=scale, start=start),),
    )


def _friction(viscous: float = 0.2, coulomb: float = 0.2, coulomb_width: float = 0.01) -> Scenario:
    return Scenario(
        "friction",
        f"joint friction: {viscous} N m s/rad viscous, {coulomb} N m Coulomb on every "
        "actuated joint",
        plant=Plant(viscous=viscous, coulomb=coulomb, coulomb_width=coulomb_width),
    )


_SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "nominal": _nominal,
    "paper-disturbance": _paper,
    "mass-fault": _mass_fault,
    "push": _push,
    "length-fault": _length_fault,
    "com-fault": _com_fault,
    "friction": _friction,
}


def names() -> tuple[str, ...]:
    """Names of the scenarios."""
    return tuple(_SCENARIOS)


def get(name: str, **overrides: Any) -> Scenario:
    """Scenario ``name`` with its parameters overridden by keyword.

    Raises
    ------
    ValueError
        For an unknown scenario (the message lists the known ones), an unknown
        parameter (it lists the scenario's parameters) or a value of the wrong
        type or range (it names the parameter).
    """
    if not isinstance(name, str) or name not in _SCENARIOS:
        raise ValueError(
            f"name: unknown scenario {show(name)}; known scenarios: {', '.join(_SCENARIOS)}"
        )
    builder = _SCENARIOS[name]
    params = {
        k: p.default
        for k, p in inspect.signature(builder).parameters.items()
        if p.kind is p.POSITIONAL_OR_KEYWORD
    }
    unknown = sorted(set(overrides) - set(params))
    if unknown:
        known = ", ".join(params) or "none"
        raise ValueError(
            f"{unknown[0]}: unknown parameter of scenario {name!r}; known parameters: {known}"
        )
    for key, value in overrides.items():
        if isinstance(params[key], str):
            if not isinstance(value, str):
                raise WrongType(f"{key}: must be a string (scenario {name!r}), got {show(value)}")
        elif isinstance(value, (list, tuple, np.ndarray)):
            # Lists (per-actuator coefficients) are checked by the dataclass they build.
            check_depth(key, value, 1)
        else:
            number(key, value)
    return builder(**overrides)


def renamed(scenario: Scenario, name: str) -> Scenario:
    """A copy of a scenario under another name."""
    return replace(scenario, name=name)
