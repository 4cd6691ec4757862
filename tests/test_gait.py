"""Periodic gait optimisation: physics at the solution, convergence, failures, I/O, CLI."""

from __future__ import annotations

import math
import time

import h5py
import numpy as np
import pytest
from helpers import flat_compass_gait, free_five_link

import gaitopt
from gaitopt import GaitSpec, SolverOptions, load_gait, optimize_gait, problems
from gaitopt.apps.cli import main
from gaitopt.model.bezier import bezier
from gaitopt.optim import solve as opt
from gaitopt.optim.verify import check_gait, phase, resimulate

VM = SolverOptions(compile="no")


@pytest.fixture(scope="module")
def default_gaits() -> dict[str, tuple[gaitopt.BipedModel, gaitopt.Gait]]:
    """Each preset's default gait from the generic guess (compiled NLP where possible)."""
    out = {}
    for name in problems.names():
        robot, spec = problems.default_problem(name)
        model = gaitopt.build_model(robot)
        out[name] = (model, optimize_gait(model, spec))
    return out


@pytest.mark.parametrize("name", problems.names())
def test_default_gait_solves_and_satisfies_the_physics(default_gaits, name: str) -> None:
    model, gait = default_gaits[name]
    assert gait.success, gait.message
    assert gait.status == "optimal"
    assert gait.constraint_violation <= 1e-6
    spec = gait.spec
    checks = check_gait(model, gait)
    # Equations of motion at every control point, independently evaluated.
    assert checks["dynamics"] <= 1e-6
    # Periodic through the model's impact map (not the NLP's implicit one).
    assert checks["periodicity"] <= 1e-6
    assert abs(checks["touchdown_height"]) <= 1e-6
    if spec.step_length is not None:
        assert checks["step_length"] == pytest.approx(spec.step_length, abs=1e-6)
    if spec.speed is not None:
        assert gait.metrics["speed"] == pytest.approx(spec.speed, rel=1e-6)
    # Contact: a positive normal force inside the friction cone.
    assert checks["normal_force"] >= spec.min_normal_force - 1e-6
    assert checks["friction"] <= 1e-6
    assert checks["torque_limit"] <= 1e-6
    # The swing foot comes down at impact and the trailing foot lifts off.
    sw = model.swing_foot(gait.x_minus[: model.nq], gait.x_minus[model.nq :])
    assert float(sw[1]) <= -spec.min_impact_velocity + 1e-6
    assert (
        gait.impulse[1] * np.cos(model.robot.slope) + gait.impulse[0] * np.sin(model.robot.slope)
        >= -1e-9
    )
    # Timing is reported in its parts.
    assert gait.timing["evaluation"] <= gait.timing["solve"]
    assert gait.timing["setup"] >= 0.0


def test_five_link_default_gait_respects_its_bounds(default_gaits) -> None:
    model, gait = default_gaits["five_link"]
    names = model.coordinate_names
    torso = gait.q[names.index("torso")]
    assert torso.min() >= -0.3 - 1e-6 and torso.max() <= 0.3 + 1e-6
    assert np.abs(gait.q).max() <= math.pi / 2 + 1e-6
    assert np.abs(gait.dq).max() <= 10 + 1e-6
    assert np.abs(gait.u).max() <= 150 + 1e-6
    # Knees never hyperextend: theta_shin - theta_thigh >= 0 on both legs.
    for shin, thigh in (("stance_shin", "stance_thigh"), ("swing_shin", "swing_thigh")):
        knee = gait.q[names.index(shin)] - gait.q[names.index(thigh)]
        assert knee.min() >= -1e-6
    # The swing foot stays above the ground at every collocation point.
    n = gait.q.shape[1]
    heights = np.asarray(model.swing_foot.map(n)(gait.q, gait.dq)[0]).ravel()
    assert heights[1:-1].min() >= -1e-6
    # It walks: the hip moves forward monotonically along the step.
    hip_x = np.asarray(model.points.map(n)(gait.q)[model.point_names.index("hip")])[0]
    assert np.all(np.diff(hip_x) > 0)
    assert gait.metrics["step_length"] == pytest.approx(0.5)
    assert gait.duration == pytest.approx(0.6)


