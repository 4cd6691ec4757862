"""One stored grid point: what its solve produced, and its HDF5 group.

Both library layouts (the single file of version 1 and the shards of version
2, :mod:`gaitopt.library.store`) hold each point as the same HDF5 group,
``/gaits/<key>``, written by :func:`write_entry` and read back into an index
row by :func:`read_row`:

==============================  ==============================================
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
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    import h5py

__all__ = [
    "DECODE_ERRORS",
    "ENTRY_STATUSES",
    "Entry",
    "EntryStatus",
    "encode",
    "entry_status",
    "read_row",
    "store_entry",
    "write_entry",
]

#: What a grid point's solve produced (``/gaits/<key>`` attribute ``entry_status``):
#: ``solved`` (a successful gait), ``failed`` (a gait whose status is not a success;
#: the gait's own ``status`` says why) or ``error`` (no gait: an exception).
EntryStatus = Literal["solved", "failed", "error"]
ENTRY_STATUSES: tuple[EntryStatus, ...] = ("solved", "failed", "error")

#: What a damaged attribute can raise while it is decoded.
DECODE_ERRORS = (ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError)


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
    #: The entry's group already written (:func:`encode`, in the worker): an HDF5
    #: file image holding ``/gaits/<key>``, and its index row.
    image: bytes | None = None
    row: dict[str, Any] | None = None


def write_entry(gaits: h5py.Group, e: Entry) -> h5py.Group:
    """Write ``e`` as ``gaits[e.key]`` (replacing any group of that name); return it."""
    from .._util.h5io import write_array, write_attrs, write_json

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
    return g


def entry_status(value: Any) -> EntryStatus:
    """``value`` checked to be one of :data:`ENTRY_STATUSES` (else a ``ValueError``)."""
    if value not in ENTRY_STATUSES:
        raise ValueError(f"entry_status must be one of {', '.join(ENTRY_STATUSES)}, got {value!r}")
    return value  # type: ignore[no-any-return]


def _mapping(value: Any, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{what} must be a JSON object, got {type(value).__name__}")
    return value


def read_row(g: h5py.Group) -> dict[str, Any]:
    """The index row of a stored point's group: its values, index, entry status and
    message, the gait's status and a few metrics (not the trajectories).

    Raises
    ------
    ValueError, TypeError, KeyError, ...
        (:data:`DECODE_ERRORS`) a damaged attribute; the caller names the file.
    """
    from .._util.h5io import read_attrs

    a = read_attrs(g)
    point = _mapping(json.loads(a.pop("point_json")), "point_json")
    for k, v in point.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
            raise ValueError(f"point_json[{k!r}] must be a finite number, got {v!r}")
    index = np.asarray(g.attrs["point_index"])
    if index.dtype.kind not in "iu" or index.ndim > 1:
        raise ValueError(f"point_index must be integers, got {index!r}")
    status = entry_status(a.get("entry_status", ""))
    texts = {k: a.get(k, "") for k in ("entry_message", "message", "status", "worker")}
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
        "worker": texts["worker"],
        "metrics": metrics,
        "stability": stability,
    }


def encode(e: Entry) -> Entry:
    """Write ``e``'s group into an in-memory HDF5 file image (``e.image``) and read its
    index row (``e.row``): done in the worker that solved it, so that the writer
    only copies the group (HDF5's own object copy, in C) into a shard."""
    import io

    import h5py

    from .._util.h5io import LIBVER

    buf = io.BytesIO()
    with h5py.File(buf, "w", libver=LIBVER) as fh:
        g = write_entry(fh.create_group("gaits"), e)
        e.row = read_row(g)
    e.image = buf.getvalue()
    return e


def store_entry(gaits: h5py.Group, e: Entry) -> tuple[h5py.Group, dict[str, Any]]:
    """Write ``e`` as ``gaits[e.key]`` (copied from its image where it has one) and
    return the group and its index row."""
    import io

    import h5py

    if e.image is None or e.row is None:
        g = write_entry(gaits, e)
        return g, read_row(g)
    if e.key in gaits:
        del gaits[e.key]
    with h5py.File(io.BytesIO(e.image), "r") as src:
        gaits.copy(src["gaits"][e.key], gaits, name=e.key)
    return gaits[e.key], dict(e.row)
