"""A small gait library on a process pool, and a gait looked up between grid points.

Run: ``python gait_library.py [--workers 2]`` (writes the library folder ``library``
into the current folder; an interrupted run resumes with ``resume=True``).
"""

from __future__ import annotations

import argparse

import gaitopt
from gaitopt import problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    args = parser.parse_args()
    robot, spec = problems.default_problem("five_link")
    model = gaitopt.build_model(robot)
    spec = spec.replace(hzd=gaitopt.HZD(bezier_degree=5), mid_step_clearance=0.05)
    grid = {"speed": [0.6, 0.8], "slope": [0.0, 0.02]}
    report = gaitopt.generate_library(
        model, spec, grid, "library", workers=args.workers, overwrite=True, progress=False
    )
    print(report.table())
    lib = gaitopt.GaitLibrary("library")
    print(f"{len(lib)} solved gaits")
    nearest = lib.query(speed=0.65, slope=0.0)
    print(f"nearest to 0.65 m/s: {nearest.metrics['speed']:.3f} m/s ({nearest.status})")
    between = lib.interpolate(speed=0.7, slope=0.01)
    print(f"between grid points: {between.status} ({between.message})")


if __name__ == "__main__":
    main()
