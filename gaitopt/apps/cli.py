"""The ``gaitopt`` command line (the one module that imports everything)."""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import logging
import math
import os
import re
import sys
import textwrap
import traceback
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from .. import __version__, controllers, problems
from .._util.atomic import beside, check_writable, write_text
from .._util.tables import format_table
from ..library import GaitLibrary, Grid, generate, parse_range
from ..library.executors import DASK_TIMEOUT
from ..library.grid import MAX_POINTS
from ..model import codegen
from ..model.biped import _renamed, build_model
from ..model.robot import RobotSpec, load_robot
from ..optim.defaults import default_spec
from ..optim.gait import Gait, load_gait
from ..optim.schemes import SCHEMES
from ..optim.solve import optimize_gait
from ..optim.spec import HZD, STABILITY_CONTROLLERS, GaitSpec, SolverOptions, StabilityCheck
from ..problems import scenarios

# The simulator, the limit-cycle search (scipy.integrate) and the experiments are
# imported by the commands that use them: a bad argument is refused in a fraction
# of a second, not after a second of imports.

#: The controller families of the evaluation (``gaitopt.apps.evaluation.FAMILIES``;
#: a test keeps the two equal), for the parser's default without importing it.
FAMILY_NAMES = ("pd", "computed-torque", "smc", "adaptive-smc", "adaptive-smc+rnn")


def controller_names() -> list[str]:
    """The choices of ``--controller``: ``passive`` (none) and the controllers the
    command line knows by name (``gaitopt.controllers.CLI_CONTROLLERS``)."""
    extra = getattr(controllers, "CLI_CONTROLLERS", {})
    return list(dict.fromkeys(["computed-torque", "pd", "passive", *extra]))


#: ``gaitopt simulate --max-steps N`` without ``--t-final`` runs for this many
#: times N nominal step durations at most (steps a little slower than the
#: gait's still reach N).
STEPS_TIME_FACTOR = 2.0


#: The messages of the library and the commands (``-v``, ``-q``; see :func:`main`).
logger = logging.getLogger("gaitopt")
#: The progress lines of the commands' long steps, on stderr: shown where it is a
#: terminal, with ``-v`` or ``GAITOPT_PROGRESS=1``; never with ``-q``.
progress_logger = logging.getLogger("gaitopt.progress")


def _say(line: str) -> None:
    """A progress line of a command (stderr; ``-q`` hides it)."""
    progress_logger.info("%s", line)


def _say_indented(line: str) -> None:
    """A progress line of a step within a command."""
    progress_logger.info("  %s", line)


def _report_line(line: str) -> None:
    """A line of a command's report (its results: stdout, whatever ``-q`` says)."""
    print(line, flush=True)


class CLIError(Exception):
    """A user error: printed without a traceback, exit status 2."""


def _out_file(path: str | None, overwrite: bool, flag: str = "--out") -> Path | None:
    """Check an output file before the work: writable, and not replaced unless asked."""
    if path is None:
        return None
    if not path.strip():
        raise CLIError(f"{flag}: must name a file, got an empty path")
    try:
        out = check_writable(path)
    except OSError as exc:
        raise CLIError(f"{flag}: {exc}") from None
    if out.exists() and not overwrite:
        raise CLIError(
            f"{flag}: {out} exists; give --overwrite to replace it (a failed result is then "
            "written beside it, and the file kept)"
        )
    return out


def _out_folder(path: str | None, overwrite: bool, names: Sequence[str]) -> Path | None:
    """Check an output folder before the work: writable, and holding none of the files
    the command writes (``names``) unless ``--overwrite``."""
    if path is None:
        return None
    if not path.strip():
        raise CLIError("--out: must name a folder, got an empty path")
    try:
        out = check_writable(path, folder=True)
        for name in names:
            if (out / name).is_dir() or ((out / name).exists() and not (out / name).is_file()):
                check_writable(out / name)
    except OSError as exc:
        raise CLIError(f"--out: {exc}") from None
    there = [n for n in names if (out / n).exists()]
    if there and not overwrite:
        more = f" and {len(there) - 3} more" if len(there) > 3 else ""
        raise CLIError(
            f"--out: {out} already holds {', '.join(there[:3])}{more}; give --overwrite to "
            "replace them"
        )
    return out


def _save_result(path: Path, save, success: bool, overwrite: bool) -> Path:
    """Save a result with ``save(path)``; an existing file is never replaced by a failed
    result (nor, without ``--overwrite``, at all): the result goes beside it."""
    target = path
    if path.exists() and not success:
        target = beside(path, "failed")
        logger.warning("the result failed: %s kept, the failed result written to %s", path, target)
    elif path.exists() and not overwrite:  # created while the command ran
        target = beside(path, "new")
        logger.warning("%s appeared meanwhile and is kept; the result written to %s", path, target)
    try:
        return Path(save(target))
    except OSError as exc:
        raise CLIError(f"--out: {exc}") from None


def _load_gait(path: str, flag: str = ""):
    """A saved gait; a missing, damaged or edited file is one ``CLIError`` naming it."""
    try:
        return load_gait(path)
    except (OSError, ValueError) as exc:
        text = str(exc)
        if not text.startswith(str(path)):
            text = f"{path}: {text}"
        raise CLIError(f"{flag}: {text}" if flag else text) from None


#: File suffixes of robot descriptions (``--robot``).
ROBOT_SUFFIXES = (".toml", ".json", ".urdf")


def _problem(name: str):
    _not_a_file(name)
    try:
        return problems.get(name)
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _not_a_file(name: str) -> None:
    """Refuse a robot file given as a preset name, saying to use ``--robot``."""
    if name.lower().endswith(ROBOT_SUFFIXES) or "/" in name or Path(name).is_file():
        raise CLIError(
            f"--problem: {name!r} looks like a robot file, not a preset name; give robot "
            f"files with --robot {name} (presets: {', '.join(problems.names())})"
        )


def _robot_file(path: str):
    """The robot description in ``path`` (``--robot``), or one clear line."""
    try:
        return load_robot(path)
    except (ValueError, OSError) as exc:
        raise CLIError(f"--robot: {exc}") from None


