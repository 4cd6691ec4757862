"""The command line's habits: help that states defaults and choices, -v/-q and the
``gaitopt`` logger, messages on stderr and results on stdout, a closed pipe, the
stability table, ``python -m gaitopt``; and no ``print`` in the library."""

from __future__ import annotations

import argparse
import ast
import logging
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.apps import cli
from gaitopt.apps.cli import EXIT_BROKEN_PIPE, build_parser, main, parse_args

ROOT = Path(gaitopt.__file__).resolve().parent.parent


def _parsers(parser: argparse.ArgumentParser, path: str = "gaitopt"):
    """Every parser of the tree, recursively, with its command line."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{path} {name}")


def _help_of(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The help block of one option as ``--help`` prints it, on one line."""
    return " ".join(parser._get_formatter()._format_action(action).split())


# ------------------------------------------------------------------------ help
def test_every_option_of_every_command_states_its_default_and_choices() -> None:
    """The whole parser tree: an option with a default other than None/False states
    ``(default: X)``, one with choices ``(choices: a, b, c)``; flags state their
    meaning and no default; every subcommand is listed by name with its help, not as
    ``{a,b,c}``; no help trails off in ``...``."""
    tree = list(_parsers(build_parser()))
    assert len(tree) >= 15, [p for p, _ in tree]
    n_defaults = n_choices = 0
    for path, parser in tree:
        page = parser.format_help()
        for action in parser._actions:
            where = f"{path} {'/'.join(action.option_strings) or action.dest}"
            if action.help is argparse.SUPPRESS:
                continue
            if isinstance(action, argparse._SubParsersAction):
                assert "{" + ",".join(action.choices) + "}" not in page, path
                for choice in action._choices_actions:
                    assert choice.help, f"{path} {choice.dest}: a subcommand without help"
                    assert re.search(rf"^\s+{re.escape(choice.dest)}\s+\S", page, re.M), path
                continue
            text = _help_of(parser, action)
            assert action.help and action.help.strip(), f"{where}: no help"
            assert "..." not in action.help, f"{where}: {action.help}"
            default = action.default
            if action.nargs == 0:  # a flag: its meaning, no default
                assert "(default:" not in text, f"{where}: {text}"
            elif not (default is None or default is False or default is argparse.SUPPRESS):
                assert f"(default: {default})" in text, f"{where}: {text}"
                assert text.count("(default:") == 1, f"{where}: {text}"
                n_defaults += 1
            if action.choices is not None:
                shown = ", ".join(str(c) for c in action.choices)
                assert f"(choices: {shown})" in text, f"{where}: {text}"
                n_choices += 1
    assert n_defaults >= 15 and n_choices >= 15, (n_defaults, n_choices)


