"""The paper's joint-space law on seven_link's fully actuated flat-foot domain: the
constrained accelerations of the control context, the joint-space outputs, and the
sliding-mode laws' Lyapunov decrease under the true constrained dynamics."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import gaitopt
from gaitopt import controllers, problems
from gaitopt.controllers.base import ControlContext, ReferenceOutputs
from gaitopt.controllers.computed_torque import decoupling
from gaitopt.controllers.joint_space import free_coordinates, joint_space

FLAT = ("st_heel", "st_toe")
#: The gait-like reference of the free coordinates: q_d = Q0 + AMP sin(2 pi t / PERIOD + PHASE).
Q0 = np.array([0.0, 0.1, -0.15, 0.05, -0.2, 0.3, 0.0])
AMP = np.array([0.0, 0.2, 0.25, 0.05, 0.3, 0.4, 0.2])
PHASE = np.array([0.0, 0.0, 0.5, 1.0, 3.1, 2.0, 1.5])
PERIOD = 1.1


def _params(ctrl: controllers.Controller) -> dict[str, ca.SX]:
    return {k: ca.SX(ca.DM(np.atleast_1d(v))) for k, v in ctrl.parameters.items()}


def _context(model, x, z, t, ref, params, domain) -> ControlContext:
    return ControlContext(
        model=model, x=x, z=z, t=t, ref=ref, params=params, p_model=None, domain=domain
    )


def _random_ref(model, rng) -> ReferenceOutputs:
    """Outputs with a random numeric J and bias (what the decoupling sees)."""
    J = ca.SX(ca.DM(rng.normal(size=(model.nu, model.nq))))
    return ReferenceOutputs(
        y=ca.SX(ca.DM(rng.normal(size=model.nu))),
        dy=ca.SX(ca.DM(rng.normal(size=model.nu))),
        J=J,
        bias=ca.SX(ca.DM(rng.normal(size=model.nu))),
        u_ff=ca.SX.zeros(model.nu),
    )


# ------------------------------------------------------- constrained accelerations
def _accel_fn(model, domain) -> ca.Function:
    x = ca.SX.sym("x", 2 * model.nq)
    u = ca.SX.sym("u", model.nu)
    ctx = _context(model, x, ca.SX(0, 1), ca.SX(0), None, {}, domain)
    A, b = ctx.acceleration()
    return ca.Function("acc", [x, u], [A @ u + b, A])


@pytest.mark.parametrize("contacts", [FLAT, ("st_toe",), ("stance_sole",)])
def test_acceleration_in_a_domain_is_the_domains_constrained_dynamics(seven, contacts) -> None:
    dom = seven.domain(contacts)
    acc = _accel_fn(seven, dom)
    dyn = dom.functions["dynamics"]
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, dq = rng.uniform(-0.6, 0.6, seven.nq), rng.uniform(-2, 2, seven.nq)
        u = rng.uniform(-80, 80, seven.nu)
        ddq = np.asarray(acc(np.r_[q, dq], u)[0]).ravel()
        ref = np.asarray(dyn(q, dq, u)[0]).ravel()
        assert np.allclose(ddq, ref, rtol=1e-9, atol=1e-9 * (1 + np.abs(ref).max()))
        # The contacts stay on the ground: J_c ddq + dJ_c dq = 0.
        Jc = np.asarray(dom.functions["J_c"](q))
        dJ = np.asarray(dom.functions["dJc_dq"](q, dq)).ravel()
        assert np.allclose(Jc @ ddq + dJ, 0, atol=1e-8)


def test_acceleration_without_a_domain_is_the_models_forward_dynamics(seven) -> None:
    acc = _accel_fn(seven, None)
    fd = seven.functions["forward_dynamics"]
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, dq = rng.uniform(-0.6, 0.6, seven.nq), rng.uniform(-2, 2, seven.nq)
        u = rng.uniform(-80, 80, seven.nu)
        ddq = np.asarray(acc(np.r_[q, dq], u)[0]).ravel()
        ref = np.asarray(fd(q, dq, u)).ravel()
        assert np.allclose(ddq, ref, rtol=1e-10, atol=1e-10 * (1 + np.abs(ref).max()))
    # The unconstrained accelerations break the flat foot's constraint: the domain matters.
    dom = seven.domain(FLAT)
    q, dq, u = np.zeros(seven.nq), np.zeros(seven.nq), np.full(seven.nu, 20.0)
    ddq = np.asarray(acc(np.r_[q, dq], u)[0]).ravel()
    assert abs(float(dom.functions["J_c"](q) @ ddq)) > 1.0


def test_decoupling_without_a_domain_is_todays_expression_bit_for_bit() -> None:
    """The point-foot laws are unchanged: the same SX, hence the same numbers exactly."""
    model = gaitopt.build_model(problems.get("five_link"))
    rng = np.random.default_rng(3)
    x = ca.SX.sym("x", 2 * model.nq)
    p = ca.SX.sym("p", len(model.param_names))
    ref = _random_ref(model, rng)
    ctx = ControlContext(model=model, x=x, z=ca.SX(0, 1), t=ca.SX(0), ref=ref, params={}, p_model=p)
    A, b = decoupling(ctx, ref.J, ref.bias)
    # Today's decoupling, literally.
    P = model.parametric
    q, dq = x[: model.nq], x[model.nq :]
    M = P["M"](q, p)
    h = P["C"](q, dq, p) @ dq + P["G"](q, p)
    sol = ControlContext.solve_spd(M, ca.horzcat(ca.DM(model.B), -h))
    A0, b0 = ref.J @ sol[:, : model.nu], ref.J @ sol[:, model.nu] + ref.bias
    f = ca.Function("new", [x, p], [A, b])
    f0 = ca.Function("old", [x, p], [A0, b0])
    for _ in range(10):
        xv = rng.uniform(-1, 1, 2 * model.nq)
        pv = model.p_nominal * rng.uniform(0.8, 1.2, len(model.param_names))
        for new, old in zip(f(xv, pv), f0(xv, pv), strict=True):
            assert np.array_equal(np.asarray(new), np.asarray(old))


# ------------------------------------------------------------- joint-space outputs
def test_flat_foot_free_coordinates_and_g_is_the_free_rows_inverse_inertia(seven) -> None:
    js = joint_space(seven, FLAT)
    assert js.free == (1, 2, 3, 4, 5, 6)
    assert js.names == seven.coordinate_names[1:]
    assert free_coordinates(seven, ("st_toe",)) == tuple(range(seven.nq))
    dom = js.domain
    acc = _accel_fn(seven, dom)
    S, B = js.S, np.asarray(seven.B, float)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, dq = rng.uniform(-0.6, 0.6, seven.nq), rng.uniform(-2, 2, seven.nq)
        g = S @ np.asarray(acc(np.r_[q, dq], np.zeros(seven.nu))[1])
        M = np.asarray(dom.functions["M"](q))
        # The free rows carry no contact force: g = (S M S')^-1 S B, invertible.
        assert np.allclose(g, np.linalg.solve(S @ M @ S.T, S @ B), rtol=1e-9, atol=1e-9)
        assert np.linalg.cond(g) < 1e4


def test_passive_ankles_flat_foot_is_refused_naming_the_domain(seven) -> None:
    passive = gaitopt.build_model(problems.get("seven_link_passive"))
    with pytest.raises(ValueError, match=r"st_heel.*st_toe.*not fully actuated.*6 free.*4 torques"):
        joint_space(passive, FLAT)
    with pytest.raises(ValueError, match=r"\('st_toe',\).*not fully actuated.*7 free"):
        joint_space(seven, ("st_toe",))
    with pytest.raises(ValueError, match=r"do not fix a set of coordinates"):
        joint_space(seven, ("st_heel", "st_toe", "sw_heel"))


# ------------------------------------------------------------------- the laws
def _law_fn(model, ctrl, domain, nz) -> ca.Function:
    """The law on the joint-space outputs of the flat foot, with q_d(t) the sinusoid."""
    js = joint_space(model, FLAT)
    x = ca.SX.sym("x", 2 * model.nq)
    t = ca.SX.sym("t")
    z = ca.SX.sym("z", nz)
    w = 2 * np.pi / PERIOD
    arg = w * t + ca.DM(PHASE)
    q_d = ca.DM(Q0) + ca.DM(AMP) * ca.sin(arg)
    dq_d = ca.DM(AMP) * w * ca.cos(arg)
    ddq_d = -ca.DM(AMP) * w**2 * ca.sin(arg)
    ref = js.outputs(x[: model.nq], x[model.nq :], q_d, dq_d, ddq_d)
    ctx = _context(model, x, z, t, ref, _params(ctrl), domain)
    law = ctrl.law(ctx)
    dz = ca.SX(0, 1) if law.dz is None else law.dz
    S = ca.DM(js.S)
    return ca.Function(
        "law", [x, t, z], [law.u, law.signals.get("s", ref.y), dz, S @ q_d, S @ dq_d, S @ ddq_d]
    )


def _states(model, n, seed):
    """States on the flat foot (foot angle 0, at rest) near the reference, at random times."""
    rng = np.random.default_rng(seed)
    w = 2 * np.pi / PERIOD
    for _ in range(n):
        t = rng.uniform(0, PERIOD)
        q = Q0 + AMP * np.sin(w * t + PHASE) + rng.uniform(-0.15, 0.15, model.nq)
        dq = AMP * w * np.cos(w * t + PHASE) + rng.uniform(-1.0, 1.0, model.nq)
        q[0] = dq[0] = 0.0
        yield t, q, dq


def _sdot(fn, dyn_nom, dyn_true, p_true, t, q, dq, z, alpha):
    u, s, _dz, x_d, dx_d, ddx_d = (np.asarray(v).ravel() for v in fn(np.r_[q, dq], t, z))
    ddq_nom = np.asarray(dyn_nom(q, dq, u)[0]).ravel()
    ddq_true = np.asarray(dyn_true(q, dq, u, p_true)[0]).ravel()
    de = dq[1:] - dx_d
    # The sliding variable of the joint errors E = x - x_d of the free coordinates.
    assert np.allclose(s, de + alpha * (q[1:] - x_d), rtol=0, atol=1e-12)
    sdot_nom = ddq_nom[1:] - ddx_d + alpha * de
    sdot_true = ddq_true[1:] - ddx_d + alpha * de
    delta = ddq_true[1:] - ddq_nom[1:]
    return s, sdot_nom, sdot_true, delta


def _heavier_torso(model, factor: float) -> np.ndarray:
    p = model.p_nominal.copy()
    p[model.param_names.index("torso.mass")] *= factor
    return p


def test_joint_space_smc_makes_Vs_decrease_outside_the_layer(seven) -> None:
    """u = g^-1 [-f + x_d'' - alpha de - rho sat(s/Phi)] on the flat foot: with the true
    constrained dynamics of a heavier torso, dV_s/dt <= -||s|| (rho - ||delta||) < 0."""
    alpha, rho, phi = 8.0, 40.0, 0.05
    ctrl = controllers.SlidingMode(alpha=alpha, rho=rho, phi=phi)
    dom = seven.domain(FLAT)
    fn = _law_fn(seven, ctrl, dom, 0)
    p_true = _heavier_torso(seven, 1.05)
    dyn_nom, dyn_true = dom.functions["dynamics"], dom.parametric["dynamics"]
    n_out, worst = 0, 0.0
    for t, q, dq in _states(seven, 60, seed=5):
        s, sdot_nom, sdot_true, delta = _sdot(
            fn, dyn_nom, dyn_true, p_true, t, q, dq, np.zeros(0), alpha
        )
        # The nominal plant: ds/dt = -rho sat(s / Phi) exactly (to rounding).
        target = -rho * np.clip(s / phi, -1, 1)
        assert np.allclose(sdot_nom, target, rtol=0, atol=1e-7 * rho)
        if np.abs(s).max() <= phi:
            continue
        n_out += 1
        nd = float(np.linalg.norm(delta))
        assert nd < rho  # the bound the law is designed for
        assert nd > 0.01  # the plant does differ
        dV = float(s @ sdot_true)
        bound = -float(np.linalg.norm(s)) * (rho - nd)
        assert dV <= bound + 1e-9 * rho * np.linalg.norm(s)
        assert dV < 0
        worst = max(worst, nd / rho)
    assert n_out >= 50
    assert worst > 0.05  # the error bound is exercised, not trivially far from delta


def test_the_unconstrained_law_misses_the_flat_foots_dynamics(seven) -> None:
    """The same law built without the domain (unconstrained M^-1 B) does not give
    ds/dt = -rho sat(s / Phi) under the flat foot's dynamics."""
    alpha, rho, phi = 8.0, 40.0, 0.05
    ctrl = controllers.SlidingMode(alpha=alpha, rho=rho, phi=phi)
    dom = seven.domain(FLAT)
    fn = _law_fn(seven, ctrl, None, 0)
    dyn = dom.functions["dynamics"]
    errs = []
    for t, q, dq in _states(seven, 5, seed=6):
        s, sdot, _, _ = _sdot(
            fn, dyn, dom.parametric["dynamics"], seven.p_nominal, t, q, dq, np.zeros(0), alpha
        )
        errs.append(np.abs(sdot + rho * np.clip(s / phi, -1, 1)).max())
    assert min(errs) > 1.0


