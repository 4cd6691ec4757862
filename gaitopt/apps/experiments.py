"""The paper's experiments, and the fair comparison of the controllers.

:func:`paper` runs, on the five_link preset walking an optimised HZD gait
(:func:`paper_gait`: the preset's default gait problem with fifth-order
Bezier virtual constraints and 5 cm of swing-foot clearance at mid-step),
a set of controllers (default: the paper's own settings,
:func:`gaitopt.apps.evaluation.as_published`) through

* **A** -- the paper's disturbance ``tau_d = exp(-0.1 t)`` N m on every
  actuated joint from ``t = 2.5 s``;
* **B** -- a mass-change fault of link 2 (the stance thigh when it begins) at
  ``t = 2.5 s``, the controller keeping the nominal model, swept over
  ``+10 % ... +50 %``;
* **C** -- a push at the hip, 50 N forward for 0.1 s from ``t = 2.5 s``;

each run ending after ``steps`` (20) steps or a fall, on a plant with the
gait's 150 N m actuator limit, and tabulates the metrics of
:mod:`gaitopt.sim.metrics`. The controllers run as 1 kHz digital
controllers by default (``sample_time = 1e-3``, zero-order hold; the RK4
plant step is 1 ms as well).

On seven_link (``paper(model_of_seven_link)``) the gait is its default
problem, the flat-foot cycle: in its one domain the stance heel and toe are
on the ground, the robot is fully actuated, and every controller tracks the
joint-space outputs ``y = S (q - q_d)`` (the six angles but the stance
foot's): the sliding-mode laws are the paper's joint-space law ``u = g^-1
[...]`` (:mod:`gaitopt.controllers.joint_space`). The scenarios name the same
parts (``stance_thigh.mass``, the ``hip``) and the same numbers; its runs go
one by one (the batched runner has no contact domains).

These scenarios are the tuning's training cases (:mod:`gaitopt.apps.evaluation`);
:func:`comparison` runs both configurations (as published, and tuned by the
evaluation's protocol) on held-out cases, and :func:`ablation` compares the
tuned network with a fixed integrator of ``s`` of the same gain and with
computed torque of matched poles, and measures what it learned.

>>> from gaitopt.apps import evaluation, experiments
>>> result = experiments.paper()                                   # doctest: +SKIP
>>> tuning = evaluation.load_tuning(evaluation.SHIPPED)            # doctest: +SKIP
>>> held = experiments.comparison(model, gait, tuning)             # doctest: +SKIP
>>> print(held.summary())                                          # doctest: +SKIP
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import problems
from .._util.atomic import write_text
from .._util.progress import Progress, line_sink
from .._util.tables import format_table
from .._util.validate import integer, number
from ..model.biped import build_model
from ..optim.solve import optimize_gait
from ..optim.spec import HZD
from ..problems import scenarios as scenario_presets
from ..sim.metrics import METRIC_NAMES, tracking_metrics
from ..sim.plant import Plant
from ..sim.simulation import simulate

__all__ = [
    "ROBOTS",
    "SCENARIOS",
    "AblationResult",
    "ComparisonResult",
    "ExperimentResult",
    "ablation",
    "comparison",
    "missing_for",
    "paper",
    "paper_gait",
]

#: The paper's scenarios (letter to the scenario of :mod:`gaitopt.problems.scenarios`).
SCENARIOS = {"A": "paper-disturbance", "B": "mass-fault", "C": "push"}
#: Default mass scales of scenario B.
MASS_SCALES = (1.1, 1.2, 1.3, 1.4, 1.5)


#: The presets the experiments run on, and the gait each tracks (:func:`paper_gait`).
ROBOTS = ("five_link", "seven_link")


def paper_gait(model: Any = None) -> Any:
    """The gait of the experiments on ``model`` (default five_link).

    five_link: its default problem as an HZD gait with 5 cm of clearance.
    seven_link: its default problem, the flat-foot cycle
    (:func:`gaitopt.problems.seven_link.default_gait`), on which the robot
    is fully actuated and the controllers run the joint-space laws
    (:func:`gaitopt.apps.evaluation.experiment_reference`).

    Raises
    ------
    ValueError
        For a model of another robot (the message names :data:`ROBOTS`).
    RuntimeError
        When the gait optimisation fails.
    """
    name = "five_link" if model is None else model.robot.name
    if name not in ROBOTS:
        raise ValueError(
            f"model: the experiments' gaits are those of {', '.join(ROBOTS)}, got a model of "
            f"{name!r} (pass its gait)"
        )
    robot, spec = problems.default_problem(name)
    model = build_model(robot) if model is None else model
    if name == "five_link":
        spec = spec.replace(hzd=HZD(5), mid_step_clearance=0.05)
    gait = optimize_gait(model, spec)
    if not gait.success:
        raise RuntimeError(f"paper_gait: the gait optimisation failed: {gait.message}")
    return gait


def missing_for(model: Any, held_out: bool = True) -> dict[str, list[str]]:
    """What the experiments' scenarios name that ``model`` lacks.

    The scenarios fault named parameters (scenario B: ``stance_thigh.mass``)
    and push named points (scenario C: ``hip``); the tuning's training cases
    and (``held_out``) the held-out cases name more (the torso, the stance
    shin). A robot runs the experiments when every one exists.

    Returns
    -------
    dict
        ``{"parameters": [...], "points": [...]}`` of the names missing, each
        list in the order first used (both empty: nothing is missing).
    """
    from .evaluation import held_out_cases, training_cases

    scenarios = [sc for letter in SCENARIOS for _, sc in _variants(letter, (1.3,), 2.5)]
    scenarios += [case.scenario for case in training_cases()]
    if held_out:
        scenarios += [case.scenario for case in held_out_cases()]
    params: list[str] = []
    points: list[str] = []
    for sc in scenarios:
        for fault in sc.faults:
            if fault.param not in model.param_names and fault.param not in params:
                params.append(fault.param)
        for d in sc.disturbances:
            point = getattr(d, "point", None)
            if point is not None and point not in model.point_names and point not in points:
                points.append(point)
    return {"parameters": params, "points": points}


@dataclass
class ExperimentResult:
    """The rows of the comparison (one per scenario, variant and controller).

    Attributes
    ----------
    rows : list of dict
        ``scenario`` (A, B, C), ``variant`` (e.g. ``+30%``), ``controller``,
        ``status`` and ``message`` of the run, and the metrics of
        :data:`gaitopt.sim.metrics.METRIC_NAMES`.
    settings : dict
        The experiment's settings.
    runs : dict
        The :class:`~gaitopt.sim.simulation.SimResult` of every row, keyed by
        ``(scenario, variant, controller)``, when ``keep_runs``.
    """

    rows: list[dict[str, Any]]
    settings: dict[str, Any]
    runs: dict[tuple[str, ...], Any] = field(default_factory=dict)

    COLUMNS = (
        ("configuration", "configuration", None),
        ("scenario", "scenario", None),
        ("variant", "variant", None),
        ("controller", "controller", None),
        ("walked", "walked 20", None),
        ("rms_error_pre", "RMS e pre [rad]", ".2e"),
        ("peak_error_pre", "peak e pre", ".2e"),
        ("rms_error_post", "RMS e post", ".2e"),
        ("peak_error_post", "peak e post", ".2e"),
        ("recovery_time", "recovery [s]", ".3f"),
        ("peak_torque", "peak u [N m]", ".1f"),
        ("rms_torque", "RMS u [N m]", ".2f"),
        ("chattering", "TV(u)/T [N m/s]", ".0f"),
        ("energy_per_step", "work/step [J]", ".2f"),
    )

    def row(
        self, scenario: str, controller: str, variant: str = "", configuration: str | None = None
    ) -> dict[str, Any]:
        """The row of one scenario, variant and controller (and configuration)."""
        for r in self.rows:
            if (r["scenario"], r["variant"], r["controller"]) == (scenario, variant, controller):
                if configuration is None or r.get("configuration") == configuration:
                    return r
        raise KeyError(f"no row ({scenario!r}, {variant!r}, {controller!r})")

    @classmethod
    def merge(cls, results: Sequence[ExperimentResult]) -> ExperimentResult:
        """The rows of several results (e.g. both configurations) as one."""
        if not results:
            raise ValueError("results: give at least one result")
        rows = [r for res in results for r in res.rows]
        runs = {
            (str(res.settings.get("configuration", "")), *k): v
            for res in results
            for k, v in res.runs.items()
        }
        settings = dict(results[0].settings)
        settings["configuration"] = ", ".join(
            dict.fromkeys(str(res.settings.get("configuration", "")) for res in results)
        )
        return cls(rows=rows, settings=settings, runs=runs)

    def _cells(self) -> tuple[list[str], list[list[Any]], list[str | None]]:
        heads = [c[1] for c in self.COLUMNS]
        if self.rows:
            heads[4] = f"walked {self.settings.get('steps', 20)}"
        rows = []
        for r in self.rows:
            cells = []
            for key, _, _ in self.COLUMNS:
                v = r[key]
                if key == "walked":
                    v = "yes" if v else "no"
                elif isinstance(v, float) and math.isinf(v):
                    v = "never"
                elif isinstance(v, float) and math.isnan(v):
                    v = "-"
                cells.append(v)
            rows.append(cells)
        return heads, rows, [c[2] for c in self.COLUMNS]

    def table(self) -> str:
        """The comparison as a plain-text table."""
        heads, rows, fmts = self._cells()
        return format_table(heads, rows, fmts, title=self.title())

    def title(self) -> str:
        s = self.settings
        mode = (
            "continuous-time controllers"
            if s.get("sample_time") is None
            else f"controllers sampled at {1 / s['sample_time']:g} Hz"
        )
        conf = s.get("configuration", "")
        conf = f"{conf} gains, " if conf else ""
        return (
            f"The paper's scenarios on {s.get('robot', 'five_link')} ({conf}{mode}, "
            f"events at t = {s['event_time']} s)"
        )

    def markdown(self) -> str:
        """The comparison as a Markdown table."""
        heads, rows, fmts = self._cells()
        lines = [f"# {self.title()}", "", "| " + " | ".join(heads) + " |"]
        lines.append("|" + "|".join("---" for _ in heads) + "|")
        for cells in rows:
            out = []
            for v, f in zip(cells, fmts):
                out.append(format(v, f) if f and isinstance(v, (int, float)) else str(v))
            lines.append("| " + " | ".join(out) + " |")
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        """The rows as CSV (every metric at full precision)."""
        buf = io.StringIO()
        keys = [
            "configuration",
            "scenario",
            "variant",
            "controller",
            "status",
            "message",
            *METRIC_NAMES,
        ]
        w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in self.rows:
            w.writerow(r)
        return buf.getvalue()

    def save(self, directory: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``paper.md`` and ``paper.csv`` into ``directory`` (atomically)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        paths = (d / "paper.md", d / "paper.csv")
        for path, text in zip(paths, (self.markdown(), self.csv())):
            write_text(path, text)
        return paths


def _variants(letter: str, mass_scales: Sequence[float], event_time: float) -> list[tuple]:
    name = SCENARIOS[letter]
    if letter == "B":
        return [
            (f"+{round((s - 1) * 100):d}%", scenario_presets.get(name, start=event_time, scale=s))
            for s in mass_scales
        ]
    return [("", scenario_presets.get(name, start=event_time))]


def paper(
    model: Any = None,
    gait: Any = None,
    controllers: dict[str, Any] | None = None,
    scenarios: Sequence[str] = ("A", "B", "C"),
    mass_scales: Sequence[float] = MASS_SCALES,
    steps: int = 20,
    event_time: float = 2.5,
    sample_time: float | None = 1e-3,
    h: float = 1e-3,
    keep_runs: bool = False,
    progress: Progress = False,
    configuration: str = "as published",
    torque_limit: float | None = 150.0,
) -> ExperimentResult:
    """Run the paper's experiments (see the module docstring).

    Parameters
    ----------
    model : BipedModel, optional
        The robot (built when omitted: five_link; seven_link runs on its
        flat-foot gait, see the module docstring).
    gait : Gait, optional
        The gait to track (default :func:`paper_gait` of ``model``).
    controllers : dict, optional
        Name to controller (default: the paper's own settings,
        :func:`gaitopt.apps.evaluation.as_published` with ``sample_time``).
    scenarios : sequence of str
        Any of ``"A"``, ``"B"``, ``"C"``.
    mass_scales : sequence of float
        The mass factors of scenario B (each > 0).
    steps : int
        Steps to walk (>= 1); a run ends after them.
    event_time : float
        When the disturbance, fault or push begins, s (> 0).
    sample_time : float or None
        The controllers' sample period, s (> 0), or ``None`` for
        continuous-time controllers.
    h : float
        The RK4 step, s (> 0).
    keep_runs : bool
        Keep every :class:`~gaitopt.sim.simulation.SimResult`.
    progress : bool or callable
        ``True``: print a line before each run; ``False`` (default): nothing;
        a callable receives the lines instead (:mod:`gaitopt._util.progress`).
    configuration : str
        A label of the controllers' gains (``"as published"``, ``"tuned"``),
        kept in every row.
    torque_limit : float or None
        The plant's actuator limit, N m (default 150, the five-link gait's
        bound; the same for every controller); ``None``: unlimited.
    """
    say = line_sink(progress)
    for letter in scenarios:
        if letter not in SCENARIOS:
            raise ValueError(f"scenarios: unknown scenario {letter!r}; known: A, B, C")
    integer("steps", steps, lo=1)
    number("event_time", event_time, lo=0.0, lo_open=True)
    if sample_time is not None:
        number("sample_time", sample_time, lo=0.0, lo_open=True)
    number("h", h, lo=0.0, lo_open=True)
    for i, s in enumerate(mass_scales):
        number(f"mass_scales[{i}]", s, lo=0.0, lo_open=True)
    if model is None:
        model = build_model(problems.get("five_link"))
    if gait is None:
        if say is not None:
            say(f"optimising the {model.robot.name} gait of the experiments")
        gait = paper_gait(model)
    from .evaluation import experiment_reference, unsupported

    reference = experiment_reference(model, gait)
    if controllers is None:
        from .evaluation import as_published

        controllers = as_published(sample_time)
    plant = None
    if torque_limit is not None:
        plant = Plant(torque_limit=number("torque_limit", torque_limit, lo=0.0, lo_open=True))
    # A generous time limit: the run normally ends after ``steps`` steps.
    t_max = event_time + 3.0 * steps * max(float(gait.duration), 0.1)
    settings = {
        "robot": model.robot.name,
        "steps": steps,
        "event_time": event_time,
        "sample_time": sample_time,
        "h": h,
        "gait": {k: float(gait.metrics[k]) for k in ("step_length", "duration", "speed")},
        "mass_scales": list(mass_scales),
        "configuration": configuration,
        "torque_limit": torque_limit,
    }
    rows = []
    runs: dict[tuple[str, ...], Any] = {}
    skipped: dict[str, str] = {}
    settings["skipped"] = skipped
    for letter in scenarios:
        for variant, scenario in _variants(letter, mass_scales, event_time):
            why = unsupported(gait, scenario)
            if why:
                skipped[f"{letter} {variant}".strip()] = why
                if say is not None:
                    say(f"{letter}: {why}")
                continue
            for name, controller in controllers.items():
                if say is not None:
                    say(f"{letter} {variant} {name}".replace("  ", " "))
                run = simulate(
                    model,
                    controller,
                    reference,
                    t_final=t_max,
                    h=h,
                    max_steps=steps,
                    scenario=scenario,
                    plant=plant,
                )
                m = tracking_metrics(run, model, event_time=event_time, steps_required=steps)
                rows.append(
                    {
                        "configuration": configuration,
                        "scenario": letter,
                        "variant": variant,
                        "controller": name,
                        "status": run.status,
                        "message": run.message,
                        **m,
                    }
                )
                if keep_runs:
                    runs[(letter, variant, name)] = run
    return ExperimentResult(rows=rows, settings=settings, runs=runs)


# ------------------------------------------------------------- comparison
@dataclass
class ComparisonResult:
    """Both configurations of every controller on the held-out cases.

    Attributes
    ----------
    rows : list of dict
        ``configuration`` (``"as published"`` or ``"tuned"``), ``case``,
        ``group``, ``controller``, ``status``, ``message``, the metrics of
        :data:`gaitopt.sim.metrics.METRIC_NAMES` and ``rms_error`` (the RMS
        of ``||y||`` over the whole run).
    settings : dict
    runs : dict
        The runs by ``(configuration, case, controller)``, when ``keep_runs``.
    """

    rows: list[dict[str, Any]]
    settings: dict[str, Any]
    runs: dict[tuple[str, str, str], Any] = field(default_factory=dict)

    def row(self, configuration: str, case: str, controller: str) -> dict[str, Any]:
        for r in self.rows:
            if (r["configuration"], r["case"], r["controller"]) == (
                configuration,
                case,
                controller,
            ):
                return r
        raise KeyError(f"no row ({configuration!r}, {case!r}, {controller!r})")

    @property
    def configurations(self) -> list[str]:
        return list(dict.fromkeys(r["configuration"] for r in self.rows))

    @property
    def controllers(self) -> list[str]:
        return list(dict.fromkeys(r["controller"] for r in self.rows))

    @property
    def cases(self) -> list[str]:
        return list(dict.fromkeys(r["case"] for r in self.rows))

    def summary_rows(self) -> list[dict[str, Any]]:
        """Per configuration and controller: cases walked, median and worst errors,
        the cases won (lowest post-event RMS error among the configuration's
        controllers that walked)."""
        out = []
        wins: dict[tuple[str, str], int] = {}
        for conf in self.configurations:
            for case in self.cases:
                rs = [
                    r
                    for r in self.rows
                    if r["configuration"] == conf and r["case"] == case and r["walked"]
                ]
                if rs:
                    best = min(rs, key=lambda r: r["rms_error_post"])
                    wins[(conf, best["controller"])] = wins.get((conf, best["controller"]), 0) + 1
        for conf in self.configurations:
            for c in self.controllers:
                rs = [r for r in self.rows if r["configuration"] == conf and r["controller"] == c]
                walked = [r for r in rs if r["walked"]]
                post = [r["rms_error_post"] for r in walked]
                peak = [r["peak_error_post"] for r in walked]
                rec = [r["recovery_time"] for r in walked]
                out.append(
                    {
                        "configuration": conf,
                        "controller": c,
                        "walked": len(walked),
                        "cases": len(rs),
                        "median_rms_error_post": float(np.median(post)) if post else math.nan,
                        "worst_peak_error_post": float(np.max(peak)) if peak else math.nan,
                        "median_recovery_time": float(np.median(rec)) if rec else math.nan,
                        "median_peak_torque": float(np.median([r["peak_torque"] for r in rs])),
                        "wins": wins.get((conf, c), 0),
                        "fell_in": "; ".join(r["case"] for r in rs if not r["walked"]),
                    }
                )
        return out

    def summary(self) -> str:
        """The summary table (see :meth:`summary_rows`)."""
        rows = []
        for r in self.summary_rows():
            rows.append(
                [
                    r["configuration"],
                    r["controller"],
                    f"{r['walked']}/{r['cases']}",
                    r["median_rms_error_post"],
                    r["worst_peak_error_post"],
                    _inf(r["median_recovery_time"]),
                    r["median_peak_torque"],
                    r["wins"],
                    r["fell_in"] or "-",
                ]
            )
        return format_table(
            [
                "configuration",
                "controller",
                "walked",
                "median RMS e post [rad]",
                "worst peak e post",
                "median recovery [s]",
                "median peak u [N m]",
                "best in",
                "fell in",
            ],
            rows,
            [None, None, None, ".2e", ".2e", ".3f", ".1f", None, None],
            title=self.title(),
        )

    def title(self) -> str:
        s = self.settings
        return (
            f"Held-out cases on {s.get('robot', 'five_link')} ({s.get('cases', '?')} cases, "
            f"{s.get('steps')} steps, "
            f"1/{s.get('sample_time')} Hz controllers, torque limit {s.get('torque_limit')} N m)"
        )

    def table(self) -> str:
        """Every run: configuration, case, controller and its metrics."""
        rows = []
        for r in self.rows:
            rows.append(
                [
                    r["configuration"],
                    r["case"],
                    r["controller"],
                    "yes" if r["walked"] else "no",
                    r["rms_error_post"] if r["walked"] else math.nan,
                    r["peak_error_post"] if r["walked"] else math.nan,
                    _inf(r["recovery_time"]),
                    r["peak_torque"],
                    r["chattering"],
                ]
            )
        return format_table(
            [
                "configuration",
                "case",
                "controller",
                "walked",
                "RMS e post [rad]",
                "peak e post",
                "recovery [s]",
                "peak u [N m]",
                "TV(u)/T [N m/s]",
            ],
            rows,
            [None, None, None, None, ".2e", ".2e", ".3f", ".1f", ".0f"],
        )

    def csv(self) -> str:
        buf = io.StringIO()
        keys = [
            "configuration",
            "case",
            "group",
            "controller",
            "status",
            "message",
            "rms_error",
            *METRIC_NAMES,
        ]
        w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in self.rows:
            w.writerow(r)
        return buf.getvalue()

    def markdown(self) -> str:
        return (
            f"# {self.title()}\n\n```\n{self.summary()}\n```\n\n## Every run\n\n"
            f"```\n{self.table()}\n```\n"
        )

    def save(self, directory: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``comparison.md`` and ``comparison.csv`` into ``directory`` (atomically)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        paths = (d / "comparison.md", d / "comparison.csv")
        for path, text in zip(paths, (self.markdown(), self.csv())):
            write_text(path, text)
        return paths


def _inf(v: float) -> Any:
    if isinstance(v, float) and math.isinf(v):
        return "never"
    return v


def comparison(
    model: Any,
    gait: Any,
    tuning: Any,
    cases: Sequence[Any] | None = None,
    steps: int = 20,
    configurations: Sequence[str] = ("as published", "tuned"),
    keep_runs: bool = False,
    progress: Progress = False,
) -> ComparisonResult:
    """Every controller, as published and tuned, on cases the tuning never saw.

    Parameters
    ----------
    model, gait
        The robot and the gait (:func:`paper_gait`).
    tuning : Tuning
        The tuned gains (:func:`gaitopt.apps.evaluation.tune` or
        :func:`~gaitopt.apps.evaluation.load_tuning`); its protocol gives the
        sample time and the plant's torque limit, the same for both
        configurations.
    cases : sequence of Case, optional
        Default :func:`gaitopt.apps.evaluation.held_out_cases`.
    steps : int
        Steps each run must walk (>= 1, default 20).
    configurations : sequence of str
        Any of ``"as published"`` and ``"tuned"``.
    """
    from . import evaluation

    say = line_sink(progress)
    steps = integer("steps", steps, lo=1)
    if not isinstance(tuning, evaluation.Tuning):
        raise TypeError(f"tuning: expected a Tuning, got {type(tuning).__name__}")
    for conf in configurations:
        if conf not in ("as published", "tuned"):
            raise ValueError(f"configurations: unknown {conf!r}; known: 'as published', 'tuned'")
    protocol = tuning.protocol
    cases = evaluation.held_out_cases() if cases is None else tuple(cases)
    cases, skipped = evaluation.runnable(gait, cases)
    if say is not None:
        for why in skipped.values():
            say(f"held-out case {why}")
    sets = {
        "as published": evaluation.as_published(protocol.sample_time),
        "tuned": tuning.controllers(),
    }
    items = []
    keys = []
    for conf in configurations:
        for case in cases:
            for name, c in sets[conf].items():
                items.append((c, case))
                keys.append((conf, case, name))
    if say is not None:
        say(f"{len(items)} runs: {len(configurations)} configurations x {len(cases)} cases")
    rows_m = evaluation.run_cases(
        model,
        gait,
        items,
        steps=steps,
        plant=protocol.plant(),
        keep=keep_runs,
        progress=say or False,
    )
    rows = []
    runs = {}
    for (conf, case, name), m in zip(keys, rows_m):
        run = m.pop("run", None)
        rows.append(
            {"configuration": conf, "case": case.name, "group": case.group, "controller": name, **m}
        )
        if keep_runs:
            runs[(conf, case.name, name)] = run
    settings = {
        "robot": model.robot.name,
        "steps": steps,
        "cases": len(cases),
        "sample_time": protocol.sample_time,
        "torque_limit": protocol.torque_limit,
        "case_descriptions": {c.name: c.scenario.description for c in cases},
        "skipped": skipped,
    }
    return ComparisonResult(rows=rows, settings=settings, runs=runs)


# --------------------------------------------------------------- ablation
@dataclass
class AblationResult:
    """The tuned network against its ablations on the held-out cases.

    Attributes
    ----------
    rows : list of dict
        ``case``, ``variant`` (``"network"``, ``"integrator of s"``,
        ``"matched computed torque"``), ``status``, ``message`` and the
        metrics of :func:`gaitopt.sim.metrics.tracking_metrics`.
    numbers : dict
        The matching numbers (:func:`gaitopt.apps.evaluation.ablation_controllers`).
    learning : list of dict
        What the network learned on the held-out faults
        (:func:`gaitopt.apps.evaluation.learning_report`).
    """

    rows: list[dict[str, Any]]
    numbers: dict[str, float]
    learning: list[dict[str, Any]] = field(default_factory=list)

    @property
    def variants(self) -> list[str]:
        return list(dict.fromkeys(r["variant"] for r in self.rows))

    def table(self) -> str:
        """Post-event RMS error per case and variant (``fell`` for a fall)."""
        cases = list(dict.fromkeys(r["case"] for r in self.rows))
        cells = []
        for case in cases:
            line: list[Any] = [case]
            for v in self.variants:
                r = next(x for x in self.rows if x["case"] == case and x["variant"] == v)
                line.append(f"{r['rms_error_post']:.2e}" if r["walked"] else "fell")
            cells.append(line)
        n = self.numbers
        title = (
            "Ablation: post-event RMS error [rad] of the tuned network, a fixed integrator "
            f"of s with its effective gain (k = {n['k_effective']:.4g}), and computed torque "
            f"with the in-layer poles (kp = {n['kp']:.4g}, kd = {n['kd']:.4g})"
        )
        return format_table(["case", *self.variants], cells, title=title)

    def learning_table(self) -> str:
        """``delta_hat`` against the true ``delta`` on the held-out faults."""
        cells = []
        for r in self.learning:
            if not r.get("walked"):
                cells.append([r["case"], "fell", "-", "-", "-", "-"])
                continue
            cells.append(
                [
                    r["case"],
                    r["rms_delta"],
                    r["correlation"],
                    r["explained"],
                    r["correlation_outside_impacts"],
                    r["explained_outside_impacts"],
                ]
            )
        return format_table(
            [
                "case",
                "RMS delta [rad/s^2]",
                "correlation",
                "variance explained",
                "corr. (50 ms after impacts left out)",
                "explained (idem)",
            ],
            cells,
            [None, ".1f", ".3f", ".3f", ".3f", ".3f"],
            title="What the tuned network learned: delta_hat against the true delta",
        )

    def markdown(self) -> str:
        return f"```\n{self.table()}\n```\n\n```\n{self.learning_table()}\n```\n"


def ablation(
    model: Any,
    gait: Any,
    tuning: Any,
    cases: Sequence[Any] | None = None,
    steps: int = 20,
    progress: Progress = False,
) -> AblationResult:
    """The tuned network against a fixed integrator of ``s`` of the same effective
    gain and against computed torque with matched poles, on the held-out cases
    (see :func:`gaitopt.apps.evaluation.ablation_controllers`), and what the
    network learned (:func:`gaitopt.apps.evaluation.learning_report`)."""
    from . import evaluation

    say = line_sink(progress)
    steps = integer("steps", steps, lo=1)
    cases = evaluation.held_out_cases() if cases is None else tuple(cases)
    cases = evaluation.runnable(gait, cases)[0]
    if say is not None:
        say("ablation: measuring the network's effective gain")
    ctrls, numbers = evaluation.ablation_controllers(model, gait, tuning)
    items = [(c, case) for case in cases for c in ctrls.values()]
    if say is not None:
        say(f"ablation: {len(items)} runs")
    ms = evaluation.run_cases(
        model, gait, items, steps=steps, plant=tuning.protocol.plant(), progress=say or False
    )
    rows = []
    names = list(ctrls)
    for k, m in enumerate(ms):
        case = cases[k // len(names)]
        rows.append({"case": case.name, "variant": names[k % len(names)], **m})
    learning = evaluation.learning_report(model, gait, tuning)
    return AblationResult(rows=rows, numbers=numbers, learning=learning)
