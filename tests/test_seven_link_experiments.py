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

import casadi as ca
import numpy as np
import pytest

import gaitopt
from gaitopt import Plant, PushForce, problems, simulate
from gaitopt.apps import evaluation, experiments
from gaitopt.controllers import SlidingMode
from gaitopt.sim.reference import TimeReference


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


def test_scenario_c_pushes_the_flat_foot_gait_from_its_start_only(seven_flat) -> None:
    """Scenario C (50 N at the hip for 0.1 s) runs on the gait of domains, none skipped; the
    held-out cases all run. A run with the push is the run without it before the push
    begins (the state, the torques and every signal of the steps that end before it;
    the same compiled loop for any force), and departs from it after; the push is no
    joint torque (``tau_d`` zero), and the recorded uncertainty ``delta`` is the push's
    own acceleration of the outputs, ``S (ddq(Q) - ddq(0))`` with ``Q = (J_hip -
    J_heel)^T F`` from the flat domain's points, derived here."""
    model, gait = seven_flat
    smc = SlidingMode(rho=1.0, phi=0.01, sample_time=1e-3)
    res = experiments.paper(
        model, gait, {"smc": smc}, scenarios=("C",), steps=1, event_time=0.3, keep_runs=True
    )
    assert res.settings["skipped"] == {}
    [row] = res.rows
    assert row["scenario"] == "C" and row["status"] in ("max_steps", "fell", "slipped")
    assert row["message"]
    cases = evaluation.held_out_cases()
    assert evaluation.runnable(gait, cases) == (cases, {})
    h = res.settings["h"]
    ref = evaluation.experiment_reference(model, gait)
    plant = Plant(torque_limit=res.settings["torque_limit"])
    F = np.array([20.0, 0.0])  # a push it walks through (the loop of scenario C's)
    push = PushForce("hip", tuple(F), start=0.3, duration=0.1)
    runs = [
        simulate(model, smc, ref, t_final=0.45, h=h, max_steps=1, plant=plant, disturbances=d)
        for d in ([], [push])
    ]
    free, pushed = runs
    assert pushed.info["loop"] == res.runs[("C", "", "smc")].info["loop"]
    assert free.status == pushed.status == "completed", pushed.message
    assert np.all(free.t == pushed.t)
    before = free.t < push.start
    ends_before = free.t + h < push.start - 1e-12
    np.testing.assert_array_equal(pushed.x[:, before], free.x[:, before])
    np.testing.assert_array_equal(pushed.u[:, before], free.u[:, before])
    for name, value in free.signals.items():
        a, b = (
            np.asarray(pushed.signals[name])[..., ends_before],
            np.asarray(value)[..., ends_before],
        )
        np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-12 * max(1.0, np.abs(b).max()))
    after = free.t > push.start + 0.05
    assert np.abs(pushed.x[:, after] - free.x[:, after]).max() > 1e-3
    assert np.all(pushed.signals["tau_d"] == 0.0)
    assert np.all(free.signals["delta"][:, before] == 0.0)  # the nominal plant
    flat = model.domain(gait.domains[0].contacts)
    q = ca.SX.sym("q", model.nq)
    jac = ca.Function("J", [q], [ca.jacobian(flat.functions["points"](q=q)["hip"], q)])
    dyn = flat.functions["dynamics_ext"]
    u = pushed.signals["u_command"]
    on = np.flatnonzero((pushed.t >= push.start) & (pushed.t < push.start + push.duration))
    assert on.size >= 90
    for k in on[::10]:
        qk, dqk = pushed.q[:, k], pushed.dq[:, k]
        Q = np.asarray(jac(qk)).T @ F
        ddq = [
            np.asarray(dyn(q=qk, dq=dqk, u=u[:, k], tau=tau)["ddq"]).ravel() for tau in (Q, 0 * Q)
        ]
        want = (ddq[0] - ddq[1])[1:]  # the outputs: every angle but the stance foot's
        assert np.abs(want).max() > 0.1
        np.testing.assert_allclose(pushed.signals["delta"][:, k], want, rtol=1e-9, atol=1e-9)


def test_a_case_whose_disturbance_cannot_act_in_a_domain_is_left_out_naming_why(
    seven_flat,
) -> None:
    """A disturbance without point forces (a generalised force about the point foot) is
    not run on the gait of domains: the case is named with the reason, the others kept,
    and a bound of such cases only is refused (not a bound of zeros)."""
    from test_hybrid_push import _Gust

    from gaitopt.problems.scenarios import Scenario

    model, gait = seven_flat
    gust = evaluation.Case("gust", Scenario("gust", "made up", disturbances=(_Gust(),)), "push")
    cases = (*evaluation.held_out_cases()[:2], gust)
    kept, skipped = evaluation.runnable(gait, cases)
    assert kept == cases[:2] and list(skipped) == ["gust"]
    assert skipped["gust"].startswith("gust: not run, _Gust is not supported with a hybrid")
    assert evaluation.runnable(object(), cases) == (cases, {})  # a point-foot gait: all
    with pytest.raises(ValueError, match=r"^cases: none of the cases runs on this gait \(gust"):
        evaluation.uncertainty_bound(model, gait, cases=[gust])
