"""The gait library store: an SQLite index and HDF5 shards, in one folder.

A library (``format = "gaitopt.library"``, ``version = 2``) is a folder,
readable with plain tools (``sqlite3``, ``h5py``, ``h5ls``):

==========================  ==================================================
``index.sqlite``            the index, an SQLite database: table ``header``
                            (``name``, ``value``: ``format``, ``version``,
                            ``gaitopt_version``, ``model_hash``,
                            ``robot_json``, ``spec_json``, ``grid_json``,
                            ``stability``, ``created``) and table ``entries``,
                            one row per stored grid point (below)
``shards/NNNNNN.h5``        HDF5 files (root attributes ``format =
                            "gaitopt.library-shard"``, ``version = 2``), each
                            holding up to :data:`SHARD_GAITS` points as
                            ``/gaits/<key>`` groups in the layout of
                            :mod:`gaitopt.library.entry` (the whole
                            ``gaitopt.gait`` schema, and the stability)
``writer.lock``             locked (``flock``) by the one process writing
==========================  ==================================================

Table ``entries``: ``key`` (primary key, ``speed=0.5,slope=-0.05``), one
``REAL`` column per grid axis (``speed``, ``step_length``, ``slope``),
``point_json``, ``point_index`` (a JSON list), ``entry_status`` (``solved``,
``failed`` or ``error``), ``entry_message``, ``status``, ``message``
(the gait's), ``success`` (0 or 1), ``cost``, ``iterations``, ``elapsed`` (s),
``worker``, ``metrics_json`` (the gait's metrics; a number that is not finite
is ``null``), ``stability_json`` (the stability attributes, or ``NULL``),
``shard`` (the file in ``shards/`` holding the gait), ``seq`` (the commit that
stored it) and ``committed`` (UTC). For example ``sqlite3 lib/index.sqlite
"SELECT speed, cost FROM entries WHERE entry_status = 'solved'"``.

Commits (:class:`LibraryWriter`): the gaits waiting are first added to the
current shard -- a copy of it in ``shards/``, appended, fsynced and renamed
over it (:func:`gaitopt._util.atomic.atomic_path`), or a new shard once it
holds :data:`SHARD_GAITS` points or :data:`SHARD_BYTES` -- and then their rows
are inserted in one SQLite transaction (rollback journal, ``synchronous =
FULL``). A commit therefore copies at most one shard, whatever the library's
size, and the writer keeps nothing of the gaits it stored. A point is
committed when its row is: a run killed at any moment (SIGKILL included)
leaves every committed point readable, because a shard only ever grows and is
replaced whole. A shard may hold groups whose rows were never committed (a
kill between the two steps); they are not part of the library, and the next
run solves those points again.

Readers (:class:`gaitopt.library.GaitLibrary`) read the index in one SQLite
read transaction, a consistent snapshot that a writer can extend while they
read: every gait of the snapshot stays readable, since shards only grow. The
index is checked when it is read (its tables, every row's types and values),
and a shard is only opened under ``shards/``, by a name the index gives
(``NNNNNN.h5``), as a regular file that is not a symbolic link.

A new library appears with its first committed gait (built in a temporary
folder ``.<name>.<random>.tmp`` beside it, then renamed), not before: a run
that fails before any result leaves nothing. ``overwrite`` keeps the old
library until then.

Version-1 libraries (one HDF5 file, :mod:`gaitopt.library.store_v1`) are
read as well; :func:`migrate` converts one (``gaitopt library migrate``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import sqlite3
import stat
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util.atomic import atomic_path, current_umask, fsync_dir
from .._version import __version__
from .entry import (
    DECODE_ERRORS,
    ENTRY_STATUSES,
    Entry,
    EntryStatus,
    _mapping,
    entry_status,
    read_row,
    store_entry,
)
from .grid import AXES

if TYPE_CHECKING:
    import h5py

__all__ = [
    "ENTRY_STATUSES",
    "INDEX_NAME",
    "LIBRARY_FORMAT_VERSION",
    "SHARD_BYTES",
    "SHARD_GAITS",
    "Entry",
    "EntryStatus",
    "LibraryWriter",
    "Store",
    "is_library_folder",
    "migrate",
    "open_store",
    "read_header",
    "read_index",
]

LIBRARY_FORMAT_VERSION = 2
INDEX_NAME = "index.sqlite"
SHARD_DIR = "shards"
LOCK_NAME = "writer.lock"
#: The most points a shard holds, and the size past which a new shard starts: a
#: commit copies at most one shard.
SHARD_GAITS = 64
SHARD_BYTES = 8 * 2**20
SHARD_FORMAT = "gaitopt.library-shard"
_SHARD_NAME = re.compile(r"[0-9]{6}\.h5")
#: The longest an index query may run before it is abandoned, s (a crafted index
#: must not hang a reader).
QUERY_TIMEOUT = 60.0
#: How many SQLite VM steps pass between checks of a reader's budget.
_PROGRESS_STEPS = 100_000
#: How long a reader or the writer waits for the other's lock on the index, s.
BUSY_TIMEOUT = 30.0

#: Writes one point's group into a shard's ``/gaits``: returns the group and its
#: index row (None: read it from the group).
_Write = Callable[[Any], tuple[Any, "dict[str, Any] | None"]]
_Items = Sequence[tuple[str, _Write]]

_HEADER_TEXT = ("format", "gaitopt_version", "model_hash", "stability", "created")
_COLUMNS = (
    "key",
    "seq",
    "point_json",
    "point_index",
    "entry_status",
    "entry_message",
    "status",
    "message",
    "success",
    "cost",
    "iterations",
    "elapsed",
    "worker",
    "metrics_json",
    "stability_json",
    "shard",
    "committed",
)
_SQL_TYPES = {
    "key": "TEXT PRIMARY KEY NOT NULL",
    "seq": "INTEGER NOT NULL",
    "success": "INTEGER NOT NULL",
    "cost": "REAL",
    "iterations": "INTEGER NOT NULL",
    "elapsed": "REAL",
    "stability_json": "TEXT",
}


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _json_safe(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _dumps(value: Any) -> str:
    """Metrics and stability as standard JSON (a number that is not finite: null)."""
    return json.dumps(_json_safe(value), allow_nan=False)


def _real(value: Any) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


# ------------------------------------------------------------------ writer
class LibraryWriter:
    """The single writer of a library (see the module docstring).

    Parameters
    ----------
    path : path-like
        The library's folder.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.commits = 0
        self.commit_time = 0.0
        self._header: dict[str, Any] | None = None
        self._db: sqlite3.Connection | None = None
        self._lock: int | None = None
        self._axes: tuple[str, ...] = ()
        self._shard = ""  # the current shard's name
        self._shard_rows = 0  # the rows that point to it
        self._seq = 0

    # -------------------------------------------------------- lifecycle
    def remove_stale(self) -> int:
        """Delete what a killed run left behind (temporary folders beside the
        library, temporary shard files in it); return how many."""
        n = 0
        for tmp in self.path.parent.glob(f".{self.path.name}.*.tmp"):
            with contextlib.suppress(OSError):
                if tmp.is_dir() and not tmp.is_symlink():
                    shutil.rmtree(tmp)
                else:
                    tmp.unlink()
                n += 1
        shards = self.path / SHARD_DIR
        if shards.is_dir() and not shards.is_symlink():
            for tmp in shards.glob(".*.tmp"):
                with contextlib.suppress(OSError):
                    tmp.unlink()
                    n += 1
        return n

    def start(self, header: dict[str, Any]) -> None:
        """Begin a new library with ``header``: it is written (replacing any library
        or file at the path) by the first :meth:`commit`, together with its gaits."""
        self.close()
        self._header = dict(header)

    def create(self, header: dict[str, Any]) -> None:
        """Write a new, empty library with ``header`` now (replacing any)."""
        self.start(header)
        self._create([])

    def close(self) -> None:
        """Close the index and release the writer's lock."""
        if self._db is not None:
            self._db.close()
            self._db = None
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def __enter__(self) -> LibraryWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _open(self) -> sqlite3.Connection:
        """Open an existing library for appending: lock it, read where to write."""
        if self._db is not None:
            return self._db
        store = open_store(self.path)
        if not isinstance(store, Store):
            raise ValueError(
                f"{self.path}: a version-1 library file; convert it first with "
                f"`gaitopt library migrate {self.path} --out NEW` (gaitopt.library.store.migrate)"
            )
        self._lock = _take_lock(self.path)
        db = _connect(self.path / INDEX_NAME, readonly=False)
        self._axes = tuple(store.header["grid"])
        last = db.execute(
            "SELECT shard, COUNT(*) FROM entries GROUP BY shard ORDER BY shard DESC LIMIT 1"
        ).fetchone()
        self._shard, self._shard_rows = (last[0], int(last[1])) if last else ("", 0)
        self._seq = int(db.execute("SELECT COALESCE(MAX(seq), 0) FROM entries").fetchone()[0])
        self._db = db
        return db

    # ---------------------------------------------------------- commits
    def commit(self, entries: list[Entry]) -> None:
        """Store ``entries`` (one shard append, then one index transaction; the first
        commit after :meth:`start` writes the new library with them)."""
        if not entries:
            return
        t0 = time.perf_counter()
        items = [(e.key, _entry_writer(e)) for e in entries]
        if self._header is not None:
            self._create(items)
        else:
            self._append(items)
        self.commits += 1
        self.commit_time += time.perf_counter() - t0

    def _append(self, items: _Items) -> None:
        db = self._open()
        name = self._shard
        shard_path = self.path / SHARD_DIR / name if name else None
        full = (
            shard_path is None
            or self._shard_rows + len(items) > SHARD_GAITS
            or not shard_path.is_file()
            or shard_path.stat().st_size >= SHARD_BYTES
        )
        if full:
            number = int(name[:6]) + 1 if name else 0
            name, self._shard_rows = f"{number:06d}.h5", 0
        rows = _write_shard(self.path / SHARD_DIR / name, items, append=not full)
        self._seq += 1
        _insert(db, self._axes, rows, name, self._seq)
        self._shard = name
        self._shard_rows += len(items)

    def _create(self, items: _Items) -> None:
        """Build the library in a temporary folder, then rename it into place."""
        header = self._header
        assert header is not None
        parent = self.path.parent
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{self.path.name}.", suffix=".tmp"))
        try:
            os.chmod(tmp, 0o777 & ~current_umask())
            (tmp / SHARD_DIR).mkdir()
            axes = tuple(header["grid"])
            db = _connect(tmp / INDEX_NAME, readonly=False, create=True)
            try:
                _create_tables(db, header, axes)
                if items:
                    rows = _write_shard(tmp / SHARD_DIR / "000000.h5", items, append=False)
                    _insert(db, axes, rows, "000000.h5", 1)
            finally:
                db.close()
            os.chmod(tmp / INDEX_NAME, 0o666 & ~current_umask())
            _fsync_file(tmp / INDEX_NAME)
            fsync_dir(tmp / SHARD_DIR)
            fsync_dir(tmp)
            _replace_folder(tmp, self.path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self._header = None
        self._shard, self._shard_rows, self._seq = (
            ("000000.h5", len(items), 1) if items else ("", 0, 0)
        )


def _entry_writer(e: Entry) -> _Write:
    def write(gaits: h5py.Group) -> tuple[h5py.Group, dict[str, Any] | None]:
        return store_entry(gaits, e)

    return write


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def _replace_folder(tmp: Path, path: Path) -> None:
    """Rename the finished folder ``tmp`` to ``path``; anything at ``path`` is moved
    aside first and removed after."""
    old = None
    if path.exists() or path.is_symlink():
        old = path.parent / f".{path.name}.{os.getpid()}-{time.monotonic_ns()}.old.tmp"
        os.rename(path, old)
    os.rename(tmp, path)
    fsync_dir(path.parent)
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink()


def _take_lock(path: Path) -> int:
    """The writer's lock on a library (released when the process dies)."""
    import fcntl

    lock = path / LOCK_NAME
    if lock.is_symlink():
        raise ValueError(f"{lock}: is a symbolic link; refused")
    fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise ValueError(
            f"{path}: another process is writing this library; wait for it to finish "
            "(or stop it), then resume"
        ) from None
    return fd


def _create_tables(db: sqlite3.Connection, header: dict[str, Any], axes: Sequence[str]) -> None:
    for a in axes:
        if a not in AXES:
            raise ValueError(f"grid: unknown axis {a!r}")
    cols = [f"{_quote(c)} {_SQL_TYPES.get(c, 'TEXT NOT NULL')}" for c in _COLUMNS]
    cols[1:1] = [f"{_quote(a)} REAL NOT NULL" for a in axes]
    with db:
        db.execute("CREATE TABLE header (name TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL)")
        db.execute(f"CREATE TABLE entries ({', '.join(cols)})")
        values = {
            "format": "gaitopt.library",
            "version": str(LIBRARY_FORMAT_VERSION),
            "gaitopt_version": __version__,
            "model_hash": header["model_hash"],
            "stability": header.get("stability", ""),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "shard_gaits": str(SHARD_GAITS),
            # As the gait files store them (JSON, infinite bounds as Infinity).
            **{
                f"{k}_json": json.dumps(header[k], allow_nan=True)
                for k in ("robot", "spec", "grid")
            },
        }
        db.executemany("INSERT INTO header VALUES (?, ?)", sorted(values.items()))


def _write_shard(path: Path, items: _Items, append: bool) -> list[dict[str, Any]]:
    """Add the groups to the shard at ``path`` atomically (copy, append, fsync, rename);
    return their index rows."""
    from .._util.h5io import open_h5, write_attrs

    rows = []
    with atomic_path(path, keep_suffix=False) as tmp:
        if append:
            shutil.copyfile(path, tmp)
        with open_h5(tmp, "a" if append else "w") as fh:
            if not append:
                write_attrs(
                    fh,
                    {
                        "format": SHARD_FORMAT,
                        "version": LIBRARY_FORMAT_VERSION,
                        "gaitopt_version": __version__,
                    },
                )
            gaits = fh.require_group("gaits")
            for key, write in items:
                g, row = write(gaits)
                row = read_row(g) if row is None else row
                row["key"] = key
                rows.append(row)
            fh.flush()
    return rows


def _insert(
    db: sqlite3.Connection, axes: Sequence[str], rows: list[dict[str, Any]], shard: str, seq: int
) -> None:
    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    names = [*axes, *_COLUMNS]
    sql = (
        f"INSERT OR REPLACE INTO entries ({', '.join(map(_quote, names))}) "
        f"VALUES ({', '.join('?' * len(names))})"
    )
    values = []
    for r in rows:
        st = r["stability"]
        values.append(
            (
                *[float(r["point"][a]) for a in axes],
                r["key"],
                seq,
                _dumps(r["point"]),
                _dumps(list(r["index"])),
                r["entry_status"],
                r["entry_message"],
                r["status"],
                r["message"],
                int(bool(r["success"])),
                _real(r["cost"]),
                int(r["iterations"]),
                _real(r["elapsed"]),
                r["worker"],
                _dumps(r["metrics"]),
                None if st is None else _dumps(st),
                shard,
                now,
            )
        )
    with db:
        db.executemany(sql, values)


# ------------------------------------------------------------------ reading
def _arm(db: sqlite3.Connection) -> None:
    """Abandon a reader's statement that runs longer than :data:`QUERY_TIMEOUT` from
    now (a crafted index must not hang a reader; the writer's own is not limited)."""
    deadline = time.monotonic() + QUERY_TIMEOUT
    db.set_progress_handler(lambda: int(time.monotonic() > deadline), _PROGRESS_STEPS)


def _connect(path: Path, readonly: bool, create: bool = False) -> sqlite3.Connection:
    """An SQLite connection; a reader's queries have a bounded time (:func:`_arm`)."""
    if not create:
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: no such file") from None
        if stat.S_ISLNK(st.st_mode) or not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{path}: is not a regular file (a link or a device); refused")
    # A reader opens read-only by URI only where it cannot write: a writer killed
    # mid-commit leaves a hot journal that the next opener must roll back (SQLite
    # does it on the first read), and ``query_only`` keeps readers from writing.
    ro = readonly and not create and not os.access(path, os.W_OK)
    uri = path.absolute().as_uri() + ("?mode=ro" if ro else "")
    # Transactions by ``with db:`` (DEFERRED).
    db = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT, isolation_level="DEFERRED")
    db.execute("PRAGMA trusted_schema = OFF")
    if readonly:
        _arm(db)
        db.execute("PRAGMA query_only = ON")
    if not readonly:
        db.execute("PRAGMA journal_mode = DELETE")
        db.execute("PRAGMA synchronous = FULL")
    return db


