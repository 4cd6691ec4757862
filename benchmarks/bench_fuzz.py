"""Fuzzing the gait and library readers: N one-byte mutants of a gait file and of a
library, counted by outcome.

Each gait mutant is read by ``gaitopt.load_gait``, each library mutant is
opened with ``GaitLibrary`` and used (``summary``, every stored gait and
stability record, ``query``), in a child process (a crash of the
interpreter is counted, not fatal). A library folder (version 2) is mutated
in one of its files at a time: half of the mutants change a byte of its
``index.sqlite``, half a byte of one of its shards (``shards/NNNNNN.h5``); a
version-1 library file is mutated like a gait file. Outcomes: ``ok`` (it
loads: the mutation hit bytes that nothing reads, such as free space or
padding; HDF5 headers are checksummed, arrays by Fletcher-32, and the index
is checked row by row), ``error`` (a ``ValueError``/``OSError`` naming the
file), ``uncaught:<type>`` (any other exception), ``crash`` (the child died)
and ``hang`` (no answer within the child's time limit). Targets: 0 crashes, 0
hangs and 0 uncaught exceptions.

    python benchmarks/bench_fuzz.py [--mutants 3000] [--seed 0] [--file gait.h5]
        [--library-mutants 300] [--library LIB] [--library-v1 OLD.h5]

``--mutants 0`` or ``--library-mutants 0`` skips that part; ``--library``
is a library folder (default: a small compass_gait library) and
``--library-v1`` a version-1 file (default: ``tests/data/library_v1.h5``).
A library read raises ``LookupError`` where it has no solved gait to return
(counted as an error; its subclasses ``KeyError`` and ``IndexError`` count as
uncaught).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: Mutants per child process, and the child's time limit, s (a hang is counted).
BATCH = 100
TIMEOUT = 60.0

CHILD = r"""
import json, os, shutil, sys, warnings
warnings.simplefilter("ignore")
import gaitopt
from gaitopt.library import GaitLibrary

def read_gait(path):
    gaitopt.load_gait(path)

def read_library(path):
    lib = GaitLibrary(path)
    lib.summary(as_pandas=False)
    for key in lib.entries:  # every stored gait (what iterating over lib yields, and more)
        lib.stability(key)
        if lib.entries[key]["entry_status"] != "error":
            lib.gait(key)
    len(lib)
    first = {name: values[0] for name, values in lib.grid.axes.items()}
    lib.query(**first)

src, log, kind = sys.argv[1], sys.argv[2], sys.argv[5]
start, stop = int(sys.argv[3]), int(sys.argv[4])
read = read_library if kind == "library" else read_gait
muts = json.loads(open(log + ".muts").read())
if os.path.isdir(src):  # a library folder: one of its files mutated at a time
    mutant = log + ".lib"
    shutil.rmtree(mutant, ignore_errors=True)  # a crashed child's copy
    shutil.copytree(src, mutant)
else:
    mutant = log + ".h5"
originals = {}
for i in range(start, stop):
    rel, pos, val = muts[i]
    target = os.path.join(mutant, rel) if rel else mutant
    if rel not in originals:
        originals[rel] = open(os.path.join(src, rel) if rel else src, "rb").read()
    b = bytearray(originals[rel])
    b[pos] = val
    open(target, "wb").write(b)
    with open(log, "a") as f:
        f.write(f"{i} start\n")
    try:
        read(mutant)
        kind_ = "ok"
    except (ValueError, OSError):
        kind_ = "error"
    except LookupError as exc:
        kind_ = "error" if type(exc) is LookupError else "uncaught:" + type(exc).__name__
    except Exception as exc:
        kind_ = "uncaught:" + type(exc).__name__
    open(target, "wb").write(originals[rel])  # the next mutant changes one byte only
    with open(log, "a") as f:
        f.write(f"{i} {kind_}\n")
