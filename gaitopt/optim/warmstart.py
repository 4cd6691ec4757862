"""The warm-start policy of :func:`~gaitopt.optim.solve.optimize_gait`: which attempts,
in which order.

A solve is a sequence of *attempts*, each an Ipopt run in one start mode
(:data:`~gaitopt.optim.ipopt.Mode`). With a guess:

1. the guess's start (:func:`start_mode`): ``"resolve"`` for the same
   problem, ``"neighbour"`` (Ipopt's primal-dual warm start) for the same
   structure with other numbers (and for a gait that no solver produced, such
   as an interpolated one carrying its corners' blended solver state: it is not
   a solution of the problem), ``"primal"`` for a gait of another structure;
2. if a ``"neighbour"`` start fails: ``"restart"`` from its primal solution
   alone (message: "after a failed primal-dual warm start");
3. if that fails too: the cold sequence below (message: "after a failed warm
   start").

A guess built by a continuation predictor
(:mod:`gaitopt.optim.continuation`) carries a *start plan* in its solver state
(key :data:`PLAN`: what it is, an iteration budget per attempt, and the
guess to try next); it is solved by :func:`run_planned` instead: its start
(Ipopt's primal-dual warm start from the predicted solution and multipliers,
or from the predicted solution alone) within the plan's budget, optionally a
primal restart within its own budget, then the next guess's plan, and where
all these fail the cold sequence (message: "after a failed warm start from
...").

Without a guess (the *cold sequence*): ``"cold"`` from the generic guess; for
a problem with virtual constraints (HZD) first the free-trajectory problem
``"cold"``, then the HZD problem ``"primal"`` from its solution (message:
"after a free-trajectory stage"), and where either fails the HZD problem
``"cold"`` from the generic guess. Every result's iterations and times cover
the attempts that its message names.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from ..model.biped import BipedModel
from .gait import INTERPOLATION_STATUSES, Gait
from .ipopt import Mode
from .spec import GaitSpec
from .transcription import structure_hash

__all__ = [
    "PLAN",
    "Attempt",
    "merge_stages",
    "run",
    "run_planned",
    "start_mode",
    "uses_multipliers",
    "uses_solution",
]

#: One Ipopt run: ``attempt(model, spec, mode, guess) -> Gait``.
Attempt = Callable[[BipedModel, GaitSpec, Mode, "Gait | None"], Gait]

#: The solver-state key of a predicted guess's start plan: a dict with ``"how"`` (what
#: the guess is, for the message), ``"budget"`` (iterations of its first attempt) and
#: ``"restart"`` (iterations of a primal restart from it where a primal-dual first
#: attempt fails; 0: none), optionally ``"mode": "predicted"`` (its primal-dual start
#: in Ipopt mode ``"predicted"``, for a prediction, instead of ``"neighbour"``) and
#: ``"then"`` (the predicted guess to try next).
PLAN = "start_plan"

#: The words of a planned start's message naming a failed warm start.
FAILED_PLAN = "a failed warm start from"


def uses_solution(mode: Mode) -> bool:
    """Whether a start mode starts from the guess's NLP solution ``w`` (same structure)."""
    return mode in ("resolve", "neighbour", "restart", "predicted")


def uses_multipliers(mode: Mode) -> bool:
    """Whether a start mode also reuses the guess's multipliers (Ipopt's warm start)."""
    return mode in ("resolve", "neighbour", "predicted")


def same_problem(a: GaitSpec, b: GaitSpec) -> bool:
    """Whether two specs pose the same problem (solver options aside)."""
    return a.replace(solver=b.solver) == b


