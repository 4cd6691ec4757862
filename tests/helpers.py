"""Helpers shared by the test modules (plain functions; the fixtures are in conftest.py).

Importable as ``from helpers import arr`` because pytest puts this folder on
``sys.path`` (its default ``prepend`` import mode: ``tests/`` has no
``__init__.py``, so each test module's folder is its import root).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

import gaitopt
from gaitopt import problems

__all__ = [
    "arr",
    "flat_compass_gait",
    "free_five_link",
    "random_states",
    "write_v1_library",
]


def random_states(
    model: gaitopt.BipedModel, n: int, seed: int = 0, q_span: float = 0.6, dq_span: float = 2.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random ``(q, dq)`` pairs, uniform in ``[-q_span, q_span]`` rad and
    ``[-dq_span, dq_span]`` rad/s (reproducible by ``seed``)."""
    rng = np.random.default_rng(seed)
    return [
        (rng.uniform(-q_span, q_span, model.nq), rng.uniform(-dq_span, dq_span, model.nq))
        for _ in range(n)
    ]


def arr(x: Any) -> np.ndarray:
    """A CasADi DM (or anything array-like) as a squeezed float array."""
    return np.asarray(x, dtype=float).squeeze()


def process_group(pgid: int) -> list[int]:
    """Live processes of a process group, from /proc."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2 :].split()
            if fields[0] not in ("Z", "X") and int(fields[2]) == pgid:
                out.append(int(d))
    return out


def free_five_link(**changes: Any) -> tuple[Any, gaitopt.GaitSpec]:
    """The five_link robot and its free-trajectory problem: the default gait without
    its virtual constraints and mid-step clearance (the default before they were
    added), for the tests of free trajectories."""
    return problems.default_problem("five_link", hzd=None, mid_step_clearance=None, **changes)


def flat_compass_gait(**changes: Any) -> tuple[Any, gaitopt.GaitSpec]:
    """The hip-actuated compass gait on flat ground with a 0.5 m step (its default
    problem before the default moved to the passive gait's slope and step)."""
    robot = problems.get("compass_gait", actuated=True, slope=0.0)
    return robot, problems.default_gait("compass_gait", step_length=0.5, **changes)


#: The root attributes of a version-1 library file, in the order it wrote them.
V1_HEADER = (
    "format",
    "version",
    "gaitopt_version",
    "model_hash",
    "robot_json",
    "spec_json",
    "grid_json",
    "stability",
    "created",
)


def write_v1_library(v2_path: str | os.PathLike[str], out_path: str | os.PathLike[str]) -> Path:
    """Write the version-2 library folder ``v2_path`` as a version-1 library file
    ``out_path`` (one HDF5 file, the schema of :mod:`gaitopt.library.store_v1`):
    the root attributes from the index's header (``version = 1``) and every stored
    point's group copied unchanged from its shard under ``/gaits``."""
    import json
    import sqlite3

    import h5py

    from gaitopt._util.h5io import open_h5, write_attrs

    src, out = Path(v2_path), Path(out_path)
    db = sqlite3.connect((src / "index.sqlite").absolute().as_uri() + "?mode=ro", uri=True)
    try:
        header = dict(db.execute("SELECT name, value FROM header").fetchall())
        rows = db.execute("SELECT key, shard, point_index FROM entries").fetchall()
    finally:
        db.close()
    attrs: dict[str, Any] = {k: header[k] for k in V1_HEADER}
    attrs["version"] = 1
    rows.sort(key=lambda r: (json.loads(r[2]), r[0]))
    with open_h5(out, "w") as fh:
        write_attrs(fh, attrs)
        gaits = fh.create_group("gaits")
        for key, shard, _ in rows:
            with h5py.File(src / "shards" / shard, "r") as sh:
                sh.copy(sh["gaits"][key], gaits, name=key)
    return out
