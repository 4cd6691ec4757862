"""The batched rollout runner: the same runs as single simulate calls, to the bit."""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from helpers import process_group

from gaitopt import controllers
from gaitopt.sim.batch import Rollout, RolloutResult, rollouts
from gaitopt.sim.disturbances import JointTorque, ParameterFault, PushForce
from gaitopt.sim.metrics import tracking_metrics
from gaitopt.sim.settings import SimSettings
from gaitopt.sim.simulation import SimResult, simulate

T = 2.5


@pytest.fixture(scope="module")
def setup(five_link_hzd):
    model, gait = five_link_hzd
    pc = controllers.paper_controllers(1e-3)
    return model, gait, pc["computed-torque"], pc["adaptive-smc+rnn"]


def _mix(ct, smc):
    """Nominal, two disturbances (amplitudes and onsets), a 400 N push, a mass
    fault, a max_steps run, for both controllers, and other gains."""
    runs = []
    for c, name in ((ct, "ct"), (smc, "smc")):
        runs += [
            Rollout(c, T, label={"controller": name, "case": "nominal"}),
            Rollout(
                c,
                T,
                disturbances=[JointTorque(start=1.0, amplitude=1.0, decay=0.1)],
                label={"controller": name, "case": "tau 1 @1.0", "amplitude": 1.0},
            ),
            Rollout(
                c,
                T,
                disturbances=[JointTorque(start=1.5, amplitude=3.0, decay=0.1)],
                label={"controller": name, "case": "tau 3 @1.5", "amplitude": 3.0},
            ),
            Rollout(
                c,
                T,
                disturbances=[PushForce(force=(400.0, 0.0), start=1.0, duration=0.1)],
                label={"controller": name, "case": "push 400"},
            ),
            Rollout(
                c,
                T,
                faults=[ParameterFault(scale=1.3, start=1.0)],
                label={"controller": name, "case": "mass"},
            ),
            Rollout(c, T, max_steps=3, label={"controller": name, "case": "max3"}),
        ]
    runs.append(
        Rollout(
            controllers.ComputedTorque(kp=300.0, kd=30.0, sample_time=1e-3),
            T,
            label={"controller": "ct-soft", "case": "nominal"},
        )
    )
    return runs


@pytest.fixture(scope="module")
def mixed(setup):
    model, gait, ct, smc = setup
    runs = _mix(ct, smc)
    # A small window so that runs leave and enter it, on two threads.
    res = rollouts(model, gait, runs, keep=True, batch_size=3, threads=2, parallel="threads")
    singles = [
        simulate(
            model,
            r.controller,
            gait,
            t_final=r.t_final,
            disturbances=r.disturbances,
            faults=r.faults,
            max_steps=r.max_steps,
        )
        for r in runs
    ]
    return runs, res, singles


