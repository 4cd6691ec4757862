"""Figures like the paper's (figs. 4-12), Poincaré eigenvalues, and library plots.

Every function takes gaitopt results -- a :class:`~gaitopt.optim.gait.Gait` (one
step), a :class:`~gaitopt.sim.simulation.SimResult` (a walk), a
:class:`~gaitopt.library.GaitLibrary` or a
:class:`~gaitopt.sim.poincare.LimitCycle` -- and returns a matplotlib Figure
(nothing is shown or saved; ``fig.savefig(...)`` does that). Impact markers
are vertical lines with the gid ``"impact"`` at the impact times.

**Comparing gaits.** The functions of gaits and runs (the first ten below)
take one result, a list or tuple of them, or a dict ``{label: result}``
(:func:`labelled` normalises: a list's results are labelled by robot and
speed, e.g. ``"five_link 0.83 m/s"``, a run's also by controller,
``"five_link SlidingMode 0.83 m/s"``, repeats numbered ``"... (2)"``).
``layout="overlay"`` draws every result on the same axes (a colour per
result, the curves of one result told apart by line style; a legend names
the results and the joints; each line's gid gets ``@k``, ``k`` the result's
index), ``layout="side"`` gives each result its own column (or, for the
torques, the tracking errors and the speed profile, its own row) of one
figure with shared axes (gids unchanged). One result draws the same figure
in either layout. Legends name the joints: the robot's link names for the
angles, its actuated joints' names (the model's ``input_names``) for the
torques and the tracking errors (whose outputs are the actuated joints'
angles); ``q1``, ... and ``u1``, ... only for a result without its robot.

================================  ========  =========================================
function                          several   what
================================  ========  =========================================
:func:`joint_angles`              overlay   absolute link angles over time, impacts
                                            marked (fig. 4)
:func:`phase_portraits`           overlay   ``q_i`` against ``dq_i``: the limit
                                            cycles, with the impacts' velocity jumps
                                            as straight lines (fig. 5)
:func:`energy`                    side      total, kinetic and potential energy
                                            (fig. 6)
:func:`stride_length`             overlay   step length per step (fig. 7)
:func:`hip_position`              overlay   hip position in the world frame, along
                                            and above the ground (fig. 8)
:func:`hip_velocity`              overlay   hip velocity (fig. 9)
:func:`tracking`                  overlay   desired and actual actuated angles
                                            (fig. 10)
:func:`torques`                   side      input torques, e.g. with and without
                                            adaptive SMC (fig. 11)
:func:`tracking_errors`           side      tracking errors (fig. 12)
:func:`speed_profile`             overlay   speed per step against time, with the
                                            target of a gait transition
                                            (:class:`~gaitopt.library.LibraryReference`)
:func:`eigenvalues`                         Poincaré eigenvalues in the unit circle
:func:`library_metrics`                     cost of transport and peak torque
                                            against speed, one line per slope
:func:`library_stability`                   the largest Poincaré eigenvalue modulus
                                            against speed
:func:`survival_maps`                       robustness maps: which runs of a
                                            two-parameter sweep walked, one panel
                                            per controller
:func:`contact_forces`                      the contacts' normal forces and
                                            friction use against time, the domain
                                            switches marked (plain arrays)
:func:`centre_of_pressure`                  a foot's centre of pressure along the
                                            sole, its support shaded (plain arrays)
:func:`run_contact_forces`                  :func:`contact_forces` of a hybrid
                                            run (its domains' friction, switches)
:func:`run_centre_of_pressure`              :func:`centre_of_pressure` of a hybrid
                                            run, in each domain with a flat foot
================================  ========  =========================================

("several": the default layout for several results.)

>>> plots.phase_portraits([slow, fast])                   # doctest: +SKIP
>>> plots.torques({"adaptive SMC": run1, "SMC": run2})    # doctest: +SKIP
>>> plots.joint_angles([slow, fast], layout="side")       # doctest: +SKIP

The world frame: the first stance foot is the origin; at each impact the new
stance foot is where the swing foot touched down, so positions accumulate
over steps (the paper's "inertial frame"); ``frame="stance"`` gives
positions relative to the current stance foot (its "body frame").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as _field
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .._util.validate import WrongType, number, show
from ..model.biped import BipedModel, build_model
from ..model.robot import RobotSpec
from ..optim.gait import Gait
from ..sim.metrics import step_index, tracking_error

__all__ = [
    "LAYOUTS",
    "RunContacts",
    "base_positions",
    "centre_of_pressure",
    "contact_forces",
    "eigenvalues",
    "energy",
    "hip_position",
    "hip_velocity",
    "joint_angles",
    "labelled",
    "library_metrics",
    "library_stability",
    "phase_portraits",
    "run_centre_of_pressure",
    "run_contact_forces",
    "run_contacts",
    "run_cop",
    "speed_profile",
    "stride_length",
    "torques",
    "tracking",
    "tracking_errors",
]


@dataclass
class Walk:
    """A Gait or a SimResult as plain arrays: times, states, torques, impacts."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    t_u: np.ndarray
    u: np.ndarray
    impacts: np.ndarray  # impact times
    x_minus: np.ndarray  # (2 nq, n_impacts)
    x_plus: np.ndarray
    step_lengths: np.ndarray
    robot: Any
    signals: dict[str, np.ndarray]
    label: str
    #: A hybrid run's modes (``info["hybrid"]``): the contacts of each, anchor first,
    #: indexed by its signal ``domain``; empty otherwise.
    modes: tuple[tuple[str, ...], ...] = ()

    @property
    def nq(self) -> int:
        return self.q.shape[0]


def _controller_name(info: Mapping[str, Any]) -> str:
    """The controller's class name from its ``repr`` in a run's info (``"passive"``)."""
    text = str(info.get("controller", "run"))
    return text.split("(", 1)[0] or "run"


def walk_of(obj: Any) -> Walk:
    """A :class:`Walk` from a Gait or a SimResult.

    Its ``label`` names the result: a gait's robot and speed (the problem's,
    else the achieved one), and its slope where not level, ``"five_link 0.80
    m/s"``, ``"five_link 0.80 m/s, slope 0.05 rad"``; a run's robot,
    controller and mean speed, ``"five_link SlidingMode 0.79 m/s"``.
    """
    if isinstance(obj, Walk):
        return obj
    if isinstance(obj, Gait):
        speed = obj.spec.speed if obj.spec.speed is not None else obj.metrics.get("speed")
        label = obj.robot.name + (f" {speed:.2f} m/s" if speed is not None else "")
        if obj.robot.slope:
            label += f", slope {obj.robot.slope:.3g} rad"
        return Walk(
            t=np.asarray(obj.t, float),
            q=obj.q,
            dq=obj.dq,
            t_u=np.asarray(obj.t_u, float),
            u=obj.u,
            impacts=np.array([obj.duration]),
            x_minus=obj.x_minus[:, None],
            x_plus=obj.x_plus[:, None],
            step_lengths=np.array([obj.metrics.get("step_length", np.nan)]),
            robot=obj.robot,
            signals={},
            label=label,
        )
    if _is_run(obj):
        robot = obj.info.get("robot") if isinstance(obj.info.get("robot"), RobotSpec) else None
        if robot is None and "robot_spec" in obj.info:
            robot = RobotSpec.from_dict(obj.info["robot_spec"])
        ev = obj.events
        nx = obj.x.shape[0]
        speeds = np.asarray(ev.get("speed", []), float)
        parts = [robot.name if robot is not None else str(obj.info.get("robot", "robot"))]
        parts.append(_controller_name(obj.info))
        if speeds.size:
            parts.append(f"{float(np.mean(speeds)):.2f} m/s")
        return Walk(
            t=np.asarray(obj.t, float),
            q=obj.q,
            dq=obj.dq,
            t_u=np.asarray(obj.t, float),
            u=obj.u,
            impacts=np.asarray(ev["t"], float),
            x_minus=np.asarray(ev.get("x_minus", np.zeros((nx, 0)))),
            x_plus=np.asarray(ev.get("x_plus", np.zeros((nx, 0)))),
            step_lengths=np.asarray(ev.get("step_length", []), float),
            robot=robot,
            signals=obj.signals,
            label=" ".join(parts),
            modes=tuple(m["contacts"] for m in _hybrid_modes(obj.info)),
        )
    raise TypeError(f"expected a Gait or a SimResult, got {type(obj).__name__}")


