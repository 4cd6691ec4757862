"""Compiling a C file into a cached shared library, and the background compile process.

The primitives :mod:`gaitopt.model.codegen` builds its cache on (it adds the
cache folder's checks, the keys and the loading): :func:`build` compiles a
source into a library written atomically, :func:`write_manifest` writes the
library's manifest (its size and SHA-256) beside it, :func:`file_lock` holds
the exclusive lock ``<library>.lock`` under which a library is built.

Run as ``python -m gaitopt._util.cbuild TARGET CC FLAGS PORTABLE`` it is the
detached process of a background compile: it reads the source from stdin
(a first line with the SHA-256 of the rest, so a source cut short by a dying
parent is refused), takes the library's lock without waiting (another
process holding it is compiling the same library: this one exits), checks
again that the library is missing, compiles it, installs it atomically,
writes its manifest and prints one line of JSON on stderr saying what
happened. It runs at a lower priority (:data:`BACKGROUND_NICENESS`), so
that it takes the time the solve does not need. It imports only the
standard library, so it starts in a few milliseconds; it runs in a session
of its own, so it outlives a short command-line call that started it and
is not interrupted by its Ctrl-C.
A SIGTERM ends it cleanly (its temporary files removed); killed outright,
it leaves at worst a temporary file, never a library under its final name
without a complete file, and never a manifest that a damaged library
matches.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from . import atomic

try:  # POSIX; elsewhere builds are not locked (the atomic rename still holds)
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "BUSY",
    "CompileError",
    "build",
    "file_lock",
    "lock_is_free",
    "main",
    "manifest_path",
    "sha256_fd",
    "write_manifest",
]

#: Suffix of a library's manifest (its size and SHA-256, as JSON).
MANIFEST_SUFFIX = ".sha256"
#: Exit status of the background process when another process holds the lock.
BUSY = 3
#: Exit status of the background process when the compiler failed.
FAILED = 1
#: How much the background process lowers its priority (and its compiler's): the
#: solve running meanwhile in the virtual machine is what the user waits for.
BACKGROUND_NICENESS = 10


class CompileError(RuntimeError):
    """The C compiler failed on generated code."""

    def __init__(self, message: str, summary: str = "") -> None:
        super().__init__(message)
        #: One line of the compiler's output (its first error), for warnings.
        self.summary = summary or (message.splitlines() or ["no message"])[0]


def manifest_path(library: Path) -> Path:
    """The manifest (size and SHA-256) of a cached library."""
    library = Path(library)
    return library.with_name(library.name + MANIFEST_SUFFIX)


def sha256_fd(fd: int) -> str:
    """The SHA-256 of the file open at ``fd`` (read from its start)."""
    h = hashlib.sha256()
    os.lseek(fd, 0, os.SEEK_SET)
    while True:
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return h.hexdigest()
        h.update(chunk)


def write_manifest(library: Path, size: int, digest: str) -> None:
    """Write ``library``'s manifest atomically."""
    text = json.dumps({"file": library.name, "size": size, "sha256": digest})
    with atomic.atomic_path(manifest_path(library), mode=0o644) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _lock_fd(target: Path) -> int:
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    return os.open(str(target) + ".lock", flags, 0o600)


@contextlib.contextmanager
def file_lock(target: Path, *, wait: bool = True) -> Iterator[bool]:
    """Hold an exclusive lock on ``<target>.lock`` (released when the process dies).

    Yields whether the lock is held: always ``True`` with ``wait`` (it
    blocks until the lock is free); with ``wait=False``, ``False`` at once
    when another process holds it.
    """
    if fcntl is None:  # pragma: no cover
        yield True
        return
    fd = _lock_fd(target)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                yield False
                return
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield True
    finally:
        os.close(fd)


def lock_is_free(target: Path) -> bool:
    """Whether no process holds ``<target>.lock`` now (nobody is compiling ``target``)."""
    if fcntl is None:  # pragma: no cover
        return True
    try:
        fd = _lock_fd(target)
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


