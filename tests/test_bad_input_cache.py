"""Bad cache and compiler settings: the CasADi VM, one warning, right numbers, no exception."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from helpers import arr

import gaitopt
from gaitopt import problems
from gaitopt._util.cache import LRUCache
from gaitopt.model import codegen
from gaitopt.optim import solve

ROOT = os.geteuid() == 0


def _fns(tag: str) -> list[ca.Function]:
    x = ca.SX.sym("x", 3)
    return [
        ca.Function(f"bad_{tag}_a", [x], [ca.sin(x) * x[1] + x[0] ** 3]),
        ca.Function(f"bad_{tag}_b", [x], [ca.exp(-x) * ca.cos(x[2])]),
    ]


def _prebuild(tag: str) -> None:
    """Valid (manifested) libraries of ``_fns(tag)``, built and loaded by another process."""
    saved = dict(codegen._loaded)
    for f in _fns(tag):
        assert codegen.is_compiled(codegen.compile_function(f))
    codegen._loaded.clear()
    codegen._loaded.update(saved)
    codegen._verified.clear()
    codegen.stats.update(dict.fromkeys(codegen.stats, 0))


def _chmod(mode: int) -> Callable[[Path, pytest.MonkeyPatch, str], str]:
    def setup(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
        cache.mkdir(mode=0o700)
        _prebuild(tag)
        os.chmod(cache, mode)
        return str(cache)

    return setup


def _file(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
    cache.write_text("not a folder")
    return str(cache)


def _under_file(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
    cache.write_text("not a folder")
    mp.setenv("GAITOPT_CACHE_DIR", str(cache / "sub"))
    return str(cache / "sub")


def _virtual_fs(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
    mp.setenv("GAITOPT_CACHE_DIR", "/proc/gaitopt-cache")  # nothing can be created there
    return "/proc/gaitopt-cache"


def _read_only_parent(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
    os.chmod(cache.parent, 0o500)
    mp.setenv("GAITOPT_CACHE_DIR", str(cache / "sub"))
    return str(cache / "sub")


def _unwritable(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
    cache.mkdir(mode=0o500)
    return str(cache)


def _other_owner(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
    cache.mkdir(mode=0o700)
    _prebuild(tag)
    os.chown(cache, 65534, 65534)
    return "another user"


def _env(var: str, value: str, expect: str) -> Callable[[Path, pytest.MonkeyPatch, str], str]:
    def setup(cache: Path, mp: pytest.MonkeyPatch, tag: str) -> str:
        mp.setenv(var, value)
        return expect

    return setup


not_root = pytest.mark.skipif(ROOT, reason="root ignores file permissions")
only_root = pytest.mark.skipif(not ROOT, reason="needs chown")

CASES = [
    pytest.param(_file, id="cache-is-a-file"),
    pytest.param(_under_file, id="cache-under-a-file"),
    pytest.param(_virtual_fs, id="cache-on-a-virtual-fs"),
    pytest.param(_read_only_parent, id="cache-under-a-read-only-parent", marks=not_root),
    pytest.param(_unwritable, id="cache-unwritable", marks=not_root),
    pytest.param(_chmod(0o770), id="cache-group-writable"),
    pytest.param(_chmod(0o702), id="cache-others-writable"),
    pytest.param(_other_owner, id="cache-of-another-user", marks=only_root),
    pytest.param(_env("GAITOPT_CC", "false", "false failed"), id="cc-false"),
    pytest.param(_env("GAITOPT_CC", "/nonexistent/cc", "/nonexistent/cc"), id="cc-nonexistent"),
    pytest.param(_env("GAITOPT_CC", "", "no C compiler"), id="cc-empty"),
    pytest.param(_env("GAITOPT_CFLAGS", "-fno-such-flag", "-fno-such-flag"), id="cflags-bogus"),
]


@pytest.mark.parametrize("setup", CASES)
def test_bad_cache_or_compiler_falls_back_to_the_vm(fresh, monkeypatch, caplog, request, setup):
    tag = request.node.callspec.id.replace("-", "_")
    expect = setup(fresh, monkeypatch, tag)
    mode = fresh.stat().st_mode if fresh.is_dir() else None
    fns = _fns(tag)
    called = []
    with caplog.at_level(logging.WARNING):
        got = [codegen.compile_function(f) for f in fns]
        lib = codegen.cached_library(["bad", tag], "bad_lib", lambda: called.append(1) or "")
    assert lib is None
    x = [0.3, -0.4, 1.1]
    for f, g in zip(fns, got, strict=True):
        assert not codegen.is_compiled(g)
        np.testing.assert_array_equal(arr(g(x)), arr(f(x)))
    warnings = _warnings(caplog)
    assert len(warnings) == 1, warnings
    (message,) = warnings
    assert expect in message and "virtual machine" in message and "\n" not in message
    if expect.startswith(str(fresh)) and "writ" in request.node.callspec.id:
        assert "chmod 700" in message or "cannot write" in message
    assert codegen.stats["fallbacks"] == 3 and codegen.stats["compiled"] == 0
    if mode is not None:  # a folder the user gave is checked, never chmodded
        assert fresh.stat().st_mode == mode
    if fresh.is_dir():
        os.chmod(fresh, 0o700)
        assert not [p for p in fresh.iterdir() if p.name.startswith(".")]
    os.chmod(fresh.parent, 0o700)


@pytest.fixture
def fresh_solvers(monkeypatch) -> None:
    """Solver caches of their own, so the solve builds (and loads) its solver."""
    monkeypatch.setattr(solve, "_structures", LRUCache(4))
    monkeypatch.setattr(solve, "_solvers", LRUCache(4))


@pytest.mark.parametrize("bad", ["no-compiler", "cache-is-a-file"])
def test_optimize_gait_in_the_vm_warns_once(fresh, fresh_solvers, monkeypatch, caplog, bad):
    if bad == "no-compiler":
        monkeypatch.setenv("GAITOPT_CC", "")
        expect = "no C compiler"
    else:
        fresh.write_text("not a folder")
        expect = str(fresh)
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    with caplog.at_level(logging.WARNING):
        gait = gaitopt.optimize_gait(model, spec)
        after_solve = _warnings(caplog)
        codegen.compile_function(_fns("after_solve")[0])  # the same cause: no second warning
    assert gait.success, gait.message
    assert gait.timing["compiled"] == 0.0
    assert len(after_solve) == 1, after_solve
    assert expect in after_solve[0] and "virtual machine" in after_solve[0]
    assert _warnings(caplog) == after_solve


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
