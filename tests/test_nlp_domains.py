"""The multi-domain gait NLP: the point-foot gait is its one-domain special case.

Two-step cycles of the compass gait (two point-foot domains, each with its own mesh and
duration, coupled by their impacts) check the multi-domain machinery against the
one-domain gait: the same steps, the guards and resets at the domains' ends, and a
re-simulation of the optimised torques.

``tests/data/nlp_point_foot.json`` holds fingerprints of the point-foot NLP as it was
generated before the transcription went multi-domain (layout, row labels, bounds, and
the values of ``f``, ``g``, ``grad f``, ``jac g`` and the Lagrangian's Hessian at the
generic guess, bit for bit), and the cost of one solved gait. The NLP built today
must match them exactly: same variables, same order, same constraints, same numbers.

Regenerate (only on purpose, with the code the fingerprints are to describe):
``python tests/test_nlp_domains.py``.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import gaitopt
from gaitopt.hybrid import HybridGait
from gaitopt.optim.cycle import CycleResult, optimize_cycle
from gaitopt.optim.guess import generic_guess
from gaitopt.optim.transcription import Transcription, make_layout

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from helpers import (  # noqa: E402
    flat_compass_gait,
    free_five_link,
    seven_link_cycle,
    two_point_foot_steps,
)

SNAPSHOT = HERE / "data" / "nlp_point_foot.json"


def _cases() -> dict[str, tuple[Any, gaitopt.GaitSpec]]:
    """The point-foot problems fingerprinted: every scheme, block and cost kind."""
    compass, compass_spec = flat_compass_gait(intervals=8)
    five, five_spec = free_five_link(intervals=6)
    return {
        "compass-hs": (compass, compass_spec),
        "compass-trap-tsq": (
            compass,
            compass_spec.replace(transcription="trapezoidal", cost="torque_squared"),
        ),
        "five_link-radau-cot": (
            five,
            five_spec.replace(transcription="radau", degree=2, cost="cost_of_transport"),
        ),
        "five_link-hs-hzd": (five, five_spec.replace(hzd=gaitopt.HZD(bezier_degree=4))),
        "five_link-trap-hzd": (
            five,
            five_spec.replace(transcription="trapezoidal", hzd=gaitopt.HZD(bezier_degree=4)),
        ),
    }


def _digest(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=float))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _sparse(M: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sp = M.sparsity()
    return np.asarray(sp.row(), float), np.asarray(sp.colind(), float), np.asarray(M.nonzeros())


def fingerprint(robot: Any, spec: gaitopt.GaitSpec) -> dict[str, Any]:
    """The NLP of ``spec``: its layout and its numbers at the generic guess."""
    model = gaitopt.build_model(robot)
    tr = Transcription(model, spec)
    L = tr.layout
    p_robot = np.asarray(model.p_nominal, float)
    p = np.concatenate([p_robot, [spec.mu if spec.mu is not None else 1.0]])
    b = L.bounds(model, spec)
    x0 = np.clip(L.pack(generic_guess(tr, spec, p_robot)), b["lbx"], b["ubx"])
    nlp, fns = tr.sparse_nlp().build()
    import casadi as ca

    F = ca.Function("F", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    f, g = F(x0, p)
    _, grad = fns["grad_f"](x0, p)
    _, J = fns["jac_g"](x0, p)
    lam = np.sin(np.arange(L.n_g) + 1.0)
    H = fns["hess_lag"](x0, p, 0.7, lam)
    H = H[0] if isinstance(H, (list, tuple)) else H
    return {
        "var_blocks": [[n, list(s)] for n, s in L.var_blocks],
        "con_blocks": [[n, list(s)] for n, s in L.con_blocks],
        "rows": hashlib.sha256("\n".join(L.row_labels()).encode()).hexdigest(),
        "bounds": _digest(b["lbx"], b["ubx"], b["lbg"], b["ubg"]),
        "x0": _digest(x0),
        "f": float(f),
        "g": _digest(np.asarray(g)),
        "grad_f": _digest(np.asarray(grad)),
        "jac_g": _digest(*_sparse(J)),
        "hess_lag": _digest(*_sparse(H)),
    }


def solved(robot: Any, spec: gaitopt.GaitSpec) -> dict[str, Any]:
    gait = gaitopt.optimize_gait(gaitopt.build_model(robot), spec)
    return {
        "success": gait.success,
        "cost": gait.cost,
        "iterations": gait.iterations,
        "w": _digest(gait.solver_state["w"]),
    }


def snapshot() -> dict[str, Any]:
    cases = _cases()
    out: dict[str, Any] = {name: fingerprint(*case) for name, case in cases.items()}
    out["solve:compass-hs"] = solved(*cases["compass-hs"])
    return out


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    return json.loads(SNAPSHOT.read_text())


@pytest.mark.parametrize("name", list(_cases()))
def test_point_foot_nlp_is_todays(golden: dict[str, Any], name: str) -> None:
    """The one-domain point-foot NLP is the NLP of before, bit for bit."""
    got = fingerprint(*_cases()[name])
    want = golden[name]
    for key in want:
        assert got[key] == want[key], f"{name}: {key} differs"


def test_point_foot_solution_is_todays(golden: dict[str, Any]) -> None:
    """Same NLP, same Ipopt run: the cost and the solution of a gait are today's."""
    got = solved(*_cases()["compass-hs"])
    want = golden["solve:compass-hs"]
    assert got["success"] and want["success"]
    assert got["iterations"] == want["iterations"]
    assert got["cost"] == pytest.approx(want["cost"], rel=1e-12, abs=0.0)
    if os.environ.get("GAITOPT_NLP_COMPILE", "yes") == "yes":
        assert got["w"] == want["w"]


