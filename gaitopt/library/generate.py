"""Generate a gait library: every grid point solved, by continuation, into a library folder.

:func:`generate` splits the grid into continuation chains
(:meth:`~gaitopt.library.grid.Grid.chains`), runs the chains in parallel on
an executor (:mod:`gaitopt.library.executors`), and streams every result back
to one writer that commits it to the library
(:mod:`gaitopt.library.store`). Within a chain each point starts from a
prediction along the chain (:class:`gaitopt.optim.continuation.Continuation`:
the secant through the chain's last two solved gaits, the last solved gait
alone, or cold); where the warm start fails within its budget the point is
solved cold, and a failed point is stored with its status and message and the
chain continues from the last solved gaits.

A killed run leaves a library with every committed gait; ``resume=True``
finishes the rest (points already stored are skipped, failed ones too unless
``retry_failed``), warm-starting each chain from its stored gaits.

A warm start is checked before it is used: a stored gait that cannot be read,
or whose solver state does not fit the point's NLP (a wrong length, a number
that is not finite), is not used; that point starts cold and its stored
message says why ("cold start: ..."), and the chain goes on from the point's
own result, so one damaged gait does not spoil the points after it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util.progress import Progress, line_sink
from .._util.tables import format_table
from .._util.validate import integer
from ..model.biped import BipedModel, build_model
from ..model.robot import RobotSpec
from ..optim.continuation import Continuation
from ..optim.gait import Gait, read_gait
from ..optim.solve import _structure, optimize_gait, prepare
from ..optim.spec import GaitSpec, StabilityCheck
from ..optim.transcription import structure_hash
from .entry import DECODE_ERRORS as _DECODE_ERRORS
from .entry import Entry, encode
from .executors import DASK_TIMEOUT, make_backend
from .grid import MAX_POINTS, Grid, GridPoint, robot_for, spec_for
from .store import LibraryWriter, Store, open_store

__all__ = ["LibraryReport", "generate"]

#: The check of ``stability=True`` (when the base spec has none): the Poincare
#: eigenvalues of the closed loop's cycle under computed torque (and for HZD gaits the
#: restricted map).
STABILITY_CHECK = StabilityCheck(closed_loop=True, method="cycle")

_MODELS: dict[str, Any] = {}

#: Group commits (:func:`generate`): the results that arrived are committed together
#: once COMMIT_INTERVAL seconds have passed since the last commit or COMMIT_GAITS
#: gaits are waiting (a shard's worth), and always at the end and before an error.
COMMIT_INTERVAL = 0.5
COMMIT_GAITS = 64


def _model(robot_dict: dict[str, Any]) -> Any:
    """The model of a robot (cached per process: workers build each robot once)."""
    key = json.dumps(robot_dict, sort_keys=True)
    if key not in _MODELS:
        _MODELS[key] = build_model(RobotSpec.from_dict(robot_dict))
    return _MODELS[key]


def _warm_start_problem(model: Any, spec: Any, guess: Any) -> str:
    """Why ``guess`` cannot warm-start ``spec`` on ``model`` ("" when it can)."""
    if not isinstance(guess, Gait):
        return f"not a gait ({type(guess).__name__})"
    state = guess.solver_state
    if state.get("structure") == structure_hash(model, spec) and "w" in state:
        # Started from its NLP solution: the vectors must fit this NLP.
        layout = _structure(model, spec, state["structure"]).transcription.layout
        sizes = {"w": layout.n_w, "lam_x": layout.n_w, "lam_g": layout.n_g}
        for k, n in sizes.items():
            v = np.asarray(state.get(k, np.zeros(n)))
            if v.dtype.kind not in "fiu" or v.shape != (n,):
                return f"its solver/{k} has shape {v.shape}, the NLP needs ({n},)"
            if not np.all(np.isfinite(v)):
                return f"its solver/{k} holds values that are not finite"
    for k in ("t", "q", "dq", "ddq", "u"):
        v = np.asarray(getattr(guess, k, np.zeros(0)))
        if v.dtype.kind not in "fiu" or not np.all(np.isfinite(v)):
            return f"its trajectory {k} holds values that are not finite"
    return ""


def solve_point(task: dict[str, Any]) -> Entry:
    """Solve one grid point (runs in a worker; plain data in, an :class:`Entry` out).

    A warm start (``task["guess"]``) that does not fit the point's NLP, or that
    makes the solve raise, is dropped for a cold start; the entry's message
    says so (as does ``task["note"]``, the driver's reason for a cold start).
    """
    t0 = time.perf_counter()
    point: GridPoint = task["point"]
    worker = f"{socket.gethostname()}:{os.getpid()}"
    entry = Entry(key=point.key, point=point.as_dict(), index=point.index, worker=worker)
    notes = [task["note"]] if task.get("note") else []
    try:
        model = _model(task["robot"])
        spec = GaitSpec.from_dict(task["spec"])
        guess = task.get("guess")
        if guess is not None:
            why = _warm_start_problem(model, spec, guess)
            if why:
                notes.append(
                    f"cold start: the warm start from {task.get('guess_key')} was refused ({why})"
                )
                guess = None
        try:
            gait = optimize_gait(model, spec, guess=guess)
        except Exception as exc:
            if guess is None:
                raise
            notes.append(
                f"cold start: the warm start from {task.get('guess_key')} failed "
                f"({type(exc).__name__}: {exc})"
            )
            gait = optimize_gait(model, spec)
        if notes:
            gait = dataclasses.replace(gait, message=f"{gait.message}; {'; '.join(notes)}")
        entry.gait = gait
        entry.status = "solved" if gait.success else "failed"
        entry.message = gait.message
        if gait.stability is not None:
            entry.stability = gait.stability.as_dict()
    except Exception as exc:
        entry.status = "error"
        entry.message = "; ".join([f"{type(exc).__name__}: {exc}", *notes])
    entry.elapsed = time.perf_counter() - t0
    try:  # the HDF5 group written here, in parallel: the writer only copies it
        encode(entry)
    except Exception as exc:  # the writer writes it instead, and says why if it cannot
        entry.image = entry.row = None
        entry.extra["encode_error"] = f"{type(exc).__name__}: {exc}"
    return entry


@dataclass
class LibraryReport:
    """What a :func:`generate` run did."""

    path: Path
    total: int
    skipped: int
    solved: int
    failed: dict[str, int]
    iterations: int
    wall: float
    executor: str
    workers: int
    commits: int
    commit_time: float
    #: When each point's result reached the writer, s after the start (in order).
    times: list[float] = field(default_factory=list, repr=False)
    #: The keys of the points stored by this run, in the order they were stored.
    keys: list[str] = field(default_factory=list, repr=False)

    @property
    def done(self) -> int:
        return self.solved + sum(self.failed.values())

    @property
    def steady_throughput(self) -> float:
        """Gaits per second between the first and the last result (start-up excluded)."""
        ts = sorted(self.times)
        if len(ts) < 2 or not ts[-1] > ts[0]:
            return math.nan
        return (len(ts) - 1) / (ts[-1] - ts[0])

    def table(self) -> str:
        rows = [
            ["grid points", self.total],
            ["already in the library (resume)", self.skipped],
            ["solved now", self.solved],
        ]
        for status, n in sorted(self.failed.items()):
            rows.append([f"failed: {status}", n])
        rows += [
            ["Ipopt iterations", self.iterations],
            ["wall time [s]", f"{self.wall:.2f}"],
            ["gaits per second", f"{self.done / self.wall:.2f}" if self.wall > 0 else "-"],
            ["executor", f"{self.executor} ({self.workers} workers)"],
            ["commits (time) [s]", f"{self.commits} ({self.commit_time:.2f})"],
        ]
        return format_table(["library", "value"], rows, title=f"Library {self.path}")


def _header(model: Any, base_spec: Any, grid: Grid) -> dict[str, Any]:
    check = base_spec.stability
    return {
        "model_hash": model.hash,
        "robot": model.robot.to_dict(),
        "spec": base_spec.to_dict(),
        "grid": grid.to_dict(),
        "stability": "" if check is None else check.controller,
    }


def _check_out(out: Any) -> Path:
    """The library path, checked to be creatable before any work starts."""
    if not isinstance(out, (str, os.PathLike)) or not str(out):
        raise ValueError(f"out: expected a path for the library folder, got {out!r}")
    path = Path(out)
    if path.is_dir() and not (path / "index.sqlite").exists():
        if any(path.iterdir()):
            raise ValueError(
                f"{path}: is a folder that is not a gaitopt library; give a new name for the "
                "library (a folder)"
            )
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{path}: cannot be created: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionError(f"{path}: cannot be created: {parent} is not writable")
    return path


def _check_resume(path: Path, header: dict[str, Any]) -> Store:
    store = open_store(path)
    if not isinstance(store, Store):
        raise ValueError(
            f"{path}: a version-1 library file, which is not appended to; convert it with "
            f"`gaitopt library migrate {path} --out NEW` and resume NEW"
        )
    old = store.header
    if old["model_hash"] != header["model_hash"]:
        raise ValueError(
            f"{path}: the library was built for model {old['model_hash']}, not this model "
            f"({header['model_hash']}); resume it with its own robot, or write a new file"
        )
    if old["spec"] != header["spec"]:
        raise ValueError(f"{path}: the library's base GaitSpec differs from this one")
    if old["grid"] != header["grid"]:
        raise ValueError(f"{path}: the library's grid {old['grid']} differs from {header['grid']}")
    return store


def generate(
    model: Any,
    base_spec: Any,
    grid: Grid | dict[str, Sequence[float]],
    out: str | os.PathLike[str],
    executor: Any = None,
    *,
    workers: int | None = None,
    dask_scheduler: str | None = None,
    dask_timeout: float = DASK_TIMEOUT,
    max_points: int = MAX_POINTS,
    resume: bool = False,
    overwrite: bool = False,
    retry_failed: bool = False,
    stability: bool = False,
    continuation: bool = True,
    progress: Progress = True,
) -> LibraryReport:
    """Solve every point of ``grid`` and store the gaits in the library ``out`` (a folder).

    Parameters
    ----------
    model : BipedModel
        The base robot (a ``slope`` axis varies its slope).
    base_spec : GaitSpec
        The gait problem every point starts from (a named cost: the spec is
        sent to the workers as data).
    grid : Grid or mapping
        The axes (``speed``, ``step_length``, ``slope``).
    out : path
        The library: a folder (:mod:`gaitopt.library.store`), created with the
        first committed gait.
    executor : None, "process", "dask", distributed.Client or backend
        Where to solve (see :func:`gaitopt.library.executors.make_backend`);
        ``None`` runs in process, or a process pool when ``workers > 1``.
    workers : int, optional
        Processes of the pool or of the Dask LocalCluster.
    dask_scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``). A scheduler
        lost mid-run ends the run with a ``ConnectionError``, a cluster without
        a worker for :data:`~gaitopt.library.executors.DASK_WORKER_WAIT` seconds
        with a ``TimeoutError``, both naming the address; the gaits received
        are stored, and ``resume=True`` finishes the library.
    dask_timeout : float
        Seconds to wait for that scheduler before giving up (an error, and no
        file written).
    max_points : int
        The most points ``grid`` may have (per axis and in total; the default
        :data:`~gaitopt.library.grid.MAX_POINTS` catches a mistyped step).
    resume : bool
        Add the missing points to an existing library (refused for another
        model, base spec or grid, and for a damaged file).
    overwrite : bool
        Replace an existing library (otherwise an existing one is an error
        unless ``resume``). The old one stays until the first new gait is
        committed: a new library appears with its first gait, never
        empty.
    retry_failed : bool
        With ``resume``, solve the stored failed points again.
    stability : bool
        Check each solved gait's stability with :data:`STABILITY_CHECK` (the
        Poincaré eigenvalues of the closed loop's cycle under computed torque,
        :func:`gaitopt.find_limit_cycle`, and for HZD gaits the restricted map)
        when ``base_spec.stability`` is ``None``; a base spec with its own
        ``stability`` check is used as it is. Each gait's report is stored
        with it (``gait.stability``, and the point's ``stability`` group).
    continuation : bool
        Warm-start each point from its chain's last solved gait (default);
        ``False`` solves every point cold (for comparison).
    progress : bool or callable
        ``True``: a tqdm progress bar with an ETA; ``False``: nothing; a callable
        receives one line per finished point instead (``"[3/8] speed=0.6: solved,
        21 iterations, 0.41 s"``). The convention of :mod:`gaitopt._util.progress`.

    Returns
    -------
    LibraryReport
        Counts by status, iterations, times; ``table()`` prints them.
    """
    say = None if progress is True else line_sink(progress)  # validated before any work
    if not isinstance(model, BipedModel):
        raise ValueError(f"model: expected a BipedModel, got {type(model).__name__}")
    if not isinstance(base_spec, GaitSpec):
        raise ValueError(f"base_spec: expected a GaitSpec, got {type(base_spec).__name__}")
    for name, flag in (
        ("resume", resume),
        ("overwrite", overwrite),
        ("retry_failed", retry_failed),
        ("stability", stability),
        ("continuation", continuation),
    ):
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"{name}: must be True or False, got {flag!r}")
    if not isinstance(grid, Grid):
        grid = Grid(grid, max_points=max_points)
    elif len(grid) > integer("max_points", max_points, lo=1):
        raise ValueError(
            f"grid: {len(grid)} grid points exceed the limit of {max_points}; raise the limit "
            f"with max_points="
        )
    if callable(base_spec.cost):
        raise ValueError("base_spec.cost: a library needs a named cost (callables are code)")
    if stability and base_spec.stability is None:
        base_spec = base_spec.replace(stability=STABILITY_CHECK)
    path = _check_out(out)
    header = _header(model, base_spec, grid)
    writer = LibraryWriter(path)
    store: Store | None = None
    # An empty folder (made for the library) is where a new library goes.
    exists = path.exists() and not (path.is_dir() and not any(path.iterdir()))
    if exists and resume:
        try:
            store = _check_resume(path, header)
            # Every row decoded (and so checked): a damaged index is not extended.
            index = {key: row["entry_status"] for key, row in store.rows()}
        except ValueError as exc:
            if not str(exc).startswith(f"{path}: damaged"):
                raise
            raise ValueError(
                f"{exc}; it cannot be resumed: replace it with overwrite=True"
            ) from None
    elif exists and not overwrite:
        raise ValueError(
            f"{path}: exists; pass resume=True to finish it or overwrite=True to replace it"
        )
    else:
        writer.start(header)  # the file is written with the first gait
        index = {}
    done_keys = {k for k, status in index.items() if status == "solved" or not retry_failed}
    # Connect (or start the pool) before any file is touched: a failure leaves none.
    backend = make_backend(executor, workers, dask_scheduler, dask_timeout)
    if index:
        writer.remove_stale()
    if say is not None:
        say(f"grid: {grid.describe()}")
    t0 = time.perf_counter()
    try:
        # Compile the solvers once here: the workers load them from the cache.
        prepare(model, base_spec)
    except BaseException:
        backend.close()
        raise
    chains = grid.chains(min_chains=backend.workers)

    def task(point: GridPoint, guess: Any, guess_key: str, note: str = "") -> dict[str, Any]:
        robot = robot_for(model.robot, point)
        return {
            "robot": robot.to_dict(),
            "spec": spec_for(base_spec, point).to_dict(),
            "point": point,
            "guess": guess if continuation else None,
            "guess_key": guess_key,
            "note": note,
        }

    def stored_gait(key: str) -> tuple[Any, str]:
        """The stored gait of ``key``, or None and why it cannot be used."""
        try:
            assert store is not None  # only stored points are read
            with store.group(key) as (g, where):
                return read_gait(g, where), ""
        except (OSError, *_DECODE_ERRORS) as exc:
            return None, f"cold start: the stored gait {key} cannot be read ({exc})"

    def parameter(point: GridPoint) -> list[float]:
        return [v for _, v in point.values]

    # Per chain: the points still to solve, and its continuation (the next warm start).
    state: list[dict[str, Any]] = []
    todo_total = 0
    for chain in chains:
        remaining = [p for p in chain if p.key not in done_keys]
        todo_total += len(remaining)
        cont, guess_key, note = Continuation(), "", ""
        if continuation and remaining:
            # The last two stored solved gaits before the first missing point, in order.
            first = chain.index(remaining[0])
            seeds: list[tuple[GridPoint, Any]] = []
            for p in reversed(chain[:first]):
                if len(seeds) == 2:
                    break
                if index.get(p.key) == "solved":
                    gait, why = stored_gait(p.key)
                    if gait is None:
                        note = "" if seeds else why
                        break
                    seeds.insert(0, (p, gait))
                    guess_key = guess_key or p.key
            for p, gait in seeds:
                cont.seed(gait, parameter(p))
        state.append({"remaining": remaining, "chain": cont, "key": guess_key, "note": note})
    bar = None
    if progress is True:
        # Lazy: tqdm.auto imports IPython where it is installed (slow); only for a bar.
        from tqdm.auto import tqdm

        bar = tqdm(total=todo_total, unit="gait", desc=path.name, dynamic_ncols=True)
    n_done = 0
    running: dict[Any, tuple[int, GridPoint]] = {}
    times: list[float] = []
    stored_keys: list[str] = []
    solved = iterations = 0
    failed: dict[str, int] = {}

    def launch(c: int) -> None:
        st = state[c]
        if st["remaining"]:
            point = st["remaining"].pop(0)
            guess, note = None, st.pop("note", "")
            if continuation:
                start = st["chain"].start(parameter(point))
                guess, note = start.guess, note or start.note
            t = task(point, guess, st["key"], note)
            running[backend.submit(solve_point, t)] = (c, point)

    # Group commit: what has arrived is committed together, every COMMIT_INTERVAL or
    # COMMIT_GAITS gaits (a commit's fixed cost, fsyncs and a shard copy, is then
    # shared), and always before an error goes on and at the end.
    pending: list[Entry] = []
    last_commit = [time.perf_counter()]

    def flush() -> None:
        writer.commit(pending)
        for e in pending:  # nothing of the gaits is kept once stored
            times.append(e.extra["t_done"])
            stored_keys.append(e.key)
            e.gait = None
        pending.clear()
        last_commit[0] = time.perf_counter()

    try:
        for c in range(len(state)):
            launch(c)
        while running:
            try:
                done = backend.wait_any(running)
            except BaseException:
                flush()  # the results received are committed before the error goes on
                raise
            batch = []
            for fut in done:
                c, point = running.pop(fut)
                try:
                    entry = fut.result()
                except Exception as exc:
                    entry = Entry(
                        key=point.key,
                        point=point.as_dict(),
                        index=point.index,
                        status="error",
                        message=f"{type(exc).__name__}: {exc}",
                    )
                entry.extra["t_done"] = time.perf_counter() - t0
                batch.append(entry)
                if entry.gait is not None:
                    state[c]["chain"].record(entry.gait, parameter(point))
                if entry.status == "solved":
                    solved += 1
                    state[c]["key"] = entry.key
                else:
                    status = entry.gait.status if entry.gait is not None else "error"
                    failed[status] = failed.get(status, 0) + 1
                if entry.gait is not None:
                    iterations += int(entry.gait.iterations)
                n_done += 1
                if say is not None:
                    its = f", {entry.gait.iterations} iterations" if entry.gait is not None else ""
                    say(
                        f"[{n_done}/{todo_total}] {entry.key}: {entry.status}{its}, "
                        f"{entry.elapsed:.2f} s"
                    )
                try:
                    launch(c)
                except BaseException:
                    # A launch that fails (a lost Dask scheduler): the results
                    # received are committed before the error goes on.
                    pending.extend(batch)
                    flush()
                    raise
            pending.extend(batch)
            if (
                not running
                or len(pending) >= COMMIT_GAITS
                or time.perf_counter() - last_commit[0] >= COMMIT_INTERVAL
            ):
                flush()
            if bar is not None:
                bar.update(len(done))
                bar.set_postfix(solved=solved, failed=sum(failed.values()))
    finally:
        if bar is not None:
            bar.close()
        backend.close()
        writer.close()
    return LibraryReport(
        path=path,
        total=len(grid),
        skipped=len(grid) - todo_total,
        solved=solved,
        failed=failed,
        iterations=iterations,
        wall=time.perf_counter() - t0,
        executor=backend.name,
        workers=backend.workers,
        commits=writer.commits,
        commit_time=writer.commit_time,
        times=times,
        keys=stored_keys,
    )
