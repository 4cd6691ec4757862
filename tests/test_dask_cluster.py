"""Gait libraries on a real Dask cluster: ``dask scheduler`` and ``dask worker`` run as
separate processes (gaitopt._util.dask_processes), and are killed with SIGKILL mid-run.

A killed worker's task is rerun by the scheduler: the library is complete, each point
once, with the gaits of an in-process run. A killed scheduler, or every worker killed,
ends the run with one clear error (no hang) naming the scheduler; the gaits received
before are stored, and ``resume=True`` on a new cluster finishes the library.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import process_group

import gaitopt
from gaitopt import problems
from gaitopt.library import GaitLibrary, Grid, generate

distributed = pytest.importorskip("distributed")

from gaitopt._util import dask_processes  # noqa: E402
from gaitopt._util.dask_processes import dask_cluster  # noqa: E402
from gaitopt.library import executors  # noqa: E402

try:
    dask_processes.dask_command()
except RuntimeError as exc:  # pragma: no cover - distributed without its command
    pytest.skip(str(exc), allow_module_level=True)

#: Two continuation chains (one per slope) of eight speeds: 16 points, all solved.
GRID = {"speed": [0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75], "slope": [0.03, 0.06]}
KEYS = {p.key for p in Grid(GRID).points()}
#: The most seconds a run may take before it counts as hung (a bound, not a timing).
HANG = 180.0
_LINE = re.compile(r"^\[\d+/\d+\] (\S+): (\w+)")


@pytest.fixture(scope="module")
def compass() -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec]:
    robot, spec = problems.default_problem("compass_gait")
    return gaitopt.build_model(robot), spec


@pytest.fixture(scope="module")
def reference(compass, tmp_path_factory) -> GaitLibrary:
    """The library solved in process."""
    model, spec = compass
    path = tmp_path_factory.mktemp("ref") / "in_process.h5"
    report = generate(model, spec, GRID, path, progress=False)
    assert report.solved == len(KEYS) == 16, report.table()
    return GaitLibrary(path)


def _complete_and_equal(path: Path, reference: GaitLibrary) -> None:
    """Every grid point stored once, solved, with the reference's gait."""
    lib = GaitLibrary(path)
    assert set(lib.entries) == {p.key for p in lib.grid.points()} == KEYS
    assert len(lib.entries) == len(lib) == len(KEYS)
    assert {row["entry_status"] for row in lib.entries.values()} == {"solved"}
    for key in KEYS:
        got, ref = lib.gait(key), reference.gait(key)
        assert (got.spec, got.robot.slope) == (ref.spec, ref.robot.slope)
        assert got.cost == pytest.approx(ref.cost, rel=1e-6)
        np.testing.assert_allclose(got.q, ref.q, rtol=0, atol=1e-6)


def _reported(lines: list[str]) -> dict[str, str]:
    """The points (key -> status) of the progress lines."""
    return {m.group(1): m.group(2) for m in map(_LINE.match, lines) if m}


def _bounded(fn: Any) -> Any:
    """``fn()`` in a thread: its result, or its exception raised here; fails if it has
    not returned within :data:`HANG` seconds."""
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["value"] = fn()
        except BaseException as exc:  # handed to the test's thread
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(HANG)
    assert not t.is_alive(), f"generate still running after {HANG:g} s: it hangs"
    if "error" in out:
        raise out["error"]
    return out["value"]


def _busy_worker(client: Any) -> int | None:
    """The index of a worker process that holds a task now (None if none does); the
    cluster names its workers ``worker-<index>``."""
    workers = client.scheduler_info(n_workers=-1)["workers"]
    for addr, keys in client.processing().items():
        name = str(workers.get(addr, {}).get("name", ""))
        if keys and name.startswith("worker-"):
            return int(name.removeprefix("worker-"))
    return None


