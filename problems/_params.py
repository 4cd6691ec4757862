"""Checks of the presets' named parameters: each a number in a range, or a bool.

A preset's ``robot(**parameters)`` checks every parameter here first, so a
wrong type (``None``, ``"0.2"``, ``"no"``) or a value out of range is a
:class:`ValueError` naming the parameter and its range, never a TypeError from
the arithmetic or a silently coerced value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gaitopt._util.validate import boolean, number, show

__all__ = ["Param", "check_parameters"]


@dataclass(frozen=True)
class Param:
    """One named parameter: a number in ``[lo, hi]`` (open ends as flagged), or a bool.

    ``optional``: ``None`` is allowed too (and means the preset's derived default).
    """

    kind: str = "number"
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    optional: bool = False

    def check(self, name: str, value: Any) -> Any:
        if value is None and self.optional:
            return None
        if self.kind == "bool":
            return boolean(name, value)
        try:
            return number(
                name, value, lo=self.lo, hi=self.hi, lo_open=self.lo_open, hi_open=self.hi_open
            )
        except ValueError as exc:
            raise type(exc)(f"{name}: must be {self.describe()}, got {show(value)}") from None

    def describe(self) -> str:
        """The allowed values in words (``"a finite number > 0 (m)"``)."""
        if self.kind == "bool":
            return "true or false (a bool)"
        text = "a finite number"
        if self.lo is not None and self.hi is not None:
            text += f" in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
            text += ")" if self.hi_open else "]"
        elif self.lo is not None:
            text += f" {'>' if self.lo_open else '>='} {self.lo:g}"
        if self.unit:
            text += f" ({self.unit})"
        if self.optional:
            text += ", or None for the default"
        return text


#: A length, m, in (0, 100].
LENGTH = Param(lo=0.0, hi=100.0, lo_open=True, unit="m")
#: A mass, kg, in (0, 1e4].
MASS = Param(lo=0.0, hi=1e4, lo_open=True, unit="kg")
#: A moment of inertia, kg m^2, in [0, 1e4].
INERTIA = Param(lo=0.0, hi=1e4, unit="kg m^2")
#: Gravity, m/s^2, in (0, 100].
GRAVITY = Param(lo=0.0, hi=100.0, lo_open=True, unit="m/s^2")
#: A ground slope, rad (its range, (-pi/4, pi/4), is checked by the RobotSpec).
SLOPE = Param(unit="rad, in (-pi/4, pi/4)")
#: A bool.
FLAG = Param(kind="bool")


def check_parameters(problem: str, ranges: dict[str, Param], values: dict[str, Any]) -> dict:
    """``values`` checked against ``ranges`` (every key must be known)."""
    unknown = sorted(set(values) - set(ranges))
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown parameter of problem {problem!r}; "
            f"known parameters: {', '.join(ranges)}"
        )
    return {k: ranges[k].check(k, v) for k, v in values.items()}