"""


def targets(path: Path) -> list[str]:
    """The files a mutant may change: ``""`` (the file itself) for a gait or a
    version-1 library file; for a library folder, ``index.sqlite`` and its shards."""
    if not path.is_dir():
        return [""]
    shards = sorted(p.relative_to(path).as_posix() for p in (path / "shards").glob("*.h5"))
    if not (path / "index.sqlite").is_file() or not shards:
        raise ValueError(f"{path}: not a library folder with an index and shards")
    return ["index.sqlite", *shards]


def fuzz(path: Path, mutants: int, seed: int, kind: str = "gait") -> dict[str, int]:
    """Counts by outcome of ``mutants`` one-byte mutants of ``path``: a gait file
    (``kind="gait"``), or (``kind="library"``) a library folder (half of the
    mutants in its index, half in its shards) or a version-1 library file."""
    if kind not in ("gait", "library"):
        raise ValueError(f"kind: expected 'gait' or 'library', got {kind!r}")
    if kind == "gait" and path.is_dir():
        raise ValueError(f"{path}: a folder, not a gait file")
    files = targets(path)
    sizes = {rel: (path / rel if rel else path).stat().st_size for rel in files}
    rng = random.Random(seed)
    muts = []
    for _ in range(mutants):
        # A folder: the index or (as often) one of the shards.
        rel = files[0] if len(files) == 1 or rng.random() < 0.5 else rng.choice(files[1:])
        muts.append((rel, rng.randrange(sizes[rel]), rng.randrange(256)))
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
                    [sys.executable, child, str(path), log, str(start), str(stop), kind],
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


def small_library(
    folder: Path, speeds: tuple[float, ...] = (0.3, 0.35, 0.4), stability: bool = True
) -> Path:
    """A small compass_gait library folder (``speeds`` on one slope; with
    ``stability``, the stability analyses stored too)."""
    import gaitopt
    from gaitopt import problems
    from gaitopt.library import generate

    robot, spec = problems.default_problem("compass_gait")
    path = folder / "library"
    grid = {"speed": list(speeds), "slope": [0.05]}
    generate(gaitopt.build_model(robot), spec, grid, path, stability=stability, progress=False)
    return path


def report(what: str, path: Path, mutants: int, counts: dict[str, int]) -> int:
    """Print the counts of one fuzz run; return crashes + hangs + uncaught."""
    bad = counts.get("crash", 0) + counts.get("hang", 0) + counts.get("unfinished", 0)
    bad += sum(v for k, v in counts.items() if k.startswith("uncaught"))
    files = [path / rel if rel else path for rel in targets(path)]
    size = sum(f.stat().st_size for f in files)
    print(f"{mutants} one-byte mutants of {what} {path.name} ({len(files)} files, {size} bytes)")
    for k in sorted(counts):
        print(f"  {k:24s} {counts[k]}")
    verdict = "met" if bad == 0 else "NOT met"
    print(f"crashes + hangs + unfinished + uncaught: {bad} (target 0: {verdict})")
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutants", type=int, default=3000, help="mutants of the gait file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--file", help="a gait file (default: the five_link default gait)")
    ap.add_argument("--library-mutants", type=int, default=300, help="mutants per library")
    ap.add_argument("--library", help="a library folder (default: a small compass_gait one)")
    ap.add_argument(
        "--library-v1", help="a version-1 library file (default: tests/data/library_v1.h5)"
    )
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    if args.mutants > 0:
        if args.file:
            path = Path(args.file)
        else:
            import gaitopt
            from gaitopt import problems

            robot, spec = problems.default_problem("five_link")
            gait = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
            path = gait.save(tmp / "gait.h5")
        counts = fuzz(path, args.mutants, args.seed)
        report("the gait file", path, args.mutants, counts)
    if args.library_mutants > 0:
        lib = Path(args.library) if args.library else small_library(tmp)
        counts = fuzz(lib, args.library_mutants, args.seed, kind="library")
        report("the library folder", lib, args.library_mutants, counts)
        if args.library_v1:
            v1 = Path(args.library_v1)
        else:  # a copy: the fixture stays as it is
            v1 = tmp / "library_v1.h5"
            shutil.copy(Path(__file__).resolve().parent.parent / "tests/data/library_v1.h5", v1)
        counts = fuzz(v1, args.library_mutants, args.seed, kind="library")
        report("the version-1 library file", v1, args.library_mutants, counts)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
