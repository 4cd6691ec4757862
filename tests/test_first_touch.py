"""First touch: a new structure's first solve runs in the CasADi virtual machine while a
detached process compiles its NLP into the cache; later solves (and later processes)
use the compiled code. The progress lines of slow compiles. The option to compile first.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt._util import cbuild
from gaitopt._util.cache import LRUCache
from gaitopt.model import codegen
from gaitopt.optim import solve
from gaitopt.optim.spec import HZD


@pytest.fixture
def background(fresh, monkeypatch) -> Path:
    """A fresh cache, the default compile mode (``auto``) and solver caches of their own."""
    monkeypatch.delenv("GAITOPT_NLP_COMPILE", raising=False)
    monkeypatch.setattr(solve, "_structures", LRUCache(8))
    monkeypatch.setattr(solve, "_solvers", LRUCache(8))
    return fresh


@pytest.fixture
def lines(monkeypatch) -> list[str]:
    """The compile progress lines of this test."""
    got: list[str] = []
    monkeypatch.setattr(codegen, "_progress_sink", got.append)
    return got


def _slow_cc(tmp_path: Path, *, gate: Path | None = None, delay: float = 0.0) -> str:
    """A C compiler that, for a library (``-shared``), logs its parent's pid, waits for
    ``gate`` to exist or sleeps ``delay`` seconds, and then runs ``cc``."""
    script = tmp_path / "slowcc"
    log = tmp_path / "slowcc.log"
    wait = f'while [ ! -e "{gate}" ]; do sleep 0.05; done' if gate else f"sleep {delay}"
    script.write_text(
        "#!/bin/sh\n"
        'case " $* " in *" -shared "*)\n'
        f'  echo "$PPID" >> "{log}"\n'
        f"  {wait}\n"
        "  ;;\n"
        "esac\n"
        'exec cc "$@"\n'
    )
    script.chmod(0o755)
    return str(script)


def _entries(cache: Path) -> list[str]:
    return sorted(p.name for p in cache.iterdir() if not p.name.endswith(".lock"))


def _same_optimum(a: gaitopt.Gait, b: gaitopt.Gait) -> None:
    assert a.success and b.success, (a.message, b.message)
    assert abs(a.cost - b.cost) <= 1e-8 * max(1.0, abs(a.cost))
    np.testing.assert_allclose(b.solver_state["w"], a.solver_state["w"], rtol=0, atol=1e-8)


def test_first_solve_runs_in_the_vm_and_later_ones_compiled(
    background, lines, monkeypatch, tmp_path
) -> None:
    """Compass gait: the first solve in the VM, the compile in the background (its
    progress lines: it takes over a second), the next solve compiled, the same optimum
    to 1e-8; the cache then holds the library and its manifest only, and a new process
    solves compiled from the start."""
    monkeypatch.setenv("GAITOPT_CC", _slow_cc(tmp_path, delay=1.2))
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    first = gaitopt.optimize_gait(model, spec)
    assert first.timing["compiled"] == 0.0
    assert codegen.wait_for_background(180)
    key = solve.structure_hash(model, spec)[:12]
    assert lines == [
        f"gaitopt: compiling the NLP of compass_gait ({key}) in the background "
        "(solving in the virtual machine meanwhile) ...",
        lines[1],
    ]
    assert lines[1].startswith(f"gaitopt: ... the NLP of compass_gait ({key}) compiled in ")
    assert float(lines[1].split()[-2]) >= 1.2
    second = gaitopt.optimize_gait(model, spec)
    assert second.timing["compiled"] == 1.0
    _same_optimum(first, second)
    (lib,) = background.glob("gait_nlp-*.so")
    assert _entries(background) == [lib.name, lib.name + ".sha256"]
    assert codegen.stats["compiled"] == 1
    child = (
        "import json, gaitopt\n"
        "from gaitopt import problems\n"
        "from gaitopt.model import codegen\n"
        "robot, spec = problems.default_problem('compass_gait')\n"
        "g = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)\n"
        "print(json.dumps([g.timing['compiled'], g.cost, codegen.stats['compiled']]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", child], capture_output=True, text=True, check=True
    ).stdout
    compiled, cost, builds = json.loads(out.splitlines()[-1])
    assert (compiled, builds) == (1.0, 0) and abs(cost - second.cost) <= 1e-12
    assert _entries(background) == [lib.name, lib.name + ".sha256"]


def test_an_hzd_problem_solves_the_same_in_the_vm_as_compiled(background, lines) -> None:
    """Both stages of an HZD solve (the free trajectory, then the virtual constraints)
    first run in the VM, then compiled: the same optimum to 1e-8."""
    robot, spec = problems.default_problem("compass_gait", hzd=HZD(bezier_degree=4))
    model = gaitopt.build_model(robot)
    first = gaitopt.optimize_gait(model, spec)
    assert first.timing["compiled"] == 0.0 and "free-trajectory stage" in first.message
    assert codegen.wait_for_background(300)
    assert len(list(background.glob("gait_nlp-*.so"))) == 2
    second = gaitopt.optimize_gait(model, spec)
    assert second.timing["compiled"] == 1.0
    _same_optimum(first, second)
    assert first.bezier is not None and second.bezier is not None
    np.testing.assert_allclose(second.bezier, first.bezier, rtol=0, atol=1e-8)


@pytest.mark.parametrize("how", ["option", "environment"])
def test_compile_first_solves_compiled_at_once(background, lines, monkeypatch, how) -> None:
    """``solver.compile="yes"`` (or ``GAITOPT_NLP_COMPILE=yes``) compiles before the
    first solve, which then runs compiled; nothing is left running."""
    robot, spec = problems.default_problem("compass_gait")
    if how == "option":
        spec = spec.replace(solver=dataclasses.replace(spec.solver, compile="yes"))
    else:
        monkeypatch.setenv("GAITOPT_NLP_COMPILE", "yes")
    gait = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
    assert gait.success and gait.timing["compiled"] == 1.0
    assert codegen._background == {} and codegen.stats["compiled"] == 1


def test_compile_disabled_never_compiles(background, lines) -> None:
    robot, spec = problems.default_problem("compass_gait")
    spec = spec.replace(solver=dataclasses.replace(spec.solver, compile="no"))
    model = gaitopt.build_model(robot)
    for _ in range(2):
        assert gaitopt.optimize_gait(model, spec).timing["compiled"] == 0.0
    assert codegen._background == {} and not background.exists() and lines == []


def _probe_source(tag: str) -> str:
    return f"double gaitopt_probe_{tag}(double x) {{ return 2.0 * x; }}\n"


def test_a_slow_compile_prints_its_progress_and_a_fast_one_does_not(fresh, lines, monkeypatch):
    """Compile first: a compile over PROGRESS_AFTER = 1 s (made slow by a sleep) says so
    twice, naming what it compiles and how long it took; a fast one says nothing."""
    lib = codegen.cached_library(["fast"], "probe", lambda: _probe_source("fast"), what="a probe")
    assert lib is not None and lib.exists()
    assert lines == []
    real = codegen._build_with_fallback

    def slow(*args, **kwargs):
        time.sleep(1.3)
        return real(*args, **kwargs)

    monkeypatch.setattr(codegen, "_build_with_fallback", slow)
    lib = codegen.cached_library(["slow"], "probe", lambda: _probe_source("slow"), what="a probe")
    assert lib is not None and lib.exists()
    assert lines[0] == "gaitopt: compiling a probe ..."
    assert lines[1].startswith("gaitopt: ... a probe compiled in ") and len(lines) == 2
    assert float(lines[1].split()[-2]) >= 1.3


def test_progress_lines_go_where_set_progress_says(fresh, monkeypatch, capsys) -> None:
    """Default: stderr where it is a terminal or with GAITOPT_PROGRESS=1 (never stdout);
    captured stderr without it, GAITOPT_PROGRESS=0 and set_progress(False): nothing."""
    monkeypatch.setattr(codegen, "_progress_sink", codegen._progress_sink)
    monkeypatch.setattr(codegen, "PROGRESS_AFTER", 0.0)
    codegen.set_progress(True)
    monkeypatch.delenv("GAITOPT_PROGRESS", raising=False)
    assert codegen.cached_library(["a"], "probe", lambda: _probe_source("a"), what="A") is not None
    assert capsys.readouterr() == ("", "")  # captured: not a terminal
    monkeypatch.setenv("GAITOPT_PROGRESS", "1")
    assert codegen.cached_library(["b"], "probe", lambda: _probe_source("b"), what="B") is not None
    err = capsys.readouterr()
    assert err.out == "" and err.err.splitlines()[0] == "gaitopt: compiling B ..."
    codegen.set_progress(False)
    assert codegen.cached_library(["c"], "probe", lambda: _probe_source("c"), what="C") is not None
    assert capsys.readouterr() == ("", "")
    codegen.set_progress(True)
    monkeypatch.setenv("GAITOPT_PROGRESS", "0")
    assert codegen.cached_library(["d"], "probe", lambda: _probe_source("d"), what="D") is not None
    assert capsys.readouterr() == ("", "")
    with pytest.raises(ValueError, match="progress: must be True, False or a callable"):
        codegen.set_progress("loud")  # type: ignore[arg-type]


_CHILD = """
import json, gaitopt
from gaitopt import problems
robot, spec = problems.default_problem("compass_gait")
g = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
print(json.dumps([g.success, g.timing["compiled"], g.cost]))
"""


def _child(env: dict[str, str]) -> list:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True, env=env
    )
    return json.loads(out.stdout.splitlines()[-1])


def _wait_until(cond, timeout: float = 180.0) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_the_compile_outlives_a_short_process_and_is_never_done_twice(tmp_path) -> None:
    """A process that solves and exits leaves its compile running (held here by a gate);
    a second process meanwhile does not start another; once the compile ends, a third
    process finds the library and solves compiled. Exactly one compile ran."""
    cache, gate = tmp_path / "cache", tmp_path / "go"
    env = {
        **os.environ,
        "GAITOPT_CACHE_DIR": str(cache),
        "GAITOPT_CC": _slow_cc(tmp_path, gate=gate),
    }
    env.pop("GAITOPT_NLP_COMPILE", None)
    log = tmp_path / "slowcc.log"
    try:
        ok, compiled, cost = _child(env)
        assert ok and compiled == 0.0
        assert _wait_until(log.exists)  # the compile process started and is waiting
        assert not list(cache.glob("gait_nlp-*.so"))
        ok2, compiled2, cost2 = _child(env)
        assert ok2 and compiled2 == 0.0 and abs(cost2 - cost) <= 1e-8
        gate.touch()
        (lock,) = cache.glob("gait_nlp-*.so.lock")
        lib = Path(str(lock)[: -len(".lock")])
        assert _wait_until(lambda: cbuild.lock_is_free(lib) and lib.exists())
        assert _entries(cache) == [lib.name, lib.name + ".sha256"]
        ok3, compiled3, cost3 = _child(env)
        assert ok3 and compiled3 == 1.0 and abs(cost3 - cost) <= 1e-8
        assert len(log.read_text().split()) == 1
    finally:
        gate.touch()  # never leave a compile process waiting


def test_a_compile_ended_midway_leaves_no_entry(tmp_path) -> None:
    """SIGTERM to the compile process while the compiler runs: no library, no manifest,
    no temporary file; the next process compiles it afresh."""
    cache, gate = tmp_path / "cache", tmp_path / "go"
    env = {
        **os.environ,
        "GAITOPT_CACHE_DIR": str(cache),
        "GAITOPT_CC": _slow_cc(tmp_path, gate=gate),
    }
    env.pop("GAITOPT_NLP_COMPILE", None)
    log = tmp_path / "slowcc.log"
    try:
        assert _child(env)[:2] == [True, 0.0]
        assert _wait_until(log.exists)
        worker = int(log.read_text().split()[0])
        assert "gaitopt._util.cbuild" in Path(f"/proc/{worker}/cmdline").read_bytes().decode()
        os.kill(worker, signal.SIGTERM)
        assert _wait_until(lambda: not Path(f"/proc/{worker}").exists() or _zombie(worker), 60)
        assert _entries(cache) == []
        gate.touch()
        env["GAITOPT_NLP_COMPILE"] = "yes"
        assert _child(env)[:2] == [True, 1.0]
        assert len(list(cache.glob("gait_nlp-*.so"))) == 1
    finally:
        gate.touch()  # never leave a compile process waiting


def _zombie(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat[stat.rindex(")") + 2] in "ZX"


def test_the_compile_process_refuses_a_source_cut_short(tmp_path) -> None:
    """A source whose SHA-256 does not match its header (a parent that died while
    sending it) is never compiled."""
    target = tmp_path / "lib.so"
    body = _probe_source("cut").encode()
    head = hashlib.sha256(body).hexdigest().encode()
    proc = subprocess.run(
        [sys.executable, "-m", "gaitopt._util.cbuild", str(target), "cc", "-O2", ""],
        input=head + b"\n" + body[:-10],
        capture_output=True,
        check=False,
    )
    assert proc.returncode == 2 and not target.exists()
    assert json.loads(proc.stderr.decode().splitlines()[-1])["status"] == "source"
    proc = subprocess.run(
        [sys.executable, "-m", "gaitopt._util.cbuild", str(target), "cc", "-O2", ""],
        input=head + b"\n" + body,
        capture_output=True,
        check=False,
    )
    assert proc.returncode == 0 and target.exists()
    assert cbuild.manifest_path(target).exists()


def test_a_failed_background_compile_warns_once_and_the_vm_stays(
    background, lines, monkeypatch, caplog
) -> None:
    """A compiler that fails in the compile process: one warning naming the NLP, no
    entry in the cache, and the solves stay in the VM without compiling again."""
    monkeypatch.setenv("GAITOPT_CC", "false")
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    with caplog.at_level(logging.WARNING):
        first = gaitopt.optimize_gait(model, spec)
        assert codegen.wait_for_background(120)
        second = gaitopt.optimize_gait(model, spec)
    assert first.timing["compiled"] == second.timing["compiled"] == 0.0
    _same_optimum(first, second)
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and "background compile of the NLP of compass_gait" in warnings[0]
    assert "virtual machine" in warnings[0]
    assert _entries(background) == [] and len(codegen._background) == 1


def test_a_build_sweeps_what_a_killed_build_left(tmp_path) -> None:
    """The temporary library and build folder of a build killed outright (SIGKILL runs
    no clean-up) are removed by the next build of that library, under its lock; other
    files are kept."""
    target = tmp_path / "lib.so"
    stale = [tmp_path / ".lib.so.abc123.tmp.so", tmp_path / ".lib.so.sha256.x1.tmp.sha256"]
    for p in stale:
        p.write_bytes(b"half")
    (tmp_path / ".build-lib.so-q1w2").mkdir()
    (tmp_path / ".build-lib.so-q1w2" / "src.c").write_text("int x;")
    keep = [tmp_path / ".other.so.abc.tmp.so", tmp_path / "notes.txt"]
    for p in keep:
        p.write_text("keep")
    with cbuild.file_lock(target):
        size, digest = cbuild.build(_probe_source("sweep"), target, "cc", ["-O2"])
    assert size == target.stat().st_size and len(digest) == 64
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["lib.so", "lib.so.lock", *(p.name for p in keep)]
    )


def test_the_first_solve_defers_the_c_and_the_second_starts_it(background, lines) -> None:
    """The first solve generates no C (it costs that solve nothing); the structure's
    next solve starts the compile and still runs in the VM; once the library is
    there, the next one runs compiled, at the same optimum."""
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    first = gaitopt.optimize_gait(model, spec)
    (job,) = codegen._background.values()
    assert job.status == "deferred" and first.timing["compiled"] == 0.0
    assert _entries(background) == []  # no library, no manifest, no temporary file
    second = gaitopt.optimize_gait(model, spec)
    assert job.status != "deferred" and second.timing["compiled"] == 0.0
    assert job.wait(180) == job.target
    third = gaitopt.optimize_gait(model, spec)
    assert third.timing["compiled"] == 1.0
    _same_optimum(second, third)


def test_a_compile_setting_that_is_not_one_is_named_and_ignored(monkeypatch) -> None:
    """``GAITOPT_NLP_COMPILE=yess``: a warning naming the values, and the spec's
    setting is used (the solve still succeeds: a solve never raises)."""
    from gaitopt.optim.solve import _want_compiled

    _, spec = problems.default_problem("compass_gait")
    spec = spec.replace(solver=dataclasses.replace(spec.solver, compile="no"))
    monkeypatch.setenv("GAITOPT_NLP_COMPILE", "yess")
    with pytest.warns(UserWarning, match=r"GAITOPT_NLP_COMPILE='yess' is not one of auto, yes, no"):
        assert _want_compiled(spec) == "no"
    monkeypatch.setenv("GAITOPT_NLP_COMPILE", "auto")
    assert _want_compiled(spec) == "auto"
