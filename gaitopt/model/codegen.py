"""Generated C for CasADi functions, compiled once and cached on disk.

:func:`compile_functions` turns CasADi functions into C with CasADi's code
generator, compiles the C with the system compiler into a shared library and
loads it back with :func:`casadi.external`. The library is cached in a user
cache folder under a key that hashes the generated source, the CasADi
version, the compiler and its flags, so a second build of the same function
(in this process or any later one) loads the library without compiling.

Environment variables
---------------------
``GAITOPT_CACHE_DIR``
    The cache folder (default ``$XDG_CACHE_HOME/gaitopt`` or
    ``~/.cache/gaitopt``).
``GAITOPT_CC``
    The C compiler (default ``$CC``, else the first of ``cc``, ``gcc``,
    ``clang`` on the PATH). Set it to an empty string to disable compilation.
``GAITOPT_PROGRESS``
    ``1``: the progress lines of slow compiles go to stderr even where it is
    not a terminal; ``0``: never (see :func:`set_progress`).
``GAITOPT_CFLAGS``
    Optimisation flags (default ``-O3 -march=native -ffp-contract=off``,
    falling back to ``-O3 -ffp-contract=off`` where the compiler refuses
    ``-march=native``; ``-O2`` or better is recommended). ``-ffp-contract=off``
    keeps the compiler from fusing multiplications and additions into FMA
    instructions where the CPU has them, so that a function gives the same
    bits on every machine and two compiled functions of the same expression
    agree exactly (with contraction, they differed by ~1e-12). Code built for
    the native CPU is cached under a key that includes the CPU's model and
    features, so a cache shared by different machines keeps one library per
    CPU.

Background compiles
-------------------
:func:`background_library` returns at once: a library missing from the
cache is compiled by a detached process (:mod:`gaitopt._util.cbuild`) that
installs it under the same lock, atomically and with its manifest, while
the caller runs the functions in the virtual machine; it outlives the
process that started it, so that the next one finds the cache warm. The
optimiser uses it for the first solve of a problem structure
(:mod:`gaitopt.optim.solve`). A compile that takes longer than
:data:`PROGRESS_AFTER` seconds prints a progress line (:func:`set_progress`).

Safety
------
* Each library is compiled under an exclusive file lock (``<library>.lock``
  in the cache folder), so processes that need the same library at once
  compile it once: one compiles, the others wait and then load it.
* The library is written to a temporary file in the cache folder and renamed
  into place; then a manifest ``<library>.sha256`` (JSON: the file's size and
  SHA-256) is written atomically beside it. Before any library is loaded
  (:func:`casadi.external`, or :func:`casadi.nlpsol` with a library path),
  its size and SHA-256 are checked against the manifest (once per process
  and file version). A library without a manifest, with a damaged one, or
  that does not match it (a truncated file, a planted one) is never loaded:
  it is rebuilt, with one warning per process.
* The cache folder is created with mode 0700. A folder (or library) that
  another user owns or that the group or others can write is never loaded
  from: the functions run in the virtual machine, with one warning naming
  the folder (``chmod 700 <folder>`` fixes it). A library or manifest with
  unsafe permissions inside a safe folder is rebuilt instead.
* Libraries are only ever loaded from inside the cache folder.
* The cache never raises: without a working compiler (none found, a
  ``GAITOPT_CC`` that fails, ``GAITOPT_CFLAGS`` the compiler refuses), or
  with a cache folder that cannot be created or written (a regular file, a
  read-only parent, no permission), the functions run in the CasADi virtual
  machine; one warning is logged per process and cause.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import json
import logging
import os
import platform
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .._util import cbuild
from .._util.cbuild import CompileError, manifest_path

#: The compile primitives live in :mod:`gaitopt._util.cbuild` (the background compile
#: process imports only that); these names are kept for the code below.
_sha256_fd = cbuild.sha256_fd
_build = cbuild.build
_write_manifest = cbuild.write_manifest


__all__ = [
    "PROGRESS_AFTER",
    "BackgroundCompile",
    "CompileError",
    "FastFunction",
    "background_library",
    "batched",
    "cache_dir",
    "cached_library",
    "checked_path",
    "compile_function",
    "compile_functions",
    "compiler",
    "generate_sources",
    "is_compiled",
    "manifest_path",
    "set_progress",
    "verified_library",
    "wait_for_background",
    "warn_fallback",
]

logger = logging.getLogger(__name__)

_DEFAULT_CFLAGS = "-O3 -march=native -ffp-contract=off"
_PORTABLE_CFLAGS = "-O3 -ffp-contract=off"
#: A manifest is a few hundred bytes; anything longer is damaged.
_MANIFEST_MAX = 4096
_lock = threading.RLock()
_loaded: dict[tuple[str, str], ca.Function] = {}
#: Causes already warned about in this process (one warning per cause).
_warned: set[str] = set()
#: Libraries whose manifest matched, by path: the file's (device, inode, size,
#: mtime, ctime) when it was hashed, so a file is hashed once per version.
_verified: dict[str, tuple[int, ...]] = {}
#: Compilers (with their flags) that cannot compile even a trivial file.
_broken_toolchains: set[tuple[str, str]] = set()
#: Counters for tests and diagnostics: how many libraries were compiled and
#: how many were found in the cache since the process started.
stats = {"compiled": 0, "cache_hits": 0, "fallbacks": 0}


class _CacheProblem(Exception):
    """The cache cannot be used; ``cause`` keys the warning, ``str()`` says why."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