def _hybrid_modes(info: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A hybrid run's modes from its ``info["hybrid"]`` (none without one), checked:
    per mode its ``name``, ``contacts`` (a tuple, the anchor first) and ``friction``
    (a number or None)."""
    raw = info.get("hybrid")
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ValueError(f"info['hybrid']: expected a list of modes, got {type(raw).__name__}")
    out = []
    for i, m in enumerate(raw):
        contacts = m.get("contacts") if isinstance(m, Mapping) else None
        if (
            not isinstance(contacts, list)
            or not contacts
            or not all(isinstance(c, str) for c in contacts)
        ):
            raise ValueError(f"info['hybrid'][{i}]: expected a mode with a list of contacts")
        fr = m.get("friction")
        if fr is not None and (isinstance(fr, bool) or not isinstance(fr, (int, float))):
            raise ValueError(f"info['hybrid'][{i}].friction: expected a number or null")
        out.append(
            {
                "name": str(m.get("name", i)),
                "contacts": tuple(contacts),
                "friction": None if fr is None else float(fr),
            }
        )
    return out


def _is_run(obj: Any) -> bool:
    return hasattr(obj, "events") and hasattr(obj, "x") and hasattr(obj, "info")


def _is_result(obj: Any) -> bool:
    return isinstance(obj, (Walk, Gait)) or _is_run(obj)


_WHAT = "a Gait, a SimResult or a Walk"


def _unique(labels: Sequence[str]) -> list[str]:
    """``labels`` with repeats numbered: the second ``"a"`` becomes ``"a (2)"``."""
    seen: set[str] = set()
    out = []
    for label in labels:
        new, k = label, 1
        while new in seen:
            k += 1
            new = f"{label} ({k})"
        seen.add(new)
        out.append(new)
    return out


def labelled(obj: Any, name: str = "obj") -> list[tuple[str, Walk]]:
    """The gaits or runs ``obj`` as ``(label, walk)`` pairs, the input of every figure.

    Parameters
    ----------
    obj : Gait, SimResult or Walk, or a list, tuple or dict of them
        One result, several (labelled by :attr:`Walk.label`, repeats
        numbered ``"... (2)"``), or ``{label: result}``.
    name : str
        The argument's name in error messages.

    Returns
    -------
    list of (str, Walk)
        In the given order, with unique labels.

    Raises
    ------
    TypeError
        For anything else (the message names ``name`` and, for an element,
        its index or key), or a dict key that is not a str.
    ValueError
        For an empty list, tuple or dict.
    """
    if _is_result(obj):
        w = walk_of(obj)
        return [(w.label, w)]
    if isinstance(obj, Mapping):
        if not obj:
            raise ValueError(f"{name}: an empty dict; give at least one gait or run")
        out = []
        for key, value in obj.items():
            if not isinstance(key, str):
                raise TypeError(
                    f"{name}: the dict's keys are the labels and must be str, got "
                    f"{type(key).__name__} {key!r}"
                )
            if not _is_result(value):
                raise TypeError(f"{name}[{key!r}]: expected {_WHAT}, got {type(value).__name__}")
            out.append((key, walk_of(value)))
        return out
    if isinstance(obj, (list, tuple)):
        if not obj:
            raise ValueError(
                f"{name}: an empty {type(obj).__name__}; give at least one gait or run"
            )
        walks = []
        for i, value in enumerate(obj):
            if not _is_result(value):
                raise TypeError(f"{name}[{i}]: expected {_WHAT}, got {type(value).__name__}")
            walks.append(walk_of(value))
        return list(zip(_unique([w.label for w in walks]), walks))
    raise TypeError(
        f"{name}: expected {_WHAT}, or a list, tuple or dict of them, got {type(obj).__name__}"
    )


#: The layouts of a figure of several gaits: all on the same axes, or side by side.
LAYOUTS = ("overlay", "side")

#: Line styles telling the curves of one gait apart when colour tells the gaits apart.
_DASHES: list[Any] = [
    "-",
    "--",
    ":",
    "-.",
    (0, (5, 1, 1, 1, 1, 1)),
    (0, (8, 2)),
    (0, (1, 1)),
    (0, (3, 1, 1, 1, 1, 1, 1, 1)),
]


def _check_layout(layout: Any) -> str:
    if not isinstance(layout, str) or layout not in LAYOUTS:
        raise ValueError(f"layout: one of {', '.join(map(repr, LAYOUTS))}, got {layout!r}")
    return layout


def _model(walk: Walk, model: Any, label: str | None = None) -> Any:
    if model is not None:
        if not isinstance(model, BipedModel):
            raise TypeError(
                f"model: expected a BipedModel (gaitopt.model.build_model) or None, got "
                f"{type(model).__name__}"
            )
        if model.nq != walk.nq:
            raise ValueError(
                f"model: a model of {model.nq} coordinates, but {label or walk.label!r} has "
                f"{walk.nq}; pass model=None to use each result's own robot"
            )
        return model
    if walk.robot is None:
        raise ValueError("model: this result does not carry its robot; pass model=")
    return build_model(walk.robot)


def _mark_impacts(ax: Any, walk: Walk, color: Any = "0.6", gid: str = "impact") -> None:
    for k, te in enumerate(walk.impacts):
        ax.axvline(te, color=color, lw=0.8, ls=":", gid=gid, label="impact" if k == 0 else None)


def _subplots(
    rows: int = 1, cols: int = 1, figsize: tuple[float, float] = (7, 3.2), **kw: Any
) -> tuple[Figure, Any]:
    """A figure without pyplot (no GUI backend, no global figure registry)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(rows, cols, **kw)


def _grid(n: int, width: float = 3.2, height: float = 2.4) -> tuple[Figure, np.ndarray]:
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = _subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def _names(walk: Walk, model: Any = None) -> list[str]:
    """The coordinates' names: the robot's link names (``q1``, ... without a robot)."""
    if walk.robot is not None:
        return [lk.name for lk in walk.robot.links]
    if model is not None:
        return list(model.coordinate_names)
    return [f"q{i + 1}" for i in range(walk.nq)]


def _input_names(walk: Walk, n: int, model: Any = None) -> list[str]:
    """The actuated joints' names in the order of ``u`` (the model's ``input_names``:
    the robot's actuated links' joints, in link order); ``u1``, ... without a robot."""
    if walk.robot is not None:
        names = list(walk.robot.actuated_joints)
        if len(names) == n:
            return names
    if model is not None and len(model.input_names) == n:
        return list(model.input_names)
    return [f"u{j + 1}" for j in range(n)]


# ------------------------------------------------------------ the layouts
@dataclass
class _Curve:
    x: np.ndarray
    y: np.ndarray
    gid: str
    label: str | None = None
    style: dict[str, Any] = _field(default_factory=dict)  # with one gait


@dataclass
class _Panel:
    curves: list[_Curve]
    xlabel: str = "time [s]"
    ylabel: str = ""
    title: str = ""
    impacts: bool = True  # mark the impact times
    jumps: list[tuple[list[float], list[float]]] = _field(default_factory=list)


@dataclass
class _Look:
    """How a function's figure looks: its title, panel sizes, legend."""

    title: str
    size: tuple[float, float]  # one panel
    cols: int = 3  # overlay: panels per row
    stack: bool = False  # side: one row per gait (else one column per gait)
    letters: bool = False  # side: panel titles "(A) label"
    legend: dict[str, Any] | None = None  # legend of one gait (first axes)
    time: bool = True  # the x axes are time (shared by every panel in "side")
    panels: str = "panels"  # what the panels are, for messages


def _draw(
    items: list[tuple[str, Walk]],
    panels_of: Callable[[str, Walk], list[_Panel]],
    layout: str,
    look: _Look,
    event_time: float | None = None,
) -> Figure:
    """One figure of the gaits ``items``, each drawn as the panels ``panels_of(label,
    walk)`` (the same number for every gait, except side by side: gaits of robots
    with more coordinates or joints fill more cells), in ``layout``.

    One gait: its panels, styled per curve (``_Curve.style``), as the figure of one
    gait (either layout). ``"overlay"``: the panels once, each gait in its own
    colour and its curves told apart by line style; the gids get ``@k`` (``k``
    the gait's index). ``"side"``: each gait's panels in its own column (or row,
    ``look.stack``), axes shared.
    """
    layout = _check_layout(layout)
    panels = [panels_of(label, w) for label, w in items]
    counts = {label: len(pn) for (label, _), pn in zip(items, panels)}
    n, p = len(items), max(counts.values())
    w_, h_ = look.size
    side = (layout == "side" and n > 1) or (n == 1 and look.stack)
    if len(set(counts.values())) > 1 and not side:
        raise ValueError(
            f"obj: the results differ in their numbers of {look.panels} ({counts}); "
            "draw them with layout='side'"
        )
    if not side:
        cols = min(p, look.cols)
        rows = int(np.ceil(p / cols))
        fig, grid = _subplots(rows, cols, figsize=(w_ * cols, h_ * rows), squeeze=False)
        axes = grid.ravel()
        for ax in axes[p:]:
            ax.set_visible(False)
        cells = [[axes[i] for i in range(p)] for _ in range(n)]
    elif look.stack:
        fig, grid = _subplots(
            n, p, figsize=(w_ * p, h_ * n), squeeze=False, sharex=True, sharey="col"
        )
        cells = [list(grid[k, : len(panels[k])]) for k in range(n)]
        for k in range(n):
            for ax in grid[k, len(panels[k]) :]:
                ax.set_visible(False)
    else:
        width = w_ if n == 1 else min(16.0, max(w_, 4.2 * n))
        # Rows of different robots' panels hold different quantities (in x and y).
        same = len(set(counts.values())) == 1
        fig, grid = _subplots(
            p,
            n,
            figsize=(width, h_ * p),
            squeeze=False,
            sharex=True if look.time else ("row" if same else False),
            sharey="row" if same else False,
        )
        cells = [list(grid[: len(panels[k]), k]) for k in range(n)]
        for k in range(n):
            for ax in grid[len(panels[k]) :, k]:
                ax.set_visible(False)
    many = n > 1 and not side
    for k, ((label, w), gait_panels) in enumerate(zip(items, panels)):
        colour = f"C{k % 10}"
        for i, (panel, ax) in enumerate(zip(gait_panels, cells[k])):
            for j, c in enumerate(panel.curves):
                if many:
                    style = {**c.style, "color": colour, "ls": _DASHES[j % len(_DASHES)]}
                    style.pop("linestyle", None)
                    name = f"{label}: {c.label}" if c.label else label
                    ax.plot(c.x, c.y, label=name, gid=f"{c.gid}@{k}", **style)
                else:
                    ax.plot(c.x, c.y, label=c.label, gid=c.gid, **c.style)
            for xs, ys in panel.jumps:
                if many:
                    ax.plot(xs, ys, color=colour, lw=0.8, ls="--", gid=f"impact@{k}")
                else:
                    ax.plot(xs, ys, color="C3", lw=0.8, gid="impact")
            if panel.impacts:
                if many:
                    _mark_impacts(ax, w, color=colour, gid=f"impact@{k}")
                else:
                    _mark_impacts(ax, w)
            if event_time is not None and (k == 0 or side):
                ax.axvline(event_time, color="k", lw=0.8, gid="event")
            last = i == len(gait_panels) - 1
            inner_x = side and (k < n - 1 if look.stack else look.time and not last)
            if side and not look.stack and last and i < p - 1:
                ax.tick_params(labelbottom=True)  # the column's last panel above hidden ones
            if panel.xlabel and not inner_x:
                ax.set_xlabel(panel.xlabel)
            shared_y = len(set(counts.values())) == 1
            if panel.ylabel and not (side and not look.stack and k > 0 and shared_y):
                ax.set_ylabel(panel.ylabel)
            if side and look.letters:
                ax.set_title(f"({chr(65 + k)}) {label}", fontsize=9)
            elif side and n > 1 and (i == 0 or look.stack):
                ax.set_title(f"{label}\n{panel.title}" if panel.title else label, fontsize=9)
            elif panel.title:
                ax.set_title(panel.title, fontsize=9)
    first = cells[0][0]
    if many:
        handles = [
            Line2D([], [], color=f"C{k % 10}", label=label) for k, (label, _) in enumerate(items)
        ]
        # The line styles' names: the first panel's curves (of gaits of different
        # robots, every robot's names of that curve, joined by " / ").
        n_curves = max(len(pns[0].curves) for pns in panels)
        if n_curves > 1:
            for j in range(n_curves):
                names = [pns[0].curves[j].label for pns in panels if j < len(pns[0].curves)]
                label = " / ".join(dict.fromkeys(str(x) for x in names if x))
                handles.append(
                    Line2D([], [], color="0.35", ls=_DASHES[j % len(_DASHES)], label=label)
                )
        if any(pn.impacts for pn in panels[0]) and any(w.impacts.size for _, w in items):
            handles.append(Line2D([], [], color="0.5", lw=0.8, ls=":", label="impact"))
        if any(pn.jumps for pns in panels for pn in pns):
            handles.append(Line2D([], [], color="0.5", lw=0.8, ls="--", label="impact"))
        first.legend(handles=handles, fontsize=7, ncol=2, loc="best")
    elif look.legend is not None:
        first.legend(**look.legend)
        # Side by side, gaits of other robots name their own curves.
        names0 = [c.label for c in panels[0][0].curves]
        for k in range(1, n):
            if [c.label for c in panels[k][0].curves] != names0:
                cells[k][0].legend(**look.legend)
    if p == 1 and not side:
        first.set_title(look.title)
    else:
        fig.suptitle(look.title)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ figs. 4, 5
def joint_angles(obj: Any, layout: str = "overlay") -> Figure:
    """Absolute link angles against time with the impacts marked (the paper's fig. 4).

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`.
    layout : {"overlay", "side"}
        Several gaits: on one axes (a colour per gait, a line style per link)
        or one panel per gait, the angle axes shared.
    """
    items = labelled(obj)

    def panels(label: str, w: Walk) -> list[_Panel]:
        curves = [
            _Curve(w.t, w.q[i], f"q{i}", f"$q_{i + 1}$ {name}") for i, name in enumerate(_names(w))
        ]
        return [_Panel(curves, ylabel="absolute angle [rad]")]

    look = _Look(
        "Joint angles (legs relabelled at each impact)",
        (7, 3.6),
        legend={"fontsize": 7, "ncol": 2, "loc": "best"},
    )
    return _draw(items, panels, layout, look)


def phase_portraits(obj: Any, layout: str = "overlay") -> Figure:
    """``q_i`` against ``dq_i`` for every coordinate (the paper's fig. 5); each impact's
    velocity jump is the straight line from the pre- to the post-impact state.

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`.
    layout : {"overlay", "side"}
        Several gaits: one panel per coordinate with every gait in it (a
        colour per gait, the jumps dashed), or a column of panels per gait
        (rows: the coordinates, each row's axes shared).
    """
    items = labelled(obj)

    def panels(label: str, w: Walk) -> list[_Panel]:
        out = []
        for i, name in enumerate(_names(w)):
            jumps = [
                (
                    [float(w.x_minus[i, k]), float(w.x_plus[i, k])],
                    [float(w.x_minus[w.nq + i, k]), float(w.x_plus[w.nq + i, k])],
                )
                for k in range(w.x_minus.shape[1])
            ]
            out.append(
                _Panel(
                    [_Curve(w.q[i], w.dq[i], f"orbit{i}", None, {"lw": 0.9})],
                    xlabel=f"$q_{i + 1}$ [rad]",
                    ylabel=f"$\\dot q_{i + 1}$ [rad/s]",
                    title=name,
                    impacts=False,
                    jumps=jumps,
                )
            )
        return out

    title = "Phase portraits (red: impacts)" if len(items) == 1 else "Phase portraits"
    look = _Look(title, (3.2, 2.4), time=False, panels="coordinates")
    return _draw(items, panels, layout, look)


# --------------------------------------------------------------- fig. 6
def energy(obj: Any, model: Any = None, layout: str = "side") -> Figure:
    """Total, kinetic and potential energy (the paper's fig. 6); the potential energy is
    measured from the current stance foot, so it jumps at impacts on slopes.

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`.
    model : BipedModel, optional
        For every gait; by default each gait's own robot's.
    layout : {"side", "overlay"}
        Several gaits: a panel each, the energy axes shared, or all on one
        axes (a colour per gait; total, kinetic, potential by line style).
    """
    items = labelled(obj)

    def panels(label: str, w: Walk) -> list[_Panel]:
        m = _model(w, model, label)
        E = m.functions["energy"].map(w.t.size)(w.q, w.dq)
        kin, pot, tot = (np.asarray(v).ravel() for v in E)
        curves = [
            _Curve(w.t, tot, "total", "total"),
            _Curve(w.t, kin, "kinetic", "kinetic"),
            _Curve(w.t, pot, "potential", "potential"),
        ]
        return [_Panel(curves, ylabel="energy [J]")]

    return _draw(items, panels, layout, _Look("Energy", (7, 3.2), legend={"fontsize": 8}))


# --------------------------------------------------------------- fig. 7
def stride_length(obj: Any, layout: str = "overlay") -> Figure:
    """Step length at each impact (the paper's fig. 7).

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`.
    layout : {"overlay", "side"}
        Several gaits: on one axes (a colour per gait) or a panel each, the
        step length axes shared.
    """
    items = labelled(obj)

    def panels(label: str, w: Walk) -> list[_Panel]:
        steps = np.arange(1, w.step_lengths.size + 1)
        curve = _Curve(steps, w.step_lengths, "stride", None, {"marker": "o"})
        return [_Panel([curve], xlabel="step", ylabel="step length [m]", impacts=False)]

    return _draw(items, panels, layout, _Look("Stride length", (6, 3), time=False))


# ----------------------------------------------------------- figs. 8, 9
def world_points(
    walk: Walk,
    model: Any,
    names: Sequence[str],
    frame: str = "world",
    base: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Positions ``(2, n)`` of the named points at every sample, in the world frame
    (stance feet accumulating over steps) or relative to the stance foot.

    ``base`` (``(n, 2)``, checked by the caller), when given, is the world
    position of the stance foot ``feet[0]`` at every sample, used instead of
    the accumulated landing points (``frame="world"`` only). A hybrid run that
    records its anchors (the signals ``anchor`` and ``domain``) places ``feet[0]``
    by them unless ``base`` is given (:func:`base_positions`)."""
    if frame not in ("world", "stance"):
        raise ValueError(f"frame: 'world' or 'stance', got {frame!r}")
    P = model.functions["points"].map(walk.t.size)(walk.q)
    outs = dict(zip(model.functions["points"].name_out(), P))
    pos = {n: np.asarray(outs[n]).reshape(2, -1) for n in names}
    if frame == "stance":
        return pos
    if base is None:
        base = _anchored_base(walk, outs)
    if base is not None:
        return {n: v + base.T for n, v in pos.items()}
    # Stance-foot positions: each impact moves it to where the swing foot landed.
    step = step_index(walk.t, walk.impacts)
    pts = model.functions["points"]
    feet = [np.zeros(2)]
    for k in range(walk.x_minus.shape[1]):
        landed = np.asarray(pts(walk.x_minus[: walk.nq, k])[1]).ravel()  # swing_foot
        feet.append(feet[-1] + landed)
    origin = np.stack(feet, axis=1)[:, np.minimum(step, len(feet) - 1)]
    for n in pos:
        pos[n] = pos[n] + origin
    return pos


def _run_domains(walk: Walk) -> tuple[np.ndarray, np.ndarray] | None:
    """A hybrid run's per-sample mode index and anchor world position ``(2, n)``
    (the signals ``domain`` and ``anchor``), checked; None when it records none."""
    sig = walk.signals
    if not walk.modes or "domain" not in sig or "anchor" not in sig:
        return None
    n = walk.t.size
    dom = np.asarray(sig["domain"], float).ravel()
    anchor = np.asarray(sig["anchor"], float)
    if dom.shape != (n,) or not np.all(np.isfinite(dom)) or np.any(dom != np.round(dom)):
        raise ValueError(f"signals['domain']: expected {n} mode indices, got shape {dom.shape}")
    if dom.size and (dom.min() < 0 or dom.max() >= len(walk.modes)):
        raise ValueError(
            f"signals['domain']: mode indices must lie in [0, {len(walk.modes) - 1}] "
            "(the run's info['hybrid'])"
        )
    if anchor.shape != (2, n) or not np.all(np.isfinite(anchor)):
        raise ValueError(
            f"signals['anchor']: expected a finite (2, {n}) array, got shape {anchor.shape}"
        )
    return dom.astype(int), anchor


def _anchored_base(walk: Walk, outs: Mapping[str, Any]) -> np.ndarray | None:
    """``feet[0]``'s world position ``(n, 2)`` per sample of a hybrid run: the anchor's
    world position minus the anchor relative to ``feet[0]`` (the model's points ``outs``);
    None for a run without anchors."""
    rec = _run_domains(walk)
    if rec is None:
        return None
    dom, anchor = rec
    base = anchor.copy()
    for m in np.unique(dom):
        name = walk.modes[m][0]
        if name not in outs:
            raise ValueError(f"info['hybrid'][{m}]: the anchor {name!r} is not a model point")
        k = dom == m
        base[:, k] -= np.asarray(outs[name]).reshape(2, -1)[:, k]
    return base.T


def base_positions(run: Any, model: Any = None) -> np.ndarray | None:
    """The world position of ``feet[0]`` at every sample of a hybrid run, ``(n, 2)``, m.

    From the signal ``anchor`` (the world position of the anchor of the domain each
    sample is in, ``simulate(..., hybrid=...)``) minus the anchor's position relative
    to ``feet[0]`` (the model's ``points(q)``): a foot that rolls from the heel onto
    the toe keeps its toe where it was. This is the ``base`` that
    :func:`~gaitopt.viz.animation.frames` and :func:`world_points` use by default for
    such a run.

    Parameters
    ----------
    run : SimResult
    model : BipedModel, optional
        Built from the run's robot when omitted.

    Returns
    -------
    numpy.ndarray or None
        None for a run that records no anchors (no hybrid gait, or the point foot).
    """
    w = walk_of(run)
    if _run_domains(w) is None:
        return None
    m = _model(w, model)
    f = m.functions["points"]
    outs = dict(zip(f.name_out(), f.map(w.t.size)(w.q)))
    return _anchored_base(w, outs)


def hip_position(
    obj: Any, model: Any = None, frame: str = "world", layout: str = "overlay"
) -> Figure:
    """Hip position, horizontal and vertical (the paper's fig. 8).

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`.
    model : BipedModel, optional
        For every gait; by default each gait's own robot's.
    frame : {"world", "stance"}
        The world frame (the stance feet accumulating over the steps) or
        relative to the current stance foot.
    layout : {"overlay", "side"}
        Several gaits: the two panels once, a colour per gait, or a column per
        gait (rows: ``x`` and ``y``, each row's axes shared).
    """
    if frame not in ("world", "stance"):
        raise ValueError(f"frame: 'world' or 'stance', got {frame!r}")
    items = labelled(obj)

    def xy(label: str, w: Walk) -> np.ndarray:
        return world_points(w, _model(w, model, label), ["hip"], frame)["hip"]

    where = "world frame" if frame == "world" else "from stance foot"
    return _xy_panels(
        items, xy, ("x [m]", "y [m]"), ("hip_x", "hip_y"), f"Hip position ({where})", layout
    )


def _xy_panels(
    items: list[tuple[str, Walk]],
    xy: Callable[[str, Walk], np.ndarray],
    ylabels: tuple[str, str],
    gids: tuple[str, str],
    title: str,
    layout: str,
) -> Figure:
    """The horizontal and vertical components of ``xy(label, walk)`` (``(2, n)``)
    against time, side by side, with the impacts marked."""

    def panels(label: str, w: Walk) -> list[_Panel]:
        rows = xy(label, w)
        return [
            _Panel([_Curve(w.t, row, gid)], ylabel=ylabel)
            for row, ylabel, gid in zip(rows, ylabels, gids)
        ]

    return _draw(items, panels, layout, _Look(title, (4.5, 3), cols=2))


def hip_velocity(obj: Any, model: Any = None, layout: str = "overlay") -> Figure:
    """Hip velocity, horizontal and vertical (the paper's fig. 9).

    Parameters
    ----------
    obj : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`.
    model : BipedModel, optional
        For every gait; by default each gait's own robot's.
    layout : {"overlay", "side"}
        As :func:`hip_position`.
    """
    items = labelled(obj)

    def xy(label: str, w: Walk) -> np.ndarray:
        f = _model(w, model, label).functions["point_velocities"]
        V = f.map(w.t.size)(w.q, w.dq)
        return np.asarray(dict(zip(f.name_out(), V))["hip"]).reshape(2, -1)

    return _xy_panels(
        items, xy, ("$v_x$ [m/s]", "$v_y$ [m/s]"), ("hip_vx", "hip_vy"), "Hip velocity", layout
    )


# ------------------------------------------------------ figs. 10, 11, 12
def _actuated(walk: Walk, model: Any) -> np.ndarray:
    return np.asarray(model.B, float).T @ walk.q


def tracking(obj: Any, model: Any = None, layout: str = "overlay") -> Figure:
    """Desired and actual actuated angles (the paper's fig. 10): the actual ``B' q``
    and the desired ``B' q - y``, ``y`` being the tracking error at the true state.

    Parameters
    ----------
    obj : SimResult, or a list, tuple or dict of them
        See :func:`labelled`; runs with a controller tracking a reference.
    model : BipedModel, optional
        For every run; by default each run's own robot's.
    layout : {"overlay", "side"}
        Several runs: one panel per actuated joint with every run in it (a
        colour per run; actual solid, desired dashed), or a column of panels
        per run (rows: the joints, each row's axes shared).
    """
    items = labelled(obj)

    def panels(label: str, w: Walk) -> list[_Panel]:
        m = _model(w, model, label)
        y = tracking_error(w)
        if y is None:
            where = "obj" if len(items) == 1 else f"obj[{label!r}]"
            raise ValueError(
                f"{where}: the run records no tracking error (no controller or reference)"
            )
        actual = _actuated(w, m)
        desired = actual - y
        out = []
        for j, name in enumerate(_input_names(w, m.nu, m)):
            act = _Curve(w.t, actual[j], f"actual{j}", "actual", {"color": "C0", "lw": 1.2})
            des = _Curve(
                w.t, desired[j], f"desired{j}", "desired", {"color": "C3", "ls": "--", "lw": 1.0}
            )
            out.append(_Panel([act, des], ylabel="angle [rad]", title=name))
        return out

    look = _Look(
        "Tracking of the joint motion", (3.2, 2.4), legend={"fontsize": 7}, panels="actuated joints"
    )
    return _draw(items, panels, layout, look)


def _runs(runs: Any) -> list[tuple[str, Walk]]:
    """:func:`labelled` of ``runs`` (the name of the comparison functions' argument)."""
    return labelled(runs, "runs")


def _per_run(
    runs: Any,
    series: Callable[[str, Walk], tuple[np.ndarray, np.ndarray, list[str]]],
    symbol: str,
    ylabel: str,
    title: str,
    event_time: float | None,
    layout: str,
) -> Figure:
    """One panel per run, (A), (B), ... (``"side"``), or every run on one axes
    (``"overlay"``): ``series(label, walk) -> (t, rows, names)``, each row drawn
    with its name, gid ``symbol_j``; ``event_time`` marks the disturbance."""
    items = _runs(runs)
    if event_time is not None:
        event_time = number("event_time", event_time)

    def panels(label: str, w: Walk) -> list[_Panel]:
        t, rows, names = series(label, w)
        curves = [
            _Curve(t, rows[j], f"{symbol}{j}", names[j], {"lw": 0.8}) for j in range(rows.shape[0])
        ]
        return [_Panel(curves, ylabel=ylabel, impacts=False)]

    look = _Look(title, (7, 2.6), stack=True, letters=True, legend={"fontsize": 7, "ncol": 4})
    return _draw(items, panels, layout, look, event_time)


def torques(runs: Any, event_time: float | None = None, layout: str = "side") -> Figure:
    """Input torques of several runs, one panel per run (the paper's fig. 11: (A) with
    adaptive SMC, (B) without); ``event_time`` marks the disturbance.

    Parameters
    ----------
    runs : Gait or SimResult, or a list, tuple or dict of them
        See :func:`labelled`; a dict's keys title the panels.
    event_time : float, optional
        A vertical line there (s), e.g. the disturbance.
    layout : {"side", "overlay"}
        One panel per run, stacked, the axes shared; or every run on one
        axes (a colour per run, a line style per joint). The legend names the
        actuated joints (the model's ``input_names``).
    """

    def series(label: str, w: Walk) -> tuple[np.ndarray, np.ndarray, list[str]]:
        return w.t_u, w.u, _input_names(w, w.u.shape[0])

    return _per_run(runs, series, "u", "torque [N m]", "Input torques", event_time, layout)


def tracking_errors(runs: Any, event_time: float | None = None, layout: str = "side") -> Figure:
    """Tracking errors of several runs, one panel per run (the paper's fig. 12).

    Parameters
    ----------
    runs : SimResult, or a list, tuple or dict of them
        See :func:`labelled`; runs with a controller tracking a reference.
    event_time : float, optional
        A vertical line there (s), e.g. the disturbance.
    layout : {"side", "overlay"}
        As :func:`torques`. The legend names the outputs: the actuated joints
        whose angles they track.
    """

    def errors(label: str, w: Walk) -> tuple[np.ndarray, np.ndarray, list[str]]:
        y = tracking_error(w)
        if y is None:
            raise ValueError(f"runs[{label!r}]: the run records no tracking error")
        return w.t, y, _input_names(w, y.shape[0])

    return _per_run(runs, errors, "e", "error [rad]", "Tracking errors", event_time, layout)


# ----------------------------------------------------------- stability
def eigenvalues(obj: Any) -> Figure:
    """Poincaré eigenvalues (a LimitCycle, or an array) in the complex plane with the
    unit circle."""
    ev = np.asarray(getattr(obj, "eigenvalues", obj), complex).ravel()
    fig, ax = _subplots(figsize=(4, 4))
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), color="0.5", lw=0.8, gid="unit_circle")
    ax.plot(ev.real, ev.imag, "x", color="C3", ms=8, mew=2, gid="eigenvalues")
    ax.axhline(0, color="0.85", lw=0.5)
    ax.axvline(0, color="0.85", lw=0.5)
    r = max(1.1, float(np.abs(ev).max()) * 1.1 if ev.size else 1.1)
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    stable = bool(ev.size and np.abs(ev).max() < 1)
    ax.set_title(
        f"Poincaré eigenvalues ({'stable' if stable else 'unstable'}, "
        f"max |λ| = {np.abs(ev).max() if ev.size else float('nan'):.3f})",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ libraries
def _library_series(arr: np.ndarray, field: str) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """``field`` of the solved points against speed, per slope, from a library's
    summary ``arr`` (:meth:`GaitLibrary.summary` as an array)."""
    ok = arr["entry_status"] == "solved"
    arr = arr[ok]
    slopes = np.unique(arr["slope"]) if "slope" in (arr.dtype.names or ()) else np.array([np.nan])
    out = {}
    for s in slopes:
        sel = arr if np.isnan(s) else arr[arr["slope"] == s]
        order = np.argsort(sel["speed"])
        out[float(s)] = (sel["speed"][order], sel[field][order])
    return out


def library_metrics(lib: Any) -> Figure:
    """Cost of transport and peak torque against speed, one line per slope."""
    if "speed" not in lib.grid.axes:
        raise ValueError("lib: the library has no speed axis")
    arr = lib.summary(as_pandas=False)  # read once for both panels
    fig, axes = _subplots(1, 2, figsize=(9, 3.2))
    for field, ax, ylabel in (
        (("cost_of_transport"), axes[0], "cost of transport"),
        (("peak_torque"), axes[1], "peak torque [N m]"),
    ):
        for s, (v, y) in _library_series(arr, field).items():
            label = "" if np.isnan(s) else f"slope {s:g} rad"
            ax.plot(v, y, "o-", ms=3, label=label, gid=f"{field}@{s:g}")
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel(ylabel)
    if len(axes[0].lines) > 1:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"Gait library ({len(lib)} gaits)")
    fig.tight_layout()
    return fig


def library_stability(lib: Any) -> Figure:
    """The largest Poincaré eigenvalue modulus against speed (a library generated with
    ``stability=True``), one line per slope, with the stability limit 1."""
    if "speed" not in lib.grid.axes:
        raise ValueError("lib: the library has no speed axis")
    series = _library_series(lib.summary(as_pandas=False), "max_abs_eigenvalue")
    if all(np.all(np.isnan(y)) for _, y in series.values()):
        raise ValueError("lib: no stability stored; generate the library with stability=True")
    fig, ax = _subplots(figsize=(6, 3.2))
    for s, (v, y) in series.items():
        label = "" if np.isnan(s) else f"slope {s:g} rad"
        ax.plot(v, y, "o-", ms=3, label=label, gid=f"max_abs@{s:g}")
    ax.axhline(1.0, color="C3", ls="--", lw=0.8, gid="limit")
    ax.set_xlabel("speed [m/s]")
    ax.set_ylabel("max |λ|")
    ax.set_title(f"Stability under {lib.stability_controller or 'the stored controller'}")
    if len(ax.lines) > 2:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def survival_maps(
    grids: Mapping[str, np.ndarray],
    first: Sequence[float],
    second: Sequence[str],
    first_label: str = "",
    second_label: str = "",
    title: str = "",
) -> Figure:
    """Survival maps of a two-parameter sweep, one panel per controller.

    Parameters
    ----------
    grids : mapping
        Controller name to a ``(len(first), len(second))`` array: 1 where the
        run walked, 0 where it fell (NaN: not run).
    first, second : sequence
        The sweep's values (rows: ``first``, drawn upwards; columns:
        ``second``), as tick labels.
    first_label, second_label, title : str
    """
    from matplotlib.colors import ListedColormap

    names = list(grids)
    if not names:
        raise ValueError("grids: give at least one controller's map")
    shape = (len(first), len(second))
    for n in names:
        if np.shape(grids[n]) != shape:
            raise ValueError(f"grids[{n!r}]: shape {np.shape(grids[n])}, expected {shape}")
    fig, axes = _grid(len(names), width=3.0, height=2.6)
    cmap = ListedColormap(["#d62728", "#2ca02c"])
    for ax, n in zip(axes, names):
        g = np.asarray(grids[n], float)
        ax.imshow(g, origin="lower", cmap=cmap, vmin=0, vmax=1, aspect="auto", gid=f"map:{n}")
        ax.set_xticks(range(len(second)), [str(v) for v in second], fontsize=6, rotation=45)
        ax.set_yticks(range(len(first)), [f"{v:g}" for v in first], fontsize=6)
        walked = np.nanmean(g) if np.isfinite(g).any() else float("nan")
        ax.set_title(f"{n} ({walked:.0%} walked)", fontsize=8)
        ax.set_xlabel(second_label, fontsize=7)
        ax.set_ylabel(first_label, fontsize=7)
    fig.suptitle(f"{title} (green: walked, red: fell)", fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ transitions
def _sources(obj: Any) -> list[Any]:
    """The results in ``obj`` in the order of :func:`labelled` (validated there)."""
    if _is_result(obj):
        return [obj]
    if isinstance(obj, Mapping):
        return list(obj.values())
    return list(obj)


def _reports(report: Any, items: list[tuple[str, Walk]], keys: list[Any]) -> list[Any]:
    """One report (or None) per run: ``report`` for one run, else a list or dict of them
    matching ``run``."""
    n = len(items)
    if report is None:
        return [None] * n
    if isinstance(report, Mapping):
        if set(report) - set(keys):
            raise ValueError(
                f"report: keys {sorted(map(str, set(report) - set(keys)))} are not runs' "
                f"labels ({keys})"
            )
        return [report.get(k) for k in keys]
    if isinstance(report, (list, tuple)):
        if len(report) != n:
            raise ValueError(f"report: {len(report)} reports for {n} runs; give one per run")
        return list(report)
    if n != 1:
        raise ValueError(
            f"report: one report for {n} runs; give a list or dict of one report per run"
        )
    return [report]


def _draw_target(ax: Any, rep: Any, t_imp: np.ndarray, tol: float, colour: Any, k: Any) -> None:
    """A report's target speed per step (a step line) and its band of ``tol``."""
    rows = rep.rows
    if "target_speed" not in (rows.dtype.names or ()):
        raise ValueError("report: its schedule has no speed axis")
    n = min(len(rows), t_imp.size)
    if not n:
        return
    suffix = "" if k is None else f"@{k}"
    starts = np.asarray(rows["t_start"][:n], float)
    edges = np.r_[starts, t_imp[n - 1]]
    target = np.asarray(rows["target_speed"][:n], float)
    ax.stairs(target, edges, color=colour, ls="--", lw=1.0, label="target", gid=f"target{suffix}")
    ax.stairs(
        target * (1 + tol),
        edges,
        baseline=target * (1 - tol),
        fill=True,
        color="0.85",
        alpha=1.0 if k is None else 0.5,
        label=f"±{tol:.0%}",
        gid=f"band{suffix}",
    )


def speed_profile(
    run: Any, report: Any = None, tol: float = 0.05, layout: str = "overlay"
) -> Figure:
    """Speed per step (step length over duration, at each impact) against time.

    Parameters
    ----------
    run : SimResult, or a list, tuple or dict of them
        One walk or several (:func:`labelled`).
    report : TransitionReport, or a list or dict of them, optional
        Its :meth:`~gaitopt.library.LibraryReference.report`: adds the target
        speed per step (a step line) and its band of ``tol`` (gids
        ``"speed"``, ``"target"``, ``"band"``; impacts are markers on the
        speed line). For several runs, one report per run (a list in the
        runs' order, or a dict by the runs' keys), or None.
    tol : float
        The band's relative half-width, in (0, 1): ``target (1 +- tol)``.
    layout : {"overlay", "side"}
        Several runs: on one axes (a colour per run, the gids ``"speed@k"``,
        ``"target@k"``, ``"band@k"``), or a panel each, stacked, the axes
        shared.
    """
    layout = _check_layout(layout)
    tol = number("tol", tol, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    items = labelled(run, "run")
    sources = _sources(run)
    keys: list[Any] = list(run) if isinstance(run, Mapping) else [lb for lb, _ in items]
    where = (
        ["run"]
        if _is_result(run)
        else [f"run[{k!r}]" for k in run]
        if isinstance(run, Mapping)
        else [f"run[{i}]" for i in range(len(items))]
    )
    for src, at in zip(sources, where):
        if not _is_run(src):
            raise TypeError(f"{at}: expected a SimResult, got {type(src).__name__}")
    reps = _reports(report, items, keys)
    for src, at in zip(sources, where):
        if not np.size(src.events["t"]):
            raise ValueError(f"{at}: no impacts, so no step speeds")
    n = len(items)
    side = layout == "side" and n > 1
    if side:
        fig, grid = _subplots(n, 1, figsize=(7, 2.8 * n), squeeze=False, sharex=True, sharey=True)
        axes = list(grid[:, 0])
    else:
        fig, ax0 = _subplots(figsize=(7, 3.2))
        axes = [ax0] * n
    for k, ((label, _), src, rep, ax) in enumerate(zip(items, sources, reps, axes)):
        ev = src.events
        t_imp = np.asarray(ev["t"], float)
        speed = np.asarray(ev["speed"], float)
        colour = "C0" if n == 1 or side else f"C{k % 10}"
        tag = None if n == 1 or side else k
        if rep is not None:
            _draw_target(ax, rep, t_imp, tol, "0.3" if tag is None else colour, tag)
        ax.plot(
            t_imp,
            speed,
            "o-",
            ms=3,
            color=colour,
            label="speed (per step)" if tag is None else label,
            gid="speed" if tag is None else f"speed@{k}",
        )
        ax.set_ylabel("speed [m/s]")
        status = getattr(src, "status", "")
        what = f"{len(speed)} steps{', ' + status if status else ''}"
        if side:
            ax.set_title(f"({chr(65 + k)}) {label} ({what})", fontsize=9)
        elif n == 1:
            ax.set_title(f"Speed per step ({what})", fontsize=9)
        if side or k == 0:
            ax.legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time [s]")
    if n > 1:
        if side:
            fig.suptitle("Speed per step")
        else:
            axes[0].set_title("Speed per step", fontsize=9)
            axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------ contacts
def _samples(name: str, value: Any, shape: tuple[int, ...], nan: bool = False) -> np.ndarray:
    """``value`` as a float array of ``shape``, finite (NaN allowed where ``nan``)."""
    if not isinstance(value, (np.ndarray, list, tuple)):
        raise WrongType(f"{name}: expected an array of shape {shape}, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except ValueError:  # ragged
        raise ValueError(
            f"{name}: expected an array of shape {shape}, got a ragged sequence"
        ) from None
    if arr.dtype.kind not in "iuf":
        raise WrongType(f"{name}: expected an array of numbers, got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    arr = arr.astype(float)
    bad = np.isinf(arr) if nan else ~np.isfinite(arr)
    if bad.any():
        what = "infinite" if nan else "not finite (NaN or infinite)"
        raise ValueError(f"{name}: {int(bad.sum())} values are {what}")
    return arr


def _times(t: Any) -> np.ndarray:
    """``t`` checked: a 1-D array of finite, non-decreasing times (s), at least 2."""
    if not isinstance(t, (np.ndarray, list, tuple)):
        raise WrongType(f"t: expected a 1-D array of times (s), got {type(t).__name__}")
    arr = np.asarray(t) if not isinstance(t, np.ndarray) else t
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(f"t: expected a 1-D array of at least 2 times (s), got shape {arr.shape}")
    arr = _samples("t", arr, arr.shape)
    if np.any(np.diff(arr) < 0):
        raise ValueError("t: the times must be non-decreasing")
    return arr


def _switch_times(switches: Any, t: np.ndarray) -> np.ndarray:
    """``switches`` checked: times (s) within ``t``'s span; none for None."""
    if switches is None:
        return np.zeros(0)
    if not isinstance(switches, (np.ndarray, list, tuple)):
        raise WrongType(
            f"switches: expected a sequence of times (s) or None, got {type(switches).__name__}"
        )
    arr = np.asarray(switches)
    if arr.ndim != 1:
        raise ValueError(f"switches: expected a 1-D sequence of times (s), got shape {arr.shape}")
    arr = _samples("switches", arr, arr.shape)
    if arr.size and (arr.min() < t[0] or arr.max() > t[-1]):
        raise ValueError(
            f"switches: the domain switches must lie within t's span [{t[0]:g}, {t[-1]:g}] s"
        )
    return arr


def _mark_switches(ax: Any, switches: np.ndarray) -> None:
    for k, ts in enumerate(switches):
        ax.axvline(
            ts,
            color="0.5",
            lw=0.8,
            ls="--",
            gid="switch",
            label="domain switch" if k == 0 else None,
        )


def _contact_names(names: Any, m2: int) -> list[str]:
    """The contacts' names from ``names``: ``m2 / 2`` contact names, or the ``m2`` force
    names ``"<contact>.t"``, ``"<contact>.n"`` of a domain (``force_names``)."""
    if isinstance(names, str) or not isinstance(names, (list, tuple)):
        raise WrongType(
            f"names: expected a list or tuple of contact names (str), got {type(names).__name__}"
        )
    for i, v in enumerate(names):
        if not isinstance(v, str):
            raise WrongType(f"names[{i}]: expected a contact name (str), got {type(v).__name__}")
    if len(names) == m2 // 2:
        out = list(names)
    elif len(names) == m2 and all(
        a.endswith(".t") and b == a[:-2] + ".n" for a, b in zip(names[0::2], names[1::2])
    ):
        out = [a[:-2] for a in names[0::2]]
    else:
        raise ValueError(
            f"names: force has {m2} rows (tangential and normal per contact), so give "
            f"{m2 // 2} contact names or the {m2} force names '<contact>.t', '<contact>.n'; "
            f"got {len(names)} names"
        )
    if len(set(out)) != len(out):
        raise ValueError(f"names: the contact names repeat: {out}")
    return out


def contact_forces(
    t: Any,
    force: Any,
    names: Any,
    mu: float | None = None,
    switches: Any = None,
    links: Any = None,
) -> Figure:
    """The contacts' normal forces against time and, given ``mu``, their friction use.

    Parameters
    ----------
    t : array_like
        ``(n,)`` sample times, s (finite, non-decreasing: a run's impacts
        repeat their time).
    force : array_like
        ``(2 m, n)``: per contact its tangential and normal force in the
        ground frame, N, in ``names`` order (the layout of
        :attr:`ContactDomain.force_names <gaitopt.model.contact.ContactDomain.force_names>`).
        NaN where the contact carries no force (not in contact at that
        sample: the curve breaks there); infinities are refused.
    names : list or tuple of str
        The ``m`` contact names, or the ``2 m`` force names ``"<contact>.t"``,
        ``"<contact>.n"`` (a domain's ``force_names``).
    mu : float or array_like, optional
        The friction coefficient (> 0), one or ``(n,)`` per sample (NaN where
        none is checked, e.g. a domain without one): adds a panel of the
        friction use ``|f_t| / (mu f_n)`` of each contact (1: on the cone's
        edge; NaN where ``f_n <= 0``). A non-first contact on a link carries no tangential
        force by the domains' convention (the link's whole tangential force
        sits at its first contact), so its use is 0; give ``links`` for the
        use of each foot instead.
    switches : sequence of float, optional
        Times of the domain switches, s (within ``t``): dashed vertical lines.
    links : list or tuple of str, optional
        The link that carries each of the ``m`` contacts. The friction use is
        then that of each link, ``|sum f_t| / (mu sum f_n)`` over its contacts
        on the ground: the cone a foot on heel and toe must stay in.

    Returns
    -------
    Figure
        The normal forces (gids ``normal:<contact>``, legend: the contact
        names), the friction use (``friction:<contact>``, or
        ``friction:<link>`` with ``links``; the limit 1 ``friction_limit``),
        the switches (``switch``).
    """
    tt = _times(t)
    if not isinstance(force, (np.ndarray, list, tuple)):
        raise WrongType(f"force: expected a (2 m, n) array (N), got {type(force).__name__}")
    try:
        arr = np.asarray(force)
    except ValueError:  # ragged
        raise ValueError("force: expected a (2 m, n) array (N), got a ragged sequence") from None
    rows = arr.shape
    if len(rows) != 2 or rows[0] < 2 or rows[0] % 2:
        raise ValueError(
            f"force: expected a (2 m, {tt.size}) array (tangential and normal force per contact, "
            f"N), got shape {rows}"
        )
    f = _samples("force", arr, (rows[0], tt.size), nan=True)
    contacts = _contact_names(names, rows[0])
    mus: np.ndarray | None = None
    if isinstance(mu, (np.ndarray, list, tuple)):
        mus = _samples("mu", mu, (tt.size,), nan=True)
        if np.any(mus <= 0):
            raise ValueError("mu: the friction coefficients must be > 0 (NaN: none)")
    elif mu is not None:
        mus = np.full(tt.size, number("mu", mu, lo=0.0, lo_open=True))
    groups: dict[str, list[int]] = {c: [j] for j, c in enumerate(contacts)}
    if links is not None:
        if not isinstance(links, (list, tuple)) or not all(isinstance(x, str) for x in links):
            raise WrongType(f"links: expected a list of link names, got {show(links)}")
        if len(links) != len(contacts):
            raise ValueError(
                f"links: expected one link per contact ({len(contacts)}), got {len(links)}"
            )
        groups = {}
        for j, link in enumerate(links):
            groups.setdefault(link, []).append(j)
    sw = _switch_times(switches, tt)
    fig, axes = _subplots(
        2 if mus is not None else 1,
        1,
        figsize=(7, 5.6 if mus is not None else 3.2),
        squeeze=False,
        sharex=True,
    )
    ax = axes[0, 0]
    ax.axhline(0.0, color="0.8", lw=0.6)
    for j, c in enumerate(contacts):
        ax.plot(tt, f[2 * j + 1], color=f"C{j % 10}", lw=1.2, label=c, gid=f"normal:{c}")
    _mark_switches(ax, sw)
    ax.set_ylabel("normal force [N]")
    ax.set_title("Contact forces", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    if mus is not None:
        ax2 = axes[1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            for j, (label, members) in enumerate(groups.items()):
                # Contacts off the ground (NaN) carry nothing.
                ft = np.nansum([f[2 * i] for i in members], axis=0)
                fn = np.nansum([f[2 * i + 1] for i in members], axis=0)
                fn[np.all(np.isnan([f[2 * i + 1] for i in members]), axis=0)] = np.nan
                use = np.where(fn > 0, np.abs(ft) / (mus * fn), np.nan)
                ax2.plot(tt, use, color=f"C{j % 10}", lw=1.2, label=label, gid=f"friction:{label}")
        ax2.axhline(1.0, color="C3", ls="--", lw=0.8, gid="friction_limit", label="cone edge")
        _mark_switches(ax2, sw)
        ax2.set_ylabel("friction use $|f_t|/(\\mu f_n)$ [-]")
        given = np.unique(mus[np.isfinite(mus)])
        what = f"μ = {given[0]:g}" if given.size == 1 else "μ of each domain"
        ax2.set_title(f"Friction use ({what})", fontsize=9)
        ax2.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def centre_of_pressure(
    t: Any,
    cop: Any,
    lower: Any,
    upper: Any,
    contacts: Any = None,
    switches: Any = None,
) -> Figure:
    """A foot's centre of pressure along its sole against time, with the support shaded.

    Parameters
    ----------
    t : array_like
        ``(n,)`` sample times, s (finite, non-decreasing).
    cop : array_like
        ``(n,)`` the centre of pressure's distance along the ground from the
        link's first contact, m (:meth:`ContactDomain.cop
        <gaitopt.model.contact.ContactDomain>`'s ``cop``); NaN where the foot
        has no centre of pressure (fewer than two of its contacts on the
        ground: the curve breaks there).
    lower, upper : float or array_like
        The support interval ``[lower, upper]`` (m): one each, or ``(n,)``
        (NaN where ``cop`` is NaN); ``lower <= upper``.
    contacts : list or tuple of str, optional
        The names of the support's ends ``(first, last)``, e.g. ``("st_heel",
        "st_toe")``, for the labels.
    switches : sequence of float, optional
        Times of the domain switches, s (within ``t``): dashed vertical lines.

    Returns
    -------
    Figure
        The centre of pressure (gid ``cop``), the support (``support``, a
        filled band), samples outside the support marked (``outside``), the
        switches (``switch``).
    """
    tt = _times(t)
    n = tt.size
    c = _samples("cop", cop, (n,), nan=True)
    bounds = []
    for name, v in (("lower", lower), ("upper", upper)):
        if isinstance(v, (bool, np.bool_)):
            raise WrongType(f"{name}: expected a number or an ({n},) array (m), got bool")
        if isinstance(v, (int, float, np.integer, np.floating)):
            bounds.append(np.full(n, number(name, v)))
        else:
            bounds.append(_samples(name, v, (n,), nan=True))
    lo, hi = bounds
    on = np.isfinite(c)
    for name, b in (("lower", lo), ("upper", hi)):
        if np.any(on & np.isnan(b)):
            raise ValueError(f"{name}: NaN at samples where cop is given")
    with np.errstate(invalid="ignore"):
        if np.any(lo > hi):
            raise ValueError("lower, upper: lower must be <= upper at every sample")
    ends: tuple[str, str] | None = None
    if contacts is not None:
        if (
            not isinstance(contacts, (list, tuple))
            or len(contacts) != 2
            or not all(isinstance(x, str) for x in contacts)
        ):
            raise WrongType(
                f"contacts: expected the support's two end contacts' names (str, str), got "
                f"{show(contacts)}"
            )
        ends = (contacts[0], contacts[1])
    sw = _switch_times(switches, tt)
    fig, ax = _subplots(figsize=(7, 3.2))
    support = "support" if ends is None else f"support ({ends[0]} to {ends[1]})"
    ax.fill_between(tt, lo, hi, color="0.85", lw=0, label=support, gid="support")
    ax.plot(tt, c, color="C0", lw=1.4, label="centre of pressure", gid="cop")
    with np.errstate(invalid="ignore"):
        out = on & ((c < lo) | (c > hi))
    if out.any():
        ax.plot(tt[out], c[out], "x", color="C3", ms=5, label="outside the support", gid="outside")
    _mark_switches(ax, sw)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("CoP from " + (ends[0] if ends else "the first contact") + " [m]")
    ax.set_title("Centre of pressure along the sole", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


# ------------------------------------------------------- contacts of a run
@dataclass(frozen=True)
class RunContacts:
    """A hybrid run's contacts per sample, as the contact figures draw them
    (:func:`run_contacts`).

    Attributes
    ----------
    t : (n,) array
        Sample times, s.
    names : tuple of str
        The watched contact points (``run.domains.contacts``).
    links : tuple of str
        The link that carries each of them.
    force : (2 m, n) array
        Per contact its tangential and normal force in the ground frame, N
        (the signal ``contact_force``); NaN where the contact is not one of the
        sample's domain's.
    domain : (n,) int array
        Each sample's mode, an index into ``modes``.
    modes : tuple of tuple of str
        The contacts of each mode, the anchor first (``run.info["hybrid"]``).
    mode_names : tuple of str
        The modes' names.
    friction : (n,) array
        The friction coefficient of each sample's domain (NaN: none checked).
    switches : array
        The domain switch times, s (``run.domains.t[1:]``).
    """

    t: np.ndarray
    names: tuple[str, ...]
    links: tuple[str, ...]
    force: np.ndarray
    domain: np.ndarray
    modes: tuple[tuple[str, ...], ...]
    mode_names: tuple[str, ...]
    friction: np.ndarray
    switches: np.ndarray


def _not_hybrid(run: Any) -> ValueError:
    return ValueError(
        "run: records no contact forces; a run of a hybrid gait of several domains "
        "(simulate(..., hybrid=...)) does"
    )


def run_contacts(run: Any) -> RunContacts:
    """The contact forces, domains and friction coefficients of a hybrid run per sample.

    Parameters
    ----------
    run : SimResult
        A run of a hybrid gait of several domains (``simulate(..., hybrid=...)``):
        it has ``domains`` and the signals ``contact_force``, ``domain`` and
        ``anchor``.

    Raises
    ------
    TypeError
        If ``run`` is not a SimResult.
    ValueError
        If it records no contact forces (naming what does), or its records
        disagree in shape.
    """
    if not _is_run(run) or isinstance(run, Walk):
        raise TypeError(f"run: expected a SimResult, got {type(run).__name__}")
    d = getattr(run, "domains", None)
    if d is None or "contact_force" not in run.signals:
        raise _not_hybrid(run)
    w = walk_of(run)
    rec = _run_domains(w)
    if rec is None:
        raise _not_hybrid(run)
    dom, _ = rec
    names = tuple(d.contacts)
    n = w.t.size
    force = np.array(run.signals["contact_force"], float)
    if force.shape != (2 * len(names), n):
        raise ValueError(
            f"signals['contact_force']: expected shape ({2 * len(names)}, {n}) (t, n of each "
            f"of {list(names)}), got {force.shape}"
        )
    if w.robot is None:
        raise ValueError("run: does not carry its robot (info['robot_spec'])")
    known = w.robot.contact_points
    missing = [c for c in names if c not in known]
    if missing:
        raise ValueError(f"run.domains.contacts: not contacts of {w.robot.name}: {missing}")
    modes = _hybrid_modes(run.info)
    for m in np.unique(dom):
        off = [j for j, c in enumerate(names) if c not in modes[m]["contacts"]]
        k = dom == m
        for j in off:
            force[2 * j : 2 * j + 2, k] = np.nan
    fr = np.array([np.nan if m["friction"] is None else m["friction"] for m in modes])
    t = np.asarray(run.t, float)
    return RunContacts(
        t=t,
        names=names,
        links=tuple(known[c].link for c in names),
        force=force,
        domain=dom,
        modes=tuple(m["contacts"] for m in modes),
        mode_names=tuple(m["name"] for m in modes),
        friction=fr[dom] if fr.size else np.full(n, np.nan),
        switches=np.asarray(d.t, float)[1:],
    )


def run_contact_forces(run: Any, mu: float | None = None, per_link: bool = True) -> Figure:
    """:func:`contact_forces` of a hybrid run: each contact's normal force, the friction
    use, the domain switches marked.

    Parameters
    ----------
    run : SimResult
        A run of a hybrid gait of several domains (:func:`run_contacts`).
    mu : float, optional
        The friction coefficient of the friction-use panel; by default each
        domain's own (``Domain.friction``; no panel if no domain has one).
    per_link : bool
        The friction use of each foot, ``|sum f_t| / (mu sum f_n)`` over its
        contacts on the ground (the cone the simulation checks), rather than of
        each contact.

    Returns
    -------
    Figure
        As :func:`contact_forces`'s, of the contacts that touch the ground at
        some sample (the curves break where a contact is off the ground).
    """
    c = run_contacts(run)
    if mu is None and np.isfinite(c.friction).any():
        mus: Any = c.friction
    else:
        mus = mu
    # The contacts that touch the ground at some sample of the run.
    on = [j for j in range(len(c.names)) if np.isfinite(c.force[2 * j + 1]).any()]
    rows = [r for j in on for r in (2 * j, 2 * j + 1)]
    fig = contact_forces(
        c.t,
        c.force[rows],
        [c.names[j] for j in on],
        mu=mus,
        switches=c.switches,
        links=[c.links[j] for j in on] if per_link else None,
    )
    fig.axes[0].set_xlim(c.t[0], c.t[-1])
    return fig


def run_cop(run: Any, model: Any = None, link: str | None = None) -> dict[str, Any]:
    """A foot's centre of pressure along its sole at every sample of a hybrid run.

    In every domain with two or more contacts on ``link`` (a flat foot), the
    domain's ``cop`` (:class:`~gaitopt.model.contact.ContactDomain`) of the
    sample's angles and contact forces; NaN in the others.

    Parameters
    ----------
    run : SimResult
        A run of a hybrid gait of several domains (:func:`run_contacts`).
    model : BipedModel, optional
        Built from the run's robot when omitted.
    link : str, optional
        The foot's link (default: the stance foot's, ``feet[0]``'s link).

    Returns
    -------
    dict
        ``t`` (s), ``cop``, ``lower``, ``upper`` (``(n,)``, m: the distance along
        the ground from the foot's first contact in the domain, and the
        support), ``contacts`` (the support's ends, ``(first, last)``, of the
        first such domain) and ``switches`` (s).

    Raises
    ------
    ValueError
        If the run has no domain with two or more contacts on ``link``.
    """
    c = run_contacts(run)
    w = walk_of(run)
    m = _model(w, model)
    robot = m.robot
    if link is None:
        link = robot.feet[0].link
    links = {lk.name for lk in robot.links}
    if not isinstance(link, str) or link not in links:
        raise ValueError(f"link: expected one of {sorted(links)}, got {show(link)}")
    known = robot.contact_points
    n = c.t.size
    cop, lower, upper = (np.full(n, np.nan) for _ in range(3))
    ends: tuple[str, str] | None = None
    where = {name: j for j, name in enumerate(c.names)}
    for i in np.unique(c.domain):
        contacts = c.modes[i]
        on = [x for x in contacts if known[x].link == link]
        if len(on) < 2:
            continue
        missing = [x for x in contacts if x not in where]
        if missing:
            raise ValueError(f"run.domains.contacts: the mode {contacts} has unwatched {missing}")
        dom = m.domain(contacts)
        k = np.flatnonzero(c.domain == i)
        rows = [r for x in contacts for r in (2 * where[x], 2 * where[x] + 1)]
        out = dom.functions["cop"].map(k.size)(w.q[:, k], c.force[rows][:, k])
        j = dom.cop_links.index(link)
        for arr, v in zip((cop, lower, upper), out):
            arr[k] = np.asarray(v, float).reshape(len(dom.cop_links), -1)[j]
        if ends is None:
            ends = (on[0], on[-1])
    if ends is None:
        raise ValueError(
            f"run: no domain of the run has two or more contacts on {link} (a flat foot); "
            f"its domains: {', '.join(dict.fromkeys(c.mode_names[i] for i in c.domain))}"
        )
    return {
        "t": c.t,
        "cop": cop,
        "lower": lower,
        "upper": upper,
        "contacts": ends,
        "switches": c.switches,
    }


def run_centre_of_pressure(run: Any, model: Any = None, link: str | None = None) -> Figure:
    """:func:`centre_of_pressure` of a hybrid run: the foot's centre of pressure in every
    domain where it is flat (:func:`run_cop`), NaN elsewhere, the switches marked.

    Parameters
    ----------
    run : SimResult
        A run of a hybrid gait of several domains.
    model : BipedModel, optional
        Built from the run's robot when omitted.
    link : str, optional
        The foot's link (default: the stance foot's).
    """
    r = run_cop(run, model, link)
    fig = centre_of_pressure(
        r["t"], r["cop"], r["lower"], r["upper"], contacts=r["contacts"], switches=r["switches"]
    )
    fig.axes[0].set_xlim(r["t"][0], r["t"][-1])  # the whole run, the flat foot's part drawn
    return fig
