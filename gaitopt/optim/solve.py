"""Periodic gait optimisation: ``optimize_gait(model, spec, guess=None) -> Gait``.

The NLP of :mod:`gaitopt.optim.transcription` is solved by Ipopt (exact
Hessian by CasADi's algorithmic differentiation, MUMPS by default). The NLP
functions run as compiled C when a compiler is found: they are generated and
compiled once per problem *structure* and cached on disk
(:mod:`gaitopt.model.codegen`), so a warm cache loads the solver in about a
millisecond and never rebuilds the symbolic problem. A structure not in the
cache is compiled in the background (``SolverOptions(compile="auto")``): its
first solve runs at once in the CasADi virtual machine (generating no C), its
next solve (or the process's exit) starts the compile, and later solves load
the compiled code once it is ready; ``compile="yes"`` (or
``GAITOPT_NLP_COMPILE=yes``) compiles first. Within a process,
structures and solvers are kept in bounded, locked LRU caches
(:class:`gaitopt._util.cache.LRUCache`).

Which attempts a solve makes (cold, from a neighbour, restarts, the HZD
free-trajectory stage) is the policy of :mod:`gaitopt.optim.warmstart`; each
attempt's Ipopt options and status mapping are in :mod:`gaitopt.optim.ipopt`;
the result is assembled by :mod:`gaitopt.optim.assemble`. A failed solve is a
:class:`~gaitopt.optim.gait.Gait` with its status and a message, never an
exception.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .._util.cache import LRUCache
from .._util.validate import WrongType
from ..model import codegen
from ..model.biped import BipedModel
from .assemble import Solution, gait_from_solution
from .gait import Gait, SolveStatus
from .guess import check_guess, generic_guess, guess_from_gait
from .ipopt import NEIGHBOUR_MAX_ITER, WARM_MAX_ITER, Mode, ipopt_options, map_status
from .spec import HZD, GaitSpec, StabilityCheck, check_cost
from .stability import evaluate_stability
from .transcription import (
    Transcription,
    friction_coefficients,
    make_layout,
    structure_hash,
    structure_key,
)
from .warmstart import merge_stages, run, uses_multipliers, uses_solution

__all__ = [
    "NEIGHBOUR_MAX_ITER",
    "WARM_MAX_ITER",
    "clear_solver_cache",
    "optimize_gait",
    "prepare",
]

#: Most problem structures (and, separately, solvers) kept in memory.
MAX_CACHED = 64


class _Structure:
    """One problem structure: its transcription, symbolic NLP and compiled library."""

    def __init__(self, tr: Transcription) -> None:
        self.transcription = tr
        self.library: Path | None = None
        #: The background compile of the library, while it runs.
        self.pending: codegen.BackgroundCompile | None = None
        #: The library could not be had in the background (no compiler, a failed
        #: compile): this process solves this structure in the virtual machine.
        self.failed = False
        self._nlp: tuple[dict[str, Any], dict[str, Any]] | None = None
        self._lock = threading.Lock()
        self._lib_lock = threading.RLock()

    def may_upgrade(self) -> bool:
        """Whether a solver in the virtual machine could now load compiled code."""
        if self.library is not None:
            return True
        if self.pending is not None:  # a deferred compile is started by the next solve
            return self.pending.status == "deferred" or self.pending.finished()
        return not self.failed

    def nlp(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """The NLP dict and derivative functions (built once)."""
        with self._lock:
            if self._nlp is None:
                self._nlp = self.transcription.sparse_nlp().build()
            return self._nlp


_structures: LRUCache[_Structure] = LRUCache(MAX_CACHED)
_solvers: LRUCache[tuple[ca.Function, bool]] = LRUCache(MAX_CACHED)


def clear_solver_cache() -> None:
    """Forget the in-memory solvers (the disk cache of compiled NLPs stays)."""
    _structures.clear()
    _solvers.clear()


# ------------------------------------------------------------- validation
def _check_types(model: Any, spec: Any) -> None:
    if not isinstance(model, BipedModel):
        raise WrongType(
            f"model: expected a BipedModel (gaitopt.build_model(robot)), got {type(model).__name__}"
        )
    if not isinstance(spec, GaitSpec):
        raise WrongType(f"spec: expected a GaitSpec, got {type(spec).__name__}")


def _check_against_model(model: BipedModel, spec: GaitSpec) -> None:
    _check_types(model, spec)
    for key in spec.angle_limits:
        if key not in model.coordinate_names:
            raise ValueError(
                f"angle_limits[{key!r}]: unknown coordinate; known: "
                f"{', '.join(model.coordinate_names)}"
            )
    for key in spec.joint_limits:
        if key not in model.joint_names:
            raise ValueError(
                f"joint_limits[{key!r}]: unknown joint; known: {', '.join(model.joint_names)}"
            )
    if isinstance(spec.torque_limit, tuple) and len(spec.torque_limit) != model.nu:
        raise ValueError(
            f"torque_limit: {len(spec.torque_limit)} values for {model.nu} actuated joints "
            f"({', '.join(model.input_names)})"
        )
    if spec.hzd is not None and model.nu == 0:
        raise ValueError("hzd: virtual constraints need actuated joints; this robot has none")
    if spec.step_length is not None and spec.step_length > 2 * model.leg_length:
        raise ValueError(
            f"step_length: must be < 2 x leg length = {2 * model.leg_length:.3g} m, got "
            f"{spec.step_length}"
        )
    check_cost(spec.cost, model.nq, model.nu)


def _is_cycle(model: BipedModel, spec: GaitSpec) -> bool:
    """Whether ``spec`` poses a cycle of several domains (or of contact domains), not
    today's one-domain point-foot gait."""
    return spec.hybrid is not None and make_layout(model, spec).multi


