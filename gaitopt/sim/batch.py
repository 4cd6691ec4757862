"""Many independent closed-loop runs at once: ``rollouts(model, reference, runs)``.

A :class:`Rollout` is one run: a controller, disturbances, faults, initial
states, a duration and a ``label`` (the scenario's parameters, carried into
the output table). :func:`rollouts` evaluates many of them and returns a
:class:`RolloutResult`: one row per run, in the order of ``runs``, with the
label, the run's status and message and its metrics.

How the runs are evaluated
--------------------------
Runs are grouped by the structure of their closed loop
(:func:`~gaitopt.sim.closed_loop.structure_key`: the controller's type, the
kinds of disturbances and faults, not their numbers), so runs that differ in
gains, amplitudes, onsets, fault sizes or push forces share one compiled
loop. A group advances in lock-step rounds over a window of at most
``batch_size`` active runs: one call of the group's compiled chunk function,
mapped over the window (CasADi's ``map`` with ``threads`` threads), computes
the next ``chunk`` RK4 steps of every active run; the event checks of the
round run vectorised across the window, and each run's chunk then becomes a
segment of its own loop exactly as in :func:`~gaitopt.sim.simulation.simulate`:
the same :meth:`~gaitopt.sim.integrators.FixedStepRK4.segment` (touchdown
located by Brent's method, falls, divergence) and the same
:class:`~gaitopt.sim.simulation.RunLoop` (impacts, statuses). A run's samples
are therefore those of ``simulate`` with the same parameters, to the bit.
A finished run leaves the window, the next run of the group enters it.
A reference whose numbers change at impacts
(:attr:`~gaitopt.sim.reference.Reference.switching`, e.g.
:class:`gaitopt.library.LibraryReference`) is refused with a
:class:`ValueError`: a window writes its runs' numbers into the mapped
chunk's inputs when the window changes, not at a run's impacts; run such
references with :func:`~gaitopt.sim.simulate`.
The runs walk the point foot only: a gait of several contact domains (or its
reference) and a run's ``hybrid`` or ``cycle`` option are refused with a
:class:`ValueError` naming it; run those with :func:`~gaitopt.sim.simulate`.

Memory
------
Only the runs in the window hold samples. When a run ends, its
:class:`~gaitopt.sim.simulation.SimResult` (identical to ``simulate``'s but
for the timing in ``info``) is reduced to its metrics and dropped, unless
``keep=True``. A 10 s run at 1 kHz holds about ``10,000 x (n_X + n_d)``
numbers: 5 MB for the five-link walker with computed torque, 15 MB with the
recurrent network's 110 states, so the default window of 32 runs stays
under 0.5 GB. With the default metrics and without ``keep`` a run records
only the rows the metrics read (times, robot state, torques, tracking
error: about 2 MB) in sample arrays reused from run to run, and its
result (reduced to those, without ``info``) skips the signal ``delta``;
its row is the same to the bit.
"""

from __future__ import annotations

import csv
import inspect
import io
import math
import os
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from .._util import atomic
from .._util.processes import exit_with_parent
from .._util.progress import Progress, line_sink
from .._util.validate import WrongType, integer, is_number, number, show
from ..controllers.base import Controller
from ..model.biped import BipedModel
from ..optim.gait import Gait
from .closed_loop import ClosedLoop, closed_loop
from .disturbances import Disturbance, ParameterFault
from .integrators import FixedStepRK4
from .metrics import tracking_metrics
from .reference import Reference, reference_from_gait
from .settings import SimSettings
from .simulation import RunLoop, SimResult, _check_run, _check_z0, _info, gait_hybrid

__all__ = ["Rollout", "RolloutResult", "rollouts"]

#: How the workers run: threads of the mapped chunk, or forked processes.
_PARALLEL = ("auto", "processes", "threads")
#: Columns of every row besides the label and the metrics.
_RESERVED = ("status", "message")


def _label_value(key: str, v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if is_number(v):
        return float(v)
    if isinstance(v, str):
        return v
    raise WrongType(f"label[{key!r}]: expected a str, bool, int or float, got {type(v).__name__}")


def _state(name: str, value: Any) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise WrongType(f"{name}: expected an array of numbers, got {type(value).__name__}")
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf" or arr.ndim != 1:
        raise WrongType(f"{name}: expected a 1-D array of numbers, got {arr.dtype} {arr.shape}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite numbers")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, init=False, eq=False)
