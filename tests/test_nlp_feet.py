"""Gaits with feet in one NLP: the flat-foot cycle of the seven-link biped.

One fully actuated domain ``flat`` on the stance heel and toe (anchored at the heel),
ended by the sole strike of the swing heel and toe together, an impact into them and
the relabelling (``HybridGait.flat_foot``), solved once (24 Hermite-Simpson intervals,
0.4 m/s, the step length and the duration free in [0.6, 1.2] s, rates within 3
rad/s, ankles within 0.4 rad) and checked against the model's own contact physics:
the path constraints, the guard and the reset at the domain's end, and a
re-simulation of the constrained dynamics under the optimised torques.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from helpers import seven_link_heel_toe
from scipy.integrate import solve_ivp

import gaitopt
from gaitopt.optim.cycle import CycleResult, optimize_cycle


@pytest.fixture(scope="module")
def flat(flat_foot_cycle: Any) -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec, CycleResult]:
    """The flat-foot cycle (conftest's session fixture: solved once per run)."""
    return flat_foot_cycle


def _arr(x: Any) -> np.ndarray:
    return np.asarray(x, float).ravel()


def test_flat_foot_path_constraints(flat: Any) -> None:
    """At every point: the heel and toe on the ground (the toe's height, held at the
    acceleration level, does not drift), each normal force at least the domain's
    least, inside the friction cone, the centre of pressure inside the sole, the
    swing foot's points above the ground, torques within their limit."""
    model, spec, res = flat
    (seg,) = res.segments
    dom = spec.hybrid.domains[0]
    d = model.domain(seg.contacts).functions
    names = list(model.robot.contact_points)
    for k in range(seg.q.shape[1]):  # Hermite-Simpson: a control at every point
        q, dq, ddq, lam = seg.q[:, k], seg.dq[:, k], seg.ddq[:, k], seg.lam[:, k]
        force = _arr(d["wrench"](q, dq, ddq, lam))
        Ft, Fn = force[0::2], force[1::2]
        assert Fn.min() >= dom.min_normal_force - 1e-6
        assert np.all(np.abs(Ft) <= dom.friction * Fn + 1e-6)
        cop, lo, hi = (_arr(v)[0] for v in d["cop"](q, force))
        assert lo - 1e-9 <= cop <= hi + 1e-9
        assert hi - lo == pytest.approx(0.266, abs=1e-9)  # the sole, heel to toe
        height = _arr(d["heights"](q, dq)[0])
        assert abs(height[names.index("st_toe")]) < 1e-6
        if 0 < k < seg.q.shape[1] - 1:
            for c in ("sw_heel", "sw_toe", "swing_sole"):
                assert height[names.index(c)] >= -1e-7
    limit = np.asarray(spec.torque_limit, float)
    assert np.abs(seg.u).max() <= limit + 1e-6
    # Fully actuated: as many inputs as the domain's degrees of freedom.
    assert model.nu == model.nq - seg.lam.shape[0]


def test_flat_foot_guard_and_reset(flat: Any) -> None:
    """At the end the swing heel and toe are on the ground moving down; the plastic
    impact into them, relabelled, is the domain's first state (periodicity), with
    non-negative normal impulses in the friction cone, the old stance heel and toe
    leaving the ground; the cycle's advance is the new heel's distance ahead."""
    model, spec, res = flat
    (seg,) = res.segments
    names = list(model.robot.contact_points)
    d = model.domain(seg.contacts).functions
    qN, dqN = seg.q[:, -1], seg.dq[:, -1]
    height, rate = (_arr(v) for v in d["heights"](qN, dqN))
    for c in ("sw_heel", "sw_toe"):
        assert abs(height[names.index(c)]) < 1e-8
        assert rate[names.index(c)] <= -spec.min_impact_velocity + 1e-8
    imp = model.impact_map(("st_heel", "st_toe"), ("sw_heel", "sw_toe"))
    q_plus, dq_plus, impulse, v_released, shift = (_arr(v) for v in imp(qN, dqN))
    R = np.asarray(model.R, float)
    np.testing.assert_allclose(R @ q_plus, seg.q[:, 0], atol=1e-8)
    np.testing.assert_allclose(R @ dq_plus, seg.dq[:, 0], atol=1e-8)
    It, In = impulse[0::2], impulse[1::2]
    assert In.min() >= -1e-8
    assert np.all(np.abs(It) <= spec.hybrid.domains[0].friction * In + 1e-8)
    assert v_released.min() >= -1e-8
    assert res.step == pytest.approx(shift[0], abs=1e-8)  # flat ground: t = (1, 0)
    assert res.step / res.duration == pytest.approx(spec.speed, rel=1e-8)


def test_flat_foot_resimulates(flat: Any) -> None:
    """Integrating the domain's constrained dynamics (the model's ``dynamics``, the
    contact force solved for) with the optimised torques, as the scheme interpolates
    them, over each mesh interval from its first knot ends at the next knot, to the
    scheme's accuracy; the heel and toe stay on the ground. (Interval by interval:
    over the whole domain the open-loop dynamics, unstable, amplify any error. The
    largest error, in the stance knee's rate after the sole strike, is 0.76, 0.32,
    0.037 and 0.013 of the states' ranges (at least 1) on 12, 16, 24 and 32
    intervals: the scheme's order.)"""
    model, spec, res = flat
    (seg,) = res.segments
    nq, N, T = model.nq, 24, seg.duration
    h = T / N
    d = model.domain(seg.contacts).functions
    sch = spec.scheme
    X = np.vstack([seg.q, seg.dq])
    F = np.vstack([seg.dq, seg.ddq])
    names = list(model.robot.contact_points)
    scale = np.maximum(np.abs(X).max(axis=1), 1.0)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        _, u = sch.interpolate(np.array([t / T]), X, seg.u, F, N, T)
        ddq = _arr(d["dynamics"](x[:nq], x[nq:], u[:, 0])[0])
        return np.concatenate([x[nq:], ddq])

    errors = []
    for k in range(N):
        x0, x1 = X[:, 2 * k], X[:, 2 * k + 2]
        sol = solve_ivp(rhs, (k * h, (k + 1) * h), x0, method="DOP853", rtol=1e-10, atol=1e-10)
        errors.append(float((np.abs(sol.y[:, -1] - x1) / scale).max()))
        toe = _arr(d["heights"](sol.y[:nq, -1], sol.y[nq:, -1])[0])[names.index("st_toe")]
        assert abs(toe) < 1e-7
    assert max(errors) < 0.05, errors


def _check_cycle(model: gaitopt.BipedModel, spec: gaitopt.GaitSpec, res: CycleResult) -> None:
    """Every domain's path constraints, guard and reset at the solution of a cycle."""
    hybrid = spec.hybrid
    names = list(model.robot.contact_points)
    points = model.robot.contact_points
    targets = hybrid.reset_targets(model.robot)
    R = np.asarray(model.R, float)
    advance = 0.0
    for i, (seg, dom) in enumerate(zip(res.segments, hybrid.domains)):
        d = model.domain(seg.contacts).functions
        held = {points[c].link for c in seg.contacts}
        n = seg.q.shape[1]
        for k in range(n):  # Hermite-Simpson: a control at every point
            q, dq = seg.q[:, k], seg.dq[:, k]
            force = _arr(d["wrench"](q, dq, seg.ddq[:, k], seg.lam[:, k]))
            Ft, Fn = force[0::2], force[1::2]
            assert Fn.min() >= dom.min_normal_force - 1e-6, (dom.name, k)
            assert np.all(np.abs(Ft) <= dom.friction * Fn + 1e-6), (dom.name, k)
            height = _arr(d["heights"](q, dq)[0])
            for c in seg.contacts:
                assert abs(height[names.index(c)]) < 1e-6, (dom.name, c, k)
            for c in names:
                if c not in seg.contacts and points[c].link in held:
                    assert height[names.index(c)] >= -1e-6, (dom.name, c, k)
        qN, dqN = seg.q[:, -1], seg.dq[:, -1]
        guard, reset = hybrid.guards[i], hybrid.resets[i]
        if guard.kind == "touchdown":
            height, rate = (_arr(v) for v in d["heights"](qN, dqN))
            for c in guard.contacts:
                assert abs(height[names.index(c)]) < 1e-8, (dom.name, c)
                assert rate[names.index(c)] <= -spec.min_impact_velocity + 1e-8
        else:
            force = _arr(d["wrench"](qN, dqN, seg.ddq[:, -1], seg.lam[:, -1]))
            j = seg.contacts.index(guard.contacts[0])
            assert force[2 * j + 1] == pytest.approx(dom.min_normal_force, abs=1e-6)
        if reset.kind == "impact":
            imp = model.impact_map(seg.contacts, targets[i])
            q1, dq1, impulse, v_released, shift = (_arr(v) for v in imp(qN, dqN))
            assert impulse[1::2].min() >= -1e-8
            assert v_released.size == 0 or v_released.min() >= -1e-8
        else:
            rel = model.release_map(seg.contacts, targets[i])
            q1, dq1, shift = (_arr(v) for v in rel(qN, dqN))
        if reset.relabel:
            q1, dq1 = R @ q1, R @ dq1
        nxt = res.segments[(i + 1) % len(res.segments)]
        np.testing.assert_allclose(q1, nxt.q[:, 0], atol=1e-8)
        np.testing.assert_allclose(dq1, nxt.dq[:, 0], atol=1e-8)
        advance += shift[0]  # flat ground
    assert res.step == pytest.approx(advance, abs=1e-8)
    assert res.step / res.duration == pytest.approx(spec.speed, rel=1e-8)


def test_flat_foot_cycle_checks(flat: Any) -> None:
    """The generic checks of a cycle (below, for the heel-toe cycle) on the flat foot."""
    _check_cycle(*flat)


@pytest.mark.slow
def test_heel_toe_cycle() -> None:
    """The heel-toe cycle (flat -> heel lift-off, release -> toe -> swing heel strike,
    impact and relabelling -> heel -> toe strike, impact -> flat) in one NLP, 12, 8
    and 6 intervals, each domain with a least duration: every domain's contacts on
    the ground with their forces in their cones, the feet's other points above it,
    each guard at its domain's end (the heel's force at its least at lift-off; the
    strikes on the ground moving down), each reset into the next domain's first
    state, the cycle's advance the anchors' advances. (About 35 s.)"""
    model, spec = seven_link_heel_toe()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAITOPT_NLP_COMPILE", "no")
        res = optimize_cycle(model, spec)
    assert res.success, res.message
    assert [s.name for s in res.segments] == ["flat", "toe", "heel"]
    assert [s.q.shape[1] for s in res.segments] == [25, 17, 13]
    _check_cycle(model, spec, res)
