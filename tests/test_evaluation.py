"""The evaluation protocol: one tuning procedure for every controller, held-out cases,
the shipped tuning, and the comparison's arithmetic."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gaitopt.apps import evaluation as ev
from gaitopt.apps import experiments
from gaitopt.controllers import AdaptiveSlidingMode, SlidingMode


@pytest.fixture(scope="module")
def shipped(five_link_hzd):
    model, gait = five_link_hzd
    tuning = ev.load_tuning(ev.SHIPPED)
    assert ev.tuning_mismatch(tuning, model, gait) == "", "the shipped tuning is stale"
    return tuning


# ------------------------------------------------------------ the protocol
def test_gain_boxes_are_log_coordinates_and_round_trip() -> None:
    g = ev.Gain("kp", 10.0, 1000.0)
    assert g.value(0.0) == pytest.approx(10.0)
    assert g.value(0.5) == pytest.approx(100.0)
    assert g.value(1.0) == pytest.approx(1000.0)
    assert g.value(2.0) == pytest.approx(1000.0)  # clipped to the box
    for x in (0.1, 0.37, 0.9):
        assert g.unit(g.value(x)) == pytest.approx(x)
    with pytest.raises(ValueError, match=r"Gain\(kp\): need low < high"):
        ev.Gain("kp", 5.0, 5.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"budget": 3}, "Protocol.budget"),
        ({"budget": 40.5}, "Protocol.budget"),
        ({"budget": True}, "Protocol.budget"),
        ({"sobol_fraction": 0.0}, "Protocol.sobol_fraction"),
        ({"sample_time": -1e-3}, "Protocol.sample_time"),
        ({"torque_limit": "150"}, "Protocol.torque_limit"),
        ({"steps": 0}, "Protocol.steps"),
    ],
)
def test_protocol_rejects_bad_settings_naming_the_field(kwargs, field) -> None:
    with pytest.raises((ValueError, TypeError), match=field):
        ev.Protocol(**kwargs)


def test_objective_makes_any_fall_cost_more_than_any_walk() -> None:
    obj = ev.Objective()
    walk = {
        "walked": True,
        "steps": 12,
        "rms_error": 0.5,  # a terrible walk: 50 error scales
        "rms_torque": 150.0,
        "chattering": 1e5,
    }
    fall = {"walked": False, "steps": 11}
    assert obj.cost(walk, 12, 150.0) == pytest.approx(50 + 0.1 + 1.0)
    assert obj.cost(fall, 12, 150.0) == pytest.approx(100 + 1 / 12)
    assert obj.cost(fall, 12, 150.0) > obj.cost(walk, 12, 150.0)


def test_as_published_keeps_the_papers_numbers_within_the_sampled_limit() -> None:
    ctrls = ev.as_published(1e-3)
    smc, asmc, rnn = ctrls["smc"], ctrls["adaptive-smc"], ctrls["adaptive-smc+rnn"]
    assert isinstance(smc, SlidingMode) and float(smc.rho) == 1.0 and float(smc.phi) == 0.01
    for c in (asmc, rnn):
        assert isinstance(c, AdaptiveSlidingMode)
        assert float(c.phi) == 0.01 and c.bound0 == 1.0
        assert c.bound_max / float(c.phi) < 2.0 / 1e-3
    assert all(c.sample_time == 1e-3 for c in ctrls.values())


def test_held_out_cases_are_not_training_cases() -> None:
    def key(case):
        sc = case.scenario
        return (
            tuple(repr(d) for d in sc.disturbances),
            tuple(repr(f) for f in sc.faults),
            repr(getattr(sc, "plant", None)),
        )

    train = {key(c) for c in ev.training_cases(2.5)}
    held = ev.held_out_cases(2.5)
    assert len(held) >= 12
    assert not train & {key(c) for c in held}
    groups = {c.group for c in held}
    assert {"disturbance", "fault", "push", "mismatch", "sensing"} <= groups
    # Onsets at other phases of the step, and both signs of the disturbance.
    onsets = {round(c.event_time, 3) for c in held}
    assert len(onsets) >= 3
    amps = {d.amplitude for c in held for d in c.scenario.disturbances if hasattr(d, "decay")}
    assert min(amps) < 0 < max(amps)


def test_tuning_is_deterministic_and_spends_exactly_its_budget(five_link_hzd) -> None:
    model, gait = five_link_hzd
    protocol = ev.Protocol(budget=6, steps=4, event_time=1.0)
    a = ev.tune(model, gait, families=["computed-torque"], protocol=protocol)
    b = ev.tune(model, gait, families=["computed-torque"], protocol=protocol)
    ra, rb = a.results["computed-torque"], b.results["computed-torque"]
    assert ra.evaluations == len(ra.history) == 6
    assert ra.gains == rb.gains and ra.cost == rb.cost
    assert ra.cost == min(c for _, c in ra.history)
    fam = ev.FAMILIES["computed-torque"]
    for gains, _ in ra.history:
        for g in fam.gains:
            assert g.low * (1 - 1e-12) <= gains[g.name] <= g.high * (1 + 1e-12)
    # A different seed draws other gain sets.
    c = ev.tune(
        model,
        gait,
        families=["computed-torque"],
        protocol=protocol.__class__(budget=6, steps=4, event_time=1.0, seed=1),
    )
    assert c.results["computed-torque"].history[0][0] != ra.history[0][0]


# --------------------------------------------------------- the shipped one
def test_every_tuned_controller_walks_its_training_cases(five_link_hzd, shipped) -> None:
    model, gait = five_link_hzd
    p = shipped.protocol
    cases = ev.training_cases(p.event_time)
    items = [(c, case) for c in shipped.controllers().values() for case in cases]
    rows = ev.run_cases(model, gait, items, steps=p.steps, plant=p.plant(held_out=False))
    names = [n for n in shipped.controllers() for _ in cases]
    for name, (_, case), row in zip(names, items, rows):
        status = shipped.results[name].status
        if status == "tuned":
            assert row["walked"], (name, case.name, row["message"])
        else:
            assert status == "no_walking_gains"
    # The re-run reproduces the stored training metrics (the tuning is reusable).
    for name, r in shipped.results.items():
        k = list(shipped.controllers()).index(name)
        for j, stored in enumerate(r.training):
            again = rows[k * len(cases) + j]
            assert again["walked"] == stored["walked"]
            if stored["walked"]:
                assert again["rms_error"] == pytest.approx(stored["rms_error"], rel=1e-6)


def test_tuned_smc_rho_bounds_the_measured_uncertainty(five_link_hzd, shipped) -> None:
    """Eq. 13: the sliding condition needs rho >= ||delta||. The bound is measured on
    the training runs (computed torque) and re-measured here."""
    model, gait = five_link_hzd
    bound = ev.uncertainty_bound(model, gait, shipped.protocol)
    np.testing.assert_allclose(bound, shipped.bound, rtol=1e-6)
    smc = shipped.controllers()["smc"]
    rho = np.broadcast_to(np.asarray(smc.rho, float), bound.shape)
    assert np.all(rho >= bound * (1 - 1e-12))
    # In-layer gains of every sliding-mode controller below the sampled limit 2 / T_s.
    limit = 2.0 / shipped.protocol.sample_time
    assert float(np.max(smc.rho)) / float(smc.phi) < limit
    for name in ("adaptive-smc", "adaptive-smc+rnn"):
        c = shipped.controllers()[name]
        assert c.bound_max / float(c.phi) < limit


def test_tuning_file_round_trips_and_rejects_bad_files(shipped, tmp_path) -> None:
    path = shipped.save(tmp_path / "t.json")
    again = ev.load_tuning(path)
    assert again.bound == shipped.bound
    for name, r in shipped.results.items():
        assert again.results[name].gains == r.gains
    d = json.loads(path.read_text())
    # Truncated, wrong format, wrong types, unknown family, missing gain.
    path.write_text(path.read_text()[:100])
    with pytest.raises(ValueError, match="not JSON"):
        ev.load_tuning(path)
    bad = dict(d, format="x")
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"not a gaitopt\.tuning file"):
        ev.load_tuning(path)
    bad = json.loads(json.dumps(d))
    bad["results"]["smc"]["gains"]["alpha"] = "20"
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"results\.smc\.gains\.alpha: expected a number"):
        ev.load_tuning(path)
    bad = json.loads(json.dumps(d))
    bad["results"]["lqr"] = bad["results"]["smc"]
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="unknown controller family 'lqr'"):
        ev.load_tuning(path)
    bad = json.loads(json.dumps(d))
    del bad["results"]["pd"]["gains"]["kd"]
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"results\.pd\.gains: expected"):
        ev.load_tuning(path)
    bad = json.loads(json.dumps(d))
    del bad["protocol"]
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="malformed tuning file"):
        ev.load_tuning(path)
    with pytest.raises(ValueError, match="sample_time: the gains were tuned at"):
        shipped.controllers(2e-3)


# ------------------------------------------------------ the comparison
def test_comparison_summary_counts_what_the_rows_say() -> None:
    def row(conf, case, ctrl, walked, err):
        return {
            "configuration": conf,
            "case": case,
            "group": "g",
            "controller": ctrl,
            "walked": walked,
            "rms_error_post": err,
            "peak_error_post": 2 * err,
            "recovery_time": 0.1,
            "peak_torque": 10.0,
        }

    rows = [
        row("tuned", "a", "x", True, 0.01),
        row("tuned", "a", "y", True, 0.02),
        row("tuned", "b", "x", False, math.nan),
        row("tuned", "b", "y", True, 0.05),
    ]
    res = experiments.ComparisonResult(rows=rows, settings={})
    summ = {r["controller"]: r for r in res.summary_rows()}
    assert summ["x"]["walked"] == 1 and summ["x"]["wins"] == 1 and summ["x"]["fell_in"] == "b"
    assert summ["y"]["walked"] == 2 and summ["y"]["wins"] == 1
    assert summ["y"]["median_rms_error_post"] == pytest.approx(0.035)
    assert summ["y"]["worst_peak_error_post"] == pytest.approx(0.1)


# ------------------------------------------------------------- robustness
def test_robustness_maps_and_fall_boundaries(five_link_hzd, tmp_path) -> None:
    from PIL import Image

    from gaitopt.apps import robustness as rob
    from gaitopt.controllers import ComputedTorque
    from gaitopt.sim.metrics import tracking_metrics

    model, gait = five_link_hzd
    sweeps = (
        rob.Sweep("disturbance", (1.0, 300.0), (0.0, 0.5)),
        rob.Sweep("push", (20.0, 2000.0), (0.25,)),
        rob.Sweep("fault", (1.2, 8.0), ("stance_thigh.mass",)),
    )
    ctrls = {
        "ct": ComputedTorque(sample_time=1e-3),
        "ct-soft": ComputedTorque(kp=100, kd=20, sample_time=1e-3),
    }
    res = rob.robustness(model, gait, ctrls, sweeps=sweeps, steps=3, event_time=1.0)
    assert len(res.rows) == 2 * (4 + 2 + 2)
    for name in ctrls:
        g = res.grid("disturbance", name)
        assert g.shape == (2, 2)
        # A tiny disturbance is survived, a 2000 N push is not.
        assert g[0].all() and res.grid("push", name)[1, 0] == 0
        # The boundary is the largest amplitude survived with every smaller one.
        for j, b in enumerate(res.boundary("disturbance", name)):
            walked = g[:, j] > 0.5
            k = int(np.argmin(walked)) if not walked.all() else len(walked)
            assert (b == sweeps[0].first[k - 1]) if k else math.isnan(b)
    # A row equals a single simulate call with the same parameters.
    row = next(
        r for r in res.rows if r["sweep"] == "push" and r["controller"] == "ct" and r["i"] == 0
    )
    from gaitopt import Plant, PushForce, simulate

    t0 = 1.0 + 0.25 * float(gait.duration)
    run = simulate(
        model,
        ctrls["ct"],
        gait,
        t_final=row_t_final(gait, 3, 1.0),
        disturbances=[PushForce(point="hip", force=(20.0, 0.0), start=t0, duration=0.1)],
        max_steps=3,
        plant=Plant(torque_limit=150.0),
    )
    m = tracking_metrics(run, model, event_time=t0, steps_required=3)
    for k in ("walked", "steps", "rms_error_post", "peak_torque"):
        assert row[k] == m[k]
    paths = res.save(tmp_path / "rob")
    lines = paths["csv"].read_text().splitlines()
    assert len(lines) == 1 + len(res.rows)
    for kind in ("disturbance", "push", "fault"):
        with Image.open(paths[f"robustness_{kind}"]) as im:
            assert im.format == "PNG"
    assert "Fall boundary, disturbance" in res.table()
    with pytest.raises(ValueError, match=r"Sweep\(fault\)\.second: 'nose.mass'"):
        rob.robustness(model, gait, ctrls, sweeps=(rob.Sweep("fault", (1.5,), ("nose.mass",)),))
    with pytest.raises(ValueError, match=r"Sweep\(push\)\.first: must be increasing"):
        rob.Sweep("push", (50.0, 20.0), (0.0,))
    with pytest.raises(ValueError, match=r"Sweep\(push\)\.second\[0\]"):
        rob.Sweep("push", (50.0,), (1.5,))


def row_t_final(gait, steps, event_time):
    period = float(gait.duration)
    return event_time + period + 3.0 * steps * max(period, 0.1)


def test_experiment_tune_and_robustness_commands(five_link_hzd, tmp_path, capsys) -> None:
    from gaitopt.apps.cli import main

    _, gait = five_link_hzd
    path = gait.save(tmp_path / "gait.h5")
    out = tmp_path / "t.json"
    code = main(
        [
            "experiment",
            "tune",
            "--gait",
            str(path),
            "--controllers",
            "computed-torque",
            "--budget",
            "4",
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "Tuned gains (4 evaluations each" in text
    assert ev.load_tuning(out).results["computed-torque"].evaluations == 4
    code = main(
        [
            "experiment",
            "robustness",
            "--gait",
            str(path),
            "--tuning",
            str(out),
            "--controllers",
            "computed-torque",
            "--size",
            "small",
            "--steps",
            "2",
            "--out",
            str(tmp_path / "rob"),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert "Robustness" in text and (tmp_path / "rob" / "robustness.csv").is_file()
    assert main(["experiment", "robustness", "--controllers", "lqr"]) == 2
    assert "unknown controller 'lqr'" in capsys.readouterr().err
    # A preset without the parts the scenarios name is refused, naming them.
    assert main(["experiment", "tune", "--problem", "compass_gait"]) == 2
    assert "compass_gait lacks stance_thigh.mass" in capsys.readouterr().err


def test_no_pd_gains_in_the_box_walk_the_thigh_fault(five_link_hzd, shipped) -> None:
    """Why the shipped tuning reports PD as ``no_walking_gains``: over a grid of its
    whole box, no PD walks training case B (+30 % stance-thigh mass) within the
    torque limit, while the tuned computed torque does."""
    from gaitopt.controllers import PD

    model, gait = five_link_hzd
    p = shipped.protocol
    case_b = ev.training_cases(p.event_time)[1]
    kps, kds = np.geomspace(10, 3e4, 5), np.geomspace(1, 1000, 5)
    items = [(PD(kp=kp, kd=kd, sample_time=1e-3), case_b) for kp in kps for kd in kds]
    items.append((shipped.controllers()["computed-torque"], case_b))
    rows = ev.run_cases(model, gait, items, steps=p.steps, plant=p.plant(held_out=False))
    assert not any(r["walked"] for r in rows[:-1])
    assert rows[-1]["walked"]
    assert shipped.results["pd"].status == "no_walking_gains"


def test_held_out_comparison_and_ablation(five_link_hzd, shipped, tmp_path) -> None:
    """Both configurations on held-out cases, the ablation, and what the network
    learned: the tables count what the rows say, the files are written."""
    model, gait = five_link_hzd
    cases = [c for c in ev.held_out_cases() if c.name in ("dist x2", "torso +50%")]
    held = experiments.comparison(model, gait, shipped, cases=cases, steps=8)
    assert len(held.rows) == 2 * 2 * 5
    assert {r["configuration"] for r in held.rows} == {"as published", "tuned"}
    for s in held.summary_rows():
        rows = [
            r
            for r in held.rows
            if r["configuration"] == s["configuration"] and r["controller"] == s["controller"]
        ]
        assert s["walked"] == sum(r["walked"] for r in rows) and s["cases"] == 2
    # The as-published SMC (rho = 1, below the measured 39 rad/s^2) cannot hold the
    # doubled disturbance.
    assert not held.row("as published", "dist x2", "smc")["walked"]
    assert "Held-out cases" in held.summary()
    _md, csv = held.save(tmp_path)
    assert len(csv.read_text().splitlines()) == 1 + 20
    abl = experiments.ablation(model, gait, shipped, cases=cases, steps=8)
    assert [r["variant"] for r in abl.rows[:3]] == [
        "network",
        "integrator of s",
        "matched computed torque",
    ]
    n = abl.numbers
    assert n["kp"] == pytest.approx(n["alpha"] * n["layer_gain"])
    assert n["kd"] == pytest.approx(n["alpha"] + n["layer_gain"])
    assert 0 < n["mean_phi_squared"] < 12  # at most one per field
    learned = {r["case"]: r for r in abl.learning if r.get("walked")}
    # The torso fault's uncertainty depends on the state: most of it is learned.
    assert learned["torso +50%"]["explained"] > 0.8
    assert "What the tuned network learned" in abl.learning_table()
