"""seven_link's default flat-foot gait walks in closed loop: the contact decisions.

The stored gait is seven_link's default problem (``tests/data/seven_link_flat_gait.h5``,
see test_seven_link_experiments.py). These rules of the simulation make it walk:

- an unplanned release (a contact of the flat foot that the plan keeps on the ground)
  happens at zero normal force, not at the plan's least force (a margin of the NLP:
  100 N on seven_link's default gait);
- a contact released on the ground (its height the constraint drift) touches down where
  it comes back down to its height at the release;
- a sole that strikes tilted, its other contact within 2 mm and coming down, whose
  impact into the touching contact alone would need a pulling ground, strikes as a
  whole sole (the planned strike) when that impact is physical.
"""

from __future__ import annotations

import numpy as np
import pytest

from gaitopt import problems
from gaitopt.controllers import ComputedTorque
from gaitopt.hybrid import HybridGait
from gaitopt.sim.domains import cycle_for
from gaitopt.sim.plant import Plant
from gaitopt.sim.reference import TimeReference
from gaitopt.sim.simulation import simulate


def test_unplanned_releases_are_at_zero_force(seven) -> None:
    """The flat-foot cycle: the heel and the toe of ``flat`` lift off (unplanned) at 0 N,
    not at the domain's 100 N; the heel-toe cycle's planned liftoff of the heel stays at
    its domain's least force (the plan's guard), its toe's unplanned one at 0."""
    robot, model = seven.robot, seven
    spec = problems.seven_link.default_gait()
    cyc = cycle_for(model, spec.hybrid)
    names = [m.name for m in cyc.modes]
    assert names[0] == "flat" and cyc.modes[0].min_normal_force == 100.0
    assert cyc.liftoff_level(0, "st_heel") == 0.0 and cyc.liftoff_level(0, "st_toe") == 0.0
    unplanned = [i for i, m in enumerate(cyc.modes) if not m.planned]
    assert sorted(cyc.modes[i].contacts for i in unplanned) == [("st_heel",), ("st_toe",)]
    ht = cycle_for(model, HybridGait.heel_toe(robot, min_normal_force=20.0))
    flat = [m.name for m in ht.modes].index("flat")
    assert ht.liftoff_level(flat, "st_heel") == 20.0  # planned: flat -> toe
    assert ht.liftoff_level(flat, "st_toe") == 0.0  # unplanned


def test_the_default_computed_torque_walks_the_default_gait_on_the_ideal_plant(seven_flat) -> None:
    """``ComputedTorque()`` (continuous, kp 400, kd 40) on the time reference of the
    stored gait, the ideal plant: 20 steps. With the unplanned release at the
    domain's 100 N the toe let go at t = 1.15 s (a knot of the reference, where the
    command jumps and the toe's force dipped below 100 N while still pressing), its
    released mode drove it into the ground, and the contacts chattered until the toe
    sank. Now every step is the gait's: 1.2 s, 0.48 m, the stance toe and heel never
    released before the last millisecond of the step."""
    model, gait = seven_flat
    ref = TimeReference(model, gait, outputs="joint")
    res = simulate(model, ComputedTorque(), ref, t_final=20.5 * gait.duration, max_steps=20)
    assert res.status == "max_steps", res.message
    assert res.n_steps == 20
    T, L = gait.duration, gait.metrics["step_length"]
    durations = np.asarray(res.events["duration"], float)
    lengths = np.asarray(res.events["step_length"], float)
    assert np.abs(durations - T).max() < 2e-3, durations
    assert np.abs(lengths - L).max() < 5e-3, lengths
    d = res.domains
    flat = [k for k in range(len(d.t)) if d.names[d.domain[k]] == "flat"]
    # The flat foot holds for the whole step but its last millisecond.
    assert all(d.duration[k] > T - 1e-3 for k in flat[:-1])
    # The flat foot's toe and heel press the ground (>= 0 N) at every sample on it.
    on_flat = res.signals["domain"] == 0
    cf = res.signals["contact_force"]
    normal = cf[[d.contacts.index("st_heel") * 2 + 1, d.contacts.index("st_toe") * 2 + 1]]
    assert normal[:, on_flat].min() > 0.0


