"""A hybrid run's feet in the figures: its contact forces and centre of pressure are the
run's own numbers (off-the-ground contacts broken, each domain's friction, the switches
marked), the stance foot is drawn where the run's anchors put it (a rolling foot keeps
its toe in place and lifts its heel by the height the simulator records), and
``gaitopt plot --kind contact_forces|cop`` / ``gaitopt animate`` draw them from the file.

The run (one, shared): ``seven_link`` on its flat foot under the joint-space sliding-mode
law, holding a posture that leans 5 cm beyond the toe, so the foot rolls onto the toe
(the run of tests/test_hybrid_control.py, built by its helpers).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pytest
from helpers import cli_ok, cli_refused
from PIL import Image
from scipy.optimize import brentq
from test_hybrid_control import FLAT, MU, _posture, _run

import gaitopt
from gaitopt import files
from gaitopt.controllers import SlidingMode
from gaitopt.viz import animation, plots

matplotlib.use("Agg")

SIM = Path(__file__).parent / "data" / "pre_refactor" / "sim_computed_torque.h5"
GAIT = Path(__file__).parent / "data" / "pre_refactor" / "five_link_hzd.h5"


@pytest.fixture(scope="module")
def rolled(seven: gaitopt.BipedModel) -> Any:
    points = seven.domain(FLAT).functions["points"]

    def com_from_toe(lean: float) -> float:
        p = points(q=_posture(lean))
        return float(np.asarray(p["com"]).ravel()[0] - np.asarray(p["st_toe"]).ravel()[0])

    start = brentq(lambda a: com_from_toe(a) + 0.03, -0.5, 0.5)
    lean = brentq(lambda a: com_from_toe(a) - 0.05, -0.5, 0.5)
    ctrl = SlidingMode(alpha=2.0, rho=1.0, phi=0.05)
    res = _run(seven, ctrl, _posture(lean), np.r_[_posture(start), np.zeros(7)], 0.6)
    assert res.status == "completed", res.message
    assert res.domains.name == ("flat", "st_toe")
    return res


def _line(fig: Any, gid: str) -> Any:
    found = [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == gid]
    assert len(found) == 1, (gid, [ln.get_gid() for ax in fig.axes for ln in ax.lines])
    return found[0]


def _gids(fig: Any) -> set[str]:
    return {str(ln.get_gid()) for ax in fig.axes for ln in ax.lines}


def _points(model: Any, q: np.ndarray, name: str) -> np.ndarray:
    """The model's point ``name`` relative to feet[0], ``(2, n)``."""
    f = model.functions["points"]
    return np.asarray(dict(zip(f.name_out(), f.map(q.shape[1])(q)))[name]).reshape(2, -1)


# ------------------------------------------------------------------ forces
def test_the_contact_forces_are_the_runs_broken_off_the_ground(rolled) -> None:
    c = plots.run_contacts(rolled)
    d = rolled.domains
    assert c.names == d.contacts == ("st_heel", "st_toe", "sw_heel", "sw_toe")
    assert c.links == ("stance_foot", "stance_foot", "swing_foot", "swing_foot")
    assert c.mode_names[:2] == ("flat", "st_toe") and c.modes[1] == ("st_toe",)
    np.testing.assert_array_equal(c.switches, d.t[1:])
    np.testing.assert_array_equal(c.friction, np.full(rolled.t.size, MU))
    raw = rolled.signals["contact_force"]
    flat = c.domain == 0
    assert flat.sum() > 10 and (~flat).sum() > 10
    heel, toe = c.force[0:2], c.force[2:4]
    # The heel carries force while the foot is flat, none (NaN) once it rolled.
    np.testing.assert_array_equal(heel[:, flat], raw[0:2, flat])
    assert np.isnan(heel[:, ~flat]).all()
    np.testing.assert_array_equal(toe, raw[2:4])  # the toe throughout
    assert np.isnan(c.force[4:]).all()  # the swing foot never lands
    # The heel unloads to 0 N just before the roll (an unplanned release: at zero
    # force, not at the domain's least).
    i = int(np.flatnonzero(rolled.t == d.t[1])[0])
    assert heel[1, i] == pytest.approx(0.0, abs=1e-6)

    fig = plots.run_contact_forces(rolled)
    assert {"normal:st_heel", "normal:st_toe"} <= _gids(fig)
    assert not any(g.startswith(("normal:sw", "friction:sw")) for g in _gids(fig))
    np.testing.assert_array_equal(_line(fig, "normal:st_toe").get_ydata(), toe[1])
    # The foot's friction use, both its contacts together, in its domain's cone.
    use = _line(fig, "friction:stance_foot").get_ydata()
    ft, fn = np.nansum(c.force[[0, 2]], axis=0), np.nansum(c.force[[1, 3]], axis=0)
    np.testing.assert_allclose(use, np.abs(ft) / (MU * fn), rtol=1e-12)
    assert 0.0 <= np.nanmax(use) < 1.0
    switches = [ln for ln in fig.axes[0].lines if ln.get_gid() == "switch"]
    assert [ln.get_xdata()[0] for ln in switches] == list(d.t[1:])
    # mu= overrides the domains' coefficient.
    half = plots.run_contact_forces(rolled, mu=0.5)
    np.testing.assert_allclose(_line(half, "friction:stance_foot").get_ydata(), 2 * use)


