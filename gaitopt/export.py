"""Export of saved results as CSV, MATLAB ``.mat``, NumPy ``.npz`` or JSON.

>>> from gaitopt.export import export                       # doctest: +SKIP
>>> export("gait.h5", "mat")                                # gait.mat
>>> export("run.h5", "csv", "out/run.csv", overwrite=True)  # run.csv, run.events.csv, ...
>>> export("lib", "npz")                                    # lib.npz: the summary and the gaits

Every export holds *tables*: time-major, one row per sample, one named
column per quantity (``format = "gaitopt.export"``, version 1; version 2 for a
gait of a cycle of domains, whose tables add what is said of it below):

``trajectory`` (a gait) / ``samples`` (a simulation)
    ``t`` (s), then ``q_<link>`` (absolute angle of each link, rad, in the
    robot's link order), ``dq_<link>`` (rad/s), for a gait ``ddq_<link>``
    (rad/s^2), then ``u_<joint>`` (torque of each actuated joint, N m); a
    simulation adds ``energy`` (J), the controller states ``z_1`` ... and
    its recorded signals (see :func:`signal_columns`).
``controls`` (a gait)
    ``t`` and ``u_<joint>``: the torques as stored, at their own times
    ``t_u``. A gait's torques live on the transcription's control points: for
    the trapezoidal and Hermite-Simpson schemes these are the state points,
    and the ``u_<joint>`` columns of ``trajectory`` are the stored torques;
    for Radau collocation (no control at ``t = 0``) they are the
    transcription's interpolant :meth:`~gaitopt.optim.gait.Gait.input` at
    each ``t`` (what the time-based reference applies; at an interval's
    start it is extrapolated from that interval's controls). The metadata's
    ``torques_on_t`` says which (``"stored"`` or ``"interpolated"``).
``events``
    One row per impact: ``t``, ``duration`` (s), ``step_length`` (m),
    ``speed`` (m/s), ``energy_lost`` (J), ``impulse_x``, ``impulse_y`` (the
    ground's impulse on the impacting foot, world frame, N s), the states
    just before (``q_minus_<link>``, ``dq_minus_<link>``) and after
    (``q_plus_<link>``, ``dq_plus_<link>``, relabelled) the impact, and for a
    simulation the controller states after it (``z_plus_<i>``). A gait has
    one impact, at ``t = duration``. A gait of a cycle of domains: its
    trajectory and controls tables have a ``domain`` column (each row's
    domain; a junction's time appears twice), its one event is the cycle's
    last reset, with ``impulse_t``, ``impulse_n`` (the total impulse on the
    contacts struck, ground frame, N s; 0 for a release) instead of
    ``impulse_x``, ``impulse_y``; the metadata has ``hybrid`` and
    ``domains`` (name, contacts, start, duration, intervals).
``summary`` (a library)
    :meth:`GaitLibrary.summary <gaitopt.library.GaitLibrary.summary>`: one
    row per stored point (its key, the grid values, ``entry_status``,
    ``status``, ``success``, ``cost``, ``iterations``, ``elapsed``, the main
    metrics, ``stable`` and ``max_abs_eigenvalue``).

The metadata (:func:`metadata`) holds the format and its version, the kind
of result, the robot's name and description, the problem, the status and
message, the cost and metrics, the gaitopt version, and per table its
columns and their units. The layout of each file format is in the
documentation (docs/howto/export.md) and :func:`export`.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._util.atomic import atomic_path, check_writable, write_text
from ._util.text import valid_unicode as _text
from ._util.validate import WrongType, boolean, show
from ._version import __version__
from .optim.gait import METRIC_UNITS

if TYPE_CHECKING:
    import pandas as pd

    from .library.query import GaitLibrary
    from .model.robot import RobotSpec
    from .optim.gait import Gait
    from .sim.simulation import SimResult

__all__ = [
    "EXPORT_FORMAT",
    "EXPORT_VERSION",
    "FORMATS",
    "Table",
    "export",
    "export_version",
    "matlab_name",
    "metadata",
    "outputs",
    "signal_columns",
    "tables",
    "to_dataframe",
]

#: The file formats :func:`export` writes.
FORMATS = ("csv", "mat", "npz", "json")
#: The ``format`` field of every export.
EXPORT_FORMAT = "gaitopt.export"
#: The newest version of the export layout (docs/schemas.md, "Export formats"): 2 adds
#: a gait of a cycle of domains (its ``domain`` text column after ``t``, its events'
#: ``impulse_t``, ``impulse_n``); what version 1 holds (point-foot gaits, simulations,
#: libraries) is still written as version 1, unchanged (:func:`export_version`).
EXPORT_VERSION = 2
#: MATLAB's longest name (``namelengthmax``).
MATLAB_NAME_LENGTH = 63

_SUFFIX = {"csv": ".csv", "mat": ".mat", "npz": ".npz", "json": ".json"}
_PANDAS_HINT = 'pandas is needed for to_dataframe(): pip install "gaitopt[pandas]"'

#: Units of the simulation signals gaitopt records (others: "" in the metadata).
SIGNAL_UNITS = {
    "tau_d": "N m",
    "tau_f": "N m",
    "u_command": "N m",
    "y_true": "rad",
    "delta": "rad/s^2",
    "normal_force": "N",
    "tangential_force": "N",
    "swing_height_start": "m",
    "swing_height": "m",
    "swing_height_rate": "m/s",
    "swing_distance": "m",
    "hip_height": "m",
    "signal_y": "rad",
    "signal_dy": "rad/s",
}
#: Signals with one value per sample (one column, named as the signal).
_SCALAR_SIGNALS = (
    "normal_force",
    "tangential_force",
    "swing_height_start",
    "swing_height",
    "swing_height_rate",
    "swing_distance",
    "hip_height",
)
#: Units of a library summary's columns (the grid axes' units are added).
_SUMMARY_UNITS = {"cost": "", "elapsed": "s", "max_abs_eigenvalue": "", **METRIC_UNITS}


@dataclass(frozen=True, eq=False)
class Table:
    """A time-major table: named columns of equal length, each with its unit.

    Attributes
    ----------
    name : str
        ``trajectory``, ``controls``, ``samples``, ``events`` or ``summary``.
    columns : tuple of str
        Column names (``t``, ``q_<link>``, ...).
    units : tuple of str
        Each column's unit (``""``: none, or not known).
    values : tuple of numpy.ndarray
        Each column's values, 1-D (floats; the summary also has strings,
        booleans and integers).
    description : str
        What a row is.
    """

    name: str
    columns: tuple[str, ...]
    units: tuple[str, ...]
    values: tuple[np.ndarray, ...]
    description: str = ""

    @property
    def n_rows(self) -> int:
        return int(self.values[0].size) if self.values else 0

    def column(self, name: str) -> np.ndarray:
        """The values of one column."""
        return self.values[self.columns.index(name)]

    def numeric(self) -> bool:
        """Whether every column holds real numbers."""
        return all(v.dtype.kind == "f" for v in self.values)

    def matrix(self) -> np.ndarray:
        """The numeric columns side by side, ``(n_rows, n_numeric)`` floats (booleans as
        0/1)."""
        cols = [v.astype(float) for v in self.values if v.dtype.kind in "fiub"]
        return np.column_stack(cols) if cols else np.zeros((self.n_rows, 0))

    def numeric_columns(self) -> tuple[str, ...]:
        """The names of the columns of :meth:`matrix`."""
        return tuple(c for c, v in zip(self.columns, self.values) if v.dtype.kind in "fiub")

    def info(self) -> dict[str, Any]:
        """The table's entry of the metadata: description, columns and units."""
        return {
            "description": self.description,
            "rows": self.n_rows,
            "columns": list(self.columns),
            "units": dict(zip(self.columns, self.units)),
        }