def test_the_help_states_a_default_and_choices_once(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--h H RK4 step, s (default: 0.001)" in text
    assert "--integrator {rk4,adaptive} fixed-step RK4 (--h) or adaptive steps " in text
    assert "(choices: rk4, adaptive) (default: rk4)" in text
    # A long set of choices: the option's name as metavar, the choices in the help.
    assert "--cost COST the cost to minimise (choices: torque_squared_per_distance, " in text
    names = cli.controller_names()
    assert sorted(names) == [
        "adaptive-smc",
        "adaptive-smc+rnn",
        "computed-torque",
        "passive",
        "pd",
        "smc",
    ]
    shown = ", ".join(names)
    controller = "--controller CONTROLLER the controller that tracks the gait (passive: none)"
    assert f"{controller} (choices: {shown}) (default: computed-torque)" in text
    for name in names:  # each accepted, the paper's included
        assert parse_args(["simulate", "--gait", "g.h5", "--controller", name]).controller == name
    assert "computed-torque (default)" not in text  # the hand-written one is gone


# ---------------------------------------------------------------- -v and -q
def test_verbose_and_quiet_before_or_after_the_command() -> None:
    argv = ["optimize", "--problem", "compass_gait"]
    assert cli._verbosity(parse_args(argv)) == (0, False)
    assert cli._verbosity(parse_args(["-v", *argv])) == (1, False)
    assert cli._verbosity(parse_args([*argv, "-vv"])) == (2, False)
    assert cli._verbosity(parse_args(["-v", *argv, "--verbose"])) == (2, False)  # added up
    assert cli._verbosity(parse_args([*argv, "-q"])) == (0, True)
    assert cli._verbosity(parse_args(["-q", "library", "show", "x"])) == (0, True)
    with pytest.raises(cli.CLIError, match="give one of them"):
        cli._verbosity(parse_args(["-q", *argv, "-v"]))


def test_verbose_and_quiet_set_what_stderr_shows(monkeypatch, capsys) -> None:
    """A command's warnings (``warnings`` and ``logging``) show by default, its INFO
    messages with -v, DEBUG with -vv; -q leaves errors only; the results on stdout
    are the same every time, and the handler goes when the command is done."""

    def command(args: argparse.Namespace) -> int:
        log = logging.getLogger("gaitopt.library.generate")  # any library module
        warnings.warn("a setting to change", UserWarning, stacklevel=2)
        log.warning("a logged warning")
        log.info("an information")
        log.debug("a detail")
        print("the result")
        return 0

    monkeypatch.setattr(cli, "cmd_problems", command)
    handlers = list(logging.getLogger("gaitopt").handlers)
    shown = {}
    for flags in ([], ["-v"], ["-vv"], ["-q"]):
        assert main([*flags, "problems"]) == 0
        out, err = capsys.readouterr()
        assert out == "the result\n", flags
        shown[" ".join(flags)] = err.splitlines()
    warned = ["gaitopt: warning: a setting to change", "gaitopt: warning: a logged warning"]
    assert shown[""] == warned
    assert shown["-v"] == [*warned, "gaitopt: an information"]
    assert shown["-vv"] == [*warned, "gaitopt: an information", "gaitopt: a detail"]
    assert shown["-q"] == []
    assert "warnings" in cli.QUIET_HELP  # its help says what -q hides: warnings too
    assert logging.getLogger("gaitopt").handlers == handlers
    assert main(["-q", "problems", "-v"]) == 2
    assert (
        capsys.readouterr().err == "gaitopt: error: -q/--quiet and -v/--verbose: give one of them\n"
    )


def test_compile_progress_lines_are_the_command_s_progress(monkeypatch, capsys) -> None:
    """Within a command, a slow compile's lines are progress lines: one ``gaitopt:``
    prefix, shown with GAITOPT_PROGRESS=1 off a terminal, hidden by -q; the library's
    own sink is back afterwards."""
    from gaitopt.model import codegen

    def command(args: argparse.Namespace) -> int:
        sink = codegen._progress_sink  # as a slow compile does
        if sink is not None:
            sink("gaitopt: compiling the model ...")
        return 0

    monkeypatch.setattr(cli, "cmd_problems", command)
    sink = codegen._progress_sink
    monkeypatch.setenv("GAITOPT_PROGRESS", "1")
    assert main(["problems"]) == 0
    assert capsys.readouterr().err == "gaitopt: compiling the model ...\n"
    assert main(["problems", "-q"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("GAITOPT_PROGRESS", "0")
    assert main(["-v", "problems"]) == 0
    assert capsys.readouterr().err == ""
    assert codegen._progress_sink is sink


def test_rollouts_report_their_runs_to_a_progress_callable(five_link_hzd) -> None:
    """The experiments' batched runs: a line per run here (2 runs: every twentieth is
    every run), counting up to the number of runs."""
    from gaitopt import controllers
    from gaitopt.sim.batch import Rollout, rollouts

    model, gait = five_link_hzd
    ct = controllers.paper_controllers(1e-3)["computed-torque"]  # as test_batch's
    runs = [Rollout(ct, 0.05), Rollout(ct, 0.1)]
    lines: list[str] = []
    res = rollouts(model, gait, runs, parallel="threads", threads=1, progress=lines.append)
    assert len(res.rows) == 2
    assert [re.match(r"rollouts: (\d+)/2 runs, [0-9.]+ runs/s$", line)[1] for line in lines] == [
        "1",
        "2",
    ], lines
    with pytest.raises(TypeError, match="progress: expected a bool or a callable, got str"):
        rollouts(model, gait, runs, progress="loud")  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def passive_cycle():
    """compass_gait's passive limit cycle, and the progress lines of its search."""
    from gaitopt.sim.poincare import find_limit_cycle

    model = gaitopt.build_model(problems.get("compass_gait"))
    lines: list[str] = []
    guess = problems.module("compass_gait").PASSIVE_GAIT_GUESS
    return model, find_limit_cycle(model, guess=guess, progress=lines.append), lines


def test_stability_progress_and_its_table(passive_cycle, monkeypatch, capsys) -> None:
    """`gaitopt stability`: a progress line per Newton iteration and per Jacobian on
    stderr (with -v; a Jacobian's columns with -vv), none by default off a terminal;
    on stdout the LimitCycle's summary, the same every time."""
    _, lc, lines = passive_cycle
    argv = ["stability", "--problem", "compass_gait"]
    monkeypatch.delenv("GAITOPT_PROGRESS", raising=False)
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert err == ""  # not a terminal
    assert out == lc.summary() + "\n"
    assert main(["-v", *argv]) == 0
    out_v, err_v = capsys.readouterr()
    assert out_v == out
    iterations = re.findall(r"^gaitopt: limit cycle: iteration (\d+): residual (\S+) ", err_v, re.M)
    assert [int(i) for i, _ in iterations] == list(range(1, lc.iterations + 1))
    assert float(iterations[-1][1]) == pytest.approx(lc.residual, rel=0.01)
    assert "Jacobian column" not in err_v
    assert len(lines) == len(err_v.splitlines())  # the library's lines, as the CLI shows them
    assert main([*argv, "-vv"]) == 0
    err_vv = capsys.readouterr().err
    assert err_vv.count("gaitopt: limit cycle: Jacobian column 4/4\n") == lc.iterations


def test_the_stability_summary_is_a_table_of_the_fixed_point_and_eigenvalues(
    passive_cycle,
) -> None:
    """One row per state entry and per eigenvalue, numbers equal to the LimitCycle's to
    the printed precision; no numpy array, no line wider than the tables need."""
    model, lc, _ = passive_cycle
    text = lc.summary()
    assert "[" not in text and "j," not in text
    assert max(len(line) for line in text.splitlines()) < 80
    rows = re.findall(r"^\| (\S+)\s*\|\s*(-?\d+\.\d{6}) \|$", text, re.M)
    names = [*model.coordinate_names, *(f"d{n}" for n in model.coordinate_names)]
    assert [n for n, _ in rows] == names
    assert np.abs(np.array([float(v) for _, v in rows]) - lc.state).max() <= 5e-7
    eig = re.findall(
        r"^\| +(\d+) \| +(-?\d+\.\d{6}) \| +(-?\d+\.\d{6}) \| +(\d+\.\d{6}) \|$", text, re.M
    )
    assert [int(r[0]) for r in eig] == list(range(1, len(lc.eigenvalues) + 1)) == [1, 2, 3]
    printed = np.array([[float(v) for v in r[1:]] for r in eig])
    want = np.column_stack([lc.eigenvalues.real, lc.eigenvalues.imag, np.abs(lc.eigenvalues)])
    assert np.abs(printed - want).max() <= 5e-7
    assert printed[0, 2] == pytest.approx(0.5798, abs=1e-3)  # the passive cycle's
    assert re.search(r"^\| max \|eigenvalue\| \| 0\.579\d{3}\s*\|$", text, re.M), text


# ------------------------------------------------------ python -m, closed pipes
def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def test_python_m_gaitopt_is_the_command(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "gaitopt", "--version"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=_env(),
        check=False,
    )
    assert (proc.returncode, proc.stdout, proc.stderr) == (
        0,
        f"gaitopt {gaitopt.__version__}\n",
        "",
    )


@pytest.mark.parametrize("argv", [["problems"], ["--help"]])
def test_a_closed_pipe_ends_the_command_quietly(argv, tmp_path) -> None:
    """`gaitopt problems | head -0`: the reader is gone before the first line; the
    command exits 141 (128 + SIGPIPE, as the shell reports it) and says nothing."""
    read, write = os.pipe()
    os.close(read)  # no reader: the first write fails (EPIPE)
    proc = subprocess.run(
        [sys.executable, "-m", "gaitopt", *argv],
        stdout=write,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        env=_env(),
        check=False,
    )
    os.close(write)
    assert (proc.returncode, proc.stderr) == (EXIT_BROKEN_PIPE, b"")


# ------------------------------------------------------------ no print
#: The library's files that may call ``print``, and why.
PRINT_ALLOWED = {
    "gaitopt/apps/cli.py": "the command line: its results on stdout, its errors on stderr",
    "gaitopt/_util/cbuild.py": "the background compile's JSON report to its parent process "
    "(on stderr: a protocol, not a message)",
}


def test_the_library_does_not_print() -> None:
    """Messages go through ``logging`` and ``warnings``, progress lines through the
    ``progress`` convention (:mod:`gaitopt._util.progress`); ``print`` is called in the
    allowed files only (and in each of them)."""
    printing = set()
    for path in sorted((ROOT / "gaitopt").rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        if "print" not in source:
            continue
        tree = ast.parse(source)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "print"
            ):
                printing.add(path.relative_to(ROOT).as_posix())
    assert printing == set(PRINT_ALLOWED)


@pytest.mark.parametrize(
    "flags, env, bar",
    [([], "0", False), ([], "1", True), (["-v"], "", True), (["-q"], "1", False), ([], "", False)],
)
def test_the_library_progress_bar_follows_the_progress_lines(
    flags, env, bar, monkeypatch, tmp_path, capsys
) -> None:
    """`gaitopt library generate`'s bar is shown as the progress lines are (docs/cli.md):
    where stderr is a terminal (not here), with -v or GAITOPT_PROGRESS=1; never with -q
    or GAITOPT_PROGRESS=0."""
    given = {}

    def generate(*args, **kw):
        given["progress"] = kw["progress"]
        raise ValueError("stop here")

    monkeypatch.setattr(cli, "generate", generate)
    monkeypatch.setenv("GAITOPT_PROGRESS", env)
    argv = [*flags, "library", "generate", "--problem", "compass_gait", "--speed", "0.4"]
    assert main([*argv, "--out", str(tmp_path / "lib")]) == 2
    assert given == {"progress": bar}
    capsys.readouterr()


def test_a_command_s_messages_are_shown_once_under_a_root_handler(monkeypatch, capsys) -> None:
    """A program that configured logging (a root handler) and calls ``main``: the
    command's warning is its one ``gaitopt: warning:`` line, not a second time by the
    root handler; after the command the ``gaitopt`` logger propagates again."""
    import io

    def command(args: argparse.Namespace) -> int:
        logging.getLogger("gaitopt.sim").warning("a logged warning")
        return 0

    monkeypatch.setattr(cli, "cmd_problems", command)
    stream = io.StringIO()
    root_handler = logging.StreamHandler(stream)
    root = logging.getLogger()
    root.addHandler(root_handler)
    try:
        for _ in range(2):
            assert main(["problems"]) == 0
            assert capsys.readouterr().err == "gaitopt: warning: a logged warning\n"
        assert stream.getvalue() == ""
        assert logging.getLogger("gaitopt").propagate is True
        logging.getLogger("gaitopt.sim").warning("outside a command")
        assert stream.getvalue() == "outside a command\n"
    finally:
        root.removeHandler(root_handler)


def test_a_progress_setting_that_is_not_one_is_refused(monkeypatch, capsys) -> None:
    """GAITOPT_PROGRESS is 1 or 0 (docs/cli.md); ``yes`` was taken as unset, silently
    (no progress lines where stderr is not a terminal)."""
    monkeypatch.setattr(cli, "cmd_problems", lambda args: 0)
    for env in ("yes", "true", " 1"):
        monkeypatch.setenv("GAITOPT_PROGRESS", env)
        assert main(["problems"]) == 2
        assert capsys.readouterr().err == (
            "gaitopt: error: GAITOPT_PROGRESS: 1 (progress lines also where stderr is not a "
            f"terminal) or 0 (never), got {env!r}\n"
        )
    assert logging.getLogger("gaitopt").handlers == []
    for env in ("", "0", "1"):
        monkeypatch.setenv("GAITOPT_PROGRESS", env)
        assert main(["problems"]) == 0


def test_the_command_line_page_lists_every_command() -> None:
    """docs/cli.md's table of commands names each command and subcommand of the parser
    (it lacked export, plot, animate and library view)."""
    page = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    table = page.split("## Commands", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `gaitopt ")]
    listed = {m for row in rows for m in re.findall(r"`([^`]+)`", row.split(" | ")[0])}
    missing = []
    for path, _ in _parsers(build_parser()):
        words = path.split()[1:]
        if not words:
            continue
        # `gaitopt library generate` (and so `gaitopt library`), or `show` in its row.
        named = any(x == path or x.startswith(path + " ") for x in listed)
        in_row = len(words) == 2 and any(
            f"`gaitopt {words[0]} " in r and f"`{words[1]}`" in r.split(" | ")[0] for r in rows
        )
        if not (named or in_row):
            missing.append(path)
    assert missing == []