def test_the_centre_of_pressure_is_the_flat_foots_and_reaches_the_toe(rolled, seven) -> None:
    r = plots.run_cop(rolled)
    c = plots.run_contacts(rolled)
    flat = c.domain == 0
    assert r["contacts"] == ("st_heel", "st_toe")
    # Independently: the normal forces' moment about the heel along the ground.
    s_toe = _points(seven, rolled.q, "st_toe")[0] - _points(seven, rolled.q, "st_heel")[0]
    fh, ft = c.force[1], c.force[3]
    np.testing.assert_allclose(r["cop"][flat], (ft * s_toe / (fh + ft))[flat], rtol=1e-10)
    np.testing.assert_allclose(r["lower"][flat], 0.0, atol=1e-12)
    np.testing.assert_allclose(r["upper"][flat], 0.266, atol=1e-9)  # the sole, heel to toe
    assert np.isnan(r["cop"][~flat]).all() and np.isnan(r["upper"][~flat]).all()
    i = int(np.flatnonzero(rolled.t == rolled.domains.t[1])[0])
    assert r["cop"][i] == pytest.approx(0.266, abs=1e-8)  # at the toe when the heel lifts
    assert r["cop"][0] < 0.266 - 0.02
    fig = plots.run_centre_of_pressure(rolled)
    np.testing.assert_array_equal(_line(fig, "cop").get_ydata(), r["cop"])
    assert fig.axes[0].get_xlim() == (rolled.t[0], rolled.t[-1])
    with pytest.raises(ValueError, match="no domain of the run has two or more contacts"):
        plots.run_cop(rolled, link="torso")
    with pytest.raises(ValueError, match="link: expected one of"):
        plots.run_cop(rolled, link="heel")


def test_runs_without_contact_forces_are_refused_naming_what_has_them(rolled) -> None:
    _, sim = files.load(SIM)
    for f in (plots.run_contact_forces, plots.run_centre_of_pressure, plots.run_contacts):
        with pytest.raises(ValueError, match=r"records no contact forces.*hybrid=\.\.\."):
            f(sim)
    _, gait = files.load(GAIT)
    with pytest.raises(TypeError, match="run: expected a SimResult, got Gait"):
        plots.run_contact_forces(gait)
    assert plots.base_positions(sim) is None
    t = rolled.t
    with pytest.raises(ValueError, match="mu: the friction coefficients must be > 0"):
        plots.contact_forces(t, np.ones((2, t.size)), ["a"], mu=np.zeros(t.size))
    bad = dataclasses.replace(rolled, signals={**rolled.signals, "domain": np.full(t.size, 7.0)})
    with pytest.raises(ValueError, match=r"signals\['domain'\]: mode indices must lie in"):
        plots.run_contacts(bad)