def test_joint_space_adaptive_smc_makes_Vs_decrease_outside_the_layer(seven) -> None:
    """The adaptive law with its estimate I_hat above ||delta||: ds/dt = -I_hat
    sat(s/Phi) nominally and dV_s/dt <= -||s|| (I_hat - ||delta||) < 0 for the true
    plant; the estimate grows at K_I (||s|| - sigma (I_hat - I_0)) outside the layer."""
    alpha, phi, k_b, b0, sigma = 8.0, 0.05, 500.0, 1.0, 1e-3
    ctrl = controllers.AdaptiveSlidingMode(
        alpha=alpha, phi=phi, k_bound=k_b, bound0=b0, bound_max=80.0, sigma=sigma
    )
    assert ctrl.state_size(seven) == 1
    dom = seven.domain(FLAT)
    fn = _law_fn(seven, ctrl, dom, 1)
    p_true = _heavier_torso(seven, 1.05)
    dyn_nom, dyn_true = dom.functions["dynamics"], dom.parametric["dynamics"]
    rng = np.random.default_rng(7)
    n_out = 0
    for t, q, dq in _states(seven, 40, seed=8):
        bound = rng.uniform(20.0, 70.0)
        s, sdot_nom, sdot_true, delta = _sdot(
            fn, dyn_nom, dyn_true, p_true, t, q, dq, np.array([bound]), alpha
        )
        assert np.allclose(sdot_nom, -bound * np.clip(s / phi, -1, 1), rtol=0, atol=1e-7 * bound)
        if np.abs(s).max() <= phi:
            continue
        n_out += 1
        nd = float(np.linalg.norm(delta))
        assert 0.01 < nd < bound
        ns = float(np.linalg.norm(s))
        dV = float(s @ sdot_true)
        assert dV <= -ns * (bound - nd) + 1e-9 * bound * ns
        assert dV < 0
        dz = float(np.asarray(fn(np.r_[q, dq], t, np.array([bound]))[2]).ravel()[0])
        assert dz == pytest.approx(k_b * (ns - sigma * (bound - b0)), rel=1e-12)
    assert n_out >= 30


