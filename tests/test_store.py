"""The library store: crash safety under SIGKILL, concurrent readers, migration from
version 1, and lookups that agree with brute force at scale."""

from __future__ import annotations

import json
import math
import random
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt.apps.cli import main
from gaitopt.library import GaitLibrary
from gaitopt.library import store as store_mod
from gaitopt.library.entry import Entry
from gaitopt.library.store import LibraryWriter, migrate, read_index
from gaitopt.library.store_v1 import read_index_v1
from gaitopt.optim.gait import load_gait

DATA = Path(__file__).resolve().parent / "data"
V1_FILES = [DATA / "library_v1.h5", DATA / "pre_refactor" / "library.h5"]
GAIT = DATA / "pre_refactor" / "compass_gait.h5"


def _header(gait, axes: dict[str, list[float]]) -> dict:
    return {
        "model_hash": gait.model_hash,
        "robot": gait.robot.to_dict(),
        "spec": gait.spec.to_dict(),
        "grid": axes,
        "stability": "",
    }


# ------------------------------------------------------------------ SIGKILL
_WRITER = textwrap.dedent(
    """
    import sys
    import time
    import numpy as np
    from gaitopt.library import store
    from gaitopt.library.entry import Entry
    from gaitopt.optim.gait import load_gait

    path, gait_file, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    SOLVE_TIME = 0.025  # s per point: 80 points take at least 2 s of 24 x U(0, 0.25) s
    store.SHARD_GAITS = 8  # many shards: rotations are killed too
    gait = load_gait(gait_file)
    speeds = [round(0.1 + 0.01 * i, 2) for i in range(n)]
    writer = store.LibraryWriter(path)
    try:
        done = set(store.read_index(path))
    except FileNotFoundError:
        done = set()
        writer.start({"model_hash": gait.model_hash, "robot": gait.robot.to_dict(),
                      "spec": gait.spec.to_dict(), "grid": {"speed": speeds},
                      "stability": ""})
    writer.remove_stale()
    todo = [i for i, v in enumerate(speeds) if f"speed={v:g}" not in done]
    print("ready", flush=True)
    rng = np.random.default_rng(len(done))
    while todo:
        batch = [todo.pop(0) for _ in range(min(len(todo), int(rng.integers(1, 4))))]
        # A solve's stand-in: each point takes SOLVE_TIME, so that the 24 kills, at
        # most 0.25 s apart, land before the writer finishes however fast its
        # commits are on this machine (a fast file system finished 80 points within
        # 6 kills).
        time.sleep(SOLVE_TIME * len(batch))
        entries = [
            Entry(key=f"speed={speeds[i]:g}", point={"speed": speeds[i]}, index=(i,),
                  gait=gait, status="solved", message=f"point {i}", elapsed=float(i))
            for i in batch
        ]
        writer.commit(entries)
        print("committed", *[e.key for e in entries], flush=True)
    writer.close()
    print("finished", flush=True)
    """
)


def test_sigkill_at_random_moments_loses_and_duplicates_nothing(tmp_path) -> None:
    """A writer killed (SIGKILL) at random moments over many cycles, then resumed:
    every commit it reported is there and whole after each kill, and the finished
    library holds every point exactly once."""
    path, n = tmp_path / "lib", 80
    gait = load_gait(GAIT)
    rng = random.Random(7)
    committed: set[str] = set()
    kills = 0
    for _cycle in range(24):
        proc = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(path), str(GAIT), str(n)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.0, 0.25))
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=60)
        finished = "finished" in out
        kills += not finished
        for line in out.splitlines():
            if line.startswith("committed "):
                committed.update(line.split()[1:])
        if not committed:
            continue
        # Everything reported committed is there, and reads whole.
        lib = GaitLibrary(path)
        assert committed <= set(lib.entries)
        for key in rng.sample(sorted(committed), min(5, len(committed))):
            assert lib.gait(key).cost == gait.cost
        if finished:
            break
    assert kills >= 8
    run = subprocess.run(
        [sys.executable, "-c", _WRITER, str(path), str(GAIT), str(n)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert "finished" in run.stdout
    lib = GaitLibrary(path)
    keys = [f"speed={round(0.1 + 0.01 * i, 2):g}" for i in range(n)]
    assert sorted(lib.entries) == sorted(keys)  # 0 lost
    with sqlite3.connect(path / "index.sqlite") as db:  # 0 duplicated
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM entries").fetchone() == (n, n)
    for key in keys:
        row = lib.entries[key]
        assert row["message"] == gait.message and row["entry_status"] == "solved"
    assert lib.gait(keys[-1]).cost == gait.cost
    assert not list(tmp_path.glob(".lib.*.tmp")) and not list((path / "shards").glob(".*"))
    assert len(list((path / "shards").glob("*.h5"))) >= n // 8


# --------------------------------------------------------- concurrent readers
def test_readers_during_generation_see_consistent_snapshots(tmp_path) -> None:
    """Readers opening the library while a writer extends it: each snapshot's entries
    all read back, snapshots only grow, and the summary matches the snapshot."""
    path, n = tmp_path / "lib", 150
    gait = load_gait(GAIT)
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(path), str(GAIT), str(n)],
        stdout=subprocess.PIPE,
        text=True,
    )
    sizes = []
    try:
        deadline = time.time() + 120
        while proc.poll() is None and time.time() < deadline:
            if not path.exists():
                time.sleep(0.005)
                continue
            lib = GaitLibrary(path)
            keys = list(lib.entries)
            assert len(lib) == len(keys)  # every stored point is solved here
            assert not sizes or len(keys) >= sizes[-1]
            sizes.append(len(keys))
            for key in keys[-3:]:  # the newest are in the shard being appended to
                assert lib.gait(key).cost == gait.cost
            table = lib.summary(as_pandas=False)
            assert sorted(table["key"]) == sorted(keys)
    finally:
        proc.kill()
        proc.wait()
    assert len(set(sizes)) >= 5, sizes  # the reads overlapped the writing


