"""seven_link's heel-toe gait walking in closed loop, its Poincaré map and its animation.

The gait: ``problems.module("seven_link").heel_toe_gait()`` solved from the generic
guess (flat, heel lift-off and release, toe, swing heel strike with impact and
relabelling, heel, toe strike with impact), stored in ``tests/data/heel_toe_gait.h5``
(the load checks it against the model); the slow test solves it again and finds the
stored optimum. A step starts after the relabelling: heel, flat, toe.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import domain_steps, sole_limits

import gaitopt
from gaitopt import problems
from gaitopt.controllers import ComputedTorque, SlidingMode
from gaitopt.sim.poincare import find_limit_cycle
from gaitopt.sim.reference import TimeReference
from gaitopt.sim.simulation import simulate
from gaitopt.sim.stability import poincare_jacobian
from gaitopt.viz import animation

DATA = Path(__file__).parent / "data" / "heel_toe_gait.h5"
STEP = ("heel", "flat", "toe")


@pytest.fixture(scope="module")
def heel_toe(seven: gaitopt.BipedModel) -> tuple[gaitopt.BipedModel, gaitopt.Gait]:
    return seven, gaitopt.load_gait(DATA, seven)


@pytest.fixture(scope="module")
def ct_walk(heel_toe: Any) -> Any:
    """Twenty steps under computed torque with the joint-space outputs."""
    model, gait = heel_toe
    ref = TimeReference(model, gait, outputs="joint")
    return simulate(model, ComputedTorque(kp=100.0, kd=20.0), ref, t_final=20.5 * gait.duration)


def _durations(sim: Any, gait: Any, n: int) -> np.ndarray:
    """Per complete step and domain of the step (heel, flat, toe): the planned visits'
    time minus the gait's domain duration, s; asserts that the steps visit no other
    domain (no unplanned roll) and last the cycle's duration to 1e-3 s."""
    d = sim.domains
    want = {g.name: g.duration for g in gait.domains}
    steps = domain_steps(sim)
    assert len(steps) >= n
    rows = []
    for visits in steps[:n]:
        names = [d.names[d.domain[k]] for k in visits]
        assert names == list(STEP), names
        rows.append([d.duration[k] - want[name] for k, name in zip(visits, names)])
        assert sum(d.duration[k] for k in visits) == pytest.approx(gait.duration, abs=1e-3)
    return np.array(rows)


def _single_contact_limits(sim: Any, friction: float) -> tuple[float, float]:
    """Over the samples on the heel or the toe alone: the least normal force on that
    contact (N) and the largest friction use ``|f_t| / (mu f_n)``."""
    d = sim.domains
    cf, dom = sim.signals["contact_force"], sim.signals["domain"]
    least, use = np.inf, 0.0
    for name, contact in (("heel", "st_heel"), ("toe", "st_toe")):
        i = d.contacts.index(contact)
        k = dom == d.names.index(name)
        ft, fn = cf[2 * i, k], cf[2 * i + 1, k]
        least = min(least, float(fn.min()))
        use = max(use, float(np.max(np.abs(ft) / (friction * fn))))
    return least, use


def _check_walk(model: Any, sim: Any, gait: Any) -> None:
    assert sim.status == "completed", sim.message
    assert sim.n_steps == 20
    assert bool(np.all(sim.domains.planned[:-1]))  # no unplanned roll or strike
    err = _durations(sim, gait, 20)
    friction = gait.hybrid.domains[0].friction
    margin, least, use = sole_limits(model, sim, friction)
    least1, use1 = _single_contact_limits(sim, friction)
    print(
        f"\nduration errors (s), max over 20 steps: heel {np.abs(err[:, 0]).max():.1e}, "
        f"flat {np.abs(err[:, 1]).max():.1e}, toe {np.abs(err[:, 2]).max():.1e}; "
        f"CoP margin {margin * 100:.1f} cm, normal force >= {least:.0f} N (flat), "
        f">= {least1:.0f} N (heel, toe), friction use {max(use, use1):.2f}"
    )
    assert np.abs(err).max() < 1e-3
    assert margin > 0.01, margin
    assert least > 0.0 and least1 > 0.0, (least, least1)
    assert use < 1.0 and use1 < 1.0, (use, use1)


