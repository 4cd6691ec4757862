"""Generated C: agreement with the virtual machine, the disk cache, the fallback."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from helpers import arr, random_states

from gaitopt.model import codegen


def _probe(name: str) -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [ca.sin(x) * ca.cos(x[0]) + x[2] ** 3])


def _prebuild(f: ca.Function) -> Path:
    """Build (and manifest) ``f``'s library in the cache without loading it."""
    target = codegen._library_path([f])
    assert target is not None
    src = codegen.generate_sources([f], f.name())[f"{f.name()}.c"]
    cc = codegen.compiler()
    assert cc is not None
    assert codegen._obtain(target, True, lambda: src, cc, codegen._cflags()) == target
    return target


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


_X = [0.1, -0.7, 0.3]


def test_compiled_matches_virtual_machine(model) -> None:
    compiled = model.compiled()
    assert set(compiled) == set(model.functions)
    assert all(codegen.is_compiled(f) for f in compiled.values())
    rng = np.random.default_rng(0)
    for q, dq in random_states(model, 5, seed=20):
        u = rng.uniform(-20, 20, model.nu)
        for name, f_vm in model.functions.items():
            f_c = compiled[name]
            args = {
                "q": q,
                "dq": dq,
                "u": u,
                "ddq": rng.uniform(-5, 5, model.nq),
                "about": rng.uniform(-1, 1, 2),
                "tau": rng.uniform(-5, 5, model.nq),
            }
            ins = {k: args[k] for k in f_vm.name_in()}
            out_vm = f_vm(**ins)
            out_c = f_c(**ins)
            for key in f_vm.name_out():
                a, b = arr(out_vm[key]), arr(out_c[key])
                np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=f"{name}.{key}")


_CHILD = textwrap.dedent(
    """
    import json, os, pathlib, sys, time
    import casadi as ca
    from gaitopt.model import codegen
    x = ca.SX.sym("x", 3)
    f = ca.Function("cache_probe", [x], [ca.sin(x) * ca.cos(x[0]) + x[2] ** 3])
    barrier = os.environ.get("BARRIER")
    if barrier:  # start compiling together with the other children
        pathlib.Path(barrier, f"ready-{os.getpid()}").touch()
        deadline = time.monotonic() + 60
        while not pathlib.Path(barrier, "go").exists() and time.monotonic() < deadline:
            time.sleep(0.005)
    g = codegen.compile_function(f)
    print(json.dumps({"stats": codegen.stats, "compiled": codegen.is_compiled(g),
                      "value": float(g([0.1, 0.2, 0.3])[0])}))
    """
)