class Rollout:
    """One closed-loop run of :func:`rollouts`.

    Parameters
    ----------
    controller : Controller or None
        ``None`` for a passive robot.
    t_final : float
        Duration of the run, s (> 0).
    disturbances : sequence of Disturbance
    faults : sequence of ParameterFault
    x0 : array, optional
        Initial robot state ``(q, dq)``; default: the reference gait's.
    z0 : array, optional
        Initial controller states; default: the controller's.
    max_steps : int, optional
        Stop after this many impacts (>= 1; default: the settings').
    label : mapping, optional
        The run's scenario parameters (``str`` keys; ``str``, ``bool``,
        ``int`` or ``float`` values), the first columns of its row.
    **extra
        Further options of :func:`~gaitopt.sim.closed_loop.closed_loop`,
        passed through as keywords when not ``None``.
    """

    controller: Controller | None
    t_final: float
    disturbances: tuple[Disturbance, ...]
    faults: tuple[ParameterFault, ...]
    x0: np.ndarray | None
    z0: np.ndarray | None
    max_steps: int | None
    label: Mapping[str, Any]
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        controller: Controller | None,
        t_final: float = 10.0,
        *,
        disturbances: Sequence[Disturbance] = (),
        faults: Sequence[ParameterFault] = (),
        x0: Any = None,
        z0: Any = None,
        max_steps: int | None = None,
        label: Mapping[str, Any] | None = None,
        **extra: Any,
    ) -> None:
        s = object.__setattr__
        if controller is not None and not isinstance(controller, Controller):
            raise WrongType(f"controller: expected a Controller, got {type(controller).__name__}")
        s(self, "controller", controller)
        try:
            s(self, "t_final", number("t_final", t_final, lo=0.0, lo_open=True))
        except (TypeError, ValueError):
            raise ValueError(f"t_final: must be a finite number > 0, got {show(t_final)}") from None
        for name, value, kind in (
            ("disturbances", disturbances, Disturbance),
            ("faults", faults, ParameterFault),
        ):
            if not isinstance(value, (list, tuple)):
                raise WrongType(f"{name}: expected a list or tuple, got {type(value).__name__}")
            for i, v in enumerate(value):
                if not isinstance(v, kind):
                    raise WrongType(f"{name}[{i}]: expected a {kind.__name__}, got {show(v)}")
            s(self, name, tuple(value))
        s(self, "x0", _state("x0", x0))
        s(self, "z0", _state("z0", z0))
        s(self, "max_steps", None if max_steps is None else integer("max_steps", max_steps, lo=1))
        if label is None:
            label = {}
        if not isinstance(label, Mapping):
            raise WrongType(f"label: expected a mapping, got {type(label).__name__}")
        lab = {}
        for k, v in label.items():
            if not isinstance(k, str):
                raise WrongType(f"label: keys must be str, got {show(k)}")
            if k in _RESERVED:
                raise ValueError(f"label[{k!r}]: the names {', '.join(_RESERVED)} are reserved")
            lab[k] = _label_value(k, v)
        s(self, "label", MappingProxyType(lab))
        s(self, "extra", MappingProxyType({k: v for k, v in extra.items() if v is not None}))

    @property
    def event_time(self) -> float:
        """When the first disturbance or fault begins: its first breakpoint
        (``inf`` for none)."""
        times = [b for d in self.disturbances for b in d.breakpoints()]
        times += [b for f in self.faults for b in f.breakpoints()]
        return min(times) if times else math.inf

    def __repr__(self) -> str:
        lab = ", ".join(f"{k}={v!r}" for k, v in self.label.items())
        return f"Rollout({self.controller!r}, t_final={self.t_final}, label={{{lab}}})"


