"""Grids of gait problems and their continuation chains.

A :class:`Grid` is a Cartesian product of axes, each a named list of values:

``speed``
    average walking speed, m/s (the step length stays the base spec's; the
    duration follows);
``step_length``
    step length, m;
``slope``
    ground slope, rad (a robot parameter: each slope is the base robot with
    that slope; the NLP is compiled once, the slope being one of its
    parameters).

The grid is split into *continuation chains*: one per combination of the
other axes, ordered along the first axis (the sweep axis, ``speed`` when
present). Within a chain each point warm-starts from the last solved point
before it; chains are independent and run in parallel. With more workers than
chains, chains are cut in halves from their middle point outwards until there
are enough (each piece starts cold), because a sweep only goes as fast as its
chain.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util.validate import integer, number

__all__ = ["AXES", "MAX_POINTS", "Grid", "GridPoint", "parse_range"]

#: The axes a grid may have, with their allowed ranges and units.
AXES: dict[str, tuple[float, float, str]] = {
    "speed": (0.0, 10.0, "m/s"),
    "step_length": (0.0, 5.0, "m"),
    "slope": (-math.pi / 4, math.pi / 4, "rad"),
}


#: The default limit on a grid's points (per axis and in total): a typo such as a
#: step of ``1e-7`` is refused before any work instead of starting a sweep of
#: millions of solves. ``max_points`` raises it.
MAX_POINTS = 10_000


def _limit(max_points: Any) -> int:
    return integer("max_points", max_points, lo=1)


def _too_many(name: str, n: float, max_points: int) -> ValueError:
    count = f"{int(n)}" if n < 1e15 else f"about {n:.3g}"
    return ValueError(
        f"{name}: {count} grid points exceed the limit of {max_points}; check the range, or "
        f"raise the limit with max_points="
    )


def _finite(name: str, what: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(
            f"{name}: the {what} {text.strip()!r} is not a number (expected start:stop:step, "
            f"a comma-separated list or a number)"
        ) from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: the {what} must be a finite number, got {text.strip()!r}")
    return v


def parse_range(text: str, name: str = "range", max_points: int = MAX_POINTS) -> list[float]:
    """Values from ``"start:stop:step"`` (``stop`` included when it lies on the
    grid), ``"a,b,c"`` or a single number.

    Parameters
    ----------
    text : str
        The range, the list or the number.
    name : str
        The field the messages name (a CLI flag such as ``--speed``).
    max_points : int
        The most values the range may give (:data:`MAX_POINTS` by default),
        checked before any value is made.

    Raises
    ------
    ValueError
        A malformed range, a number that is not finite, a step that is not
        > 0 or is larger than the span, a stop below the start, an empty list,
        or more than ``max_points`` values, naming ``name``.
    """
    limit = _limit(max_points)
    if not isinstance(text, str):
        raise ValueError(f"{name}: expected a string such as '0.3:1.2:0.1', got {text!r}")
    text = text.strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"{name}: expected start:stop:step (3 numbers), got {text!r}")
        start, stop, step = (
            _finite(name, what, v) for what, v in zip(("start", "stop", "step"), parts)
        )
        if not step > 0:
            raise ValueError(f"{name}: the step must be > 0, got {step:g}")
        if stop < start:
            raise ValueError(f"{name}: stop {stop:g} is below start {start:g}")
        if stop > start and step > (stop - start) * (1 + 1e-9):
            raise ValueError(
                f"{name}: the step {step:g} is larger than the span {stop - start:g} "
                f"(start {start:g} to stop {stop:g})"
            )
        count = (stop - start) / step + 1e-9
        if not count < limit:  # also an overflow of count to inf
            raise _too_many(name, math.floor(count) + 1 if count < 1e15 else count, limit)
        n = math.floor(count) + 1
        return [round(start + k * step, 12) for k in range(n)]
    items = text.split(",")
    if not text or any(not v.strip() for v in items):
        raise ValueError(
            f"{name}: expected start:stop:step, a comma-separated list or a number, got {text!r}"
        )
    if len(items) > limit:
        raise _too_many(name, len(items), limit)
    return [_finite(name, "value", v) for v in items]


@dataclass(frozen=True)
class GridPoint:
    """One point of a grid: its multi-index and its values by axis."""

    index: tuple[int, ...]
    values: tuple[tuple[str, float], ...]

    @property
    def key(self) -> str:
        """The point's name in the library file (``speed=0.5,slope=-0.05``)."""
        return ",".join(f"{k}={v:.12g}" for k, v in self.values)

    def as_dict(self) -> dict[str, float]:
        return dict(self.values)