def _reset_state() -> None:
    """Forget loaded libraries, verifications and warnings (for tests)."""
    with _lock:
        _loaded.clear()
        _warned.clear()
        _verified.clear()
        _broken_toolchains.clear()
        for k in stats:
            stats[k] = 0


def _warn_once(cause: str, message: str) -> None:
    with _lock:
        if cause in _warned:
            logger.debug("gaitopt.codegen: %s", message)
            return
        _warned.add(cause)
    logger.warning("gaitopt.codegen: %s", message)


def warn_fallback(cause: str, message: str) -> None:
    """Count a fallback to the virtual machine; log ``message`` once per ``cause``.

    Parameters
    ----------
    cause : str
        What went wrong, as a key: one warning per process and key.
    message : str
        Why compiled code cannot be used, and what fixes it.
    """
    with _lock:
        stats["fallbacks"] += 1
    _warn_once(
        cause, f"{message}; running CasADi functions in the virtual machine, which is slower"
    )


def _note_fallback() -> None:
    """Count a no-compiler fallback; warn once per process."""
    env = os.environ.get("GAITOPT_CC")
    if env is not None and env.strip():
        warn_fallback(
            f"no-compiler:{env}",
            f"GAITOPT_CC={env!r} is not an executable on the PATH (no C compiler)",
        )
    else:
        warn_fallback("no-compiler", "no C compiler found (set GAITOPT_CC or CC)")