def test_rabbit_hzd_gait_satisfies_the_virtual_constraints(default_gaits) -> None:
    model, gait = default_gaits["rabbit"]
    assert gait.bezier is not None and gait.bezier.shape == (4, 6)
    checks = check_gait(model, gait)
    assert checks["hzd_output"] <= 1e-6
    # Invariance at impact: the post-impact state lies on the zero dynamics.
    assert checks["hzd_invariance"] <= 1e-6
    # Along the step (between collocation points too): the interpolated
    # trajectory stays on the manifold to discretisation accuracy.
    ts = np.linspace(0, gait.duration, 400)
    X = gait.state(ts)
    theta, _ = phase(model, gait.phase, X[: model.nq], X[model.nq :])
    s = (theta - gait.phase_range[0]) / (gait.phase_range[1] - gait.phase_range[0])
    assert np.all(np.diff(s) > 0)  # a monotonic phase
    y = model.B.T @ X[: model.nq] - np.stack([bezier(gait.bezier, si) for si in s], axis=1)
    assert np.abs(y).max() < 1e-3
    assert gait.metrics["speed"] == pytest.approx(0.8)


def test_resimulation_reproduces_the_final_state_better_as_the_mesh_is_refined() -> None:
    robot, spec = flat_compass_gait()
    model = gaitopt.build_model(robot)
    errors = []
    costs = []
    for N in (10, 20, 40):
        gait = optimize_gait(model, spec.replace(intervals=N, solver=VM))
        assert gait.success, gait.message
        res = resimulate(model, gait)
        errors.append(res["final_error"])
        costs.append(gait.cost)
    assert errors[2] < errors[1] < errors[0]
    assert errors[2] < 1e-4
    # Hermite-Simpson converges at third order or better in the state.
    assert errors[0] / errors[2] > 30
    # The cost changes by under 1% from N to 2N.
    assert abs(costs[2] - costs[1]) / costs[1] < 0.01


@pytest.mark.parametrize("scheme", ["hermite-simpson", "trapezoidal", "radau"])
def test_schemes_converge_to_the_same_gait(scheme: str) -> None:
    robot, spec = free_five_link()
    model = gaitopt.build_model(robot)
    gait = optimize_gait(model, spec.replace(transcription=scheme, intervals=40, solver=VM))
    assert gait.success, gait.message
    # Reference: Hermite-Simpson on a fine mesh (cost 1582.4 at N = 40).
    ref = optimize_gait(model, spec.replace(intervals=60, solver=VM))
    assert ref.success
    tol = 0.01 if scheme != "trapezoidal" else 0.02
    assert abs(gait.cost - ref.cost) / ref.cost < tol
    assert check_gait(model, gait)["dynamics"] <= 1e-6


def test_five_link_cost_converges_with_the_mesh() -> None:
    robot, spec = free_five_link()
    model = gaitopt.build_model(robot)
    g20 = optimize_gait(model, spec.replace(intervals=20, solver=VM))
    g40 = optimize_gait(model, spec.replace(intervals=40, solver=VM), guess=g20)
    assert g20.success and g40.success
    assert abs(g40.cost - g20.cost) / g20.cost < 0.01
    # Open-loop resimulation error shrinks with the mesh (the light torso
    # makes the five-link walker strongly unstable open loop, so the
    # absolute error is large over a full step).
    assert resimulate(model, g40)["final_error"] < resimulate(model, g20)["final_error"]


def test_infeasible_spec_fails_cleanly_within_its_cpu_time_limit() -> None:
    robot, spec = free_five_link()
    model = gaitopt.build_model(robot)
    bad = spec.replace(
        step_length=None,
        duration=None,
        speed=3.0,
        torque_limit=20.0,
        solver=SolverOptions(compile="no", max_cpu_time=15.0),
    )
    t0 = time.process_time()
    gait = optimize_gait(model, bad)
    elapsed = time.process_time() - t0
    assert gait.status in ("infeasible", "max_iterations", "time_limit")
    assert not gait.success
    assert gait.message
    assert elapsed < 15.0 + 10.0  # the limit, plus setup and bookkeeping


