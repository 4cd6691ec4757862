"""Gait libraries: generation by continuation on every executor, crash safety with a
real SIGKILL, resume, lookup, interpolation and the file's schema."""

from __future__ import annotations

import dataclasses
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from helpers import free_five_link

import gaitopt
from gaitopt.controllers import ComputedTorque
from gaitopt.library import GaitLibrary, Grid, generate, parse_range
from gaitopt.library.store import read_index
from gaitopt.optim.continuation import sweep
from gaitopt.sim.poincare import find_limit_cycle
from gaitopt.sim.simulation import simulate

GRID = {"speed": [0.5, 0.6, 0.7, 0.8, 0.9, 1.0], "slope": [-0.05, 0.05]}


@pytest.fixture(scope="module")
def five_link_problem():
    robot, spec = free_five_link()
    return gaitopt.build_model(robot), spec


@pytest.fixture(scope="module")
def in_process(five_link_problem, tmp_path_factory):
    model, spec = five_link_problem
    path = tmp_path_factory.mktemp("lib") / "in_process.h5"
    report = generate(model, spec, GRID, path, progress=False)
    return path, report


def _same_gaits(a: GaitLibrary, b: GaitLibrary) -> None:
    assert len(a) == len(b) == 12
    for ga, gb in zip(a, b):
        assert (ga.spec, ga.robot.slope) == (gb.spec, gb.robot.slope)
        assert ga.status == gb.status and ga.iterations == gb.iterations
        np.testing.assert_allclose(ga.q, gb.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ga.u, gb.u, rtol=0, atol=1e-9)
        assert ga.cost == pytest.approx(gb.cost, rel=1e-12)


# ------------------------------------------------------------------ grid
def test_ranges_and_grid_validation() -> None:
    assert parse_range("0.3:1.2:0.1") == pytest.approx(np.arange(3, 13) / 10)
    assert parse_range("-0.05:0.05:0.025") == pytest.approx([-0.05, -0.025, 0, 0.025, 0.05])
    assert parse_range("0.5,0.7") == [0.5, 0.7]
    with pytest.raises(ValueError, match="speed: the step must be > 0"):
        parse_range("0.3:1:0", "speed")
    with pytest.raises(ValueError, match="slope: expected start:stop:step"):
        parse_range("a:b", "slope")
    with pytest.raises(ValueError, match="unknown axis 'height'"):
        Grid({"height": [1.0]})
    with pytest.raises(ValueError, match=r"slope: values must lie in \(-0.785"):
        Grid({"slope": [1.0]})
    with pytest.raises(ValueError, match="speed: repeated values"):
        Grid({"speed": [0.5, 0.5]})
    g = Grid(GRID)
    assert len(g) == 12 and g.shape == (6, 2)
    chains = g.chains()
    assert len(chains) == 2 and all(len(c) == 6 for c in chains)
    # Each chain sweeps the first axis in order at one slope.
    for c in chains:
        assert [p.as_dict()["speed"] for p in c] == GRID["speed"]
        assert len({p.as_dict()["slope"] for p in c}) == 1
    # More workers than chains: chains are cut from their middle outwards.
    cut = g.chains(min_chains=4)
    assert len(cut) == 4
    assert sorted(p.key for c in cut for p in c) == sorted(p.key for p in g.points())


# ------------------------------------------------------------ generation
def test_in_process_library_holds_every_point_with_its_physics(
    five_link_problem, in_process
) -> None:
    model, spec = five_link_problem
    path, report = in_process
    assert report.solved == 12 and report.failed == {}
    lib = GaitLibrary(path, model)
    assert len(lib) == 12
    for gait in lib:
        v = gait.spec.speed
        assert gait.success
        assert gait.metrics["speed"] == pytest.approx(v, rel=1e-9)
        assert gait.metrics["periodicity_residual"] < 1e-9
        assert gait.duration == pytest.approx(spec.step_length / v)
        assert gait.robot.slope in GRID["slope"]
    # Each point is the gait its chain's continuation finds (the chain swept directly).
    lib_g = {g.spec.speed: g for g in lib if g.robot.slope == 0.05}
    direct = sweep(
        gaitopt.build_model(model.robot.replace(slope=0.05)),
        [spec.replace(speed=v, duration=None) for v in GRID["speed"]],
    )
    for v, g in zip(GRID["speed"], direct, strict=True):
        np.testing.assert_allclose(g.q, lib_g[v].q, atol=1e-10)