def first_error(stderr: str, returncode: int) -> str:
    """The compiler's first error line (or its last line), for a one-line warning."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower():
            return ln[:300]
    return lines[-1][:300] if lines else f"it exited with status {returncode} and no message"


def build(source: str, target: Path, cc: str, flags: list[str]) -> tuple[int, str]:
    """Compile ``source`` into ``target``; returns the library's size and SHA-256.

    Raises
    ------
    CompileError
        The compiler failed (or could not be run, or wrote an empty file).
    """
    # The compiler writes the library straight into atomic_path's temporary file
    # (same folder): the rename makes it appear whole or not at all. Mode 0o755
    # before the umask: never writable by the group or others.
    _sweep(target)
    with (
        tempfile.TemporaryDirectory(dir=target.parent, prefix=f".build-{target.name}-") as tmp,
        atomic.atomic_path(target, mode=0o755) as out,
    ):
        src = Path(tmp, "src.c")
        src.write_text(source)
        cmd = [*cc.split(), *flags, "-fPIC", "-shared", str(src), "-o", str(out), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        except OSError as exc:
            raise CompileError(f"{' '.join(cmd)} failed: {exc}", f"{cc}: {exc}") from None
        if proc.returncode != 0 or out.stat().st_size == 0:
            summary = (
                first_error(proc.stderr, proc.returncode)
                if proc.returncode
                else "it wrote an empty library"
            )
            raise CompileError(f"{' '.join(cmd)} failed:\n{proc.stderr[-4000:]}", summary)
        fd = os.open(out, os.O_RDONLY)
        try:
            size, digest = os.fstat(fd).st_size, sha256_fd(fd)
        finally:
            os.close(fd)
    return size, digest


def _sweep(target: Path) -> None:
    """Remove what a build of ``target`` killed outright (SIGKILL) left behind: its
    temporary library and build folder. Called under ``target``'s lock, so no build
    of ``target`` is running; the files were never loaded (only ``target`` is)."""
    temporary, folder = f".{target.name}.", f".build-{target.name}-"
    with contextlib.suppress(OSError):
        for entry in os.scandir(target.parent):
            name = entry.name
            if not (name.startswith(folder) or (name.startswith(temporary) and ".tmp" in name)):
                continue
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def _matches_manifest(target: Path) -> bool:
    """Whether ``target`` exists and matches its manifest (the loader checks more)."""
    try:
        manifest = json.loads(manifest_path(target).read_text(encoding="utf-8"))
        fd = os.open(target, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except (OSError, ValueError):
        return False
    try:
        return (
            isinstance(manifest, dict)
            and manifest.get("size") == os.fstat(fd).st_size
            and manifest.get("sha256") == sha256_fd(fd)
        )
    finally:
        os.close(fd)


def _report(**fields: object) -> None:
    with contextlib.suppress(OSError, ValueError):  # the parent may be gone
        print(json.dumps(fields), file=sys.stderr, flush=True)


def _terminate(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)  # unwinds: the temporary files are removed


def main(argv: list[str] | None = None) -> int:
    """The background compile process (see the module docstring); its exit status:
    0 built or already there, 1 the compiler failed, 2 bad input, 3 busy."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 4:
        _report(status="usage", message="usage: TARGET CC FLAGS PORTABLE_FLAGS")
        return 2
    signal.signal(signal.SIGTERM, _terminate)
    with contextlib.suppress(OSError, AttributeError):  # the solve that waits comes first
        os.nice(BACKGROUND_NICENESS)
    target, cc, flags, portable = Path(args[0]), args[1], args[2].split(), args[3].split()
    data = sys.stdin.buffer.read()
    head, _, body = data.partition(b"\n")
    if len(head) != 64 or hashlib.sha256(body).hexdigest() != head.decode("ascii", "replace"):
        _report(status="source", message="the source arrived incomplete")
        return 2
    source = body.decode("utf-8")
    try:
        with file_lock(target, wait=False) as held:
            if not held:
                _report(status="busy", message="another process is compiling it")
                return BUSY
            if _matches_manifest(target):
                _report(status="present", message="already in the cache")
                return 0
            try:
                size, digest = build(source, target, cc, flags)
                used = flags
            except CompileError as exc:
                if not portable or portable == flags:
                    _report(status="failed", message=exc.summary)
                    return FAILED
                try:
                    size, digest = build(source, target, cc, portable)
                except CompileError as exc2:
                    _report(status="failed", message=exc2.summary)
                    return FAILED
                used = portable
            write_manifest(target, size, digest)
    except OSError as exc:
        _report(status="failed", message=f"cannot write {target.parent}: {exc.strerror or exc}")
        return FAILED
    _report(status="built", flags=" ".join(used))
    return 0


if __name__ == "__main__":
    sys.exit(main())
