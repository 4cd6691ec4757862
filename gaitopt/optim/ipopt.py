"""Ipopt's options by start mode, and its return status in the vocabulary of a Gait.

A solve starts in one of five *modes* (:data:`Mode`), chosen by the warm-start
policy of :mod:`gaitopt.optim.warmstart`; each mode has its own barrier
strategy and iteration budget (:func:`ipopt_options`). Ipopt's return status
is mapped to :data:`gaitopt.optim.gait.SolveStatus` by :func:`map_status`.
"""

from __future__ import annotations

from typing import Any, Literal, get_args

from .gait import SolveStatus
from .spec import GaitSpec

__all__ = [
    "MODES",
    "NEIGHBOUR_MAX_ITER",
    "RETURN_STATUS",
    "WARM_MAX_ITER",
    "Mode",
    "ipopt_options",
    "map_status",
]

#: How a solve starts (see :func:`ipopt_options`).
Mode = Literal["cold", "primal", "neighbour", "restart", "resolve", "predicted"]
MODES: tuple[Mode, ...] = get_args(Mode)

#: Iteration budget of a warm start from a gait of another structure (and of the
#: restart from a neighbour's primal solution) before falling back to the generic guess.
WARM_MAX_ITER = 150
#: Iteration budget of Ipopt's primal-dual warm start from a neighbour (on the
#: five_link sweeps of ``benchmarks/bench_library.py`` a converging warm start takes 5
#: to 40 iterations, and one that has not converged by then rarely does; it is then
#: restarted from the neighbour's primal solution alone).
NEIGHBOUR_MAX_ITER = 40

#: Ipopt's return statuses: the Gait status and what it means.
RETURN_STATUS: dict[str, tuple[SolveStatus, str]] = {
    "Solve_Succeeded": ("optimal", "optimal solution found"),
    "Solved_To_Acceptable_Level": ("acceptable", "solved to Ipopt's acceptable tolerance"),
    "Infeasible_Problem_Detected": ("infeasible", "Ipopt detected a locally infeasible problem"),
    "Restoration_Failed": (
        "infeasible",
        "Ipopt's restoration phase failed to reduce the constraint violation (likely infeasible)",
    ),
    "Maximum_Iterations_Exceeded": ("max_iterations", "the iteration limit was reached"),
    "Maximum_CpuTime_Exceeded": ("time_limit", "the CPU-time limit was reached"),
    "Maximum_WallTime_Exceeded": ("time_limit", "the wall-time limit was reached"),
}


def map_status(raw: str) -> tuple[SolveStatus, str]:
    """The Gait status of Ipopt's return status ``raw`` and its meaning (``"error"`` for
    any status not in :data:`RETURN_STATUS`)."""
    return RETURN_STATUS.get(raw, ("error", f"Ipopt stopped: {raw}"))


def ipopt_options(spec: GaitSpec, mode: Mode) -> dict[str, Any]:
    """Ipopt options for a solve.

    ``mode`` is

    ``"cold"``
        the generic guess: the spec's barrier strategy and oracle;
    ``"primal"``
        a guess from a gait of another structure (another mesh, scheme, or
        the free-trajectory stage of an HZD solve): a monotone barrier from
        mu = 0.01, since the start is already near a solution;
    ``"neighbour"``
        a gait of the same structure but other numbers (a sweep): Ipopt's
        primal-dual warm start from its solution and multipliers, pushes
        and initial barrier 1e-6, adaptive barrier (on the 20-point five_link
        speed sweeps of ``benchmarks/bench_library.py``: 1.9x fewer
        iterations than cold starts for free trajectories, 6x for HZD; in an
        earlier comparison the primal alone with the probing oracle gave
        1.1x, and the rates rescaled to the new duration did worse; on
        coarser sweeps a copied neighbour stalls, and the secant predictor of
        :mod:`gaitopt.optim.continuation` starts this mode from a better
        point),
        with at most :data:`NEIGHBOUR_MAX_ITER` iterations;
    ``"restart"``
        the neighbour's primal solution alone, a monotone barrier from
        mu = 0.1: the fallback where the primal-dual warm start fails, as it
        does when the optimum jumps between neighbours (a 10-gait sweep of
        0.15 ... 1.05 m/s with free step length and duration);
    ``"resolve"``
        the same problem again (only solver options may differ): Ipopt's
        warm start with the previous multipliers and tiny pushes;
    ``"predicted"``
        a predicted solution and multipliers (the secant predictor of
        :mod:`gaitopt.optim.continuation`): Ipopt's primal-dual warm start
        with pushes and initial barrier 1e-3, adaptive barrier, at most
        :data:`NEIGHBOUR_MAX_ITER` iterations (on the 10-gait speed sweeps
        of ``benchmarks/bench_gait.py``, 114 and 74 iterations for the 8
        secant points of five_link and RABBIT against 135 and 97 with
        1e-6: a prediction is not a solution, and the smallest barrier
        parameter holds its iterates too close to the wrong bounds).

    Warm starts get at most :data:`WARM_MAX_ITER` iterations.
    """
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    s = spec.solver
    opts: dict[str, Any] = {
        "ipopt.tol": s.tol,
        "ipopt.constr_viol_tol": s.constr_viol_tol,
        "ipopt.acceptable_tol": max(1e-6, s.tol),
        "ipopt.max_iter": s.max_iter,
        "ipopt.max_cpu_time": s.max_cpu_time,
        "ipopt.linear_solver": s.linear_solver,
        "ipopt.print_level": s.print_level,
        "ipopt.mu_strategy": s.mu_strategy,
        "ipopt.sb": "yes",
        # HZD: quasi-dense approximate minimum degree ordering. The Bezier
        # coefficients are dense columns of the KKT matrix, which QAMD orders
        # well (on RABBIT's default gait 0.21 s against 0.58 s with MUMPS's
        # automatic choice, which also needs more inertia corrections). Free
        # trajectories: MUMPS's automatic choice (the five_link default gait
        # 0.10 s against 0.13 s with QAMD).
        "ipopt.mumps_pivot_order": 6 if spec.hzd is not None else 7,
        "print_time": False,
        "error_on_fail": False,
        "calc_lam_p": False,
    }
    if mode == "cold" and s.mu_strategy == "adaptive":
        opts["ipopt.mu_oracle"] = s.mu_oracle
    if mode == "primal":
        opts.update({"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-2})
    elif mode == "restart":
        opts.update({"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-1})
    elif mode in ("neighbour", "resolve", "predicted"):
        # Ipopt's primal-dual warm start: tiny pushes off the bounds, and a
        # barrier parameter near the neighbour's final one (the adaptive
        # strategy for a neighbour, whose active set may change).
        push = {"neighbour": 1e-6, "resolve": 1e-9, "predicted": 1e-3}[mode]
        opts.update(
            {
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": push,
                "ipopt.warm_start_bound_frac": push,
                "ipopt.warm_start_slack_bound_push": push,
                "ipopt.warm_start_slack_bound_frac": push,
                "ipopt.warm_start_mult_bound_push": push,
                "ipopt.mu_init": push,
            }
        )
        if mode != "resolve":
            opts["ipopt.mu_strategy"] = "adaptive"
    if mode != "cold":
        # A warm start that has not converged by then is abandoned for the
        # generic guess (see gaitopt.optim.warmstart).
        budget = NEIGHBOUR_MAX_ITER if mode in ("neighbour", "predicted") else WARM_MAX_ITER
        opts["ipopt.max_iter"] = min(s.max_iter, budget)
    return opts
