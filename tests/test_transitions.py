"""Gait transitions from a gait library in closed loop (gaitopt.library.transitions).

Each robot walks 0.4 -> 0.9 -> 0.5 m/s (switches at steps 6 and 16, 30
steps) on a small HZD library (speeds 0.3, 0.4, 0.5, 0.7, 0.9 m/s, the
targets among them; five_link on 20 intervals, RABBIT on 12) under computed
torque. The steps to get within 5 % of a target (and stay there), as the
test prints them (see docs/howto/transitions.md for the full libraries):

=========  ===========  ===========  ==================
robot      0.4 -> 0.9   0.9 -> 0.5   bound asserted (N)
=========  ===========  ===========  ==================
five_link  3            3            6
RABBIT     5            10           12
=========  ===========  ===========  ==================

The speed of the zero dynamics converges geometrically (about delta^2 per
step), slower when slowing down; a fall ends the run, so "no fall" is the
run's status.
"""

from __future__ import annotations

import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.controllers import ComputedTorque
from gaitopt.library import GaitLibrary, LibraryReference, TransitionReport, generate
from gaitopt.model import codegen
from gaitopt.sim.closed_loop import LOOP_CACHE, closed_loop
from gaitopt.sim.reference import reference_from_gait

SPEEDS = [0.3, 0.4, 0.5, 0.7, 0.9]
SCHEDULE = [(0, {"speed": 0.4}), (6, {"speed": 0.9}), (16, {"speed": 0.5})]
STEPS = 30
#: The library's mesh and the bound on the steps to within 5 % of a target. five_link's
#: slow gaits (1.25 s steps at 0.4 m/s) need 20 intervals: on 12 its 0.4 m/s gait settles
#: at 0.45 m/s under computed torque.
SETUP = {"five_link": (20, 6), "rabbit": (12, 12)}


def _problem(name: str) -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec]:
    robot, spec = problems.default_problem(name)
    if spec.hzd is None:
        spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    return gaitopt.build_model(robot), spec.replace(intervals=SETUP[name][0])


@pytest.fixture(scope="module", params=sorted(SETUP))
def walk(request, tmp_path_factory):
    """A robot, its library, the reference and the transition run."""
    name = request.param
    model, spec = _problem(name)
    path = tmp_path_factory.mktemp(name) / "lib"
    report = generate(model, spec, {"speed": SPEEDS}, path, progress=False)
    assert report.solved == len(SPEEDS)
    lib = GaitLibrary(path)
    ref = LibraryReference(lib, SCHEDULE, model)
    run = gaitopt.simulate(model, ComputedTorque(), ref, t_final=60.0, max_steps=STEPS)
    return name, model, lib, ref, run


def test_transition_reaches_every_target_without_a_fall(walk) -> None:
    name, _, _, ref, run = walk
    assert run.status == "max_steps", run.message
    rep = ref.report(run)
    assert isinstance(rep, TransitionReport) and not rep.fell
    assert len(rep.rows) == STEPS
    np.testing.assert_array_equal(rep.rows["speed"], run.events["speed"])
    np.testing.assert_array_equal(rep.rows["target_speed"][[0, 6, 16]], [0.4, 0.9, 0.5])
    assert set(rep.rows["status"]) == {"interpolated"}
    settle = rep.settling()
    assert list(settle["first_step"]) == [0, 6, 16]
    bound = SETUP[name][1]
    print(rep.settling_table())
    for row in settle:
        assert 0 <= row["steps_to_target"] <= bound, row
        assert row["final_speed"] == pytest.approx(row["target_speed"], rel=0.05)
    # The speed moves towards the new target from the switch on.
    speed = rep.rows["speed"]
    assert np.all(np.diff(speed[6:12]) > 0) and np.all(np.diff(speed[16:22]) < 0)
    # Blended at the switches only, and tracked to 1e-6 rad away from them.
    assert list(np.flatnonzero(rep.rows["blended"])) == [6, 16]
    calm = np.r_[1:6, 9:16, 20:STEPS]
    assert rep.rows["rms_y"][calm].max() < 1e-6
    assert "| step |" in rep.table() and "steps to within 5%" in rep.settling_table()


