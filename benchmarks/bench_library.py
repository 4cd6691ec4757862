"""Gait-library generation: continuation vs cold starts, and 1 vs 2 workers.

Run: ``python benchmarks/bench_library.py [--points 20]``

Measured side by side in one run on the five_link preset:

* **continuation vs cold start** on a 20-point speed sweep (0.5 ... 1.0 m/s,
  step length 0.5 m), for HZD gaits (Bezier degree 5, 5 cm mid-step
  clearance) and for free trajectories: total Ipopt iterations and wall
  time of ``generate`` in process (target: >= 3x fewer iterations);
* **1 vs 2 workers**: the same HZD sweep on two slopes (two continuation
  chains, 2 x 20 gaits) with a process pool of one and of two workers:
  throughput in gaits per second, with the pool's start-up (spawning and
  importing, about 1 s) and without it (first to last result) (target
  >= 1.7x, on the wall time).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt._util.tables import format_table
from gaitopt.library import generate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=20, help="speeds in the sweep")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()} ({os.cpu_count()} cores), python "
        f"{platform.python_version()}, casadi {ca.__version__}"
    )
    robot, base = problems.default_problem("five_link")
    model = gaitopt.build_model(robot)
    speeds = [round(float(v), 6) for v in np.linspace(0.5, 1.0, args.points)]
    specs = {
        "HZD (Bezier 5)": base.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05),
        "free trajectory": base.replace(hzd=None, mid_step_clearance=None),
    }
    rows, ratio_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for label, spec in specs.items():
            # Compile outside the timing.
            generate(
                model,
                spec,
                {"speed": speeds[:1]},
                Path(tmp, "warmup.h5"),
                overwrite=True,
                progress=False,
            )
            res = {}
            for mode in ("continuation", "cold"):
                r = generate(
                    model,
                    spec,
                    {"speed": speeds},
                    Path(tmp, f"{mode}.h5"),
                    overwrite=True,
                    progress=False,
                    continuation=mode == "continuation",
                )
                res[mode] = r
                rows.append(
                    [label, mode, r.solved, r.iterations, r.iterations / len(speeds), r.wall]
                )
            c, k = res["continuation"], res["cold"]
            ratio_rows.append(
                [
                    label,
                    k.iterations / c.iterations,
                    k.wall / c.wall,
                    k.iterations / c.iterations >= 3,
                ]
            )
        print()
        print(
            format_table(
                ["problem", "start", "solved", "iterations", "per gait", "wall [s]"],
                rows,
                [None, None, "d", "d", ".1f", ".2f"],
                title=f"{len(speeds)}-point speed sweep, five_link, in process",
            )
        )
        print()
        print(
            format_table(
                [
                    "problem",
                    "cold / continuation iterations",
                    "cold / continuation wall",
                    "target (>= 3x) met",
                ],
                ratio_rows,
                [None, ".2f", ".2f", None],
                title="Continuation vs cold start",
            )
        )
        spec = specs["HZD (Bezier 5)"]
        grid = {"speed": speeds, "slope": [0.0, 0.02]}
        wrows = []
        walls: dict[int, float] = {}
        steady: dict[int, float] = {}
        for n in (1, 2):
            t0 = time.perf_counter()
            r = generate(
                model,
                spec,
                grid,
                Path(tmp, f"w{n}.h5"),
                executor="process",
                workers=n,
                overwrite=True,
                progress=False,
            )
            walls[n] = time.perf_counter() - t0
            steady[n] = r.steady_throughput
            wrows.append([n, r.solved, r.iterations, walls[n], r.done / walls[n], steady[n]])
        print()
        print(
            format_table(
                [
                    "workers",
                    "solved",
                    "iterations",
                    "wall [s]",
                    "gaits / s",
                    "gaits / s after start-up",
                ],
                wrows,
                ["d", "d", "d", ".2f", ".2f", ".2f"],
                title=(
                    f"{2 * len(speeds)} HZD gaits (2 slopes x {len(speeds)} speeds), process pool"
                ),
            )
        )
        speedup = walls[1] / walls[2]
        steady_up = steady[2] / steady[1]
        print()
        print(
            format_table(
                ["", "value"],
                [
                    ["throughput 2 / 1 workers (wall)", f"{speedup:.2f}"],
                    ["throughput 2 / 1 workers (after start-up)", f"{steady_up:.2f}"],
                    ["target (>= 1.7x) met", speedup >= 1.7],
                ],
            )
        )


if __name__ == "__main__":
    main()