def test_the_stored_heel_toe_gait_is_the_problems_optimum(heel_toe) -> None:
    """The stored gait is optimal for ``heel_toe_gait()`` (the same spec), its domains
    within their duration bounds, its torques within the problem's bound."""
    gait = heel_toe[1]
    spec = problems.module("seven_link").heel_toe_gait()
    assert gait.success and gait.spec == spec
    assert [d.name for d in gait.domains] == ["flat", "toe", "heel"]
    for d, (lo, hi) in zip(gait.domains, spec.domain_durations, strict=True):
        assert lo - 1e-8 <= d.duration <= hi + 1e-8
    assert gait.metrics["speed"] == pytest.approx(0.6, rel=1e-8)
    assert gait.metrics["peak_torque"] <= 200.0 + 1e-6
    assert gait.metrics["min_normal_force"] >= 20.0 - 1e-6


def test_the_heel_toe_gait_walks_20_steps_under_computed_torque(heel_toe, ct_walk) -> None:
    """Twenty steps (computed torque, joint-space outputs): only the planned switches,
    every step heel, flat, toe at the gait's durations to 1e-3 s, the centre of
    pressure inside the sole in the flat domain, every normal force positive, friction
    inside its cone."""
    model, gait = heel_toe
    _check_walk(model, ct_walk, gait)


@pytest.mark.slow
def test_the_heel_toe_gait_walks_20_steps_under_the_sliding_mode_law(heel_toe) -> None:
    """As under computed torque, with the sliding-mode law. (Slow: about 10 s.)"""
    model, gait = heel_toe
    ref = TimeReference(model, gait, outputs="joint")
    sim = simulate(model, SlidingMode(), ref, t_final=20.5 * gait.duration)
    _check_walk(model, sim, gait)


def test_the_reference_enters_each_domain_at_its_start(heel_toe) -> None:
    """A time reference of the gait gives each domain's start in the step (heel, flat,
    toe); the run sets its phase there at the toe strike, so that the controller does
    not track the heel domain's pre-impact rates after the strike. Without it (the
    strike a fraction of a millisecond early) the heel lifts at once and the foot rolls
    onto its toe where the gait has it flat."""
    model, gait = heel_toe
    ref = TimeReference(model, gait, outputs="joint")
    dur = {d.name: d.duration for d in gait.domains}
    assert ref.domain_phase("heel") == 0.0
    assert ref.domain_phase("flat") == dur["heel"]
    assert ref.domain_phase("toe") == dur["heel"] + dur["flat"]
    assert ref.domain_phase("sole") is None
    ctrl = ComputedTorque(kp=100.0, kd=20.0)
    t_final = dur["heel"] + 0.05
    with_phase = simulate(model, ctrl, ref, t_final=t_final)
    assert [with_phase.domains.names[i] for i in with_phase.domains.domain] == ["heel", "flat"]
    ref.domain_phase = lambda name: None  # type: ignore[method-assign]
    without = simulate(model, ctrl, ref, t_final=t_final)
    assert not bool(np.all(without.domains.planned[:-1]))
    assert "toe" in [without.domains.names[i] for i in without.domains.domain]


def test_poincare_after_the_heel_strike(heel_toe) -> None:
    """The return map on the section after the heel strike's relabelling (the heel
    domain, all 14 coordinates free, the old stance toe on the ground): one Newton
    step from the gait's step start (``poincare_jacobian``, RK4 at 1 ms) nears the
    closed loop's fixed point, whose period is the gait's, and it is stable. (The
    cheapest check of the map; the slow test below converges it.)"""
    model, gait = heel_toe
    ctrl = ComputedTorque(kp=100.0, kd=20.0)
    eig, J, residual, period, steps = poincare_jacobian(model, ctrl, gait, newton=1, tol=1e-10)
    assert J.shape == (14, 14) and eig.size == 13
    print(f"\nresidual after {steps} Newton step: {residual:.1e}")
    assert residual < 1e-3 and steps == 1  # measured 2.0e-8
    assert period == pytest.approx(gait.duration, abs=2e-3)
    print(f"\n|eigenvalues|: {np.array2string(np.abs(eig), precision=2)}")
    assert np.abs(eig).max() < 0.1  # measured 9.5e-3


