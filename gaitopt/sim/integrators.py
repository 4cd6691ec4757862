"""The integrators of the simulation loop, as strategies behind one loop.

:func:`~gaitopt.sim.simulation.simulate` runs one loop (samples, impacts,
statuses: :mod:`gaitopt.sim.simulation`); an integrator only advances the
closed loop from a state to the next thing that happens and reports it as a
:class:`Segment`:

``"continue"``  no event: carry on from ``X_end`` at ``t_end``;
``"impact"``    a touchdown: ``X_end`` is the pre-impact state at ``t_end``;
``"fell"``, ``"diverged"``  the run ends (``message`` says why).

:class:`FixedStepRK4`
    fixed-step RK4 (``h``) in compiled code: ``chunk`` steps per call of the
    generated ``mapaccum`` loop; the first guard crossing, fall or non-finite
    state of a chunk is found on the diagnostics, and an impact is located
    by Brent's method on the RK4 step length from the step's start, to
    ``event_tol`` seconds.
:class:`AdaptiveDOP853`
    SciPy's DOP853 (``rtol``, ``atol``) on the compiled right-hand side with
    event location, from breakpoint to breakpoint of the disturbances and
    faults; samples on an ``h`` grid (diagnostics as for RK4 samples), for
    reference checks; continuous-time controllers only.

A sample at time ``t_k`` carries the diagnostics of an RK4 step of length
``h`` from it (dynamics at its start, kinematics at its end); the pre-impact
sample, recorded by the loop, those of a zero-length step. A fall or a
non-finite value found on sample ``k`` keeps the samples before it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .._util.validate import WrongType
from ..model.codegen import FastFunction
from .closed_loop import ClosedLoop
from .settings import SimSettings

__all__ = ["AdaptiveDOP853", "FixedStepRK4", "Integrator", "RunContext", "Segment", "make"]

SegmentEnd = Literal["continue", "impact", "fell", "diverged"]


@dataclass
class Segment:
    """What an integrator produced from one state (see the module docstring).

    ``t``, ``X`` and ``D`` are blocks of samples (times, closed-loop states
    ``(n_X, m)``, diagnostics ``(n_d, m)``), in order.
    """

    end: SegmentEnd
    X_end: np.ndarray
    t_end: float
    t: list[np.ndarray] = field(default_factory=list)
    X: list[np.ndarray] = field(default_factory=list)
    D: list[np.ndarray] = field(default_factory=list)
    message: str = ""
    n_rhs: int = 0


class RunContext:
    """What the loop and its integrator share in one run: the compiled functions,
    the run's numbers, the diagnostics' layout and the resolved limits."""

    def __init__(
        self, cl: ClosedLoop, settings: SimSettings, fns: dict[str, Any], t_final: float
    ) -> None:
        self.cl = cl
        self.settings = settings
        self.fns = fns
        self.t_final = t_final
        self.data_dict = cl.data()
        self.data = list(self.data_dict.values())
        self.faults = self.data_dict["faults"]
        #: The run's numbers by sample: (index of the first sample, inputs) in
        #: order; a reference that changes its numbers at impacts adds entries.
        self.history: list[tuple[int, list[np.ndarray]]] = [(0, self.data)]
        # The run's numbers (the inputs after X, t, h) are copied into the input
        # buffers once; later calls pass only the arguments that change
        # (FastFunction copies the arguments it is given).
        self._step = FastFunction(fns["step"])
        self._step(np.zeros(cl.n_X), 0.0, 0.0, *self.data)
        self._impact = FastFunction(fns["impact"])
        self._impact(np.zeros(cl.n_X), 0.0, self.faults)
        self.ds = cl.diag_slices()
        self.n_d = sum(n for _, n in cl.diag_names)
        self.n_delta = int(fns["delta"].size1_out(0))
        self._delta_fn: FastFunction | None = None  # made on the first use
        self._delta_data: list[np.ndarray] | None = None  # the numbers in its buffers
        self.guard = settings.guard_for(cl.model)
        self.hip_min = settings.hip_min(cl.model)
        self.fall = settings.fall

    def set_reference_data(self, values: dict[str, Any], first_sample: int) -> None:
        """Replace reference inputs of the compiled functions from sample ``first_sample``
        on (``values``: name -> array of the shape in ``cl.reference.data``; see
        :meth:`~gaitopt.sim.reference.Reference.at_impact`). The functions are
        the same; only their inputs change."""
        ref = self.cl.reference
        if not isinstance(values, dict):
            raise WrongType(
                f"reference.at_impact: must return a dict of arrays or None, got "
                f"{type(values).__name__}"
            )
        data = dict(self.data_dict)
        for k, v in values.items():
            if ref is None or k not in ref.data:
                known = "" if ref is None else ", ".join(ref.data)
                raise ValueError(f"reference.at_impact: {k!r} is not one of its data ({known})")
            a = np.asarray(v)
            if a.dtype.kind not in "fiu" or a.shape != np.shape(ref.data[k]):
                raise ValueError(
                    f"reference.at_impact: {k} must be real numbers of shape "
                    f"{np.shape(ref.data[k])} (the compiled loop's input), got {a.dtype} "
                    f"{a.shape}"
                )
            if not np.all(np.isfinite(a)):
                raise ValueError(f"reference.at_impact: {k} holds values that are not finite")
            data[f"ref_{k}"] = np.asarray(a, float).ravel(order="F")
        self.data_dict = data
        self.data = list(data.values())
        self._step(np.zeros(self.cl.n_X), 0.0, 0.0, *self.data)
        if self.history[-1][0] == first_sample:
            self.history[-1] = (first_sample, self.data)
        else:
            self.history.append((first_sample, self.data))

    def step(self, X: np.ndarray, t: float, h: float) -> list[np.ndarray]:
        """One compiled RK4 step ``(X_next, diag)`` (views of buffers: copy to keep)."""
        return self._step(X, t, h)

    def diagnostics_at(self, X: np.ndarray, t: float) -> np.ndarray:
        """Diagnostics of a state itself: those of a zero-length step from it."""
        return self._step(X, t, 0.0)[1].copy()

    def delta(self, t: np.ndarray, X: np.ndarray, D: np.ndarray) -> np.ndarray:
        """The signal ``delta`` (``(n_delta, n)``) of samples: times ``t``,
        states ``X`` and diagnostics ``D`` (``n`` columns), from the compiled
        ``delta`` function at the samples' commanded torques."""
        n = t.size
        out = np.empty((self.n_delta, n))
        if self.n_delta == 0 or n == 0:
            return out
        # Each sample with the numbers of its step.
        starts = [min(i, n) for i, _ in self.history] + [n]
        for (i0, data), i1 in zip(self.history, starts[1:]):
            if i1 > i0:
                out[:, i0:i1] = self._delta(t[i0:i1], X[:, i0:i1], D[:, i0:i1], data)
        return out

    def _delta(
        self, t: np.ndarray, X: np.ndarray, D: np.ndarray, data: list[np.ndarray]
    ) -> np.ndarray:
        """:meth:`delta` of samples that share the numbers ``data``."""
        n = t.size
        out = np.empty((self.n_delta, n))
        ds = self.ds
        U = D[ds["u_command"] if "u_command" in ds else ds["u"]]
        X = X[self.cl.loop.delta_rows]
        f = self._delta_fn
        first = f is None or self._delta_data is not data
        if f is None:
            f = self._delta_fn = FastFunction(self.fns["delta"])
        self._delta_data = data
        B = int(self.fns["delta"].size2_in(1))
        for k in range(0, n, B):
            m = min(B, n - k)
            Xb, tb, Ub = X[:, k : k + m], t[k : k + m], U[:, k : k + m]
            if m < B:
                # Pad the last block with its last sample.
                fill = np.full(B - m, m - 1)
                idx = np.r_[np.arange(m), fill]
                Xb, tb, Ub = Xb[:, idx], tb[idx], Ub[:, idx]
            # Column-major: one sample after the other.
            res = f(Xb.T, tb, Ub.T, *(data if first else ()))
            first = False
            out[:, k : k + m] = res[0].reshape(self.n_delta, B, order="F")[:, :m]
        return out

    def impact(self, X_minus: np.ndarray, t: float) -> list[np.ndarray]:
        """The compiled impact map's outputs ``(X_plus, impulse, kinetic_minus,
        kinetic_plus, step_length, v_liftoff)`` (views of buffers: copy to keep)."""
        return self._impact(X_minus, t)

    def event_flags(
        self, X: np.ndarray, D: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per sample: non-finite (``bad``), contact lost (``lost``), fall (``falls``).

        ``X`` and ``D`` hold states and diagnostics along their first axis;
        the flags have the shape of the remaining axes (samples, or runs by
        samples for a batch of runs of one structure).
        """
        with np.errstate(invalid="ignore", over="ignore"):
            # A finite sum has finite terms only; a non-finite one (a NaN, an
            # infinity or an overflow) is decided term by term.
            bad = ~np.isfinite(X.sum(axis=0) + D.sum(axis=0))
            if np.any(bad):
                bad = ~(np.all(np.isfinite(X), axis=0) & np.all(np.isfinite(D), axis=0))
        lost, falls = self.fall_flags(D)
        return bad, lost, falls

    def fall_flags(self, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per sample: contact lost (``lost``), fall (``falls``), from the
        diagnostics along the first axis of ``D`` (see :meth:`event_flags`)."""
        ds, fall = self.ds, self.fall
        with np.errstate(invalid="ignore"):
            lost = D[ds["normal_force"].start] < 0
            falls = D[ds["hip_height"].start] < self.hip_min
            hts = D[ds["point_heights"]]
            if hts.size:
                falls |= np.any(hts < fall.ground_clearance, axis=0)
            up = D[ds["upper_angles"]]
            if up.size:
                falls |= np.any(up > fall.torso_angle, axis=0)
        return lost, falls

    def first_event(
        self, X: np.ndarray, D: np.ndarray, guard: np.ndarray | None = None
    ) -> tuple[int, str] | None:
        """The first sample (column) with an event, and its kind, or None.

        At one sample the order is: non-finite (``"diverged"``), contact lost
        (``"fell"``), touchdown (``"impact"``, when ``guard`` is given: the
        impact comes before the end-of-step fall check), fall (``"fell"``).
        """
        bad, lost, falls = self.event_flags(X, D)
        any_event = bad | lost | falls
        if guard is not None:
            any_event = any_event | guard
        if not np.any(any_event):
            return None
        k = int(np.argmax(any_event))
        if bad[k]:
            return k, "diverged"
        if lost[k]:
            return k, "fell"
        if guard is not None and guard[k]:
            return k, "impact"
        return k, "fell"

    def fall_reason(self, D: np.ndarray, k: int) -> str:
        """Why sample ``k`` (a column of ``D``) is a fall."""
        ds, fall = self.ds, self.fall
        if D[ds["normal_force"], k][0] < 0:
            return "the stance foot lost contact (negative normal force)"
        if D[ds["hip_height"], k][0] < self.hip_min:
            return f"the hip fell below {self.hip_min:.3g} m"
        hts = D[ds["point_heights"], k]
        if hts.size and hts.min() < fall.ground_clearance:
            name = self.cl.fall_points[int(np.argmin(hts))]
            return f"{name} touched the ground"
        return f"the torso leaned beyond {fall.torso_angle:.3g} rad"


class Integrator(Protocol):
    """A strategy of the simulation loop (see the module docstring)."""

    #: The run ends once ``t >= t_final - t_margin``.
    t_margin: float

    def advance(self, X: np.ndarray, t: float) -> Segment:
        """Integrate from ``X`` at ``t`` to the next event or stop."""
        ...

    def rebind(self) -> None:
        """Use the context's numbers from the next call on (they changed at an impact)."""
        ...


class FixedStepRK4:
    """Fixed-step RK4 in compiled chunks (see the module docstring)."""

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx
        self.h = ctx.settings.h
        self.chunk = ctx.settings.chunk
        self.t_margin = 0.5 * self.h
        self._chunk: FastFunction | None = None  # made on the first advance
        self._bound = False  # the run's numbers in the chunk's input buffers yet
        ds = ctx.ds
        self._rows = (
            ds["swing_height_start"].start,
            ds["swing_height"].start,
            ds["swing_distance"].start,
            ds["swing_height_rate"].start,
        )

    def rebind(self) -> None:
        """Pass the context's numbers (changed at an impact) with the next chunk."""
        self._bound = False

    def times(self, t: float) -> np.ndarray:
        """The start times of the steps of the chunk from ``t``."""
        return t + self.h * np.arange(self.chunk)

    def n_valid(self, tk: np.ndarray) -> int:
        """How many steps of a chunk with start times ``tk`` start before ``t_final``."""
        n = int(np.searchsorted(tk, self.ctx.t_final - 0.5 * self.h, side="right"))
        return min(self.chunk, n)

    def guard(self, D: np.ndarray) -> np.ndarray:
        """Per sample, whether the swing foot crossed the ground in the step (the
        touchdown guard); ``D`` holds diagnostics along its first axis."""
        hs0, hs, dist, rate = self._rows
        with np.errstate(invalid="ignore"):
            return (D[hs0] > 0) & (D[hs] <= 0) & (D[dist] > self.ctx.guard) & (D[rate] < 0)

    def advance(self, X: np.ndarray, t: float) -> Segment:
        ctx, chunk = self.ctx, self.chunk
        tk = self.times(t)
        if self._chunk is None:
            self._chunk = FastFunction(ctx.fns["chunk"])
        Xflat, Dflat = self._chunk(X, tk, self.h, *(() if self._bound else ctx.data))
        self._bound = True
        # Views of the output buffers: the loop copies the samples it keeps
        # before the next call.
        Xn = Xflat.reshape(ctx.cl.n_X, chunk, order="F")
        D = Dflat.reshape(ctx.n_d, chunk, order="F")
        return self.segment(X, t, tk, Xn, D)

    def continued(
        self, X: np.ndarray, tk: np.ndarray, Xn: np.ndarray, D: np.ndarray, m: int
    ) -> Segment:
        """The segment of a chunk without an event in its first ``m`` steps."""
        # The samples are the steps' start states: X, then Xn[:, :m-1].
        return Segment(
            "continue",
            Xn[:, m - 1].copy(),
            float(tk[m - 1] + self.h),
            [tk[:m]],
            [X[:, None], Xn[:, : m - 1]],
            [D[:, :m]],
            n_rhs=4 * self.chunk,
        )

    def segment(
        self, X: np.ndarray, t: float, tk: np.ndarray, Xn: np.ndarray, D: np.ndarray
    ) -> Segment:
        """The segment of one computed chunk: from ``X`` at ``t``, steps at the
        times ``tk`` ending in the states ``Xn`` with the diagnostics ``D``
        (``(n_X, chunk)`` and ``(n_d, chunk)``; they may be views of buffers
        the next chunk overwrites: the segment's blocks are views of them, the
        loop copies what it keeps)."""
        ctx, h, chunk = self.ctx, self.h, self.chunk
        n_rhs = 4 * chunk
        m = self.n_valid(tk)
        event = ctx.first_event(Xn[:, :m], D[:, :m], self.guard(D[:, :m]))
        if event is None:
            return self.continued(X, tk, Xn, D, m)
        k, kind = event
        n_keep = k + (kind == "impact")
        seg = Segment(
            "continue",
            X,
            t,
            [tk[:n_keep]],
            [X[:, None], Xn[:, : n_keep - 1]] if n_keep else [],
            [D[:, :n_keep]],
            n_rhs=n_rhs,
        )
        if kind == "diverged":
            seg.end, seg.message = "diverged", f"the state became non-finite at t = {tk[k]:.4f} s"
            return seg
        if kind == "fell":
            reason = ctx.fall_reason(D, k)
            seg.end, seg.message = "fell", f"fell at t = {tk[k] + h:.4f} s: {reason}"
            return seg
        # Locate the touchdown within step k.
        Xk = X if k == 0 else Xn[:, k - 1]
        tkk = float(tk[k])
        hs = self._rows[1]
        step = ctx.step
        calls = [0]

        def g(delta: float) -> float:
            calls[0] += 1
            return float(step(Xk, tkk, delta)[1][hs])

        delta = brentq(g, 1e-15, h, xtol=ctx.settings.event_tol, rtol=4 * np.finfo(float).eps)
        seg.n_rhs += 4 * calls[0]
        seg.end = "impact"
        seg.X_end = step(Xk, tkk, delta)[0].copy()
        seg.t_end = float(tk[k] + delta)
        return seg


class AdaptiveDOP853:
    """SciPy's DOP853 with event location (see the module docstring)."""

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx
        cl = ctx.cl
        self.h = ctx.settings.h
        self.t_margin = 1e-12
        self._rhs = FastFunction(ctx.fns["rhs"])
        # The run's numbers go into the buffers once (see RunContext).
        self._rhs(np.zeros(cl.n_cont), 0.0, np.zeros(cl.model.p_nominal.size), *ctx.data)
        self._plant = ctx.fns["plant"]
        self._swing = FastFunction(cl.model.parametric["swing_foot"])
        self._breaks = cl.breakpoints(ctx.t_final)
        # Armed: the foot coming down; disarmed (after a dip below the ground
        # before passing the stance foot): the foot coming back up.
        self.armed = True
        # A foot resting on the ground (the height zero, not crossing) fires the
        # event at the segment's start whatever its direction: after two such
        # events at one time, one step of h is integrated without the event.
        self._stalled_at: float | None = None
        self._quiet_until = -np.inf

    def rebind(self) -> None:
        """Put the context's numbers (changed at an impact) into the buffers."""
        cl = self.ctx.cl
        self._rhs(np.zeros(cl.n_cont), 0.0, np.zeros(cl.model.p_nominal.size), *self.ctx.data)

    def advance(self, X: np.ndarray, t: float) -> Segment:
        ctx, h = self.ctx, self.h
        cl = ctx.cl
        nq, n_cont, o = cl.model.nq, cl.n_cont, cl.offsets
        rhs, sw = self._rhs, self._swing
        X = X.copy()
        # Integrate to the next impact, fall, breakpoint or t_final.
        t_stop = min([b for b in self._breaks if b > t + 1e-12] + [ctx.t_final])
        quiet = t < self._quiet_until
        if quiet:
            t_stop = min(t_stop, self._quiet_until)
        # Fault latches take the current parity at the fault times.
        for i, f in enumerate(cl.faults):
            if t < f.start:
                X[o["latch"].start + i] = X[o["parity"].start]
        p_plant = np.asarray(self._plant(X, t, ctx.faults), float).ravel()

        def f_rhs(tt: float, Xc: np.ndarray) -> np.ndarray:
            return rhs(Xc, tt, p_plant)[0].copy()

        def touchdown(tt: float, Xc: np.ndarray) -> float:
            return float(sw(Xc[:nq], Xc[nq : 2 * nq], p_plant)[0][0])

        touchdown.terminal = True  # type: ignore[attr-defined]
        touchdown.direction = -1 if self.armed else 1  # type: ignore[attr-defined]
        sol = solve_ivp(
            f_rhs,
            (t, t_stop),
            X[:n_cont].copy(),
            method="DOP853",
            rtol=ctx.settings.rtol,
            atol=ctx.settings.atol,
            events=None if quiet else touchdown,
            dense_output=True,
        )
        t_end = float(sol.t[-1])
        grid = np.arange(t, t_stop, h)
        grid = grid[grid < t_end]
        Xg = np.repeat(X[:, None], grid.size, axis=1)
        D = np.empty((ctx.n_d, grid.size))
        if grid.size:
            Xg[:n_cont] = sol.sol(grid)
            for j in range(grid.size):
                D[:, j] = ctx.step(Xg[:, j], grid[j], h)[1]
        X_end = X.copy()
        X_end[:n_cont] = sol.y[:, -1]
        seg = Segment("continue", X_end, t_end, [grid], [Xg], [D], n_rhs=sol.nfev)
        event = ctx.first_event(Xg, D) if grid.size else None
        if event is not None:
            k, kind = event
            seg.t, seg.X, seg.D = [grid[:k]], [Xg[:, :k]], [D[:, :k]]
            if kind == "diverged":
                seg.end = "diverged"
                seg.message = f"the state became non-finite at t = {grid[k]:.4f} s"
            else:
                seg.end = "fell"
                seg.message = f"fell at t = {grid[k] + h:.4f} s: {ctx.fall_reason(D, k)}"
            return seg
        if not sol.success:
            seg.end = "diverged"
            seg.message = f"the integrator failed at t = {t_end:.4f} s: {sol.message}"
            return seg
        if sol.status == 1 and sol.t_events[0].size:
            if t_end <= t:
                if self._stalled_at == t:
                    self._stalled_at, self._quiet_until, self.armed = None, t + h, True
                    return seg
                self._stalled_at = t
            else:
                self._stalled_at = None
            if not self.armed:
                self.armed = True
                return seg
            dist = float(sw(X_end[:nq], X_end[nq : 2 * nq], p_plant)[2][0])
            if dist <= ctx.guard:
                # The foot dips below the ground before it has passed the
                # stance foot (a straight leg crossing): not a touchdown.
                self.armed = False
                return seg
            seg.end = "impact"
        return seg


def make(ctx: RunContext) -> Integrator:
    """The integrator ``ctx.settings.integrator`` names."""
    if ctx.settings.integrator == "rk4":
        return FixedStepRK4(ctx)
    return AdaptiveDOP853(ctx)
