"""``--problem NAME | --robot FILE`` on simulate, stability and experiment: the robot's
default gait optimised first, with optimize's options."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.apps.cli import main
from gaitopt.apps.experiments import missing_for

THREE_LINK = str(Path(__file__).resolve().parent.parent / "examples" / "robots" / "three_link.toml")
#: A coarse mesh that still solves the three-link walker's problem (its gait is 0.84 m/s).
GAIT = ["--speed", "0.8", "--intervals", "12"]


def _max_eigenvalue(text: str) -> float:
    m = re.search(r"^\| max \|eigenvalue\|\s*\|\s*([0-9.]+)", text, re.M)
    assert m, text
    return float(m.group(1))


def test_simulate_and_stability_optimise_the_robot_s_gait_first(
    tmp_path, capsys, monkeypatch
) -> None:
    """The --robot path solves the problem optimize solves: the walk keeps the speed
    asked for, and the limit cycle is the one of the saved gait, eigenvalues included."""
    monkeypatch.setenv("GAITOPT_PROGRESS", "1")  # the progress lines, on stderr
    sim = tmp_path / "s.h5"
    argv = ["simulate", "--robot", THREE_LINK, *GAIT, "--max-steps", "3", "--out", str(sim)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "defaults derived from three_link:" in out and "torque_limit = " in out
    assert "stability: stable" in out  # optimize's stability check, on by default
    run = gaitopt.load_sim(sim)
    assert run.status == "max_steps" and run.n_steps == 3, run.message
    assert np.asarray(run.events["speed"]) == pytest.approx(0.8, rel=1e-2)

    assert main(["stability", "--robot", THREE_LINK, *GAIT]) == 0
    out, err = capsys.readouterr()
    assert "optimising a three_link gait" in err
    assert re.search(r"^\| stable\s*\| yes\s*\|$", out, re.M), out
    lam = _max_eigenvalue(out)
    assert 0.0 < lam < 1.0

    gait_file = tmp_path / "g.h5"
    assert main(["optimize", "--robot", THREE_LINK, *GAIT, "--out", str(gait_file)]) == 0
    capsys.readouterr()
    assert main(["stability", "--gait", str(gait_file)]) == 0
    assert _max_eigenvalue(capsys.readouterr().out) == pytest.approx(lam, abs=2e-6)


def test_stability_of_a_preset_without_a_passive_gait_optimises_its_gait(
    capsys, monkeypatch
) -> None:
    """five_link has no passive gait: its default (HZD) gait is optimised and its
    limit cycle under computed torque found; compass_gait keeps its passive cycle."""
    monkeypatch.setenv("GAITOPT_PROGRESS", "1")  # the progress lines, on stderr
    assert main(["stability", "--problem", "five_link", "--intervals", "12"]) == 0
    out, err = capsys.readouterr()
    assert "optimising a five_link gait" in err and "HZD" in err
    assert re.search(r"^\| stable\s*\| yes\s*\|$", out, re.M), out
    assert 0.0 < _max_eigenvalue(out) < 1.0
    assert main(["stability", "--problem", "compass_gait"]) == 0
    out, err = capsys.readouterr()
    assert "optimising" not in err  # the passive limit cycle, no gait problem
    assert "limit cycle: iteration 1: residual " in err
    assert _max_eigenvalue(out) == pytest.approx(0.5798, abs=1e-3)


@pytest.mark.parametrize("command", ["simulate", "stability"])
def test_a_failed_solve_exits_1_with_its_status(command, capsys) -> None:
    assert main([command, "--robot", THREE_LINK, *GAIT, "--max-iter", "2"]) == 1
    captured = capsys.readouterr()
    err = captured.err
    assert err.startswith("gaitopt: the gait optimisation failed: max_iterations: "), err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "simulating" not in captured.out and "| eigenvalues" not in captured.out


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--gait", "g.h5", "--robot", THREE_LINK],
        ["simulate", "--problem", "five_link", "--robot", THREE_LINK],
        ["simulate", "--gait", "g.h5", "--problem", "five_link"],
        ["stability", "--problem", "five_link", "--robot", THREE_LINK],
        ["stability", "--gait", "g.h5", "--robot", THREE_LINK],
        ["experiment", "paper", "--gait", "g.h5", "--robot", THREE_LINK],
        ["experiment", "tune", "--problem", "rabbit", "--robot", THREE_LINK],
    ],
)
def test_the_gait_the_preset_and_the_robot_exclude_each_other(argv, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "not allowed with argument" in err and err.count("\n") == 1


@pytest.mark.parametrize("command", ["simulate", "stability"])
def test_one_of_gait_problem_robot_is_required(command, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main([command])
    assert info.value.code == 2
    assert "one of the arguments --gait --problem --robot is required" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--problem", THREE_LINK],
        ["stability", "--problem", THREE_LINK],
        ["stability", "--problem", "walker.json", "--speed", "0.8"],
        ["experiment", "paper", "--problem", THREE_LINK],
        ["experiment", "tune", "--problem", "walker.toml"],
    ],
)
def test_a_robot_file_given_as_a_preset_says_to_use_robot(argv, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    name = next(a for a in argv if a.endswith((".toml", ".json")))
    assert "looks like a robot file" in err and f"--robot {name}" in err
    assert err.count("\n") == 1


def test_gait_options_with_a_gait_file_are_refused(tmp_path, capsys) -> None:
    """A gait file is already solved: --speed beside it would be silently ignored."""
    for command in ("simulate", "stability"):
        assert main([command, "--gait", str(tmp_path / "g.h5"), "--speed", "1.0"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("gaitopt: error: --speed: ") and "--gait" in err


def test_experiments_need_the_parts_their_scenarios_name(capsys) -> None:
    """Scenario B faults the stance thigh's mass, the held-out cases the stance
    shin's and the torso's: a robot without them is refused, naming them, before
    any gait is optimised; RABBIT (the five-link walker's link names) lacks none."""
    assert missing_for(gaitopt.build_model(problems.get("rabbit"))) == {
        "parameters": [],
        "points": [],
    }
    three = gaitopt.build_model(gaitopt.load_robot(THREE_LINK))
    assert missing_for(three, held_out=False) == {"parameters": ["stance_thigh.mass"], "points": []}
    missing = missing_for(three)
    assert missing["parameters"] == ["stance_thigh.mass", "stance_shin.mass", "stance_shin.length"]
    assert main(["experiment", "paper", "--robot", THREE_LINK]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("gaitopt: error: --robot: ") and captured.err.count("\n") == 1
    assert (
        "three_link lacks stance_thigh.mass, stance_shin.mass, stance_shin.length" in captured.err
    )
    assert "optimising" not in captured.out
    assert main(["experiment", "tune", "--problem", "compass_gait"]) == 2
    assert "compass_gait lacks stance_thigh.mass (" in capsys.readouterr().err


def test_robustness_as_published_runs_on_a_robot_of_one_s_own(tmp_path, capsys) -> None:
    """As published, the maps need no tuning and name no link: the three-link walker's
    default gait is optimised and mapped. Computed torque walks the 8 steps under the
    smallest disturbance and push (the events begin after the second step), falls
    under the largest, and never survives a larger one where a smaller one fell."""
    import csv

    out = tmp_path / "rob"
    argv = ["experiment", "robustness", "--robot", THREE_LINK, "--configuration", "as-published"]
    argv += ["--size", "small", "--controllers", "computed-torque", "--steps", "8"]
    assert main([*argv, "-v", "--threads", "1", "--out", str(out)]) == 0, capsys.readouterr()
    assert "optimising a three_link gait" in capsys.readouterr().err
    with open(out / "robustness.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for sweep in ("disturbance", "push"):
        for onset in ("0.0", "0.5"):
            cells = sorted(
                (float(r["first"]), r["walked"] == "True", int(r["steps"]))
                for r in rows
                if r["sweep"] == sweep and r["second"] == onset
            )
            assert len(cells) == 3, rows
            assert cells[0][1:] == (True, 8) and not cells[-1][1], (sweep, onset, cells)
            walked = [w for _, w, _ in cells]
            assert walked == sorted(walked, reverse=True), (sweep, onset, cells)
    links = {r["second"] for r in rows if r["sweep"] == "fault"}
    assert links == {"torso.mass", "stance_leg.mass"}  # the robot's own links


def test_the_experiments_tables_name_the_robot(tmp_path, capsys) -> None:
    """Scenario A (a torque on every joint) names no link: it runs on the three-link
    walker, computed torque walks through it, and the table says which robot it was."""
    from gaitopt.apps import experiments
    from gaitopt.controllers import ComputedTorque

    gait_file = tmp_path / "g.h5"
    assert main(["optimize", "--robot", THREE_LINK, *GAIT, "--out", str(gait_file)]) == 0
    gait = gaitopt.load_gait(gait_file)
    model = gaitopt.build_model(gait.robot)
    result = experiments.paper(
        model,
        gait,
        controllers={"computed-torque": ComputedTorque()},
        scenarios=("A",),
        steps=4,
        event_time=0.3,
        sample_time=None,
    )
    assert result.title().startswith("The paper's scenarios on three_link (")
    (row,) = result.rows
    assert row["status"] == "max_steps" and row["walked"], row