# -------------------------------------------------------------------- migrate
def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


@pytest.mark.parametrize("source", V1_FILES, ids=lambda p: p.name)
def test_a_version_1_library_migrates_and_reads_back_equal(source, tmp_path) -> None:
    out = migrate(source, tmp_path / "new")
    old, new = GaitLibrary(source), GaitLibrary(out)
    assert (old.version, new.version) == (1, 2)
    assert (old.model_hash, old.grid, old.base_spec) == (new.model_hash, new.grid, new.base_spec)
    v1, v2 = read_index_v1(source), read_index(out)
    assert v1.keys() == v2.keys() and len(v1) >= 2
    for key in v1:
        row = dict(v2[key])
        assert row.pop("shard") == "000000.h5"
        assert _same(v1[key], row), key
        if v1[key]["entry_status"] == "error":
            continue
        g1, g2 = old.gait(key), new.gait(key)
        for f in ("t", "q", "dq", "ddq", "u", "x_minus", "x_plus", "impulse"):
            np.testing.assert_array_equal(getattr(g1, f), getattr(g2, f))
        assert (g1.cost, g1.status, g1.spec) == (g2.cost, g2.status, g2.spec)
        assert _same(g1.metrics, g2.metrics)
        s1, s2 = old.stability(key), new.stability(key)
        assert (s1 is None) == (s2 is None)
        if s1 is not None:
            np.testing.assert_array_equal(s1["eigenvalues"], s2["eigenvalues"])
    t1, t2 = old.summary(as_pandas=False), new.summary(as_pandas=False)
    assert t1.dtype == t2.dtype
    for name in t1.dtype.names:
        np.testing.assert_array_equal(t1[name], t2[name])
    for values in ({"speed": 0.41}, {"speed": 0.33, "slope": -0.01}, {}):
        values = {k: v for k, v in values.items() if k in old.grid.names}
        assert old.nearest(3, **values) == new.nearest(3, **values)


