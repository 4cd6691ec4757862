"""Point forces (PushForce) in the contact domains of seven_link's heel-toe cycle.

In a domain the point pinned at the origin is the domain's anchor (a heel, a toe), so
a push at a point ``P`` does the work ``F . dr_P`` with ``r_P`` the point's world
position (the anchor fixed), and the ground carries the whole robot's ``m a_com - m g``
less the push. Each check derives its numbers here: the work from the domain's point
positions, the centre of mass's acceleration and the angular momentum from the
recorded states by finite differences (not from the loop's push code).

All the runs share one compiled loop (pushes at the hip and the torso's top; their
forces are numbers).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest
from test_contact_domains import Kinematics, cw, ground, masses, momentum
from test_hybrid_simulate import FLAT, _lean

from gaitopt.hybrid import HybridGait
from gaitopt.sim.disturbances import JointTorque, PushForce, unsupported_on_domains
from gaitopt.sim.simulation import simulate

CONTACTS = {"flat": ("st_heel", "st_toe"), "toe": ("st_toe",), "heel": ("st_heel",)}
H = 1e-3


def _pushed(model, start: str, hip=(0.0, 0.0), top=(0.0, 0.0)):
    """A passive run from rest in the domain ``start`` (the swing thigh moving), pushed
    at the hip and at the torso's top for the whole run; the samples inside the first
    domain visit."""
    q0 = {"flat": FLAT, "toe": _lean(model, 0.2, "st_toe"), "heel": _lean(model, -0.2, "st_heel")}
    dq0 = np.zeros(model.nq)
    dq0[4] = 0.5
    res = simulate(
        model,
        x0=np.r_[q0[start], dq0],
        t_final=0.08,
        h=H,
        hybrid=HybridGait.heel_toe(model, friction=10.0),
        start_domain=start,
        disturbances=[
            PushForce("hip", hip, start=0.0, duration=1.0),
            PushForce("torso_end", top, start=0.0, duration=1.0),
        ],
    )
    d = res.domains
    assert d.name[0] == start, res.message
    end = d.t[1] if d.n > 1 else np.inf
    inside = np.flatnonzero(res.t < end)
    assert inside.size >= 40, res.message
    return res, inside


PUSHES = [((40.0, -25.0), (0.0, 0.0)), ((0.0, 0.0), (-30.0, 20.0))]


@pytest.mark.parametrize("start", ["flat", "toe", "heel"])
@pytest.mark.parametrize("push", PUSHES, ids=["hip", "torso_end"])
def test_a_push_does_the_work_of_its_force_along_its_points_path(seven, start, push) -> None:
    """Zero torque: the domain's energy changes by the push's work, ``dE/dt = F . v_P``,
    with ``v_P`` the point's world velocity by finite differences of its position."""
    hip, top = push
    res, k = _pushed(seven, start, hip, top)
    F = {"hip": np.array(hip), "torso_end": np.array(top)}

    def work_about(contacts: tuple[str, ...]) -> np.ndarray:
        """The work of the constant forces, F . (r_P(t) - r_P(0)), with the points'
        positions relative to ``contacts[0]`` (fixed in the world when it is the anchor)."""
        points = seven.domain(contacts).functions["points"]
        pos = [points(q=q) for q in res.q[:, k].T]
        r = {n: np.array([np.asarray(p[n]).ravel() for p in pos]) for n in F}
        return sum((r[n] - r[n][0]) @ F[n] for n in F)

    E = res.energy[k]
    work = work_about(CONTACTS[start])
    assert np.abs(E - E[0] - work).max() < 1e-8 * np.abs(E).max()
    # The power balance at each inner sample, central differences of E and r_P.
    dE = (E[2:] - E[:-2]) / (2 * H)
    power = (work[2:] - work[:-2]) / (2 * H)
    assert np.abs(dE - power).max() < 1e-3 * np.abs(power).max()
    # The push really works (orders of magnitude above the residual), and the balance
    # tells the anchor from feet[0] in the domains that roll the foot (the point
    # foot's Jacobian would be wrong there).
    assert np.abs(work).max() > 0.05
    if start != "flat":
        wrong = work_about((seven.robot.feet[0].name,))
        assert np.abs(E - E[0] - wrong).max() > 1e3 * np.abs(E - E[0] - work).max()


