"""Bad input to gait libraries, through the CLI and the Python API: every case is
one clear line (exit 2, ``gaitopt: error: ...`` naming the flag) or a ValueError
naming the field or the file, never a traceback, a runaway run or a lost file."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import process_group, write_v1_library

import gaitopt
from gaitopt import problems
from gaitopt.apps.cli import main, parse_args
from gaitopt.library import GaitLibrary, Grid, generate, parse_range
from gaitopt.library.executors import make_backend
from gaitopt.library.grid import MAX_POINTS
from gaitopt.library.store import migrate

ROOT = Path(__file__).resolve().parent.parent
GRID = {"speed": [0.3, 0.35, 0.4], "slope": [0.05]}
KEYS = ["speed=0.3,slope=0.05", "speed=0.35,slope=0.05", "speed=0.4,slope=0.05"]


@pytest.fixture(scope="module")
def compass():
    robot, spec = problems.default_problem("compass_gait")
    return gaitopt.build_model(robot), spec


@pytest.fixture(scope="module")
def library(compass, tmp_path_factory) -> Path:
    """A solved three-point compass_gait library."""
    model, spec = compass
    path = tmp_path_factory.mktemp("lib") / "lib"
    report = generate(model, spec, GRID, path, progress=False)
    assert report.solved == 3
    return path


def _cli_error(capsys, argv: list[str], *needles: str, code: int = 2, out: str = "") -> str:
    """Run the CLI; check the exit code and ONE stderr line naming every needle (and
    ``out`` in the standard output)."""
    assert main(argv) == code
    captured = capsys.readouterr()
    assert out in captured.out, captured.out
    err = captured.err.strip()
    assert err.count("\n") == 0 and err.startswith("gaitopt: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)
    return err


def _generate(*args: str) -> list[str]:
    return ["library", "generate", "--problem", "compass_gait", "--no-progress", *args]


# --------------------------------------------------------------- grid size and ranges
@pytest.mark.parametrize(
    "value, needle",
    [
        ("0.1:0.9:1e-7", "8000001 grid points exceed the limit of 10000"),
        ("0.3:0.5:0", "the step must be > 0"),
        ("0.3:0.5:-0.1", "the step must be > 0"),
        ("0.3:0.5:nan", "the step must be a finite number"),
        ("0.3:inf:0.1", "the stop must be a finite number"),
        ("nan:0.5:0.1", "the start must be a finite number"),
        ("0.3:0.4:0.5", "larger than the span"),
        ("0.5:0.3:0.1", "below start"),
        ("0.3:0.5", "start:stop:step"),
        ("0.3,,0.4", "comma-separated list"),
        ("0.3,abc", "'abc' is not a number"),
        ("0.3,inf", "must be a finite number"),
        ("1e-300:1:1e-300", "about 1e+300 grid points exceed the limit of 10000"),
    ],
)
def test_bad_ranges_name_the_flag(capsys, tmp_path, value, needle) -> None:
    _cli_error(
        capsys, _generate("--speed", value, "--out", str(tmp_path / "x.h5")), "--speed", needle
    )
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match=r"^speed: ") as exc:
        parse_range(value, "speed")
    assert needle in str(exc.value)


def test_the_grid_size_limit_and_max_points(capsys, tmp_path) -> None:
    out = str(tmp_path / "x.h5")
    err = _cli_error(capsys, _generate("--speed", "0.1:0.9:1e-7", "--out", out), "--max-points")
    assert "max_points" not in err  # the CLI names its flag, not the Python keyword
    # The total counts: 3 x 2 = 6 points against a limit of 5, raised to 6.
    argv = _generate("--speed", "0.3:0.5:0.1", "--slope", "0.04,0.05", "--out", str(tmp_path))
    _cli_error(capsys, [*argv, "--max-points", "5"], "6 grid points exceed the limit of 5")
    # With --max-points 6 the grid passes (the run stops at --out, a folder that is
    # not a library).
    (tmp_path / "notes.txt").write_text("not a library")
    shown = "grid: speed 3 x slope 2 = 6 points"
    _cli_error(
        capsys, [*argv, "--max-points", "6"], "is a folder that is not a gaitopt library", out=shown
    )
    for bad in ("0", "-3", "2.5", "many"):
        _cli_error(capsys, [*argv, "--max-points", bad], "--max-points: must be an integer >= 1")
    # The API: the same limit, and max_points= raises it.
    assert MAX_POINTS == 10_000
    with pytest.raises(ValueError, match=r"^speed: 8000001 grid points .* max_points="):
        parse_range("0.1:0.9:1e-7", "speed")
    assert len(parse_range("0.1:0.2:1e-5", "speed", max_points=20_000)) == 10_001
    axes = {"speed": [0.3, 0.4, 0.5], "slope": [0.04, 0.05]}
    with pytest.raises(ValueError, match=r"grid \(speed 3 x slope 2\): 6 grid points"):
        Grid(axes, max_points=5)
    assert Grid(axes, max_points=6).describe() == "speed 3 x slope 2 = 6 points"
    with pytest.raises(ValueError, match=r"^speed: 10001 grid points"):
        Grid({"speed": np.linspace(0.1, 1, 10_001)})
    for bad in (0, True, 2.0, "10"):
        with pytest.raises(ValueError, match=r"^max_points: must be an integer"):
            Grid(axes, max_points=bad)
    with pytest.raises(ValueError, match=r"^speed: expected a sequence of numbers"):
        Grid({"speed": "0.3"})


def test_grid_values_equal_to_12_digits_are_one_point(capsys, tmp_path) -> None:
    # Points are stored by their values to 12 digits: two such values would be one key.
    with pytest.raises(ValueError, match=r"^speed: repeated values"):
        Grid({"speed": [0.3, 0.3000000000000001]})
    argv = _generate("--speed", "0.3,0.3000000000000001", "--out", str(tmp_path / "x.h5"))
    _cli_error(capsys, argv, "--speed: repeated values")


def test_wrong_types_are_value_errors(compass, library, tmp_path) -> None:
    model, spec = compass
    with pytest.raises(ValueError, match=r"^model: expected a BipedModel"):
        generate("compass_gait", spec, {"speed": [0.3]}, tmp_path / "x.h5")
    with pytest.raises(ValueError, match=r"^base_spec: expected a GaitSpec"):
        generate(model, {"speed": 0.3}, {"speed": [0.3]}, tmp_path / "x.h5")
    with pytest.raises(ValueError, match=r"^out: expected a path for the library folder"):
        generate(model, spec, {"speed": [0.3]}, 3)
    with pytest.raises(ValueError, match=r"^path: expected a library file path"):
        GaitLibrary(3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^model: expected a BipedModel or None"):
        GaitLibrary(library, "compass_gait")
    assert not list(tmp_path.iterdir())


def test_generate_refuses_a_grid_above_its_limit(compass, tmp_path) -> None:
    model, spec = compass
    with pytest.raises(ValueError, match=r"^speed: 3 grid points exceed .* max_points="):
        generate(model, spec, {"speed": [0.3, 0.4, 0.5]}, tmp_path / "x.h5", max_points=2)
    with pytest.raises(ValueError, match=r"^grid: 3 grid points exceed the limit of 2"):
        generate(model, spec, Grid({"speed": [0.3, 0.4, 0.5]}), tmp_path / "x.h5", max_points=2)
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------- negative ranges
@pytest.mark.parametrize(
    "argv, slope",
    [
        (["--slope", "-0.05:0.05:0.025"], "-0.05:0.05:0.025"),
        (["--slope=-0.05:0.05:0.025"], "-0.05:0.05:0.025"),
        (["--slope", "-0.05,0.0"], "-0.05,0.0"),
        (["--slo", "-.05,0.0"], "-.05,0.0"),
        (["--slope", "-5e-2,0"], "-5e-2,0"),
    ],
)
def test_negative_ranges_parse(argv, slope) -> None:
    args = parse_args(_generate(*argv, "--speed", "0.3", "--out", "x.h5"))
    assert args.slope == slope and args.speed == "0.3"
    args = parse_args(_generate("--step-length", "-0.1,0.2", "--out", "x.h5"))
    assert args.step_length == "-0.1,0.2"


def test_negative_ranges_reach_the_grid(capsys, tmp_path) -> None:
    # The README's range: 5 slopes (the run stops at --out, a folder that is not a
    # library).
    (tmp_path / "notes.txt").write_text("not a library")
    argv = _generate("--slope", "-0.05:0.05:0.025", "--speed", "0.3", "--out", str(tmp_path))
    shown = "grid: speed 1 x slope 5 = 5 points"
    _cli_error(capsys, argv, str(tmp_path), "is a folder that is not a gaitopt library", out=shown)
    _cli_error(capsys, _generate("--slope", "-inf,0", "--out", "x.h5"), "--slope", "finite")
    _cli_error(capsys, _generate("--step-length", "-0.5", "--out", "x.h5"), "--step-length: ")


# ------------------------------------------------------------------------ workers
@pytest.mark.parametrize("value", ["0", "-1", "1.5", "two", ""])
def test_workers_must_be_at_least_one(capsys, tmp_path, value) -> None:
    argv = _generate("--speed", "0.3", "--workers", value, "--out", str(tmp_path / "x.h5"))
    _cli_error(capsys, argv, "--workers: must be an integer >= 1")
    assert not list(tmp_path.iterdir())


def test_workers_api(compass, tmp_path) -> None:
    model, spec = compass
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"^workers: must be an integer"):
            make_backend(None, bad)
        with pytest.raises(ValueError, match=r"^workers: must be an integer"):
            generate(model, spec, {"speed": [0.3]}, tmp_path / "x.h5", workers=bad)
    assert make_backend(None, 1).name == "in-process"
    assert not list(tmp_path.iterdir())


_KILLED = textwrap.dedent(
    """
    import sys
    import gaitopt
    from gaitopt import problems
    from gaitopt.library import generate
    robot, spec = problems.default_problem("compass_gait")
    speeds = [round(0.3 + 0.005 * k, 6) for k in range(60)]
    generate(gaitopt.build_model(robot), spec, {"speed": speeds, "slope": [0.04, 0.05]},
             sys.argv[1], workers=2, progress=False)
    """
)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_pool_workers_exit_when_the_parent_is_killed(library, tmp_path) -> None:
    """SIGKILL a run with 2 workers: its workers and the resource tracker end."""
    out = tmp_path / "killed.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED, str(out)],
        start_new_session=True,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        # Wait for a committed gait: the workers are up and solving.
        while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be killed"
        assert len(process_group(proc.pid)) >= 3  # the parent and its 2 workers (and tracker)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while process_group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert process_group(proc.pid) == []
    finally:
        for pid in process_group(proc.pid):
            os.kill(pid, signal.SIGKILL)
    assert len(GaitLibrary(out).entries) >= 1


# --------------------------------------------------------------------------- Dask
def test_an_unreachable_dask_scheduler_fails_fast_and_leaves_no_file(capsys, tmp_path) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "x.h5"
    argv = _generate(
        "--speed",
        "0.3",
        "--dask-scheduler",
        "tcp://127.0.0.1:1",
        "--dask-timeout",
        "0.2",
        "--out",
        str(out),
    )
    err = _cli_error(capsys, argv, "--dask-scheduler: cannot connect to tcp://127.0.0.1:1")
    assert "timeout 0.2 s" in err and "--dask-timeout" in err
    assert not out.exists() and not list(tmp_path.iterdir())
    # The same command again: the same error, not "exists".
    assert "exists" not in _cli_error(capsys, argv, "--dask-scheduler")


@pytest.mark.parametrize(
    "address", ["foo", "tcp://", "inproc://x", "tcp://[::1", "tcp://127.0.0.1:99999", "http://h:1"]
)
def test_malformed_dask_addresses_are_refused(capsys, tmp_path, address) -> None:
    argv = _generate("--speed", "0.3", "--dask-scheduler", address, "--out", str(tmp_path / "x"))
    _cli_error(capsys, argv, "--dask-scheduler: expected an address such as 'tcp://host:8786'")
    with pytest.raises(ValueError, match=r"^dask_scheduler: expected an address"):
        make_backend(dask_scheduler=address)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "soon"])
def test_dask_timeout_must_be_positive(capsys, tmp_path, value) -> None:
    argv = _generate("--speed", "0.3", "--dask-scheduler", "tcp://127.0.0.1:1")
    _cli_error(
        capsys,
        [*argv, "--dask-timeout", value, "--out", str(tmp_path / "x.h5")],
        "--dask-timeout: must be a number of seconds > 0",
    )
    for bad in (0, -1.0, float("nan"), True, "5"):
        with pytest.raises(ValueError, match=r"^dask_timeout: must be"):
            make_backend(dask_scheduler="tcp://127.0.0.1:1", dask_timeout=bad)


def test_dask_missing_is_one_line_naming_the_extra(capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    argv = _generate("--speed", "0.3", "--dask-scheduler", "tcp://127.0.0.1:1")
    _cli_error(
        capsys,
        [*argv, "--out", str(tmp_path / "x.h5")],
        "--dask-scheduler: Dask is not installed",
        "gaitopt[dask]",
    )
    _cli_error(
        capsys,
        _generate("--speed", "0.3", "--dask-local", "2", "--out", "x.h5"),
        "Dask is not installed",
    )
    with pytest.raises(ValueError, match=r"^executor: Dask is not installed"):
        make_backend("dask", 2)
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------- existing files
def test_existing_library_messages_name_the_flags(capsys, library) -> None:
    argv = _generate("--speed", "0.3:0.4:0.05", "--slope", "0.05", "--out", str(library))
    err = _cli_error(capsys, argv, str(library), "exists; pass --resume", "--overwrite")
    assert "resume=True" not in err and "overwrite=True" not in err


def test_flags_must_be_booleans(compass, tmp_path) -> None:
    model, spec = compass
    for name in ("resume", "overwrite", "retry_failed", "stability", "continuation"):
        with pytest.raises(ValueError, match=rf"^{name}: must be True or False"):
            generate(model, spec, {"speed": [0.3]}, tmp_path / "x.h5", **{name: "no"})


def test_out_that_cannot_be_written_is_refused_before_work(compass, tmp_path) -> None:
    model, spec = compass
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a folder that is not a gaitopt library"):
        generate(model, spec, {"speed": [0.3]}, tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # left as it was
    with pytest.raises(ValueError, match="is not a directory"):
        generate(model, spec, {"speed": [0.3]}, tmp_path / "file" / "x.h5", progress=False)


# ------------------------------------------------------------- version-1 files
@pytest.fixture(scope="module")
def library_v1(library, tmp_path_factory) -> Path:
    """The ``library`` written as a version-1 file (one HDF5 file)."""
    return write_v1_library(library, tmp_path_factory.mktemp("lib_v1") / "lib.h5")


def _layout(path: Path) -> tuple[set[str], dict[str, dict[str, set[str]]]]:
    """A version-1 file's root attribute names, and per gait group every object's
    path under it with its attribute names."""
    with h5py.File(path, "r") as fh:
        groups = {}
        for key, g in fh["gaits"].items():
            objs = {"": set(g.attrs)}
            g.visititems(lambda name, obj, objs=objs: objs.__setitem__(name, set(obj.attrs)))
            groups[key] = objs
        return set(fh.attrs), groups


def _same_library(a: GaitLibrary, b: GaitLibrary) -> None:
    """Two libraries hold the same points, rows, gaits and stability records."""
    assert a.grid.axes.keys() == b.grid.axes.keys()
    for n in a.grid.names:
        np.testing.assert_array_equal(a.grid.axes[n], b.grid.axes[n])
    assert a.model_hash == b.model_hash and a.stability_controller == b.stability_controller
    assert a.robot == b.robot and a.base_spec == b.base_spec
    sa, sb = a.summary(as_pandas=False), b.summary(as_pandas=False)
    assert sa.dtype == sb.dtype and len(sa) == len(sb) > 0
    for name in sa.dtype.names:
        if sa.dtype[name].kind == "f":
            np.testing.assert_array_equal(sa[name], sb[name])  # NaN where both are NaN
        else:
            assert list(sa[name]) == list(sb[name]), name
    assert dict(a.entries.items()).keys() == dict(b.entries.items()).keys()
    for key, row in a.entries.items():
        other = b.entries[key]
        assert row.keys() - {"shard"} == other.keys() - {"shard"}
        for f in ("point", "index", "entry_status", "entry_message", "status", "success"):
            assert row[f] == other[f], (key, f)
        if row["entry_status"] != "error":
            ga, gb = a.gait(key), b.gait(key)
            np.testing.assert_array_equal(ga.solver_state["w"], gb.solver_state["w"])
            np.testing.assert_array_equal(ga.q, gb.q)
            assert ga.cost == gb.cost and ga.status == gb.status
        st_a, st_b = a.stability(key), b.stability(key)
        assert (st_a is None) == (st_b is None)
        if st_a is not None:
            np.testing.assert_array_equal(st_a["eigenvalues"], st_b["eigenvalues"])
            assert st_a.keys() == st_b.keys()
            for f in st_a.keys() - {"eigenvalues"}:
                np.testing.assert_equal(st_a[f], st_b[f])  # NaN where both are NaN


def test_write_v1_library_writes_what_version_1_wrote(library, library_v1, tmp_path) -> None:
    """The helper's version-1 file has the attributes and group layout of a file
    gaitopt wrote as version 1, and reads back equal to its source."""
    fixture = ROOT / "tests" / "data" / "library_v1.h5"
    attrs, groups = _layout(fixture)
    # A round trip of the fixture: migrated to version 2, written back as version 1.
    back = write_v1_library(migrate(fixture, tmp_path / "v2"), tmp_path / "back.h5")
    back_attrs, back_groups = _layout(back)
    assert back_attrs == attrs and back_groups == groups
    with h5py.File(fixture, "r") as f0, h5py.File(back, "r") as f1:
        assert int(f1.attrs["version"]) == 1 and f1.attrs["format"] == f0.attrs["format"]
        for k in ("model_hash", "stability"):
            assert f1.attrs[k] == f0.attrs[k], k
        for k in ("robot_json", "spec_json", "grid_json"):
            assert json.loads(f1.attrs[k]) == json.loads(f0.attrs[k]), k
    for v1 in (fixture, back):
        assert GaitLibrary(v1).version == 1
    _same_library(GaitLibrary(back), GaitLibrary(fixture))
    # The generated library (without stability) and its version-1 copy.
    v2 = GaitLibrary(library)
    assert v2.version == 2
    lib_attrs, lib_groups = _layout(library_v1)
    assert lib_attrs == attrs and sorted(lib_groups) == KEYS
    # The same layout as the fixture's solved points (which also store stability).
    solved = next(g for k, g in groups.items() if "speed=0.3" in k)
    without = {n: a for n, a in solved.items() if not n.startswith("stability")}
    without["metrics"] = {m for m in without["metrics"] if not m.startswith("stability_")}
    for g in lib_groups.values():
        assert g == without
    _same_library(GaitLibrary(library_v1), v2)


@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.3, 0.99])
def test_resume_on_a_truncated_v1_library_names_the_file(
    compass, library_v1, tmp_path, capsys, fraction
) -> None:
    model, spec = compass
    data = library_v1.read_bytes()
    path = tmp_path / "cut.h5"
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(ValueError, match=r"cut\.h5: damaged .*overwrite=True"):
        generate(model, spec, GRID, path, resume=True, progress=False)
    argv = _generate("--speed", "0.3:0.4:0.05", "--slope", "0.05", "--out", str(path))
    _cli_error(capsys, [*argv, "--resume"], "cut.h5: damaged", "--overwrite")
    _cli_error(capsys, ["library", "show", str(path)], "cut.h5: damaged")
    with pytest.raises(ValueError, match=r"cut\.h5"):
        GaitLibrary(path)
    assert path.read_bytes() == data[: int(len(data) * fraction)]  # left as it was


def test_resume_on_a_v1_library_asks_to_migrate(compass, library_v1, tmp_path, capsys) -> None:
    model, spec = compass
    path = tmp_path / "old.h5"
    shutil.copy(library_v1, path)
    with pytest.raises(ValueError, match=r"old\.h5: a version-1 library file.* migrate"):
        generate(model, spec, GRID, path, resume=True, progress=False)
    argv = _generate("--speed", "0.3:0.4:0.05", "--slope", "0.05", "--out", str(path))
    _cli_error(capsys, [*argv, "--resume"], "old.h5: a version-1", "gaitopt library migrate")
    assert path.read_bytes() == library_v1.read_bytes()


def _edit(path: Path, node: str, key: str, value: str) -> None:
    with h5py.File(path, "a") as fh:
        fh[node].attrs[key] = value


def _use(path: Path) -> None:
    """Open a library and read all of it."""
    lib = GaitLibrary(path)
    lib.summary(as_pandas=False)
    for k in lib.entries:
        lib.gait(k)
        lib.stability(k)
    lib.query(speed=0.3)


@pytest.mark.parametrize(
    "node, key, value, needle",
    [
        ("/", "grid_json", "null", "grid_json must be a JSON object"),
        ("/", "robot_json", "[" * 100_000 + "]" * 100_000, "the header"),
        ("/", "spec_json", '{"duration": -1}', "damaged library header"),
        ("/", "version", "one", "version: must be a scalar integer"),
        ("/gaits/speed=0.3,slope=0.05", "point_json", "{not json", "/gaits/speed=0.3"),
        ("/gaits/speed=0.3,slope=0.05", "point_json", '{"speed": "0.3"}', "finite number"),
        ("/gaits/speed=0.3,slope=0.05", "point_json", '{"mass": 0.3}', "not the grid's"),
        ("/gaits/speed=0.3,slope=0.05", "entry_status", "pwned", "entry_status must be one"),
        ("/gaits/speed=0.3,slope=0.05/metrics", "duration", "long", "metrics/duration"),
    ],
)
def test_damaged_v1_library_attributes_are_one_error_naming_the_file(
    library_v1, tmp_path, capsys, node, key, value, needle
) -> None:
    path = tmp_path / "bad.h5"
    shutil.copy(library_v1, path)
    _edit(path, node, key, value)
    with pytest.raises(ValueError, match=r"bad\.h5") as exc:
        _use(path)
    assert needle in str(exc.value)
    _cli_error(capsys, ["library", "show", str(path)], "bad.h5", needle)


# ------------------------------------------------------------- version-2 folders
def _copy(library: Path, path: Path) -> Path:
    shutil.copytree(library, path)
    return path


def _sql(path: Path, *statements: str, params: tuple = ()) -> None:
    """Run SQL on a library's index (as anyone with sqlite3 could)."""
    db = sqlite3.connect(path / "index.sqlite")
    try:
        with db:
            for s in statements:
                db.execute(s, params)
    finally:
        db.close()