@dataclass(frozen=True, eq=False)
class RolloutResult:
    """The outcome of :func:`rollouts`.

    Attributes
    ----------
    rows : tuple of dict
        One per run, in the order of the runs: the label's fields, ``status``
        and ``message`` (see :mod:`gaitopt.sim.settings`), and the metrics.
    columns : tuple of str
        The rows' keys, in table order.
    info : dict
        ``wall`` (s), ``runs_per_s``, ``build`` (compilation, s),
        ``compiled_time`` (s in the compiled chunk calls, summed over the
        workers; the rest of ``wall`` is Python), ``rounds``, ``groups``
        (runs per closed-loop structure), ``threads``, ``parallel``,
        ``batch_size``, ``chunk``, ``h``.
    results : tuple of SimResult or None
        Every run's full result, in order, with ``keep=True``.
    """

    rows: tuple[dict[str, Any], ...]
    columns: tuple[str, ...]
    info: dict[str, Any]
    results: tuple[SimResult, ...] | None = None

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def statuses(self) -> dict[str, int]:
        """How many runs ended with each status."""
        out: dict[str, int] = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out

    def column(self, name: str) -> list[Any]:
        """One column's values (``None`` where a row lacks it)."""
        if name not in self.columns:
            raise KeyError(f"name: no column {name!r}; columns: {', '.join(self.columns)}")
        return [r.get(name) for r in self.rows]

    def records(self) -> np.ndarray:
        """The rows as a numpy structured array (numbers as ``float64`` with NaN
        for missing values, bools as ``bool``, the rest as text)."""
        dtypes = []
        cols = []
        for name in self.columns:
            vals = self.column(name)
            present = [v for v in vals if v is not None]
            if present and all(isinstance(v, bool) for v in vals):
                dtypes.append((name, "?"))
                cols.append(vals)
            elif (
                present
                and all(isinstance(v, (int, np.integer)) for v in vals)
                and not any(isinstance(v, bool) for v in vals)
            ):
                dtypes.append((name, "i8"))
                cols.append(vals)
            elif all(v is None or (is_number(v) and not isinstance(v, bool)) for v in vals):
                dtypes.append((name, "f8"))
                cols.append([math.nan if v is None else float(v) for v in vals])
            else:
                text = ["" if v is None else str(v) for v in vals]
                dtypes.append((name, f"U{max([1, *map(len, text)])}"))
                cols.append(text)
        out = np.empty(len(self.rows), dtype=dtypes)
        for (name, _), c in zip(dtypes, cols, strict=True):
            out[name] = c
        return out

    def to_dataframe(self) -> Any:
        """The rows as a :class:`pandas.DataFrame` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                "to_dataframe: needs pandas (pip install pandas); records() gives a numpy "
                "structured array without it"
            ) from None
        return pd.DataFrame.from_records(list(self.rows), columns=list(self.columns))

    def csv(self) -> str:
        """The rows as CSV text with a header line (floats written exactly)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        for r in self.rows:
            w.writerow(
                [
                    "" if r.get(c) is None else (repr(v) if isinstance(v := r[c], float) else v)
                    for c in self.columns
                ]
            )
        return buf.getvalue()

    def save_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`csv` to ``path`` atomically; returns the path."""
        return atomic.write_text(path, self.csv())


# ---------------------------------------------------------------- the runner
class _Prepared:
    """One run, checked, with its closed loop."""

    __slots__ = ("cl", "event_time", "index", "reference", "run", "settings", "x0", "z0")

    def __init__(
        self,
        index: int,
        run: Rollout,
        cl: ClosedLoop,
        reference: Reference | None,
        settings: SimSettings,
        x0: np.ndarray,
        z0: np.ndarray | None,
    ) -> None:
        self.index = index
        self.run = run
        self.cl = cl
        self.reference = reference
        self.settings = settings
        self.x0 = x0
        self.z0 = z0
        self.event_time = run.event_time


class _Mapped:
    """A group's chunk function mapped over ``n`` runs (``f``, from
    :meth:`~gaitopt.sim.closed_loop.LoopStructure.mapped_chunk`), on
    preallocated buffers."""

    def __init__(self, f: ca.Function, n: int) -> None:
        self.f = f
        self.n = n
        self._buf, self._run = f.buffer()
        self.ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.ins):
            self._buf.set_arg(i, memoryview(a))  # type: ignore[arg-type]  # numpy's buffer
        for i, a in enumerate(self.outs):
            self._buf.set_res(i, memoryview(a))  # type: ignore[arg-type]  # numpy's buffer

    def __call__(self) -> None:
        self._run()


_Entry = tuple[_Prepared, RunLoop, list[np.ndarray], float]


class _Lane:
    """A window of active runs and the state of its round in flight."""

    def __init__(self) -> None:
        self.active: list[_Entry] = []
        self.changed = True
        self.mapped: _Mapped | None = None
        self.tks: list[np.ndarray] = []


class _Group:
    """The runs of one closed-loop structure, advanced in lock-step rounds.

    With ``threads > 1`` the window is split into two lanes in a pipeline:
    while one lane's compiled chunk call runs in a background thread (the
    call releases the GIL; its map uses ``threads - 1`` threads), the main
    thread processes the other lane's previous chunk.
    """

    def __init__(
        self,
        runs: list[_Prepared],
        fns: dict[str, ca.Function],
        build: float,
        threads: int,
        batch_size: int,
        finish: Callable[[_Prepared, RunLoop, float, float], None],
        metrics_only: bool = False,
    ) -> None:
        self.runs = runs
        #: The runs keep only what the default metrics read, in sample arrays
        #: reused from run to run (touching fresh memory is not free).
        self.metrics_only = metrics_only
        self._pool: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.fns = fns
        self.build = build
        self.threads = threads
        self.batch_size = batch_size
        self.finish = finish
        self._mapped: dict[tuple[int, int], _Mapped] = {}
        #: Seconds in the compiled chunk calls, and rounds.
        self.c_time = 0.0
        self.rounds = 0

    def mapped(self, lane: int, n: int, cap: int) -> _Mapped:
        """The lane's mapped chunk for ``n`` active runs: of ``n`` rounded up to
        a power of two (at most ``cap``, the lane's size), so that a draining
        window makes a few mapped functions (and output buffers), not one per
        size; the extra slots compute copies of the first run, ignored."""
        size = _map_size(n, cap)
        m = self._mapped.get((lane, size))
        if m is None:
            threads = self.threads if self.threads == 1 else self.threads - 1
            p = self.runs[0]
            f = p.cl.loop.mapped_chunk(p.settings.chunk, size, min(threads, size))
            m = self._mapped[lane, size] = _Mapped(f, size)
        return m

    def _refill(self, lane: _Lane, queue: deque[_Prepared], size: int) -> None:
        while queue and len(lane.active) < size:
            p = queue.popleft()
            t0 = time.perf_counter()
            loop = RunLoop(
                p.cl,
                p.settings,
                self.fns,
                p.x0,
                p.z0,
                p.run.t_final,
                metrics_only=self.metrics_only,
                buffers=self._pool.pop() if self._pool else None,
            )
            if loop.done:
                self._finish(p, loop, t0)
                continue
            lane.active.append((p, loop, loop.ctx.data, t0))
            lane.changed = True

    def _retire(self, lane: _Lane) -> None:
        still = []
        for entry in lane.active:
            if entry[1].done:
                self._finish(entry[0], entry[1], entry[3])
                lane.changed = True
            else:
                still.append(entry)
        lane.active = still

    def _finish(self, p: _Prepared, loop: RunLoop, t0: float) -> None:
        self.finish(p, loop, self.build, t0)
        if self.metrics_only:
            # The default metrics keep no reference to the samples.
            self._pool.append(loop.book.buffers())

    def run(self) -> None:
        queue = deque(self.runs)
        if self.threads == 1 or len(self.runs) == 1:
            lane = _Lane()
            while True:
                self._refill(lane, queue, self.batch_size)
                if not lane.active:
                    return
                self._prepare(lane, 0, self.batch_size)
                self._call(lane)
                self._process(lane)
                self._retire(lane)
        from concurrent.futures import Future, ThreadPoolExecutor

        lanes = (_Lane(), _Lane())
        size = max(1, self.batch_size // 2)
        pending: tuple[_Lane, Future[None]] | None = None
        with ThreadPoolExecutor(1, thread_name_prefix="gaitopt-rollouts") as pool:
            i = 0
            while True:
                lane = lanes[i]
                self._refill(lane, queue, size)
                fut = None
                if lane.active:
                    self._prepare(lane, i, size)
                    fut = pool.submit(self._call, lane)
                if pending is not None:
                    done_lane, done_fut = pending
                    done_fut.result()
                    self._process(done_lane)
                    self._retire(done_lane)
                pending = None if fut is None else (lane, fut)
                if pending is None and not queue and not any(ln.active for ln in lanes):
                    return
                i = 1 - i

    def _prepare(self, lane: _Lane, index: int, cap: int) -> None:
        """Write the lane's states, times (and, when it changed, numbers) into
        the input buffers of its mapped chunk (the extra slots: the first run's)."""
        active = lane.active
        n = len(active)
        mp = lane.mapped = self.mapped(index, n, cap)
        integ0 = _rk4(active[0][1])
        n_X = integ0.ctx.cl.n_X
        chunk = integ0.chunk
        Xin, tin, hin, *din = mp.ins
        pad = range(n, mp.n)
        if lane.changed:
            hin[:] = integ0.h
            for j, (_, _, data, _) in enumerate(active):
                for buf, d in zip(din, data, strict=True):
                    k = d.size
                    buf[j * k : (j + 1) * k] = d
            for j in pad:
                for buf, d in zip(din, active[0][2], strict=True):
                    k = d.size
                    buf[j * k : (j + 1) * k] = d
            lane.changed = False
        lane.tks = []
        for j, (_, loop, _, _) in enumerate(active):
            Xin[j * n_X : (j + 1) * n_X] = loop.X
            tk = _rk4(loop).times(loop.t)
            tin[j * chunk : (j + 1) * chunk] = tk
            lane.tks.append(tk)
        for j in pad:
            Xin[j * n_X : (j + 1) * n_X] = Xin[:n_X]
            tin[j * chunk : (j + 1) * chunk] = tin[:chunk]

    def _call(self, lane: _Lane) -> None:
        """The compiled chunk of every run of the lane (thread-safe: own buffers)."""
        assert lane.mapped is not None
        tc = time.perf_counter()
        lane.mapped()
        self.c_time += time.perf_counter() - tc
        self.rounds += 1

    def _process(self, lane: _Lane) -> None:
        """Turn each run's chunk into a segment of its loop."""
        active, tks = lane.active, lane.tks
        assert lane.mapped is not None
        n = len(active)
        loop0 = active[0][1]
        integ0 = _rk4(loop0)
        ctx0 = loop0.ctx
        n_X, n_d = ctx0.cl.n_X, ctx0.n_d
        chunk = integ0.chunk
        Xflat, Dflat = lane.mapped.outs
        size = lane.mapped.n
        Xo = Xflat.reshape((n_X, chunk, size), order="F")[:, :, :n]  # (row, step, run)
        Do = Dflat.reshape((n_d, chunk, size), order="F")[:, :, :n]
        # The event checks of the whole window at once: the same predicates as
        # FixedStepRK4.segment for falls and touchdowns, and for non-finite
        # values a conservative one (a sum is finite only if every term is;
        # an overflow only sends a run through segment). The runs with a
        # possible event in their valid steps go through segment(), which
        # decides; the others are continued directly.
        Dv = Do.transpose(0, 2, 1)
        with np.errstate(invalid="ignore", over="ignore"):
            bad = ~np.isfinite(Xo.sum(axis=0).T + Do.sum(axis=0).T)
        lost, falls = ctx0.fall_flags(Dv)
        ev = bad | lost | falls | integ0.guard(Dv)
        ms = np.array([_rk4(e[1]).n_valid(tk) for e, tk in zip(active, tks, strict=True)])
        ev &= np.arange(chunk)[None, :] < ms[:, None]
        has_event = np.any(ev, axis=1)
        for j, (_, loop, _, _) in enumerate(active):
            integ = _rk4(loop)
            # Each run's block is contiguous in the mapped outputs (views: the
            # run's loop copies the samples it keeps, before the next call).
            Xn = Xflat[j * n_X * chunk : (j + 1) * n_X * chunk].reshape(n_X, chunk, order="F")
            D = Dflat[j * n_d * chunk : (j + 1) * n_d * chunk].reshape(n_d, chunk, order="F")
            if has_event[j]:
                seg = integ.segment(loop.X, loop.t, tks[j], Xn, D)
            else:
                seg = integ.continued(loop.X, tks[j], Xn, D, int(ms[j]))
            loop.feed(seg)


def _map_size(n: int, cap: int) -> int:
    """The mapped chunk's size for ``n`` active runs in a lane of ``cap``."""
    return min(cap, 1 << (n - 1).bit_length())


def _rk4(loop: RunLoop) -> FixedStepRK4:
    """The run's integrator, the fixed-step RK4 one."""
    integ = loop.integ
    assert isinstance(integ, FixedStepRK4)  # rollouts checks settings.integrator
    return integ


def _default_threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _can_fork() -> bool:
    import multiprocessing

    return "fork" in multiprocessing.get_all_start_methods()


#: The options of a hybrid run, which the batched runs do not take (they walk the
#: point foot only).
_HYBRID = ("cycle", "hybrid")
_HYBRID_NOTE = (
    "gaits of several contact domains are not supported by rollouts (the batched runs "
    "walk the point foot only); run each with gaitopt.simulate, which steps through "
    "the domains"
)


def _closed_loop_options() -> set[str] | None:
    """The keyword options of closed_loop beyond the parts (None: any keyword)."""
    params = inspect.signature(closed_loop).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return None
    return set(params) - {"model", "controller", "reference", "disturbances", "faults", *_HYBRID}


class _Job:
    """What every worker needs to finish runs: the model and the metrics."""

    def __init__(
        self,
        model: BipedModel,
        metrics: Callable[[SimResult], Mapping[str, Any]] | None,
        steps_required: int | None,
        keep: bool,
        progress: Callable[[str], None] | None,
        n_runs: int,
        t_start: float,
    ) -> None:
        self.model = model
        self.metrics = metrics
        self.steps_required = steps_required
        self.keep = keep
        self.progress = progress
        self.n_runs = n_runs
        self.t_start = t_start
        self.outcomes: list[tuple[int, dict[str, Any], SimResult | None, list[str]]] = []
        self.every = max(1, n_runs // 20)
        self.share = 1
        self.c_time = 0.0
        self.rounds = 0

    def execute(
        self,
        compiled: list[tuple[list[_Prepared], dict[str, ca.Function], float]],
        threads: int,
        batch_size: int,
    ) -> list[tuple[int, dict[str, Any], SimResult | None, list[str]]]:
        """Run the groups; the outcomes ``(index, row, result or None, metric names)``."""
        self.outcomes = []
        for members, fns, build in compiled:
            g = _Group(
                members,
                fns,
                build,
                threads,
                batch_size,
                self.finish,
                metrics_only=self.metrics is None and not self.keep,
            )
            g.run()
            self.c_time += g.c_time
            self.rounds += g.rounds
        return self.outcomes

    def finish(self, p: _Prepared, loop: RunLoop, build: float, t0: float) -> None:
        """A run ended: its result, then its row."""
        t1 = time.perf_counter()
        # The default metrics do not use the signal delta: without keep it is
        # not computed.
        out = loop.collect(build, t1 - t0 + build, delta=self.keep or self.metrics is not None)
        r = p.run
        if loop.metrics_only:
            # Reduced to the default metrics at once: no info to describe it.
            for k in ("build_time", "run_time", "rhs_evaluations"):
                out.pop(k)
            info: dict[str, Any] = {"label": dict(r.label)}
        else:
            info = _info(
                self.model,
                r.controller,
                p.reference,
                p.settings,
                r.t_final,
                r.disturbances,
                r.faults,
                "custom" if r.disturbances or r.faults else "nominal",
                out,
                plant=r.extra.get("plant"),
                build=0.0,
                wall=t1 - t0,
                compiled=p.cl.is_compiled,
                cl_key=p.cl.structure(),
            )
            info["label"] = dict(r.label)
        result = SimResult(info=info, **out)
        row: dict[str, Any] = dict(r.label)
        row["status"], row["message"] = result.status, result.message
        try:
            if self.metrics is not None:
                m = dict(self.metrics(result))
            else:
                m = _default_metrics(result, self.model, p, self.steps_required)
        except Exception as exc:
            raise RuntimeError(f"metrics: failed on runs[{p.index}] ({r!r}): {exc}") from exc
        for k, v in m.items():
            if k in row:
                raise ValueError(
                    f"metrics: the metric {k!r} of runs[{p.index}] clashes with a column"
                )
            row[k] = v
        self.outcomes.append((p.index, row, result if self.keep else None, list(m)))
        done = len(self.outcomes)
        if self.progress is not None and (
            done % self.every == 0 or done * self.share >= self.n_runs
        ):
            el = time.perf_counter() - self.t_start
            who = "" if self.share == 1 else f" (one of {self.share} workers)"
            self.progress(
                f"rollouts: {done}/{self.n_runs // self.share} runs{who}, {done / el:.1f} runs/s"
            )


#: The job of the forked workers (inherited, never pickled).
_FORKED: tuple[_Job, list[Any], int, int] | None = None


def _forked_worker(
    w: int,
) -> tuple[list[tuple[int, dict[str, Any], SimResult | None, list[str]]], float, int]:
    assert _FORKED is not None
    job, compiled, workers, batch_size = _FORKED
    job.share = workers
    share = [(members[w::workers], fns, build) for members, fns, build in compiled]
    out = job.execute([c for c in share if c[0]], 1, batch_size)
    return out, job.c_time, job.rounds


def _in_processes(
    job: _Job,
    compiled: list[tuple[list[_Prepared], dict[str, ca.Function], float]],
    workers: int,
    batch_size: int,
) -> list[tuple[int, dict[str, Any], SimResult | None, list[str]]]:
    """Split every group's runs over forked worker processes (interleaved)."""
    import multiprocessing

    global _FORKED
    _FORKED = (job, compiled, workers, batch_size)
    try:
        with multiprocessing.get_context("fork").Pool(
            workers, initializer=exit_with_parent, initargs=(os.getpid(),)
        ) as pool:
            parts = pool.map(_forked_worker, range(workers))
    finally:
        _FORKED = None
    job.c_time = sum(p[1] for p in parts)
    job.rounds = sum(p[2] for p in parts)
    return [o for part in parts for o in part[0]]


def rollouts(
    model: BipedModel,
    reference: Reference | Gait | None,
    runs: Sequence[Rollout],
    *,
    settings: SimSettings | None = None,
    threads: int | None = None,
    batch_size: int = 32,
    metrics: Callable[[SimResult], Mapping[str, Any]] | None = None,
    steps_required: int | None = None,
    keep: bool = False,
    progress: Progress = False,
    parallel: str = "auto",
) -> RolloutResult:
    """Evaluate many closed-loop runs with compiled, batched RK4 (see the module docstring).

    Parameters
    ----------
    model : BipedModel
        The robot (and the controllers' nominal model).
    reference : Reference or Gait or None
        What the controllers track (a Gait becomes its default reference);
        also the default initial state. Not a switching reference (see the
        module docstring).
    runs : sequence of Rollout
        The runs (at least one).
    settings : SimSettings, optional
        Shared by every run (``integrator="rk4"`` only); a run's
        ``max_steps`` overrides the settings'.
    threads : int, optional
        Threads of the mapped chunk function (>= 1; default: the CPUs this
        process may use).
    batch_size : int
        Runs advanced together per structure (>= 1; the window whose samples
        are held in memory).
    metrics : callable, optional
        ``metrics(result) -> dict`` of a finished run's (the run's label is
        ``result.info["label"]``)
        :class:`~gaitopt.sim.simulation.SimResult`. Default:
        :func:`~gaitopt.sim.metrics.tracking_metrics` with the run's first
        disturbance or fault breakpoint as the event time (only ``walked``
        and ``steps`` for a run without a controller).
    steps_required : int, optional
        Steps for the default metrics' ``walked`` (>= 1; default: the run's
        ``max_steps``, else 1).
    keep : bool
        Keep every run's full result (``RolloutResult.results``).
    progress : bool or callable
        A line about every twentieth of the runs done (``rollouts: 40/200 runs,
        12.5 runs/s``): on standard error for ``True``, to a callable
        (:mod:`gaitopt._util.progress`).
    parallel : {"auto", "processes", "threads"}
        ``"processes"``: every group's runs split over ``threads`` forked
        worker processes, each running its share serially (POSIX only; a
        ``metrics`` callable runs in the workers); ``"threads"``: one
        process, the window split into two lanes in a pipeline, one lane's
        compiled chunk call (which releases the GIL; mapped over
        ``threads - 1`` threads) running while the main thread processes
        the other lane's chunk; ``"auto"`` (default): processes where the
        platform can fork, else threads. Processes spread the Python part
        of the runs (event handling, impacts, metrics: about half of a
        run's time) over the cores too.

    Returns
    -------
    RolloutResult
        One row per run, in order; a run that falls or diverges is a row
        with that status and its message.
    """
    t_start = time.perf_counter()
    if not isinstance(model, BipedModel):
        raise WrongType(f"model: expected a BipedModel, got {type(model).__name__}")
    hybrid = gait_hybrid(reference)
    if hybrid is not None:
        domains = ", ".join(d.name for d in hybrid.domains)
        raise ValueError(f"reference: a gait of the domains {domains}: {_HYBRID_NOTE}")
    if isinstance(reference, Gait):
        reference = reference_from_gait(model, reference)
    if reference is not None and not isinstance(reference, Reference):
        raise WrongType(f"reference: expected a Reference or Gait, got {type(reference).__name__}")
    if reference is not None and np.asarray(reference.x0).size != model.nx:
        raise ValueError(
            f"reference: its states have {np.asarray(reference.x0).size} entries, the model "
            f"{model.nx} (a reference of another model)"
        )
    if reference is not None and reference.switching:
        raise ValueError(
            f"reference: a {type(reference).__name__} changes its numbers at impacts, which "
            "the batched runs do not support (a window's numbers change when runs enter it); "
            "run each with gaitopt.simulate"
        )
    if not isinstance(runs, (list, tuple)):
        raise WrongType(f"runs: expected a list or tuple of Rollout, got {type(runs).__name__}")
    if not runs:
        raise ValueError("runs: give at least one Rollout")
    for i, r in enumerate(runs):
        if not isinstance(r, Rollout):
            raise WrongType(f"runs[{i}]: expected a Rollout, got {type(r).__name__}")
    if settings is None:
        settings = SimSettings()
    if not isinstance(settings, SimSettings):
        raise WrongType(f"settings: expected a SimSettings, got {type(settings).__name__}")
    if settings.integrator != "rk4":
        raise ValueError(
            f"settings.integrator: rollouts run fixed-step RK4 only ('rk4'), got "
            f"{settings.integrator!r}"
        )
    threads = _default_threads() if threads is None else integer("threads", threads, lo=1)
    batch_size = integer("batch_size", batch_size, lo=1)
    if metrics is not None and not callable(metrics):
        raise WrongType(f"metrics: expected a callable, got {type(metrics).__name__}")
    if steps_required is not None:
        steps_required = integer("steps_required", steps_required, lo=1)
    if not isinstance(keep, bool):
        raise WrongType(f"keep: expected a bool, got {type(keep).__name__}")
    if not (isinstance(progress, bool) or callable(progress)):
        raise WrongType(f"progress: expected a bool or a callable, got {type(progress).__name__}")
    say = line_sink(progress)
    if parallel not in _PARALLEL:
        raise ValueError(f"parallel: must be one of {', '.join(_PARALLEL)}, got {show(parallel)}")
    if parallel == "auto":
        parallel = "processes" if _can_fork() else "threads"
    elif parallel == "processes" and not _can_fork():
        raise ValueError("parallel: 'processes' needs the fork start method; use 'threads'")
    options = _closed_loop_options()

    # Check every run and build its closed loop before running any.
    prepared: list[_Prepared] = []
    groups: dict[str, list[_Prepared]] = {}
    # A controller shared by many runs is bound to the reference once (fitting
    # a network's centres to the gait takes milliseconds).
    bound: dict[tuple[int, int], Controller] = {}
    for i, r in enumerate(runs):
        hybrid_options = [k for k in _HYBRID if k in r.extra]
        if hybrid_options:
            raise ValueError(f"runs[{i}].{hybrid_options[0]}: {_HYBRID_NOTE}")
        if options is not None:
            unknown = sorted(set(r.extra) - options)
            if unknown:
                raise WrongType(
                    f"runs[{i}].{unknown[0]}: closed_loop has no option {unknown[0]!r}"
                    + (f" (its options: {', '.join(sorted(options))})" if options else "")
                )
        s = settings if r.max_steps is None else replace(settings, max_steps=r.max_steps)
        try:
            ref, _, x0 = _check_run(model, r.controller, reference, r.x0, r.t_final, s)
            ctrl = r.controller
            if ctrl is not None:
                b = bound.get((id(ctrl), id(ref)))
                if b is None:
                    b = bound[id(ctrl), id(ref)] = ctrl.bind(model, ref)
                ctrl = b
            cl = ClosedLoop(model, ctrl, ref, r.disturbances, r.faults, bind=False, **r.extra)
            z0 = _check_z0(cl, r.z0)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"runs[{i}].{exc}") from None
        p = _Prepared(i, r, cl, ref, s, x0, z0)
        prepared.append(p)
        groups.setdefault(cl.structure(), []).append(p)

    n_runs = len(prepared)
    build_total = 0.0
    compiled = []
    for members in groups.values():
        t0 = time.perf_counter()
        fns = members[0].cl.compiled(settings.chunk)
        build = time.perf_counter() - t0
        build_total += build
        compiled.append((members, fns, build))
    job = _Job(model, metrics, steps_required, keep, say, n_runs, t_start)
    workers = min(threads, n_runs) if parallel == "processes" else threads
    if parallel == "processes" and workers > 1:
        # The mapped chunks the workers will use, built once here (and kept
        # with the structure) rather than in every worker.
        for members, _, _ in compiled:
            window = min(batch_size, math.ceil(len(members) / workers))
            for size in {_map_size(k, batch_size) for k in range(1, window + 1)}:
                members[0].cl.loop.mapped_chunk(settings.chunk, size)
        outcomes = _in_processes(job, compiled, workers, batch_size)
    else:
        outcomes = job.execute(compiled, threads if parallel == "threads" else 1, batch_size)
    rows: list[dict[str, Any] | None] = [None] * n_runs
    kept: list[SimResult | None] = [None] * n_runs
    metric_names: dict[str, None] = {}
    for i, row, result, names in outcomes:
        rows[i], kept[i] = row, result
        for k in names:
            metric_names.setdefault(k)
    wall = time.perf_counter() - t_start
    columns: dict[str, None] = {}
    for r in runs:
        for k in r.label:
            columns.setdefault(k)
    for k in (*_RESERVED, *metric_names):
        columns.setdefault(k)
    info = {
        "wall": wall,
        "runs_per_s": n_runs / wall if wall > 0 else math.inf,
        "build": build_total,
        "compiled_time": job.c_time,
        "rounds": job.rounds,
        "groups": [len(m) for m in groups.values()],
        "threads": threads,
        "parallel": "serial" if threads == 1 or workers == 1 else parallel,
        "batch_size": batch_size,
        "chunk": settings.chunk,
        "h": settings.h,
    }
    return RolloutResult(
        rows=tuple(r for r in rows if r is not None),
        columns=tuple(columns),
        info=info,
        results=tuple(k for k in kept if k is not None) if keep else None,
    )


def _default_metrics(
    result: SimResult, model: BipedModel, p: _Prepared, steps_required: int | None
) -> dict[str, Any]:
    steps = steps_required
    if steps is None:
        steps = p.settings.max_steps if p.settings.max_steps is not None else 1
    if "signal_y" not in result.signals:
        return {"walked": bool(result.success and result.n_steps >= steps), "steps": result.n_steps}
    return tracking_metrics(result, model, event_time=p.event_time, steps_required=steps)
