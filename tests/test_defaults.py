"""Every preset's default gait, made and checked from the command line, walks.

For each preset, ``gaitopt optimize --problem NAME`` (every option the
preset's default) writes the gait; ``gaitopt simulate`` under the default
controller (computed torque) walks it 20 steps, nominally, without a fall;
``gaitopt stability`` finds its limit cycle and says it is stable (max
``|lambda|`` < 1). The presets with knees clear the ground at mid-step by the
default ratio of their leg length.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.apps.cli import main

STEPS = 20


def cli(argv: list[str]) -> tuple[int, str]:
    """``gaitopt ARGV`` in process: its exit status and what it printed."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    return rc, buf.getvalue()


def value(table: str, row: str) -> str:
    """The value of ``row`` in a printed two-column summary table."""
    m = re.search(rf"^\|\s*{re.escape(row)}\s*\|\s*(.*?)\s*\|$", table, re.M)
    assert m, f"no row {row!r} in\n{table}"
    return m.group(1)


@pytest.fixture(scope="module")
def cli_gaits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each preset's default gait, optimised by ``gaitopt optimize --problem NAME``."""
    folder = tmp_path_factory.mktemp("defaults")
    out = {}
    for name in problems.names():
        path = folder / f"{name}.h5"
        rc, text = cli(["optimize", "--problem", name, "--out", str(path)])
        assert rc == 0, text
        out[name] = path
    return out


@pytest.mark.parametrize("name", problems.names())
def test_the_default_gait_is_the_presets_default_problem(cli_gaits, name: str) -> None:
    gait = gaitopt.load_gait(cli_gaits[name])
    robot, spec = problems.default_problem(name)
    assert gait.status == "optimal", gait.message
    assert gait.robot == robot
    # The spec, but for the stability check the command line asks for.
    assert without(gait.spec.to_dict(), "stability") == without(spec.to_dict(), "stability")


def without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


@pytest.mark.parametrize("name", problems.names())
def test_the_default_gait_walks_20_steps_under_the_default_controller(
    cli_gaits, name: str, tmp_path: Path
) -> None:
    out = tmp_path / "walk.h5"
    rc, text = cli(
        ["simulate", "--gait", str(cli_gaits[name]), "--max-steps", str(STEPS), "--out", str(out)]
    )
    assert rc == 0, text
    run = gaitopt.load_sim(out)
    assert str(run.info["controller"]).startswith("ComputedTorque(")  # the default controller
    assert run.status == "max_steps", run.message
    assert run.n_steps == STEPS and value(text, "steps") == str(STEPS)
    # It walks the gait: the last steps are the gait's step.
    gait = gaitopt.load_gait(cli_gaits[name])
    np.testing.assert_allclose(
        run.events["step_length"][-3:], gait.metrics["step_length"], rtol=0.02
    )


@pytest.mark.parametrize("name", problems.names())
def test_the_default_gait_is_stable_under_the_default_controller(cli_gaits, name: str) -> None:
    rc, text = cli(["stability", "--gait", str(cli_gaits[name])])
    assert rc == 0, text
    assert value(text, "status") == "converged"
    assert value(text, "stable") == "yes"
    assert float(value(text, "max |eigenvalue|")) < 1.0
    # The cycle found is the gait's.
    gait = gaitopt.load_gait(cli_gaits[name])
    assert float(value(text, "step length").split()[0]) == pytest.approx(
        gait.metrics["step_length"], rel=1e-3
    )


@pytest.mark.parametrize("name", ["five_link", "rabbit"])
def test_presets_with_knees_clear_the_ground_at_mid_step(cli_gaits, name: str) -> None:
    gait = gaitopt.load_gait(cli_gaits[name])
    leg = gaitopt.build_model(gait.robot).leg_length
    wanted = problems.MID_STEP_CLEARANCE_RATIO * leg
    assert gait.spec.mid_step_clearance == pytest.approx(wanted, rel=1e-12)
    assert problems.mid_step_clearance(leg) == pytest.approx(wanted, rel=1e-12)
    assert wanted == pytest.approx(0.05, abs=5e-4)  # about 5 cm on both
    assert gait.metrics["mid_step_height"] >= wanted - 1e-6
    # And above the ground at every collocation point in between.
    assert gait.metrics["min_clearance"] >= -1e-6


def test_the_compass_gaits_default_is_its_passive_gait(cli_gaits) -> None:
    """Hip-actuated down the preset's slope, a step of the passive gait's length: the
    optimum barely uses the hip motor, and it is the passive limit cycle."""
    gait = gaitopt.load_gait(cli_gaits["compass_gait"])
    rc, text = cli(["stability", "--problem", "compass_gait"])
    assert rc == 0, text
    passive_step = float(value(text, "step length").split()[0])
    passive_period = float(value(text, "period").split()[0])
    assert gait.spec.step_length == pytest.approx(passive_step, abs=1e-3)
    assert gait.duration == pytest.approx(passive_period, abs=2e-3)
    assert gait.metrics["peak_torque"] < 0.05  # N m, of a 50 N m limit
    assert gait.robot.slope == problems.parameters("compass_gait")["slope"] > 0