def _shard(path: Path) -> Path:
    (shard,) = (path / "shards").iterdir()
    return shard


@pytest.mark.parametrize("what", ["index", "shard"])
@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.3, 0.6, 0.99])
def test_a_truncated_v2_library_is_one_error_naming_it(
    compass, library, tmp_path, capsys, what, fraction
) -> None:
    model, spec = compass
    path = _copy(library, tmp_path / "cut")
    target = path / "index.sqlite" if what == "index" else _shard(path)
    data = target.read_bytes()
    target.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(ValueError, match=rf"^{path}[:/]") as exc:
        _use(path)
    assert "damaged" in str(exc.value) and "\n" not in str(exc.value)
    if what == "index":
        assert "cut: damaged library: index.sqlite" in str(exc.value)
        _cli_error(capsys, ["library", "show", str(path)], "cut: damaged library: index.sqlite")
        with pytest.raises(ValueError, match=r"cut: damaged .*overwrite=True"):
            generate(model, spec, GRID, path, resume=True, progress=False)
        argv = _generate("--speed", "0.3:0.4:0.05", "--slope", "0.05", "--out", str(path))
        _cli_error(capsys, [*argv, "--resume"], "cut: damaged", "--overwrite")
    else:
        assert f"{target}: damaged" in str(exc.value)
    assert target.stat().st_size == int(len(data) * fraction)  # nothing was written


