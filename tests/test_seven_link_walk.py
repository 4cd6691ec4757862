"""seven_link's default flat-foot gait walks in closed loop: the contact decisions.

The stored gait is seven_link's default problem (``tests/data/seven_link_flat_gait.h5``,
see test_seven_link_experiments.py). Two rules of the simulation make it walk:

- an unplanned release (a contact of the flat foot that the plan keeps on the ground)
  happens at zero normal force, not at the plan's least force (a margin of the NLP:
  100 N on seven_link's default gait);
- a sole that strikes tilted, its other contact within 2 mm and coming down, whose
  impact into the touching contact alone would need a pulling ground, strikes as a
  whole sole (the planned strike) when that impact is physical.
"""

from __future__ import annotations

import numpy as np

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