#: The message's note on ``spec.stability`` for a cycle of domains.
CYCLE_STABILITY_NOTE = (
    "stability not evaluated: the stability check (spec.stability) is for the "
    "point-foot gait; a cycle of domains has none yet (gait.stability is None)"
)


def _optimize_cycle_gait(model: BipedModel, spec: GaitSpec, guess: Gait | None) -> Gait:
    """``optimize_gait`` of a cycle of domains (:mod:`gaitopt.optim.cycle`)."""
    from .cycle import cycle_gait, optimize_cycle

    w0 = None
    note = ""
    if guess is not None:
        key = structure_hash(model, spec)
        state = guess.solver_state if isinstance(guess.solver_state, dict) else {}
        w = state.get("w")
        if guess.domains and state.get("structure") == key and w is not None:
            n_w = _structure(model, spec, key).transcription.layout.n_w
            if np.shape(w) == (n_w,) and np.all(np.isfinite(w)):
                w0 = np.asarray(w, float)
        if w0 is None:
            note = (
                "; the guess is not a gait of this cycle's structure: started from the "
                "generic guess"
            )
        else:
            note = "; warm-started from the guess's solution"
    gait = cycle_gait(model, optimize_cycle(model, spec, w0))
    if spec.stability is not None:
        note += f"; {CYCLE_STABILITY_NOTE}"
    return dataclasses.replace(gait, message=gait.message + note) if note else gait


# ---------------------------------------------------------------- solvers
def _structure(model: BipedModel, spec: GaitSpec, key: str) -> _Structure:
    entry = _structures.get(key)
    if entry is None or entry.transcription.model.robot != model.robot:
        # The transcription's model also serves the guesses: keep it the caller's robot.
        entry = _structures.put(key, _Structure(Transcription(model, spec)))
    return entry


def _want_compiled(spec: GaitSpec) -> str:
    """How the NLP runs: ``"auto"`` (the virtual machine until the C compiled in the
    background is ready), ``"yes"`` (compile first, then solve) or ``"no"`` (the
    virtual machine); ``GAITOPT_NLP_COMPILE`` overrides ``spec.solver.compile``."""
    if not isinstance(spec.cost, str):
        return "no"  # a callable's identity cannot key a disk cache
    env = os.environ.get("GAITOPT_NLP_COMPILE")
    if env not in (None, "", "auto", "yes", "no"):
        warnings.warn(
            f"GAITOPT_NLP_COMPILE={env!r} is not one of auto, yes, no; ignored "
            f"(solver.compile={spec.solver.compile!r} is used)",
            UserWarning,
            stacklevel=3,
        )
    # Without a compiler codegen says so (one warning) and the VM is used.
    return env if env in ("auto", "yes", "no") else spec.solver.compile