def test_warm_starts_reuse_the_solution_and_change_mesh() -> None:
    robot, spec = free_five_link()
    model = gaitopt.build_model(robot)
    cold = optimize_gait(model, spec.replace(solver=VM))
    assert cold.success
    # The same problem from its own primal-dual solution.
    again = optimize_gait(model, spec.replace(solver=VM), guess=cold)
    assert again.success and again.iterations < cold.iterations
    assert again.cost == pytest.approx(cold.cost, rel=1e-7)
    # A neighbouring problem converges to the cold start's optimum.
    near = spec.replace(step_length=0.52, solver=VM)
    warm = optimize_gait(model, near, guess=cold)
    cold2 = optimize_gait(model, near)
    assert warm.success and cold2.success
    assert warm.cost == pytest.approx(cold2.cost, rel=1e-5)
    # A guess from another mesh and scheme.
    other = optimize_gait(
        model, spec.replace(intervals=12, transcription="trapezoidal", solver=VM), guess=cold
    )
    assert other.success and other.intervals == 12


def test_failed_warm_start_falls_back_and_still_solves() -> None:
    # Free step length and duration: the optimum jumps from 0.25 to 0.35 m/s
    # (step 0.10 -> 0.25 m, duration 0.39 -> 0.72 s), where Ipopt's primal-dual
    # warm start from the neighbour does not converge in its budget.
    robot, spec = free_five_link()
    model = gaitopt.build_model(robot)
    free = spec.replace(step_length=None, duration=None, speed=0.25, duration_bounds=(0.25, 1.2))
    slow = optimize_gait(model, free)
    assert slow.success
    fast = free.replace(speed=0.35)
    warm = optimize_gait(model, fast, guess=slow)
    cold = optimize_gait(model, fast)
    assert warm.success and cold.success
    assert "failed primal-dual warm start" in warm.message
    # The iterations count every attempt, the failed one included.
    assert warm.iterations > opt.NEIGHBOUR_MAX_ITER
    assert warm.metrics["speed"] == pytest.approx(0.35, rel=1e-6)
    assert warm.metrics["periodicity_residual"] < 1e-6
    assert warm.cost == pytest.approx(cold.cost, rel=1e-3)


def test_cost_options() -> None:
    # Flat ground: the actuators supply all the energy the impacts take.
    robot, spec = flat_compass_gait()
    model = gaitopt.build_model(robot)
    fixed = spec.replace(duration=0.9, solver=VM)
    g_sq = optimize_gait(model, fixed.replace(cost="torque_squared"))
    g_pd = optimize_gait(model, fixed)
    assert g_sq.success and g_pd.success
    # With the step length fixed, the two costs differ by the factor 1 / L.
    assert g_pd.cost == pytest.approx(g_sq.cost / 0.5, rel=1e-5)
    # A user callable: the same integrand gives the same cost.
    g_user = optimize_gait(model, fixed.replace(cost=lambda q, dq, u: u.T @ u))
    assert g_user.success
    assert g_user.cost == pytest.approx(g_sq.cost, rel=1e-5)
    g_cot = optimize_gait(model, fixed.replace(cost="cost_of_transport", cot_regularization=0.0))
    assert g_cot.success, g_cot.message
    # Without regularisation the slack formulation is the exact cost of transport,
    # and it beats the torque-optimal gait on that measure.
    assert g_cot.cost == pytest.approx(g_cot.metrics["cost_of_transport"], rel=1e-4)
    assert g_cot.metrics["cost_of_transport"] < g_pd.metrics["cost_of_transport"]
    # The positive work must at least replace the energy lost at impact.
    weight = model.total_mass * model.robot.g
    assert g_cot.metrics["cost_of_transport"] * weight * 0.5 >= (
        g_cot.metrics["impact_energy_loss"] - 1e-6
    )


