"""HDF5 helpers: atomic writes and plain-data attributes (no pickle anywhere)."""

from __future__ import annotations

import contextlib
import json
import os
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .atomic import atomic_path

if TYPE_CHECKING:
    import h5py

__all__ = [
    "LIBVER",
    "atomic_h5",
    "check_contained",
    "describe",
    "open_h5",
    "read_attrs",
    "read_h5",
    "read_json",
    "require_format",
    "scalar_attr",
    "write_array",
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
    import h5py  # here, not at the top: solving and simulating never load h5py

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


#: Files already checked by :func:`check_contained` (and read in the sandbox where
#: needed), by (device, inode, size, modification and change times): a library
#: read gait by gait is walked once, not per gait. Only files unmodified for
#: :data:`_SETTLED` seconds are kept, so that an edit cannot hide within the file
#: system's timestamp resolution.
_CONTAINED: set[tuple[int | str | None, ...]] = set()
_SETTLED = 2.0


def check_contained(fh: h5py.Group, path: Any, prefix: str = "") -> None:
    """Refuse a file whose objects reach outside it.

    Walks every link of the file without following any (the links' metadata,
    and each dataset's creation properties): a soft or external link, a
    user-defined link, a virtual dataset or a dataset with external storage
    is a ``ValueError`` naming the file and the object's path. gaitopt
    writes none of them, and following them would make a loaded file read
    other files.
    """
    import h5py  # here, not at the top: solving and simulating never load h5py

    link_kinds = {h5py.h5l.TYPE_SOFT: "a soft link", h5py.h5l.TYPE_EXTERNAL: "an external link"}
    problems: list[str] = []
    damaged: list[BaseException] = []

    # Exceptions must not leave the callbacks (h5py would turn them into a
    # SystemError): each is kept, and the walk stopped.
    def link(name: bytes, info: Any) -> int | None:
        if info.type != h5py.h5l.TYPE_HARD:
            kind = link_kinds.get(info.type, "a user-defined link")
            problems.append(f"{prefix}/{name.decode(errors='replace')} is {kind}")
            return 1
        return None

    def dataset(name: bytes, info: Any) -> int | None:
        if info.type != h5py.h5o.TYPE_DATASET:
            return None
        try:
            dcpl = h5py.h5d.open(fh.id, name).get_create_plist()
            where = f"{prefix}/" + name.decode(errors="replace")
            if dcpl.get_layout() == h5py.h5d.VIRTUAL:
                problems.append(f"{where} is a virtual dataset")
                return 1
            if dcpl.get_external_count() > 0:
                problems.append(f"{where} is a dataset stored in external files")
                return 1
        except Exception as exc:  # a damaged object: reported below, with the path
            damaged.append(exc)
            return 1
        return None

    try:
        # The links first (metadata only), then the datasets they hold: h5o.visit
        # follows hard links only, so it runs once the links are known to be hard.
        fh.id.links.visit(link, info=True)
        if not problems:
            h5py.h5o.visit(fh.id, dataset, info=True)
    except (*_H5_ERRORS, SystemError) as exc:
        damaged.append(exc)
    if problems:
        raise ValueError(
            f"{path}: {problems[0]}, which reaches outside the file; refused (gaitopt "
            "files hold only their own groups and datasets)"
        )
    if damaged:
        first = damaged[0]
        raise ValueError(
            f"{path}: damaged or not a gaitopt HDF5 file ({type(first).__name__}: {first})"
        )


@contextlib.contextmanager
def read_h5(path: str | os.PathLike[str], within: str | None = None) -> Iterator[h5py.File]:
    """Open an HDF5 file for reading; a damaged file is a ``ValueError`` naming it.

    The file must be a regular file whose objects stay inside it
    (:func:`check_contained`: no soft, external or user-defined links, no
    virtual datasets, no external storage). Whatever h5py raises inside the
    block on a file it cannot read (a broken header, a missing or mistyped
    dataset) becomes one ``ValueError`` with the path; ``ValueError`` from the
    block passes unchanged, and a missing file is a ``FileNotFoundError``.

    ``within`` (a group's path, such as ``"/gaits/speed=0.5"``) limits the
    checks to that group, reached by hard links, and what it holds: a reader
    of one group of a large file (a library shard) then checks what it reads,
    not the whole file. Nothing else of the file may be read in the block.
    """
    import h5py  # here, not at the top: solving and simulating never load h5py

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except OSError as exc:
        raise OSError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise ValueError(f"{path}: is {kind}, expected an HDF5 file")
    key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns, within)
    checked = key in _CONTAINED  # this version of the file passed every check below
    checksummed = checked or _is_checksummed(path)
    if not checksummed:  # nothing read here is checked: try it in a child first
        _read_in_sandbox(path)
    try:
        with h5py.File(path, "r") as fh:
            node = fh if within is None or checked else _hard_group(fh, within, path)
            if not checked and node is not None:
                if checksummed and _has_variable_length(node):
                    _read_in_sandbox(path)
                check_contained(node, path, "" if within is None else within.rstrip("/"))
                if time.time() - max(st.st_mtime, st.st_ctime) > _SETTLED:
                    _CONTAINED.add(key)
            yield fh
    except ValueError:
        raise
    except _H5_ERRORS as exc:
        raise ValueError(
            f"{path}: damaged or not a gaitopt HDF5 file ({type(exc).__name__}: {exc})"
        ) from None