# ------------------------------------------------------------ several domains
@pytest.fixture(scope="module")
def compass() -> tuple[Any, gaitopt.BipedModel, gaitopt.GaitSpec, gaitopt.Gait]:
    robot, spec = _cases()["compass-hs"]
    model = gaitopt.build_model(robot)
    gait = gaitopt.optimize_gait(model, spec)
    assert gait.success, gait.message
    return robot, model, spec, gait


@pytest.fixture(scope="module")
def uneven(compass: Any) -> CycleResult:
    """The two-step cycle with meshes of 8 and 6 intervals."""
    robot, model, spec, _ = compass
    res = optimize_cycle(model, two_point_foot_steps(spec, (8, 6), robot))
    assert res.success, res.message
    return res


def test_explicit_point_foot_cycle_is_todays_nlp(compass: Any, golden: dict[str, Any]) -> None:
    """``HybridGait.point_foot(robot)`` given explicitly poses today's NLP."""
    robot, _, spec, _ = compass
    explicit = spec.replace(hybrid=HybridGait.point_foot(robot, clearance=spec.min_clearance))
    got = fingerprint(robot, explicit)
    for key in golden["compass-hs"]:
        assert got[key] == golden["compass-hs"][key], key


def test_two_equal_steps_are_todays_step(compass: Any) -> None:
    """On equal meshes the two-step cycle's optimum is today's gait twice: each domain's
    duration, states and torques, and the cost per distance."""
    robot, model, spec, gait = compass
    res = optimize_cycle(model, two_point_foot_steps(spec, (8, 8), robot))
    assert res.success, res.message
    assert res.cost == pytest.approx(gait.cost, rel=1e-9)
    assert res.step == pytest.approx(2 * spec.step_length, rel=1e-12)
    for seg in res.segments:
        assert seg.duration == pytest.approx(gait.duration, rel=1e-7)
        np.testing.assert_allclose(seg.q, gait.q, atol=1e-6)
        np.testing.assert_allclose(seg.dq, gait.dq, atol=1e-5)
        np.testing.assert_allclose(seg.u, gait.u, atol=1e-4)


def _impact(model: gaitopt.BipedModel, x: np.ndarray) -> np.ndarray:
    nq = model.nq
    out = model.impact(x[:nq], x[nq:])
    return np.concatenate([np.asarray(out[0]).ravel(), np.asarray(out[1]).ravel()])


def test_cycle_guards_resets_and_periodicity(compass: Any, uneven: CycleResult) -> None:
    """At each domain's end the swing foot is on the ground moving down; the next domain
    starts at the impact (and relabelling) of the end, the first at the last's: the
    cycle closes; its advance is the two steps' and its speed is advance / duration."""
    _, model, spec, _ = compass
    segs = uneven.segments
    assert [s.q.shape[1] for s in segs] == [2 * 8 + 1, 2 * 6 + 1]
    step = 0.0
    for k, seg in enumerate(segs):
        height, rate, distance = (
            float(np.asarray(v).ravel()[0])
            for v in model.swing_foot(seg.q[:, -1], seg.dq[:, -1])[:3]
        )
        assert abs(height) < 1e-8
        assert rate <= -spec.min_impact_velocity + 1e-8
        step += distance
        nxt = segs[(k + 1) % len(segs)]
        x_end = np.concatenate([seg.q[:, -1], seg.dq[:, -1]])
        x_next = np.concatenate([nxt.q[:, 0], nxt.dq[:, 0]])
        np.testing.assert_allclose(_impact(model, x_end), x_next, atol=1e-8)
    assert uneven.step == pytest.approx(step, rel=1e-9)
    assert uneven.step == pytest.approx(2 * spec.step_length, rel=1e-9)
    assert uneven.duration == pytest.approx(sum(s.duration for s in segs))
    assert segs[0].duration != pytest.approx(segs[1].duration, rel=1e-3)  # free, per domain