def test_a_fault_reaches_the_resets_through_the_plants_parameters(seven_flat) -> None:
    """A parameter fault (stance thigh 30 % heavier from 0.3 s): the resets then take the
    plant's parameters. At the first strike of a computed-torque run the run's compiled
    reset (the plant's parameters, the reset, the state) gives the recorded impulse and
    post-impact state of one of the loop's strikes out of the mode before it, written as
    one function (the virtual machine), at the faulted parameters; the nominal ones give
    another impulse."""
    from gaitopt.sim.closed_loop import closed_loop
    from gaitopt.sim.disturbances import ParameterFault

    model, gait = seven_flat
    ref = TimeReference(model, gait, outputs="joint")
    fault = ParameterFault(param="stance_thigh.mass", scale=1.3, start=0.3)
    res = simulate(model, ComputedTorque(), ref, faults=(fault,), t_final=3.0, max_steps=1)
    assert res.status == "max_steps", res.message
    cl = closed_loop(
        model, ComputedTorque(), ref, faults=(fault,), cycle=cycle_for(model, gait.spec.hybrid)
    )
    assert cl.loop.resets_take_p
    fns = cl.functions()
    faults = cl.data()["faults"]
    t_imp = float(res.events["t"][0])
    X = cl.initial_state(res.events["x_minus"][:, 0])
    p = np.asarray(cl.loop.plant_params()(X, t_imp, faults)).ravel()
    i = model.param_names.index("stance_thigh.mass")
    assert p[i] == pytest.approx(1.3 * model.p_nominal[i], rel=1e-15)
    mode = res.domains.domain[0]
    matched = 0
    for k, (src, _dst, kind, relabel) in enumerate(cl.loop.switches()):
        if src != mode or kind != "impact" or not relabel:
            continue
        out = [np.asarray(v).ravel() for v in fns[f"switch_{k}"](X, t_imp, faults)]
        # The event's impulse is the strike's summed over its contacts, (t, n).
        total = out[1].reshape(-1, 2).sum(axis=0)
        if np.allclose(total, res.events["impulse"][:, 0], rtol=1e-9, atol=1e-9):
            matched += 1
            np.testing.assert_allclose(
                out[0][cl.offsets["x"]], res.events["x_plus"][:, 0], rtol=1e-9, atol=1e-9
            )
            x = res.events["x_minus"][:, 0]
            nominal = cl.loop.resets()[k](x[: model.nq], x[model.nq :], model.p_nominal)
            assert np.abs(np.asarray(nominal[1]).ravel() - out[1]).max() > 1e-3, out[1]
    assert matched == 1


def test_a_tilted_sole_strike_is_the_whole_soles_when_the_heel_alone_would_pull(
    seven_flat,
) -> None:
    """``ComputedTorque(sample_time=1e-3)`` under the evaluation's plant (150 N m, noise
    2e-4 rad and 2e-3 rad/s, seed 1): the swing heel lands 0.5 ms early, its toe about
    1 mm up and coming down (more than the 0.1 mm of a sole strike). The impact into
    the heel alone needs a pulling ground (the run used to end there, at t = 1.1995 s,
    a normal impulse of -1.02 N s); the whole sole's impact is physical, and is the
    strike: two steps, each ended by the planned sole strike, every normal impulse
    of every strike >= 0."""
    model, gait = seven_flat
    ref = TimeReference(model, gait, outputs="joint")
    plant = Plant(torque_limit=150.0, noise_q=2e-4, noise_dq=2e-3, seed=1)
    ctrl = ComputedTorque(sample_time=1e-3)
    res = simulate(model, ctrl, ref, t_final=2.5 * gait.duration, max_steps=2, plant=plant)
    assert res.status == "max_steps", res.message
    d = res.domains
    strikes = [k for k, e in enumerate(d.exit) if e.startswith("touchdown sw_")]
    assert len(strikes) == 2
    first = strikes[0]
    assert d.exit[first] == "touchdown sw_heel" and d.planned[first]
    assert d.names[d.domain[first + 1]] == "flat"
    assert 1.199 < d.t[first + 1] < 1.2
    # The swing toe was more than 0.1 mm but within 2 mm up at the strike.
    i = int(np.flatnonzero(res.t == d.t[first + 1])[0])  # the pre-impact sample
    toe = res.signals["contact_height"][d.contacts.index("sw_toe"), i]
    assert 1e-4 < toe < 2e-3, toe
    for k in strikes:
        assert d.impulse[1::2, k + 1].min() >= 0.0


def test_a_sampled_law_holds_its_command_across_a_switch_its_command_caused(
    seven_flat,
) -> None:
    """The sliding-mode law as published, sampled at 1 kHz, under the evaluation's plant
    (seed 1), for 0.3 s: its noisy commands rock the flat foot (releases and touchdowns
    of the heel and the toe). A sample's command that releases a contact at once (a
    switch at the step's start) holds until the next sample, across the switch: the
    law is not sampled again at that instant in the released mode. Sampled again, its
    command there drove the released toe back into the ground at t = 0.118 s (two
    commands at one instant) and the toe sank through it (a fall at 0.146 s). Now the
    command changes at most once per sample period (the samples at least Ts - h/2
    apart) and the run completes."""
    from gaitopt.apps.evaluation import as_published, experiment_reference

    model, gait = seven_flat
    ctrl = as_published(1e-3)["smc"]
    plant = Plant(torque_limit=150.0, noise_q=2e-4, noise_dq=2e-3, seed=1)
    res = simulate(model, ctrl, experiment_reference(model, gait), t_final=0.3, plant=plant)
    assert res.status == "completed", res.message
    d = res.domains
    assert len(d.t) >= 3, "the foot did not rock: the test no longer sees the switch"
    assert any(dur == 0.0 for dur in d.duration[:-1])  # a switch at a step's start
    u = res.u
    changes = res.t[np.flatnonzero(np.any(u[:, 1:] != u[:, :-1], axis=0)) + 1]
    assert np.diff(changes).min() >= 0.5 * 1e-3 - 1e-12