#: Names no column may have (an npz export's ``<table>/columns`` and ``<table>/units``).
_RESERVED = ("columns", "units")


class _Builder:
    """Columns collected in order (each 1-D and of one length)."""

    def __init__(self, name: str, description: str) -> None:
        self.name, self.description = name, description
        self.cols: list[tuple[str, str, np.ndarray]] = []

    def add(self, name: str, unit: str, values: Any) -> None:
        v = np.asarray(values)
        if self.cols and v.shape != self.cols[0][2].shape:
            raise ValueError(
                f"{self.name}: column {name} has shape {v.shape}, the table {self.cols[0][2].shape}"
            )
        if any(c[0] == name for c in self.cols):
            raise ValueError(f"{self.name}: two columns named {name!r}")
        if name in _RESERVED:
            raise ValueError(
                f"{self.name}: a column named {name!r} (reserved: the names of the "
                f"{', '.join(_RESERVED)} arrays of an npz export)"
            )
        self.cols.append((name, unit, v.ravel()))

    def rows(self, prefix: str, unit: str, names: list[str], block: np.ndarray) -> None:
        for name, row in zip(names, np.atleast_2d(np.asarray(block, float)), strict=True):
            self.add(f"{prefix}{name}", unit, row)

    def table(self) -> Table:
        return Table(
            self.name,
            tuple(c[0] for c in self.cols),
            tuple(c[1] for c in self.cols),
            tuple(c[2] for c in self.cols),
            self.description,
        )


# ------------------------------------------------------------------ names
def _names(robot: RobotSpec | None, nq: int, nu: int) -> tuple[list[str], list[str]]:
    """The link names (``q`` order) and the actuated joint names (``u`` order);
    numbered ``1 ...`` where the result carries no robot or does not fit it."""
    if robot is not None:
        links = [lk.name for lk in robot.links]
        joints = list(robot.actuated_joints)
        if len(links) == nq and len(joints) == nu:
            return links, joints
    return [str(i + 1) for i in range(nq)], [str(i + 1) for i in range(nu)]