def usable_state(state: object, sizes: tuple[int, int] | None = None) -> bool:
    """Whether a gait's ``solver_state`` can start Ipopt: ``w`` a finite vector (of
    ``n_w`` entries, ``sizes = (n_w, n_g)`` if given) and the multipliers, where
    present, finite vectors of the matching sizes (``lam_x`` as long as ``w``)."""
    if not isinstance(state, dict) or "w" not in state:
        return False
    try:
        w = np.asarray(state["w"], dtype=float)
        lams = {k: np.asarray(state[k], dtype=float) for k in ("lam_x", "lam_g") if k in state}
    except (TypeError, ValueError):
        return False
    if w.ndim != 1 or not np.all(np.isfinite(w)):
        return False
    if sizes is not None and w.size != sizes[0]:
        return False
    want = {"lam_x": w.size, "lam_g": None if sizes is None else sizes[1]}
    for key, lam in lams.items():
        if lam.ndim != 1 or not np.all(np.isfinite(lam)):
            return False
        if want[key] is not None and lam.size != want[key]:
            return False
    return True


def start_mode(
    model: BipedModel, spec: GaitSpec, guess: Gait | None, sizes: tuple[int, int] | None = None
) -> Mode:
    """The first attempt's mode for ``guess`` (see the module docstring).

    A guess of the same structure whose solver state is unusable
    (:func:`usable_state`: damaged, or of other sizes) starts ``"primal"``,
    from its trajectories; one with a solution ``w`` but without both
    multiplier vectors starts ``"restart"``, from that solution.
    """
    if guess is None:
        return "cold"
    state = guess.solver_state
    if not isinstance(state, dict) or state.get("structure") != structure_hash(model, spec):
        return "primal"
    if not usable_state(state, sizes):
        return "primal"
    if not all(k in state for k in ("lam_x", "lam_g")):
        return "restart"  # its solution without multipliers: a primal restart from it
    if (
        same_problem(guess.spec, spec)
        and guess.model_hash == model.hash
        and guess.status not in INTERPOLATION_STATUSES
    ):
        return "resolve"
    return "neighbour"


def merge_stages(first: Gait, second: Gait, total: float, what: str) -> Gait:
    """``second`` with the iterations and times of both, and a message naming ``what``
    ``first`` was (its status and iterations)."""
    timing = {
        "setup": first.timing["setup"] + second.timing["setup"],
        "solve": first.timing["solve"] + second.timing["solve"],
        "evaluation": first.timing["evaluation"] + second.timing["evaluation"],
        "total": total,
        "compiled": second.timing.get("compiled", 0.0),
        "stage1_iterations": float(first.iterations),
        "stage1_solve": first.timing["solve"],
    }
    message = f"{second.message} (after {what}: {first.status}, {first.iterations} iterations)"
    return dataclasses.replace(
        second, iterations=first.iterations + second.iterations, timing=timing, message=message
    )


def cold_sequence(model: BipedModel, spec: GaitSpec, attempt: Attempt) -> Gait:
    """Solve from the generic guess (HZD: through the free-trajectory stage)."""
    t0 = time.perf_counter()
    if spec.hzd is None:
        return attempt(model, spec, "cold", None)
    free = attempt(model, spec.replace(hzd=None), "cold", None)
    if free.success:
        gait = attempt(model, spec, start_mode(model, spec, free), free)
        if gait.success:
            return merge_stages(free, gait, time.perf_counter() - t0, "a free-trajectory stage")
    # Fall back to the HZD problem straight from the generic guess.
    direct = attempt(model, spec, "cold", None)
    return merge_stages(free, direct, time.perf_counter() - t0, "a free-trajectory stage")


def run(
    model: BipedModel,
    spec: GaitSpec,
    guess: Gait | None,
    attempt: Attempt,
    sizes: tuple[int, int] | None = None,
) -> Gait:
    """The attempts of the module docstring, in order, until one succeeds
    (``sizes``: the problem's ``(n_w, n_g)``, to check a guess's solver state)."""
    if guess is None:
        return cold_sequence(model, spec, attempt)
    t0 = time.perf_counter()
    mode = start_mode(model, spec, guess, sizes)
    plan = guess.solver_state.get(PLAN) if isinstance(guess.solver_state, dict) else None
    if isinstance(plan, dict) and mode in ("neighbour", "restart"):
        return run_planned(model, spec, guess, attempt, _planned_mode(mode, plan), plan)
    gait = attempt(model, spec, mode, guess)
    state = guess.solver_state
    if (
        mode == "primal"
        and isinstance(state, dict)
        and state.get("structure") == structure_hash(model, spec)
    ):
        gait = dataclasses.replace(
            gait,
            message=f"{gait.message} (the guess's solver state was unusable: started from "
            "its trajectories)",
        )
    if gait.success:
        return gait
    if mode == "neighbour":
        again = attempt(model, spec, "restart", guess)
        gait = merge_stages(
            gait, again, time.perf_counter() - t0, "a failed primal-dual warm start"
        )
        if gait.success:
            return gait
    retry = cold_sequence(model, spec, attempt)
    return merge_stages(gait, retry, time.perf_counter() - t0, "a failed warm start")


