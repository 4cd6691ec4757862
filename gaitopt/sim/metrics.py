"""Tracking and effort metrics of a closed-loop run (the paper's comparison table).

Every metric is computed from a :class:`~gaitopt.sim.simulation.SimResult` of a
controller tracking a reference. The tracking error ``y`` is that of the
actuated outputs at the *true* state (the loop's ``y_true``, see
:func:`tracking_error`), not the one the controller computes from its
sensors, which includes their noise. Definitions:

``walked``
    the run ended walking (``completed`` or ``max_steps``) after at least
    ``steps_required`` steps;
``rms_error_pre``, ``peak_error_pre``
    RMS and peak over time of the error norm ``||y(t)||_2`` (rad) before the
    event (``t < event_time``); ``rms_error_post``, ``peak_error_post`` from
    the event to the end of the run;
``recovery_time``
    time from the event until ``||y||`` stays inside a fixed physical band,
    ``recovery_band`` (default 0.01 rad, 0.57 degrees: about 2 % of the
    five-link walker's swing-hip excursion per step), for the rest of the run
    (0 if it never left it; ``inf`` if it had not come back when the run
    ended, or the robot fell). The band is the same for every controller:
    a band scaled by a controller's own pre-event error would make a precise
    controller look slow to recover from a small excursion;
``peak_torque``, ``rms_torque``
    ``max |u_j|`` and ``sqrt(mean_j,t u_j^2)`` over the whole run, N m;
``chattering``
    the total variation of the torques per second, ``sum_k ||u_k+1 - u_k||_1
    / T`` (N m/s), counted within steps only: the torque jumps at the impacts
    (the reference's and the velocities' resets) are not chattering;
``energy_per_step``
    the actuators' absolute mechanical work ``int sum_j |u_j w_j| dt`` (``w =
    B' dq``, the joint rates) divided by the number of steps, J.

RMS values over time use the trapezoidal rule on the (non-uniform) samples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._util.validate import number

__all__ = ["METRIC_NAMES", "step_index", "tracking_error", "tracking_metrics"]

METRIC_NAMES = (
    "walked",
    "steps",
    "rms_error_pre",
    "peak_error_pre",
    "rms_error_post",
    "peak_error_post",
    "recovery_time",
    "peak_torque",
    "rms_torque",
    "chattering",
    "energy_per_step",
)


def tracking_error(run: Any) -> np.ndarray | None:
    """The tracking error of the actuated outputs at the true state, ``(nu, n)``, rad.

    The loop's ``y_true`` diagnostic; for results without it (files of
    earlier versions) the controller's ``signal_y`` (the same with ideal
    sensors); ``None`` when neither is recorded.
    """
    for key in ("y_true", "signal_y"):
        v = run.signals.get(key)
        if v is not None and np.size(v):
            return np.atleast_2d(v)
    return None


def step_index(t: np.ndarray, impacts: np.ndarray) -> np.ndarray:
    """The step each sample belongs to. A run stores two samples at an impact time:
    the pre-impact state (the first, ending its step) and the post-impact state
    (starting the next)."""
    t = np.asarray(t, float)
    pre = np.searchsorted(t, np.asarray(impacts, float), side="left")
    return np.searchsorted(pre, np.arange(t.size), side="left")


def _rms(t: np.ndarray, v: np.ndarray, seg: np.ndarray) -> float:
    """Time-RMS of the samples ``v`` (trapezoidal, within steps)."""
    if t.size < 2:
        return float(np.sqrt(np.mean(v**2))) if v.size else math.nan
    dt = np.diff(t)
    same = (seg[1:] == seg[:-1]) & (dt > 0)
    area = np.sum(0.5 * (v[1:] ** 2 + v[:-1] ** 2) * dt * same)
    span = np.sum(dt * same)
    return float(np.sqrt(area / span)) if span > 0 else math.nan


def tracking_metrics(
    run: Any,
    model: Any,
    event_time: float = math.inf,
    steps_required: int = 20,
    recovery_band: float = 0.01,
) -> dict[str, Any]:
    """The comparison metrics of one run (see the module docstring).

    Parameters
    ----------
    run : SimResult
        A closed-loop run whose controller reports the signal ``y``.
    model : BipedModel
        The robot (for the joint rates ``B' dq``).
    event_time : float
        When the disturbance or fault began, s (``inf``: no event; the
        post-event values are then NaN).
    steps_required : int
        Steps the robot must walk for ``walked``.
    recovery_band : float
        The recovery band of ``||y||``, rad (> 0).

    Returns
    -------
    dict
        The values named in :data:`METRIC_NAMES`.
    """
    recovery_band = number("recovery_band", recovery_band, lo=0.0, lo_open=True)
    y = tracking_error(run)
    if y is None:
        raise ValueError("run: no tracking error recorded (no reference, or no controller)")
    t = np.asarray(run.t, float)
    u = np.atleast_2d(run.u)
    impacts = np.asarray(run.events["t"], float)
    seg = step_index(t, impacts)
    err = np.linalg.norm(y, axis=0)
    pre = t < event_time
    post = ~pre
    out: dict[str, Any] = {
        "walked": bool(run.success and run.n_steps >= steps_required),
        "steps": run.n_steps,
    }
    out["rms_error_pre"] = _rms(t[pre], err[pre], seg[pre]) if pre.any() else math.nan
    out["peak_error_pre"] = float(err[pre].max()) if pre.any() else math.nan
    if post.any():
        out["rms_error_post"] = _rms(t[post], err[post], seg[post])
        out["peak_error_post"] = float(err[post].max())
        band = recovery_band
        outside = np.nonzero(post & (err > band))[0]
        if outside.size == 0:
            out["recovery_time"] = 0.0
        elif outside[-1] == t.size - 1 or not run.success:
            out["recovery_time"] = math.inf
        else:
            out["recovery_time"] = float(t[outside[-1] + 1] - event_time)
    else:
        out["rms_error_post"] = out["peak_error_post"] = out["recovery_time"] = math.nan
    out["peak_torque"] = float(np.abs(u).max()) if u.size else 0.0
    out["rms_torque"] = _rms(t, np.sqrt(np.mean(u**2, axis=0)), seg) if u.size else 0.0
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    same = seg[1:] == seg[:-1]
    tv = float(np.sum(np.abs(np.diff(u, axis=1)).sum(axis=0) * same))
    out["chattering"] = tv / span if span > 0 else math.nan
    nq = model.nq
    w = np.asarray(model.B, float).T @ run.x[nq:]
    power = np.abs(u * w).sum(axis=0)
    dt = np.diff(t)
    work = float(np.sum(0.5 * (power[1:] + power[:-1]) * dt * same))
    out["energy_per_step"] = work / run.n_steps if run.n_steps else math.nan
    return out