def test_switching_reuses_the_compiled_loop(walk) -> None:
    """Every impact gives the loop new reference inputs; the run builds no loop and
    compiles nothing beyond a run of the first gait alone."""
    _, model, lib, ref, run = walk
    first = reference_from_gait(model, lib.interpolate(speed=0.4))
    ctrl = ComputedTorque()
    assert closed_loop(model, ctrl, ref).loop is closed_loop(model, ctrl, first).loop
    static = gaitopt.simulate(model, ctrl, first, t_final=2.0)
    n_loops, compiled = len(LOOP_CACHE), codegen.stats["compiled"]
    again = gaitopt.simulate(model, ctrl, ref, t_final=60.0, max_steps=STEPS)
    assert (len(LOOP_CACHE), codegen.stats["compiled"]) == (n_loops, compiled)
    assert again.info["loop"] == static.info["loop"] == run.info["loop"]
    assert run.info["reference_updates"] == STEPS - 1  # every impact but the last
    np.testing.assert_array_equal(again.events["t"], run.events["t"])  # the run repeats


def _after(run: gaitopt.SimResult, k: int) -> int:
    """The index of the first sample after impact ``k``."""
    return int(np.searchsorted(run.t, run.events["t"][k], "left")) + 1


def test_blend_makes_the_outputs_continuous_at_the_switch(walk) -> None:
    """Right after a switch the blended outputs and their rates are zero (they match
    the actual post-impact state); without the blend they jump."""
    _, model, lib, _, run = walk
    plain = LibraryReference(lib, SCHEDULE, model, blend="none")
    jump = gaitopt.simulate(model, ComputedTorque(), plain, t_final=60.0, max_steps=8)
    for k in (5, 15):  # the impacts that begin steps 6 and 16
        i = _after(run, k)
        assert run.t[i] == run.events["t"][k]
        np.testing.assert_allclose(run.signals["signal_y"][:, i], 0, atol=1e-10)
        np.testing.assert_allclose(run.signals["signal_dy"][:, i], 0, atol=1e-8)
        np.testing.assert_allclose(run.signals["y_true"][:, i], 0, atol=1e-10)
    i = _after(jump, 5)
    assert np.abs(jump.signals["signal_y"][:, i]).max() > 1e-3
    assert np.abs(jump.signals["signal_dy"][:, i]).max() > 1e-2


def test_time_based_blend_matches_the_post_impact_state(walk) -> None:
    """The time-based correction cubic: at tau = 0 the corrected reference is the
    actual state's actuated angles and rates, at the step's end the gait's."""
    _, model, lib, _, run = walk
    ref = LibraryReference(lib, SCHEDULE, model, kind="time")
    assert ref.kind == "time"
    x = run.events["x_plus"][:, 5]
    data = ref.at_impact(6, float(run.events["t"][5]), x)
    assert data is not None
    base = reference_from_gait(model, lib.interpolate(speed=0.9), "time").data
    nu = model.nu
    table, old = data["table"], base["table"]
    dt, _, N = data["timing"]
    nq = model.nq
    B = np.asarray(model.B)
    np.testing.assert_allclose(table[:nu, 0], B.T @ x[:nq], atol=1e-12)
    np.testing.assert_allclose(table[nu : 2 * nu, 0], B.T @ x[nq:], atol=1e-12)

    # The end of the step: the cubic of the last interval at sigma = dt.
    def end(tb: np.ndarray) -> np.ndarray:
        a, b, c, d = (tb[i * nu : (i + 1) * nu, -1] for i in range(4))
        return np.r_[a + b * dt + c * dt**2 + d * dt**3, b + 2 * c * dt + 3 * d * dt**2]

    np.testing.assert_allclose(end(table), end(old), atol=1e-9)
    assert int(N) == table.shape[1]
    # Time-based tracking does not stabilise these gaits' zero dynamics (the walkers
    # fall within a few steps), but the switch itself is continuous: switch at once.
    early = [(0, {"speed": 0.4}), (1, {"speed": 0.5})]
    ref = LibraryReference(lib, early, model, kind="time")
    walked = gaitopt.simulate(model, ComputedTorque(), ref, t_final=60.0, max_steps=2)
    assert walked.n_steps >= 1, walked.message
    i = _after(walked, 0)
    assert walked.t[i] == walked.events["t"][0] and walked.t[-1] > walked.t[i] + 0.1
    np.testing.assert_allclose(walked.signals["signal_y"][:, i], 0, atol=1e-10)
    np.testing.assert_allclose(walked.signals["signal_dy"][:, i], 0, atol=1e-8)