#: Header values that are not damage (resume must not suggest replacing the library),
#: and what resume says of them.
_NOT_DAMAGE = {
    "gaitopt.gait": "not a gaitopt.library",
    "3": "library version 3 is not supported",
    '{"duration": -1}': "the library's base GaitSpec differs",
    '{"speed": [0.3, 0.35, 0.4]}': "the library's grid {'speed': [0.3, 0.35, 0.4]} differs",
}


def _row(key: str = KEYS[0]) -> str:
    return f"WHERE key = '{key}'"


@pytest.mark.parametrize(
    "sql, params, needle",
    [
        # The header.
        (
            "UPDATE header SET value = ? WHERE name = 'format'",
            ("gaitopt.gait",),
            "not a gaitopt.library",
        ),
        (
            "UPDATE header SET value = ? WHERE name = 'version'",
            ("one",),
            "version must be an integer",
        ),
        (
            "UPDATE header SET value = ? WHERE name = 'version'",
            ("3",),
            "library version 3 is not supported",
        ),
        ("DELETE FROM header WHERE name = 'model_hash'", (), "model_hash must be text"),
        (
            "UPDATE header SET value = ? WHERE name = 'grid_json'",
            ("null",),
            "grid_json must be a JSON object",
        ),
        (
            "UPDATE header SET value = ? WHERE name = 'robot_json'",
            ("[" * 100_000 + "]" * 100_000,),
            "the header: robot_json is nested too deeply",
        ),
        (
            "UPDATE header SET value = ? WHERE name = 'spec_json'",
            ('{"duration": -1}',),
            "damaged library header",
        ),
        (
            "UPDATE header SET value = ? WHERE name = 'spec_json'",
            ("{not json",),
            "spec_json is not valid JSON",
        ),
        (
            "UPDATE header SET value = ? WHERE name = 'grid_json'",
            ('{"speed": [0.3, 0.35, 0.4]}',),
            "point_index must be a list of 1 integers",
        ),
        # The entries.
        (
            f"UPDATE entries SET point_json = ? {_row()}",
            ("{not json",),
            "point_json is not valid JSON",
        ),
        (
            f"UPDATE entries SET point_json = ? {_row()}",
            ('{"speed": "0.3", "slope": 0.05}',),
            "point_json['speed'] must be a number",
        ),
        (
            f"UPDATE entries SET point_json = ? {_row()}",
            ("[0.3, 0.05]",),
            "point_json must be a JSON object",
        ),
        (f"UPDATE entries SET point_json = ? {_row()}", ('{"mass": 0.3}',), "not the grid's"),
        (
            f"UPDATE entries SET point_json = ? {_row()}",
            ('{"speed": 0.31, "slope": 0.05}',),
            "point_json says 0.31",
        ),
        (f"UPDATE entries SET speed = ? {_row()}", ("fast",), "speed must be a number"),
        (
            f"UPDATE entries SET point_index = ? {_row()}",
            ("[0, -1]",),
            "point_index[] must be an integer >= 0",
        ),
        (
            f"UPDATE entries SET point_index = ? {_row()}",
            ("[0]",),
            "point_index must be a list of 2",
        ),
        (
            f"UPDATE entries SET point_index = ? {_row()}",
            ("[0, 9]",),
            "point_index[1] is 9, outside the slope axis (0 to 0)",
        ),
        (
            f"UPDATE entries SET point_index = ? {_row()}",
            ("[2, 0]",),
            "but the grid's value at point_index[0] = 2 is 0.4",
        ),
        (f"UPDATE entries SET entry_status = ? {_row()}", ("pwned",), "entry_status must be one"),
        (f"UPDATE entries SET cost = ? {_row()}", ("cheap",), "cost must be a number"),
        (
            f"UPDATE entries SET iterations = ? {_row()}",
            (-3,),
            "iterations must be an integer >= 0",
        ),
        (f"UPDATE entries SET iterations = ? {_row()}", (2.5,), "iterations must be an integer"),
        (f"UPDATE entries SET success = ? {_row()}", (7,), "success must be 0 or 1"),
        (f"UPDATE entries SET message = ? {_row()}", (b"\x00",), "message must be text"),
        (
            f"UPDATE entries SET metrics_json = ? {_row()}",
            ('{"duration": "long"}',),
            "metrics_json['duration'] must be a number",
        ),
        (
            f"UPDATE entries SET metrics_json = ? {_row()}",
            ("[1]",),
            "metrics_json must be a JSON object",
        ),
        (
            f"UPDATE entries SET stability_json = ? {_row()}",
            ('{"max_abs": "big"}',),
            "stability_json['max_abs'] must be a number",
        ),
        # A shard outside shards/ (path traversal) or not named as gaitopt names them.
        (
            f"UPDATE entries SET shard = ? {_row()}",
            ("../../x.h5",),
            "shard must be a name NNNNNN.h5, got '../../x.h5'",
        ),
        (
            f"UPDATE entries SET shard = ? {_row()}",
            ("/etc/passwd",),
            "shard must be a name NNNNNN.h5",
        ),
        (
            f"UPDATE entries SET shard = ? {_row()}",
            ("x",),
            "shard must be a name NNNNNN.h5, got 'x'",
        ),
        (
            f"UPDATE entries SET shard = ? {_row()}",
            ("000000.h5/../../x.h5",),
            "shard must be a name",
        ),
        # Objects gaitopt does not write (a trigger or view runs SQL in the reader).
        ("CREATE VIEW v AS SELECT * FROM entries", (), "holds objects gaitopt does not write (v)"),
        (
            "CREATE TRIGGER t AFTER UPDATE ON header BEGIN DELETE FROM entries; END",
            (),
            "(t); refused",
        ),
        ("CREATE INDEX i ON entries (cost)", (), "(i); refused"),
        ("CREATE TABLE extra (x)", (), "(extra); refused"),
        ("DROP TABLE entries", (), "index.sqlite has no table 'entries'"),
        ("ALTER TABLE entries DROP COLUMN cost", (), "the entries table lacks the columns cost"),
    ],
)
def test_a_damaged_v2_index_is_one_error_naming_the_library(
    compass, library, tmp_path, capsys, sql, params, needle
) -> None:
    model, spec = compass
    path = _copy(library, tmp_path / "bad")
    _sql(path, sql, params=params)
    with pytest.raises(ValueError, match=rf"^{path}: ") as exc:
        _use(path)
    assert needle in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
    _cli_error(capsys, ["library", "show", str(path)], f"{path}: ", needle)
    # Resume refuses it (naming why) and leaves it as it was; it suggests replacing a
    # damaged library, and only a damaged one.
    before = (path / "index.sqlite").read_bytes()
    with pytest.raises(ValueError, match=rf"^{path}: ") as exc:
        generate(model, spec, GRID, path, resume=True, progress=False)
    msg = str(exc.value)
    assert "\n" not in msg
    if params and params[0] in _NOT_DAMAGE:
        assert _NOT_DAMAGE[params[0]] in msg and "overwrite" not in msg, msg
    else:
        assert needle in msg and msg.startswith(f"{path}: damaged library"), msg
        assert msg.endswith("; it cannot be resumed: replace it with overwrite=True"), msg
        argv = _generate("--speed", "0.3:0.4:0.05", "--slope", "0.05", "--out", str(path))
        _cli_error(capsys, [*argv, "--resume"], needle, "replace it with --overwrite")
    assert (path / "index.sqlite").read_bytes() == before


