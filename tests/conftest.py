"""Shared fixtures: the preset models, built once per test session (helper functions
are in helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

import gaitopt
from gaitopt import problems
from gaitopt.model import codegen

PRESETS = problems.names()


@pytest.fixture(scope="session")
def models() -> dict[str, gaitopt.BipedModel]:
    return {name: gaitopt.build_model(problems.get(name)) for name in PRESETS}


@pytest.fixture(params=PRESETS)
def model(request: pytest.FixtureRequest, models: dict[str, gaitopt.BipedModel]):
    return models[request.param]


@pytest.fixture(scope="session")
def five_link_hzd() -> tuple[gaitopt.BipedModel, gaitopt.Gait]:
    """five_link and the paper experiments' HZD gait (5 cm of clearance)."""
    from gaitopt.apps.experiments import paper_gait

    model = gaitopt.build_model(problems.get("five_link"))
    gait = paper_gait(model)
    assert gait.success, gait.message
    return model, gait


@pytest.fixture
def fresh(monkeypatch, tmp_path) -> Path:
    """A new compile-cache folder (not yet created) and a codegen with no process state."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("GAITOPT_CACHE_DIR", str(cache))
    for var in ("GAITOPT_CC", "GAITOPT_CFLAGS"):
        monkeypatch.delenv(var, raising=False)
    for attr in ("_loaded", "_verified"):
        monkeypatch.setattr(codegen, attr, {})
    monkeypatch.setattr(codegen, "_warned", set())
    monkeypatch.setattr(codegen, "_broken_toolchains", set())
    monkeypatch.setattr(codegen, "stats", dict.fromkeys(codegen.stats, 0))
    return cache
