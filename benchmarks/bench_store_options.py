"""Gait library storage options, measured side by side.

The current library file (v1, :mod:`gaitopt.library.store`) copies the whole
file on every commit, so a commit costs O(file size) and a generation is
quadratic. This script prototypes the candidate replacements minimally but
crash-safely and measures them on the same real gait payload (one
``compass_gait`` gait, ``Gait.write`` plus the per-entry attributes of the
library, about 53 kB per gait):

``v1``
    the current :class:`~gaitopt.library.store.LibraryWriter` (copy, append,
    fsync, rename the whole file); capped (``--v1-cap`` gaits or
    ``--v1-seconds``), the rest extrapolated (labelled as such).
``shards-json-64``
    HDF5 shard files (a shard is copied, appended, fsynced and renamed while
    it holds fewer than 64 gaits and 4 MB, then a new shard starts) plus a
    JSON index (key -> shard, status, metrics) rewritten atomically on every
    commit.
``zarr``
    a Zarr v3 directory store, one group per gait (arrays and attributes
    copied from the gait's HDF5 image), each gait written to a temporary
    folder, every file fsynced, then renamed into ``gaits/`` (skipped when
    zarr >= 3 is not installed).
``sqlite-<journal>-<sync>-<limit>``
    an SQLite index (one row per grid point, the commit point) plus HDF5
    shards as above (limit 64 or 256 gaits); journal WAL or DELETE,
    synchronous FULL or NORMAL.
``sqlite-blob``
    everything in SQLite (WAL, FULL): each gait an HDF5 file image (h5py's
    in-memory file) in a blob table beside the index table.

Each design runs in its own subprocess (so that peak RSS, ``ru_maxrss``, is
its own). Columns: gaits written, wall time, mean commit time per gait over
the first and the last 1000 gaits and their ratio, the writer's peak RSS,
bytes per gait on disk (allocated blocks), files on disk, the time to open
the store and read the whole index in a fresh process, the time to read one
gait back (median of 20: index lookup, open, every array and attribute).

``--crash``: a child writes (resuming what is there) and prints its count
after each commit returns; the parent SIGKILLs it at a random moment,
``--cycles`` times, and checks after each kill that the store opens and that
every gait the child reported is present and reads (lost, corrupt).

``--readers``: a writer child writes while the parent opens the index again
and again; a snapshot is consistent when every indexed entry's gait exists
and its ``trajectory/q`` reads (shards: each shard opened once) and the five
newest gaits read completely.

The machine's load shows in every timing: compare designs within one run.

    python benchmarks/bench_store_options.py [--n 10000] [--batch 2] [--only NAME]
        [--crash] [--readers]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import resource
import shutil
import signal
import sqlite3
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from gaitopt._util.atomic import atomic_path, fsync_dir, write_text  # noqa: E402
from gaitopt._util.h5io import LIBVER, open_h5  # noqa: E402
from gaitopt._util.tables import format_table  # noqa: E402
from gaitopt.library import store  # noqa: E402

#: Grid: N points on a speed x slope grid of 100 slopes.
SLOPES = 100

#: Shard bounds: gaits, bytes.
SHARD_BYTES = 4 * 2**20


def point(i: int) -> tuple[str, dict[str, float], tuple[int, int]]:
    """The i-th grid point: its key, values and multi-index."""
    a, b = divmod(i, SLOPES)
    speed = round(0.3 + 0.001 * a, 6)
    slope = round(-0.05 + 0.001 * b, 6)
    return f"speed={speed},slope={slope}", {"speed": speed, "slope": slope}, (a, b)


def point_number(key: str) -> int:
    """The i of :func:`point`'s key."""
    values = dict(kv.split("=") for kv in key.split(","))
    a = round((float(values["speed"]) - 0.3) / 0.001)
    b = round((float(values["slope"]) + 0.05) / 0.001)
    return a * SLOPES + b


def entry(i: int, gait: Any) -> store.Entry:
    key, pt, idx = point(i)
    return store.Entry(
        key=key,
        point=pt,
        index=idx,
        gait=gait,
        status="solved",
        worker="w0",
        elapsed=1.0,
    )