def test_a_symbolic_link_in_a_v2_library_is_refused_not_followed(library, tmp_path, capsys) -> None:
    # A link to a good copy: refused, so it cannot have been followed.
    for what in ("index", "shard", "shards"):
        path = _copy(library, tmp_path / f"link-{what}")
        target = {
            "index": path / "index.sqlite",
            "shard": _shard(path),
            "shards": path / "shards",
        }[what]
        elsewhere = tmp_path / f"elsewhere-{what}"
        target.rename(elsewhere)
        target.symlink_to(elsewhere)
        with pytest.raises(ValueError, match=rf"^{target}: .*(symbolic )?link.*; refused") as exc:
            _use(path)
        assert "\n" not in str(exc.value)
        if what == "index":
            _cli_error(capsys, ["library", "show", str(path)], str(target), "refused")


def test_a_shard_that_is_missing_or_not_a_file_is_one_error(library, tmp_path) -> None:
    path = _copy(library, tmp_path / "lib")
    shard = _shard(path)
    lib = GaitLibrary(path)  # the index alone: it opens
    shard.unlink()
    with pytest.raises(ValueError, match=rf"^{shard}: .*missing.*damaged library") as exc:
        lib.gait(KEYS[0])
    assert KEYS[0] in str(exc.value)
    os.mkfifo(shard)  # a reader must not block on it
    with pytest.raises(ValueError, match=rf"^{shard}: is not a regular file"):
        lib.gait(KEYS[0])
    shard.unlink()
    shard.mkdir()
    with pytest.raises(ValueError, match=rf"^{shard}: is a directory"):
        lib.gait(KEYS[0])


