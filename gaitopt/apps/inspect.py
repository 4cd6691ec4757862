"""What a saved gaitopt file shows: its summary, its figures and its animation.

The commands ``gaitopt show``, ``gaitopt plot`` and ``gaitopt animate`` read
any saved file with :func:`gaitopt.files.load` and use this module:

==============  ==================================  ==================
file kind       ``plot --kind`` (first: the         ``animate``
                default)
==============  ==================================  ==================
gait            angles, phase, torques, energy,     yes
                hip, eigenvalues (when the gait
                stores its stability check's
                Poincaré eigenvalues)
simulation      angles, phase, torques, energy,     yes (a hybrid
                hip, stride, tracking and errors    run's stance
                (when the run records its tracking  foot where its
                error), contact_forces (a run of a  anchors put it)
                hybrid gait of several domains),
                cop (such a run with a flat stance
                foot)
library         library, stability (when generated  with a point
                with ``--stability``); one point's
                gait (``point=`` or ``at=``): the
                gait kinds, eigenvalues where
                stored
tuning          none (``show`` prints its table)    no
==============  ==================================  ==================

Every function raises ``ValueError`` with one line naming the file (and, for
a kind that does not apply, the kinds that do) for the command line to print.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._util.atomic import write_with
from .._util.tables import format_table

__all__ = [
    "ANIMATION_SUFFIXES",
    "FIGURE_FORMATS",
    "PLOT_KINDS",
    "Subject",
    "animate",
    "default_kind",
    "figure",
    "kinds",
    "library_table",
    "open_subject",
    "save_figure",
    "summary",
]

#: Every figure ``gaitopt plot --kind`` draws, and what it is.
PLOT_KINDS: dict[str, str] = {
    "angles": "absolute link angles against time, impacts marked",
    "phase": "phase portraits, q_i against dq_i",
    "torques": "joint torques against time",
    "energy": "total, kinetic and potential energy",
    "hip": "hip position in the world frame",
    "stride": "step length per step (a simulation)",
    "tracking": "desired and actual actuated angles (a simulation with a controller)",
    "errors": "tracking errors against time (a simulation with a controller)",
    "eigenvalues": "Poincaré eigenvalues in the unit circle (where stored)",
    "contact_forces": "normal forces and friction use per contact (a hybrid gait's simulation)",
    "cop": "the stance foot's centre of pressure where it is flat (a hybrid gait's simulation)",
    "library": "a library's cost of transport and peak torque against speed",
    "stability": "a library's max |eigenvalue| against speed (generated with --stability)",
}

#: The figure formats, from the output file's suffix.
FIGURE_FORMATS = ("png", "pdf", "svg")

#: The animation formats: GIF (Pillow) and MP4 (ffmpeg).
ANIMATION_SUFFIXES = (".gif", ".mp4")

#: ``--fps`` range of an animation (a GIF's frame delay is whole centiseconds, at least 1).
FPS_RANGE = (0.1, 100.0)
#: ``--speed`` range of an animation (playback speed, 1 = real time).
SPEED_RANGE = (0.01, 100.0)
#: ``--dpi`` range of a figure and of an animation.
DPI_RANGE = (10, 1200)
#: The animation's frames are held in memory until written: at most this many pixels
#: of all frames together (about 1 GB as RGBA) ...
MAX_ANIMATION_PIXELS = 250_000_000
#: ... and at most this many frames.
MAX_ANIMATION_FRAMES = 5000
#: The animation's figure size, inches (:func:`gaitopt.viz.animation.animate`).
ANIMATION_FIGSIZE = (6.0, 3.4)

_ONE_GAIT = ("angles", "phase", "torques", "energy", "hip")


@dataclass
class Subject:
    """What a file holds for plotting: the file kind and its object, or, for a
    library with a point selected, that point's gait.

    Attributes
    ----------
    path : Path
        The file (or library folder).
    what : str
        ``"gait"``, ``"simulation"``, ``"library"`` or ``"tuning"`` (of the
        file; a library's selected point is ``"gait"`` with ``point`` set).
    obj : object
        The Gait, SimResult, GaitLibrary or Tuning.
    point : str
        The library point's key ("" unless one was selected).
    eigenvalues : numpy.ndarray or None
        The stored Poincaré eigenvalues of the gait (None when there are none).
    """

    path: Path
    what: str
    obj: Any
    point: str = ""
    eigenvalues: np.ndarray | None = None

    @property
    def name(self) -> str:
        return f"{self.path} (point {self.point})" if self.point else str(self.path)


# ------------------------------------------------------------------ reading
def _named(path: Path, exc: BaseException) -> ValueError:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, KeyError):
        text = str(exc.args[0]) if exc.args else text
    return ValueError(text if text.startswith(str(path)) else f"{path}: {text}")


def load(path: str | os.PathLike[str]) -> tuple[str, Any]:
    """``gaitopt.files.load(path)`` with every failure one ``ValueError`` naming the file."""
    from .. import files

    p = Path(path)
    try:
        return files.load(p)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _named(p, exc) from None


def _eigenvalues(values: Any) -> np.ndarray | None:
    """Stored Poincaré eigenvalues as a complex vector; None when there are none."""
    ev = np.asarray(values, complex).ravel()
    return ev if ev.size else None


def _gait_eigenvalues(gait: Any) -> np.ndarray | None:
    rep = getattr(gait, "stability", None)
    return _eigenvalues(getattr(rep, "eigenvalues", np.zeros(0)))


def parse_at(items: Sequence[str]) -> dict[str, float]:
    """``["speed=0.8", "slope=0"]`` as ``{"speed": 0.8, "slope": 0.0}`` (``--at``)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not name or not math.isfinite(value):
            raise ValueError(f"--at: expected AXIS=NUMBER (e.g. speed=0.8), got {item!r}")
        if name in out:
            raise ValueError(f"--at: {name} given twice")
        out[name] = value
    return out


def open_subject(
    path: str | os.PathLike[str], point: str | None = None, at: Mapping[str, float] | None = None
) -> Subject:
    """The file at ``path``, or one gait of a library: the point with key ``point``,
    or the solved point nearest to the axis values ``at``."""
    p = Path(path)
    what, obj = load(p)
    if what == "gait":
        sub = Subject(p, what, obj, eigenvalues=_gait_eigenvalues(obj))
    else:
        sub = Subject(p, what, obj)
    if point is None and not at:
        return sub
    if what != "library":
        raise ValueError(f"--point/--at select a gait of a library; {p} is a {what} file")
    if point is not None and at:
        raise ValueError("--point and --at both select a gait; give one of them")
    lib = obj
    try:
        if point is not None:
            if point not in lib:
                keys = list(lib.entries)
                more = f" and {len(keys) - 6} more" if len(keys) > 6 else ""
                shown = ", ".join(keys[:6]) + more
                raise ValueError(f"--point: {p} has no point {point!r} (points: {shown})")
            key = point
        else:
            key = lib.nearest(1, **dict(at or {}))[0][0]
        gait = lib.gait(key)
        st = lib.stability(key)
    except ValueError as exc:
        if str(exc).startswith("--"):
            raise
        raise _named(p, exc) from None
    except (OSError, KeyError, LookupError) as exc:
        raise _named(p, exc) from None
    ev = None if st is None else _eigenvalues(st.get("eigenvalues", np.zeros(0)))
    return Subject(p, "gait", gait, point=key, eigenvalues=ev)


# ------------------------------------------------------------------ summary
def _has_stability(lib: Any, arr: np.ndarray) -> bool:
    return bool(lib.stability_controller) or bool(np.isfinite(arr["max_abs_eigenvalue"]).any())


def library_table(lib: Any) -> str:
    """A library's summary table: one row per stored point, its grid values, status,
    iterations, cost, duration and peak torque, and, when the library stores its
    stability, the stability verdict, ``stable`` and max ``|eigenvalue|`` (the
    values of :meth:`GaitLibrary.summary`)."""
    arr = lib.summary(as_pandas=False)
    heads = [*lib.grid.names, "status", "iterations", "cost", "duration", "peak_torque"]
    heads = [h for h in heads if h in arr.dtype.names]
    fmts: list[str | None] = [".4g" if arr.dtype[h].kind == "f" else None for h in heads]
    rows: list[list[Any]] = [[r[h].item() for h in heads] for r in arr]
    title = repr(lib)
    if _has_stability(lib, arr):
        verdicts = {}
        for key, entry in lib.entries.items():
            st = entry.get("stability")
            verdicts[key] = str(st.get("status", "")) if isinstance(st, dict) else None
        for row, r in zip(rows, arr):
            stored = verdicts.get(str(r["key"])) is not None
            max_abs = float(r["max_abs_eigenvalue"])
            row += [
                verdicts.get(str(r["key"])),
                bool(r["stable"]) if stored else None,
                max_abs if math.isfinite(max_abs) else None,
            ]
        heads += ["stability", "stable", "max_abs_eigenvalue"]
        fmts += [None, None, ".4g"]
        title += f"; stability under {lib.stability_controller or 'the stored controller'}"
    return format_table(heads, rows, fmts, title=title)


def summary(what: str, obj: Any) -> str:
    """The text ``gaitopt show`` prints for a file of kind ``what``."""
    if what == "library":
        return library_table(obj)
    if what == "tuning":
        return str(obj.table())
    return str(obj.summary())


# ------------------------------------------------------------------ figures
def _tracked(obj: Any) -> bool:
    from ..sim.metrics import tracking_error
    from ..viz.plots import walk_of

    return tracking_error(walk_of(obj)) is not None


def _contact_kinds(run: Any) -> tuple[str, ...]:
    """``contact_forces`` for a run that records its contact forces (a hybrid gait of
    several domains), and ``cop`` if the stance foot is flat in one of its domains."""
    from ..viz.plots import run_contacts, walk_of

    try:
        c = run_contacts(run)
    except ValueError:
        return ()
    foot = walk_of(run).robot.feet[0].link
    links = dict(zip(c.names, c.links))
    flat = any(sum(links.get(x) == foot for x in c.modes[i]) >= 2 for i in np.unique(c.domain))
    return ("contact_forces", *(("cop",) if flat else ()))


def kinds(sub: Subject) -> tuple[str, ...]:
    """The plot kinds that apply to ``sub`` (its data in the file), the default first."""
    if sub.what == "gait":
        return (*_ONE_GAIT, *(("eigenvalues",) if sub.eigenvalues is not None else ()))
    if sub.what == "simulation":
        tracked = ("tracking", "errors") if _tracked(sub.obj) else ()
        return (*_ONE_GAIT, "stride", *tracked, *_contact_kinds(sub.obj))
    if sub.what == "library":
        arr = sub.obj.summary(as_pandas=False)
        stored = bool(np.isfinite(arr["max_abs_eigenvalue"]).any())
        return ("library", *(("stability",) if stored else ()))
    return ()


def default_kind(sub: Subject, allowed: tuple[str, ...] | None = None) -> str:
    """The kind ``gaitopt plot`` draws without ``--kind``: the first of ``allowed``
    (default: :func:`kinds`)."""
    allowed = kinds(sub) if allowed is None else allowed
    if not allowed:
        raise ValueError(_refusal(sub, None))
    return allowed[0]


def _refusal(sub: Subject, kind: str | None) -> str:
    allowed = kinds(sub)
    if not allowed:
        return (
            f"{sub.name} is a {sub.what} file: nothing to plot (gaitopt show {sub.path} prints it)"
        )
    why = f"{kind}: does not apply to {sub.name}"
    if kind in ("tracking", "errors") and sub.what == "simulation":
        why = f"{kind}: {sub.name} records no tracking error (a run without a controller)"
    elif kind == "stability" and sub.what == "library":
        why = (
            f"stability: {sub.name} stores no stability; generate it with "
            "gaitopt library generate --stability"
        )
    elif kind == "eigenvalues" and sub.what == "gait":
        why = f"eigenvalues: {sub.name} stores no Poincaré eigenvalues"
    elif kind in (*_ONE_GAIT, "eigenvalues") and sub.what == "library":
        why = (
            f"{kind}: plots one gait; select one of {sub.name} with --point KEY or --at AXIS=VALUE"
        )
    elif kind in ("contact_forces", "cop") and sub.what == "simulation":
        if "contact_forces" in allowed:
            why = f"cop: {sub.name} has no domain with the stance foot flat"
        else:
            why = (
                f"{kind}: {sub.name} records no contact forces (a simulation of a hybrid "
                "gait of several domains does)"
            )
    elif kind in ("contact_forces", "cop") and sub.what == "gait":
        why = f"{kind}: {sub.name} is a gait (a simulation of a hybrid gait has contact forces)"
    elif kind == "stride" and sub.what == "gait":
        why = f"stride: {sub.name} is one step (stride plots a simulation's steps)"
    return f"{why}; kinds for this file: {', '.join(allowed)}"


def _drawers() -> dict[str, Callable[[Subject], Any]]:
    from ..viz import plots

    return {
        "angles": lambda s: plots.joint_angles(s.obj),
        "phase": lambda s: plots.phase_portraits(s.obj),
        "torques": lambda s: plots.torques([s.obj]),
        "energy": lambda s: plots.energy(s.obj),
        "hip": lambda s: plots.hip_position(s.obj),
        "stride": lambda s: plots.stride_length(s.obj),
        "tracking": lambda s: plots.tracking(s.obj),
        "errors": lambda s: plots.tracking_errors([s.obj]),
        "eigenvalues": lambda s: plots.eigenvalues(s.eigenvalues),
        "library": lambda s: plots.library_metrics(s.obj),
        "stability": lambda s: plots.library_stability(s.obj),
        "contact_forces": lambda s: plots.run_contact_forces(s.obj),
        "cop": lambda s: plots.run_centre_of_pressure(s.obj),
    }


def figure(sub: Subject, kind: str | None = None) -> Any:
    """The matplotlib Figure of ``kind`` (default: :func:`default_kind`) for ``sub``."""
    if kind is not None and kind not in PLOT_KINDS:
        raise ValueError(f"--kind: unknown kind {kind!r}; kinds: {', '.join(PLOT_KINDS)}")
    allowed = kinds(sub)  # once: a library's index is read, a run's tracking error computed
    if kind is None:
        kind = default_kind(sub, allowed)
    elif kind not in allowed:
        raise ValueError(_refusal(sub, kind))
    try:
        return _drawers()[kind](sub)
    except (ValueError, KeyError) as exc:
        raise _named(sub.path, exc) from None


def figure_format(path: str | os.PathLike[str]) -> str:
    """The figure format of the output file ``path`` from its suffix."""
    p = Path(path)
    fmt = p.suffix.lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        allowed = ", ".join(f".{f}" for f in FIGURE_FORMATS)
        raise ValueError(f"--out: {p.name!r}: a figure is written as {allowed} (from the suffix)")
    return fmt


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 100) -> Path:
    """Write ``fig`` to ``path`` (PNG, PDF or SVG by its suffix), atomically; ``dpi``
    in :data:`DPI_RANGE`."""
    dpi = check_dpi(dpi)
    fmt = figure_format(path)
    return write_with(Path(path), lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi))


