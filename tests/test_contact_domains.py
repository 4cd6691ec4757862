"""Physics of the contact domains (gaitopt.model.contact): constrained dynamics, contact
wrench, energy, plastic impact and release, and the point-foot special case.

Each check is a law of mechanics or an independent derivation (the centre of mass's
acceleration and the angular momentum are derived here from the domain's point
positions and the robot's masses, not from the model's reaction code).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from helpers import arr, random_states
from scipy.integrate import solve_ivp

import gaitopt
from gaitopt import problems
from gaitopt._util.validate import WrongType
from gaitopt.model.contact import ContactDomain, constraint_rows, relabel_contacts
from gaitopt.model.robot import Contact, Link, RobotSpec

ANKLE_HEIGHT = 0.06825
HEEL, TOE = -0.05, 0.216

FLAT = ("st_heel", "st_toe")
TOE_DOMAIN = ("st_toe",)
HEEL_DOMAIN = ("st_heel",)
DOUBLE = ("st_toe", "sw_heel")


def seven_link_robot(slope: float = 0.03, extra: tuple[Contact, ...] = ()) -> RobotSpec:
    """A seven-link biped with feet (the numbers of examples/robots/seven_link.urdf):
    a foot link hangs from each ankle (length = ankle height), the heel and toe on its
    sole; feet[0] / feet[1] are the sole points under the ankles."""

    def leg(side: str) -> list[Link]:
        return [
            Link(
                f"{side}_foot",
                length=ANKLE_HEIGHT,
                mass=1.015,
                com=0.034,
                inertia=0.00625,
                parent=f"{side}_shin",
                joint=f"{side}_ankle",
                com_normal=0.075,
            ),
            Link(
                f"{side}_shin",
                length=0.4305,
                mass=3.255,
                com=0.1864,
                inertia=0.055,
                parent=f"{side}_thigh",
                joint=f"{side}_knee",
            ),
            Link(
                f"{side}_thigh",
                length=0.42875,
                mass=7.0,
                com=0.1856,
                inertia=0.1343,
                parent="torso",
                offset=0.0,
                joint=f"{side}_hip",
            ),
        ]

    torso = Link("torso", length=0.504, mass=47.46, com=0.3155, inertia=2.966, direction="up")
    links = (*leg("st"), torso, *reversed(leg("sw")))
    feet = (Contact("st_sole", "st_foot"), Contact("sw_sole", "sw_foot"))
    contacts = tuple(
        Contact(f"{side}_{kind}", f"{side}_foot", distance=ANKLE_HEIGHT, normal=normal)
        for side in ("st", "sw")
        for kind, normal in (("heel", HEEL), ("toe", TOE))
    )
    return RobotSpec(
        name="seven_link_feet",
        links=links,
        feet=feet,
        contacts=contacts + extra,
        slope=slope,
        source="tests: examples/robots/seven_link.urdf's numbers",
    )


@pytest.fixture(scope="module")
def seven() -> gaitopt.BipedModel:
    return gaitopt.build_model(seven_link_robot())


@pytest.fixture(scope="module")
def five() -> gaitopt.BipedModel:
    return gaitopt.build_model(problems.get("five_link", slope=0.04))


# --------------------------------------------------------------------- helpers
def cw(r: np.ndarray, v: np.ndarray) -> float:
    """Clockwise-positive planar cross product (the model's angular sense)."""
    return float(r[1] * v[0] - r[0] * v[1])


def ground(model: gaitopt.BipedModel) -> tuple[np.ndarray, np.ndarray]:
    s = model.robot.slope
    return np.array([np.cos(s), -np.sin(s)]), np.array([np.sin(s), np.cos(s)])


def masses(robot: RobotSpec) -> list[tuple[str, float, float, int | None]]:
    """Every mass of the robot: ``(point, mass, inertia, link index)`` (the links' centres
    of mass, then the point masses, whose link index is None)."""
    out: list[tuple[str, float, float, int | None]] = [
        (f"{lk.name}_com", lk.mass, lk.inertia, i) for i, lk in enumerate(robot.links)
    ]
    return out + [(pm.name, pm.mass, 0.0, None) for pm in robot.point_masses]


def momentum(robot: RobotSpec, p: dict, v: dict, dq: np.ndarray) -> float:
    """The angular momentum about the origin (clockwise-positive) of the masses at the
    positions ``p`` and velocities ``v`` (by point name), the links turning at ``dq``."""
    return sum(
        m * cw(p[name], v[name]) + (inertia * dq[i] if i is not None else 0.0)
        for name, m, inertia, i in masses(robot)
    )


class Kinematics:
    """Positions, Jacobians and accelerations of a domain's named points, derived here by
    differentiating its ``points`` function (independent of the domain's own rows)."""

    def __init__(self, domain: ContactDomain, nq: int) -> None:
        q = ca.SX.sym("q", nq)
        dq = ca.SX.sym("dq", nq)
        ddq = ca.SX.sym("ddq", nq)
        pts = domain.functions.points(q=q)
        names = list(pts)
        pos = [pts[n] for n in names]
        vel = [ca.jtimes(r, q, dq) for r in pos]
        acc = [ca.jtimes(v, ca.vertcat(q, dq), ca.vertcat(dq, ddq)) for v in vel]
        self.names = names
        self._f = ca.Function("kin", [q, dq, ddq], [ca.horzcat(*x) for x in (pos, vel, acc)])

    def __call__(self, q, dq, ddq=None) -> tuple[dict, dict, dict]:
        ddq = np.zeros_like(q) if ddq is None else ddq
        out = [arr(x).reshape(2, -1) for x in self._f(q, dq, ddq)]
        return tuple({n: x[:, i] for i, n in enumerate(self.names)} for x in out)  # type: ignore[return-value]


def consistent_state(
    model: gaitopt.BipedModel,
    contacts: tuple[str, ...],
    seed: int,
    on_ground: tuple[str, ...] = (),
    q_span: float = 0.35,
    dq_span: float = 1.5,
) -> tuple[np.ndarray, np.ndarray]:
    """A random state with every contact of ``contacts`` (and ``on_ground``) on the
    ground line through the anchor and ``contacts`` at rest (Newton projection)."""
    D = model.domain(contacts)
    names = list(model.robot.contact_points)
    idx = [names.index(c) for c in (*contacts[1:], *on_ground)]
    rng = np.random.default_rng(seed)
    q = rng.uniform(-q_span, q_span, model.nq)
    qs = ca.SX.sym("q", model.nq)
    h = D.functions.heights(qs, ca.SX.zeros(model.nq))[0][idx]
    hf = ca.Function("h", [qs], [h, ca.jacobian(h, qs)])
    for _ in range(50 if idx else 0):
        val, J = (np.asarray(x).reshape(len(idx), -1) for x in hf(q))
        if np.abs(val).max() < 1e-14:
            break
        q = q - np.linalg.pinv(J) @ val.ravel()
    assert np.abs(np.asarray(hf(q)[0])).max(initial=0.0) < 1e-13
    dq = rng.uniform(-dq_span, dq_span, model.nq)
    J = arr(D.functions.J_c(q)).reshape(D.n_rows, model.nq)
    if D.n_rows:
        dq = dq - np.linalg.pinv(J) @ (J @ dq)
    return q, dq


def dynamics(D: ContactDomain, q, dq, u) -> tuple[np.ndarray, np.ndarray]:
    ddq, force = D.functions.dynamics(q, dq, u)
    return arr(ddq), arr(force)


# ----------------------------------------------------------- point-foot domain
def test_point_foot_domain_is_the_model_bit_for_bit(model) -> None:
    D = model.domain((model.robot.feet[0].name,))
    assert D.rows == () and D.n_rows == 0
    t, n = ground(model)
    for q, dq in random_states(model, 6, seed=11):
        u = np.random.default_rng(1).uniform(-20, 20, model.nu)
        tau = np.random.default_rng(2).uniform(-5, 5, model.nq)
        ddq, force = dynamics(D, q, dq, u)
        assert np.array_equal(ddq, arr(model.forward_dynamics(q, dq, u)))
        ddq_ext = arr(D.functions.dynamics_ext(q, dq, u, tau)[0])
        assert np.array_equal(ddq_ext, arr(model.forward_dynamics_ext(q, dq, u, tau)))
        for name in ("M", "G"):
            assert np.array_equal(arr(D.functions[name](q)), arr(model.functions[name](q)))
        assert np.array_equal(arr(D.functions.C(q, dq)), arr(model.C(q, dq)))
        for a, b in zip(D.functions.energy(q, dq), model.energy(q, dq), strict=True):
            assert np.array_equal(arr(a), arr(b))
        grf = model.grf(q=q, dq=dq, u=u)
        np.testing.assert_allclose(
            force, [float(grf["tangential"]), float(grf["normal"])], rtol=1e-12, atol=1e-9
        )
        np.testing.assert_allclose(force, [t @ arr(grf["force"]), n @ arr(grf["force"])])


def test_point_foot_impact_then_relabel_is_the_model_impact(model) -> None:
    f0, f1 = (f.name for f in model.robot.feet)
    impact = model.impact_map((f0,), (f1,))
    assert impact.released == (f0,) and impact.impulse_names == (f"{f1}.t", f"{f1}.n")
    t, n = ground(model)
    for q, dq in random_states(model, 6, seed=12):
        out = impact(q=q, dq=dq)
        q_plus, dq_plus = (arr(x) for x in model.relabel(out["q_plus"], out["dq_plus"]))
        ref = model.impact(q=q, dq=dq)
        np.testing.assert_allclose(q_plus, arr(ref["q_plus"]), rtol=0, atol=1e-12)
        scale = max(1.0, np.abs(arr(ref["dq_plus"])).max())
        np.testing.assert_allclose(dq_plus, arr(ref["dq_plus"]), rtol=0, atol=1e-12 * scale)
        F = arr(ref["impulse"])
        np.testing.assert_allclose(arr(out["impulse"]), [t @ F, n @ F], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(float(out["v_released"]), n @ arr(ref["v_liftoff"]), atol=1e-10)
        swing = arr(model.points(q=q)["swing_foot"])
        np.testing.assert_allclose(arr(out["anchor_shift"]), swing, atol=1e-15)


# --------------------------------------------------------- constraint algebra
def test_rows_follow_the_grouping_rule(seven) -> None:
    robot = seven.robot
    assert constraint_rows(robot, FLAT) == (("st_toe", "n"),)
    assert constraint_rows(robot, DOUBLE) == (("sw_heel", "t"), ("sw_heel", "n"))
    assert constraint_rows(robot, ("st_heel", "sw_toe", "st_toe", "sw_heel")) == (
        ("st_toe", "n"),
        ("sw_toe", "t"),
        ("sw_toe", "n"),
        ("sw_heel", "n"),
    )
    D = seven.domain(("st_heel", "st_toe", "sw_heel", "sw_toe"))
    assert D.n_rows == 4 and D.cop_links == ("st_foot", "sw_foot")
    assert D.force_names == tuple(f"{c}.{k}" for c in D.contacts for k in "tn")
    assert relabel_contacts(robot, DOUBLE) == ("sw_toe", "st_heel")
    J = arr(D.functions.J_c(np.linspace(-0.4, 0.3, seven.nq))).reshape(4, seven.nq)
    assert np.linalg.matrix_rank(J) == 4


DOMAINS = [("seven", FLAT), ("seven", TOE_DOMAIN), ("seven", HEEL_DOMAIN), ("seven", DOUBLE)]
DOMAINS += [("seven", ("st_heel", "st_toe", "sw_heel")), ("five", ("stance_foot",))]


@pytest.fixture(params=DOMAINS, ids=lambda x: f"{x[0]}:{'+'.join(x[1])}")
def case(request, seven, five) -> tuple[gaitopt.BipedModel, ContactDomain]:
    name, contacts = request.param
    model = seven if name == "seven" else five
    return model, model.domain(contacts)


def test_contacts_do_not_accelerate(case) -> None:
    model, D = case
    kin = Kinematics(D, model.nq)
    t, n = ground(model)
    rng = np.random.default_rng(3)
    for seed in range(4):
        q, dq = consistent_state(model, D.contacts, seed)
        u = rng.uniform(-30, 30, model.nu)
        ddq, _ = dynamics(D, q, dq, u)
        J = arr(D.functions.J_c(q)).reshape(D.n_rows, model.nq)
        resid = J @ ddq + arr(D.functions.dJc_dq(q, dq))
        assert np.abs(resid).max(initial=0.0) < 1e-9 * max(1.0, np.abs(ddq).max())
        # Independently: every contact of the set has no acceleration along its rows
        # relative to the anchor, which stays at the origin.
        pos, _, acc = kin(q, dq, ddq)
        assert np.abs(pos[D.anchor]).max() == 0.0
        for c, kind in D.rows:
            a = (t if kind == "t" else n) @ acc[c]
            assert abs(a) < 1e-9 * max(1.0, np.abs(ddq).max()), (c, kind, a)
        # The dynamics really move: the free contacts accelerate.
        free = [c for c in model.robot.contact_points if c not in D.contacts]
        assert max(np.abs(acc[c]).max() for c in free) > 1e-2


def test_residual_and_wrench_agree_with_the_dynamics(case) -> None:
    """The implicit form (residual, wrench) vanishes / reproduces the explicit one, with
    the rows' forces read from the wrench by name; and it is not zero elsewhere."""
    model, D = case
    rng = np.random.default_rng(6)
    for seed in range(3):
        q, dq = consistent_state(model, D.contacts, seed)
        u = rng.uniform(-30, 30, model.nu)
        ddq, force = dynamics(D, q, dq, u)
        lam = np.array([force[D.force_names.index(r)] for r in D.row_names])
        dyn, acc = (np.atleast_1d(arr(x)) for x in D.functions.residual(q, dq, ddq, u, lam))
        scale = max(1.0, np.abs(force).max())
        assert np.abs(dyn).max() < 1e-9 * scale
        assert np.abs(acc).max(initial=0.0) < 1e-9 * max(1.0, np.abs(ddq).max())
        np.testing.assert_allclose(
            arr(D.functions.wrench(q, dq, ddq, lam)), force, rtol=1e-12, atol=1e-9
        )
        bumped = np.atleast_1d(arr(D.functions.residual(q, dq, ddq + 0.1, u, lam)[0]))
        assert np.abs(bumped).max() > 1e-3


def test_contact_wrench_is_the_whole_robot_newton_euler(case) -> None:
    model, D = case
    robot = model.robot
    kin = Kinematics(D, model.nq)
    t, n = ground(model)
    g = np.array([0.0, -robot.g])
    m_total = sum(m for _, m, _, _ in masses(robot))
    rng = np.random.default_rng(4)
    h = 1e-5
    for seed in range(4):
        q, dq = consistent_state(model, D.contacts, seed)
        u = rng.uniform(-30, 30, model.nu)
        ddq, force = dynamics(D, q, dq, u)
        pos, _, acc = kin(q, dq, ddq)
        F = [force[2 * i] * t + force[2 * i + 1] * n for i in range(len(D.contacts))]
        # Newton: the contact forces accelerate the centre of mass against gravity.
        np.testing.assert_allclose(sum(F), m_total * (acc["com"] - g), rtol=1e-9, atol=1e-8)

        # Euler about the anchor (at rest): dH/dt = moments of gravity and contact forces.
        def H(qq: np.ndarray, vv: np.ndarray) -> float:
            p, v, _ = kin(qq, vv)
            return momentum(robot, p, v, vv)

        dH = (H(q + h * dq, dq + h * ddq) - H(q - h * dq, dq - h * ddq)) / (2 * h)
        moment = sum(m * cw(pos[name], g) for name, m, _, _ in masses(robot))
        moment += sum(cw(pos[c], F[i]) for i, c in enumerate(D.contacts))
        scale = max(1.0, abs(moment), m_total * robot.g * robot.leg_length)
        assert abs(dH - moment) < 1e-6 * scale, (dH, moment)


def test_same_contacts_other_anchor_same_physics(seven) -> None:
    """A flat foot held by (heel, toe), (toe, heel) or (sole, toe), and double support
    anchored at either foot: the same constraint, so the same motion and forces."""
    rng = np.random.default_rng(5)
    for sets in (
        [FLAT, ("st_toe", "st_heel"), ("st_sole", "st_toe")],
        [DOUBLE, ("sw_heel", "st_toe")],
    ):
        domains = [seven.domain(s) for s in sets]
        for seed in range(3):
            q, dq = consistent_state(seven, sets[0], seed)
            u = rng.uniform(-30, 30, seven.nu)
            ddq0, f0 = dynamics(domains[0], q, dq, u)
            for D in domains[1:]:
                ddq, f = dynamics(D, q, dq, u)
                np.testing.assert_allclose(ddq, ddq0, rtol=1e-9, atol=1e-9)
                by_name = dict(zip(D.force_names, f, strict=True))
                ref = dict(zip(domains[0].force_names, f0, strict=True))
                # Sum per link (the split between contacts of one link is a convention).
                for link in {seven.robot.contact_points[c].link for c in D.contacts}:
                    for k in "tn":
                        a = sum(
                            v
                            for key, v in by_name.items()
                            if key.endswith(k) and seven.robot.contact_points[key[:-2]].link == link
                        )
                        b = sum(
                            v
                            for key, v in ref.items()
                            if key.endswith(k) and seven.robot.contact_points[key[:-2]].link == link
                        )
                        assert abs(a - b) < 1e-8 * max(1.0, abs(b)), (link, k, a, b)


def test_energy_conserved_per_domain_without_torque(case) -> None:
    model, D = case
    u0 = np.zeros(model.nu)
    nq = model.nq
    fd = D.functions.dynamics

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[nq:], arr(fd(x[:nq], x[nq:], u0)[0])])

    q0, dq0 = consistent_state(model, D.contacts, seed=7, q_span=0.2, dq_span=1.0)
    phi0 = arr(D.functions.constraints(q0))
    sol = solve_ivp(rhs, (0.0, 0.3), np.r_[q0, dq0], method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    parts = np.array([arr(D.functions.energy(x[:nq], x[nq:])) for x in sol.y.T])
    T, V, E = parts.T
    scale = np.max(np.abs(T) + np.abs(V))
    assert np.ptp(E) <= 1e-6 * scale, np.ptp(E) / scale
    assert np.ptp(T) > 1e-3 * scale  # kinetic and potential energy really exchanged
    # The constraints hold: contacts of the set stay on the ground (n rows at 0) and in
    # place (t rows constant), with no stabilisation.
    for x in sol.y.T[:: max(1, sol.y.shape[1] // 20)]:
        phi = arr(D.functions.constraints(x[:nq]))
        np.testing.assert_allclose(phi, phi0, rtol=0, atol=1e-9)
        J = arr(D.functions.J_c(x[:nq])).reshape(D.n_rows, nq)
        assert np.abs(J @ x[nq:]).max(initial=0.0) < 1e-8


def test_Mdot_minus_2C_skew_for_anchored_models(seven) -> None:
    for contacts in (TOE_DOMAIN, HEEL_DOMAIN, ("sw_toe",)):
        D = seven.domain(contacts)
        h = 1e-6
        for q, dq in random_states(seven, 4, seed=8):
            Mf = D.functions.M
            Mdot = (arr(Mf(q + h * dq)) - arr(Mf(q - h * dq))).reshape(seven.nq, -1) / (2 * h)
            C = arr(D.functions.C(q, dq)).reshape(seven.nq, -1)
            N = Mdot - 2 * C
            np.testing.assert_allclose(N + N.T, 0.0, atol=1e-8 * np.abs(Mdot).max())
            M = arr(Mf(q)).reshape(seven.nq, -1)
            assert np.linalg.eigvalsh(M).min() > 0
            # The pinned point matters: not the model's (sole-pinned) inertia matrix.
            assert np.abs(M - arr(seven.M(q)).reshape(seven.nq, -1)).max() > 1e-3


# ------------------------------------------------------------------- resets
IMPACTS = [
    (TOE_DOMAIN, ("sw_heel",)),  # heel strike
    (HEEL_DOMAIN, FLAT),  # foot flat
    (FLAT, ("sw_heel", "sw_toe")),  # sole strike, the old foot released
    (TOE_DOMAIN, DOUBLE),  # heel strike into double support
]


@pytest.mark.parametrize("S_minus,S_plus", IMPACTS, ids=lambda s: "+".join(s))
def test_plastic_impact(seven, S_minus, S_plus) -> None:
    model = seven
    t, n = ground(model)
    impact = model.impact_map(S_minus, S_plus)
    Dm, Dp = model.domain(S_minus), model.domain(S_plus)
    kin_m, kin_p = Kinematics(Dm, model.nq), Kinematics(Dp, model.nq)
    new = [c for c in S_plus if c not in S_minus]
    m_total = model.total_mass
    for seed in range(4):
        q, dq = consistent_state(model, S_minus, seed, on_ground=tuple(new))
        pos, vel, _ = kin_m(q, dq)
        # Generic pre-impact states, then ones whose new contacts move straight down.
        for straight in (False, True):
            if straight:
                rows = arr(Dm.functions.J_c(q)).reshape(Dm.n_rows, model.nq)
                # (A toe landing about a pinned heel moves along the normal already.)
                extra = [t @ kin_jac(kin_m, q, c) for c in new]
                A = np.vstack([rows, *[e for e in extra if np.abs(e).max() > 1e-9]])
                dq = dq - np.linalg.pinv(A) @ (A @ dq)
                pos, vel, _ = kin_m(q, dq)
            if max(n @ vel[c] for c in new) > 0:
                dq = -dq
                pos, vel, _ = kin_m(q, dq)
            out = impact(q=q, dq=dq)
            q_plus, dq_plus = arr(out["q_plus"]), arr(out["dq_plus"])
            assert np.array_equal(q_plus, q)
            impulse = arr(out["impulse"])
            # The new domain's contacts are at rest, its anchor too (pinned in D+'s frame,
            # so checked through momentum below).
            Jp = arr(Dp.functions.J_c(q)).reshape(Dp.n_rows, model.nq)
            assert np.abs(Jp @ dq_plus).max(initial=0.0) < 1e-12 * max(1, np.abs(dq).max())
            _, vel_p, _ = kin_p(q, dq_plus)
            for c in S_plus:
                assert np.abs(vel_p[c]).max() < 1e-11, (c, vel_p[c])
            # Linear momentum: the impulses change it (the anchor at rest after, by D+).
            P = [impulse[2 * i] * t + impulse[2 * i + 1] * n for i in range(len(S_plus))]
            np.testing.assert_allclose(
                m_total * (vel_p["com"] - vel["com"]), sum(P), rtol=1e-9, atol=1e-9
            )
            # Angular momentum about S_plus's anchor: the impulses there have no moment;
            # the others' do.
            origin = pos[S_plus[0]]

            def H(p_: dict, v_: dict, rate: np.ndarray, at: np.ndarray) -> float:
                out_ = 0.0
                for i, lk in enumerate(model.robot.links):
                    key = f"{lk.name}_com"
                    out_ += lk.mass * cw(p_[key] - at, v_[key]) + lk.inertia * rate[i]
                return out_

            pos_p, _, _ = kin_p(q, dq_plus)
            dH = H(pos_p, vel_p, dq_plus, 0 * origin) - H(pos, vel, dq, origin)
            moment = sum(cw(pos[c] - origin, P[i]) for i, c in enumerate(S_plus))
            assert abs(dH - moment) < 1e-9 * max(1.0, abs(moment)), (dH, moment)
            # Kinetic energy is lost, never gained.
            T_minus = float(Dm.functions.energy(q, dq)[0])
            T_plus = float(Dp.functions.energy(q, dq_plus)[0])
            assert T_plus <= T_minus * (1 + 1e-12)
            assert T_minus - T_plus > 1e-4 * T_minus
            # A touchdown straight down: the ground pushes the new contacts up.
            if straight and len(new) == 1:
                assert impulse[2 * S_plus.index(new[0]) + 1] > 0
            # The released contacts' normal velocities, from D+'s frame.
            v_rel = arr(out["v_released"])
            assert impact.released == tuple(c for c in S_minus if c not in S_plus)
            np.testing.assert_allclose(
                v_rel, [n @ vel_p[c] for c in impact.released], rtol=1e-9, atol=1e-10
            )
            np.testing.assert_allclose(arr(out["anchor_shift"]), pos[S_plus[0]], atol=1e-15)


def kin_jac(kin: Kinematics, q: np.ndarray, name: str) -> np.ndarray:
    """The ``2 x nq`` Jacobian of a point, column by column from its velocities."""
    cols = [kin(q, np.eye(len(q))[i])[1][name] for i in range(len(q))]
    return np.array(cols).T


def test_release_changes_no_velocity(seven) -> None:
    for S_minus, S_plus in ((FLAT, TOE_DOMAIN), (DOUBLE, ("sw_heel",)), (FLAT, HEEL_DOMAIN)):
        release = seven.release_map(S_minus, S_plus)
        Dm, Dp = seven.domain(S_minus), seven.domain(S_plus)
        kin_m, kin_p = Kinematics(Dm, seven.nq), Kinematics(Dp, seven.nq)
        for seed in range(3):
            q, dq = consistent_state(seven, S_minus, seed)
            out = release(q=q, dq=dq)
            assert np.array_equal(arr(out["q_plus"]), q)
            assert np.array_equal(arr(out["dq_plus"]), dq)
            pos, vel, _ = kin_m(q, dq)
            shift = arr(out["anchor_shift"])
            np.testing.assert_allclose(shift, pos[S_plus[0]], atol=1e-15)
            # Every point moves with the same world velocity in both frames.
            pos_p, vel_p, _ = kin_p(q, dq)
            for name in vel:
                np.testing.assert_allclose(vel_p[name], vel[name], atol=1e-12)
                np.testing.assert_allclose(pos_p[name] + shift, pos[name], atol=1e-13)
            # The same energy: kinetic equal, potential measured from the new anchor.
            Tm, Vm, _ = (float(x) for x in Dm.functions.energy(q, dq))
            Tp, Vp, _ = (float(x) for x in Dp.functions.energy(q, dq))
            assert abs(Tp - Tm) < 1e-12 * max(1.0, Tm)
            assert abs(Vp - (Vm - seven.total_mass * seven.robot.g * shift[1])) < 1e-10
    with pytest.raises(ValueError, match=r"S_plus: a release keeps a subset.*\['sw_heel'\]"):
        seven.release_map(TOE_DOMAIN, ("st_toe", "sw_heel"))


def test_cop_and_support(seven) -> None:
    D = seven.domain(("st_heel", "st_toe", "sw_heel"))
    assert D.cop_links == ("st_foot",)
    q, dq = consistent_state(seven, D.contacts, seed=9)
    u = np.zeros(seven.nu)
    _, force = dynamics(D, q, dq, u)
    cop, lower, upper = (np.atleast_1d(arr(x)) for x in D.functions.cop(q, force))
    # The foot lies flat: heel and toe 0.266 m apart along the ground.
    np.testing.assert_allclose([float(lower[0]), float(upper[0])], [0.0, TOE - HEEL], atol=1e-12)
    f_heel, f_toe = force[1], force[3]
    assert force[2] == 0.0  # the toe's tangential force is the heel's by convention
    np.testing.assert_allclose(float(cop[0]), (TOE - HEEL) * f_toe / (f_heel + f_toe), rtol=1e-12)
    # The normal forces' moment about the CoP vanishes.
    assert abs(f_heel * (0.0 - cop[0]) + f_toe * (TOE - HEEL - cop[0])) < 1e-9 * abs(f_toe)


def test_heights(seven) -> None:
    D = seven.domain(TOE_DOMAIN)
    q, dq = consistent_state(seven, TOE_DOMAIN, seed=10)
    h, rate = (arr(x) for x in D.functions.heights(q, dq))
    names = list(seven.robot.contact_points)
    assert D.height_names == tuple(names)
    kin = Kinematics(D, seven.nq)
    pos, vel, _ = kin(q, dq)
    _, n = ground(seven)
    np.testing.assert_allclose(h, [n @ pos[c] for c in names], atol=1e-15)
    np.testing.assert_allclose(rate, [n @ vel[c] for c in names], atol=1e-13)
    assert h[names.index("st_toe")] == 0.0


# --------------------------------------------------------------- the objects
def test_domains_cached_immutable_and_parametric(seven) -> None:
    D = seven.domain(DOUBLE)
    assert seven.domain(list(DOUBLE)) is D
    assert seven.impact_map(TOE_DOMAIN, DOUBLE) is seven.impact_map(list(TOE_DOMAIN), DOUBLE)
    with pytest.raises(AttributeError):
        D.anchor = "st_heel"  # type: ignore[misc]
    assert D.anchor == "st_toe" and D.row_names == ("sw_heel.t", "sw_heel.n")
    q, dq = consistent_state(seven, DOUBLE, seed=2)
    u = np.linspace(-5, 5, seven.nu)
    p = seven.p_nominal
    for a, b in zip(
        D.parametric.dynamics(q, dq, u, p), D.functions.dynamics(q, dq, u), strict=True
    ):
        np.testing.assert_allclose(arr(a), arr(b), rtol=1e-12, atol=1e-12)
    # A parameter changes the physics: more gravity, more normal force.
    heavier = seven.param_vector(g=2 * seven.robot.g)
    f_nom = arr(D.functions.dynamics(q, 0 * dq, 0 * u)[1])
    f_heavy = arr(D.parametric.dynamics(q, 0 * dq, 0 * u, heavier)[1])
    np.testing.assert_allclose(f_heavy, 2 * f_nom, rtol=1e-9, atol=1e-9)


def test_bad_contact_sets(seven) -> None:
    known = r"known contacts: \['st_sole', 'sw_sole', 'st_heel', 'st_toe', 'sw_heel', 'sw_toe'\]"
    with pytest.raises(ValueError, match=r"^contacts: unknown contact 'st_ball'; " + known):
        seven.domain(("st_heel", "st_ball"))
    with pytest.raises(ValueError, match=r"^contacts: contact 'st_toe' appears twice"):
        seven.domain(("st_toe", "st_toe"))
    with pytest.raises(ValueError, match=r"^contacts: need at least one contact"):
        seven.domain(())
    with pytest.raises(WrongType, match=r"^contacts: expected a tuple of contact names"):
        seven.domain("st_toe")  # type: ignore[arg-type]
    with pytest.raises(WrongType, match=r"^contacts: contact names must be strings, got int"):
        seven.domain(("st_toe", 3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^S_minus: unknown contact 'heel'"):
        seven.impact_map(("heel",), TOE_DOMAIN)
    with pytest.raises(ValueError, match=r"^S_plus: need at least one contact"):
        seven.impact_map(TOE_DOMAIN, ())
    # Two names for one point of a link: the robot itself is refused, so no domain
    # can hold one point twice.
    extra = (
        Contact("st_mid", "st_foot", distance=ANKLE_HEIGHT),
        Contact("sw_mid", "sw_foot", distance=ANKLE_HEIGHT),
    )
    with pytest.raises(
        ValueError, match=r"^contacts\['st_mid'\]: at the same place as the foot 'st_sole'"
    ):
        seven_link_robot(extra=extra)


def test_compiled_equals_sx(seven, five) -> None:
    q, dq = consistent_state(seven, DOUBLE, seed=3)
    u = np.linspace(-5, 5, seven.nu)
    for model, contacts in ((seven, DOUBLE), (five, ("stance_foot",))):
        D = model.domain(contacts)
        qq, vv, uu = q[: model.nq], dq[: model.nq], u[: model.nu]
        compiled = D.compiled()
        assert D.compiled() is compiled
        assert list(compiled) == list(D.functions)
        for a, b in zip(
            compiled.dynamics(qq, vv, uu), D.functions.dynamics(qq, vv, uu), strict=True
        ):
            np.testing.assert_allclose(arr(a), arr(b), rtol=1e-12, atol=1e-12)
        for name in ("J_c", "dJc_dq", "heights", "energy"):
            f, g = compiled[name], D.functions[name]
            args = [qq, vv][: f.n_in()]
            for a, b in zip(f.call(args), g.call(args), strict=True):
                np.testing.assert_allclose(arr(a), arr(b), rtol=1e-12, atol=1e-12)
    for reset in (seven.impact_map(TOE_DOMAIN, DOUBLE), seven.release_map(DOUBLE, ("sw_heel",))):
        f = reset.compiled()
        for a, b in zip(f.call([q, dq]), reset.function.call([q, dq]), strict=True):
            np.testing.assert_allclose(arr(a), arr(b), rtol=1e-12, atol=1e-12)