def _hard_group(fh: h5py.File, within: str, path: Any) -> h5py.Group | None:
    """The group at ``within``, each step of the way a hard link (else a ``ValueError``);
    None where it is missing (the caller finds it missing, and reads nothing of it)."""
    import h5py

    node: h5py.Group = fh
    for part in [p for p in within.split("/") if p]:
        link = node.get(part, getlink=True)
        if link is None:
            return None
        if not isinstance(link, h5py.HardLink):
            raise ValueError(
                f"{path}: {within} is reached through a link that is not a hard link; refused "
                "(gaitopt files hold only their own groups and datasets)"
            )
        node = node[part]
        if not isinstance(node, h5py.Group):
            raise ValueError(f"{path}: {within} is not a group")
    return node


#: The HDF5 signature, and the offsets where it may start (after a user block).
_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_SIGNATURE_OFFSETS = (0, 512, 1024, 2048, 4096, 8192, 16384, 32768, 65536)
#: How long the sandboxed reader may take, s (a damaged heap can make HDF5 loop).
SANDBOX_TIMEOUT = 30.0
_sandbox_verdicts: dict[tuple[int, int, int, int], str | None] = {}
_sandbox_lock = threading.Lock()

#: Reads every attribute and every variable-length dataset of a file (in a child).
_SANDBOX_READER = r"""
import sys, h5py
def visit(name, obj):
    for key in obj.attrs:
        obj.attrs[key]
    if isinstance(obj, h5py.Dataset) and obj.dtype.kind == "O":
        obj[()]
with h5py.File(sys.argv[1], "r") as fh:
    visit("/", fh)
    fh.visititems(visit)
"""


def _is_checksummed(path: str | os.PathLike[str]) -> bool:
    """Whether the file has a version-2 or later superblock (checksummed metadata)."""
    try:
        with open(path, "rb") as fh:
            for offset in _SIGNATURE_OFFSETS:
                fh.seek(offset)
                head = fh.read(9)
                if head[:8] == _SIGNATURE:
                    return len(head) == 9 and head[8] >= 2
    except OSError:
        return False
    return False


def _has_variable_length(fh: h5py.Group) -> bool:
    """Whether any attribute or dataset holds variable-length data.

    Variable-length strings and sequences live in HDF5's global heap, which has
    no checksums: a damaged length there can make the library loop or crash.
    gaitopt writes none (strings are fixed-length), so only older or foreign
    files have them. Only object headers are read here (checksummed in the
    files gaitopt writes).
    """
    import h5py  # here, not at the top: solving and simulating never load h5py

    def variable(node: Any) -> bool | None:
        for key in node.attrs:
            t = node.attrs.get_id(key).get_type()
            if t.get_class() == h5py.h5t.VLEN or (
                isinstance(t, h5py.h5t.TypeStringID) and t.is_variable_str()
            ):
                return True
        if isinstance(node, h5py.Dataset) and node.dtype.kind == "O":
            return True
        return None  # visititems goes on while the visitor returns None

    return bool(variable(fh) or fh.visititems(lambda _name, obj: variable(obj)))


def _read_in_sandbox(path: str | os.PathLike[str]) -> None:
    """Read the file's unchecksummed parts once in a child process (a ``ValueError`` if
    the child fails, crashes or runs out of time), so that a damaged file cannot take
    this process down. The verdict is kept per file version (inode, size, mtime)."""
    st = os.stat(path)
    key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    with _sandbox_lock:
        if key not in _sandbox_verdicts:
            _sandbox_verdicts[key] = _sandbox_verdict(path)
        verdict = _sandbox_verdicts[key]
    if verdict is not None:
        raise ValueError(f"{path}: damaged or not a gaitopt HDF5 file ({verdict})")


