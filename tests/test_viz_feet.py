"""Feet in the figures: the soles of links with contact points are drawn where the
model's points are (a flat foot on the ground line), point-foot figures are unchanged,
``frames(base=)`` places the stance foot, and the contact plots carry their data.

Every result here is a :class:`~gaitopt.viz.plots.Walk` of made-up angles (no solve).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.library import GaitLibrary
from gaitopt.viz import animation, plots, viewer
from gaitopt.viz.plots import Walk

matplotlib.use("Agg")

V1 = Path(__file__).resolve().parent / "data" / "library_v1.h5"
TOL = 1e-12


@pytest.fixture(scope="module")
def five() -> gaitopt.BipedModel:
    return gaitopt.build_model(problems.get("five_link"))


def walk(model: Any, n: int = 9, steps: int = 1, seed: int = 0) -> Walk:
    """``steps`` steps of smooth made-up motion, 0.8 s each, ``n`` samples a step (the
    impacts' pre and post samples share a time)."""
    rng = np.random.default_rng(seed)
    nq = model.nq
    ts, qs, minus = [], [], []
    for k in range(steps):
        t = np.linspace(0.0, 0.8, n) + 0.8 * k
        q = 0.3 * rng.standard_normal((nq, 1)) + 0.2 * np.sin(
            np.outer(rng.uniform(1, 3, nq), t) + rng.uniform(0, 6, (nq, 1))
        )
        ts.append(t)
        qs.append(q)
        minus.append(np.r_[q[:, -1], np.zeros(nq)])
    t, q = np.concatenate(ts), np.hstack(qs)
    x = np.stack(minus, axis=1)
    return Walk(
        t=t,
        q=q,
        dq=np.zeros_like(q),
        t_u=t,
        u=np.zeros((model.nu, t.size)),
        impacts=0.8 * np.arange(1, steps + 1),
        x_minus=x,
        x_plus=x,
        step_lengths=np.full(steps, 0.4),
        robot=model.robot,
        signals={},
        label=model.robot.name,
    )


def points_at(model: Any, q: np.ndarray) -> dict[str, np.ndarray]:
    f = model.functions["points"]
    return {k: np.asarray(v, float).ravel() for k, v in zip(f.name_out(), f(q))}


def artist(ax: Any, gid: str) -> Any:
    found = [a for a in [*ax.lines, *ax.patches] if a.get_gid() == gid]
    assert len(found) == 1, (gid, [a.get_gid() for a in [*ax.lines, *ax.patches]])
    return found[0]


def sole_vertices(patch: Any) -> np.ndarray:
    """A closed polygon's vertices without the repeated first one."""
    xy = np.asarray(patch.get_xy(), float)
    assert np.array_equal(xy[0], xy[-1])
    return xy[:-1]


# ------------------------------------------------------------ the soles
def test_the_soles_are_ankle_heel_toe_in_order(seven) -> None:
    assert animation.sole_contacts(seven.robot) == [
        (0, ["st_heel", "st_toe"]),
        (6, ["sw_heel", "sw_toe"]),
    ]
    assert animation.sole_contacts(problems.get("five_link")) == []
    # The order is along the sole whatever the contacts' order in the description.
    r = seven.robot
    swapped = dataclasses.replace(r, contacts=tuple(reversed(r.contacts)))
    assert animation.sole_contacts(swapped) == [
        (0, ["st_heel", "st_toe"]),
        (6, ["sw_heel", "sw_toe"]),
    ]


def test_a_poses_sole_is_where_the_models_points_are(seven) -> None:
    rng = np.random.default_rng(3)
    qs = [0.4 * rng.standard_normal(seven.nq) for _ in range(2)]
    fig = animation.poses(seven, qs)
    for ax, q in zip(fig.axes, qs):
        pts = points_at(seven, q)
        for link, joint, heel, toe in (
            ("stance_foot", "stance_ankle", "st_heel", "st_toe"),
            ("swing_foot", "swing_ankle", "sw_heel", "sw_toe"),
        ):
            xy = sole_vertices(artist(ax, f"sole:{link}"))
            want = np.array([pts[joint], pts[heel], pts[toe]])
            np.testing.assert_allclose(xy, want, rtol=0, atol=TOL)
            marks = artist(ax, f"contacts:{link}")
            np.testing.assert_allclose(marks.get_xydata(), want[1:], rtol=0, atol=TOL)
        # The heel is 5 cm behind the ankle's line, the toe 21.6 cm ahead, both at
        # the foot's distal end (the shin's angle does not enter).
        ankle, heel = pts["stance_ankle"], pts["st_heel"]
        d = np.array([np.sin(q[0]), np.cos(q[0])])  # the foot link points down: -d
        across = np.array([d[1], -d[0]])
        np.testing.assert_allclose(heel, ankle - 0.06825 * d - 0.05 * across, atol=TOL)


def test_a_flat_foot_at_zero_stands_on_the_ground_line(seven) -> None:
    fig = animation.poses(seven, [np.zeros(seven.nq)])
    ax = fig.axes[0]
    ground = artist(ax, "ground").get_xydata()
    gx, gy = ground[:, 0], ground[:, 1]
    for link in ("stance_foot", "swing_foot"):
        ankle, heel, toe = sole_vertices(artist(ax, f"sole:{link}"))
        for p in (heel, toe):
            assert abs(p[1] - np.interp(p[0], gx, gy)) <= TOL
        assert heel[0] == pytest.approx(-0.05, abs=TOL) and toe[0] == pytest.approx(0.216, abs=TOL)
        assert ankle == pytest.approx([0.0, 0.06825], abs=TOL)
    # The figure shows the whole sole.
    x0, x1 = ax.get_xlim()
    assert x0 < -0.05 and x1 > 0.216


def test_frames_soles_are_the_world_points_and_follow_the_filmstrip(seven) -> None:
    w = walk(seven)
    fr = animation.frames(w, fps=10.0)
    assert np.array_equal(fr["t"], w.t)  # a frame on every sample
    assert [s["link"] for s in fr["soles"]] == ["stance_foot", "swing_foot"]
    assert [s["role"] for s in fr["soles"]] == ["stance", "swing"]
    for k in range(w.t.size):
        pts = points_at(seven, w.q[:, k])
        names = (("stance_ankle", "st_heel", "st_toe"), ("swing_ankle", "sw_heel", "sw_toe"))
        for sole, (joint, heel, toe) in zip(fr["soles"], names):
            want = np.array([pts[joint], pts[heel], pts[toe]])
            np.testing.assert_allclose(sole["points"][k], want, rtol=0, atol=TOL)
        # The sole hangs from the foot link's proximal end.
        np.testing.assert_array_equal(fr["soles"][0]["points"][k, 0], fr["segments"][k, 0, 0])
    fig = animation.filmstrip(w, n=3)
    ax = fig.axes[0]
    ks = np.linspace(0, len(fr["t"]) - 1, 3).round().astype(int)
    for j, k in enumerate(ks):
        for sole in fr["soles"]:
            gid = f"frame{j}:sole:{sole['link']}"
            np.testing.assert_array_equal(sole_vertices(artist(ax, gid)), sole["points"][k])
            marks = artist(ax, gid + ":contacts")
            np.testing.assert_array_equal(marks.get_xydata(), sole["points"][k, 1:])
    # The animation's figure draws the same polygons frame by frame.
    afig, update = animation._animation_figure(fr, follow=True)
    aax = afig.axes[0]
    for k in (0, 4, 8):
        update(k)
        for sole in fr["soles"]:
            xy = sole_vertices(artist(aax, f"sole:{sole['link']}"))
            np.testing.assert_array_equal(xy, sole["points"][k])
            got = artist(aax, f"contacts:{sole['link']}").get_xydata()
            np.testing.assert_array_equal(got, sole["points"][k, 1:])


# --------------------------------------------------- point feet unchanged
def test_point_foot_figures_draw_only_their_links(five) -> None:
    w = walk(five)
    fr = animation.frames(w, fps=10.0)
    assert fr["soles"] == []
    segs = fr["segments"]
    n_links = len(five.robot.links)
    fig = animation.filmstrip(w, n=3)
    ax = fig.axes[0]
    assert len(ax.patches) == 0 and len(ax.collections) == 1  # the ground's fill
    assert len(ax.lines) == 1 + 3 * n_links
    assert ax.lines[0].get_gid() == "ground"
    ks = np.linspace(0, len(fr["t"]) - 1, 3).round().astype(int)
    drawn = iter(ax.lines[1:])
    for j, k in enumerate(ks):
        for i in range(n_links):
            ln = next(drawn)
            assert ln.get_gid() == f"frame{j}"
            np.testing.assert_array_equal(ln.get_xydata(), segs[k, i])
    afig, update = animation._animation_figure(fr, follow=False)
    aax = afig.axes[0]
    assert len(aax.patches) == 0 and len(aax.lines) == 1 + n_links
    update(5)
    for ln, seg in zip(aax.lines[1:], segs[5]):
        np.testing.assert_array_equal(ln.get_xydata(), seg)
    pfig = animation.poses(five, [w.q[:, 0]])
    pax = pfig.axes[0]
    assert len(pax.patches) == 0
    gids = [ln.get_gid() for ln in pax.lines]
    assert not [g for g in gids if g and g.startswith(("sole", "contacts"))]
    # Links, joints, centres of mass (a circle and a cross each), the robot's, feet.
    n_joints = sum(lk.parent is not None for lk in five.robot.links)
    assert len(pax.lines) == 1 + n_links + n_joints + 2 * n_links + 1 + 2


# ------------------------------------------------------------ base=
def test_frames_with_a_base_shift_every_point_by_it(seven) -> None:
    w = walk(seven, steps=2)
    n = w.t.size
    fps = 10.0
    rel = animation.frames(w, fps=fps, base=np.zeros((n, 2)))
    default = animation.frames(w, fps=fps)
    # Without base: today's world frame, the second step's stance foot where the
    # swing foot landed; the first step's at the origin, as with a zero base.
    idx = np.clip(np.searchsorted(w.t, rel["t"], side="left"), 0, n - 1)
    first = idx < 9  # the first step's samples (its last one is at the impact's time)
    np.testing.assert_array_equal(default["segments"][first], rel["segments"][first])
    landed = points_at(seven, w.x_minus[: seven.nq, 0])["swing_sole"]
    assert np.abs(landed).max() > 0.01
    np.testing.assert_allclose(
        default["segments"][~first], rel["segments"][~first] + landed, rtol=0, atol=TOL
    )
    rng = np.random.default_rng(7)
    base = np.cumsum(rng.uniform(0.0, 0.05, (n, 2)), axis=0)
    moved = animation.frames(w, fps=fps, base=base)
    shift = base[idx]
    np.testing.assert_allclose(
        moved["segments"], rel["segments"] + shift[:, None, None, :], rtol=0, atol=TOL
    )
    for a, b in zip(moved["soles"], rel["soles"]):
        np.testing.assert_allclose(a["points"], b["points"] + shift[:, None, :], rtol=0, atol=TOL)
    # The filmstrip draws it (one result only).
    fig = animation.filmstrip(w, n=2, base=base)
    xy = sole_vertices(artist(fig.axes[0], "frame1:sole:stance_foot"))
    np.testing.assert_array_equal(xy, moved["soles"][0]["points"][-1])


@pytest.mark.parametrize(
    ("base", "kind", "match"),
    [
        ("0,0", TypeError, "base: expected an \\(n, 2\\) array"),
        (np.zeros((9, 3)), ValueError, "base: expected an \\(9, 2\\) array .* shape \\(9, 3\\)"),
        (np.zeros((2, 9)), ValueError, "got shape \\(2, 9\\)"),
        (np.full((9, 2), np.nan), ValueError, "base: the world positions must be finite"),
        (np.zeros((9, 2), bool), TypeError, "base: expected an \\(9, 2\\) array of numbers"),
        ([[0, 0]] * 8 + [[0]], ValueError, "base: .*ragged"),
    ],
)
def test_a_bad_base_is_refused_naming_it(seven, base, kind, match) -> None:
    w = walk(seven)
    with pytest.raises(kind, match=match) as err:
        animation.frames(w, base=base)
    assert "\n" not in str(err.value)


def test_a_filmstrip_base_is_for_one_result(seven) -> None:
    w = walk(seven)
    with pytest.raises(ValueError, match="base: one result's stance-foot positions, but 2"):
        animation.filmstrip([w, w], base=np.zeros((w.t.size, 2)))


# ------------------------------------------------------------ the viewer
def fake_seven_gait(model: Any) -> Any:
    """A stored compass-gait Gait with the seven-link robot and made-up angles."""
    lib = GaitLibrary(V1)
    key = next(k for k, r in lib.entries.items() if r["entry_status"] == "solved")
    w = walk(model, n=21)
    x = w.x_minus[:, 0]
    return dataclasses.replace(
        lib.gait(key),
        robot=model.robot,
        t=w.t,
        q=w.q,
        dq=w.dq,
        ddq=w.dq,
        t_u=w.t,
        u=w.u,
        x_minus=x,
        x_plus=x,
        duration=float(w.t[-1]),
    )


def test_the_viewer_exports_the_soles_in_figure_units(seven) -> None:
    gait = fake_seven_gait(seven)
    a = viewer._animation(gait, seven)
    assert a is not None
    fps = min(viewer.ANIMATION_FPS, viewer.MAX_FRAMES / gait.duration)
    fr = animation.frames(gait, seven, fps=fps)
    assert [s["link"] for s in a["soles"]] == [0, 6]
    assert [s["contacts"] for s in a["soles"]] == [["st_heel", "st_toe"], ["sw_heel", "sw_toe"]]
    for got, sole in zip(a["soles"], fr["soles"]):
        pts = np.asarray(got["points"])
        assert pts.dtype == np.int64 and pts.shape == (fr["t"].size, 6)
        assert pts.tolist() == np.round(sole["points"].reshape(pts.shape) / 1e-3).tolist()
    # A point-foot library's page has no soles.
    data = viewer.library_data(V1)
    assert all("soles" not in (p.get("animation") or {}) for p in data["points"])


# ------------------------------------------------------------ the plots
T = np.linspace(0.0, 0.8, 41)
FORCE = np.vstack(
    [
        np.where(T < 0.3, 40 * np.sin(8 * T), np.nan),
        np.where(T < 0.3, 400 * (1 - T / 0.3) + 1, np.nan),
        np.where(T < 0.3, 0.0, 80 * np.cos(5 * T)),
        300 + 100 * T,
    ]
)
NAMES = ["st_heel", "st_toe"]


def line(fig: Any, gid: str) -> Any:
    found = [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == gid]
    assert len(found) == 1, gid
    return found[0]


def test_contact_forces_draw_the_normal_forces_and_the_friction_use() -> None:
    fig = plots.contact_forces(T, FORCE, NAMES, mu=0.5, switches=[0.3])
    ax0, ax1 = fig.axes
    for j, c in enumerate(NAMES):
        ln = line(fig, f"normal:{c}")
        assert ln.axes is ax0
        np.testing.assert_array_equal(ln.get_xdata(), T)
        np.testing.assert_array_equal(ln.get_ydata(), FORCE[2 * j + 1])  # NaN where off
        use = line(fig, f"friction:{c}")
        assert use.axes is ax1
        want = np.abs(FORCE[2 * j]) / (0.5 * FORCE[2 * j + 1])
        np.testing.assert_allclose(use.get_ydata(), want, rtol=1e-15)
    assert line(fig, "friction_limit").get_ydata()[0] == 1.0
    switches = [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == "switch"]
    assert len(switches) == 2 and all(ln.get_xdata()[0] == 0.3 for ln in switches)
    legend = [t.get_text() for t in ax0.get_legend().get_texts()]
    assert legend == [*NAMES, "domain switch"]
    assert ax0.get_ylabel() == "normal force [N]" and ax1.get_xlabel() == "time [s]"
    assert "[-]" in ax1.get_ylabel()
    # A domain's force names give the same figure; without mu, one panel.
    names = ["st_heel.t", "st_heel.n", "st_toe.t", "st_toe.n"]
    one = plots.contact_forces(list(T), FORCE.tolist(), names)
    assert len(one.axes) == 1
    np.testing.assert_array_equal(line(one, "normal:st_toe").get_ydata(), FORCE[3])
    # The friction use is undefined where the normal force is not positive.
    f = FORCE.copy()
    f[3, :3] = [0.0, -1.0, 2.0]
    use = line(plots.contact_forces(T, f, NAMES, mu=1.0), "friction:st_toe").get_ydata()
    assert np.isnan(use[:2]).all() and use[2] == pytest.approx(abs(f[2, 2]) / 2.0)


def test_contact_forces_friction_use_per_foot() -> None:
    # With the links, the use is the foot's: its whole tangential force over mu times
    # its whole normal force (the toe carries no tangential force by the convention).
    f = np.array(
        [
            [30.0, 20.0, np.nan],  # heel t
            [100.0, 50.0, np.nan],  # heel n
            [0.0, 0.0, 5.0],  # toe t
            [300.0, 350.0, 40.0],  # toe n
        ]
    )
    t = np.array([0.0, 0.1, 0.2])
    fig = plots.contact_forces(t, f, ["st_heel", "st_toe"], mu=0.5, links=["foot", "foot"])
    use = line(fig, "friction:foot").get_ydata()
    np.testing.assert_allclose(use, [30 / (0.5 * 400), 20 / (0.5 * 400), 5 / (0.5 * 40)])
    with pytest.raises(ValueError, match=r"^links: expected one link per contact"):
        plots.contact_forces(t, f, ["st_heel", "st_toe"], mu=0.5, links=["foot"])
    with pytest.raises(TypeError, match=r"^links: expected a list"):
        plots.contact_forces(t, f, ["st_heel", "st_toe"], mu=0.5, links="foot")


def test_centre_of_pressure_draws_it_in_its_support() -> None:
    cop = np.where(T < 0.3, 0.2 * T / 0.3, np.nan)
    cop[2] = 0.3  # beyond the toe
    upper = np.where(T < 0.3, 0.266, np.nan)
    fig = plots.centre_of_pressure(
        T, cop, 0.0, upper, contacts=("st_heel", "st_toe"), switches=(0.3,)
    )
    (ax,) = fig.axes
    ln = line(fig, "cop")
    np.testing.assert_array_equal(ln.get_xdata(), T)
    np.testing.assert_array_equal(ln.get_ydata(), cop)
    out = line(fig, "outside")
    np.testing.assert_array_equal(out.get_xydata(), [[T[2], 0.3]])
    (band,) = [c for c in ax.collections if c.get_gid() == "support"]
    verts = np.concatenate([p.vertices for p in band.get_paths()])
    assert verts[:, 1].min() == 0.0 and verts[:, 1].max() == 0.266
    assert verts[:, 0].min() == 0.0 and verts[:, 0].max() == pytest.approx(T[T < 0.3][-1])
    assert line(fig, "switch").get_xdata()[0] == 0.3
    assert ax.get_ylabel() == "CoP from st_heel [m]" and ax.get_xlabel() == "time [s]"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:3] == [
        "support (st_heel to st_toe)",
        "centre of pressure",
        "outside the support",
    ]
    # Inside its support everywhere: no markers.
    inside = plots.centre_of_pressure(T, np.full(T.size, 0.1), 0.0, 0.266)
    assert not [ln for ln in inside.axes[0].lines if ln.get_gid() == "outside"]


