"""Fuzzing the gait reader: N one-byte mutants of a gait file, counted by outcome.

Each mutant is read by ``gaitopt.load_gait`` in a child process (a crash of
the interpreter is counted, not fatal). Outcomes: ``ok`` (it loads: the
mutation hit raw data, which HDF5 does not checksum), ``error`` (a
``ValueError``/``OSError`` naming the file), ``uncaught:<type>`` (any other
exception), ``crash`` (the child died) and ``hang`` (no answer within the
child's time limit). Targets: 0 crashes, 0 hangs and 0 uncaught exceptions.

    python benchmarks/bench_fuzz.py [--mutants 3000] [--seed 0] [--file gait.h5]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

#: Mutants per child process, and the child's time limit, s (a hang is counted).
BATCH = 100
TIMEOUT = 60.0

CHILD = r"""
import json, sys, warnings
warnings.simplefilter("ignore")
import gaitopt
src, log, start, stop = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
muts = json.loads(open(log + ".muts").read())
data = open(src, "rb").read()
mutant = log + ".h5"
for i in range(start, stop):
    pos, val = muts[i]
    b = bytearray(data)
    b[pos] = val
    open(mutant, "wb").write(b)
    with open(log, "a") as f:
        f.write(f"{i} start\n")
    try:
        gaitopt.load_gait(mutant)
        kind = "ok"
    except (ValueError, OSError):
        kind = "error"
    except Exception as exc:
        kind = "uncaught:" + type(exc).__name__
    with open(log, "a") as f:
        f.write(f"{i} {kind}\n")
"""


def fuzz(path: Path, mutants: int, seed: int) -> dict[str, int]:
    """Counts by outcome of ``mutants`` one-byte mutants of ``path``."""
    data = path.read_bytes()
    rng = random.Random(seed)
    muts = [(rng.randrange(len(data)), rng.randrange(256)) for _ in range(mutants)]
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "log")
        Path(log + ".muts").write_text(json.dumps(muts))
        child = os.path.join(tmp, "child.py")
        Path(child).write_text(CHILD)
        outcome: dict[int, str] = {}
        #: Outcomes the parent assigns (a crash or a hang), kept apart from the log,
        #: whose "start" lines are read again after every child.
        marks: dict[int, str] = {}
        start = 0
        while start < mutants:
            stop = min(start + BATCH, mutants)
            try:
                r = subprocess.run(
                    [sys.executable, child, str(path), log, str(start), str(stop)],
                    check=False,
                    timeout=TIMEOUT,
                )
                code: int | None = r.returncode
            except subprocess.TimeoutExpired:
                code = None
            for line in Path(log).read_text().splitlines() if os.path.exists(log) else []:
                k, v = line.split(" ", 1)
                outcome[int(k)] = v
            outcome.update(marks)
            unfinished = [k for k in range(start, stop) if outcome.get(k, "start") == "start"]
            if not unfinished:
                start = stop
                continue
            # The child ended (or hung) inside the first mutant without an outcome.
            first = unfinished[0]
            marks[first] = outcome[first] = "hang" if code is None else f"crash (exit {code})"
            start = first + 1
    counts: dict[str, int] = {}
    for v in outcome.values():
        # "start" without an outcome: the child ended there unseen (counted as bad).
        key = "crash" if v.startswith("crash") else ("unfinished" if v == "start" else v)
        counts[key] = counts.get(key, 0) + 1
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutants", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--file", help="a gait file (default: the five_link default gait)")
    args = ap.parse_args()
    if args.file:
        path = Path(args.file)
    else:
        import gaitopt
        from gaitopt import problems

        robot, spec = problems.default_problem("five_link")
        gait = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
        path = gait.save(Path(tempfile.mkdtemp()) / "gait.h5")
    counts = fuzz(path, args.mutants, args.seed)
    bad = counts.get("crash", 0) + counts.get("hang", 0) + counts.get("unfinished", 0)
    bad += sum(v for k, v in counts.items() if k.startswith("uncaught"))
    print(f"{args.mutants} one-byte mutants of {path.name} ({path.stat().st_size} bytes)")
    for k in sorted(counts):
        print(f"  {k:24s} {counts[k]}")
    verdict = "met" if bad == 0 else "NOT met"
    print(f"crashes + hangs + unfinished + uncaught: {bad} (target 0: {verdict})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
