"""Shared fixtures: the preset models, built once per test session (helper functions
are in helpers.py)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

import gaitopt
from gaitopt import problems
from gaitopt.model import codegen

# The suite compiles each NLP before its first solve (the old behaviour): tests that
# compare two solves of one structure must not see a background compile land between
# them (the virtual machine and the C agree to rounding, not bit for bit). The
# background compile has its own tests (test_first_touch.py), which unset this.
os.environ.setdefault("GAITOPT_NLP_COMPILE", "yes")

PRESETS = problems.names()
#: Robot files whose models the physics tests check too (a URDF import: a foot link, a
#: centre of mass off its link's line), when the urdf extra is installed.
ROBOT_FILES = {
    "seven_link.urdf": Path(__file__).resolve().parent.parent / "examples/robots/seven_link.urdf"
}
_HAVE_URDF = importlib.util.find_spec("yourdfpy") is not None
MODELS = [*PRESETS, *(ROBOT_FILES if _HAVE_URDF else ())]


@pytest.fixture(scope="session")
def models() -> dict[str, gaitopt.BipedModel]:
    out = {name: gaitopt.build_model(problems.get(name)) for name in PRESETS}
    if _HAVE_URDF:
        for name, path in ROBOT_FILES.items():
            out[name] = gaitopt.build_model(gaitopt.load_robot(path))
    return out


@pytest.fixture(params=MODELS)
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
    monkeypatch.setattr(codegen, "_background", {})
    return cache