class Grid:
    """A Cartesian grid of gait problems (see the module docstring).

    Parameters
    ----------
    axes : mapping of str to sequence of float
        Axis name (``speed``, ``step_length``, ``slope``) to its values, in
        order; the first axis is the sweep (continuation) axis.
    max_points : int
        The most points the grid may have, per axis and in total
        (:data:`MAX_POINTS` by default).
    """

    def __init__(self, axes: Mapping[str, Sequence[float]], max_points: int = MAX_POINTS) -> None:
        limit = _limit(max_points)
        if not isinstance(axes, Mapping) or not axes:
            raise ValueError(
                f"grid: give at least one axis (speed, step_length, slope), got {axes!r}"
            )
        clean: dict[str, tuple[float, ...]] = {}
        total = 1
        for name, values in axes.items():
            if name not in AXES:
                raise ValueError(f"grid: unknown axis {name!r}; known axes: {', '.join(AXES)}")
            lo, hi, unit = AXES[name]
            if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
                raise ValueError(f"{name}: expected a sequence of numbers, got {values!r}")
            values = list(itertools.islice(values, limit + 1))
            if len(values) > limit:
                raise _too_many(name, len(values), limit)
            vals = tuple(number(f"{name}[{i}]", v) for i, v in enumerate(values))
            if not vals:
                raise ValueError(f"{name}: the axis has no values")
            for v in vals:
                if not (math.isfinite(v) and lo < v < hi) and not (name == "slope" and v == 0):
                    raise ValueError(f"{name}: values must lie in ({lo:g}, {hi:g}) {unit}, got {v}")
            if len({f"{v:.12g}" for v in vals}) != len(vals):
                # Points are stored by their values to 12 digits (GridPoint.key).
                raise ValueError(f"{name}: repeated values (equal to 12 digits) in {vals}")
            clean[name] = vals
            total *= len(vals)
        if total > limit:
            sizes = " x ".join(f"{k} {len(v)}" for k, v in clean.items())
            raise _too_many(f"grid ({sizes})", total, limit)
        self.axes = clean
        self.names = tuple(clean)

    # ------------------------------------------------------------- shapes
    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.axes.values())

    def __len__(self) -> int:
        return int(np.prod(self.shape))

    def describe(self) -> str:
        """The grid's size: points per axis and in total (``speed 9 x slope 3 = 27 points``)."""
        sizes = " x ".join(f"{k} {len(v)}" for k, v in self.axes.items())
        return f"{sizes} = {len(self)} point{'s' if len(self) != 1 else ''}"

    def points(self) -> list[GridPoint]:
        """Every point, in C order (the last axis fastest)."""
        out = []
        for idx in itertools.product(*(range(n) for n in self.shape)):
            vals = tuple((name, self.axes[name][i]) for name, i in zip(self.names, idx))
            out.append(GridPoint(idx, vals))
        return out

    def chains(self, min_chains: int = 1) -> list[list[GridPoint]]:
        """Continuation chains along the first axis (see the module docstring)."""
        by_rest: dict[tuple[int, ...], list[GridPoint]] = {}
        for p in self.points():
            by_rest.setdefault(p.index[1:], []).append(p)
        chains = [sorted(c, key=lambda p: p.index[0]) for c in by_rest.values()]
        while len(chains) < min_chains:
            longest = max(chains, key=len)
            if len(longest) < 4:
                break
            chains.remove(longest)
            mid = len(longest) // 2
            # Both halves sweep outwards from the middle.
            chains += [longest[mid:], longest[:mid][::-1]]
        return chains

    # -------------------------------------------------------- serialise
    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) for k, v in self.axes.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Iterable[float]], max_points: int | None = None) -> Grid:
        """The grid of :meth:`to_dict`'s output (``max_points``: the limit; by default the
        grid's own size, for a grid read back from a file)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"grid: expected a mapping of axis to values, got {data!r}")
        axes: dict[str, Any] = {
            k: list(v) if isinstance(v, (list, tuple)) else v for k, v in data.items()
        }
        if max_points is None:
            sizes = [len(v) if isinstance(v, list) else 1 for v in axes.values()]
            max_points = max(MAX_POINTS, int(np.prod(sizes)) if sizes else 1)
        return cls(axes, max_points=max_points)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Grid) and self.axes == other.axes

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={len(v)}" for k, v in self.axes.items())
        return f"Grid({inner}, {len(self)} points)"


def spec_for(base_spec: Any, point: GridPoint) -> Any:
    """The gait problem of one grid point (the slope is the robot's; see
    :func:`robot_for`)."""
    v = point.as_dict()
    changes: dict[str, Any] = {}
    if "step_length" in v:
        changes["step_length"] = v["step_length"]
    if "speed" in v:
        # The duration follows from the speed and the step length.
        changes["speed"] = v["speed"]
        changes["duration"] = None
    return base_spec.replace(**changes) if changes else base_spec


def robot_for(robot: Any, point: GridPoint) -> Any:
    """The robot of one grid point (the base robot with the point's slope)."""
    v = point.as_dict()
    return robot.replace(slope=v["slope"]) if "slope" in v else robot
