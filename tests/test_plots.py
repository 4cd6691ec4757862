"""Figures, animations and the demo: the figures' data are the inputs'."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import check_demo_outputs, flat_compass_gait
from PIL import Image

import gaitopt
from gaitopt.controllers import AdaptiveSlidingMode, ComputedTorque, RecurrentRBF, SlidingMode
from gaitopt.library import GaitLibrary, generate
from gaitopt.problems import scenarios
from gaitopt.sim.poincare import find_limit_cycle
from gaitopt.sim.simulation import simulate
from gaitopt.viz import animation as animate
from gaitopt.viz import plots


@pytest.fixture(scope="module")
def runs(five_link_hzd):
    model, gait = five_link_hzd
    a = scenarios.get("paper-disturbance", start=1.5)
    full = simulate(
        model,
        AdaptiveSlidingMode(compensator=RecurrentRBF(), sample_time=1e-3),
        gait,
        t_final=4.0,
        scenario=a,
    )
    smc = simulate(model, SlidingMode(sample_time=1e-3), gait, t_final=4.0, scenario=a)
    return model, gait, full, smc


def _line(fig, gid, ax_index=None):
    axes = fig.axes if ax_index is None else [fig.axes[ax_index]]
    found = [ln for ax in axes for ln in ax.lines if ln.get_gid() == gid]
    assert found, gid
    return found


def _impact_times(ax) -> np.ndarray:
    return np.array([ln.get_xdata()[0] for ln in ax.lines if ln.get_gid() == "impact"])


def test_joint_angles_plot_the_states_and_mark_the_impacts(runs) -> None:
    _, gait, run, _ = runs
    fig = plots.joint_angles(run)
    ax = fig.axes[0]
    for i in range(run.q.shape[0]):
        (ln,) = _line(fig, f"q{i}")
        np.testing.assert_array_equal(ln.get_xdata(), run.t)
        np.testing.assert_array_equal(ln.get_ydata(), run.q[i])
    np.testing.assert_allclose(_impact_times(ax), run.events["t"])
    assert run.n_steps >= 5
    # A gait: one step, its impact at the end.
    fig = plots.joint_angles(gait)
    np.testing.assert_allclose(_impact_times(fig.axes[0]), [gait.duration])


def test_phase_portraits_show_the_orbits_and_the_impact_jumps(runs) -> None:
    _, _, run, _ = runs
    fig = plots.phase_portraits(run)
    nq = run.q.shape[0]
    for i in range(nq):
        (ln,) = _line(fig, f"orbit{i}", i)
        np.testing.assert_array_equal(ln.get_xdata(), run.q[i])
        np.testing.assert_array_equal(ln.get_ydata(), run.dq[i])
        jumps = _line(fig, "impact", i)
        assert len(jumps) == run.n_steps
        for k, jl in enumerate(jumps):
            xm, xp = run.events["x_minus"][:, k], run.events["x_plus"][:, k]
            np.testing.assert_allclose(jl.get_xdata(), [xm[i], xp[i]])
            np.testing.assert_allclose(jl.get_ydata(), [xm[nq + i], xp[nq + i]])


def test_energy_plot_is_the_simulated_energy(runs) -> None:
    model, _, run, _ = runs
    fig = plots.energy(run, model)
    (tot,) = _line(fig, "total")
    (kin,) = _line(fig, "kinetic")
    (pot,) = _line(fig, "potential")
    np.testing.assert_allclose(tot.get_ydata(), run.energy, atol=1e-8)
    np.testing.assert_allclose(kin.get_ydata() + pot.get_ydata(), tot.get_ydata(), atol=1e-9)
    assert np.all(kin.get_ydata() >= 0)


def test_stride_and_hip_plots_follow_the_steps(runs) -> None:
    model, _, run, _ = runs
    (ln,) = _line(plots.stride_length(run), "stride")
    np.testing.assert_allclose(ln.get_ydata(), run.events["step_length"])
    np.testing.assert_array_equal(ln.get_xdata(), np.arange(1, run.n_steps + 1))
    # World frame: each touchdown lands one step length further on (flat ground).
    w = plots.walk_of(run)
    feet = plots.world_points(w, model, ["swing_foot"])["swing_foot"]
    pre = np.searchsorted(run.t, run.events["t"], side="left")
    np.testing.assert_allclose(feet[0, pre], np.cumsum(run.events["step_length"]), atol=1e-9)
    np.testing.assert_allclose(feet[1, pre], 0.0, atol=1e-6)
    fig = plots.hip_position(run, model)
    (hx,) = _line(fig, "hip_x")
    # The hip is continuous through the impacts in the world frame.
    assert np.abs(np.diff(hx.get_ydata())).max() < 0.01
    assert hx.get_ydata()[-1] - hx.get_ydata()[0] == pytest.approx(
        run.events["step_length"].sum(), abs=0.5
    )
    fig = plots.hip_velocity(run, model)
    (vx,) = _line(fig, "hip_vx")
    k = run.t.size // 3
    v = model.functions["point_velocities"](run.q[:, k], run.dq[:, k])[2]
    assert vx.get_ydata()[k] == pytest.approx(float(v[0]))
    np.testing.assert_allclose(_impact_times(fig.axes[0]), run.events["t"])


def test_tracking_plot_shows_actual_and_desired(runs) -> None:
    model, _, run, _ = runs
    fig = plots.tracking(run, model)
    act = np.asarray(model.B).T @ run.q
    for j in range(model.nu):
        (a,) = _line(fig, f"actual{j}", j)
        (d,) = _line(fig, f"desired{j}", j)
        np.testing.assert_allclose(a.get_ydata(), act[j])
        np.testing.assert_allclose(a.get_ydata() - d.get_ydata(), run.signals["signal_y"][j])


def test_comparison_plots_have_one_panel_per_run(runs) -> None:
    _, _, full, smc = runs
    pair = {"with adaptive SMC": full, "without": smc}
    fig = plots.torques(pair, event_time=1.5)
    assert len(fig.axes) == 2
    assert fig.axes[0].get_title().startswith("(A) with adaptive SMC")
    for ax, run in zip(fig.axes, (full, smc)):
        lines = [ln for ax_ in [ax] for ln in ax_.lines if ln.get_gid().startswith("u")]
        for j, ln in enumerate(lines):
            np.testing.assert_array_equal(ln.get_ydata(), run.u[j])
        assert [ln.get_xdata()[0] for ln in ax.lines if ln.get_gid() == "event"] == [1.5]
    fig = plots.tracking_errors(pair)
    for ax, run in zip(fig.axes, (full, smc)):
        e0 = next(ln for ln in ax.lines if ln.get_gid() == "e0")
        np.testing.assert_array_equal(e0.get_ydata(), run.signals["signal_y"][0])


def test_eigenvalue_plot_places_them_in_the_unit_circle(runs) -> None:
    model, gait, _, _ = runs
    lc = find_limit_cycle(model, ComputedTorque(), gait)
    fig = plots.eigenvalues(lc)
    (ev,) = _line(fig, "eigenvalues")
    np.testing.assert_allclose(ev.get_xdata(), lc.eigenvalues.real)
    np.testing.assert_allclose(ev.get_ydata(), lc.eigenvalues.imag)
    (uc,) = _line(fig, "unit_circle")
    np.testing.assert_allclose(np.hypot(uc.get_xdata(), uc.get_ydata()), 1.0)
    assert "stable" in fig.axes[0].get_title()


def test_library_plots(five_link_hzd, tmp_path) -> None:
    model, _ = five_link_hzd
    from gaitopt import problems

    _, spec = problems.default_problem("five_link")
    spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    generate(
        model, spec, {"speed": [0.8, 0.85, 0.9]}, tmp_path / "l", stability=True, progress=False
    )
    lib = GaitLibrary(tmp_path / "l")
    arr = lib.summary(as_pandas=False)
    fig = plots.library_metrics(lib)
    (cot,) = _line(fig, "cost_of_transport@nan")
    np.testing.assert_allclose(cot.get_xdata(), arr["speed"])
    np.testing.assert_allclose(cot.get_ydata(), arr["cost_of_transport"])
    fig = plots.library_stability(lib)
    (st,) = _line(fig, "max_abs@nan")
    np.testing.assert_allclose(st.get_ydata(), arr["max_abs_eigenvalue"])
    assert np.all(st.get_ydata() < 1)


# ---------------------------------------------------------------- animation
def test_stick_figure_frames_keep_the_links_rigid_and_the_foot_planted(runs) -> None:
    model, _, run, _ = runs
    fr = animate.frames(run, model, fps=50)
    segs = fr["segments"]
    lengths = np.linalg.norm(segs[:, :, 1] - segs[:, :, 0], axis=-1)
    np.testing.assert_allclose(
        lengths, [lk.length for lk in model.robot.links] * np.ones((len(fr["t"]), 1)), atol=1e-9
    )
    # During the first step the stance foot (the stance shin's distal end) stays at the
    # origin; during the second it is where the swing foot landed.
    shin = fr["names"].index(model.robot.legs[0][0])
    first = fr["t"] < run.events["t"][0]
    np.testing.assert_allclose(segs[first, shin, 1], 0.0, atol=1e-9)
    second = (fr["t"] > run.events["t"][0]) & (fr["t"] < run.events["t"][1])
    np.testing.assert_allclose(segs[second, shin, 1, 0], run.events["step_length"][0], atol=1e-9)
    # The links are connected: the stance shin starts where the stance thigh ends (knee).
    thigh = fr["names"].index(model.robot.legs[0][1])
    np.testing.assert_allclose(segs[:, shin, 0], segs[:, thigh, 1], atol=1e-9)


def test_animation_and_filmstrip_files(runs, tmp_path) -> None:
    model, gait, run, _ = runs
    path = animate.animate(gait, tmp_path / "step.gif", model=model, fps=10)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == len(animate.frames(gait, model, fps=10)["t"])
    assert not list(tmp_path.glob(".step*"))  # no temporary file left behind
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        animate.animate(gait, tmp_path / "x.avi", model=model)
    if shutil.which("ffmpeg") is None:
        with pytest.raises(ValueError, match="ffmpeg"):
            animate.animate(gait, tmp_path / "x.mp4", model=model)
    fig = animate.filmstrip(run, tmp_path / "strip.png", model=model, n=6)
    gids = {ln.get_gid() for ln in fig.axes[0].lines if ln.get_gid().startswith("frame")}
    assert gids == {f"frame{j}" for j in range(6)}
    # Time labels: the first figure's is the run's start, later ones are the
    # sampled frames' times, and no two labels stand closer than 0.3 m.
    t = animate.frames(run, model, fps=1000.0)["t"]
    labels = fig.axes[0].texts
    assert labels and labels[0].get_text() == f"{t[0]:.2f} s"
    sampled = {f"{t[i]:.2f} s" for i in np.linspace(0, len(t) - 1, 6).round().astype(int)}
    assert {lb.get_text() for lb in labels} <= sampled
    xs = [lb.xy[0] for lb in labels]
    assert np.all(np.diff(xs) >= 0.3)
    with Image.open(tmp_path / "strip.png") as im:
        assert im.format == "PNG"
    with pytest.raises(ValueError, match="n: need at least 2"):
        animate.filmstrip(run, n=1, model=model)


# ------------------------------------------------------------- several gaits
def _gid_lines(ax, prefix):
    return [ln for ln in ax.lines if str(ln.get_gid()).startswith(prefix)]


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_labels_name_robot_controller_and_speed_and_are_unique(runs) -> None:
    _, gait, full, smc = runs
    items = plots.labelled([gait, smc, gait, smc])
    labels = [label for label, _ in items]
    g = f"five_link {gait.metrics['speed']:.2f} m/s"
    r = f"five_link SlidingMode {np.mean(smc.events['speed']):.2f} m/s"
    assert labels == [g, r, f"{g} (2)", f"{r} (2)"]
    # The walks are the inputs' arrays, in order; a dict's keys are the labels.
    np.testing.assert_array_equal(items[1][1].q, smc.q)
    assert [label for label, _ in plots.labelled({"b": full, "a": gait})] == ["b", "a"]
    assert plots.labelled(gait)[0][0] == g
    # Gaits of one speed on two slopes are told apart by the slope.
    lib = GaitLibrary(Path(__file__).parent / "data" / "library_v1.h5")
    pair = [lib.query(speed=0.3, slope=-0.02), lib.query(speed=0.3, slope=0.0)]
    assert [label for label, _ in plots.labelled(pair)] == [
        "compass_gait 0.30 m/s, slope -0.02 rad",
        "compass_gait 0.30 m/s",
    ]


def test_several_gaits_or_a_layout_that_is_not_one_are_refused(runs) -> None:
    _, gait, full, _ = runs
    with pytest.raises(TypeError, match=r"^obj: expected a Gait, a SimResult or a Walk, or a"):
        plots.phase_portraits(3.0)
    with pytest.raises(TypeError, match=r"^obj: expected"):
        plots.joint_angles("gait.h5")  # a path is not a gait: load it first
    with pytest.raises(TypeError, match=r"^obj\[1\]: expected a Gait.*got int"):
        plots.joint_angles([gait, 1])
    with pytest.raises(ValueError, match=r"^obj: an empty list"):
        plots.joint_angles([])
    with pytest.raises(ValueError, match=r"^runs: an empty dict"):
        plots.torques({})
    with pytest.raises(TypeError, match=r"^runs\['b'\]: expected a Gait.*got str"):
        plots.torques({"a": full, "b": "run.h5"})
    with pytest.raises(TypeError, match=r"^obj: the dict's keys are the labels and must be str"):
        plots.stride_length({0.8: gait})
    for f in (plots.joint_angles, plots.stride_length, plots.torques):
        with pytest.raises(ValueError, match=r"^layout: one of 'overlay', 'side', got 'x'"):
            f([gait, full], layout="x")
    with pytest.raises(ValueError, match=r"^layout: one of"):
        plots.joint_angles(gait, layout="x")  # checked for one gait too
    with pytest.raises(ValueError, match=r"^n: need at least 2"):
        animate.filmstrip([gait, full], n=1)


def test_phase_portraits_of_two_gaits_draw_both_orbits_and_jumps(runs) -> None:
    _, gait, _, smc = runs
    fig = plots.phase_portraits([gait, smc])
    nq = gait.q.shape[0]
    assert len([ax for ax in fig.axes if ax.get_visible()]) == nq
    for i in range(nq):
        ax = fig.axes[i]
        assert len(_gid_lines(ax, "orbit")) == 2
        for k, res in enumerate((gait, smc)):
            (ln,) = _line(fig, f"orbit{i}@{k}", i)
            np.testing.assert_array_equal(ln.get_xdata(), res.q[i])
            np.testing.assert_array_equal(ln.get_ydata(), res.dq[i])
        # The gait's one impact, the run's every impact, each from x- to x+.
        (jump,) = _line(fig, "impact@0", i)
        np.testing.assert_allclose(jump.get_xdata(), [gait.x_minus[i], gait.x_plus[i]])
        np.testing.assert_allclose(jump.get_ydata(), [gait.x_minus[nq + i], gait.x_plus[nq + i]])
        jumps = _line(fig, "impact@1", i)
        assert len(jumps) == smc.n_steps
        np.testing.assert_allclose(
            [jl.get_xdata()[1] for jl in jumps], smc.events["x_plus"][i], atol=0
        )
        # One colour per gait.
        colours = {
            k: {ln.get_color() for ln in ax.lines if ln.get_gid().endswith(f"@{k}")} for k in (0, 1)
        }
        assert len(colours[0]) == len(colours[1]) == 1 and colours[0] != colours[1]
    assert _legend(fig.axes[0])[:2] == [label for label, _ in plots.labelled([gait, smc])]
    assert [fig.axes[i].get_title() for i in range(nq)] == [lk.name for lk in gait.robot.links]


def test_overlay_draws_every_gait_on_one_axes_and_side_one_column_each(runs) -> None:
    model, gait, full, smc = runs
    results = {"gait": gait, "adaptive": full, "smc": smc}
    fig = plots.joint_angles(results)  # overlay by default
    (ax,) = fig.axes
    nq = model.nq
    assert len(_gid_lines(ax, "q")) == len(results) * nq
    for k, res in enumerate(results.values()):
        for i in range(nq):
            (ln,) = _line(fig, f"q{i}@{k}")
            np.testing.assert_array_equal(ln.get_xdata(), res.t)
            np.testing.assert_array_equal(ln.get_ydata(), res.q[i])
    names = [f"$q_{i + 1}$ {n}" for i, n in enumerate(model.coordinate_names)]
    assert _legend(ax) == [*results, *names, "impact"]
    # Side by side: one column per gait in one row, the angle axes shared.
    fig = plots.joint_angles(results, layout="side")
    axes = fig.axes
    assert len(axes) == len(results)
    pos = [a.get_position() for a in axes]
    assert all(p.y0 == pytest.approx(pos[0].y0) for p in pos)
    assert all(b.x0 > a.x1 for a, b in itertools.pairwise(pos))
    assert all(axes[0].get_shared_y_axes().joined(axes[0], a) for a in axes[1:])
    assert len({a.get_ylim() for a in axes}) == 1
    for a, (label, res) in zip(axes, results.items()):
        assert a.get_title().startswith(label)
        for i in range(nq):
            (ln,) = [x for x in a.lines if x.get_gid() == f"q{i}"]
            np.testing.assert_array_equal(ln.get_ydata(), res.q[i])
        np.testing.assert_allclose(_impact_times(a), plots.walk_of(res).impacts)
    # Two panels (x, y) per gait: a column each, the rows' axes shared.
    fig = plots.hip_position([full, smc], model, layout="side")
    assert len(fig.axes) == 4
    hx = [ln for a in fig.axes for ln in a.lines if ln.get_gid() == "hip_x"]
    assert len(hx) == 2
    for ln, res in zip(hx, (full, smc)):
        ref = plots.world_points(plots.walk_of(res), model, ["hip"])["hip"][0]
        np.testing.assert_allclose(ln.get_ydata(), ref)
    # Steps per run, overlaid.
    fig = plots.stride_length([full, smc])
    for k, res in enumerate((full, smc)):
        (ln,) = _line(fig, f"stride@{k}")
        np.testing.assert_allclose(ln.get_ydata(), res.events["step_length"])


def test_torque_and_error_legends_name_the_actuated_joints(runs) -> None:
    model, _, full, smc = runs
    pair = {"with adaptive SMC": full, "without": smc}
    names = list(model.input_names)
    # u_j drives the joint of link j (+1) against its parent (-1): the names' order.
    idx = {n: i for i, n in enumerate(model.coordinate_names)}
    for j, name in enumerate(names):
        (link,) = [lk for lk in model.robot.links if lk.joint == name]
        assert model.B[idx[link.name], j] == 1 and model.B[idx[link.parent], j] == -1
    fig = plots.torques(pair)
    assert _legend(fig.axes[0]) == names
    assert fig.axes[0].get_shared_y_axes().joined(fig.axes[0], fig.axes[1])
    fig = plots.tracking_errors(pair)
    assert _legend(fig.axes[0]) == names
    # Overlaid: one axes, a line per run and joint, the legend the runs and the joints.
    fig = plots.torques(pair, layout="overlay", event_time=1.5)
    (ax,) = fig.axes
    assert len(_gid_lines(ax, "u")) == 2 * model.nu
    for k, run in enumerate(pair.values()):
        for j in range(model.nu):
            (ln,) = _line(fig, f"u{j}@{k}")
            np.testing.assert_array_equal(ln.get_ydata(), run.u[j])
    assert _legend(ax) == [*pair, *names]
    assert [ln.get_xdata()[0] for ln in ax.lines if ln.get_gid() == "event"] == [1.5]
    # Tracking: a panel per actuated joint, titled with its name.
    fig = plots.tracking(pair, model)
    assert [a.get_title() for a in fig.axes if a.get_visible()] == names


def test_a_result_without_its_robot_has_numbered_names(runs) -> None:
    _, gait, _, _ = runs
    w = plots.walk_of(gait)
    w.robot = None
    fig = plots.joint_angles(w)
    assert _legend(fig.axes[0]) == [f"$q_{i}$ q{i}" for i in range(1, 6)] + ["impact"]
    assert _legend(plots.torques(w).axes[0]) == ["u1", "u2", "u3", "u4"]
    # With its robot: the links' and the actuated joints' names.
    fig = plots.joint_angles(gait)
    names = [lk.name for lk in gait.robot.links]
    assert _legend(fig.axes[0]) == [f"$q_{i + 1}$ {n}" for i, n in enumerate(names)] + ["impact"]
    actuated = [lk.joint for lk in gait.robot.links if lk.parent is not None and lk.actuated]
    assert _legend(plots.torques(gait).axes[0]) == actuated


def test_results_of_different_robots_side_by_side(runs) -> None:
    model, gait, _, _ = runs
    robot, spec = flat_compass_gait()
    compass = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
    assert compass.success, compass.message
    pair = [compass, gait]
    with pytest.raises(ValueError, match=r"^obj: the results differ in their numbers of coord"):
        plots.phase_portraits(pair)  # overlaid, the panels would mix coordinates
    fig = plots.phase_portraits(pair, layout="side")
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == 2 + 5
    for res in pair:
        for i, name in enumerate(lk.name for lk in res.robot.links):
            (ax,) = [a for a in shown if a.get_title().split("\n")[-1] == name]
            (ln,) = [x for x in ax.lines if x.get_gid() == f"orbit{i}"]
            np.testing.assert_array_equal(ln.get_ydata(), res.dq[i])
    # Each run's legend names its own robot's actuated joints.
    fig = plots.torques({"compass": compass, "five_link": gait})
    assert [_legend(ax) for ax in fig.axes] == [["hip_joint"], list(model.input_names)]
    assert [lk.joint for lk in robot.links if lk.actuated] == ["hip_joint"]


def test_speed_profiles_of_several_runs(runs) -> None:
    _, gait, full, smc = runs
    pair = {"adaptive": full, "smc": smc}
    fig = plots.speed_profile(pair)
    (ax,) = fig.axes
    for k, run in enumerate(pair.values()):
        (ln,) = _line(fig, f"speed@{k}")
        np.testing.assert_array_equal(ln.get_xdata(), run.events["t"])
        np.testing.assert_array_equal(ln.get_ydata(), run.events["speed"])
    assert _legend(ax) == list(pair)
    fig = plots.speed_profile(pair, layout="side")
    assert len(fig.axes) == 2
    assert fig.axes[0].get_shared_y_axes().joined(*fig.axes)
    assert [a.get_title() for a in fig.axes] == [
        f"({c}) {label} ({r.n_steps} steps, {r.status})"
        for c, (label, r) in zip("AB", pair.items())
    ]
    with pytest.raises(TypeError, match=r"^run\[1\]: expected a SimResult, got Gait"):
        plots.speed_profile([full, gait])
    with pytest.raises(ValueError, match=r"^report: one report for 2 runs"):
        plots.speed_profile(pair, report=object())
    with pytest.raises(ValueError, match=r"^report: 1 reports for 2 runs"):
        plots.speed_profile(pair, report=[None])


def test_filmstrip_of_two_gaits_is_one_figure_a_row_each_on_one_scale(runs) -> None:
    model, gait, _, smc = runs
    fig = animate.filmstrip({"gait": gait, "walk": smc}, model=model, n=4)
    assert len(fig.axes) == 2
    top, bottom = fig.axes
    assert top.get_title().startswith("gait: ") and bottom.get_title().startswith("walk: ")
    assert bottom.get_position().y1 < top.get_position().y0
    assert top.get_xlim() == bottom.get_xlim() and top.get_ylim() == bottom.get_ylim()
    for ax, res in ((top, gait), (bottom, smc)):
        fr = animate.frames(res, model, fps=1000.0)
        k = np.linspace(0, len(fr["t"]) - 1, 4).round().astype(int)
        for j in range(4):
            lines = [ln for ln in ax.lines if ln.get_gid() == f"frame{j}"]
            assert len(lines) == model.nq
            for ln, seg in zip(lines, fr["segments"][k[j]]):
                np.testing.assert_allclose(ln.get_xydata(), seg)
    # The last figures' stance feet (the stance shins' distal ends): the gait's at the
    # origin, the walk's as far ahead as it walked, on the shared x axis.
    feet = [
        next(ln for ln in ax.lines if ln.get_gid() == "frame3").get_xdata()[1]
        for ax in (top, bottom)
    ]
    assert feet == pytest.approx([0.0, smc.events["step_length"].sum()], abs=1e-9)


# --------------------------------------------------------------------- demo
@pytest.mark.slow
def test_demo_writes_every_promised_file(tmp_path, capsys) -> None:
    """The demo run in-process (slow: the default run checks the same outputs of the
    README's ``gaitopt demo --quick`` in tests/test_readme.py::test_shell_commands_run)."""
    from gaitopt.apps.cli import main

    out = tmp_path / "results"
    assert main(["demo", "--out", str(out), "--quick", "--states", "200"]) == 0
    check_demo_outputs(out, capsys.readouterr().out)


DATA = Path(__file__).parent / "data" / "pre_refactor"


def _saved(name: str):
    from gaitopt import files

    return files.load(DATA / name)[1]


def test_a_bad_event_time_or_model_is_refused_naming_it() -> None:
    """A string ``event_time`` was drawn as a category on the time axis, a NaN not at
    all; a ``model`` that is not one failed inside, with an AttributeError."""
    run = _saved("sim_computed_torque.h5")
    gait = _saved("compass_gait.h5")
    for f in (plots.torques, plots.tracking_errors):
        with pytest.raises(TypeError, match=r"^event_time: must be a number, got .2.5.$"):
            f(run, event_time="2.5")
        with pytest.raises(ValueError, match=r"^event_time: "):
            f(run, event_time=float("nan"))
    fig = plots.torques(run, event_time=0.25)
    (line,) = _line(fig, "event")
    assert list(line.get_xdata()) == [0.25, 0.25]
    for f in (plots.energy, plots.hip_position, plots.hip_velocity):
        with pytest.raises(TypeError, match=r"^model: expected a BipedModel .* got str"):
            f(gait, model="five_link")


def test_a_filmstrip_refuses_a_model_of_other_coordinates_or_a_bad_dpi(tmp_path) -> None:
    """``model=`` for every result must fit each (it failed inside CasADi with the
    compass gait's 2 coordinates against the five-link model's 5); ``dpi`` is an
    integer >= 1 (a string failed inside matplotlib, after the figure was drawn)."""
    from gaitopt.model.biped import build_model

    compass, five = _saved("compass_gait.h5"), _saved("five_link_hzd.h5")
    model = build_model(five.robot)
    with pytest.raises(ValueError, match=r"^model: a model of 5 coordinates, but .*has 2"):
        animate.filmstrip([five, compass], model=model)
    with pytest.raises(TypeError, match=r"^model: expected a BipedModel"):
        animate.frames(five, model="five_link")
    for dpi, error in (("100", TypeError), (0, ValueError), (72.0, TypeError)):
        with pytest.raises(error, match=r"^dpi: must be an integer"):
            animate.filmstrip(compass, tmp_path / "strip.png", dpi=dpi)
        with pytest.raises(error, match=r"^dpi: must be an integer"):
            animate.animate(compass, tmp_path / "walk.gif", dpi=dpi)
    assert list(tmp_path.iterdir()) == []


def test_a_speed_profile_refuses_a_band_that_is_not_one() -> None:
    """``tol`` is the band's relative half-width: a string failed formatting its
    legend, a negative one drew the band upside down."""
    run = _saved("sim_computed_torque.h5")
    bad = (("5%", TypeError), (-0.05, ValueError), (0.0, ValueError), (1.5, ValueError))
    for tol, error in bad:
        with pytest.raises(error, match=r"^tol: must be"):
            plots.speed_profile(run, tol=tol)
    (line,) = _line(plots.speed_profile(run, tol=0.1), "speed")
    assert np.allclose(line.get_ydata(), run.events["speed"])


def test_side_by_side_phase_portraits_of_two_robots_share_no_axes() -> None:
    """Row ``i`` holds coordinate ``i`` of each robot: the compass gait's legs and the
    five-link walker's shins and thighs, different quantities, so neither axis is
    shared (the x axes were, so one robot's range set the other's); two gaits of one
    robot share each row's axes."""
    compass, five = _saved("compass_gait.h5"), _saved("five_link_hzd.h5")
    fig = plots.phase_portraits([compass, five], layout="side")
    grid = np.array(fig.axes).reshape(5, 2)
    a, b = grid[0]
    assert not a.get_shared_x_axes().joined(a, b)
    assert not a.get_shared_y_axes().joined(a, b)
    (orbit,) = _line(fig, "orbit0", 0)
    assert a.get_xlim()[0] <= orbit.get_xdata().min() and orbit.get_xdata().max() <= a.get_xlim()[1]
    assert a.get_xlim() != b.get_xlim()
    fig = plots.phase_portraits({"a": five, "b": five}, layout="side")
    grid = np.array(fig.axes).reshape(5, 2)
    a, b = grid[1]
    assert a.get_shared_x_axes().joined(a, b) and a.get_shared_y_axes().joined(a, b)


def test_a_filmstrip_takes_a_numpy_integer_count() -> None:
    """``n`` from NumPy (``np.int64(3)``, a length or an ``argmax``) is an integer: it
    was refused as "need at least 2 figures, got 3"."""
    gait = _saved("compass_gait.h5")
    fig = animate.filmstrip(gait, n=np.int64(3))
    assert {ln.get_gid() for ln in fig.axes[0].lines} >= {"frame0", "frame1", "frame2"}
    assert "frame3" not in {ln.get_gid() for ln in fig.axes[0].lines}
    for bad in (np.True_, 2.0, np.int64(1)):
        with pytest.raises(ValueError, match=r"^n: need at least 2 figures"):
            animate.filmstrip(gait, n=bad)


def test_library_metrics_reads_the_summary_once() -> None:
    lib = GaitLibrary(Path(__file__).parent / "data" / "library_v1.h5")
    arr = lib.summary(as_pandas=False)
    calls = []
    real = lib.summary
    lib.summary = lambda as_pandas=None: calls.append(as_pandas) or real(as_pandas)  # type: ignore[method-assign]
    fig = plots.library_metrics(lib)
    assert calls == [False]
    solved = arr[arr["entry_status"] == "solved"]
    for field, ax in zip(("cost_of_transport", "peak_torque"), fig.axes):
        for s in np.unique(solved["slope"]):
            (line,) = [ln for ln in ax.lines if ln.get_gid() == f"{field}@{s:g}"]
            sel = solved[solved["slope"] == s]
            order = np.argsort(sel["speed"])
            np.testing.assert_array_equal(line.get_xdata(), sel["speed"][order])
            np.testing.assert_array_equal(line.get_ydata(), sel[field][order])
