"""Unit checks of the optimiser's parts: schemes, sparse derivatives, bounds, warm starts."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from helpers import free_five_link

import gaitopt
from gaitopt import GaitSpec, problems
from gaitopt.optim.gait import STATUSES, Gait
from gaitopt.optim.ipopt import MODES, ipopt_options, map_status
from gaitopt.optim.schemes import (
    SCHEMES,
    HermiteSimpson,
    Radau,
    Scheme,
    Trapezoidal,
    make_scheme,
)
from gaitopt.optim.sparse_nlp import Block, SparseNLP
from gaitopt.optim.transcription import TERMINAL, TERMINAL_ROWS, Transcription, structure_hash
from gaitopt.optim.warmstart import run, start_mode

ALL_SCHEMES = [Trapezoidal(), HermiteSimpson(), *(Radau(d) for d in (1, 2, 3, 5))]
IDS = [s.label(1).replace(", N = 1", "") for s in ALL_SCHEMES]


def _state_order(s: Scheme) -> int:
    """Degree of the polynomials the scheme's state interpolant reproduces."""
    return {"trapezoidal": 2, "hermite-simpson": 3}.get(s.name, s.degree)


def _defect_order(s: Scheme) -> int:
    """Degree of the polynomials whose defect vanishes (Simpson: one more than cubic)."""
    return {"trapezoidal": 2, "hermite-simpson": 4}.get(s.name, s.degree)


def _quadrature_order(s: Scheme) -> int:
    """Degree of the integrands the scheme's quadrature integrates exactly."""
    return {"trapezoidal": 1, "hermite-simpson": 3}.get(s.name, 2 * s.degree - 2)


def _poly(coeffs: np.ndarray, t: np.ndarray, der: int = 0) -> np.ndarray:
    return np.polyval(np.polyder(coeffs, der) if der else coeffs, t)


def _interval_defect(s: Scheme, coeffs: np.ndarray, h: float) -> np.ndarray:
    """Defect of one interval of length ``h`` for the trajectory ``x = poly(coeffs)``,
    through the scheme's stencil, reconstructed states (checked up to the state
    interpolant's order) and derivatives."""
    t = s.point_times(1) * h
    xs = [float(_poly(coeffs, t[i])) for i in s.state_points(1)]
    tc = t[s.control_points(1)]
    rates = [float(_poly(coeffs, ti, 1)) for ti in tc]  # the "accelerations": x' here
    xc = s.control_states(xs, rates, h, lambda x, a: a)
    if coeffs.size <= _state_order(s) + 1:  # the reconstructed states are the trajectory's
        np.testing.assert_allclose(np.asarray(xc, float), _poly(coeffs, tc), atol=1e-12)
    return np.asarray(s.defect(xs, rates, h), float).ravel()


# ---------------------------------------------------------------- schemes
@pytest.mark.parametrize("scheme", ALL_SCHEMES, ids=IDS)
def test_defect_vanishes_for_polynomials_of_the_schemes_order(scheme: Scheme) -> None:
    rng = np.random.default_rng(1)
    h = 0.37
    k = _defect_order(scheme)
    for _ in range(3):
        assert np.abs(_interval_defect(scheme, rng.normal(size=k + 1), h)).max() < 1e-12
    # ... and not for one degree more: the order is sharp.
    higher = np.zeros(k + 2)
    higher[0] = 1.0
    assert np.abs(_interval_defect(scheme, higher, h)).max() > 1e-6


@pytest.mark.parametrize("scheme", ALL_SCHEMES, ids=IDS)
def test_quadrature_is_exact_for_polynomials_of_its_degree(scheme: Scheme) -> None:
    pts = scheme.point_times(1)
    w = scheme.quadrature_weights()
    assert w.size == pts.size and w.sum() == pytest.approx(1.0, abs=1e-14)
    k = _quadrature_order(scheme)
    for j in range(k + 1):
        assert w @ pts**j == pytest.approx(1.0 / (j + 1), abs=1e-13)
    assert abs(w @ pts ** (k + 1) - 1.0 / (k + 2)) > 1e-6
    # The integral over a mesh, from samples at the control points only.
    rng = np.random.default_rng(2)
    c = rng.normal(size=k + 1)
    N, T = 5, 1.3
    exact = np.polyval(np.polyint(c), T)
    tc = scheme.control_times(N) * T
    vals = np.polyval(c, tc)
    assert scheme.integrate(vals, N, T) == pytest.approx(exact, rel=1e-12)
    cum = scheme.cumulative_integral(vals, N, T)
    np.testing.assert_allclose(cum, np.polyval(np.polyint(c), np.arange(N + 1) * T / N), atol=1e-12)
    # The symbolic quadrature of one interval agrees.
    h = T / N
    one = [float(np.polyval(c, t)) for t in scheme.control_times(1) * h]
    assert float(scheme.quadrature(one, h)) == pytest.approx(np.polyval(np.polyint(c), h))


