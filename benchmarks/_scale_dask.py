"""Throughput of a library on a Dask cluster of separate processes vs the process pool.

Run: ``python benchmarks/_scale_dask.py [--points 200]``

The same compass_gait grid (``n_points``: ``n_points / 2`` speeds from 0.4 to
0.85 m/s on the slopes 0.03 and 0.06 rad, two continuation chains) is
generated side by side in one run, in alternating order, best of 2:

``process pool``
    ``generate(..., workers=2)``: a pool of 2 spawned processes;
``dask``
    ``generate(..., dask_scheduler=address)`` against ``dask scheduler`` and
    2 ``dask worker`` processes (``--nthreads 1 --no-nanny``) started by
    :func:`gaitopt._util.dask_processes.dask_cluster`: a new cluster for each
    run, started before the clock (as a cluster is running before a job), so
    that its workers import gaitopt and build the models within the run, as
    the pool's workers do.

``wall`` is the time of the ``generate`` call (the pool's start-up or the
client's connection included); ``steady gaits/s`` counts from the first to
the last result (:attr:`~gaitopt.library.generate.LibraryReport.steady_throughput`);
``ratio to pool`` divides gaits/s by the pool's. The solvers are compiled
once beforehand (the compile cache), outside the timing. Target: dask >= 0.8x
the pool.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt._util.dask_processes import dask_cluster
from gaitopt._util.tables import format_table
from gaitopt.library import generate

#: The table's columns (the rows of :func:`throughput_rows`).
HEADERS = ["backend", "points", "wall [s]", "gaits/s", "steady gaits/s", "ratio to pool"]
#: Their formats.
FORMATS = [None, "d", ".2f", ".2f", ".2f", ".2f"]
#: The target: dask's gaits/s over the pool's.
TARGET = 0.8


def _grid(n_points: int) -> dict[str, list[float]]:
    n = max(1, n_points // 2)
    speeds = [round(float(v), 6) for v in np.linspace(0.4, 0.85, n)]
    return {"speed": speeds, "slope": [0.03, 0.06]}


def throughput_rows(n_points: int = 200) -> list[list[Any]]:
    """The table's rows (:data:`HEADERS`): the process pool, then Dask.

    Parameters
    ----------
    n_points : int
        Grid points (rounded down to an even number: two slopes).

    Returns
    -------
    list of list
        ``[backend, points, wall, gaits/s, steady gaits/s, ratio to pool]``.
    """
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    grid = _grid(n_points)
    points = 2 * len(grid["speed"])
    best: dict[str, tuple[float, float, int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        # Compile outside the timing.
        generate(model, spec, {"speed": grid["speed"][:1]}, Path(tmp, "w.h5"), progress=False)
        order = [("process pool", "dask"), ("dask", "process pool")]
        for rep, backends in enumerate(order):
            for backend in backends:
                out = Path(tmp, f"{backend}-{rep}.h5")
                if backend == "dask":
                    with dask_cluster(2) as cluster:
                        t0 = time.perf_counter()
                        r = generate(
                            model, spec, grid, out, dask_scheduler=cluster.address, progress=False
                        )
                        wall = time.perf_counter() - t0
                else:
                    t0 = time.perf_counter()
                    r = generate(model, spec, grid, out, workers=2, progress=False)
                    wall = time.perf_counter() - t0
                if backend not in best or wall < best[backend][0]:
                    best[backend] = (wall, r.steady_throughput, r.done)
    rows = []
    pool_rate = best["process pool"][2] / best["process pool"][0]
    for backend in ("process pool", "dask"):
        wall, steady, done = best[backend]
        rate = done / wall
        rows.append([backend, points, wall, rate, steady, rate / pool_rate])
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=200, help="grid points (even)")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()} ({os.cpu_count()} cores), python "
        f"{platform.python_version()}"
    )
    rows = throughput_rows(args.points)
    print(
        format_table(
            HEADERS,
            rows,
            FORMATS,
            title=f"compass_gait library, 2 workers, best of 2 (target: dask >= {TARGET}x pool)",
        )
    )
    print(f"target met: {rows[1][-1] >= TARGET}")


if __name__ == "__main__":
    main()