def _damaged(path: Path, where: str, exc: BaseException) -> ValueError:
    msg = str(exc)
    if msg.startswith(str(path)):
        return ValueError(msg)
    return ValueError(f"{path}: damaged library: {where}: {msg or type(exc).__name__}")


def _text(value: Any, what: str) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{what} must be text, got {type(value).__name__}")
    return value


def _int(value: Any, what: str, lo: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ValueError(f"{what} must be an integer >= {lo}, got {value!r}")
    return value


def _float(value: Any, what: str) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    return float(value)


def _json(value: Any, what: str) -> Any:
    try:
        return json.loads(_text(value, what))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} is not valid JSON ({exc})") from None
    except RecursionError:
        raise ValueError(f"{what} is nested too deeply to be read") from None


def _numbers(value: Any, what: str) -> dict[str, Any]:
    out = _mapping(value, what)
    for k, v in out.items():
        if v is None:
            out[k] = math.nan
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{what}[{k!r}] must be a number, got {v!r}")
    return out


class Store:
    """The read side of a version-2 library (see the module docstring).

    Every method reads the index afresh (a writer may be extending it); each
    call sees one consistent snapshot.
    """

    version = LIBRARY_FORMAT_VERSION

    def __init__(self, path: Path) -> None:
        self.path = path
        self.index_path = path / INDEX_NAME
        self.header = self._read_header()

    @contextlib.contextmanager
    def _db(self) -> Iterator[sqlite3.Connection]:
        db = None
        try:
            db = _connect(self.index_path, readonly=True)
            yield db
        except sqlite3.OperationalError as exc:
            if str(exc) == "interrupted":
                raise ValueError(
                    f"{self.path}: reading {INDEX_NAME} took longer than {QUERY_TIMEOUT:g} s; "
                    "refused (a damaged or crafted index)"
                ) from None
            raise _damaged(self.path, INDEX_NAME, exc) from None
        except sqlite3.Error as exc:
            raise _damaged(self.path, INDEX_NAME, exc) from None
        finally:
            if db is not None:
                db.close()

    def _read_header(self) -> dict[str, Any]:
        with self._db() as db:
            # One read transaction: the file cannot change between the two looks.
            db.execute("BEGIN")
            pages = int(db.execute("PRAGMA page_count").fetchone()[0])
            page_size = int(db.execute("PRAGMA page_size").fetchone()[0])
            size = os.stat(self.index_path).st_size
            if size < pages * page_size:
                # SQLite reads the missing pages as empty: rows would silently vanish.
                raise ValueError(
                    f"{self.path}: damaged library: {INDEX_NAME} is truncated ({size} bytes, "
                    f"its header says {pages} pages of {page_size} bytes)"
                )
            tables = {
                name: (kind, sql)
                for kind, name, sql in db.execute("SELECT type, name, sql FROM sqlite_master")
            }
            for name in ("header", "entries"):
                if tables.get(name, ("", ""))[0] != "table":
                    raise ValueError(
                        f"{self.path}: damaged library: {INDEX_NAME} has no table {name!r}"
                    )
            extra = [
                n
                for n, (kind, _) in tables.items()
                if n not in ("header", "entries") and not n.startswith("sqlite_autoindex_")
            ]
            if extra:
                raise ValueError(
                    f"{self.path}: damaged library: {INDEX_NAME} holds objects gaitopt does "
                    f"not write ({', '.join(sorted(extra))}); refused"
                )
            raw = dict(db.execute("SELECT name, value FROM header").fetchall())
            columns = [r[1] for r in db.execute("PRAGMA table_info(entries)")]
        try:
            if raw.get("format") != "gaitopt.library":
                raise ValueError(
                    f"{self.path}: not a gaitopt.library (format is {raw.get('format')!r})"
                )
            version = raw.get("version")
            if not isinstance(version, str) or not version.isdigit():
                raise ValueError(f"version must be an integer, got {version!r}")
            if not 2 <= int(version) <= LIBRARY_FORMAT_VERSION:
                raise ValueError(  # newer, not damaged: named as such
                    f"{self.path}: library version {version} is not supported (this gaitopt "
                    f"reads 1 to {LIBRARY_FORMAT_VERSION})"
                )
            out: dict[str, Any] = {k: _text(raw.get(k), k) for k in _HEADER_TEXT}
            out["version"] = int(version)
            for k in ("robot", "spec", "grid"):
                out[k] = _mapping(_json(raw.get(f"{k}_json"), f"{k}_json"), f"{k}_json")
            axes = list(out["grid"])
            missing = [c for c in (*axes, *_COLUMNS) if c not in columns]
            if missing:
                raise ValueError(f"the entries table lacks the columns {', '.join(missing)}")
        except DECODE_ERRORS as exc:
            raise _damaged(self.path, "the header", exc) from None
        self._axes = tuple(axes)
        return out

    # -------------------------------------------------------------- rows
    def _decode(self, values: Sequence[Any]) -> tuple[str, dict[str, Any]]:
        d = dict(zip(_COLUMNS, values[len(self._axes) :]))
        key = d.get("key")
        try:
            key = _text(key, "key")
            point = _numbers(_json(d["point_json"], "point_json"), "point_json")
            if sorted(point) != sorted(self._axes):
                raise ValueError(f"has the axes {sorted(point)}, not the grid's {list(self._axes)}")
            for a, v in zip(self._axes, values):
                if _float(v, a) != point[a] or not math.isfinite(point[a]):
                    raise ValueError(f"{a} is {v!r}, but point_json says {point[a]!r}")
            index = self._point_index(d["point_index"], [point[a] for a in self._axes])
            status = entry_status(d["entry_status"])
            success = _int(d["success"], "success")
            if success > 1:
                raise ValueError(f"success must be 0 or 1, got {success}")
            stab = d["stability_json"]
            stability = None
            if stab is not None:
                stability = _mapping(_json(stab, "stability_json"), "stability_json")
                for k, v in stability.items():  # a number that was not finite
                    if v is None:
                        stability[k] = math.nan
                for k in ("max_abs", "period"):
                    if k in stability:
                        stability[k] = _float(stability[k], f"stability_json[{k!r}]")
            shard = _text(d["shard"], "shard")
            if not _SHARD_NAME.fullmatch(shard):
                raise ValueError(f"shard must be a name NNNNNN.h5, got {shard!r}")
            row = {
                "point": point,
                "index": index,
                "entry_status": status,
                "entry_message": _text(d["entry_message"], "entry_message"),
                "message": _text(d["message"], "message"),
                "status": _text(d["status"], "status"),
                "success": bool(success),
                "cost": _float(d["cost"], "cost"),
                "iterations": _int(d["iterations"], "iterations"),
                "elapsed": _float(d["elapsed"], "elapsed"),
                "worker": _text(d["worker"], "worker"),
                "metrics": _numbers(_json(d["metrics_json"], "metrics_json"), "metrics_json"),
                "stability": stability,
                "shard": shard,
            }
        except DECODE_ERRORS as exc:
            raise _damaged(self.path, f"{INDEX_NAME}: entry {key!r}", exc) from None
        return key, row

    def _point_index(self, raw: Any, point: Sequence[float]) -> tuple[int, ...]:
        """A row's ``point_index``: a JSON list of one integer >= 0 per axis, inside the
        grid, where the grid's values are the row's ``point`` (in axis order)."""
        index = _json(raw, "point_index")
        if not isinstance(index, list) or len(index) != len(self._axes):
            raise ValueError(f"point_index must be a list of {len(self._axes)} integers")
        out = tuple(_int(i, "point_index[]") for i in index)
        grid = self.header["grid"]
        for j, (axis, i) in enumerate(zip(self._axes, out)):
            n = len(grid[axis]) if isinstance(grid.get(axis), list) else 0
            if i >= n:
                raise ValueError(f"point_index[{j}] is {i}, outside the {axis} axis (0 to {n - 1})")
            if grid[axis][i] != point[j]:
                raise ValueError(
                    f"{axis} is {point[j]!r}, but the grid's value at point_index[{j}] = {i} "
                    f"is {grid[axis][i]!r}"
                )
        return out

    def _select(self) -> str:
        return f"SELECT {', '.join(map(_quote, (*self._axes, *_COLUMNS)))} FROM entries"

    def rows(self, batch: int = 4096) -> Iterator[tuple[str, dict[str, Any]]]:
        """Every stored point's row, streamed in batches (one snapshot)."""
        with self._db() as db:
            cur = db.execute(self._select())
            while chunk := cur.fetchmany(batch):
                for values in chunk:
                    yield self._decode(values)
                _arm(db)  # the budget is per batch, not for a slow consumer

    def row(self, key: str) -> dict[str, Any] | None:
        """One point's row, or None."""
        with self._db() as db:
            values = db.execute(f"{self._select()} WHERE key = ?", (key,)).fetchone()
        return None if values is None else self._decode(values)[1]

    def columns(self) -> tuple[list[str], np.ndarray, np.ndarray, list[str]]:
        """The compact index of one snapshot: keys, points (n x axes), multi-indices
        (n x axes) and entry statuses (checked, without the metrics)."""
        d = len(self._axes)
        keys: list[str] = []
        pts: list[Any] = []
        idx: list[Any] = []
        status: list[str] = []
        sql = (
            f"SELECT key, {', '.join(map(_quote, self._axes)) or 'NULL'}, point_index, "
            "entry_status FROM entries"
        )
        with self._db() as db:
            for values in db.execute(sql):
                key = values[0]
                try:
                    key = _text(key, "key")
                    p = [_float(v, a) for a, v in zip(self._axes, values[1 : 1 + d])]
                    if not all(math.isfinite(v) for v in p):
                        raise ValueError(f"the point {p} is not finite")
                    idx.append(self._point_index(values[-2], p))
                    entry_status(values[-1])
                except DECODE_ERRORS as exc:
                    raise _damaged(self.path, f"{INDEX_NAME}: entry {key!r}", exc) from None
                keys.append(key)
                pts.append(p)
                status.append(values[-1])
        points = np.asarray(pts, float).reshape(len(keys), d)
        return keys, points, np.asarray(idx, np.int64).reshape(len(keys), d), status

    @contextlib.contextmanager
    def group(self, key: str, row: dict[str, Any] | None = None) -> Iterator[tuple[Any, str]]:
        """The stored HDF5 group of one point, and its location for messages."""
        from .._util.h5io import read_h5

        row = row if row is not None else self.row(key)
        if row is None:
            raise KeyError(f"{self.path}: no point {key!r}")
        shards = self.path / SHARD_DIR
        shard = shards / row["shard"]
        for p in (shards, shard):
            if p.is_symlink():
                raise ValueError(f"{p}: is a symbolic link; refused")
        where = f"{shard}:/gaits/{key}"
        if not shard.exists():
            raise ValueError(f"{shard}: missing (the index lists {key!r} in it); damaged library")
        with read_h5(shard, within=f"/gaits/{key}") as fh:  # checks what is read
            gaits = fh.get("gaits")
            if gaits is None or key not in gaits:
                raise ValueError(f"{where}: missing (the index lists it); damaged library")
            yield gaits[key], where


