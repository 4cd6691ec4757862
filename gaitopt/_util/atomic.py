"""Atomic file writes, in one place.

A file is written to a temporary file in the destination's folder, flushed
to disk, given the permissions the process's umask implies (as ``open``
would), and renamed over the destination; the folder is then synced. A
crash or an exception leaves any previous file untouched and no partial
file behind.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = [
    "atomic_path",
    "beside",
    "check_writable",
    "current_umask",
    "fsync_dir",
    "write_bytes",
    "write_text",
    "write_with",
]


def current_umask() -> int:
    """The process's umask (read without changing it where the platform allows)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def check_writable(path: str | os.PathLike[str], *, folder: bool = False) -> Path:
    """Check that ``path`` can be written, before any work is done; return it.

    A file (or, with ``folder=True``, a folder) at ``path`` can be written
    when what exists there is of that kind (a regular file is replaced, never
    a directory, a device or a pipe), the nearest existing ancestor is a
    folder (missing folders are created, as :func:`atomic_path` does), and a
    file can be created in it: a temporary file is created and removed, which
    also catches read-only folders, read-only file systems and virtual ones
    such as ``/proc``.

    Raises
    ------
    OSError
        ``"cannot write <path>: <reason>"``.
    """
    path = Path(path)

    def refuse(reason: str) -> OSError:
        return OSError(f"cannot write {path}: {reason}")

    if path.exists() or path.is_symlink():
        if folder and not path.is_dir():
            raise refuse("it exists and is not a folder")
        if not folder and path.is_dir():
            raise refuse("it is a folder")
        if not folder and not path.is_file():
            raise refuse("it exists and is not a regular file")
    where = path if folder and path.is_dir() else path.parent
    probe = where
    while not probe.exists():
        if probe.is_symlink():
            raise refuse(f"{probe} is a broken symbolic link")
        probe = probe.parent
    if not probe.is_dir():
        raise refuse(f"{probe} is not a folder")
    try:
        fd, name = tempfile.mkstemp(dir=probe, prefix=".gaitopt-probe.", suffix=".tmp")
    except OSError as exc:
        raise refuse(f"cannot create a file in {probe} ({exc.strerror or exc})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)
    return path


def beside(path: str | os.PathLike[str], tag: str = "failed") -> Path:
    """``<stem>.<tag><suffix>`` in ``path``'s folder (``gait.h5`` -> ``gait.failed.h5``):
    where a result that must not replace ``path`` is written."""
    path = Path(path)
    return path.with_name(f"{path.stem}.{tag}{path.suffix}")


def fsync_dir(directory: Path) -> None:
    """Sync a folder's entries to disk (where the platform allows it)."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike[str], *, mode: int = 0o666, keep_suffix: bool = True
) -> Iterator[Path]:
    """A temporary path to write; on success it replaces ``path``.

    Parameters
    ----------
    path : path-like
        The destination. Its folder is created if needed. A folder, a device
        or a pipe at ``path`` is never replaced (``OSError``).
    mode : int
        Permissions before the umask is applied (``0o666``: a plain file).
    keep_suffix : bool
        Name the temporary file ``.<name>.<random>.tmp<suffix>`` (the default),
        or ``.<name>.<random>.tmp`` for writers that recognise stale temporaries
        by that pattern.

    Yields
    ------
    Path
        The temporary file (it exists, empty); write it completely. It keeps
        ``path``'s suffix (unless ``keep_suffix=False``), for writers that
        choose a format by the name.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder; cannot write a file there")
    if path.exists() and not path.is_file():
        raise OSError(f"{path}: exists and is not a regular file; not replaced")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(
            dir=path.parent,
            prefix=f".{path.name}.",
            suffix=f".tmp{path.suffix}" if keep_suffix else ".tmp",
        )
    except OSError as exc:
        raise type(exc)(f"{path}: cannot write: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, mode & ~current_umask())
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    fsync_dir(path.parent)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically; returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def write_with(path: str | os.PathLike[str], writer: Callable[[Path], object]) -> Path:
    """Atomically write ``path`` by calling ``writer(tmp_path)`` (for writers that take a
    file name, such as matplotlib's ``savefig`` or an animation writer)."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)
