"""``gaitopt demo``: the main job, end to end.

1. **Models** -- the three presets (the paper's five-link walker among them)
   are derived and compiled to C; a table gives their facts and the cost of
   their forward dynamics, compiled and in CasADi's virtual machine.
2. **Gait** -- the five-link walker's HZD gait of the paper's experiments is
   optimised (:func:`gaitopt.apps.experiments.paper_gait`) and its stability
   checked: the Poincaré eigenvalues under computed torque and the restricted
   map of its zero dynamics.
3. **Control** -- the paper's scenarios (A: the disturbance, B: +30 % thigh
   mass, C: a push) with the five controllers, in both configurations: the
   paper's own settings ("as published") and the gains of the evaluation's
   tuning protocol ("tuned", :mod:`gaitopt.apps.evaluation`; the shipped
   tuning), on the same plant (a 150 N m torque limit)
   (:func:`gaitopt.apps.experiments.paper`).
4. **Output** -- into ``out``: every figure of :mod:`gaitopt.viz.plots` (the
   paper's figs. 4-10 from the tuned adaptive SMC + RNN run under scenario
   A; figs. 11-12 compare it with the *tuned* SMC, the as-published SMC
   shown too; and the eigenvalues), a GIF of that walk and a filmstrip, the
   gait (``gait.h5``), and the summary table (``summary.md``,
   ``summary.csv``), which is printed too.
5. **Speed change** -- RABBIT walks 0.4 -> 0.9 -> 0.5 m/s on an HZD gait
   library (:func:`speed_change`: the library ``speed_library``, the
   per-step table ``speed_change.md``, printed too, the speed plot
   ``speed_profile.png`` and the animation ``speed_change.gif``).

``quick=True`` walks 6 steps per run instead of 20, animates 2 s, and makes
the speed change's library small (five gaits on 12 intervals) and its walk
short (for the tests).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import problems
from .._util.atomic import write_text, write_with
from .._util.progress import Progress, line_sink
from .._util.tables import format_table
from ..controllers import ComputedTorque
from ..library import GaitLibrary, LibraryReference, generate, parse_range
from ..model import codegen
from ..model.biped import build_model
from ..sim.poincare import find_limit_cycle, restricted_map
from ..sim.simulation import simulate
from ..viz import animation as animate
from ..viz import plots
from ..viz.plots import walk_of
from . import evaluation, experiments

__all__ = ["FIGURES", "model_table", "run", "speed_change"]

#: The figures the demo writes (file stem to what it shows).
FIGURES = {
    "fig04_joint_angles": "joint angles over time, impacts marked",
    "fig05_phase_portraits": "phase portraits (limit cycles)",
    "fig06_energy": "total, kinetic and potential energy",
    "fig07_stride_length": "step length per step",
    "fig08_hip_position": "hip position (world frame)",
    "fig09_hip_velocity": "hip velocity",
    "fig10_tracking": "desired and actual joint trajectories",
    "fig11_torques": "input torques with and without adaptive SMC",
    "fig12_tracking_errors": "tracking errors with and without adaptive SMC",
    "poincare_eigenvalues": "Poincaré eigenvalues in the unit circle",
    "filmstrip": "stick figures over the walk",
}


def _per_state_us(f: Any, args: list[np.ndarray], repeats: int = 5) -> float:
    dms = [ca.DM(a) for a in args]
    f(*dms)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*dms)
        best = min(best, time.perf_counter() - t0)
    return best / args[0].shape[1] * 1e6


def model_table(n: int = 10000, progress: Progress = True) -> tuple[str, dict]:
    """Derive and compile the presets; return the facts table and the models.

    Parameters
    ----------
    n : int
        States per timing batch.
    progress : bool or callable
        ``True``: print a line per preset; ``False``: nothing; a callable
        receives the lines instead (:mod:`gaitopt._util.progress`).
    """
    say = line_sink(progress) or (lambda line: None)
    rows, models = [], {}
    for name in problems.names():
        say(f"  {name}: deriving and compiling the model ...")
        t0 = time.perf_counter()
        model = build_model(problems.get(name))
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        model.compiled()
        fd = model.functions["forward_dynamics"]
        fd_c = codegen.batched(fd, n)
        t_compile = time.perf_counter() - t0
        fd_vm = codegen.batched(fd, n, compiled=False)
        rng = np.random.default_rng(0)
        batch = [
            rng.uniform(-0.5, 0.5, (model.nq, n)),
            rng.uniform(-2.0, 2.0, (model.nq, n)),
            rng.uniform(-20.0, 20.0, (model.nu, n)),
        ]
        us_c, us_vm = _per_state_us(fd_c, batch), _per_state_us(fd_vm, batch)
        rows.append(
            [
                name,
                model.nq,
                model.nu,
                model.total_mass,
                model.leg_length,
                t_build,
                t_compile,
                us_c,
                us_vm,
                us_vm / us_c,
                "C" if codegen.is_compiled(fd_c) else "VM",
            ]
        )
        models[name] = model
    table = format_table(
        [
            "problem",
            "DOF",
            "inputs",
            "mass [kg]",
            "leg [m]",
            "derive [s]",
            "compile [s]",
            "fwd dyn C [us/state]",
            "fwd dyn VM [us/state]",
            "VM/C",
            "backend",
        ],
        rows,
        [None, "d", "d", ".3f", ".3f", ".3f", ".2f", ".3f", ".3f", ".1f", None],
        title=f"Preset models (forward dynamics batched over {n} random states)",
    )
    return table, models


def _prefixed(say: Callable[[str], None], prefix: str, line: str) -> None:
    say(prefix + line)


def _save(fig: Any, path: Path) -> Path:
    return write_with(path, lambda tmp: fig.savefig(tmp, dpi=90, format="png"))


def run(
    out: str | Path = "results",
    quick: bool = False,
    states: int = 10000,
    progress: Progress = True,
) -> dict[str, Any]:
    """Run the demo (see the module docstring); return the written paths and tables.

    Parameters
    ----------
    out : path-like
        The output folder (created if needed).
    quick : bool
        6 steps per run instead of 20, a 2 s animation instead of 4 s.
    states : int
        States per timing batch of the model table.
    progress : bool or callable
        ``True``: print every stage, table and file as it comes; ``False``:
        nothing; a callable receives the lines instead
        (:mod:`gaitopt._util.progress`).
    """
    say = line_sink(progress) or (lambda line: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    written: dict[str, Path] = {}

    say("[1/5] models: deriving and compiling the presets")
    table, models = model_table(states, say)
    say(table)
    model = models["five_link"]

    say("[2/5] gait: optimising the five-link HZD gait and checking its stability")
    gait = experiments.paper_gait(model)
    written["gait"] = gait.save(out / "gait.h5")
    lc = find_limit_cycle(model, ComputedTorque(), gait)
    rm = restricted_map(model, gait)
    m = gait.metrics
    say(
        format_table(
            ["gait", "value"],
            [
                ["status", gait.status],
                ["iterations", gait.iterations],
                ["solve time [s]", f"{gait.timing.get('total', float('nan')):.2f}"],
                ["speed [m/s]", f"{m['speed']:.3f}"],
                ["step length [m]", f"{m['step_length']:.3f}"],
                ["cost of transport", f"{m['cost_of_transport']:.3f}"],
                ["peak torque [N m]", f"{m['peak_torque']:.1f}"],
                ["Poincaré max |λ| (computed torque)", f"{np.abs(lc.eigenvalues).max():.4f}"],
                ["restricted map δ² (zero dynamics)", f"{rm.delta2:.4f}"],
                ["stable", str(lc.stable and rm.stable)],
            ],
        )
    )

    steps = 6 if quick else 20
    say(f"[3/5] control: the paper's scenarios with the five controllers ({steps} steps)")
    tuning = evaluation.default_tuning(model, gait, progress=lambda line: say(f"  {line}"))
    results = []
    for conf, ctrls in (
        ("as published", evaluation.as_published()),
        ("tuned", tuning.controllers()),
    ):
        results.append(
            experiments.paper(
                model,
                gait,
                controllers=ctrls,
                mass_scales=(1.3,),
                steps=steps,
                keep_runs=True,
                configuration=conf,
                progress=functools.partial(_prefixed, say, f"  {conf}: "),
            )
        )
    result = experiments.ExperimentResult.merge(results)
    written["summary_md"] = write_text(
        out / "summary.md", f"```\n{tuning.table()}\n```\n\n" + result.markdown()
    )
    written["summary_csv"] = write_text(out / "summary.csv", result.csv())

    say("[4/5] output: figures, animation and tables")
    with_smc = result.runs[("tuned", "A", "", "adaptive-smc+rnn")]
    without = result.runs[("tuned", "A", "", "smc")]
    published = result.runs[("as published", "A", "", "smc")]
    pair = {
        "with adaptive SMC (adaptive SMC + RNN, tuned)": with_smc,
        "without (SMC, tuned)": without,
        "without (SMC, as published)": published,
    }
    figs = {
        "fig04_joint_angles": plots.joint_angles(with_smc),
        "fig05_phase_portraits": plots.phase_portraits(with_smc),
        "fig06_energy": plots.energy(with_smc, model),
        "fig07_stride_length": plots.stride_length(with_smc),
        "fig08_hip_position": plots.hip_position(with_smc, model),
        "fig09_hip_velocity": plots.hip_velocity(with_smc, model),
        "fig10_tracking": plots.tracking(with_smc, model),
        "fig11_torques": plots.torques(pair, event_time=2.5),
        "fig12_tracking_errors": plots.tracking_errors(pair, event_time=2.5),
        "poincare_eigenvalues": plots.eigenvalues(lc),
        "filmstrip": animate.filmstrip(with_smc, model=model, n=12),
    }
    for name, fig in figs.items():
        written[name] = _save(fig, out / f"{name}.png")
        say(f"  {name}.png: {FIGURES[name]}")
    # The animation: the first seconds of the walk (2 s in quick mode).
    t_anim = 2.0 if quick else 4.0
    clip = _clip(with_smc, t_anim)
    written["animation"] = animate.animate(clip, out / "walk.gif", model=model, fps=20, dpi=60)
    say("  walk.gif: the tuned adaptive SMC + RNN walking through scenario A")
    say("")
    say(tuning.table())
    say(result.table())

    say("[5/5] speed change: RABBIT through 0.4 -> 0.9 -> 0.5 m/s on an HZD gait library")
    change = speed_change(out, quick, say)
    written.update(change["paths"])
    say(f"demo finished in {time.perf_counter() - t_start:.1f} s; results in {out}/")
    return {
        "paths": written,
        "result": result,
        "limit_cycle": lc,
        "gait": gait,
        "speed_change": change["report"],
    }


def speed_change(out: str | Path, quick: bool = False, progress: Progress = True) -> dict[str, Any]:
    """RABBIT through 0.4 -> 0.9 -> 0.5 m/s on a gait library, under computed torque.

    Generates an HZD library over speed (``quick``: 0.3, 0.4, 0.5, 0.7 and 0.9
    m/s on 12 intervals; else 0.3:1.0:0.1 on the default 25), walks the
    schedule with a :class:`~gaitopt.library.LibraryReference` and writes
    ``speed_library``, ``speed_change.md`` (the per-step table and the
    steps to within 5 % of each target), ``speed_profile.png`` and
    ``speed_change.gif`` into ``out``.

    Returns
    -------
    dict
        ``paths`` (name -> written file), ``report`` (the
        :class:`~gaitopt.library.TransitionReport`) and ``run``.
    """
    say = line_sink(progress) or (lambda line: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot, spec = problems.default_problem("rabbit")
    speeds = [0.3, 0.4, 0.5, 0.7, 0.9] if quick else parse_range("0.3:1.0:0.1", "speed")
    if quick:
        spec = spec.replace(intervals=12)
    model = build_model(robot)
    lib_path = out / "speed_library"
    say(f"  generating the library ({len(speeds)} speeds, {spec.intervals} intervals) ...")
    generate(model, spec, {"speed": speeds}, lib_path, overwrite=True, progress=False)
    lib = GaitLibrary(lib_path)
    first, second, steps = (4, 10, 16) if quick else (8, 20, 32)
    schedule = [(0, {"speed": 0.4}), (first, {"speed": 0.9}), (second, {"speed": 0.5})]
    ref = LibraryReference(lib, schedule, model)
    run = simulate(model, ComputedTorque(), ref, t_final=60.0, max_steps=steps)
    report = ref.report(run)
    text = f"{report.table()}\n\n{report.settling_table()}\n"
    paths = {
        "speed_library": lib_path,
        "speed_change_md": write_text(out / "speed_change.md", text),
        "speed_profile": _save(plots.speed_profile(run, report), out / "speed_profile.png"),
        "speed_change_gif": animate.animate(
            run, out / "speed_change.gif", model=model, fps=10, speed=2.0, dpi=60
        ),
    }
    say(report.table())
    say(report.settling_table())
    say("  speed_profile.png: speed per step against its target")
    say("  speed_change.gif: RABBIT changing speed (twice real time)")
    return {"paths": paths, "report": report, "run": run}


def _clip(run: Any, t_end: float) -> Any:
    """The first ``t_end`` seconds of a run, as a :class:`gaitopt.viz.plots.Walk`."""
    w = walk_of(run)
    keep = w.t <= t_end
    imp = w.impacts <= t_end
    w.t, w.q, w.dq = w.t[keep], w.q[:, keep], w.dq[:, keep]
    w.impacts = w.impacts[imp]
    w.x_minus, w.x_plus = w.x_minus[:, imp], w.x_plus[:, imp]
    return w