def test_one_step_of_the_heel_toe_cycle_agrees_across_step_sizes(heel_toe) -> None:
    """One step of the closed loop at the soft gains (kp 25, kd 10) from the gait's step
    start, RK4 at 1 ms and at 0.25 ms: the same post-impact state (to 1e-6) and strike
    time (to 1e-8 s). The steps end on the reference's knots, where the accelerations
    and torques it asks for jump (a step across one is first order: the two differed
    by 0.1 rad/s), and in the heel domain the reference stays in its intervals past the
    gait's toe strike (not the flat domain's, after the impact)."""
    model, gait = heel_toe
    ref = TimeReference(model, gait, outputs="joint")
    ctrl = ComputedTorque(kp=25.0, kd=10.0)
    runs = [
        simulate(model, ctrl, ref, t_final=2 * gait.duration, max_steps=1, h=h)
        for h in (1e-3, 2.5e-4)
    ]
    for sim in runs:
        assert sim.status == "max_steps", sim.message
        assert [sim.domains.names[i] for i in sim.domains.domain] == [*STEP, "heel"]
    dx = float(np.abs(runs[0].events["x_plus"][:, 0] - runs[1].events["x_plus"][:, 0]).max())
    dt = abs(float(runs[0].events["t"][0] - runs[1].events["t"][0]))
    print(f"\n1 ms - 0.25 ms: post-impact state {dx:.1e}, strike time {dt:.1e} s")
    assert dx < 1e-6 and dt < 1e-8  # measured 1.9e-8 and 2.7e-11 s


def test_the_stance_foot_rate_off_the_gait_is_the_gaits_own(heel_toe) -> None:
    """The closed loop's fixed point is off the gait's step start mostly in the stance
    foot's rate, which no output tracks on the heel and the toe: a property of the gait
    and its reference (its joints' motion, followed exactly, gives the foot that rate),
    not of the loop's gains or a lag. One step from the gait's step start under
    computed torque ends with the stance foot's rate the same amount off (-2.4e-3
    rad/s) however stiff the gains: the same to 1e-5 at kp 400 and kp 1600, while the
    joints' rates are within 5e-4 rad/s of the gait's."""
    model, gait = heel_toe
    ref = TimeReference(model, gait, outputs="joint")
    off = []
    for kp, kd in ((400.0, 40.0), (1600.0, 80.0)):
        sim = simulate(
            model, ComputedTorque(kp=kp, kd=kd), ref, t_final=2 * gait.duration, max_steps=1
        )
        assert sim.status == "max_steps", sim.message
        off.append(sim.events["x_plus"][:, 0] - ref.x0)
    names = model.coordinate_names
    print(
        f"\none step from the gait's start, post-impact state - gait: d{names[0]} "
        f"{off[0][7]:+.3e} (kp 400), {off[1][7]:+.3e} (kp 1600) rad/s; the joints' rates "
        f"within {max(np.abs(o[8:]).max() for o in off):.1e} rad/s, the angles "
        f"{max(np.abs(o[:7]).max() for o in off):.1e} rad"
    )
    assert all(int(np.argmax(np.abs(o))) == 7 for o in off)  # the stance foot's rate
    assert 1e-3 < abs(off[0][7]) < 1e-2  # measured 2.38e-3
    assert abs(off[0][7] - off[1][7]) < 1e-5
    assert max(np.abs(o[8:]).max() for o in off) < 5e-4  # measured 3.7e-4


