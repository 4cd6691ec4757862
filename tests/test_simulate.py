"""Hybrid closed-loop simulation, controllers, disturbances and Poincaré analysis."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from helpers import arr, free_five_link
from scipy.integrate import solve_ivp

import gaitopt
from gaitopt import problems
from gaitopt.apps.cli import main
from gaitopt.controllers import PD, ComputedTorque
from gaitopt.model import codegen
from gaitopt.problems import scenarios
from gaitopt.sim.closed_loop import ClosedLoop
from gaitopt.sim.disturbances import JointTorque, ParameterFault, PushForce
from gaitopt.sim.poincare import find_limit_cycle, restricted_map
from gaitopt.sim.reference import reference_from_gait
from gaitopt.sim.simulation import load_sim, simulate

# Tedrake, Underactuated Robotics, "Simple models of walking": the compass gait
# with m = 5, m_h = 10, a = b = 0.5, g = 9.8 on a 3 degree slope has the stable
# post-impact fixed point theta = (-0.2187, 0.3234), dtheta = (1.0918, 0.3772)
# in gaitopt's signs (stance, swing).
TEDRAKE_FIXED_POINT = np.array([-0.2187, 0.3234, 1.0918, 0.3772])


@pytest.fixture(scope="module")
def compass() -> gaitopt.BipedModel:
    return gaitopt.build_model(problems.get("compass_gait", g=9.8, slope=math.radians(3)))


@pytest.fixture(scope="module")
def compass_cycle(compass):
    guess = np.array(problems.compass_gait.PASSIVE_GAIT_GUESS)
    return find_limit_cycle(compass, guess=guess, jacobian="fd")


def test_passive_compass_gait_has_the_published_stable_limit_cycle(compass_cycle) -> None:
    lc = compass_cycle
    assert lc.status == "converged", lc.message
    assert lc.residual <= 1e-10
    np.testing.assert_allclose(lc.state, TEDRAKE_FIXED_POINT, atol=2e-4)
    assert lc.stable
    assert lc.eigenvalues.size == 3
    assert 0.4 < np.abs(lc.eigenvalues).max() < 0.8
    assert lc.period == pytest.approx(0.7347, abs=1e-3)


#: The passive compass gait's fixed point, period, eigenvalues and Newton iterations as
#: the code before the contact domains and the hybrid gaits found them (float.hex; the
#: refactored Newton loop and the hybrid path reproduce them bit for bit on the VM).
BEFORE_HYBRID = {
    "state": (
        "-0x1.bfd56dea44a12p-3",
        "0x1.4b265ec311fffp-2",
        "0x1.1781f400bc1c2p+0",
        "0x1.823be1e7f08f6p-2",
    ),
    "period": "0x1.782d58904a6c5p-1",
    "eigenvalues": (
        ("-0x1.990a02f5d5c8ep-3", "0x1.16c59108cd1d0p-1"),
        ("-0x1.990a02f5d5c8ep-3", "-0x1.16c59108cd1d0p-1"),
        ("0x1.0d75f2b1c1e34p-3", "0x0.0p+0"),
    ),
    "iterations": 3,
}


def test_the_passive_limit_cycle_is_the_one_found_before_the_hybrid_gaits(compass_cycle) -> None:
    """The point-foot return map and its Newton search give what they gave before the
    hybrid work (stored numbers, :data:`BEFORE_HYBRID`; measured identical bit for bit,
    asserted to 1e-13)."""
    lc = compass_cycle
    want = [float.fromhex(x) for x in BEFORE_HYBRID["state"]]
    np.testing.assert_allclose(lc.state, want, rtol=0.0, atol=1e-13)
    assert lc.period == pytest.approx(float.fromhex(BEFORE_HYBRID["period"]), abs=1e-13)
    eig = [complex(float.fromhex(a), float.fromhex(b)) for a, b in BEFORE_HYBRID["eigenvalues"]]
    np.testing.assert_allclose(np.sort_complex(lc.eigenvalues), np.sort_complex(eig), atol=1e-12)
    assert lc.iterations == BEFORE_HYBRID["iterations"]


def test_the_point_foot_hybrid_gait_has_the_same_limit_cycle_bit_for_bit(
    compass, compass_cycle
) -> None:
    """The point foot as the one-domain hybrid gait is today's return map: the same
    fixed point, Jacobian, eigenvalues and period, number for number (the dispatch of a
    point-foot ``hybrid`` to the point-foot map; the map itself is checked against the
    numbers before the hybrid work by the test above)."""
    from gaitopt.hybrid import HybridGait

    guess = np.array(problems.compass_gait.PASSIVE_GAIT_GUESS)
    lc = find_limit_cycle(
        compass, guess=guess, jacobian="fd", hybrid=HybridGait.point_foot(compass)
    )
    assert lc.status == compass_cycle.status == "converged", lc.message
    np.testing.assert_array_equal(lc.state, compass_cycle.state)
    np.testing.assert_array_equal(lc.jacobian, compass_cycle.jacobian)
    np.testing.assert_array_equal(lc.eigenvalues, compass_cycle.eigenvalues)
    assert lc.period == compass_cycle.period and lc.iterations == compass_cycle.iterations


def test_eigenvalues_agree_between_jacobian_methods(compass, compass_cycle) -> None:
    sens = find_limit_cycle(compass, guess=compass_cycle.state, jacobian="sensitivity")
    assert sens.status == "converged"
    a = np.sort_complex(compass_cycle.eigenvalues)
    b = np.sort_complex(sens.eigenvalues)
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(sens.jacobian, compass_cycle.jacobian, atol=1e-5)


def test_on_the_cycle_impact_losses_equal_the_potential_energy_released(
    compass, compass_cycle
) -> None:
    res = simulate(
        compass, x0=compass_cycle.state[:4], t_final=8.0, integrator="adaptive", max_steps=6
    )
    assert res.status == "max_steps"
    ev = res.events
    slope = compass.robot.slope
    released = compass.total_mass * compass.robot.g * ev["step_length"] * math.sin(slope)
    np.testing.assert_allclose(ev["energy_lost"], released, rtol=1e-6)
    # Between impacts the passive flow conserves energy.
    t, E = res.t, res.energy
    seg = (t > ev["t"][1] + 1e-3) & (t < ev["t"][2] - 1e-3)
    assert np.ptp(E[seg]) < 1e-8 * abs(E[seg]).max()
    # And the cycle repeats.
    np.testing.assert_allclose(ev["x_plus"][:, -1], compass_cycle.state, atol=1e-8)


def test_compiled_rk4_agrees_with_the_adaptive_integrator(compass, compass_cycle) -> None:
    x0 = compass_cycle.state[:4] + np.array([0.0, 0.0, 0.02, -0.02])  # off the cycle
    rk4 = simulate(compass, x0=x0, t_final=10.0, max_steps=10)
    ada = simulate(compass, x0=x0, t_final=10.0, max_steps=10, integrator="adaptive")
    assert rk4.status == ada.status == "max_steps"
    np.testing.assert_allclose(rk4.events["t"], ada.events["t"], atol=1e-4)
    # The perturbation decays: a stable cycle attracts.
    assert np.abs(rk4.events["x_plus"][:, -1] - compass_cycle.state).max() < 5e-3


def test_the_rk4_stages_call_one_generated_law_and_dynamics(five_link_hzd) -> None:
    """The step's four RK4 stages call one generated function (the law and the dynamics
    at a state) instead of carrying four copies of its code; the step it makes is the
    RK4 step (test_compiled_rk4_agrees_with_the_adaptive_integrator)."""
    model, gait = five_link_hzd
    loop = ClosedLoop(model, ComputedTorque(), reference_from_gait(model, gait)).loop
    src = codegen.generate_sources([loop.functions()["step"]], "step")["step.c"]
    stage = re.search(r"^/\* closed_loop_stage:\(.*\n(?:static )?int (casadi_f\d+)\(", src, re.M)
    assert stage, "no closed_loop_stage function in the step's C"
    core = src[src.index("/* closed_loop_core:(") : src.index("/* closed_loop_step:(")]
    assert core.count(f"if ({stage.group(1)}(") == 4
    assert src.count("/* closed_loop_stage:(") == 1


def test_five_link_gait_tracked_by_computed_torque_walks_20_steps(five_link_hzd) -> None:
    model, gait = five_link_hzd
    res = simulate(model, ComputedTorque(), gait, t_final=20.0, max_steps=20)
    assert res.status == "max_steps", res.message
    assert res.n_steps == 20
    y = res.signals["signal_y"]
    # Perturb the start: the tracking error then converges to zero.
    x0 = gait.x_plus + np.r_[np.zeros(model.nq), 0.05 * np.ones(model.nq)]
    pert = simulate(model, ComputedTorque(), gait, x0=x0, t_final=20.0, max_steps=20)
    assert pert.status == "max_steps", pert.message
    yp = np.abs(pert.signals["signal_y"])
    first = yp[:, pert.t < pert.events["t"][0]].max()
    last = yp[:, pert.t > pert.events["t"][-2]].max()
    assert first > 1e-3 and last < 1e-6 * max(first, 1.0) + 1e-7
    np.testing.assert_allclose(res.events["step_length"], gait.metrics["step_length"], rtol=1e-3)
    assert np.abs(y).max() < 1e-6


def test_restricted_map_agrees_with_the_full_map(five_link_hzd) -> None:
    model, gait = five_link_hzd
    rm = restricted_map(model, gait)
    assert rm.stable and 0 < rm.delta2 < 1
    assert rm.zeta_star == pytest.approx(rm.zeta_gait, rel=0.01)
    lc = find_limit_cycle(model, ComputedTorque(), gait)
    assert lc.status == "converged" and lc.residual <= 1e-10
    dominant = lc.eigenvalues[0]
    assert abs(dominant.imag) < 1e-6
    assert dominant.real == pytest.approx(rm.delta2, abs=5e-3)
    # The transverse dynamics contract within a step: the rest are tiny.
    assert np.abs(lc.eigenvalues[1:]).max() < 1e-2


def test_time_based_reference_walks_with_clearance() -> None:
    robot, spec = free_five_link()
    model = gaitopt.build_model(robot)
    gait = gaitopt.optimize_gait(model, spec.replace(mid_step_clearance=0.08))
    res = simulate(
        model,
        ComputedTorque(),
        reference_from_gait(model, gait, "time"),
        t_final=15.0,
        max_steps=20,
    )
    assert res.status == "max_steps", res.message
    # A time-based reference leaves the unactuated stance-leg angle open loop:
    # the closed loop settles on a nearby periodic orbit, whose impacts reset
    # the tracking error each step; within a step the error decays.
    y = np.abs(res.signals["signal_y"])
    ev = res.events["t"]
    last = [
        y[:, (res.t > ev[k] + 0.5 * (ev[k + 1] - ev[k])) & (res.t < ev[k + 1])].max()
        for k in (len(ev) - 3, len(ev) - 2)
    ]
    assert max(last) < 1e-3
    assert abs(last[0] - last[1]) < 1e-4  # periodic: the same error every step
    np.testing.assert_allclose(
        res.events["step_length"][-3:], res.events["step_length"][-1], rtol=1e-4
    )


def test_falls_and_divergence_have_their_status() -> None:
    model = gaitopt.build_model(problems.get("five_link"))
    # Passive, leaning forward: falls.
    x0 = np.r_[0.3 * np.ones(5), np.zeros(5)]
    res = simulate(model, x0=x0, t_final=5.0)
    assert res.status == "fell" and "fell at" in res.message
    assert np.all(np.isfinite(res.x))
    # Absurd velocities overflow the integrator: diverged, with finite data only.
    res = simulate(model, x0=np.r_[np.zeros(5), 1e150 * np.ones(5)], t_final=1.0)
    assert res.status in ("diverged", "fell")
    assert np.all(np.isfinite(res.x))


def test_bad_options_are_rejected() -> None:
    model = gaitopt.build_model(problems.get("compass_gait"))
    x0 = np.zeros(4)
    with pytest.raises(ValueError, match="h: must be a finite number > 0"):
        simulate(model, x0=x0, h=0.0)
    with pytest.raises(ValueError, match="integrator: must be 'rk4' or 'adaptive'"):
        simulate(model, x0=x0, integrator="euler")
    with pytest.raises(ValueError, match="x0: must be 4 finite numbers"):
        simulate(model, x0=np.zeros(3))
    with pytest.raises(ValueError, match="x0: give an initial state"):
        simulate(model)
    with pytest.raises(ValueError, match="kp: must be > 0"):
        ComputedTorque(kp=-1.0)
    with pytest.raises(ValueError, match="sample_time: must be a whole multiple of h"):
        simulate(model, PD(sample_time=0.0025), x0=x0, h=0.001)
    with pytest.raises(ValueError, match=r"PushForce.point: unknown point 'head'"):
        simulate(model, x0=x0, disturbances=[PushForce(point="head")])
    with pytest.raises(ValueError, match=r"ParameterFault\.param: unknown parameter"):
        simulate(model, x0=x0, faults=[ParameterFault(param="wing.mass")])
    with pytest.raises(ValueError, match=r"JointTorque\.stop: must be > start"):
        JointTorque(start=2.0, stop=1.0)
    with pytest.raises(ValueError, match="unknown scenario 'storm'"):
        scenarios.get("storm")


def test_push_force_enters_as_the_point_jacobian_transpose(compass) -> None:
    """With a push on the hip, the simulation matches an independent integration
    of M ddq + C dq + G = J_hip^T F."""
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    F = np.array([30.0, -10.0])
    push = PushForce(point="hip", force=tuple(F), start=0.0, duration=10.0)
    res = simulate(compass, x0=x0, t_final=0.2, disturbances=[push], h=1e-3)
    fd = compass.forward_dynamics_ext
    pj = compass.point_jacobians

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        J = arr(pj(q=x[:2])["hip"]).reshape(2, 2)
        return np.r_[x[2:], arr(fd(x[:2], x[2:], np.zeros(0), J.T @ F))]

    sol = solve_ivp(rhs, (0, res.t[-1]), x0, method="DOP853", rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(res.x[:, -1], sol.y[:, -1], atol=1e-8)


def test_joint_torque_disturbance_follows_its_profile() -> None:
    model = gaitopt.build_model(problems.get("five_link"))
    sc = scenarios.get("paper-disturbance")
    res = simulate(
        model, x0=np.zeros(10), t_final=0.3, scenario=scenarios.get("paper-disturbance", start=0.1)
    )
    tau_d = res.signals["tau_d"]
    on = res.t >= 0.1
    np.testing.assert_allclose(tau_d[:, ~on], 0.0)
    np.testing.assert_allclose(tau_d[:, on], np.exp(-0.1 * res.t[on]) * np.ones((4, 1)), rtol=1e-12)
    assert sc.event_time == 2.5


def test_fault_changes_only_the_plant_and_follows_the_physical_link(five_link_hzd) -> None:
    model, gait = five_link_hzd
    ct = ComputedTorque()
    nominal = simulate(model, ct, gait, t_final=3.0)
    same = simulate(
        model,
        ct,
        gait,
        t_final=3.0,
        faults=[ParameterFault("stance_thigh.mass", scale=1.0, start=1.0)],
    )
    np.testing.assert_allclose(same.x, nominal.x, atol=1e-12)
    heavy = simulate(
        model,
        ct,
        gait,
        t_final=3.0,
        faults=[ParameterFault("stance_thigh.mass", scale=1.5, start=1.0)],
    )
    before_h, before_n = heavy.t < 1.0 - 1e-9, nominal.t < 1.0 - 1e-9
    np.testing.assert_allclose(heavy.t[before_h], nominal.t[before_n])
    np.testing.assert_allclose(heavy.x[:, before_h], nominal.x[:, before_n], atol=1e-12)
    assert np.abs(heavy.energy[-1] - nominal.energy[-1]) > 1e-3
    assert abs(heavy.events["t"][-1] - nominal.events["t"][-1]) > 1e-4
    # The plant parameters: the faulted thigh swaps roles at every impact.
    cl = ClosedLoop(
        model,
        ct,
        reference_from_gait(model, gait),
        faults=(ParameterFault("stance_thigh.mass", scale=1.5, start=1.0),),
    )
    plant = cl.plant_params()
    i_st = model.param_names.index("stance_thigh.mass")
    i_sw = model.param_names.index("swing_thigh.mass")
    X = cl.initial_state(gait.x_plus)
    o = cl.offsets
    fdata = cl.data()["faults"]
    p = arr(plant(X, 0.5, fdata))
    assert p[i_st] == pytest.approx(13.2) and p[i_sw] == pytest.approx(13.2)
    p = arr(plant(X, 1.5, fdata))  # latch 0 (stance at the fault), parity 0
    assert p[i_st] == pytest.approx(19.8) and p[i_sw] == pytest.approx(13.2)
    X[o["parity"]] = 1  # one impact later
    p = arr(plant(X, 1.5, fdata))
    assert p[i_st] == pytest.approx(13.2) and p[i_sw] == pytest.approx(19.8)


def test_sampled_controller_holds_its_torque(five_link_hzd) -> None:
    model, gait = five_link_hzd
    res = simulate(model, ComputedTorque(sample_time=0.005), gait, t_final=0.5)
    u = res.u[:, res.t < 0.3]
    changes = np.flatnonzero(np.abs(np.diff(u, axis=1)).max(axis=0) > 0)
    assert changes.size > 10
    np.testing.assert_allclose(np.diff(changes) % 5, 0)


def test_sim_result_round_trip(five_link_hzd, tmp_path) -> None:
    model, gait = five_link_hzd
    res = simulate(model, ComputedTorque(), gait, t_final=2.0)
    path = res.save(tmp_path / "sim.h5")
    back = load_sim(path)
    assert back.status == res.status and back.message == res.message
    for key in ("t", "x", "u", "z", "energy"):
        np.testing.assert_array_equal(getattr(back, key), getattr(res, key))
    for key, v in res.events.items():
        np.testing.assert_array_equal(back.events[key], v)
    assert back.info["model_hash"] == model.hash
    assert not list(tmp_path.glob("*.tmp"))


def test_cli_simulate_and_stability(five_link_hzd, tmp_path, capsys) -> None:
    _model, gait = five_link_hzd
    gpath = gait.save(tmp_path / "gait.h5")
    out = tmp_path / "sim.h5"
    rc = main(
        [
            "simulate",
            "--gait",
            str(gpath),
            "--controller",
            "computed-torque",
            "--t-final",
            "4",
            "--scenario",
            "paper-disturbance",
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "completed" in text
    assert load_sim(out).info["scenario"] == "paper-disturbance"
    assert main(["stability", "--problem", "compass_gait"]) == 0
    text = capsys.readouterr().out
    assert "stable" in text and "yes" in text
    with pytest.raises(SystemExit) as exc:  # a usage error: --controller has choices
        main(["simulate", "--gait", str(gpath), "--controller", "magic"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--controller: invalid choice: 'magic'" in err, err
