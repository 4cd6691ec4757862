"""benchmarks/bench_nlp_domains.py compares with the code before the multi-domain
transcription by default (its ``--base``), not with the checkout itself."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _bench():
    spec = importlib.util.spec_from_file_location(
        "bench_nlp_domains", ROOT / "benchmarks" / "bench_nlp_domains.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _git(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)


def test_the_default_base_is_the_code_before_the_multi_domain_transcription() -> None:
    bench = _bench()
    args = bench.parser().parse_args([])
    assert args.base == bench.BASE and args.new == "HEAD"
    assert f"default ``{bench.BASE}``" in (bench.__doc__ or "")
    if shutil.which("git") is None or _git("rev-parse", "--git-dir").returncode != 0:
        pytest.skip("not a git checkout")
    if _git("cat-file", "-e", f"{bench.BASE}^{{commit}}").returncode != 0:
        pytest.skip(f"{bench.BASE} is not in this clone (shallow?)")
    # An ancestor of the checkout without the contact domains and the hybrid
    # description (they came with the multi-domain work), which the checkout has.
    assert _git("merge-base", "--is-ancestor", bench.BASE, "HEAD").returncode == 0
    assert _git("cat-file", "-e", f"{bench.BASE}:gaitopt/hybrid.py").returncode != 0
    assert _git("cat-file", "-e", f"{bench.BASE}:gaitopt/model/contact.py").returncode != 0
    assert _git("cat-file", "-e", "HEAD:gaitopt/hybrid.py").returncode == 0