def signal_columns(name: str, rows: int, links: list[str], joints: list[str]) -> list[str]:
    """The column names of a simulation signal with ``rows`` rows.

    A signal with one value per sample (``normal_force``, ``swing_height``,
    ..., a 1-D signal, or a one-row signal of a robot with several actuated
    joints) is one column named as the signal; a signal with one row per
    actuated joint (``tau_d``, ``y_true``, ``delta``,
    ``signal_y``, ...) is named ``<signal>_<joint>``; ``2 nq`` rows
    (``x_meas``) ``<signal>_q_<link>`` and ``<signal>_dq_<link>``; ``nq``
    rows ``<signal>_<link>``; any other ``<signal>_1`` ... ``<signal>_<rows>``.
    """
    if rows == 1 and (name in _SCALAR_SIGNALS or len(joints) != 1):
        return [name]
    if rows == len(joints):
        return [f"{name}_{j}" for j in joints]
    if rows == 2 * len(links):
        return [f"{name}_q_{lk}" for lk in links] + [f"{name}_dq_{lk}" for lk in links]
    if rows == len(links):
        return [f"{name}_{lk}" for lk in links]
    return [f"{name}_{i + 1}" for i in range(rows)]


def _signal_units(name: str, columns: list[str], links: list[str]) -> list[str]:
    if name == "x_meas" and len(columns) == 2 * len(links):
        return ["rad"] * len(links) + ["rad/s"] * len(links)
    return [SIGNAL_UNITS.get(name, "")] * len(columns)


def _state_columns(b: _Builder, tag: str, links: list[str], x: np.ndarray) -> None:
    nq = len(links)
    b.rows(f"q{tag}_", "rad", links, x[:nq])
    b.rows(f"dq{tag}_", "rad/s", links, x[nq:])


# ----------------------------------------------------------------- tables
def _gait_tables(gait: Gait) -> dict[str, Table]:
    links, joints = _names(gait.robot, gait.nq, gait.u.shape[0])
    same = np.array_equal(gait.t_u, gait.t)
    tr = _Builder("trajectory", "the gait's state points, one row per point")
    tr.add("t", "s", gait.t)
    if gait.domains:  # a cycle of domains: each row's domain (a junction's time twice)
        tr.add("domain", "", gait.domain_names("points"))
    tr.rows("q_", "rad", links, gait.q)
    tr.rows("dq_", "rad/s", links, gait.dq)
    tr.rows("ddq_", "rad/s^2", links, gait.ddq)
    tr.rows("u_", "N m", joints, gait.u if same else gait.input(gait.t))
    ct = _Builder("controls", "the stored torques at their own times t_u, one row per point")
    ct.add("t", "s", gait.t_u)
    if gait.domains:
        ct.add("domain", "", gait.domain_names("controls"))
    ct.rows("u_", "N m", joints, gait.u)
    m = gait.metrics
    ev = _Builder("events", "the impact at the end of the step")
    ev.add("t", "s", [gait.duration])
    ev.add("duration", "s", [gait.duration])
    ev.add("step_length", "m", [m.get("step_length", math.nan)])
    ev.add("speed", "m/s", [m.get("speed", math.nan)])
    ev.add("energy_lost", "J", [m.get("impact_energy_loss", math.nan)])
    if gait.domains:  # the cycle's last reset: the total impulse on the contacts struck
        imp = np.asarray(gait.impulse, float).reshape(-1, 2) if gait.impulse.size else None
        ev.add("impulse_t", "N s", [imp[:, 0].sum() if imp is not None else 0.0])
        ev.add("impulse_n", "N s", [imp[:, 1].sum() if imp is not None else 0.0])
    else:
        ev.add("impulse_x", "N s", gait.impulse[:1])
        ev.add("impulse_y", "N s", gait.impulse[1:2])
    _state_columns(ev, "_minus", links, gait.x_minus[:, None])
    _state_columns(ev, "_plus", links, gait.x_plus[:, None])
    return {"trajectory": tr.table(), "controls": ct.table(), "events": ev.table()}


def _sim_robot(sim: SimResult) -> RobotSpec | None:
    from .model.robot import RobotSpec

    spec = sim.info.get("robot_spec")
    if isinstance(spec, RobotSpec):
        return spec
    if isinstance(spec, Mapping):
        try:
            return RobotSpec.from_dict(spec)
        except (ValueError, TypeError, KeyError):
            return None
    return None


