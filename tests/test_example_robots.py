"""The robot descriptions of examples/robots/: each optimises and walks from the CLI.

For every file: ``gaitopt optimize --robot FILE --speed V`` solves the robot's
scaled default problem, and the numbers of the gait file are checked
independently of the solver's own metrics (the speed from the feet and the
clock, the periodicity through the model's impact map, the stance foot's
vertical impulse against the weight); then ``gaitopt simulate --gait`` walks
one step of it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt.apps.cli import main

ROBOTS_DIR = Path(__file__).resolve().parent.parent / "examples" / "robots"

#: The robot files tested, with the mesh each solves on (coarse, to keep the test short)
#: and whether its NLP is compiled (the URDFs' NLPs run in CasADi's virtual machine: the
#: seven-link's C takes a minute to compile, against a ten-second solve without it).
ROBOTS: list[tuple[str, int, str]] = [
    ("three_link.toml", 12, "auto"),
    ("five_link.urdf", 12, "no"),
    ("seven_link.urdf", 12, "no"),
]

#: The requested speed as a Froude number's square root: ``v = FROUDE * sqrt(g * leg)``
#: (0.84 m/s on the three-link walker's 0.8 m legs), a walk for any size of robot.
FROUDE = 0.3


def test_every_robot_file_is_listed_and_tested() -> None:
    listed = (ROBOTS_DIR / "README.md").read_text(encoding="utf-8")
    tested = {name for name, _, _ in ROBOTS}
    for path in sorted(ROBOTS_DIR.iterdir()):
        if path.suffix in (".toml", ".json", ".urdf"):
            assert f"`{path.name}`" in listed, f"{path.name} is not in examples/robots/README.md"
            assert path.name in tested, f"{path.name} is not in ROBOTS"


@pytest.mark.parametrize(("name", "intervals", "compiled"), ROBOTS)
def test_the_robot_optimises_and_walks_a_step(name, intervals, compiled, tmp_path, capsys) -> None:
    path = ROBOTS_DIR / name
    robot = gaitopt.load_robot(path)
    speed = round(FROUDE * math.sqrt(float(robot.g) * float(robot.leg_length)), 2)
    out = tmp_path / "g.h5"
    argv = ["optimize", "--robot", str(path), "--speed", str(speed), "--intervals", str(intervals)]
    argv += ["--compile", compiled]
    rc = main([*argv, "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text[-3000:]
    gait = gaitopt.load_gait(out)
    assert gait.success and gait.status in ("optimal", "acceptable"), gait.message
    # The scaled problem's gait is stable (the check optimize runs by default).
    assert gait.stability is not None and gait.stability.status == "stable", gait.stability
    model = gaitopt.build_model(gait.robot)
    q, dq = gait.q, gait.dq

    # The average speed: the swing foot's advance over the step's duration.
    step = model.point("swing_foot", q[:, -1])[0] - model.point("stance_foot", q[:, -1])[0]
    duration = gait.t[-1] - gait.t[0]
    assert duration == pytest.approx(gait.duration, rel=1e-9)
    assert step / duration == pytest.approx(speed, rel=1e-5)

    # Periodic: the impact map of the last state is the first state.
    q_plus, dq_plus, impulse, _ = (np.asarray(v).ravel() for v in model.impact(q[:, -1], dq[:, -1]))
    x_plus = np.concatenate([q_plus, dq_plus])
    assert np.abs(x_plus - np.concatenate([q[:, 0], dq[:, 0]])).max() < 1e-6

    # The stance foot carries the robot: over a periodic step the vertical momentum
    # returns, so the normal force's integral and the impact's vertical impulse
    # make up the weight times the duration; and the force is off its lower bound.
    normal = np.array(
        [
            np.asarray(model.contact_force(q[:, k], dq[:, k], gait.ddq[:, k])[1]).item()
            for k in range(q.shape[1])
        ]
    )
    weight = float(robot.total_mass) * float(robot.g)
    assert normal.min() >= gait.spec.min_normal_force - 1e-6
    assert np.mean(normal > gait.spec.min_normal_force + 0.05 * weight) > 0.9
    support = np.trapezoid(normal, gait.t) + float(impulse[1])
    assert support == pytest.approx(weight * duration, rel=2e-2)

    # One step of it under computed torque: an impact, at the gait's step, no fall.
    sim = tmp_path / "s.h5"
    rc = main(["simulate", "--gait", str(out), "--max-steps", "1", "--out", str(sim)])
    text = capsys.readouterr().out
    assert rc == 0, text[-3000:]
    run = gaitopt.load_sim(sim)
    assert run.status == "max_steps" and run.n_steps == 1, run.message
    assert run.events["step_length"][0] == pytest.approx(step, rel=1e-2)
    assert run.events["duration"][0] == pytest.approx(duration, rel=1e-2)