@pytest.mark.parametrize("scheme", ALL_SCHEMES, ids=IDS)
def test_interpolants_reproduce_the_points_and_polynomials(scheme: Scheme) -> None:
    rng = np.random.default_rng(3)
    N, T = 4, 0.9
    kx = _state_order(scheme)
    ku = scheme.degree - 1 if scheme.name == "radau" else {1: 1, 3: 2}[scheme.degree]
    cx = rng.normal(size=(2, kx + 1))
    cu = rng.normal(size=(3, ku + 1))
    t = scheme.point_times(N) * T
    X = np.stack([_poly(c, t) for c in cx])
    F = np.stack([_poly(c, t, 1) for c in cx])
    U = np.stack([_poly(c, scheme.control_times(N) * T) for c in cu])
    s = np.concatenate([scheme.point_times(N), rng.uniform(0, 1, 25)])
    x, u = scheme.interpolate(s, X, U, F, N, T)
    np.testing.assert_allclose(x, np.stack([_poly(c, s * T) for c in cx]), atol=1e-11)
    np.testing.assert_allclose(u, np.stack([_poly(c, s * T) for c in cu]), atol=1e-11)
    # Random data: the state interpolant passes through the state variables.
    Xr = rng.normal(size=(4, scheme.n_points(N)))
    Fr = rng.normal(size=Xr.shape)
    if scheme.name == "hermite-simpson":  # the midpoints are the compressed form's
        Xr = scheme.point_states(Xr[:, ::2], Fr[2:, :], T, N)
        Fr[:2] = Xr[2:]
    Ur = np.zeros((1, scheme.n_controls(N)))
    xr, _ = scheme.interpolate(scheme.point_times(N), Xr, Ur, Fr, N, T)
    if scheme.name == "trapezoidal":
        return  # its state interpolant is the defect's: only consistent data meets the knots
    np.testing.assert_allclose(xr, Xr, atol=1e-12)


@pytest.mark.parametrize("scheme", ALL_SCHEMES, ids=IDS)
@pytest.mark.parametrize("N", [1, 2, 7])
def test_index_maps_are_consistent(scheme: Scheme, N: int) -> None:
    m = scheme.m
    t = scheme.point_times(N)
    n = scheme.n_points(N)
    assert n == N * m + 1 == t.size
    assert np.all(np.diff(t) > 0) and t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    knots = scheme.knot_indices(N)
    np.testing.assert_allclose(t[knots], np.arange(N + 1) / N, atol=1e-15)
    cp, sp = scheme.control_points(N), scheme.state_points(N)
    assert scheme.n_controls(N) == cp.size == scheme.control_times(N).size
    assert scheme.n_state_vars(N) == sp.size
    assert (0 in cp) == scheme.controls_at_start
    assert np.all(np.isin(knots, sp))  # every knot's state is a variable
    np.testing.assert_array_equal(np.union1d(cp, sp), np.arange(n))
    # Every point is in exactly one constraint block.
    parts = [scheme.collocated_points(N), scheme.midpoints(N), scheme.start_points(N)]
    np.testing.assert_array_equal(np.sort(np.concatenate(parts)), np.arange(n))
    assert scheme.midpoints(N).size == (N if scheme.name == "hermite-simpson" else 0)
    assert scheme.start_points(N).size == (0 if scheme.controls_at_start else 1)
    # Column maps invert the point lists.
    np.testing.assert_array_equal(scheme.state_columns(N, sp), np.arange(sp.size))
    np.testing.assert_array_equal(scheme.control_columns(N, cp), np.arange(cp.size))
    # An interval's stencil: its first and last knot, controls in time order.
    xs, us = scheme.interval_stencil(N)
    assert xs.shape[1] == us.shape[1] == N
    np.testing.assert_array_equal(sp[xs[0]], knots[:-1])
    np.testing.assert_array_equal(sp[xs[-1]], knots[1:])
    assert np.all(np.diff(cp[us], axis=0) > 0)
    assert us.shape[0] == scheme.control_weights().size
    np.testing.assert_array_equal(np.unique(us), np.arange(cp.size))
    assert scheme.defect_rows(4) == 4 * (m if scheme.name == "radau" else 1)


