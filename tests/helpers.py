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

__all__ = ["arr", "random_states"]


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
