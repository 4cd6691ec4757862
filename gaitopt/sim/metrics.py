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

__all__ = [
    "METRIC_NAMES",
    "learning_metrics",
    "step_index",
    "time_rms",
    "tracking_error",
    "tracking_metrics",
]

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
        if v is not None and (np.size(v) or (np.ndim(v) == 2 and np.shape(v)[0])):
            return np.atleast_2d(v)
    return None


def step_index(t: np.ndarray, impacts: np.ndarray) -> np.ndarray:
    """The step each sample belongs to. A run stores two samples at an impact time:
    the pre-impact state (the first, ending its step) and the post-impact state
    (starting the next)."""
    t = np.asarray(t, float)
    pre = np.searchsorted(t, np.asarray(impacts, float), side="left")
    return np.searchsorted(pre, np.arange(t.size), side="left")


def time_rms(t: np.ndarray, v: np.ndarray, impacts: np.ndarray) -> float:
    """The RMS over time of the samples ``v`` at times ``t`` (trapezoidal, within the
    steps that the impact times ``impacts`` separate; NaN for no samples)."""
    t = np.asarray(t, float)
    return _rms(t, np.asarray(v, float), step_index(t, impacts))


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
        if not run.success:
            out["recovery_time"] = math.inf
        elif outside.size == 0:
            out["recovery_time"] = 0.0
        elif outside[-1] == t.size - 1:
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


def learning_metrics(
    run: Any, after: float = 0.0, before: float = math.inf, skip_after_impact: float = 0.0
) -> dict[str, Any]:
    """How well a compensator's estimate ``delta_hat`` follows the true ``delta``.

    ``delta`` is the simulator's diagnostic of the true uncertainty of the
    outputs' acceleration, ``J (ddq_plant - ddq_nominal)`` (rad/s^2), and
    ``delta_hat`` the controller's signal of the same name, an estimate of
    ``+delta`` in the same coordinates. Over the samples with ``after <= t <
    before`` (e.g. from the fault's onset plus a settling time), optionally
    without the first ``skip_after_impact`` seconds of every step (to
    separate the post-impact transient, see the method page):

    ``correlation``
        per output, Pearson's correlation of ``delta_hat_l`` with ``delta_l``
        (NaN for a constant signal);
    ``correlation_pooled``
        the correlation of all outputs' samples pooled;
    ``explained``
        per output, the fraction of ``delta_l``'s variance explained,
        ``1 - var(delta_l - delta_hat_l) / var(delta_l)`` (1: perfect; 0: no
        better than a constant; negative: worse);
    ``explained_pooled``
        ``1 - sum_l var(delta_l - delta_hat_l) / sum_l var(delta_l)``;
    ``rms_delta``, ``rms_error``
        per output, the RMS of ``delta_l`` and of ``delta_l - delta_hat_l``;
    ``samples``
        the number of samples used.

    Parameters
    ----------
    run : SimResult
        A closed-loop run whose controller reports ``delta_hat``.
    after, before : float
        The time window, s (``after < before``).
    skip_after_impact : float
        Leave out the samples less than this long after an impact, s (>= 0,
        default 0: none).

    Returns
    -------
    dict
    """
    after = number("after", after, allow_inf=False)
    before = number("before", before, allow_inf=True)
    if not after < before:
        raise ValueError(f"before: must be > after = {after}, got {before}")
    signals = run.signals
    if "signal_delta_hat" not in signals:
        raise ValueError("run: the controller reports no estimate (signal 'delta_hat')")
    if "delta" not in signals:
        raise ValueError("run: no 'delta' signal (a run with a controller and a reference)")
    skip = number("skip_after_impact", skip_after_impact, lo=0.0)
    t = np.asarray(run.t, float)
    keep = (t >= after) & (t < before)
    if skip > 0:
        impacts = np.asarray(run.events["t"], float)
        seg = step_index(t, impacts)
        starts = np.r_[t[0], impacts]
        since = t - starts[np.minimum(seg, starts.size - 1)]
        keep &= since >= skip
    if keep.sum() < 3:
        raise ValueError(f"after, before: fewer than 3 samples in [{after}, {before})")
    d = np.atleast_2d(np.asarray(signals["delta"], float))[:, keep]
    dh = np.atleast_2d(np.asarray(signals["signal_delta_hat"], float))[:, keep]
    if d.shape != dh.shape:
        raise ValueError(f"run: delta has shape {d.shape}, delta_hat {dh.shape}")
    res = d - dh
    var_d = d.var(axis=1)
    var_r = res.var(axis=1)

    def corr(a: np.ndarray, b: np.ndarray) -> float:
        sa, sb = a.std(), b.std()
        if sa == 0 or sb == 0:
            return math.nan
        return float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb))

    with np.errstate(divide="ignore", invalid="ignore"):
        explained = np.where(var_d > 0, 1.0 - var_r / var_d, np.nan)
    # Pooled: each output about its own mean (the outputs' offsets are not signal).
    dc = d - d.mean(axis=1, keepdims=True)
    hc = dh - dh.mean(axis=1, keepdims=True)
    return {
        "correlation": np.array([corr(d[i], dh[i]) for i in range(d.shape[0])]),
        "correlation_pooled": corr(dc.ravel(), hc.ravel()),
        "explained": explained,
        "explained_pooled": float(1.0 - var_r.sum() / var_d.sum()) if var_d.sum() > 0 else math.nan,
        "rms_delta": np.sqrt((d**2).mean(axis=1)),
        "rms_error": np.sqrt((res**2).mean(axis=1)),
        "samples": int(keep.sum()),
    }