def test_rate_limited_targets_pass_through_intermediate_gaits(walk) -> None:
    _, model, lib, _, _ = walk
    ref = LibraryReference(lib, SCHEDULE, model, max_change={"speed": 0.2})
    run = gaitopt.simulate(model, ComputedTorque(), ref, t_final=60.0, max_steps=12)
    rep = ref.report(run)
    assert rep.rows["gait"][5:10].tolist() == [
        "speed=0.4",
        "speed=0.6",
        "speed=0.8",
        "speed=0.9",
        "speed=0.9",
    ]
    np.testing.assert_array_equal(rep.rows["target_speed"][6:10], 0.9)


def test_speed_profile_plots_the_steps_and_targets(walk) -> None:
    from gaitopt.viz import plots

    _, _, _, ref, run = walk
    fig = plots.speed_profile(run, ref.report(run))
    ax = fig.axes[0]
    line = next(ln for ln in ax.lines if ln.get_gid() == "speed")
    np.testing.assert_array_equal(line.get_ydata(), run.events["speed"])
    assert {p.get_gid() for p in ax.patches} >= {"target", "band"}


def test_switching_references_are_refused_by_rollouts(walk) -> None:
    _, model, _, ref, _ = walk
    with pytest.raises(ValueError, match="changes its numbers at impacts"):
        gaitopt.rollouts(model, ref, [gaitopt.Rollout(ComputedTorque(), t_final=1.0)])


@pytest.mark.parametrize(
    ("schedule", "message"),
    [
        ({"speed": 0.5}, "schedule: must be a list of"),
        ([], "schedule: give at least one"),
        ([(1, {"speed": 0.5})], r"schedule\[0\].step: the first entry must be step 0"),
        ([(0, {"speed": 0.5}), (0, {"speed": 0.9})], r"schedule\[1\].step: steps must increase"),
        ([(0.0, {"speed": 0.5})], r"schedule\[0\].step: must be an integer"),
        ([(0, {"speed": 1.2})], r"schedule\[0\].speed: must be in the grid \[0.3, 0.9\]"),
        ([(0, {"speed": "fast"})], r"schedule\[0\].speed: must be a number"),
        ([(0, {"pace": 0.5})], r"schedule\[0\]: 'pace' is not an axis of the library"),
        ([(0, {})], r"schedule\[0\]: give a value for speed"),
        ([(0, 0.5)], r"schedule\[0\].targets: must be a dict"),
        ([0], r"schedule\[0\]: must be a pair"),
        (lambda step, t: {"speed": 2.0}, r"schedule\(step=0, t=0\).speed: must be in the grid"),
        (lambda step, t: 0.5, r"schedule\(step=0, t=0\): must return a dict"),
    ],
)
def test_bad_schedules_name_the_field(walk, schedule, message) -> None:
    _, model, lib, _, _ = walk
    with pytest.raises(ValueError, match=message):
        LibraryReference(lib, schedule, model)


def test_bad_options_name_the_field(walk) -> None:
    _, model, lib, ref, _ = walk
    with pytest.raises(ValueError, match="blend: must be one of"):
        LibraryReference(lib, SCHEDULE, model, blend="smooth")
    with pytest.raises(ValueError, match=r"max_change\.speed: must be a finite number > 0"):
        LibraryReference(lib, SCHEDULE, model, max_change={"speed": 0})
    with pytest.raises(ValueError, match="max_change: 'slope' is not an axis"):
        LibraryReference(lib, SCHEDULE, model, max_change={"slope": 0.1})
    with pytest.raises(ValueError, match="library: expected a GaitLibrary"):
        LibraryReference(str(lib.path), SCHEDULE, model)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tol: must be a finite number > 0"):
        ref.report(None, tol=-1)  # type: ignore[arg-type]
    late = LibraryReference(lib, lambda step, t: {"speed": 0.4 if step < 2 else 5.0}, model)
    with pytest.raises(ValueError, match=r"schedule\(step=2, t=.*\).speed: must be in the grid"):
        gaitopt.simulate(model, ComputedTorque(), late, t_final=10.0, max_steps=4)