def test_a_killed_worker_loses_and_duplicates_nothing(compass, reference, tmp_path) -> None:
    model, spec = compass
    path = tmp_path / "lib.h5"
    lines: list[str] = []
    killed: list[int] = []
    with dask_cluster(2) as cluster:
        with distributed.Client(cluster.address, set_as_default=False) as monitor:

            def progress(line: str) -> None:
                lines.append(line)
                # After three results: SIGKILL a worker that holds a task (running,
                # or done but not yet fetched), so that the scheduler must rerun it.
                if not killed and len(_reported(lines)) >= 3:
                    i = _busy_worker(monitor)
                    if i is not None:
                        cluster.kill_worker(i)
                        killed.append(i)

            report = _bounded(
                lambda: generate(
                    model, spec, GRID, path, dask_scheduler=cluster.address, progress=progress
                )
            )
        assert killed, "no worker held a task when one was to be killed"
        alive = cluster.alive()
        assert alive[killed[0]] is False and alive.count(True) == 1  # it stayed dead
    assert report.executor == "dask" and report.workers == 2
    # Each point came back once (nothing duplicated), and every point came back.
    assert sorted(report.keys) == sorted(KEYS)
    assert report.solved == 16 and report.failed == {}
    assert _reported(lines) == dict.fromkeys(KEYS, "solved")
    _complete_and_equal(path, reference)