def test_a_shard_that_lacks_its_group_is_one_error(library, tmp_path) -> None:
    path = _copy(library, tmp_path / "lib")
    shard = _shard(path)
    with h5py.File(shard, "a") as fh:
        del fh["gaits"][KEYS[1]]
    lib = GaitLibrary(path)
    assert lib.gait(KEYS[0]).success and lib.gait(KEYS[2]).success
    with pytest.raises(ValueError, match=rf"^{shard}:/gaits/{KEYS[1]}: missing .*damaged"):
        lib.gait(KEYS[1])
    with h5py.File(shard, "a") as fh:
        del fh["gaits"]
    with pytest.raises(ValueError, match=rf"^{shard}:/gaits/{KEYS[0]}: missing"):
        lib.gait(KEYS[0])
    with h5py.File(shard, "a") as fh:
        fh["gaits"] = np.zeros(3)  # a dataset where the group should be
    with pytest.raises(ValueError, match=rf"^{shard}"):
        lib.gait(KEYS[0])


# ------------------------------------------------------------------------ resume
def _damage(path: Path, how: str) -> None:
    """Keep the first point only (the rows of the others deleted from the index, their
    groups left in the shard, as a kill between the two steps of a commit leaves
    them), with its stored gait damaged ``how``."""
    _sql(path, *[f"DELETE FROM entries {_row(k)}" for k in KEYS[1:]])
    with h5py.File(_shard(path), "a") as fh:
        g = fh["gaits"][KEYS[0]]
        if how == "w_short":
            w = g["solver/w"][:-2]
            del g["solver/w"]
            g["solver/w"] = w
        elif how == "w_nan":
            w = g["solver/w"][:]
            w[3] = np.nan
            g["solver/w"][...] = w
        elif how == "spec_json_null":
            g.attrs["spec_json"] = "null"


