"""The pinned single-support chain of a robot as a Pinocchio model (optional).

Used to cross-check gaitopt's dynamics against an independent rigid-body
library and as the baseline of ``benchmarks/bench_dynamics.py``. Needs the
optional ``pin`` package (``pip install pin``, or the ``bench`` extra).

The tree is re-rooted at the stance foot: a revolute joint about ``z`` pins
the stance foot's link to the ground, and the links on the path up to the
description's root are traversed backwards. Every body frame sits at its
Pinocchio joint, with the identity orientation when all of gaitopt's angles
are zero, so Pinocchio's configuration is a constant linear map of gaitopt's:
``psi = T theta`` (Pinocchio's angles are relative and counter-clockwise,
gaitopt's absolute and clockwise).
"""

from __future__ import annotations

import itertools

import numpy as np

from .robot import RobotSpec

__all__ = ["PinocchioChain"]


class PinocchioChain:
    """Pinocchio model of ``robot`` with the stance foot pinned.

    Parameters
    ----------
    robot : RobotSpec
        The robot description.
    """

    def __init__(self, robot: RobotSpec) -> None:
        # Lazy: Pinocchio is optional (the bench extra), used by benchmarks and tests only.
        import pinocchio as pin

        if any(lk.com_normal for lk in robot.links) or any(f.normal for f in robot.feet):
            raise ValueError(
                "PinocchioChain: points off a link's line (com_normal, feet[].normal) are "
                "not supported"
            )
        self.robot = robot
        by_name = robot.link_map
        names = [lk.name for lk in robot.links]
        idx = {n: i for i, n in enumerate(names)}
        nq = len(names)

        def along(link: str) -> float:
            return by_name[link].length

        foot = robot.feet[0]
        foot_s = along(foot.link) if foot.distance is None else foot.distance
        # Pinocchio parent of each link and where its joint sits on the link
        # itself (distance from the link's proximal joint).
        pin_parent: dict[str, str | None] = {}
        joint_at: dict[str, float] = {}
        path = []
        name: str | None = foot.link
        while name is not None:
            path.append(name)
            name = by_name[name].parent
        pin_parent[path[0]] = None
        joint_at[path[0]] = foot_s
        for below, above in itertools.pairwise(path):
            pin_parent[above] = below
            lk = by_name[below]
            joint_at[above] = along(above) if lk.offset is None else lk.offset
        for lk in robot.links:
            if lk.name not in pin_parent:
                pin_parent[lk.name] = lk.parent
                joint_at[lk.name] = 0.0

        def attach_on(parent: str, child: str) -> float:
            """Distance along ``parent`` of the joint that carries ``child``."""
            ck = by_name[child]
            if ck.parent == parent:  # ordinary parent-child joint
                return along(parent) if ck.offset is None else ck.offset
            # Reversed path: ``child`` is the description parent of ``parent``.
            return 0.0

        def local(link: str, s: float) -> np.ndarray:
            sign = 1.0 if by_name[link].direction == "up" else -1.0
            return np.array([0.0, sign * (s - joint_at[link]), 0.0])

        model = pin.Model()
        model.gravity.linear = np.array([0.0, -robot.g, 0.0])
        jid: dict[str, int] = {}
        order: list[str] = []
        pending = [n for n in names]
        while pending:
            for n in list(pending):
                par = pin_parent[n]
                if par is None or par in jid:
                    if par is None:
                        placement = pin.SE3(np.eye(3), np.zeros(3))
                        parent_id = 0
                    else:
                        placement = pin.SE3(np.eye(3), local(par, attach_on(par, n)))
                        parent_id = jid[par]
                    jid[n] = model.addJoint(parent_id, pin.JointModelRZ(), placement, f"j_{n}")
                    lk = by_name[n]
                    inertia = pin.Inertia(
                        lk.mass, local(n, lk.com), np.diag([0.0, 0.0, lk.inertia])
                    )
                    for pm in robot.point_masses:
                        if pm.link == n:
                            inertia += pin.Inertia(pm.mass, local(n, pm.distance), np.zeros((3, 3)))
                    model.appendBodyToJoint(jid[n], inertia, pin.SE3.Identity())
                    order.append(n)
                    pending.remove(n)
        self.model = model
        self.data = model.createData()
        # psi = T theta, with pin's joint k (1-based id) for link order[k-1].
        T = np.zeros((nq, nq))
        for n in names:
            k = jid[n] - 1
            T[k, idx[n]] = -1.0
            par = pin_parent[n]
            if par is not None:
                T[k, idx[par]] = 1.0
        self.T = T
        self.T_inv = np.linalg.inv(T)
        B = np.zeros((nq, 0))
        act = [lk for lk in robot.links if lk.parent is not None and lk.actuated]
        B = np.zeros((nq, len(act)))
        for j, lk in enumerate(act):
            B[idx[lk.name], j] = 1.0
            assert lk.parent is not None  # actuated links are joints
            B[idx[lk.parent], j] = -1.0
        self.B = B
        self._pin = pin

    def to_pinocchio(self, q: np.ndarray, dq: np.ndarray, u: np.ndarray):
        """Pinocchio's ``(q, v, tau)`` for gaitopt's ``(q, dq, u)``."""
        return self.T @ q, self.T @ dq, self.T_inv.T @ (self.B @ u)

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Joint accelerations in gaitopt's coordinates, by Pinocchio's ABA."""
        qp, vp, tp = self.to_pinocchio(
            np.asarray(q, float), np.asarray(dq, float), np.asarray(u, float)
        )
        ddpsi = self._pin.aba(self.model, self.data, qp, vp, tp)
        return self.T_inv @ ddpsi
