"""Kill and resume: SIGKILL a library generation at random moments, resume it, count.

A small compass_gait library (``--points`` grid points: ``--points / 2``
speeds on two slopes; ``--workers`` pool workers) is generated in a child
process, which is killed with SIGKILL ``--kills`` times, each at a random
moment up to ``--max-delay`` s after the run's first new commit; each time
the same command resumes it (``resume=True``), and a last run finishes it.
The library is a folder (an SQLite index and HDF5 shards, see
:mod:`gaitopt.library.store`). After each kill the script records:

``committed``
    the grid points in the index (the library must open);
``unreadable``
    committed points whose stored gait (or row) cannot be read;
``lost``
    points that were in the library before this run and are not after it;
``duplicated``
    points solved a second time (a stored point whose worker or time changed)
    or stored twice (two entries with one grid index);
``orphans``
    processes of the killed run (its workers, the resource tracker) still
    alive 5 s after the kill;
``stale tmp``
    the killed commit's temporary files, if any (a shard copy in
    ``shards/``, or the first commit's folder beside the library; the next
    run removes them);
``uncommitted``
    groups in the shards without a row in the index (a kill between a
    commit's shard append and its index transaction: not part of the
    library, solved again by the next run).

Targets: 0 unreadable, 0 lost, 0 duplicated, 0 orphans, and every point stored
once at the end.

    python benchmarks/bench_kill_resume.py [--points 30] [--workers 2] [--kills 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: Seconds a killed run's processes get to exit before they count as orphans.
GRACE = 5.0

CHILD = r"""
import sys
import gaitopt
from gaitopt import problems
from gaitopt.library import generate
robot, spec = problems.default_problem("compass_gait")
n, workers = int(sys.argv[2]), int(sys.argv[3])
speeds = [round(0.3 + 0.02 * k, 6) for k in range(n // 2)]
grid = {"speed": speeds, "slope": [0.04, 0.05]}
generate(gaitopt.build_model(robot), spec, grid, sys.argv[1], workers=workers,
         resume=True, progress=False)
"""


def group(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid`` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields[0] not in ("Z", "X") and int(fields[2]) == pgid:
            out.append(int(d))
    return out


def snapshot(path: Path) -> tuple[dict[str, Any], int]:
    """Per stored key: (grid index, (worker, elapsed)), and how many stored points do
    not read back; raises if the library does not open."""
    from gaitopt.library import GaitLibrary

    if not path.exists():
        return {}, 0
    lib = GaitLibrary(path)
    out, unreadable = {}, 0
    for k, r in lib.entries.items():
        out[k] = (r["index"], (r["worker"], r["elapsed"]))
        try:
            if r["entry_status"] != "error":
                lib.gait(k)
        except (ValueError, OSError):
            unreadable += 1
    return out, unreadable


def stored(path: Path) -> int:
    """How many points the library's index holds now (0 while it does not exist)."""
    from gaitopt.library.store import open_store

    try:
        return len(open_store(path).columns()[0])
    except (OSError, ValueError):
        return 0


def leftovers(path: Path, keys: set[str]) -> tuple[int, int]:
    """Temporary files of a killed commit, and shard groups the index does not list."""
    import h5py

    stale = len(list(path.parent.glob(f".{path.name}.*.tmp")))
    uncommitted = 0
    shards = path / "shards"
    if shards.is_dir():
        stale += len(list(shards.glob(".*.tmp")))
        for shard in shards.glob("*.h5"):
            with h5py.File(shard, "r") as fh:
                uncommitted += len(set(fh["gaits"]) - keys)
    return stale, uncommitted


def run(path: Path, points: int, workers: int, delay: float | None) -> dict[str, Any]:
    """One run of the generator, killed ``delay`` seconds after its first new commit
    (None: to the end)."""
    n0 = stored(path)
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(points), str(workers)],
        start_new_session=True,
        stderr=subprocess.DEVNULL,
    )
    t0 = time.perf_counter()
    if delay is not None:
        while proc.poll() is None and stored(path) <= n0:
            time.sleep(0.02)
        time.sleep(delay)
    if delay is None or proc.poll() is not None:
        proc.wait()
        wall = time.perf_counter() - t0
        return {"killed": False, "wall": wall, "orphans": 0, "code": proc.returncode}
    kill_at = time.perf_counter() - t0
    alive = len(group(proc.pid))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    t1 = time.perf_counter()
    while group(proc.pid) and time.perf_counter() - t1 < GRACE:
        time.sleep(0.05)
    left = group(proc.pid)
    for pid in left:  # do not leave them behind after counting them
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return {
        "killed": True,
        "wall": kill_at,
        "delay": delay,
        "processes": alive,
        "orphans": len(left),
        "exit_time": time.perf_counter() - t1,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-delay", type=float, default=0.25, help="latest kill, s after the run's first commit"
    )
    args = ap.parse_args()
    rng = random.Random(args.seed)
    path = Path(tempfile.mkdtemp()) / "killed"
    before: dict[str, Any] = {}
    rows = []
    totals = {"unreadable": 0, "lost": 0, "duplicated": 0, "orphans": 0}
    for k in range(args.kills + 1):
        last = k == args.kills
        delay = None if last else rng.uniform(0.0, args.max_delay)
        r = run(path, args.points, args.workers, delay)
        after, unreadable = snapshot(path)
        lost = [key for key in before if key not in after]
        resolved = [key for key in before if key in after and after[key][1] != before[key][1]]
        indices = [v[0] for v in after.values()]
        twice = len(indices) - len(set(indices))
        stale, uncommitted = leftovers(path, set(after))
        dup = len(resolved) + twice
        totals["unreadable"] += unreadable
        totals["lost"] += len(lost)
        totals["duplicated"] += dup
        totals["orphans"] += r["orphans"]
        if r["killed"]:
            what = f"kill at {r['wall']:.2f} s ({r['processes']} processes)"
            exit_time = f"{r['exit_time']:.2f}"
        else:
            what = f"{'final run' if last else 'ended before kill'} (exit {r['code']})"
            exit_time = "-"
        rows.append(
            [
                k + 1,
                what,
                len(before),
                len(after),
                unreadable,
                len(lost),
                dup,
                r["orphans"],
                exit_time,
                stale,
                uncommitted,
            ]
        )
        before = after
    heads = [
        "run",
        "what",
        "before",
        "committed",
        "unreadable",
        "lost",
        "duplicated",
        "orphans",
        "exit [s]",
        "stale tmp",
        "uncommitted",
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(heads, *rows)]
    line = "| " + " | ".join(f"{{:{w}}}" for w in widths) + " |"
    print(
        f"kill-and-resume: {args.points} compass_gait points, {args.workers} workers, "
        f"seed {args.seed}"
    )
    print(line.format(*heads))
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for row in rows:
        print(line.format(*[str(x) for x in row]))
    expected = 2 * (args.points // 2)  # speeds x two slopes
    complete = len(before) == expected
    verdict = "met" if not any(totals.values()) else "NOT met"
    print(
        f"total: unreadable {totals['unreadable']}, lost {totals['lost']}, duplicated "
        f"{totals['duplicated']}, orphans {totals['orphans']} (target 0/0/0/0: {verdict}); "
        f"final library: {len(before)} of "
        f"{expected} points ({'complete' if complete else 'INCOMPLETE'})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
