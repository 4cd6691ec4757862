"""Gait optimisation speed and memory, side by side with a naive CasADi baseline.

Run: ``python benchmarks/bench_gait.py [--repeats 3]``

(a) five_link free trajectory (the default gait without its virtual
    constraints and mid-step clearance, ``problems.default_problem("five_link",
    **FREE)``; Hermite-Simpson, N = 20): wall time of
    ``optimize_gait(model, spec)`` with the compile cache warm, in a fresh
    process (the time a CLI call pays) and repeated in one process; next to
    the same problem written directly with ``casadi.Opti`` and
    ``expand=True`` (explicit dynamics, the same bounds, cost and generic
    guess), timed in the same run. Targets: <= 0.15 s and >= 15x faster.
(b) rabbit HZD, Bezier degree 5, 25 Hermite-Simpson intervals (both stages
    of the HZD solve). Target: <= 0.3 s (TROPIC reports 1.5 s per RABBIT
    gait).
(c) a 10-gait speed sweep from 0.15 to 1.05 m/s (five_link with step length
    and duration free; rabbit HZD), three ways: by continuation
    (``gaitopt.optim.continuation.sweep``: the secant predictor along the
    chain, budgeted warm starts), each point from its neighbour's gait
    (``optimize_gait(..., guess=previous)``), and every point cold. Targets:
    continuation <= cold in iterations, and <= 2 s total (best of the repeats,
    after one untimed run; the process's CPU time beside it, for a loaded
    machine). ``--only sweep`` runs this part alone.
(d) peak resident memory of (a) and (b), each in its own process. Target:
    <= 300 MB.
(e) stability: the HZD gait with the stability constraint ``HZD(max_delta2=...)``
    against the same problem without it (wall time, cost, delta_zero^2 in the NLP,
    from the restricted map, and the closed loop's max |lambda| under computed
    torque), five_link (the experiments' gait) and RABBIT; and each preset's
    default gait's stability check (``StabilityCheck()``) against its solve, in
    one process and in a fresh one. Target: the check <= 25 % of the solve.
    ``--only stability`` runs this part alone.
(f) first touch: the first solve in a fresh process with an empty compile
    cache (``GAITOPT_CACHE_DIR`` a new folder), where the NLP runs in the
    CasADi virtual machine while its C compiles in the background, for the
    compass gait, five_link and RABBIT with Bezier degree 6 (the presets'
    default gaits; five_link and RABBIT are HZD problems, two structures
    each); side by side with the same process once the cache is warm (best of
    ``--repeats``), with the old behaviour, compile first
    (``GAITOPT_NLP_COMPILE=yes``), cold, and with no compiling at all
    (``GAITOPT_NLP_COMPILE=no``: the virtual machine's time, the floor of
    the cold case). Wall time of the whole process (start,
    imports, solve, exit) and of ``optimize_gait``; each compile left running
    by a process ends before the next measurement. Targets (on the solve in a
    fresh process, as in (a)): compass <= 0.6 s cold, five_link and RABBIT
    <= 2 s cold, every preset <= 0.15 s warm; beside them, a fresh ``python -c
    "import numpy, casadi"`` against 0.15 s: the floor of any fresh process on
    this machine. ``--only first`` runs this part alone.

The other parts compile first (``GAITOPT_NLP_COMPILE=yes`` unless set), so that a
warm-up leaves the cache warm for the fresh processes that follow.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt._util.tables import format_table
from gaitopt.optim.guess import generic_guess
from gaitopt.optim.transcription import Transcription

HERE = os.path.dirname(os.path.abspath(__file__))

#: The five_link default gait's changes to its free trajectory (no virtual
#: constraints, no mid-step clearance), the problem of (a) and (c).
FREE = {"hzd": None, "mid_step_clearance": None}
CHANGES = {"five_link": FREE, "rabbit": {}}

_CHILD = """
import json, resource, sys, time
import gaitopt
from gaitopt import problems
name = sys.argv[1]
robot, spec = problems.default_problem(name, **json.loads(sys.argv[2]))
t0 = time.perf_counter()
model = gaitopt.build_model(robot)
t1 = time.perf_counter()
gait = gaitopt.optimize_gait(model, spec)
t2 = time.perf_counter()
print(json.dumps({"model": t1 - t0, "optimize": t2 - t1, "status": gait.status,
                  "iterations": gait.iterations, "timing": gait.timing,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def child(name: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, name, json.dumps(CHANGES[name])],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def naive_opti(model: gaitopt.BipedModel, spec: gaitopt.GaitSpec) -> dict:
    """The five_link free gait written directly with casadi.Opti (expand=True)."""
    t0 = time.perf_counter()
    nq, nu = model.nq, model.nu
    nx, N = 2 * nq, spec.intervals
    opti = ca.Opti()
    X = opti.variable(nx, 2 * N + 1)
    U = opti.variable(nu, 2 * N + 1)
    h = spec.duration / N
    fd = model.functions["forward_dynamics"]

    def f(x: ca.MX, u: ca.MX) -> ca.MX:
        return ca.vertcat(x[nq:], fd(x[:nq], x[nq:], u))

    J = 0
    for k in range(N):
        x0, xm, x1 = X[:, 2 * k], X[:, 2 * k + 1], X[:, 2 * k + 2]
        u0, um, u1 = U[:, 2 * k], U[:, 2 * k + 1], U[:, 2 * k + 2]
        f0, fm, f1 = f(x0, u0), f(xm, um), f(x1, u1)
        opti.subject_to(xm == (x0 + x1) / 2 + h / 8 * (f0 - f1))
        opti.subject_to(x1 == x0 + h / 6 * (f0 + 4 * fm + f1))
        J += h / 6 * (ca.sumsqr(u0) + 4 * ca.sumsqr(um) + ca.sumsqr(u1))
    qN, dqN = X[:nq, -1], X[nq:, -1]
    qp, dqp, F, vl = model.functions["impact"](qN, dqN)
    opti.subject_to(X[:, 0] == ca.vertcat(qp, dqp))
    sw = model.functions["swing_foot"]
    swN = sw(qN, dqN)
    opti.subject_to(swN[2] == spec.step_length)
    opti.subject_to(swN[0] == 0)
    opti.subject_to(swN[1] <= -spec.min_impact_velocity)
    opti.subject_to(vl[1] >= 0)
    opti.subject_to(F[1] >= 0)
    opti.subject_to(opti.bounded(-spec.mu * F[1], F[0], spec.mu * F[1]))
    ja = model.functions["joint_angles"]
    grf = model.functions["grf"]
    for k in range(2 * N + 1):
        q, dq = X[:nq, k], X[nq:, k]
        if 0 < k < 2 * N:
            opti.subject_to(sw(q, dq)[0] >= spec.min_clearance)
        phi = ja(q)
        for j, name in enumerate(model.joint_names):
            if name in spec.joint_limits:
                lo, hi = spec.joint_limits[name]
                opti.subject_to(opti.bounded(lo, phi[j], hi))
        Fr = grf(q, dq, U[:, k])
        opti.subject_to(Fr[1] >= spec.min_normal_force)
        opti.subject_to(opti.bounded(-spec.mu * Fr[1], Fr[2], spec.mu * Fr[1]))
    for i, name in enumerate(model.coordinate_names):
        lo, hi = spec.angle_limits.get(name, spec.default_angle_limits)
        opti.subject_to(opti.bounded(lo, X[i, :], hi))
    vl_ = spec.velocity_limit
    opti.subject_to(opti.bounded(-vl_, ca.vec(X[nq:, :]), vl_))
    opti.subject_to(opti.bounded(-spec.torque_limit, ca.vec(U), spec.torque_limit))
    opti.minimize(J / spec.step_length)
    tr = Transcription(model, spec)
    guess = generic_guess(tr, spec, model.p_nominal)
    Xg = tr.layout.point_states(guess["X"], guess["A"], spec.duration)
    opti.set_initial(X, Xg)
    opti.set_initial(U, guess["U"])
    opti.solver(
        "ipopt",
        {
            "expand": True,
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": spec.solver.tol,
        },
    )
    sol = opti.solve_limited()
    t1 = time.perf_counter()
    st = opti.stats()
    return {
        "total": t1 - t0,
        "iterations": st["iter_count"],
        "status": st["return_status"],
        "cost": float(sol.value(J / spec.step_length)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--only", choices=["stability", "sweep", "first"], help="run one part only")
    args = parser.parse_args()
    if args.only == "first":
        first_touch_tables(args.repeats)
        return
    os.environ.setdefault("GAITOPT_NLP_COMPILE", "yes")  # see the module docstring
    if args.only == "stability":
        stability_tables(args.repeats)
        return
    if args.only == "sweep":
        sweep_table(args.repeats)
        return
    print(
        f"machine: {platform.machine()} ({os.cpu_count()} cores), python "
        f"{platform.python_version()}, casadi {ca.__version__}"
    )
    # Warm the compile cache (and report the cold compile once).
    for name in ("five_link", "rabbit"):
        robot, spec = problems.default_problem(name, **CHANGES[name])
        t0 = time.perf_counter()
        gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
        print(f"warm-up {name}: {time.perf_counter() - t0:.2f} s (includes any first compile)")

    rows = []
    # (a) five_link, free trajectory.
    robot, spec = problems.default_problem("five_link", **FREE)
    model = gaitopt.build_model(robot)
    fresh = [child("five_link") for _ in range(args.repeats)]
    best_fresh = min(fresh, key=lambda r: r["optimize"])
    inproc = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        g = gaitopt.optimize_gait(model, spec)
        inproc.append((time.perf_counter() - t0, g))
    t_in, g_in = min(inproc, key=lambda r: r[0])
    base = naive_opti(model, spec)
    rows.append(
        [
            "(a) five_link, fresh process",
            best_fresh["optimize"],
            best_fresh["iterations"],
            best_fresh["timing"]["setup"],
            best_fresh["timing"]["solve"],
            best_fresh["timing"]["evaluation"],
            best_fresh["rss_mb"],
            g_in.cost,
        ]
    )
    rows.append(
        [
            "(a) five_link, same process",
            t_in,
            g_in.iterations,
            g_in.timing["setup"],
            g_in.timing["solve"],
            g_in.timing["evaluation"],
            None,
            g_in.cost,
        ]
    )
    rows.append(
        [
            "(a) naive casadi.Opti, expand=True",
            base["total"],
            base["iterations"],
            None,
            None,
            None,
            None,
            base["cost"],
        ]
    )
    # (b) rabbit HZD.
    fresh_r = [child("rabbit") for _ in range(args.repeats)]
    best_r = min(fresh_r, key=lambda r: r["optimize"])
    robot_r, spec_r = problems.default_problem("rabbit")
    model_r = gaitopt.build_model(robot_r)
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        g = gaitopt.optimize_gait(model_r, spec_r)
        runs.append((time.perf_counter() - t0, g))
    t_r, g_r = min(runs, key=lambda r: r[0])
    rows.append(
        [
            "(b) rabbit HZD, fresh process",
            best_r["optimize"],
            best_r["iterations"],
            best_r["timing"]["setup"],
            best_r["timing"]["solve"],
            best_r["timing"]["evaluation"],
            best_r["rss_mb"],
            g_r.cost,
        ]
    )
    rows.append(
        [
            "(b) rabbit HZD, same process",
            t_r,
            g_r.iterations,
            g_r.timing["setup"],
            g_r.timing["solve"],
            g_r.timing["evaluation"],
            None,
            g_r.cost,
        ]
    )
    print()
    print(
        format_table(
            [
                "case",
                "wall [s]",
                "iterations",
                "setup [s]",
                "Ipopt [s]",
                "evaluation [s]",
                "peak RSS [MB]",
                "cost",
            ],
            rows,
            [None, ".3f", "d", ".4f", ".3f", ".4f", ".0f", ".2f"],
            title=f"Single gaits (best of {args.repeats})",
        )
    )
    ratio = base["total"] / best_fresh["optimize"]
    print()
    print(
        format_table(
            ["target", "measured", "met"],
            [
                [
                    "(a) <= 0.15 s (fresh process)",
                    f"{best_fresh['optimize']:.3f} s",
                    best_fresh["optimize"] <= 0.15,
                ],
                ["(a) >= 15x faster than the naive baseline", f"{ratio:.1f}x", ratio >= 15],
                [
                    "(b) <= 0.3 s (fresh process)",
                    f"{best_r['optimize']:.3f} s",
                    best_r["optimize"] <= 0.3,
                ],
                [
                    "(d) peak RSS (a) <= 300 MB",
                    f"{best_fresh['rss_mb']:.0f} MB",
                    best_fresh["rss_mb"] <= 300,
                ],
                [
                    "(d) peak RSS (b) <= 300 MB",
                    f"{best_r['rss_mb']:.0f} MB",
                    best_r["rss_mb"] <= 300,
                ],
            ],
            title="Targets",
        )
    )

    # (c) speed sweeps.
    sweep_table(args.repeats)
    stability_tables(args.repeats)
    first_touch_tables(args.repeats)
    usage = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\nthis benchmark process peaked at {usage:.0f} MB")


def sweep_table(repeats: int) -> None:
    """Part (c) of the module docstring."""
    from gaitopt.optim.continuation import sweep

    speeds = [round(float(v), 6) for v in np.linspace(0.15, 1.05, 10)]
    robot, spec = problems.default_problem("five_link", **FREE)
    five = spec.replace(step_length=None, duration=None, speed=0.5, duration_bounds=(0.25, 1.2))
    robot_r, spec_r = problems.default_problem("rabbit")
    cases = [
        ("five_link (free)", gaitopt.build_model(robot), five),
        ("rabbit (HZD)", gaitopt.build_model(robot_r), spec_r),
    ]

    def neighbour(model: gaitopt.BipedModel, specs: list) -> list:
        out, prev = [], None
        for sp in specs:
            g = gaitopt.optimize_gait(model, sp, guess=prev)
            out.append(g)
            prev = g if g.success else prev
        return out

    def cold(model: gaitopt.BipedModel, specs: list) -> list:
        return [gaitopt.optimize_gait(model, sp) for sp in specs]

    starts = [
        ("continuation (secant)", sweep),
        ("neighbour copy (old)", neighbour),
        ("cold (generic)", cold),
    ]
    rows = []
    for label, model, sp in cases:
        specs = [sp.replace(speed=v) for v in speeds]
        results = {}
        for name, fn in starts:
            fn(model, specs)  # untimed: every solver of the sweep built and loaded
            runs = []
            for _ in range(repeats):
                c0, t0 = time.process_time(), time.perf_counter()
                gaits = fn(model, specs)
                runs.append((time.perf_counter() - t0, time.process_time() - c0, gaits))
            results[name] = min(runs, key=lambda r: r[0])
        cold_its = sum(g.iterations for g in results["cold (generic)"][2])
        for name, _ in starts:
            wall, cpu, gaits = results[name]
            its = sum(g.iterations for g in gaits)
            rows.append(
                [
                    label,
                    name,
                    sum(g.success for g in gaits),
                    its,
                    wall,
                    cpu,
                    "-" if name.startswith("cold") else ("met" if its <= cold_its else "NOT met"),
                    "met" if wall <= 2.0 else "NOT met",
                ]
            )
    print()
    print(
        format_table(
            [
                "robot",
                "start",
                "solved / 10",
                "iterations",
                "wall [s]",
                "CPU [s]",
                "<= cold iterations",
                "<= 2 s",
            ],
            rows,
            [None, None, "d", "d", ".2f", ".2f", None, None],
            title=f"(c) Speed sweep 0.15 ... 1.05 m/s, 10 gaits (best of {repeats} by wall time)",
        )
    )


_CHECK_CHILD = """
import json, sys, time
import gaitopt
from gaitopt import problems
robot, spec = problems.default_problem(sys.argv[1])
model = gaitopt.build_model(robot)
gait = gaitopt.optimize_gait(model, spec.replace(stability=gaitopt.StabilityCheck()))
print(json.dumps({"solve": gait.timing["total"], "check": gait.stability.time,
                  "status": gait.stability.status, "radius": gait.stability.radius}))
"""


def _best(repeats: int, fn, *args):
    """The fastest of ``repeats`` calls ``fn(*args)``: (wall time, result)."""
    best = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, out)
    assert best is not None
    return best


def stability_tables(repeats: int) -> None:
    """Part (e) of the module docstring."""
    from gaitopt.optim.spec import HZD, StabilityCheck
    from gaitopt.sim.stability import evaluate

    closed = StabilityCheck(closed_loop=True)
    cases = []
    robot, spec = problems.default_problem("five_link")
    cases.append(("five_link", robot, spec.replace(hzd=HZD(5), mid_step_clearance=0.05)))
    robot, spec = problems.default_problem("rabbit")
    cases.append(("rabbit", robot, spec.replace(hzd=HZD(5))))
    rows = []
    for name, robot, spec in cases:
        model = gaitopt.build_model(robot)
        base = None
        for bound in (None, 0.5, 0.4, 0.3):
            sp = spec.replace(hzd=dataclasses.replace(spec.hzd, max_delta2=bound))
            gaitopt.optimize_gait(model, sp)  # warm
            wall, gait = _best(repeats, gaitopt.optimize_gait, model, sp)
            base = gait if bound is None else base
            rm = gaitopt.restricted_map(model, gait)
            report = evaluate(model, gait, closed)
            rows.append(
                [
                    name,
                    "-" if bound is None else f"{bound:g}",
                    gait.status,
                    gait.iterations,
                    wall,
                    wall / _best_wall(rows, name, wall),
                    gait.cost,
                    gait.cost / base.cost,
                    gait.metrics["hzd_delta2"],
                    rm.delta2,
                    report.max_abs,
                ]
            )
    print()
    print(
        format_table(
            [
                "robot",
                "max_delta2",
                "status",
                "iterations",
                "wall [s]",
                "wall / unbounded",
                "cost",
                "cost / unbounded",
                "delta^2 (NLP)",
                "delta^2 (restricted map)",
                "max |lambda| (closed loop)",
            ],
            rows,
            [None, None, None, "d", ".3f", ".2f", ".1f", ".3f", ".4f", ".4f", ".4f"],
            title="(e1) HZD gaits with the stability constraint (best of the repeats, warm cache)",
        )
    )
    rows = []
    for name in problems.names():
        robot, spec = problems.default_problem(name)
        model = gaitopt.build_model(robot)
        check = StabilityCheck()
        gaitopt.optimize_gait(model, spec.replace(stability=check))  # warm
        solve, gait = _best(repeats, gaitopt.optimize_gait, model, spec)
        check_wall, report = _best(repeats, evaluate, model, gait, check)
        out = subprocess.run(
            [sys.executable, "-c", _CHECK_CHILD, name], capture_output=True, text=True, check=True
        )
        fresh = json.loads(out.stdout.strip().splitlines()[-1])
        ratio = check_wall / solve
        rows.append(
            [
                name,
                "HZD" if spec.hzd is not None else "free",
                report.method,
                report.status,
                report.radius,
                solve,
                check_wall,
                ratio,
                fresh["solve"],
                fresh["check"],
                fresh["check"] / fresh["solve"],
                "met" if ratio <= 0.25 else "NOT met",
            ]
        )
    print()
    print(
        format_table(
            [
                "preset",
                "gait",
                "check",
                "verdict",
                "radius",
                "solve [s]",
                "check [s]",
                "check / solve",
                "fresh: solve [s]",
                "fresh: check [s]",
                "fresh: check / solve",
                "<= 25 %",
            ],
            rows,
            [None, None, None, None, ".4f", ".3f", ".3f", ".2f", ".3f", ".3f", ".2f", None],
            title="(e2) The default gaits' stability check (StabilityCheck()) against their solve",
        )
    )


def _best_wall(rows: list, name: str, wall: float) -> float:
    """The unbounded case's wall time of ``name`` (the first row of its block)."""
    for row in rows:
        if row[0] == name:
            return row[4]
    return wall


_FIRST_CHILD = """
import dataclasses, json, sys, time
t0 = time.perf_counter()
import gaitopt
from gaitopt import problems
name, degree = sys.argv[1], int(sys.argv[2])
robot, spec = problems.default_problem(name)
if degree:
    spec = spec.replace(hzd=dataclasses.replace(spec.hzd, bezier_degree=degree))
model = gaitopt.build_model(robot)
t1 = time.perf_counter()
gait = gaitopt.optimize_gait(model, spec)
t2 = time.perf_counter()
print(json.dumps({"before": t1 - t0, "solve": t2 - t1, "status": gait.status,
                  "cost": gait.cost, "compiled": gait.timing["compiled"],
                  "iterations": gait.iterations}))
"""

#: Part (f)'s problems: label, preset, Bezier degree (0: the preset's), cold target (s).
FIRST_CASES = (
    ("compass_gait", "compass_gait", 0, 0.6),
    ("five_link (HZD)", "five_link", 0, 2.0),
    ("RABBIT Bezier 6 (HZD)", "rabbit", 6, 2.0),
)
#: Part (f)'s target for the warm-cache solve in a fresh process (s).
WARM_TARGET = 0.15


def _first_child(name: str, degree: int, cache: str, mode: str) -> dict:
    """One fresh process solving ``name``'s default gait: its result and wall time."""
    from gaitopt._util import cbuild

    env = {
        **os.environ,
        "GAITOPT_CACHE_DIR": cache,
        "GAITOPT_NLP_COMPILE": mode,
        "GAITOPT_PROGRESS": "1",  # the progress lines, on a captured stderr
    }
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", _FIRST_CHILD, name, str(degree)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    wall = time.perf_counter() - t0
    got = json.loads(out.stdout.strip().splitlines()[-1])
    got["process"] = wall
    got["progress"] = [ln for ln in out.stderr.splitlines() if ln.startswith("gaitopt: ")]
    # The compiles it left running end before anything else is measured.
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        names = os.listdir(cache) if os.path.isdir(cache) else []
        locks = [p for p in names if p.endswith(".so.lock")]
        if all(cbuild.lock_is_free(Path(cache, p[: -len(".lock")])) for p in locks):
            break
        time.sleep(0.05)
    return got


def first_touch_tables(repeats: int) -> None:
    """Part (f) of the module docstring."""
    import tempfile

    rows, targets = [], []
    with tempfile.TemporaryDirectory(prefix="gaitopt-bench-first-") as tmp:
        for label, name, degree, target in FIRST_CASES:
            cold_dir, old_dir = os.path.join(tmp, f"{name}-cold"), os.path.join(tmp, f"{name}-old")
            cold = _first_child(name, degree, cold_dir, "auto")
            warm = min(
                (_first_child(name, degree, cold_dir, "auto") for _ in range(repeats)),
                key=lambda r: r["solve"],
            )
            old = _first_child(name, degree, old_dir, "yes")
            vm = _first_child(name, degree, os.path.join(tmp, f"{name}-vm"), "no")
            agree = max(abs(r["cost"] - warm["cost"]) for r in (cold, old, vm))
            for case, r in (
                ("cold, VM first (new)", cold),
                (f"warm (best of {repeats})", warm),
                ("cold, compile first (old)", old),
                ("VM only (compile no): the floor", vm),
            ):
                rows.append(
                    [
                        label,
                        case,
                        r["process"],
                        r["solve"],
                        r["before"],
                        r["status"],
                        r["iterations"],
                        bool(r["compiled"]),
                        len(r["progress"]),
                    ]
                )
            rows.append(
                [label, "max |cost difference|", None, None, None, f"{agree:.1e}"] + [None] * 3
            )
            targets.append(
                [
                    f"{label}: cold solve <= {target:g} s",
                    f"{cold['solve']:.3f} s (process {cold['process']:.3f} s)",
                    f"{old['solve'] / cold['solve']:.1f}x",
                    cold["solve"] <= target,
                ]
            )
            targets.append(
                [
                    f"{label}: warm solve <= {WARM_TARGET:g} s",
                    f"{warm['solve']:.3f} s (process {warm['process']:.3f} s)",
                    "",
                    warm["solve"] <= WARM_TARGET,
                ]
            )
    print()
    print(
        format_table(
            [
                "problem",
                "cache",
                "process [s]",
                "solve [s]",
                "imports+model [s]",
                "status",
                "iterations",
                "compiled",
                "progress lines",
            ],
            rows,
            [None, None, ".3f", ".3f", ".3f", None, "d", None, "d"],
            title="(f) First touch: the first solve in a fresh process",
        )
    )
    # The floor of any fresh process: the interpreter with numpy and casadi imported.
    floor = min(_bare_process() for _ in range(repeats))
    targets.append(
        [
            f"a fresh process: python -c 'import numpy, casadi' <= {WARM_TARGET:g} s",
            f"{floor:.3f} s",
            "",
            floor <= WARM_TARGET,
        ]
    )
    print()
    print(
        format_table(
            ["target", "measured", "old cold / new cold", "met"],
            targets,
            title="(f) Targets",
        )
    )


def _bare_process() -> float:
    """Wall time of a fresh ``python -c 'import numpy, casadi'``, s."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import numpy, casadi"], check=True)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
