"""Physics of the symbolic models, for every preset.

Each check is a law of mechanics or an independent derivation, not a
restatement of the model's own formulas.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import arr, random_states
from scipy.integrate import solve_ivp

import gaitopt
from gaitopt import problems


def test_inertia_matrix_symmetric_positive_definite(model) -> None:
    for q, _ in random_states(model, 20, seed=1, q_span=np.pi):
        M = arr(model.M(q)).reshape(model.nq, model.nq)
        np.testing.assert_allclose(M, M.T, atol=1e-13)
        assert np.linalg.eigvalsh(M).min() > 0.0


def test_Mdot_minus_2C_is_skew_symmetric(model) -> None:
    h = 1e-6
    for q, dq in random_states(model, 10, seed=2):
        Mp = arr(model.M(q + h * dq)).reshape(model.nq, model.nq)
        Mm = arr(model.M(q - h * dq)).reshape(model.nq, model.nq)
        Mdot = (Mp - Mm) / (2 * h)
        C = arr(model.C(q, dq)).reshape(model.nq, model.nq)
        N = Mdot - 2 * C
        scale = np.abs(Mdot).max() + np.abs(C).max()
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-8 * scale)
        # Not trivially zero: C carries real Coriolis terms.
        assert np.abs(C).max() > 1e-3


def test_energy_conserved_without_torque(model) -> None:
    fd = model.forward_dynamics
    energy = model.energy
    u0 = np.zeros(model.nu)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[model.nq :], arr(fd(x[: model.nq], x[model.nq :], u0)).ravel()])

    for q0, dq0 in random_states(model, 3, seed=3, dq_span=1.5):
        sol = solve_ivp(rhs, (0.0, 1.0), np.r_[q0, dq0], method="DOP853", rtol=1e-12, atol=1e-12)
        assert sol.success
        parts = np.array([arr(energy(x[: model.nq], x[model.nq :])) for x in sol.y.T])
        T, V, E = parts[:, 0], parts[:, 1], parts[:, 2]
        np.testing.assert_allclose(E, T + V, rtol=1e-14, atol=1e-12)
        scale = np.max(np.abs(T) + np.abs(V))
        assert np.ptp(E) <= 1e-8 * scale
        # The flow really exchanged kinetic and potential energy.
        assert np.ptp(T) > 1e-3 * scale


def test_gravity_is_gradient_of_potential(model) -> None:
    h = 1e-6
    for q, _ in random_states(model, 5, seed=4, q_span=np.pi):
        G = arr(model.G(q))
        grad = np.zeros(model.nq)
        for i in range(model.nq):
            e = np.zeros(model.nq)
            e[i] = h
            grad[i] = (arr(model.energy(q + e, 0 * q)[1]) - arr(model.energy(q - e, 0 * q)[1])) / (
                2 * h
            )
        np.testing.assert_allclose(G, grad, rtol=1e-7, atol=1e-7)


def test_kinetic_energy_is_sum_over_bodies(model) -> None:
    robot = model.robot
    for q, dq in random_states(model, 5, seed=5):
        v = model.point_velocities(q=q, dq=dq)
        T = 0.0
        for i, link in enumerate(robot.links):
            vc = arr(v[f"{link.name}_com"])
            T += 0.5 * link.mass * vc @ vc + 0.5 * link.inertia * dq[i] ** 2
        for pm in robot.point_masses:
            vp = arr(v[pm.name])
            T += 0.5 * pm.mass * vp @ vp
        M = arr(model.M(q)).reshape(model.nq, model.nq)
        assert 0.5 * dq @ M @ dq == pytest.approx(T, rel=1e-12)
        assert float(model.energy(q, dq)[0]) == pytest.approx(T, rel=1e-12)


def test_point_velocities_are_time_derivatives(model) -> None:
    h = 1e-6
    for q, dq in random_states(model, 3, seed=6):
        v = model.point_velocities(q=q, dq=dq)
        pp = model.points(q=q + h * dq)
        pm = model.points(q=q - h * dq)
        for name in model.point_names:
            fd = (arr(pp[name]) - arr(pm[name])) / (2 * h)
            np.testing.assert_allclose(arr(v[name]), fd, atol=1e-7)


def test_stance_foot_pinned_and_geometry(model) -> None:
    for q, _ in random_states(model, 3, seed=7):
        pts = model.points(q=q)
        np.testing.assert_allclose(arr(pts["stance_foot"]), 0.0, atol=1e-14)
        for link in model.robot.links:
            length = np.linalg.norm(arr(pts[f"{link.name}_end"]) - _proximal(model, pts, link))
            assert length == pytest.approx(link.length, rel=1e-12)
    # Standing upright: all angles zero puts the hip straight above the stance foot.
    hip = model.point("hip", np.zeros(model.nq))
    np.testing.assert_allclose(hip, [0.0, model.leg_length], atol=1e-14)


def _proximal(model, pts, link) -> np.ndarray:
    """Proximal joint of a link from the named points."""
    if link.parent is None:
        # The root's proximal joint: the hip for every preset.
        return arr(pts["hip"])
    return arr(pts[link.joint])


def test_positive_angle_leans_forward(models) -> None:
    """Sign convention: a positive angle puts the link's upper end ahead (+x)."""
    m = models["five_link"]
    q = np.zeros(5)
    q[2] = 0.2  # torso leans forward
    assert m.point("torso_end", q)[0] > m.point("hip", q)[0]
    q = np.zeros(5)
    q[0] = 0.2  # stance shin leans forward: the knee is ahead of the stance foot
    assert m.point("stance_knee", q)[0] > 0.0


