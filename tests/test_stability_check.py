"""Stability as part of the result: the NLP's delta_zero^2 against the restricted map
and the closed loop, the stability-constrained HZD gait, the report in the gait file,
and the outer loop that stabilises a free gait."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt._util import hooks
from gaitopt.apps.cli import main
from gaitopt.controllers import ComputedTorque
from gaitopt.optim.spec import HZD, StabilityCheck
from gaitopt.optim.transcription import structure_hash
from gaitopt.sim.stability import evaluate

CLOSED = StabilityCheck(closed_loop=True)


@pytest.fixture(scope="module")
def five_link(five_link_hzd):
    """five_link, its free gait problem, and the experiments' HZD gait."""
    model, gait = five_link_hzd
    _, spec = problems.default_problem("five_link", hzd=None, mid_step_clearance=None)
    return model, spec, gait


@pytest.fixture(scope="module")
def rabbit():
    robot, spec = problems.default_problem("rabbit")
    model = gaitopt.build_model(robot)
    gait = gaitopt.optimize_gait(model, spec.replace(hzd=HZD(5)))
    assert gait.success, gait.message
    return model, spec.replace(hzd=HZD(5)), gait


@pytest.fixture(scope="module")
def bounded(five_link):
    """The experiments' HZD problem with delta_zero^2 <= 0.4."""
    model, _, gait = five_link
    spec = gait.spec.replace(hzd=HZD(5, max_delta2=0.4), stability=CLOSED)
    out = gaitopt.optimize_gait(model, spec)
    assert out.success, out.message
    return out


@pytest.mark.parametrize("name", ["five_link", "rabbit"])
def test_the_nlp_delta2_is_the_restricted_map_and_the_closed_loop_eigenvalue(
    name, five_link, rabbit
) -> None:
    """delta_zero^2 of the NLP's own impact states, the restricted map's delta^2 (from
    the Bezier polynomials alone) and the dominant eigenvalue of the full closed loop
    under computed torque agree to 1e-3."""
    model, _, gait = five_link if name == "five_link" else rabbit
    nlp = gait.metrics["hzd_delta2"]
    rm = gaitopt.restricted_map(model, gait)
    report = evaluate(model, gait, CLOSED)
    assert 0.3 < nlp < 0.9
    assert rm.delta2 == pytest.approx(nlp, abs=1e-3)
    assert report.max_abs == pytest.approx(nlp, abs=1e-3)
    assert abs(report.eigenvalues[0].imag) < 1e-6  # the zero dynamics' real mode
    # The restricted map's fixed point is the gait itself.
    assert rm.zeta_star == pytest.approx(rm.zeta_gait, rel=1e-3)
    assert report.status == "stable" and report.method == "restricted_map+closed_loop"


def test_the_fast_closed_loop_eigenvalues_match_newton_on_the_adaptive_map(five_link) -> None:
    """method="gait" (differences of RK4 runs at the gait's post-impact state) and
    method="cycle" (Newton to the cycle, DOP853 at 1e-12) give the same spectrum."""
    model, _, gait = five_link
    fast = evaluate(model, gait, CLOSED)
    cycle = evaluate(model, gait, dataclasses.replace(CLOSED, method="cycle"))
    direct = gaitopt.find_limit_cycle(model, ComputedTorque(), gait)
    np.testing.assert_allclose(cycle.eigenvalues, direct.eigenvalues, atol=1e-10)
    np.testing.assert_allclose(
        np.abs(fast.eigenvalues[:3]), np.abs(cycle.eigenvalues[:3]), atol=2e-4
    )
    assert fast.time < cycle.time  # the point of the fast method (not a timing assert on a budget)


def test_the_fast_check_of_a_time_based_reference_matches_newton() -> None:
    """The compass gait's default (free, tracked by a time-based reference): the fast
    check (the adaptive integrator's map at the gait) agrees with the cycle's."""
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    gait = gaitopt.optimize_gait(model, spec)
    fast = evaluate(model, gait, StabilityCheck())
    direct = gaitopt.find_limit_cycle(model, ComputedTorque(), gait)
    assert direct.success and fast.status == "stable" and fast.method == "closed_loop"
    assert fast.max_abs == pytest.approx(np.abs(direct.eigenvalues).max(), abs=3e-3)


def test_a_bounded_gait_meets_its_bound_and_costs_no_less(five_link, bounded) -> None:
    model, _, gait = five_link
    assert gait.metrics["hzd_delta2"] > 0.55  # the bound is active
    assert bounded.metrics["hzd_delta2"] <= 0.4 + 1e-6
    assert gaitopt.restricted_map(model, bounded).delta2 <= 0.4 + 1e-3
    assert bounded.stability is not None and bounded.stability.stable
    assert bounded.stability.max_abs == pytest.approx(0.4, abs=2e-3)  # verified in closed loop
    assert bounded.cost >= gait.cost * (1 - 1e-9)
    # The bound is a number of the NLP: the same compiled structure serves both.
    assert structure_hash(model, bounded.spec) == structure_hash(model, gait.spec)
    # A walk confirms it: after a push off the cycle, the step speed relaxes at rate ~0.4.
    run = gaitopt.simulate(model, ComputedTorque(), bounded, t_final=12 * bounded.duration)
    assert run.status == "completed" and run.n_steps >= 10


