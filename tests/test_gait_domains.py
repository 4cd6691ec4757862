"""Gaits of several contact domains as :class:`gaitopt.Gait` results.

``optimize_gait`` dispatches a cycle of domains to the cycle solver and returns a Gait
with ``hybrid`` and ``domains`` (each domain's name, contacts, start, duration, control
times and contact wrench): checked on seven_link's flat-foot cycle (conftest's session
fixture, solved once) against the model's own physics (Newton's law for the centre of
mass, the domain's force bounds, the centre of pressure inside the sole), on a
two-step cycle of the compass gait (two pinned point-foot domains: the junction's time
twice, sampling, the model's contact force), through the gait file (an exact round
trip, old point-foot files unchanged, hostile files refused) and the exports.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from helpers import flat_compass_gait, made_up_heel_toe, seven_link_heel_toe, two_point_foot_steps

import gaitopt
from gaitopt.optim.cycle import CYCLE_NAN_METRICS, cycle_gait

OLD = Path(__file__).resolve().parent / "data" / "pre_refactor" / "compass_gait.h5"


def _arr(x: Any) -> np.ndarray:
    return np.asarray(x, float).ravel()


@pytest.fixture(scope="module")
def flat(flat_foot_cycle: Any) -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec, gaitopt.Gait]:
    model, spec, res = flat_foot_cycle
    return model, spec, cycle_gait(model, res)


@pytest.fixture(scope="module")
def flat_file(flat: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cycle") / "flat.h5"
    flat[2].save(path)
    return path


def _two_steps() -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec]:
    """Two point-foot steps of the compass gait as one cycle, meshes of 8 and 6."""
    robot, spec = flat_compass_gait(intervals=8)
    return gaitopt.build_model(robot), two_point_foot_steps(spec, (8, 6), robot)


@pytest.fixture(scope="module")
def two_steps() -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec, gaitopt.Gait]:
    model, spec = _two_steps()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAITOPT_NLP_COMPILE", "no")  # one solve: the virtual machine
        gait = gaitopt.optimize_gait(model, spec)
    assert gait.success, gait.message
    return model, spec, gait


# --------------------------------------------------------------- the result
def test_flat_foot_gait_through_optimize_gait(flat: Any, monkeypatch: Any) -> None:
    """optimize_gait on the flat-foot cycle returns a Gait of the cycle: warm-started
    from the fixture's gait (same structure) it finds the same optimum in few
    iterations; one domain covering the cycle; the metrics of a cycle."""
    model, spec, gait = flat
    monkeypatch.setenv("GAITOPT_NLP_COMPILE", "no")  # the fixture's solver, not a compile
    again = gaitopt.optimize_gait(model, spec, guess=gait)
    assert isinstance(again, gaitopt.Gait) and again.success, again.message
    assert "warm-started from the guess's solution" in again.message
    assert again.iterations < gait.iterations
    assert again.cost == pytest.approx(gait.cost, rel=1e-6)
    assert again.hybrid == spec.hybrid and [d.name for d in again.domains] == ["flat"]
    assert again.duration == pytest.approx(gait.duration, rel=1e-6)
    m = gait.metrics
    assert m["speed"] == pytest.approx(spec.speed, rel=1e-8)
    assert m["step_length"] / m["duration"] == pytest.approx(m["speed"], rel=1e-12)
    assert m["duration"] == gait.duration
    assert m["peak_torque"] == np.abs(gait.u).max()
    assert 0 < m["cost_of_transport"] < 1
    # The cost is the torque-squared integral per distance: the metric is the cost.
    assert spec.cost == "torque_squared_per_distance"
    assert m["torque_squared_per_distance"] == pytest.approx(gait.cost, rel=1e-8)
    for key in CYCLE_NAN_METRICS:
        assert math.isnan(m[key]), key


def test_flat_foot_domains_partition_the_cycle(flat: Any, monkeypatch: Any) -> None:
    """The domains' durations sum to the gait's; each domain's points are the gait's
    columns from its start to its end, its control times the gait's."""
    model, spec, gait = flat
    monkeypatch.setenv("GAITOPT_NLP_COMPILE", "no")
    assert gait.hybrid is spec.hybrid
    assert sum(d.duration for d in gait.domains) == pytest.approx(gait.duration, rel=1e-12)
    (d,) = gait.domains
    assert (d.name, d.contacts, d.start, d.intervals) == ("flat", ("st_heel", "st_toe"), 0.0, 24)
    assert gait.intervals == 24 and gait.t.size == 49
    assert gait.t[0] == 0.0 and gait.t[-1] == pytest.approx(gait.duration, rel=1e-12)
    np.testing.assert_array_equal(d.t_u, gait.t_u)
    assert d.force.shape == (4, 49)
    # The stability check of a cycle is not evaluated: said, not raised.
    checked = gaitopt.optimize_gait(
        model, spec.replace(stability=gaitopt.StabilityCheck()), guess=gait
    )
    assert checked.success and checked.stability is None
    assert "stability not evaluated" in checked.message