def test_swing_foot_height_is_distance_to_sloped_ground() -> None:
    slope = 0.1
    m = gaitopt.build_model(problems.get("compass_gait", slope=slope))
    for q, dq in random_states(m, 3, seed=8):
        p = m.point("swing_foot", q)
        h, hdot, s, _sdot = (float(v) for v in m.swing_foot(q, dq))
        # Signed distance from the line through the origin with direction (cos, -sin).
        normal = np.array([np.sin(slope), np.cos(slope)])
        assert h == pytest.approx(p @ normal, abs=1e-14)
        assert s == pytest.approx(p @ np.array([np.cos(slope), -np.sin(slope)]), abs=1e-14)
        v = arr(m.point_velocities(q=q, dq=dq)["swing_foot"])
        assert hdot == pytest.approx(v @ normal, abs=1e-13)
    # With the legs symmetric about the vertical the swing foot lies on flat
    # ground, and above a downhill slope.
    q = np.array([0.2, -0.2])
    flat = gaitopt.build_model(problems.get("compass_gait", slope=0.0))
    assert float(flat.swing_foot(q, 0 * q)[0]) == pytest.approx(0.0, abs=1e-14)
    assert float(m.swing_foot(q, 0 * q)[0]) > 0.0


def test_ground_reaction_balances_gravity_at_rest(model) -> None:
    """Standing still upright with gravity-compensating torques: F = m g."""
    q = np.zeros(model.nq)
    dq = np.zeros(model.nq)
    G = arr(model.G(q))
    B = model.B
    # Upright, every link vertical: gravity torques vanish, but for a centre of mass off
    # its link's line (com_normal n ahead of it): its weight turns that link by -m g n.
    offsets = [(link.mass, link.com_normal or 0.0) for link in model.robot.links]
    expected = [-m * model.robot.g * n for m, n in offsets]
    np.testing.assert_allclose(G, expected, atol=1e-12)
    if any(n for _, n in offsets):
        return  # not an equilibrium without torques: test_ground_reaction_is_newton covers it
    force, normal, tangential = (arr(v) for v in model.grf(q, dq, np.zeros(model.nu)))
    np.testing.assert_allclose(force, [0.0, model.total_mass * model.robot.g], atol=1e-10)
    weight = model.total_mass * model.robot.g
    assert float(normal) == pytest.approx(weight * np.cos(model.robot.slope))
    assert float(tangential) == pytest.approx(-weight * np.sin(model.robot.slope), abs=1e-10)
    assert B.shape == (model.nq, model.nu)


