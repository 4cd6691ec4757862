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
=========================  ===================================================

Loading checks the format and version, every array's shape, and (when a
model is given) the model hash.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import h5py
import numpy as np

from .._util.h5io import (
    atomic_h5,
    read_attrs,
    read_h5,
    read_json,
    require_format,
    write_array,
    write_attrs,
    write_json,
)
from .._util.tables import format_table
from .._version import __version__
from ..model.robot import RobotSpec
from .schemes import make_scheme
from .spec import GaitSpec

__all__ = [
    "GAIT_FORMAT_VERSION",
    "INTERPOLATION_STATUSES",
    "SOLVE_STATUSES",
    "STATUSES",
    "Gait",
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

    # ------------------------------------------------------------ access
    @property
    def nq(self) -> int:
        return self.q.shape[0]

    @property
    def x(self) -> np.ndarray:
        """States at the state points, ``(2 nq, n_points)``."""
        return np.vstack([self.q, self.dq])

    def sample(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """States and torques at times ``t`` (s, in [0, duration]), as the scheme implies."""
        scheme = make_scheme(self.scheme, self.degree)
        s = np.atleast_1d(np.asarray(t, float)) / self.duration
        F = np.vstack([self.dq, self.ddq])
        return scheme.interpolate(s, self.x, self.u, F, self.intervals, self.duration)

    def state(self, t: Any) -> np.ndarray:
        """States ``(2 nq, len(t))`` at times ``t``."""
        return self.sample(t)[0]

    def input(self, t: Any) -> np.ndarray:
        """Torques ``(nu, len(t))`` at times ``t``."""
        return self.sample(t)[1]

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
        units = {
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
        }
        for key, value in m.items():
            unit = units.get(key, "")
            rows.append([key.replace("_", " "), f"{value:.5g} {unit}".strip()])
        for key in ("setup", "solve", "evaluation", "total"):
            if key in self.timing:
                rows.append([f"time: {key}", f"{self.timing[key] * 1e3:.1f} ms"])
        return format_table(["quantity", "value"], rows)

    # ----------------------------------------------------------- storage
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the gait to HDF5 (atomically; schema in the module docstring)."""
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


def load_gait(path: str | os.PathLike[str], model: Any = None) -> Gait:
    """Read a gait written by :meth:`Gait.save`.

    Parameters
    ----------
    path : path-like
        The HDF5 file.
    model : BipedModel, optional
        When given, the file's model hash must match ``model.hash``.

    Raises
    ------
    ValueError
        Wrong format or version, inconsistent shapes, or a model mismatch.
    """
    path = Path(path)
    with read_h5(path) as fh:
        return read_gait(fh, path, model)


def read_gait(fh: h5py.Group, path: Any = "<group>", model: Any = None) -> Gait:
    """Read a gait from an HDF5 file or group written by :meth:`Gait.write`
    (``path`` names it in error messages)."""
    require_format(fh, "gaitopt.gait", GAIT_FORMAT_VERSION, path)
    a = read_attrs(fh)
    spec = GaitSpec.from_dict(read_json(fh, "spec_json"))
    robot = RobotSpec.from_dict(read_json(fh, "robot_json"))
    tr = {k: np.asarray(fh["trajectory"][k]) for k in ("t", "q", "dq", "ddq", "t_u", "u")}
    imp = {k: np.asarray(fh["impact"][k]) for k in ("x_minus", "x_plus", "impulse")}
    bez = None
    phase_range: tuple[float, float] | None = None
    if "hzd" in fh:
        bez = np.asarray(fh["hzd"]["bezier"])
        pr = np.asarray(fh["hzd"]["phase_range"], float).ravel()
        if pr.size != 2:
            raise ValueError(f"{path}: /hzd/phase_range must hold 2 numbers, got {pr.size}")
        phase_range = (float(pr[0]), float(pr[1]))
    metrics = read_attrs(fh["metrics"])
    timing = read_attrs(fh["timing"])
    solver_state: dict[str, Any] = {
        k: np.asarray(fh["solver"][k]) for k in ("w", "lam_x", "lam_g") if k in fh["solver"]
    }
    solver_state["structure"] = read_attrs(fh["solver"]).get("structure", "")
    nq = len(robot.links)
    nu = sum(1 for lk in robot.links if lk.parent is not None and lk.actuated)
    scheme = make_scheme(a["scheme"], int(a["degree"]))
    n_pts = scheme.n_points(int(a["intervals"]))
    n_ctl = scheme.n_controls(int(a["intervals"]))
    expected = {
        "t": (n_pts,),
        "q": (nq, n_pts),
        "dq": (nq, n_pts),
        "ddq": (nq, n_pts),
        "t_u": (n_ctl,),
        "u": (nu, n_ctl),
    }
    for key, shape in expected.items():
        if tr[key].shape != shape:
            raise ValueError(
                f"{path}: /trajectory/{key} has shape {tr[key].shape}, expected {shape}"
            )
    for key in ("x_minus", "x_plus"):
        if imp[key].shape != (2 * nq,):
            raise ValueError(
                f"{path}: /impact/{key} has shape {imp[key].shape}, expected ({2 * nq},)"
            )
    if bez is not None and (bez.ndim != 2 or bez.shape[0] != nu):
        raise ValueError(f"{path}: /hzd/bezier has shape {bez.shape}, expected ({nu}, M + 1)")
    if model is not None and model.hash != a["model_hash"]:
        raise ValueError(
            f"{path}: model_hash {a['model_hash']} does not match the given model's "
            f"{model.hash} (a gait of a different robot or parameters)"
        )
    return Gait(
        status=a["status"],
        success=bool(a["success"]),
        message=a["message"],
        cost=a["cost"],
        iterations=int(a["iterations"]),
        timing=timing,
        spec=spec,
        robot=robot,
        model_hash=a["model_hash"],
        scheme=a["scheme"],
        degree=int(a["degree"]),
        intervals=int(a["intervals"]),
        duration=float(a["duration"]),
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
        constraint_violation=float(a["constraint_violation"]),
        bezier=bez,
        phase_range=phase_range,
        phase=a["phase"] or None,
        solver_state=solver_state,
    )
