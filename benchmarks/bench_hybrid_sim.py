"""Speed of simulate(..., hybrid=...): the point-foot gait, today's call, and feet.

Run: ``python benchmarks/bench_hybrid_sim.py [--t-final 10] [--repeats 3] [--tree PATH ...]``

Measured side by side in one run, in alternating order, best of ``repeats``
(the loops compiled beforehand, outside the timing):

``today``
    ``simulate(five_link, ComputedTorque(), gait)``: ``t_final`` seconds of
    the paper experiments' HZD gait at 1 kHz RK4, no hybrid gait;
``point foot``
    the same with ``hybrid=HybridGait.point_foot(model)`` (the same compiled
    loop and the domain records);
``seven_link heel_toe``
    ``simulate(seven_link, hybrid=HybridGait.heel_toe(model))`` from a
    flat-footed posture with a stance-ankle torque (it rolls onto the toe and
    falls: the run's simulated time is what it lasts), per simulated second.

``ratio`` divides each row's wall time per simulated second by ``today``'s.
With ``--tree PATH`` (repeatable) the ``today`` case also runs in a separate
process for each source tree (``PYTHONPATH=PATH``), alternating, best of
``repeats``, and a second table gives each tree's ratio to the first: the
point-foot speed before and after a change. Target: the point foot within
1.05x of today.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from typing import Any

import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt._util.tables import format_table
from gaitopt.apps.experiments import paper_gait
from gaitopt.controllers import ComputedTorque
from gaitopt.hybrid import HybridGait
from gaitopt.sim.disturbances import JointTorque
from gaitopt.sim.simulation import simulate

#: The point foot's target: its wall time over today's.
TARGET = 1.05

_CHILD = r"""
import sys, time
import gaitopt
from gaitopt import problems
from gaitopt.apps.experiments import paper_gait
from gaitopt.controllers import ComputedTorque
from gaitopt.sim.simulation import simulate
model = gaitopt.build_model(problems.get("five_link"))
gait = paper_gait(model)
t_final, repeats = float(sys.argv[1]), int(sys.argv[2])
simulate(model, ComputedTorque(), gait, t_final=0.1)
best = min(
    simulate(model, ComputedTorque(), gait, t_final=t_final).info["run"] for _ in range(repeats)
)
print(best)
"""


def _seven() -> tuple[Any, Any, np.ndarray]:
    model = gaitopt.build_model(problems.get("seven_link"))
    x0 = np.zeros(2 * model.nq)
    x0[4], x0[5], x0[7 + 4] = 0.4, 0.1, 0.5
    return model, HybridGait.heel_toe(model, friction=10.0), x0


def rows(t_final: float, repeats: int) -> list[list[Any]]:
    """The in-process table's rows: case, simulated s, wall s, wall per simulated s, ratio."""
    model = gaitopt.build_model(problems.get("five_link"))
    gait = paper_gait(model)
    point = HybridGait.point_foot(model)
    seven, heel_toe, x0 = _seven()
    push = [JointTorque(amplitude=60.0, joints=("stance_ankle",))]
    cases = {
        "today": lambda: simulate(model, ComputedTorque(), gait, t_final=t_final),
        "point foot": lambda: simulate(
            model, ComputedTorque(), gait, t_final=t_final, hybrid=point
        ),
        "seven_link heel_toe": lambda: simulate(
            seven, x0=x0, t_final=t_final, hybrid=heel_toe, disturbances=push
        ),
    }
    for run in cases.values():  # compile, outside the timing
        run()
    # case -> (simulated s, run s, run per simulated s), the best of the repeats.
    best: dict[str, tuple[float, float, float]] = {}
    for _ in range(repeats):
        for name, run in cases.items():
            res = run()
            simulated = float(res.t[-1]) if res.t.size else 0.0
            wall = float(res.info["run"])
            per = wall / max(simulated, 1e-9)
            if name not in best or per < best[name][2]:
                best[name] = (simulated, wall, per)
    base = best["today"][2]
    return [[name, sim, wall, per, per / base] for name, (sim, wall, per) in best.items()]


def tree_rows(trees: list[str], t_final: float, repeats: int) -> list[list[Any]]:
    """Today's case in one process per source tree, alternating: tree, run s, ratio."""
    best: dict[str, float] = {}
    for _ in range(repeats):
        for tree in trees:
            env = dict(os.environ, PYTHONPATH=tree)
            out = subprocess.run(
                [sys.executable, "-c", _CHILD, str(t_final), "1"],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            wall = float(out.stdout.split()[-1])
            best[tree] = min(best.get(tree, np.inf), wall)
    base = best[trees[0]]
    return [[tree, best[tree], best[tree] / base] for tree in trees]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per case (best taken)")
    ap.add_argument(
        "--tree",
        action="append",
        default=[],
        help="a source tree to time today's case in (repeatable; the first is the base)",
    )
    args = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    t0 = time.perf_counter()
    table = rows(args.t_final, args.repeats)
    print(
        format_table(
            ["case", "simulated [s]", "run [s]", "run per simulated s [s]", "ratio to today"],
            table,
            [None, ".3f", ".4f", ".5f", ".3f"],
        )
    )
    point = next(r for r in table if r[0] == "point foot")[4]
    print(f"point foot / today = {point:.3f} (target <= {TARGET})")
    if args.tree:
        print(
            format_table(
                ["tree", "today's run [s]", "ratio to the first"],
                tree_rows(args.tree, args.t_final, args.repeats),
                [None, ".4f", ".3f"],
            )
        )
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
