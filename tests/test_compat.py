"""Files written before the package's refactor load after it, and the numbers are the same.

``tests/data/pre_refactor/`` holds files written by gaitopt 0.1.0 (the flat
layout): two gaits, a simulation result and a two-gait library, with the
facts of the runs that made them (``facts.json``). They load with today's
code, and today's code reproduces them: the same solves give the same costs
and iteration counts, and the same simulation gives the same samples.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import flat_compass_gait

import gaitopt
from gaitopt import problems
from gaitopt.controllers import ComputedTorque

DATA = Path(__file__).resolve().parent / "data" / "pre_refactor"
FACTS = json.loads((DATA / "facts.json").read_text())


@pytest.fixture(scope="module")
def five_link() -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec]:
    robot, spec = problems.default_problem("five_link")
    return gaitopt.build_model(robot), spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)


def test_compass_gait_file_loads_and_is_reproduced() -> None:
    robot, spec = flat_compass_gait()  # the default problem when the file was written
    model = gaitopt.build_model(robot)
    old = gaitopt.load_gait(DATA / "compass_gait.h5", model)  # checks the model hash too
    assert old.status == FACTS["compass_gait"]["status"] and old.success
    assert old.cost == FACTS["compass_gait"]["cost"]
    assert gaitopt.check_gait(model, old).dynamics < 1e-6
    new = gaitopt.optimize_gait(model, spec)
    assert new.iterations == FACTS["compass_gait"]["iterations"]
    assert new.cost == pytest.approx(old.cost, rel=1e-10)
    np.testing.assert_allclose(new.q, old.q, atol=1e-8)
    np.testing.assert_allclose(new.u, old.u, atol=1e-6)


def test_hzd_gait_file_loads_and_is_reproduced(five_link) -> None:
    model, spec = five_link
    old = gaitopt.load_gait(DATA / "five_link_hzd.h5", model)
    assert old.bezier is not None and old.phase_range is not None
    assert old.spec == spec  # the spec's schema reads back to today's dataclass
    checks = gaitopt.check_gait(model, old)
    assert checks.hzd_output < 1e-6 and checks.periodicity < 1e-6
    new = gaitopt.optimize_gait(model, spec)
    assert new.iterations == FACTS["five_link_hzd"]["iterations"]
    assert new.cost == pytest.approx(old.cost, rel=1e-10)
    np.testing.assert_allclose(new.bezier, old.bezier, atol=1e-7)
    # A warm start from the old file's solver state is a re-solve of the same problem.
    again = gaitopt.optimize_gait(model, spec, guess=old)
    assert again.success and again.cost == pytest.approx(old.cost, rel=1e-9)


def test_sim_file_loads_and_is_reproduced(five_link) -> None:
    model, _ = five_link
    old = gaitopt.load_sim(DATA / "sim_computed_torque.h5")
    assert (old.status, old.n_steps, old.t.size) == (
        FACTS["sim"]["status"],
        FACTS["sim"]["n_steps"],
        FACTS["sim"]["n"],
    )
    assert isinstance(old.events, gaitopt.Events)
    gait = gaitopt.load_gait(DATA / "five_link_hzd.h5", model)
    scenario = problems.scenarios.get("paper-disturbance", start=0.5)
    new = gaitopt.simulate(model, ComputedTorque(), gait, t_final=1.0, scenario=scenario)
    assert new.status == old.status and new.t.size == old.t.size
    # RK4 in compiled chunks: the same arithmetic, sample for sample.
    np.testing.assert_allclose(new.x, old.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(new.u, old.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(new.events.t, old.events.t, atol=1e-12)


def test_library_file_opens(five_link) -> None:
    model, _ = five_link
    lib = gaitopt.GaitLibrary(DATA / "library.h5", model)
    assert len(lib) == FACTS["library"]["solved"] == 2
    gait = lib.query(speed=0.72)
    assert gait.success and gait.spec.speed == 0.7
    assert gaitopt.check_gait(model, gait).dynamics < 1e-6