def test_process_pool_gives_the_in_process_results(five_link_problem, in_process, tmp_path):
    model, spec = five_link_problem
    path, _ = in_process
    report = generate(model, spec, GRID, tmp_path / "pool.h5", workers=2, progress=False)
    assert report.executor == "process pool" and report.workers == 2
    _same_gaits(GaitLibrary(path), GaitLibrary(tmp_path / "pool.h5"))
    # Every worker process took part.
    workers = {row["entry_status"] for row in read_index(tmp_path / "pool.h5").values()}
    assert workers == {"solved"}
    pids = {row["worker"] for row in GaitLibrary(tmp_path / "pool.h5").entries.values()}
    assert len(pids) == 2 and str(os.getpid()) not in {p.split(":")[1] for p in pids}


def test_dask_local_cluster_gives_the_in_process_results(
    five_link_problem, in_process, tmp_path
) -> None:
    pytest.importorskip("distributed")
    model, spec = five_link_problem
    path, _ = in_process
    report = generate(
        model, spec, GRID, tmp_path / "dask.h5", executor="dask", workers=2, progress=False
    )
    assert report.executor == "dask" and report.workers == 2
    _same_gaits(GaitLibrary(path), GaitLibrary(tmp_path / "dask.h5"))


def test_failed_points_are_stored_not_dropped(five_link_problem, tmp_path) -> None:
    model, spec = five_link_problem
    # Three Ipopt iterations solve nothing: every point fails, and is kept.
    tight = spec.replace(solver=dataclasses.replace(spec.solver, max_iter=3))
    report = generate(model, tight, {"speed": [0.6, 0.7]}, tmp_path / "f.h5", progress=False)
    assert report.solved + sum(report.failed.values()) == 2
    assert sum(report.failed.values()) >= 1
    idx = read_index(tmp_path / "f.h5")
    assert len(idx) == 2
    failed = [r for r in idx.values() if r["entry_status"] == "failed"]
    assert failed and all(r["status"] == "max_iterations" and r["message"] for r in failed)
    lib = GaitLibrary(tmp_path / "f.h5")
    assert len(lib) == report.solved
    assert len(lib.summary(as_pandas=False)) == 2


def test_existing_file_and_other_model_are_refused(five_link_problem, in_process, tmp_path):
    model, spec = five_link_problem
    path, _ = in_process
    with pytest.raises(ValueError, match="exists; pass resume=True"):
        generate(model, spec, GRID, path, progress=False)
    heavy = gaitopt.build_model(model.robot.with_link("torso", mass=8.0))
    with pytest.raises(ValueError, match=r"built for model .* not this model"):
        generate(heavy, spec, GRID, path, resume=True, progress=False)
    with pytest.raises(ValueError, match="grid"):
        generate(model, spec, {"speed": [0.5]}, path, resume=True, progress=False)
    with pytest.raises(ValueError, match="not for this model"):
        GaitLibrary(path, heavy)


# ------------------------------------------------------- crash and resume
_KILLED_RUN = textwrap.dedent(
    """
    import sys
    import gaitopt
    from gaitopt import problems
    from gaitopt.library import generate
    robot, spec = problems.default_problem("five_link", hzd=None, mid_step_clearance=None)
    model = gaitopt.build_model(robot)
    grid = {"speed": [0.5, 0.6, 0.7, 0.8, 0.9, 1.0], "slope": [-0.05, 0.05]}
    generate(model, spec, grid, sys.argv[1], progress=False)
    """
)


