"""A real Dask cluster on this machine, as separate processes (for tests and benchmarks).

:func:`dask_cluster` starts ``dask scheduler`` and ``n`` ``dask worker``
processes the way a cluster runs them (each its own program and process
group, found only through the scheduler's address), waits until every worker
has registered, yields a :class:`DaskProcesses` (``address``, ``workers``,
``kill_worker(i)``, ``kill_scheduler()``, ``start_worker()``) and, on exit (also after an
error), ends every process group it started: SIGTERM, then SIGKILL after a
timeout.

Workers run without a nanny (``--no-nanny``): the ``dask worker`` process is
then the process that runs the tasks, so :meth:`DaskProcesses.kill_worker`
(SIGKILL) kills the worker itself and it stays dead, as a crashed node would.
With a nanny, the nanny would start a new worker in its place (and the pid we
hold would be the nanny's, not the worker's).

The workers get this process's environment with the folder that holds the
imported ``gaitopt`` first on ``PYTHONPATH`` (so they import the same
gaitopt, also from a source tree), ``GAITOPT_CACHE_DIR`` (the compile cache,
shared with this process) and one BLAS/OpenMP thread each (as the process
pool's workers). The ``dask`` command is the one beside :data:`sys.executable`
(the dask extra, ``dask[distributed]``, installs it); without it a clear
error names the extra.

Orphans: a worker exits by itself ``death_timeout`` seconds after its
scheduler is gone, and the scheduler after ``idle_timeout`` seconds without
work, should this process be killed before it can clean up.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["DaskProcesses", "dask_cluster", "dask_command", "environment"]

#: Thread-count variables set to 1 in the workers (unless already set).
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def dask_command() -> Path:
    """The ``dask`` command of this Python environment (beside :data:`sys.executable`).

    Raises
    ------
    RuntimeError
        No ``dask`` command there: the dask extra is not installed.
    """
    exe = Path(sys.executable).parent / ("dask.exe" if os.name == "nt" else "dask")
    if not exe.is_file() or not os.access(exe, os.X_OK):
        raise RuntimeError(
            f"the dask command is not installed beside {sys.executable} (no {exe}); install "
            f"the dask extra: pip install 'gaitopt[dask]' (dask[distributed])"
        )
    return exe


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(text[-lines:]) or "(empty log)"


def _end(proc: subprocess.Popen[bytes], timeout: float) -> None:
    """End ``proc``'s process group: SIGTERM, then SIGKILL after ``timeout`` s."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            continue
        # The leader is gone; take any child it left in its group too.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        return


@dataclass
class DaskProcesses:
    """A running local cluster of separate processes (see :func:`dask_cluster`).

    Attributes
    ----------
    address : str
        The scheduler's address (``tcp://127.0.0.1:PORT``).
    scheduler : subprocess.Popen
        The ``dask scheduler`` process.
    workers : list of subprocess.Popen
        The ``dask worker`` processes (``.pid``), in start order.
    folder : Path
        The temporary folder of the scheduler file and the logs.
    """

    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)
    folder: Path = Path()
    env: dict[str, str] = field(default_factory=dict, repr=False)
    death_timeout: float = 60.0

    def start_worker(self) -> subprocess.Popen[bytes]:
        """Start one more ``dask worker`` (named ``worker-<index>``; not waited for)."""
        i = len(self.workers)
        cmd = [
            str(dask_command()),
            "worker",
            self.address,
            "--nthreads",
            "1",
            "--nworkers",
            "1",
            "--no-nanny",
            "--no-dashboard",
            "--host",
            "127.0.0.1",
            "--name",
            f"worker-{i}",
            "--death-timeout",
            f"{self.death_timeout}s",
            "--local-directory",
            str(self.folder / f"worker-{i}"),
        ]
        proc = _start(cmd, self.folder / f"worker-{i}.log", self.env)
        self.workers.append(proc)
        return proc

    def kill_worker(self, i: int) -> None:
        """SIGKILL worker ``i`` (its process group) and reap it; it stays dead."""
        proc = self.workers[i]
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)

    def kill_scheduler(self) -> None:
        """SIGKILL the scheduler (its process group) and reap it."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.scheduler.pid, signal.SIGKILL)
        self.scheduler.wait(timeout=30)

    def alive(self) -> list[bool]:
        """Whether each worker process still runs."""
        return [p.poll() is None for p in self.workers]

    def log(self, name: str) -> str:
        """The last lines of a process's log (``"scheduler"`` or ``"worker-0"``, ...)."""
        return _tail(self.folder / f"{name}.log")