def test_cycle_path_constraints_hold(compass: Any, uneven: CycleResult) -> None:
    """Normal force above its least value and inside the friction cone at every point of
    both domains; torques within their limit."""
    _, model, spec, _ = compass
    for seg in uneven.segments:
        grf = model.contact_force.map(seg.q.shape[1])(seg.q, seg.dq, seg.ddq)
        Fn, Ft = (np.asarray(grf[i], float).ravel() for i in (1, 2))
        assert Fn.min() >= spec.min_normal_force - 1e-6
        assert np.all(np.abs(Ft) <= spec.mu * Fn + 1e-6)
        assert np.abs(seg.u).max() <= spec.torque_limit + 1e-6


def test_cycle_resimulates(compass: Any) -> None:
    """Integrating each domain's dynamics with its optimised torques (as the scheme
    interpolates them) from its first state ends where the domain ends, to the mesh's
    accuracy (the one-domain gait's own re-simulation errors at 16 and 12 intervals
    are 1.1e-4 and 6.0e-4 of the states' ranges; at 8 and 6, 9e-3 and 8e-2)."""
    robot, model, spec, _ = compass
    meshes = (16, 12)
    res = optimize_cycle(model, two_point_foot_steps(spec, meshes, robot))
    assert res.success, res.message
    nq = model.nq
    sch = spec.scheme
    fd = model.forward_dynamics
    errors = []
    for seg, N in zip(res.segments, meshes):
        X = np.vstack([seg.q, seg.dq])
        F = np.vstack([seg.dq, seg.ddq])
        T = seg.duration

        def rhs(t: float, x: np.ndarray, X=X, U=seg.u, F=F, N=N, T=T) -> np.ndarray:
            _, u = sch.interpolate(np.array([t / T]), X, U, F, N, T)
            return np.concatenate([x[nq:], np.asarray(fd(x[:nq], x[nq:], u[:, 0])).ravel()])

        sol = solve_ivp(rhs, (0.0, T), X[:, 0], method="DOP853", rtol=1e-10, atol=1e-10)
        scale = np.abs(X).max(axis=1)
        errors.append(float((np.abs(sol.y[:, -1] - X[:, -1]) / scale).max()))
    assert errors[0] < 2e-4 and errors[1] < 1e-3, errors


def _solve_vm(tr: Transcription, spec: gaitopt.GaitSpec, x0: np.ndarray) -> tuple[Any, dict]:
    """Ipopt on ``tr``'s NLP in the virtual machine (``spec``'s options)."""
    import casadi as ca

    from gaitopt.optim.ipopt import ipopt_options
    from gaitopt.optim.transcription import friction_coefficients

    L = tr.layout
    nlp, fns = tr.sparse_nlp().build()
    solver = ca.nlpsol("gait", "ipopt", nlp, {**ipopt_options(spec, "cold"), **fns})
    p = np.concatenate([tr.model.p_nominal, friction_coefficients(spec, L)])
    b = L.bounds(tr.model, spec)
    sol = solver(x0=np.clip(x0, b["lbx"], b["ubx"]), p=p, **b)
    return sol, solver.stats()


def test_point_foot_through_the_contact_path_is_todays_gait() -> None:
    """The point-foot step posed as a contact domain (the model's domain on feet[0]: the
    implicit residual with the wrench, the contact heights, the explicit impact map,
    the anchor's advance, the cycle block) has today's solution: the same cost and
    states to rounding, from the generic guess."""
    from gaitopt.optim.cycle import cycle_guess

    robot, spec = free_five_link(intervals=8)
    model = gaitopt.build_model(robot)
    gait = gaitopt.optimize_gait(model, spec)
    assert gait.success, gait.message
    hybrid = spec.replace(hybrid=HybridGait.point_foot(robot, clearance=spec.min_clearance))
    tr = Transcription(model, hybrid, pinned=False)
    assert tr.layout.mesh[0].kind == "contact"
    assert "cycle" in tr.layout.con_names
    x0 = cycle_guess(tr, hybrid, np.asarray(model.p_nominal, float))
    sol, stats = _solve_vm(tr, hybrid, x0)
    assert stats["return_status"] == "Solve_Succeeded"
    assert float(sol["f"]) == pytest.approx(gait.cost, rel=1e-9)
    blk = tr.layout.unpack(np.asarray(sol["x"]).ravel())
    today = Transcription(model, spec).layout.unpack(gait.solver_state["w"])
    np.testing.assert_allclose(blk["X"], today["X"], atol=1e-7)
    np.testing.assert_allclose(blk["U"], today["U"], atol=1e-5)