def _sim_tables(sim: SimResult) -> dict[str, Table]:
    nq = sim.x.shape[0] // 2
    links, joints = _names(_sim_robot(sim), nq, sim.u.shape[0])
    n = sim.t.size
    sa = _Builder("samples", "the run's samples, one row per sample (two rows at an impact time)")
    sa.add("t", "s", sim.t)
    _state_columns(sa, "", links, sim.x)
    sa.rows("u_", "N m", joints, sim.u)
    if np.size(sim.energy) == n:
        sa.add("energy", "J", sim.energy)
    if sim.z.shape[1] == n:
        sa.rows("z_", "", [str(i + 1) for i in range(sim.z.shape[0])], sim.z)
    for name, value in sim.signals.items():
        v = np.asarray(value, float)
        if v.shape[-1:] != (n,) or v.ndim > 2 or n == 0:
            continue  # not an array over the samples
        block = v.reshape(-1, n)
        cols = [name] if v.ndim == 1 else signal_columns(name, block.shape[0], links, joints)
        for col, unit, row in zip(cols, _signal_units(name, cols, links), block, strict=True):
            sa.add(col, unit, row)
    e = sim.events
    ev = _Builder("events", "one row per impact")
    ev.add("t", "s", e.t)
    ev.add("duration", "s", e.duration)
    ev.add("step_length", "m", e.step_length)
    ev.add("speed", "m/s", e.speed)
    ev.add("energy_lost", "J", e.energy_lost)
    imp = np.asarray(e.impulse, float).reshape(2, -1)
    ev.add("impulse_x", "N s", imp[0])
    ev.add("impulse_y", "N s", imp[1])
    _state_columns(ev, "_minus", links, np.asarray(e.x_minus, float).reshape(2 * nq, -1))
    _state_columns(ev, "_plus", links, np.asarray(e.x_plus, float).reshape(2 * nq, -1))
    z_plus = np.asarray(e.z_plus, float)
    if z_plus.ndim != 2:  # (nz, n); a run without impacts may hold none
        z_plus = z_plus.reshape(-1, e.n) if e.n else np.zeros((0, 0))
    ev.rows("z_plus_", "", [str(i + 1) for i in range(z_plus.shape[0])], z_plus)
    return {"samples": sa.table(), "events": ev.table()}


def _library_tables(lib: GaitLibrary) -> dict[str, Table]:
    from .library.grid import AXES

    arr = lib.summary(as_pandas=False)
    units = {**_SUMMARY_UNITS, **{k: v[2] for k, v in AXES.items()}}
    b = _Builder("summary", "one row per stored grid point (GaitLibrary.summary)")
    for name in arr.dtype.names or ():
        b.add(name, units.get(name, ""), np.asarray(arr[name]))
    return {"summary": b.table()}


#: The classes of what can be exported, by kind: (module, class).
_CLASSES = {
    "gait": (f"{__package__}.optim.gait", "Gait"),
    "simulation": (f"{__package__}.sim.simulation", "SimResult"),
    "library": (f"{__package__}.library.query", "GaitLibrary"),
}


def export_version(obj: Gait | SimResult | GaitLibrary) -> int:
    """The layout version of an export of ``obj``: :data:`EXPORT_VERSION` (2) for a gait
    of a cycle of domains (``gait.domains``, whose tables version 1 did not have), 1
    for everything else (point-foot gaits, simulations, libraries: version 1's
    layout, unchanged)."""
    if _kind(obj) != "gait":
        return 1
    return EXPORT_VERSION if len(getattr(obj, "domains", ())) else 1


def _kind(obj: Any) -> str:
    # An object of a class whose module is not loaded is not of that class: a gait's
    # export does not import the simulator (and SciPy's integrators).
    for kind, (module, name) in _CLASSES.items():
        mod = sys.modules.get(module)
        if mod is not None and isinstance(obj, getattr(mod, name)):
            return kind
    raise WrongType(
        f"source: expected a file path, a Gait, a SimResult or a GaitLibrary, got {show(obj)}"
    )


def tables(obj: Gait | SimResult | GaitLibrary) -> dict[str, Table]:
    """The tables of a result (see the module docstring): a gait's ``trajectory``,
    ``controls`` and ``events``, a simulation's ``samples`` and ``events``, a library's
    ``summary``."""
    kind = _kind(obj)
    if kind == "gait":
        return _gait_tables(obj)  # type: ignore[arg-type]
    if kind == "simulation":
        return _sim_tables(obj)  # type: ignore[arg-type]
    return _library_tables(obj)  # type: ignore[arg-type]


# --------------------------------------------------------------- metadata
def _plain(obj: Any) -> Any:
    """JSON data: NaN and infinities as None, arrays as lists, tuples as lists, strings
    valid Unicode (:func:`gaitopt._util.text.valid_unicode`)."""
    if isinstance(obj, str):
        return _text(obj)
    if isinstance(obj, Mapping):
        return {_text(str(k)): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, complex):
        return [_plain(obj.real), _plain(obj.imag)]
    return obj


def _stability(report: Any) -> dict[str, Any] | None:
    if report is None:
        return None
    ev = np.asarray(report.eigenvalues).ravel()
    return {
        "status": report.status,
        "message": report.message,
        "stable": bool(report.stable),
        "controller": report.controller,
        "method": report.method,
        "radius": report.radius,
        "max_abs_eigenvalue": report.max_abs,
        "delta2": report.delta2,
        "zeta_star": report.zeta_star,
        "zeta_gait": report.zeta_gait,
        "period": report.period,
        "time": report.time,
        "eigenvalues_real": ev.real,
        "eigenvalues_imag": ev.imag,
    }


def _robot_meta(robot: RobotSpec | None, name: str = "") -> dict[str, Any]:
    return {
        "name": robot.name if robot is not None else name,
        "description": robot.to_dict() if robot is not None else None,
    }