def _same(a: SimResult, b: SimResult) -> None:
    assert a.status == b.status
    assert a.message == b.message
    for k in ("t", "x", "u", "z", "energy"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert a.signals.keys() == b.signals.keys()
    for k in a.signals:
        np.testing.assert_array_equal(a.signals[k], b.signals[k], err_msg=k)
    for k in ("t", "x_minus", "x_plus", "z_plus", "impulse", "step_length", "energy_lost"):
        np.testing.assert_array_equal(a.events[k], b.events[k], err_msg=k)
    assert a.info["rhs_evaluations"] == b.info["rhs_evaluations"]


def _metrics_equal(row: dict, m: dict) -> None:
    for k, v in m.items():
        if isinstance(v, float) and math.isnan(v):
            assert math.isnan(row[k]), k
        else:
            assert row[k] == v, k


def test_every_run_equals_simulate_to_the_bit(setup, mixed) -> None:
    model = setup[0]
    runs, res, singles = mixed
    assert isinstance(res, RolloutResult)
    assert len(res) == len(runs) == len(res.results)
    for r, row, batched, single in zip(runs, res.rows, res.results, singles, strict=True):
        _same(batched, single)
        steps = r.max_steps if r.max_steps is not None else 1
        m = tracking_metrics(single, model, event_time=r.event_time, steps_required=steps)
        _metrics_equal(row, m)
        assert row["status"] == single.status and row["message"] == single.message


def test_the_mix_has_falls_max_steps_and_walks(mixed) -> None:
    _, res, _ = mixed
    by_case = {(r["controller"], r["case"]): r for r in res.rows}
    # A 400 N push at the hip for 0.1 s throws the walker over.
    assert by_case["ct", "push 400"]["status"] == "fell"
    assert by_case["smc", "push 400"]["status"] == "fell"
    assert "fell at t = " in by_case["ct", "push 400"]["message"]
    assert by_case["ct", "max3"]["status"] == "max_steps"
    assert by_case["ct", "max3"]["steps"] == 3
    assert by_case["ct", "nominal"]["status"] == "completed"
    assert by_case["ct", "nominal"]["walked"]
    # The disturbance arrives after a clean start: its error is far above the nominal's.
    assert (
        by_case["ct", "tau 3 @1.5"]["peak_error_post"]
        > 10 * by_case["ct", "nominal"]["peak_error_pre"]
    )
    assert math.isnan(by_case["ct", "nominal"]["rms_error_post"])  # no event


def test_rows_follow_the_order_of_runs(mixed) -> None:
    runs, res, _ = mixed
    assert [dict(r.label) for r in runs] == [
        {k: row[k] for k in r.label} for r, row in zip(runs, res.rows, strict=True)
    ]
    assert res.columns[:3] == ("controller", "case", "amplitude")
    assert res.columns[3:5] == ("status", "message")


def test_runs_are_grouped_by_structure(mixed) -> None:
    _, res, _ = mixed
    assert res.info["parallel"] == "threads"
    # ct nominal, max3 and the softer gains share one structure (the gains are
    # numbers); the two joint-torque runs of a controller share one.
    groups = sorted(res.info["groups"], reverse=True)
    assert groups == [3, 2, 2, 2, 1, 1, 1, 1]
    assert sum(groups) == 13


def test_records_csv_and_dataframe(mixed, tmp_path) -> None:
    runs, res, _ = mixed
    rec = res.records()
    assert rec.shape == (len(runs),)
    assert rec.dtype["walked"] == np.bool_
    assert rec.dtype["steps"] == np.int64
    assert rec.dtype["amplitude"] == np.float64
    assert np.isnan(rec["amplitude"][0]) and rec["amplitude"][1] == 1.0
    assert list(rec["status"]) == [r["status"] for r in res.rows]
    text = res.csv()
    lines = text.splitlines()
    assert lines[0].split(",")[:4] == ["controller", "case", "amplitude", "status"]
    assert len(lines) == len(runs) + 1
    path = res.save_csv(tmp_path / "rollouts.csv")
    assert path.read_text() == text
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="to_dataframe: needs pandas"):
            res.to_dataframe()
    else:
        df = res.to_dataframe()
        assert list(df.columns) == list(res.columns)


def same_row(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a
    )


def test_processes_threads_and_serial_give_the_same_rows(setup) -> None:
    model, gait, ct, _ = setup
    runs = [
        Rollout(
            ct,
            2.0,
            disturbances=[JointTorque(start=s, amplitude=a, decay=0.1)],
            label={"amplitude": a, "start": s},
        )
        for a in (0.5, 2.0)
        for s in (0.8, 1.2)
    ]
    a = rollouts(model, gait, runs, threads=1)
    b = rollouts(model, gait, runs, threads=2, parallel="processes", keep=True)
    # Three threads: the pipeline's chunk calls are thread maps over two threads.
    c = rollouts(model, gait, runs, threads=3, parallel="threads", batch_size=4)
    assert a.info["parallel"] == "serial" and b.info["parallel"] == "processes"
    assert c.info["parallel"] == "threads"
    assert a.info["groups"] == [4]
    for ra, rb, rc in zip(a.rows, b.rows, c.rows, strict=True):
        assert same_row(ra, rc)
        assert ra.keys() == rb.keys()
        for k in ra:
            va, vb = ra[k], rb[k]
            assert va == vb or (isinstance(va, float) and math.isnan(va) and math.isnan(vb))
    single = simulate(model, ct, gait, t_final=2.0, disturbances=runs[3].disturbances)
    _same(b.results[3], single)


