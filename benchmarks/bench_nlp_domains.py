"""The point-foot gait through the multi-domain transcription, side by side with before.

Run: ``python benchmarks/bench_nlp_domains.py [--repeats 5] [--base fa491ef] [--new HEAD]``

The package of ``--base`` (a git revision, default ``fa491ef``: the last commit before
the multi-domain transcription, so the point-foot code as it was) and of ``--new``
(default ``HEAD``) are exported to temporary folders; every measurement runs in a
fresh child process, alternating between the two codes ("old" and "new"), with a
warm compile cache (each code has its own compiled NLPs, built by one warm-up
child each). Per problem (the presets' default gaits: the five_link free trajectory
of ``bench_gait.py`` (a), RABBIT's HZD gait (b), the compass gait):

- ``build``: the symbolic NLP (``Transcription(...).sparse_nlp().build()``) and its
  bounds, the work of a structure's first solve;
- ``fresh``: ``optimize_gait`` in a fresh process (warm cache), and ``same``: the best
  of ``--inner`` solves in one process.

Printed: the best of ``--repeats`` of each, old and new, their ratio new / old
(target <= 1.10), and whether the cost and iterations agree bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gaitopt._util.tables import format_table  # noqa: E402

BASE = "fa491ef"
"""The default ``--base``: the commit before the multi-domain transcription."""

PROBLEMS = {
    "five_link free (a)": ("five_link", {"hzd": None, "mid_step_clearance": None}),
    "rabbit HZD (b)": ("rabbit", {}),
    "compass_gait": ("compass_gait", {}),
}

_CHILD = """
import json, sys, time
t0 = time.perf_counter()
import gaitopt
from gaitopt import problems
from gaitopt.optim.transcription import Transcription
name, changes, repeats = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
robot, spec = problems.default_problem(name, **changes)
model = gaitopt.build_model(robot)
t1 = time.perf_counter()
gait = gaitopt.optimize_gait(model, spec)
t2 = time.perf_counter()
same = []
for _ in range(repeats):
    s0 = time.perf_counter()
    gaitopt.optimize_gait(model, spec)
    same.append(time.perf_counter() - s0)
b0 = time.perf_counter()
tr = Transcription(model, spec)
tr.sparse_nlp().build()
tr.layout.bounds(model, spec)
build = time.perf_counter() - b0
print(json.dumps({"fresh": t2 - t1, "same": min(same), "build": build, "cost": gait.cost,
                  "iterations": gait.iterations, "success": gait.success,
                  "file": gaitopt.__file__}))
"""


def child(tree: Path, name: str, changes: dict, repeats: int, cache: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "GAITOPT_CACHE_DIR": cache}
    env.setdefault("GAITOPT_NLP_COMPILE", "yes")
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, name, json.dumps(changes), str(repeats)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=tree,  # python -c puts the working folder first on the path
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["file"].startswith(str(tree)), (got["file"], tree)
    return got


def parser() -> argparse.ArgumentParser:
    """The command line (``--base`` defaults to :data:`BASE`)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="child processes of each code")
    parser.add_argument("--inner", type=int, default=10, help="solves timed in each child")
    parser.add_argument(
        "--base",
        default=BASE,
        help="git revision of the old code (default: the commit before the multi-domain "
        "transcription)",
    )
    parser.add_argument("--new", default="HEAD", help="git revision of the new code")
    parser.add_argument(
        "--only",
        choices=sorted({name for name, _ in PROBLEMS.values()}),
        help="time this preset's problem alone",
    )
    return parser


def main() -> None:
    args = parser().parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for key, rev in (("old", args.base), ("new", args.new)):
            trees[key] = Path(tmp) / key
            trees[key].mkdir()
            archive = subprocess.run(
                ["git", "-C", str(ROOT), "archive", rev, "gaitopt"],
                capture_output=True,
                check=True,
            ).stdout
            subprocess.run(["tar", "-x", "-C", str(trees[key])], input=archive, check=True)
        cache = str(Path(tmp) / "cache")
        rows = []
        for label, (name, changes) in PROBLEMS.items():
            if args.only is not None and name != args.only:
                continue
            for tree in trees.values():  # warm-up: compile each code's NLP
                child(tree, name, changes, 1, cache)
            runs: dict[str, list[dict]] = {"old": [], "new": []}
            for _ in range(args.repeats):
                for key, tree in trees.items():
                    runs[key].append(child(tree, name, changes, args.inner, cache))
            best = {
                key: {k: min(r[k] for r in rs) for k in ("fresh", "same", "build")}
                for key, rs in runs.items()
            }
            same_result = all(
                r["cost"] == runs["old"][0]["cost"]
                and r["iterations"] == runs["old"][0]["iterations"]
                for r in runs["old"] + runs["new"]
            )
            for kind in ("build", "fresh", "same"):
                ratio = best["new"][kind] / best["old"][kind]
                rows.append(
                    [
                        label,
                        kind,
                        f"{best['old'][kind] * 1e3:.1f} ms",
                        f"{best['new'][kind] * 1e3:.1f} ms",
                        f"{ratio:.3f}",
                        "met" if ratio <= 1.10 else "NOT met",
                        "yes" if same_result else "NO",
                    ]
                )
        print(
            format_table(
                ["problem", "measure", "old", "new", "new / old", "<= 1.10", "same cost, its"],
                rows,
                title=f"point-foot gaits: {args.new} (new) vs {args.base} (old) "
                f"(best of {args.repeats} processes x {args.inner} solves, warm cache)",
            )
        )


if __name__ == "__main__":
    main()