def test_ground_reaction_is_newton_on_the_centre_of_mass(model) -> None:
    h = 1e-6
    rng = np.random.default_rng(9)
    for q, dq in random_states(model, 3, seed=9):
        u = rng.uniform(-10, 10, model.nu)
        ddq = arr(model.forward_dynamics(q, dq, u))

        # Centre-of-mass acceleration by finite differences along the motion.
        def vcom(qq, vv):
            return arr(model.com(qq, vv)[1])

        acc = (vcom(q + h * dq, dq + h * ddq) - vcom(q - h * dq, dq - h * ddq)) / (2 * h)
        force = arr(model.grf(q, dq, u)[0])
        expected = model.total_mass * (acc + np.array([0.0, model.robot.g]))
        np.testing.assert_allclose(force, expected, rtol=1e-6, atol=1e-6)


def test_inverse_dynamics_inverts_forward(model) -> None:
    rng = np.random.default_rng(10)
    for q, dq in random_states(model, 5, seed=10):
        u = rng.uniform(-30, 30, model.nu)
        ddq = arr(model.forward_dynamics(q, dq, u))
        tau = arr(model.inverse_dynamics(q, dq, ddq))
        np.testing.assert_allclose(tau, model.B @ u, atol=1e-9)


# ----------------------------------------------------------------- impact
def _pre_impact_states(model, n: int, seed: int):
    """States with the swing foot ahead and moving (impact-like), random otherwise."""
    return random_states(model, n, seed=seed, q_span=0.4, dq_span=2.0)


def _momentum_about(model, q, dq, about, links=None, masses=None):
    """Angular momentum (clockwise positive) of a set of bodies from point velocities."""
    robot = model.robot
    pts = model.points(q=q)
    vel = model.point_velocities(q=q, dq=dq)
    links = [lk.name for lk in robot.links] if links is None else links
    masses = [pm.name for pm in robot.point_masses] if masses is None else masses
    H = 0.0
    for i, link in enumerate(robot.links):
        if link.name not in links:
            continue
        r = arr(pts[f"{link.name}_com"]) - about
        v = arr(vel[f"{link.name}_com"])
        H += link.mass * (r[1] * v[0] - r[0] * v[1]) + link.inertia * dq[i]
    for pm in robot.point_masses:
        if pm.name not in masses:
            continue
        r = arr(pts[pm.name]) - about
        v = arr(vel[pm.name])
        H += pm.mass * (r[1] * v[0] - r[0] * v[1])
    return H


def test_impact_laws(model) -> None:
    for q, dq in _pre_impact_states(model, 6, seed=11):
        q_plus, dq_plus, impulse, v_lift = (arr(v) for v in model.impact(q, dq))
        # Angles are continuous: q_plus is the relabelled q.
        np.testing.assert_allclose(q_plus, model.R @ q)
        # The new stance foot (the old swing foot) is at rest after the impact.
        v_new_stance = arr(model.point_velocities(q=model.R @ q, dq=dq_plus)["stance_foot"])
        np.testing.assert_allclose(v_new_stance, 0.0, atol=1e-12)
        # The robot's angular momentum about the impacting foot is conserved.
        # Before: pinned model with the old labelling; after: the new stance
        # foot is the origin, and the old stance foot moves with v_lift.
        p_sw = model.point("swing_foot", q)
        H_minus = _momentum_about(model, q, dq, p_sw)
        H_plus = _momentum_about(model, model.R @ q, dq_plus, np.zeros(2))
        assert H_plus == pytest.approx(H_minus, rel=1e-10, abs=1e-10)
        # Kinetic energy does not increase (plastic impact).
        T_minus = float(model.energy(q, dq)[0])
        T_plus = float(model.energy(model.R @ q, dq_plus)[0])
        assert T_plus <= T_minus * (1 + 1e-12)
        # Linear momentum changes by exactly the ground impulse.
        m = model.total_mass
        v_minus = arr(model.com(q, dq)[1])
        # After the impact, velocities in the new pinned frame are absolute
        # (the new stance foot is at rest).
        v_plus = arr(model.com(model.R @ q, dq_plus)[1])
        np.testing.assert_allclose(m * (v_plus - v_minus), impulse, atol=1e-10)
        # The old stance foot's post-impact velocity, computed independently.
        v_old_stance = arr(model.point_velocities(q=model.R @ q, dq=dq_plus)["swing_foot"])
        np.testing.assert_allclose(v_old_stance, v_lift, atol=1e-10)