BAD_FORCES: list[tuple[dict[str, Any], type[Exception], str]] = [
    ({"t": "0 1"}, TypeError, "t: expected a 1-D array"),
    ({"t": T[::-1]}, ValueError, "t: the times must be non-decreasing"),
    ({"t": np.r_[T[:-1], np.nan]}, ValueError, "t: 1 values are not finite"),
    ({"t": T[:-1]}, ValueError, "force: expected shape \\(4, 40\\), got \\(4, 41\\)"),
    ({"force": FORCE[:3]}, ValueError, "force: expected a \\(2 m, 41\\) array"),
    ({"force": np.where(FORCE > 300, np.inf, FORCE)}, ValueError, "force: .* infinite"),
    ({"force": FORCE.astype(str)}, TypeError, "force: expected an array of numbers"),
    ({"force": {"a": 1}}, TypeError, "force: expected a \\(2 m, n\\) array"),
    ({"names": ["st_heel"]}, ValueError, "names: force has 4 rows"),
    ({"names": "st_heel"}, TypeError, "names: expected a list or tuple"),
    ({"names": ["st_heel", 3]}, TypeError, "names\\[1\\]: expected a contact name"),
    ({"names": ["a", "a"]}, ValueError, "names: the contact names repeat"),
    ({"names": ["a.t", "b.n", "b.t", "a.n"]}, ValueError, "names: force has 4 rows"),
    ({"mu": 0.0}, ValueError, "mu: must be > 0"),
    ({"mu": "0.5"}, TypeError, "mu: must be"),
    ({"switches": [0.9]}, ValueError, "switches: the domain switches must lie within"),
    ({"switches": 0.3}, TypeError, "switches: expected a sequence"),
    ({"switches": [np.nan]}, ValueError, "switches: 1 values are not finite"),
]


