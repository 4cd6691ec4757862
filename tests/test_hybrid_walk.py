"""Walking a gait of contact domains in closed loop, and its Poincaré analysis.

The gait: seven_link's flat-foot cycle (one domain on the stance heel and toe, the sole
strike, impact and relabelling; the session fixture ``walk_flat_gait``), a Gait with
``hybrid`` and ``domains``. ``simulate(model, controller, gait)`` steps through its
domains (``gait.hybrid``) from its first state, the reference restarting at each
relabelling; the runs reproduce the gait's domain durations, keep the feet's limits
(the centre of pressure inside the sole, positive normal forces, friction), and the
return map at the sole strike has the gait's post-impact state as its fixed point.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from helpers import domain_steps, made_up_heel_toe, sole_limits

from gaitopt.controllers import ComputedTorque, SlidingMode
from gaitopt.sim.poincare import find_limit_cycle
from gaitopt.sim.reference import TimeReference
from gaitopt.sim.simulation import simulate
from gaitopt.sim.stability import poincare_jacobian


def _check_durations(sim: Any, gait: Any, n: int) -> list[tuple[float, float]]:
    """Each complete step's planned domains last as long as the gait's (1e-3 s), the
    unplanned ones (a foot that rolled for an instant) less than 1e-3 s in all; the
    step lasts the cycle's duration. Returns (planned duration error, unplanned time)."""
    d = sim.domains
    steps = domain_steps(sim)
    assert len(steps) >= n
    rows = []
    for visits in steps[:n]:
        planned = [k for k in visits if d.names[d.domain[k]] == "flat"]
        assert len(planned) >= 1
        gd = gait.domains[0]
        err = float(sum(d.duration[k] for k in planned) - gd.duration)
        other = float(sum(d.duration[k] for k in visits if k not in planned))
        assert abs(err) < 1e-3, err
        assert other < 1e-3, other
        assert sum(d.duration[k] for k in visits) == pytest.approx(gait.duration, abs=1e-3)
        rows.append((err, other))
    return rows


def test_a_gait_with_domains_walks_through_them_reproducing_its_durations(walk_flat_gait):
    """Five steps under computed torque (the gait's default reference): the gait's
    hybrid description is used without ``hybrid=`` (the same run as with it), the run
    starts at the gait's first state with the anchor at the origin, every step lasts
    the gait's domain durations to 1e-3 s and advances its step length."""
    model, gait = walk_flat_gait
    assert gait.hybrid is not None and [g.name for g in gait.domains] == ["flat"]
    ctrl = ComputedTorque(kp=100.0, kd=20.0)
    t_final = 5.5 * gait.duration
    sim = simulate(model, ctrl, gait, t_final=t_final)
    assert sim.status == "completed", sim.message
    assert [m["name"] for m in sim.info["hybrid"] if m["planned"]] == ["flat"]
    np.testing.assert_array_equal(sim.x[:, 0], gait.x_plus)
    np.testing.assert_array_equal(sim.domains.anchor[:, 0], [0.0, 0.0])
    assert sim.n_steps == 5
    rows = _check_durations(sim, gait, 5)
    assert max(abs(e) for e, _ in rows) < 1e-4  # measured: 3.3e-5 s (h = 1 ms)
    np.testing.assert_allclose(sim.events["step_length"], gait.metrics["step_length"], atol=1e-3)
    same = simulate(model, ctrl, gait, t_final=t_final, hybrid=gait.hybrid)
    np.testing.assert_array_equal(same.x, sim.x)


@pytest.mark.slow
@pytest.mark.parametrize("law", ["computed_torque", "sliding_mode"])
def test_the_flat_foot_walks_20_steps_within_its_foot_limits(walk_flat_gait, law):
    """Twenty steps with the joint-space outputs (every angle but the stance foot's,
    ``TimeReference(outputs="joint")``), computed torque and the sliding-mode law:
    only planned switches (no foot rolls), each step the gait's durations, the centre
    of pressure inside the sole, both normal forces positive, friction inside its
    cone. (Slow: 5 s each, but over 40 s with a fresh compile cache.)"""
    model, gait = walk_flat_gait
    ctrl = ComputedTorque(kp=100.0, kd=20.0) if law == "computed_torque" else SlidingMode()
    ref = TimeReference(model, gait, outputs="joint")
    sim = simulate(model, ctrl, ref, t_final=20.5 * gait.duration)
    assert sim.status == "completed", sim.message
    assert sim.n_steps == 20
    assert bool(np.all(sim.domains.planned[:-1]))
    rows = _check_durations(sim, gait, 20)
    assert all(other == 0.0 for _, other in rows)
    margin, least, use = sole_limits(model, sim, gait.hybrid.domains[0].friction)
    # Measured: a CoP margin of 4.9 cm, 120 N, a friction use of 0.34 (0.27 of 0.8).
    assert margin > 0.02, margin
    assert least > 50.0, least
    assert use < 0.5, use