def test_impact_conserves_momentum_of_impulse_free_side_of_each_joint(model) -> None:
    """Cut the robot at any joint: the side without the impacting foot gets no
    external impulse (the old stance foot leaves the ground freely, and a
    rigid impact with finite motor torques has no impulsive joint torque), so
    its angular momentum about that joint is conserved (for the compass gait
    this is Goswami's second impact condition)."""
    robot = model.robot
    by_name = robot.link_map
    mirror = robot.mirror

    def subtree(root: str) -> set[str]:
        out = {root}
        changed = True
        while changed:
            changed = False
            for lk in robot.links:
                if lk.parent in out and lk.name not in out:
                    out.add(lk.name)
                    changed = True
        return out

    checked = 0
    for q, dq in _pre_impact_states(model, 4, seed=12):
        q_plus, dq_plus = (arr(v) for v in model.impact(q, dq)[:2])
        for link in robot.links:
            if link.parent is None:
                continue
            side = subtree(link.name)
            if robot.feet[1].link in side:
                side = {lk.name for lk in robot.links} - side
            masses = [pm.name for pm in robot.point_masses if pm.link in side]
            joint_before = model.point(link.joint, q)
            H_minus = _momentum_about(model, q, dq, joint_before, side, masses)
            # After the impact the same bodies carry their mirrored names, and
            # the same physical joint joins the mirrored pair of links; point
            # masses keep their names.
            side_plus = {mirror[b] for b in side}
            a, b = mirror[link.name], mirror[link.parent]
            joint_link = a if by_name[a].parent == b else b
            assert by_name[joint_link].parent in (a, b)
            joint_after = model.point(by_name[joint_link].joint, q_plus)
            H_plus = _momentum_about(model, q_plus, dq_plus, joint_after, side_plus, masses)
            assert H_plus == pytest.approx(H_minus, rel=1e-9, abs=1e-10)
            assert abs(H_minus) > 1e-6  # a real check, not 0 == 0
            checked += 1
    assert checked >= 4


def test_relabelling_twice_is_identity(model) -> None:
    for q, dq in random_states(model, 3, seed=13):
        q1, dq1 = (arr(v) for v in model.relabel(q, dq))
        q2, dq2 = (arr(v) for v in model.relabel(q1, dq1))
        np.testing.assert_allclose(q2, q)
        np.testing.assert_allclose(dq2, dq)
        assert not np.allclose(q1, q)
    np.testing.assert_allclose(model.R @ model.R, np.eye(model.nq))