def _gait_meta(gait: Gait) -> dict[str, Any]:
    _, joints = _names(gait.robot, gait.nq, gait.u.shape[0])
    hzd = None
    if gait.bezier is not None:
        hzd = {
            "phase": gait.phase,
            "phase_range": list(gait.phase_range or ()),
            "joints": joints,
            "bezier": np.asarray(gait.bezier, float),
        }
    return {
        "robot": _robot_meta(gait.robot),
        "model_hash": gait.model_hash,
        "status": gait.status,
        "success": bool(gait.success),
        "message": gait.message,
        "cost": gait.cost,
        "iterations": gait.iterations,
        "constraint_violation": gait.constraint_violation,
        "duration": gait.duration,
        "scheme": gait.scheme,
        "degree": gait.degree,
        "intervals": gait.intervals,
        "torques_on_t": "stored" if np.array_equal(gait.t_u, gait.t) else "interpolated",
        "spec": gait.spec.to_dict(),
        "metrics": dict(gait.metrics),
        "metric_units": {k: METRIC_UNITS[k] for k in gait.metrics if k in METRIC_UNITS},
        "timing": dict(gait.timing),
        "hzd": hzd,
        "stability": _stability(gait.stability),
        **_cycle_meta(gait),
    }


def _cycle_meta(gait: Gait) -> dict[str, Any]:
    """A cycle gait's ``hybrid`` (its plain data) and ``domains`` (name, contacts, start,
    duration, intervals each); nothing for the point-foot gait (its metadata as before)."""
    if not gait.domains or gait.hybrid is None:
        return {}
    return {
        "hybrid": gait.hybrid.to_dict(),
        "domains": [
            {
                "name": d.name,
                "contacts": list(d.contacts),
                "start": d.start,
                "duration": d.duration,
                "intervals": d.intervals,
            }
            for d in gait.domains
        ],
    }


def _sim_meta(sim: SimResult) -> dict[str, Any]:
    from .sim.metrics import tracking_error

    ev = sim.events
    metrics: dict[str, Any] = {
        "steps": sim.n_steps,
        "duration": float(sim.t[-1]) if sim.t.size else 0.0,
        "mean_step_length": float(np.mean(ev.step_length)) if ev.n else math.nan,
        "mean_step_duration": float(np.mean(ev.duration)) if ev.n else math.nan,
        "mean_speed": float(np.mean(ev.speed)) if ev.n else math.nan,
        "mean_energy_lost": float(np.mean(ev.energy_lost)) if ev.n else math.nan,
        "peak_torque": float(np.abs(sim.u).max()) if sim.u.size else math.nan,
    }
    y = tracking_error(sim)
    metrics["rms_tracking_error"] = (
        float(np.sqrt(np.mean(y**2))) if y is not None and y.size else math.nan
    )
    info = {k: v for k, v in sim.info.items() if k != "robot_spec"}
    return {
        "robot": _robot_meta(_sim_robot(sim), str(sim.info.get("robot", ""))),
        "model_hash": str(sim.info.get("model_hash", "")),
        "status": sim.status,
        "success": bool(sim.success),
        "message": sim.message,
        "metrics": metrics,
        "metric_units": {
            "steps": "",
            "duration": "s",
            "mean_step_length": "m",
            "mean_step_duration": "s",
            "mean_speed": "m/s",
            "mean_energy_lost": "J",
            "peak_torque": "N m",
            "rms_tracking_error": "rad",
        },
        "info": info,
    }


def _library_meta(lib: GaitLibrary) -> dict[str, Any]:
    return {
        "robot": _robot_meta(lib.robot),
        "model_hash": lib.model_hash,
        "spec": lib.base_spec.to_dict(),
        "grid": lib.grid.to_dict(),
        "library_version": lib.version,
        "created": lib.created,
        "stability_controller": lib.stability_controller,
        "points": len(lib.entries),
        "solved": len(lib),
    }


def metadata(obj: Gait | SimResult | GaitLibrary, source: str = "") -> dict[str, Any]:
    """The metadata of an export of ``obj`` (plain data; NaN and infinities are kept
    as floats here, and written as ``null`` in JSON)."""
    kind = _kind(obj)
    head = {
        "format": EXPORT_FORMAT,
        "version": export_version(obj),
        "kind": kind,
        "gaitopt_version": __version__,
        "source": source,
    }
    if kind == "gait":
        body = _gait_meta(obj)  # type: ignore[arg-type]
    elif kind == "simulation":
        body = _sim_meta(obj)  # type: ignore[arg-type]
    else:
        body = _library_meta(obj)  # type: ignore[arg-type]
    body["tables"] = {name: t.info() for name, t in tables(obj).items()}
    return {**head, **body}


# ----------------------------------------------------------- MATLAB names
_REPLACE = {"-": "m", ".": "p", "+": "", "=": "_", ",": "__"}


def matlab_name(name: str, taken: set[str] | None = None) -> str:
    """A valid MATLAB field name for ``name`` (and not in ``taken``, which it joins).

    Letters, digits and underscores are kept; ``-`` becomes ``m``, ``.`` ``p``,
    ``=`` ``_``, ``,`` ``__``, ``+`` is dropped and anything else becomes ``_``
    (``speed=0.3,slope=-0.02`` -> ``speed_0p3__slope_m0p02``); a name that does
    not start with a letter gets an ``x`` in front; at most 63 characters; a
    name already taken gets ``_2``, ``_3``, ...
    """
    out = "".join(
        c if (c.isascii() and (c.isalnum() or c == "_")) else _REPLACE.get(c, "_") for c in name
    )
    if not out or not out[0].isascii() or not out[0].isalpha():
        out = "x" + out
    out = out[:MATLAB_NAME_LENGTH]
    if taken is not None:
        base, i = out, 2
        while out in taken:
            tag = f"_{i}"
            out = base[: MATLAB_NAME_LENGTH - len(tag)] + tag
            i += 1
        taken.add(out)
    return out