@pytest.mark.slow
@pytest.mark.parametrize(("kp", "kd"), [(100.0, 20.0), (25.0, 10.0)])
def test_find_limit_cycle_after_the_heel_strike(heel_toe, kp, kd) -> None:
    """find_limit_cycle (RK4 at 0.2 ms) on the heel-toe cycle: the section after the
    relabelling, its fixed point next to the gait's step start (the angles within 2e-4
    rad, the rates within 5e-3 rad/s, the largest in the stance foot's rate, which no
    output tracks on the heel and the toe), its period the gait's, stable; and
    ``poincare_jacobian`` (1 ms) converges to the same cycle from the gait's step start,
    its eigenvalues within 1e-5 of these. (Slow: 10 to 30 s each.)"""
    model, gait = heel_toe
    ctrl = ComputedTorque(kp=kp, kd=kd)
    ref = TimeReference(model, gait, outputs="joint")
    lc = find_limit_cycle(model, ctrl, ref, h=2e-4, eps=1e-6, tol=1e-10)
    assert lc.status == "converged", lc.message
    assert lc.info["section_domain"] == "heel"
    assert lc.info["fixed"] == () and lc.info["ground"] == ("sw_toe",)
    err = lc.state - ref.x0
    eig, _, residual, period, steps = poincare_jacobian(model, ctrl, gait, newton=5, tol=1e-10)
    gap = float(np.abs(np.abs(lc.eigenvalues) - np.abs(eig)).max())
    print(
        f"\nkp {kp:g}, kd {kd:g}: {lc.iterations} Newton iterations, residual "
        f"{lc.residual:.1e}; fixed point - gait: angles {np.abs(err[:7]).max():.1e} rad, "
        f"rates {np.abs(err[7:]).max():.1e} rad/s ({lc.state_names[7 + np.argmax(np.abs(err[7:]))]}"
        f" {err[7 + np.argmax(np.abs(err[7:]))]:+.2e}); period {lc.period:.5f} s (gait "
        f"{gait.duration:.5f} s)\n|eigenvalues|: "
        + np.array2string(np.abs(lc.eigenvalues), precision=2)
        + f"\npoincare_jacobian at 1 ms: {steps} Newton steps, residual {residual:.1e}, "
        f"period {period:.5f} s, largest |eigenvalue| {np.abs(eig).max():.6f} "
        f"(0.2 ms: {np.abs(lc.eigenvalues).max():.6f}; largest difference {gap:.1e})"
    )
    # Measured: 6.4e-5 rad and 2.4e-3 rad/s (kp 100), 9.0e-5 rad and 2.7e-3 rad/s (kp 25).
    assert np.abs(err[:7]).max() < 2e-4 and np.abs(err[7:]).max() < 5e-3
    assert int(np.argmax(np.abs(err))) == 7  # the stance foot's rate
    assert lc.period == pytest.approx(gait.duration, abs=5e-4)
    assert lc.stable
    assert residual < 1e-10 and period == pytest.approx(lc.period, abs=1e-8)
    assert gap < 1e-5  # measured 2.2e-7 (kp 100), 3.4e-7 (kp 25)


def test_the_animation_shows_the_stance_foot_rolling(heel_toe, ct_walk) -> None:
    """The animation of the closed-loop run (its soles drawn where the run's anchors put
    them): in the flat domain the drawn stance heel and toe are on the ground, on the
    toe the heel is up (over 1 cm at the swing heel's strike) and the toe on the
    ground, on the heel the toe is up and the heel on the ground. Read from the
    animation's own polygon artist after drawing each frame."""
    model, sim = heel_toe[0], ct_walk
    fr = animation.frames(sim, model, fps=100.0)
    fig, update = animation._animation_figure(fr, follow=True)
    (poly,) = [p for p in fig.axes[0].patches if p.get_gid() == "sole:stance_foot"]
    idx = np.clip(np.searchsorted(sim.t, fr["t"], side="left"), 0, sim.t.size - 1)
    names = sim.domains.names
    dom = [names[int(i)] for i in sim.signals["domain"][idx]]
    up: dict[str, float] = {"flat": 0.0, "toe": 0.0, "heel": 0.0}
    down: dict[str, float] = {"flat": 0.0, "toe": 0.0, "heel": 0.0}
    for k in range(len(fr["t"])):
        update(k)
        heel_y, toe_y = poly.get_xy()[1:3, 1]  # ankle, heel, toe (then closed)
        name = dom[k]
        if name == "flat":
            down[name] = max(down[name], abs(heel_y), abs(toe_y))
        elif name == "toe":
            up[name] = max(up[name], heel_y)
            down[name] = max(down[name], abs(toe_y))
        elif name == "heel":
            up[name] = max(up[name], toe_y)
            down[name] = max(down[name], abs(heel_y))
    print(f"\nlifted (m): {up}, on the ground within (m): {down}")
    assert set(dom) >= {"flat", "toe", "heel"}
    assert max(down.values()) < 1e-4
    assert up["toe"] > 0.01 and up["heel"] > 0.01


@pytest.mark.slow
def test_the_heel_toe_gait_is_found_from_the_generic_guess(heel_toe) -> None:
    """``optimize_gait`` on ``heel_toe_gait()`` from the generic guess finds the stored
    optimum: the same cost and domain durations. (Slow: 2 to 5 minutes.)"""
    model, stored = heel_toe
    spec = problems.module("seven_link").heel_toe_gait()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAITOPT_NLP_COMPILE", "no")  # one solve: the virtual machine
        gait = gaitopt.optimize_gait(model, spec)
    assert gait.success, gait.message
    assert gait.cost == pytest.approx(stored.cost, rel=1e-5)
    for d, s in zip(gait.domains, stored.domains, strict=True):
        assert d.duration == pytest.approx(s.duration, abs=1e-4), d.name
