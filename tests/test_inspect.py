"""gaitopt show / plot / animate FILE: any saved file's summary, figures and animation.

The files are the saved fixtures of tests/data (a five-link HZD gait, a one-step
computed-torque run of it, the version-1 library with stored stability), so no
gait is solved here.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest
from helpers import cli_ok, cli_refused
from PIL import Image

from gaitopt import files
from gaitopt.apps import evaluation
from gaitopt.apps import inspect as insp
from gaitopt.library.store import migrate
from gaitopt.model.biped import build_model
from gaitopt.optim.stability import StabilityReport
from gaitopt.viz.animation import frames
from gaitopt.viz.plots import walk_of

DATA = Path(__file__).parent / "data"
GAIT = DATA / "pre_refactor" / "five_link_hzd.h5"
SIM = DATA / "pre_refactor" / "sim_computed_torque.h5"
LIB_V1 = DATA / "library_v1.h5"
LIB_NO_STABILITY = DATA / "pre_refactor" / "library.h5"


def _table(text: str) -> tuple[list[str], list[list[str]]]:
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in text.splitlines()
        if line.startswith("|") and not line.startswith("|-")
    ]
    return rows[0], rows[1:]


# -------------------------------------------------------------------- show
def test_show_prints_the_summary_of_a_gait_a_simulation_and_a_tuning(capsys) -> None:
    _, gait = files.load(GAIT)
    out = cli_ok(capsys, ["show", str(GAIT)])
    assert out == gait.summary() + "\n"
    assert "| cost" in out and "2031.92" in out and "optimal" in out
    _, sim = files.load(SIM)
    out = cli_ok(capsys, ["show", str(SIM)])
    assert out == sim.summary() + "\n" and "completed" in out and "0.8292 m/s" in out
    tuning = evaluation.load_tuning(evaluation.SHIPPED)
    out = cli_ok(capsys, ["show", str(evaluation.SHIPPED)])
    assert out == tuning.table() + "\n"
    for name, r in tuning.results.items():
        assert name in out and f"{r.cost:.4g}" in out


@pytest.mark.parametrize("version", [1, 2])
def test_show_and_library_show_print_the_stored_stability(tmp_path, capsys, version) -> None:
    path = LIB_V1 if version == 1 else migrate(LIB_V1, tmp_path / "lib")
    _, lib = files.load(path)
    arr = lib.summary(as_pandas=False)
    out = cli_ok(capsys, ["show", str(path)])
    assert cli_ok(capsys, ["library", "show", str(path)]) == out  # one table
    assert "stability under computed-torque" in out.splitlines()[0]
    heads, rows = _table(out)
    assert heads[-3:] == ["stability", "stable", "max_abs_eigenvalue"]
    assert len(rows) == len(arr) == 6
    for row, r in zip(rows, arr):
        cell = dict(zip(heads, row))
        assert float(cell["speed"]) == r["speed"] and float(cell["slope"]) == r["slope"]
        assert float(cell["cost"]) == pytest.approx(r["cost"], rel=5e-4)
        assert cell["status"] == r["status"]
        stored = lib.stability(str(r["key"]))
        if stored is None:  # the failed solve: no stability evaluated
            assert (cell["stability"], cell["stable"], cell["max_abs_eigenvalue"]) == ("-",) * 3
            continue
        assert cell["stability"] == stored["status"]
        assert cell["stable"] == ("yes" if r["stable"] else "no")
        if math.isnan(r["max_abs_eigenvalue"]):
            assert cell["max_abs_eigenvalue"] == "-" and stored["eigenvalues"].size == 0
        else:
            assert float(cell["max_abs_eigenvalue"]) == pytest.approx(
                r["max_abs_eigenvalue"], rel=5e-4
            )
            assert r["max_abs_eigenvalue"] == pytest.approx(np.abs(stored["eigenvalues"]).max())
    # The fixture's two evaluated points are unstable (|lambda| 32.07 and 1.213).
    assert sorted(c[-1] for c in rows if c[-1] != "-") == ["1.213", "32.07"]


def test_a_library_without_stability_shows_no_stability_columns(capsys) -> None:
    out = cli_ok(capsys, ["show", str(LIB_NO_STABILITY)])
    heads, rows = _table(out)
    assert "stable" not in heads and "max_abs_eigenvalue" not in heads
    assert [r[0] for r in rows] == ["0.7", "0.8"]


# -------------------------------------------------------------------- plot
def test_the_figures_hold_the_files_arrays() -> None:
    gait = insp.open_subject(GAIT)
    fig = insp.figure(gait)  # the default: angles
    lines = {ln.get_gid(): ln for ln in fig.axes[0].lines}
    for i in range(gait.obj.nq):
        np.testing.assert_array_equal(lines[f"q{i}"].get_xdata(), gait.obj.t)
        np.testing.assert_array_equal(lines[f"q{i}"].get_ydata(), gait.obj.q[i])
    fig = insp.figure(gait, "energy")
    e = {ln.get_gid(): np.asarray(ln.get_ydata()) for ln in fig.axes[0].lines}
    np.testing.assert_allclose(e["total"], e["kinetic"] + e["potential"], atol=1e-9)
    sim = insp.open_subject(SIM)
    assert insp.kinds(sim) == (
        "angles", "phase", "torques", "energy", "hip", "stride", "tracking", "errors",
    )  # fmt: skip
    fig = insp.figure(sim, "tracking")
    model = build_model(walk_of(sim.obj).robot)
    actual = np.asarray(model.B, float).T @ sim.obj.q
    for j, ax in enumerate(fig.axes[: model.nu]):
        line = next(ln for ln in ax.lines if ln.get_gid() == f"actual{j}")
        np.testing.assert_allclose(line.get_ydata(), actual[j], rtol=0, atol=1e-12)
    fig = insp.figure(sim, "stride")
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), sim.obj.events["step_length"])
    lib = insp.open_subject(LIB_V1)
    arr = lib.obj.summary(as_pandas=False)
    fig = insp.figure(lib)  # the default: library
    for s in (-0.02, 0.0):
        rows = arr[(arr["slope"] == s) & (arr["entry_status"] == "solved")]
        line = next(ln for ln in fig.axes[0].lines if ln.get_gid() == f"cost_of_transport@{s:g}")
        np.testing.assert_array_equal(line.get_xdata(), rows["speed"])
        np.testing.assert_array_equal(line.get_ydata(), rows["cost_of_transport"])
    assert [len(ln.get_xdata()) for ln in fig.axes[0].lines] == [2, 3]  # 0.5 m/s failed


def test_plot_writes_a_png_pdf_and_svg_of_the_figure(tmp_path, capsys) -> None:
    out = tmp_path / "angles.png"
    assert cli_ok(capsys, ["plot", str(GAIT), "--out", str(out), "--dpi", "50"]) == f"saved {out}\n"
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size == (350, 180)  # 7 x 3.6 in at 50 dpi
    cli_ok(capsys, ["plot", str(SIM), "--kind", "torques", "--out", str(tmp_path / "u.pdf")])
    assert (tmp_path / "u.pdf").read_bytes()[:5] == b"%PDF-"
    cli_ok(capsys, ["plot", str(LIB_V1), "--kind", "stability", "--out", str(tmp_path / "s.svg")])
    assert "<svg" in (tmp_path / "s.svg").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["angles.png", "s.svg", "u.pdf"]


def test_eigenvalues_of_a_library_point_and_of_a_gait(tmp_path) -> None:
    _, lib = files.load(LIB_V1)
    ev = lib.stability("speed=0.5,slope=0")["eigenvalues"]
    for sub in (
        insp.open_subject(LIB_V1, point="speed=0.5,slope=0"),
        insp.open_subject(LIB_V1, at=insp.parse_at(["speed=0.52", "slope=0.001"])),
    ):
        assert sub.point == "speed=0.5,slope=0" and "eigenvalues" in insp.kinds(sub)
        lines = {ln.get_gid(): ln for ln in insp.figure(sub, "eigenvalues").axes[0].lines}
        np.testing.assert_array_equal(lines["eigenvalues"].get_xdata(), ev.real)
        np.testing.assert_array_equal(lines["eigenvalues"].get_ydata(), ev.imag)
    # A gait with its stability check's eigenvalues stored.
    _, gait = files.load(GAIT)
    ev = np.array([0.5 + 0.1j, 0.5 - 0.1j, -0.2])
    rep = StabilityReport(
        "stable", "m", "computed-torque", "closed_loop", 0.51, True, eigenvalues=ev
    )
    path = dataclasses.replace(gait, stability=rep).save(tmp_path / "g.h5")
    sub = insp.open_subject(path)
    assert insp.kinds(sub)[-1] == "eigenvalues"
    lines = {ln.get_gid(): ln for ln in insp.figure(sub, "eigenvalues").axes[0].lines}
    np.testing.assert_array_equal(lines["eigenvalues"].get_xdata(), ev.real)


def test_kinds_that_do_not_apply_are_refused_naming_those_that_do(tmp_path, capsys) -> None:
    png = str(tmp_path / "x.png")
    gait_kinds = "kinds for this file: angles, phase, torques, energy, hip"
    cli_refused(capsys, ["plot", str(GAIT), "--kind", "stride", "--out", png], "stride", gait_kinds)
    cli_refused(capsys, ["plot", str(GAIT), "--kind", "eigenvalues", "--out", png], gait_kinds)
    cli_refused(capsys, ["plot", str(GAIT), "--kind", "library", "--out", png], gait_kinds)
    cli_refused(
        capsys,
        ["plot", str(LIB_V1), "--kind", "angles", "--out", png],
        "--point KEY or --at AXIS=VALUE",
        "kinds for this file: library, stability",
    )
    cli_refused(
        capsys,
        ["plot", str(LIB_NO_STABILITY), "--kind", "stability", "--out", png],
        "gaitopt library generate --stability",
        "kinds for this file: library",
    )
    cli_refused(
        capsys,
        [
            "plot",
            str(LIB_V1),
            "--point",
            "speed=0.4,slope=0",
            "--kind",
            "eigenvalues",
            *["--out", png],
        ],
        "stores no Poincaré eigenvalues",
        gait_kinds,
    )
    _, sim = files.load(SIM)
    quiet = {k: v for k, v in sim.signals.items() if k not in ("y_true", "signal_y")}
    path = dataclasses.replace(sim, signals=quiet).save(tmp_path / "passive.h5")
    cli_refused(
        capsys,
        ["plot", str(path), "--kind", "tracking", "--out", png],
        "records no tracking error",
        "kinds for this file: angles, phase, torques, energy, hip, stride",
    )
    cli_refused(capsys, ["plot", str(evaluation.SHIPPED), "--out", png], "nothing to plot")
    cli_refused(
        capsys, ["plot", str(LIB_V1), "--point", "nope", "--out", png], "no point 'nope'", "speed="
    )
    cli_refused(capsys, ["plot", str(GAIT), "--point", "k", "--out", png], "is a gait file")
    cli_refused(capsys, ["plot", str(LIB_V1), "--at", "speed", "--out", png], "AXIS=NUMBER")
    cli_refused(
        capsys, ["plot", str(LIB_V1), "--at", "mass=1", "--out", png], "mass: not an axis", "slope"
    )
    cli_refused(capsys, ["plot", str(GAIT), "--out", str(tmp_path / "x.jpg")], ".png, .pdf, .svg")
    cli_refused(capsys, ["plot", str(GAIT), "--out", png, "--dpi", "0"], "--dpi")
    cli_refused(capsys, ["animate", str(LIB_V1), "--out", str(tmp_path / "w.gif")], "--point KEY")
    cli_refused(capsys, ["animate", str(GAIT), "--out", str(tmp_path / "w.avi")], ".gif or .mp4")
    cli_refused(capsys, ["animate", str(GAIT), "--out", str(tmp_path / "w.gif"), "--fps", "0"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["passive.h5"]


# ----------------------------------------------------------------- animate
@pytest.mark.parametrize(("fps", "speed"), [(5.0, 1.0), (4.0, 0.5)])
def test_animate_writes_a_gif_of_the_frames(tmp_path, capsys, fps, speed) -> None:
    out = tmp_path / "walk.gif"
    argv = ["animate", str(SIM), "--out", str(out), "--fps", str(fps), "--speed", str(speed)]
    cli_ok(capsys, [*argv, "--dpi", "30"])
    _, sim = files.load(SIM)
    n = frames(sim, fps=fps, speed=speed)["t"].size
    assert n == math.floor((sim.t[-1] - sim.t[0]) * fps / speed) + 1
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == n and im.size == (180, 102)


def test_mp4_without_ffmpeg_suggests_a_gif(tmp_path, capsys, monkeypatch) -> None:
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    cli_refused(capsys, ["animate", str(GAIT), "--out", str(tmp_path / "w.mp4")], "ffmpeg", ".gif")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize("command", ["show", "plot", "animate"])
def test_bad_files_and_outputs_are_one_line_errors(tmp_path, capsys, command) -> None:
    out = {"show": [], "plot": ["--out", str(tmp_path / "o.png")]}.get(
        command, ["--out", str(tmp_path / "o.gif")]
    )
    text = tmp_path / "notes.h5"
    text.write_text("not a gaitopt file\n")
    cut = tmp_path / "cut.h5"
    cut.write_bytes(GAIT.read_bytes()[:2000])
    before = sorted(os.listdir(tmp_path))
    cli_refused(capsys, [command, str(text), *out], "notes.h5: not a gaitopt file")
    cli_refused(capsys, [command, str(cut), *out], "cut.h5")
    cli_refused(capsys, [command, str(tmp_path / "none.h5"), *out], "none.h5: no such file")
    if command != "show":
        kept = tmp_path / f"kept{Path(out[1]).suffix}"
        kept.write_bytes(b"keep me")
        cli_refused(capsys, [command, str(GAIT), "--out", str(kept)], "exists", "--overwrite")
        assert kept.read_bytes() == b"keep me"
        kept.unlink()
        under_a_file = text / f"x{Path(out[1]).suffix}"
        cli_refused(capsys, [command, str(GAIT), "--out", str(under_a_file)], "cannot write")
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    ("option", "value", "needle"),
    [
        ("--fps", "1e9", "--fps: must be <= 100"),
        ("--fps", "nan", "--fps: must be finite"),
        ("--fps", "-3", "--fps: must be >= 0.1"),
        ("--speed", "1e-9", "--speed: must be >= 0.01"),
        ("--speed", "inf", "--speed: must be finite"),
        ("--dpi", "100000", "--dpi: must be an integer <= 1200"),
    ],
)
def test_animation_options_out_of_range_are_refused(tmp_path, capsys, option, value, needle):
    # Before: --fps 1e9 or --speed 1e-9 made ~1e10 frames (MemoryError, or the
    # process killed by the kernel).
    out = tmp_path / "w.gif"
    cli_refused(capsys, ["animate", str(GAIT), "--out", str(out), option, value], needle)
    assert list(tmp_path.iterdir()) == []


def test_an_animation_over_the_memory_budget_is_refused_before_drawing(tmp_path, capsys):
    # In range one by one, too many pixels together: 0.77 s x 100 fps / 0.01 speed.
    _, gait = files.load(GAIT)
    n = math.floor((gait.t[-1] - gait.t[0]) * 100 / 0.01) + 1
    assert n > insp.MAX_ANIMATION_FRAMES
    argv = ["animate", str(GAIT), "--out", str(tmp_path / "w.gif"), "--fps", "100"]
    line = cli_refused(capsys, [*argv, "--speed", "0.01"], f"{n} frames", "lower --fps")
    assert "480 x 272 pixels" in line  # the default 80 dpi of a 6 x 3.4 in figure
    cli_refused(capsys, [*argv, "--dpi", "1200"], "7200 x 4080 pixels", "Mpixel")
    assert list(tmp_path.iterdir()) == []
    sub = insp.open_subject(GAIT)
    with pytest.raises(ValueError, match="frames"):
        insp.animate(sub, tmp_path / "w.gif", fps=100, speed=0.01)
    with pytest.raises(ValueError, match="--dpi"):
        insp.save_figure(insp.figure(sub), tmp_path / "f.png", dpi=10**6)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("command", "name"),
    [("plot", "lib.svg"), ("animate", "lib.gif"), ("library view", "lib.html")],
)
def test_an_output_that_is_the_source_is_refused_even_with_overwrite(
    tmp_path, capsys, command, name
) -> None:
    # Before: --overwrite replaced the library file with the figure, GIF or page.
    src = tmp_path / name  # a version-1 library file, whatever its name
    src.write_bytes(LIB_V1.read_bytes())
    point = [] if command == "library view" else ["--point", "speed=0.4,slope=0"]
    argv = [*command.split(), str(src), *point, "--out", str(src), "--overwrite"]
    cli_refused(capsys, argv, f"--out: {src} is {src} itself")
    assert src.read_bytes() == LIB_V1.read_bytes()
    link = tmp_path / f"link{src.suffix}"
    link.symlink_to(src)
    cli_refused(capsys, [*argv[:-2], str(link), "--overwrite"], "itself")
    assert src.read_bytes() == LIB_V1.read_bytes()


@pytest.mark.parametrize("where", [{"path": GAIT}, {"path": LIB_V1, "point": "speed=0.4,slope=0"}])
def test_the_torque_and_phase_figures_hold_the_files_arrays(where) -> None:
    sub = insp.open_subject(**where)
    g = sub.obj
    lines = {ln.get_gid(): ln for ax in insp.figure(sub, "torques").axes for ln in ax.lines}
    for j in range(g.u.shape[0]):
        np.testing.assert_array_equal(lines[f"u{j}"].get_xdata(), g.t_u)
        np.testing.assert_array_equal(lines[f"u{j}"].get_ydata(), g.u[j])
    lines = {ln.get_gid(): ln for ax in insp.figure(sub, "phase").axes for ln in ax.lines}
    for i in range(g.nq):
        np.testing.assert_array_equal(lines[f"orbit{i}"].get_xdata(), g.q[i])
        np.testing.assert_array_equal(lines[f"orbit{i}"].get_ydata(), g.dq[i])


def test_a_figure_finds_the_files_kinds_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Drawing the default figure or a named one asks which kinds apply once (for a
    library that reads its index; for a run it computes the tracking error)."""
    sim = insp.open_subject(SIM)
    calls = []
    real = insp.kinds
    monkeypatch.setattr(insp, "kinds", lambda sub: calls.append(sub) or real(sub))
    for kind in (None, "stride"):
        calls.clear()
        fig = insp.figure(sim, kind)
        assert len(calls) == 1
        assert len(fig.axes[0].lines) > 0
    calls.clear()
    with pytest.raises(ValueError, match="--kind: unknown kind 'nope'"):
        insp.figure(sim, "nope")
    assert calls == []  # refused before the file's kinds are worked out


@pytest.mark.parametrize(("fps", "speed"), [(25.0, 1.0), (7.3, 0.37), (1.0, 4.0)])
def test_the_size_check_counts_the_frames_the_animation_draws(fps: float, speed: float) -> None:
    gait = insp.open_subject(GAIT).obj
    duration = float(gait.t[-1] - gait.t[0])
    n = frames(gait, fps=fps, speed=speed)["t"].size
    assert insp.animation_frames(duration, fps, speed) == n
    assert n == max(2, math.floor(duration * fps / speed) + 1)