_MAT_TABLE_FIELDS = ("data", "columns", "data_columns", "fields", "units", "description")


def _mat_table(t: Table) -> dict[str, Any]:
    taken = set(_MAT_TABLE_FIELDS)
    fields = [matlab_name(c, taken) for c in t.columns]
    out: dict[str, Any] = {}
    for f, v in zip(fields, t.values):
        out[f] = _mat_cells(v) if v.dtype.kind in "US" else v.reshape(-1, 1)
    out["data"] = t.matrix()
    out["columns"] = _mat_cells(t.columns)
    out["data_columns"] = _mat_cells(t.numeric_columns())
    out["fields"] = _mat_cells(fields)
    out["units"] = _mat_cells(t.units)
    out["description"] = _text(t.description)
    return out


def _mat_cells(items: Any) -> np.ndarray:
    """A cell array (a column) of strings."""
    cells = np.empty((len(items), 1), dtype=object)
    for i, s in enumerate(items):
        cells[i, 0] = _text(str(s))
    return cells


def _mat_value(v: Any) -> Any:
    """Plain data as savemat takes it: dicts as structs (valid names), lists of strings
    as cells, None as an empty matrix."""
    if isinstance(v, Mapping):
        taken: set[str] = set()
        return {matlab_name(str(k), taken): _mat_value(x) for k, x in v.items()}
    if v is None:
        return np.zeros((0, 0))
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, str) for x in v):
            return _mat_cells(v)
        if all(isinstance(x, (bool, int, float, np.number, np.bool_)) for x in v):
            return np.asarray(v, float).reshape(1, -1)
        cells = np.empty((len(v), 1), dtype=object)
        for i, x in enumerate(v):
            cells[i, 0] = _mat_value(x)
        return cells
    if isinstance(v, np.ndarray):
        return v.astype(float) if v.dtype.kind in "fiub" else _mat_cells(v.ravel())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, str):
        return _text(v)
    return v


def _mat_meta(meta: dict[str, Any]) -> dict[str, Any]:
    out = _mat_value({k: v for k, v in meta.items() if k != "tables"})
    out["json"] = json.dumps(_plain(meta), allow_nan=False)
    return out


def _mat_doc(obj: Any, meta: dict[str, Any], tabs: dict[str, Table]) -> dict[str, Any]:
    doc: dict[str, Any] = {name: _mat_table(t) for name, t in tabs.items()}
    doc["meta"] = _mat_meta(meta)
    return doc


# ------------------------------------------------------------------ files
def outputs(out: str | os.PathLike[str], fmt: str, kind: str) -> list[Path]:
    """The files an export of a ``kind`` result to ``out`` writes, ``out`` first.

    A CSV export writes its first table to ``out`` and each other table beside it
    as ``<stem>.<table>.csv``, and the metadata (with the units) as
    ``<stem>.meta.json``, ``<stem>`` being ``out`` without its ``.csv``: a gait
    ``x.csv`` (trajectory), ``x.controls.csv``, ``x.events.csv``, ``x.meta.json``; a
    simulation ``x.csv`` (samples), ``x.events.csv``, ``x.meta.json``; a library
    ``x.csv`` (summary) and ``x.meta.json``. The other formats write one file.
    """
    out = Path(out)
    if fmt != "csv":
        return [out]
    stem = out.name[: -len(".csv")] if out.name.lower().endswith(".csv") else out.name
    others = {"gait": ["controls", "events"], "simulation": ["events"], "library": []}[kind]
    return [
        out,
        *(out.with_name(f"{stem}.{t}.csv") for t in others),
        out.with_name(f"{stem}.meta.json"),
    ]


def _write_csv(path: Path, t: Table) -> None:
    cols = [[_text(x) for x in v.tolist()] if v.dtype.kind == "U" else v.tolist() for v in t.values]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(t.columns)
        w.writerows(zip(*cols))


def _json_table(t: Table) -> dict[str, Any]:
    return {**t.info(), "data": {c: _plain(v) for c, v in zip(t.columns, t.values)}}


def _npz_put(arrays: dict[str, np.ndarray], prefix: str, t: Table) -> None:
    arrays[f"{prefix}{t.name}/columns"] = np.array(t.columns, dtype=str)
    arrays[f"{prefix}{t.name}/units"] = np.array(t.units, dtype=str)
    for c, v in zip(t.columns, t.values):
        arrays[f"{prefix}{t.name}/{c}"] = v


