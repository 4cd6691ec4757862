"""Reading version-1 gait libraries: one HDF5 file holding every gait.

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
                                values (``speed=0.5,slope=-0.05``), in the
                                layout of :mod:`gaitopt.library.entry`
==============================  ==============================================

Version 1 was written by copying the whole file on every commit, a cost that
grows with the library; gaitopt now writes version 2
(:mod:`gaitopt.library.store`) and still reads version 1.
``gaitopt library migrate OLD.h5 --out NEW`` (:func:`gaitopt.library.store.migrate`)
converts one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .entry import DECODE_ERRORS, _mapping, read_row

if TYPE_CHECKING:
    import h5py

__all__ = ["read_header_v1", "read_index_v1"]


def _damaged(path: Path, where: str, exc: BaseException) -> ValueError:
    msg = str(exc)
    if msg.startswith(str(path)):
        return ValueError(msg)
    return ValueError(f"{path}: damaged library file: {where}: {msg or type(exc).__name__}")


def _require_format(fh: h5py.File, path: Path) -> None:
    from .._util.h5io import require_format

    try:
        require_format(fh, "gaitopt.library", 1, path)
    except DECODE_ERRORS as exc:
        raise _damaged(path, "the format attributes", exc) from None


def header_of(fh: h5py.File, path: Path) -> dict[str, Any]:
    """The decoded root attributes of an open version-1 file."""
    from .._util.h5io import read_attrs, read_json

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
    except DECODE_ERRORS as exc:
        raise _damaged(path, "the header", exc) from None
    return out


def index_of(fh: h5py.File, path: Path) -> dict[str, dict[str, Any]]:
    """Every stored point's row (:func:`gaitopt.library.entry.read_row`) of an open
    version-1 file."""
    import h5py

    out: dict[str, dict[str, Any]] = {}
    if not isinstance(fh.get("gaits"), h5py.Group):
        raise ValueError(f"{path}: damaged library file: no /gaits group")
    for key, g in fh["gaits"].items():
        try:
            if not isinstance(g, h5py.Group):
                raise ValueError("not a group")
            out[key] = read_row(g)
        except DECODE_ERRORS as exc:
            raise _damaged(path, f"/gaits/{key}", exc) from None
    return out


def read_header_v1(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The root attributes of a version-1 library file, ``robot``, ``spec`` and
    ``grid`` decoded.

    Raises
    ------
    ValueError
        A damaged file or header, naming the file.
    """
    from .._util.h5io import read_h5

    path = Path(path)
    with read_h5(path) as fh:
        return header_of(fh, path)


def read_index_v1(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per stored point (by key) of a version-1 file: its values, index, entry status
    and message, the gait's status and a few metrics (not the trajectories).

    Raises
    ------
    ValueError
        A damaged file or entry, naming the file (and the entry).
    """
    from .._util.h5io import read_h5

    path = Path(path)
    with read_h5(path) as fh:
        _require_format(fh, path)
        return index_of(fh, path)