@pytest.mark.parametrize("seed", [0, 1])
def test_sigkill_leaves_a_valid_library_that_resumes_without_duplicates(
    five_link_problem, in_process, tmp_path, seed
) -> None:
    model, spec = five_link_problem
    path = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(path)])
    rng = random.Random(seed)
    deadline = time.time() + 120
    # Wait for a few committed gaits, then kill at a random moment.
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail("the run ended before it could be killed")
        try:
            if path.exists() and len(read_index(path)) >= 3:
                break
        except OSError:
            pass
        time.sleep(0.01)
    time.sleep(rng.uniform(0.0, 0.3))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    # The file opens, and every gait in it is whole.
    lib = GaitLibrary(path)
    n_before = len(lib.entries)
    assert 3 <= n_before < 12
    for gait in lib:
        assert gait.success and gait.q.shape[1] == gait.t.size
    report = generate(model, spec, GRID, path, resume=True, progress=False)
    assert report.skipped == n_before
    assert report.solved == 12 - n_before
    assert not list(tmp_path.glob(".killed.h5.*.tmp"))  # stale temporaries removed
    # Complete, once each, and the same gaits as the uninterrupted run (the chains
    # warm-start from the stored gaits, multipliers included).
    final = GaitLibrary(path)
    assert sorted(final.entries) == sorted(GaitLibrary(in_process[0]).entries)
    _same_gaits(GaitLibrary(in_process[0]), final)
    again = generate(model, spec, GRID, path, resume=True, progress=False)
    assert again.skipped == 12 and again.solved == 0


# ------------------------------------------------------ lookup, stability
def test_query_returns_the_nearest_solved_gait(in_process) -> None:
    lib = GaitLibrary(in_process[0])
    g = lib.query(speed=0.72, slope=0.01)
    assert (g.spec.speed, g.robot.slope) == (0.7, 0.05)
    g = lib.query(speed=0.96)
    assert g.spec.speed == 1.0
    with pytest.raises(ValueError, match="height: not an axis"):
        lib.query(height=1.0)
    arr = lib.summary(as_pandas=False)
    assert arr.shape == (12,) and set(arr["entry_status"]) == {"solved"}
    assert np.all(np.isclose(arr["speed"] * arr["duration"], 0.5))


def test_stability_is_stored_on_request(five_link_problem, tmp_path) -> None:
    model, spec = five_link_problem
    spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    generate(model, spec, {"speed": [0.8, 0.85]}, tmp_path / "s.h5", stability=True, progress=False)
    lib = GaitLibrary(tmp_path / "s.h5")
    assert lib.stability_controller == "computed-torque"
    for key in lib.entries:
        st = lib.stability(key)
        assert st is not None and st["status"] in ("stable", "unstable")
        assert st["method"] == "restricted_map+closed_loop"
        gait = lib.gait(key)
        direct = find_limit_cycle(model, ComputedTorque(), gait)
        np.testing.assert_allclose(
            np.sort(np.abs(st["eigenvalues"])), np.sort(np.abs(direct.eigenvalues)), atol=1e-8
        )
        assert st["stable"] == direct.stable
        assert st["max_abs"] == pytest.approx(np.abs(direct.eigenvalues).max())


# ---------------------------------------------------------- interpolation
@pytest.fixture(scope="module")
def hzd_library(five_link_problem, tmp_path_factory):
    model, spec = five_link_problem
    spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    path = tmp_path_factory.mktemp("hzd") / "hzd.h5"
    report = generate(model, spec, {"speed": [0.8, 0.85, 0.9]}, path, progress=False)
    return model, GaitLibrary(path), report


def test_continuation_saves_iterations_on_hzd_sweeps(five_link_problem, hzd_library, tmp_path):
    """Warm starts from the chain's last gait skip the free-trajectory stage and most
    of the barrier iterations of a cold HZD solve (benchmarks/bench_library.py has the
    20-point sweep)."""
    model, spec = five_link_problem
    spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    _, lib, warm = hzd_library
    cold = generate(
        model,
        spec,
        {"speed": [0.8, 0.85, 0.9]},
        tmp_path / "cold.h5",
        progress=False,
        continuation=False,
    )
    assert warm.solved == cold.solved == 3
    first = lib.gait(lib.grid.points()[0].key).iterations  # a cold start in both
    assert warm.iterations - first < 0.5 * (cold.iterations - first)
    # Both find the same gaits.
    for gw, gc in zip(lib, GaitLibrary(tmp_path / "cold.h5")):
        np.testing.assert_allclose(gw.bezier, gc.bezier, atol=1e-4)


def test_interpolation_at_a_grid_point_is_that_gait(hzd_library) -> None:
    _, lib, _ = hzd_library
    gi = lib.interpolate(speed=0.85)
    g = lib.query(speed=0.85)
    assert gi.success and gi.status == "interpolated"
    np.testing.assert_allclose(gi.bezier, g.bezier, atol=1e-12)
    np.testing.assert_allclose(gi.q, g.q, atol=1e-12)
    assert gi.metrics["periodicity_residual"] < 1e-9