class StoreV1:
    """The read side of a version-1 library file (the same methods as :class:`Store`)."""

    version = 1

    def __init__(self, path: Path) -> None:
        from .._util.h5io import read_h5
        from .store_v1 import header_of, index_of

        self.path = path
        with read_h5(path) as fh:
            self.header = header_of(fh, path)
            self._index = index_of(fh, path)
        self._axes = tuple(self.header["grid"])

    def rows(self, batch: int = 4096) -> Iterator[tuple[str, dict[str, Any]]]:
        yield from self._index.items()

    def row(self, key: str) -> dict[str, Any] | None:
        return self._index.get(key)

    def columns(self) -> tuple[list[str], np.ndarray, np.ndarray, list[str]]:
        keys = list(self._index)
        d = len(self._axes)
        for k in keys:
            point = self._index[k]["point"]
            if set(point) != set(self._axes):
                raise ValueError(
                    f"{self.path}: damaged library file: /gaits/{k} has the axes "
                    f"{sorted(point)}, not the grid's {list(self._axes)}"
                )
        pts = np.asarray(
            [[self._index[k]["point"][a] for a in self._axes] for k in keys], float
        ).reshape(len(keys), d)
        rows = [self._index[k]["index"] for k in keys]
        idx = (
            np.asarray(rows, np.int64).reshape(len(keys), -1)
            if keys
            else np.zeros((0, d), np.int64)
        )
        return keys, pts, idx, [self._index[k]["entry_status"] for k in keys]

    @contextlib.contextmanager
    def group(self, key: str, row: dict[str, Any] | None = None) -> Iterator[tuple[Any, str]]:
        from .._util.h5io import read_h5

        if key not in self._index:
            raise KeyError(f"{self.path}: no point {key!r}")
        with read_h5(self.path) as fh:
            yield fh["gaits"][key], f"{self.path}:/gaits/{key}"