def _gaits(lib: GaitLibrary, summary: Table) -> list[tuple[str, Gait]]:
    """The solved gaits of a library, in the order of its ``summary`` table (the
    library's index is read once per export)."""
    pairs = zip(summary.column("key"), summary.column("entry_status"))
    return [(str(k), lib.gait(str(k))) for k, s in pairs if s == "solved"]


def _write(obj: Any, kind: str, fmt: str, paths: list[Path], source: str) -> None:
    meta = metadata(obj, source)
    tabs = tables(obj)
    out = paths[0]
    if fmt == "csv":
        names = list(tabs)
        files = {names[0]: paths[0], **dict(zip(names[1:], paths[1:-1]))}
        for name, p in files.items():
            meta["tables"][name]["file"] = p.name
        meta["csv"] = {
            "files": {name: p.name for name, p in files.items()},
            "floats": "shortest repr (exact round trip); NaN and infinities as nan, inf, -inf",
        }
        # Every file is written to its temporary first; only when all are complete are
        # they renamed (the main file last): an error or Ctrl-C replaces none of them.
        with contextlib.ExitStack() as stack:
            tmps = [stack.enter_context(atomic_path(p)) for p in paths]
            for name, tmp in zip(names, tmps):
                _write_csv(tmp, tabs[name])
            text = json.dumps(_plain(meta), indent=1, allow_nan=False) + "\n"
            tmps[-1].write_bytes(text.encode("utf-8"))
        return
    gaits = _gaits(obj, tabs["summary"]) if kind == "library" else []
    if fmt == "json":
        doc: dict[str, Any] = {
            "format": EXPORT_FORMAT,
            "version": meta["version"],
            "kind": kind,
            "meta": _plain(meta),
            "tables": {n: _json_table(t) for n, t in tabs.items()},
        }
        if kind == "library":
            doc["gaits"] = {
                k: {
                    "meta": _plain(metadata(g)),
                    "tables": {n: _json_table(t) for n, t in tables(g).items()},
                }
                for k, g in gaits
            }
        write_text(out, json.dumps(doc, allow_nan=False, separators=(",", ":")) + "\n")
    elif fmt == "npz":
        arrays: dict[str, np.ndarray] = {
            "format": np.array(EXPORT_FORMAT),
            "version": np.array(meta["version"]),
            "kind": np.array(kind),
            "meta_json": np.array(json.dumps(_plain(meta), allow_nan=False)),
        }
        for t in tabs.values():
            _npz_put(arrays, "", t)
        taken: set[str] = set()
        names = []
        for k, g in gaits:
            name = matlab_name(k, taken)
            names.append(name)
            arrays[f"gaits/{name}/meta_json"] = np.array(
                json.dumps(_plain(metadata(g)), allow_nan=False)
            )
            for t in tables(g).values():
                _npz_put(arrays, f"gaits/{name}/", t)
        if kind == "library":
            arrays["gaits/keys"] = np.array([k for k, _ in gaits], dtype=str)
            arrays["gaits/names"] = np.array(names, dtype=str)
        with atomic_path(out) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    else:
        from scipy.io import savemat

        doc = _mat_doc(obj, meta, tabs)
        if kind == "library":
            taken = set()
            structs = {}
            for k, g in gaits:
                gt = tables(g)
                structs[matlab_name(k, taken)] = _mat_doc(g, metadata(g), gt)
            doc["gaits"] = structs
            doc["gait_keys"] = _mat_cells([k for k, _ in gaits])
            doc["gait_fields"] = _mat_cells(list(structs))
        with atomic_path(out) as tmp, open(tmp, "wb") as fh:
            savemat(fh, doc, do_compression=True, oned_as="column", long_field_names=True)


def _default_out(path: Path, fmt: str) -> Path:
    suffix = _SUFFIX[fmt]
    if path.is_dir():
        return path.with_name(path.name + suffix)
    return path.with_suffix(suffix)