def test_flat_foot_wrench_physics(flat: Any) -> None:
    """At every control point: the wrench's forces sum to the whole robot's Newton
    balance (total mass times the centre of mass's acceleration plus its weight: the
    model's contact force of the pinned stance foot, which the flat foot keeps at
    rest); each normal force at least the domain's least and the tangential force in
    its friction cone; the centre of pressure inside the sole."""
    model, spec, gait = flat
    (d,) = gait.domains
    dom = spec.hybrid.domains[0]
    fns = model.domain(d.contacts).functions
    cols = spec.scheme.control_points(d.intervals)
    Ft, Fn = d.force[0::2], d.force[1::2]
    weight = model.total_mass * model.robot.g
    for k, i in enumerate(cols):
        q, dq, ddq = gait.q[:, i], gait.dq[:, i], gait.ddq[:, i]
        _, normal, tangential = (float(_arr(v)[0]) for v in model.contact_force(q, dq, ddq))
        assert Fn[:, k].sum() == pytest.approx(normal, abs=1e-6 * weight)
        assert Ft[:, k].sum() == pytest.approx(tangential, abs=1e-6 * weight)
        cop, lo, hi = (_arr(v)[0] for v in fns["cop"](q, d.force[:, k]))
        assert lo - 1e-9 <= cop <= hi + 1e-9
        assert hi - lo == pytest.approx(0.266, abs=1e-9)  # the sole, heel to toe
    assert Fn.min() >= dom.min_normal_force - 1e-6
    assert np.all(np.abs(Ft) <= dom.friction * Fn + 1e-6)
    assert gait.metrics["min_normal_force"] == Fn.min()


def test_two_step_cycle_gait(two_steps: Any) -> None:
    """A cycle of two pinned point-foot steps: the junction's time appears twice (the
    end of the first step, then the second's start after the impact), sampling there
    gives the second step's start; each step's force is the model's contact force;
    the durations add up; the last impulse is the model's impact's, in (t, n)."""
    model, spec, gait = two_steps
    a, b = gait.domains
    assert (a.intervals, b.intervals) == (8, 6) and gait.intervals == 14
    assert gait.t.size == 17 + 13 and b.start == pytest.approx(a.duration, rel=1e-15)
    assert a.duration + b.duration == pytest.approx(gait.duration, rel=1e-12)
    assert a.duration != pytest.approx(b.duration, rel=1e-3)
    assert gait.t[16] == gait.t[17] == b.start
    end_a = np.concatenate([gait.q[:, 16], gait.dq[:, 16]])
    imp = model.impact(end_a[: model.nq], end_a[model.nq :])
    x_b = np.concatenate([_arr(imp[0]), _arr(imp[1])])
    np.testing.assert_allclose(gait.x[:, 17], x_b, atol=1e-8)
    np.testing.assert_allclose(gait.state([b.start])[:, 0], gait.x[:, 17], atol=1e-12)
    np.testing.assert_allclose(gait.state([0.0])[:, 0], gait.x[:, 0], atol=1e-12)
    np.testing.assert_allclose(gait.state([gait.duration])[:, 0], gait.x[:, -1], atol=1e-12)
    for d, s in zip(gait.domains, gait.domain_slices()[0]):
        _, Fn, Ft = model.contact_force.map(s.stop - s.start)(
            gait.q[:, s], gait.dq[:, s], gait.ddq[:, s]
        )
        np.testing.assert_allclose(d.force, np.vstack([_arr(Ft), _arr(Fn)]), atol=1e-9)
        assert d.force[1].min() >= spec.min_normal_force - 1e-6
    F = _arr(model.impact(gait.q[:, -1], gait.dq[:, -1])[2])[:2]
    np.testing.assert_allclose(gait.impulse, F, atol=1e-12)  # flat ground: t, n = x, y
    assert gait.metrics["step_length"] == pytest.approx(2 * 0.5, rel=1e-9)
    assert list(gait.to_dataframe()["domain"]) == ["a"] * 17 + ["b"] * 13


