"""Robustness sweeps: many closed-loop rollouts with the batched runner.

Run: ``python benchmarks/bench_robustness.py [--runs 1000] [--quick] [--subset 200]``

1,000 rollouts (``--runs``) of 10 s of five_link walking (the experiments'
HZD gait) at 1 kHz RK4 with a 1 kHz sampled controller, over a sweep of the
amplitude and the onset of a joint-torque disturbance
``tau_d = a exp(-0.1 (t - t0))``, with :func:`gaitopt.sim.batch.rollouts`,
measured side by side in one run (the machine is shared and noisy):

* computed torque: all runs (target <= 10 s per 1,000 runs);
* the adaptive SMC with the recurrent network: all runs (target <= 30 s);
* a loop of :func:`gaitopt.simulate` calls on an interleaved subset of
  ``--subset`` runs against the batched runner on the same subset (target
  >= 3x); the rows of both are compared value by value;
* the parallelisation on the same subset: one thread; N threads (a
  two-lane pipeline: one lane's compiled chunk call in a background thread
  while Python processes the other lane); N forked worker processes (the
  default).

The subset's measurements alternate, best of ``--repeats`` (2) each.

``--quick``: 100 runs and a subset of 40, a smoke test. Also reported: runs
per second, and the share of the wall time spent in the compiled chunk calls
(the rest is Python: event handling, impacts, metrics).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from typing import Any

import casadi as ca
import numpy as np

import gaitopt
from gaitopt import controllers, problems
from gaitopt._util.tables import format_table
from gaitopt.apps.experiments import paper_gait
from gaitopt.sim.batch import Rollout, RolloutResult, rollouts
from gaitopt.sim.disturbances import JointTorque
from gaitopt.sim.metrics import tracking_metrics
from gaitopt.sim.simulation import simulate


def sweep(controller: Any, n: int, t_final: float) -> list[Rollout]:
    """``n`` runs over amplitudes 0 ... 3 N m and onsets 2 ... 6 s (25 amplitudes)."""
    n_amp = min(25, n)
    n_on = max(1, math.ceil(n / n_amp))
    runs = []
    for a in np.linspace(0.0, 3.0, n_amp):
        for t0 in np.linspace(2.0, 6.0, n_on):
            runs.append(
                Rollout(
                    controller,
                    t_final,
                    disturbances=[JointTorque(start=float(t0), amplitude=float(a), decay=0.1)],
                    label={"amplitude": float(a), "onset": float(t0)},
                )
            )
    return runs[:n]


def same_row(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if a.keys() != b.keys():
        return False
    for k, va in a.items():
        vb = b[k]
        nan = isinstance(va, float) and isinstance(vb, float) and math.isnan(va) and math.isnan(vb)
        if not (va == vb or nan):
            return False
    return True


def loop(model: Any, gait: Any, runs: list[Rollout]) -> tuple[float, list[dict[str, Any]]]:
    """A loop of simulate calls and the same metrics as the runner's defaults."""
    t0 = time.perf_counter()
    rows = []
    for r in runs:
        s = simulate(model, r.controller, gait, t_final=r.t_final, disturbances=r.disturbances)
        m = tracking_metrics(s, model, event_time=r.event_time, steps_required=1)
        rows.append({**r.label, "status": s.status, "message": s.message, **m})
    return time.perf_counter() - t0, rows