def export(
    source: str | os.PathLike[str] | Gait | SimResult | GaitLibrary,
    fmt: str,
    out: str | os.PathLike[str] | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Export a saved gait, simulation or library (or such an object) as ``fmt``.

    Parameters
    ----------
    source : path-like, Gait, SimResult or GaitLibrary
        A file (or library folder) gaitopt wrote, read with
        :func:`gaitopt.files.load` (a tuning file is refused), or the object.
    fmt : {"csv", "mat", "npz", "json"}
        The format (:data:`FORMATS`).
    out : path-like, optional
        The file to write. Default: the source path with the format's suffix
        (``gait.h5`` -> ``gait.mat``, a library folder ``lib`` -> ``lib.mat``);
        an object source needs it. A CSV export also writes the files beside
        it that :func:`outputs` lists.
    overwrite : bool
        Replace existing files (refused otherwise).

    Returns
    -------
    pathlib.Path
        ``out`` (for CSV, the main table's file).

    Layout (version :func:`export_version`: 1, or 2 for a gait of a cycle of
    domains; the tables are in the module docstring):

    * ``csv``: one file per table, a header row of column names then one row
      per sample (floats as Python writes them: the shortest text that reads
      back to the same number); units and metadata in ``<stem>.meta.json``.
    * ``mat`` (:func:`scipy.io.savemat`, compressed, MATLAB 5 format): one
      struct per table with each column as a field (a column vector; names
      made valid by :func:`matlab_name`), ``data`` (the numeric columns as a
      matrix), ``columns`` and ``data_columns`` (cell arrays of the column
      names), ``fields`` (the field of each column) and ``units``; a struct
      ``meta`` with the metadata and ``meta.json`` (all of it as JSON text); a
      library adds ``gaits`` (a struct per solved point, named
      :func:`matlab_name` of its key), ``gait_keys`` and ``gait_fields``.
    * ``npz`` (:func:`numpy.savez_compressed`, no pickled objects): arrays
      ``<table>/<column>``, ``<table>/columns``, ``<table>/units``,
      ``meta_json``, ``format``, ``version``, ``kind``; a library adds
      ``gaits/<name>/...`` and ``gaits/keys``, ``gaits/names``.
    * ``json``: ``{"format", "version", "kind", "meta", "tables": {name:
      {"columns", "units", "data": {column: [values]}}}}``, a library also
      ``"gaits": {key: {"meta", "tables"}}``; NaN and infinities are written
      as ``null``.

    Raises
    ------
    ValueError
        An unknown format (naming the formats), a tuning file, a damaged or
        foreign file (naming it), an existing output without ``overwrite``
        (naming the file), an output that is the source itself or inside the
        source library folder, a wrong type
        (:class:`~gaitopt._util.validate.WrongType`).
    FileNotFoundError
        No file at the source path.
    OSError
        An output that cannot be written (naming it).
    """
    if not isinstance(fmt, str):
        raise WrongType(f"fmt: must be one of {', '.join(FORMATS)} (a string), got {show(fmt)}")
    if fmt not in FORMATS:
        raise ValueError(f"fmt: must be one of {', '.join(FORMATS)}, got {fmt!r}")
    overwrite = boolean("overwrite", overwrite)
    if out is not None and not isinstance(out, (str, os.PathLike)):
        raise WrongType(f"out: must be a path (str or os.PathLike) or None, got {show(out)}")
    if out is not None and not str(out).strip():
        raise ValueError("out: must name a file, got an empty path")
    src_text = ""
    if isinstance(source, (str, os.PathLike)) and not isinstance(source, bool):
        from .files import kind as file_kind
        from .files import read

        if not str(source).strip():
            raise ValueError("source: must name a file, got an empty path")
        src_path = Path(source)
        kind = file_kind(src_path)  # once: files.load would find it again
        if kind == "tuning":
            raise ValueError(
                f"{src_path}: a tuning file; export writes gaits, simulations and libraries "
                "(files of kind gait, simulation or library)"
            )
        obj = read(src_path, kind)
        src_text = str(src_path)
        target = Path(out) if out is not None else _default_out(src_path, fmt)
    else:
        kind, obj = _kind(source), source
        if out is None:
            raise ValueError(f"out: needed to export a {type(source).__name__} object")
        target = Path(out)
    paths = outputs(target, fmt, kind)
    src_real = Path(src_text).resolve() if src_text else None
    for p in paths:
        check_writable(p)
        if src_real is not None and p.resolve() == src_real:
            raise ValueError(f"{p}: is the source itself; give another out")
        if src_real is not None and src_real.is_dir() and src_real in p.resolve().parents:
            raise ValueError(
                f"{p}: is inside the library folder {src_text}; give an out outside it"
            )
        if p.exists() and not overwrite:
            raise ValueError(f"{p}: exists; give --overwrite (overwrite=True) to replace it")
    try:
        try:
            _write(obj, kind, fmt, paths, src_text)
        except RecursionError:  # metadata (a run's info) nested deeper than Python recurses
            raise ValueError("metadata: nested too deeply to export") from None
    except ValueError as exc:  # a result that does not make tables (a crafted file)
        if src_text and not str(exc).startswith(src_text):
            raise ValueError(f"{src_text}: {exc}") from None
        raise
    return target


# ---------------------------------------------------------------- pandas
def to_dataframe(obj: Gait | SimResult, table: str | None = None) -> pd.DataFrame:
    """A table of a gait or a simulation as a pandas DataFrame indexed by time ``t``.

    ``table``: ``"trajectory"`` (a gait's default), ``"controls"``, ``"events"``, or
    ``"samples"`` (a simulation's default). The units are in ``df.attrs["units"]``.

    Raises
    ------
    ImportError
        pandas is not installed (``pip install "gaitopt[pandas]"``).
    """
    try:
        import pandas as pd
    except ImportError:
        raise ImportError(_PANDAS_HINT) from None
    kind = _kind(obj)
    if kind == "library":
        raise WrongType(
            "obj: a library's table is GaitLibrary.summary(); expected a Gait or SimResult"
        )
    tabs = tables(obj)
    name = table if table is not None else next(iter(tabs))
    if name not in tabs:
        raise ValueError(f"table: must be one of {', '.join(tabs)}, got {show(name)}")
    t = tabs[name]
    df = pd.DataFrame(dict(zip(t.columns, t.values)), columns=list(t.columns)).set_index("t")
    df.attrs["units"] = dict(zip(t.columns, t.units))
    return df
