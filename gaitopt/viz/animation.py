"""Stick-figure animations and filmstrips of a Gait or a SimResult.

>>> from gaitopt import animate
>>> animate.animate(run, "walk.gif")          # doctest: +SKIP  (GIF with pillow)
>>> animate.animate(run, "walk.mp4")          # doctest: +SKIP  (where ffmpeg is present)
>>> animate.filmstrip(gait, "step.png")       # doctest: +SKIP
>>> animate.filmstrip({"slow": g1, "fast": g2})   # doctest: +SKIP  (a row each, one scale)
>>> animate.poses(model, [q0, q1], "robot.png")   # doctest: +SKIP  (the robot, posed)

The robot is drawn link by link (each from its proximal joint to its distal
end) in the world frame of :mod:`gaitopt.viz.plots` (the stance feet accumulate
over the steps), with the stance leg darker than the swing leg and the ground
drawn at its slope. A robot with contact points (:attr:`gaitopt.RobotSpec.contacts`,
e.g. a heel and a toe) on a link draws that link's *sole*: the polygon from
the link's proximal joint (the ankle) through its contacts in order along the
sole (heel to toe) back to the ankle, filled lightly in the leg's colour, with
the contacts marked; point-foot robots draw only their links. By default the
stance foot (``feet[0]``) of each step stands where the previous step's swing
foot landed; ``base=`` gives instead the world position of ``feet[0]`` at
every sample (a foot that rolls over heel and toe moves it within a step).
Frames are sampled at ``fps`` in the run's time (a
``speed`` factor slows it down or speeds it up). Files are written
atomically (:mod:`gaitopt._util.atomic`: a temporary file in the same
folder, then renamed).
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from .._util.atomic import write_with
from .._util.validate import WrongType, integer, number
from .plots import _model, labelled, walk_of, world_points

__all__ = ["animate", "filmstrip", "frames", "poses", "sole_contacts"]

_STYLE: dict[str, dict[str, Any]] = {
    "stance": {"color": "C0", "lw": 3.0},
    "swing": {"color": "C1", "lw": 2.2},
    "body": {"color": "0.15", "lw": 3.0},
}


def _segments_at(model: Any) -> list[tuple[str, str, int, float, float]]:
    """For each link: (name, end-point name, angle index, length, direction sign)."""
    out = []
    for i, link in enumerate(model.robot.links):
        sign = 1.0 if link.direction == "up" else -1.0
        out.append((link.name, f"{link.name}_end", i, float(link.length), sign))
    return out


def frame_count(duration: float, fps: float, speed: float) -> int:
    """The number of frames of an animation of ``duration`` seconds of a run:
    ``floor(duration fps / speed) + 1``, at least 2."""
    return max(2, math.floor(duration * fps / speed) + 1)


def link_roles(robot: Any) -> list[str]:
    """Each link's role in the drawing, in ``robot.links`` order: ``stance`` or
    ``swing`` (a link of that leg, :attr:`gaitopt.RobotSpec.legs`) or ``body``."""
    stance, swing = set(robot.legs[0]), set(robot.legs[1])
    return [
        "stance" if lk.name in stance else "swing" if lk.name in swing else "body"
        for lk in robot.links
    ]


def sole_contacts(robot: Any) -> list[tuple[int, list[str]]]:
    """The links that draw a sole: ``(link index, contact names)`` for every link with
    contact points (:attr:`gaitopt.RobotSpec.contacts`), in link order, each link's
    contacts in order along the sole (heel to toe: by their angle about the link's
    proximal joint, from behind the link to in front of it). Empty for a point-foot
    robot."""
    by_link: dict[str, list[Any]] = {}
    for c in robot.contacts:
        by_link.setdefault(c.link, []).append(c)
    out = []
    for i, link in enumerate(robot.links):
        if link.name not in by_link:
            continue
        length = float(link.length)

        def angle(c: Any, length: float = length) -> float:
            # In the link's frame: the link runs from its proximal joint along its
            # axis; a contact sits at ``distance`` along it, ``normal`` across it
            # (forward positive, the convention of the robot description).
            along = length if c.distance is None else float(c.distance)
            across = 0.0 if c.normal is None else float(c.normal)
            return math.atan2(across, along)

        out.append((i, [c.name for c in sorted(by_link[link.name], key=angle)]))
    return out


def _base(base: Any, n: int) -> np.ndarray | None:
    """``base`` checked: None, or ``(n, 2)`` finite world positions (m)."""
    if base is None:
        return None
    if not isinstance(base, (np.ndarray, list, tuple)):
        raise WrongType(
            f"base: expected an (n, 2) array of world positions (m) or None, got "
            f"{type(base).__name__}"
        )
    try:
        arr = np.asarray(base)
    except ValueError:  # ragged
        raise ValueError(f"base: expected an ({n}, 2) array, got a ragged sequence") from None
    if arr.dtype.kind not in "iuf":
        raise WrongType(f"base: expected an ({n}, 2) array of numbers, got dtype {arr.dtype}")
    if arr.shape != (n, 2):
        raise ValueError(
            f"base: expected an ({n}, 2) array (a world position per sample), got shape {arr.shape}"
        )
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError("base: the world positions must be finite")
    return arr


def frames(
    obj: Any,
    model: Any = None,
    fps: float = 30.0,
    speed: float = 1.0,
    base: Any = None,
) -> dict[str, Any]:
    """The stick figure's segments at the frame times.

    Parameters
    ----------
    obj : Gait or SimResult
    model : BipedModel, optional
        Built from the result's robot when omitted.
    fps, speed : float
        Frames per second and playback speed.
    base : array_like, optional
        ``(n, 2)``: the world position of the stance foot ``feet[0]`` (the
        origin of the model's points) at each of the result's ``n`` samples, m
        (e.g. a multi-domain run whose stance sole rolls over heel and toe).
        By default each step's stance foot stands where the previous step's
        swing foot landed, the first at the origin
        (:func:`gaitopt.viz.plots.world_points`).

    Returns
    -------
    dict
        ``t`` (frame times, s), ``segments`` (``(n_frames, n_links, 2, 2)``:
        per link its start and end points, m), ``names`` (link names), ``role``
        (per link ``stance``, ``swing`` or ``body``), ``slope``, and ``soles``:
        per link with contact points (:func:`sole_contacts`; none for a
        point-foot robot) a dict with its ``link`` name, ``role``, ``contacts``
        (names, heel to toe) and ``points`` (``(n_frames, 1 + n_contacts, 2)``:
        the link's proximal joint, then its contacts, m).
    """
    number("fps", fps, lo=0.0, lo_open=True)
    number("speed", speed, lo=0.0, lo_open=True)
    w = walk_of(obj)
    model = _model(w, model)  # checked: a BipedModel of the result's coordinates
    offset = _base(base, w.t.size)
    t0, t1 = float(w.t[0]), float(w.t[-1])
    n = frame_count(t1 - t0, fps, speed)
    tf = np.linspace(t0, t1, n)
    # The sample at or just after each frame time (keeps the impacts' jumps sharp).
    idx = np.clip(np.searchsorted(w.t, tf, side="left"), 0, w.t.size - 1)
    segs = _segments_at(model)
    soles = sole_contacts(model.robot)
    wanted = [s[1] for s in segs] + [c for _, cs in soles for c in cs]
    # World positions on every sample (the impacts' pre/post pairs decide the
    # stance foot), then the frames' samples.
    world = world_points(w, model, wanted, base=offset)
    ends = {k: v[:, idx] for k, v in world.items()}
    q = w.q[:, idx]
    out = np.zeros((n, len(segs), 2, 2))
    for k, (_, end, i, length, sign) in enumerate(segs):
        e = ends[end]
        d = sign * np.vstack([np.sin(q[i]), np.cos(q[i])])
        out[:, k, 1, :] = e.T
        out[:, k, 0, :] = (e - length * d).T
    role = link_roles(model.robot)  # segs are in link order
    sole_frames = []
    for i, contacts in soles:
        pts = np.stack([out[:, i, 0, :]] + [ends[c].T for c in contacts], axis=1)
        sole_frames.append(
            {"link": segs[i][0], "role": role[i], "contacts": list(contacts), "points": pts}
        )
    return {
        "t": tf,
        "segments": out,
        "names": [s[0] for s in segs],
        "role": role,
        "slope": float(model.robot.slope),
        "soles": sole_frames,
    }


def _draw_sole(
    ax: Any, points: np.ndarray, role: str, link: str, alpha: float = 1.0, gid: str | None = None
) -> tuple[Any, Any]:
    """A sole: its polygon (the proximal joint, then the contacts; gid ``sole:<link>``
    unless ``gid``) filled lightly in the leg's colour, and its contacts marked (a line
    of markers, gid ``contacts:<link>``)."""
    colour = _STYLE[role]["color"]
    poly = Polygon(
        points,
        closed=True,
        facecolor=colour,
        edgecolor=colour,
        alpha=0.3 * alpha,
        lw=1.0,
        gid=gid or f"sole:{link}",
    )
    ax.add_patch(poly)
    (marks,) = ax.plot(
        points[1:, 0],
        points[1:, 1],
        "o",
        ms=2.5,
        color=colour,
        alpha=alpha,
        gid=f"contacts:{link}" if gid is None else f"{gid}:contacts",
    )
    return poly, marks


def _draw_ground(ax: Any, x0: float, x1: float, slope: float) -> None:
    xs = np.array([x0, x1])
    ax.plot(xs, -np.tan(slope) * xs, color="0.3", lw=1.5, gid="ground")
    ax.fill_between(xs, -np.tan(slope) * xs, -np.tan(slope) * xs - 0.05, color="0.9")


def _limits(segs: np.ndarray) -> tuple[float, float, float, float]:
    x = segs[..., 0]
    y = segs[..., 1]
    pad = 0.15
    return (
        float(x.min()) - pad,
        float(x.max()) + pad,
        float(min(y.min(), 0)) - pad,
        float(y.max()) + pad,
    )


def _points_of(fr: dict[str, Any], k: Any = slice(None)) -> np.ndarray:
    """Every drawn point of the frames ``k`` of ``fr`` (links' ends, soles), ``(m, 2)``."""
    parts = [fr["segments"][k].reshape(-1, 2)]
    parts += [sole["points"][k].reshape(-1, 2) for sole in fr["soles"]]
    return np.concatenate(parts)


def animate(
    obj: Any,
    path: str | os.PathLike[str],
    model: Any = None,
    fps: float = 25.0,
    speed: float = 1.0,
    dpi: int = 80,
    follow: bool = True,
    base: Any = None,
) -> Path:
    """Write a stick-figure animation: ``.gif`` (pillow) or ``.mp4`` (ffmpeg).

    Parameters
    ----------
    obj : Gait or SimResult
    path : path-like
        The output file; its suffix picks the format.
    model : BipedModel, optional
        Built from the result's robot when omitted.
    fps, speed : float
        Frames per second of the file, and playback speed (1 = real time).
    dpi : int
        Resolution.
    follow : bool
        Keep the hip in view (a camera that follows the robot) rather than
        showing the whole walk at once.
    base : array_like, optional
        ``(n, 2)`` world positions of ``feet[0]`` per sample, m (:func:`frames`).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"path: the animation must be a .gif or .mp4 file, got {path.name!r}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError("path: writing .mp4 needs ffmpeg on the PATH; write a .gif instead")
    integer("dpi", dpi, lo=1)
    fr = frames(obj, model, fps=fps, speed=speed, base=base)
    fig, update = _animation_figure(fr, follow)
    anim = FuncAnimation(fig, update, frames=len(fr["t"]), blit=False)
    # The writers take a float rate though their stubs say int.
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)  # type: ignore[arg-type]
    return write_with(path, lambda tmp: anim.save(tmp, writer=writer, dpi=dpi))


def _animation_figure(fr: dict[str, Any], follow: bool) -> tuple[Figure, Any]:
    """The animation's figure and its ``update(k)`` drawing frame ``k`` of ``fr``."""
    segs = fr["segments"]
    fig = Figure(figsize=(6, 3.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    x0, x1, y0, y1 = _limits(_points_of(fr))
    _draw_ground(ax, x0 - 1, x1 + 1, fr["slope"])
    lines = [ax.plot([], [], "-o", ms=3, **_STYLE[r])[0] for r in fr["role"]]
    soles = [_draw_sole(ax, sole["points"][0], sole["role"], sole["link"]) for sole in fr["soles"]]
    title = ax.set_title("")
    ax.set_aspect("equal")
    half = max(1.0, (y1 - y0) * 0.9)

    def update(k: int) -> list[Any]:
        for line, seg in zip(lines, segs[k]):
            line.set_data(seg[:, 0], seg[:, 1])
        for (poly, marks), sole in zip(soles, fr["soles"]):
            pts = sole["points"][k]
            poly.set_xy(pts)
            marks.set_data(pts[1:, 0], pts[1:, 1])
        if follow:
            xc = float(segs[k, :, :, 0].mean())
            ax.set_xlim(xc - half, xc + half)
        title.set_text(f"t = {fr['t'][k]:.2f} s")
        return [*lines, *(a for pair in soles for a in pair), title]

    if follow:
        ax.set_ylim(y0, y1)
    else:
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return fig, update


def filmstrip(
    obj: Any,
    path: str | os.PathLike[str] | None = None,
    model: Any = None,
    n: int = 8,
    dpi: int = 100,
    base: Any = None,
) -> Figure:
    """A still of ``n`` stick figures spread over the run, on one ground; saved as PNG
    when ``path`` is given.

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        One result, or several (:func:`gaitopt.viz.plots.labelled`): one row
        each, titled with its label, every row on the same scale and the same
        axes limits (so the step lengths compare).
    path : str or path-like, optional
        Save the figure there as PNG, atomically.
    model : BipedModel, optional
        For every result; by default each result's own robot's.
    n : int
        Figures per row, at least 2.
    dpi : int
        Resolution of the saved PNG.
    base : array_like, optional
        With one result: ``(n_samples, 2)`` world positions of ``feet[0]`` per
        sample, m (:func:`frames`).

    Returns
    -------
    Figure
        One axes per result; the figures' lines have the gids ``frame0``, ...,
        their soles (robots with contact points) the gid ``frame0:sole:<link>``
        (a polygon patch) and ``frame0:sole:<link>:contacts`` (the contacts'
        markers).
    """
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n: need at least 2 figures (an integer), got {n!r}")
    n = int(n)
    integer("dpi", dpi, lo=1)
    items = labelled(obj)
    if base is not None and len(items) != 1:
        raise ValueError(f"base: one result's stance-foot positions, but {len(items)} results")
    strips = []
    for _, w in items:
        fr = frames(w, model, fps=1000.0, base=base)
        k = np.linspace(0, len(fr["t"]) - 1, n).round().astype(int)
        strips.append((fr, k))
    x0, x1, y0, y1 = _limits(np.concatenate([_points_of(fr, k) for fr, k in strips]))
    rows = len(items)
    # One row: as wide as the page; several: rows 3 in high, as wide as their scale needs.
    aspect = (x1 - x0) / (y1 + 0.1 - y0)
    width = 10.0 if rows == 1 else float(np.clip(2.4 * aspect + 1.0, 5.0, 12.0))
    fig = Figure(figsize=(width, 3.0 * rows))
    FigureCanvasAgg(fig)
    for r, ((label, _), (fr, ks)) in enumerate(zip(items, strips)):
        segs, times = fr["segments"][ks], fr["t"][ks]
        ax = fig.add_subplot(rows, 1, r + 1)
        _draw_ground(ax, x0, x1, fr["slope"])
        last = -np.inf  # where the last time label stands
        for j, frame in enumerate(segs):
            shade = 0.3 + 0.7 * j / max(n - 1, 1)
            for seg, role in zip(frame, fr["role"]):
                ax.plot(seg[:, 0], seg[:, 1], "-", alpha=shade, gid=f"frame{j}", **_STYLE[role])
            for sole in fr["soles"]:
                _draw_sole(
                    ax,
                    sole["points"][ks[j]],
                    sole["role"],
                    sole["link"],
                    alpha=shade,
                    gid=f"frame{j}:sole:{sole['link']}",
                )
            # The figure's time above its highest point, unless it would collide.
            pts = frame.reshape(-1, 2)
            top = pts[np.argmax(pts[:, 1])]
            if top[0] - last >= 0.3:
                last = top[0]
                ax.annotate(
                    f"{times[j]:.2f} s",
                    (top[0], top[1]),
                    xytext=(0, 4),
                    textcoords="offset points",
                    ha="center",
                    fontsize=7,
                )
        ax.set_aspect("equal")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1 + 0.1)  # room for the time labels
        ax.set_xlabel("x [m]")
        span = f"{n} figures, {times[0]:.2f} ... {times[-1]:.2f} s"
        ax.set_title(span if rows == 1 else f"{label}: {span}", fontsize=8)
    fig.tight_layout()
    return _saved(fig, path, "filmstrip", dpi)


def _at(xy: np.ndarray) -> tuple[float, float]:
    """A point's position, rounded: the key of points that coincide."""
    return (round(float(xy[0]), 9), round(float(xy[1]), 9))


def poses(
    model: Any,
    qs: Any,
    path: str | os.PathLike[str] | None = None,
    titles: Any = None,
    dpi: int = 100,
) -> Figure:
    """The robot drawn in each of the poses ``qs``, side by side, labelled.

    Each panel draws the links (the stance leg darker than the swing leg, the
    rest of the body black), the soles of links with contact points (polygon
    gid ``sole:<link>``, the contacts' markers ``contacts:<link>``), the
    joints (named), the two feet (``stance`` and ``swing``, with their names),
    every link's centre of mass (a circled cross), the point masses, the whole
    robot's centre of mass and the ground through the stance foot at the
    robot's slope.

    Parameters
    ----------
    model : BipedModel
        The robot's model (:func:`gaitopt.build_model`).
    qs : sequence of array_like
        The poses: absolute link angles in the order of
        ``model.coordinate_names``, rad.
    path : str or path-like, optional
        Save the figure there as PNG, atomically.
    titles : sequence of str, optional
        A title per panel (default ``"pose 1"``, ...).
    dpi : int
        Resolution of the saved PNG.

    Returns
    -------
    Figure
        One axes per pose.
    """
    poses_ = [np.asarray(q, dtype=float).ravel() for q in qs]
    if not poses_:
        raise ValueError("qs: need at least one pose")
    for k, q in enumerate(poses_):
        if q.size != model.nq or not np.all(np.isfinite(q)):
            raise ValueError(
                f"qs[{k}]: need {model.nq} finite link angles "
                f"({', '.join(model.coordinate_names)}), got {q.size} values"
            )
    titles = [f"pose {k + 1}" for k in range(len(poses_))] if titles is None else list(titles)
    if len(titles) != len(poses_):
        raise ValueError(f"titles: need {len(poses_)} titles, got {len(titles)}")
    robot = model.robot
    roles = link_roles(robot)
    pts_f = model.functions["points"]
    names = pts_f.name_out()
    fig = Figure(figsize=(4.2 * len(poses_), 4.6))
    FigureCanvasAgg(fig)
    for k, q in enumerate(poses_):
        ax = fig.add_subplot(1, len(poses_), k + 1)
        pts = {n: np.asarray(v, dtype=float).ravel() for n, v in zip(names, pts_f(q))}
        segs = []
        for i, link in enumerate(robot.links):
            sign = 1.0 if link.direction == "up" else -1.0
            end = pts[f"{link.name}_end"]
            start = end - link.length * sign * np.array([np.sin(q[i]), np.cos(q[i])])
            segs.append((link.name, start, end))
        soles = [
            (robot.links[i].name, roles[i], np.array([segs[i][1]] + [pts[c] for c in contacts]))
            for i, contacts in sole_contacts(robot)
        ]
        every = np.array(
            [p for _, a, b in segs for p in (a, b)]
            + [pts[f.name] for f in robot.feet]
            + [p for _, _, sole in soles for p in sole]
        )
        y0 = min(float(every[:, 1].min()), 0.0) - 0.3
        y1 = float(every[:, 1].max()) + 0.15
        # At least 0.7 of the height wide, for the labels.
        xc = 0.5 * (float(every[:, 0].min()) + float(every[:, 0].max()))
        half = max(0.5 * float(np.ptp(every[:, 0])) + 0.2, 0.35 * (y1 - y0))
        x0, x1 = xc - half, xc + half
        _draw_ground(ax, x0, x1, robot.slope)
        for (name, a, b), role in zip(segs, roles):
            ax.plot([a[0], b[0]], [a[1], b[1]], "-", gid=f"link:{name}", **_STYLE[role])
        for name, role, sole in soles:
            _draw_sole(ax, sole, role, name)
        # Labels of points that coincide (two hips, two feet at rest) are joined.
        joint_labels: dict[tuple[float, float], list[str]] = {}
        for link in robot.links:
            if link.parent is not None:
                j = pts[str(link.joint)]
                ax.plot(*j, "o", color="white", mec="0.1", ms=6, gid=f"joint:{link.joint}")
                joint_labels.setdefault(_at(j), []).append(str(link.joint))
            c = pts[f"{link.name}_com"]
            ax.plot(*c, "o", mfc="white", mec="C3", ms=8, gid=f"com:{link.name}")
            ax.plot(*c, "x", color="C3", ms=5)
        for xy, labels in joint_labels.items():
            ax.annotate(
                ", ".join(labels), xy, xytext=(6, 3), textcoords="offset points", fontsize=6
            )
        for pm in robot.point_masses:
            ax.plot(*pts[pm.name], "o", color="C2", ms=4, gid=f"point_mass:{pm.name}")
            ax.annotate(
                pm.name,
                _at(pts[pm.name]),
                xytext=(-6, 3),
                textcoords="offset points",
                ha="right",
                fontsize=6,
                color="C2",
            )
        ax.plot(*pts["com"], "*", color="C3", ms=11, gid="com")
        ax.annotate(
            "CoM",
            _at(pts["com"]),
            xytext=(-8, 0),
            textcoords="offset points",
            fontsize=7,
            color="C3",
            ha="right",
            va="center",
        )
        foot_labels: dict[tuple[float, float], list[str]] = {}
        for role, foot in zip(("stance", "swing"), robot.feet):
            f = pts[foot.name]
            ax.plot(*f, "^", color=_STYLE[role]["color"], ms=8, mec="k", gid=f"foot:{role}")
            foot_labels.setdefault(_at(f), []).append(f"{role}: {foot.name}")
        for xy, labels in foot_labels.items():
            # Apart, the stance foot's label goes left, the swing foot's right.
            ha = "center" if len(labels) > 1 else "right" if labels[0][:2] == "st" else "left"
            ax.annotate(
                "\n".join(labels),
                xy,
                xytext=(0, -8),
                textcoords="offset points",
                ha=ha,
                va="top",
                fontsize=7,
            )
        ax.set_aspect("equal")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(str(titles[k]), fontsize=9)
    fig.suptitle(
        f"{robot.name}\njoints (o), feet (^), point masses (green), centres of mass "
        "(⊗; * the robot's)" + ("; soles shaded, contacts (•)" if robot.contacts else ""),
        fontsize=8,
    )
    fig.tight_layout()
    return _saved(fig, path, "drawing", dpi)


def _saved(fig: Any, path: Any, what: str, dpi: int) -> Any:
    """``fig``, written to the ``.png`` file ``path`` (atomically) unless ``path`` is None."""
    integer("dpi", dpi, lo=1)
    if path is not None:
        p = Path(path)
        if p.suffix.lower() != ".png":
            raise ValueError(f"path: the {what} is a .png file, got {p.name!r}")
        write_with(p, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    return fig
