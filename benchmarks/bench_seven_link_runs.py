"""seven_link's stored gaits in closed loop, one run per row: how each controller ends.

Run: ``python benchmarks/bench_seven_link_runs.py [--flat FILE] [--heel-toe FILE] [--seeds 5]``

Not a tuning and not the fair protocol's comparison (that is
``bench_seven_link_paper.py``): each controller as published
(:func:`gaitopt.apps.evaluation.as_published`, sampled at 1 kHz), on the
ideal plant and on the evaluation's (150 N m, sensor noise 2e-4 rad and
2e-3 rad/s, one seed per run), tracking the joint-space outputs of
:func:`gaitopt.apps.evaluation.experiment_reference`. The tables:

1. the flat-foot default gait (``tests/data/seven_link_flat_gait.h5`` unless
   ``--flat``), each family on both plants for 10 s, and the default
   continuous ``ComputedTorque()`` for 20 steps on the ideal plant;
2. the same gait, 20 steps under the evaluation's plant, seeds 1 to
   ``--seeds``, computed torque and the sliding-mode law;
3. the heel-toe gait (``tests/data/heel_toe_gait.h5`` unless ``--heel-toe``),
   20 steps under the evaluation's plant, seeds 1 to ``--seeds``, every family.

Each row is a run's status, its steps and its message (what ended it). The
runs are deterministic (the noise is seeded): the tables are the same on
every machine, only the printed wall time is not.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gaitopt
from gaitopt import problems
from gaitopt.apps.evaluation import as_published, experiment_reference
from gaitopt.controllers import ComputedTorque
from gaitopt.sim.plant import Plant

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
HEADER = "| controller | plant | status | steps | message |\n|---|---|---|---:|---|"


def _plant(seed: int) -> Plant:
    return Plant(torque_limit=150.0, noise_q=2e-4, noise_dq=2e-3, seed=seed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flat", default=str(DATA / "seven_link_flat_gait.h5"))
    ap.add_argument("--heel-toe", default=str(DATA / "heel_toe_gait.h5"))
    ap.add_argument("--seeds", type=int, default=5, help="seeds 1 to this (>= 1)")
    args = ap.parse_args()
    if args.seeds < 1:
        raise SystemExit(f"--seeds: must be >= 1, got {args.seeds}")

    t0 = time.perf_counter()
    model = gaitopt.build_model(problems.get("seven_link"))
    published = as_published(1e-3)

    def table(title: str, gait: gaitopt.Gait, runs: list[tuple]) -> None:
        ref = experiment_reference(model, gait)
        print(f"\n{title}\n{HEADER}")
        for name, ctrl, plant_name, plant, kw in runs:
            res = gaitopt.simulate(model, ctrl, ref, plant=plant, **kw)
            print(f"| {name} | {plant_name} | {res.status} | {res.n_steps} | {res.message} |")

    flat = gaitopt.load_gait(args.flat, model=model)
    steps20 = {"t_final": 20.5 * flat.duration, "max_steps": 20}
    continuous = ("ComputedTorque() (continuous)", ComputedTorque(), "ideal", None, steps20)
    runs: list[tuple] = [continuous]
    for name, ctrl in published.items():
        runs.append((f"{name} (1 kHz)", ctrl, "ideal", None, {"t_final": 10.0}))
        runs.append((f"{name} (1 kHz)", ctrl, "evaluation, seed 1", _plant(1), {"t_final": 10.0}))
    table("The flat-foot default gait, 10 s (the continuous law 20 steps):", flat, runs)

    seeds = range(1, args.seeds + 1)
    runs = [
        (f"{name} (1 kHz)", published[name], f"evaluation, seed {s}", _plant(s), steps20)
        for name in ("computed-torque", "smc")
        for s in seeds
    ]
    table("The flat-foot default gait, 20 steps under the evaluation's plant:", flat, runs)

    heel_toe = gaitopt.load_gait(args.heel_toe, model=model)
    steps20 = {"t_final": 20.5 * heel_toe.duration, "max_steps": 20}
    runs = [
        (f"{name} (1 kHz)", ctrl, f"evaluation, seed {s}", _plant(s), steps20)
        for name, ctrl in published.items()
        for s in seeds
    ]
    table("The heel-toe gait, 20 steps under the evaluation's plant:", heel_toe, runs)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
