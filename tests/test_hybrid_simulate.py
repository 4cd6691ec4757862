"""simulate(..., hybrid=...): stepping through the contact domains of a hybrid gait.

The point-foot gait is today's loop number for number; on the seven-link robot (feet
with heel and toe contacts, actuated ankles) every domain conserves energy with zero
torque, an impact brings the new contacts to rest without adding kinetic energy, a
release keeps the velocities, an ankle torque that takes the centre of pressure past
the toe or the heel rolls the foot (planned or not), and a contact wrench outside its
friction cone is the status "slipped".

All the seven-link runs share one compiled loop (one hybrid gait's modes, a
JointTorque on the stance ankle: its amplitude and the gait's friction are numbers).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
from helpers import made_up_heel_toe
from scipy.optimize import brentq

import gaitopt
from gaitopt._util.validate import WrongType
from gaitopt.controllers import ComputedTorque
from gaitopt.hybrid import HybridGait
from gaitopt.sim.disturbances import JointTorque, PushForce
from gaitopt.sim.simulation import load_sim, simulate


def _lean(model: gaitopt.BipedModel, foot: float, anchor: str) -> np.ndarray:
    """A posture with the stance foot at angle ``foot`` and the centre of mass above
    ``anchor`` (the whole body leaned by one angle), the swing leg forward."""
    points = model.domain((anchor,)).functions["points"]

    def com_x(a: float) -> float:
        q = np.array([foot, a, a, a, 0.4 + a, 0.1 + a, foot])
        return float(np.asarray(points(q=q)["com"]).ravel()[0])

    a = brentq(com_x, -0.6, 0.6)
    return np.array([foot, a, a, a, 0.4 + a, 0.1 + a, foot])


#: Flat on the ground, upright, the swing leg forward (its foot off the ground).
FLAT = np.array([0.0, 0.0, 0.0, 0.0, 0.4, 0.1, 0.0])


def _run(model, q0, amplitude=0.0, start=None, t_final=0.08, **gait):
    dq0 = np.zeros(model.nq)
    dq0[4] = 0.5  # the swing thigh moving
    return simulate(
        model,
        x0=np.r_[q0, dq0],
        t_final=t_final,
        hybrid=HybridGait.heel_toe(model, **gait),
        start_domain=start,
        disturbances=[JointTorque(amplitude=amplitude, joints=("stance_ankle",))],
    )


def _switch_samples(res, t: float) -> tuple[int, int]:
    """The pre- and post-switch samples at time ``t`` (the switch time appears twice)."""
    k = np.flatnonzero(res.t == t)
    assert k.size == 2, (t, k)
    return int(k[0]), int(k[1])


def _cop(model, contacts, q, force_watched, watched) -> tuple[float, float, float]:
    """The centre of pressure and the support interval of a domain's foot, from the
    recorded wrench of the watched contacts."""
    dom = model.domain(contacts)
    f = np.concatenate(
        [force_watched[2 * watched.index(c) : 2 * watched.index(c) + 2] for c in contacts]
    )
    out = dom.functions["cop"](q=q, force=f)
    return float(out["cop"]), float(out["lower"]), float(out["upper"])


# ------------------------------------------------------------------ point foot
def test_point_foot_gait_reproduces_todays_simulate_number_for_number(five_link_hzd) -> None:
    model, gait = five_link_hzd
    today = simulate(model, ComputedTorque(), gait, t_final=1.3)
    hyb = simulate(model, ComputedTorque(), gait, t_final=1.3, hybrid=HybridGait.point_foot(model))
    assert today.status == hyb.status == "completed"
    assert today.message == hyb.message
    assert today.n_steps == hyb.n_steps == 2
    for key in ("t", "x", "u", "z", "energy"):
        np.testing.assert_array_equal(getattr(hyb, key), getattr(today, key))
    assert list(hyb.signals) == list(today.signals)
    for key, value in today.signals.items():
        np.testing.assert_array_equal(hyb.signals[key], value)
    for key in today.events:
        np.testing.assert_array_equal(hyb.events[key], today.events[key])
    assert hyb.info["loop"] == today.info["loop"]  # the same compiled loop
    # The domain records: one visit per step, each ended by the swing foot's touchdown.
    d = hyb.domains
    assert today.domains is None and d is not None
    assert d.name == ("single_support",) * 3
    assert d.exit == ("touchdown swing_foot",) * 2 + ("",)
    np.testing.assert_array_equal(d.t[1:], today.events.t)
    np.testing.assert_allclose(d.duration[:2], today.events.duration, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.impulse[2:, 1:], today.events.impulse, rtol=0, atol=0)
    # The anchor walks forward by the step lengths (flat ground).
    np.testing.assert_allclose(np.diff(d.anchor[0]), today.events.step_length, atol=1e-12)


# -------------------------------------------------------------------- physics
@pytest.mark.parametrize("start", ["flat", "toe", "heel"])
def test_zero_torque_conserves_energy_within_each_domain(seven, start) -> None:
    q0 = {"flat": FLAT, "toe": _lean(seven, 0.2, "st_toe"), "heel": _lean(seven, -0.2, "st_heel")}
    res = _run(seven, q0[start], start=start, friction=10.0)
    d = res.domains
    assert d.name[0] == start
    end = d.t[1] if d.n > 1 else np.inf
    inside = res.t < end
    assert inside.sum() >= 40, res.message
    E = res.energy[inside]
    # RK4 at h = 1 ms: the energy's spread is rounding and the method's error.
    assert np.ptp(E) < 1e-9 * np.abs(E).max()
    # Not a frozen robot: the kinetic energy changes by orders of magnitude more.
    contacts = {"flat": ("st_heel", "st_toe"), "toe": ("st_toe",), "heel": ("st_heel",)}
    energy = seven.domain(contacts[start]).functions["energy"]
    last = int(inside.sum()) - 1
    ke = [float(energy(q=res.q[:, i], dq=res.dq[:, i])["kinetic"]) for i in (0, last)]
    assert abs(ke[1] - ke[0]) > 1e3 * np.ptp(E)


def test_toe_strike_is_a_plastic_impact_into_the_flat_foot(seven) -> None:
    res = _run(seven, _lean(seven, -0.2, "st_heel"), start="heel", friction=10.0)
    d = res.domains
    assert d.name[:2] == ("heel", "flat")
    assert d.exit[0] == "touchdown st_toe" and d.planned[0]
    i, j = _switch_samples(res, d.t[1])
    np.testing.assert_array_equal(res.q[:, i], res.q[:, j])  # angles continuous
    flat = seven.domain(("st_heel", "st_toe"))
    # The new contacts at rest: every constraint row's velocity is zero after.
    Jc = np.asarray(flat.functions["J_c"](res.q[:, j]))
    np.testing.assert_allclose(Jc @ res.dq[:, j], 0.0, atol=1e-10)
    assert np.abs(Jc @ res.dq[:, i]).max() > 1e-2  # and were not before
    # Kinetic energy lost, not gained.
    heel = seven.domain(("st_heel",))
    ke_minus = float(heel.functions["energy"](q=res.q[:, i], dq=res.dq[:, i])["kinetic"])
    ke_plus = float(flat.functions["energy"](q=res.q[:, j], dq=res.dq[:, j])["kinetic"])
    assert ke_plus < ke_minus
    # The impulse on the toe pushes (normal entry > 0), recorded in the flat visit.
    toe = d.contacts.index("st_toe")
    assert d.impulse[2 * toe + 1, 1] > 0


def test_ankle_torque_rolls_the_foot_onto_the_toe_at_the_edge_and_the_release_keeps_velocity(
    seven,
) -> None:
    res = _run(seven, FLAT, amplitude=60.0)
    d = res.domains
    assert d.name[:2] == ("flat", "toe"), res.message
    assert d.exit[0] == "liftoff st_heel" and d.planned[0]  # the heel-toe cycle plans it
    assert 0.0 < d.t[1] < 0.05
    i, j = _switch_samples(res, d.t[1])
    # The release changes nothing of the state.
    np.testing.assert_array_equal(res.x[:, j], res.x[:, i])
    np.testing.assert_array_equal(d.impulse[:, 1], 0.0)
    # The heel's normal force fell to the domain's minimum: the centre of pressure at
    # the toe's edge of the support, having moved there from inside it.
    heel = d.contacts.index("st_heel")
    assert d.force[2 * heel + 1, 0] == pytest.approx(1.0, abs=1e-6)
    contacts = ("st_heel", "st_toe")
    cop, lo, hi = _cop(seven, contacts, res.q[:, i], d.force[:, 0], d.contacts)
    assert hi - 2e-3 < cop <= hi
    cf = res.signals["contact_force"]
    cop0, _, _ = _cop(seven, contacts, res.q[:, 0], cf[:, 0], d.contacts)
    assert lo < cop0 < hi - 0.02
    # The toe domain's anchor is the toe: the world anchor moved by the foot's length.
    assert d.anchor[0, 1] - d.anchor[0, 0] == pytest.approx(hi - lo, abs=1e-9)
    assert d.n == 2  # the run ends in the toe domain
    anchor = res.signals["anchor"]
    assert np.all(anchor[:, j:] == d.anchor[:, 1:2]) and np.all(anchor[:, : i + 1] == 0.0)


def test_contact_heights_are_those_of_each_samples_own_state(seven) -> None:
    """The signal contact_height at sample k is the heights of the watched contacts in
    the domain of sample k at the state of sample k (not of the next sample), through
    the roll from the flat foot onto the toe."""
    res = _run(seven, FLAT, amplitude=60.0)
    d = res.domains
    assert d.name[:2] == ("flat", "toe"), res.message
    rows = [list(seven.robot.contact_points).index(c) for c in d.contacts]
    modes = res.info["hybrid"]
    domain = res.signals["domain"].astype(int)
    heights = res.signals["contact_height"]
    assert "contact_height_start" not in res.signals
    assert heights.shape == (len(d.contacts), res.t.size)
    for k in range(res.t.size):
        fn = seven.domain(tuple(modes[domain[k]]["contacts"])).functions["heights"]
        want = np.asarray(fn(q=res.q[:, k], dq=res.dq[:, k])["height"]).ravel()[rows]
        np.testing.assert_allclose(heights[:, k], want, rtol=0, atol=1e-12)
    # The swing foot moves: the next sample's heights are not these.
    sw = d.contacts.index("sw_toe")
    assert np.abs(np.diff(heights[sw])).max() > 1e-4


def test_reverse_ankle_torque_rolls_the_foot_onto_the_heel_though_the_cycle_did_not_plan_it(
    seven,
) -> None:
    res = _run(seven, FLAT, amplitude=-60.0)
    d = res.domains
    assert d.name[:2] == ("flat", "heel"), res.message
    assert d.exit[0] == "liftoff st_toe" and not d.planned[0]
    # At once: the torque puts the centre of pressure behind the heel at t = 0.
    assert d.t[1] == 0.0
    cop, lo, _ = _cop(seven, ("st_heel", "st_toe"), FLAT, d.force[:, 0], d.contacts)
    assert cop < lo
    toe = d.contacts.index("st_toe")
    assert d.force[2 * toe + 1, 0] < 0
    assert res.signals["domain"][-1] == d.names.index("heel")
    assert re.search(r"domain visits\s*\|\s*flat x1, heel x1 \(1 unplanned", res.summary())


def test_a_wrench_outside_the_friction_cone_is_the_status_slipped(seven) -> None:
    # The flat foot's wrench at the start, from the domain's own dynamics.
    flat = seven.domain(("st_heel", "st_toe"))
    dq0 = np.zeros(seven.nq)
    dq0[4] = 0.5
    f = np.asarray(flat.functions["dynamics"](FLAT, dq0, np.zeros(seven.nu))[1]).ravel()
    ratio = abs(f[0] + f[2]) / (f[1] + f[3])
    assert 1e-5 < ratio < 0.1
    slips = _run(seven, FLAT, friction=0.5 * ratio, t_final=0.03)
    assert slips.status == "slipped"
    assert "st_heel+st_toe slipped" in slips.message and "t = 0.0000 s" in slips.message
    assert not slips.success
    holds = _run(seven, FLAT, friction=0.8, t_final=0.03)
    assert holds.status == "completed", holds.message
    cf = holds.signals["contact_force"]
    demand = np.abs(cf[0] + cf[2]) / (cf[1] + cf[3])
    assert demand[0] == pytest.approx(ratio, rel=1e-9)
    assert demand.max() <= 0.8


def test_domain_records_are_saved_and_loaded(seven, tmp_path) -> None:
    res = _run(seven, FLAT, amplitude=60.0, t_final=0.03)
    back = load_sim(res.save(tmp_path / "run.h5"))
    assert back.domains is not None
    assert back.domains.name == res.domains.name
    assert back.domains.exit == res.domains.exit
    for key in ("t", "duration", "anchor", "impulse", "force", "planned", "domain"):
        np.testing.assert_array_equal(getattr(back.domains, key), getattr(res.domains, key))


def test_bad_hybrid_arguments_are_refused_with_the_field_named(seven) -> None:
    x0 = np.r_[FLAT, np.zeros(seven.nq)]
    gait = HybridGait.heel_toe(seven)
    # WrongType: the project's ValueError for a wrong type, a TypeError too.
    with pytest.raises(WrongType, match="hybrid: expected a HybridGait") as info:
        simulate(seven, x0=x0, t_final=0.01, hybrid="heel_toe")
    assert isinstance(info.value, ValueError) and isinstance(info.value, TypeError)
    with pytest.raises(ValueError, match=r"start_domain: must be one of .*flat, toe, heel"):
        simulate(seven, x0=x0, t_final=0.01, hybrid=gait, start_domain="toes")
    with pytest.raises(ValueError, match="start_domain: needs a hybrid gait"):
        simulate(seven, x0=x0, t_final=0.01, start_domain="flat")
    with pytest.raises(ValueError, match="integrator: a hybrid gait of several domains"):
        simulate(seven, x0=x0, t_final=0.01, hybrid=gait, integrator="adaptive")
    tilted = x0.copy()
    tilted[0] = 0.1
    with pytest.raises(ValueError, match=r"x0: not in the domain 'flat': st_toe is .* m from"):
        simulate(seven, x0=tilted, t_final=0.01, hybrid=gait)
    rolling = x0.copy()
    rolling[seven.nq] = 0.3  # the stance foot turning
    with pytest.raises(ValueError, match="x0: not at rest in the domain 'flat': st_"):
        simulate(seven, x0=rolling, t_final=0.01, hybrid=gait)
    with pytest.raises(ValueError, match=r"PushForce\.point: unknown point 'head'"):
        simulate(seven, x0=x0, t_final=0.01, hybrid=gait, disturbances=[PushForce(point="head")])


def test_rollouts_refuse_a_gait_of_several_domains_naming_the_option() -> None:
    """The batched runs walk the point foot only: a gait of several domains (or its
    reference) and the hybrid options of a run are refused before any run, naming the
    argument and pointing to simulate (not run as a point foot)."""
    from gaitopt.optim.cycle import CycleResult, cycle_gait
    from gaitopt.sim.batch import Rollout, rollouts
    from gaitopt.sim.reference import TimeReference

    model, spec, segments = made_up_heel_toe(3)
    res = CycleResult(
        "max_iterations", False, "made up", 1.0, 1, {}, spec, tuple(segments), 0.4, 0.9, 0.5
    )
    gait = cycle_gait(model, res)
    runs = [Rollout(ComputedTorque(), t_final=0.01)]
    note = r"not supported by rollouts .* run each with gaitopt.simulate"
    for ref in (gait, TimeReference(model, gait, outputs="joint")):
        with pytest.raises(
            ValueError, match=rf"^reference: a gait of the domains flat, toe, heel: .*{note}"
        ):
            rollouts(model, ref, runs)
    for option in ("hybrid", "cycle"):
        run = Rollout(None, t_final=0.01, **{option: HybridGait.heel_toe(model)})
        with pytest.raises(ValueError, match=rf"^runs\[0\]\.{option}: .*{note}"):
            rollouts(model, None, [run])


def test_a_swing_toe_strike_ends_the_step_relabelled_at_the_struck_toe(seven) -> None:
    # On the stance toe, leaning and moving forward, the swing foot below and ahead:
    # its toe strikes first (the cycle plans a heel strike: the foot lands on the toe).
    a = 0.25
    q0 = np.array([0.25, a, a, a, a - 0.3, a - 0.25, 0.0])
    dq0 = np.r_[0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
    res = simulate(
        seven,
        x0=np.r_[q0, dq0],
        t_final=0.15,
        hybrid=HybridGait.heel_toe(seven, friction=10.0),
        start_domain="toe",
        disturbances=[JointTorque(amplitude=0.0, joints=("stance_ankle",))],
    )
    d, ev = res.domains, res.events
    assert d.name[:3] == ("toe", "toe", "flat"), res.message
    assert d.exit[:2] == ("touchdown sw_toe", "touchdown st_heel")
    assert not d.planned[0] and not d.planned[1]  # the heel strike and heel phase skipped
    assert res.n_steps == 1 and ev.t[0] == d.t[1] and ev.duration[0] == d.t[1]
    i, j = _switch_samples(res, d.t[1])
    np.testing.assert_array_equal(ev.x_minus[:, 0], res.x[:, i])
    np.testing.assert_array_equal(ev.x_plus[:, 0], res.x[:, j])
    # The legs swapped names: the post-impact angles are the pre-impact ones relabelled.
    np.testing.assert_array_equal(res.q[:, j], seven.R @ res.q[:, i])
    # The anchor moved to where the swing toe struck, and the step is that travel.
    toe = seven.domain(("st_toe",))
    struck = np.asarray(toe.functions["points"](q=res.q[:, i])["sw_toe"]).ravel()
    np.testing.assert_allclose(d.anchor[:, 1], d.anchor[:, 0] + struck, atol=1e-12)
    assert abs(struck[1]) < 1e-8  # on the ground
    assert ev.step_length[0] == pytest.approx(struck[0], abs=1e-12)
    # The plastic impact lost kinetic energy: the energy of the run's own records.
    qm, dqm = res.q[:, i], res.dq[:, i]
    ke_minus = float(toe.functions["energy"](q=qm, dq=dqm)["kinetic"])
    ke_plus = float(toe.functions["energy"](q=res.q[:, j], dq=res.dq[:, j])["kinetic"])
    assert ev.energy_lost[0] == pytest.approx(ke_minus - ke_plus, rel=1e-9)
    assert 0 < ev.energy_lost[0] < ke_minus
    # The impulse pushes the struck toe up (named before the relabelling).
    k = d.contacts.index("sw_toe")
    assert d.impulse[2 * k + 1, 1] > 0


# ------------------------------------------------- impacts and ground, checked
#: A state on the stance toe (from a random search: every other contact point at least
#: 3 mm up, the swing heel ahead of the stance toe), the swing heel coming down, whose
#: heel strike would need the ground to
#: pull the heel (a negative normal impulse) and release the stance toe upwards.
PULL_Q = np.array([0.0782, 0.6328, -0.1274, -0.1051, -0.583, -0.1059, -0.064])
PULL_DQ = np.array([1.8271, 1.1249, -0.1126, 0.3221, 0.8118, -1.7972, -1.8028])
#: As PULL_Q, but a heel strike 6.8 N s up on the heel that leaves the released stance
#: toe moving into the ground at 2.3 cm/s.
RELEASE_Q = np.array([0.2957, 0.4152, 0.3333, 0.0356, -0.1187, 0.0205, -0.0606])
RELEASE_DQ = np.array([0.0157, 0.6653, -0.3646, -2.4969, 2.2545, 3.615, -1.2051])
#: On the stance toe, the swing foot flat 1.3 mm above the ground and 28.6 cm behind
#: the stance toe (foot angle 0), both its contacts coming down.
BEHIND_Q = np.array([0.3768, 0.3514, -0.486, -0.2412, -0.0677, 0.0856, 0.0])
BEHIND_DQ = np.array([-2.3151, 0.5663, 0.6713, -1.3489, -1.7526, 0.8555, -0.6641])


def _on_toe(model, q, dq, t_final=0.05):
    return simulate(
        model,
        x0=np.r_[q, dq],
        t_final=t_final,
        hybrid=HybridGait.heel_toe(model, friction=10.0),
        start_domain="toe",
        disturbances=[JointTorque(amplitude=0.0, joints=("stance_ankle",))],
    )


def _height(model, contact: str, q: np.ndarray) -> float:
    out = model.domain(("st_toe",)).functions["heights"](q=q, dq=np.zeros(model.nq))
    return float(np.asarray(out["height"]).ravel()[list(model.robot.contact_points).index(contact)])


def test_an_impact_that_needs_a_pulling_ground_ends_the_run(seven) -> None:
    q = PULL_Q.copy()
    q[6] = brentq(lambda a: _height(seven, "sw_heel", np.r_[q[:6], a]) - 2e-5, -0.5, 0.5)
    res = _on_toe(seven, q, PULL_DQ)
    assert res.status == "fell"
    assert re.fullmatch(
        r"fell at t = 0\.000\d s: the touchdown of sw_heel needs a pulling ground: a normal "
        r"impulse of -0\.8\d+ N s at sw_heel \(a plastic impact's normal impulses are >= 0\)",
        res.message,
    ), res.message
    assert res.domains.exit[0] == "touchdown sw_heel" and res.n_steps == 0
    # The model's impact map at the run's pre-impact sample: the heel is pulled, the
    # released toe leaves the ground.
    i = int(np.flatnonzero(res.t == res.domains.t[1])[0])  # the pre-impact sample, the last
    out = seven.impact_map(("st_toe",), ("sw_heel",)).function(res.q[:, i], res.dq[:, i])
    impulse, v_released = (np.asarray(v, float).ravel() for v in out[2:4])
    assert impulse[1] < -0.5 and v_released[0] > 0


def test_an_impact_that_releases_a_contact_into_the_ground_ends_the_run(seven) -> None:
    q = RELEASE_Q.copy()
    q[6] = brentq(lambda a: _height(seven, "sw_heel", np.r_[q[:6], a]) - 2e-5, -0.5, 0.5)
    res = _on_toe(seven, q, RELEASE_DQ)
    assert res.domains.exit[0] == "touchdown sw_heel", res.message
    assert res.status == "fell"
    m = re.fullmatch(
        r"fell at t = 0\.000\d s: the touchdown of sw_heel leaves the released st_toe moving "
        r"into the ground at (-[\d.e-]+) m/s \(a contact the impact releases must not move "
        r"into the ground\)",
        res.message,
    )
    assert m, res.message
    i = int(np.flatnonzero(res.t == res.domains.t[1])[0])  # the pre-impact sample, the last
    out = seven.impact_map(("st_toe",), ("sw_heel",)).function(res.q[:, i], res.dq[:, i])
    impulse, v_released = (np.asarray(v, float).ravel() for v in out[2:4])
    assert impulse[1] > 1.0  # the struck heel is pushed: only the release is wrong
    assert v_released[0] < -0.01 and float(m.group(1)) == pytest.approx(v_released[0], rel=1e-2)


def _assert_sank(res: Any, contact: str, t: str) -> None:
    """The run fell, at a time matching the pattern ``t``, when ``contact`` went more than
    0.1 mm below the ground without a touchdown; its last domain has no exit."""
    assert res.status == "fell"
    assert re.fullmatch(
        rf"fell at t = {t} s: {contact} is 0\.\d+ mm below the ground without a touchdown "
        r"\(more than 0\.1 mm: it sank through it\)",
        res.message,
    ), res.message
    assert res.domains.exit == ("",)


def test_a_swing_foot_that_reaches_the_ground_behind_the_stance_toe_does_not_sink(seven) -> None:
    """Behind the anchor a swing contact's crossing is a scuff (the released foot of a
    strike), not a touchdown; but one that goes on into the ground ends the run as a
    fall naming it, once 0.1 mm below (it sank 36 mm unnoticed before)."""
    toe = seven.domain(("st_toe",))
    heel_x = float(np.asarray(toe.functions["points"](q=BEHIND_Q)["sw_heel"]).ravel()[0])
    assert heel_x < -0.25  # 28.6 cm behind the anchor, the stance toe
    for c in ("sw_heel", "sw_toe"):
        assert 1e-3 < _height(seven, c, BEHIND_Q) < 2e-3
    res = _on_toe(seven, BEHIND_Q, BEHIND_DQ)
    _assert_sank(res, "sw_heel", r"0\.0\d\d\d")
    # The samples it keeps (before the fall) are above the ground.
    k = res.domains.contacts.index("sw_heel")
    assert res.signals["contact_height"][k].min() > 0


@pytest.mark.parametrize("contact", ["sw_toe", "sw_heel"])
def test_a_contact_that_sinks_without_touching_down_ends_the_run(seven, contact) -> None:
    """A swing contact that starts at the ground (0.5 um below: x0 is accepted within
    0.1 mm), moving down, never crosses it from above: past 0.1 mm below it is a fall."""
    q = BEHIND_Q.copy()
    lo, hi = (0.0, 1.0) if contact == "sw_toe" else (-1.0, 0.0)
    q[6] = brentq(lambda a: _height(seven, contact, np.r_[q[:6], a]) + 5e-7, lo, hi)
    other = "sw_heel" if contact == "sw_toe" else "sw_toe"
    assert _height(seven, other, q) > 1e-3
    res = _on_toe(seven, q, BEHIND_DQ)
    _assert_sank(res, contact, r"0\.00\d\d")


def test_an_x0_with_a_contact_below_the_ground_is_refused(seven) -> None:
    q = BEHIND_Q.copy()
    q[6] = brentq(lambda a: _height(seven, "sw_toe", np.r_[q[:6], a]) + 0.0138, 0.0, 1.0)
    with pytest.raises(
        ValueError,
        match=r"^x0: sw_toe is 0\.0138 m below the ground in the domain 'toe' \(a contact "
        r"point off the domain's contacts \['st_toe'\] must be at or above the ground, "
        r"within 0\.0001 m\)$",
    ):
        _on_toe(seven, q, BEHIND_DQ)
