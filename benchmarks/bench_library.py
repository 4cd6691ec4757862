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
  >= 1.7x, on the wall time);
* **interpolation and refinement** (``--only interpolation`` runs this part
  alone): on the README's library (HZD, speeds 0.6 ... 0.9 m/s, slopes 0 and
  0.02 rad) and a 1-D speed sweep (0.6 ... 1.0 m/s, slope 0), at points
  between the grid points: the plain blend's status and periodicity residual,
  ``interpolate(refine=True)`` (iterations, wall time including the blend)
  against a cold ``optimize_gait`` at the same point (iterations, wall), and
  the relative cost difference of the two (the same optimum where it is ~1e-8;
  a larger one is another local optimum). Then the blend's residual at the
  midpoints of speed sweeps of spacing 0.2, 0.1 and 0.05 m/s.
"""

from __future__ import annotations

import argparse
import itertools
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
from gaitopt.library import GaitLibrary, generate
from gaitopt.library.grid import GridPoint, robot_for, spec_for


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=20, help="speeds in the sweep")
    parser.add_argument(
        "--only", choices=("generation", "interpolation"), help="run one part of the benchmark"
    )
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()} ({os.cpu_count()} cores), python "
        f"{platform.python_version()}, casadi {ca.__version__}"
    )
    robot, base = problems.default_problem("five_link")
    model = gaitopt.build_model(robot)
    if args.only != "interpolation":
        generation(model, base, args.points)
    if args.only != "generation":
        interpolation(model, base.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05))


def generation(model: gaitopt.BipedModel, base: gaitopt.GaitSpec, points: int) -> None:
    """The continuation and worker tables."""
    speeds = [round(float(v), 6) for v in np.linspace(0.5, 1.0, points)]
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


#: Column formats of the refinement table.
FORMATS = [
    None,
    None,
    None,
    ".2e",
    ".2f",
    None,
    ".1e",
    "d",
    ".2f",
    None,
    "d",
    ".2f",
    ".1f",
    ".1f",
    ".1e",
]


def interpolation(model: gaitopt.BipedModel, spec: gaitopt.GaitSpec) -> None:
    """The interpolation and refinement tables (see the module docstring)."""
    libraries = {
        "README (speed x slope)": (
            {"speed": [0.6, 0.7, 0.8, 0.9], "slope": [0.0, 0.02]},
            [
                {"speed": 0.65, "slope": 0.01},
                {"speed": 0.72, "slope": 0.01},
                {"speed": 0.75, "slope": 0.01},
                {"speed": 0.75, "slope": 0.005},
                {"speed": 0.85, "slope": 0.01},
                {"speed": 0.85, "slope": 0.015},
            ],
        ),
        "speed sweep (slope 0)": (
            {"speed": [0.6, 0.7, 0.8, 0.9, 1.0]},
            [{"speed": v} for v in (0.65, 0.75, 0.85, 0.95)],
        ),
    }
    rows, same = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for label, (grid, points) in libraries.items():
            path = Path(tmp, f"{len(rows)}.h5")
            generate(model, spec, grid, path, progress=False)
            lib = GaitLibrary(path, model)
            lib.interpolate(**points[0], refine=True)  # load the compiled solvers
            for pt in points:
                t0 = time.perf_counter()
                blend = lib.interpolate(**pt)
                t_blend = time.perf_counter() - t0
                t0 = time.perf_counter()
                refined = lib.interpolate(**pt, refine=True)
                t_refined = time.perf_counter() - t0
                point = GridPoint((), tuple(sorted(pt.items())))
                at = gaitopt.build_model(robot_for(lib.robot, point))
                t0 = time.perf_counter()
                cold = gaitopt.optimize_gait(at, spec_for(lib.base_spec, point))
                t_cold = time.perf_counter() - t0
                dcost = (refined.cost - cold.cost) / abs(cold.cost)
                same.append(abs(dcost) <= 1e-6)
                rows.append(
                    [
                        label,
                        ", ".join(f"{k} {v:g}" for k, v in pt.items()),
                        blend.status,
                        blend.metrics["periodicity_residual"],
                        t_blend,
                        refined.status,
                        refined.metrics["periodicity_residual"],
                        refined.iterations,
                        t_refined,
                        cold.status,
                        cold.iterations,
                        t_cold,
                        cold.iterations / max(refined.iterations, 1),
                        t_cold / t_refined,
                        dcost,
                    ]
                )
        print()
        print(
            format_table(
                [
                    "library",
                    "point",
                    "blend",
                    "blend residual",
                    "blend wall [s]",
                    "refined",
                    "refined residual",
                    "refined iterations",
                    "refined wall [s]",
                    "cold",
                    "cold iterations",
                    "cold wall [s]",
                    "cold / refined iterations",
                    "cold / refined wall",
                    "(refined - cold) / cold cost",
                ],
                rows,
                FORMATS,
                title="interpolate(refine=True) against a cold solve, five_link HZD (Bezier 5), "
                "wall of the refinement including the blend",
            )
        )
        print(f"the same optimum (cost within 1e-6): {sum(same)} of {len(same)} points")
        srows = []
        for spacing in (0.2, 0.1, 0.05):
            speeds = [round(float(v), 6) for v in np.arange(0.6, 1.0 + 1e-9, spacing)]
            path = Path(tmp, f"spacing{spacing}.h5")
            generate(model, spec, {"speed": speeds}, path, progress=False)
            lib = GaitLibrary(path, model)
            mids = [(a + b) / 2 for a, b in itertools.pairwise(speeds)]
            res = [lib.interpolate(speed=v).metrics["periodicity_residual"] for v in mids]
            upper = [r for v, r in zip(mids, res) if v > 0.8]
            srows.append(
                [
                    spacing,
                    len(res),
                    float(np.median(res)),
                    max(res),
                    max(upper),
                    sum(r <= 0.05 for r in res),
                ]
            )
        print()
        print(
            format_table(
                [
                    "spacing [m/s]",
                    "midpoints",
                    "median residual",
                    "max residual",
                    "max residual above 0.8 m/s",
                    "<= tol 0.05",
                ],
                srows,
                [".2f", "d", ".2e", ".2e", ".2e", "d"],
                title="Plain blend at the midpoints of speed sweeps 0.6 ... 1.0 m/s (slope 0)",
            )
        )


if __name__ == "__main__":
    main()