@pytest.mark.parametrize(
    "how, why",
    [
        ("w_short", "refused (its solver/w has shape"),
        ("w_nan", "refused (its solver/w holds values that are not finite)"),
        ("spec_json_null", "cannot be read"),
    ],
)
def test_a_damaged_stored_gait_does_not_poison_its_chain(
    compass, library, tmp_path, how, why
) -> None:
    model, spec = compass
    path = _copy(library, tmp_path / "lib")
    _damage(path, how)
    assert list(GaitLibrary(path).entries) == KEYS[:1]
    report = generate(model, spec, GRID, path, resume=True, progress=False)
    assert report.skipped == 1 and report.solved == 2 and not report.failed
    lib = GaitLibrary(path)
    first, second = (lib.entries[k] for k in KEYS[1:])
    # The next point starts cold and says why; the one after warm-starts from it.
    assert first["entry_status"] == "solved" and "cold start" in first["message"]
    assert why in first["message"] and KEYS[0] in first["message"]
    assert second["entry_status"] == "solved" and "cold start" not in second["message"]
    reference = GaitLibrary(library)
    for k in KEYS[1:]:
        assert lib.gait(k).cost == pytest.approx(reference.gait(k).cost, rel=1e-5)


def test_a_gait_file_is_not_a_library(library, tmp_path, capsys) -> None:
    gait = GaitLibrary(library).gait(KEYS[0])
    path = gait.save(tmp_path / "gait.h5")
    with pytest.raises(ValueError, match=r"gait\.h5: not a gaitopt\.library file"):
        GaitLibrary(path)
    _cli_error(capsys, ["library", "show", str(path)], "gait.h5: not a gaitopt.library file")
    _cli_error(capsys, ["library", "show", str(tmp_path / "none.h5")], "none.h5: no such file")
    (tmp_path / "folder").mkdir()
    _cli_error(
        capsys,
        ["library", "show", str(tmp_path / "folder")],
        "folder: not a gaitopt library folder (it has no index.sqlite)",
    )