def row(e: store.Entry) -> dict[str, Any]:
    """The index row of an entry (what read_index gives without the trajectories)."""
    g = e.gait
    return {
        "point": e.point,
        "index": list(e.index),
        "entry_status": e.status,
        "entry_message": e.message,
        "status": g.status,
        "success": bool(g.success),
        "cost": float(g.cost),
        "iterations": int(g.iterations),
        "elapsed": float(e.elapsed),
        "metrics": {k: float(v) for k, v in g.metrics.items()},
    }


def read_group(g: h5py.Group) -> int:
    """Read every attribute and array below an HDF5 group; return the values read."""
    n = len(dict(g.attrs))

    def visit(_name: str, obj: Any) -> None:
        nonlocal n
        n += len(dict(obj.attrs))
        if isinstance(obj, h5py.Dataset):
            obj[()]
            n += 1

    g.visititems(visit)
    return n


def fsync_file(path: Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def disk(root: Path) -> tuple[int, int]:
    """Files and allocated bytes below ``root``."""
    files = used = 0
    for d, _dirs, names in os.walk(root):
        for name in names:
            files += 1
            with contextlib.suppress(FileNotFoundError):
                used += os.stat(os.path.join(d, name)).st_blocks * 512
    return files, used


# ---------------------------------------------------------------------------------------------
# Designs


class Design:
    """A store under ``root``: one writer, any number of readers."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def open_writer(self, header: dict[str, Any]) -> int:
        """Prepare to write (resuming); return how many gaits are committed."""
        raise NotImplementedError

    def commit(self, entries: list[store.Entry]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Release the writer's resources."""

    def read_index(self) -> dict[str, dict[str, Any]]:
        """Open the store and read the whole index (a fresh reader)."""
        raise NotImplementedError

    def read_gait(self, key: str, index: dict[str, dict[str, Any]]) -> int:
        """Read one gait completely; raise if it is missing or unreadable."""
        raise NotImplementedError

    def check(self, index: dict[str, dict[str, Any]]) -> int:
        """How many entries of ``index`` are missing or unreadable (a full read of each;
        designs override it with a cheaper walk)."""
        bad = 0
        for key in index:
            try:
                self.read_gait(key, index)
            except Exception:
                bad += 1
        return bad


class V1(Design):
    """The current single HDF5 file, copied on every commit."""

    def __init__(self, root: Path) -> None:
        super().__init__(root)
        self.path = root / "library.h5"

    def open_writer(self, header: dict[str, Any]) -> int:
        self.root.mkdir(parents=True, exist_ok=True)
        self.w = store.LibraryWriter(self.path)
        self.w.remove_stale()
        if self.path.exists():
            return len(store.read_index(self.path))
        self.w.start(header)
        return 0

    def commit(self, entries: list[store.Entry]) -> None:
        self.w.commit(entries)

    def read_index(self) -> dict[str, dict[str, Any]]:
        if not self.path.exists():
            return {}
        return store.read_index(self.path)

    def read_gait(self, key: str, index: dict[str, dict[str, Any]]) -> int:
        with h5py.File(self.path, "r") as fh:
            return read_group(fh["gaits"][key])


class Shards:
    """HDF5 shard files: the current shard is copied, appended, fsynced and renamed
    while it holds fewer than ``limit`` gaits and :data:`SHARD_BYTES`; then a new one
    starts. The index (committed after the shard) is the commit point: a shard may
    hold gaits the index does not list yet (a kill between the two), never less."""

    def __init__(self, folder: Path, limit: int) -> None:
        self.folder = folder
        self.limit = limit
        self.current = -1
        self.count = 0

    def path(self, shard: int) -> Path:
        return self.folder / f"shard-{shard:06d}.h5"

    def resume(self, index: dict[str, dict[str, Any]]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        for tmp in self.folder.glob(".shard-*.tmp"):
            tmp.unlink()
        shards = [r["shard"] for r in index.values()]
        if shards:
            self.current = max(shards)
            self.count = shards.count(self.current)

    def write(self, entries: list[store.Entry]) -> int:
        """Store ``entries`` in a shard (durably); return its number."""
        path = self.path(self.current) if self.current >= 0 else None
        full = (
            path is None
            or self.count + len(entries) > self.limit
            or path.stat().st_size >= SHARD_BYTES
        )
        if full:
            self.current += 1
            self.count = 0
        path = self.path(self.current)
        with atomic_path(path, keep_suffix=False) as tmp:
            if full:
                fh = open_h5(tmp, "w")
                fh.attrs["format"] = "gaitopt.library.shard"
                fh.create_group("gaits")
            else:
                shutil.copyfile(path, tmp)
                fh = open_h5(tmp, "a")
            with fh:
                for e in entries:
                    store._write_entry(fh["gaits"], e)
                fh.flush()
        self.count += len(entries)
        return self.current

    def read(self, shard: int, key: str) -> int:
        with h5py.File(self.path(shard), "r") as fh:
            return read_group(fh["gaits"][key])

    def check(self, index: dict[str, dict[str, Any]]) -> int:
        """Entries of ``index`` whose group is missing or whose ``trajectory/q`` does
        not read (each shard opened once)."""
        by_shard: dict[int, list[str]] = {}
        for key, r in index.items():
            by_shard.setdefault(r["shard"], []).append(key)
        bad = 0
        for shard, keys in by_shard.items():
            try:
                with h5py.File(self.path(shard), "r") as fh:
                    for key in keys:
                        try:
                            fh["gaits"][key]["trajectory/q"][()]
                        except Exception:
                            bad += 1
            except Exception:
                bad += len(keys)
        return bad


class ShardsJson(Design):
    """HDF5 shards plus a JSON index rewritten atomically on every commit."""

    def __init__(self, root: Path, limit: int = 64) -> None:
        super().__init__(root)
        self.shards = Shards(root / "shards", limit)
        self.index_path = root / "index.json"

    def open_writer(self, header: dict[str, Any]) -> int:
        self.root.mkdir(parents=True, exist_ok=True)
        for tmp in self.root.glob(".index.json.*.tmp*"):  # a killed commit's
            tmp.unlink()
        if self.index_path.exists():
            data = json.loads(self.index_path.read_text())
        else:
            data = {"header": header, "entries": {}}
        self.data = data
        self.shards.resume(data["entries"])
        return len(data["entries"])

    def commit(self, entries: list[store.Entry]) -> None:
        shard = self.shards.write(entries)
        for e in entries:
            self.data["entries"][e.key] = {"shard": shard, **row(e)}
        write_text(self.index_path, json.dumps(self.data, separators=(",", ":")))

    def read_index(self) -> dict[str, dict[str, Any]]:
        if not self.index_path.exists():
            return {}
        out: dict[str, dict[str, Any]] = json.loads(self.index_path.read_text())["entries"]
        return out

    def read_gait(self, key: str, index: dict[str, dict[str, Any]]) -> int:
        return self.shards.read(index[key]["shard"], key)

    def check(self, index: dict[str, dict[str, Any]]) -> int:
        return self.shards.check(index)


COLUMNS = (
    "key TEXT PRIMARY KEY, point_json TEXT, point_index TEXT, entry_status TEXT, "
    "entry_message TEXT, status TEXT, success INTEGER, cost REAL, iterations INTEGER, "
    "elapsed REAL, metrics_json TEXT"
)


def sql_row(e: store.Entry) -> tuple[Any, ...]:
    r = row(e)
    return (
        e.key,
        json.dumps(r["point"]),
        json.dumps(r["index"]),
        r["entry_status"],
        r["entry_message"],
        r["status"],
        int(r["success"]),
        r["cost"],
        r["iterations"],
        r["elapsed"],
        json.dumps(r["metrics"]),
    )


def sql_index(con: sqlite3.Connection, extra: str = "") -> dict[str, dict[str, Any]]:
    out = {}
    cur = con.execute(
        "SELECT key, point_json, point_index, entry_status, entry_message, status, success, "
        f"cost, iterations, elapsed, metrics_json{extra} FROM entries"
    )
    for r in cur:
        out[r[0]] = {
            "point": json.loads(r[1]),
            "index": tuple(json.loads(r[2])),
            "entry_status": r[3],
            "entry_message": r[4],
            "status": r[5],
            "success": bool(r[6]),
            "cost": r[7],
            "iterations": r[8],
            "elapsed": r[9],
            "metrics": json.loads(r[10]),
        }
        if extra:
            out[r[0]]["shard"] = r[11]
    return out


class SqliteShards(Design):
    """An SQLite index (one row per grid point; its transaction is the commit point)
    plus HDF5 shards."""

    def __init__(self, root: Path, journal: str, sync: str, limit: int) -> None:
        super().__init__(root)
        self.journal, self.sync = journal, sync
        self.shards = Shards(root / "shards", limit)
        self.db = root / "index.sqlite"

    def connect(self, readonly: bool = False) -> sqlite3.Connection:
        if readonly:
            con = sqlite3.connect(f"file:{self.db}?mode=ro", uri=True, timeout=30)
        else:
            con = sqlite3.connect(self.db, timeout=30)
            con.execute(f"PRAGMA journal_mode={self.journal}")
            con.execute(f"PRAGMA synchronous={self.sync}")
        return con

    def open_writer(self, header: dict[str, Any]) -> int:
        self.root.mkdir(parents=True, exist_ok=True)
        self.con = self.connect()
        with self.con:
            self.con.execute("CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT)")
            self.con.execute(f"CREATE TABLE IF NOT EXISTS entries ({COLUMNS}, shard INTEGER)")
            self.con.executemany(
                "INSERT OR IGNORE INTO meta VALUES (?, ?)",
                [(k, json.dumps(v)) for k, v in header.items()],
            )
        fsync_dir(self.root)
        index = sql_index(self.con, ", shard")
        self.shards.resume(index)
        return len(index)

    def commit(self, entries: list[store.Entry]) -> None:
        shard = self.shards.write(entries)
        with self.con:
            self.con.executemany(
                "INSERT OR REPLACE INTO entries VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(*sql_row(e), shard) for e in entries],
            )

    def close(self) -> None:
        self.con.close()

    def read_index(self) -> dict[str, dict[str, Any]]:
        if not self.db.exists():
            return {}
        con = self.connect(readonly=True)
        try:
            return sql_index(con, ", shard")
        finally:
            con.close()

    def read_gait(self, key: str, index: dict[str, dict[str, Any]]) -> int:
        return self.shards.read(index[key]["shard"], key)

    def check(self, index: dict[str, dict[str, Any]]) -> int:
        return self.shards.check(index)


def h5_image(e: store.Entry) -> bytes:
    """The entry as an HDF5 file image (h5py's in-memory file): one group ``/<key>``."""
    bio = io.BytesIO()
    with h5py.File(bio, "w", libver=LIBVER) as fh:
        store._write_entry(fh, e)
    return bio.getvalue()


class SqliteBlob(SqliteShards):
    """Everything in SQLite: the index table and a table of HDF5 file images."""

    def __init__(self, root: Path) -> None:
        super().__init__(root, "WAL", "FULL", 0)

    def open_writer(self, header: dict[str, Any]) -> int:
        self.root.mkdir(parents=True, exist_ok=True)
        self.con = self.connect()
        with self.con:
            self.con.execute("CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT)")
            self.con.execute(f"CREATE TABLE IF NOT EXISTS entries ({COLUMNS})")
            self.con.execute("CREATE TABLE IF NOT EXISTS blobs (key TEXT PRIMARY KEY, h5 BLOB)")
            self.con.executemany(
                "INSERT OR IGNORE INTO meta VALUES (?, ?)",
                [(k, json.dumps(v)) for k, v in header.items()],
            )
        fsync_dir(self.root)
        return len(sql_index(self.con))

    def commit(self, entries: list[store.Entry]) -> None:
        images = [(e.key, h5_image(e)) for e in entries]
        with self.con:
            self.con.executemany(
                "INSERT OR REPLACE INTO entries VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [sql_row(e) for e in entries],
            )
            self.con.executemany("INSERT OR REPLACE INTO blobs VALUES (?, ?)", images)

    def read_index(self) -> dict[str, dict[str, Any]]:
        if not self.db.exists():
            return {}
        con = self.connect(readonly=True)
        try:
            return sql_index(con)
        finally:
            con.close()

    def read_gait(self, key: str, index: dict[str, dict[str, Any]]) -> int:
        con = self.connect(readonly=True)
        try:
            (blob,) = con.execute("SELECT h5 FROM blobs WHERE key = ?", (key,)).fetchone()
        finally:
            con.close()
        with h5py.File(io.BytesIO(blob), "r") as fh:
            return read_group(fh[key])

    def check(self, index: dict[str, dict[str, Any]]) -> int:
        return Design.check(self, index)


def jsonable(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


class Zarr(Design):
    """A Zarr v3 directory store, one group per gait; each gait is written to a
    temporary folder, every file fsynced, and the folder renamed into ``gaits/``."""

    def __init__(self, root: Path) -> None:
        super().__init__(root)
        self.path = root / "library.zarr"
        self.tmp = root / ".tmp"

    def open_writer(self, header: dict[str, Any]) -> int:
        import zarr

        self.zarr = zarr
        self.root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir()
        if not (self.path / "gaits" / "zarr.json").exists():
            staged = self.root / ".new.zarr"
            shutil.rmtree(staged, ignore_errors=True)
            g = zarr.open_group(staged, mode="w")
            g.attrs.update({k: json.dumps(v) for k, v in header.items()})
            g.create_group("gaits")
            self.sync_tree(staged)
            os.rename(staged, self.path)
            fsync_dir(self.root)
        return sum(1 for p in (self.path / "gaits").iterdir() if p.is_dir())

    def sync_tree(self, top: Path) -> None:
        for d, _dirs, names in os.walk(top):
            for name in names:
                fsync_file(Path(d, name))
            fsync_dir(Path(d))

    def copy(self, src: h5py.Group, dst: Any) -> None:
        dst.attrs.update({k: jsonable(v) for k, v in src.attrs.items()})
        for name, obj in src.items():
            if isinstance(obj, h5py.Group):
                self.copy(obj, dst.create_group(name))
            else:
                data = obj[()]
                a = dst.create_array(
                    name, shape=data.shape, dtype=data.dtype, chunks=data.shape or None
                )
                a[...] = data

    def commit(self, entries: list[store.Entry]) -> None:
        staged = []
        for e in entries:
            with h5py.File(io.BytesIO(h5_image(e)), "r") as fh:
                where = self.tmp / e.key
                shutil.rmtree(where, ignore_errors=True)
                self.copy(fh[e.key], self.zarr.open_group(where, mode="w"))
                self.sync_tree(where)
                staged.append(where)
        gaits = self.path / "gaits"
        for where in staged:
            dest = gaits / where.name
            if dest.exists():
                shutil.rmtree(dest)
            os.rename(where, dest)
        fsync_dir(gaits)

    def read_index(self) -> dict[str, dict[str, Any]]:
        import zarr

        if not self.path.exists():
            return {}
        root = zarr.open_group(self.path, mode="r")
        out = {}
        for key, g in root["gaits"].groups():
            a = dict(g.attrs)
            out[key] = {
                "point": json.loads(a["point_json"]),
                "index": tuple(a["point_index"]),
                "entry_status": a["entry_status"],
                "status": a["status"],
                "cost": a["cost"],
                "metrics": dict(g["metrics"].attrs),
            }
        return out

    def read_gait(self, key: str, index: dict[str, dict[str, Any]]) -> int:
        import zarr

        g = zarr.open_group(self.path / "gaits" / key, mode="r")
        n = 0

        def walk(node: Any) -> None:
            nonlocal n
            n += len(dict(node.attrs))
            for _name, child in node.members():
                if isinstance(child, zarr.Array):
                    child[...]
                    n += 1 + len(dict(child.attrs))
                else:
                    walk(child)

        walk(g)
        return n


def have_zarr() -> bool:
    try:
        import zarr
    except ImportError:
        return False
    return int(zarr.__version__.split(".")[0]) >= 3


DESIGNS: dict[str, Any] = {
    "v1": V1,
    "shards-json-64": lambda r: ShardsJson(r, 64),
    "zarr": Zarr,
    "sqlite-wal-full-64": lambda r: SqliteShards(r, "WAL", "FULL", 64),
    "sqlite-wal-normal-64": lambda r: SqliteShards(r, "WAL", "NORMAL", 64),
    "sqlite-delete-full-64": lambda r: SqliteShards(r, "DELETE", "FULL", 64),
    "sqlite-wal-full-256": lambda r: SqliteShards(r, "WAL", "FULL", 256),
    "sqlite-blob": SqliteBlob,
}


# ---------------------------------------------------------------------------------------------
# Children


def load(gait_path: str) -> tuple[Any, dict[str, Any]]:
    from gaitopt.optim.gait import load_gait

    g = load_gait(gait_path)
    header = {
        "model_hash": g.model_hash,
        "robot": g.robot.to_dict(),
        "spec": g.spec.to_dict(),
        "grid": {"speed": [], "slope": []},
    }
    return g, header


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def child_measure(args: argparse.Namespace) -> None:
    """Write ``--n`` gaits with one design, then read; print the results as JSON."""
    g, header = load(args.gait)
    root = Path(args.root)
    d = DESIGNS[args.child](root)
    rss0 = rss_mb()
    start = d.open_writer(header)
    assert start == 0, f"{root} is not empty"
    cap_n, cap_s = args.n, args.max_seconds
    if args.child == "v1":
        cap_n, cap_s = min(cap_n, args.v1_cap), min(cap_s, args.v1_seconds)
    times: list[tuple[int, float]] = []  # (gaits before the commit, seconds)
    t0 = time.perf_counter()
    i = 0
    while i < cap_n and time.perf_counter() - t0 < cap_s:
        batch = [entry(j, g) for j in range(i, min(i + args.batch, cap_n))]
        t = time.perf_counter()
        d.commit(batch)
        times.append((i, time.perf_counter() - t))
        i += len(batch)
    wall = time.perf_counter() - t0
    d.close()
    rss = rss_mb()
    print(json.dumps({"n": i, "wall": wall, "commits": times, "rss0": rss0, "rss": rss}))


def child_read(args: argparse.Namespace) -> None:
    """Open the store fresh, read the index, read gaits back; print JSON."""
    d = DESIGNS[args.child](Path(args.root))
    t = time.perf_counter()
    index = d.read_index()
    t_index = time.perf_counter() - t
    keys = sorted(index)
    rng = random.Random(0)
    one = []
    for key in rng.sample(keys, min(20, len(keys))):
        t = time.perf_counter()
        d.read_gait(key, index)
        one.append(time.perf_counter() - t)
    print(json.dumps({"entries": len(index), "index": t_index, "one": statistics.median(one)}))


def child_write_forever(args: argparse.Namespace) -> None:
    """Resume the store and write until ``--n``, printing the count after each commit."""
    g, header = load(args.gait)
    d = DESIGNS[args.child](Path(args.root))
    i = d.open_writer(header)
    print(f"ready {i}", flush=True)
    while i < args.n:
        batch = [entry(j, g) for j in range(i, min(i + args.batch, args.n))]
        d.commit(batch)
        i += len(batch)
        print(i, flush=True)
    d.close()
    print("done", flush=True)


# ---------------------------------------------------------------------------------------------
# Parent


def run_child(mode: str, name: str, root: Path, args: argparse.Namespace) -> dict[str, Any]:
    cmd = [
        sys.executable,
        __file__,
        mode,
        name,
        "--root",
        str(root),
        "--gait",
        args.gait,
    ]
    cmd += ["--n", str(args.n), "--batch", str(args.batch)]
    cmd += ["--max-seconds", str(args.max_seconds), "--v1-cap", str(args.v1_cap)]
    cmd += ["--v1-seconds", str(args.v1_seconds)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode:
        raise RuntimeError(f"{name} {mode} failed:\n{out.stderr[-3000:]}")
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def per_gait_ms(commits: list[tuple[int, float]], batch: int, lo: int, hi: int) -> float:
    sel = [s for i, s in commits if lo <= i < hi]
    return 1e3 * sum(sel) / max(1, len(sel) * batch)


def measure(names: list[str], args: argparse.Namespace) -> None:
    headers = [
        "design",
        "gaits written",
        "wall [s]",
        "commit/gait first 1000 [ms]",
        "last 1000 [ms]",
        "ratio last/first",
        "peak RSS [MB]",
        "bytes/gait on disk",
        "files on disk",
        "open+index [ms]",
        "read one gait [ms]",
    ]
    rows = []
    notes = []
    for name in names:
        root = Path(args.scratch) / f"measure-{name}"
        shutil.rmtree(root, ignore_errors=True)
        w = run_child("--child", name, root, args)
        r = run_child("--read-child", name, root, args)
        n = w["n"]
        first = per_gait_ms(w["commits"], args.batch, 0, 1000)
        last = per_gait_ms(w["commits"], args.batch, max(0, n - 1000), n)
        files, used = disk(root)
        rows.append(
            [
                name,
                n,
                w["wall"],
                first,
                last,
                last / first,
                w["rss"],
                round(used / max(1, n)),
                files,
                1e3 * r["index"],
                1e3 * r["one"],
            ]
        )
        notes.append(f"{name}: RSS before the first commit {w['rss0']:.0f} MB")
        if r["entries"] != n:
            notes.append(f"{name}: index holds {r['entries']} entries, {n} written!")
        if name == "v1" and n < args.n:
            # commit cost ~ a + b * gaits in the file (a copy of the file): fit, extrapolate
            xs = np.array([i for i, _ in w["commits"]], float)
            ys = np.array([s for _, s in w["commits"]]) / args.batch
            b, a = np.polyfit(xs, ys, 1)
            at_n = a + b * args.n
            total = sum(a + b * x for x in range(0, args.n, args.batch)) * args.batch
            notes.append(
                f"v1 EXTRAPOLATED (linear fit of commit time per gait vs gaits in the file, "
                f"over its {n} gaits): {1e3 * at_n:.1f} ms per gait at {args.n} gaits, "
                f"~{total:.0f} s to write all {args.n} (a quadratic total)"
            )
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
        print(f"  measured {name}", file=sys.stderr, flush=True)
    print(
        format_table(
            headers,
            rows,
            [None, "d", ".1f", ".2f", ".2f", ".2f", ".0f", "d", "d", ".1f", ".2f"],
            title=f"Store options: {args.n} gaits, {args.batch} per commit",
        )
    )
    for note in notes:
        print(f"  {note}")


class Child:
    """A writer child and a thread that follows its reported count."""

    def __init__(self, name: str, root: Path, args: argparse.Namespace, n: int) -> None:
        cmd = [sys.executable, __file__, "--write-child", name, "--root", str(root)]
        cmd += ["--gait", args.gait, "--n", str(n), "--batch", str(args.batch)]
        self.p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        self.count = -1
        self.ready = threading.Event()
        self.done = False
        self.t = threading.Thread(target=self.follow, daemon=True)
        self.t.start()

    def follow(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            if line.startswith("ready"):
                self.count = int(line.split()[1])
                self.ready.set()
            elif line.startswith("done"):
                self.done = True
            else:
                self.count = int(line)
        self.ready.set()

    def kill(self) -> int:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.p.pid, signal.SIGKILL)
        self.p.wait()
        self.t.join()
        return self.count


def check(d: Design, keys: list[str]) -> tuple[int, int, int, str]:
    """(indexed, lost, corrupt, error) for ``keys`` that must be present and readable."""
    try:
        index = d.read_index()
    except Exception as exc:
        return 0, len(keys), 0, f"{type(exc).__name__}: {exc}"[:120]
    lost = corrupt = 0
    for key in keys:
        if key not in index:
            lost += 1
            continue
        try:
            d.read_gait(key, index)
        except Exception:
            corrupt += 1
    return len(index), lost, corrupt, ""


def crash(names: list[str], args: argparse.Namespace) -> None:
    rows = []
    for name in names:
        root = Path(args.scratch) / f"crash-{name}"
        shutil.rmtree(root, ignore_errors=True)
        rng = random.Random(args.seed)
        d = DESIGNS[name](root)
        lost = corrupt = failures = kills = 0
        errors: list[str] = []
        reported = 0
        for _ in range(args.cycles):
            c = Child(name, root, args, args.crash_n)
            c.ready.wait(120)
            time.sleep(rng.uniform(0.05, args.max_delay))
            count = c.kill()
            kills += 1
            reported = max(reported, count)
            keys = [point(i)[0] for i in range(reported)]
            _n, lo, co, err = check(d, keys)
            lost += lo
            corrupt += co
            if err:
                failures += 1
                errors.append(err)
        stale = sum(1 for p in root.rglob("*") if ".tmp" in p.name)
        indexed, lo, co, err = check(d, [point(i)[0] for i in range(reported)])
        rows.append([name, kills, reported, indexed, lost, corrupt, failures, stale])
        print(f"  crash row: {rows[-1]}", flush=True)
        for e in errors[:3]:
            print(f"  {name}: {e}")
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
        print(f"  crash-tested {name}", file=sys.stderr, flush=True)
    print(
        format_table(
            [
                "design",
                "kills",
                "reported",
                "indexed",
                "lost",
                "corrupt",
                "open failures",
                "stale tmp",
            ],
            rows,
            title=f"Crash test: SIGKILL at random moments (0.05-{args.max_delay} s after start), "
            "resume each time; lost/corrupt summed over the checks after each kill",
        )
    )


def readers(names: list[str], args: argparse.Namespace) -> None:
    rows = []
    for name in names:
        root = Path(args.scratch) / f"readers-{name}"
        shutil.rmtree(root, ignore_errors=True)
        d = DESIGNS[name](root)
        c = Child(name, root, args, args.reader_n)
        c.ready.wait(120)
        snapshots = inconsistent = errors = 0
        seen = 0
        errs: list[str] = []
        t0 = time.perf_counter()
        while not c.done and time.perf_counter() - t0 < args.reader_seconds:
            try:
                index = d.read_index()
            except Exception as exc:
                errors += 1
                errs.append(f"{type(exc).__name__}: {exc}"[:120])
                continue
            if not index:  # nothing committed yet
                time.sleep(0.01)
                continue
            bad = d.check(index)
            for key in sorted(index, key=lambda k: point_number(k))[-5:]:  # the newest
                try:
                    d.read_gait(key, index)
                except Exception as exc:
                    bad += 1
                    errs.append(f"{key}: {type(exc).__name__}: {exc}"[:120])
            snapshots += 1
            inconsistent += bad > 0
            seen = len(index)
        written = c.kill()
        rows.append([name, snapshots, seen, written, inconsistent, errors])
        for e in errs[:3]:
            print(f"  {name}: {e}")
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print(
        format_table(
            [
                "design",
                "snapshots",
                "entries in last",
                "written",
                "inconsistent",
                "open errors",
            ],
            rows,
            title="Concurrent reader, while the writer writes: open the index, check every "
            "indexed gait is there and its trajectory/q reads, read the 5 newest fully",
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000, help="gaits to write (default 10000)")
    ap.add_argument("--batch", type=int, default=2, help="gaits per commit (default 2)")
    ap.add_argument("--only", action="append", help="run only this design (repeatable)")
    ap.add_argument("--crash", action="store_true", help="run the kill -9 test")
    ap.add_argument("--readers", action="store_true", help="run the concurrent-reader test")
    ap.add_argument("--no-measure", action="store_true", help="skip the timing table")
    ap.add_argument("--cycles", type=int, default=20, help="kills per design (default 20)")
    ap.add_argument("--max-delay", type=float, default=1.5, help="latest kill [s] (1.5)")
    ap.add_argument("--crash-n", type=int, default=100000, help=argparse.SUPPRESS)
    ap.add_argument("--reader-n", type=int, default=1500, help="gaits the reader test writes")
    ap.add_argument("--reader-seconds", type=float, default=40.0)
    ap.add_argument("--max-seconds", type=float, default=400.0, help="cap per design [s]")
    ap.add_argument("--v1-cap", type=int, default=3000, help="v1: at most this many gaits")
    ap.add_argument("--v1-seconds", type=float, default=120.0, help="v1: at most this long [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scratch", default="/tmp/stores")
    ap.add_argument("--keep", action="store_true", help="keep the stores written")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--read-child", help=argparse.SUPPRESS)
    ap.add_argument("--write-child", help=argparse.SUPPRESS)
    ap.add_argument("--root", help=argparse.SUPPRESS)
    ap.add_argument("--gait", help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.child:
        return child_measure(args)
    if args.read_child:
        args.child = args.read_child
        return child_read(args)
    if args.write_child:
        args.child = args.write_child
        return child_write_forever(args)

    names = args.only or list(DESIGNS)
    for name in names:
        if name not in DESIGNS:
            sys.exit(f"--only: unknown design {name!r}; one of {', '.join(DESIGNS)}")
    if "zarr" in names and not have_zarr():
        print("  zarr: skipped (zarr >= 3 is not installed: pip install 'zarr>=3')")
        names.remove("zarr")
    Path(args.scratch).mkdir(parents=True, exist_ok=True)
    args.gait = str(Path(args.scratch) / "gait.h5")
    if not Path(args.gait).exists():
        import gaitopt
        from gaitopt import problems

        robot, spec = problems.default_problem("compass_gait")
        g = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
        g.save(args.gait)
    if not args.no_measure:
        measure(names, args)
    if args.crash:
        crash(names, args)
    if args.readers:
        readers(names, args)


if __name__ == "__main__":
    main()
