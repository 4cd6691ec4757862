"""The stability of a gait, as part of the optimisation's result.

:class:`~gaitopt.optim.spec.StabilityCheck` (``GaitSpec.stability``) says how
:func:`~gaitopt.optim.solve.optimize_gait` evaluates the gait it found; a
:class:`StabilityReport` is the outcome. Its numbers are copied into
``Gait.metrics`` (:meth:`StabilityReport.metrics`) and the whole report is
stored in the gait file's ``/stability`` group:

===========================  ==================================================
``/stability`` attributes    ``status`` (:data:`STABILITY_STATUSES`),
                             ``message``, ``stable`` (bool), ``controller``,
                             ``method`` (``restricted_map``, ``closed_loop`` or
                             both, joined by ``+``), ``radius`` (the spectral
                             radius of the verdict), ``max_abs`` (max
                             ``|lambda|`` of the closed loop, NaN without it),
                             ``delta2``, ``zeta_star``, ``zeta_gait`` (HZD:
                             the restricted map's ``delta_zero^2``, its fixed
                             point and the gait's own ``zeta = sigma-^2 / 2``,
                             NaN otherwise), ``period`` (s, the closed loop's
                             cycle, NaN without it), ``time`` (s)
``/stability/eigenvalues``   the closed loop's Poincare eigenvalues (complex,
                             restricted to the section; empty without it)
===========================  ==================================================

The evaluation itself simulates the closed loop, which lives above the
optimiser (:mod:`gaitopt.sim.stability`); the top-level package registers it
as a hook (:mod:`gaitopt._util.hooks`), so that the optimiser imports no layer
above it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

from .._util import hooks
from .._util.h5io import read_attrs, write_array, write_attrs

if TYPE_CHECKING:
    import h5py

__all__ = [
    "STABILITY_STATUSES",
    "StabilityReport",
    "StabilityStatus",
    "evaluate_stability",
    "read_report",
]

#: ``"stable"`` (spectral radius below ``StabilityCheck.max_radius``; for HZD gaits
#: also a fixed point ``zeta* > 0``), ``"unstable"``, ``"error"`` (the evaluation
#: failed: no cycle found near the gait, a simulation that fell, ...),
#: ``"unavailable"`` (no evaluator registered).
StabilityStatus = Literal["stable", "unstable", "error", "unavailable"]
STABILITY_STATUSES: tuple[StabilityStatus, ...] = get_args(StabilityStatus)

_NAN = float("nan")


@dataclass(frozen=True, eq=False)
class StabilityReport:
    """The stability of a gait under a stated controller (see the module docstring).

    Attributes
    ----------
    status : StabilityStatus
        The verdict, or why there is none.
    message : str
        What was computed, in words.
    controller : str
        The closed loop's controller (``StabilityCheck.controller``).
    method : str
        ``"restricted_map"``, ``"closed_loop"`` or ``"restricted_map+closed_loop"``.
    radius : float
        The spectral radius the verdict rests on: the closed loop's ``max
        |lambda|`` when computed, else the restricted map's ``delta_zero^2``.
    stable : bool
        ``status == "stable"``.
    delta2, zeta_star, zeta_gait : float
        HZD gaits: the restricted map's slope, its fixed point and the gait's
        own ``zeta``; NaN otherwise.
    eigenvalues : numpy.ndarray
        The closed loop's Poincare eigenvalues (complex; empty without it).
    period : float
        The closed loop's cycle period, s (NaN without it).
    time : float
        Wall time of the evaluation, s.
    """

    status: StabilityStatus
    message: str
    controller: str
    method: str
    radius: float = _NAN
    stable: bool = False
    delta2: float = _NAN
    zeta_star: float = _NAN
    zeta_gait: float = _NAN
    eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    period: float = _NAN
    time: float = 0.0

    @property
    def max_abs(self) -> float:
        """Max ``|lambda|`` of the closed loop (NaN without it)."""
        ev = np.asarray(self.eigenvalues)
        return float(np.abs(ev).max()) if ev.size else _NAN

    @property
    def fixed_point_error(self) -> float:
        """``|zeta* - zeta_gait| / zeta_gait`` (HZD; NaN otherwise): how well the
        restricted map's fixed point is the gait."""
        if not (math.isfinite(self.zeta_star) and self.zeta_gait > 0):
            return _NAN
        return abs(self.zeta_star - self.zeta_gait) / self.zeta_gait

    def metrics(self) -> dict[str, float]:
        """The report's numbers, for ``Gait.metrics``."""
        return {
            "stability_radius": float(self.radius),
            "stability_stable": 1.0 if self.stable else 0.0,
            "stability_max_abs_eigenvalue": self.max_abs,
            "stability_delta2": float(self.delta2),
            "stability_fixed_point_error": self.fixed_point_error,
            "stability_time": float(self.time),
        }

    def summary(self) -> str:
        """One line: the verdict and its numbers."""
        parts = [f"{self.status} under {self.controller}"]
        if math.isfinite(self.delta2):
            parts.append(f"delta^2 = {self.delta2:.4g} (restricted map)")
        if np.asarray(self.eigenvalues).size:
            parts.append(f"max |lambda| = {self.max_abs:.4g} (closed loop)")
        text = ", ".join(parts)
        return text if self.status in ("stable", "unstable") else f"{text}: {self.message}"

    def _scalars(self) -> dict[str, Any]:
        """The scalar fields, as the file's attributes hold them."""
        return {
            "status": self.status,
            "message": self.message,
            "stable": bool(self.stable),
            "controller": self.controller,
            "method": self.method,
            "radius": float(self.radius),
            "max_abs": self.max_abs,
            "delta2": float(self.delta2),
            "zeta_star": float(self.zeta_star),
            "zeta_gait": float(self.zeta_gait),
            "period": float(self.period),
            "time": float(self.time),
        }

    def as_dict(self) -> dict[str, Any]:
        """Plain data (the library's index of a point): the scalars and the eigenvalues."""
        return {**self._scalars(), "eigenvalues": np.asarray(self.eigenvalues, complex)}

    def write(self, node: h5py.Group) -> None:
        """Write the report as the group ``stability`` of ``node``."""
        st = node.create_group("stability")
        write_array(st, "eigenvalues", np.asarray(self.eigenvalues, complex))
        write_attrs(st, self._scalars())


