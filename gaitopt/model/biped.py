"""The symbolic Lagrangian model of a planar biped, derived once with CasADi SX.

:func:`build_model` turns a :class:`~gaitopt.robot.RobotSpec` into a
:class:`BipedModel`: the single source of physics for the optimiser, the
simulator, the controllers and the plots.

Conventions (the one place they are written down)
-------------------------------------------------
World frame
    ``x`` horizontal, positive in the walking direction; ``y`` vertical,
    positive up; gravity is ``(0, -g)``. The stance foot is at the origin.
Ground
    The line through the stance foot at angle ``slope`` below the horizontal
    in the walking direction (``slope > 0`` is downhill): its unit tangent is
    ``t = (cos slope, -sin slope)`` and its upward unit normal
    ``n = (sin slope, cos slope)``. A point's *height above the ground* is
    ``n . p`` and its *distance along the ground* is ``t . p``.
Generalised coordinates
    ``q[i]`` is the **absolute angle** of link ``i`` (in the order of
    ``robot.links``) from the vertical, in radians, **positive when the link's
    upper end is ahead (+x) of its lower end** (clockwise in a picture with
    the robot walking to the right). All angles zero is the robot standing
    upright. ``dq`` are their rates (rad/s).
Labelling
    The leg of ``robot.feet[0]`` is the stance leg (its foot pinned at the
    origin in single support); the other leg swings. At impact the legs swap
    roles: the relabelling permutes the angles of mirrored links,
    ``q_plus = R q_minus``.
Inputs
    ``u[j]`` is the torque of actuated joint ``j`` (in link order), N m,
    acting on the child link and, in reaction, on its parent: positive ``u``
    drives the relative angle ``theta_child - theta_parent`` up. The
    generalised force is ``B u`` with ``B[child, j] = 1`` and
    ``B[parent, j] = -1``.
Equations of motion
    ``M(q) ddq + C(q, dq) dq + G(q) = B u``; ``C`` from the Christoffel
    symbols of ``M`` (so ``dM/dt - 2C`` is skew-symmetric), ``G = dV/dq``.
Angular momentum
    Reported in the same clockwise-positive sense as the angles:
    ``H = sum m ((y - y0) vx - (x - x0) vy) + sum I dtheta``.
Impact
    Rigid and plastic, from the floating-base (extended) model with
    coordinates ``q_e = (q, x_st, y_st)`` (the stance foot's position):
    ``[M_e, -E^T; E, 0] [dq_e+; F] = [M_e dq_e-; 0]`` with ``E`` the
    Jacobian of the swing foot's position; ``F`` is the impulse of the
    ground on the impacting foot (N s, world frame). Angles are continuous
    through the impact; then the legs are relabelled.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .._util.validate import WrongType
from . import codegen
from .robot import RobotSpec

if TYPE_CHECKING:
    from .contact import ContactDomain, ResetMap

__all__ = ["MODEL_FORMAT", "BipedModel", "build_model", "model_hash"]

logger = logging.getLogger(__name__)

#: Version of the model's conventions and derivation; part of the model hash.
MODEL_FORMAT = 1


def model_hash(robot: RobotSpec) -> str:
    """The hash a model of ``robot`` has (its description and the derivation's version)."""
    digest = json.dumps(
        {"format": MODEL_FORMAT, "robot": robot.to_dict()}, sort_keys=True, allow_nan=False
    )
    return hashlib.sha256(digest.encode()).hexdigest()[:20]


# --------------------------------------------------------------------- params
def _parameter_table(robot: RobotSpec) -> tuple[list[str], np.ndarray]:
    names: list[str] = []
    values: list[float] = []
    normals = _has_com_normals(robot)
    for link in robot.links:
        for attr in _link_params(normals):
            names.append(f"{link.name}.{attr}")
            values.append(getattr(link, attr) or 0.0)
    for pm in robot.point_masses:
        names.append(f"{pm.name}.mass")
        values.append(pm.mass)
        names.append(f"{pm.name}.distance")
        values.append(pm.distance)
    names += ["g", "slope"]
    values += [robot.g, robot.slope]
    return names, np.asarray(values, dtype=float)


def _has_com_normals(robot: RobotSpec) -> bool:
    """Whether any link's centre of mass is off its line (then every link has the parameter)."""
    return any(link.com_normal is not None for link in robot.links)


def _link_params(normals: bool) -> tuple[str, ...]:
    """The physical parameters of each link, in the order of the parameter vector."""
    base = ("length", "mass", "com", "inertia")
    return (*base, "com_normal") if normals else base


def _topological(robot: RobotSpec) -> list[str]:
    by_name = robot.link_map
    order: list[str] = []
    placed: set[str] = set()
    while len(order) < len(by_name):
        for link in robot.links:
            if link.name in placed:
                continue
            if link.parent is None or link.parent in placed:
                order.append(link.name)
                placed.add(link.name)
    return order


def _skew_cw(r: ca.SX, v: ca.SX) -> ca.SX:
    """Clockwise-positive planar cross product ``r x v``."""
    return r[1] * v[0] - r[0] * v[1]


class _Derivation:
    """Symbolic expressions of one robot for a given parameter vector."""

    def __init__(
        self, robot: RobotSpec, pnames: list[str], p: ca.SX, anchor: str | None = None
    ) -> None:
        # ``anchor``: the contact point (a name in robot.contact_points) at the origin;
        # None or feet[0] is today's model, its expressions unchanged.
        self.robot = robot
        P = {n: p[i] for i, n in enumerate(pnames)}
        self.P = P
        links = robot.links
        nq = len(links)
        self.nq = nq
        idx = {link.name: i for i, link in enumerate(links)}
        self.idx = idx
        q = ca.SX.sym("q", nq)
        dq = ca.SX.sym("dq", nq)
        ddq = ca.SX.sym("ddq", nq)
        self.q, self.dq, self.ddq = q, dq, ddq
        by_name = robot.link_map

        # Unit vectors from each link's proximal joint towards its distal end.
        sin_q = [ca.sin(q[i]) for i in range(nq)]
        cos_q = [ca.cos(q[i]) for i in range(nq)]
        # ... and their normals, forward (+x) at zero angle whichever the direction.
        d = {}
        nrm = {}
        for link in links:
            i = idx[link.name]
            s = 1.0 if link.direction == "up" else -1.0
            d[link.name] = s * ca.vertcat(sin_q[i], cos_q[i])
            nrm[link.name] = ca.vertcat(cos_q[i], -sin_q[i])
        prox: dict[str, ca.SX] = {}
        for name in _topological(robot):
            link = by_name[name]
            if link.parent is None:
                prox[name] = ca.SX.zeros(2)
            else:
                off = P[f"{link.parent}.length"] if link.offset is None else link.offset
                prox[name] = prox[link.parent] + off * d[link.parent]

        def along(link_name: str, s: Any, normal: Any = 0.0) -> ca.SX:
            r = prox[link_name] + s * d[link_name]
            if isinstance(normal, ca.SX) or normal != 0.0:
                r = r + normal * nrm[link_name]
            return r

        feet = []
        for foot in robot.feet:
            s = P[f"{foot.link}.length"] if foot.distance is None else foot.distance
            feet.append(along(foot.link, s, foot.normal or 0.0))
        origin = feet[0]
        contact_at = {}
        for point in (*robot.feet, *robot.contacts):
            s_c = P[f"{point.link}.length"] if point.distance is None else point.distance
            contact_at[point.name] = along(point.link, s_c, point.normal or 0.0)
        if anchor is not None and anchor != robot.feet[0].name:
            origin = contact_at[anchor]
        self.anchor = robot.feet[0].name if anchor is None else anchor

        def world(r: ca.SX) -> ca.SX:  # relative to the stance foot
            return r - origin

        pts: dict[str, ca.SX] = {}
        pts["stance_foot"] = world(feet[0])
        pts["swing_foot"] = world(feet[1])
        pts["hip"] = world(prox[robot.legs[0][-1]])
        for foot, r in zip(robot.feet, feet, strict=False):
            pts.setdefault(foot.name, world(r))
        for extra in robot.contacts:
            pts[extra.name] = world(contact_at[extra.name])
        for link in links:
            normal = P.get(f"{link.name}.com_normal", 0.0)
            pts.setdefault(
                f"{link.name}_com", world(along(link.name, P[f"{link.name}.com"], normal))
            )
            pts.setdefault(f"{link.name}_end", world(along(link.name, P[f"{link.name}.length"])))
        for link in links:
            if link.parent is not None:
                pts.setdefault(str(link.joint), world(prox[link.name]))
        for pm in robot.point_masses:
            pts.setdefault(pm.name, world(along(pm.link, P[f"{pm.name}.distance"])))
        #: Every contact point relative to the origin, in robot.contact_points order.
        self.contacts = {name: world(r) for name, r in contact_at.items()}

        # Mass elements: (mass, position, inertia, angle index or None).
        elements: list[tuple[Any, Any, Any, int | None]] = []
        for link in links:
            elements.append(
                (
                    P[f"{link.name}.mass"],
                    pts[f"{link.name}_com"],
                    P[f"{link.name}.inertia"],
                    idx[link.name],
                )
            )
        for pm in robot.point_masses:
            elements.append((P[f"{pm.name}.mass"], pts[pm.name], 0.0, None))
        self.elements = elements
        total_mass = sum(m for m, _, _, _ in elements)
        com = sum((m * r for m, r, _, _ in elements), ca.SX.zeros(2)) / total_mass
        pts["com"] = com
        self.points = pts
        self.total_mass = total_mass

        # Inertia matrix from the Jacobians of the mass elements.
        M = ca.SX.zeros(nq, nq)
        for m, r, inertia, col in elements:
            J = ca.jacobian(r, q)
            M += m * (J.T @ J)
            if col is not None:
                M[col, col] += inertia
        self.M = M
        V = P["g"] * sum((m * r[1] for m, r, _, _ in elements), 0.0)
        self.V = V
        self.T = 0.5 * ca.dot(dq, M @ dq)
        self.G = ca.gradient(V, q)

        # Christoffel symbols: C[k, j] = sum_i Gamma_kji dq_i.
        dM = [ca.jacobian(M[:, :].reshape((nq * nq, 1)), q[i]).reshape((nq, nq)) for i in range(nq)]
        C = ca.SX.zeros(nq, nq)
        for k in range(nq):
            for j in range(nq):
                c = 0
                for i in range(nq):
                    c += 0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * dq[i]
                C[k, j] = c
        self.C = C

        # Actuation.
        act = [link for link in links if link.parent is not None and link.actuated]
        B = np.zeros((nq, len(act)))
        for j, link in enumerate(act):
            B[idx[link.name], j] = 1.0
            assert link.parent is not None  # actuated links are joints
            B[idx[link.parent], j] = -1.0
        self.B = B
        self.actuated = act
        self.u = ca.SX.sym("u", len(act))
        joints = [link for link in links if link.parent is not None]
        self.joint_angles = ca.vertcat(*[q[idx[lk.name]] - q[idx[str(lk.parent)]] for lk in joints])
        self.joints = joints

        # Ground frame.
        slope = P["slope"]
        self.n_ground = ca.vertcat(ca.sin(slope), ca.cos(slope))
        self.t_ground = ca.vertcat(ca.cos(slope), -ca.sin(slope))

        # Relabelling permutation: (R q)[i] = q[mirror(i)].
        mirror = robot.mirror
        R = np.zeros((nq, nq))
        for link in links:
            R[idx[link.name], idx[mirror[link.name]]] = 1.0
        self.R = R

    # --------------------------------------------------------------- helpers
    def velocity(self, r: ca.SX) -> ca.SX:
        return ca.jtimes(r, self.q, self.dq)

    def spd_solve(self, A: ca.SX, b: ca.SX) -> ca.SX:
        D, LT, perm = ca.ldl(A, False)
        return ca.ldl_solve(b, D, LT, perm)

    def forward_dynamics(self, u: ca.SX) -> ca.SX:
        rhs = self.B @ u - self.C @ self.dq - self.G
        return self.spd_solve(self.M, rhs)

    def angular_momentum(self, about: ca.SX) -> ca.SX:
        H = 0
        for m, r, inertia, i in self.elements:
            H += m * _skew_cw(r - about, self.velocity(r))
            if i is not None:
                H += inertia * self.dq[i]
        return H

    def extended(self) -> tuple[ca.SX, ca.SX]:
        """Extended inertia matrix M_e and the swing foot's Jacobian E."""
        nq = self.nq
        pe = ca.SX.sym("p_st", 2)
        qe = ca.vertcat(self.q, pe)
        Me = ca.SX.zeros(nq + 2, nq + 2)
        for m, r, inertia, i in self.elements:
            J = ca.jacobian(r + pe, qe)
            Me += m * (J.T @ J)
            if i is not None:
                Me[i, i] += inertia
        E = ca.jacobian(self.points["swing_foot"] + pe, qe)
        # Neither depends on the base position: drop it from the expressions.
        Me = ca.substitute(Me, pe, ca.DM.zeros(2))
        E = ca.substitute(E, pe, ca.DM.zeros(2))
        return Me, E


def _cse(exprs: list[ca.SX]) -> list[ca.SX]:
    return list(ca.cse(exprs))


class FunctionSet(Mapping[str, ca.Function]):
    """A read-only mapping of model functions, also reachable as attributes."""

    def __init__(self, functions: Mapping[str, ca.Function]) -> None:
        object.__setattr__(self, "_f", MappingProxyType(dict(functions)))

    def __getitem__(self, key: str) -> ca.Function:
        return self._f[key]

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self._f)

    def __len__(self) -> int:
        return len(self._f)

    def __getattr__(self, key: str) -> ca.Function:
        try:
            return self._f[key]
        except KeyError:
            raise AttributeError(key) from None

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError("model functions are read-only")

    def __repr__(self) -> str:
        return f"FunctionSet({list(self._f)})"