def is_library_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a library's index (a link in its place counts: opening
    the library then refuses the link, naming it)."""
    return os.path.lexists(folder / INDEX_NAME)


def open_store(path: str | os.PathLike[str]) -> Store | StoreV1:
    """The library at ``path``: a version-2 folder or a version-1 file.

    Raises
    ------
    FileNotFoundError
        Nothing at ``path``.
    ValueError
        Not a library, or a damaged one, naming the file.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file or library folder") from None
    except OSError as exc:
        raise OSError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        if not is_library_folder(path):
            raise ValueError(f"{path}: not a gaitopt library folder (it has no {INDEX_NAME})")
        return Store(path)
    return StoreV1(path)


def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A library's header: ``format``, ``version``, ``model_hash``, ``stability``,
    ``created``, and ``robot``, ``spec`` and ``grid`` decoded (either version).

    Raises
    ------
    ValueError
        A damaged library or header, naming the file.
    """
    return open_store(path).header


def read_index(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per stored point (by key): its values, index, entry status and message, the
    gait's status and a few metrics (without reading the trajectories; either
    version).

    Raises
    ------
    ValueError
        A damaged library or entry, naming the file (and the entry).
    """
    return dict(open_store(path).rows())


# ---------------------------------------------------------------- migration
def migrate(
    source: str | os.PathLike[str], out: str | os.PathLike[str], *, overwrite: bool = False
) -> Path:
    """Convert a version-1 library file into a version-2 library folder.

    The source is read and checked whole first, then copied group by group
    (the gaits and their stability unchanged) into shards of
    :data:`SHARD_GAITS` points, and the index written; the new library
    appears complete, or not at all, and the source is not changed.

    Parameters
    ----------
    source : path-like
        The version-1 file.
    out : path-like
        The new library's folder.
    overwrite : bool
        Replace a library at ``out`` (otherwise an existing ``out`` is an error).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ValueError
        ``source`` is not a version-1 library (or is damaged), or ``out``
        exists without ``overwrite``, or is ``source``.
    """
    from .._util.h5io import read_h5

    src, dst = Path(source), Path(out)
    if not isinstance(overwrite, (bool, np.bool_)):
        raise ValueError(f"overwrite: must be True or False, got {overwrite!r}")
    store = open_store(src)
    if not isinstance(store, StoreV1):
        raise ValueError(f"{src}: already a version-{store.version} library; nothing to migrate")
    if dst.absolute() == src.absolute():
        raise ValueError(f"{dst}: is the source; give another folder for the new library")
    if (dst.exists() or dst.is_symlink()) and not overwrite:
        raise ValueError(f"{dst}: exists; pass overwrite=True (--overwrite) to replace it")
    keys = sorted(store._index, key=lambda k: store._index[k]["index"])
    dst.parent.mkdir(parents=True, exist_ok=True)
    # Built whole under a temporary name beside ``out``, then renamed into place.
    staging = dst.parent / f".{dst.name}.{os.getpid()}-{time.monotonic_ns()}.tmp"
    inner = LibraryWriter(staging)
    inner.start(dict(store.header))
    with read_h5(src) as fh:
        gaits = fh["gaits"]

        def copier(key: str) -> _Write:
            def copy(dest: h5py.Group) -> tuple[h5py.Group, None]:
                if key in dest:
                    del dest[key]
                dest.copy(gaits[key], dest, name=key)
                return dest[key], None

            return copy

        items = [(k, copier(k)) for k in keys]
        try:
            inner._create(items[:SHARD_GAITS])
            for i in range(SHARD_GAITS, len(items), SHARD_GAITS):
                inner._append(items[i : i + SHARD_GAITS])
            inner.close()
            (staging / LOCK_NAME).unlink(missing_ok=True)
            _replace_folder(staging, dst)
        except BaseException:
            inner.close()
            shutil.rmtree(staging, ignore_errors=True)
            raise
    return dst
