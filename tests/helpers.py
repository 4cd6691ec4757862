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

__all__ = ["arr", "flat_compass_gait", "free_five_link", "random_states"]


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