def test_poincare_at_the_sole_strike_has_the_gait_as_fixed_point(walk_flat_gait):
    """The return map on the section after the relabelling (the sole strike), in the
    flat domain's free coordinates (the stance foot's angle and rate left out): its
    fixed point under computed torque (soft gains, so that the eigenvalues are not
    all ~0) is the gait's post-impact state to the integrator's accuracy, the
    eigenvalues of the Jacobian restricted to the section (the new swing heel and toe
    on the ground) agree for two finite-difference steps, and it is stable."""
    model, gait = walk_flat_gait
    ctrl = ComputedTorque(kp=9.0, kd=3.0)
    ref = TimeReference(model, gait, outputs="joint")
    lc = find_limit_cycle(model, ctrl, ref, h=2e-4, eps=1e-6, tol=1e-10)
    assert lc.status == "converged", lc.message
    assert lc.info["section_domain"] == "flat"
    assert lc.info["fixed"] == ("stance_foot", "dstance_foot")
    assert lc.info["ground"] == ("sw_heel", "sw_toe")
    assert lc.jacobian.shape == (12, 12)
    # The section's fixed coordinates: the gait's foot angle, at rest.
    assert lc.state[0] == gait.x_plus[0] and lc.state[7] == 0.0
    np.testing.assert_allclose(lc.state, gait.x_plus, atol=1e-3)  # measured 6.3e-4
    assert lc.period == pytest.approx(gait.duration, abs=1e-4)
    assert lc.eigenvalues.size == 10  # 12 free coordinates, 2 on the strike surface
    again = find_limit_cycle(model, ctrl, ref, lc.state, h=2e-4, eps=1e-4, tol=1e-10)
    assert again.iterations == 1  # already the fixed point
    np.testing.assert_allclose(again.eigenvalues, lc.eigenvalues, atol=1e-3)
    assert 0.05 < np.abs(lc.eigenvalues).max() < 1.0 and lc.stable


def test_the_stability_check_of_a_gait_with_domains_is_the_sections_map(walk_flat_gait):
    """``poincare_jacobian`` (the optimiser's stability check) on a gait of several
    domains: Newton steps from the gait's post-impact state (already the closed loop's
    fixed point to 1.1e-11: the steps end on the reference's knots) reach the closed
    loop's fixed point to 1e-12, and its eigenvalues are ``find_limit_cycle``'s there
    (the gait's default reference, RK4 at 1 ms)."""
    model, gait = walk_flat_gait
    ctrl = ComputedTorque(kp=9.0, kd=3.0)
    eig, J, residual, period, steps = poincare_jacobian(model, ctrl, gait, newton=3, tol=1e-12)
    assert J.shape == (12, 12) and eig.size == 10
    assert residual < 1e-12 and steps >= 1
    assert period == pytest.approx(gait.duration, abs=1e-3)
    lc = find_limit_cycle(model, ctrl, gait, tol=1e-12)
    assert lc.status == "converged", lc.message
    np.testing.assert_allclose(eig, lc.eigenvalues, atol=1e-6)
    assert 0.05 < np.abs(eig).max() < 1.0
    with pytest.raises(ValueError, match="integrator: a gait of several domains"):
        poincare_jacobian(model, ctrl, gait, integrator="adaptive")


def test_the_time_reference_of_a_heel_toe_gait_replays_its_step_from_the_heel_strike():
    """A heel-toe cycle (flat, toe, heel: made-up numbers, no solve) as a reference:
    the step starts where the relabelling enters (the heel domain, its first state the
    reference's), the knots are the domains' own mesh knots in the step's order
    (heel, flat, toe), and each interval's cubic runs from its domain's state at its
    start to its domain's state at its end, the state before a reset at a domain's
    last knot (not the next domain's after it)."""
    from gaitopt.optim.cycle import CycleResult, cycle_gait
    from gaitopt.sim.simulation import _step_start

    model, spec, segments = made_up_heel_toe(2)
    res = CycleResult(
        "max_iterations", False, "made up", 1.0, 1, {}, spec, tuple(segments), 0.4, 0.9, 0.5
    )
    gait = cycle_gait(model, res)
    ref = TimeReference(model, gait, outputs="joint")  # every angle in the table
    assert _step_start(gait) == _step_start(ref) == "heel"
    heel, flat, toe = segments[2], segments[0], segments[1]
    np.testing.assert_allclose(ref.x0, np.r_[heel.q[:, 0], heel.dq[:, 0]], atol=1e-12)
    knots = np.r_[np.arange(3) * 0.05, 0.1 + np.arange(1, 5) * 0.075, 0.4 + np.arange(1, 4) / 6]
    np.testing.assert_allclose(ref.data["knots"], knots, atol=1e-15)
    nq, table = model.nq, ref.data["table"]
    h = np.diff(knots)
    a, b, c, d = (table[i * nq : (i + 1) * nq] for i in range(4))
    end = a + b * h + c * h**2 + d * h**3  # the cubic at each interval's end
    rate = b + 2 * c * h + 3 * d * h**2
    k = 0
    for seg in (heel, flat, toe):  # Hermite-Simpson: the knots are every other point
        for j in range(seg.intervals):
            np.testing.assert_allclose(a[:, k], seg.q[:, 2 * j], atol=1e-12)
            np.testing.assert_allclose(b[:, k], seg.dq[:, 2 * j], atol=1e-12)
            np.testing.assert_allclose(end[:, k], seg.q[:, 2 * j + 2], atol=1e-12)
            np.testing.assert_allclose(rate[:, k], seg.dq[:, 2 * j + 2], atol=1e-12)
            k += 1
    assert k == table.shape[1] == 9
