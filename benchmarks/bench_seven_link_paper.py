"""The paper's experiments A, B and C on seven_link's gaits with feet, by the fair protocol.

Run: ``python benchmarks/bench_seven_link_paper.py [--budget 8] [--cycle flat|heel-toe]
[--gait FILE] [--out DIR]``

The gait is seven_link's default problem, the flat-foot cycle
(:func:`gaitopt.problems.seven_link.default_gait`: 100 N on the heel and on
the toe at least, ``|u| <= 130`` N m, 1.5 cm of swing clearance), or with
``--cycle heel-toe`` its heel-toe cycle
(:func:`gaitopt.problems.seven_link.heel_toe_gait`: flat, toe, the heel
strike, heel), solved here unless ``--gait`` gives a file of it. Every
controller tracks the joint-space outputs ``y = S (q - q_d)``
(:func:`gaitopt.apps.evaluation.experiment_reference`); on the flat foot the
robot is fully actuated and the sliding-mode laws are the joint-space law
``u = g^-1 [...]``.

The protocol of :mod:`gaitopt.apps.evaluation`, the same for every family:
the plant's 150 N m torque limit, sensor noise, 1 kHz zero-order-hold
controllers; ``--budget`` objective evaluations per family (each runs the
training cases A, B +30 % and C at 2 s, 12 steps), half a Sobol sample and half
Nelder-Mead; then every family, as published and tuned, on the paper's
scenarios A, B (+10 ... +50 %) and C (the push at the hip) and on the 14 held-out
cases (20 steps each); the pushes act through the points' Jacobians about each
contact domain's anchor. The
runs of a gait of domains go one by one (the batched runner has no contact
domains), so the full budget of 40 does not fit a short run: the budget
printed in the tables is the one every family got.

``--out DIR`` writes ``tuning.json``, ``paper.md``/``paper.csv`` and
``comparison.md``/``comparison.csv``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gaitopt
from gaitopt import problems
from gaitopt.apps import evaluation, experiments


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budget", type=int, default=8, help="evaluations per family (>= 4)")
    ap.add_argument(
        "--cycle",
        choices=("flat", "heel-toe"),
        default="flat",
        help="the gait problem: the default flat-foot cycle, or heel_toe_gait()",
    )
    ap.add_argument("--gait", help="a file of the cycle's gait (else solved here)")
    ap.add_argument("--steps", type=int, default=20, help="steps of the paper's and held-out runs")
    ap.add_argument("--no-held-out", action="store_true", help="skip the held-out cases")
    ap.add_argument("--out", help="folder for the tables and the tuning")
    args = ap.parse_args()

    t0 = time.perf_counter()
    robot, spec = problems.default_problem("seven_link")
    if args.cycle == "heel-toe":
        spec = problems.module("seven_link").heel_toe_gait()
    model = gaitopt.build_model(robot)
    if args.gait:
        gait = gaitopt.load_gait(args.gait, model=model)
        if gait.spec != spec:
            raise SystemExit(f"--gait {args.gait}: not the gait problem of --cycle {args.cycle}")
    elif args.cycle == "heel-toe":
        gait = gaitopt.optimize_gait(model, spec)
    else:
        gait = experiments.paper_gait(model)
    m = gait.metrics
    print(
        f"gait: {gait.status}, {m['step_length']:.3f} m in {m['duration']:.3f} s "
        f"({m['speed']:.3f} m/s), peak torque {m['peak_torque']:.1f} N m, least normal "
        f"force {m['min_normal_force']:.1f} N, largest friction ratio "
        f"{m['max_friction_ratio']:.3f} ({time.perf_counter() - t0:.0f} s)"
    )
    protocol = evaluation.Protocol(budget=args.budget)
    say = print
    tuning = evaluation.tune(model, gait, protocol=protocol, progress=say)
    print()
    print(tuning.table())
    print(f"tuning: {tuning.wall:.0f} s")
    results = []
    for conf, ctrls in (
        ("as published", evaluation.as_published(protocol.sample_time)),
        ("tuned", tuning.controllers()),
    ):
        t1 = time.perf_counter()
        res = experiments.paper(
            model,
            gait,
            controllers=ctrls,
            steps=args.steps,
            configuration=conf,
            torque_limit=protocol.torque_limit,
            progress=say,
        )
        results.append(res)
        print()
        print(res.table())
        print(f"paper, {conf}: {time.perf_counter() - t1:.0f} s")
    held = None
    if not args.no_held_out:
        t1 = time.perf_counter()
        held = experiments.comparison(model, gait, tuning, steps=args.steps, progress=say)
        print()
        print(held.summary())
        print()
        print(held.table())
        print(f"held-out: {time.perf_counter() - t1:.0f} s")
    if args.out:
        out = Path(args.out)
        written = [tuning.save(out / "tuning.json")]
        written += list(experiments.ExperimentResult.merge(results).save(out))
        if held is not None:
            written += list(held.save(out))
        print("saved " + ", ".join(str(p) for p in written))
    print(
        f"budget {protocol.budget} evaluations per family; total {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
