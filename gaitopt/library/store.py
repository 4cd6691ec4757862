"""The gait library's HDF5 file: schema, crash-safe commits, and the index.

Schema (``format = "gaitopt.library"``, ``version = 1``), readable with plain
h5py:

==============================  ==============================================
``/`` attributes                ``format``, ``version``, ``gaitopt_version``,
                                ``model_hash`` (the base model's),
                                ``robot_json`` (the base robot),
                                ``spec_json`` (the base GaitSpec),
                                ``grid_json`` (axis name to values),
                                ``stability`` (the controller of the
                                stability analysis, or ``""``), ``created``
``/gaits/<key>``                one group per grid point, named by its
                                values (``speed=0.5,slope=-0.05``)
``/gaits/<key>`` attributes     ``point_json`` (the point's values),
                                ``point_index`` (its multi-index),
                                ``entry_status`` (:data:`ENTRY_STATUSES`:
                                ``solved``, ``failed`` or ``error``),
                                ``entry_message``, ``worker``,
                                ``elapsed`` (s), and -- unless ``error``
                                (no gait was produced) -- the whole
                                ``gaitopt.gait`` schema of
                                :mod:`gaitopt.optim.gait` (status, metrics,
                                solver statistics, trajectories, Bezier
                                coefficients, model hash)
``/gaits/<key>/stability``      (with a stability check) the gait's
                                stability report, the ``/stability`` group
                                of :mod:`gaitopt.optim.stability`:
                                attributes ``status``, ``message``,
                                ``stable``, ``controller``, ``method``,
                                ``radius``, ``max_abs``, ``delta2``,
                                ``period``, ...; dataset ``eigenvalues``
                                (complex128)
==============================  ==============================================

Crash safety: every commit copies the file to a temporary file in the same
folder (``.<name>.<random>.tmp``), adds the new gaits there, flushes and
fsyncs it, and renames it over the library (an atomic step on POSIX file
systems; :func:`gaitopt._util.atomic.atomic_path` does the staging). A run killed at any
moment (SIGKILL included) leaves the last committed file, which opens and
holds every gait committed before the kill, and at most a stale temporary
file, which the next run removes. A commit costs a copy of the file (about
10 ms per 10 MB here); the writer commits every result that is waiting at
once, so commits never hold the workers up.

A new library file appears with its first committed gait (header and gaits
in one step), not before: a run that fails before any result (a Dask
scheduler that does not answer, an interrupt during start-up) leaves no file,
and the same command can simply be run again. ``overwrite`` likewise keeps
the old file until the first new gait replaces it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

from .._util.atomic import atomic_path
from .._util.h5io import (
    open_h5,
    read_attrs,
    read_h5,
    read_json,
    require_format,
    write_array,
    write_attrs,
    write_json,
)
from .._version import __version__

__all__ = [
    "ENTRY_STATUSES",
    "LIBRARY_FORMAT_VERSION",
    "Entry",
    "EntryStatus",
    "LibraryWriter",
    "read_header",
    "read_index",
]

LIBRARY_FORMAT_VERSION = 1

#: What a grid point's solve produced (``/gaits/<key>`` attribute ``entry_status``):
#: ``solved`` (a successful gait), ``failed`` (a gait whose status is not a success;
#: the gait's own ``status`` says why) or ``error`` (no gait: an exception).
EntryStatus = Literal["solved", "failed", "error"]
ENTRY_STATUSES: tuple[EntryStatus, ...] = ("solved", "failed", "error")


@dataclass
class Entry:
    """One result to store: a grid point and what its solve produced."""

    key: str
    point: dict[str, float]
    index: tuple[int, ...]
    gait: Any = None  # a Gait, or None if none was produced (an error)
    status: EntryStatus = "error"
    message: str = ""
    stability: dict[str, Any] | None = None
    worker: str = ""
    elapsed: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def _write_entry(gaits: h5py.Group, e: Entry) -> None:
    if e.key in gaits:
        del gaits[e.key]
    g = gaits.create_group(e.key)
    if e.gait is not None:
        e.gait.write(g)
    write_json(g, "point_json", e.point)
    g.attrs["point_index"] = np.asarray(e.index, np.int64)
    write_attrs(
        g,
        {
            "entry_status": e.status,
            "entry_message": e.message,
            "worker": e.worker,
            "elapsed": float(e.elapsed),
        },
    )
    if e.stability is not None and "stability" not in g:  # not already the gait's report
        st = g.create_group("stability")
        ev = np.asarray(e.stability.get("eigenvalues", []), complex)
        write_array(st, "eigenvalues", ev)
        write_attrs(
            st,
            {
                "status": str(e.stability.get("status", "")),
                "message": str(e.stability.get("message", "")),
                "stable": bool(e.stability.get("stable", False)),
                "max_abs": float(np.abs(ev).max()) if ev.size else float("nan"),
                "period": float(e.stability.get("period", float("nan"))),
                "controller": str(e.stability.get("controller", "")),
            },
        )


class LibraryWriter:
    """The single writer of a library file (crash-safe commits; see the module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.commits = 0
        self.commit_time = 0.0
        self._header: dict[str, Any] | None = None

    def remove_stale(self) -> int:
        """Delete temporary files a killed run left behind; return how many."""
        n = 0
        for tmp in self.path.parent.glob(f".{self.path.name}.*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()
                n += 1
        return n

    def _staged(self) -> contextlib.AbstractContextManager[Path]:
        """The commit protocol's temporary file (see the module docstring): in the
        library's folder, named ``.<name>.<random>.tmp`` (what :meth:`remove_stale`
        looks for), fsynced and renamed over the library on success, the folder
        synced; removed on any exception."""
        return atomic_path(self.path, keep_suffix=False)

    def start(self, header: dict[str, Any]) -> None:
        """Begin a new library with ``header``: the file is written (replacing any
        file) by the first :meth:`commit`, together with its gaits."""
        self._header = dict(header)

    def create(self, header: dict[str, Any]) -> None:
        """Write a new, empty library with ``header`` now (replacing any file)."""
        self._header = dict(header)
        self._write_new([])

    def _write_new(self, entries: list[Entry]) -> None:
        header = self._header
        assert header is not None
        with self._staged() as tmp, open_h5(tmp, "w") as fh:
            write_attrs(
                fh,
                {
                    "format": "gaitopt.library",
                    "version": LIBRARY_FORMAT_VERSION,
                    "gaitopt_version": __version__,
                    "model_hash": header["model_hash"],
                    "stability": header.get("stability", ""),
                    "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                },
            )
            for k in ("robot", "spec", "grid"):
                write_json(fh, f"{k}_json", header[k])
            gaits = fh.create_group("gaits")
            for e in entries:
                _write_entry(gaits, e)
            fh.flush()
        self._header = None

    def commit(self, entries: list[Entry]) -> None:
        """Add ``entries`` atomically (copy, append, fsync, rename; the first commit
        after :meth:`start` writes the new file with them)."""
        if not entries:
            return
        t0 = time.perf_counter()
        if self._header is not None:
            self._write_new(entries)
        else:
            with self._staged() as tmp:
                shutil.copyfile(self.path, tmp)
                with open_h5(tmp, "a") as fh:
                    gaits = fh["gaits"]
                    for e in entries:
                        _write_entry(gaits, e)
                    fh.flush()
        self.commits += 1
        self.commit_time += time.perf_counter() - t0


#: What a damaged attribute can raise while it is decoded.
_DECODE_ERRORS = (ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError)


def _damaged(path: Path, where: str, exc: BaseException) -> ValueError:
    msg = str(exc)
    if msg.startswith(str(path)):
        return ValueError(msg)
    return ValueError(f"{path}: damaged library file: {where}: {msg or type(exc).__name__}")


def _require_format(fh: h5py.File, path: Path) -> None:
    try:
        require_format(fh, "gaitopt.library", LIBRARY_FORMAT_VERSION, path)
    except _DECODE_ERRORS as exc:
        raise _damaged(path, "the format attributes", exc) from None


def _mapping(value: Any, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{what} must be a JSON object, got {type(value).__name__}")
    return value


def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The library's root attributes, with ``robot``, ``spec`` and ``grid`` decoded.

    Raises
    ------
    ValueError
        A damaged file or header, naming the file.
    """
    path = Path(path)
    with read_h5(path) as fh:
        _require_format(fh, path)
        try:
            out = read_attrs(fh)
            for k in ("robot", "spec", "grid"):
                out[k] = _mapping(read_json(fh, f"{k}_json"), f"{k}_json")
                out.pop(f"{k}_json", None)
            if not isinstance(out.get("model_hash"), str):
                raise ValueError(f"model_hash must be a string, got {out.get('model_hash')!r}")
            if not isinstance(out.get("stability", ""), str):
                raise ValueError(f"stability must be a string, got {out.get('stability')!r}")
        except _DECODE_ERRORS as exc:
            raise _damaged(path, "the header", exc) from None
    return out


def _row(g: h5py.Group) -> dict[str, Any]:
    a = read_attrs(g)
    point = _mapping(json.loads(a.pop("point_json")), "point_json")
    for k, v in point.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
            raise ValueError(f"point_json[{k!r}] must be a finite number, got {v!r}")
    index = np.asarray(g.attrs["point_index"])
    if index.dtype.kind not in "iu" or index.ndim > 1:
        raise ValueError(f"point_index must be integers, got {index!r}")
    status = a.get("entry_status", "")
    if status not in ENTRY_STATUSES:
        raise ValueError(f"entry_status must be one of {', '.join(ENTRY_STATUSES)}, got {status!r}")
    texts = {k: a.get(k, "") for k in ("entry_message", "message", "status")}
    for k, v in texts.items():
        if not isinstance(v, str):
            raise ValueError(f"{k} must be a string, got {v!r}")
    metrics = read_attrs(g["metrics"]) if "metrics" in g else {}
    for k, v in metrics.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ValueError(f"metrics/{k} must be a number, got {v!r}")
    stability = read_attrs(g["stability"]) if "stability" in g else None
    if stability is not None:
        for k in ("max_abs", "period"):
            v = stability.get(k, np.nan)
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ValueError(f"stability/{k} must be a number, got {v!r}")
    return {
        "point": point,
        "index": tuple(int(v) for v in index.ravel()),
        "entry_status": status,
        "entry_message": texts["entry_message"],
        "message": a.get("message", texts["entry_message"]),
        "status": a.get("status", status),
        "success": bool(a.get("success", False)),
        "cost": float(a.get("cost", np.nan)),
        "iterations": int(a.get("iterations", 0)),
        "elapsed": float(a.get("elapsed", np.nan)),
        "metrics": metrics,
        "stability": stability,
    }


def read_index(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per stored point (by key): its values, index, entry status and message, the
    gait's status and a few metrics (without reading the trajectories).

    Raises
    ------
    ValueError
        A damaged file or entry, naming the file (and the entry).
    """
    path = Path(path)
    out: dict[str, dict[str, Any]] = {}
    with read_h5(path) as fh:
        _require_format(fh, path)
        if not isinstance(fh.get("gaits"), h5py.Group):
            raise ValueError(f"{path}: damaged library file: no /gaits group")
        for key, g in fh["gaits"].items():
            try:
                if not isinstance(g, h5py.Group):
                    raise ValueError("not a group")
                out[key] = _row(g)
            except _DECODE_ERRORS as exc:
                raise _damaged(path, f"/gaits/{key}", exc) from None
    return out
