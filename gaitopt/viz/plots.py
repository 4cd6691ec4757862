"""Figures like the paper's (figs. 4-12), Poincaré eigenvalues, and library plots.

Every function takes gaitopt results -- a :class:`~gaitopt.optim.gait.Gait` (one
step), a :class:`~gaitopt.sim.simulation.SimResult` (a walk), a
:class:`~gaitopt.library.GaitLibrary` or a
:class:`~gaitopt.sim.poincare.LimitCycle` -- and returns a matplotlib Figure
(nothing is shown or saved; ``fig.savefig(...)`` does that). Impact markers
are vertical lines with the gid ``"impact"`` at the impact times.

===========================  ====================================================
:func:`joint_angles`         absolute link angles over time, impacts marked
                             (fig. 4)
:func:`phase_portraits`      ``q_i`` against ``dq_i``: the limit cycles, with
                             the impacts' velocity jumps as straight lines
                             (fig. 5)
:func:`energy`               total, kinetic and potential energy (fig. 6)
:func:`stride_length`        step length per step (fig. 7)
:func:`hip_position`         hip position in the world frame, along and above
                             the ground (fig. 8)
:func:`hip_velocity`         hip velocity (fig. 9)
:func:`tracking`             desired and actual actuated angles (fig. 10)
:func:`torques`              input torques of several runs side by side, e.g.
                             with and without adaptive SMC (fig. 11)
:func:`tracking_errors`      tracking errors of several runs (fig. 12)
:func:`eigenvalues`          Poincaré eigenvalues in the unit circle
:func:`library_metrics`      cost of transport and peak torque against speed,
                             one line per slope
:func:`library_stability`    the largest Poincaré eigenvalue modulus against
                             speed
:func:`survival_maps`        robustness maps: which runs of a two-parameter
                             sweep walked, one panel per controller
:func:`speed_profile`        speed per step against time, with the target of a
                             gait transition (:class:`~gaitopt.library.LibraryReference`)
===========================  ====================================================

The world frame: the first stance foot is the origin; at each impact the new
stance foot is where the swing foot touched down, so positions accumulate
over steps (the paper's "inertial frame"); ``frame="stance"`` gives
positions relative to the current stance foot (its "body frame").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..model.biped import build_model
from ..model.robot import RobotSpec
from ..optim.gait import Gait
from ..sim.metrics import step_index, tracking_error

__all__ = [
    "eigenvalues",
    "energy",
    "hip_position",
    "hip_velocity",
    "joint_angles",
    "library_metrics",
    "library_stability",
    "phase_portraits",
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

    @property
    def nq(self) -> int:
        return self.q.shape[0]


def walk_of(obj: Any) -> Walk:
    """A :class:`Walk` from a Gait or a SimResult."""
    if isinstance(obj, Walk):
        return obj
    if isinstance(obj, Gait):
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
            label=f"gait {obj.robot.name}",
        )
    if hasattr(obj, "events") and hasattr(obj, "x"):
        robot = obj.info.get("robot") if isinstance(obj.info.get("robot"), RobotSpec) else None
        if robot is None and "robot_spec" in obj.info:
            robot = RobotSpec.from_dict(obj.info["robot_spec"])
        ev = obj.events
        nx = obj.x.shape[0]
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
            label=str(obj.info.get("controller", "run")),
        )
    raise TypeError(f"expected a Gait or a SimResult, got {type(obj).__name__}")


def _model(walk: Walk, model: Any) -> Any:
    if model is not None:
        return model
    if walk.robot is None:
        raise ValueError("model: this result does not carry its robot; pass model=")
    return build_model(walk.robot)


def _mark_impacts(ax: Any, walk: Walk) -> None:
    for k, te in enumerate(walk.impacts):
        ax.axvline(
            te, color="0.6", lw=0.8, ls=":", gid="impact", label="impact" if k == 0 else None
        )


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
    if walk.robot is not None:
        return [lk.name for lk in walk.robot.links]
    return [f"q{i + 1}" for i in range(walk.nq)]


# ------------------------------------------------------------ figs. 4, 5
def joint_angles(obj: Any) -> Figure:
    """Absolute link angles against time with the impacts marked (the paper's fig. 4)."""
    w = walk_of(obj)
    fig, ax = _subplots(figsize=(7, 3.6))
    for i, name in enumerate(_names(w)):
        ax.plot(w.t, w.q[i], label=f"$q_{i + 1}$ {name}", gid=f"q{i}")
    _mark_impacts(ax, w)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("absolute angle [rad]")
    ax.set_title("Joint angles (legs relabelled at each impact)")
    ax.legend(fontsize=7, ncol=2, loc="best")
    fig.tight_layout()
    return fig


def phase_portraits(obj: Any) -> Figure:
    """``q_i`` against ``dq_i`` for every coordinate (the paper's fig. 5); each impact's
    velocity jump is the straight line from the pre- to the post-impact state."""
    w = walk_of(obj)
    names = _names(w)
    fig, axes = _grid(w.nq)
    for i, ax in enumerate(axes[: w.nq]):
        ax.plot(w.q[i], w.dq[i], lw=0.9, gid=f"orbit{i}")
        for k in range(w.x_minus.shape[1]):
            ax.plot(
                [w.x_minus[i, k], w.x_plus[i, k]],
                [w.x_minus[w.nq + i, k], w.x_plus[w.nq + i, k]],
                color="C3",
                lw=0.8,
                gid="impact",
            )
        ax.set_xlabel(f"$q_{i + 1}$ [rad]")
        ax.set_ylabel(f"$\\dot q_{i + 1}$ [rad/s]")
        ax.set_title(names[i], fontsize=9)
    fig.suptitle("Phase portraits (red: impacts)")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------- fig. 6
def energy(obj: Any, model: Any = None) -> Figure:
    """Total, kinetic and potential energy (the paper's fig. 6); the potential energy is
    measured from the current stance foot, so it jumps at impacts on slopes."""
    w = walk_of(obj)
    m = _model(w, model)
    E = m.functions["energy"].map(w.t.size)(w.q, w.dq)
    kin, pot, tot = (np.asarray(v).ravel() for v in E)
    fig, ax = _subplots(figsize=(7, 3.2))
    ax.plot(w.t, tot, label="total", gid="total")
    ax.plot(w.t, kin, label="kinetic", gid="kinetic")
    ax.plot(w.t, pot, label="potential", gid="potential")
    _mark_impacts(ax, w)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    ax.set_title("Energy")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------- fig. 7
def stride_length(obj: Any) -> Figure:
    """Step length at each impact (the paper's fig. 7)."""
    w = walk_of(obj)
    fig, ax = _subplots(figsize=(6, 3))
    steps = np.arange(1, w.step_lengths.size + 1)
    ax.plot(steps, w.step_lengths, "o-", gid="stride")
    ax.set_xlabel("step")
    ax.set_ylabel("step length [m]")
    ax.set_title("Stride length")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------- figs. 8, 9
def world_points(
    walk: Walk, model: Any, names: Sequence[str], frame: str = "world"
) -> dict[str, np.ndarray]:
    """Positions ``(2, n)`` of the named points at every sample, in the world frame
    (stance feet accumulating over steps) or relative to the stance foot."""
    if frame not in ("world", "stance"):
        raise ValueError(f"frame: 'world' or 'stance', got {frame!r}")
    P = model.functions["points"].map(walk.t.size)(walk.q)
    outs = dict(zip(model.functions["points"].name_out(), P))
    pos = {n: np.asarray(outs[n]).reshape(2, -1) for n in names}
    if frame == "stance":
        return pos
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


def hip_position(obj: Any, model: Any = None, frame: str = "world") -> Figure:
    """Hip position, horizontal and vertical (the paper's fig. 8)."""
    w = walk_of(obj)
    m = _model(w, model)
    hip = world_points(w, m, ["hip"], frame)["hip"]
    where = "world frame" if frame == "world" else "from stance foot"
    return _xy_panels(w, hip, ("x [m]", "y [m]"), ("hip_x", "hip_y"), f"Hip position ({where})")


def _xy_panels(
    w: Walk, xy: np.ndarray, ylabels: tuple[str, str], gids: tuple[str, str], title: str
) -> Figure:
    """The horizontal and vertical components of ``xy`` (``(2, n)``) against time, side by
    side, with the impacts marked."""
    fig, axes = _subplots(1, 2, figsize=(9, 3))
    for ax, row, ylabel, gid in zip(axes, xy, ylabels, gids):
        ax.plot(w.t, row, gid=gid)
        ax.set_ylabel(ylabel)
        _mark_impacts(ax, w)
        ax.set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def hip_velocity(obj: Any, model: Any = None) -> Figure:
    """Hip velocity, horizontal and vertical (the paper's fig. 9)."""
    w = walk_of(obj)
    m = _model(w, model)
    f = m.functions["point_velocities"]
    V = f.map(w.t.size)(w.q, w.dq)
    v = np.asarray(dict(zip(f.name_out(), V))["hip"]).reshape(2, -1)
    return _xy_panels(w, v, ("$v_x$ [m/s]", "$v_y$ [m/s]"), ("hip_vx", "hip_vy"), "Hip velocity")


# ------------------------------------------------------ figs. 10, 11, 12
def _actuated(walk: Walk, model: Any) -> np.ndarray:
    return np.asarray(model.B, float).T @ walk.q


def tracking(obj: Any, model: Any = None) -> Figure:
    """Desired and actual actuated angles (the paper's fig. 10): the actual ``B' q``
    and the desired ``B' q - y``, ``y`` being the tracking error at the true state."""
    w = walk_of(obj)
    m = _model(w, model)
    y = tracking_error(w)
    if y is None:
        raise ValueError("obj: the run records no tracking error (no controller or reference)")
    actual = _actuated(w, m)
    desired = actual - y
    fig, axes = _grid(m.nu)
    for j, ax in enumerate(axes[: m.nu]):
        ax.plot(w.t, actual[j], color="C0", lw=1.2, label="actual", gid=f"actual{j}")
        ax.plot(w.t, desired[j], color="C3", ls="--", lw=1.0, label="desired", gid=f"desired{j}")
        _mark_impacts(ax, w)
        ax.set_title(
            m.joint_names[j] if hasattr(m, "joint_names") else f"joint {j + 1}", fontsize=9
        )
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [rad]")
    axes[0].legend(fontsize=7)
    fig.suptitle("Tracking of the joint motion")
    fig.tight_layout()
    return fig


def _runs(runs: Mapping[str, Any] | Sequence[Any]) -> list[tuple[str, Walk]]:
    if isinstance(runs, Mapping):
        return [(str(k), walk_of(v)) for k, v in runs.items()]
    return [(walk_of(v).label, walk_of(v)) for v in runs]


def _per_run(
    runs: Mapping[str, Any] | Sequence[Any],
    series: Callable[[str, Walk], tuple[np.ndarray, np.ndarray]],
    symbol: str,
    ylabel: str,
    title: str,
    event_time: float | None,
) -> Figure:
    """One panel per run, (A), (B), ...: ``series(label, walk) -> (t, rows)``, each
    row drawn as ``symbol_j``; ``event_time`` marks the disturbance."""
    items = _runs(runs)
    fig, axes = _subplots(len(items), 1, figsize=(7, 2.6 * len(items)), squeeze=False, sharex=True)
    for k, ((label, w), ax) in enumerate(zip(items, axes[:, 0])):
        t, rows = series(label, w)
        for j in range(rows.shape[0]):
            ax.plot(t, rows[j], lw=0.8, label=f"${symbol}_{j + 1}$", gid=f"{symbol}{j}")
        if event_time is not None:
            ax.axvline(event_time, color="k", lw=0.8, gid="event")
        ax.set_title(f"({chr(65 + k)}) {label}", fontsize=9)
        ax.set_ylabel(ylabel)
    axes[0, 0].legend(fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def torques(runs: Mapping[str, Any] | Sequence[Any], event_time: float | None = None) -> Figure:
    """Input torques of several runs, one panel per run (the paper's fig. 11: (A) with
    adaptive SMC, (B) without); ``event_time`` marks the disturbance."""
    return _per_run(
        runs, lambda _, w: (w.t_u, w.u), "u", "torque [N m]", "Input torques", event_time
    )


def tracking_errors(
    runs: Mapping[str, Any] | Sequence[Any], event_time: float | None = None
) -> Figure:
    """Tracking errors of several runs, one panel per run (the paper's fig. 12)."""

    def errors(label: str, w: Walk) -> tuple[np.ndarray, np.ndarray]:
        y = tracking_error(w)
        if y is None:
            raise ValueError(f"{label}: the run records no tracking error")
        return w.t, y

    return _per_run(runs, errors, "e", "error [rad]", "Tracking errors", event_time)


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
def _library_series(lib: Any, field: str) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    arr = lib.summary(as_pandas=False)
    ok = arr["entry_status"] == "solved"
    arr = arr[ok]
    slopes = np.unique(arr["slope"]) if "slope" in arr.dtype.names else np.array([np.nan])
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
    fig, axes = _subplots(1, 2, figsize=(9, 3.2))
    for field, ax, ylabel in (
        (("cost_of_transport"), axes[0], "cost of transport"),
        (("peak_torque"), axes[1], "peak torque [N m]"),
    ):
        for s, (v, y) in _library_series(lib, field).items():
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
    series = _library_series(lib, "max_abs_eigenvalue")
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
def speed_profile(run: Any, report: Any = None, tol: float = 0.05) -> Figure:
    """Speed per step (step length over duration, at each impact) against time.

    Parameters
    ----------
    run : SimResult
        A walk.
    report : TransitionReport, optional
        Its :meth:`~gaitopt.library.LibraryReference.report`: adds the target
        speed per step (a step line) and its band of ``tol`` (gids
        ``"speed"``, ``"target"``, ``"band"``; impacts are markers on the
        speed line).
    tol : float
        The band's relative width.
    """
    if not (hasattr(run, "events") and hasattr(run, "x")):
        raise TypeError(f"run: expected a SimResult, got {type(run).__name__}")
    ev = run.events
    if not np.size(ev["t"]):
        raise ValueError("run: no impacts, so no step speeds")
    t_imp = np.asarray(ev["t"], float)
    speed = np.asarray(ev["speed"], float)
    fig, ax = _subplots(figsize=(7, 3.2))
    if report is not None:
        rows = report.rows
        if "target_speed" not in (rows.dtype.names or ()):
            raise ValueError("report: its schedule has no speed axis")
        n = min(len(rows), t_imp.size)
        starts = np.asarray(rows["t_start"][:n], float)
        edges = np.r_[starts, t_imp[n - 1]] if n else np.zeros(0)
        target = np.asarray(rows["target_speed"][:n], float)
        if n:
            ax.stairs(target, edges, color="0.3", ls="--", lw=1.0, label="target", gid="target")
            ax.stairs(
                target * (1 + tol),
                edges,
                baseline=target * (1 - tol),
                fill=True,
                color="0.85",
                label=f"±{tol:.0%}",
                gid="band",
            )
    ax.plot(t_imp, speed, "o-", ms=3, color="C0", label="speed (per step)", gid="speed")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s]")
    ax.legend(fontsize=7, loc="best")
    status = getattr(run, "status", "")
    ax.set_title(
        f"Speed per step ({len(speed)} steps{', ' + status if status else ''})", fontsize=9
    )
    fig.tight_layout()
    return fig