# --------------------------------------------------------------- the file
def _same(a: gaitopt.Gait, b: gaitopt.Gait) -> None:
    for key in ("t", "q", "dq", "ddq", "t_u", "u", "x_minus", "x_plus", "impulse"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert (a.status, a.cost, a.duration, a.intervals) == (
        b.status,
        b.cost,
        b.duration,
        b.intervals,
    )
    assert a.hybrid == b.hybrid and a.spec == b.spec
    assert len(a.domains) == len(b.domains)
    for x, y in zip(a.domains, b.domains):
        assert (x.name, x.contacts, x.start, x.duration, x.intervals) == (
            y.name,
            y.contacts,
            y.start,
            y.duration,
            y.intervals,
        )
        np.testing.assert_array_equal(x.t_u, y.t_u)
        np.testing.assert_array_equal(x.force, y.force)
    assert a.metrics.keys() == b.metrics.keys()
    keys = sorted(a.metrics)  # (a file's attributes come back in their own order)
    np.testing.assert_array_equal([a.metrics[k] for k in keys], [b.metrics[k] for k in keys])


def test_cycle_gait_round_trip(flat: Any, flat_file: Path, two_steps: Any, tmp_path: Path) -> None:
    """Saved and loaded, a cycle gait is the same, bit for bit; its summary lists the
    domains; its solver state warm-starts the same structure."""
    model, _, gait = flat
    back = gaitopt.load_gait(flat_file, model)
    _same(gait, back)
    back.save(tmp_path / "again.h5")
    assert gaitopt.load_gait(tmp_path / "again.h5").summary() == back.summary()
    assert "| domain 1: flat" in back.summary()
    assert "contacts st_heel, st_toe; from 0 s for 1.2 s" in back.summary()
    m2, _, g2 = two_steps
    g2.save(tmp_path / "two.h5")
    _same(g2, gaitopt.load_gait(tmp_path / "two.h5", m2))
    assert "domain 2: b" in g2.summary()


def test_old_point_foot_gait_unchanged(tmp_path: Path) -> None:
    """A point-foot gait file of before loads with no cycle and no domains; written
    again it holds neither (no hybrid_json, no /domains) and reads back the same; its
    tables have no domain column."""
    old = gaitopt.load_gait(OLD)
    assert old.hybrid is None and old.domains == ()
    old.save(tmp_path / "again.h5")
    with h5py.File(tmp_path / "again.h5") as fh:
        assert "hybrid_json" not in fh.attrs and "domains" not in fh
    again = gaitopt.load_gait(tmp_path / "again.h5")
    _same(old, again)
    assert again.summary() == old.summary()
    assert "domain" not in old.summary()
    pytest.importorskip("pandas")
    assert "domain" not in old.to_dataframe().columns
    assert list(old.to_dataframe("events").columns[:6]) == [
        "duration",
        "step_length",
        "speed",
        "energy_lost",
        "impulse_x",
        "impulse_y",
    ]


def _edit_json(key: str, change: Any) -> Any:
    def edit(fh: h5py.File) -> None:
        data = json.loads(fh.attrs[key])
        change(data)
        fh.attrs[key] = json.dumps(data)

    return edit


def _bad_contact(data: dict[str, Any]) -> None:
    data["domains"][0]["contacts"] = ["st_heel", "nose"]


def _other_friction(data: dict[str, Any]) -> None:
    data["domains"][0]["friction"] = 0.3


def _replace(where: str, value: Any) -> Any:
    def edit(fh: h5py.File) -> None:
        del fh[where]
        fh[where] = value

    return edit


def _attr(where: str, key: str, value: Any) -> Any:
    def edit(fh: h5py.File) -> None:
        fh[where].attrs[key] = value

    return edit


def _delete(where: str) -> Any:
    def edit(fh: h5py.File) -> None:
        if where in fh.attrs:
            del fh.attrs[where]
        else:
            del fh[where]

    return edit


@pytest.mark.parametrize(
    "edit, message",
    [
        (_replace("domains/0/force", np.zeros((2, 49))), r"/domains/0/force has shape \(2, 49\)"),
        (_replace("domains/0/t_u", np.zeros(48)), r"/domains/0/t_u has shape \(48,\)"),
        (_replace("domains/0/force", np.full((4, 49), np.nan)), "/domains/0/force: nan"),
        (_edit_json("hybrid_json", _bad_contact), "hybrid_json: .*nose"),
        (_edit_json("hybrid_json", _other_friction), "hybrid_json: is not the cycle of spec_json"),
        (_attr("/", "hybrid_json", "[1, 2"), "hybrid_json: not valid JSON"),
        (_delete("domains"), "hybrid_json without /domains"),
        (_delete("hybrid_json"), "/domains without hybrid_json"),
        (_delete("domains/0"), "/domains: must hold groups 0 to 0"),
        (_attr("domains/0", "name", "toe"), "/domains/0: name: 'toe'"),
        (_attr("domains/0", "contacts_json", '["st_toe"]'), "/domains/0: contacts_json"),
        (
            _attr("domains/0", "duration", 1.0),
            r"/domains/0/t_u: must lie in the domain's \[0.0, 1.0\] s",
        ),
        (_attr("domains/0", "duration", -1.0), "/domains/0: duration: must be finite and > 0"),
        (_attr("domains/0", "intervals", 12), "/domains/0: intervals: 12"),
        (_attr("domains/0", "start", 0.1), "/domains/0: start: 0.1 s"),
    ],
)
def test_hostile_cycle_files_refused(
    flat_file: Path, tmp_path: Path, edit: Any, message: str
) -> None:
    """A damaged or edited cycle file: one ValueError naming the file and the element."""
    path = tmp_path / "bad.h5"
    shutil.copy(flat_file, path)
    with h5py.File(path, "r+") as fh:
        edit(fh)
    with pytest.raises(ValueError, match=message) as info:
        gaitopt.load_gait(path)
    assert str(info.value).startswith(str(path)), info.value
    assert "\n" not in str(info.value)


def test_cycle_gait_exports(flat: Any, tmp_path: Path) -> None:
    """A cycle gait exports (csv, json, npz) as version 2 of the layout: a domain column
    in its trajectory and controls, the cycle and its domains in the metadata, the last
    reset's impulse; a point-foot gait's export stays version 1."""
    from gaitopt.export import EXPORT_VERSION, export, export_version, tables

    _, _, gait = flat
    tabs = tables(gait)
    assert list(tabs["trajectory"].column("domain")) == ["flat"] * 49
    assert list(tabs["controls"].column("domain")) == ["flat"] * 49
    ev = tabs["events"]
    total = gait.impulse.reshape(-1, 2).sum(axis=0)
    assert (ev.column("impulse_t")[0], ev.column("impulse_n")[0]) == (total[0], total[1])
    assert total[1] > 0  # the sole strike pushes the foot up
    out = export(gait, "json", tmp_path / "flat.json")
    doc = json.loads(out.read_text())
    assert doc["meta"]["domains"][0]["name"] == "flat"
    assert doc["meta"]["hybrid"] == gait.hybrid.to_dict()
    assert doc["tables"]["trajectory"]["data"]["domain"] == ["flat"] * 49
    export(gait, "csv", tmp_path / "flat.csv")
    header = (tmp_path / "flat.csv").read_text().splitlines()[:2]
    assert header[0].startswith("t,domain,q_") and header[1].split(",")[1] == "flat"
    # The layout's version: 2 for the cycle, in every format; 1 for a point-foot gait.
    assert EXPORT_VERSION == 2 and export_version(gait) == 2
    assert doc["version"] == doc["meta"]["version"] == 2
    assert json.loads((tmp_path / "flat.meta.json").read_text())["version"] == 2
    with np.load(export(gait, "npz", tmp_path / "flat.npz")) as z:
        assert int(z["version"]) == 2
    old = gaitopt.load_gait(OLD)
    assert not old.domains and export_version(old) == 1
    assert json.loads(export(old, "json", tmp_path / "old.json").read_text())["version"] == 1


# ----------------------------------------------------------- heel and toe
@pytest.mark.slow
def test_heel_toe_gait_from_the_generic_guess() -> None:
    """seven_link's heel-toe cycle (flat, toe, heel) through optimize_gait from the
    generic guess: a Gait of three domains whose durations add up to the cycle's, each
    within its bounds, every contact force at least its least and inside its cone.
    (About 30 s in the virtual machine.)"""
    model, spec = seven_link_heel_toe()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAITOPT_NLP_COMPILE", "no")
        gait = gaitopt.optimize_gait(model, spec)
    assert gait.success, gait.message
    assert [d.name for d in gait.domains] == ["flat", "toe", "heel"]
    assert sum(d.duration for d in gait.domains) == pytest.approx(gait.duration, rel=1e-12)
    for d, dom, (lo, hi) in zip(gait.domains, spec.hybrid.domains, spec.domain_durations):
        assert lo - 1e-8 <= d.duration <= hi + 1e-8
        Ft, Fn = d.force[0::2], d.force[1::2]
        assert Fn.min() >= dom.min_normal_force - 1e-6, d.name
        assert np.all(np.abs(Ft) <= dom.friction * Fn + 1e-6), d.name
    assert gait.metrics["speed"] == pytest.approx(0.4, rel=1e-8)


def test_heel_toe_gait_assembled(tmp_path: Path) -> None:
    """A heel-toe cycle's result (three domains of 2, 1 and 1 contacts; a failed solve's
    made-up numbers, no solve) as a Gait: each domain's wrench is its contact domain's
    (4, 2 and 2 rows), the durations add up, the junction times repeat, the last
    impulse is the toe strike's into the heel and toe, and the file round trip is
    exact."""
    from gaitopt.optim.cycle import CycleResult

    model, spec, segments = made_up_heel_toe(1)
    res = CycleResult(
        status="max_iterations",
        success=False,
        message="Maximum_Iterations_Exceeded: made up",
        cost=1.0,
        iterations=2,
        timing={},
        spec=spec,
        segments=tuple(segments),
        step=0.4,
        duration=0.9,
        constraint_violation=0.5,
        solver_state={"w": np.zeros(3)},
    )
    gait = cycle_gait(model, res)
    assert (gait.status, gait.success, gait.intervals) == ("max_iterations", False, 9)
    assert [d.force.shape for d in gait.domains] == [(4, 9), (2, 7), (2, 5)]
    assert [d.start for d in gait.domains] == [0.0, 0.3, 0.8]
    assert sum(d.duration for d in gait.domains) == gait.duration == 0.9
    assert gait.t[8] == gait.t[9] == 0.3 and gait.t[15] == gait.t[16] == 0.8
    for d, seg in zip(gait.domains, segments):
        w = model.domain(seg.contacts).functions["wrench"]
        np.testing.assert_allclose(
            d.force[:, 3], _arr(w(seg.q[:, 3], seg.dq[:, 3], seg.ddq[:, 3], seg.lam[:, 3]))
        )
    imp = model.impact_map(("st_heel",), ("st_heel", "st_toe"))
    np.testing.assert_array_equal(gait.impulse, _arr(imp(gait.q[:, -1], gait.dq[:, -1])[2]))
    assert gait.impulse.shape == (4,)
    assert list(gait.domain_names("controls")) == ["flat"] * 9 + ["toe"] * 7 + ["heel"] * 5
    gait.save(tmp_path / "failed.h5")
    _same(gait, gaitopt.load_gait(tmp_path / "failed.h5", model))
