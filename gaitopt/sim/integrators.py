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

from .._util.validate import WrongType
from ..model.codegen import FastFunction
from .closed_loop import ClosedLoop
from .domains import Switch
from .settings import SimSettings

__all__ = ["AdaptiveDOP853", "FixedStepRK4", "Integrator", "RunContext", "Segment", "make"]

#: A touchdown's other new contacts count as on the ground within this height, m.
STRIKE_TOL = 1e-4

SegmentEnd = Literal["continue", "impact", "switch", "fell", "diverged", "slipped"]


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
    #: For ``end == "switch"`` (a hybrid gait): the switch out of the current mode.
    switch: Switch | None = None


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
        #: A hybrid gait's modes (None: today's point-foot loop), the current one.
        self.cycle = cl.cycle
        self.mode = 0
        #: The friction coefficient of the current mode's cone check (None: none);
        #: set by the loop from the hybrid gait.
        self.friction: float | None = None
        if self.cycle is None:
            self._step = FastFunction(fns["step"])
            self._step(np.zeros(cl.n_X), 0.0, 0.0, *self.data)
            self._impact = FastFunction(fns["impact"])
            self._impact(np.zeros(cl.n_X), 0.0, self.faults)
            self.n_delta = int(fns["delta"].size1_out(0))
        else:
            self._steps = [FastFunction(fns[f"step_m{i}"]) for i in range(len(self.cycle.modes))]
            for f in self._steps:
                f(np.zeros(cl.n_X), 0.0, 0.0, *self.data)
            self._step = self._steps[0]
            self.switch_keys = {k: i for i, k in enumerate(cl.loop.switches())}
            # A switch: the robot's reset (of the model and the cycle), then the loop's state.
            self._resets = [FastFunction(fns[f"reset_{i}"]) for i in range(len(self.switch_keys))]
            self._reset_p = cl.loop.resets_take_p
            self._plant_p = FastFunction(fns["plant"])
            self._switch_state = {
                False: FastFunction(fns["switch_keep"]),
                True: FastFunction(fns["switch_relabel"]),
            }
            nq = cl.model.nq
            zeros_p = [np.zeros(cl.model.p_nominal.size)] if self._reset_p else []
            for f in self._resets:
                f(np.zeros(nq), np.zeros(nq), *zeros_p)
            for f in self._switch_state.values():
                f(np.zeros(cl.n_X), np.zeros(nq))
            self.n_delta = 0
            #: Per mode, the rows (in ``cycle.watched``) of the contacts off it.
            self._off_rows = [
                [i for i, c in enumerate(self.cycle.watched) if c not in m.contacts]
                for m in self.cycle.modes
            ]
            #: Per watched contact, the height its touchdown guard crosses, m, and
            #: whether the contact lay on the ground at the mode's start (see
            #: :meth:`set_mode`).
            self.levels = np.zeros(len(self.cycle.watched))
            self.at_level = np.zeros(len(self.cycle.watched), bool)
        self.ds = cl.diag_slices()
        self.n_d = sum(n for _, n in cl.diag_names)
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
        for f in [self._step] if self.cycle is None else self._steps:
            f(np.zeros(self.cl.n_X), 0.0, 0.0, *self.data)
        if self.history[-1][0] == first_sample:
            self.history[-1] = (first_sample, self.data)
        else:
            self.history.append((first_sample, self.data))

    def set_mode(
        self,
        mode: int,
        X: np.ndarray | None = None,
        t: float = 0.0,
        released: tuple[str, ...] = (),
    ) -> None:
        """Integrate the hybrid gait's mode ``mode`` from now on, entered at the
        state ``X`` at ``t`` by a switch that released the contacts ``released``
        (their names in the mode's labels).

        A released contact that lies on the ground as the mode starts (its height
        within :data:`STRIKE_TOL` below the ground, or 0) touches down where it
        comes back down to that height, not to 0: its height at the release is
        the contact's constraint drift, a little below the ground or on it, and a
        contact released with almost no force rises a fraction of a nanometre and
        comes back within one step (a touchdown whose steps never start above the
        ground, which a guard at 0 would miss).
        """
        self.mode = mode
        self._step = self._steps[mode]
        self.levels[:] = 0.0
        self.at_level[:] = False
        if X is None or not released:
            return
        hts = self.diagnostics_at(X, t)[self.ds["contact_height"]]
        assert self.cycle is not None
        for c in released:
            i = self.cycle.watched.index(c)
            if -STRIKE_TOL <= hts[i] <= 0.0:
                self.levels[i], self.at_level[i] = hts[i], True

    def switch(self, X_minus: np.ndarray, t: float, mode: int, s: Switch) -> list[np.ndarray]:
        """The compiled reset of switch ``s`` out of mode ``mode``: ``(X_plus, impulse,
        kinetic_minus, kinetic_plus, shift, v_released)`` (views of buffers)."""
        k = self.switch_keys[(mode, s.target, s.reset, s.relabel)]
        nq = self.cl.model.nq
        x = X_minus[self.cl.offsets["x"]]
        p = [self._plant_p(X_minus, t, self.faults)[0]] if self._reset_p else []
        dq_plus, *rest = self._resets[k](x[:nq], x[nq:], *p)
        return [self._switch_state[s.relabel](X_minus, dq_plus)[0], *rest]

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
            if self.cycle is not None and len(self.cycle.modes[self.mode].contacts) > 1:
                # A contact of several lifts off (a switch), not the foot.
                lost = np.zeros_like(lost)
            falls = D[ds["hip_height"].start] < self.hip_min
            hts = D[ds["point_heights"]]
            if hts.size:
                falls |= np.any(hts < fall.ground_clearance, axis=0)
            if self.cycle is not None:
                falls |= np.any(D[ds["contact_height"]][self._off_ground()] < -STRIKE_TOL, axis=0)
            up = D[ds["upper_angles"]]
            if up.size:
                falls |= np.any(up > fall.torso_angle, axis=0)
        return lost, falls

    def first_event(
        self, X: np.ndarray, D: np.ndarray, guard: np.ndarray | None = None
    ) -> tuple[int, str] | None:
        """The first sample (column) with an event, and its kind, or None.

        At one sample the order is: non-finite (``"diverged"``), contact lost
        (``"fell"``), outside the friction cone (``"slipped"``, with a
        friction coefficient), touchdown (``"impact"``, when ``guard`` is
        given: the impact comes before the end-of-step fall check), fall
        (``"fell"``).
        """
        bad, lost, falls = self.event_flags(X, D)
        any_event = bad | lost | falls
        slip = self.slip_flags(D)
        any_event |= slip
        if guard is not None:
            any_event = any_event | guard
        if not np.any(any_event):
            return None
        k = int(np.argmax(any_event))
        if bad[k]:
            return k, "diverged"
        if lost[k]:
            return k, "fell"
        if slip[k]:
            return k, "slipped"
        if guard is not None and guard[k]:
            return k, "impact"
        return k, "fell"

    def slip_flags(self, D: np.ndarray) -> np.ndarray:
        """Per sample: the contact wrench outside the friction cone ``|t| <= mu n`` of
        the current mode (on some link: its contacts' forces summed)."""
        friction = self.friction
        if friction is None:
            return np.zeros(D.shape[1:], bool)
        ds = self.ds
        with np.errstate(invalid="ignore"):
            if self.cycle is None:
                t, n = D[ds["tangential_force"].start], D[ds["normal_force"].start]
                return np.abs(t) > friction * n
            out = np.zeros(D.shape[1:], bool)
            for rows in self._link_rows():
                t = sum(D[ds["contact_force"].start + 2 * i] for i in rows)
                n = sum(D[ds["contact_force"].start + 2 * i + 1] for i in rows)
                out |= np.abs(t) > friction * n
        return out

    def _link_rows(self) -> list[list[int]]:
        """The current mode's contacts grouped by link, as indices into the watched."""
        assert self.cycle is not None
        cyc = self.cycle
        groups: dict[str, list[int]] = {}
        for c in cyc.modes[self.mode].contacts:
            groups.setdefault(cyc.links[c], []).append(cyc.watched.index(c))
        return list(groups.values())

    def slip_reason(self, D: np.ndarray, k: int) -> str:
        """How sample ``k`` leaves the friction cone."""
        ds = self.ds
        if self.cycle is None:
            t = float(D[ds["tangential_force"], k][0])
            n = float(D[ds["normal_force"], k][0])
            return f"the stance foot slipped (|t| = {abs(t):.4g} N > mu n, n = {n:.4g} N)"
        cf = D[ds["contact_force"], k]
        names = self.cycle.watched
        for rows in self._link_rows():
            t = float(sum(cf[2 * i] for i in rows))
            n = float(sum(cf[2 * i + 1] for i in rows))
            where = "+".join(names[i] for i in rows)
            return f"{where} slipped (|t| = {abs(t):.4g} N, n = {n:.4g} N)"
        return "slipped"  # pragma: no cover

    def switch_flags(
        self, D: np.ndarray
    ) -> tuple[np.ndarray, list[tuple[str, str, np.ndarray, np.ndarray]]]:
        """Per sample, whether a contact of the hybrid gait's current mode lifts off or
        a watched contact touches down in the step from it; and the candidates
        ``(kind, contact, in_step, at_start)`` (masks per sample: the crossing is
        inside the step, or is already there at the sample: a normal force below
        the minimum at the start of the mode)."""
        assert self.cycle is not None
        cyc, ds = self.cycle, self.ds
        mode = cyc.modes[self.mode]
        links = {cyc.links[c] for c in mode.contacts}
        out: list[tuple[str, str, np.ndarray, np.ndarray]] = []
        none = np.zeros(D.shape[1:], bool)
        f0, f1 = ds["contact_force"].start, ds["contact_force_end"].start
        h0, h1 = ds["contact_height_start"].start, ds["contact_height"].start
        rate, dist = ds["contact_height_rate"].start, ds["contact_distance"].start
        with np.errstate(invalid="ignore"):
            for i, c in enumerate(cyc.watched):
                if c in mode.contacts:
                    if len(mode.contacts) < 2:
                        continue
                    fmin = cyc.liftoff_level(self.mode, c)
                    n0, n1 = D[f0 + 2 * i + 1], D[f1 + 2 * i + 1]
                    out.append(("liftoff", c, (n0 > fmin) & (n1 <= fmin), n0 <= fmin))
                else:
                    level = self.levels[i]
                    if self.at_level[i]:
                        # From the ground it lay on: down through that height.
                        td = (D[h0 + i] >= level) & (D[h1 + i] < level)
                    else:
                        td = (D[h0 + i] > 0) & (D[h1 + i] <= 0)
                    td &= D[rate + i] < 0
                    if cyc.links[c] not in links:
                        # Behind the anchor, a scuff (the foot a strike released); one
                        # deeper than STRIKE_TOL is a fall (fall_flags).
                        td &= D[dist + i] > self.guard
                    out.append(("touchdown", c, td, none))
        any_event = none.copy()
        for _, _, a, b in out:
            any_event |= a | b
        return any_event, out

    def _off_ground(self) -> list[int]:
        """The rows (in ``cycle.watched``) of the contacts off the current mode's (made
        once per run for every mode)."""
        assert self.cycle is not None
        return self._off_rows[self.mode]

    def fall_reason(self, D: np.ndarray, k: int) -> str:
        """Why sample ``k`` (a column of ``D``) is a fall."""
        ds, fall = self.ds, self.fall
        if self.cycle is not None:
            for i in self._off_ground():
                h = float(D[ds["contact_height"].start + i, k])
                if h < -STRIKE_TOL:
                    return (
                        f"{self.cycle.watched[i]} is {-h * 1e3:.3g} mm below the ground without "
                        f"a touchdown (more than {STRIKE_TOL * 1e3:g} mm: it sank through it)"
                    )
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
        #: A hybrid gait's chunk functions by mode, and whether each has the numbers.
        self._chunks: dict[int, FastFunction] = {}
        self._bound_modes: set[int] = set()
        #: The row of the phase ``tau`` in the state (a hybrid gait's steps end on the
        #: reference's knots, :meth:`_knot`).
        self._tau_row = ctx.cl.offsets["tau"].start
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
        self._bound_modes.clear()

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
        if ctx.cycle is not None:
            n = self._steps_to_knot(X)
            if n is not None and n < chunk:
                # The next knot is nearer than a chunk: the steps to it one by one (the
                # chunk's steps past the knot would be thrown away).
                tk = tk[:n]
                Xn, D = np.empty((ctx.cl.n_X, n), order="F"), np.empty((ctx.n_d, n), order="F")
                Xi = X
                for i in range(n):
                    Xs, Ds = ctx.step(Xi, float(tk[i]), self.h)
                    Xn[:, i], D[:, i] = Xs, Ds
                    Xi = Xn[:, i]
                return self.segment(X, t, tk, Xn, D)
            mode = ctx.mode
            f = self._chunks.get(mode)
            if f is None:
                f = self._chunks[mode] = FastFunction(ctx.fns[f"chunk_m{mode}"])
            bound = mode in self._bound_modes
            Xflat, Dflat = f(X, tk, self.h, *(() if bound else ctx.data))
            self._bound_modes.add(mode)
        else:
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
        candidates: list[tuple[str, str, np.ndarray, np.ndarray]] = []
        #: The length of the last step kept (shorter when it ends on a knot).
        h_last = h
        if ctx.cycle is not None:
            knot = self._knot(X, Xn, m)
            if knot is not None:
                # The step across the reference's knot ends on it: its state and
                # diagnostics are the shorter step's, and the chunk ends there.
                m, h_last = knot[0] + 1, knot[1]
                Xn, D = Xn[:, :m].copy(), D[:, :m].copy()
                Xk = X if m == 1 else Xn[:, m - 2]
                Xn[:, m - 1], D[:, m - 1] = ctx.step(Xk, float(tk[m - 1]), h_last)
                # On the knot exactly (not an ulp before it: the next step's stages
                # and its switches' location all in the next interval).
                Xn[self._tau_row, m - 1] = knot[2]
                n_rhs += 4
            guard, candidates = ctx.switch_flags(D[:, :m])
        else:
            guard = self.guard(D[:, :m])
        event = ctx.first_event(Xn[:, :m], D[:, :m], guard)
        if event is not None and event[1] == "slipped" and candidates:
            # A contact already below the minimum force at the sample lifts off there
            # (its foot's wrench leaves the cone as it does): the switch comes first.
            if any(now[event[0]] for _, _, _, now in candidates):
                event = (event[0], "impact")
        if event is None and h_last < h:
            seg = self.continued(X, tk, Xn, D, m)
            seg.t_end = float(tk[m - 1] + h_last)
            seg.n_rhs = n_rhs
            return seg
        if event is None:
            return self.continued(X, tk, Xn, D, m)
        k, kind = event
        at_start: list[tuple[str, str]] = []
        if kind == "impact" and ctx.cycle is not None:
            at_start = [(a, c) for a, c, _, now in candidates if now[k]]
        n_keep = k + (kind == "impact" and not at_start)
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
        if kind == "slipped":
            reason = ctx.slip_reason(D, k)
            seg.end, seg.message = "slipped", f"slipped at t = {tk[k]:.4f} s: {reason}"
            return seg
        if ctx.cycle is not None:
            hk = h_last if k == m - 1 else h
            return self._locate_switch(seg, X, tk, Xn, k, candidates, at_start, hk)
        # Locate the touchdown within step k.
        Xk = X if k == 0 else Xn[:, k - 1]
        tkk = float(tk[k])
        hs = self._rows[1]
        step = ctx.step
        calls = [0]

        def g(delta: float) -> float:
            calls[0] += 1
            return float(step(Xk, tkk, delta)[1][hs])

        from scipy.optimize import brentq  # imported when first needed (half a second)

        delta = brentq(g, 1e-15, h, xtol=ctx.settings.event_tol, rtol=4 * np.finfo(float).eps)
        seg.n_rhs += 4 * calls[0]
        seg.end = "impact"
        seg.X_end = step(Xk, tkk, delta)[0].copy()
        seg.t_end = float(tk[k] + delta)
        return seg

    def _steps_to_knot(self, X: np.ndarray) -> int | None:
        """How many steps from ``X`` reach the reference's next knot (the last one
        across it; a gait of several domains), or None without a knot ahead."""
        knots = self.ctx.data_dict.get("ref_knots")
        if knots is None:
            return None
        tau, h = float(X[self._tau_row]), self.h
        i = int(np.searchsorted(knots, tau + 1e-9 * h, side="right"))
        if i >= knots.size:
            return None
        return max(1, int(np.ceil((knots[i] - tau) / h)))

    def _knot(self, X: np.ndarray, Xn: np.ndarray, m: int) -> tuple[int, float, float] | None:
        """The first of a chunk's ``m`` steps (from ``X``, ending in ``Xn``) in which
        the phase reaches a knot of the reference (a gait of several domains: its
        accelerations and torques jump there, and an RK4 step across one is first
        order), the step's length to that knot and the knot; None without one."""
        knots = self.ctx.data_dict.get("ref_knots")
        if knots is None or m == 0:
            return None
        row, h = self._tau_row, self.h
        taus = np.concatenate([X[row : row + 1], Xn[row, : m - 1]])
        eps = 1e-9 * h
        nxt = np.searchsorted(knots, taus + eps, side="right")
        ahead = np.where(nxt < knots.size, knots[np.minimum(nxt, knots.size - 1)], np.inf)
        inside = ahead <= taus + h + eps
        if not inside.any():
            return None
        k = int(np.argmax(inside))
        return k, float(ahead[k] - taus[k]), float(ahead[k])

    def _locate_switch(
        self,
        seg: Segment,
        X: np.ndarray,
        tk: np.ndarray,
        Xn: np.ndarray,
        k: int,
        candidates: list[tuple[str, str, np.ndarray, np.ndarray]],
        at_start: list[tuple[str, str]],
        h: float,
    ) -> Segment:
        """The earliest switch of a hybrid gait's mode in step ``k`` (of length ``h``):
        a normal force already below the minimum at the step's start (a switch
        there), else the first crossing inside the step, located by Brent's method."""
        ctx = self.ctx
        assert ctx.cycle is not None
        Xk = X if k == 0 else Xn[:, k - 1]
        tkk = float(tk[k])
        ds = ctx.ds
        step = ctx.step
        calls = [0]
        best: tuple[float, str, str] | None = None
        if at_start:
            best = (0.0, *at_start[0])
        else:
            for kind, c, inside, _ in candidates:
                if not inside[k]:
                    continue
                i = ctx.cycle.watched.index(c)
                if kind == "touchdown":
                    row = ds["contact_height"].start + i
                    level = float(ctx.levels[i])
                else:
                    row = ds["contact_force_end"].start + 2 * i + 1
                    level = ctx.cycle.liftoff_level(ctx.mode, c)

                def g(delta: float, row: int = row, level: float = level) -> float:
                    calls[0] += 1
                    return float(step(Xk, tkk, delta)[1][row]) - level

                lo = 1e-15
                g_lo = g(lo)
                if kind == "touchdown" and ctx.at_level[i] and g_lo <= 0.0:
                    # From the height it lay on: where it is above that height inside
                    # the step (it rose first), if anywhere.
                    for d in h * 0.5 ** np.arange(1, 41):
                        g_d = g(d)
                        if g_d > 0.0:
                            lo, g_lo = float(d), g_d
                            break
                if g_lo <= 0.0:
                    # Crossed at once: the reference's acceleration jumps at the step's
                    # start (its end, where it continues along its tangent).
                    delta = 1e-15
                else:
                    from scipy.optimize import brentq

                    delta = brentq(
                        g, lo, h, xtol=ctx.settings.event_tol, rtol=4 * np.finfo(float).eps
                    )
                if best is None or delta < best[0]:
                    best = (delta, kind, c)
        assert best is not None
        delta, kind, c = best
        seg.n_rhs += 4 * calls[0]
        sw = ctx.cycle.resolve(ctx.mode, kind, c)
        t_end = float(tk[k] + delta)
        X_end = Xk.copy() if delta == 0.0 else step(Xk, tkk, delta)[0].copy()
        if delta == 0.0:
            self._take_sample(X_end, Xk, tkk, h)
        if sw is not None and sw.kind == "touchdown" and sw.reset == "impact":
            sw = self._strike(sw, X_end, t_end)
        if sw is None:
            seg.end = "fell"
            seg.X_end, seg.t_end = X_end, t_end
            seg.message = (
                f"fell at t = {t_end:.4f} s: {c} lost contact (its normal force reached the "
                f"minimum) and no contact is left on the ground"
                if kind == "liftoff"
                else f"fell at t = {t_end:.4f} s: {c} touched the ground, and the hybrid gait "
                f"has no domain for it"
            )
            return seg
        seg.end = "switch"
        seg.switch = sw
        seg.X_end, seg.t_end = X_end, t_end
        return seg

    def _take_sample(self, X_end: np.ndarray, Xk: np.ndarray, t: float, h: float) -> None:
        """A switch at the start of a step of length ``h`` from ``Xk`` that takes a
        controller's sample: the sample is taken (in ``X_end``, in place), as the
        step did when its command decided the switch. The command holds until the
        next sample, across the switch: the law, sampled in the mode before it, is
        not sampled again at once in the mode after it (where its command could
        decide the switch back: chatter at one instant)."""
        o = self.ctx.cl.offsets
        if "s_c" not in o:
            return
        Xs = self.ctx.step(Xk, t, h)[0]
        sc = o["s_c"].start
        if Xs[sc] != h or Xk[sc] == 0.0:
            return  # no sample at the step's start
        for name in ("u_held", "z", "x_meas", "buf", "rng"):
            if name in o:
                X_end[o[name]] = Xs[o[name]]
        X_end[sc] = 0.0

    def _strike(self, sw: Switch, X: np.ndarray, t: float) -> Switch:
        """A touchdown's switch, checked: an impact into contacts that are not all on
        the ground (a sole that strikes tilted: the heel first, the toe above
        the ground) is an impact into the touching contact alone, with the
        switch's relabelling, where the gait has that domain (the foot then
        rolls down); the planned switch otherwise."""
        ctx = self.ctx
        cyc = ctx.cycle
        assert cyc is not None
        alone = cyc.alone(ctx.mode, sw)
        if alone is None:
            return sw
        hts = ctx.diagnostics_at(X, t)[ctx.ds["contact_height"]]
        if all(
            abs(hts[cyc.watched.index(c)]) <= STRIKE_TOL for c in cyc.new_contacts(ctx.mode, sw)
        ):
            return sw
        return alone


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
        # Imported when first needed: scipy.integrate takes half a second to import.
        from scipy.integrate import solve_ivp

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