def test_impact_of_extended_model_solves_the_kkt_system(model) -> None:
    nq = model.nq
    for q, dq in _pre_impact_states(model, 3, seed=14):
        Me = arr(model.M_e(q)).reshape(nq + 2, nq + 2)
        E = arr(model.E(q)).reshape(2, nq + 2)
        K = np.block([[Me, -E.T], [E, np.zeros((2, 2))]])
        rhs = np.r_[Me @ np.r_[dq, 0, 0], 0, 0]
        sol = np.linalg.solve(K, rhs)
        _, dq_plus, impulse, v_lift = (arr(v) for v in model.impact(q, dq))
        np.testing.assert_allclose(model.R @ sol[:nq], dq_plus, atol=1e-10)
        np.testing.assert_allclose(sol[nq : nq + 2], v_lift, atol=1e-10)
        np.testing.assert_allclose(sol[nq + 2 :], impulse, atol=1e-9)


# ---------------------------------------------------- independent derivations
def test_compass_gait_matches_closed_form() -> None:
    """Closed-form equations of the compass gait (Goswami et al. 1996),
    rewritten in gaitopt's clockwise-positive absolute angles."""
    m_, mh, a, b, g = 5.0, 10.0, 0.5, 0.5, 9.81
    ell = a + b
    model = gaitopt.build_model(problems.get("compass_gait"))
    for q, dq in random_states(model, 5, seed=15, q_span=1.0):
        t1, t2 = q
        c12 = np.cos(t1 - t2)
        M = np.array(
            [
                [m_ * a**2 + (mh + m_) * ell**2, -m_ * ell * b * c12],
                [-m_ * ell * b * c12, m_ * b**2],
            ]
        )
        s12 = np.sin(t1 - t2)
        Cdq = np.array([-m_ * ell * b * s12 * dq[1] ** 2, m_ * ell * b * s12 * dq[0] ** 2])
        G = g * np.array([-(m_ * a + mh * ell + m_ * ell) * np.sin(t1), m_ * b * np.sin(t2)])
        np.testing.assert_allclose(arr(model.M(q)).reshape(2, 2), M, rtol=1e-12)
        np.testing.assert_allclose(arr(model.C(q, dq)).reshape(2, 2) @ dq, Cdq, atol=1e-12)
        np.testing.assert_allclose(arr(model.G(q)), G, rtol=1e-12, atol=1e-12)


def _chain_coefficients(robot) -> dict[str, dict[int, float]]:
    """Independent kinematics of the five-link chain, written out by hand.

    Each centre of mass is ``sum_k c_k up(theta_k)`` from the stance foot,
    with ``up(t) = (sin t, cos t)`` and theta = (stance shin, stance thigh,
    torso, swing thigh, swing shin), each clockwise from the vertical.
    """
    L = robot.link_map
    ls, lt = L["stance_shin"].length, L["stance_thigh"].length
    return {
        "stance_shin": {0: ls - L["stance_shin"].com},
        "stance_thigh": {0: ls, 1: lt - L["stance_thigh"].com},
        "torso": {0: ls, 1: lt, 2: L["torso"].com},
        "swing_thigh": {0: ls, 1: lt, 3: -L["swing_thigh"].com},
        "swing_shin": {0: ls, 1: lt, 3: -L["swing_thigh"].length, 4: -L["swing_shin"].com},
    }