def test_user_metrics_and_no_samples_kept(setup) -> None:
    model, gait, ct, _ = setup
    runs = [Rollout(ct, 1.0, label={"i": i}) for i in range(2)]
    res = rollouts(model, gait, runs, metrics=lambda r: {"t_end": float(r.t[-1])})
    assert res.results is None
    assert res.columns == ("i", "status", "message", "t_end")
    assert [r["t_end"] for r in res.rows] == [pytest.approx(1.0, abs=2e-3)] * 2


def test_bad_inputs_name_the_field(setup) -> None:
    model, gait, ct, _ = setup
    ok = Rollout(ct, 1.0)
    with pytest.raises(ValueError, match="t_final"):
        Rollout(ct, 0.0)
    with pytest.raises(ValueError, match="t_final"):
        Rollout(ct, -1.0)
    with pytest.raises(ValueError, match="t_final"):
        Rollout(ct, "1.0")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="controller"):
        Rollout("computed-torque")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"disturbances\[0\]"):
        Rollout(ct, 1.0, disturbances=["push"])  # type: ignore[list-item]
    with pytest.raises(TypeError, match="faults"):
        Rollout(ct, 1.0, faults=ParameterFault())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="x0"):
        Rollout(ct, 1.0, x0="0")
    with pytest.raises(ValueError, match="max_steps"):
        Rollout(ct, 1.0, max_steps=0)
    with pytest.raises(TypeError, match="label"):
        Rollout(ct, 1.0, label={"gain": [1, 2]})
    with pytest.raises(ValueError, match="label"):
        Rollout(ct, 1.0, label={"status": "x"})
    with pytest.raises(ValueError, match="runs: give at least one"):
        rollouts(model, gait, [])
    with pytest.raises(TypeError, match=r"runs\[1\]"):
        rollouts(model, gait, [ok, "run"])  # type: ignore[list-item]
    with pytest.raises(TypeError, match="runs: expected a list"):
        rollouts(model, gait, ok)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"settings\.integrator"):
        rollouts(model, gait, [ok], settings=SimSettings(integrator="adaptive"))
    with pytest.raises(TypeError, match="settings"):
        rollouts(model, gait, [ok], settings={"h": 1e-3})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="threads"):
        rollouts(model, gait, [ok], threads=0)
    with pytest.raises(ValueError, match="batch_size"):
        rollouts(model, gait, [ok], batch_size=0)
    with pytest.raises(ValueError, match="parallel"):
        rollouts(model, gait, [ok], parallel="gpu")
    with pytest.raises(TypeError, match="model"):
        rollouts("five_link", gait, [ok])  # type: ignore[arg-type]
    # Runs of another model: a state of the wrong size, a fault on a missing parameter.
    with pytest.raises(ValueError, match=r"runs\[0\]\.x0"):
        rollouts(model, gait, [Rollout(ct, 1.0, x0=np.zeros(4))])
    with pytest.raises(ValueError, match=r"runs\[0\]"):
        rollouts(model, gait, [Rollout(ct, 1.0, faults=[ParameterFault(param="hip.mass")])])
    with pytest.raises(TypeError, match=r"runs\[0\]\.plant"):
        rollouts(model, gait, [Rollout(ct, 1.0, plant=object())])


