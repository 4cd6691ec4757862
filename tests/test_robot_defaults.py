"""A robot of one's own: the gait problem scaled from its size, and --robot on the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest

import gaitopt
from gaitopt import problems
from gaitopt.apps.cli import main
from gaitopt.optim.defaults import (
    MID_STEP_CLEARANCE_RATIO,
    NORMAL_FORCE_PER_WEIGHT,
    STEP_PER_LEG,
    TORQUE_PER_MGL,
    TORSO_ANGLE_LIMIT,
    default_spec,
)

ROOT = Path(__file__).resolve().parent.parent
THREE_LINK = ROOT / "examples" / "robots" / "three_link.toml"


def test_the_scaled_problem_of_the_five_link_walker_is_its_preset_s() -> None:
    """The scale factors are the five-link preset's: its step (0.5 m on 0.797 m legs),
    its torque limit (150 N m) and its clearance come back within 1 %."""
    robot = problems.get("five_link")
    spec, derived = default_spec(robot)
    weight = robot.total_mass * robot.g
    assert spec.step_length == pytest.approx(STEP_PER_LEG * robot.leg_length)
    assert spec.step_length == pytest.approx(0.5, rel=1e-2)
    assert spec.torque_limit == pytest.approx(TORQUE_PER_MGL * weight * robot.leg_length)
    assert spec.torque_limit == pytest.approx(150.0, rel=1e-2)
    assert spec.min_normal_force == pytest.approx(NORMAL_FORCE_PER_WEIGHT * weight)
    assert spec.mid_step_clearance == pytest.approx(MID_STEP_CLEARANCE_RATIO * robot.leg_length)
    assert spec.hzd == gaitopt.HZD(5)
    preset = problems.default_problem("five_link")[1]
    assert spec.mid_step_clearance == preset.mid_step_clearance
    # The knees' limits are the preset's; the torso's is half the fall limit, looser than
    # the preset's 0.3 rad.
    assert dict(spec.joint_limits) == dict(preset.joint_limits)
    assert dict(spec.angle_limits) == {"torso": (-TORSO_ANGLE_LIMIT, TORSO_ANGLE_LIMIT)}
    assert TORSO_ANGLE_LIMIT == 0.5 * gaitopt.sim.FallLimits().torso_angle
    assert set(derived) == {
        "step_length",
        "torque_limit",
        "min_normal_force",
        "duration_bounds",
        "mid_step_clearance",
        "angle_limits",
        "joint_limits",
        "hzd",
    }


def test_changes_override_and_are_not_reported_as_derived() -> None:
    spec, derived = default_spec(problems.get("five_link"), torque_limit=80.0, hzd=None)
    assert spec.torque_limit == 80.0 and spec.hzd is None
    assert "torque_limit" not in derived and "hzd" not in derived
    with pytest.raises(ValueError, match="torque_limit"):
        default_spec(problems.get("five_link"), torque_limit=-1.0)


def test_straight_legs_get_no_clearance_and_an_underactuated_robot_no_hzd() -> None:
    spec, derived = default_spec(problems.get("compass_gait", actuated=True))
    assert spec.min_clearance is None and spec.mid_step_clearance is None
    assert spec.hzd is None and "hzd" not in derived  # one actuator for two links per leg
    assert "min_clearance" in derived
    # No torso, no knees: no such limits.
    assert not spec.angle_limits and not spec.joint_limits
    assert "angle_limits" not in derived and "joint_limits" not in derived


def test_a_robot_file_optimises_and_walks_from_the_cli(tmp_path, capsys) -> None:
    out = tmp_path / "g.h5"
    assert main(["optimize", "--robot", str(THREE_LINK), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "defaults derived from three_link:" in text and "torque_limit = " in text
    assert "stability: stable" in text
    gait = gaitopt.load_gait(out)
    assert gait.success and gait.spec.min_normal_force > 1.0  # scaled, not 1 N
    # The gait file records what was derived (the three-link walker has straight legs).
    assert set(gait.spec.derived) == {
        "step_length",
        "torque_limit",
        "min_normal_force",
        "duration_bounds",
        "min_clearance",
        "angle_limits",
        "hzd",
    }
    row = next(r for r in gait.summary().splitlines() if "derived from the robot" in r)
    assert "step_length, torque_limit, min_normal_force" in row
    assert main(["simulate", "--gait", str(out), "--max-steps", "5"]) == 0
    assert "max_steps" in capsys.readouterr().out


def test_robot_files_are_refused_where_a_preset_is_expected(tmp_path, capsys) -> None:
    assert main(["optimize", "--problem", str(THREE_LINK)]) == 2
    err = capsys.readouterr().err
    assert "looks like a robot file" in err and "--robot" in err
    assert main(["codegen", "--problem", "walker.toml", "--out", str(tmp_path)]) == 2
    assert "--robot walker.toml" in capsys.readouterr().err
    assert main(["optimize", "--robot", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gaitopt: error: --robot:") and err.count("\n") == 1
    with pytest.raises(SystemExit) as info:
        main(["optimize", "--problem", "five_link", "--robot", str(THREE_LINK)])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_the_spec_records_what_was_derived_and_forgets_what_is_given(tmp_path: Path) -> None:
    """spec.derived lists the derived fields (information only: equality and the file's
    spec dict of other specs are unchanged); a field given later is no longer listed; the
    record survives a gait file and shows in the summary."""
    robot = problems.get("five_link")
    spec, derived = default_spec(robot)
    assert dict(spec.derived) == derived
    assert spec == spec.replace(derived={})  # not part of the problem
    faster = spec.replace(torque_limit=200.0)
    assert "torque_limit" not in faster.derived and "step_length" in faster.derived
    assert "derived" not in problems.default_problem("five_link")[1].to_dict()
    assert gaitopt.GaitSpec.from_dict(spec.to_dict()).derived == spec.derived
    with pytest.raises(ValueError, match="derived: 'speedy' is not a GaitSpec field"):
        spec.replace(derived={"speedy": "x"})
    with pytest.raises(ValueError, match=r"derived\['speed'\]: must be a string"):
        spec.replace(derived={"speed": 1.0})


def test_the_torso_limit_leaves_a_leaning_walker_its_optimum() -> None:
    """The three-link walker's torque-optimal gait leans its torso forward by more than
    the presets' 0.3 rad and less than the scaled limit; holding it to 0.3 rad costs
    several times the torque (the reason the scaled limit is looser)."""
    robot = gaitopt.load_robot(THREE_LINK)
    model = gaitopt.build_model(robot)
    spec, _ = default_spec(robot, stability=None)
    free = gaitopt.optimize_gait(model, spec)
    tight = gaitopt.optimize_gait(model, spec.replace(angle_limits={"torso": (-0.3, 0.3)}))
    assert free.success and tight.success, (free.message, tight.message)
    torso = free.q[model.coordinate_names.index("torso")]
    assert 0.3 < torso.max() < TORSO_ANGLE_LIMIT - 1e-3, torso.max()
    assert torso.min() > 0.3  # forward, all step long (0.32 rad measured)
    assert tight.cost > 4.0 * free.cost, (tight.cost, free.cost)  # 581 against 121