# ------------------------------------------------------------ the rolling foot
def test_the_stance_foot_is_drawn_where_the_anchors_put_it(rolled, seven) -> None:
    d = rolled.domains
    base = plots.base_positions(rolled)
    assert base is not None and base.shape == (rolled.t.size, 2)
    dom = rolled.signals["domain"]
    heel = base.T + _points(seven, rolled.q, "st_heel")
    toe = base.T + _points(seven, rolled.q, "st_toe")
    flat, on_toe = dom == 0, dom == 1
    # Flat: the heel at the origin (the first anchor), the toe on the ground ahead.
    np.testing.assert_allclose(heel[:, flat], 0.0, atol=1e-9)
    np.testing.assert_allclose(toe[0, flat], 0.266, atol=1e-9)
    np.testing.assert_allclose(toe[1, flat], 0.0, atol=1e-9)
    # On the toe: the toe stays where it was; the heel rises above the ground line
    # through the toe (the toe domain's heights).
    for axis in (0, 1):
        np.testing.assert_allclose(toe[axis, on_toe], d.anchor[axis, 1], atol=1e-12)
    heights = seven.domain(("st_toe",)).functions["heights"].map(rolled.t.size)
    h = np.asarray(heights(rolled.q, rolled.dq)[0])[
        list(seven.robot.contact_points).index("st_heel")
    ]
    np.testing.assert_allclose(heel[1, on_toe], h[on_toe], atol=1e-12)
    assert heel[1, -1] > 2e-3
    # frames() (and so filmstrip, animate) draws the sole there by default.
    fr = animation.frames(rolled, fps=20.0)
    sole = next(s for s in fr["soles"] if s["link"] == "stance_foot")
    k = np.clip(np.searchsorted(rolled.t, fr["t"], side="left"), 0, rolled.t.size - 1)
    np.testing.assert_allclose(
        sole["points"][:, 1 + sole["contacts"].index("st_heel")], heel[:, k].T
    )
    np.testing.assert_allclose(sole["points"][:, 1 + sole["contacts"].index("st_toe")], toe[:, k].T)
    given = animation.frames(rolled, fps=20.0, base=np.zeros((rolled.t.size, 2)))
    assert not np.allclose(given["segments"], fr["segments"])  # base= still wins


# --------------------------------------------------------------------- CLI
def test_plot_and_animate_a_hybrid_run_file(rolled, tmp_path, capsys) -> None:
    path = rolled.save(tmp_path / "rolled.h5")
    for kind in ("contact_forces", "cop"):
        out = tmp_path / f"{kind}.png"
        assert cli_ok(capsys, ["plot", str(path), "--kind", kind, "--out", str(out)]).startswith(
            "saved"
        )
        with Image.open(out) as im:
            assert im.format == "PNG" and im.size == (700, 560 if kind == "contact_forces" else 320)
    png = str(tmp_path / "x.png")
    every = "kinds for this file: angles, phase, torques, energy, hip, stride, tracking, errors"
    cli_refused(
        capsys,
        ["plot", str(path), "--kind", "eigenvalues", "--out", png],
        f"{every}, contact_forces, cop",
    )
    line = cli_refused(
        capsys, ["plot", str(SIM), "--kind", "cop", "--out", png], "records no contact forces"
    )
    assert line.endswith(every)
    cli_refused(capsys, ["plot", str(GAIT), "--kind", "contact_forces", "--out", png], "is a gait")
    # A run all on the toe: contact forces, but no flat stance foot.
    toe = dataclasses.replace(
        rolled, signals={**rolled.signals, "domain": np.ones(rolled.t.size)}
    ).save(tmp_path / "toe.h5")
    line = cli_refused(
        capsys,
        ["plot", str(toe), "--kind", "cop", "--out", png],
        "has no domain with the stance foot flat",
    )
    assert line.endswith(f"{every}, contact_forces")
    gif = tmp_path / "roll.gif"
    cli_ok(capsys, ["animate", str(path), "--out", str(gif), "--fps", "5", "--dpi", "30"])
    with Image.open(gif) as im:
        assert im.n_frames == animation.frames(rolled, fps=5.0)["t"].size
    assert not (tmp_path / "x.png").exists()