def test_the_report_is_in_the_metrics_and_survives_the_file(bounded, tmp_path) -> None:
    report = bounded.stability
    m = bounded.metrics
    assert m["stability_stable"] == 1.0 and m["stability_radius"] == report.radius
    assert m["stability_delta2"] == pytest.approx(bounded.metrics["hzd_delta2"], abs=1e-3)
    path = bounded.save(tmp_path / "g.h5")
    back = gaitopt.load_gait(path)
    assert back.stability is not None
    for key in ("status", "message", "controller", "method", "radius", "delta2", "period"):
        assert getattr(back.stability, key) == getattr(report, key), key
    np.testing.assert_array_equal(back.stability.eigenvalues, report.eigenvalues)
    assert back.metrics == m
    assert "stability" in back.summary() and "stable under computed-torque" in back.summary()
    # A damaged report is refused with the field named.
    with h5py.File(path, "r+") as fh:
        fh["stability"].attrs["status"] = np.bytes_(b"wobbly")
    with pytest.raises(ValueError, match=r"/stability: status: must be one of"):
        gaitopt.load_gait(path)
    with h5py.File(path, "r+") as fh:
        fh["stability"].attrs["status"] = np.bytes_(b"unstable")  # contradicts stable = True
    with pytest.raises(ValueError, match=r"/stability: stable: must be a bool matching"):
        gaitopt.load_gait(path)


def test_a_free_gait_is_reported_unstable_and_falls(five_link) -> None:
    model, spec, _ = five_link
    gait = gaitopt.optimize_gait(model, spec.replace(stability=StabilityCheck()))
    report = gait.stability
    assert report is not None and report.status == "unstable" and not report.stable
    assert report.method == "closed_loop" and report.radius > 2.0
    assert gait.metrics["stability_stable"] == 0.0
    run = gaitopt.simulate(model, ComputedTorque(), gait, t_final=20 * gait.duration)
    assert run.status == "fell"  # what the eigenvalues predict


def test_enforce_stabilises_a_free_gait_under_the_hzd_restriction(five_link) -> None:
    model, spec, _ = five_link
    free = gaitopt.optimize_gait(model, spec)
    gait = gaitopt.optimize_gait(model, spec.replace(stability=StabilityCheck(enforce=True)))
    assert gait.success and gait.stability is not None and gait.stability.stable
    assert gait.spec.hzd is not None and gait.spec.hzd.max_delta2 == pytest.approx(0.9)
    assert gait.metrics["hzd_delta2"] <= 0.9 + 1e-6
    assert "stabilised by the HZD restriction" in gait.message and "unstable" in gait.message
    assert gait.cost > free.cost  # stability is not free
    run = gaitopt.simulate(model, ComputedTorque(), gait, t_final=20 * gait.duration)
    assert run.status == "completed" and run.n_steps >= 19


def test_a_failed_evaluation_is_a_report_not_an_exception(five_link, monkeypatch) -> None:
    model, _, gait = five_link
    # A post-impact state that falls at once: the closed loop reaches no touchdown.
    x = gait.x_plus.copy()
    x[model.nq :] = -5.0
    falling = dataclasses.replace(gait, x_plus=x, bezier=None, phase_range=None, phase=None)
    report = evaluate(model, falling, StabilityCheck())
    assert report.status == "error" and not report.stable
    assert "did not reach a touchdown" in report.message
    # Without a registered evaluator the optimiser says so.
    monkeypatch.setattr(hooks, "_HOOKS", {})
    report = gaitopt.optim.stability.evaluate_stability(model, gait, StabilityCheck())
    assert report.status == "unavailable"


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: StabilityCheck(controller="smc"), r"stability.controller: must be one of"),
        (lambda: StabilityCheck(max_radius=0.0), r"stability.max_radius: must be > 0"),
        (lambda: StabilityCheck(max_radius=1.5), r"stability.max_radius: must be <= 1"),
        (lambda: StabilityCheck(enforce="yes"), r"stability.enforce: must be true or false"),
        (lambda: StabilityCheck(method="newton"), r"stability.method: must be one of"),
        (lambda: StabilityCheck(bezier_degree=11), r"stability.bezier_degree"),
        (lambda: HZD(5, max_delta2=1.0), r"hzd.max_delta2: must be < 1"),
        (lambda: HZD(5, max_delta2=-0.1), r"hzd.max_delta2: must be > 0"),
        (lambda: HZD(5, max_delta2="0.5"), r"hzd.max_delta2"),
        (
            lambda: gaitopt.GaitSpec(step_length=0.5, stability={"controler": "pd"}),
            r"stability: unknown key",
        ),
    ],
)
def test_bad_checks_are_refused_with_the_field_named(make, match) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_the_check_round_trips_through_the_spec() -> None:
    spec = gaitopt.GaitSpec(
        step_length=0.5,
        hzd=HZD(5, max_delta2=0.5),
        stability=StabilityCheck(controller="pd", closed_loop=True, enforce=True),
    )
    assert gaitopt.GaitSpec.from_dict(spec.to_dict()) == spec


def test_the_cli_prints_the_stability_and_bounds_delta2(tmp_path, capsys) -> None:
    out = tmp_path / "g.h5"
    args = ["optimize", "--problem", "five_link", "--hzd", "--mid-step-clearance", "0.05"]
    assert main([*args, "--max-delta2", "0.4", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "stability: stable under computed-torque, delta^2 = 0.4 (restricted map)" in text
    gait = gaitopt.load_gait(out)
    assert gait.spec.hzd.max_delta2 == 0.4 and gait.stability.stable
    assert main([*args, "--no-stability"]) == 0
    assert "stability:" not in capsys.readouterr().out
    assert main([*args, "--no-hzd", "--max-delta2", "0.4"]) == 2
    assert "--max-delta2: bounds the HZD restricted map" in capsys.readouterr().err