#: The start modes a plan runs in.
WARM_PLANNED: tuple[Mode, ...] = ("neighbour", "restart", "predicted")


def _planned_mode(mode: Mode, plan: dict[str, object]) -> Mode:
    """A plan's ``"mode"`` (``"predicted"``) where the guess can start primal-dual."""
    return "predicted" if mode == "neighbour" and plan.get("mode") == "predicted" else mode


def _capped(spec: GaitSpec, budget: int) -> GaitSpec:
    """``spec`` with at most ``budget`` Ipopt iterations."""
    solver = dataclasses.replace(spec.solver, max_iter=max(1, min(spec.solver.max_iter, budget)))
    return spec.replace(solver=solver)


def run_planned(
    model: BipedModel,
    spec: GaitSpec,
    guess: Gait,
    attempt: Attempt,
    mode: Mode,
    plan: dict[str, object],
) -> Gait:
    """Solve from a predicted guess by its start plan (:data:`PLAN`).

    ``mode`` (``"neighbour"``: the predicted solution and multipliers,
    ``"restart"``: the predicted solution alone) within ``plan["budget"]``
    iterations; where a ``"neighbour"`` attempt fails and ``plan["restart"]``
    is positive, a ``"restart"`` from the predicted solution within that many;
    where these fail, the same for ``plan["then"]`` (another predicted guess,
    if any), and then the cold sequence. A success's message ends with
    ``(start: <how>)`` and its ``solver_state["start"]`` is ``how``; after a
    fallback to the cold sequence it is ``"cold"``, and the message names the
    failed warm starts. The result carries ``spec`` (the budgets aside) and the
    iterations of every attempt.
    """
    t0 = time.perf_counter()
    failed: Gait | None = None
    failed_what = ""
    current: Gait | None = guess
    while current is not None and isinstance(plan, dict) and mode in WARM_PLANNED:
        how = str(plan.get("how", "a predicted guess"))
        budget = int(plan.get("budget", 0) or spec.solver.max_iter)  # type: ignore[call-overload]
        restart = int(plan.get("restart", 0) or 0)  # type: ignore[call-overload]
        gait = dataclasses.replace(attempt(model, _capped(spec, budget), mode, current), spec=spec)
        if not gait.success and uses_multipliers(mode) and restart > 0:
            again = attempt(model, _capped(spec, restart), "restart", current)
            gait = merge_stages(
                gait,
                dataclasses.replace(again, spec=spec),
                time.perf_counter() - t0,
                f"a primal-dual warm start from {how} (at most {budget} iterations)",
            )
        if failed is not None:
            gait = merge_stages(failed, gait, time.perf_counter() - t0, failed_what)
        if gait.success:
            return dataclasses.replace(
                gait,
                message=f"{gait.message} (start: {how})",
                solver_state={**gait.solver_state, "start": how},
            )
        failed, failed_what = gait, f"{FAILED_PLAN} {how}"
        nxt = plan.get("then")
        current = nxt if isinstance(nxt, Gait) else None
        if current is not None:
            plan = current.solver_state.get(PLAN)  # type: ignore[assignment]
            mode = start_mode(model, spec, current)
            mode = _planned_mode(mode, plan) if isinstance(plan, dict) else mode
    retry = cold_sequence(model, spec, attempt)
    assert failed is not None
    gait = merge_stages(failed, retry, time.perf_counter() - t0, failed_what)
    return dataclasses.replace(gait, solver_state={**gait.solver_state, "start": "cold"})