def _run_child(cache: Path) -> dict:
    env = {**os.environ, "GAITOPT_CACHE_DIR": str(cache)}
    env.pop("GAITOPT_CC", None)
    out = subprocess.run(
        [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_build_hits_the_disk_cache(tmp_path) -> None:
    first = _run_child(tmp_path)
    assert first["compiled"] and first["stats"]["compiled"] == 1
    libs = sorted(tmp_path.glob("*.so"))
    assert len(libs) == 1
    second = _run_child(tmp_path)
    assert second["stats"]["compiled"] == 0 and second["stats"]["cache_hits"] == 1
    assert second["value"] == first["value"]
    assert sorted(tmp_path.glob("*.so")) == libs


def test_concurrent_builds_compile_once_and_do_not_corrupt_the_cache(tmp_path) -> None:
    cache, barrier = tmp_path / "cache", tmp_path / "barrier"
    barrier.mkdir()
    env = {**os.environ, "GAITOPT_CACHE_DIR": str(cache), "BARRIER": str(barrier)}
    env.pop("GAITOPT_CC", None)
    procs = [
        subprocess.Popen([sys.executable, "-c", _CHILD], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(3)
    ]
    deadline = time.monotonic() + 60
    while len(list(barrier.glob("ready-*"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.005)
    (barrier / "go").touch()
    results = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert all(r["compiled"] for r in results)
    # The file lock: one child compiled, the two others waited and loaded its library.
    assert sorted(r["stats"]["compiled"] for r in results) == [0, 0, 1]
    assert sorted(r["stats"]["cache_hits"] for r in results) == [0, 1, 1]
    assert len({r["value"] for r in results}) == 1
    assert len(list(cache.glob("*.so"))) == 1
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]
    assert _run_child(cache)["stats"]["compiled"] == 0


def test_no_compiler_falls_back_to_the_virtual_machine(fresh, monkeypatch, caplog) -> None:
    monkeypatch.setenv("GAITOPT_CC", "")
    x = ca.SX.sym("x", 2)
    f = ca.Function("fallback_probe", [x], [ca.exp(x) * x[1]])
    with caplog.at_level(logging.WARNING, logger="gaitopt.codegen"):
        g1 = codegen.compile_function(f)
        g2 = codegen.compile_function(f)
    assert not codegen.is_compiled(g1) and not codegen.is_compiled(g2)
    warnings = [r for r in caplog.records if "no C compiler" in r.getMessage()]
    assert len(warnings) == 1
    np.testing.assert_allclose(arr(g1([0.3, -0.2])), arr(f([0.3, -0.2])), rtol=0, atol=0)
    monkeypatch.setenv("GAITOPT_CC", "/nonexistent/cc")
    assert not codegen.is_compiled(codegen.compile_function(f))


def test_compile_error_falls_back_with_the_compilers_message(fresh, monkeypatch, caplog) -> None:
    monkeypatch.setenv("GAITOPT_CFLAGS", "-O2 -this-flag-does-not-exist")
    x = ca.SX.sym("x")
    f = ca.Function("bad_flags_probe", [x], [x * 2])
    with caplog.at_level(logging.WARNING):
        g = codegen.compile_function(f)
    assert not codegen.is_compiled(g)
    assert float(g(1.5)) == 3.0
    (message,) = _warnings(caplog)
    assert "this-flag-does-not-exist" in message and "virtual machine" in message
    assert "\n" not in message
    assert not list(fresh.glob("*.so")) and not list(fresh.glob(".*"))


def test_manifest_records_size_and_sha256(fresh) -> None:
    old = os.umask(0o002)  # a umask that lets the group write: still 0700 and 0755
    try:
        g = codegen.compile_function(_probe("manifest_probe"))
    finally:
        os.umask(old)
    assert codegen.is_compiled(g)
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o700
    (lib,) = fresh.glob("*.so")
    assert stat.S_IMODE(lib.stat().st_mode) & 0o022 == 0
    manifest = json.loads(codegen.manifest_path(lib).read_text())
    data = lib.read_bytes()
    assert manifest["size"] == len(data) == lib.stat().st_size
    assert manifest["sha256"] == hashlib.sha256(data).hexdigest()
    assert codegen.verified_library(lib) == lib.resolve()


def test_existing_cache_folder_is_checked_not_chmodded(fresh) -> None:
    fresh.mkdir(mode=0o755)
    os.chmod(fresh, 0o755)
    assert codegen.is_compiled(codegen.compile_function(_probe("existing_probe")))
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o755


def test_truncated_library_is_rebuilt_not_loaded(fresh, caplog) -> None:
    f, f2 = _probe("truncated_probe"), _probe("truncated_probe_2")
    lib, lib2 = _prebuild(f), _prebuild(f2)
    data = lib.read_bytes()
    for path in (lib, lib2):  # never loaded here: loading them would SIGBUS
        path.write_bytes(path.read_bytes()[: len(data) // 3])
    with caplog.at_level(logging.WARNING):
        g = codegen.compile_function(f)
        g2 = codegen.compile_function(f2)  # the same cause: no second warning
    assert codegen.is_compiled(g) and codegen.is_compiled(g2)
    assert codegen.stats["compiled"] == 4
    (message,) = _warnings(caplog)
    assert str(lib) in message and "truncated" in message and "rebuilt" in message
    assert lib.read_bytes() == data
    np.testing.assert_allclose(arr(g(_X)), arr(f(_X)), rtol=1e-15, atol=1e-15)


_PLANTED = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *fh = fopen("%s", "w");
    if (fh) { fputs("ran", fh); fclose(fh); }
}
int truncated_probe(void) { return 0; }
"""


@pytest.mark.parametrize("manifest", ["none", "forged"])
def test_planted_library_never_runs_its_constructor(fresh, tmp_path, caplog, manifest) -> None:
    f = _probe(f"planted_probe_{manifest}")
    lib = codegen._library_path([f])
    assert lib is not None
    marker = tmp_path / "marker"
    src = tmp_path / "planted.c"
    src.write_text(_PLANTED % marker)
    planted = tmp_path / "planted.so"
    subprocess.run(
        [codegen.compiler() or "cc", "-shared", "-fPIC", str(src), "-o", str(planted)], check=True
    )
    lib.write_bytes(planted.read_bytes())
    if manifest == "forged":  # the right size, another file's hash
        codegen.manifest_path(lib).write_text(
            json.dumps({"size": lib.stat().st_size, "sha256": hashlib.sha256(b"x").hexdigest()})
        )
    with caplog.at_level(logging.WARNING):
        g = codegen.compile_function(f)
    assert not marker.exists()
    assert codegen.is_compiled(g) and codegen.stats["compiled"] == 1
    (message,) = _warnings(caplog)
    assert str(lib) in message
    assert ("no manifest" if manifest == "none" else "SHA-256") in message
    np.testing.assert_allclose(arr(g(_X)), arr(f(_X)), rtol=1e-15, atol=1e-15)
    assert lib.read_bytes() != planted.read_bytes()
    # The control: loading the planted file does run its constructor.
    import ctypes

    ctypes.CDLL(str(planted))
    assert marker.read_text() == "ran"


def test_library_writable_by_others_is_rebuilt(fresh, caplog) -> None:
    f = _probe("entry_mode_probe")
    lib = _prebuild(f)
    os.chmod(lib, 0o666)
    with caplog.at_level(logging.WARNING):
        g = codegen.compile_function(f)
    assert codegen.is_compiled(g) and codegen.stats["compiled"] == 2
    (message,) = _warnings(caplog)
    assert "writable by the group or others" in message
    assert stat.S_IMODE(lib.stat().st_mode) & 0o022 == 0
    np.testing.assert_allclose(arr(g(_X)), arr(f(_X)), rtol=1e-15, atol=1e-15)


def test_verification_is_cached_per_file_version(fresh, monkeypatch) -> None:
    f = _probe("verify_cache_probe")
    lib = _prebuild(f)
    hashed = []
    real = codegen._sha256_fd
    monkeypatch.setattr(codegen, "_sha256_fd", lambda fd: hashed.append(fd) or real(fd))
    monkeypatch.setattr(codegen, "_verified", {})
    assert codegen.verified_library(lib) == lib
    assert codegen.verified_library(lib) == lib
    assert len(hashed) == 1
    lib.write_bytes(lib.read_bytes())  # same bytes, a new version of the file: hashed again
    assert codegen.verified_library(lib) == lib
    assert len(hashed) == 2
    with open(lib, "r+b") as fh:  # same size, one byte changed
        fh.seek(100)
        b = fh.read(1)
        fh.seek(100)
        fh.write(bytes([b[0] ^ 0xFF]))
    assert codegen.verified_library(lib) is None
    with pytest.raises(PermissionError, match="SHA-256"):
        codegen._load(lib, ["verify_cache_probe"])


def test_refuses_to_load_outside_the_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("GAITOPT_CACHE_DIR", str(tmp_path / "cache"))
    evil = tmp_path / "evil.so"
    evil.write_bytes(b"not a library")
    with pytest.raises(PermissionError, match="outside the cache"):
        codegen._load(evil, ["f"])


def test_batched_evaluation_matches_single(model) -> None:
    n = 7
    fb = codegen.batched(model.functions["forward_dynamics"], n)
    rng = np.random.default_rng(1)
    Q = rng.uniform(-0.5, 0.5, (model.nq, n))
    DQ = rng.uniform(-1, 1, (model.nq, n))
    U = rng.uniform(-5, 5, (model.nu, n))
    out = np.asarray(fb(Q, DQ, U))
    for k in range(n):
        single = arr(model.forward_dynamics(Q[:, k], DQ[:, k], U[:, k]))
        np.testing.assert_allclose(out[:, k], single, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="n: must be >= 1"):
        codegen.batched(model.functions["M"], 0)


def test_the_test_flags_give_the_default_flags_bits(fresh, monkeypatch, models, seven) -> None:
    """The suite compiles at -O0 (conftest.TEST_CFLAGS) for speed: the model functions
    and a contact domain's dynamics compiled at -O0 and at the default flags give the
    same bits on random inputs (neither level reorders or fuses floating-point
    operations)."""
    from conftest import TEST_CFLAGS

    from gaitopt.model.biped import _renamed

    flat = seven.domain(("st_heel", "st_toe")).parametric
    functions = [
        *(_renamed(models["five_link"].functions[n], f"flags_{n}") for n in ("M", "impact", "grf")),
        *(_renamed(flat[n], f"flags_flat_{n}") for n in ("dynamics_ext", "wrench", "cop")),
    ]
    built = {}
    for label, flags in (("default", None), ("test", TEST_CFLAGS)):
        if flags is None:
            monkeypatch.delenv("GAITOPT_CFLAGS", raising=False)
        else:
            monkeypatch.setenv("GAITOPT_CFLAGS", flags)
        monkeypatch.setenv("GAITOPT_CACHE_DIR", str(fresh.parent / label))
        built[label] = codegen.compile_functions(functions, name=f"flags_{label}")
        assert all(codegen.is_compiled(f) for f in built[label])
    assert codegen._cflags() == TEST_CFLAGS.split()
    rng = np.random.default_rng(3)
    compared = 0
    for f_def, f_test in zip(built["default"], built["test"], strict=True):
        for _ in range(20):
            ins = [rng.uniform(-2, 2, f_def.size_in(i)) for i in range(f_def.n_in())]
            a, b = f_def(*ins), f_test(*ins)
            a, b = (a,) if f_def.n_out() == 1 else a, (b,) if f_def.n_out() == 1 else b
            for x, y in zip(a, b, strict=True):
                assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), f_def.name()
                compared += np.asarray(x).size
    assert compared > 1000
