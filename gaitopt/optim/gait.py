"""The result of a gait optimisation, with interpolants and HDF5 storage.

HDF5 schema (``format = "gaitopt.gait"``, ``version = 1``), readable with plain
h5py:

=========================  ===================================================
``/`` attributes           ``format``, ``version``, ``gaitopt_version``,
                           ``model_hash``, ``status``, ``success``,
                           ``message``, ``cost``, ``iterations``, ``scheme``,
                           ``degree``, ``intervals``, ``duration`` (s),
                           ``constraint_violation``, ``phase`` (HZD or ""),
                           ``spec_json`` (the GaitSpec), ``robot_json`` (the
                           RobotSpec)
``/trajectory/t``          times of the state points, s, ``(n_points,)``
``/trajectory/q,dq,ddq``   angles (rad), rates, accelerations, ``(nq, n_points)``
``/trajectory/t_u``        times of the control points, ``(n_controls,)``
``/trajectory/u``          joint torques, N m, ``(nu, n_controls)``
``/impact/x_minus``        state just before impact ``(2 nq,)``
``/impact/x_plus``         state just after impact and relabelling ``(2 nq,)``
``/impact/impulse``        ground impulse on the impacting foot, N s ``(2,)``
``/hzd/bezier``            (HZD) Bezier coefficients ``(nu, M + 1)``
``/hzd/phase_range``       (HZD) phase at the start and end of the step ``(2,)``
``/metrics`` attributes    see :attr:`Gait.metrics`
``/timing`` attributes     ``setup``, ``solve``, ``evaluation``, ``total`` (s)
``/solver/w,lam_x,lam_g``  the NLP's primal and dual solution (warm starts);
                           attribute ``structure`` (hash of the NLP structure)
``/stability``             (optional) the stability report of the gait:
                           :mod:`gaitopt.optim.stability`
``/`` attribute            (a cycle of domains) ``hybrid_json``: the
``hybrid_json``            :class:`~gaitopt.hybrid.HybridGait` (its plain
                           data; the same as ``spec_json``'s ``hybrid``)
``/domains``               (a cycle of domains) one group per domain, named
                           ``0``, ``1``, ... in the cycle's order, with
                           attributes ``name``, ``contacts_json`` (a JSON
                           list of names), ``start``, ``duration`` (s),
                           ``intervals``, and datasets ``t_u``
                           ``(n_controls,)`` (cycle time, s, increasing: the
                           domain's part of ``/trajectory/t_u``) and ``force``
                           ``(2 n_contacts, n_controls)`` (N)
=========================  ===================================================

A gait of a cycle of domains (:attr:`Gait.domains` not empty) stores the
cycle's arrays concatenated in cycle time: each domain's state points in
turn (so every junction time appears twice: the state at the end of one
domain, then the next domain's first, after its reset), ``intervals`` the
sum of the domains' intervals, and ``/impact`` the reset at the end of the
cycle (``impulse``: 2 entries per contact struck, ``(t, n)`` in the ground
frame; empty for a release).

Loading (:func:`read_gait`) checks every field before trusting it: the
format and version, the problem and the robot, that ``model_hash`` is the
stored robot's hash (and, when a model is given, the model's), the types of
the attributes, the statuses, a finite duration > 0, every array's shape and
finiteness, and the times; a file that links to other files is refused.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from .._util.h5io import (
    atomic_h5,
    read_h5,
    require_format,
    scalar_attr,
    write_array,
    write_attrs,
    write_json,
)
from .._util.tables import format_table
from .._version import __version__
from ..model.robot import RobotSpec
from .schemes import make_scheme
from .spec import GaitSpec
from .stability import StabilityReport, read_report

if TYPE_CHECKING:
    import h5py

    from ..hybrid import HybridGait

__all__ = [
    "GAIT_FORMAT_VERSION",
    "INTERPOLATION_STATUSES",
    "SOLVE_STATUSES",
    "STATUSES",
    "Gait",
    "GaitDomain",
    "InterpolationStatus",
    "SolveStatus",
    "Status",
    "load_gait",
]

GAIT_FORMAT_VERSION = 1
#: The outcome of a gait optimisation (:func:`~gaitopt.optim.solve.optimize_gait`):
#: ``"optimal"`` (Ipopt's tolerance met), ``"acceptable"`` (its acceptable tolerance
#: met), ``"infeasible"`` (a locally infeasible problem, or a failed restoration
#: phase), ``"max_iterations"``, ``"time_limit"`` (CPU or wall time), ``"error"`` (any
#: other stop, or an evaluation error).
SolveStatus = Literal[
    "optimal", "acceptable", "infeasible", "max_iterations", "time_limit", "error"
]
#: The outcome of a gait blended between a library's grid points
#: (:meth:`~gaitopt.library.query.GaitLibrary.interpolate`): ``"interpolated"`` (the
#: blend closes through the impact map within the tolerance) or ``"not_periodic"``
#: (it does not; ``success`` is false).
InterpolationStatus = Literal["interpolated", "not_periodic"]
#: :attr:`Gait.status`: one vocabulary for every gait, solved or interpolated.
Status = Literal[SolveStatus, InterpolationStatus]
#: The values of :data:`SolveStatus`.
SOLVE_STATUSES: tuple[SolveStatus, ...] = get_args(SolveStatus)
#: The values of :data:`InterpolationStatus`.
INTERPOLATION_STATUSES: tuple[InterpolationStatus, ...] = get_args(InterpolationStatus)
#: The possible values of :attr:`Gait.status`.
STATUSES: tuple[Status, ...] = SOLVE_STATUSES + INTERPOLATION_STATUSES


#: SI units of a gait's metrics (:attr:`Gait.metrics`); "" where dimensionless.
METRIC_UNITS = {
    "speed": "m/s",
    "step_length": "m",
    "duration": "s",
    "peak_torque": "N m",
    "torque_squared_per_distance": "N^2 m s",
    "cost_of_transport": "",
    "min_normal_force": "N",
    "max_friction_ratio": "",
    "min_clearance": "m",
    "mid_step_height": "m",
    "impact_energy_loss": "J",
    "periodicity_residual": "",
    "hzd_output_error": "rad",
    "hzd_invariance_error": "rad/s",
    "stability_time": "s",
}


@dataclass(frozen=True, eq=False)
class GaitDomain:
    """One contact domain of a gait of several domains (:attr:`Gait.domains`).

    Attributes
    ----------
    name : str
        The domain's name (``spec.hybrid.domains[i].name``).
    contacts : tuple of str
        Its contacts on the ground, anchor first.
    start : float
        Its start time from the cycle's start, s.
    duration : float
        Its duration, s.
    t_u : numpy.ndarray
        Its control points' times, in cycle time (s), ``(n_controls,)``.
    force : numpy.ndarray
        The full contact wrench at the control points, ``(2 len(contacts),
        n_controls)``: per contact, in ``contacts`` order, its tangential and
        normal force in the ground frame, N (the model's contact domain's
        ``wrench``; for a point-foot step, the model's ``contact_force``).
    intervals : int
        Its mesh intervals (its state points are ``scheme.n_points(intervals)``
        consecutive columns of the gait's ``t``, ``q``, ...).
    """

    name: str
    contacts: tuple[str, ...]
    start: float
    duration: float
    t_u: np.ndarray
    force: np.ndarray
    intervals: int = 0


@dataclass(frozen=True, eq=False)
class Gait:
    """A periodic walking gait (or a failed attempt at one).

    Attributes
    ----------
    status : Status
        One of :data:`STATUSES`: Ipopt's return status, mapped (:data:`SolveStatus`),
        or for a gait blended from a library :data:`InterpolationStatus`.
    success : bool
        ``status`` is "optimal" or "acceptable" and the constraints hold.
    message : str
        Human-readable outcome (Ipopt's status and what it means).
    cost, iterations
        Objective value and Ipopt iterations.
    timing : dict
        ``setup`` (building or loading the NLP, bounds, guess), ``solve``
        (Ipopt, wall), ``evaluation`` (NLP function evaluations inside
        ``solve``), ``total``; seconds.
    t, q, dq, ddq
        State points: times (s) and angles, rates, accelerations.
    t_u, u
        Control points: times and joint torques (N m).
    duration : float
        Step duration, s.
    x_minus, x_plus, impulse
        States just before and just after the impact (relabelled), and the
        ground impulse.
    bezier, phase_range, phase
        HZD only: Bezier coefficients ``(nu, M + 1)``, phase at the start and
        end of the step, and the phase variable's name.
    metrics : dict
        ``speed`` (m/s), ``step_length`` (m), ``duration`` (s),
        ``peak_torque`` (N m), ``torque_squared_per_distance`` (N^2 m s),
        ``cost_of_transport`` (positive actuator work / (m g step length)),
        ``min_normal_force`` (N), ``max_friction_ratio`` (``|F_t| / F_n``),
        ``min_clearance`` (m, interior points), ``mid_step_height`` (m),
        ``impact_energy_loss`` (J), ``periodicity_residual``, and for HZD
        ``hzd_output_error`` (max ``|y|``) and ``hzd_invariance_error``.
    spec, robot, model_hash
        The problem, the robot and the model's content hash.
    constraint_violation : float
        Largest constraint violation at the returned point.
    stability : StabilityReport, optional
        The stability check of ``spec.stability`` (:mod:`gaitopt.optim.stability`);
        its numbers are also in ``metrics`` (``stability_radius``,
        ``stability_stable``, ...). Not evaluated for a cycle of domains (``None``;
        the message says so).
    hybrid : HybridGait, optional
        The cycle of contact domains (``spec.hybrid``); ``None`` for the
        point-foot gait.
    domains : tuple of GaitDomain
        The cycle's domains in order (empty for the point-foot gait). Then ``t``,
        ``q``, ``dq``, ``ddq``, ``t_u``, ``u`` are the whole cycle concatenated in
        cycle time (0 to ``duration``, the sum of the domains' durations; at each
        junction its time appears twice, the end of one domain and the start of the
        next after the reset), ``intervals`` the sum of the domains' intervals,
        ``x_minus`` the last domain's end, ``x_plus`` the first domain's start (the
        last reset, relabelled), ``impulse`` the last reset's (2 entries per
        contact struck, ``(t, n)`` in the ground frame; empty for a release).
    """

    status: Status
    success: bool
    message: str
    cost: float
    iterations: int
    timing: dict[str, float]
    spec: GaitSpec
    robot: RobotSpec
    model_hash: str
    scheme: str
    degree: int
    intervals: int
    duration: float
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    t_u: np.ndarray
    u: np.ndarray
    x_minus: np.ndarray
    x_plus: np.ndarray
    impulse: np.ndarray
    metrics: dict[str, float]
    constraint_violation: float
    bezier: np.ndarray | None = None
    phase_range: tuple[float, float] | None = None
    phase: str | None = None
    solver_state: dict[str, Any] = field(default_factory=dict, repr=False)
    stability: StabilityReport | None = None
    hybrid: HybridGait | None = None
    domains: tuple[GaitDomain, ...] = ()

    # ------------------------------------------------------------ access
    @property
    def nq(self) -> int:
        return self.q.shape[0]

    @property
    def x(self) -> np.ndarray:
        """States at the state points, ``(2 nq, n_points)``."""
        return np.vstack([self.q, self.dq])

    def sample(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """States and torques at times ``t`` (s, in [0, duration]), as the scheme implies.

        For a cycle of domains, each time is sampled in the domain it falls in (a
        junction's time in the domain that starts there: after the reset)."""
        scheme = make_scheme(self.scheme, self.degree)
        tt = np.atleast_1d(np.asarray(t, float))
        if not self.domains:
            F = np.vstack([self.dq, self.ddq])
            return scheme.interpolate(
                tt / self.duration, self.x, self.u, F, self.intervals, self.duration
            )
        starts = np.array([d.start for d in self.domains])
        which = np.clip(np.searchsorted(starts, tt, side="right") - 1, 0, len(self.domains) - 1)
        X = np.zeros((2 * self.nq, tt.size))
        U = np.zeros((self.u.shape[0], tt.size))
        for i, (d, pts, ctl) in enumerate(zip(self.domains, *self.domain_slices())):
            sel = which == i
            if not sel.any():
                continue
            F = np.vstack([self.dq[:, pts], self.ddq[:, pts]])
            X[:, sel], U[:, sel] = scheme.interpolate(
                (tt[sel] - d.start) / d.duration,
                self.x[:, pts],
                self.u[:, ctl],
                F,
                d.intervals,
                d.duration,
            )
        return X, U

    def domain_slices(self) -> tuple[list[slice], list[slice]]:
        """Per domain of a cycle, the columns of its state points (of ``t``, ``q``,
        ``dq``, ``ddq``) and of its control points (of ``t_u``, ``u``)."""
        scheme = make_scheme(self.scheme, self.degree)
        pts, ctl = [], []
        i = j = 0
        for d in self.domains:
            n, m = scheme.n_points(d.intervals), scheme.n_controls(d.intervals)
            pts.append(slice(i, i + n))
            ctl.append(slice(j, j + m))
            i, j = i + n, j + m
        return pts, ctl

    def domain_names(self, which: str = "points") -> np.ndarray:
        """The domain's name at each state point (``which="points"``) or control point
        (``"controls"``) of a cycle; empty strings for the point-foot gait."""
        n = self.t.size if which == "points" else self.t_u.size
        out = np.full(n, "", dtype=object)
        for d, s in zip(self.domains, self.domain_slices()[which != "points"]):
            out[s] = d.name
        return out.astype(str)

    def state(self, t: Any) -> np.ndarray:
        """States ``(2 nq, len(t))`` at times ``t``."""
        return self.sample(t)[0]

    def input(self, t: Any) -> np.ndarray:
        """Torques ``(nu, len(t))`` at times ``t``."""
        return self.sample(t)[1]

    def to_dataframe(self, table: str = "trajectory") -> Any:
        """The gait as a pandas DataFrame indexed by time ``t`` (s), with named columns
        ``q_<link>``, ``dq_<link>``, ``ddq_<link>``, ``u_<joint>``
        (:func:`gaitopt.export.to_dataframe`; ``table="controls"`` or ``"events"`` for
        the others). Needs pandas (``pip install "gaitopt[pandas]"``)."""
        from ..export import to_dataframe  # lazy: importing gaitopt never imports pandas

        return to_dataframe(self, table)

    def summary(self) -> str:
        """A table of the gait's outcome and metrics."""
        m = self.metrics
        rows = [
            ["status", self.status],
            ["message", self.message],
            ["robot", f"{self.robot.name} (model {self.model_hash})"],
            ["transcription", make_scheme(self.scheme, self.degree).label(self.intervals)],
            [
                "hzd",
                "no"
                if self.bezier is None
                else f"Bezier degree {self.bezier.shape[1] - 1}, phase {self.phase}",
            ],
            ["cost", f"{self.cost:.6g}"],
            ["iterations", str(self.iterations)],
            ["constraint violation", f"{self.constraint_violation:.2e}"],
        ]
        units = METRIC_UNITS
        for key, value in m.items():
            unit = units.get(key, "")
            rows.append([key.replace("_", " "), f"{value:.5g} {unit}".strip()])
        if self.stability is not None:
            rows.append(["stability", self.stability.summary()])
        for i, d in enumerate(self.domains):
            rows.append(
                [
                    f"domain {i + 1}: {d.name}",
                    f"contacts {', '.join(d.contacts)}; from {d.start:.4g} s for "
                    f"{d.duration:.4g} s",
                ]
            )
        if self.spec.derived:
            rows.append(["derived from the robot", ", ".join(self.spec.derived)])
        for key in ("setup", "solve", "evaluation", "total"):
            if key in self.timing:
                rows.append([f"time: {key}", f"{self.timing[key] * 1e3:.1f} ms"])
        return format_table(["quantity", "value"], rows)

    # ----------------------------------------------------------- storage
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the gait to HDF5 (atomically; schema in the module docstring).

        An existing file at ``path`` is replaced only once the new one is
        complete: a failed write leaves it untouched. A folder, a device or a
        pipe at ``path`` is never replaced (``OSError``).
        """
        path = Path(path)
        with atomic_h5(path) as fh:
            self.write(fh)
        return path

    def write(self, node: h5py.Group) -> None:
        """Write the gait into an HDF5 file or group (the schema of the module docstring)."""
        fh = node
        write_attrs(
            fh,
            {
                "format": "gaitopt.gait",
                "version": GAIT_FORMAT_VERSION,
                "gaitopt_version": __version__,
                "model_hash": self.model_hash,
                "status": self.status,
                "success": bool(self.success),
                "message": self.message,
                "cost": float(self.cost),
                "iterations": int(self.iterations),
                "scheme": self.scheme,
                "degree": int(self.degree),
                "intervals": int(self.intervals),
                "duration": float(self.duration),
                "constraint_violation": float(self.constraint_violation),
                "phase": self.phase or "",
            },
        )
        write_json(fh, "spec_json", self.spec.to_dict())
        write_json(fh, "robot_json", self.robot.to_dict())
        tr = fh.create_group("trajectory")
        for key in ("t", "q", "dq", "ddq", "t_u", "u"):
            write_array(tr, key, getattr(self, key), float)
        imp = fh.create_group("impact")
        for key in ("x_minus", "x_plus", "impulse"):
            write_array(imp, key, getattr(self, key), float)
        if self.bezier is not None:
            hz = fh.create_group("hzd")
            write_array(hz, "bezier", self.bezier)
            write_array(hz, "phase_range", self.phase_range, float)
        write_attrs(fh.create_group("metrics"), self.metrics)
        write_attrs(fh.create_group("timing"), self.timing)
        sv = fh.create_group("solver")
        for key in ("w", "lam_x", "lam_g"):
            if key in self.solver_state:
                write_array(sv, key, self.solver_state[key], float)
        write_attrs(sv, {"structure": self.solver_state.get("structure", "")})
        if self.stability is not None:
            self.stability.write(fh)
        if self.hybrid is not None:
            write_json(fh, "hybrid_json", self.hybrid.to_dict())
        if self.domains:
            grp = fh.create_group("domains")
            for i, d in enumerate(self.domains):
                g = grp.create_group(str(i))
                write_attrs(
                    g,
                    {
                        "name": d.name,
                        "start": float(d.start),
                        "duration": float(d.duration),
                        "intervals": int(d.intervals),
                    },
                )
                write_json(g, "contacts_json", list(d.contacts))
                write_array(g, "t_u", d.t_u, float)
                write_array(g, "force", d.force, float)


def load_gait(path: str | os.PathLike[str], model: Any = None) -> Gait:
    """Read a gait written by :meth:`Gait.save`.

    Everything the file states is checked before it is trusted
    (:func:`read_gait`), and the file must hold only its own objects (no
    links to other files, no virtual or externally stored datasets:
    :func:`gaitopt._util.h5io.read_h5`).

    Parameters
    ----------
    path : path-like
        The HDF5 file.
    model : BipedModel, optional
        When given, the file's model hash must match ``model.hash``.

    Raises
    ------
    ValueError
        Wrong format or version, a damaged or edited file (a field of the
        wrong type or out of range, inconsistent shapes, non-finite
        trajectories, a robot that does not match the stored model hash), a
        file that reaches outside itself, or a model mismatch; the message
        names the file and the field.
    FileNotFoundError
        No file at ``path``.
    """
    path = Path(path)
    with read_h5(path) as fh:
        return read_gait(fh, path, model)


def _numbers(node: h5py.Group, where: str, path: Any) -> dict[str, float]:
    """The attributes of a group of numbers (``/metrics``, ``/timing``)."""
    out = {}
    for key in node.attrs:
        out[key] = scalar_attr(node, key, "float", f"{path}: {where}")
    return out


def _array(node: h5py.Group, key: str, where: str, path: Any, shape: tuple) -> np.ndarray:
    """A dataset of real numbers with ``shape`` (``-1``: any size), every entry finite."""
    import h5py  # here, not at the top: solving and simulating never load h5py

    if key not in node or not isinstance(node[key], h5py.Dataset):
        raise ValueError(f"{path}: {where}/{key}: missing dataset")
    a = np.asarray(node[key][()])
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{path}: {where}/{key}: must hold real numbers, got dtype {a.dtype}")
    want = tuple(a.shape[i] if n == -1 and i < a.ndim else n for i, n in enumerate(shape))
    if a.shape != want:
        text = ", ".join("M + 1" if n == -1 else str(n) for n in shape)
        raise ValueError(
            f"{path}: {where}/{key} has shape {a.shape}, expected ({text}{',' * (len(shape) == 1)})"
        )
    a = a.astype(float)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{path}: {where}/{key}: {a[idx]} at index {idx[0] if len(idx) == 1 else idx}; "
            "every entry must be finite"
        )
    return a


def _json(fh: h5py.Group, key: str, path: Any) -> dict[str, Any]:
    """A JSON attribute that must hold an object."""
    text = scalar_attr(fh, key, "str", path)
    try:
        value = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ValueError(f"{path}: {key}: not valid JSON ({type(exc).__name__})") from None
    if not isinstance(value, dict):
        kind = {list: "an array", str: "a string", bool: "a boolean", type(None): "null"}
        raise ValueError(
            f"{path}: {key}: must hold a JSON object, got {kind.get(type(value), 'a number')}"
        )
    return value


def read_gait(fh: h5py.Group, path: Any = "<group>", model: Any = None) -> Gait:
    """Read a gait from an HDF5 file or group written by :meth:`Gait.write`
    (``path`` names it in error messages).

    Checks, before anything is trusted: the format and version; that
    ``spec_json`` and ``robot_json`` hold a valid problem and robot; that the
    stored ``model_hash`` is the hash of the stored robot (the file was not
    edited) and, with ``model``, ``model.hash``; each attribute's type
    (``success`` a boolean, ``status`` one of :data:`STATUSES` and consistent
    with ``success``); a finite duration > 0; every array's shape, and that
    it is finite; the times ``t`` strictly increasing from 0 to the duration.
    Each failure is one ``ValueError`` naming ``path`` and the field.
    """
    import h5py  # here, not at the top: solving and simulating never load h5py

    # Deferred: the model package imports the optimiser's modules.
    from ..model.biped import model_hash

    require_format(fh, "gaitopt.gait", GAIT_FORMAT_VERSION, path)
    spec_data = _json(fh, "spec_json", path)
    robot_data = _json(fh, "robot_json", path)
    try:
        spec = GaitSpec.from_dict(spec_data)
    except (ValueError, TypeError, KeyError, RecursionError) as exc:
        raise ValueError(f"{path}: spec_json: {exc}") from None
    try:
        robot = RobotSpec.from_dict(robot_data)
    except (ValueError, TypeError, KeyError, RecursionError) as exc:
        raise ValueError(f"{path}: robot_json: {exc}") from None
    stored_hash = scalar_attr(fh, "model_hash", "str", path)
    if model_hash(robot) != stored_hash:
        raise ValueError(
            f"{path}: robot_json does not match model_hash {stored_hash!r} (the file was "
            "edited or damaged)"
        )
    if model is not None and model.hash != stored_hash:
        raise ValueError(
            f"{path}: model_hash {stored_hash} does not match the given model's "
            f"{model.hash} (a gait of a different robot or parameters)"
        )
    status = scalar_attr(fh, "status", "str", path)
    if status not in STATUSES:
        raise ValueError(f"{path}: status: must be one of {', '.join(STATUSES)}, got {status!r}")
    success = scalar_attr(fh, "success", "bool", path)
    if success and status not in ("optimal", "acceptable", "interpolated"):
        raise ValueError(f"{path}: success: true, but the status is {status!r}")
    scheme_name = scalar_attr(fh, "scheme", "str", path)
    degree = scalar_attr(fh, "degree", "int", path)
    intervals = scalar_attr(fh, "intervals", "int", path)
    if intervals < 1:
        raise ValueError(f"{path}: intervals: must be >= 1, got {intervals}")
    try:
        scheme = make_scheme(scheme_name, degree)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: scheme: {exc}") from None
    duration = scalar_attr(fh, "duration", "float", path)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"{path}: duration: must be finite and > 0, got {duration}")
    iterations = scalar_attr(fh, "iterations", "int", path)
    if iterations < 0:
        raise ValueError(f"{path}: iterations: must be >= 0, got {iterations}")
    a = {
        "message": scalar_attr(fh, "message", "str", path),
        "cost": scalar_attr(fh, "cost", "float", path),
        "constraint_violation": scalar_attr(fh, "constraint_violation", "float", path),
        "phase": scalar_attr(fh, "phase", "str", path),
    }
    for group in ("trajectory", "impact", "metrics", "timing", "solver"):
        if not isinstance(fh.get(group), h5py.Group):
            raise ValueError(f"{path}: /{group}: missing group")
    nq = len(robot.links)
    nu = len(robot.actuated_joints)
    hybrid, domain_meta = _read_cycle(fh, path, spec, robot, scheme, intervals, duration)
    if domain_meta:
        n_pts = sum(scheme.n_points(d["intervals"]) for d in domain_meta)
        n_ctl = sum(scheme.n_controls(d["intervals"]) for d in domain_meta)
    else:
        n_pts = scheme.n_points(intervals)
        n_ctl = scheme.n_controls(intervals)
    expected = {
        "t": (n_pts,),
        "q": (nq, n_pts),
        "dq": (nq, n_pts),
        "ddq": (nq, n_pts),
        "t_u": (n_ctl,),
        "u": (nu, n_ctl),
    }
    tr = {k: _array(fh["trajectory"], k, "/trajectory", path, s) for k, s in expected.items()}
    imp = {
        "x_minus": _array(fh["impact"], "x_minus", "/impact", path, (2 * nq,)),
        "x_plus": _array(fh["impact"], "x_plus", "/impact", path, (2 * nq,)),
        "impulse": _array(fh["impact"], "impulse", "/impact", path, (-1,) if domain_meta else (2,)),
    }
    t, t_u = tr["t"], tr["t_u"]
    tol = 1e-9 * max(duration, 1.0)
    if abs(t[0]) > tol or abs(t[-1] - duration) > tol:
        raise ValueError(
            f"{path}: /trajectory/t: must run from 0 to the duration {duration} s, "
            f"runs from {t[0]} to {t[-1]}"
        )
    steps = np.diff(t)
    # A cycle's junction times appear twice (the end of a domain, the next one's start).
    junctions = np.cumsum([scheme.n_points(d["intervals"]) for d in domain_meta[:-1]]) - 1
    strict = np.ones(steps.size, bool)
    strict[junctions.astype(int)] = False
    if np.any(steps[strict] <= 0) or np.any(steps[~strict] != 0):
        i = int(np.argmax(np.where(strict, steps <= 0, steps != 0)))
        how = " (within each domain; at a junction of domains it repeats)" if domain_meta else ""
        raise ValueError(
            f"{path}: /trajectory/t: must increase strictly{how}, t[{i + 1}] = {t[i + 1]} "
            f"after t[{i}] = {t[i]}"
        )
    domains: list[GaitDomain] = []
    first = 0  # the domain's first control point in /trajectory/t_u
    for i, d in enumerate(domain_meta):
        j = 0 if i == 0 else int(junctions[i - 1]) + 1
        if abs(t[j] - d["start"]) > tol:
            raise ValueError(
                f"{path}: /domains/{i}/start: {d['start']} s, but the domain's first state "
                f"point is at {t[j]} s"
            )
        own, m = d["t_u"], d["t_u"].size
        if np.any(np.diff(own) <= 0):
            b = int(np.argmax(np.diff(own) <= 0))
            raise ValueError(
                f"{path}: /domains/{i}/t_u: must increase strictly, t_u[{b + 1}] = "
                f"{own[b + 1]} after t_u[{b}] = {own[b]}"
            )
        if np.any(np.abs(own - t_u[first : first + m]) > tol):
            b = int(np.argmax(np.abs(own - t_u[first : first + m]) > tol))
            raise ValueError(
                f"{path}: /domains/{i}/t_u: must equal /trajectory/t_u[{first}:{first + m}] (the "
                f"domain's control times), t_u[{b}] = {own[b]} but /trajectory/t_u[{first + b}] "
                f"= {t_u[first + b]}"
            )
        first += m
        domains.append(GaitDomain(**d))
    if np.any(np.diff(t_u) < 0) or t_u.min() < -tol or t_u.max() > duration + tol:
        raise ValueError(
            f"{path}: /trajectory/t_u: must be non-decreasing times in [0, {duration}] s"
        )
    bez = None
    phase_range: tuple[float, float] | None = None
    if "hzd" in fh:
        if not isinstance(fh["hzd"], h5py.Group):
            raise ValueError(f"{path}: /hzd: must be a group")
        m1 = -1 if spec.hzd is None else spec.hzd.bezier_degree + 1
        bez = _array(fh["hzd"], "bezier", "/hzd", path, (nu, m1))
        pr = _array(fh["hzd"], "phase_range", "/hzd", path, (2,))
        phase_range = (float(pr[0]), float(pr[1]))
    metrics = _numbers(fh["metrics"], "/metrics", path)
    timing = _numbers(fh["timing"], "/timing", path)
    solver_state: dict[str, Any] = {}
    for k in ("w", "lam_x", "lam_g"):
        if k in fh["solver"]:
            d = fh["solver"][k]
            if not isinstance(d, h5py.Dataset) or d.ndim != 1 or d.dtype.kind not in "fiu":
                raise ValueError(f"{path}: /solver/{k}: must be a 1-D array of numbers")
            solver_state[k] = np.asarray(d[()], float)
    solver_state["structure"] = (
        scalar_attr(fh["solver"], "structure", "str", f"{path}: /solver")
        if "structure" in fh["solver"].attrs
        else ""
    )
    return Gait(
        status=status,
        success=success,
        message=a["message"],
        cost=a["cost"],
        iterations=iterations,
        timing=timing,
        spec=spec,
        robot=robot,
        model_hash=stored_hash,
        scheme=scheme_name,
        degree=degree,
        intervals=intervals,
        duration=duration,
        t=tr["t"],
        q=tr["q"],
        dq=tr["dq"],
        ddq=tr["ddq"],
        t_u=tr["t_u"],
        u=tr["u"],
        x_minus=imp["x_minus"],
        x_plus=imp["x_plus"],
        impulse=imp["impulse"],
        metrics=metrics,
        constraint_violation=a["constraint_violation"],
        bezier=bez,
        phase_range=phase_range,
        phase=a["phase"] or None,
        solver_state=solver_state,
        stability=read_report(fh["stability"], path) if "stability" in fh else None,
        hybrid=hybrid,
        domains=tuple(domains),
    )


def _read_cycle(
    fh: h5py.Group,
    path: Any,
    spec: GaitSpec,
    robot: RobotSpec,
    scheme: Any,
    intervals: int,
    duration: float,
) -> tuple[HybridGait | None, list[dict[str, Any]]]:
    """The cycle of a gait file (``hybrid_json`` and ``/domains``), checked: both or
    neither; the cycle valid for the robot and the spec's; one group per domain with
    its name, contacts and mesh, a duration > 0, starts adding up, the durations
    summing to the gait's, the control times and forces of the right shapes (the
    control times' order and their match with ``/trajectory/t_u``: the caller's)."""
    import h5py  # here, not at the top: solving and simulating never load h5py

    from ..hybrid import HybridGait

    has_json, has_groups = "hybrid_json" in fh.attrs, "domains" in fh
    if not has_json and not has_groups:
        return None, []
    if has_json != has_groups:
        there, missing = ("hybrid_json", "/domains") if has_json else ("/domains", "hybrid_json")
        raise ValueError(f"{path}: {there} without {missing}: a cycle's file holds both")
    try:
        hybrid = HybridGait.from_dict(_json(fh, "hybrid_json", path)).validate_against(robot)
    except (ValueError, TypeError, KeyError, RecursionError) as exc:
        text = str(exc)
        raise ValueError(
            text if text.startswith(str(path)) else f"{path}: hybrid_json: {text}"
        ) from None
    if spec.hybrid != hybrid:
        raise ValueError(f"{path}: hybrid_json: is not the cycle of spec_json's hybrid")
    grp = fh["domains"]
    if not isinstance(grp, h5py.Group):
        raise ValueError(f"{path}: /domains: must be a group")
    n = len(hybrid.domains)
    if sorted(grp.keys()) != sorted(str(i) for i in range(n)):
        raise ValueError(
            f"{path}: /domains: must hold groups 0 to {n - 1} (one per domain of the "
            f"cycle), got {', '.join(sorted(grp.keys())) or 'none'}"
        )
    mesh = spec.domain_mesh()
    out: list[dict[str, Any]] = []
    start = 0.0
    tol = 1e-9 * max(duration, 1.0)
    for i, dom in enumerate(hybrid.domains):
        where = f"/domains/{i}"
        g = grp[str(i)]
        if not isinstance(g, h5py.Group):
            raise ValueError(f"{path}: {where}: must be a group")
        at = f"{path}: {where}"
        name = scalar_attr(g, "name", "str", at)
        if name != dom.name:
            raise ValueError(f"{at}: name: {name!r}, but the cycle's domain {i} is {dom.name!r}")
        try:
            contacts = json.loads(scalar_attr(g, "contacts_json", "str", at))
        except ValueError:
            raise ValueError(f"{at}: contacts_json: not valid JSON") from None
        if contacts != list(dom.contacts):
            raise ValueError(
                f"{at}: contacts_json: {contacts!r}, but the domain's contacts are "
                f"{list(dom.contacts)}"
            )
        n_int = scalar_attr(g, "intervals", "int", at)
        if n_int != mesh[i]:
            raise ValueError(f"{at}: intervals: {n_int}, but the spec meshes it with {mesh[i]}")
        d_start = scalar_attr(g, "start", "float", at)
        d_dur = scalar_attr(g, "duration", "float", at)
        if not (np.isfinite(d_dur) and d_dur > 0):
            raise ValueError(f"{at}: duration: must be finite and > 0, got {d_dur}")
        if not (np.isfinite(d_start) and abs(d_start - start) <= tol):
            raise ValueError(
                f"{at}: start: {d_start} s, but the domains before it end at {start} s"
            )
        m = scheme.n_controls(n_int)
        t_u = _array(g, "t_u", where, path, (m,))
        force = _array(g, "force", where, path, (2 * len(dom.contacts), m))
        if t_u.size and (t_u.min() < d_start - tol or t_u.max() > d_start + d_dur + tol):
            raise ValueError(f"{at}/t_u: must lie in the domain's [{d_start}, {d_start + d_dur}] s")
        out.append(
            {
                "name": name,
                "contacts": tuple(contacts),
                "start": d_start,
                "duration": d_dur,
                "t_u": t_u,
                "force": force,
                "intervals": n_int,
            }
        )
        start = d_start + d_dur
    if abs(start - duration) > tol:
        raise ValueError(
            f"{path}: /domains: the durations add up to {start} s, the gait's duration is "
            f"{duration} s"
        )
    if sum(d["intervals"] for d in out) != intervals:
        raise ValueError(
            f"{path}: intervals: {intervals}, but the domains' add up to "
            f"{sum(d['intervals'] for d in out)}"
        )
    return hybrid, out
