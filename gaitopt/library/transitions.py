"""Gait transitions from a gait library, in closed loop: :class:`LibraryReference`.

A :class:`LibraryReference` is a reference (:mod:`gaitopt.sim.reference`)
whose numbers change at impacts: a *schedule* gives the targets of the
library's grid axes (``speed``, ``step_length``, ``slope``) for every step,
and at every impact the reference takes the library's gait for the step
that begins, :meth:`GaitLibrary.interpolate` at the target (the ``2^d``
surrounding gaits blended; the interpolant of each target is computed
once and cached). For an HZD library the gait enters as its Bezier
coefficients and phase range (a phase-based reference), for a
free-trajectory library as its time trajectories blended in normalised
time (a time-based reference). The numbers are inputs of the compiled
closed loop: :func:`gaitopt.simulate` replaces them at the impacts through
:meth:`~gaitopt.sim.reference.Reference.at_impact`, and one compiled loop
serves the whole run (``run.info["loop"]`` is the loop's structure key,
``run.info["reference_updates"]`` counts the changes).

Schedules
---------
``schedule`` is either

* a sequence ``[(step, targets), ...]`` keyed by *step* (the first step is
  0; each entry holds from its step until the next entry's), the steps
  integers starting at 0 and increasing, ``targets`` a dict of axis values,
  e.g. ``[(0, {"speed": 0.4}), (8, {"speed": 0.9}), (20, {"speed": 0.5})]``;
* or a callable ``schedule(step, t) -> dict`` of the step that begins and
  the time of the impact that begins it (0 for step 0).

An axis with a single grid value may be left out; every target must lie in
the grid (its values are checked when the reference is made for a sequence,
at each impact for a callable). A slope target changes the gait, not the
simulated ground: it must be the model's slope.

Blending at a switch
--------------------
The gait of the new target starts from *its* post-impact state, the robot
from the actual one: the outputs jump at the switch. ``blend`` decides what
happens across the first step of a gait (``"switch"``, the default: at the
impacts where the target changes; ``"always"``: at every impact; ``"none"``):

* HZD gaits (phase-based): the first Bezier coefficients of the step are
  replaced so that the outputs and their phase derivatives match the actual
  post-impact state (Westervelt, Grizzle et al., *Feedback Control of
  Dynamic Bipedal Robot Locomotion*, 2007, and Chevallereau et al.):
  ``alpha_0 = B^T q+``, ``alpha_1 = alpha_0 + (dq_a/ds)/M`` with ``dq_a/ds =
  B^T dq+ / (ds/dt)``, and the phase range starts at the actual
  ``theta(q+)``, so ``s = 0`` at the impact. The last coefficients are the
  new gait's: the step ends on the new gait's pre-impact configuration,
  whose impact maps onto the new gait's start (the hybrid invariance of the
  virtual constraints), so one step is the whole blend. This was chosen
  over an additive correction polynomial because it stays in the
  reference's structure (the same coefficient vector, no new input) and is
  exact at the impact.
* time-based gaits: an additive cubic ``c(tau)`` with ``c(0) = y+ -
  y_d(0)``, ``c'(0) = dy+ - dy_d(0)`` and ``c(T) = c'(T) = 0`` over the
  step's nominal duration ``T``; it is a cubic, so it adds to the
  reference's per-interval cubic table exactly.

Either way ``y`` and ``dy/dt`` are zero right after the switch.

Report
------
:meth:`LibraryReference.report` turns a run into a :class:`TransitionReport`:
per step the target, the gait used (its interpolation point and status),
whether it was blended, the RMS output error over the step, the step's
length, duration and speed (``events["speed"]``: step length over step
duration) and peak torque, and per stretch of constant target how many
steps the speed took to settle within a tolerance of the target
(:meth:`TransitionReport.settling`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .._util.tables import format_table
from .._util.validate import WrongType, choice, integer, number, positive, show
from ..model.biped import BipedModel
from ..optim.gait import Gait
from ..sim.reference import Reference, reference_from_gait
from .query import GaitLibrary

__all__ = ["BLENDS", "LibraryReference", "TransitionReport"]

#: The values of ``blend`` (see the module docstring).
BLENDS = ("switch", "always", "none")

Targets = dict[str, float]
ScheduleFn = Callable[[int, float], Mapping[str, float]]


class LibraryReference(Reference):
    """A reference that takes the library's gait for each step's target.

    Parameters
    ----------
    library : GaitLibrary
        The gaits (all of one structure: the same mesh and Bezier degree).
    schedule : sequence of (step, dict) or callable
        The targets of the library's axes per step (see the module
        docstring).
    model : BipedModel
        The simulated robot's model (the library's robot; a slope target
        must be its slope).
    kind : {"auto", "phase", "time"}
        The reference of each gait (:func:`~gaitopt.sim.reference.reference_from_gait`;
        ``"auto"``: phase-based for an HZD library).
    blend : {"switch", "always", "none"}
        Where the outputs are made continuous at an impact (see the module
        docstring).
    tol : float
        The interpolation's periodicity tolerance (> 0; see
        :meth:`GaitLibrary.interpolate`): a gait above it is used all the
        same, and its status ``not_periodic`` shows in the report.
    max_change : dict, optional
        The most each axis's gait may change from one step to the next
        (axis -> value > 0, e.g. ``{"speed": 0.1}``): intermediate gaits on
        the way to a distant target (the report's ``gait`` column).
    """

    switching = True

    def __init__(
        self,
        library: GaitLibrary,
        schedule: Sequence[tuple[int, Mapping[str, float]]] | ScheduleFn,
        model: BipedModel,
        *,
        kind: str = "auto",
        blend: str = "switch",
        tol: float = 0.05,
        max_change: Mapping[str, float] | None = None,
    ) -> None:
        if not isinstance(library, GaitLibrary):
            raise WrongType(
                f"library: expected a GaitLibrary (gaitopt.GaitLibrary(path)), got "
                f"{type(library).__name__}"
            )
        if not isinstance(model, BipedModel):
            raise WrongType(f"model: expected a BipedModel, got {type(model).__name__}")
        if model.hash != library.model_hash and "slope" not in library.grid.names:
            raise ValueError(
                f"model: the library was built for model {library.model_hash}, not for this "
                f"model ({model.hash})"
            )
        self.library = library
        self.model = model
        self.kind_requested = choice("kind", kind, ("auto", "phase", "time"))
        if self.kind_requested == "phase" and not library.hzd:
            raise ValueError("kind: 'phase' needs an HZD library (Bezier coefficients)")
        self.blend = choice("blend", blend, BLENDS)
        self.tol = positive("tol", tol)
        self.axes = tuple(library.grid.names)
        if callable(schedule):
            self._fn: ScheduleFn = schedule
            self.schedule: tuple[tuple[int, Targets], ...] | None = None
        else:
            self.schedule = _check_schedule(schedule, library)
            self._fn = self._from_sequence
        self.max_change: dict[str, float] = {}
        if max_change is not None:
            if not isinstance(max_change, Mapping):
                raise WrongType(
                    f"max_change: must be a dict of axis -> value > 0, got {show(max_change)}"
                )
            for k, v in max_change.items():
                if k not in self.axes:
                    raise ValueError(
                        f"max_change: {show(k)} is not an axis of the library (axes: "
                        f"{', '.join(self.axes)})"
                    )
                self.max_change[k] = positive(f"max_change.{k}", v)
        self._gaits: dict[tuple[float, ...], Gait] = {}
        self._refs: dict[tuple[float, ...], Reference] = {}
        first = self.targets(0, 0.0)
        #: The gait point of each step of the current run (with ``max_change``).
        self._used: dict[int, Targets] = {0: first}
        self._template = self._reference(first)
        self.kind = self._template.kind
        self.gait = self._template.gait
        self.data = dict(self._template.data)

    # ---------------------------------------------------------- schedule
    def _from_sequence(self, step: int, t: float) -> Targets:
        assert self.schedule is not None
        current = self.schedule[0][1]
        for first, targets in self.schedule:
            if step < first:
                break
            current = targets
        return dict(current)

    def targets(self, step: int, t: float) -> Targets:
        """The checked targets of ``step`` beginning at time ``t`` (every axis)."""
        where = f"schedule(step={step}, t={t:.4g})"
        try:
            raw = self._fn(step, t)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{where}: {exc}") from None
        if not isinstance(raw, Mapping):
            raise WrongType(f"{where}: must return a dict of axis values, got {show(raw)}")
        return _check_targets(where, raw, self.library)

    def point(self, step: int, t: float, previous: Targets | None) -> Targets:
        """The gait point of ``step``: its targets, moved at most ``max_change``
        from the ``previous`` step's point."""
        targets = self.targets(step, t)
        if previous is None or not self.max_change:
            return targets
        out = dict(targets)
        for k, d in self.max_change.items():
            out[k] = float(np.clip(targets[k], previous[k] - d, previous[k] + d))
        return out

    # ----------------------------------------------------------- gaits
    @staticmethod
    def _key(targets: Targets) -> tuple[float, ...]:
        return tuple(round(targets[a], 12) for a in sorted(targets))

    def gait_for(self, targets: Targets) -> Gait:
        """The library's gait at ``targets`` (interpolated once per target, then cached)."""
        key = self._key(targets)
        g = self._gaits.get(key)
        if g is None:
            axes: dict[str, Any] = dict(targets)  # grid axes only (checked by the schedule)
            g = self.library.interpolate(tol=self.tol, **axes)
            self._gaits[key] = g
        return g

    def _reference(self, targets: Targets) -> Reference:
        key = self._key(targets)
        ref = self._refs.get(key)
        if ref is None:
            gait = self.gait_for(targets)
            if gait.model_hash != self.model.hash:
                raise ValueError(
                    f"schedule: the targets {targets} give a gait of another robot than the "
                    f"model's (a slope target must be the model's slope, "
                    f"{self.model.robot.slope:g})"
                )
            ref = reference_from_gait(self.model, gait, self.kind_requested)
            if hasattr(self, "data"):
                for k, v in ref.data.items():
                    if np.shape(v) != np.shape(self.data[k]):
                        raise ValueError(
                            f"library: the gait at {targets} has {k} of shape {np.shape(v)}, "
                            f"the first gait's is {np.shape(self.data[k])} (one compiled "
                            "loop needs gaits of one mesh and Bezier degree)"
                        )
            self._refs[key] = ref
        return ref

    # ------------------------------------------------ Reference interface
    @property
    def n_stage(self) -> int:
        return self._template.n_stage

    def lookup(
        self,
        data: dict[str, ca.MX],
        tau: ca.MX,
        domain: str | None = None,
        step: tuple[ca.MX, ca.MX] | None = None,
    ) -> ca.MX:
        return self._template.lookup(data, tau, domain, step)

    def outputs(self, model: Any, q: ca.SX, dq: ca.SX, stage: ca.SX, data: dict[str, ca.SX]) -> Any:
        return self._template.outputs(model, q, dq, stage, data)

    def at_impact(self, step: int, t: float, x_plus: np.ndarray) -> dict[str, np.ndarray] | None:
        """The numbers of ``step``: its target's gait, blended (see the module docstring)."""
        previous = self._used.get(step - 1, self._used[0])
        targets = self.point(step, t, previous)
        self._used[step] = targets
        switched = self._key(targets) != self._key(previous)
        data = dict(self._reference(targets).data)
        if self.blend == "always" or (self.blend == "switch" and switched):
            data = self.blended(data, x_plus)
        return data

    def blended(self, data: dict[str, np.ndarray], x_plus: np.ndarray) -> dict[str, np.ndarray]:
        """``data`` changed so that the outputs and their rates are zero at ``x_plus``."""
        model = self.model
        nq = model.nq
        q, dq = np.asarray(x_plus[:nq], float), np.asarray(x_plus[nq:], float)
        B = np.asarray(model.B, float)
        ya, va = B.T @ q, B.T @ dq
        out = dict(data)
        if self.kind == "phase":
            nu = B.shape[1]
            alpha = np.asarray(data["alpha"], float).reshape(nu, -1, order="F").copy()
            M = alpha.shape[1] - 1
            lo, hi = (float(v) for v in data["phase_range"])
            phase = getattr(self._template, "phase", "hip_position")
            th, rate = model.phase_variable(phase)(q, dq, model.p_nominal)
            th, rate = float(th), float(rate)
            span = hi - th
            sdot = rate / span if span != 0 else 0.0
            if not (math.isfinite(sdot) and sdot > 1e-6 and span * (hi - lo) > 0):
                return out  # the phase does not advance: nothing to match
            alpha[:, 0] = ya
            alpha[:, 1] = ya + va / (M * sdot)
            out["alpha"] = alpha.ravel(order="F")
            out["phase_range"] = np.array([th, hi])
            return out
        table = np.asarray(data["table"], float).copy()
        dt, T, N = (float(v) for v in data["timing"])
        nu = table.shape[0] // 7
        e0 = ya - table[:nu, 0]
        e1 = va - table[nu : 2 * nu, 0]
        p = [e0, e1, (-3 * e0 - 2 * e1 * T) / T**2, (2 * e0 + e1 * T) / T**3]
        for k in range(int(N)):
            tk = k * dt
            table[:nu, k] += p[0] + p[1] * tk + p[2] * tk**2 + p[3] * tk**3
            table[nu : 2 * nu, k] += p[1] + 2 * p[2] * tk + 3 * p[3] * tk**2
            table[2 * nu : 3 * nu, k] += p[2] + 3 * p[3] * tk
            table[3 * nu : 4 * nu, k] += p[3]
        out["table"] = table
        return out

    def structure(self) -> str:
        return self._template.structure()

    # ------------------------------------------------------------ report
    def report(self, run: Any, tol: float = 0.05) -> TransitionReport:
        """The run's steps, their targets and gaits (see :class:`TransitionReport`).

        Parameters
        ----------
        run : SimResult
            A run of this reference (:func:`gaitopt.simulate`).
        tol : float
            The relative speed error that counts as reached (> 0), for
            :meth:`TransitionReport.settling`.
        """
        tol = positive("tol", tol)
        for name in ("events", "t", "u", "signals", "status"):
            if not hasattr(run, name):
                raise WrongType(f"run: expected a SimResult, got {type(run).__name__}")
        ev = run.events
        n = ev.n
        t_imp = np.asarray(ev["t"], float)
        starts = np.r_[0.0, t_imp[:-1]] if n else np.zeros(0)
        y = run.signals.get("y_true")
        t = np.asarray(run.t, float)
        names = [a for a in self.axes if len(self.library.grid.axes[a]) > 1] or list(self.axes)
        dtype = (
            [("step", "i8"), ("t_start", "f8")]
            + [(f"target_{a}", "f8") for a in names]
            + [
                ("gait", "U64"),
                ("status", "U16"),
                ("blended", "?"),
                ("rms_y", "f8"),
                ("peak_torque", "f8"),
                ("step_length", "f8"),
                ("duration", "f8"),
                ("speed", "f8"),
            ]
        )
        rows = []
        used: Targets | None = None
        for k in range(n):
            targets = self.targets(k, float(starts[k]))
            point = self.point(k, float(starts[k]), used)
            gait = self.gait_for(point)
            switched = used is not None and self._key(point) != self._key(used)
            blended = k > 0 and (self.blend == "always" or (self.blend == "switch" and switched))
            used = point
            i0 = 0 if k == 0 else int(np.searchsorted(t, starts[k], "left")) + 1
            i1 = int(np.searchsorted(t, t_imp[k], "left")) + 1
            rms = float("nan")
            if y is not None and y.size and i1 > i0:
                rms = float(np.sqrt(np.mean(y[:, i0:i1] ** 2)))
            peak = float(np.abs(run.u[:, i0:i1]).max()) if run.u.size and i1 > i0 else 0.0
            rows.append(
                (
                    k,
                    float(starts[k]),
                    *[targets[a] for a in names],
                    ", ".join(f"{a}={point[a]:.4g}" for a in names),
                    gait.status,
                    blended,
                    rms,
                    peak,
                    float(ev["step_length"][k]),
                    float(ev["duration"][k]),
                    float(ev["speed"][k]),
                )
            )
        return TransitionReport(
            rows=np.array(rows, dtype=dtype),
            axes=tuple(names),
            tol=tol,
            status=str(run.status),
            message=str(run.message),
        )


@dataclass(frozen=True, eq=False)
class TransitionReport:
    """A run of a :class:`LibraryReference`, step by step.

    Attributes
    ----------
    rows : structured array
        One row per completed step: ``step``, ``t_start`` (s),
        ``target_<axis>`` per scheduled axis, ``gait`` (the interpolation
        point), ``status`` (the interpolated gait's: ``interpolated`` or
        ``not_periodic``), ``blended`` (the step began with a blend),
        ``rms_y`` (RMS of the outputs' true tracking error over the step,
        rad), ``peak_torque`` (N m), ``step_length`` (m), ``duration`` (s),
        ``speed`` (step length over duration, m/s).
    axes : tuple of str
        The scheduled axes.
    tol : float
        The relative speed error that counts as reached.
    status, message : str
        The run's.
    """

    rows: np.ndarray
    axes: tuple[str, ...]
    tol: float
    status: str
    message: str

    def __post_init__(self) -> None:
        if not isinstance(self.rows, np.ndarray) or self.rows.dtype.names is None:
            raise WrongType("rows: expected a structured numpy array")
        positive("tol", self.tol)

    @property
    def fell(self) -> bool:
        """Whether the run ended in a fall or diverged."""
        return self.status in ("fell", "diverged")

    def settling(self) -> np.ndarray:
        """Per stretch of constant target: its first step, its ``speed`` target
        (NaN without a speed axis), the steps it ran, the steps until the speed
        is within ``tol`` of the target and stays there to the stretch's end
        (``-1``: never), the last speed and the peak torque of the stretch.
        """
        r = self.rows
        dtype = [
            ("first_step", "i8"),
            ("target_speed", "f8"),
            ("steps", "i8"),
            ("steps_to_target", "i8"),
            ("final_speed", "f8"),
            ("peak_torque", "f8"),
        ]
        out: list[tuple[Any, ...]] = []
        if not r.size:
            return np.array(out, dtype=dtype)
        cols = [f"target_{a}" for a in self.axes]
        keys = [tuple(float(row[c]) for c in cols) for row in r]
        start = 0
        for i in range(1, len(r) + 1):
            if i < len(r) and keys[i] == keys[start]:
                continue
            seg = r[start:i]
            has_speed = "target_speed" in (r.dtype.names or ())
            target = float(seg["target_speed"][0]) if has_speed else math.nan
            reached = -1
            if math.isfinite(target):
                ok = np.abs(seg["speed"] / target - 1) <= self.tol
                bad = np.flatnonzero(~ok)
                last_bad = int(bad[-1]) if bad.size else -1
                reached = last_bad + 1 if last_bad + 1 < len(seg) else -1
            out.append(
                (
                    int(seg["step"][0]),
                    target,
                    len(seg),
                    reached,
                    float(seg["speed"][-1]),
                    float(seg["peak_torque"].max()),
                )
            )
            start = i
        return np.array(out, dtype=dtype)

    def table(self) -> str:
        """The steps as a Markdown table."""
        r = self.rows
        cols = [f"target_{a}" for a in self.axes]
        headers = ["step", "t [s]", *[f"target {a}" for a in self.axes]]
        headers += [
            "gait",
            "gait status",
            "blend",
            "RMS y [rad]",
            "speed [m/s]",
            "peak torque [N m]",
        ]
        rows = [
            [
                int(row["step"]),
                float(row["t_start"]),
                *[float(row[c]) for c in cols],
                str(row["gait"]),
                str(row["status"]),
                bool(row["blended"]),
                float(row["rms_y"]),
                float(row["speed"]),
                float(row["peak_torque"]),
            ]
            for row in r
        ]
        fmts = ["d", ".3f", *[".3g"] * len(cols), None, None, None, ".2e", ".4f", ".1f"]
        return format_table(headers, rows, fmts)

    def settling_table(self) -> str:
        """:meth:`settling` as a Markdown table (with the run's outcome as its title)."""
        s = self.settling()
        rows = [
            [
                int(r["first_step"]),
                float(r["target_speed"]),
                int(r["steps"]),
                int(r["steps_to_target"]) if r["steps_to_target"] >= 0 else "not reached",
                float(r["final_speed"]),
                float(r["peak_torque"]),
            ]
            for r in s
        ]
        return format_table(
            [
                "from step",
                "target speed [m/s]",
                "steps run",
                f"steps to within {self.tol:.0%}",
                "final speed [m/s]",
                "peak torque [N m]",
            ],
            rows,
            ["d", ".3g", "d", None, ".4f", ".1f"],
            title=f"run: {self.status} ({self.message})",
        )


# ------------------------------------------------------------- checks
def _check_targets(where: str, raw: Mapping[Any, Any], library: GaitLibrary) -> Targets:
    axes = library.grid.axes
    out: Targets = {}
    for k, v in raw.items():
        if not isinstance(k, str) or k not in axes:
            raise ValueError(
                f"{where}: {show(k)} is not an axis of the library (axes: "
                f"{', '.join(library.grid.names)})"
            )
        lo, hi = float(min(axes[k])), float(max(axes[k]))
        val = number(f"{where}.{k}", v)
        if not lo - 1e-12 <= val <= hi + 1e-12:
            raise ValueError(f"{where}.{k}: must be in the grid [{lo:g}, {hi:g}], got {val:g}")
        out[k] = val
    for k, vals in axes.items():
        if k not in out:
            if len(vals) == 1:
                out[k] = float(vals[0])
            else:
                raise ValueError(
                    f"{where}: give a value for {k} (the grid spans {min(vals):g}..{max(vals):g})"
                )
    return out


def _check_schedule(schedule: Any, library: GaitLibrary) -> tuple[tuple[int, Targets], ...]:
    if isinstance(schedule, (str, bytes, Mapping)) or not isinstance(schedule, (list, tuple)):
        raise WrongType(
            "schedule: must be a list of (step, targets) pairs or a callable "
            f"(step, t) -> targets, got {type(schedule).__name__} {show(schedule)}"
        )
    if not schedule:
        raise ValueError("schedule: give at least one (step, targets) pair")
    out: list[tuple[int, Targets]] = []
    for i, item in enumerate(schedule):
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise WrongType(f"schedule[{i}]: must be a pair (step, targets), got {show(item)}")
        step = integer(f"schedule[{i}].step", item[0], lo=0)
        if i == 0 and step != 0:
            raise ValueError(f"schedule[0].step: the first entry must be step 0, got {step}")
        if out and step <= out[-1][0]:
            raise ValueError(
                f"schedule[{i}].step: steps must increase, got {step} after {out[-1][0]}"
            )
        if not isinstance(item[1], Mapping):
            raise WrongType(
                f"schedule[{i}].targets: must be a dict of axis values, got {show(item[1])}"
            )
        out.append((step, _check_targets(f"schedule[{i}]", item[1], library)))
    return tuple(out)