def _diff(x: np.ndarray) -> np.ndarray:
    """d/dt at the inner samples, fourth-order central differences (axis 0)."""
    return (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * H)


@pytest.mark.parametrize("start", ["flat", "toe", "heel"])
def test_contacts_and_push_balance_the_whole_robot(seven, start) -> None:
    """Newton: the recorded contact forces + the pushes + m g = m a_com; Euler about the
    anchor (at rest): dH/dt = the moments of gravity, the contact forces and the pushes."""
    hip, top = np.array([40.0, -25.0]), np.array([-30.0, 20.0])
    res, k = _pushed(seven, start, tuple(hip), tuple(top))
    robot = seven.robot
    kin = Kinematics(seven.domain(CONTACTS[start]), seven.nq)
    t_g, n_g = ground(seven)
    g = np.array([0.0, -robot.g])
    m_total = sum(m for _, m, _, _ in masses(robot))
    states = [kin(res.q[:, j], res.dq[:, j]) for j in k]
    cf = res.signals["contact_force"][:, k]
    watched = res.domains.contacts
    F_c = [
        [cf[2 * i, j] * t_g + cf[2 * i + 1, j] * n_g for i in range(len(watched))]
        for j in range(len(k))
    ]
    v_com = np.array([v["com"] for _, v, _ in states])
    a_com = _diff(v_com)
    newton = np.array([sum(f) for f in F_c])[2:-2] + hip + top + m_total * g - m_total * a_com
    assert np.abs(newton).max() < 1e-3 * m_total * robot.g
    # Without the pushes' share the balance is off by their sum.
    off = np.linalg.norm(newton - hip - top, axis=1)
    assert off.min() > 0.9 * np.linalg.norm(hip + top)

    H = [momentum(robot, p, v, res.dq[:, j]) for (p, v, _), j in zip(states, k, strict=True)]
    dH = _diff(np.array(H))
    moment = []
    for j in range(2, len(k) - 2):
        p = states[j][0]
        mo = sum(m * cw(p[n], g) for n, m, _, _ in masses(robot))
        mo += sum(cw(p[c], F_c[j][i]) for i, c in enumerate(watched))
        mo += cw(p["hip"], hip) + cw(p["torso_end"], top)
        moment.append(mo)
    scale = m_total * robot.g * robot.leg_length
    assert np.abs(dH - np.array(moment)).max() < 1e-5 * scale


class _Gust:
    """A disturbance of the Disturbance protocol only: a generalised force about the
    point foot, with no point_forces."""

    def check(self, model: Any) -> None:
        pass

    def size(self, model: Any) -> int:
        return 0

    def pack(self, model: Any) -> list[float]:
        return []

    def generalized_force(self, model: Any, q, t, p_plant, data) -> tuple[Any, Any]:
        return ca.SX.zeros(model.nq), ca.SX.zeros(model.nu)

    def breakpoints(self) -> tuple[float, ...]:
        return ()

    def structure(self) -> str:
        return "Gust:"


def test_a_disturbance_without_point_forces_is_refused_on_domains_naming_why(seven) -> None:
    assert unsupported_on_domains(PushForce()) == unsupported_on_domains(JointTorque()) == ""
    why = unsupported_on_domains(_Gust())
    assert why.startswith("_Gust is not supported with a hybrid gait of several domains")
    assert "point_forces" in why
    x0 = np.r_[FLAT, np.zeros(seven.nq)]
    gait = HybridGait.heel_toe(seven)
    with pytest.raises(ValueError, match=r"^disturbances: _Gust is not supported .*point_forces"):
        simulate(seven, x0=x0, t_final=0.01, hybrid=gait, disturbances=[_Gust()])


class _Stray(_Gust):
    """Names its force at a point the model does not have."""

    def point_forces(self, model: Any, t, data) -> tuple[tuple[str, Any], ...]:
        return (("head", ca.SX.zeros(2)),)


def test_point_forces_at_an_unknown_point_are_refused_naming_the_point(seven) -> None:
    x0 = np.r_[FLAT, np.zeros(seven.nq)]
    assert unsupported_on_domains(_Stray()) == ""
    with pytest.raises(ValueError, match=r"^disturbances: _Stray\.point_forces must give .*'head'"):
        simulate(
            seven, x0=x0, t_final=0.01, hybrid=HybridGait.heel_toe(seven), disturbances=[_Stray()]
        )