def test_different_durations_and_a_passive_run(setup) -> None:
    model, gait, ct, _ = setup
    runs = [
        Rollout(ct, 1.0, label={"t": 1.0}),
        Rollout(ct, 1.7, label={"t": 1.7}),
        Rollout(None, 1.0, x0=gait.x_plus, label={"t": 1.0}),
    ]
    res = rollouts(model, gait, runs, keep=True, threads=1, batch_size=2)
    assert res.info["groups"] == [2, 1]
    for r, got in zip(runs, res.results, strict=True):
        _same(got, simulate(model, r.controller, gait, x0=r.x0, t_final=r.t_final))
    assert res.rows[1]["status"] == "completed"
    # The last sample starts the last step of h before t_final.
    assert 1.7 - 1.5e-3 <= res.results[1].t[-1] < 1.7 - 0.5e-3
    # Without a controller there is no tracking error: the default metrics are
    # whether it walked and its steps.
    passive = res.rows[2]
    assert set(passive) == {"t", "status", "message", "walked", "steps"}
    assert passive["status"] in ("completed", "fell", "max_steps", "diverged")


def test_rows_without_kept_samples_equal_simulate(setup, mixed) -> None:
    # Without keep (and with the default metrics) the runs skip the signal
    # delta, which the metrics do not use: the rows are the same.
    model, gait, _, _ = setup
    runs, kept, _ = mixed
    res = rollouts(model, gait, runs, threads=1)
    assert res.results is None
    for a, b in zip(res.rows, kept.rows, strict=True):
        assert a.keys() == b.keys()
        _metrics_equal(a, b)


def test_delta_is_computed_on_the_kept_samples(setup, mixed) -> None:
    # The signal delta, computed in blocks after the run, equals it computed
    # one sample at a time (the last block padded); it has a row per output.
    from gaitopt.sim.closed_loop import closed_loop
    from gaitopt.sim.reference import reference_from_gait
    from gaitopt.sim.simulation import RunLoop

    model, gait, _, smc = setup
    runs = mixed[0]
    single = mixed[2][7]
    assert single.signals["delta"].shape == single.signals["y_true"].shape
    ref = reference_from_gait(model, gait)
    cl = closed_loop(model, smc, ref, runs[7].disturbances)
    loop = RunLoop(cl, SimSettings(), cl.compiled(200), ref.x0, None, T)
    while not loop.done:
        loop.feed(loop.integ.advance(loop.X, loop.t))
    t, X, D = loop.book.arrays()
    whole = loop.ctx.delta(t, X, D)
    np.testing.assert_array_equal(whole, single.signals["delta"])
    for j in (0, 1, 777, t.size - 1):
        one = loop.ctx.delta(t[j : j + 1], X[:, j : j + 1], D[:, j : j + 1])
        np.testing.assert_array_equal(one[:, 0], whole[:, j])


@pytest.mark.skipif(
    not os.path.exists("/proc/self/stat") or "fork" not in multiprocessing.get_all_start_methods(),
    reason="needs /proc and fork",
)
def test_forked_workers_end_with_their_parent(tmp_path) -> None:
    """The runner's forked pool (as ``parallel="processes"`` starts it) does not outlive
    a parent killed by SIGKILL: its workers are gone within seconds, not reparented."""
    ready = tmp_path / "ready"
    code = textwrap.dedent(
        """
        import multiprocessing, os, sys, time
        from gaitopt._util.processes import exit_with_parent
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(2, initializer=exit_with_parent, initargs=(os.getpid(),)) as pool:
            pool.map_async(time.sleep, [60, 60], chunksize=1)
            open(sys.argv[1], "w").write("ready")
            time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(ready)], start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ready.exists()
        assert len(process_group(proc.pid)) >= 3  # the parent and its two workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while process_group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = process_group(proc.pid)
    finally:
        for pid in process_group(proc.pid):
            os.kill(pid, signal.SIGKILL)
    assert left == []
