"""The paper's experiments on seven_link's flat-foot gait: the machinery, on two steps.

The gait is seven_link's default problem (the flat-foot cycle with margins),
solved once and stored in ``tests/data/seven_link_flat_gait.h5`` (a solve takes
minutes on two cores; the first test checks that the file is the default problem's
optimum). On its one domain, the heel and toe on the ground, the robot is fully
actuated and the experiments' controllers track the joint-space outputs
``y = S (q - q_d)``, the six angles but the stance foot's. The full experiment
(tuning by the protocol, the scenarios, the held-out cases) is
``benchmarks/bench_seven_link_paper.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.apps import evaluation, experiments
from gaitopt.controllers import SlidingMode
from gaitopt.sim.reference import TimeReference

DATA = Path(__file__).resolve().parent / "data" / "seven_link_flat_gait.h5"


@pytest.fixture(scope="module")
def seven_flat(seven: gaitopt.BipedModel) -> tuple[gaitopt.BipedModel, gaitopt.Gait]:
    return seven, gaitopt.load_gait(DATA, model=seven)


def test_the_stored_gait_is_seven_links_default_problem_with_its_margins(seven_flat) -> None:
    """The file is the optimum of ``problems.default_problem("seven_link")``: the same
    robot and spec, optimal, each contact's normal force at least 100 N, the torques
    within 130 N m (20 N m below the evaluation plant's limit)."""
    _, gait = seven_flat
    robot, spec = problems.default_problem("seven_link")
    assert gait.robot == robot and gait.spec == spec
    assert gait.status == "optimal", gait.message
    assert [d.name for d in gait.domains] == ["flat"]
    assert gait.metrics["min_normal_force"] >= 100.0 - 1e-6
    assert gait.metrics["peak_torque"] <= 130.0 + 1e-6
    assert gait.metrics["speed"] == pytest.approx(0.4, rel=1e-6)


def test_the_scenarios_name_parts_seven_link_has(seven) -> None:
    """Scenario B faults ``stance_thigh.mass``, C pushes the ``hip``; the tuning's and the
    held-out cases name the torso and the stance shin: seven_link has every one."""
    assert experiments.missing_for(seven) == {"parameters": [], "points": []}
    assert "seven_link" in experiments.ROBOTS
    compass = gaitopt.build_model(problems.get("compass_gait"))
    with pytest.raises(ValueError, match="model: the experiments' gaits are those of five_link"):
        experiments.paper_gait(compass)


def test_scenario_a_runs_on_seven_link_with_the_joint_space_law(seven_flat) -> None:
    """Scenario A for two steps (the disturbance from 0.3 s, the plant's 150 N m limit)
    under the paper's sliding-mode law as published, sampled at 1 kHz (one controller:
    each run compiles or loads its closed loop): the row has a status and a message (a
    fall says where and why),
    every sample is in the flat domain, and the recorded outputs are the joint-space
    ones, ``y = q_i - q_d,i`` for the six angles but the stance foot's (the actuated
    outputs, the relative angles' errors, differ)."""
    model, gait = seven_flat
    controllers = {"smc": SlidingMode(rho=1.0, phi=0.01, sample_time=1e-3)}
    res = experiments.paper(
        model, gait, controllers, scenarios=("A",), steps=2, event_time=0.3, keep_runs=True
    )
    assert res.settings["robot"] == "seven_link"
    assert [r["controller"] for r in res.rows] == ["smc"]
    ref = evaluation.experiment_reference(model, gait)
    assert isinstance(ref, TimeReference) and ref.outputs_kind == "joint"
    for row in res.rows:
        assert row["status"] in ("max_steps", "fell", "slipped") and row["message"]
        assert row["walked"] == (row["status"] == "max_steps")
        run = res.runs[("A", "", row["controller"])]
        assert set(run.domains.names[i] for i in run.signals["domain"].astype(int)) == {"flat"}
        # The first step: the reference's time is the run's.
        end = run.events["t"][0] if len(run.events["t"]) else run.t[-1] + 1.0
        first = run.t < end - 1e-9
        t, q = run.t[first], run.q[:, first]
        q_d = gait.state(t)[: model.nq]
        y = np.asarray(run.signals["y_true"])[:, first]
        joint = q[1:] - q_d[1:]
        actuated = model.B.T @ (q - q_d)
        gap = np.abs(y - joint).max()
        assert gap < 1e-4, gap
        assert np.abs(y - actuated).max() > 10 * gap


def test_pushes_are_not_run_on_a_gait_of_domains_and_say_so(seven_flat) -> None:
    """The hybrid simulation applies joint torques only: scenario C (a push at the hip)
    gives no row, and the result names it with the reason; the held-out pushes are left
    out of the runnable cases alike, the other cases kept in order."""
    model, gait = seven_flat
    res = experiments.paper(model, gait, {"smc": SlidingMode(sample_time=1e-3)}, scenarios=("C",))
    assert res.rows == []
    assert "PushForce is not supported on a gait of contact domains" in res.settings["skipped"]["C"]
    cases = evaluation.held_out_cases()
    kept, skipped = evaluation.runnable(gait, cases)
    assert sorted(skipped) == ["push -60 N", "push 80 N early", "torso push 40 N late"]
    assert [c.name for c in kept] == [c.name for c in cases if c.name not in skipped]
    assert evaluation.runnable(object(), cases) == (cases, {})  # a point-foot gait: all
    pushes = [c for c in cases if c.name in skipped]
    with pytest.raises(ValueError, match=r"^cases: none of the cases runs on this gait \(push"):
        evaluation.uncertainty_bound(model, gait, cases=pushes)  # no bound of zeros