def _sandbox_verdict(path: str | os.PathLike[str]) -> str | None:
    try:
        proc = subprocess.run(
            [sys.executable, "-I", "-c", _SANDBOX_READER, os.fspath(path)],
            capture_output=True,
            timeout=SANDBOX_TIMEOUT,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return f"reading it did not finish within {SANDBOX_TIMEOUT:g} s"
    except OSError as exc:
        return f"could not start a reader: {exc}"
    if proc.returncode == 0:
        return None
    if proc.returncode < 0:
        return f"reading it crashed the reader (signal {-proc.returncode})"
    last = proc.stderr.decode(errors="replace").strip().splitlines()
    return last[-1] if last else f"the reader exited with status {proc.returncode}"


def _fixed(value: Any) -> Any:
    """A ``str`` as a fixed-length UTF-8 string (kept in the checksummed object header,
    not in the global heap); anything else unchanged."""
    if isinstance(value, str):
        raw = value.encode("utf-8")
        return np.array(raw, dtype=f"S{max(len(raw), 1)}")
    return value


def write_array(node: h5py.Group, key: str, data: Any, dtype: Any = None) -> h5py.Dataset:
    """Store an array as a dataset whose data carry a Fletcher-32 checksum.

    HDF5 checksums metadata but not raw data; the Fletcher-32 filter (one chunk
    per dataset) makes a damaged array an error when read, instead of numbers
    that load. Empty arrays cannot be chunked and are stored plain.
    """
    arr = np.asarray(data) if dtype is None else np.asarray(data, dtype)
    if arr.size == 0 or arr.ndim == 0:
        return node.create_dataset(key, data=arr)
    return node.create_dataset(key, data=arr, chunks=arr.shape, fletcher32=True)


def write_json(node: h5py.Group, key: str, value: Any) -> None:
    """Store plain data as a JSON string attribute (a fixed-length UTF-8 string)."""
    node.attrs[key] = _fixed(json.dumps(value, allow_nan=True))


def read_json(node: h5py.Group, key: str) -> Any:
    """Read a JSON string attribute (plain data only)."""
    raw = node.attrs[key]
    if isinstance(raw, bytes):
        raw = raw.decode()
    return json.loads(raw)


def write_attrs(node: h5py.Group, values: Mapping[str, Any]) -> None:
    """Scalar attributes (numbers, strings, booleans; ``None`` stored as NaN).

    Strings are stored fixed-length (UTF-8), so that they sit in checksummed
    object headers."""
    for k, v in values.items():
        if v is None:
            v = np.nan
        node.attrs[k] = _fixed(v)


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


def describe(value: Any) -> str:
    """A value as an error message shows it: its kind, and its value if it is short."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} ({value.dtype})"
    text = repr(value.item() if isinstance(value, np.generic) else value)
    return f"{type(value).__name__} {text[:60]}"


def scalar_attr(fh: h5py.Group, key: str, kind: str, path: Any) -> Any:
    """A root attribute checked to be a scalar of ``kind`` (``"str"``, ``"int"``,
    ``"float"`` (NaN and infinities allowed) or ``"bool"``), as a Python value."""
    if key not in fh.attrs:
        raise ValueError(f"{path}: attribute {key!r} is missing")
    raw = fh.attrs[key]
    v = raw[()] if isinstance(raw, np.ndarray) and raw.shape == () else raw
    if isinstance(v, bytes):
        try:
            v = v.decode()
        except UnicodeDecodeError:
            raise ValueError(f"{path}: {key}: must be UTF-8 text") from None
    is_bool = isinstance(v, (bool, np.bool_))
    if kind == "bool":
        if not is_bool:
            raise ValueError(f"{path}: {key}: must be a boolean, got {describe(raw)}")
        return bool(v)
    if kind == "str":
        if not isinstance(v, str):
            raise ValueError(f"{path}: {key}: must be a string, got {describe(raw)}")
        return v
    if kind == "int":
        if is_bool or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{path}: {key}: must be an integer, got {describe(raw)}")
        return int(v)
    if is_bool or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{path}: {key}: must be a number, got {describe(raw)}")
    return float(v)


def require_format(fh: h5py.File, fmt: str, max_version: int, path: Any) -> int:
    """Check a file's ``format`` and ``version`` attributes; return the version."""
    got = fh.attrs.get("format")
    if isinstance(got, bytes):
        got = got.decode()
    if got != fmt:
        raise ValueError(f"{path}: not a {fmt} file (format attribute is {got!r})")
    raw = fh.attrs.get("version")
    value = raw[()] if isinstance(raw, np.ndarray) and raw.shape == () else raw
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        what = (
            "missing"
            if raw is None
            else f"an array of shape {raw.shape}"
            if isinstance(raw, np.ndarray)
            else f"{type(value).__name__} {value!r}"
        )
        raise ValueError(f"{path}: version: must be a scalar integer, got {what}")
    version = int(value)
    if not 1 <= version <= max_version:
        raise ValueError(
            f"{path}: file version {version} is not supported (this gaitopt reads 1 to "
            f"{max_version})"
        )
    return version