def _cache_base() -> Path:
    env = os.environ.get("GAITOPT_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "gaitopt"


def _make_dir(base: Path) -> None:
    """Create ``base`` with mode 0700 (its parents as ``mkdir -p`` would) if missing."""
    if base.is_dir():
        return
    try:
        base.mkdir(mode=0o700)
    except FileNotFoundError:
        base.parent.mkdir(parents=True, exist_ok=True)
        try:
            base.mkdir(mode=0o700)
        except FileExistsError:
            if not base.is_dir():
                raise
            return
    except FileExistsError:
        if not base.is_dir():
            raise NotADirectoryError(f"{base}: exists and is not a folder") from None
        return  # created by a concurrent process
    os.chmod(base, 0o700)  # whatever the umask: this folder is gaitopt's


def cache_dir() -> Path:
    """The folder that holds compiled libraries (created on demand, mode 0700).

    Raises
    ------
    OSError
        Where the folder cannot be created.
    """
    base = _cache_base()
    _make_dir(base)
    return base


def _cache_root() -> tuple[Path, bool]:
    """The resolved cache folder and whether it is writable.

    Raises
    ------
    _CacheProblem
        Where it cannot be created, is no folder, or another user owns it or
        can write to it.
    """
    base = _cache_base()
    try:
        _make_dir(base)
        root = base.resolve()
        st = os.stat(root)
    except OSError as exc:
        why = exc.strerror or str(exc)
        if base.exists() and not base.is_dir():
            why = "it exists and is not a folder"
        elif isinstance(exc, NotADirectoryError):
            why = "a file is in the way of its parent folders"
        raise _CacheProblem(
            f"cache-create:{base}",
            f"cannot use the compile cache {base} ({why}); set GAITOPT_CACHE_DIR to a "
            "folder of your own",
        ) from None
    if not stat.S_ISDIR(st.st_mode):
        raise _CacheProblem(
            f"cache-create:{base}",
            f"cannot use the compile cache {base}: it is not a folder; set GAITOPT_CACHE_DIR "
            "to a folder of your own",
        )
    if st.st_uid != os.geteuid():
        raise _CacheProblem(
            f"cache-owner:{root}",
            f"refusing to load from the compile cache {root}: it belongs to another user "
            f"(uid {st.st_uid}); set GAITOPT_CACHE_DIR to a folder of your own",
        )
    if st.st_mode & 0o022:
        raise _CacheProblem(
            f"cache-mode:{root}",
            f"refusing to load from the compile cache {root}: the group or others can write "
            f"to it (mode {stat.S_IMODE(st.st_mode):04o}); run `chmod 700 {root}`",
        )
    return root, os.access(root, os.W_OK | os.X_OK)


def _open_entry(path: Path) -> tuple[int, os.stat_result] | str:
    """A read-only descriptor and the stat of ``path``, or why it is unsafe."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        return "missing" if isinstance(exc, FileNotFoundError) else f"cannot be read ({exc})"
    st = os.fstat(fd)
    why = ""
    if not stat.S_ISREG(st.st_mode):
        why = "is not a regular file"
    elif st.st_uid != os.geteuid():
        why = f"belongs to another user (uid {st.st_uid})"
    elif st.st_mode & 0o022:
        why = f"is writable by the group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    if why:
        os.close(fd)
        return why
    return fd, st


def _read_manifest(library: Path) -> dict[str, Any] | str:
    opened = _open_entry(manifest_path(library))
    if isinstance(opened, str):
        return "has no manifest" if opened == "missing" else f"has a manifest that {opened}"
    fd, _ = opened
    try:
        raw = os.read(fd, _MANIFEST_MAX + 1)
    finally:
        os.close(fd)
    try:
        data = json.loads(raw.decode("utf-8")) if len(raw) <= _MANIFEST_MAX else None
    except (UnicodeDecodeError, ValueError, RecursionError):
        data = None
    ok = (
        isinstance(data, dict)
        and isinstance(data.get("sha256"), str)
        and len(data["sha256"]) == 64
        and type(data.get("size")) is int
    )
    return data if ok and isinstance(data, dict) else "has a damaged manifest"


def _entry_problem(path: Path) -> tuple[str, str] | None:
    """``None`` if the library at ``path`` matches its manifest, else (kind, why).

    Kinds: ``missing``, ``unsafe`` (owner, permissions, not a file),
    ``manifest`` (none, or damaged) and ``mismatch`` (size or SHA-256).
    """
    opened = _open_entry(path)
    if isinstance(opened, str):
        return ("missing", "is missing") if opened == "missing" else ("unsafe", opened)
    fd, st = opened
    try:
        sig = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
        with _lock:
            if _verified.get(str(path)) == sig:
                return None
        manifest = _read_manifest(path)
        if isinstance(manifest, str):
            return ("manifest", manifest)
        if manifest["size"] != st.st_size:
            return (
                "mismatch",
                f"has {st.st_size} bytes where its manifest says {manifest['size']} "
                "(truncated or replaced)",
            )
        if _sha256_fd(fd) != manifest["sha256"].lower():
            return ("mismatch", "does not match the SHA-256 of its manifest (replaced)")
        with _lock:
            _verified[str(path)] = sig
        return None
    finally:
        os.close(fd)


@contextlib.contextmanager
def _file_lock(target: Path) -> Iterator[None]:
    """Hold the exclusive lock ``<target>.lock`` (released when the process dies)."""
    if not cbuild.lock_is_free(target):
        logger.info("gaitopt.codegen: waiting for another process compiling %s", target.name)
    with cbuild.file_lock(target):
        yield


def compiler() -> str | None:
    """The C compiler to use, or ``None`` when there is none."""
    env = os.environ.get("GAITOPT_CC")
    if env is not None:
        if not env.strip():
            return None
        return env if shutil.which(env.split()[0]) else None
    env = os.environ.get("CC")
    if env and env.strip() and shutil.which(env.split()[0]):
        return env
    for candidate in ("cc", "gcc", "clang"):
        if shutil.which(candidate):
            return candidate
    return None


def _cflags() -> list[str]:
    return os.environ.get("GAITOPT_CFLAGS", _DEFAULT_CFLAGS).split()


@functools.lru_cache(maxsize=1)
def _cpu_fingerprint() -> str:
    """The CPU's model and feature flags (for code built with -march=native)."""
    text = platform.machine() + platform.processor()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith(("model name", "flags", "Features", "CPU part")):
                    text += line
                if line.strip() == "":
                    break
    except OSError:
        pass
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flag_key(flags: list[str]) -> str:
    key = " ".join(flags)
    if any("native" in f for f in flags):
        key += " cpu=" + _cpu_fingerprint()
    return key


def _build_with_fallback(source: str, target: Path, cc: str, flags: list[str]) -> tuple[int, str]:
    """Compile; if the default flags are refused (no -march=native), use portable ones."""
    try:
        return _build(source, target, cc, flags)
    except CompileError:
        if "GAITOPT_CFLAGS" in os.environ or flags != _DEFAULT_CFLAGS.split():
            raise
    built = _build(source, target, cc, _PORTABLE_CFLAGS.split())  # raises if this fails too
    _warn_once(f"native:{cc}", f"{cc} refused {_DEFAULT_CFLAGS}; compiled with {_PORTABLE_CFLAGS}")
    return built


@functools.lru_cache(maxsize=8)
def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run(
            [*cc.split(), "--version"], capture_output=True, text=True, timeout=30, check=False
        )
        return out.stdout.splitlines()[0] if out.stdout else cc
    except (OSError, subprocess.SubprocessError):
        return cc


def generate_sources(
    functions: Sequence[ca.Function], name: str, *, with_header: bool = False
) -> dict[str, str]:
    """C source (and optionally a header) for ``functions``.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Functions to put in one translation unit.
    name : str
        Base name of the files (``name.c``, ``name.h``).
    with_header : bool
        Also return a header declaring the functions' C API.

    Returns
    -------
    dict
        File name to file content.
    """
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": with_header, "with_mem": False})
    for f in functions:
        cg.add(f)
    files = {f"{name}.c": cg.dump()}
    if with_header:
        with tempfile.TemporaryDirectory() as tmp:
            cwd = os.getcwd()
            try:
                os.chdir(tmp)
                cg.generate()
            finally:
                os.chdir(cwd)
            files[f"{name}.h"] = Path(tmp, f"{name}.h").read_text()
    return files


def _key(source: str, cc: str, flags: list[str]) -> str:
    h = hashlib.sha256()
    for part in (source, ca.__version__, _compiler_version(cc), _flag_key(flags), sys.platform):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def _load(path: Path, names: Sequence[str]) -> list[ca.Function]:
    """Load ``names`` from a cached library that matches its manifest.

    Raises
    ------
    PermissionError
        Where ``path`` is outside the cache folder, or does not match its
        manifest (it is then never opened as a library).
    """
    real = checked_path(path)
    problem = _entry_problem(real)
    if problem is not None:
        raise PermissionError(f"refusing to load {real}: it {problem[1]}")
    return [ca.external(n, str(real)) for n in names]


def _toolchain_works(cc: str, flags: list[str]) -> bool:
    """Whether ``cc`` with ``flags`` compiles a trivial library (after a failure)."""
    with tempfile.TemporaryDirectory(prefix="gaitopt-probe-") as tmp:
        try:
            _build_with_fallback(
                "int gaitopt_probe(void) { return 0; }\n", Path(tmp, "p.so"), cc, flags
            )
        except (CompileError, OSError):
            return False
    return True


def _obtain(
    target: Path,
    writable: bool,
    source: Callable[[], str],
    cc: str,
    flags: list[str],
    what: str = "",
) -> Path | None:
    """The library at ``target``, verified, built under the file lock if needed.

    Returns ``None`` (after one warning) where it can be neither found nor
    built; never raises for the cache's or the compiler's sake.
    """
    problem = _entry_problem(target)
    if problem is None:
        stats["cache_hits"] += 1
        return target
    if _cannot_build(target, writable, cc, flags):
        return None
    toolchain = (cc, " ".join(flags))
    try:
        with _file_lock(target):
            problem = _entry_problem(target)  # another process may have built it meanwhile
            if problem is None:
                stats["cache_hits"] += 1
                return target
            if problem[0] != "missing":
                _warn_once(
                    f"entry:{problem[0]}",
                    f"the cached library {target} {problem[1]}; it is not loaded but rebuilt",
                )
            announce = _Announcer(what or target.name.split("-")[0])
            try:
                size, digest = _build_with_fallback(source(), target, cc, flags)
            except BaseException:
                announce.finish(ok=False)
                raise
            announce.finish()
            _write_manifest(target, size, digest)
            stats["compiled"] += 1
    except CompileError as exc:
        logger.debug("gaitopt.codegen: %s", exc)
        if not _toolchain_works(cc, flags):
            _broken_toolchains.add(toolchain)
        warn_fallback(
            f"compile:{toolchain}",
            f"{cc} failed to compile {target.name} (GAITOPT_CFLAGS={toolchain[1]!r}): "
            f"{exc.summary}",
        )
        return None
    except OSError as exc:
        warn_fallback(
            f"cache-write:{target.parent}",
            f"cannot write the compile cache {target.parent} ({exc.strerror or exc}); set "
            "GAITOPT_CACHE_DIR to a writable folder",
        )
        return None
    problem = _entry_problem(target)
    if problem is not None:  # changed under us: never load it
        warn_fallback(f"entry:{problem[0]}", f"the cached library {target} {problem[1]}")
        return None
    return target


def _library_path(functions: Sequence[ca.Function], *, name: str | None = None) -> Path | None:
    """Where :func:`compile_functions` caches ``functions`` (``None``: no compiler)."""
    cc = compiler()
    if cc is None:
        return None
    label = name or functions[0].name()
    source = generate_sources(functions, label)[f"{label}.c"]
    return cache_dir().resolve() / f"{label}-{_key(source, cc, _cflags())}.so"


def _usable_root() -> tuple[Path, bool] | None:
    """The cache folder and whether it is writable, or ``None`` (with one warning per
    cause) when it cannot be used and the caller falls back to the VM."""
    try:
        return _cache_root()
    except _CacheProblem as exc:
        warn_fallback(exc.cause, str(exc))
        return None


def compile_functions(
    functions: Sequence[ca.Function], *, name: str | None = None
) -> list[ca.Function]:
    """Compile CasADi functions into one cached shared library and load them.

    Parameters
    ----------
    functions : sequence of casadi.Function
        The functions (with distinct names).
    name : str, optional
        A readable prefix for the library file.

    Returns
    -------
    list of casadi.Function
        Compiled functions with the same names, inputs and outputs; or the
        original functions (CasADi virtual machine) when no compiler is
        found, the compiler fails or the cache cannot be used, with one
        logged warning per process and cause. Never raises for the cache's
        or the compiler's sake.
    """
    functions = list(functions)
    names = [f.name() for f in functions]
    if len(set(names)) != len(names):
        raise ValueError(f"functions: names must be distinct, got {names}")
    cc = compiler()
    if cc is None:
        _note_fallback()
        return functions
    flags = _cflags()
    label = name or names[0]
    source = generate_sources(functions, label)[f"{label}.c"]
    found = _usable_root()
    if found is None:
        return functions
    root, writable = found
    target = root / f"{label}-{_key(source, cc, flags)}.so"
    with _lock:
        if all((str(target), n) in _loaded for n in names):
            stats["cache_hits"] += 1
            return [_loaded[(str(target), n)] for n in names]
        lib = _obtain(target, writable, lambda: source, cc, flags, f"{label} (C functions)")
        if lib is None:
            return functions
        try:
            loaded = _load(lib, names)
        except (OSError, RuntimeError) as exc:
            warn_fallback(f"load:{type(exc).__name__}", f"cannot load {lib}: {exc}")
            return functions
        for n, f in zip(names, loaded, strict=True):
            _loaded[(str(target), n)] = f
        return loaded


def _cannot_build(target: Path, writable: bool, cc: str, flags: Sequence[str]) -> bool:
    """Whether the library at ``target`` cannot be built here (a read-only cache, a
    compiler that failed before in this process); warns once for each."""
    if not writable:
        warn_fallback(
            f"cache-readonly:{target.parent}",
            f"cannot write the compile cache {target.parent} (permission denied or a "
            "read-only file system); set GAITOPT_CACHE_DIR to a writable folder",
        )
        return True
    toolchain = (cc, " ".join(flags))
    if toolchain in _broken_toolchains:
        warn_fallback(f"compile:{toolchain}", f"{cc} cannot compile with flags {toolchain[1]!r}")
        return True
    return False


def _cached_target(
    key_parts: Sequence[str], label: str
) -> tuple[Path, bool, str, list[str]] | None:
    """Where :func:`cached_library` keeps ``key_parts``' library, whether the cache is
    writable, the compiler and its flags; ``None`` (one warning) without a compiler or
    a usable cache."""
    cc = compiler()
    if cc is None:
        _note_fallback()
        return None
    flags = _cflags()
    h = hashlib.sha256()
    for part in (*key_parts, ca.__version__, _compiler_version(cc), _flag_key(flags), sys.platform):
        h.update(str(part).encode())
        h.update(b"\0")
    found = _usable_root()
    if found is None:
        return None
    root, writable = found
    return root / f"{label}-{h.hexdigest()[:32]}.so", writable, cc, flags


def cached_library(
    key_parts: Sequence[str], label: str, source: Callable[[], str], *, what: str = ""
) -> Path | None:
    """A compiled shared library cached under a caller-chosen key.

    For code whose generation is itself expensive (an NLP with its
    derivatives), the caller keys the cache on what determines the code
    (for instance a problem's structure) instead of on the generated source:
    ``source`` is only called, and the C compiled, on a cache miss. A
    compile that takes longer than :data:`PROGRESS_AFTER` seconds says so
    (see :func:`set_progress`).

    Parameters
    ----------
    key_parts : sequence of str
        Everything the generated code depends on; the CasADi version, the
        compiler and its flags are added.
    label : str
        A readable prefix of the file name.
    source : callable
        Returns the C source.
    what : str, optional
        What is compiled, for the progress line (default ``label``).

    Returns
    -------
    pathlib.Path or None
        The library, resolved and matching its manifest (load it right
        away, or check it again with :func:`verified_library`); or ``None``
        when no compiler is found, the compiler fails or the cache cannot be
        used (one warning per process and cause). Never raises for the
        cache's or the compiler's sake.
    """
    found = _cached_target(key_parts, label)
    if found is None:
        return None
    target, writable, cc, flags = found
    with _lock:
        return _obtain(target, writable, source, cc, flags, what or label)


# ------------------------------------------------------ progress lines
#: A compile that takes longer than this (seconds) prints a progress line.
PROGRESS_AFTER = 1.0


def _to_stderr(line: str) -> None:
    """Print ``line`` on stderr where it is a terminal (or ``GAITOPT_PROGRESS=1``)."""
    env = os.environ.get("GAITOPT_PROGRESS", "")
    stream = sys.stderr
    if env == "0" or stream is None:
        return
    if env != "1" and not (hasattr(stream, "isatty") and stream.isatty()):
        return
    stream.write(line + "\n")
    stream.flush()


_progress_sink: Callable[[str], None] | None = _to_stderr


def set_progress(progress: bool | Callable[[str], None] | None) -> None:
    """Where the compile progress lines go (the convention of :mod:`gaitopt._util.progress`).

    A compile that takes longer than :data:`PROGRESS_AFTER` seconds prints
    ``gaitopt: compiling <what> ...`` (``... in the background ...`` while the
    solve runs in the virtual machine) and, when it is done, ``gaitopt:
    <what> compiled in 3.2 s``.

    Parameters
    ----------
    progress : bool or callable
        ``True`` (the default): the lines go to stderr where it is a terminal
        (so that a program's captured output and one-line errors stay as they
        were), or wherever it goes with ``GAITOPT_PROGRESS=1``
        (``GAITOPT_PROGRESS=0``: nowhere); ``False`` or ``None``: nowhere; a
        callable receives each line (a ``str``, no newline).
    """
    global _progress_sink
    if progress is True:
        _progress_sink = _to_stderr
    elif progress is False or progress is None:
        _progress_sink = None
    elif callable(progress):
        _progress_sink = progress
    else:
        raise ValueError(
            f"progress: must be True, False or a callable taking a line of text, got {progress!r}"
        )


class _Announcer:
    """Says that a compile is running once it has taken :data:`PROGRESS_AFTER` s, and
    then how long it took."""

    def __init__(self, what: str, background: bool = False) -> None:
        self.what = what
        self.background = background
        self.t0 = time.monotonic()
        self.said = False
        self.done = False
        self._guard = threading.Lock()
        self._timer = threading.Timer(PROGRESS_AFTER, self._start)
        self._timer.daemon = True
        self._timer.start()

    def _start(self) -> None:
        with self._guard:
            if self.done:
                return
            self.said = True
        where = " in the background (solving in the virtual machine meanwhile)"
        _say(f"gaitopt: compiling {self.what}{where if self.background else ''} ...")

    def finish(self, ok: bool = True) -> None:
        self._timer.cancel()
        with self._guard:
            self.done = True
            said = self.said
        if said:
            dt = time.monotonic() - self.t0
            _say(
                f"gaitopt: ... {self.what} compiled in {dt:.1f} s"
                if ok
                else f"gaitopt: ... compiling {self.what} failed after {dt:.1f} s"
            )


def _say(line: str) -> None:
    sink = _progress_sink
    if sink is not None:
        with contextlib.suppress(Exception):  # a progress line never breaks a compile
            sink(line)


# ------------------------------------------------- background compiles
#: Background compiles of this process, by library path.
_background: dict[str, BackgroundCompile] = {}


class BackgroundCompile:
    """A library being compiled by a detached process (see :func:`background_library`).

    Attributes
    ----------
    target : pathlib.Path
        The library, once built.
    what : str
        What is compiled (for the progress lines).
    status : str
        ``"deferred"`` (not started: :meth:`start` starts it, at the latest at
        the interpreter's exit), ``"running"``, then what the compile process
        reported: ``"built"``,
        ``"present"`` (another process had built it), ``"busy"`` (another
        process is building it), ``"failed"``; ``"elsewhere"`` when another
        process was building it from the start.
    """

    def __init__(
        self,
        target: Path,
        what: str,
        *,
        elsewhere: bool = False,
        deferred: tuple[Callable[[], str], str, list[str], str] | None = None,
    ) -> None:
        self.target = target
        self.what = what
        self.status = "elsewhere" if elsewhere else "deferred" if deferred else "running"
        self.message = ""
        self._pid = os.getpid()
        self._done = threading.Event()
        self._elsewhere = elsewhere
        self._deferred = deferred

    def start(self, *, at_exit: bool = False) -> None:
        """Start a deferred compile: generate the source here (CasADi's symbolics
        are not thread-safe) and hand it to the compile process. ``at_exit``: from
        the interpreter's exit, without threads (none may start then) and without
        progress lines."""
        with _lock:
            deferred, self._deferred = self._deferred, None
            if deferred is None or os.getpid() != self._pid:
                return
            self.status = "running"
        source, cc, flags, label = deferred
        announce = None if at_exit else _Announcer(self.what, background=True)
        try:
            body = source().encode("utf-8")
        except Exception as exc:
            if announce is not None:
                announce.finish(ok=False)
            self._end("failed", str(exc))
            warn_fallback(f"source:{label}", f"cannot generate the C of {self.what} ({exc})")
            return
        if at_exit:
            _hand_off(self, body, cc, flags, None)
        else:
            threading.Thread(
                target=_hand_off, args=(self, body, cc, flags, announce), name="gaitopt-compile"
            ).start()

    def finished(self) -> bool:
        """Whether the compile has ended (the library may or may not be there)."""
        if self.status == "deferred":
            return False
        if self._elsewhere or os.getpid() != self._pid:  # another process builds it
            return cbuild.lock_is_free(self.target)
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> Path | None:
        """Wait (at most ``timeout`` s) for the compile (starting it if it was
        deferred); the library if it is ready."""
        self.start()
        if self._elsewhere or os.getpid() != self._pid:
            deadline = None if timeout is None else time.monotonic() + timeout
            while not cbuild.lock_is_free(self.target):
                if deadline is not None and time.monotonic() > deadline:
                    return None
                time.sleep(0.02)
        elif not self._done.wait(timeout):
            return None
        return self.result()

    def result(self) -> Path | None:
        """The library, verified, if the compile has ended and left it; else ``None``."""
        if not self.finished():
            return None
        return verified_library(self.target)

    def _end(self, status: str, message: str = "") -> None:
        self.status, self.message = status, message
        self._done.set()


def _portable_flags(flags: list[str]) -> str:
    """The flags the compile process falls back to (none where the user chose them)."""
    if "GAITOPT_CFLAGS" in os.environ or flags != _DEFAULT_CFLAGS.split():
        return ""
    return _PORTABLE_CFLAGS


def _hand_off(
    job: BackgroundCompile, body: bytes, cc: str, flags: list[str], announce: _Announcer | None
) -> None:
    """Start the compile process and give it the source (a non-daemon thread: the
    interpreter waits for this part at exit), then watch it from a daemon thread
    (without ``announce``, at the interpreter's exit, nobody watches).

    Nothing here touches CasADi: its symbolic objects are not thread-safe, so the
    source was generated by the caller's thread.
    """
    try:
        env = dict(os.environ)
        # The compile process imports the same gaitopt as this one.
        root = str(Path(cbuild.__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gaitopt._util.cbuild",
                str(job.target),
                cc,
                " ".join(flags),
                _portable_flags(flags),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            start_new_session=True,  # not ended by the caller's Ctrl-C; outlives it
            env=env,
            cwd=root,  # `-m` puts the folder first on sys.path: this gaitopt's, not the caller's
        )
    except Exception as exc:  # the process did not start: the VM stays
        if announce is not None:
            announce.finish(ok=False)
        job._end("failed", str(exc))
        logger.warning("gaitopt.codegen: cannot compile %s in the background: %s", job.what, exc)
        return
    assert proc.stdin is not None and proc.stderr is not None
    try:
        proc.stdin.write(hashlib.sha256(body).hexdigest().encode("ascii") + b"\n" + body)
        proc.stdin.close()
    except OSError:
        pass  # it died at once: its report says why
    if announce is None:
        return
    threading.Thread(
        target=_watch, args=(job, proc, announce), name="gaitopt-compile-watch", daemon=True
    ).start()


def _watch(job: BackgroundCompile, proc: subprocess.Popen[bytes], announce: _Announcer) -> None:
    """Wait for the compile process and record what it reported."""
    assert proc.stderr is not None
    out = proc.stderr.read().decode("utf-8", "replace")
    code = proc.wait()
    report: dict[str, Any] = {}
    for line in reversed(out.splitlines()):
        with contextlib.suppress(ValueError):
            got = json.loads(line)
            if isinstance(got, dict):
                report = got
                break
    status = str(report.get("status", "failed" if code else "built"))
    message = str(report.get("message", out.strip()[-300:] or f"exit status {code}"))
    if status == "built":
        with _lock:
            stats["compiled"] += 1
        used = str(report.get("flags", ""))
        if used == _PORTABLE_CFLAGS and used != " ".join(_cflags()):
            _warn_once(f"native:{job.target.name}", f"compiled {job.what} with {used}")
    announce.finish(ok=status in ("built", "present", "busy"))
    if status not in ("built", "present", "busy"):
        warn_fallback(
            f"background:{job.target.name}",
            f"the background compile of {job.what} failed ({message})",
        )
    job._end(status, message)


def background_library(
    key_parts: Sequence[str],
    label: str,
    source: Callable[[], str],
    *,
    what: str = "",
    defer: bool = False,
) -> Path | BackgroundCompile | None:
    """:func:`cached_library`, without waiting for the compiler.

    A library in the cache is returned at once. Otherwise a detached process
    (:mod:`gaitopt._util.cbuild`) compiles it and installs it in the cache
    (atomically, with its manifest, under the library's file lock: a library
    that another process is compiling is not compiled twice) while the caller
    goes on, typically in the CasADi virtual machine; the returned
    :class:`BackgroundCompile` says when the library is ready. ``source`` runs
    here, in the caller's thread (CasADi's symbolic objects are not
    thread-safe); a thread hands the source to the compile process, and the
    interpreter waits at exit for that, not for the compiler: the compile
    process outlives a short program, so that the next one finds the library
    in the cache. With ``defer``, not even the source is generated now: the
    compile starts at :meth:`BackgroundCompile.start` (or ``wait``), and at
    the latest when the interpreter exits, so that the call that needs the
    functions first pays nothing for their C.

    Returns
    -------
    pathlib.Path, BackgroundCompile or None
        The library; the compile under way; or ``None`` (after one warning)
        where it can be neither found nor compiled (no compiler, no usable
        cache, a compiler that failed before in this process).
    """
    found = _cached_target(key_parts, label)
    if found is None:
        return None
    target, writable, cc, flags = found
    if _entry_problem(target) is None:
        with _lock:
            stats["cache_hits"] += 1
        return target
    if _cannot_build(target, writable, cc, flags):
        return None
    with _lock:
        job = _background.get(str(target))
        if job is not None and job._pid == os.getpid() and job.status != "failed":
            return job
        if not cbuild.lock_is_free(target):
            job = BackgroundCompile(target, what or label, elsewhere=True)
        else:
            job = BackgroundCompile(target, what or label, deferred=(source, cc, flags, label))
        _background[str(target)] = job
    if not defer:
        job.start()
    return job


def _start_deferred_at_exit() -> None:
    """At the interpreter's exit: hand the deferred compiles to their processes."""
    for job in list(_background.values()):
        if job.status == "deferred" and job._pid == os.getpid():
            with contextlib.suppress(Exception):
                job.start(at_exit=True)


atexit.register(_start_deferred_at_exit)


def wait_for_background(timeout: float | None = None) -> bool:
    """Start this process's deferred background compiles and wait (at most
    ``timeout`` s in all) for every background compile; whether all have ended."""
    deadline = None if timeout is None else time.monotonic() + timeout
    for job in list(_background.values()):
        job.start()
    for job in list(_background.values()):
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        job.wait(left)
    return all(job.finished() for job in list(_background.values()))


def verified_library(path: Path) -> Path | None:
    """``path`` resolved, if it is a cached library that is safe to load now.

    Safe: inside a cache folder that only this user can write, owned by
    this user, and matching its manifest (checked once per file version).
    ``None`` otherwise (a problem with the folder is warned about once).
    """
    try:
        root, _ = _cache_root()
    except _CacheProblem as exc:
        warn_fallback(exc.cause, str(exc))
        return None
    real = Path(path).resolve()
    if root not in real.parents:
        return None
    return real if _entry_problem(real) is None else None


def checked_path(path: Path) -> Path:
    """``path`` resolved, if it lies inside the cache folder (else PermissionError)."""
    root = cache_dir().resolve()
    real = Path(path).resolve()
    if root not in real.parents:
        raise PermissionError(f"refusing to load {real}: it is outside the cache {root}")
    return real


def compile_function(f: ca.Function) -> ca.Function:
    """Compile one CasADi function (see :func:`compile_functions`)."""
    return compile_functions([f])[0]


def is_compiled(f: ca.Function) -> bool:
    """Whether ``f`` runs as compiled code (an external function)."""
    return f.class_name() == "External" or "External" in f.class_name()


def batched(f: ca.Function, n: int, *, compiled: bool = True) -> ca.Function:
    """``f`` mapped over ``n`` columns of its inputs, as one (compiled) function.

    Parameters
    ----------
    f : casadi.Function
        The function to map.
    n : int
        Number of columns (states) evaluated per call; must be >= 1.
    compiled : bool
        Compile the mapped function (the loop over columns runs in C).
    """
    if int(n) < 1:
        raise ValueError(f"n: must be >= 1, got {n}")
    fm = f.map(int(n))
    ins = fm.mx_in()
    g = ca.Function(f"{f.name()}_map{int(n)}", ins, fm.call(ins), fm.name_in(), fm.name_out())
    return compile_function(g) if compiled else g


class FastFunction:
    """Repeated calls of a CasADi function without argument conversion.

    Calling a :class:`casadi.Function` with numpy arrays converts every
    argument (tens of microseconds); this wrapper binds preallocated arrays to
    CasADi's zero-copy ``FunctionBuffer`` once, so a call copies the inputs
    into them and runs the function (about a microsecond for compiled code).
    Sparse outputs are densified (column-major); outputs are returned as (views
    of) the internal buffers, so copy them to keep them.

    Parameters
    ----------
    f : casadi.Function
        Any function with dense inputs and outputs.
    """

    def __init__(self, f: ca.Function) -> None:
        if any(not f.sparsity_out(i).is_dense() for i in range(f.n_out())) or any(
            not f.sparsity_in(i).is_dense() for i in range(f.n_in())
        ):
            ins = [ca.MX.sym(f.name_in(i), f.sparsity_in(i).shape) for i in range(f.n_in())]
            outs = [ca.densify(o) for o in f.call(ins)]
            f = ca.Function(f.name() + "_dense", ins, outs, f.name_in(), f.name_out())
        self.f = f
        self._buf, self._run = f.buffer()
        self._ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._ins):
            self._buf.set_arg(i, memoryview(a))  # type: ignore[arg-type]  # numpy's buffer
        for i, a in enumerate(self._outs):
            self._buf.set_res(i, memoryview(a))  # type: ignore[arg-type]  # numpy's buffer

    def __call__(self, *args: Any) -> list[np.ndarray]:
        for dst, src in zip(self._ins, args):
            dst[:] = np.ravel(src)
        self._run()
        return self._outs