def read_report(node: h5py.Group, path: Any) -> StabilityReport:
    """The report in ``node`` (a ``/stability`` group), every field checked.

    Raises
    ------
    ValueError
        A field that is missing or of the wrong type, naming ``path`` and the field.
    """
    import h5py  # here, not at the top: solving and simulating never load h5py

    where = f"{path}: /stability"
    if not isinstance(node, h5py.Group):
        raise ValueError(f"{where}: must be a group")
    a = read_attrs(node)
    out: dict[str, Any] = {}
    for key in ("status", "message", "controller", "method"):
        v = a.get(key)
        if not isinstance(v, str):
            raise ValueError(f"{where}: {key}: must be a string, got {v!r}")
        out[key] = v
    if out["status"] not in STABILITY_STATUSES:
        raise ValueError(
            f"{where}: status: must be one of {', '.join(STABILITY_STATUSES)}, "
            f"got {out['status']!r}"
        )
    stable = a.get("stable")
    if not isinstance(stable, bool) or stable != (out["status"] == "stable"):
        raise ValueError(f"{where}: stable: must be a bool matching the status, got {stable!r}")
    for key in ("radius", "delta2", "zeta_star", "zeta_gait", "period", "time"):
        v = a.get(key)
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ValueError(f"{where}: {key}: must be a number, got {v!r}")
        out[key] = float(v)
    ev = node.get("eigenvalues")
    if not isinstance(ev, h5py.Dataset) or ev.ndim != 1 or ev.dtype.kind not in "fc":
        raise ValueError(f"{where}/eigenvalues: must be a 1-D numeric dataset")
    values = np.asarray(ev[()], complex)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{where}/eigenvalues: must be finite")
    return StabilityReport(stable=stable, eigenvalues=values, **out)


#: The name of the evaluator hook (:mod:`gaitopt._util.hooks`):
#: ``(model, gait, check) -> StabilityReport``, registered by the top-level package
#: (:func:`gaitopt.sim.stability.evaluate`).
HOOK = "stability"


def evaluate_stability(model: Any, gait: Any, check: Any) -> StabilityReport:
    """The stability report of ``gait`` under ``check`` (never raises for a failed
    evaluation: the report's status says ``"error"``)."""
    fn = hooks.lookup(HOOK)
    if fn is None:
        return StabilityReport(
            status="unavailable",
            message="no stability evaluator is registered",
            controller=check.controller,
            method="",
        )
    return fn(model, gait, check)