@pytest.mark.parametrize("speed", [0.825, 0.875])
def test_interpolated_hzd_gait_is_nearly_periodic_and_walks(hzd_library, speed) -> None:
    """Between grid points the blended Bezier coefficients are within 0.02 of the gait
    optimised there, its impact map closes to 5e-3, and computed torque tracking it
    walks at the requested speed."""
    model, lib, _ = hzd_library
    gi = lib.interpolate(speed=speed)
    assert gi.success, gi.message
    assert gi.metrics["periodicity_residual"] < 5e-3
    assert gi.duration == pytest.approx(0.5 / speed)
    direct = gaitopt.optimize_gait(model, gi.spec, guess=lib.query(speed=speed))
    assert direct.success
    assert np.abs(direct.bezier - gi.bezier).max() < 0.02
    assert gi.cost == pytest.approx(direct.cost, rel=0.01)
    run = simulate(model, ComputedTorque(), gi, t_final=10.0, max_steps=10)
    assert run.status == "max_steps", run.message
    assert run.events["speed"][-1] == pytest.approx(speed, rel=0.005)


def test_interpolation_refuses_points_outside_or_unsolved(in_process, hzd_library) -> None:
    _, lib, _ = hzd_library
    with pytest.raises(ValueError, match=r"speed: 1.2 is outside the grid \[0.8, 0.9\]"):
        lib.interpolate(speed=1.2)
    two = GaitLibrary(in_process[0])
    with pytest.raises(ValueError, match="slope: give a value"):
        two.interpolate(speed=0.75)
    with pytest.raises(ValueError, match="tol: must be > 0"):
        two.interpolate(tol=0, speed=0.75, slope=0.05)


def test_interpolation_flags_a_blend_that_is_not_periodic(in_process) -> None:
    """Across the slope axis (uphill to downhill, 0.1 rad apart) the blended gait does not
    close through the impact map: it is returned as not_periodic."""
    lib = GaitLibrary(in_process[0])
    gi = lib.interpolate(speed=0.75, slope=0.0)
    assert gi.metrics["periodicity_residual"] > 0.05
    assert gi.status == "not_periodic" and not gi.success
    assert "above tol" in gi.message


# ------------------------------------------------------------ refinement
#: The README's interpolation point, inside the README test's smaller grid (the
#: same four corners as the README's own grid).
README_POINT = {"speed": 0.75, "slope": 0.01}


@pytest.fixture(scope="module")
def readme_library(five_link_problem, tmp_path_factory):
    """The README's HZD library on its test's grid, a blend and a refinement at the
    README's point, and a cold solve there."""
    model, spec = five_link_problem
    spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    path = tmp_path_factory.mktemp("readme") / "lib.h5"
    generate(model, spec, {"speed": [0.7, 0.8], "slope": [0.0, 0.02]}, path, progress=False)
    lib = GaitLibrary(path)
    at = gaitopt.build_model(model.robot.replace(slope=0.01))
    cold = gaitopt.optimize_gait(at, spec.replace(speed=0.75, duration=None))
    return model, lib, at, cold


def test_refined_interpolation_is_an_optimised_periodic_gait(readme_library) -> None:
    """At the README's point the blend does not close (residual 0.08); refined, it is an
    optimal periodic gait in fewer iterations than a cold solve, at a lower cost (the
    cold solve finds another local optimum, 1 % costlier, there) that a warm start from
    the nearest grid gait finds too."""
    model, lib, at, cold = readme_library
    blend = lib.interpolate(**README_POINT)
    assert blend.status == "not_periodic" and blend.metrics["periodicity_residual"] > 0.05
    assert blend.solver_state["w"].shape == lib.query(**README_POINT).solver_state["w"].shape
    gait = lib.interpolate(**README_POINT, refine=True, model=model)
    assert gait.status == "optimal" and gait.success, gait.message
    assert gait.message.startswith("refined from the interpolant (periodicity residual 7.9")
    assert f"in {gait.iterations} Ipopt iterations" in gait.message
    assert gait.metrics["periodicity_residual"] < 1e-9
    assert gait.metrics["interpolant_residual"] == blend.metrics["periodicity_residual"]
    assert gait.metrics["speed"] == pytest.approx(0.75, rel=1e-9)
    assert gait.robot.slope == 0.01 and gait.model_hash == at.hash
    assert cold.success and 0 < gait.iterations < cold.iterations
    assert gait.cost < cold.cost * (1 - 1e-3)
    nearest = gaitopt.optimize_gait(at, gait.spec, guess=lib.query(**README_POINT))
    assert nearest.success
    assert gait.cost == pytest.approx(nearest.cost, rel=1e-6)
    # "auto" refines this blend, which is above tol, to the same gait.
    auto = lib.interpolate(**README_POINT, refine="auto")
    assert auto.status == "optimal" and auto.cost == pytest.approx(gait.cost, rel=1e-12)