class BipedModel:
    """The symbolic model of a planar biped (immutable).

    Build it with :func:`build_model`. The sign conventions are those of
    :mod:`gaitopt.model` (absolute, clockwise-positive link angles from the
    vertical; stance foot at the origin; ``x`` forward, ``y`` up).

    Every model function is a :class:`casadi.Function` with named inputs and
    outputs, callable with numpy arrays (positional) or keywords (returning
    a dict by output name):

    ``M(q)``, ``C(q, dq)``, ``G(q)``
        Inertia matrix, Coriolis matrix (Christoffel symbols), gravity vector.
    ``forward_dynamics(q, dq, u) -> ddq``, ``inverse_dynamics(q, dq, ddq) -> tau``
        Single support with the stance foot pinned; ``tau`` is the generalised
        force ``M ddq + C dq + G`` (equal to ``B u`` when feasible).
    ``forward_dynamics_ext(q, dq, u, tau) -> ddq``
        The same with an extra generalised force ``tau`` (disturbances).
    ``points(q)``, ``point_velocities(q, dq)``, ``point_jacobians(q)``
        Named world positions, velocities and Jacobians (``2 x nq``):
        ``stance_foot``, ``swing_foot``, ``hip``, ``com``, each foot by name,
        ``<link>_com``, ``<link>_end``, each joint by name, each point mass
        by name.
    ``link_angles(q)``, ``joint_angles(q)``, ``actuated_angles(q)``
        Absolute link angles; relative joint angles (child minus parent) of
        every joint and of the actuated joints (``B^T q``).
    ``com(q) -> (position, velocity)``, ``energy(q, dq) -> (kinetic, potential, total)``
        Centre of mass of the whole robot; kinetic, potential and total energy.
    ``swing_foot(q, dq) -> (height, height_rate, distance, distance_rate)``
        Height above and distance along the sloped ground of the swing foot.
    ``angular_momentum(q, dq, about) -> H``
        About a world point, clockwise-positive.
    ``M_e(q)``, ``E(q)``
        Extended (floating-base) inertia matrix and swing-foot Jacobian for
        ``q_e = (q, x_st, y_st)``.
    ``impact(q, dq) -> (q_plus, dq_plus, impulse, v_liftoff)``
        Rigid plastic impact with leg relabelling; ``v_liftoff`` is the
        velocity of the old stance foot just after the impact.
    ``relabel(q, dq) -> (q, dq)``
        The leg relabelling alone.
    ``grf(q, dq, u) -> (force, normal, tangential)``
        Ground reaction force on the stance foot in single support (world
        frame), and its components normal and tangential to the ground.
    ``contact_force(q, dq, ddq) -> (force, normal, tangential)``
        The same for given accelerations (Newton's law for the centre of
        mass), as used by implicit-dynamics transcriptions.

    ``model.parametric`` holds the same functions with the robot's physical
    parameters as a last input ``p`` (names ``model.param_names``, nominal
    values ``model.p_nominal``), for parameter faults and sweeps without
    recompiling; ``p[model.param_mirror]`` is the parameter vector with the
    legs' roles swapped (the physical robot after an impact).
    """

    _FUNCTION_NAMES = (
        "M",
        "C",
        "G",
        "forward_dynamics",
        "forward_dynamics_ext",
        "inverse_dynamics",
        "points",
        "point_velocities",
        "point_jacobians",
        "link_angles",
        "joint_angles",
        "actuated_angles",
        "com",
        "energy",
        "swing_foot",
        "angular_momentum",
        "M_e",
        "E",
        "impact",
        "relabel",
        "grf",
        "contact_force",
    )

    #: The robot description.
    robot: RobotSpec
    #: Names of the physical parameters, the entries of the last input ``p`` of
    #: :attr:`parametric` (``"<link>.length"``, ``"<link>.mass"``, ..., ``"g"``, ``"slope"``).
    param_names: tuple[str, ...]
    #: The robot's parameter values in the order of :attr:`param_names` (read-only).
    p_nominal: np.ndarray
    #: Index permutation: ``p[param_mirror]`` is ``p`` with the legs' roles swapped.
    param_mirror: np.ndarray
    #: Numbers of coordinates, inputs and states (``nx = 2 nq``).
    nq: int
    nu: int
    nx: int
    #: Link names in the order of ``q``.
    coordinate_names: tuple[str, ...]
    #: Actuated joint names in the order of ``u``.
    input_names: tuple[str, ...]
    #: Every joint's name, in the order of :attr:`joint_angles`' output.
    joint_names: tuple[str, ...]
    #: The names of :attr:`points`' outputs.
    point_names: tuple[str, ...]
    #: The actuation matrix (``nq x nu``, read-only): the generalised force is ``B u``.
    B: np.ndarray
    #: The relabelling permutation (``nq x nq``, read-only): ``q_plus = R q_minus``.
    R: np.ndarray
    #: Total mass, kg, and the stance leg's straight length, m.
    total_mass: float
    leg_length: float
    #: Link names of the stance and swing legs, each from foot to hip.
    legs: tuple[tuple[str, ...], tuple[str, ...]]
    #: The model functions by name (CasADi SX functions of the nominal robot).
    functions: FunctionSet
    #: The same functions with the physical parameters ``p`` as a last input.
    parametric: FunctionSet
    #: Whether the legs are mirror images of each other.
    symmetric: bool
    #: The model's hash (:func:`model_hash`): its robot and the derivation's version.
    hash: str
    _compiled: FunctionSet | None
    _contact_cache: dict[tuple[Any, ...], Any]

    def __init__(self, robot: RobotSpec) -> None:
        if not isinstance(robot, RobotSpec):
            raise WrongType(
                "robot: expected a RobotSpec (problems.get(name) or load_robot(path)), got "
                f"{type(robot).__name__}"
            )
        pnames, p0 = _parameter_table(robot)
        p = ca.SX.sym("p", len(pnames))
        parametric, d = self._functions(robot, pnames, p)
        if set(parametric) != set(self._FUNCTION_NAMES):  # pragma: no cover - a derivation bug
            raise AssertionError(f"model functions {sorted(parametric)} are not the declared ones")
        nominal = {}
        for name, f in parametric.items():
            sx_in = f.sx_in()[:-1]
            outs = f.call([*sx_in, ca.DM(p0)])
            nominal[name] = ca.Function(
                name, sx_in, outs, f.name_in()[:-1], f.name_out(), {"cse": True}
            )
        s = object.__setattr__
        s(self, "robot", robot)
        s(self, "param_names", tuple(pnames))
        s(self, "p_nominal", p0.copy())
        self.p_nominal.setflags(write=False)
        s(self, "nq", d.nq)
        s(self, "nu", d.u.numel())
        s(self, "nx", 2 * d.nq)
        s(self, "coordinate_names", tuple(link.name for link in robot.links))
        s(self, "input_names", tuple(link.joint for link in d.actuated))
        s(self, "joint_names", tuple(link.joint for link in d.joints))
        s(self, "point_names", tuple(d.points))
        B = d.B.copy()
        B.setflags(write=False)
        s(self, "B", B)
        R = d.R.copy()
        R.setflags(write=False)
        s(self, "R", R)
        s(self, "total_mass", float(robot.total_mass))
        s(self, "leg_length", float(robot.leg_length))
        s(self, "legs", robot.legs)
        s(self, "functions", FunctionSet(nominal))
        s(self, "parametric", FunctionSet(parametric))
        s(self, "symmetric", _is_symmetric(robot))
        mirror_idx = _param_mirror(robot, pnames)
        mirror_idx.setflags(write=False)
        s(self, "param_mirror", mirror_idx)
        s(self, "_compiled", None)
        s(self, "_contact_cache", {})
        s(self, "hash", model_hash(robot))
        self._check_positive_definite()
        if not self.symmetric:
            logger.warning(
                "gaitopt: robot %r has legs that are not mirror images; the impact map's "
                "relabelling then hands the next step to the mirrored robot",
                robot.name,
            )

    # ------------------------------------------------------------ derivation
    @staticmethod
    def _functions(
        robot: RobotSpec, pnames: list[str], p: ca.SX
    ) -> tuple[dict[str, ca.Function], _Derivation]:
        d = _Derivation(robot, pnames, p)
        q, dq, ddq, u = d.q, d.dq, d.ddq, d.u
        nq = d.nq
        out: dict[str, ca.Function] = {}

        def fn(name: str, ins: list[tuple[str, ca.SX]], outs: list[tuple[str, ca.SX]]) -> None:
            exprs = _cse([e for _, e in outs])
            out[name] = ca.Function(
                name,
                [e for _, e in ins] + [p],
                exprs,
                [n for n, _ in ins] + ["p"],
                [n for n, _ in outs],
            )

        fn("M", [("q", q)], [("M", d.M)])
        fn("C", [("q", q), ("dq", dq)], [("C", d.C)])
        fn("G", [("q", q)], [("G", d.G)])
        ddq_fd = d.forward_dynamics(u)
        fn("forward_dynamics", [("q", q), ("dq", dq), ("u", u)], [("ddq", ddq_fd)])
        tau_ext = ca.SX.sym("tau", nq)
        fn(
            "forward_dynamics_ext",
            [("q", q), ("dq", dq), ("u", u), ("tau", tau_ext)],
            [("ddq", d.spd_solve(d.M, d.B @ u + tau_ext - d.C @ dq - d.G))],
        )
        J_points = [(k, ca.jacobian(r, q)) for k, r in d.points.items()]
        fn("point_jacobians", [("q", q)], J_points)
        tau = d.M @ ddq + d.C @ dq + d.G
        fn("inverse_dynamics", [("q", q), ("dq", dq), ("ddq", ddq)], [("tau", tau)])
        fn("points", [("q", q)], list(d.points.items()))
        fn(
            "point_velocities",
            [("q", q), ("dq", dq)],
            [(k, d.velocity(r)) for k, r in d.points.items()],
        )
        fn("link_angles", [("q", q)], [("angles", q)])
        fn("joint_angles", [("q", q)], [("angles", d.joint_angles)])
        fn("actuated_angles", [("q", q)], [("angles", ca.DM(d.B.T) @ q)])
        com = d.points["com"]
        fn("com", [("q", q), ("dq", dq)], [("position", com), ("velocity", d.velocity(com))])
        fn(
            "energy",
            [("q", q), ("dq", dq)],
            [("kinetic", d.T), ("potential", d.V), ("total", d.T + d.V)],
        )
        sw = d.points["swing_foot"]
        vsw = d.velocity(sw)
        fn(
            "swing_foot",
            [("q", q), ("dq", dq)],
            [
                ("height", ca.dot(d.n_ground, sw)),
                ("height_rate", ca.dot(d.n_ground, vsw)),
                ("distance", ca.dot(d.t_ground, sw)),
                ("distance_rate", ca.dot(d.t_ground, vsw)),
            ],
        )
        about = ca.SX.sym("about", 2)
        fn(
            "angular_momentum",
            [("q", q), ("dq", dq), ("about", about)],
            [("H", d.angular_momentum(about))],
        )
        Me, E = d.extended()
        fn("M_e", [("q", q)], [("M_e", Me)])
        fn("E", [("q", q)], [("E", E)])
        # Impact: dq_e+ = dq_e- + M_e^-1 E^T F with E dq_e+ = 0.
        dqe_minus = ca.vertcat(dq, ca.SX.zeros(2))
        X = d.spd_solve(Me, E.T)  # (nq+2) x 2
        S = E @ X
        F = -ca.solve(S, E @ dqe_minus)
        dqe_plus = dqe_minus + X @ F
        R = ca.DM(d.R)
        fn(
            "impact",
            [("q", q), ("dq", dq)],
            [
                ("q_plus", R @ q),
                ("dq_plus", R @ dqe_plus[:nq]),
                ("impulse", F),
                ("v_liftoff", dqe_plus[nq:]),
            ],
        )
        fn("relabel", [("q", q), ("dq", dq)], [("q_plus", R @ q), ("dq_plus", R @ dq)])

        def reaction(acc: ca.SX) -> list[tuple[str, ca.SX]]:
            a_com = ca.jacobian(com, q) @ acc + ca.jtimes(d.velocity(com), q, dq)
            force = d.total_mass * a_com + ca.vertcat(0, d.total_mass * d.P["g"])
            return [
                ("force", force),
                ("normal", ca.dot(d.n_ground, force)),
                ("tangential", ca.dot(d.t_ground, force)),
            ]

        fn("grf", [("q", q), ("dq", dq), ("u", u)], reaction(ddq_fd))
        fn("contact_force", [("q", q), ("dq", dq), ("ddq", ddq)], reaction(ddq))
        return out, d

    def _check_positive_definite(self) -> None:
        rng = np.random.default_rng(0)
        for q in (np.zeros(self.nq), rng.uniform(-1.0, 1.0, self.nq)):
            eig = np.linalg.eigvalsh(np.asarray(self.functions["M"](q)))
            if eig.min() <= 1e-12 * max(1.0, eig.max()):
                raise ValueError(
                    f"robot {self.robot.name!r}: the inertia matrix is singular (smallest "
                    f"eigenvalue {eig.min():.3g}); some link angle carries no inertia - give "
                    f"every leaf link mass away from its joint or a positive inertia"
                )

    # ------------------------------------------------------- model functions
    # Declared one by one (not through __getattr__) so that dir(), IDEs, type
    # checkers and autodoc see them; each returns ``self.functions[name]``.

    @property
    def M(self) -> ca.Function:
        """``M(q) -> M``: the inertia matrix (``nq x nq``, symmetric positive definite), kg m^2."""
        return self.functions["M"]

    @property
    def C(self) -> ca.Function:
        """``C(q, dq) -> C``: the Coriolis matrix from the Christoffel symbols of ``M``
        (``dM/dt - 2 C`` is skew-symmetric)."""
        return self.functions["C"]

    @property
    def G(self) -> ca.Function:
        """``G(q) -> G``: the gravity vector ``dV/dq``, N m."""
        return self.functions["G"]

    @property
    def forward_dynamics(self) -> ca.Function:
        """``forward_dynamics(q, dq, u) -> ddq``: accelerations in single support
        (stance foot pinned), rad/s^2."""
        return self.functions["forward_dynamics"]

    @property
    def forward_dynamics_ext(self) -> ca.Function:
        """``forward_dynamics_ext(q, dq, u, tau) -> ddq``: the same with an extra
        generalised force ``tau`` (disturbances), rad/s^2."""
        return self.functions["forward_dynamics_ext"]

    @property
    def inverse_dynamics(self) -> ca.Function:
        """``inverse_dynamics(q, dq, ddq) -> tau``: the generalised force
        ``M ddq + C dq + G`` (equal to ``B u`` when feasible), N m."""
        return self.functions["inverse_dynamics"]

    @property
    def points(self) -> ca.Function:
        """``points(q) -> {name: position}``: world positions of the named points
        (:attr:`point_names`), m."""
        return self.functions["points"]

    @property
    def point_velocities(self) -> ca.Function:
        """``point_velocities(q, dq) -> {name: velocity}``: world velocities of the
        named points, m/s."""
        return self.functions["point_velocities"]

    @property
    def point_jacobians(self) -> ca.Function:
        """``point_jacobians(q) -> {name: J}``: the named points' position Jacobians
        (``2 x nq``)."""
        return self.functions["point_jacobians"]

    @property
    def link_angles(self) -> ca.Function:
        """``link_angles(q) -> angles``: the absolute link angles (``q`` itself), rad."""
        return self.functions["link_angles"]

    @property
    def joint_angles(self) -> ca.Function:
        """``joint_angles(q) -> angles``: relative angles (child minus parent) of every
        joint (:attr:`joint_names`), rad."""
        return self.functions["joint_angles"]

    @property
    def actuated_angles(self) -> ca.Function:
        """``actuated_angles(q) -> angles``: relative angles of the actuated joints
        (``B^T q``, :attr:`input_names`), rad."""
        return self.functions["actuated_angles"]

    @property
    def com(self) -> ca.Function:
        """``com(q, dq) -> (position, velocity)``: the centre of mass, m and m/s."""
        return self.functions["com"]

    @property
    def energy(self) -> ca.Function:
        """``energy(q, dq) -> (kinetic, potential, total)``: the mechanical energy, J."""
        return self.functions["energy"]

    @property
    def swing_foot(self) -> ca.Function:
        """``swing_foot(q, dq) -> (height, height_rate, distance, distance_rate)``: the
        swing foot's height above and distance along the sloped ground, m and m/s."""
        return self.functions["swing_foot"]

    @property
    def angular_momentum(self) -> ca.Function:
        """``angular_momentum(q, dq, about) -> H``: angular momentum about a world
        point, clockwise-positive, kg m^2/s."""
        return self.functions["angular_momentum"]

    @property
    def M_e(self) -> ca.Function:
        """``M_e(q) -> M_e``: the extended (floating-base) inertia matrix for
        ``q_e = (q, x_st, y_st)``."""
        return self.functions["M_e"]

    @property
    def E(self) -> ca.Function:
        """``E(q) -> E``: the swing foot's position Jacobian in the extended coordinates
        (``2 x (nq + 2)``)."""
        return self.functions["E"]

    @property
    def impact(self) -> ca.Function:
        """``impact(q, dq) -> (q_plus, dq_plus, impulse, v_liftoff)``: the rigid plastic
        impact with the leg relabelling; ``impulse`` is the ground's on the impacting
        foot (N s), ``v_liftoff`` the old stance foot's velocity just after it."""
        return self.functions["impact"]

    @property
    def relabel(self) -> ca.Function:
        """``relabel(q, dq) -> (q_plus, dq_plus)``: the leg relabelling alone."""
        return self.functions["relabel"]

    @property
    def grf(self) -> ca.Function:
        """``grf(q, dq, u) -> (force, normal, tangential)``: the ground reaction force on
        the stance foot in single support (world frame) and its components normal and
        tangential to the ground, N."""
        return self.functions["grf"]

    @property
    def contact_force(self) -> ca.Function:
        """``contact_force(q, dq, ddq) -> (force, normal, tangential)``: the same for
        given accelerations (Newton's law for the centre of mass), N."""
        return self.functions["contact_force"]

    # ------------------------------------------------------------ accessors
    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("BipedModel is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("BipedModel is immutable")

    def __repr__(self) -> str:
        return (
            f"BipedModel({self.robot.name!r}, nq={self.nq}, nu={self.nu}, "
            f"mass={self.total_mass:.3f} kg, hash={self.hash})"
        )

    def compiled(self) -> FunctionSet:
        """The model functions as compiled C (cached; see :mod:`gaitopt.codegen`).

        Falls back to the CasADi virtual machine, with one warning, where no C
        compiler is found.
        """
        if self._compiled is None:
            names = list(self.functions)
            lib = codegen.compile_functions(
                [_renamed(self.functions[n], f"{self.robot.name}_{n}") for n in names],
                name=f"{self.robot.name}_model",
            )
            compiled = FunctionSet(dict(zip(names, lib, strict=True)))
            object.__setattr__(self, "_compiled", compiled)
            return compiled
        return self._compiled

    # ------------------------------------------------------- contact domains
    def domain(self, contacts: Sequence[str]) -> ContactDomain:
        """The constrained dynamics with the contact set ``contacts`` on the ground.

        Parameters
        ----------
        contacts : tuple of str
            Names from ``robot.contact_points``; the first is the anchor, the
            point pinned at the origin. ``(robot.feet[0].name,)`` is the
            single-support model of :attr:`forward_dynamics`.

        Returns
        -------
        ContactDomain
            Cached per model (see :mod:`gaitopt.model.contact`).
        """
        from .contact import domain

        return domain(self, contacts)

    def impact_map(self, S_minus: Sequence[str], S_plus: Sequence[str]) -> ResetMap:
        """The plastic impact from domain ``S_minus`` into domain ``S_plus``.

        The contacts of ``S_plus`` come to rest; angles are continuous; no
        relabelling (:attr:`relabel` and
        :func:`~gaitopt.model.contact.relabel_contacts` do that).

        Returns
        -------
        ResetMap
            ``(q, dq) -> (q_plus, dq_plus, impulse, v_released, anchor_shift)``,
            cached per model (see :mod:`gaitopt.model.contact`).
        """
        from .contact import reset_map

        return reset_map(self, "impact", S_minus, S_plus)

    def release_map(self, S_minus: Sequence[str], S_plus: Sequence[str]) -> ResetMap:
        """The release of contacts from domain ``S_minus`` into ``S_plus``, a subset.

        Returns
        -------
        ResetMap
            ``(q, dq) -> (q_plus, dq_plus, anchor_shift)``: the state unchanged
            and the new anchor's position relative to the old one.
        """
        from .contact import reset_map

        return reset_map(self, "release", S_minus, S_plus)

    def state(self, q: Any, dq: Any) -> np.ndarray:
        """Stack ``q`` and ``dq`` into a state vector ``x = (q, dq)``."""
        return np.concatenate([np.asarray(q, float).ravel(), np.asarray(dq, float).ravel()])

    def split(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """Split a state vector into ``(q, dq)``."""
        x = np.asarray(x, float).ravel()
        if x.size != self.nx:
            raise ValueError(f"x: expected {self.nx} values (q, dq), got {x.size}")
        return x[: self.nq], x[self.nq :]

    def point(self, name: str, q: Any) -> np.ndarray:
        """World position of one named point at configuration ``q``."""
        if name not in self.point_names:
            raise ValueError(
                f"name: unknown point {name!r}; known points: {list(self.point_names)}"
            )
        return np.asarray(self.functions["points"](q=q)[name]).ravel()

    def param_vector(self, **changes: float) -> np.ndarray:
        """Nominal parameter vector with some entries changed by name."""
        p = self.p_nominal.copy()
        for key, value in changes.items():
            name = key.replace("__", ".")
            if name not in self.param_names:
                raise ValueError(
                    f"{key}: unknown parameter; known parameters: {list(self.param_names)}"
                )
            p[self.param_names.index(name)] = float(value)
        return p

    # --------------------------------------------------------- phase variable
    #: The phase variables ``theta(q)`` of :meth:`phase_variable`.
    PHASES = ("hip_position", "stance_leg_angle")

    def phase_variable(self, kind: str = "hip_position") -> ca.Function:
        """The phase variable ``theta(q)`` of the virtual constraints, and its rate.

        ``"hip_position"`` is the hip's distance from the stance foot along
        the ground, ``t . p_hip`` (m); ``"stance_leg_angle"`` is the angle of
        the line from the stance foot to the hip from the ground normal,
        ``atan2(t . p_hip, n . p_hip)`` (rad, positive when the hip is
        ahead); ``t`` and ``n`` are the ground's tangent and normal at the
        slope in ``p``.

        Returns
        -------
        casadi.Function
            ``(q, dq, p) -> (theta, rate)`` with ``p`` the physical
            parameters (``model.p_nominal`` for the nominal robot) and
            ``rate = dtheta/dt``.
        """
        if kind not in self.PHASES:
            raise ValueError(f"phase: must be one of {', '.join(self.PHASES)}, got {kind!r}")
        q = ca.SX.sym("q", self.nq)
        dq = ca.SX.sym("dq", self.nq)
        p = ca.SX.sym("p", len(self.param_names))
        hip = self.parametric["points"](q=q, p=p)["hip"]
        slope = p[self.param_names.index("slope")]
        along = ca.cos(slope) * hip[0] - ca.sin(slope) * hip[1]
        if kind == "hip_position":
            theta = along
        else:
            normal = ca.sin(slope) * hip[0] + ca.cos(slope) * hip[1]
            theta = ca.atan2(along, normal)
        return ca.Function(
            "phase",
            [q, dq, p],
            [theta, ca.jtimes(theta, q, dq)],
            ["q", "dq", "p"],
            ["theta", "rate"],
        )


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """A copy of an SX function under another name (for unique C symbols)."""
    return ca.Function(name, f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out())


def _param_mirror(robot: RobotSpec, pnames: list[str]) -> np.ndarray:
    """Index permutation of the parameter vector under the leg relabelling.

    ``p[param_mirror]`` describes the robot with its legs' roles swapped: a
    link's parameters move to its mirror link; a point mass moves to the point
    mass at the mirrored position, if there is one, and stays otherwise.
    """
    idx = {n: i for i, n in enumerate(pnames)}
    mirror = robot.mirror
    perm = np.arange(len(pnames))
    for link in robot.links:
        for attr in _link_params(_has_com_normals(robot)):
            perm[idx[f"{link.name}.{attr}"]] = idx[f"{mirror[link.name]}.{attr}"]
    keys = {pm.name: robot._point_key(pm.link, pm.distance) for pm in robot.point_masses}
    for pm in robot.point_masses:
        target = robot._point_key(mirror[pm.link], pm.distance)
        twin = next((o.name for o in robot.point_masses if keys[o.name] == target), pm.name)
        for attr in ("mass", "distance"):
            perm[idx[f"{pm.name}.{attr}"]] = idx[f"{twin}.{attr}"]
    return perm


def _is_symmetric(robot: RobotSpec) -> bool:
    """Whether the two legs are mirror images (same links, feet and point masses)."""
    by_name = robot.link_map
    mirror = robot.mirror
    fields = ("length", "mass", "com", "inertia", "direction")
    for a, b in zip(*robot.legs, strict=False):
        la, lb = by_name[a], by_name[b]
        if any(getattr(la, f) != getattr(lb, f) for f in fields):
            return False
        if (la.com_normal or 0.0) != (lb.com_normal or 0.0):
            return False
        # A motor in one leg only (not at the root, which has no joint) is asymmetric too.
        if la.parent is not None and lb.parent is not None and la.actuated != lb.actuated:
            return False
    for a, b in zip(robot.legs[0][:-1], robot.legs[1][:-1], strict=False):
        if by_name[a].offset != by_name[b].offset:
            return False
    f0, f1 = robot.feet
    if (f0.distance if f0.distance is not None else by_name[f0.link].length) != (
        f1.distance if f1.distance is not None else by_name[f1.link].length
    ):
        return False
    if (f0.normal or 0.0) != (f1.normal or 0.0):
        return False
    leg_links = set(robot.legs[0]) | set(robot.legs[1])
    for link in robot.links:
        if link.name not in leg_links and link.parent in leg_links:
            return False

    def key(link: str, s: float) -> tuple[str, float]:
        return robot._point_key(link, s)

    masses = sorted((key(pm.link, pm.distance), pm.mass) for pm in robot.point_masses)
    mirrored = sorted((key(mirror[pm.link], pm.distance), pm.mass) for pm in robot.point_masses)
    return masses == mirrored


def build_model(robot: RobotSpec) -> BipedModel:
    """Derive the symbolic model of ``robot``.

    Parameters
    ----------
    robot : RobotSpec
        The robot description.

    Returns
    -------
    BipedModel
        Immutable; its functions are CasADi SX functions. See
        :meth:`BipedModel.compiled` for compiled C.
    """
    return BipedModel(robot)