# ---------------------------------------------------------------- animation
def animation_suffix(path: str | os.PathLike[str]) -> str:
    """``.gif`` or ``.mp4``: the animation format of ``path``; ``.mp4`` needs ffmpeg."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ValueError(
            f"--out: {p.name!r}: an animation is written as {' or '.join(ANIMATION_SUFFIXES)}"
        )
    if suffix == ".mp4":
        from matplotlib.animation import writers

        if not writers.is_available("ffmpeg"):
            raise ValueError(
                f"--out: {p.name!r}: writing .mp4 needs ffmpeg, which matplotlib does not "
                "find; write a .gif instead"
            )
    return suffix


def check_dpi(dpi: Any) -> int:
    """``dpi`` checked to be an integer in :data:`DPI_RANGE` (``--dpi``)."""
    from .._util.validate import integer

    lo, hi = DPI_RANGE
    return integer("--dpi", dpi, lo=lo, hi=hi)


def check_animation(fps: Any, speed: Any, dpi: Any) -> tuple[float, float, int]:
    """``fps``, ``speed`` and ``dpi`` checked to lie in :data:`FPS_RANGE`,
    :data:`SPEED_RANGE` and :data:`DPI_RANGE` (one ``ValueError`` naming the option
    and its range)."""
    from .._util.validate import number

    fps = number("--fps", fps, lo=FPS_RANGE[0], hi=FPS_RANGE[1])
    speed = number("--speed", speed, lo=SPEED_RANGE[0], hi=SPEED_RANGE[1])
    return fps, speed, check_dpi(dpi)


def animation_frames(duration: float, fps: float, speed: float) -> int:
    """The number of frames of an animation of a run of ``duration`` seconds
    (:func:`gaitopt.viz.animation.frame_count`, as :func:`~gaitopt.viz.animation.frames`
    draws them; 2 for a duration that is not a finite number >= 0)."""
    from ..viz.animation import frame_count

    if not math.isfinite(duration) or duration < 0:
        return 2
    return frame_count(duration, fps, speed)


def check_animation_size(sub: Subject, fps: float, speed: float, dpi: int) -> int:
    """The animation's frame count, refused (``ValueError`` naming ``--fps``,
    ``--speed`` and ``--dpi``) when over :data:`MAX_ANIMATION_FRAMES` frames or
    :data:`MAX_ANIMATION_PIXELS` pixels in all (the frames are held in memory).
    0 for a file that does not animate (:func:`animate` says why)."""
    if sub.what not in ("gait", "simulation"):
        return 0
    t = np.asarray(sub.obj.t, float)
    duration = float(t[-1] - t[0]) if t.size else 0.0
    n = animation_frames(duration, fps, speed)
    w, h = (round(s * dpi) for s in ANIMATION_FIGSIZE)
    pixels = n * w * h
    if n > MAX_ANIMATION_FRAMES or pixels > MAX_ANIMATION_PIXELS:
        raise ValueError(
            f"--fps/--speed/--dpi: {sub.name} ({duration:.4g} s) would animate as {n} frames "
            f"of {w} x {h} pixels; at most {MAX_ANIMATION_FRAMES} frames and "
            f"{MAX_ANIMATION_PIXELS / 1e6:.0f} Mpixel in all: lower --fps or --dpi, or raise "
            "--speed"
        )
    return n


def animate(
    sub: Subject, path: str | os.PathLike[str], fps: float = 25.0, speed: float = 1.0, dpi: int = 80
) -> Path:
    """Write the stick-figure animation of a gait or a simulation to ``path``
    (:func:`gaitopt.viz.animation.animate`: atomically).

    ``fps``, ``speed`` and ``dpi`` must lie in :data:`FPS_RANGE`,
    :data:`SPEED_RANGE` and :data:`DPI_RANGE`, and the animation must fit
    :data:`MAX_ANIMATION_FRAMES` and :data:`MAX_ANIMATION_PIXELS`
    (:func:`check_animation_size`), else ``ValueError``.
    """
    fps, speed, dpi = check_animation(fps, speed, dpi)
    animation_suffix(path)
    if sub.what not in ("gait", "simulation"):
        more = ""
        if sub.what == "library":
            more = " (select a gait with --point KEY or --at AXIS=VALUE)"
        raise ValueError(
            f"{sub.name} is a {sub.what} file: only a gait or a simulation animates{more}"
        )
    check_animation_size(sub, fps, speed, dpi)
    from ..viz import animation

    try:
        return animation.animate(sub.obj, path, fps=fps, speed=speed, dpi=dpi)
    except (ValueError, KeyError) as exc:
        raise _named(sub.path, exc) from None