def test_spec_validation_names_the_field() -> None:
    cases = [
        ({}, "step_length, speed: give at least one"),
        ({"step_length": -0.1}, "step_length: must be > 0"),
        ({"speed": 0.0}, "speed: must be > 0"),
        ({"step_length": 0.5, "duration": math.nan}, "duration: must be finite"),
        ({"step_length": 0.5, "speed": 1.0, "duration": 0.6}, "duration: 0.6 s contradicts"),
        ({"step_length": 0.5, "duration_bounds": (1.0, 0.5)}, "duration_bounds: need low < high"),
        ({"step_length": 0.5, "cost": "energy"}, "cost: must be one of"),
        ({"step_length": 0.5, "torque_limit": -1.0}, "torque_limit: must be > 0"),
        ({"step_length": 0.5, "intervals": 1}, r"intervals: must be an integer in \[2, 500\]"),
        ({"step_length": 0.5, "transcription": "euler"}, "transcription: must be one of"),
        ({"step_length": 0.5, "mu": 0.0}, "mu: must be > 0"),
        (
            {"step_length": 0.5, "angle_limits": {"torso": (0.3, -0.3)}},
            r"angle_limits\['torso'\]: need low < high",
        ),
        ({"step_length": 0.5, "hzd": {"bezier_degree": 2}}, r"hzd.bezier_degree: must lie in"),
        ({"step_length": 0.5, "solver": {"tol": 0.0}}, "solver.tol: must be > 0"),
        ({"step_length": 0.5, "solver": {"linear_solver": "magic"}}, "solver.linear_solver"),
        (
            {"step_length": 0.5, "min_clearance": None, "mid_step_clearance": 0.05},
            "mid_step_clearance: needs min_clearance",
        ),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            GaitSpec(**kwargs)
    model = gaitopt.build_model(problems.get("five_link"))
    with pytest.raises(ValueError, match=r"angle_limits\['head'\]: unknown coordinate"):
        optimize_gait(
            model, GaitSpec(step_length=0.5, duration=0.6, angle_limits={"head": (-1, 1)})
        )
    with pytest.raises(ValueError, match="torque_limit: 2 values for 4 actuated joints"):
        optimize_gait(model, GaitSpec(step_length=0.5, duration=0.6, torque_limit=(1.0, 2.0)))
    with pytest.raises(ValueError, match="step_length: must be < 2 x leg length"):
        optimize_gait(model, GaitSpec(step_length=2.0, duration=0.6))


def test_spec_round_trip() -> None:
    for name in problems.names():
        spec = problems.default_gait(name)
        assert GaitSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ValueError, match="cost: a user callable cannot be restored"):
        GaitSpec.from_dict(GaitSpec(step_length=0.5, cost=lambda q, dq, u: 0).to_dict())


def test_save_load_round_trip_and_validation(default_gaits, tmp_path) -> None:
    model, gait = default_gaits["rabbit"]
    path = gait.save(tmp_path / "gait.h5")
    back = load_gait(path, model=model)
    for key in ("t", "q", "dq", "ddq", "t_u", "u", "x_minus", "x_plus", "bezier"):
        np.testing.assert_array_equal(getattr(back, key), getattr(gait, key))
    assert back.spec == gait.spec and back.robot == gait.robot
    assert back.metrics == pytest.approx(gait.metrics)
    assert back.status == gait.status and back.cost == gait.cost
    np.testing.assert_allclose(back.state([0.1, 0.2]), gait.state([0.1, 0.2]))
    # A different model is refused.
    other = gaitopt.build_model(problems.get("rabbit", torso_mass=13.0))
    with pytest.raises(ValueError, match=r"model_hash .* does not match"):
        load_gait(path, model=other)
    # A tampered shape is refused.
    with h5py.File(path, "a") as fh:
        del fh["trajectory/u"]
        fh["trajectory"].create_dataset("u", data=np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"/trajectory/u has shape \(3, 5\)"):
        load_gait(path)
    # A wrong version is refused.
    path2 = gait.save(tmp_path / "gait2.h5")
    with h5py.File(path2, "a") as fh:
        fh.attrs["version"] = 99
    with pytest.raises(ValueError, match="file version 99 is not supported"):
        load_gait(path2)
    # A warm start from a loaded gait reuses its multipliers.
    again = optimize_gait(model, gait.spec.replace(hzd=gait.spec.hzd), guess=back)
    assert again.success and again.iterations < gait.iterations
    assert again.cost == pytest.approx(gait.cost, rel=1e-6)


def test_cli_optimize_and_show(tmp_path, capsys) -> None:
    out = tmp_path / "gait.h5"
    rc = main(
        [
            "optimize",
            "--problem",
            "five_link",
            "--step-length",
            "0.5",
            "--duration",
            "0.6",
            "--compile",
            "no",
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0
    assert "optimal" in text and "step length" in text
    gait = load_gait(out)
    # The CLI checks the stability of what it found, by default.
    assert gait.spec == problems.default_gait("five_link").replace(
        solver=SolverOptions(compile="no"), stability=gaitopt.StabilityCheck()
    )
    assert gait.stability is not None and "stability: " in text
    assert main(["show", str(out)]) == 0
    assert "cost of transport" in capsys.readouterr().out
    assert main(["optimize", "--problem", "walker"]) == 2
    assert "unknown problem 'walker'" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "missing.h5")]) == 2
