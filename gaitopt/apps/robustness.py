"""Robustness maps: where each controller falls, over grids of scenario parameters.

For every controller, three sweeps of independent closed-loop runs (each
ending after ``steps`` steps or a fall), all on the same plant (the
actuator torque limit of :class:`~gaitopt.apps.evaluation.Protocol`):

``disturbance``
    the paper's joint-torque disturbance ``a exp(-0.1 t)`` N m, amplitude
    ``a`` x onset time (over one step, so the onset sweeps the step's phase);
``push``
    a 0.1 s horizontal push at the hip, force x the phase of the step at
    which it begins;
``fault``
    a mass fault (the plant's link mass scaled; the controller keeps the
    nominal model), size x link.

:func:`robustness` returns a :class:`RobustnessResult`: one row per run
(the sweep, its two parameters, the controller, ``status``, ``message`` and
the metrics of :func:`gaitopt.sim.metrics.tracking_metrics`), each
controller's *fall boundary* (for every value of the second parameter, the
largest value of the first that it survives, with every smaller value
survived too), and survival maps as figures. The runs go through the batched
rollout runner (:func:`gaitopt.sim.batch.rollouts`).
"""

from __future__ import annotations

import csv
import functools
import io
import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util.atomic import write_text, write_with
from .._util.progress import Progress, line_sink
from .._util.tables import format_table
from .._util.validate import integer, number
from ..controllers import Controller
from ..sim.disturbances import JointTorque, ParameterFault, PushForce

__all__ = ["SWEEPS", "RobustnessResult", "Sweep", "default_sweeps", "robustness"]

#: The sweeps and their axes: (first parameter, its unit), (second parameter, its unit).
SWEEPS = {
    "disturbance": (("amplitude", "x the paper's 1 N m"), ("onset", "phase of the step")),
    "push": (("force", "N"), ("onset", "phase of the step")),
    "fault": (("mass scale", "x nominal"), ("link", "")),
}


@dataclass(frozen=True)
class Sweep:
    """One robustness map's grid.

    Parameters
    ----------
    kind : str
        ``"disturbance"``, ``"push"`` or ``"fault"``.
    first : sequence of float
        Amplitudes (x 1 N m), forces (N) or mass scales, increasing.
    second : sequence
        Onset phases in [0, 1) of the step (``disturbance``, ``push``) or link
        names (``fault``).
    """

    kind: str
    first: tuple[float, ...]
    second: tuple[Any, ...]

    def __post_init__(self) -> None:
        if self.kind not in SWEEPS:
            raise ValueError(f"Sweep.kind: must be one of {', '.join(SWEEPS)}, got {self.kind!r}")
        first = tuple(number(f"Sweep({self.kind}).first[{i}]", v) for i, v in enumerate(self.first))
        if not first or any(b <= a for a, b in itertools.pairwise(first)):
            raise ValueError(f"Sweep({self.kind}).first: must be increasing and non-empty")
        object.__setattr__(self, "first", first)
        if not self.second:
            raise ValueError(f"Sweep({self.kind}).second: must not be empty")
        if self.kind == "fault":
            for i, v in enumerate(self.second):
                if not isinstance(v, str):
                    raise TypeError(f"Sweep(fault).second[{i}]: expected a link name, got {v!r}")
        else:
            second = tuple(
                number(f"Sweep({self.kind}).second[{i}]", v, lo=0.0, hi=1.0, hi_open=True)
                for i, v in enumerate(self.second)
            )
            object.__setattr__(self, "second", second)

    @property
    def size(self) -> int:
        return len(self.first) * len(self.second)


def default_sweeps(model: Any, size: str = "full") -> tuple[Sweep, ...]:
    """The three maps of the experiment: ``"full"`` (8 x 6, 8 x 6, 7 x links) or
    ``"small"`` (3 x 2 each, for tests and smoke runs)."""
    links = tuple(f"{name}.mass" for name in model.coordinate_names)
    if size == "small":
        return (
            Sweep("disturbance", (1.0, 10.0, 40.0), (0.0, 0.5)),
            Sweep("push", (50.0, 150.0, 400.0), (0.0, 0.5)),
            Sweep("fault", (1.3, 2.0, 4.0), links[:2]),
        )
    if size != "full":
        raise ValueError(f"size: must be 'full' or 'small', got {size!r}")
    phases = tuple(k / 6 for k in range(6))
    return (
        Sweep("disturbance", (1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 80.0, 160.0), phases),
        Sweep("push", (25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0, 400.0), phases),
        Sweep("fault", (1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 6.0), links),
    )