_NLP_FUNCTIONS = ("nlp", "nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def _nlp_functions(entry: _Structure) -> dict[str, ca.Function]:
    """The NLP and the derivatives Ipopt's interface asks for, as MX functions.

    ``nlp_grad`` (the gradient of the Lagrangian, used by CasADi after the
    solve) reports zero sensitivities to the parameters: the multipliers of
    the parameters are not computed (``calc_lam_p`` is off).
    """
    nlp, fns = entry.nlp()
    x, p = nlp["x"], nlp["p"]
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", nlp["g"].numel())
    f, grad = fns["grad_f"](x, p)
    g, J = fns["jac_g"](x, p)
    grad_x = lam_f * grad + ca.mtimes(J.T, lam_g)
    return {
        "nlp": ca.Function("nlp", [x, p], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"]),
        "nlp_f": ca.Function("nlp_f", [x, p], [nlp["f"]], ["x", "p"], ["f"]),
        "nlp_g": ca.Function("nlp_g", [x, p], [nlp["g"]], ["x", "p"], ["g"]),
        "nlp_grad_f": fns["grad_f"],
        "nlp_jac_g": fns["jac_g"],
        "nlp_hess_l": fns["hess_lag"],
        "nlp_grad": ca.Function(
            "nlp_grad",
            [x, p, lam_f, lam_g],
            [f, g, grad_x, ca.DM.zeros(p.numel())],
            ["x", "p", "lam_f", "lam_g"],
            ["f", "g", "grad_gamma_x", "grad_gamma_p"],
        ),
    }


def _library(
    entry: _Structure, model: BipedModel, spec: GaitSpec, key: str, wait: bool
) -> Path | None:
    """The structure's compiled library, or ``None`` (the virtual machine, for now).

    With ``wait``, a missing library is compiled before returning (and a
    background compile under way is waited for); without, it is compiled in
    the background and ``None`` returned until it is ready.
    """
    with entry._lib_lock:
        lib = entry.library
        if lib is not None:
            # Checked before every load: the file may have changed since (once per version).
            checked = codegen.verified_library(lib)
            if checked is not None:
                return checked
            entry.library = None
        job = entry.pending
        if job is not None:
            if not wait and not job.finished():
                job.start()  # a compile deferred by the first solve starts at the second
                return None
            got = job.wait() if wait else job.result()
            entry.pending = None
            if got is not None:
                entry.library = got
                return got
            entry.failed = True  # in this process the VM stays, unless one waits
        if entry.failed and not wait:
            return None

        def source() -> str:
            funcs = _nlp_functions(entry)
            return codegen.generate_sources([funcs[n] for n in _NLP_FUNCTIONS], "gait_nlp")[
                "gait_nlp.c"
            ]

        what = f"the NLP of {model.robot.name} ({key[:12]})"
        parts = structure_key(model, spec)
        if wait:
            lib = codegen.cached_library(parts, "gait_nlp", source, what=what)
        else:
            # Deferred: the first solve pays nothing for the C (not even generating it);
            # the compile starts at the structure's next solve, or at the latest at exit.
            got_bg = codegen.background_library(parts, "gait_nlp", source, what=what, defer=True)
            if isinstance(got_bg, codegen.BackgroundCompile):
                entry.pending = got_bg
                return None
            lib = got_bg
            if lib is None:
                entry.failed = True
        if lib is not None:
            entry.library = lib
        return lib


def _solver(
    model: BipedModel, spec: GaitSpec, mode: Mode, key: str, *, wait: bool = False
) -> tuple[Transcription, ca.Function, bool]:
    """The transcription, the Ipopt solver of ``mode`` and whether it runs compiled C.

    A structure first met runs in the virtual machine; its next call starts
    the background compile (``solver.compile="auto"``; :func:`_library`), and
    a later call loads the compiled code once it is ready. ``wait`` (or ``solver.compile="yes"``)
    compiles first.
    """
    entry = _structure(model, spec, key)
    opts = ipopt_options(spec, mode)
    how = _want_compiled(spec)
    want = how != "no"
    wait = wait or how == "yes"

    def make(lib: Path | None) -> tuple[ca.Function, bool]:
        if lib is not None:
            # CasADi loads nlp, nlp_grad_f, nlp_jac_g, nlp_hess_l, ... from the library
            # (resolved, inside the cache and matching its manifest).
            try:
                return ca.nlpsol("gait", "ipopt", str(lib), opts), True
            except RuntimeError as exc:
                codegen.warn_fallback("load:nlpsol", f"cannot load {lib}: {exc}")
                entry.library, entry.failed = None, True
        nlp, fns = entry.nlp()
        return ca.nlpsol("gait", "ipopt", nlp, {**opts, **fns}), False

    skey = (key, want, tuple(sorted(opts.items())), id(spec.cost))
    built: list[bool] = []

    def build() -> tuple[ca.Function, bool]:
        built.append(True)
        return make(_library(entry, model, spec, key, wait) if want else None)

    solver, compiled = _solvers.get_or_build(skey, build)
    if not built and not compiled and want and (wait or entry.may_upgrade()):
        lib = _library(entry, model, spec, key, wait)
        if lib is not None:
            solver, compiled = _solvers.put(skey, make(lib))
    return entry.transcription, solver, compiled


def call_solver(
    solver: ca.Function, args: dict[str, Any], n_w: int, n_g: int
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, str]:
    """One Ipopt solve from ``args`` (``x0``, ``p``, the bounds, optionally the
    multipliers): ``(stats, w, g, cost, lam_x, lam_g, raw)``, ``raw`` Ipopt's return
    status. An evaluation error inside the solver is ``raw = "exception: ..."``,
    with the start point, NaN constraints and cost and zero multipliers."""
    try:
        sol = solver(**args)
        stats = solver.stats()
        w = np.asarray(sol["x"], float).ravel()
        g = np.asarray(sol["g"], float).ravel()
        cost = float(sol["f"])
        lam_x = np.asarray(sol["lam_x"], float).ravel()
        lam_g = np.asarray(sol["lam_g"], float).ravel()
        raw = str(stats.get("return_status", "unknown"))
    except RuntimeError as exc:  # evaluation errors inside the solver
        stats = {}
        w = args["x0"]
        g = np.full(n_g, np.nan)
        cost = math.nan
        lam_x = np.zeros(n_w)
        lam_g = np.zeros(n_g)
        raw = f"exception: {exc}"
    return stats, w, g, cost, lam_x, lam_g, raw


def solve_outcome(raw: str, cv: float) -> tuple[SolveStatus, bool, str]:
    """``(status, success, message)`` of a solve whose Ipopt return status is ``raw``
    (:func:`call_solver`) and largest constraint violation ``cv``: a success is an
    optimal or acceptable point within 1e-6 of the constraints."""
    status, meaning = map_status(raw)
    success = status in ("optimal", "acceptable") and cv <= 1e-6
    message = f"{raw}: {meaning}" if not raw.startswith("exception") else raw
    if status in ("optimal", "acceptable") and not success:
        message += f"; but the constraint violation is {cv:.2e} > 1e-6"
    return status, success, message


def _violation(x: np.ndarray, g: np.ndarray, b: dict[str, np.ndarray]) -> float:
    with np.errstate(invalid="ignore"):
        parts = [
            np.maximum(b["lbx"] - x, 0.0),
            np.maximum(x - b["ubx"], 0.0),
            np.maximum(b["lbg"] - g, 0.0),
            np.maximum(g - b["ubg"], 0.0),
        ]
    v = max(float(np.nanmax(p)) if p.size else 0.0 for p in parts)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
        return math.inf
    return v


# ------------------------------------------------------------------ solve
#: ``StabilityCheck(enforce=True)`` re-solves with ``max_delta2`` this fraction of the
#: check's ``max_radius``: a margin for the closed loop's faster transverse modes.
ENFORCE_MARGIN = 0.9


def optimize_gait(model: BipedModel, spec: GaitSpec, guess: Gait | None = None) -> Gait:
    """Find a periodic walking gait of ``model`` that meets ``spec``.

    Parameters
    ----------
    model : BipedModel
        The robot.
    spec : GaitSpec
        The gait problem.
    guess : Gait, optional
        Warm start from a previous gait (any mesh or scheme; with the same
        problem structure its multipliers are reused too: Ipopt's
        primal-dual warm start, at most :data:`NEIGHBOUR_MAX_ITER`
        iterations, and where that fails a restart from its primal solution
        alone). A warm start gets at most :data:`WARM_MAX_ITER` iterations;
        if it fails, the problem is solved again from the generic guess. The
        result's message names every fallback taken, and its iterations and
        times cover all attempts (:mod:`gaitopt.optim.warmstart`).
        Without a guess, the generic guess of :mod:`gaitopt.optim.guess` is
        used; for a problem with virtual constraints (HZD) the
        free-trajectory problem is solved first from that guess and the HZD
        problem is then started from its solution (Ipopt rarely reaches the
        zero-dynamics manifold from a crude guess); the reported iterations
        and times cover both stages.

        For a cycle of domains (below) a guess warm-starts only if it is a
        previous gait of the same cycle structure (its NLP solution ``w``);
        any other guess is not used (the message says so) and the cycle
        starts from its generic guess.

    Returns
    -------
    Gait
        Check ``gait.success`` / ``gait.status``; a failed solve is returned,
        not raised.

    Notes
    -----
    A ``spec.hybrid`` that is a cycle of several domains, or of contact
    domains, is solved in one NLP (:func:`gaitopt.optim.cycle.optimize_cycle`,
    one attempt) and returned as a :class:`Gait` with ``gait.hybrid`` (the
    cycle) and ``gait.domains`` (each domain's name, contacts, start, duration,
    control times and contact wrench); its trajectories are the whole cycle in
    cycle time, its metrics those of :func:`gaitopt.optim.cycle.cycle_gait`
    (the point-foot step's ``min_clearance``, ``mid_step_height``,
    ``impact_energy_loss`` and ``periodicity_residual`` are NaN). Its
    stability (``spec.stability``) is not evaluated yet: ``gait.stability`` is
    ``None`` and the message says so. The point-foot gait (``hybrid=None`` or
    :meth:`HybridGait.point_foot <gaitopt.hybrid.HybridGait.point_foot>`) is
    solved as before, with ``gait.hybrid`` ``None`` and ``gait.domains`` empty.

    Raises
    ------
    ValueError
        A spec that does not fit the model (an unknown coordinate or joint
        name, a wrong number of torque limits, a callable cost that does not
        give a scalar expression, ...), or a guess that does not fit it (a
        gait of another robot, arrays of the wrong shapes or not finite).
    """
    _check_against_model(model, spec)
    check_guess(model, guess)
    if _is_cycle(model, spec):
        return _optimize_cycle_gait(model, spec, guess)
    sizes = None
    if guess is not None and isinstance(guess.solver_state, dict):
        key = structure_hash(model, spec)
        if guess.solver_state.get("structure") == key:
            layout = _structure(model, spec, key).transcription.layout
            sizes = (layout.n_w, layout.n_g)
    gait = run(model, spec, guess, _attempt, sizes)
    if spec.stability is None or not gait.success:
        return gait
    gait = with_stability(model, gait, spec.stability)
    if (
        spec.stability.enforce
        and gait.stability is not None
        and gait.stability.status == "unstable"
    ):
        return _stabilised(model, spec, gait)
    return gait


def with_stability(model: BipedModel, gait: Gait, check: StabilityCheck) -> Gait:
    """``gait`` with the stability report of ``check`` (``gait.stability``, and its
    numbers in ``gait.metrics``; :mod:`gaitopt.optim.stability`)."""
    report = evaluate_stability(model, gait, check)
    return dataclasses.replace(gait, stability=report, metrics={**gait.metrics, **report.metrics()})


def _stabilised(model: BipedModel, spec: GaitSpec, gait: Gait) -> Gait:
    """The outer loop of ``StabilityCheck(enforce=True)``: solve again under the HZD
    restriction with ``max_delta2 = ENFORCE_MARGIN * max_radius``, from ``gait``."""
    check = spec.stability
    assert check is not None and gait.stability is not None
    bound = ENFORCE_MARGIN * check.max_radius
    if spec.hzd is None:
        hzd = HZD(check.bezier_degree, max_delta2=bound)
        how = f"the HZD restriction (Bezier degree {check.bezier_degree}, delta^2 <= {bound:.3g})"
    else:
        hzd = dataclasses.replace(spec.hzd, max_delta2=min(bound, spec.hzd.max_delta2 or 1.0))
        how = f"delta^2 <= {hzd.max_delta2:.3g}"
    again = optimize_gait(
        model, spec.replace(hzd=hzd, stability=dataclasses.replace(check, enforce=False)), gait
    )
    first = f"the gait first found was {gait.stability.summary()} (cost {gait.cost:.6g})"
    if again.success and again.stability is not None and again.stability.stable:
        total = gait.timing.get("total", 0.0) + again.timing.get("total", 0.0)
        both = merge_stages(gait, again, total, "the unstable gait")
        return dataclasses.replace(both, message=f"{again.message}; stabilised by {how}: {first}")
    outcome = again.stability.summary() if again.stability is not None else again.message
    return dataclasses.replace(
        gait,
        message=f"{gait.message}; not stabilised: solving again under {how} gave "
        f"{again.status} ({outcome})",
    )


def prepare(model: BipedModel, spec: GaitSpec) -> None:
    """Build (and compile into the cache) the solvers ``optimize_gait`` will need for
    ``spec``: parallel workers then load them instead of compiling them each. The
    compile runs first, here (it does not wait for a solve in the virtual machine)."""
    _check_against_model(model, spec)
    specs = [spec] if spec.hzd is None else [spec.replace(hzd=None), spec]
    for sp in specs:
        key = structure_hash(model, sp)
        for mode in ("cold", "neighbour", "restart"):
            _solver(model, sp, mode, key, wait=True)


def _attempt(model: BipedModel, spec: GaitSpec, mode: Mode, guess: Gait | None) -> Gait:
    """One Ipopt run in start mode ``mode`` (from ``guess`` unless cold)."""
    t0 = time.perf_counter()
    key = structure_hash(model, spec)
    tr, solver, compiled = _solver(model, spec, mode, key)
    L = tr.layout
    p_robot = np.asarray(model.p_nominal, float)
    p = np.concatenate([p_robot, friction_coefficients(spec, L)])
    b = L.bounds(model, spec)
    args: dict[str, Any] = {"p": p, **b}
    if guess is not None and uses_solution(mode):
        # The neighbour's solution (and, for Ipopt's warm start, its multipliers).
        args["x0"] = np.clip(guess.solver_state["w"], b["lbx"], b["ubx"])
        if uses_multipliers(mode):
            args["lam_x0"] = guess.solver_state["lam_x"]
            args["lam_g0"] = guess.solver_state["lam_g"]
    else:
        blocks = (
            generic_guess(tr, spec, p_robot)
            if guess is None
            else guess_from_gait(tr, spec, guess, p_robot)
        )
        args["x0"] = np.clip(L.pack(blocks), b["lbx"], b["ubx"])
    t_setup = time.perf_counter() - t0
    stats, w, g, cost, lam_x, lam_g, raw = call_solver(solver, args, L.n_w, L.n_g)
    t_solve = float(stats.get("t_wall_total", time.perf_counter() - t0 - t_setup))
    t_eval = float(sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_")))
    cv = _violation(w, g, b)
    status, success, message = solve_outcome(raw, cv)
    timing = {
        "setup": t_setup,
        "solve": t_solve,
        "evaluation": t_eval,
        "total": time.perf_counter() - t0,
        "compiled": float(compiled),
    }
    solution = Solution(
        w=w,
        g=g,
        cost=cost,
        iterations=int(stats.get("iter_count", 0)),
        status=status,
        success=success,
        message=message,
        timing=timing,
        violation=cv,
        solver_state={"w": w, "lam_x": lam_x, "lam_g": lam_g, "structure": key, "mode": mode},
    )
    return gait_from_solution(model, spec, tr, solution)