def test_a_contact_released_on_the_ground_touches_down_within_the_step(seven_flat) -> None:
    """The sliding-mode law as published under the evaluation's plant (seed 4) rocks the
    flat foot: at t = 0.169 s the toe comes down onto the ground, and the impact leaves
    its normal force a little below zero (it would have to pull), so it is released at
    once. Released with almost no force, it rises a fraction of a nanometre and comes
    back down within 0.3 ms. Its height at the release is the contact's constraint
    drift, just below the ground, so no step starts above the ground: with a touchdown
    guard at height 0, a 1 ms step misses the touchdown, and the toe sank through the
    ground (a fall at 0.188 s). The guard of a contact released on the ground is its
    height at the release: the 1 ms run finds the touchdown where a 0.1 ms run does (to
    1e-6 s), and goes on walking."""
    from gaitopt.apps.evaluation import as_published, experiment_reference

    model, gait = seven_flat
    ctrl = as_published(1e-3)["smc"]
    ref = experiment_reference(model, gait)
    runs = {}
    for h in (1e-3, 1e-4):
        plant = Plant(torque_limit=150.0, noise_q=2e-4, noise_dq=2e-3, seed=4)
        runs[h] = simulate(model, ctrl, ref, t_final=0.25, h=h, plant=plant)
    coarse, fine = runs[1e-3], runs[1e-4]
    assert coarse.status == "completed", coarse.message

    def touchdown_after_instant_release(res):
        d = res.domains
        for k in range(len(d.t) - 1):
            if d.duration[k] == 0.0 and d.exit[k] == "liftoff st_toe":
                assert d.exit[k + 1] == "touchdown st_toe", d.exit[k + 1]
                return d.t[k], d.t[k + 1] + d.duration[k + 1]
        raise AssertionError("no release at an impact's instant: the test no longer sees it")

    t_rel, t_td = touchdown_after_instant_release(coarse)
    t_rel_fine, t_td_fine = touchdown_after_instant_release(fine)
    assert abs(t_rel - t_rel_fine) < 1e-6
    assert 0.0 < t_td - t_rel < 1e-3  # back on the ground within the 1 ms step
    assert abs(t_td - t_td_fine) < 1e-6, (t_td, t_td_fine)
    # The case a guard at height 0 misses: the toe released below the ground (its drift),
    # and above it only between samples of the 1 ms run.
    toe = cycle_for(model, gait.hybrid).watched.index("st_toe")
    hts = coarse.signals["contact_height"][toe]
    at = np.flatnonzero(coarse.t == t_rel)
    assert at.size and hts[at].max() <= 0.0
    inside = (fine.t > t_rel) & (fine.t < t_td)
    assert 0.0 < fine.signals["contact_height"][toe][inside].max() < 1e-9


def test_a_foot_that_comes_down_at_rest_has_impulses_of_rounding_size(seven_flat) -> None:
    """The sliding-mode law as published under the evaluation's plant (seed 2): at
    t = 0.339 s the rocking foot's toe comes down onto the ground at rest (its normal
    speed a fraction of a mm/s) and the impact into the whole sole has normal impulses
    of 1e-5 N s, one of them a little below zero. An impulse that changes the robot's
    momentum by less than its mass times 1 mm/s (the speed below which a contact is at
    rest, `RELEASE_SPEED_TOL`) does not count as a pull: the run walks on (it ended
    there, at the old 1e-6 N s). A strike that would pull -0.6 N s and more still ends
    the run."""
    from gaitopt.apps.evaluation import as_published, experiment_reference
    from gaitopt.sim.simulation import RELEASE_SPEED_TOL, impulse_tol

    model, gait = seven_flat
    tol = impulse_tol(model)
    assert tol == pytest.approx(model.total_mass * RELEASE_SPEED_TOL)
    plant = Plant(torque_limit=150.0, noise_q=2e-4, noise_dq=2e-3, seed=2)
    ctrl = as_published(1e-3)["smc"]
    res = simulate(model, ctrl, experiment_reference(model, gait), t_final=0.4, plant=plant)
    assert res.status == "completed", res.message
    d = res.domains
    toe = cycle_for(model, gait.hybrid).watched.index("st_toe")
    rate = res.signals["contact_height_rate"][toe]
    grazes = []
    for k in range(len(d.t) - 1):
        if d.exit[k] != "touchdown st_toe":
            continue
        t_td = d.t[k + 1]
        n = d.impulse[1::2, k + 1]
        before = np.flatnonzero(res.t >= t_td)[0]  # the sample before the impact
        if n.min() < -1e-6:
            grazes.append((t_td, n.min(), rate[before]))
    assert grazes, "no touchdown with a pulling impulse: the test no longer sees the case"
    for t_td, n_min, v in grazes:
        assert -tol < n_min < 0.0
        assert abs(n_min) < 1e-3  # rounding's size, against a strike's 1 to 5 N s
        assert abs(v) < RELEASE_SPEED_TOL, (t_td, v)  # it came down at rest
