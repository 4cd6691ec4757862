"""Continuation along sweeps (gaitopt.optim.continuation): the secant predictor, the
choice of start per point, and sweeps whose warm starts take no more iterations than
cold starts and find the cold starts' optima."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.optim import continuation as cont
from gaitopt.optim.continuation import Continuation, extrapolate, sweep
from gaitopt.optim.warmstart import PLAN

SPEEDS = [round(float(v), 6) for v in np.linspace(0.15, 1.05, 10)]


def test_secant_of_linear_data_is_exact() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=7), rng.normal(size=7)
    y = lambda p: a + b * p  # noqa: E731
    for p in (0.55, 0.7, 0.1, 0.35):  # beyond the last point, two spacings on, behind, between
        np.testing.assert_allclose(extrapolate(0.25, y(0.25), 0.4, y(0.4), p), y(p), rtol=1e-12)
    # A vector parameter on the line through the two points: exact too.
    p1, p2 = np.array([0.2, 0.5]), np.array([0.3, 0.5])
    np.testing.assert_allclose(extrapolate(p1, y(0.2), p2, y(0.3), [0.4, 0.5]), y(0.4), rtol=1e-12)
    # Off the line, beyond MAX_RATIO spacings, or through one point: no prediction.
    assert extrapolate(p1, y(0.2), p2, y(0.3), [0.4, 0.6]) is None
    assert extrapolate(0.2, y(0.2), 0.3, y(0.3), 0.3 + 0.1 * (cont.MAX_RATIO + 0.01)) is None
    assert extrapolate(0.3, y(0.2), 0.3, y(0.3), 0.4) is None


@pytest.fixture(scope="module")
def five_link_free():
    robot, spec = problems.default_problem("five_link", hzd=None, mid_step_clearance=None)
    model = gaitopt.build_model(robot)
    spec = spec.replace(step_length=None, duration=None, speed=0.5, duration_bounds=(0.25, 1.2))
    return model, spec


def _sweeps(model, specs):
    """The sweep by continuation, and cold."""
    return sweep(model, specs), [gaitopt.optimize_gait(model, sp) for sp in specs]


def _same_optima(new, cold) -> int:
    """Points where both found the same local optimum (durations within 1 ms), whose
    costs must agree to 1e-6; their number."""
    same = 0
    for gn, gc in zip(new, cold, strict=True):
        if abs(gn.duration - gc.duration) < 1e-3:
            assert gn.cost == pytest.approx(gc.cost, rel=1e-6)
            same += 1
    return same


def test_continuation_rule_on_solver_states(five_link_free) -> None:
    """The start chosen per point: cold first, the neighbour with one point, the secant
    of the solver states (exact for states linear in the parameter) with two, the
    neighbour when the secant would extrapolate too far, cold after repeated failures."""
    model, spec = five_link_free
    g = gaitopt.optimize_gait(model, spec.replace(speed=0.4))
    assert g.success, g.message
    st = g.solver_state
    n = {k: np.asarray(st[k]).size for k in ("w", "lam_x", "lam_g")}
    slope = {k: np.linspace(-1.0, 1.0, n[k]) for k in n}

    def at(p: float) -> gaitopt.Gait:
        state = {k: np.asarray(st[k]) + p * slope[k] for k in n}
        return dataclasses.replace(g, solver_state={**state, "structure": st["structure"]})

    chain = Continuation()
    first = chain.start(0.2)
    assert first.guess is None and first.kind == "cold" and "no solved point" in first.note
    chain.seed(at(0.2), 0.2)
    one = chain.start(0.3)
    assert one.kind == "neighbour"
    np.testing.assert_array_equal(one.guess.solver_state["w"], at(0.2).solver_state["w"])
    assert one.guess.solver_state[PLAN]["budget"] == cont.RACE_BUDGET
    chain.seed(at(0.3), 0.3)
    two = chain.start(0.45)
    assert two.kind == "secant" and two.note == ""
    assert two.guess.solver_state[PLAN]["how"] == "secant predictor from 2 points (0.2 and 0.3)"
    for k in n:
        np.testing.assert_allclose(two.guess.solver_state[k], at(0.45).solver_state[k], rtol=1e-12)
    # Its fallback: the neighbour at 0.3.
    then = two.guess.solver_state[PLAN]["then"]
    np.testing.assert_array_equal(then.solver_state["w"], at(0.3).solver_state["w"])
    far = chain.start(0.3 + 0.1 * (cont.MAX_RATIO + 1))
    assert far.kind == "neighbour"
    # A damaged (not finite) state among the two predicts nothing: the neighbour.
    bad = Continuation()
    broken = at(0.2)
    broken.solver_state["w"][3] = np.nan
    bad.seed(broken, 0.2)
    bad.seed(at(0.3), 0.3)
    assert bad.start(0.4).kind == "neighbour"
    # Warm starts that fail (the cold sequence ran) twice in a row: the next starts cold.
    for p in (0.4, 0.5):
        chain.start(p)
        failed = dataclasses.replace(at(p), solver_state={**at(p).solver_state, "start": "cold"})
        chain.record(failed, p)
    predicted = chain.start(0.6)
    assert predicted.guess is None and predicted.note.startswith("cold: predicted")
    # Then the secant again, through the last two solved points.
    chain.record(at(0.6), 0.6)
    nxt = chain.start(0.7)
    assert nxt.kind == "secant"
    np.testing.assert_allclose(nxt.guess.solver_state["w"], at(0.7).solver_state["w"], rtol=1e-12)


def test_five_link_free_speed_sweep_warm_never_loses(five_link_free) -> None:
    """The 10-gait sweep 0.15 ... 1.05 m/s with step length and duration free: by
    continuation it takes fewer iterations than cold starts, and reaches the cold
    starts' optima (at 1.05 m/s the cold start finds a costlier one)."""
    model, spec = five_link_free
    specs = [spec.replace(speed=v) for v in SPEEDS]
    new, cold = _sweeps(model, specs)
    assert all(g.success for g in new + cold)
    its = {k: sum(g.iterations for g in v) for k, v in (("new", new), ("cold", cold))}
    assert its["new"] <= its["cold"], its
    assert _same_optima(new, cold) >= 9
    # Each gait names its start.
    assert "cold: no solved point before it in the chain" in new[0].message
    assert "(start: the neighbour at 0.15)" in new[1].message
    assert sum("(start: secant predictor from 2 points" in g.message for g in new[2:]) >= 7
    for g, v in zip(new, SPEEDS, strict=True):
        assert g.metrics["speed"] == pytest.approx(v, rel=1e-6)