def test_scheme_registry() -> None:
    assert list(SCHEMES) == ["trapezoidal", "hermite-simpson", "radau"]
    for name, cls in SCHEMES.items():
        s = make_scheme(name, 2)
        assert type(s) is cls and s.name == name
    assert make_scheme("radau", 4) == Radau(4) and make_scheme("radau", 4).m == 4
    assert make_scheme("hermite-simpson", 7) == HermiteSimpson()
    assert GaitSpec(step_length=0.5, transcription="radau", degree=2).scheme == Radau(2)
    with pytest.raises(ValueError, match="transcription: must be one of"):
        make_scheme("euler")
    with pytest.raises(ValueError, match="degree: must be an integer <= 9"):
        Radau(10)


# ----------------------------------------------------- sparse derivatives
def _random_block(name: str, rng: np.random.Generator, nz: int, nr: int, n_p: int) -> ca.Function:
    z = ca.SX.sym("z", nz)
    p = ca.SX.sym("p", n_p)
    rows = []
    for _ in range(nr):
        i, j, k = rng.integers(0, nz, 3)
        a = rng.normal()
        rows.append(a * ca.sin(z[i] * z[j]) + z[k] ** 3 * p[int(rng.integers(0, n_p))] + z[i])
    return ca.Function(name, [z, p], [ca.vertcat(*rows)], ["z", "p"], ["r"])