def test_library_fuzz_gives_errors_not_crashes(tmp_path) -> None:
    """One-byte mutants of a one-gait library folder (its index and its shard) and of
    its version-1 file, each opened and read in a child process: errors that name
    the file, no crash, nothing else."""
    spec = importlib.util.spec_from_file_location("bench_fuzz", ROOT / "benchmarks/bench_fuzz.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    path = mod.small_library(tmp_path, speeds=(0.3,), stability=False)
    assert len(GaitLibrary(path)) == 1
    assert mod.targets(path) == ["index.sqlite", "shards/000000.h5"]
    v1 = write_v1_library(path, tmp_path / "library_v1.h5")
    assert GaitLibrary(v1).version == 1 and len(GaitLibrary(v1)) == 1
    for lib, n in ((path, 60), (v1, 40)):
        counts = mod.fuzz(lib, n, seed=5, kind="library")
        assert sum(counts.values()) == n
        assert counts.get("crash", 0) == 0 and counts.get("hang", 0) == 0, (lib, counts)
        assert not [k for k in counts if k.startswith("uncaught")], (lib, counts)
        assert counts.get("error", 0) > 0 and counts.get("ok", 0) > 0, (lib, counts)
    # The mutants were read from copies: the library is as it was.
    _same_library(GaitLibrary(path), GaitLibrary(v1))


DATA_V1 = Path(__file__).parent / "data" / "library_v1.h5"


def test_a_v1_point_outside_its_grid_is_one_error_naming_the_entry(tmp_path) -> None:
    path = tmp_path / "lib.h5"
    shutil.copyfile(DATA_V1, path)
    with h5py.File(path, "r+") as fh:
        key = sorted(fh["gaits"])[0]
        fh["gaits"][key].attrs["point_index"] = np.array([9, 0], np.int64)
    with pytest.raises(ValueError, match=rf"^{path}: damaged library: entry '{key}'") as exc:
        GaitLibrary(path)
    assert "point_index[0] is 9, outside the speed axis (0 to 2)" in str(exc.value)


def test_stored_eigenvalues_that_are_not_numbers_are_refused(tmp_path, capsys) -> None:
    lib = migrate(DATA_V1, tmp_path / "lib")
    with_stability = [k for k, row in GaitLibrary(lib).entries.items() if row.get("stability")]
    key = with_stability[0]
    (shard,) = (lib / "shards").iterdir()
    with h5py.File(shard, "r+") as fh:
        st = fh["gaits"][key]["stability"]
        del st["eigenvalues"]
        st["eigenvalues"] = np.array([b"x"])
    with pytest.raises(ValueError, match=rf"^{lib}: damaged library: entry '{key}'") as exc:
        GaitLibrary(lib).stability(key)
    assert "stability/eigenvalues must be a vector of numbers" in str(exc.value)
    # The other points still read.
    other = [k for k in with_stability if k != key]
    assert all(GaitLibrary(lib).stability(k)["eigenvalues"].dtype.kind == "c" for k in other)
