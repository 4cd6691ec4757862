"""Where the library's solves run: in process, a local process pool, or Dask.

Every backend offers ``submit(fn, arg) -> future``, ``wait_any(futures) ->
done`` and ``close()``, so that one driver (:func:`gaitopt.library.generate`)
streams results back to its single writer from any of them:

``InProcess``
    solves in the calling process, one at a time;
``ProcessPool``
    a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
    processes, started with ``spawn`` (CasADi and Ipopt hold threads and
    handles that ``fork`` would copy mid-flight; a script that uses it needs
    Python's ``if __name__ == "__main__":`` guard), each with one BLAS/OpenMP
    thread (``OMP_NUM_THREADS=1`` and friends, unless set: two solves with
    two threads each on two cores ran 1.4x slower each);
``DaskBackend``
    a :class:`distributed.Client`: connected to a scheduler address, or
    around a :class:`distributed.LocalCluster` of ``workers`` processes
    (one thread each: Ipopt with MUMPS is single-threaded, and processes
    keep CasADi's solvers apart).

Pool workers exit when their parent process dies, even by SIGKILL
(:func:`gaitopt._util.processes.exit_with_parent`).

Dask is optional (``pip install "gaitopt[dask]"``); asking for it without the
package is a clear error, and so is a scheduler that does not answer within
``timeout`` seconds (:data:`DASK_TIMEOUT` by default).

A Dask run never waits without bound: the scheduler reruns the task of a
worker that dies, but a scheduler that is lost (its connection closed, which
cancels every future) ends the wait at once with a :class:`ConnectionError`,
and a cluster without a worker for :data:`DASK_WORKER_WAIT` seconds (or
``timeout``, if longer) with a :class:`TimeoutError`; both name the
scheduler's address and what to do.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import importlib.util
import logging
import multiprocessing
import os
import re
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .._util.processes import exit_with_parent
from .._util.validate import integer, number

__all__ = [
    "DASK_TIMEOUT",
    "DASK_WORKER_WAIT",
    "DaskBackend",
    "InProcess",
    "ProcessPool",
    "make_backend",
]

#: Seconds to wait for a Dask scheduler to answer before giving up.
DASK_TIMEOUT = 3.0

#: Seconds a Dask run waits for a worker while its cluster has none (every worker
#: lost, or none started yet), when the backend's ``timeout`` is shorter.
DASK_WORKER_WAIT = 60.0

#: Seconds between a Dask run's checks of its cluster while no result arrives.
_DASK_POLL = 1.0

#: Thread-count variables set to 1 in pool workers (unless already set).
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class InProcess:
    """Run each task at once in this process."""

    name = "in-process"
    workers = 1

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(arg))
        except BaseException as exc:  # reported per point by the driver
            fut.set_exception(exc)
        return fut

    def wait_any(self, futures: Iterable[Any]) -> set[Any]:
        return {f for f in futures if f.done()}

    def close(self) -> None:
        pass


class ProcessPool:
    """A local pool of ``workers`` processes."""

    name = "process pool"

    def __init__(self, workers: int) -> None:
        self.workers = integer("workers", workers, lo=1)
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        try:
            for k in _THREAD_VARS:
                os.environ.setdefault(k, "1")
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=exit_with_parent,
                initargs=(os.getpid(),),
            )
            # Start every worker now, while the environment says one thread.
            for f in [self._pool.submit(os.getpid) for _ in range(self.workers)]:
                f.result()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> cf.Future:
        return self._pool.submit(fn, arg)

    def wait_any(self, futures: Iterable[Any]) -> set[Any]:
        done, _ = cf.wait(list(futures), return_when=cf.FIRST_COMPLETED)
        return set(done)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _distributed(field: str = "executor") -> Any:
    try:
        # Lazy: Dask is optional (the dask extra) and slow to import.
        import distributed
    except ImportError:
        raise ValueError(
            f"{field}: Dask is not installed; install the dask extra: "
            f"pip install 'gaitopt[dask]' (dask[distributed])"
        ) from None
    return distributed


#: A scheduler address: ``[scheme://]host:port`` (IPv6 hosts in brackets).
_ADDRESS = re.compile(r"^(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d+)/?$")


def _installed() -> bool:
    """Whether the distributed package can be imported (without importing it)."""
    try:
        return importlib.util.find_spec("distributed") is not None
    except (ImportError, ValueError):
        return False


def _check_address(address: Any) -> str:
    """A scheduler address, checked for its form (``[scheme://]host:port``)."""
    text = address.strip() if isinstance(address, str) else ""
    m = _ADDRESS.match(text)
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise ValueError(
            f"dask_scheduler: expected an address such as 'tcp://host:8786' (scheme tcp, tls, "
            f"ws, wss or ucx; a port 1-65535), got {address!r}"
        )
    return text


def _probe(address: str, timeout: float) -> None:
    """Open (and close) a TCP connection to the scheduler's host and port, so that an
    address where nothing listens fails within ``timeout`` with one clear error."""
    m = _ADDRESS.match(address)
    assert m is not None
    if m.group(1) not in (None, "tcp", "tls", "ws", "wss"):
        return  # another transport: the client's own timeout applies
    host = m.group(2).strip("[]")
    try:
        socket.create_connection((host, int(m.group(3))), timeout=timeout).close()
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise ValueError(
            f"dask_scheduler: cannot connect to {address} ({why}; timeout {timeout:g} s); "
            f"check the address, or wait longer with dask_timeout="
        ) from None


def _discard(client: Any, timeout: float) -> None:
    """Shut a client whose start failed, quietly (its finaliser then does nothing)."""
    with contextlib.suppress(Exception):
        client.close(timeout=timeout)
    with contextlib.suppress(Exception):
        client.status = "closed"


@contextlib.contextmanager
def _quiet_logs(*names: str, level: int = logging.CRITICAL + 1) -> Iterator[None]:
    """Loggers ``names`` show only records of ``level`` or above within the block
    (by default none)."""
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(level, lg.getEffectiveLevel()))
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _why_cancelled(future: Any) -> str:
    """Why Dask cancelled ``future`` ("scheduler-connection-lost"), or "" if it did not."""
    state = getattr(future, "_state", None)
    exc = getattr(state, "exception", None)
    if future.cancelled() or isinstance(exc, (cf.CancelledError, asyncio.CancelledError)):
        return str(getattr(exc, "reason", "") or "cancelled")
    return ""


class _Fetched:
    """A Dask future and, once :meth:`DaskBackend.wait_any` fetched it, its result."""

    __slots__ = ("fetched", "future", "value")

    def __init__(self, future: Any) -> None:
        self.future = future
        self.fetched = False
        self.value: Any = None

    def done(self) -> bool:
        return bool(self.future.done())

    def result(self) -> Any:
        """The result (a task's error, such as ``KilledWorker``, raised)."""
        return self.value if self.fetched else self.future.result()


class DaskBackend:
    """A dask.distributed client (see the module docstring).

    Parameters
    ----------
    client : distributed.Client, optional
        A client to use (not closed at the end).
    address : str, optional
        A scheduler's address to connect to (``tcp://host:8786``).
    workers : int, optional
        The processes of a LocalCluster (without ``client`` and ``address``).
    timeout : float
        Seconds to wait for the scheduler (:data:`DASK_TIMEOUT`).
    """

    name = "dask"

    def __init__(
        self,
        client: Any = None,
        address: str | None = None,
        workers: int | None = None,
        timeout: float = DASK_TIMEOUT,
    ) -> None:
        timeout = number("dask_timeout", timeout, lo=0.0, lo_open=True)
        if address is not None:
            address = _check_address(address)
        if workers is not None:
            workers = integer("workers", workers, lo=1)
        field = "dask_scheduler" if address else "executor"
        if client is None and not _installed():
            _distributed(field)  # the clear error, before any wait
        if client is None and address:
            _probe(address, timeout)  # before the slow import of distributed
        distributed = _distributed(field)
        self._own: list[Any] = []
        if client is None:
            if address:
                # Made in two steps, so that a client whose start fails can be shut
                # here (its finaliser would print a traceback at exit otherwise).
                client = distributed.Client.__new__(distributed.Client)
                try:
                    client.__init__(address, timeout=f"{timeout}s", set_as_default=False)
                except Exception as exc:  # whatever the client raises: one line
                    _discard(client, timeout)
                    why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                    raise ValueError(
                        f"dask_scheduler: cannot connect to {address} ({why}; timeout "
                        f"{timeout:g} s); check the address, or wait longer with dask_timeout="
                    ) from None
            else:
                n = workers or 1
                cluster = distributed.LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
                )
                self._own.append(cluster)
                client = distributed.Client(cluster)
            self._own.insert(0, client)
        self.client = client
        self.timeout = timeout
        self.address = str(getattr(client.scheduler, "address", None) or address or "")
        info = client.scheduler_info()
        self.workers = max(1, len(info.get("workers", {})))
        self._distributed = distributed
        self._gone = False
        # A lost connection is reported by wait_any in one line; the comm's own note
        # of it (INFO, with a traceback) is kept out of the run's output.
        self._logs = contextlib.ExitStack()
        self._logs.enter_context(_quiet_logs("distributed.batched", level=logging.WARNING))

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any:
        if self.client.status != "running":
            raise self._lost(self._client_state())
        return _Fetched(self.client.submit(fn, arg, pure=False))

    def _lost(self, why: str) -> ConnectionError:
        self._gone = True
        if why == "scheduler-connection-lost":  # Dask's reason for the cancelled futures
            why = "its connection closed"
        return ConnectionError(
            f"dask_scheduler: lost the Dask scheduler at {self.address} ({why}); the "
            f"results not yet returned are not stored: start the scheduler and its workers "
            f"again and resume the library with resume=True"
        )

    def _client_state(self) -> str:
        status = self.client.status
        return "its connection closed" if status == "connecting" else f"the client is {status}"

    def _n_workers(self) -> int | None:
        """The workers the scheduler has now (None: it did not answer)."""
        try:
            return len(self.client.nthreads(callback_timeout=max(self.timeout, _DASK_POLL)))
        except Exception:  # OSError, TimeoutError, a closed client: no answer
            return None

    def wait_any(self, futures: Iterable[Any]) -> set[Any]:
        """The futures done, waited for in bounded steps (see the module docstring).

        Raises
        ------
        ConnectionError
            The scheduler is lost (a future cancelled with the connection, or the
            client closed), naming its address.
        TimeoutError
            No worker (or no answer from the scheduler) for ``max(timeout,
            DASK_WORKER_WAIT)`` seconds.
        """
        tasks = {id(t.future): t for t in futures}
        futures = [t.future for t in tasks.values()]
        d = self._distributed
        grace = max(self.timeout, DASK_WORKER_WAIT)
        since: float | None = None
        while True:
            try:
                # wait() finds its client as the current one: an address's client is
                # not the default (set_as_default=False).
                with self.client.as_current():
                    d.wait(futures, timeout=_DASK_POLL, return_when="FIRST_COMPLETED")
            except d.TimeoutError:
                pass
            except getattr(d.client, "FuturesCancelledError", ()):  # distributed >= 2024.8
                pass
            # wait() counts every future that is not pending as done, also one whose
            # result was lost with its worker and is being computed again: done() is
            # the truth.
            done = {f for f in futures if f.done()}
            # A cancelled future, or a client that is not running (reconnecting or
            # closed: every future was cancelled), is a lost scheduler, not a failed
            # point: raised, so that resume solves the point again.
            for f in done:
                why = _why_cancelled(f)
                if why:
                    raise self._lost(why)
            if self.client.status != "running":
                raise self._lost(self._client_state())
            if done:
                # The results are fetched here, in one gather: a connection lost while
                # fetching them is this error too, not an error of their points.
                finished = [tasks[id(f)] for f in done if f.status == "finished"]
                try:
                    values = self.client.gather([t.future for t in finished])
                except Exception as exc:
                    why = str(exc).splitlines()[0] if str(exc) else ""
                    raise self._lost(
                        f"fetching the results failed: {type(exc).__name__}: {why}"
                    ) from None
                for t, value in zip(finished, values):
                    t.value, t.fetched = value, True
                return {tasks[id(f)] for f in done}
            n = self._n_workers()
            if n:
                since = None
                continue
            now = time.monotonic()
            since = now if since is None else since
            if now - since > grace:
                what = "no answer from the scheduler" if n is None else "no worker"
                raise TimeoutError(
                    f"dask_scheduler: {what} at {self.address} for {grace:g} s (every worker "
                    f"lost?); {len(futures)} points are waiting, the results returned are "
                    f"stored: start workers (dask worker {self.address}) and resume the "
                    f"library with resume=True"
                )

    def close(self) -> None:
        # After a lost scheduler the client's reconnection attempt is cut short here;
        # its log (an error and a traceback of the cancelled attempt) would bury the
        # one-line error raised.
        quiet = _quiet_logs("distributed.client", "distributed.utils") if self._gone else None
        with quiet or contextlib.nullcontext():
            for obj in self._own:
                with contextlib.suppress(Exception):  # a lost scheduler: nothing to shut
                    obj.close()
        self._logs.close()


