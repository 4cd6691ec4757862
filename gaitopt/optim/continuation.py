"""Sweeps and continuation chains: each gait started from a prediction along the chain.

A *chain* is a sequence of gait problems that differ in a few numbers (a speed
sweep, a library's chain along its first axis), each at a *parameter* (a
point of R^k: the numbers that vary). :class:`Continuation` holds a chain's
solved gaits and chooses the start of its next point; :func:`sweep` solves a
list of problems in order through one. Library generation
(:func:`gaitopt.library.generate.generate`) uses the same class per chain.

The rule (:meth:`Continuation.start`):

1. no solved point before it (the chain's first point): **cold**, the generic
   guess (message "cold: no solved point before it in the chain");
2. two solved points of the same NLP structure before it, on a line with the
   new parameter and no more than :data:`MAX_RATIO` times their spacing
   beyond the last: the **secant predictor**, the NLP variables ``w`` and both
   multiplier vectors extrapolated linearly from those two points
   (:func:`extrapolate`; ``w`` clipped to the new bounds), started as Ipopt's
   primal-dual warm start (mode ``"predicted"`` of :mod:`gaitopt.optim.ipopt`)
   within :func:`budget` iterations (at most
   :data:`~gaitopt.optim.ipopt.NEIGHBOUR_MAX_ITER`; message "start: secant
   predictor from 2 points"); where it fails, the neighbour's primal-dual warm
   start of 3. (without the restart), then cold;
3. one solved point (or two that do not fit 2.): the **neighbour**, its
   solution and multipliers as a primal-dual warm start within
   :data:`RACE_BUDGET` iterations, then its solution alone (a primal restart)
   within :func:`budget` iterations (message "start: the neighbour at ...");
4. after :data:`MAX_FAILURES` consecutive failed warm starts: **cold**
   (message "cold: predicted: ..."), since the solutions are jumping between
   optima along the chain.

Where the warm starts fail within their budgets the point is solved cold
(:func:`gaitopt.optim.warmstart.run_planned`); the chain goes on from its
last two solved points, whichever start found them.

Why the neighbour copy loses and the secant does not: on the 10-gait speed
sweeps of ``benchmarks/bench_gait.py`` (0.1 m/s apart) the neighbour's
solution is far from the new optimum (the cost triples between neighbours),
and a primal-dual warm start from it with a small barrier parameter stalls:
of 9 warm starts 8 (five_link, free step) and 5 (RABBIT HZD) hit their
iteration limit and were restarted. The secant's error is second order in the
spacing: every one of its starts converged, in 8 to 24 iterations against
22 to 314 cold.

Why it cannot lose by much: a warm start is abandoned after its budget,
which is the chain's last cold iteration count (at least :data:`MIN_BUDGET`),
so a point costs at most its cold solve plus that budget plus
:data:`RACE_BUDGET` (the neighbour's primal-dual warm start), and after
:data:`MAX_FAILURES` such losses in a row the chain starts cold. It can lose
where the optimum jumps between branches (the secant extrapolates the jump;
the neighbour fallback then usually converges), where the warm start finds
another (sometimes cheaper) local optimum than the cold solve would, and on
finely spaced sweeps, where the neighbour copy converges well too and the
extrapolated multipliers cost a few iterations (20 speeds 0.5 ... 1.0 m/s,
five_link: 275 iterations against the copy's 264 free, 305 against 284 HZD;
cold 507 and 1720).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..model.biped import BipedModel
from .gait import Gait
from .ipopt import NEIGHBOUR_MAX_ITER, WARM_MAX_ITER
from .solve import optimize_gait
from .spec import GaitSpec
from .warmstart import PLAN, usable_state

__all__ = [
    "MAX_FAILURES",
    "MAX_RATIO",
    "MIN_BUDGET",
    "RACE_BUDGET",
    "Continuation",
    "Parameter",
    "Start",
    "budget",
    "extrapolate",
    "sweep",
]

#: The secant extrapolates at most this many spacings of its two points beyond the last.
MAX_RATIO = 2.0
#: The fewest iterations a warm start gets.
MIN_BUDGET = 20
#: Iterations of the primal-dual warm start from a single neighbour before its
#: solution alone is tried (``optimize_gait``'s budget for a neighbour).
RACE_BUDGET = NEIGHBOUR_MAX_ITER
#: Consecutive failed warm starts after which a chain's next point starts cold.
MAX_FAILURES = 2

_VECTORS = ("w", "lam_x", "lam_g")

#: A point's position along a chain: a number or a vector of numbers.
Parameter = float | Sequence[float] | np.ndarray


def extrapolate(
    p1: Parameter,
    y1: np.ndarray,
    p2: Parameter,
    y2: np.ndarray,
    p: Parameter,
) -> np.ndarray | None:
    """The secant through ``(p1, y1)`` and ``(p2, y2)`` at ``p``: ``y2 + a (y2 - y1)``
    with ``p = p2 + a (p2 - p1)``.

    ``None`` where ``p1 == p2``, where ``p`` is not on the line through ``p1``
    and ``p2`` (relative 1e-9), or where ``|a| > MAX_RATIO``.
    """
    a1, a2, a = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (p1, p2, p))
    d = a2 - a1
    nd = float(d @ d)
    if not nd > 0.0:
        return None
    ratio = float((a - a2) @ d) / nd
    off = a - a2 - ratio * d
    if float(np.linalg.norm(off)) > 1e-9 * max(1.0, float(np.linalg.norm(a - a2))):
        return None
    if abs(ratio) > MAX_RATIO:
        return None
    y1, y2 = np.asarray(y1, dtype=float), np.asarray(y2, dtype=float)
    return y2 + ratio * (y2 - y1)


def budget(cold_iterations: int | None) -> int:
    """A warm start's iteration budget: the chain's last cold iteration count (at least
    :data:`MIN_BUDGET`; :data:`NEIGHBOUR_MAX_ITER` where none is known)."""
    if cold_iterations is None:
        return NEIGHBOUR_MAX_ITER
    return min(WARM_MAX_ITER, max(MIN_BUDGET, int(cold_iterations)))


@dataclass(frozen=True)
class Start:
    """How a chain's next point starts: ``guess`` for ``optimize_gait`` (``None``:
    cold) and ``note``, a message for a cold start ("" for a warm one, whose gait's
    message names its start)."""

    guess: Gait | None
    note: str
    kind: str  # "cold", "secant" or "neighbour"


def _label(p: np.ndarray) -> str:
    return ", ".join(f"{v:.6g}" for v in p)


class Continuation:
    """One continuation chain: its solved gaits and the start of its next point.

    Use :meth:`solve` point by point, or :meth:`start`, ``optimize_gait`` and
    :meth:`record` where the solve runs elsewhere (a library's workers). See
    the module docstring for the rule.
    """

    def __init__(self) -> None:
        self._history: list[tuple[np.ndarray, Gait]] = []
        self._cold: int | None = None
        self._failures = 0
        self._last: Start | None = None

    def __len__(self) -> int:
        """The solved gaits the next prediction may use (at most 2)."""
        return len(self._history)

    def seed(self, gait: Gait, parameter: Parameter) -> None:
        """Add a solved gait found elsewhere (a stored one) at ``parameter``."""
        if gait.success:
            self._push(np.atleast_1d(np.asarray(parameter, dtype=float)), gait)

    def _push(self, p: np.ndarray, gait: Gait) -> None:
        self._history = [*self._history[-1:], (p, gait)]

    def start(self, parameter: Parameter) -> Start:
        """The start of the point at ``parameter`` (the rule of the module docstring)."""
        p = np.atleast_1d(np.asarray(parameter, dtype=float))
        if not self._history:
            st = Start(None, "cold: no solved point before it in the chain", "cold")
        elif self._failures >= MAX_FAILURES:
            st = Start(
                None,
                f"cold: predicted: the last {self._failures} warm starts in this chain failed",
                "cold",
            )
        else:
            st = self._secant(p) or self._neighbour()
        self._last = st
        return st

    def _secant(self, p: np.ndarray) -> Start | None:
        if len(self._history) < 2:
            return None
        (p1, g1), (p2, g2) = self._history
        s1, s2 = g1.solver_state, g2.solver_state
        if not (usable_state(s1) and usable_state(s2)):
            return None  # a damaged state predicts nothing (the neighbour's is checked)
        if s1.get("structure") != s2.get("structure") or not all(
            k in s1 and k in s2 and np.shape(s1[k]) == np.shape(s2[k]) for k in _VECTORS
        ):
            return None
        state: dict[str, object] = {"structure": s2["structure"]}
        for k in _VECTORS:
            y = extrapolate(p1, s1[k], p2, s2[k], p)
            if y is None:
                return None
            state[k] = y
        how = f"secant predictor from 2 points ({_label(p1)} and {_label(p2)})"
        state[PLAN] = {
            "how": how,
            "mode": "predicted",
            "budget": min(NEIGHBOUR_MAX_ITER, budget(self._cold)),
            "then": self._neighbour(restart=False).guess,
        }
        return Start(dataclasses.replace(g2, solver_state=state), "", "secant")

    def _neighbour(self, restart: bool = True) -> Start:
        p2, g2 = self._history[-1]
        how = f"the neighbour at {_label(p2)}"
        state = dict(g2.solver_state)
        if all(k in state for k in _VECTORS):
            # The primal-dual race, then its solution alone within the budget.
            rest = budget(self._cold) if restart else 0
            state[PLAN] = {"how": how, "budget": RACE_BUDGET, "restart": rest}
        else:  # its solution alone: a primal restart from it
            state[PLAN] = {"how": how, "budget": budget(self._cold)}
        return Start(dataclasses.replace(g2, solver_state=state), "", "neighbour")

    def record(self, gait: Gait, parameter: Parameter) -> None:
        """Take the result of the point :meth:`start` was last asked about."""
        p = np.atleast_1d(np.asarray(parameter, dtype=float))
        st, self._last = self._last, None
        warm = st is not None and st.kind != "cold"
        failed_warm = warm and gait.solver_state.get("start") == "cold"
        if not warm or failed_warm:
            cold = gait.iterations - int(gait.timing.get("stage1_iterations", 0) if warm else 0)
            if gait.success:
                self._cold = max(1, cold)
        if failed_warm:
            self._failures += 1
        elif warm and gait.success:
            self._failures = 0
        elif not warm:
            self._failures = 0
        if gait.success:
            self._push(p, gait)

    def solve(self, model: BipedModel, spec: GaitSpec, parameter: Parameter) -> Gait:
        """Solve the chain's next point ``spec`` at ``parameter`` and record it."""
        st = self.start(parameter)
        gait = optimize_gait(model, spec, guess=st.guess)
        if st.note:
            gait = dataclasses.replace(gait, message=f"{gait.message}; {st.note}")
        self.record(gait, parameter)
        return gait


def _parameters(specs: Sequence[GaitSpec]) -> list[np.ndarray]:
    """The numbers that vary between ``specs`` (top-level numeric fields)."""
    dicts = [s.to_dict() for s in specs]
    keys = [
        k
        for k, v in dicts[0].items()
        if all(isinstance(d.get(k), (int, float)) and not isinstance(d.get(k), bool) for d in dicts)
    ]
    varying = [k for k in keys if len({d[k] for d in dicts}) > 1]
    return [np.array([float(d[k]) for k in varying]) for d in dicts]


def sweep(
    model: BipedModel,
    specs: Sequence[GaitSpec],
    parameters: Sequence[Parameter] | None = None,
) -> list[Gait]:
    """Solve ``specs`` in order as one continuation chain (:class:`Continuation`).

    Parameters
    ----------
    model : BipedModel
        The robot.
    specs : sequence of GaitSpec
        The problems, in chain order (a speed sweep: increasing speeds).
    parameters : sequence of float or of float vectors, optional
        Each problem's position along the chain, for the secant predictor.
        By default the top-level numeric fields of the specs that vary between
        them (for a speed sweep, the speed).

    Returns
    -------
    list of Gait
        One per spec, in order; each message names its start ("start: secant
        predictor from 2 points ...", "start: the neighbour at ...", or
        "cold: ..."). Failed solves are returned, not raised.
    """
    specs = list(specs)
    for i, sp in enumerate(specs):
        if not isinstance(sp, GaitSpec):
            raise ValueError(f"specs[{i}]: expected a GaitSpec, got {type(sp).__name__}")
    if parameters is None:
        params = _parameters(specs) if specs else []
    else:
        params = [np.atleast_1d(np.asarray(v, dtype=float)) for v in parameters]
        if len(params) != len(specs):
            raise ValueError(
                f"parameters: {len(params)} values for {len(specs)} specs; give one per spec"
            )
        for i, v in enumerate(params):
            if v.ndim != 1 or not np.all(np.isfinite(v)):
                raise ValueError(f"parameters[{i}]: expected finite numbers, got {v.tolist()}")
    chain = Continuation()
    return [chain.solve(model, sp, p) for sp, p in zip(specs, params, strict=True)]