@pytest.mark.parametrize("name", ["five_link", "rabbit"])
def test_five_link_lagrange_equations_independently(name: str, models) -> None:
    """tau = d/dt dL/d(dq) - dL/dq from an independently written Lagrangian."""
    model = models[name]
    robot = model.robot
    coeffs = _chain_coefficients(robot)
    order = [lk.name for lk in robot.links]
    inertia = {n: robot.link_map[n].inertia for n in order}
    mass = {n: robot.link_map[n].mass for n in order}
    g = robot.g
    col = {n: i for i, n in enumerate(order)}
    assert col == {
        "stance_shin": 0,
        "stance_thigh": 1,
        "torso": 2,
        "swing_thigh": 3,
        "swing_shin": 4,
    }

    def lagrangian(th: np.ndarray, dth: np.ndarray) -> float:
        T = V = 0.0
        for n, cs in coeffs.items():
            pos = sum(c * np.array([np.sin(th[k]), np.cos(th[k])]) for k, c in cs.items())
            vel = sum(c * dth[k] * np.array([np.cos(th[k]), -np.sin(th[k])]) for k, c in cs.items())
            T += 0.5 * mass[n] * vel @ vel + 0.5 * inertia[n] * dth[col[n]] ** 2
            V += mass[n] * g * pos[1]
        return T - V

    def grad(fun, x: np.ndarray, h: float) -> np.ndarray:
        out = np.zeros_like(x)
        for i in range(x.size):
            e = np.zeros_like(x)
            e[i] = h
            out[i] = (fun(x + e) - fun(x - e)) / (2 * h)
        return out

    rng = np.random.default_rng(16)
    a = rng.uniform(-0.4, 0.4, 5)
    b = rng.uniform(-0.4, 0.4, 5)
    w = rng.uniform(1.0, 4.0, 5)

    def traj(t: float):
        return a + b * np.sin(w * t), b * w * np.cos(w * t), -b * w**2 * np.sin(w * t)

    for t in (0.1, 0.7, 1.3):
        th, dth, ddth = traj(t)
        dt = 1e-5

        def momentum(tt: float) -> np.ndarray:
            x, dx, _ = traj(tt)
            # L is quadratic in dq: central differences are exact up to rounding.
            return grad(lambda v: lagrangian(x, v), dx, 1e-3)

        dpdt = (momentum(t + dt) - momentum(t - dt)) / (2 * dt)
        dLdq = grad(lambda x, dth=dth: lagrangian(x, dth), th, 1e-6)
        tau_independent = dpdt - dLdq
        tau_model = arr(model.inverse_dynamics(th, dth, ddth))
        np.testing.assert_allclose(tau_model, tau_independent, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", ["five_link", "rabbit"])
def test_forward_dynamics_against_pinocchio(name: str, models) -> None:
    """Pinocchio's articulated-body algorithm on the same chain (optional)."""
    pytest.importorskip("pinocchio")
    from gaitopt.model.pinocchio_chain import PinocchioChain

    model = models[name]
    chain = PinocchioChain(model.robot)
    rng = np.random.default_rng(17)
    for q, dq in random_states(model, 5, seed=17):
        u = rng.uniform(-20, 20, model.nu)
        np.testing.assert_allclose(
            chain.forward_dynamics(q, dq, u), arr(model.forward_dynamics(q, dq, u)), atol=1e-9
        )


def test_external_forces_and_point_jacobians(model) -> None:
    rng = np.random.default_rng(18)
    h = 1e-6
    for q, dq in random_states(model, 3, seed=18):
        u = rng.uniform(-5, 5, model.nu)
        tau = rng.uniform(-5, 5, model.nq)
        np.testing.assert_allclose(
            arr(model.forward_dynamics_ext(q, dq, u, 0 * tau)),
            arr(model.forward_dynamics(q, dq, u)),
            atol=1e-12,
        )
        ddq = arr(model.forward_dynamics_ext(q, dq, u, tau))
        np.testing.assert_allclose(
            arr(model.inverse_dynamics(q, dq, ddq)), model.B @ u + tau, atol=1e-9
        )
        J = model.point_jacobians(q=q)
        for name in ("hip", "swing_foot"):
            Jn = arr(J[name]).reshape(2, model.nq)
            for i in range(model.nq):
                e = np.zeros(model.nq)
                e[i] = h
                fd = (model.point(name, q + e) - model.point(name, q - e)) / (2 * h)
                np.testing.assert_allclose(Jn[:, i], fd, atol=1e-8)
    # The mirrored parameters describe the relabelled robot: for the
    # symmetric presets the permutation is an involution that swaps the legs.
    perm = model.param_mirror
    np.testing.assert_array_equal(perm[perm], np.arange(perm.size))
    np.testing.assert_allclose(model.p_nominal[perm], model.p_nominal)