def make_backend(
    executor: Any = None,
    workers: int | None = None,
    dask_scheduler: str | None = None,
    dask_timeout: float = DASK_TIMEOUT,
) -> Any:
    """The backend for ``generate``'s ``executor`` argument.

    ``None`` with no ``workers`` (or one): in process; ``None`` or ``"process"``
    with ``workers``: a process pool; ``"dask"``: a LocalCluster of ``workers``
    (or the scheduler at ``dask_scheduler``, waited for ``dask_timeout``
    seconds); a ``distributed.Client``: that client; a backend object: itself.

    Raises
    ------
    ValueError
        ``workers`` not an integer >= 1, ``dask_timeout`` not a number > 0, an
        unknown ``executor``, Dask not installed, or a scheduler that does not
        answer, naming the argument.
    """
    if workers is not None:
        workers = integer("workers", workers, lo=1)
    timeout = number("dask_timeout", dask_timeout, lo=0.0, lo_open=True)
    if dask_scheduler is not None:
        if executor not in (None, "dask"):
            raise ValueError(
                f"dask_scheduler: a scheduler address needs executor=None or 'dask', "
                f"got executor={executor!r}"
            )
        return DaskBackend(address=_check_address(dask_scheduler), timeout=timeout)
    if executor is None:
        return InProcess() if workers is None or workers == 1 else ProcessPool(workers)
    if executor == "process":
        return ProcessPool(workers or 2)
    if executor == "dask":
        return DaskBackend(workers=workers)
    if executor in ("in-process", "inprocess"):
        return InProcess()
    if hasattr(executor, "submit") and hasattr(executor, "wait_any"):
        return executor
    if type(executor).__name__ == "Client" and hasattr(executor, "scheduler_info"):
        return DaskBackend(client=executor)
    raise ValueError(
        f"executor: expected None, 'process', 'dask', a distributed.Client or a backend, "
        f"got {executor!r}"
    )