def _robot_of(args: argparse.Namespace):
    """The robot of ``--problem NAME`` or ``--robot FILE``."""
    return _robot_file(args.robot) if getattr(args, "robot", None) else _problem(args.problem)


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job, end to end (see :mod:`gaitopt.apps.demo`)."""
    # Lazy: the demo draws figures, and matplotlib would add 0.4 s to every command.
    from . import demo

    if args.states < 1:
        raise CLIError(f"--states: must be >= 1, got {args.states}")
    names = ["gait.h5", "summary.md", "summary.csv", *(f"{n}.png" for n in demo.FIGURES)]
    _out_folder(args.out, args.overwrite, [*names, "walk.gif"])
    demo.run(
        args.out,
        quick=args.quick,
        states=args.states,
        progress=_report_line,  # the demo's report: its results, on stdout
    )
    return 0


def cmd_codegen(args: argparse.Namespace) -> int:
    """Write C sources and a header of a preset's model functions."""
    robot = _robot_of(args)
    out = _out_folder(args.out, args.overwrite, [f"{robot.name}.c", f"{robot.name}.h"])
    assert out is not None
    model = build_model(robot)
    funcs = [_renamed(f, f"{robot.name}_{n}") for n, f in model.functions.items()]
    files = codegen.generate_sources(funcs, robot.name, with_header=True)
    for fname, text in files.items():
        try:
            write_text(out / fname, text)
        except OSError as exc:
            raise CLIError(f"--out: {exc}") from None
        print(f"wrote {out / fname}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Export a saved gait, simulation or library as CSV, MATLAB, NumPy or JSON."""
    from .. import export as ex

    if not args.path.strip():
        raise CLIError("FILE: must name a file, got an empty path")
    if args.out is not None and not args.out.strip():
        raise CLIError("--out: must name a file, got an empty path")
    try:
        out = ex.export(args.path, args.format, args.out, overwrite=args.overwrite)
        from ..files import kind

        written = ex.outputs(out, args.format, kind(args.path))
    except (OSError, ValueError) as exc:
        text = " ".join(str(exc).split())
        raise CLIError(text.replace(" (overwrite=True)", "")) from None
    for path in written:
        print(f"saved {path}")
    return 0


def _spec_from_args(args: argparse.Namespace, check_stability: bool = False):
    """The preset's default gait problem with the options given on the command line
    (``check_stability``: with the stability check of the ``--stability-*`` options)."""
    if getattr(args, "robot", None):
        robot = _robot_file(args.robot)
        if args.slope is not None:
            try:
                robot = robot.replace(slope=args.slope)
            except ValueError as exc:
                raise CLIError(f"--slope: {exc}") from None
    else:
        _not_a_file(args.problem)
        try:
            mod = problems.module(args.problem)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
        robot_overrides = dict(getattr(mod, "DEFAULT_GAIT_ROBOT", {}))
        if args.slope is not None:
            robot_overrides["slope"] = args.slope
    try:
        if getattr(args, "robot", None):
            spec, _ = default_spec(robot)
        else:
            robot = problems.get(args.problem, **robot_overrides)
            spec = mod.default_gait()
        changes: dict = {}
        if args.step_length is not None or args.speed is not None or args.duration is not None:
            # Given step targets replace the preset's; unspecified ones become free.
            changes.update(step_length=args.step_length, speed=args.speed, duration=args.duration)
            if args.step_length is None and args.speed is None:
                changes["step_length"] = spec.step_length
                changes["speed"] = spec.speed
        if args.duration_bounds is not None:
            changes["duration_bounds"] = tuple(args.duration_bounds)
        for key in (
            "cost",
            "torque_limit",
            "intervals",
            "transcription",
            "degree",
            "mu",
            "velocity_limit",
            "min_clearance",
            "mid_step_clearance",
        ):
            value = getattr(args, key)
            if value is not None:
                changes[key] = value
        hzd_options = (args.bezier, args.phase, args.max_delta2)
        if args.hzd is not None or any(v is not None for v in hzd_options):
            if args.hzd is False:
                if args.max_delta2 is not None:
                    raise ValueError("--max-delta2: bounds the HZD restricted map; drop --no-hzd")
                changes["hzd"] = None
            else:
                base = spec.hzd or HZD()
                changes["hzd"] = HZD(
                    bezier_degree=args.bezier if args.bezier is not None else base.bezier_degree,
                    phase=args.phase if args.phase is not None else base.phase,
                    max_delta2=args.max_delta2 if args.max_delta2 is not None else base.max_delta2,
                )
        if check_stability:
            changes["stability"] = StabilityCheck(
                controller=args.stability_controller or "computed-torque",
                closed_loop=True if args.closed_loop_stability else None,
                enforce=bool(args.enforce_stability),
            )
        solver = spec.solver
        sol_changes = {
            k: getattr(args, k)
            for k in ("tol", "max_iter", "max_cpu_time", "compile", "print_level")
            if getattr(args, k) is not None
        }
        if sol_changes:
            changes["solver"] = SolverOptions(**{**dataclasses.asdict(solver), **sol_changes})
        spec = spec.replace(**changes)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    # spec.derived: what default_spec derived, less the fields given here (replace drops them).
    if spec.derived:
        # The problem solved: part of the command's report.
        print(f"defaults derived from {robot.name}:", flush=True)
        for key, how in spec.derived.items():
            print(f"  {key} = {_show_value(getattr(spec, key))}: {how}", flush=True)
    return robot, spec


def _show_value(value) -> str:
    """A spec value in one short line."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, tuple):
        return "(" + ", ".join(_show_value(v) for v in value) + ")"
    return str(value)


def _solve_gait(robot: RobotSpec, spec: GaitSpec) -> Gait:
    """Optimise ``spec`` on ``robot``; print the summary and the stability check (the
    gait is returned whether it solved or not)."""
    _say(
        f"optimising a {robot.name} gait ({spec.transcription}, N = {spec.intervals}"
        f"{', HZD' if spec.hzd else ''}) ..."
    )
    model = build_model(robot)
    try:
        gait = optimize_gait(model, spec)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(gait.summary())
    if gait.stability is not None:
        print(f"stability: {gait.stability.summary()}")
        if gait.stability.status == "unstable":
            hint = "" if spec.stability and spec.stability.enforce else "; try --enforce-stability"
            logger.warning("this gait is not stable under its controller%s", hint)
    return gait


def _failed_solve(gait: Gait) -> int:
    """Report a gait solve that failed (a command that needed its gait): exit status 1."""
    print(
        f"gaitopt: the gait optimisation failed: {gait.status}: {gait.message}",
        file=sys.stderr,
    )
    return 1


def _gait_to_track(args: argparse.Namespace, check_stability: bool = False) -> Gait | None:
    """The gait of ``--gait FILE``, or the default gait of ``--problem``/``--robot``
    optimised with the gait options (``None``: the solve failed, and said so)."""
    if args.gait:
        given = _gait_options_given(args)
        if given:
            raise CLIError(
                f"{given[0]}: sets the gait problem of --problem or --robot; a gait file "
                "(--gait) is already solved"
            )
        return _load_gait(args.gait, "--gait")
    gait = _solve_gait(*_spec_from_args(args, check_stability=check_stability))
    if not gait.success:
        _failed_solve(gait)
        return None
    return gait


def cmd_optimize(args: argparse.Namespace) -> int:
    """Optimise a gait of a preset; print its summary and save it."""
    robot, spec = _spec_from_args(args, check_stability=not args.no_stability)
    out = _out_file(args.out, args.overwrite)
    gait = _solve_gait(robot, spec)
    if out is not None:
        path = _save_result(out, gait.save, gait.success, args.overwrite)
        print(f"saved {path}")
    return 0 if gait.success else 1


def _not_the_source(out: Path, source: str) -> None:
    """Refuse an output that is the file it is made from, or inside the library folder
    it is made from (``--overwrite`` would destroy the source)."""
    src = Path(source)
    if out.exists() and src.exists() and os.path.samefile(out, src):
        raise CLIError(f"--out: {out} is {source} itself; give another --out")
    if src.is_dir() and src.resolve() in out.resolve().parents:
        raise CLIError(f"--out: {out} is inside the library folder {source}; give another --out")


def cmd_show(args: argparse.Namespace) -> int:
    """Print the summary of any saved file: a gait, a simulation, a library or a tuning."""
    from . import inspect

    try:
        what, obj = inspect.load(args.path)
        text = inspect.summary(what, obj)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(text)
    return 0


def _inspected(args: argparse.Namespace):
    """The file of ``gaitopt plot/animate``, or the library point ``--point``/``--at`` select."""
    from . import inspect

    try:
        at = inspect.parse_at(args.at or [])
        return inspect.open_subject(args.path, args.point, at)
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _pick_options(p: argparse.ArgumentParser, verb: str) -> None:
    """``--point`` and ``--at``, which pick the gait of a library to ``verb``
    (:func:`_inspected`)."""
    p.add_argument("--point", metavar="KEY", help=f"a library: {verb} the gait of this point")
    p.add_argument(
        "--at",
        action="append",
        metavar="AXIS=VALUE",
        help=f"a library: {verb} the solved gait nearest to these grid values (repeatable)",
    )


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw one figure of a saved file into a PNG, PDF or SVG file."""
    from . import inspect

    try:
        inspect.check_dpi(args.dpi)
        inspect.figure_format(args.out)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    out = _out_file(args.out, args.overwrite)
    assert out is not None  # --out is required
    _not_the_source(out, args.path)
    sub = _inspected(args)
    try:
        fig = inspect.figure(sub, args.kind)
        path = _save_result(
            out, lambda p: inspect.save_figure(fig, p, dpi=args.dpi), True, args.overwrite
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(f"saved {path}")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    """Write the stick-figure animation of a saved gait or simulation (GIF or MP4)."""
    from . import inspect

    try:
        inspect.check_animation(args.fps, args.speed, args.dpi)
        inspect.animation_suffix(args.out)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    out = _out_file(args.out, args.overwrite)
    assert out is not None  # --out is required
    _not_the_source(out, args.path)
    sub = _inspected(args)
    try:
        inspect.check_animation_size(sub, args.fps, args.speed, args.dpi)
        path = _save_result(
            out,
            lambda p: inspect.animate(sub, p, fps=args.fps, speed=args.speed, dpi=args.dpi),
            True,
            args.overwrite,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(f"saved {path}")
    return 0


def _controller(name: str, args: argparse.Namespace):
    table = {
        "computed-torque": lambda: controllers.ComputedTorque(),
        "pd": lambda: controllers.PD(),
        "passive": lambda: None,
    }
    extra = getattr(controllers, "CLI_CONTROLLERS", {})
    table.update(extra)
    if name not in table:
        raise CLIError(f"unknown controller {name!r}; known controllers: {', '.join(table)}")
    return table[name]()


def cmd_simulate(args: argparse.Namespace) -> int:
    """Simulate a saved gait in closed loop; print a summary and save the result."""
    from ..sim.reference import reference_from_gait
    from ..sim.simulation import simulate

    out = _out_file(args.out, args.overwrite)
    gait = _gait_to_track(args, check_stability=not args.no_stability)
    if gait is None:
        return 1
    model = build_model(gait.robot)
    t_final = args.t_final
    if t_final is None:
        t_final = 10.0
        if isinstance(args.max_steps, int) and args.max_steps > 0:
            t_final = STEPS_TIME_FACTOR * args.max_steps * gait.duration
    try:
        scenario = scenarios.get(args.scenario) if args.scenario else None
        controller = _controller(args.controller, args)
        ref = reference_from_gait(model, gait, args.reference)
        _say(
            f"simulating {gait.robot.name}: {args.controller}, {ref.kind}-based reference, "
            f"{t_final:g} s{f' or {args.max_steps} steps' if args.max_steps else ''}, "
            f"scenario {args.scenario or 'nominal'} ..."
        )
        result = simulate(
            model,
            controller,
            ref,
            t_final=t_final,
            h=args.h,
            integrator=args.integrator,
            scenario=scenario,
            max_steps=args.max_steps,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(result.summary())
    if out is not None:
        print(f"saved {_save_result(out, result.save, result.success, args.overwrite)}")
    return 0 if result.success else 1


def cmd_stability(args: argparse.Namespace) -> int:
    """Find a limit cycle and print its fixed point and eigenvalues."""
    from ..sim.poincare import find_limit_cycle

    guess = None
    if args.problem and not _gait_options_given(args):
        robot = _problem(args.problem)
        guess = problems.module(args.problem).__dict__.get("PASSIVE_GAIT_GUESS")
    if guess is not None:
        # A preset with a passive gait: the passive limit cycle, no controller.
        lc = find_limit_cycle(
            build_model(robot), guess=guess, jacobian=args.jacobian, progress=_say
        )
    else:
        given = (
            args.stability_controller,
            args.closed_loop_stability or None,
            args.enforce_stability or None,
        )
        gait = _gait_to_track(args, check_stability=any(v is not None for v in given))
        if gait is None:
            return 1
        model = build_model(gait.robot)
        controller = _controller(args.controller, args)
        try:
            lc = find_limit_cycle(
                model,
                controller,
                gait if controller else None,
                guess=gait,
                jacobian=args.jacobian,
                progress=_say,
            )
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    print(lc.summary())
    return 0 if lc.success else 1


def _experiment_inputs(
    args: argparse.Namespace, held_out: bool = False, scenarios: bool = True
) -> tuple | None:
    """The model and gait of an experiment: ``--gait FILE``, or the default gait of
    ``--robot FILE`` or ``--problem NAME`` (default five_link: the paper's HZD gait),
    optimised first (``None``: the solve failed, and said so). ``scenarios``: the
    paper's scenarios and the tuning's cases are run, ``held_out``: the held-out
    cases too (the robot must have the parts they name)."""
    from . import experiments

    if args.gait:
        gait = _load_gait(args.gait, "--gait")
        robot, flag = gait.robot, "--gait"
    elif args.robot:
        robot, flag = _robot_file(args.robot), "--robot"
    else:
        robot, flag = _problem(args.problem or "five_link"), "--problem"
    model = build_model(robot)
    missing = experiments.missing_for(model, held_out=held_out)
    if scenarios and (missing["parameters"] or missing["points"]):
        what = [*missing["parameters"], *(f"point {p}" for p in missing["points"])]
        raise CLIError(
            f"{flag}: the experiments' scenarios fault and push named parts of the five-link "
            f"walker, and {robot.name} lacks {', '.join(what)} (links named stance_shin, "
            "stance_thigh, torso are needed)"
        )
    if args.gait:
        return model, gait
    if not args.robot and (args.problem or "five_link") == "five_link":
        _say("optimising the five_link HZD gait ...")
        return model, experiments.paper_gait(model)
    # Another robot: its default gait problem, as `gaitopt optimize` solves it.
    defaults = argparse.ArgumentParser(add_help=False)
    _add_optimize_options(defaults, stability_check=False)
    spec_args = defaults.parse_args([])
    spec_args.problem, spec_args.robot = args.problem, args.robot
    _, spec = _spec_from_args(spec_args)
    gait = _solve_gait(robot, spec)
    if not gait.success:
        _failed_solve(gait)
        return None
    return model, gait


def _tuning(args: argparse.Namespace, model, gait):
    """The tuning of ``--tuning FILE``, or the shipped one (re-tuned if it does not fit)."""
    from . import evaluation

    say = _say_indented
    try:
        if getattr(args, "tuning", None):
            tuning = evaluation.load_tuning(args.tuning)
            problem = evaluation.tuning_mismatch(tuning, model, gait)
            if problem:
                raise CLIError(f"--tuning {args.tuning}: {problem}")
            return tuning
        if model.robot.name != "five_link":
            _say(
                f"re-tuning every controller for {model.robot.name} by the evaluation's "
                f"protocol ({evaluation.Protocol().budget} runs of the training cases per "
                "controller: from half a minute to a few minutes on two cores, 2 min for "
                "rabbit; `gaitopt experiment tune --out FILE` saves one for --tuning) ..."
            )
        return evaluation.default_tuning(model, gait, progress=say)
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def cmd_experiment(args: argparse.Namespace) -> int:
    """The controller experiments: tune, paper (the comparison), robustness."""
    from . import evaluation, experiments

    if args.name == "tune":
        return _cmd_tune(args)
    if args.name == "robustness":
        return _cmd_robustness(args)
    names = ["tuning.json", "paper.md", "paper.csv"]
    if not args.no_held_out:
        names += ["comparison.md", "comparison.csv", "ablation.md"]
    _out_folder(args.out, args.overwrite, names)
    inputs = _experiment_inputs(args, held_out=not args.no_held_out)
    if inputs is None:
        return 1
    model, gait = inputs
    letters = [s.strip().upper() for s in args.scenarios.split(",") if s.strip()]
    try:
        scales = [float(v) for v in args.mass_scales.split(",") if v.strip()]
    except ValueError:
        raise CLIError(
            f"--mass-scales: expected numbers separated by commas, got {args.mass_scales!r}"
        ) from None
    tuning = _tuning(args, model, gait)
    say = _say_indented
    try:
        sample_time = None if args.continuous else args.sample_time
        configs = [("as published", evaluation.as_published(sample_time))]
        if sample_time is not None:
            # The tuned gains are for the protocol's sampled controllers.
            configs.append(("tuned", tuning.controllers(sample_time)))
        results = {}
        for conf, ctrls in configs:
            results[conf] = experiments.paper(
                model,
                gait,
                controllers=ctrls,
                scenarios=letters,
                mass_scales=scales,
                steps=args.steps,
                event_time=args.event_time,
                sample_time=sample_time,
                configuration=conf,
                progress=say,
            )
        held = abl = None
        if not args.no_held_out:
            held = experiments.comparison(model, gait, tuning, steps=args.steps, progress=say)
            abl = experiments.ablation(model, gait, tuning, steps=args.steps, progress=say)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(tuning.table())
    print()
    if held is not None and abl is not None:
        print(held.summary())
        print()
        print(abl.table())
        print()
        print(abl.learning_table())
        print()
    for res in results.values():
        print(res.table())
        print()
    if args.out:
        out = Path(args.out)
        try:
            written = [tuning.save(out / "tuning.json")]
            merged = experiments.ExperimentResult.merge(list(results.values()))
            written += list(merged.save(out))
            if held is not None and abl is not None:
                written += list(held.save(out))
                written.append(write_text(out / "ablation.md", abl.markdown()))
        except OSError as exc:
            raise CLIError(f"--out: {exc}") from None
        print("saved " + ", ".join(str(p) for p in written))
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from . import evaluation

    out = None
    if args.out is not None:
        if not args.out.strip():
            raise CLIError("--out: must name a file or a folder, got an empty path")
        out = Path(args.out)
        if out.suffix != ".json":
            out = out / "tuning.json"
        _out_file(str(out), args.overwrite)
    inputs = _experiment_inputs(args)
    if inputs is None:
        return 1
    model, gait = inputs
    families = [f.strip() for f in args.controllers.split(",") if f.strip()] or None
    try:
        protocol = evaluation.Protocol(budget=args.budget, seed=args.seed)
        tuning = evaluation.tune(
            model,
            gait,
            families=families,
            protocol=protocol,
            progress=_say_indented,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(tuning.table())
    ok = all(r.status == "tuned" for r in tuning.results.values())
    if out is not None:
        print(f"saved {_save_result(out, tuning.save, ok, args.overwrite)}")
    return 0 if ok else 1


def _cmd_robustness(args: argparse.Namespace) -> int:
    from . import evaluation
    from . import robustness as rob

    names = ["robustness.csv", "robustness.md", *(f"robustness_{k}.png" for k in rob.SWEEPS)]
    _out_folder(args.out, args.overwrite, names)
    # As published, the maps need no tuning: no scenario names a part of the robot.
    tuned = args.configuration != "as-published" and not args.tuning
    inputs = _experiment_inputs(args, scenarios=tuned)
    if inputs is None:
        return 1
    model, gait = inputs
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    known = list(evaluation.FAMILIES)
    for n in names:
        if n not in known:
            raise CLIError(f"--controllers: unknown controller {n!r}; known: {', '.join(known)}")
    if args.configuration == "as-published":
        pool = evaluation.as_published(args.sample_time)
    else:
        pool = _tuning(args, model, gait).controllers(args.sample_time)
    try:
        result = rob.robustness(
            model,
            gait,
            {n: pool[n] for n in names},
            sweeps=rob.default_sweeps(model, args.size),
            steps=args.steps,
            threads=args.threads,
            progress=_say_indented,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(result.table())
    if args.out:
        try:
            paths = result.save(args.out)
        except OSError as exc:
            raise CLIError(f"--out: {exc}") from None
        print("saved " + ", ".join(str(p) for p in paths.values()))
    return 0


#: Python keywords in the library's messages, and the flags that set them.
_LIBRARY_FLAGS = (
    ("resume=True", "--resume"),
    ("overwrite=True", "--overwrite"),
    ("retry_failed=True", "--retry-failed"),
    ("max_points=", "--max-points"),
    ("dask_timeout=", "--dask-timeout"),
    ("dask_scheduler:", "--dask-scheduler:"),
    ("dask_timeout:", "--dask-timeout:"),
    ("max_points:", "--max-points:"),
    ("workers:", "--workers:"),
)


#: A message about a grid axis (``step_length[2]: ...``), named by its API name.
_AXIS_FIELD = re.compile(r"^(speed|step_length|slope)(\[\d+\])?:")


def _library_error(exc: Exception) -> CLIError:
    """A library error with the CLI's flags in place of the API's keywords."""
    msg = _AXIS_FIELD.sub(lambda m: f"--{m.group(1).replace('_', '-')}:", str(exc))
    for keyword, flag in _LIBRARY_FLAGS:
        msg = msg.replace(keyword, flag)
    return CLIError(msg)


def _int_option(flag: str, text: str | None, lo: int) -> int | None:
    if text is None:
        return None
    try:
        value = int(text.strip())
    except ValueError:
        raise CLIError(f"{flag}: must be an integer >= {lo}, got {text!r}") from None
    if value < lo:
        raise CLIError(f"{flag}: must be an integer >= {lo}, got {value}")
    return value


def _float_option(flag: str, text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text.strip())
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise CLIError(f"{flag}: must be a number of seconds > 0, got {text!r}")
    return value


def cmd_library_generate(args: argparse.Namespace) -> int:
    """Generate (or resume) a gait library over a grid."""
    max_points = _int_option("--max-points", args.max_points, 1) or MAX_POINTS
    workers = _int_option("--workers", args.workers, 1)
    dask_local = _int_option("--dask-local", args.dask_local, 1)
    dask_timeout = _float_option("--dask-timeout", args.dask_timeout) or DASK_TIMEOUT
    if sum(v is not None for v in (workers, dask_local, args.dask_scheduler)) > 1:
        raise CLIError("--workers, --dask-local, --dask-scheduler: give at most one of them")
    if args.dask_scheduler is not None and not args.dask_scheduler.strip():
        raise CLIError("--dask-scheduler: expected an address such as tcp://host:8786, got ''")
    axes = {}
    try:
        for name in ("speed", "step_length", "slope"):
            text = getattr(args, name)
            if text is not None:
                axes[name] = parse_range(text, f"--{name.replace('_', '-')}", max_points)
        if not axes:
            raise ValueError("give at least one of --speed, --step-length, --slope")
        grid = Grid(axes, max_points=max_points)
    except ValueError as exc:
        raise _library_error(exc) from None
    spec_args = argparse.Namespace(**vars(args))
    spec_args.speed = spec_args.step_length = spec_args.slope = None
    given = (
        args.stability_controller,
        args.closed_loop_stability or None,
        args.enforce_stability or None,
    )
    robot, spec = _spec_from_args(spec_args, check_stability=any(v is not None for v in given))
    if "speed" in axes and "step_length" not in axes and spec.step_length is None:
        raise CLIError("--speed: the preset's gait has no step length; give --step-length too")
    model = build_model(robot)
    executor = "dask" if dask_local else None
    print(f"grid: {grid.describe()}", flush=True)  # the report's header
    _say(f"generating {len(grid)} gaits of {robot.name} into {args.out} ...")
    try:
        report = generate(
            model,
            spec,
            grid,
            args.out,
            executor=executor,
            workers=dask_local or workers,
            dask_scheduler=args.dask_scheduler,
            dask_timeout=dask_timeout,
            max_points=max_points,
            resume=args.resume,
            overwrite=args.overwrite,
            retry_failed=args.retry_failed,
            stability=args.stability,
            # A progress display as the progress lines: -q, GAITOPT_PROGRESS=0 hide it.
            progress=not args.no_progress and progress_logger.isEnabledFor(logging.INFO),
        )
    except (ValueError, OSError) as exc:
        raise _library_error(exc) from None
    print(report.table())
    return 0 if not report.failed else 1


def cmd_library_show(args: argparse.Namespace) -> int:
    """Print a library's summary."""
    from .inspect import library_table

    try:
        text = library_table(GaitLibrary(args.path))
    except (OSError, ValueError) as exc:
        msg = str(exc)
        raise CLIError(msg if msg.startswith(args.path) else f"{args.path}: {msg}") from None
    print(text)
    return 0


def cmd_library_migrate(args: argparse.Namespace) -> int:
    """Convert a version-1 library file into a version-2 library folder."""
    from ..library.store import migrate

    try:
        out = migrate(args.path, args.out, overwrite=args.overwrite)
        lib = GaitLibrary(out)
    except (OSError, ValueError) as exc:
        msg = str(exc).replace("overwrite=True (--overwrite)", "--overwrite")
        raise CLIError(msg if msg.startswith(args.path) else f"{args.path}: {msg}") from None
    print(f"migrated {args.path} (version 1) to {out} (version {lib.version}): {lib!r}")
    return 0


def cmd_library_view(args: argparse.Namespace) -> int:
    """Write a library's viewer page: one self-contained HTML file."""
    from ..files import kind
    from ..viz.viewer import library_html

    try:
        what = kind(args.path)
    except (OSError, ValueError) as exc:
        raise CLIError(str(exc)) from None
    if what != "library":
        raise CLIError(f"{args.path}: a {what} file, not a gait library")
    out = _out_file(args.out, args.overwrite)
    assert out is not None  # --out is required
    _not_the_source(out, args.path)
    try:
        page = library_html(args.path)
    except (OSError, ValueError) as exc:
        msg = str(exc)
        raise CLIError(msg if msg.startswith(args.path) else f"{args.path}: {msg}") from None
    out = _save_result(out, lambda p: write_text(p, page), True, args.overwrite)
    print(f"wrote {out} ({len(page.encode('utf-8')) / 1e3:.0f} kB): open it in a browser")
    return 0


# ------------------------------------------------------------ gaitopt robot
def cmd_robot_schema(args: argparse.Namespace) -> int:
    """Print the JSON Schema of robot description files."""
    import json

    from ..model.robot import robot_schema

    print(json.dumps(robot_schema(), indent=2))
    return 0


def _pose(text: str, names: Sequence[str], degrees: bool) -> list[float]:
    """The link angles of ``--pose`` (comma-separated, in coordinate order), rad."""
    unit = "deg" if degrees else "rad"
    want = f"{len(names)} comma-separated link angles in {unit} ({', '.join(names)})"
    parts = [t.strip() for t in text.split(",")]
    values = []
    for part in parts:
        try:
            v = float(part)
        except ValueError:
            raise CLIError(f"--pose: expected {want}, got {text!r}") from None
        if not math.isfinite(v):
            raise CLIError(f"--pose: expected {want}, got {part!r} in {text!r}")
        values.append(math.radians(v) if degrees else v)
    if len(values) != len(names):
        raise CLIError(f"--pose: expected {want}, got {len(values)} values: {text!r}")
    return values


def _robot_facts(robot, model, path: str) -> str:
    """The facts of a robot description, as ``gaitopt robot check`` prints them."""
    lines = [f"{path}: a valid robot description", f"name: {robot.name}"]
    lines.append(f"source: {robot.source or '-'}")
    heads = ["link", "parent", "joint", "length [m]", "mass [kg]", "com [m]"]
    normals = any(link.com_normal for link in robot.links)
    heads += ["com_normal [m]"] if normals else []
    heads += ["inertia [kg m^2]", "actuated", "direction"]
    rows = []
    for link in robot.links:
        row = [link.name, link.parent, link.joint if link.parent else None]
        row += [link.length, link.mass, link.com]
        row += [link.com_normal or 0.0] if normals else []
        row += [link.inertia, link.actuated if link.parent else None, link.direction]
        rows.append(row)
    fmts: list[str | None] = [None, None, None, "g", "g", "g"]
    fmts += ["g"] if normals else []
    fmts += ["g", None, None]
    lines.append(format_table(heads, rows, fmts, title="links (in coordinate order):"))
    for pm in robot.point_masses:
        lines.append(f"point mass {pm.name}: {pm.mass:g} kg on {pm.link} at {pm.distance:g} m")
    lines.append(f"total mass: {robot.total_mass:.10g} kg")
    lines.append(f"leg length: {robot.leg_length:.10g} m")
    inputs = ", ".join(model.input_names) or "none (a passive walker)"
    lines.append(f"actuated joints (inputs u, in order): {inputs}")
    by_name = robot.link_map
    for role, foot in zip(("stance", "swing"), robot.feet):
        s = by_name[foot.link].length if foot.distance is None else foot.distance
        where = f"{s:g} m along {foot.link}"
        if foot.normal:
            where += f", {foot.normal:g} m off its line"
        lines.append(f"{role} foot: {foot.name} ({where})")
    lines.append(
        f"legs (foot to hip): stance {', '.join(robot.legs[0])}; swing {', '.join(robot.legs[1])}"
    )
    lines.append(f"coordinates (q, in order): {', '.join(model.coordinate_names)}")
    sym = (
        "yes"
        if model.symmetric
        else (
            "no (the legs are not mirror images: the impact map's relabelling hands the next "
            "step to the mirrored robot)"
        )
    )
    lines.append(f"symmetric: {sym}")
    return "\n".join(lines)


def cmd_robot_check(args: argparse.Namespace) -> int:
    """Validate a robot file, print its facts and (``--out``) draw it."""
    out = _out_file(args.out, args.overwrite)
    if out is not None and out.suffix.lower() != ".png":
        raise CLIError(f"--out: the drawing is a .png file, got {out.name!r}")
    imported = None
    try:
        if Path(args.file).suffix.lower() == ".urdf":
            from ..model.urdf import import_urdf

            imported = import_urdf(args.file)  # once: the robot and its coordinate map
            robot = imported.robot
        else:
            robot = load_robot(args.file)
    except (ValueError, OSError) as exc:
        text = " ".join(str(exc).split())
        raise CLIError(text if text.startswith(args.file) else f"{args.file}: {text}") from None
    try:
        model = build_model(robot)
    except ValueError as exc:
        raise CLIError(f"{args.file}: {exc}") from None
    pose = None
    if args.pose is not None:
        pose = _pose(args.pose, model.coordinate_names, args.degrees)
    elif args.degrees:
        raise CLIError("--degrees: gives --pose in degrees; give --pose too")
    print(_robot_facts(robot, model, args.file))
    if imported is not None:
        print()
        print("coordinate map to the URDF's joints:")
        print(imported.summary())
    if out is not None:
        from ..viz.animation import poses

        qs = [[0.0] * model.nq]
        titles = ["zero pose (standing upright)"]
        if pose is not None:
            qs.append(pose)
            unit, shown = ("deg", map(math.degrees, pose)) if args.degrees else ("rad", pose)
            titles.append(f"--pose ({', '.join(f'{v:g}' for v in shown)}) {unit}")
        try:
            poses(model, qs, out, titles=titles)
        except OSError as exc:
            raise CLIError(f"--out: {exc}") from None
        print(f"saved {out}")
    return 0


def _lock_values(items: list[str] | None) -> dict[str, float]:
    """``--lock NAME[=VALUE] ...`` as a mapping (VALUE in rad, or m; default 0)."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not name:
            raise CLIError(f"--lock: expected NAME or NAME=VALUE, got {item!r}")
        try:
            out[name] = float(value) if sep else 0.0
        except ValueError:
            raise CLIError(
                f"--lock {item}: VALUE must be a number (rad or m), got {value!r}"
            ) from None
        if not math.isfinite(out[name]):
            raise CLIError(f"--lock {item}: VALUE must be finite, got {value!r}")
    return out


def cmd_robot_import(args: argparse.Namespace) -> int:
    """Import a URDF as a planar biped and write it as a TOML or JSON robot file."""
    from ..model.urdf import import_urdf

    out = Path(args.out)
    if out.suffix.lower() not in (".toml", ".json"):
        raise CLIError(f"--out: must end in .toml or .json, got {args.out!r}")
    if out.exists() and not args.overwrite:
        raise CLIError(f"--out: {out} exists; give --overwrite to replace it")
    options: dict[str, Any] = {"lock": _lock_values(args.lock), "asymmetric": args.asymmetric}
    if args.contacts:
        options["contacts"] = tuple(args.contacts)
    if args.actuated is not None:
        options["actuated"] = args.actuated
    if args.torso:
        options["torso"] = args.torso
    if args.name:
        options["name"] = args.name
    try:
        imported = import_urdf(args.urdf, **options)
        print(imported.summary())
        path = imported.robot.save(out)
    except (ValueError, OSError) as exc:
        raise CLIError(str(exc)) from None
    print(f"saved {path}")
    return 0


def cmd_problems(args: argparse.Namespace) -> int:
    """List the presets and their parameters."""
    for name in (*problems.names(), *problems.INTERIM):
        params = ", ".join(f"{k}={v}" for k, v in problems.parameters(name).items())
        note = " (interim default problem)" if name in problems.INTERIM else ""
        print(f"{name}{note}: {params}")
    return 0


def _add_robot_choice(
    p: argparse.ArgumentParser,
    gait: str | None = None,
    problem: str = "preset name (see `gaitopt problems`)",
    required: bool = True,
) -> None:
    """``--problem NAME`` or ``--robot FILE``, one of them (``gait``: the help of a
    third choice, ``--gait FILE``)."""
    g = p.add_mutually_exclusive_group(required=required)
    if gait is not None:
        g.add_argument("--gait", help=gait)
    g.add_argument("--problem", help=problem)
    g.add_argument(
        "--robot",
        metavar="FILE",
        help="a robot description (TOML, JSON or URDF); its gait problem is scaled from its size",
    )


def _add_controller_option(p: argparse.ArgumentParser) -> None:
    """``--controller``: the controller that tracks the gait (``simulate``, ``stability``)."""
    p.add_argument(
        "--controller",
        default="computed-torque",
        choices=controller_names(),
        help="the controller that tracks the gait (passive: none)",
    )


def _add_gait_options(p: argparse._ActionsContainer, ranges: bool = False) -> None:
    """The gait-problem options of ``optimize`` (``ranges``: without the grid's axes)."""
    if not ranges:
        p.add_argument("--step-length", type=float, help="step length, m")
        p.add_argument("--speed", type=float, help="average speed, m/s")
    p.add_argument("--duration", type=float, help="fixed step duration, s")
    p.add_argument(
        "--duration-bounds",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="bounds of a free step duration, s",
    )
    if not ranges:
        p.add_argument("--slope", type=float, help="ground slope, rad (positive downhill)")
    p.add_argument(
        "--cost",
        choices=["torque_squared_per_distance", "torque_squared", "cost_of_transport"],
        help="the cost to minimise",
    )
    p.add_argument("--torque-limit", type=float, help="|u| limit on every joint, N m")
    p.add_argument("--velocity-limit", type=float, help="|dq| limit, rad/s")
    p.add_argument("--min-clearance", type=float, help="swing-foot clearance, m")
    p.add_argument("--mid-step-clearance", type=float, help="swing-foot height at mid-step, m")
    p.add_argument("--mu", type=float, help="friction coefficient")
    p.add_argument("--transcription", choices=list(SCHEMES), help="the transcription scheme")
    p.add_argument("--intervals", type=int, help="number of mesh intervals N")
    p.add_argument("--degree", type=int, help="Radau degree d")
    p.add_argument(
        "--hzd",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Bezier virtual constraints (hybrid zero dynamics)",
    )
    p.add_argument("--bezier", type=int, help="Bezier degree M (implies --hzd)")
    p.add_argument(
        "--max-delta2",
        type=float,
        help="HZD: bound on the restricted map's delta_zero^2, in (0, 1) (implies --hzd)",
    )
    p.add_argument(
        "--phase", choices=["hip_position", "stance_leg_angle"], help="HZD phase variable"
    )
    p.add_argument("--tol", type=float, help="Ipopt tolerance")
    p.add_argument("--max-iter", type=int, help="Ipopt iteration limit")
    p.add_argument("--max-cpu-time", type=float, help="Ipopt CPU-time limit, s")
    p.add_argument("--compile", choices=["auto", "yes", "no"], help="compiled NLP functions")
    p.add_argument("--print-level", type=int, help="Ipopt print level (0-12)")
    p.add_argument(
        "--stability-controller",
        choices=list(STABILITY_CONTROLLERS),
        help="the stability check's controller (default computed-torque)",
    )
    p.add_argument(
        "--closed-loop-stability",
        action="store_true",
        help="check HZD gaits' closed-loop Poincare eigenvalues too",
    )
    p.add_argument(
        "--enforce-stability",
        action="store_true",
        help="if the gait is unstable, solve again under the HZD restriction with delta^2 <= 0.9",
    )


def _add_optimize_options(p: argparse._ActionsContainer, stability_check: bool = True) -> None:
    """The options of ``optimize`` that set the gait problem (``stability_check``: with
    ``--no-stability``, the stability check of the gait found being on by default)."""
    _add_gait_options(p)
    if stability_check:
        p.add_argument(
            "--no-stability",
            action="store_true",
            help="skip the stability check of the gait found (on by default)",
        )


def _gait_options_given(args: argparse.Namespace) -> list[str]:
    """The gait-problem options given on the command line (as ``--flag``)."""
    probe = argparse.ArgumentParser(add_help=False)
    _add_optimize_options(probe)
    return [
        a.option_strings[0]
        for a in probe._actions
        if getattr(args, a.dest, None) not in (None, False)
    ]


#: A ``{a,b,c}`` metavar longer than this shows the option's name instead (the
#: choices are listed in its help).
CHOICES_METAVAR_WIDTH = 30


class HelpFormatter(argparse.HelpFormatter):
    """The help of every ``gaitopt`` command: each option's default and choices stated.

    An option with choices ends its help with ``(choices: a, b, c)``; one that takes
    a value and has a default other than ``None`` ends it with ``(default: X)``
    (unless the help names ``%(default)s`` itself). Flags (``store_true``, ``-v``)
    state their meaning, no default. A short set of choices is the metavar
    (``{rk4,adaptive}``), a long one the option's name (``COST``). Subcommands are
    listed one a line with their help, under the metavar ``COMMAND``.
    """

    @staticmethod
    def shows_default(action: argparse.Action) -> bool:
        """Whether the help of ``action`` states its default (a value, not a flag)."""
        return (
            action.nargs != 0
            and action.default is not None
            and action.default is not argparse.SUPPRESS
            and not isinstance(action, argparse._SubParsersAction)
        )

    @staticmethod
    def shows_choices(action: argparse.Action) -> bool:
        """Whether the help of ``action`` lists its choices (subcommands: one a line)."""
        return action.choices is not None and not isinstance(action, argparse._SubParsersAction)

    def _with_extras(self, action: argparse.Action, text: str) -> str:
        extra = []
        if self.shows_choices(action) and "%(choices)" not in text:
            extra.append("(choices: %(choices)s)")
        if self.shows_default(action) and "%(default)" not in text:
            extra.append("(default: %(default)s)")
        return " ".join([text.rstrip(), *extra]).strip()

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        return text if text is argparse.SUPPRESS else self._with_extras(action, text)

    def _format_action(self, action: argparse.Action) -> str:
        # An option without help still states its default and choices.
        if not (action.help and action.help.strip()):
            extras = self._with_extras(action, "")
            if extras:
                action = copy.copy(action)
                action.help = extras
        return super()._format_action(action)

    def _split_lines(self, text: str, width: int) -> list[str]:
        # Not within a name (computed-torque) nor a path.
        text = " ".join(text.split())
        return textwrap.wrap(text, width, break_on_hyphens=False, break_long_words=False)

    def _metavar_formatter(self, action: argparse.Action, default_metavar: str):
        if isinstance(action, argparse._SubParsersAction):
            action = copy.copy(action)
            action.metavar = "COMMAND"
        elif action.metavar is None and action.choices is not None:
            braces = "{" + ",".join(str(c) for c in action.choices) + "}"
            if len(braces) > CHOICES_METAVAR_WIDTH:
                action = copy.copy(action)
                action.metavar = default_metavar
        return super()._metavar_formatter(action, default_metavar)


class _VerboseCount(argparse.Action):
    """``-v`` after a subcommand: counted where ``-v`` before it is, and added to it."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, (getattr(namespace, self.dest, None) or 0) + 1)


#: The help of ``-v`` and ``-q`` (on ``gaitopt`` and after every subcommand).
VERBOSE_HELP = "more messages on stderr: -v the steps' information, -vv debugging too"
QUIET_HELP = "no progress, information or warnings on stderr (results and errors still shown)"


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line (``gaitopt optimize: error: argument
    --intervals: invalid int value: '1.5' (see gaitopt optimize --help)``), exit 2;
    every option's default and choices in the help (:class:`HelpFormatter`, for the
    subcommands' parsers too), and ``-v``/``-q`` accepted after every subcommand."""

    def __init__(
        self,
        *,
        formatter_class: type[argparse.HelpFormatter] = HelpFormatter,
        top: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(formatter_class=formatter_class, **kwargs)
        if top:
            self.add_argument("-v", "--verbose", action="count", default=0, help=VERBOSE_HELP)
            self.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)
        elif self.add_help:
            # After the subcommand: added to the count given before it (main reads both).
            self.add_argument(
                "-v",
                "--verbose",
                action=_VerboseCount,
                dest="verbose_after",
                default=argparse.SUPPRESS,
                help=VERBOSE_HELP,
            )
            self.add_argument(
                "-q",
                "--quiet",
                action="store_true",
                dest="quiet_after",
                default=argparse.SUPPRESS,
                help=QUIET_HELP,
            )

    def _print_message(self, message: str, file: Any = None) -> None:
        # argparse would swallow a closed pipe (``gaitopt --help | head -1``): main
        # ends quietly with the pipe's exit status instead.
        if message:
            (file or sys.stderr).write(message)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``gaitopt`` command."""
    parser = _Parser(
        prog="gaitopt",
        description="Biped walking research toolbox: models, gaits, compiled simulation, "
        "robust tracking control.",
        top=True,
    )
    parser.add_argument("--version", action="version", version=f"gaitopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "demo", help="the main job: models, a gait, the paper's experiments, figures"
    )
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument("--quick", action="store_true", help="6 steps per run, a 2 s animation")
    p.add_argument("--states", type=int, default=10000, help="states per timing batch")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (a failed result is written beside, as "
        "<name>.failed<suffix>)",
    )
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("codegen", help="write C sources and a header of a robot's model")
    _add_robot_choice(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (a failed result is written beside, as "
        "<name>.failed<suffix>)",
    )
    p.set_defaults(func=cmd_codegen)

    p = sub.add_parser(
        "export",
        help="export a saved gait, simulation or library as CSV, MATLAB .mat, NumPy .npz or JSON",
    )
    p.add_argument("path", metavar="FILE", help="a gait or simulation file, or a library")
    p.add_argument(
        "--format", required=True, choices=("csv", "mat", "npz", "json"), help="the file format"
    )
    p.add_argument(
        "--out",
        help="the file to write; without it, FILE with the format's suffix (a CSV export "
        "also writes <stem>.events.csv and <stem>.meta.json beside it, and for a gait "
        "<stem>.controls.csv)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("problems", help="list the preset problems and their parameters")
    p.set_defaults(func=cmd_problems)

    p = sub.add_parser(
        "optimize",
        help="optimise a periodic gait of a preset (its default gait problem, with the "
        "options given here)",
    )
    _add_robot_choice(p)
    _add_optimize_options(p)
    p.add_argument("--out", help="save the gait to this HDF5 file")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (a failed result is written beside, as "
        "<name>.failed<suffix>)",
    )
    p.set_defaults(func=cmd_optimize)

    p = sub.add_parser(
        "simulate",
        help="simulate a saved gait in closed loop (or a robot's default gait, optimised first)",
    )
    _add_robot_choice(
        p,
        gait="gait file (HDF5)",
        problem="a preset: its default gait is optimised first (the options of optimize)",
    )
    _add_controller_option(p)
    p.add_argument(
        "--reference",
        default="auto",
        choices=["auto", "time", "phase"],
        help="the reference's clock (auto: the phase variable for HZD gaits, else the time)",
    )
    p.add_argument(
        "--t-final",
        type=float,
        help="duration, s (default 10; with --max-steps, long enough for them: "
        f"{STEPS_TIME_FACTOR:g} x the steps x the gait's step duration)",
    )
    p.add_argument("--h", type=float, default=1e-3, help="RK4 step, s")
    p.add_argument(
        "--integrator",
        default="rk4",
        choices=["rk4", "adaptive"],
        help="fixed-step RK4 (--h) or adaptive steps",
    )
    p.add_argument("--max-steps", type=int, help="stop after this many steps (a success)")
    p.add_argument("--scenario", help="a scenario of problems.scenarios (e.g. paper-disturbance)")
    p.add_argument("--out", help="save the result to this HDF5 file")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (a failed result is written beside, as "
        "<name>.failed<suffix>)",
    )
    _add_optimize_options(p.add_argument_group("the gait problem (with --problem or --robot)"))
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("stability", help="limit cycle and Poincare eigenvalues")
    _add_robot_choice(
        p,
        gait="a gait file, tracked by --controller",
        problem="a preset: its passive gait (compass_gait), or its default gait optimised "
        "first and tracked by --controller",
    )
    _add_controller_option(p)
    p.add_argument(
        "--jacobian",
        default="fd",
        choices=["fd", "sensitivity"],
        help="the return map's Jacobian: finite differences or the variational equations",
    )
    _add_optimize_options(
        p.add_argument_group("the gait problem (with --problem or --robot)"),
        stability_check=False,
    )
    p.set_defaults(func=cmd_stability)

    p = sub.add_parser(
        "experiment",
        help="controller experiments: tune the gains, the paper's comparison, robustness maps",
    )
    p.add_argument(
        "name",
        choices=["paper", "tune", "robustness"],
        help="paper: both configurations on the paper's and held-out scenarios; tune: "
        "re-tune every controller by the same protocol; robustness: survival maps",
    )
    _add_robot_choice(
        p,
        gait="a gait file (default: five_link's optimised HZD gait)",
        problem="a preset whose default gait is optimised first (default five_link: the "
        "paper's HZD gait); the scenarios need the five-link walker's link names",
        required=False,
    )
    p.add_argument(
        "--tuning",
        help="a tuning file (default: the shipped five_link tuning; another robot or gait is "
        "re-tuned by the same protocol)",
    )
    p.add_argument(
        "--controllers",
        default=",".join(FAMILY_NAMES),
        help="controllers to tune or map, comma-separated",
    )
    p.add_argument("--budget", type=int, default=40, help="tune: evaluations per controller")
    p.add_argument("--seed", type=int, default=0, help="tune: seed of the Sobol sample")
    p.add_argument(
        "--configuration",
        choices=["tuned", "as-published"],
        default="tuned",
        help="robustness: which gains",
    )
    p.add_argument(
        "--size", choices=["full", "small"], default="full", help="robustness: grid size"
    )
    p.add_argument("--threads", type=int, help="robustness: threads (default: every core)")
    p.add_argument("--scenarios", default="A,B,C", help="paper: any of A,B,C, comma-separated")
    p.add_argument(
        "--mass-scales", default="1.1,1.2,1.3,1.4,1.5", help="paper: mass factors of scenario B"
    )
    p.add_argument("--no-held-out", action="store_true", help="paper: skip the held-out comparison")
    p.add_argument("--steps", type=int, default=20, help="steps to walk")
    p.add_argument("--event-time", type=float, default=2.5, help="when the event begins, s")
    p.add_argument("--sample-time", type=float, default=1e-3, help="controller period, s")
    p.add_argument("--continuous", action="store_true", help="continuous-time controllers")
    p.add_argument("--out", help="directory (or, for tune, a .json file) for the results")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (a failed result is written beside, as "
        "<name>.failed<suffix>)",
    )
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("library", help="gait libraries: generate a grid of gaits, show one")
    lsub = p.add_subparsers(dest="library_command", metavar="COMMAND")
    p.set_defaults(func=lambda a, p=p: (p.print_help(), 0)[1])
    gen = lsub.add_parser("generate", help="solve a grid of gaits into a library folder")
    _add_robot_choice(gen)
    gen.add_argument("--speed", help="speeds, m/s: start:stop:step or a,b,c")
    gen.add_argument("--step-length", help="step lengths, m: start:stop:step or a,b,c")
    gen.add_argument("--slope", help="slopes, rad: start:stop:step or a,b,c")
    _add_gait_options(gen, ranges=True)
    gen.add_argument(
        "--out", required=True, help="the library folder (an SQLite index and HDF5 shards)"
    )
    gen.add_argument("--workers", metavar="N", help="local worker processes (N >= 1)")
    gen.add_argument("--dask-scheduler", help="address of a Dask scheduler (tcp://host:8786)")
    gen.add_argument(
        "--dask-timeout",
        metavar="SECONDS",
        help=f"how long to wait for the Dask scheduler (default {DASK_TIMEOUT:g} s)",
    )
    gen.add_argument("--dask-local", metavar="N", help="a Dask LocalCluster of N workers")
    gen.add_argument(
        "--max-points",
        metavar="N",
        help=f"the most grid points to accept (default {MAX_POINTS}; per axis and in total)",
    )
    gen.add_argument("--resume", action="store_true", help="finish an interrupted library")
    gen.add_argument("--overwrite", action="store_true", help="replace an existing library")
    gen.add_argument("--retry-failed", action="store_true", help="with --resume: retry failures")
    gen.add_argument(
        "--stability", action="store_true", help="store Poincare eigenvalues under computed torque"
    )
    gen.add_argument("--no-progress", action="store_true", help="no progress bar")
    gen.set_defaults(func=cmd_library_generate)
    sh = lsub.add_parser("show", help="print a library's summary")
    sh.add_argument("path", help="the library (a folder, or a version-1 file)")
    sh.set_defaults(func=cmd_library_show)
    mig = lsub.add_parser(
        "migrate", help="convert a version-1 library file (one HDF5 file) into a library folder"
    )
    mig.add_argument("path", help="the version-1 library file")
    mig.add_argument("--out", required=True, help="the new library folder")
    mig.add_argument("--overwrite", action="store_true", help="replace an existing library")
    mig.set_defaults(func=cmd_library_migrate)
    view = lsub.add_parser(
        "view",
        help="write a library's viewer: one self-contained HTML page (sliders over the grid, "
        "the stick figure walking, angle and torque plots, metrics, stability)",
    )
    view.add_argument("path", help="the library (a folder, or a version-1 file)")
    view.add_argument("--out", required=True, help="the HTML file to write")
    view.add_argument("--overwrite", action="store_true", help="replace an existing file")
    view.set_defaults(func=cmd_library_view)

    p = sub.add_parser("robot", help="robot description files: check and draw one, the schema")
    rsub = p.add_subparsers(dest="robot_command", metavar="COMMAND")
    p.set_defaults(func=lambda a, p=p: (p.print_help(), 0)[1])
    chk = rsub.add_parser(
        "check", help="validate a robot file, print its facts, draw it (--out robot.png)"
    )
    chk.add_argument("file", help="the robot description (TOML, JSON or URDF)")
    chk.add_argument(
        "--pose",
        metavar="ANGLES",
        help="absolute link angles, comma-separated in coordinate order (rad; drawn beside "
        "the zero pose)",
    )
    chk.add_argument("--degrees", action="store_true", help="--pose in degrees")
    chk.add_argument("--out", help="draw the robot to this PNG file")
    chk.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    chk.set_defaults(func=cmd_robot_check)
    sch = rsub.add_parser("schema", help="print the JSON Schema of robot files")
    sch.set_defaults(func=cmd_robot_schema)
    imp = rsub.add_parser(
        "import",
        help="import a URDF as a planar biped, with options, into a TOML or JSON robot file",
    )
    imp.add_argument("urdf", help="the URDF file")
    imp.add_argument(
        "--contacts",
        nargs=2,
        metavar=("STANCE", "SWING"),
        help="the contact frames (URDF link names; default: each leg's one end frame)",
    )
    imp.add_argument(
        "--actuated",
        nargs="*",
        metavar="JOINT",
        help="the actuated joints (default: every moving joint without effort 0)",
    )
    imp.add_argument(
        "--lock",
        nargs="+",
        metavar="JOINT[=VALUE]",
        help="joints to treat as fixed, at 0 or at VALUE (rad or m)",
    )
    imp.add_argument("--torso", help="the torso link (checked: the URDF's root)")
    imp.add_argument(
        "--asymmetric", action="store_true", help="accept legs that are not mirror images"
    )
    imp.add_argument("--name", help="the robot's name (default: the URDF's)")
    imp.add_argument("--out", required=True, help="the robot file to write (.toml or .json)")
    imp.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    imp.set_defaults(func=cmd_robot_import)

    p = sub.add_parser(
        "show", help="print the summary of a saved gait, simulation, library or tuning"
    )
    p.add_argument("path", help="the file (or library folder); its kind is read from it")
    p.set_defaults(func=cmd_show)

    from .inspect import PLOT_KINDS

    p = sub.add_parser("plot", help="draw a figure of a saved gait, simulation or library")
    p.add_argument("path", help="the file (or library folder)")
    p.add_argument(
        "--kind",
        choices=list(PLOT_KINDS),
        help="the figure (which apply depends on the file; without --kind: angles for a "
        "gait or a simulation, library for a library)",
    )
    p.add_argument("--out", required=True, help="the figure file: .png, .pdf or .svg")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--dpi", type=int, default=100, help="resolution, dots per inch")
    _pick_options(p, "plot")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("animate", help="write a stick-figure animation of a saved gait or run")
    p.add_argument("path", help="the gait or simulation file (or a library, with --point/--at)")
    p.add_argument("--out", required=True, help="the animation: .gif, or .mp4 (needs ffmpeg)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--fps", type=float, default=25.0, help="frames per second of the file")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed, 1 = real time")
    p.add_argument("--dpi", type=int, default=80, help="resolution, dots per inch")
    _pick_options(p, "animate")
    p.set_defaults(func=cmd_animate)
    return parser


#: Options whose value may be a range or list starting with a minus sign.
_RANGE_OPTIONS = ("--speed", "--step-length", "--slope", "--pose")

#: A value that starts with a minus sign and then a number: ``-0.05:0.05:0.025``,
#: ``-0.05,0.0``, ``-.1``, ``-1e-3``, ``-inf`` (left for the range's own check).
_NEGATIVE_VALUE = re.compile(r"-(\d|\.\d|inf|nan)", re.IGNORECASE)


def _range_option(arg: str) -> bool:
    """Whether ``arg`` is a range option, or an abbreviation of only one."""
    if arg in _RANGE_OPTIONS:
        return True
    if len(arg) < 4 or not arg.startswith("--"):
        return False
    return sum(opt.startswith(arg) for opt in _RANGE_OPTIONS) == 1


def _attach_negative_values(argv: Sequence[str]) -> list[str]:
    """``--slope -0.05:0.05:0.025`` as ``--slope=-0.05:0.05:0.025``.

    argparse reads an argument that starts with ``-`` and is not a plain number
    as an option, so a range or a list starting below zero would be refused.
    ``--slope=-0.05:0.05:0.025`` passes unchanged; arguments after ``--`` too.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            out += argv[i:]
            break
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if _range_option(a) and _NEGATIVE_VALUE.match(nxt):
            out.append(f"{a}={nxt}")
            i += 2
        else:
            out.append(a)
            i += 1
    return out


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The parsed command line (``sys.argv[1:]`` by default), as :func:`main` reads it."""
    argv = sys.argv[1:] if argv is None else argv
    return build_parser().parse_args(_attach_negative_values(argv))


#: The exit status of a command whose output pipe closed (``gaitopt problems | head -1``):
#: the shell's convention for a process ended by SIGPIPE (128 + 13), without a message.
EXIT_BROKEN_PIPE = 141


class _Format(logging.Formatter):
    """``gaitopt: message``; ``gaitopt: warning: message`` at WARNING and above."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if text.startswith("gaitopt: "):  # the compile lines carry the prefix already
            text = text[len("gaitopt: ") :]
        if record.levelno >= logging.ERROR:
            text = f"error: {text}"
        elif record.levelno >= logging.WARNING:
            text = f"warning: {text}"
        return f"gaitopt: {text}"


def _verbosity(args: argparse.Namespace) -> tuple[int, bool]:
    """The ``-v`` count and ``-q``, given before or after the subcommand (added up)."""
    verbose = int(getattr(args, "verbose", 0) or 0) + int(getattr(args, "verbose_after", 0) or 0)
    quiet = bool(getattr(args, "quiet", False) or getattr(args, "quiet_after", False))
    if verbose and quiet:
        raise CLIError("-q/--quiet and -v/--verbose: give one of them")
    return verbose, quiet


@contextlib.contextmanager
def _messages(verbose: int, quiet: bool):
    """The command's messages on stderr for its duration: one handler on the ``gaitopt``
    logger (WARNING, INFO with ``-v``, DEBUG with ``-vv``, ERROR with ``-q``), the
    progress lines (:data:`progress_logger`: shown where stderr is a terminal, with
    ``-v`` or ``GAITOPT_PROGRESS=1``; never with ``-q`` or ``GAITOPT_PROGRESS=0``),
    the compile progress lines among them, and
    :mod:`warnings` shown as ``gaitopt: warning: ...``. Everything is restored after."""
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO)[min(verbose, 1)]
    if verbose >= 2:
        level = logging.DEBUG
    env = os.environ.get("GAITOPT_PROGRESS", "")
    if env not in ("", "0", "1"):
        raise CLIError(
            f"GAITOPT_PROGRESS: 1 (progress lines also where stderr is not a terminal) "
            f"or 0 (never), got {env!r}"
        )
    terminal = getattr(sys.stderr, "isatty", lambda: False)()
    shown = not quiet and env != "0" and (env == "1" or verbose >= 1 or terminal)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Format())
    before = (logger.level, progress_logger.level, codegen._progress_sink, logger.propagate)

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        logger.warning("%s", message)

    logger.addHandler(handler)
    logger.setLevel(level)
    # Shown once: not again by a handler of the root logger (a program's basicConfig).
    logger.propagate = False
    progress_logger.setLevel(min(level, logging.INFO) if shown else logging.ERROR)
    # The compile progress lines: the command's progress lines (-q hides them).
    codegen.set_progress(_say if shown else False)
    try:
        with warnings.catch_warnings():  # restores showwarning (the filters are kept)
            warnings.showwarning = show
            yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(before[0])
        progress_logger.setLevel(before[1])
        codegen._progress_sink = before[2]
        logger.propagate = before[3]


def _quiet_pipe() -> None:
    """The reader of stdout has gone: what is still buffered goes nowhere, silently."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gaitopt`` console script.

    Exit status: 0 done, 1 a failed result (or an internal error), 2 a user error,
    130 interrupted, 141 the output pipe closed (``gaitopt problems | head -1``).
    """
    try:
        try:
            status = _main(argv)
            sys.stdout.flush()  # a closed pipe is found here, not at the exit
            return status
        except SystemExit:  # --help, --version, a usage error
            sys.stdout.flush()
            raise
    except BrokenPipeError:
        _quiet_pipe()
        return EXIT_BROKEN_PIPE


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    try:
        verbose, quiet = _verbosity(args)
        with _messages(verbose, quiet):
            return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"gaitopt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gaitopt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except Exception as exc:  # the last resort: one line, the traceback on request
        if os.environ.get("GAITOPT_DEBUG", "") not in ("", "0"):
            traceback.print_exc()
        text = " ".join(str(exc).split())
        print(
            f"gaitopt: internal error: {type(exc).__name__}: {text} "
            "(set GAITOPT_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