def environment(cache_dir: str | os.PathLike[str] | None = None) -> dict[str, str]:
    """The environment of the cluster's processes (see the module docstring)."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the folder that holds gaitopt/
    paths = [root, *(p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != root)]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    if cache_dir is not None:
        env["GAITOPT_CACHE_DIR"] = str(cache_dir)
    for k in _THREAD_VARS:
        env.setdefault(k, "1")
    return env


def _start(cmd: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    with open(log, "wb") as fh:
        return subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,  # its own process group, ended as one
        )


def _wait_for_workers(address: str, n: int, deadline: float, cluster: DaskProcesses) -> None:
    """Wait until ``n`` workers have registered with the scheduler at ``address``."""
    import distributed

    left = max(0.1, deadline - time.monotonic())
    with distributed.Client(address, timeout=f"{left}s", set_as_default=False) as client:
        while True:
            have = len(client.scheduler_info(n_workers=-1).get("workers", {}))
            if have >= n:
                return
            dead = [i for i, ok in enumerate(cluster.alive()) if not ok]
            if dead:
                raise RuntimeError(
                    f"dask worker {dead[0]} exited while starting (exit code "
                    f"{cluster.workers[dead[0]].returncode}); its log:\n"
                    f"{cluster.log(f'worker-{dead[0]}')}"
                )
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"{have} of {n} dask workers registered with {address} in time; the log "
                    f"of worker 0:\n{cluster.log('worker-0')}"
                )
            time.sleep(0.1)


@contextlib.contextmanager
def dask_cluster(
    n_workers: int = 2,
    *,
    cache_dir: str | os.PathLike[str] | None = None,
    timeout: float = 60.0,
    death_timeout: float = 60.0,
    idle_timeout: float = 600.0,
) -> Iterator[DaskProcesses]:
    """Start ``dask scheduler`` and ``n_workers`` ``dask worker`` processes on localhost.

    Parameters
    ----------
    n_workers : int
        Worker processes (each ``--nthreads 1 --nworkers 1 --no-nanny``).
    cache_dir : path, optional
        The workers' ``GAITOPT_CACHE_DIR`` (by default this process's).
    timeout : float
        Seconds to wait for the scheduler's address and for every worker to
        register, and for each process to end at the clean-up.
    death_timeout : float
        Seconds after which a worker without its scheduler exits.
    idle_timeout : float
        Seconds without work after which the scheduler exits.

    Yields
    ------
    DaskProcesses
        The address, the processes, ``kill_worker(i)``, ``kill_scheduler()``,
        ``start_worker()``.

    Raises
    ------
    RuntimeError
        The ``dask`` command is missing, or a process exited while starting (with
        the end of its log).
    TimeoutError
        The scheduler or the workers did not come up within ``timeout``.
    """
    dask = str(dask_command())
    folder = Path(tempfile.mkdtemp(prefix="gaitopt-dask-"))
    env = environment(cache_dir)
    sched_file = folder / "scheduler.json"
    deadline = time.monotonic() + timeout
    scheduler = _start(
        [
            dask,
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(sched_file),
            "--idle-timeout",
            f"{idle_timeout}s",
        ],
        folder / "scheduler.log",
        env,
    )
    cluster = DaskProcesses(
        address="", scheduler=scheduler, folder=folder, env=env, death_timeout=death_timeout
    )
    try:
        while True:
            if sched_file.exists():
                with contextlib.suppress(ValueError, KeyError, OSError):
                    cluster.address = json.loads(sched_file.read_text())["address"]
                    break
            if scheduler.poll() is not None:
                raise RuntimeError(
                    f"dask scheduler exited while starting (exit code {scheduler.returncode}); "
                    f"its log:\n{cluster.log('scheduler')}"
                )
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"dask scheduler wrote no address in {timeout:g} s; its log:\n"
                    f"{cluster.log('scheduler')}"
                )
            time.sleep(0.05)
        for _ in range(n_workers):
            cluster.start_worker()
        _wait_for_workers(cluster.address, n_workers, deadline, cluster)
        yield cluster
    finally:
        for proc in [*cluster.workers, scheduler]:
            _end(proc, timeout=min(timeout, 10.0))
        shutil.rmtree(folder, ignore_errors=True)