def test_joint_space_computed_torque_is_the_classical_law_on_the_flat_foot(seven) -> None:
    """u = g^-1 (x_d'' - f - Kp E - Kd E'): the nominal constrained plant's free
    coordinates then follow E'' = -Kp E - Kd E' exactly."""
    kp, kd = 100.0, 20.0
    dom = seven.domain(FLAT)
    fn = _law_fn(seven, controllers.ComputedTorque(kp=kp, kd=kd), dom, 0)
    dyn = dom.functions["dynamics"]
    for t, q, dq in _states(seven, 10, seed=9):
        u, _y, _dz, x_d, dx_d, ddx_d = (np.asarray(v).ravel() for v in fn(np.r_[q, dq], t, []))
        ddq = np.asarray(dyn(q, dq, u)[0]).ravel()
        E, dE = q[1:] - x_d, dq[1:] - dx_d
        assert np.allclose(ddq[1:] - ddx_d, -kp * E - kd * dE, rtol=0, atol=1e-8)
        assert abs(ddq[0]) < 1e-9  # the foot stays flat (at rest: dJ_c dq = 0)


def test_bad_domains_and_reference_sizes_are_refused_naming_the_field(seven) -> None:
    js = joint_space(seven, FLAT)
    q = np.zeros(seven.nq)
    with pytest.raises(ValueError, match=r"q_d: expected 7 entries \(q\) or 6"):
        js.outputs(q, q, np.zeros(5), q, q)
    with pytest.raises(ValueError, match=r"u_ff: expected 6 entries"):
        js.outputs(q, q, q, q, q, u_ff=np.zeros(7))
    # The free coordinates' own reference works as well as the full one.
    full = js.outputs(q, q, np.arange(7.0), q, q)
    free = js.outputs(q, q, np.arange(1.0, 7.0), q[1:], q[1:])
    assert np.array_equal(np.asarray(ca.DM(full.y)), np.asarray(ca.DM(free.y)))
    x = ca.SX.sym("x", 2 * seven.nq)
    with pytest.raises(ValueError, match=r"domain: expected a ContactDomain"):
        _context(seven, x, ca.SX(0, 1), ca.SX(0), None, {}, FLAT)
    five = gaitopt.build_model(problems.get("five_link"))
    with pytest.raises(ValueError, match=r"domain: .* has 7 coordinates, the model 5"):
        _context(five, ca.SX.sym("x", 10), ca.SX(0, 1), ca.SX(0), None, {}, seven.domain(FLAT))