def test_refined_interpolation_finds_the_cold_solves_optimum(readme_library) -> None:
    """Where the cold solve finds the same local optimum, the refined gait has its cost
    to 1e-6, in fewer iterations."""
    _, lib, at, _ = readme_library
    spec = lib.base_spec.replace(speed=0.72, duration=None)
    cold = gaitopt.optimize_gait(at, spec)
    gait = lib.interpolate(speed=0.72, slope=0.01, refine=True)
    assert gait.status == cold.status == "optimal", gait.message
    assert gait.metrics["periodicity_residual"] < 1e-9
    assert gait.cost == pytest.approx(cold.cost, rel=1e-6)
    assert gait.iterations < cold.iterations


def test_interpolation_without_refinement_is_the_blend(readme_library) -> None:
    _, lib, _, _ = readme_library
    plain = lib.interpolate(**README_POINT)
    off = lib.interpolate(**README_POINT, refine=False, tol=0.05)
    assert off.status == plain.status == "not_periodic" and off.iterations == 0
    assert off.message == plain.message and off.cost == plain.cost
    np.testing.assert_array_equal(off.q, plain.q)
    # "auto" leaves a blend within tol alone: at a grid point it is that gait.
    at_grid = lib.interpolate(speed=0.7, slope=0.0, refine="auto")
    assert at_grid.status == "interpolated" and at_grid.iterations == 0
    assert "refined" not in at_grid.message


def test_refinement_that_cannot_converge_returns_the_blend(readme_library) -> None:
    _, lib, _, _ = readme_library
    gait = lib.interpolate(**README_POINT, refine=True, refine_max_iter=1)
    assert gait.status == "not_periodic" and not gait.success
    assert gait.iterations == 0 and gait.metrics["periodicity_residual"] > 0.05
    assert "the refinement from it failed after" in gait.message
    assert "(at most 1 per attempt): max_iterations" in gait.message


def test_refinement_refuses_another_model_and_bad_options(readme_library) -> None:
    model, lib, _, _ = readme_library
    other = gaitopt.build_model(model.robot.replace(slope=0.02))
    with pytest.raises(ValueError, match=rf"model: .* was built for model {model.hash}, not "):
        lib.interpolate(**README_POINT, refine=True, model=other)
    with pytest.raises(ValueError, match="model: expected a BipedModel or None, got str"):
        lib.interpolate(**README_POINT, model="five_link")
    with pytest.raises(ValueError, match=r"refine: must be one of 'auto', got 'yes'"):
        lib.interpolate(**README_POINT, refine="yes")
    with pytest.raises(ValueError, match="refine: must be True, False or 'auto', got 1"):
        lib.interpolate(**README_POINT, refine=1)
    with pytest.raises(ValueError, match="refine_max_iter: must be"):
        lib.interpolate(**README_POINT, refine=True, refine_max_iter=0)


def test_library_cli(five_link_problem, tmp_path, capsys) -> None:
    from gaitopt.apps.cli import main

    out = tmp_path / "cli.h5"
    code = main(
        [
            "library",
            "generate",
            "--problem",
            "five_link",
            "--speed",
            "0.6:0.8:0.1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "solved now" in text and "| 3 " in text.replace("  ", " ")
    assert len(GaitLibrary(out)) == 3
    assert main(["library", "show", str(out)]) == 0
    assert "0.7" in capsys.readouterr().out
    assert (
        main(
            [
                "library",
                "generate",
                "--problem",
                "five_link",
                "--speed",
                "1:0.5:0.1",
                "--out",
                str(tmp_path / "x.h5"),
            ]
        )
        == 2
    )
    assert "--speed: stop 0.5 is below start 1" in capsys.readouterr().err
    assert (
        main(
            [
                "library",
                "generate",
                "--problem",
                "five_link",
                "--speed",
                "0.6",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
