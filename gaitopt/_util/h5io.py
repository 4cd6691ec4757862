"""HDF5 helpers: atomic writes and plain-data attributes (no pickle anywhere)."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator, Mapping
from typing import Any

import h5py
import numpy as np

from .atomic import atomic_path

__all__ = [
    "LIBVER",
    "atomic_h5",
    "open_h5",
    "read_attrs",
    "read_h5",
    "read_json",
    "require_format",
    "write_attrs",
    "write_json",
]

#: The HDF5 file-format versions gaitopt writes: superblock v2/v3 and version-2
#: object headers, whose metadata carry checksums, so that a damaged header is an
#: error when read rather than followed (files need HDF5 1.10 or later to read).
LIBVER = ("v110", "latest")

#: What h5py raises on a damaged or unreadable file, besides ``ValueError``.
_H5_ERRORS = (OSError, RuntimeError, TypeError, KeyError, IndexError, AttributeError)


def open_h5(path: str | os.PathLike[str], mode: str) -> h5py.File:
    """Open an HDF5 file for writing (``"w"``, ``"a"``) in the format of :data:`LIBVER`."""
    return h5py.File(path, mode, libver=LIBVER)


@contextlib.contextmanager
def atomic_h5(path: str | os.PathLike[str]) -> Iterator[h5py.File]:
    """Write an HDF5 file atomically: a temporary file in the same folder, then rename.

    A crash or an exception leaves any previous file at ``path`` untouched and
    no partial file behind.
    """
    with atomic_path(path) as tmp, open_h5(tmp, "w") as fh:
        yield fh
        fh.flush()


@contextlib.contextmanager
def read_h5(path: str | os.PathLike[str]) -> Iterator[h5py.File]:
    """Open an HDF5 file for reading; a damaged file is a ``ValueError`` naming it.

    Whatever h5py raises inside the block on a file it cannot read (a broken
    header, a missing or mistyped dataset) becomes one ``ValueError`` with the
    path; ``ValueError`` from the block passes unchanged, and a missing file is
    the ``OSError`` of ``open``.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with h5py.File(path, "r") as fh:
            yield fh
    except ValueError:
        raise
    except _H5_ERRORS as exc:
        raise ValueError(
            f"{path}: damaged or not a gaitopt HDF5 file ({type(exc).__name__}: {exc})"
        ) from None


def write_json(node: h5py.Group, key: str, value: Any) -> None:
    """Store plain data as a JSON string attribute."""
    node.attrs[key] = json.dumps(value, allow_nan=True)


def read_json(node: h5py.Group, key: str) -> Any:
    """Read a JSON string attribute (plain data only)."""
    raw = node.attrs[key]
    if isinstance(raw, bytes):
        raw = raw.decode()
    return json.loads(raw)


def write_attrs(node: h5py.Group, values: Mapping[str, Any]) -> None:
    """Scalar attributes (numbers, strings, booleans; ``None`` stored as NaN)."""
    for k, v in values.items():
        if v is None:
            v = np.nan
        node.attrs[k] = v


def read_attrs(node: h5py.Group) -> dict[str, Any]:
    """Scalar attributes as Python values."""
    out: dict[str, Any] = {}
    for k, v in node.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def require_format(fh: h5py.File, fmt: str, max_version: int, path: Any) -> int:
    """Check a file's ``format`` and ``version`` attributes; return the version."""
    got = fh.attrs.get("format")
    if isinstance(got, bytes):
        got = got.decode()
    if got != fmt:
        raise ValueError(f"{path}: not a {fmt} file (format attribute is {got!r})")
    version = int(fh.attrs.get("version", -1))
    if not 1 <= version <= max_version:
        raise ValueError(
            f"{path}: file version {version} is not supported (this gaitopt reads 1 to "
            f"{max_version})"
        )
    return version