def test_cli_generates_on_a_dask_cluster(reference, tmp_path) -> None:
    out = tmp_path / "cli.h5"
    speeds = ",".join(f"{v:g}" for v in GRID["speed"])
    slopes = ",".join(f"{v:g}" for v in GRID["slope"])
    with dask_cluster(2) as cluster:
        run = subprocess.run(
            [
                sys.executable,
                "-m",
                "gaitopt",
                "library",
                "generate",
                "--problem",
                "compass_gait",
                "--speed",
                speeds,
                "--slope",
                slopes,
                "--dask-scheduler",
                cluster.address,
                "--out",
                str(out),
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            timeout=HANG,
            env={**os.environ, **dask_processes.environment(None)},
        )
    assert run.returncode == 0, run.stderr
    assert re.search(r"\| executor +\| dask \(2 workers\)", run.stdout), run.stdout
    assert re.search(r"\| solved now +\| 16 ", run.stdout), run.stdout
    _complete_and_equal(out, reference)


@pytest.mark.slow  # two command-line runs and two clusters: 10-25 s
def test_cli_scheduler_killed_is_one_line_and_resume_finishes(tmp_path) -> None:
    out = tmp_path / "cli.h5"
    # 62 points: still running when the scheduler is killed after the first commit.
    grid = ["--speed", "0.4:0.85:0.015", "--slope", "0.03,0.06"]
    keys = {
        p.key for p in Grid({"speed": np.arange(80, 171, 3) / 200, "slope": [0.03, 0.06]}).points()
    }

    def command(address: str, *extra: str) -> list[str]:
        head = [sys.executable, "-m", "gaitopt", "library", "generate", "--problem", "compass_gait"]
        return [
            *head,
            *grid,
            "--dask-scheduler",
            address,
            "--out",
            str(out),
            "--no-progress",
            *extra,
        ]

    env = {**os.environ, **dask_processes.environment()}
    with dask_cluster(2) as cluster:
        run = subprocess.Popen(
            command(cluster.address),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        try:
            while not out.exists() and run.poll() is None:
                time.sleep(0.01)
            cluster.kill_scheduler()
            _, err = run.communicate(timeout=HANG)
        finally:
            run.kill()
        address = cluster.address
    assert run.returncode == 2, err
    # One line (no log, no traceback), naming the scheduler and the flag to resume with.
    assert err.count("\n") == 1, err
    assert err.startswith(
        f"gaitopt: error: --dask-scheduler: lost the Dask scheduler at {address} ("
    )
    assert err.endswith(
        "the results not yet returned are not stored: start the scheduler and its workers "
        "again and resume the library with --resume\n"
    )
    stored = set(GaitLibrary(out).entries)
    assert stored and stored < keys
    with dask_cluster(2) as cluster:
        done = subprocess.run(
            command(cluster.address, "--resume"),
            capture_output=True,
            text=True,
            timeout=HANG,
            env=env,
        )
    assert done.returncode == 0, done.stderr
    assert re.search(rf"\| already in the library \(resume\) +\| {len(stored)} ", done.stdout)
    lib = GaitLibrary(out)
    assert set(lib.entries) == keys and len(lib.entries) == 62
    assert {row["entry_status"] for row in lib.entries.values()} == {"solved"}


def test_a_killed_scheduler_is_a_clear_error_and_resume_finishes(
    compass, reference, tmp_path
) -> None:
    model, spec = compass
    path = tmp_path / "lib.h5"
    lines: list[str] = []
    with dask_cluster(2) as cluster:

        def progress(line: str) -> None:
            lines.append(line)
            if len(_reported(lines)) == 3:
                cluster.kill_scheduler()

        with pytest.raises(ConnectionError) as exc:
            _bounded(
                lambda: generate(
                    model, spec, GRID, path, dask_scheduler=cluster.address, progress=progress
                )
            )
        address = cluster.address
    msg = str(exc.value)
    assert msg.startswith(f"dask_scheduler: lost the Dask scheduler at {address}"), msg
    assert "resume=True" in msg and "\n" not in msg
    # Every gait reported before the error is stored (the batch of the failed launch
    # too), and nothing else: no point is stored as an error of the lost connection.
    reported = _reported(lines)
    assert len(reported) >= 3 and set(reported.values()) == {"solved"}
    lib = GaitLibrary(path)
    assert {k: row["entry_status"] for k, row in lib.entries.items()} == reported
    # A new cluster finishes the library.
    with dask_cluster(2) as cluster:
        report = _bounded(
            lambda: generate(
                model,
                spec,
                GRID,
                path,
                dask_scheduler=cluster.address,
                resume=True,
                progress=False,
            )
        )
    assert report.skipped == len(reported) and report.solved == 16 - len(reported)
    _complete_and_equal(path, reference)


def test_every_worker_killed_is_a_clear_error_and_no_process_is_left(
    compass, tmp_path, monkeypatch
) -> None:
    model, spec = compass
    monkeypatch.setattr(executors, "DASK_WORKER_WAIT", 3.0)
    path = tmp_path / "lib.h5"
    lines: list[str] = []
    groups: list[int] = []
    # The error leaves the cluster's block too: its processes are ended all the same.
    with pytest.raises(TimeoutError) as exc, dask_cluster(2) as cluster:
        groups[:] = [p.pid for p in [cluster.scheduler, *cluster.workers]]
        address = cluster.address

        def progress(line: str) -> None:
            lines.append(line)
            if len(_reported(lines)) == 3:
                for i in range(len(cluster.workers)):
                    cluster.kill_worker(i)

        _bounded(
            lambda: generate(model, spec, GRID, path, dask_scheduler=address, progress=progress)
        )
    msg = str(exc.value)
    assert msg.startswith(f"dask_scheduler: no worker at {address} for 3 s"), msg
    assert f"dask worker {address}" in msg and "resume=True" in msg
    reported = _reported(lines)
    assert len(reported) >= 3 and set(reported.values()) == {"solved"}
    lib = GaitLibrary(path)
    assert {k: row["entry_status"] for k, row in lib.entries.items()} == reported
    assert len(groups) == 3 and all(process_group(g) == [] for g in groups)


def test_a_new_worker_finishes_the_run_of_killed_ones(compass, reference, tmp_path) -> None:
    model, spec = compass
    path = tmp_path / "lib.h5"
    lines: list[str] = []
    with dask_cluster(2) as cluster:

        def progress(line: str) -> None:
            lines.append(line)
            if len(_reported(lines)) == 3:
                for i in range(2):
                    cluster.kill_worker(i)
                cluster.start_worker()  # registers within DASK_WORKER_WAIT (60 s)

        report = _bounded(
            lambda: generate(
                model, spec, GRID, path, dask_scheduler=cluster.address, progress=progress
            )
        )
        assert cluster.alive() == [False, False, True]
    assert sorted(report.keys) == sorted(KEYS)
    _complete_and_equal(path, reference)


def test_no_dask_command_is_a_clear_error(monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    with pytest.raises(
        RuntimeError, match=r"the dask command is not installed beside .*gaitopt\[dask\]"
    ):
        with dask_cluster(1):
            pass  # pragma: no cover