def share(res: RolloutResult) -> float:
    """The fraction of the wall time in the compiled chunk calls (per worker)."""
    workers = res.info["threads"] if res.info["parallel"] == "processes" else 1
    return res.info["compiled_time"] / workers / res.info["wall"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--subset", type=int, default=200)
    parser.add_argument("--t-final", type=float, default=10.0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=2, help="of the subset's measurements")
    parser.add_argument("--quick", action="store_true", help="100 runs, a subset of 40")
    args = parser.parse_args()
    if args.quick:
        args.runs, args.subset = 100, 40
    n, T = args.runs, args.t_final
    threads = args.threads or len(os.sched_getaffinity(0))
    print(
        f"machine: {platform.machine()} ({os.cpu_count()} cores, {threads} usable), python "
        f"{platform.python_version()}, casadi {ca.__version__}, load average "
        f"{os.getloadavg()[0]:.2f}"
    )
    robot, _ = problems.default_problem("five_link")
    model = gaitopt.build_model(robot)
    gait = paper_gait(model)
    pc = controllers.paper_controllers(1e-3)
    cases = [
        ("computed torque", pc["computed-torque"], 10.0),
        ("adaptive SMC + RNN", pc["adaptive-smc+rnn"], 30.0),
    ]
    for _, c, _ in cases:  # compile (cached on disk) outside the timing
        rollouts(model, gait, sweep(c, 2, 0.1))

    rows, loop_rows, par_rows = [], [], []
    for name, c, target in cases:
        runs = sweep(c, n, T)
        res = rollouts(model, gait, runs, threads=threads)
        tgt = target * n / 1000
        st = ", ".join(f"{k} {v}" for k, v in sorted(res.statuses.items()))
        rows.append(
            [
                name,
                n,
                res.info["wall"],
                res.info["runs_per_s"],
                share(res),
                st,
                f"<= {tgt:g} s: {'met' if res.info['wall'] <= tgt else 'NOT met'}",
            ]
        )
        step = max(1, n // args.subset)
        sub = runs[::step][: args.subset]
        # The subset's measurements alternate, best of --repeats each (the
        # machine is shared: a neighbour's load lands on one of them).
        modes = (
            ("1 thread", 1, "threads"),
            (f"{threads} threads (two-lane pipeline)", threads, "threads"),
            (f"{threads} processes (fork, the default)", threads, "processes"),
        )
        best: dict[str, float] = {}
        shares: dict[str, float] = {}
        loop_wall = math.inf
        default_rows: list[dict[str, Any]] = []
        for _ in range(args.repeats):
            w, lrows = loop(model, gait, sub)
            loop_wall = min(loop_wall, w)
            for label, th, par in modes:
                r = rollouts(model, gait, sub, threads=th, parallel=par)
                if r.info["wall"] < best.get(label, math.inf):
                    best[label], shares[label] = r.info["wall"], share(r)
                if par == "processes":
                    default_rows = list(r.rows)
        same = sum(same_row(a, b) for a, b in zip(lrows, default_rows, strict=True))
        ours = best[modes[2][0]]
        ratio = loop_wall / ours
        loop_rows.append(
            [
                name,
                f"{len(sub)} of {n} (1 in {step})",
                loop_wall,
                ours,
                ratio,
                f"{same}/{len(sub)}",
                f">= 3x: {'met' if ratio >= 3 else 'NOT met'}",
            ]
        )
        for label, _, _ in modes:
            par_rows.append(
                [
                    name,
                    label,
                    best[label],
                    len(sub) / best[label],
                    best["1 thread"] / best[label],
                    shares[label],
                ]
            )

    print()
    print(
        format_table(
            ["controller", "runs", "wall [s]", "runs/s", "compiled share", "statuses", "target"],
            rows,
            [None, "d", ".2f", ".1f", ".2f", None, None],
            title=(
                f"{n} rollouts of {T:g} s at 1 kHz (h = 1e-3 s, 1 kHz sampled controller), "
                f"joint-torque amplitude x onset sweep, {threads} threads"
            ),
        )
    )
    print()
    print(
        format_table(
            [
                "controller",
                "runs measured",
                "simulate loop [s]",
                "rollouts [s]",
                "loop / rollouts",
                "identical rows",
                "target",
            ],
            loop_rows,
            [None, None, ".2f", ".2f", ".2f", None, None],
            title=(
                f"The batched runner against a loop of simulate calls on the same runs "
                f"(best of {args.repeats}, alternating)"
            ),
        )
    )
    print()
    print(
        format_table(
            ["controller", "workers", "wall [s]", "runs/s", "speed-up", "compiled share"],
            par_rows,
            [None, None, ".2f", ".1f", ".2f", ".2f"],
            title=(
                f"Parallelisation on the same {len(sub)} runs (best of {args.repeats}; "
                f"speed-up against 1 thread)"
            ),
        )
    )


if __name__ == "__main__":
    main()