def test_migrate_refuses_and_leaves_nothing(tmp_path, capsys) -> None:
    source = V1_FILES[0]
    out = migrate(source, tmp_path / "new")
    with pytest.raises(ValueError, match="new: exists; pass overwrite=True"):
        migrate(source, out)
    with pytest.raises(ValueError, match="already a version-2 library"):
        migrate(out, tmp_path / "again")
    cut = tmp_path / "cut.h5"
    cut.write_bytes(source.read_bytes()[:5000])
    with pytest.raises(ValueError, match=r"cut\.h5: damaged"):
        migrate(cut, tmp_path / "from_cut")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.h5", "new"]
    # The CLI.
    assert main(["library", "migrate", str(source), "--out", str(tmp_path / "cli")]) == 0
    assert "to " + str(tmp_path / "cli") + " (version 2)" in capsys.readouterr().out
    assert main(["library", "migrate", str(source), "--out", str(tmp_path / "cli")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists; pass --overwrite" in err
    assert main(["library", "migrate", str(source), "--out", str(out), "--overwrite"]) == 0
    assert len(GaitLibrary(out).entries) == len(read_index_v1(source))


def test_a_version_1_library_is_not_resumed_but_named_for_migration(tmp_path) -> None:
    source = tmp_path / "old.h5"
    source.write_bytes(V1_FILES[0].read_bytes())
    lib = GaitLibrary(source)
    model = gaitopt.build_model(lib.robot)
    with pytest.raises(ValueError, match=r"version-1 library file.*gaitopt library migrate"):
        gaitopt.generate_library(
            model, lib.base_spec, lib.grid, source, resume=True, progress=False
        )
    assert source.read_bytes() == V1_FILES[0].read_bytes()


# -------------------------------------------------------------- the index
def test_the_index_reads_with_plain_sqlite(tmp_path) -> None:
    out = migrate(V1_FILES[0], tmp_path / "new")
    with sqlite3.connect(out / "index.sqlite") as db:
        header = dict(db.execute("SELECT name, value FROM header"))
        rows = db.execute(
            "SELECT speed, slope, cost, metrics_json FROM entries WHERE entry_status = 'solved'"
        ).fetchall()
    assert (header["format"], header["version"]) == ("gaitopt.library", "2")
    lib = GaitLibrary(out)
    assert len(rows) == len(lib)
    for speed, slope, cost, metrics in rows:
        key = f"speed={speed:g},slope={slope:g}"
        assert lib.gait(key).cost == cost
        assert json.loads(metrics)["duration"] == lib.gait(key).duration


# ----------------------------------------------------- lookups at scale
@pytest.fixture(scope="module")
def large(tmp_path_factory):
    """A 24 x 12 x 3 library (864 points, a tenth of them failed) of one stored gait."""
    gait = load_gait(GAIT)
    axes = {
        "speed": [round(0.2 + 0.02 * i, 2) for i in range(24)],
        "step_length": [round(0.3 + 0.01 * i, 2) for i in range(12)],
        "slope": [-0.04, 0.0, 0.04],
    }
    path = tmp_path_factory.mktemp("large") / "lib"
    writer = LibraryWriter(path)
    writer.start(_header(gait, axes))
    rng = np.random.default_rng(3)
    batch = []
    for i, v in enumerate(axes["speed"]):
        for j, s in enumerate(axes["step_length"]):
            for k, a in enumerate(axes["slope"]):
                ok = rng.random() > 0.1
                point = {"speed": v, "step_length": s, "slope": a}
                key = ",".join(f"{n}={x:g}" for n, x in point.items())
                batch.append(Entry(key, point, (i, j, k), gait, "solved" if ok else "failed", ""))
        writer.commit(batch)
        batch = []
    writer.close()
    return path, axes


def test_nearest_agrees_with_brute_force(large) -> None:
    path, axes = large
    lib = GaitLibrary(path)
    index = read_index(path)
    solved = {k: r for k, r in index.items() if r["entry_status"] == "solved"}
    steps = {a: float(np.min(np.diff(v))) for a, v in axes.items()}
    order = sorted(solved, key=lambda k: solved[k]["index"])
    rng = np.random.default_rng(11)
    for trial in range(30):
        names = [a for a in axes if rng.random() < 0.7] or ["speed"]
        req = {a: float(rng.uniform(min(axes[a]) - 0.05, max(axes[a]) + 0.05)) for a in names}
        if trial % 5 == 0:  # exactly on grid points and midpoints: ties
            req = {a: float(axes[a][1] + steps[a] * (trial % 2) / 2) for a in names}
        dist = {
            k: math.sqrt(sum(((solved[k]["point"][a] - v) / steps[a]) ** 2 for a, v in req.items()))
            for k in order
        }
        brute = sorted(order, key=lambda k: (round(dist[k], 9), solved[k]["index"]))[:4]
        got = lib.nearest(4, **req)
        assert [k for k, _ in got] == brute, req
        assert [d for _, d in got] == pytest.approx([dist[k] for k in brute], abs=1e-9)
        assert lib.query(**req).spec == lib.gait(brute[0]).spec
    with pytest.raises(ValueError, match="k: must be an integer >= 1"):
        lib.nearest(0, speed=0.5)


def test_the_summary_streams_every_row_in_grid_order(large, monkeypatch) -> None:
    path, axes = large
    lib = GaitLibrary(path)
    # The summary reads no gait: the shards are not opened.
    monkeypatch.setattr(store_mod.Store, "group", None)
    table = lib.summary(as_pandas=False)
    assert table.shape == (864,)
    index = np.array([lib.entries[k]["index"] for k in table["key"][:50]])
    assert (np.diff(index @ np.array([36, 3, 1])) > 0).all()
    assert np.count_nonzero(table["entry_status"] == "solved") == len(lib)
    assert set(table["speed"]) == set(axes["speed"])


def test_only_readers_have_a_query_budget(large, tmp_path, monkeypatch) -> None:
    """The writer's connection lives the whole run: no budget may interrupt it (a
    run of 10,000 points was once interrupted after 60 s). A reader's statement
    past its budget is one clear error."""
    path, _ = large
    gait = load_gait(GAIT)
    out = tmp_path / "lib"
    writer = LibraryWriter(out)
    writer.start(_header(gait, {"speed": [0.1 * i for i in range(1, 9)]}))
    # Budgets of 0.3 s, checked at every step; commits 0.4 s apart.
    monkeypatch.setattr(store_mod, "QUERY_TIMEOUT", 0.3)
    monkeypatch.setattr(store_mod, "_PROGRESS_STEPS", 1)
    for i in range(1, 9):
        v = 0.1 * i
        writer.commit([Entry(f"speed={v:g}", {"speed": v}, (i - 1,), gait, "solved", "")])
        time.sleep(0.4)
    writer.close()
    monkeypatch.setattr(store_mod, "QUERY_TIMEOUT", 60.0)
    assert len(GaitLibrary(out)) == 8
    monkeypatch.setattr(store_mod, "QUERY_TIMEOUT", -1.0)
    with pytest.raises(ValueError, match=r"index\.sqlite took longer than -1 s; refused"):
        GaitLibrary(path)
    with pytest.raises(ValueError, match=r"index\.sqlite took longer than -1 s; refused"):
        GaitLibrary(path).summary(as_pandas=False)
