"""gaitopt.export: gaits, simulations and libraries as CSV, .mat, .npz and JSON, read back
exactly, with the robot's names, the events and the metadata; bad input refused in one
line; ``gaitopt export``."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import controllers
from gaitopt.apps.cli import main
from gaitopt.export import FORMATS, export, matlab_name, outputs, signal_columns, tables
from gaitopt.library import GaitLibrary
from gaitopt.library.store import migrate
from gaitopt.model.robot import RobotSpec

pd = pytest.importorskip("pandas")
sio = pytest.importorskip("scipy.io")

DATA = Path(__file__).parent / "data"
KEY = "speed=0.4,slope=0"
#: The compass gait's names: links (``q`` order) and its one actuated joint.
LINKS = ["stance_leg", "swing_leg"]
JOINT = "hip_joint"


@pytest.fixture(scope="module")
def lib() -> GaitLibrary:
    return GaitLibrary(DATA / "library_v1.h5")


@pytest.fixture(scope="module")
def gait(lib):
    return lib.gait(KEY)


@pytest.fixture(scope="module")
def gait_file(gait, tmp_path_factory) -> Path:
    return gait.save(tmp_path_factory.mktemp("gait") / "gait.h5")


@pytest.fixture(scope="module")
def sim(gait):
    model = gaitopt.build_model(gait.robot)
    run = gaitopt.simulate(model, controllers.ComputedTorque(), reference=gait, t_final=1.5)
    assert run.n_steps >= 1, run.message
    return run


@pytest.fixture(scope="module")
def sim_file(sim, tmp_path_factory) -> Path:
    return sim.save(tmp_path_factory.mktemp("sim") / "run.h5")


def _gait_columns() -> list[str]:
    return ["t"] + [f"{p}_{lk}" for p in ("q", "dq", "ddq") for lk in LINKS] + [f"u_{JOINT}"]


def _gait_matrix(gait) -> np.ndarray:
    assert np.array_equal(gait.t_u, gait.t)  # Hermite-Simpson: the torques on t
    return np.column_stack([gait.t, gait.q.T, gait.dq.T, gait.ddq.T, gait.u.T])


def _event_columns() -> list[str]:
    head = ["t", "duration", "step_length", "speed", "energy_lost", "impulse_x", "impulse_y"]
    states = [f"{p}_{s}_{lk}" for s in ("minus", "plus") for p in ("q", "dq") for lk in LINKS]
    return head + states


def _gait_events(gait) -> np.ndarray:
    m = gait.metrics
    head = [gait.duration, gait.duration, m["step_length"], m["speed"]]
    return np.array([*head, m["impact_energy_loss"], *gait.impulse, *gait.x_minus, *gait.x_plus])


def _sim_events(sim) -> np.ndarray:
    e = sim.events
    head = [e.t, e.duration, e.step_length, e.speed, e.energy_lost]
    return np.column_stack([*head, e.impulse.T, e.x_minus.T, e.x_plus.T])


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


# ------------------------------------------------------------------ gaits
def test_a_gait_as_csv_reads_back_exactly_with_the_robots_names(gait_file, gait) -> None:
    out = export(gait_file, "csv")
    assert out == gait_file.with_suffix(".csv")
    first, controls, events, meta = outputs(out, "csv", "gait")
    assert first == out
    assert [p.name for p in (controls, events, meta)] == [
        "gait.controls.csv",
        "gait.events.csv",
        "gait.meta.json",
    ]
    header, values = _read_csv(out)
    assert header == _gait_columns()
    assert np.array_equal(values, _gait_matrix(gait))  # exact: floats printed as repr
    # numpy reads it too, by name.
    arr = np.genfromtxt(out, delimiter=",", names=True)
    assert list(arr.dtype.names) == header
    assert np.array_equal(arr[f"q_{LINKS[1]}"], gait.q[1])
    header, values = _read_csv(controls)
    assert header == ["t", f"u_{JOINT}"]
    assert np.array_equal(values, np.column_stack([gait.t_u, gait.u.T]))
    header, values = _read_csv(events)
    assert header == _event_columns()
    assert np.array_equal(values[0], _gait_events(gait))
    info = json.loads(meta.read_text())
    assert info["format"] == "gaitopt.export" and info["version"] == 1
    assert info["kind"] == "gait" and info["torques_on_t"] == "stored"
    assert info["status"] == gait.status and info["cost"] == gait.cost
    assert info["robot"]["name"] == "compass_gait"
    assert RobotSpec.from_dict(info["robot"]["description"]) == gait.robot
    assert info["spec"] == json.loads(json.dumps(gait.spec.to_dict()))
    assert info["metrics"]["step_length"] == gait.metrics["step_length"]
    units = info["tables"]["trajectory"]["units"]
    assert units == {
        "t": "s",
        **{f"q_{lk}": "rad" for lk in LINKS},
        **{f"dq_{lk}": "rad/s" for lk in LINKS},
        **{f"ddq_{lk}": "rad/s^2" for lk in LINKS},
        f"u_{JOINT}": "N m",
    }
    assert info["tables"]["events"]["units"]["impulse_y"] == "N s"
    assert info["csv"]["files"] == {
        "trajectory": "gait.csv",
        "controls": "gait.controls.csv",
        "events": "gait.events.csv",
    }
    # NaN in the metadata is null (the stability report of a closed loop has no delta2).
    assert math.isnan(gait.stability.delta2) and info["stability"]["delta2"] is None
    assert info["stability"]["status"] == gait.stability.status == "error"
    assert math.isnan(gait.stability.max_abs) and info["stability"]["max_abs_eigenvalue"] is None


def test_a_gait_as_mat_has_named_fields_a_matrix_and_its_column_names(gait_file, gait) -> None:
    out = export(gait_file, "mat")
    m = sio.loadmat(out, simplify_cells=True)
    tr = m["trajectory"]
    assert list(tr["columns"]) == _gait_columns() == list(tr["data_columns"])
    assert np.array_equal(tr["data"], _gait_matrix(gait))
    for i, name in enumerate(_gait_columns()):
        assert np.array_equal(tr[name], _gait_matrix(gait)[:, i])
    assert list(tr["units"])[:2] == ["s", "rad"]
    ev = m["events"]
    assert list(ev["columns"]) == _event_columns()
    assert np.array_equal(np.atleast_2d(ev["data"])[0], _gait_events(gait))
    assert np.array_equal(m["controls"][f"u_{JOINT}"], gait.u[0])
    meta = m["meta"]
    assert meta["status"] == gait.status and meta["cost"] == gait.cost
    assert meta["robot"]["name"] == "compass_gait"
    assert meta["metrics"]["speed"] == gait.metrics["speed"]
    assert math.isnan(meta["stability"]["delta2"])  # .mat keeps NaN
    doc = json.loads(meta["json"])
    assert doc["kind"] == "gait" and doc["tables"]["trajectory"]["columns"] == _gait_columns()


def test_a_gait_as_npz_reads_without_pickle_and_as_json(gait, tmp_path) -> None:
    with np.load(export(gait, "npz", tmp_path / "g.npz"), allow_pickle=False) as z:
        assert list(z["trajectory/columns"]) == _gait_columns()
        got = np.column_stack([z[f"trajectory/{c}"] for c in z["trajectory/columns"]])
        assert np.array_equal(got, _gait_matrix(gait))
        assert list(z["events/columns"]) == _event_columns()
        got = np.array([z[f"events/{c}"][0] for c in z["events/columns"]])
        assert np.array_equal(got, _gait_events(gait))
        assert str(z["format"]) == "gaitopt.export" and int(z["version"]) == 1
        assert json.loads(str(z["meta_json"]))["message"] == gait.message
    doc = json.loads(export(gait, "json", tmp_path / "g.json").read_text())
    assert doc["format"] == "gaitopt.export" and doc["kind"] == "gait"
    tr = doc["tables"]["trajectory"]
    assert tr["columns"] == _gait_columns()
    got = np.column_stack([tr["data"][c] for c in tr["columns"]])
    assert np.array_equal(got, _gait_matrix(gait))
    assert doc["meta"]["stability"]["delta2"] is None


def test_torques_on_another_grid_are_the_transcriptions_interpolant(gait, tmp_path) -> None:
    """Where the control points are not the state points the torques on t are
    Gait.input(t), said so in the metadata, and the stored ones keep their own table."""
    t_u = gait.t_u.copy()
    t_u[1:-1] += 0.25 * np.diff(gait.t)[1:]  # other times than the state points
    other = dataclasses.replace(gait, t_u=t_u)
    tabs = tables(other)
    assert np.array_equal(tabs["trajectory"].column(f"u_{JOINT}"), other.input(other.t)[0])
    assert np.array_equal(tabs["controls"].column("t"), t_u)
    assert np.array_equal(tabs["controls"].column(f"u_{JOINT}"), other.u[0])
    meta = json.loads(export(other, "json", tmp_path / "o.json").read_text())["meta"]
    assert meta["torques_on_t"] == "interpolated"


def test_an_hzd_gaits_bezier_coefficients_are_in_the_metadata(gait, tmp_path) -> None:
    bezier = np.arange(5.0).reshape(1, 5) / 7.0
    hzd = dataclasses.replace(gait, bezier=bezier, phase_range=(0.1, 0.9), phase="theta")
    meta = json.loads(export(hzd, "json", tmp_path / "h.json").read_text())["meta"]["hzd"]
    assert meta == {
        "phase": "theta",
        "phase_range": [0.1, 0.9],
        "joints": [JOINT],
        "bezier": bezier.tolist(),
    }
    m = sio.loadmat(export(hzd, "mat", tmp_path / "h.mat"), simplify_cells=True)["meta"]["hzd"]
    assert np.array_equal(m["bezier"], bezier[0]) and m["phase"] == "theta"
    assert json.loads(export(gait, "json", tmp_path / "g.json").read_text())["meta"]["hzd"] is None


# ------------------------------------------------------------ simulations
def _sim_matrix(sim) -> np.ndarray:
    return np.column_stack([sim.t, sim.x.T, sim.u.T, sim.energy])


def test_a_simulation_in_every_format_reads_back_with_its_signals(sim_file, sim) -> None:
    head = ["t", *(f"{p}_{lk}" for p in ("q", "dq") for lk in LINKS), f"u_{JOINT}", "energy"]
    signals = {
        f"y_true_{JOINT}": sim.signals["y_true"][0],
        f"tau_d_{JOINT}": sim.signals["tau_d"][0],
        f"signal_y_{JOINT}": sim.signals["signal_y"][0],
        "normal_force": sim.signals["normal_force"],
        "swing_height": sim.signals["swing_height"],
    }
    events = _event_columns()
    out = export(sim_file, "csv")
    header, values = _read_csv(out)
    assert header[: len(head)] == head
    assert np.array_equal(values[:, : len(head)], _sim_matrix(sim))
    for name, v in signals.items():
        assert np.array_equal(values[:, header.index(name)], v)
    header, values = _read_csv(out.with_name("run.events.csv"))
    assert header == events
    assert np.array_equal(values, _sim_events(sim))
    info = json.loads(out.with_name("run.meta.json").read_text())
    assert info["kind"] == "simulation" and info["status"] == sim.status
    assert info["metrics"]["steps"] == sim.n_steps
    assert info["tables"]["samples"]["units"][f"y_true_{JOINT}"] == "rad"
    assert info["tables"]["samples"]["units"]["normal_force"] == "N"

    m = sio.loadmat(export(sim_file, "mat"), simplify_cells=True)
    assert list(m["samples"]["columns"])[: len(head)] == head
    assert np.array_equal(m["samples"]["data"][:, : len(head)], _sim_matrix(sim))
    assert np.array_equal(m["samples"][f"y_true_{JOINT}"], signals[f"y_true_{JOINT}"])
    assert np.array_equal(np.atleast_2d(m["events"]["data"]), _sim_events(sim))

    with np.load(export(sim_file, "npz"), allow_pickle=False) as z:
        assert list(z["samples/columns"])[: len(head)] == head
        for name, v in signals.items():
            assert np.array_equal(z[f"samples/{name}"], v)
        assert np.array_equal(z["events/t"], sim.events.t)

    doc = json.loads(export(sim_file, "json").read_text())
    sa = doc["tables"]["samples"]
    assert np.array_equal(np.column_stack([sa["data"][c] for c in head]), _sim_matrix(sim))
    assert doc["tables"]["events"]["data"]["step_length"] == sim.events.step_length.tolist()


def test_signals_are_named_by_their_rows() -> None:
    links = ["torso", "femur_1", "tibia_1", "femur_2", "tibia_2"]
    joints = ["hip_1", "knee_1", "hip_2", "knee_2"]
    assert signal_columns("y_true", 4, links, joints) == [f"y_true_{j}" for j in joints]
    assert signal_columns("swing_height_start", 1, links, joints) == ["swing_height_start"]
    assert signal_columns("x_meas", 10, links, joints)[4:6] == [
        "x_meas_q_tibia_2",
        "x_meas_dq_torso",
    ]
    assert signal_columns("tau", 5, links, joints)[0] == "tau_torso"
    assert signal_columns("bound", 3, links, joints) == ["bound_1", "bound_2", "bound_3"]
    # With one actuated joint a one-row signal is that joint's, unless one value per sample.
    assert signal_columns("signal_y", 1, links[:2], ["hip"]) == ["signal_y_hip"]
    assert signal_columns("hip_height", 1, links[:2], ["hip"]) == ["hip_height"]


def test_a_simulation_without_its_robot_has_numbered_names(sim) -> None:
    bare = dataclasses.replace(sim, info={})
    cols = tables(bare)["samples"].columns
    assert cols[:6] == ("t", "q_1", "q_2", "dq_1", "dq_2", "u_1")
    assert np.array_equal(tables(bare)["samples"].column("q_2"), sim.q[1])


def test_to_dataframe_is_indexed_by_time_with_the_named_columns(gait, sim) -> None:
    df = gait.to_dataframe()
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), gait.t)
    assert list(df.columns) == _gait_columns()[1:]
    assert np.array_equal(df.to_numpy(), _gait_matrix(gait)[:, 1:])
    assert df.attrs["units"][f"u_{JOINT}"] == "N m"
    ev = gait.to_dataframe("events")
    assert np.array_equal(ev.index.to_numpy(), [gait.duration])
    df = sim.to_dataframe()
    assert np.array_equal(df.index.to_numpy(), sim.t)
    assert np.array_equal(df[[f"q_{lk}" for lk in LINKS]].to_numpy(), sim.q.T)
    assert np.array_equal(df[f"u_{JOINT}"].to_numpy(), sim.u[0])
    with pytest.raises(ValueError, match=r"table: must be one of samples, events"):
        sim.to_dataframe("trajectory")


def test_to_dataframe_without_pandas_says_how_to_install_it(gait, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r'pip install "gaitopt\[pandas\]"'):
        gait.to_dataframe()


# -------------------------------------------------------------- libraries
def test_a_library_summary_with_stability_equals_lib_summary(lib, tmp_path) -> None:
    src = tmp_path / "lib.h5"
    shutil.copy(DATA / "library_v1.h5", src)
    out = export(src, "csv")
    assert out == tmp_path / "lib.csv"
    want = lib.summary()
    assert {"stable", "max_abs_eigenvalue"} <= set(want.columns)
    got = pd.read_csv(out, index_col="key")
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    assert got.loc["speed=0.3,slope=-0.02", "max_abs_eigenvalue"] == pytest.approx(32.068, 1e-4)
    info = json.loads((tmp_path / "lib.meta.json").read_text())
    assert info["kind"] == "library" and info["stability_controller"] == "computed-torque"
    assert info["solved"] == 5 and info["points"] == 6
    assert info["tables"]["summary"]["units"]["speed"] == "m/s"


def test_a_library_in_mat_npz_and_json_holds_each_solved_gait(lib, tmp_path) -> None:
    folder = migrate(DATA / "library_v1.h5", tmp_path / "lib")  # a version-2 folder
    summary = lib.summary(as_pandas=False)
    solved = [str(k) for k, s in zip(summary["key"], summary["entry_status"]) if s == "solved"]
    assert len(solved) == 5
    gait = lib.gait(KEY)

    out = export(folder, "mat")
    assert out == tmp_path / "lib.mat"
    m = sio.loadmat(out, simplify_cells=True)
    assert list(m["summary"]["key"]) == summary["key"].tolist()
    assert np.array_equal(m["summary"]["cost"], summary["cost"])
    assert np.array_equal(m["summary"]["stable"], summary["stable"])
    assert np.array_equal(
        m["summary"]["max_abs_eigenvalue"], summary["max_abs_eigenvalue"], equal_nan=True
    )
    assert list(m["gait_keys"]) == solved
    assert list(m["gait_fields"]) == [matlab_name(k) for k in solved]
    assert "speed_0p4__slope_0" in m["gaits"]
    tr = m["gaits"]["speed_0p4__slope_0"]["trajectory"]
    assert np.array_equal(tr["data"], _gait_matrix(gait))

    with np.load(export(folder, "npz"), allow_pickle=False) as z:
        assert list(z["gaits/keys"]) == solved
        assert np.array_equal(z["summary/iterations"], summary["iterations"])
        assert list(z["summary/key"]) == summary["key"].tolist()
        name = str(z["gaits/names"][solved.index(KEY)])
        got = np.column_stack([z[f"gaits/{name}/trajectory/{c}"] for c in _gait_columns()])
        assert np.array_equal(got, _gait_matrix(gait))

    doc = json.loads(export(folder, "json").read_text())
    assert list(doc["gaits"]) == solved
    data = doc["gaits"][KEY]["tables"]["trajectory"]["data"]
    assert np.array_equal(np.column_stack([data[c] for c in _gait_columns()]), _gait_matrix(gait))
    # NaN (no stability stored at most points) is null.
    col = doc["tables"]["summary"]["data"]["max_abs_eigenvalue"]
    assert col == [None if math.isnan(v) else v for v in summary["max_abs_eigenvalue"]]


def test_matlab_names_are_valid_unique_and_as_documented() -> None:
    assert matlab_name("speed=0.3,slope=-0.02") == "speed_0p3__slope_m0p02"
    assert matlab_name("1e+05") == "x1e05"
    assert matlab_name("q_torso") == "q_torso"
    taken: set[str] = set()
    long = "a" * 80
    names = [matlab_name(n, taken) for n in (long, long, "x.y", "x-y", "x_y")]
    assert names[0] == "a" * 63 and names[1] == "a" * 61 + "_2"
    assert names[2:] == ["xpy", "xmy", "x_y"]
    assert all(len(n) <= 63 and n[0].isalpha() for n in names)


def test_an_export_respects_the_umask(gait, tmp_path) -> None:
    old = os.umask(0o027)
    try:
        out = export(gait, "csv", tmp_path / "g.csv")
    finally:
        os.umask(old)
    for p in outputs(out, "csv", "gait"):
        assert p.stat().st_mode & 0o777 == 0o640


# -------------------------------------------------------------- bad input
def test_bad_arguments_are_refused_naming_them(gait, gait_file, tmp_path) -> None:
    with pytest.raises(ValueError, match=r"^fmt: must be one of csv, mat, npz, json, got 'xls'$"):
        export(gait_file, "xls")
    with pytest.raises(TypeError, match=r"^fmt: must be one of csv, mat, npz, json"):
        export(gait_file, None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^source: expected a file path, a Gait"):
        export(42, "csv", tmp_path / "x.csv")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^overwrite: must be true or false"):
        export(gait, "csv", tmp_path / "x.csv", overwrite=1)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^out: must be a path"):
        export(gait, "csv", 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^out: needed to export a Gait object$"):
        export(gait, "csv")
    assert not list(tmp_path.iterdir())


def test_existing_files_are_kept_unless_overwrite(gait, tmp_path) -> None:
    out = export(gait, "csv", tmp_path / "g.csv")
    events = tmp_path / "g.events.csv"
    before = events.read_bytes()
    out.unlink()  # only companion files are there now
    (tmp_path / "g.controls.csv").unlink()
    with pytest.raises(ValueError, match=r"g\.events\.csv: exists; give --overwrite"):
        export(gait, "csv", out)
    assert not out.exists() and events.read_bytes() == before
    events.write_text("old")
    export(gait, "csv", out, overwrite=True)
    assert events.read_bytes() == before


def test_files_that_cannot_be_exported_are_named(tmp_path) -> None:
    tuning = tmp_path / "tuning.json"
    tuning.write_text(json.dumps({"format": "gaitopt.tuning"}))
    with pytest.raises(ValueError, match=r"tuning\.json: a tuning file; export writes gaits"):
        export(tuning, "csv")
    damaged = tmp_path / "gait.h5"
    damaged.write_bytes((DATA / "library_v1.h5").read_bytes()[:200])
    with pytest.raises(ValueError, match=r"gait\.h5: damaged"):
        export(damaged, "mat")
    with pytest.raises(FileNotFoundError, match=r"nope\.h5: no such file"):
        export(tmp_path / "nope.h5", "mat")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gait.h5", "tuning.json"]


def test_an_unwritable_output_is_named(gait, tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError, match=r"cannot write .*file/g\.mat: .*file is not a folder"):
        export(gait, "mat", blocker / "g.mat")


# -------------------------------------------------------------------- CLI
@pytest.mark.parametrize("fmt", FORMATS)
def test_cli_export_prints_what_it_saved(gait_file, gait, fmt, tmp_path, capsys) -> None:
    out = tmp_path / f"x.{fmt}"
    assert main(["export", str(gait_file), "--format", fmt, "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed == [f"saved {p}" for p in outputs(out, fmt, "gait")]
    if fmt == "csv":
        got = _read_csv(out)[1]
    elif fmt == "mat":
        got = sio.loadmat(out, simplify_cells=True)["trajectory"]["data"]
    elif fmt == "npz":
        with np.load(out, allow_pickle=False) as z:
            got = np.column_stack([z[f"trajectory/{c}"] for c in _gait_columns()])
    else:
        data = json.loads(out.read_text())["tables"]["trajectory"]["data"]
        got = np.column_stack([data[c] for c in _gait_columns()])
    assert np.array_equal(got, _gait_matrix(gait))


def test_cli_export_errors_are_one_line(gait_file, tmp_path, capsys) -> None:
    tuning = tmp_path / "t.json"
    tuning.write_text(json.dumps({"format": "gaitopt.tuning"}))
    damaged = tmp_path / "d.h5"
    damaged.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = tmp_path / "g.json"
    out.write_text("{}")
    cases = [
        ([str(tuning), "--format", "csv"], "t.json: a tuning file"),
        ([str(damaged), "--format", "csv"], "d.h5: damaged"),
        (
            [str(gait_file), "--format", "json", "--out", str(out)],
            "g.json: exists; give --overwrite",
        ),
        ([str(gait_file), "--format", "npz", "--out", str(blocker / "g.npz")], "cannot write"),
        ([str(tmp_path / "nope.h5"), "--format", "npz"], "nope.h5: no such file"),
    ]
    for argv, needle in cases:
        assert main(["export", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("gaitopt: error: ") and needle in err, err
    assert out.read_text() == "{}"
    assert (
        main(["export", str(gait_file), "--format", "json", "--out", str(out), "--overwrite"]) == 0
    )
    assert json.loads(out.read_text())["kind"] == "gait"


def test_cli_export_of_a_library_folder_and_a_run(sim_file, tmp_path, capsys) -> None:
    folder = migrate(DATA / "library_v1.h5", tmp_path / "lib")
    assert main(["export", str(folder), "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"saved {tmp_path / 'lib.csv'}", f"saved {tmp_path / 'lib.meta.json'}"]
    got = pd.read_csv(tmp_path / "lib.csv", index_col="key")
    pd.testing.assert_frame_equal(got, GaitLibrary(folder).summary(), check_exact=True)
    out = tmp_path / "run.npz"
    assert main(["export", str(sim_file), "--format", "npz", "--out", str(out)]) == 0
    assert capsys.readouterr().out == f"saved {out}\n"
    with np.load(out, allow_pickle=False) as z:
        assert str(z["kind"]) == "simulation"


def test_the_cli_offers_the_formats_of_the_module(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["export", "x.h5", "--format", "xlsx"])
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"choose from {', '.join(repr(f) for f in FORMATS)}" in err


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_source_named_with_undecodable_bytes_exports_as_valid_unicode(gait, fmt, tmp_path):
    # A file name that is not UTF-8 (Python keeps its bytes as lone surrogates) was
    # written into the metadata as is: savemat failed, JSON held "\udcff".
    src = gait.save(tmp_path / os.fsdecode(b"g\xff.h5"))
    out = export(src, fmt, tmp_path / f"out.{fmt}")
    if fmt == "csv":
        meta = json.loads((tmp_path / "out.meta.json").read_bytes().decode("utf-8"))
    elif fmt == "json":
        meta = json.loads(out.read_bytes().decode("utf-8"))["meta"]
    elif fmt == "npz":
        with np.load(out, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
    else:
        meta = json.loads(str(sio.loadmat(out, squeeze_me=True)["meta"]["json"].item()))
    assert meta["source"] == str(tmp_path / "g\ufffd.h5")
    assert "\\udcff" not in json.dumps(meta)


class _Interrupt:
    """A value whose text is a Ctrl-C: the write stops in the middle of a table."""

    def __str__(self) -> str:
        raise KeyboardInterrupt


def test_an_interrupted_csv_export_replaces_none_of_its_files(gait, tmp_path, monkeypatch):
    import gaitopt.export as ex

    out = export(gait, "csv", tmp_path / "g.csv")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = ex.tables

    def interrupted(obj):
        tabs = dict(real(obj))
        t = tabs["trajectory"]  # the main file, written last before
        values = (*t.values[:-1], np.array([_Interrupt()] * t.n_rows, dtype=object))
        tabs["trajectory"] = dataclasses.replace(t, values=values)
        return tabs

    monkeypatch.setattr(ex, "tables", interrupted)
    with pytest.raises(KeyboardInterrupt):
        export(dataclasses.replace(gait, cost=gait.cost + 1.0), "csv", out, overwrite=True)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


@pytest.mark.parametrize(
    ("signal", "needle"),
    [
        ("columns", "a column named 'columns' (reserved"),
        ("units", "a column named 'units' (reserved"),
        ("t", "two columns named 't'"),
    ],
)
def test_a_run_whose_signal_names_collide_is_refused_naming_the_file(
    sim_file, signal, needle, tmp_path, capsys
) -> None:
    # Before: a signal named "columns" silently replaced the npz's list of column
    # names; a clash named no file.
    import h5py

    crafted = tmp_path / "crafted.h5"
    shutil.copyfile(sim_file, crafted)
    with h5py.File(crafted, "r+") as fh:
        fh["signals"].create_dataset(signal, data=np.zeros(fh["t"].shape))
    for fmt in FORMATS:
        with pytest.raises(ValueError, match=rf"^{re.escape(str(crafted))}: samples: ") as err:
            export(crafted, fmt, tmp_path / f"c.{fmt}")
        assert needle in str(err.value)
    assert main(["export", str(crafted), "--format", "npz"]) == 2
    assert needle in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["crafted.h5"]


def test_mat_fields_of_more_than_31_characters(gait, tmp_path) -> None:
    # savemat refuses fields over 31 characters unless asked; MATLAB takes 63. Link
    # names of a real robot (or a library of three axes' keys) make longer ones.
    long = "stance_leg_of_the_compass_walker"
    text = json.dumps(gait.robot.to_dict()).replace('"stance_leg"', f'"{long}"')
    robot = RobotSpec.from_dict(json.loads(text))
    renamed = dataclasses.replace(gait, robot=robot)
    out = export(renamed, "mat", tmp_path / "g.mat")
    m = sio.loadmat(out, simplify_cells=True)
    field = f"dq_minus_{long}"
    assert len(field) > 31
    assert m["events"][field] == gait.x_minus[2]
    assert np.array_equal(m["trajectory"][f"ddq_{long}"], gait.ddq[0])


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_run_with_deeply_nested_info_is_refused_in_one_line(sim_file, fmt, tmp_path, capsys):
    # Before: an internal RecursionError (the info of a crafted file, 900 lists deep).
    import h5py

    crafted = tmp_path / "deep.h5"
    shutil.copyfile(sim_file, crafted)
    with h5py.File(crafted, "r+") as fh:
        info = json.loads(fh.attrs["info_json"])
        info["x"] = json.loads("[" * 900 + "]" * 900)
        fh.attrs["info_json"] = json.dumps(info)
    assert main(["export", str(crafted), "--format", fmt]) == 2
    err = capsys.readouterr().err
    assert err == f"gaitopt: error: {crafted}: metadata: nested too deeply to export\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.h5"]


@pytest.mark.parametrize("nz", [0, 2])
def test_a_run_without_an_impact_exports_an_empty_events_table(sim, nz, tmp_path) -> None:
    # Before: "cannot reshape array of size 0" (a run that falls before its first step).
    from gaitopt.sim.events import Events

    run = dataclasses.replace(sim, events=Events.empty(sim.x.shape[0], nz))
    ev = tables(run)["events"]
    assert ev.n_rows == 0
    assert ev.columns == (*_event_columns(), *(f"z_plus_{i + 1}" for i in range(nz)))
    for fmt in FORMATS:
        export(run, fmt, tmp_path / f"r.{fmt}")
    head, rows = _read_csv(tmp_path / "r.events.csv")
    assert head == list(ev.columns) and rows.size == 0
    assert run.to_dataframe("events").shape == (0, len(ev.columns) - 1)
    assert np.array_equal(run.to_dataframe()["u_hip_joint"], sim.u[0])


def test_an_output_inside_the_source_library_folder_is_refused(tmp_path, capsys) -> None:
    # Before: --out lib/index.sqlite --overwrite replaced the library's index with CSV.
    folder = migrate(DATA / "library_v1.h5", tmp_path / "lib")
    index = folder / "index.sqlite"
    before = index.read_bytes()
    for out in (index, folder / "shards" / "x.mat", folder / "sub" / ".." / "x.npz"):
        with pytest.raises(ValueError, match="inside the library folder"):
            export(folder, "csv", out, overwrite=True)
    assert main(["export", str(folder), "--format", "csv", "--out", str(index), "--overwrite"]) == 2
    assert "is inside the library folder" in capsys.readouterr().err
    assert index.read_bytes() == before
    assert len(GaitLibrary(folder)) == 5


def test_a_files_kind_is_found_once_per_export(
    gait_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from gaitopt import files

    calls = []
    real = files.kind
    monkeypatch.setattr(files, "kind", lambda p: calls.append(p) or real(p))
    out = export(gait_file, "npz", tmp_path / "g.npz")
    assert calls == [gait_file]
    with np.load(out) as z:
        assert str(z["kind"]) == "gait"