def test_rabbit_hzd_speed_sweep_warm_never_loses() -> None:
    """RABBIT's HZD gait, 0.55 ... 1.05 m/s (6 gaits, where the neighbour copy's
    primal-dual warm starts stall at 0.65, 0.75 and 1.05 m/s): fewer iterations by
    continuation than cold, the same optima."""
    robot, spec = problems.default_problem("rabbit")
    model = gaitopt.build_model(robot)
    specs = [spec.replace(speed=v) for v in SPEEDS[4:]]
    new, cold = _sweeps(model, specs)
    assert all(g.success for g in new + cold)
    its = {k: sum(g.iterations for g in v) for k, v in (("new", new), ("cold", cold))}
    assert its["new"] <= its["cold"], its
    assert _same_optima(new, cold) == len(specs)
    assert all(g.bezier is not None for g in new)


def test_library_chain_uses_the_continuation(five_link_free, tmp_path) -> None:
    """A library's chain starts its points as sweep() does: the same starts, the same
    iterations and costs."""
    from gaitopt.library import GaitLibrary, generate

    model, spec = five_link_free
    speeds = SPEEDS[:4]
    report = generate(model, spec, {"speed": speeds}, tmp_path / "lib.h5", progress=False)
    assert report.solved == 4
    ref = sweep(model, [spec.replace(speed=v, duration=None) for v in speeds])
    lib = GaitLibrary(tmp_path / "lib.h5")
    stored = [lib.query(speed=v) for v in speeds]
    assert report.iterations == sum(g.iterations for g in ref)
    for gl, gr in zip(stored, ref, strict=True):
        assert gl.cost == pytest.approx(gr.cost, rel=1e-9)
    assert "cold: no solved point" in stored[0].message
    assert "(start: the neighbour at 0.15)" in stored[1].message
    assert "(start: secant predictor from 2 points (0.15 and 0.25))" in stored[2].message