@pytest.mark.parametrize(("change", "kind", "match"), BAD_FORCES)
def test_contact_forces_refuse_bad_input_naming_it(change, kind, match) -> None:
    args = {"t": T, "force": FORCE, "names": NAMES, "mu": 0.5, **change}
    with pytest.raises(kind, match=match) as err:
        plots.contact_forces(**args)
    assert "\n" not in str(err.value)


COP = np.full(T.size, 0.1)
BAD_COPS: list[tuple[dict[str, Any], type[Exception], str]] = [
    ({"cop": COP[:-1]}, ValueError, "cop: expected shape \\(41,\\), got \\(40,\\)"),
    ({"cop": 0.1}, TypeError, "cop: expected an array"),
    ({"cop": np.r_[COP[:-1], np.inf]}, ValueError, "cop: 1 values are infinite"),
    ({"lower": np.full(T.size, np.nan)}, ValueError, "lower: NaN at samples where cop is given"),
    ({"upper": np.nan}, ValueError, "upper: must be finite"),
    ({"upper": True}, TypeError, "upper: expected a number"),
    ({"upper": "0.2"}, TypeError, "upper: expected an array"),
    ({"lower": 0.3}, ValueError, "lower, upper: lower must be <= upper"),
    ({"contacts": ("st_heel",)}, TypeError, "contacts: expected the support's two end"),
    ({"contacts": "st_heel"}, TypeError, "contacts: expected"),
    ({"switches": [-0.1]}, ValueError, "switches: the domain switches must lie within"),
    ({"t": np.zeros((2, 41))}, ValueError, "t: expected a 1-D array of at least 2 times"),
]


@pytest.mark.parametrize(("change", "kind", "match"), BAD_COPS)
def test_centre_of_pressure_refuses_bad_input_naming_it(change, kind, match) -> None:
    args = {"t": T, "cop": COP, "lower": 0.0, "upper": 0.266, **change}
    with pytest.raises(kind, match=match) as err:
        plots.centre_of_pressure(**args)
    assert "\n" not in str(err.value)
