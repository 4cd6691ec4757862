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
``/gaits/<key>/stability``      (on request) attributes ``status``,
                                ``message``, ``stable``, ``max_abs``,
                                ``period``, ``controller``; dataset
                                ``eigenvalues`` (complex128)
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
    if e.stability is not None:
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

    def create(self, header: dict[str, Any]) -> None:
        """Write a new, empty library with ``header`` (replacing any file)."""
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
            fh.create_group("gaits")

    def commit(self, entries: list[Entry]) -> None:
        """Add ``entries`` atomically (copy, append, fsync, rename)."""
        if not entries:
            return
        t0 = time.perf_counter()
        with self._staged() as tmp:
            shutil.copyfile(self.path, tmp)
            with open_h5(tmp, "a") as fh:
                gaits = fh["gaits"]
                for e in entries:
                    _write_entry(gaits, e)
                fh.flush()
        self.commits += 1
        self.commit_time += time.perf_counter() - t0


def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The library's root attributes, with ``robot``, ``spec`` and ``grid`` decoded."""
    path = Path(path)
    with read_h5(path) as fh:
        require_format(fh, "gaitopt.library", LIBRARY_FORMAT_VERSION, path)
        out = read_attrs(fh)
        for k in ("robot", "spec", "grid"):
            out[k] = read_json(fh, f"{k}_json")
            out.pop(f"{k}_json", None)
    return out


def read_index(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per stored point (by key): its values, index, entry status and message, the
    gait's status and a few metrics (without reading the trajectories)."""
    path = Path(path)
    out: dict[str, dict[str, Any]] = {}
    with read_h5(path) as fh:
        require_format(fh, "gaitopt.library", LIBRARY_FORMAT_VERSION, path)
        for key, g in fh["gaits"].items():
            a = read_attrs(g)
            row = {
                "point": json.loads(a.pop("point_json")),
                "index": tuple(int(v) for v in np.asarray(g.attrs["point_index"]).ravel()),
                "entry_status": a.get("entry_status", ""),
                "entry_message": a.get("entry_message", ""),
                "message": a.get("message", a.get("entry_message", "")),
                "status": a.get("status", a.get("entry_status", "")),
                "success": bool(a.get("success", False)),
                "cost": float(a.get("cost", np.nan)),
                "iterations": int(a.get("iterations", 0)),
                "elapsed": float(a.get("elapsed", np.nan)),
                "metrics": read_attrs(g["metrics"]) if "metrics" in g else {},
                "stability": read_attrs(g["stability"]) if "stability" in g else None,
            }
            out[key] = row
    return out
