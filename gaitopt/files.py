"""What a saved gaitopt file is, and reading it back whatever it is.

gaitopt writes four kinds of result file:

- ``gait``: HDF5 with ``format = "gaitopt.gait"``, read by
  :func:`gaitopt.load_gait`;
- ``simulation``: HDF5 with ``format = "gaitopt.sim"``, read by
  :func:`gaitopt.sim.simulation.load_sim`;
- ``library``: a folder holding ``index.sqlite`` (version 2), or HDF5 with
  ``format = "gaitopt.library"`` (version 1), read by
  :class:`gaitopt.library.GaitLibrary`;
- ``tuning``: JSON with ``"format": "gaitopt.tuning"``, read by
  :func:`gaitopt.apps.evaluation.load_tuning`.

:func:`kind` tells which from the file's own ``format`` field (never from its
name), and :func:`load` reads it with its reader, so that the checks of each
reader apply (no link is followed out of a file, no code is executed).
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

from ._util.validate import show

__all__ = ["KINDS", "kind", "load", "read"]

#: The kinds of file :func:`kind` recognises.
KINDS = ("gait", "simulation", "library", "tuning")

#: HDF5 ``format`` attribute -> kind.
_H5_FORMATS = {"gaitopt.gait": "gait", "gaitopt.sim": "simulation", "gaitopt.library": "library"}

#: The first bytes of every HDF5 file (a superblock at offset 0, as gaitopt writes).
_H5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

#: A tuning file larger than this is refused unread (they are a few kB).
MAX_JSON_BYTES = 64 * 2**20


def kind(path: str | os.PathLike[str]) -> str:
    """The kind of the gaitopt file (or library folder) at ``path``: one of :data:`KINDS`.

    Raises
    ------
    FileNotFoundError
        Nothing at ``path``.
    ValueError
        Not a gaitopt file (naming the file and what it found), or a damaged one.
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file or folder") from None
    except OSError as exc:
        raise OSError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        st = os.stat(path)  # a link given on the command line is the user's choice
    if stat.S_ISDIR(st.st_mode):
        from .library.store import INDEX_NAME, is_library_folder

        if is_library_folder(path):
            return "library"
        raise ValueError(f"{path}: a folder that is not a gaitopt library (it has no {INDEX_NAME})")
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{path}: not a regular file")
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(_H5_SIGNATURE))
    except OSError as exc:
        raise OSError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head == _H5_SIGNATURE:
        return _h5_kind(path)
    return _json_kind(path, st.st_size)


def _h5_kind(path: Path) -> str:
    from ._util.h5io import read_h5

    with read_h5(path) as fh:
        fmt = fh.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    if isinstance(fmt, str) and fmt in _H5_FORMATS:
        return _H5_FORMATS[fmt]
    known = ", ".join(sorted(_H5_FORMATS))
    raise ValueError(
        f"{path}: an HDF5 file that is not a gaitopt file (format attribute {show(fmt)}; "
        f"expected one of {known})"
    )


def _json_kind(path: Path, size: int) -> str:
    if size > MAX_JSON_BYTES:
        raise ValueError(
            f"{path}: not a gaitopt file (neither HDF5 nor a tuning file of at most "
            f"{MAX_JSON_BYTES // 2**20} MiB)"
        )
    try:
        d = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise ValueError(
            f"{path}: not a gaitopt file (neither HDF5 nor JSON; gaitopt writes gaits, "
            "simulations and libraries as HDF5, tunings as JSON)"
        ) from None
    except OSError as exc:
        raise OSError(f"{path}: cannot read: {exc.strerror or exc}") from None
    fmt = d.get("format") if isinstance(d, dict) else None
    if fmt == "gaitopt.tuning":
        return "tuning"
    raise ValueError(
        f"{path}: a JSON file that is not a gaitopt file "
        f"(format {show(fmt)}; expected 'gaitopt.tuning')"
    )


def load(path: str | os.PathLike[str]) -> tuple[str, Any]:
    """``(kind, object)``: the file at ``path`` read by the reader of its kind.

    The object is a :class:`~gaitopt.optim.gait.Gait`, a
    :class:`~gaitopt.sim.simulation.SimResult`, a
    :class:`~gaitopt.library.GaitLibrary` or a
    :class:`~gaitopt.apps.evaluation.Tuning`.

    Raises
    ------
    FileNotFoundError
        Nothing at ``path``.
    ValueError
        Not a gaitopt file, or a damaged one, naming the file.
    """
    what = kind(path)
    return what, read(path, what)


def read(path: str | os.PathLike[str], what: str) -> Any:
    """The file at ``path`` read by the reader of the kind ``what`` (:func:`kind` of
    it, found already), as :func:`load` reads it."""
    if what == "gait":
        from .optim.gait import load_gait

        return load_gait(path)
    if what == "simulation":
        from .sim.simulation import load_sim

        return load_sim(path)
    if what == "library":
        from .library import GaitLibrary

        return GaitLibrary(path)
    if what == "tuning":
        from .apps.evaluation import load_tuning

        return load_tuning(path)
    raise ValueError(f"what: must be one of {', '.join(KINDS)}, got {show(what)}")