def test_optimize_gait_solves_a_cycle(compass: Any, uneven: CycleResult) -> None:
    """optimize_gait on a cycle of several domains is optimize_cycle's solve (the same
    NLP from the same start: the same iterations, cost and solution), returned as a
    Gait with each domain's duration and the cycle's advance."""
    robot, model, spec, _ = compass
    gait = gaitopt.optimize_gait(model, two_point_foot_steps(spec, (8, 6), robot))
    assert gait.success, gait.message
    assert gait.iterations == uneven.iterations and gait.cost == uneven.cost
    np.testing.assert_array_equal(gait.solver_state["w"], uneven.solver_state["w"])
    assert [d.duration for d in gait.domains] == [s.duration for s in uneven.segments]
    assert gait.metrics["step_length"] == uneven.step and gait.duration == uneven.duration


@pytest.mark.parametrize(
    "two_steps, changes, message",
    [
        (False, {"hybrid": 3}, "hybrid: must be a gaitopt.hybrid.HybridGait"),
        (False, {"domain_intervals": (8, 6)}, "domain_intervals: 2 values for 1 domain"),
        (True, {"domain_intervals": (8, 1)}, r"domain_intervals\[1\]"),
        (False, {"domain_durations": ((0.1, 0.5),)}, "domain_durations: bounds each domain"),
        (True, {"domain_durations": ((0.0, 0.5), (0.1, 0.5))}, r"domain_durations\[0\]"),
    ],
)
def test_cycle_fields_are_checked(two_steps: bool, changes: dict[str, Any], message: str) -> None:
    """Bad cycle fields: one line naming the field."""
    robot, spec = _cases()["compass-hs"]
    if two_steps:
        spec = two_point_foot_steps(spec, (8, 8), robot)
    with pytest.raises(ValueError, match=message):
        spec.replace(**changes)


def test_fields_a_cycle_does_not_use_are_refused_naming_them() -> None:
    """domain_durations on the explicit one-domain point-foot cycle (today's step, whose
    duration duration_bounds bounds) and mid_step_clearance on a cycle of contact
    domains alone (it bounds a point-foot step's swing foot) are refused by
    optimize_gait, the field named, before any solve; a cycle of point-foot steps
    keeps mid_step_clearance."""
    robot, spec = free_five_link(intervals=8)
    model = gaitopt.build_model(robot)
    one = spec.replace(
        hybrid=HybridGait.point_foot(robot, clearance=spec.min_clearance),
        domain_durations=((0.3, 0.9),),
    )
    with pytest.raises(
        ValueError,
        match=r"^domain_durations: the one-domain point-foot cycle .*duration_bounds=\(0.3, 0.9\)$",
    ):
        gaitopt.optimize_gait(model, one)
    # Without domain_durations the same cycle is today's layout.
    assert make_layout(model, one.replace(domain_durations=None)).domains == ()
    seven, flat = seven_link_cycle("flat_foot", walkable=False, mid_step_clearance=0.05)
    with pytest.raises(ValueError, match=r"^mid_step_clearance: .*\(flat\) are contact domains"):
        gaitopt.optimize_gait(seven, flat)
    two = two_point_foot_steps(spec.replace(mid_step_clearance=0.05), (8, 8), robot)
    assert [m.kind for m in make_layout(model, two).domains] == ["pinned", "pinned"]


def test_cycle_fields_round_trip(compass: Any) -> None:
    """A spec with a cycle, meshes and durations: plain data and back, equal; a spec
    without them writes none of the new keys."""
    robot, _, spec, _ = compass
    two = two_point_foot_steps(spec, (8, 6), robot).replace(
        domain_durations=((0.3, 2.0), (0.4, 2.0))
    )
    assert gaitopt.GaitSpec.from_dict(two.to_dict()) == two
    assert not {"hybrid", "domain_intervals", "domain_durations"} & set(spec.to_dict())


if __name__ == "__main__":  # pragma: no cover - regenerates the fingerprints
    os.environ.setdefault("GAITOPT_NLP_COMPILE", "yes")
    SNAPSHOT.write_text(json.dumps(snapshot(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {SNAPSHOT}")
