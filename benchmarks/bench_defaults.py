"""The presets' default gaits: cost, stability and steps walked, and the clearance trade-off.

Run: ``python benchmarks/bench_defaults.py [--part a|b|all]``

(a) the mid-step clearance rule: the five-link walker's and RABBIT's default
    gait (HZD, Bezier degree 5) with the mid-step clearance at several ratios
    of the leg length (0: none; :data:`gaitopt.problems.MID_STEP_CLEARANCE_RATIO`
    is the default), and the five-link walker's free trajectory at none and
    at the default ratio: cost, the swing foot's height at mid-step, Poincare
    max ``|lambda|`` under computed torque (time-based reference for free
    gaits, phase-based for HZD ones; ``-`` when no cycle was found), and the
    steps walked of 20 under computed torque, nominal.
(b) each preset's default gait (``problems.default_problem(name)``), and the
    compass gait's alternatives: cost, peak torque, duration, max ``|lambda|``
    under computed torque and steps walked of 20, and the same under PD for
    the compass gait.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt._util.tables import format_table
from gaitopt.controllers import PD, ComputedTorque

STEPS = 20
RATIOS = (0.0, 0.02, 0.04, 0.0625, 0.08, 0.10)


def walk(model, controller, gait) -> tuple[str, str]:
    """Max |lambda| and the steps walked (of :data:`STEPS`) under ``controller``."""
    if not gait.success:
        return "-", "-"
    t0 = time.perf_counter()
    cycle = gaitopt.find_limit_cycle(model, controller, gait)
    lam = f"{np.abs(cycle.eigenvalues).max():.3f}" if cycle.success else "-"
    t_final = 2 * STEPS * gait.duration
    run = gaitopt.simulate(model, controller, gait, t_final=t_final, max_steps=STEPS)
    print(
        f"  {gait.robot.name}: |lambda| {lam}, {run.n_steps} steps "
        f"({time.perf_counter() - t0:.1f} s)",
        file=sys.stderr,
        flush=True,
    )
    return lam, f"{run.n_steps}" if run.success else f"{run.n_steps} (fell)"


def clearance_table() -> str:
    rows = []
    for name in ("five_link", "rabbit"):
        robot, spec = problems.default_problem(name)
        model = gaitopt.build_model(robot)
        kinds = [("HZD(5)", spec)]
        if name == "five_link":
            kinds.append(("free", spec.replace(hzd=None)))
        for kind, base in kinds:
            ratios = RATIOS if kind == "HZD(5)" else (0.0, problems.MID_STEP_CLEARANCE_RATIO)
            for ratio in ratios:
                clearance = ratio * model.leg_length if ratio else None
                gait = gaitopt.optimize_gait(model, base.replace(mid_step_clearance=clearance))
                lam, steps = walk(model, ComputedTorque(), gait)
                rows.append(
                    [
                        name,
                        kind,
                        f"{ratio:g}",
                        "-" if clearance is None else f"{100 * clearance:.2f}",
                        gait.status,
                        f"{gait.cost:.1f}",
                        f"{100 * gait.metrics['mid_step_height']:.2f}",
                        lam,
                        steps,
                    ]
                )
    head = [
        "preset",
        "gait",
        "ratio",
        "clearance [cm]",
        "status",
        "cost",
        "mid-step height [cm]",
        "max |lambda| (CT)",
        f"steps of {STEPS} (CT)",
    ]
    return format_table(head, rows)


def defaults_table() -> str:
    rows = []
    cases = [(name, None, None) for name in problems.names()]
    flat = problems.get("compass_gait", actuated=True, slope=0.0)
    cases += [
        ("compass_gait", "flat ground, step 0.5 m (the former default)", flat),
        ("compass_gait", "slope, step 0.5 m", None),
    ]
    for name, variant, robot in cases:
        default_robot, spec = problems.default_problem(name)
        if variant is not None:
            spec = spec.replace(step_length=0.5)
        model = gaitopt.build_model(robot or default_robot)
        gait = gaitopt.optimize_gait(model, spec)
        row = [
            name,
            variant or "default",
            gait.status,
            f"{gait.cost:.4g}",
            f"{gait.metrics['peak_torque']:.3g}",
            f"{gait.duration:.3f}",
        ]
        row += list(walk(model, ComputedTorque(), gait))
        # PD on the compass gait only (on the five-link walkers it does not walk
        # the defaults, and the cycle search spends minutes failing).
        row += list(walk(model, PD(), gait)) if name == "compass_gait" else ["n/a", "n/a"]
        rows.append(row)
    head = [
        "preset",
        "gait",
        "status",
        "cost",
        "peak torque [N m]",
        "duration [s]",
        "max |lambda| (CT)",
        f"steps of {STEPS} (CT)",
        "max |lambda| (PD)",
        f"steps of {STEPS} (PD)",
    ]
    return format_table(head, rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=["a", "b", "all"], default="all")
    args = parser.parse_args()
    if args.part in ("a", "all"):
        print("(a) mid-step clearance, ratio of the leg length")
        print(clearance_table())
        print()
    if args.part in ("b", "all"):
        print("(b) the default gaits")
        print(defaults_table())


if __name__ == "__main__":
    main()