def _dense_check(nlp_and_fns: tuple[dict, dict], rng: np.random.Generator) -> None:
    nlp, fns = nlp_and_fns
    x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", g.numel())
    ref = ca.Function(
        "ref",
        [x, p, lam_f, lam_g],
        [
            ca.jacobian(g, x),
            ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0]),
            ca.gradient(f, x),
        ],
    )
    for _ in range(2):
        xv = rng.uniform(-1, 1, x.numel())
        pv = rng.uniform(0.5, 1.5, p.numel())
        lf = rng.uniform(0.5, 2.0)
        lg = rng.normal(size=g.numel())
        J_ref, H_ref, grad_ref = (np.asarray(ca.densify(v)) for v in ref(xv, pv, lf, lg))
        _, grad_sp = fns["grad_f"](xv, pv)
        g_sp, J_sp = fns["jac_g"](xv, pv)
        H_sp = fns["hess_lag"](xv, pv, lf, lg)
        scale = 1.0 + np.abs(J_ref).max() + np.abs(H_ref).max()
        np.testing.assert_allclose(np.asarray(ca.densify(J_sp)), J_ref, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(np.asarray(ca.densify(H_sp)), H_ref, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(np.asarray(grad_sp).ravel(), grad_ref.ravel(), atol=1e-12)
        g_ref = np.asarray(ca.Function("g", [x, p], [g])(xv, pv)).ravel()
        np.testing.assert_allclose(np.asarray(g_sp).ravel(), g_ref, atol=1e-13)


def test_sparse_nlp_derivatives_match_casadi_on_a_random_problem() -> None:
    rng = np.random.default_rng(4)
    n_w, n_p = 15, 2
    blocks = []
    for b, (nz, nr, n) in enumerate(((3, 2, 6), (4, 3, 1), (2, 1, 4))):
        idx = rng.integers(0, n_w, (nz, n))
        if b == 0:
            idx[1, :] = idx[0, :]  # a variable that feeds a block twice
        blocks.append(Block(f"b{b}", _random_block(f"b{b}", rng, nz, nr, n_p), idx))
    zf = ca.SX.sym("z", 3)
    pf = ca.SX.sym("p", n_p)
    fobj = ca.Function("obj", [zf, pf], [zf[0] ** 2 * zf[1] + ca.cos(zf[2]) * pf[0]])
    obj = Block("objective", fobj, np.array([[0], [5], [11]]))
    _dense_check(SparseNLP(n_w, n_p, blocks, obj).build(), rng)


@pytest.mark.parametrize("scheme", ["hermite-simpson", "trapezoidal", "radau"])
def test_sparse_nlp_derivatives_match_casadi_on_a_gait_nlp(scheme: str) -> None:
    robot, spec = problems.default_problem("compass_gait")
    model = gaitopt.build_model(robot)
    spec = spec.replace(transcription=scheme, intervals=2, degree=2, hzd=gaitopt.HZD(3))
    tr = Transcription(model, spec)
    _dense_check(tr.sparse_nlp().build(), np.random.default_rng(5))


# ----------------------------------------------------------------- bounds
def _spec_variants() -> list[GaitSpec]:
    _, spec = free_five_link()
    return [
        spec,
        spec.replace(transcription="radau", degree=3, intervals=4, hzd=gaitopt.HZD(4)),
        spec.replace(
            transcription="trapezoidal",
            intervals=5,
            step_length=None,
            duration=None,
            speed=0.7,
            mu=None,
            mid_step_clearance=0.04,
            cost="cost_of_transport",
        ),
        spec.replace(intervals=3, hzd=gaitopt.HZD(3, "stance_leg_angle")),
    ]


@pytest.mark.parametrize("k", range(4))
def test_every_row_has_a_declared_bound(models, k: int) -> None:
    model = models["five_link"]
    spec = _spec_variants()[k]
    L = Transcription(model, spec).layout
    b = L.bounds(model, spec)
    labels = L.row_labels()
    assert len(labels) == len(set(labels)) == L.n_g == b["lbg"].size == b["ubg"].size
    assert b["lbx"].size == b["ubx"].size == L.n_w
    for lo, hi in ((b["lbg"], b["ubg"]), (b["lbx"], b["ubx"])):
        assert not np.any(np.isnan(lo)) and not np.any(np.isnan(hi))
        assert np.all(lo <= hi)
    row = {name: i for i, name in enumerate(labels)}
    # Bounds by name, as the spec asks.
    speed = row["terminal[0].speed[0]"]
    if spec.speed is not None:
        assert b["lbg"][speed] == b["ubg"][speed] == spec.speed
    else:
        assert (b["lbg"][speed], b["ubg"][speed]) == (-np.inf, np.inf)
    touchdown = row[f"points[{L.n_instances('points') - 1}].height[0]"]
    assert b["lbg"][touchdown] == b["ubg"][touchdown] == 0.0
    fr = row["points[1].friction[0]"]
    assert b["ubg"][fr] == (np.inf if spec.mu is None else 0.0)
    knee = model.joint_names.index("stance_knee")
    j = row[f"points[1].joints[{knee}]"]
    assert (b["lbg"][j], b["ubg"][j]) == spec.joint_limits["stance_knee"]
    blocks = [name for name, _ in L.con_blocks]
    assert ("start" in blocks) == (spec.transcription == "radau")
    assert ("midpoints" in blocks) == (spec.transcription == "hermite-simpson")


def test_terminal_rows_are_in_the_declared_order(models) -> None:
    model = models["five_link"]
    _, spec = free_five_link()
    spec = spec.replace(speed=0.8, step_length=None, duration=None, mu=0.6)
    tr = Transcription(model, spec)
    assert TERMINAL_ROWS == tuple(r.name for r in tr.layout.con_rows("terminal"))
    assert [r.name for r in TERMINAL] == list(TERMINAL_ROWS)
    blocks, _ = tr.blocks()
    term = next(b for b in blocks if b.name == "terminal")
    rng = np.random.default_rng(6)
    nq = model.nq
    xN = rng.uniform(-0.4, 0.4, 2 * nq)
    imp = rng.uniform(-1, 1, nq + 4)
    s, T = 0.47, 0.61
    p = np.concatenate([model.p_nominal, [0.6]])
    r = np.asarray(term.fn(np.concatenate([xN, imp, [s, T]]), p), float).ravel()
    sw = model.swing_foot(xN[:nq], xN[nq:])
    slope = model.robot.slope
    n_ground = np.array([np.sin(slope), np.cos(slope)])
    t_ground = np.array([np.cos(slope), -np.sin(slope)])
    In, It = n_ground @ imp[nq + 2 :], t_ground @ imp[nq + 2 :]
    expected = {
        "step": s - float(sw[2]),
        "speed": s / T,
        "height_rate": float(sw[1]),
        "liftoff": n_ground @ imp[nq : nq + 2],
        "impulse_normal": In,
        "impulse_friction+": It - 0.6 * In,
        "impulse_friction-": -It - 0.6 * In,
    }
    for i, name in enumerate(TERMINAL_ROWS):
        assert r[i] == pytest.approx(expected[name], abs=1e-12), name
    b = tr.layout.bounds(model, spec)
    off = tr.layout.con_offsets["terminal"][0]
    lo, hi = b["lbg"][off : off + len(TERMINAL_ROWS)], b["ubg"][off : off + len(TERMINAL_ROWS)]
    bounds = dict(zip(TERMINAL_ROWS, zip(lo, hi)))
    assert bounds["speed"] == (0.8, 0.8)
    assert bounds["step"] == (0.0, 0.0)
    assert bounds["height_rate"] == (-np.inf, -spec.min_impact_velocity)
    assert bounds["impulse_friction+"] == bounds["impulse_friction-"] == (-np.inf, 0.0)


# ------------------------------------------------------- ipopt, warm start
def test_ipopt_modes_and_status_vocabulary() -> None:
    spec = GaitSpec(step_length=0.5, duration=0.6)
    for mode in MODES:
        opts = ipopt_options(spec, mode)
        assert opts["ipopt.max_iter"] <= spec.solver.max_iter
    assert "ipopt.warm_start_init_point" in ipopt_options(spec, "neighbour")
    assert "ipopt.warm_start_init_point" not in ipopt_options(spec, "restart")
    with pytest.raises(ValueError, match="mode: must be one of"):
        ipopt_options(spec, "lukewarm")  # type: ignore[arg-type]
    assert map_status("Solve_Succeeded")[0] == "optimal"
    assert map_status("Something_New")[0] == "error"
    assert {map_status(r)[0] for r in ("Restoration_Failed", "Maximum_CpuTime_Exceeded")} <= set(
        STATUSES
    )


def _fake_gait(model, spec: GaitSpec, success: bool, iterations: int, structure: str) -> Gait:
    z = np.zeros((model.nq, 3))
    return Gait(
        status="optimal" if success else "max_iterations",
        success=success,
        message="done" if success else "stopped",
        cost=1.0,
        iterations=iterations,
        timing={"setup": 0.0, "solve": 1.0, "evaluation": 0.5, "total": 1.0},
        spec=spec,
        robot=model.robot,
        model_hash=model.hash,
        scheme="trapezoidal",
        degree=1,
        intervals=2,
        duration=1.0,
        t=np.zeros(3),
        q=z,
        dq=z,
        ddq=z,
        t_u=np.zeros(3),
        u=np.zeros((model.nu, 3)),
        x_minus=np.zeros(2 * model.nq),
        x_plus=np.zeros(2 * model.nq),
        impulse=np.zeros(2),
        metrics={},
        constraint_violation=0.0,
        solver_state={
            "w": np.zeros(1),
            "lam_x": np.zeros(1),
            "lam_g": np.zeros(1),
            "structure": structure,
        },
    )


def test_warm_start_policy_is_the_documented_sequence(models) -> None:
    model = models["five_link"]
    _, spec = free_five_link()
    near = spec.replace(step_length=0.52)
    guess = _fake_gait(model, spec, True, 10, structure_hash(model, spec))
    assert start_mode(model, spec, guess) == "resolve"
    assert start_mode(model, near, guess) == "neighbour"
    # A gait no solver produced (a library blend) is not a solution of the same problem.
    blend = dataclasses.replace(guess, status="interpolated")
    assert start_mode(model, spec, blend) == "neighbour"
    assert start_mode(model, near.replace(intervals=7), guess) == "primal"
    assert start_mode(model, near, None) == "cold"
    # A solution without its multipliers restarts from the solution alone.
    state = {k: v for k, v in guess.solver_state.items() if k != "lam_g"}
    assert start_mode(model, near, dataclasses.replace(guess, solver_state=state)) == "restart"

    def recorder(outcomes: list[bool]):
        calls = []

        def attempt(model, sp, mode, g):
            calls.append((mode, sp.hzd is not None))
            return _fake_gait(model, sp, outcomes[len(calls) - 1], 7, "x")

        return calls, attempt

    calls, attempt = recorder([False, True])
    gait = run(model, near, guess, attempt)
    assert [c[0] for c in calls] == ["neighbour", "restart"]
    assert gait.success and gait.iterations == 14
    assert "after a failed primal-dual warm start: max_iterations, 7 iterations" in gait.message
    calls, attempt = recorder([False, False, True])
    gait = run(model, near, guess, attempt)
    assert [c[0] for c in calls] == ["neighbour", "restart", "cold"]
    assert gait.success and gait.iterations == 21
    assert "after a failed warm start: max_iterations, 14 iterations" in gait.message
    calls, attempt = recorder([True])
    assert run(model, near, guess, attempt).iterations == 7 and calls == [("neighbour", False)]
    # HZD without a guess: the free stage, then the HZD problem from it; where that
    # fails, the HZD problem from the generic guess.
    hzd = spec.replace(hzd=gaitopt.HZD(4))
    calls, attempt = recorder([True, True])
    gait = run(model, hzd, None, attempt)
    assert calls == [("cold", False), ("primal", True)]
    assert "free-trajectory stage" in gait.message and gait.iterations == 14
    calls, attempt = recorder([True, False, True])
    gait = run(model, hzd, None, attempt)
    assert calls == [("cold", False), ("primal", True), ("cold", True)]
    assert gait.success and gait.iterations == 14  # the free stage's and the last's
    assert gait.timing["stage1_iterations"] == 7.0
