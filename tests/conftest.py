"""Shared fixtures: the preset models, built once per test session (helper functions
are in helpers.py)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest
from helpers import seven_link_cycle

import gaitopt
from gaitopt import problems
from gaitopt.model import codegen

# The suite compiles each NLP before its first solve (the old behaviour): tests that
# compare two solves of one structure must not see a background compile land between
# them (the virtual machine and the C agree to rounding, not bit for bit). The
# background compile has its own tests (test_first_touch.py), which unset this.
os.environ.setdefault("GAITOPT_NLP_COMPILE", "yes")


# A cold run spent about a third of its time in the C compiler. Unless GAITOPT_CFLAGS
# says otherwise the suite compiles at -O0: less than half of -O1's compile time on CasADi's
# long straight-line functions, for code that runs about 30 % slower, which the suite's
# short runs do not notice (over a whole run, 145 s less CPU than -O1). No level here
# lets the compiler reorder or fuse floating-point operations, so the compiled
# functions give the default flags' bits
# (test_codegen.py::test_the_test_flags_give_the_default_flags_bits). The tests of the
# flags themselves run with the defaults (the `fresh` fixture).
TEST_CFLAGS = os.environ.setdefault("GAITOPT_CFLAGS", "-O0 -ffp-contract=off")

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
def seven() -> gaitopt.BipedModel:
    """seven_link's model (feet with heel and toe contacts, hips, knees and ankles
    actuated), built once per test session."""
    return gaitopt.build_model(problems.get("seven_link"))


@pytest.fixture(scope="session")
def seven_flat(seven: gaitopt.BipedModel) -> tuple[gaitopt.BipedModel, gaitopt.Gait]:
    """seven_link's model and its default gait (the flat-foot cycle), solved once and
    stored in ``tests/data/seven_link_flat_gait.h5``."""
    path = Path(__file__).resolve().parent / "data" / "seven_link_flat_gait.h5"
    return seven, gaitopt.load_gait(path, model=seven)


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


@pytest.fixture(scope="session")
def flat_foot_cycle(
    seven: gaitopt.BipedModel,
) -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec, object]:
    """seven_link's flat-foot cycle (``HybridGait.flat_foot``: 24 Hermite-Simpson
    intervals, 0.4 m/s, the duration free in [0.6, 1.2] s, rates within 3 rad/s, ankles
    within 0.4 rad), solved once per session in the virtual machine: ``(model, spec,
    CycleResult)`` (the Gait is ``gaitopt.optim.cycle.cycle_gait(model, result)``)."""
    from gaitopt.optim.cycle import optimize_cycle

    model, spec = seven_link_cycle("flat_foot", intervals=24, model=seven)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAITOPT_NLP_COMPILE", "no")  # one solve: the virtual machine
        res = optimize_cycle(model, spec)
    assert res.success, res.message
    return model, spec, res


@pytest.fixture(scope="session")
def walk_flat_gait(seven: gaitopt.BipedModel) -> tuple[gaitopt.BipedModel, gaitopt.Gait]:
    """seven_link's flat-foot cycle as ``flat_foot_cycle`` poses it but with 1 cm of
    swing clearance (walkable: the swing toe does not scuff the ground), solved by
    ``optimize_gait`` into a Gait with domains: ``(model, gait)``."""
    model, spec = seven_link_cycle(
        "flat_foot", hybrid_options={"clearance": 0.01}, intervals=24, model=seven
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAITOPT_NLP_COMPILE", "no")  # one solve: the virtual machine
        gait = gaitopt.optimize_gait(model, spec)
    assert gait.success, gait.message
    return model, gait


#: The test files that take longest (CPU time of a cold run, the most first). They run
#: first: pytest-xdist hands out whole files (``--dist loadfile``) in collection order,
#: so that a long file last would leave the other workers idle while it runs.
LONGEST_FIRST = (
    "test_notebooks.py",
    "test_docs_code.py",
    "test_readme.py",
    "test_evaluation.py",
    "test_controllers.py",
    "test_library.py",
    "test_stability_check.py",
    "test_example_robots.py",
    "test_gait.py",
    "test_store.py",
    "test_hybrid_walk.py",
    "test_plant.py",
    "test_dask_cluster.py",
    "test_seven_link_experiments.py",
    "test_heel_toe_walk.py",
    "test_cli_robot.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The files of :data:`LONGEST_FIRST` first, in its order; the others after them, in
    their order (each file's tests in theirs)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
