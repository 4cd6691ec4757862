"""Gait transitions from HZD gait libraries: 0.4 -> 0.9 -> 0.5 m/s in closed loop.

Run: ``python benchmarks/bench_transitions.py [--out folder]``

For five_link (HZD, Bezier degree 5, 5 cm mid-step clearance, 20 intervals)
and RABBIT (its default HZD problem, 25 intervals), a library over speed
0.3:1.0:0.1 m/s (cached in ``--out``), then computed torque walking the
schedule 0.4 m/s (steps 0-9), 0.9 m/s (10-24), 0.5 m/s (25-44) with a
:class:`gaitopt.library.LibraryReference`, three ways:

* ``blend="switch"`` (the default: the first Bezier coefficients of the step
  after a switch match the actual post-impact state);
* ``blend="none"`` (the new gait's coefficients as they are: the outputs
  jump at the switch);
* ``blend="switch"`` with ``max_change={"speed": 0.1}`` (intermediate gaits,
  at most 0.1 m/s per step).

Printed per robot and variant (and the per-step table of the default): the
steps to within 5 % of each target (and staying there), the final speed of
each stretch, the peak torque of the switch steps and of the whole run, and
the largest RMS output error of a step; whether the walker fell.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt._util.tables import format_table
from gaitopt.controllers import ComputedTorque
from gaitopt.library import GaitLibrary, LibraryReference, generate, parse_range

SCHEDULE = [(0, {"speed": 0.4}), (10, {"speed": 0.9}), (25, {"speed": 0.5})]
STEPS = 45
VARIANTS = {
    "blend at switches": {"blend": "switch"},
    "no blend": {"blend": "none"},
    "blend + max 0.1 m/s per step": {"blend": "switch", "max_change": {"speed": 0.1}},
}


def library(name: str, out: Path) -> tuple[gaitopt.BipedModel, GaitLibrary, float]:
    robot, spec = problems.default_problem(name)
    if spec.hzd is None:
        spec = spec.replace(hzd=gaitopt.HZD(5), mid_step_clearance=0.05)
    model = gaitopt.build_model(robot)
    path = out / f"{name}_speed.h5"
    t0 = time.perf_counter()
    if not path.exists():
        generate(model, spec, {"speed": parse_range("0.3:1.0:0.1")}, path, progress=False)
    return model, GaitLibrary(path), time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_transitions", help="library folder")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in ("five_link", "rabbit"):
        model, lib, t_lib = library(name, out)
        print(f"{name}: library of {len(lib)} gaits ({t_lib:.1f} s)")
        for label, options in VARIANTS.items():
            ref = LibraryReference(lib, SCHEDULE, model, **options)  # type: ignore[arg-type]
            t0 = time.perf_counter()
            run = gaitopt.simulate(model, ComputedTorque(), ref, t_final=90.0, max_steps=STEPS)
            wall = time.perf_counter() - t0
            rep = ref.report(run)
            s = rep.settling()
            switch_peak = max(
                (float(rep.rows["peak_torque"][k]) for k in (10, 25) if k < len(rep.rows)),
                default=float("nan"),
            )

            def steps(i: int, s: np.ndarray = s) -> str:
                if i >= len(s):
                    return "-"
                n = int(s["steps_to_target"][i])
                return str(n) if n >= 0 else "not reached"

            rows.append(
                [
                    name,
                    label,
                    "yes" if rep.fell else "no",
                    steps(1),
                    steps(2),
                    " / ".join(f"{v:.3f}" for v in s["final_speed"]),
                    switch_peak,
                    float(np.abs(run.u).max()),
                    float(np.nanmax(rep.rows["rms_y"])),
                    run.info["reference_updates"],
                    wall,
                ]
            )
            if label == "blend at switches":
                print(rep.table())  # every step of the default variant
            print(rep.settling_table())
    print()
    print(
        format_table(
            [
                "robot",
                "variant",
                "fell",
                "steps to 5 % (0.9)",
                "steps to 5 % (0.5)",
                "final speeds [m/s]",
                "peak torque at switches [N m]",
                "peak torque [N m]",
                "max RMS y [rad]",
                "updates",
                "wall [s]",
            ],
            rows,
            [None, None, None, None, None, None, ".1f", ".1f", ".2e", "d", ".1f"],
            title=f"0.4 -> 0.9 -> 0.5 m/s (switches at steps 10 and 25, {STEPS} steps)",
        )
    )


if __name__ == "__main__":
    main()