def _events(sweep: Sweep, first: float, second: Any, event_time: float, period: float) -> dict:
    if sweep.kind == "disturbance":
        t = event_time + float(second) * period
        return {"disturbances": (JointTorque(start=t, amplitude=first, decay=0.1),)}
    if sweep.kind == "push":
        t = event_time + float(second) * period
        return {
            "disturbances": (PushForce(point="hip", force=(first, 0.0), start=t, duration=0.1),)
        }
    return {"faults": (ParameterFault(param=str(second), scale=first, start=event_time),)}


@dataclass
class RobustnessResult:
    """Every run of the robustness sweeps (see the module docstring)."""

    rows: list[dict[str, Any]]
    sweeps: tuple[Sweep, ...]
    controllers: tuple[str, ...]
    settings: dict[str, Any] = field(default_factory=dict)

    def grid(self, kind: str, controller: str, key: str = "walked") -> np.ndarray:
        """The map of ``key`` for one sweep and controller: ``(len(first), len(second))``."""
        sweep = self._sweep(kind)
        out = np.full((len(sweep.first), len(sweep.second)), np.nan)
        for r in self.rows:
            if r["sweep"] == kind and r["controller"] == controller:
                out[r["i"], r["j"]] = float(r[key])
        return out

    def _sweep(self, kind: str) -> Sweep:
        for s in self.sweeps:
            if s.kind == kind:
                return s
        raise KeyError(f"no sweep {kind!r}")

    def boundary(self, kind: str, controller: str) -> list[float]:
        """For each value of the second parameter, the largest first value survived
        together with every smaller one (``nan``: not even the smallest)."""
        sweep = self._sweep(kind)
        walked = self.grid(kind, controller) > 0.5
        out = []
        for j in range(len(sweep.second)):
            k = 0
            while k < len(sweep.first) and walked[k, j]:
                k += 1
            out.append(sweep.first[k - 1] if k else math.nan)
        return out

    def survival(self, kind: str, controller: str) -> float:
        """The fraction of the sweep's runs that walked."""
        g = self.grid(kind, controller)
        return float(np.nanmean(g)) if g.size else math.nan

    def table(self) -> str:
        """Survival per sweep and controller, and the fall boundaries."""
        heads = ["controller", *(f"{s.kind} survived" for s in self.sweeps)]
        rows = [
            [c, *(f"{self.survival(s.kind, c):.0%}" for s in self.sweeps)] for c in self.controllers
        ]
        text = format_table(heads, rows, title="Robustness: the share of each map's runs walked")
        for s in self.sweeps:
            (p1, u1), (p2, _) = SWEEPS[s.kind]
            heads = ["controller", *(_label(s, v) for v in s.second)]
            rows = []
            for c in self.controllers:
                rows.append(
                    [c, *("none" if math.isnan(b) else f"{b:g}" for b in self.boundary(s.kind, c))]
                )
            text += "\n\n" + format_table(
                heads,
                rows,
                title=f"Fall boundary, {s.kind}: the largest {p1} [{u1}] survived, by {p2}",
            )
        return text

    def csv(self) -> str:
        """Every run as CSV."""
        from ..sim.metrics import METRIC_NAMES

        buf = io.StringIO()
        keys = ["sweep", "first", "second", "controller", "status", "message", *METRIC_NAMES]
        w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in self.rows:
            w.writerow(r)
        return buf.getvalue()

    def figures(self) -> dict[str, Any]:
        """One survival-map figure per sweep (a panel per controller)."""
        from ..viz import plots

        out = {}
        for s in self.sweeps:
            (p1, u1), (p2, u2) = SWEEPS[s.kind]
            out[f"robustness_{s.kind}"] = plots.survival_maps(
                {c: self.grid(s.kind, c) for c in self.controllers},
                first=s.first,
                second=[_label(s, v) for v in s.second],
                first_label=f"{p1} [{u1}]",
                second_label=p2 + (f" [{u2}]" if u2 else ""),
                title=f"Survival: {s.kind}",
            )
        return out

    def save(self, directory: str | os.PathLike[str]) -> dict[str, Path]:
        """Write ``robustness.csv`` (every run), ``robustness.md`` (the tables) and
        one PNG survival map per sweep into ``directory`` (atomically)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        paths = {
            "csv": write_text(d / "robustness.csv", self.csv()),
            "md": write_text(d / "robustness.md", "```\n" + self.table() + "\n```\n"),
        }
        for name, fig in self.figures().items():
            paths[name] = write_with(d / f"{name}.png", functools.partial(_png, fig))
        return paths


def _label(s: Sweep, v: Any) -> str:
    if s.kind == "fault":
        return str(v).removesuffix(".mass")
    return f"{v:.2f}"


def robustness(
    model: Any,
    gait: Any,
    controllers: Mapping[str, Controller],
    sweeps: Sequence[Sweep] | None = None,
    steps: int = 10,
    event_time: float = 2.0,
    torque_limit: float | None = 150.0,
    threads: int | None = None,
    progress: Progress = False,
) -> RobustnessResult:
    """Run the robustness sweeps for every controller (see the module docstring).

    Parameters
    ----------
    model, gait
        The robot and the gait the controllers track.
    controllers : mapping
        Name to controller.
    sweeps : sequence of Sweep, optional
        Default :func:`default_sweeps` (``"full"``).
    steps : int
        Steps a run must walk after its start (>= 1, default 10).
    event_time : float
        Start of the onset window (the disturbances and pushes begin at
        ``event_time + phase x step duration``; faults at ``event_time``), s.
    torque_limit : float or None
        The plant's actuator limit, N m (default 150).
    threads : int, optional
        Threads of the batched runner (default: every core).
    """
    from ..sim.batch import Rollout, rollouts
    from ..sim.plant import Plant

    say = line_sink(progress)
    steps = integer("steps", steps, lo=1)
    event_time = number("event_time", event_time, lo=0.0, lo_open=True)
    if not controllers:
        raise ValueError("controllers: give at least one controller")
    for name, c in controllers.items():
        if not isinstance(c, Controller):
            raise TypeError(f"controllers[{name!r}]: expected a Controller, got {c!r}")
    sweeps = default_sweeps(model) if sweeps is None else tuple(sweeps)
    for s in sweeps:
        if not isinstance(s, Sweep):
            raise TypeError(f"sweeps: expected Sweep objects, got {s!r}")
        if s.kind == "fault":
            for p in s.second:
                if p not in model.param_names:
                    raise ValueError(f"Sweep(fault).second: {p!r} is not a parameter of the model")
    plant = None if torque_limit is None else Plant(torque_limit=torque_limit)
    period = float(gait.duration)
    t_final = event_time + period + 3.0 * steps * max(period, 0.1)
    runs = []
    meta = []
    for name, c in controllers.items():
        for s in sweeps:
            for i, a in enumerate(s.first):
                for j, b in enumerate(s.second):
                    onset = event_time + float(b) * period if s.kind != "fault" else event_time
                    runs.append(
                        Rollout(
                            controller=c,
                            t_final=t_final,
                            max_steps=steps,
                            label={"onset": onset},
                            plant=plant,
                            **_events(s, a, b, event_time, period),
                        )
                    )
                    meta.append(
                        {
                            "sweep": s.kind,
                            "first": a,
                            "second": b,
                            "controller": name,
                            "i": i,
                            "j": j,
                        }
                    )
    if say is not None:
        say(f"{len(runs)} runs ({len(controllers)} controllers x {sum(s.size for s in sweeps)})")
    res = rollouts(
        model,
        gait,
        runs,
        threads=threads,
        metrics=functools.partial(_metrics, model=model, steps=steps),
        progress=say or False,
    )
    rows = [{**m, **{k: v for k, v in r.items() if k != "onset"}} for m, r in zip(meta, res.rows)]
    return RobustnessResult(
        rows=rows,
        sweeps=tuple(sweeps),
        controllers=tuple(controllers),
        settings={
            "steps": steps,
            "event_time": event_time,
            "torque_limit": torque_limit,
            "runs": len(runs),
            "wall": float(res.info.get("wall", math.nan)),
        },
    )


def _metrics(run: Any, model: Any, steps: int) -> dict[str, Any]:
    """A sweep run's metrics, from its onset (in its label)."""
    from ..sim.metrics import tracking_metrics

    onset = run.info["label"]["onset"]
    return tracking_metrics(run, model, event_time=onset, steps_required=steps)


def _png(fig: Any, tmp: Path) -> None:
    fig.savefig(tmp, dpi=90, format="png")
