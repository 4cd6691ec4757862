"""Contact domains: the constrained dynamics of a biped with a set of points on the ground.

A *contact domain* is an ordered tuple of contact names ``S`` (from
``robot.contact_points``: the two feet and the further contacts, such as heels
and toes). ``S[0]`` is the domain's *anchor*, the point pinned at the origin;
the other contacts are held by the independent constraint rows of
:func:`constraint_rows`. :meth:`BipedModel.domain <gaitopt.BipedModel.domain>`
builds a :class:`ContactDomain` (cached per model); :meth:`BipedModel.impact_map
<gaitopt.BipedModel.impact_map>` and :meth:`BipedModel.release_map
<gaitopt.BipedModel.release_map>` build the reset maps between two domains
(:class:`ResetMap`). The conventions are written down once, in the docs'
conventions page (section "Contact domains").

The domain ``(robot.feet[0].name,)`` is today's single-support model: its
``dynamics`` are :attr:`BipedModel.forward_dynamics
<gaitopt.BipedModel.forward_dynamics>`'s expressions, bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .._util.validate import WrongType, show
from . import codegen
from .biped import FunctionSet, _cse, _Derivation, _renamed
from .robot import RobotSpec

if TYPE_CHECKING:
    from .biped import BipedModel

__all__ = [
    "DOMAIN_FUNCTIONS",
    "ContactDomain",
    "ResetMap",
    "check_contacts",
    "constraint_rows",
    "relabel_contacts",
]

#: The functions of every :class:`ContactDomain`, in the order of its function sets.
DOMAIN_FUNCTIONS = (
    "M",
    "C",
    "G",
    "J_c",
    "dJc_dq",
    "constraints",
    "dynamics",
    "dynamics_ext",
    "residual",
    "wrench",
    "cop",
    "energy",
    "points",
    "heights",
)


# ------------------------------------------------------------------ validation
def check_contacts(robot: RobotSpec, contacts: Any, what: str = "contacts") -> tuple[str, ...]:
    """``contacts`` checked as a contact set of ``robot``, as a tuple of names.

    Parameters
    ----------
    robot : RobotSpec
        The robot.
    contacts : tuple or list of str
        Contact names from ``robot.contact_points``; the first is the anchor.
    what : str
        The argument's name in error messages.

    Raises
    ------
    WrongType
        If ``contacts`` is not a list or tuple of strings (a bare string is refused).
    ValueError
        If it is empty, names an unknown contact or repeats one.
    """
    known = robot.contact_points
    if not isinstance(contacts, (list, tuple)):
        raise WrongType(
            f"{what}: expected a tuple of contact names (known contacts: {list(known)}), got "
            f"{type(contacts).__name__} {show(contacts)}"
        )
    for c in contacts:
        if not isinstance(c, str):
            raise WrongType(
                f"{what}: contact names must be strings, got {type(c).__name__} {show(c)}"
            )
    if not contacts:
        raise ValueError(
            f"{what}: need at least one contact (the anchor); known contacts: {list(known)}"
        )
    for c in contacts:
        if c not in known:
            raise ValueError(f"{what}: unknown contact {c!r}; known contacts: {list(known)}")
    seen: set[str] = set()
    for c in contacts:
        if c in seen:
            raise ValueError(f"{what}: contact {c!r} appears twice in {list(contacts)}")
        seen.add(c)
    # Two names for one place cannot occur: RobotSpec refuses them.
    return tuple(contacts)


def constraint_rows(robot: RobotSpec, contacts: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """The independent constraint rows of a contact set beyond its anchor.

    Contacts are grouped by link in the order of ``contacts``. On the anchor's
    link every further contact adds a row ``"n"`` (its height); on any other
    link the first contact adds ``"t"`` and ``"n"`` (its position along and
    normal to the ground) and every further contact ``"n"``.

    Returns
    -------
    tuple of (str, str)
        ``(contact, "t" | "n")`` per row.
    """
    points = robot.contact_points
    groups: dict[str, list[str]] = {}
    for c in contacts:
        groups.setdefault(points[c].link, []).append(c)
    anchor_link = points[contacts[0]].link
    rows: list[tuple[str, str]] = []
    for link, names in groups.items():
        if link != anchor_link:
            rows += [(names[0], "t"), (names[0], "n")]
        rows += [(c, "n") for c in names[1:]]
    return tuple(rows)


def relabel_contacts(robot: RobotSpec, contacts: Sequence[str]) -> tuple[str, ...]:
    """A contact set under the leg relabelling (each name replaced by its mirror's)."""
    names = check_contacts(robot, contacts)
    mirror = robot.contact_mirror
    return tuple(mirror[c] for c in names)


def _link_groups(robot: RobotSpec, contacts: Sequence[str]) -> list[tuple[str, list[str]]]:
    points = robot.contact_points
    groups: dict[str, list[str]] = {}
    for c in contacts:
        groups.setdefault(points[c].link, []).append(c)
    return list(groups.items())


# ------------------------------------------------------------------ derivation
def _derivation(model: BipedModel, anchor: str) -> tuple[_Derivation, ca.SX]:
    """The pinned model about ``anchor`` and its parameter symbol (cached per model)."""
    cache = model._contact_cache
    key = ("derivation", anchor)
    if key not in cache:
        p = ca.SX.sym("p", len(model.param_names))
        cache[key] = (_Derivation(model.robot, list(model.param_names), p, anchor), p)
    out: tuple[_Derivation, ca.SX] = cache[key]
    return out


def _nominal(parametric: dict[str, ca.Function], p0: np.ndarray) -> dict[str, ca.Function]:
    """The functions with ``p`` fixed to ``p0`` (as the model's nominal functions)."""
    out = {}
    for name, f in parametric.items():
        sx_in = f.sx_in()[:-1]
        outs = f.call([*sx_in, ca.DM(p0)])
        out[name] = ca.Function(name, sx_in, outs, f.name_in()[:-1], f.name_out(), {"cse": True})
    return out


def _maker(out: dict[str, ca.Function], p: ca.SX) -> Any:
    def fn(name: str, ins: list[tuple[str, ca.SX]], outs: list[tuple[str, ca.SX]]) -> None:
        exprs = _cse([e for _, e in outs])
        out[name] = ca.Function(
            name,
            [e for _, e in ins] + [p],
            exprs,
            [n for n, _ in ins] + ["p"],
            [n for n, _ in outs],
        )

    return fn


def _row_expressions(d: _Derivation, rows: Sequence[tuple[str, str]], base: Any = 0) -> ca.SX:
    """The rows' values (``t . p_c`` or ``n . p_c``), positions relative to the
    derivation's origin plus ``base``."""
    if not rows:
        return ca.SX(0, 1)
    return ca.vertcat(
        *[ca.dot(d.t_ground if k == "t" else d.n_ground, d.contacts[c] + base) for c, k in rows]
    )


def _spread(rows: Sequence[tuple[str, str]], contacts: Sequence[str], values: ca.SX) -> list[ca.SX]:
    """Row values laid out as 2 entries (t, n) per contact (zeros where no row)."""
    where = {c: i for i, c in enumerate(contacts)}
    out: list[ca.SX] = [ca.SX(0.0) for _ in range(2 * len(contacts))]
    for k, (c, kind) in enumerate(rows):
        out[2 * where[c] + (0 if kind == "t" else 1)] = values[k]
    return out


def _domain_functions(
    d: _Derivation, p: ca.SX, contacts: tuple[str, ...], rows: tuple[tuple[str, str], ...]
) -> tuple[dict[str, ca.Function], list[str]]:
    robot = d.robot
    q, dq, ddq, u = d.q, d.dq, d.ddq, d.u
    nq, nr = d.nq, len(rows)
    out: dict[str, ca.Function] = {}
    fn = _maker(out, p)
    t_g, n_g = d.t_ground, d.n_ground

    phi = _row_expressions(d, rows)
    if nr:
        J = ca.jacobian(phi, q)
        dJ = ca.jtimes(ca.jtimes(phi, q, dq), q, dq)
    else:
        J = ca.SX(0, nq)
        dJ = ca.SX(0, 1)

    com = d.points["com"]
    a_free = ca.jtimes(d.velocity(com), q, dq)
    J_com = ca.jacobian(com, q)

    def wrench(acc: ca.SX, lam: ca.SX) -> ca.SX:
        # The whole robot's contact force (Newton for the centre of mass, as model.grf);
        # the anchor carries what the other contacts do not.
        force = d.total_mass * (J_com @ acc + a_free) + ca.vertcat(0, d.total_mass * d.P["g"])
        entries = _spread(rows, contacts, lam)
        others_t = sum(entries[2::2], ca.SX(0.0))
        others_n = sum(entries[3::2], ca.SX(0.0))
        entries[0] = ca.dot(t_g, force) - others_t
        entries[1] = ca.dot(n_g, force) - others_n
        return ca.vertcat(*entries)

    def solve(rhs: ca.SX, pinned: ca.SX | None) -> tuple[ca.SX, ca.SX]:
        if not nr:
            ddq_ = pinned if pinned is not None else d.spd_solve(d.M, rhs)
            return ddq_, ca.SX(0, 1)
        X0 = d.spd_solve(d.M, rhs)
        X = d.spd_solve(d.M, J.T)
        lam = d.spd_solve(J @ X, -dJ - J @ X0)
        return X0 + X @ lam, lam

    fn("M", [("q", q)], [("M", d.M)])
    fn("C", [("q", q), ("dq", dq)], [("C", d.C)])
    fn("G", [("q", q)], [("G", d.G)])
    fn("J_c", [("q", q)], [("J_c", J)])
    fn("dJc_dq", [("q", q), ("dq", dq)], [("dJc_dq", dJ)])
    fn("constraints", [("q", q)], [("value", phi)])
    # The point-foot domain keeps the model's forward_dynamics expressions exactly.
    ddq_a, lam_a = solve(d.B @ u - d.C @ dq - d.G, d.forward_dynamics(u))
    fn(
        "dynamics",
        [("q", q), ("dq", dq), ("u", u)],
        [("ddq", ddq_a), ("force", wrench(ddq_a, lam_a))],
    )
    tau = ca.SX.sym("tau", nq)
    ddq_b, lam_b = solve(d.B @ u + tau - d.C @ dq - d.G, None)
    fn(
        "dynamics_ext",
        [("q", q), ("dq", dq), ("u", u), ("tau", tau)],
        [("ddq", ddq_b), ("force", wrench(ddq_b, lam_b))],
    )
    lam = ca.SX.sym("lam", nr)
    fn(
        "residual",
        [("q", q), ("dq", dq), ("ddq", ddq), ("u", u), ("lam", lam)],
        [
            ("dynamics", d.M @ ddq + d.C @ dq + d.G - d.B @ u - J.T @ lam),
            ("constraint", J @ ddq + dJ),
        ],
    )
    fn("wrench", [("q", q), ("dq", dq), ("ddq", ddq), ("lam", lam)], [("force", wrench(ddq, lam))])

    force = ca.SX.sym("force", 2 * len(contacts))
    where = {c: i for i, c in enumerate(contacts)}
    cops, lows, highs, cop_links = [], [], [], []
    for link, names in _link_groups(robot, contacts):
        if len(names) < 2:
            continue
        s = [ca.dot(t_g, d.contacts[c] - d.contacts[names[0]]) for c in names]
        fn_ = [force[2 * where[c] + 1] for c in names]
        cops.append(sum((f * si for f, si in zip(fn_, s)), ca.SX(0.0)) / sum(fn_, ca.SX(0.0)))
        lo, hi = s[0], s[0]
        for si in s[1:]:
            lo, hi = ca.fmin(lo, si), ca.fmax(hi, si)
        lows.append(lo)
        highs.append(hi)
        cop_links.append(link)

    def stack(items: list[ca.SX]) -> ca.SX:
        return ca.vertcat(*items) if items else ca.SX(0, 1)

    fn(
        "cop",
        [("q", q), ("force", force)],
        [("cop", stack(cops)), ("lower", stack(lows)), ("upper", stack(highs))],
    )
    fn(
        "energy",
        [("q", q), ("dq", dq)],
        [("kinetic", d.T), ("potential", d.V), ("total", d.T + d.V)],
    )
    fn("points", [("q", q)], list(d.points.items()))
    names = list(robot.contact_points)
    fn(
        "heights",
        [("q", q), ("dq", dq)],
        [
            ("height", ca.vertcat(*[ca.dot(n_g, d.contacts[c]) for c in names])),
            ("height_rate", ca.vertcat(*[ca.dot(n_g, d.velocity(d.contacts[c])) for c in names])),
        ],
    )
    return out, cop_links


# ---------------------------------------------------------------------- domain
def _tag(robot: RobotSpec, contacts: Sequence[str]) -> str:
    """A contact set as a C-symbol-safe, unambiguous tag: the contacts' indices in
    ``robot.contact_points`` (CasADi names allow no double underscore)."""
    index = {c: i for i, c in enumerate(robot.contact_points)}
    return "_".join(str(index[c]) for c in contacts)


class ContactDomain:
    """The dynamics of a biped with the contact set :attr:`contacts` on the ground.

    Build it with :meth:`BipedModel.domain <gaitopt.BipedModel.domain>` (cached
    per model). Immutable. Positions are relative to the :attr:`anchor` (the
    world position is the anchor's plus the relative one); ``q`` are the model's
    link angles. Every function is a :class:`casadi.Function` with named inputs
    and outputs; :attr:`parametric` holds the same ones with the physical
    parameters ``p`` (``model.param_names``) as a last input.

    ``M(q)``, ``C(q, dq)``, ``G(q)``
        The pinned model about the anchor (for the anchor ``feet[0]`` the
        model's own ``M``, ``C``, ``G``).
    ``J_c(q) -> J_c``, ``dJc_dq(q, dq) -> dJc_dq``
        The constraint rows' Jacobian (``n_rows x nq``) and ``dJ_c/dt dq``.
    ``constraints(q) -> value``
        The rows' values (``t . p_c`` or ``n . p_c``, m): the ``n`` rows are
        zero on the ground, the ``t`` rows constant through the domain.
    ``dynamics(q, dq, u) -> (ddq, force)``, ``dynamics_ext(q, dq, u, tau) -> (ddq, force)``
        The constrained accelerations (rad/s^2) and the contact wrench
        (:attr:`force_names`, N), with an extra generalised force ``tau`` in
        the second.
    ``residual(q, dq, ddq, u, lam) -> (dynamics, constraint)``
        ``M ddq + C dq + G - B u - J_c^T lam`` (``nq``) and
        ``J_c ddq + dJc_dq`` (``n_rows``), for implicit transcriptions;
        ``lam`` are the rows' forces (N, :attr:`row_names`).
    ``wrench(q, dq, ddq, lam) -> force``
        The contact wrench for given accelerations and row forces.
    ``cop(q, force) -> (cop, lower, upper)``
        For each link of :attr:`cop_links` (the links with two or more
        contacts in the set): the centre of pressure's distance along the
        ground from the link's first contact, ``sum(f_n s) / sum(f_n)``, and
        the support interval ``[lower, upper]`` of its contacts, m.
    ``energy(q, dq) -> (kinetic, potential, total)``
        About the anchor, J.
    ``points(q)``
        The model's named points relative to the anchor, m.
    ``heights(q, dq) -> (height, height_rate)``
        Every contact point's height above the ground line through the anchor
        and its rate, in ``robot.contact_points`` order, m and m/s.
    """

    #: The contact names; the first is the anchor.
    contacts: tuple[str, ...]
    #: The contact pinned at the origin (``contacts[0]``).
    anchor: str
    #: The independent constraint rows beyond the anchor: ``(contact, "t" | "n")``.
    rows: tuple[tuple[str, str], ...]
    #: ``"<contact>.t"``, ``"<contact>.n"`` per row, naming ``lam``.
    row_names: tuple[str, ...]
    #: ``"<contact>.t"``, ``"<contact>.n"`` per contact: the entries of ``force``.
    force_names: tuple[str, ...]
    #: The links with two or more contacts in the set, in the order of ``cop``'s outputs.
    cop_links: tuple[str, ...]
    #: The names of ``heights``' entries: every contact point, ``robot.contact_points`` order.
    height_names: tuple[str, ...]
    #: The domain's functions of the nominal robot.
    functions: FunctionSet
    #: The same with the physical parameters ``p`` as a last input.
    parametric: FunctionSet
    #: Numbers of coordinates, constraint rows and force entries.
    nq: int
    n_rows: int
    n_forces: int
    _label: str
    _compiled: FunctionSet | None

    def __init__(self, model: BipedModel, contacts: Any) -> None:
        robot = model.robot
        names = check_contacts(robot, contacts)
        rows = constraint_rows(robot, names)
        d, p = _derivation(model, names[0])
        parametric, cop_links = _domain_functions(d, p, names, rows)
        s = object.__setattr__
        s(self, "contacts", names)
        s(self, "anchor", names[0])
        s(self, "rows", rows)
        s(self, "row_names", tuple(f"{c}.{k}" for c, k in rows))
        s(self, "force_names", tuple(f"{c}.{k}" for c in names for k in ("t", "n")))
        s(self, "cop_links", tuple(cop_links))
        s(self, "height_names", tuple(robot.contact_points))
        s(self, "functions", FunctionSet(_nominal(parametric, model.p_nominal)))
        s(self, "parametric", FunctionSet(parametric))
        s(self, "nq", model.nq)
        s(self, "n_rows", len(rows))
        s(self, "n_forces", 2 * len(names))
        s(self, "_label", f"{robot.name}_domain_{_tag(robot, names)}")
        s(self, "_compiled", None)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("ContactDomain is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("ContactDomain is immutable")

    def __repr__(self) -> str:
        return f"ContactDomain({self.contacts}, rows={list(self.row_names)})"

    def compiled(self) -> FunctionSet:
        """The nominal functions as compiled C (cached; see :mod:`gaitopt.model.codegen`).

        Falls back to the CasADi virtual machine, with one warning, where no C
        compiler is found.
        """
        if self._compiled is None:
            names = list(self.functions)
            lib = codegen.compile_functions(
                [_renamed(self.functions[n], f"{self._label}_{n}") for n in names],
                name=self._label,
            )
            object.__setattr__(self, "_compiled", FunctionSet(dict(zip(names, lib, strict=True))))
        assert self._compiled is not None
        return self._compiled


# ------------------------------------------------------------------ reset maps
class ResetMap:
    """A reset map between two contact domains (:meth:`BipedModel.impact_map
    <gaitopt.BipedModel.impact_map>`, :meth:`BipedModel.release_map
    <gaitopt.BipedModel.release_map>`). Immutable; calling it calls
    :attr:`function`.

    Inputs ``(q, dq)`` (``p`` last in :attr:`parametric`); outputs, for an
    impact, ``(q_plus, dq_plus, impulse, v_released, anchor_shift)`` and, for a
    release, ``(q_plus, dq_plus, anchor_shift)``:

    ``q_plus``, ``dq_plus``
        The state just after (angles are continuous; no relabelling).
    ``impulse``
        The ground's impulse on each contact of :attr:`S_plus`, ``(t, n)`` per
        contact (:attr:`impulse_names`), N s.
    ``v_released``
        The normal velocity just after the impact of each contact of
        :attr:`S_minus` not in :attr:`S_plus` (:attr:`released`), m/s.
    ``anchor_shift``
        The position of ``S_plus``'s anchor relative to ``S_minus``'s, world
        frame, m: the new world anchor is the old one plus this.
    """

    #: ``"impact"`` or ``"release"``.
    kind: str
    #: The contact sets before and after.
    S_minus: tuple[str, ...]
    S_plus: tuple[str, ...]
    #: The contacts of ``S_minus`` not in ``S_plus``, in ``S_minus`` order.
    released: tuple[str, ...]
    #: ``"<contact>.t"``, ``"<contact>.n"`` per contact of ``S_plus`` (impact only; else ``()``).
    impulse_names: tuple[str, ...]
    #: The map of the nominal robot, and with ``p`` as a last input.
    function: ca.Function
    parametric: ca.Function
    _label: str
    _compiled: ca.Function | None

    def __init__(self, model: BipedModel, kind: str, S_minus: Any, S_plus: Any) -> None:
        robot = model.robot
        before = check_contacts(robot, S_minus, "S_minus")
        after = check_contacts(robot, S_plus, "S_plus")
        if kind == "release" and not set(after) <= set(before):
            extra = [c for c in after if c not in before]
            raise ValueError(
                f"S_plus: a release keeps a subset of S_minus {list(before)}; {extra} are not "
                f"in it (a new contact is an impact)"
            )
        d, p = _derivation(model, before[0])
        released = tuple(c for c in before if c not in after)
        q, dq = d.q, d.dq
        shift = d.contacts[after[0]]
        if kind == "impact":
            outs = _impact_outputs(d, after, released)
            outs.append(("anchor_shift", shift))
            impulse_names = tuple(f"{c}.{k}" for c in after for k in ("t", "n"))
        else:
            outs = [("q_plus", q), ("dq_plus", dq), ("anchor_shift", shift)]
            impulse_names = ()
        label = f"{robot.name}_{kind}_{_tag(robot, before)}_to_{_tag(robot, after)}"
        exprs = _cse([e for _, e in outs])
        parametric = ca.Function(kind, [q, dq, p], exprs, ["q", "dq", "p"], [n for n, _ in outs])
        nominal = _nominal({kind: parametric}, model.p_nominal)[kind]
        s = object.__setattr__
        s(self, "kind", kind)
        s(self, "S_minus", before)
        s(self, "S_plus", after)
        s(self, "released", released)
        s(self, "impulse_names", impulse_names)
        s(self, "function", nominal)
        s(self, "parametric", parametric)
        s(self, "_label", label)
        s(self, "_compiled", None)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.function(*args, **kwargs)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("ResetMap is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("ResetMap is immutable")

    def __repr__(self) -> str:
        return f"ResetMap({self.kind!r}, {self.S_minus} -> {self.S_plus})"

    def compiled(self) -> ca.Function:
        """The nominal map as compiled C (cached; falls back as :meth:`ContactDomain.compiled`)."""
        if self._compiled is None:
            (f,) = codegen.compile_functions(
                [_renamed(self.function, self._label)], name=self._label
            )
            object.__setattr__(self, "_compiled", f)
        assert self._compiled is not None
        return self._compiled


def _impact_outputs(
    d: _Derivation, after: tuple[str, ...], released: tuple[str, ...]
) -> list[tuple[str, ca.SX]]:
    """Plastic impact in the extended coordinates ``(q, p)``, ``p`` the world position of
    the derivation's origin (the pre-impact anchor)."""
    nq = d.nq
    q, dq = d.q, d.dq
    pe = ca.SX.sym("p_anchor", 2)
    qe = ca.vertcat(q, pe)
    Me = ca.SX.zeros(nq + 2, nq + 2)
    for m, r, inertia, i in d.elements:
        Jr = ca.jacobian(r + pe, qe)
        Me += m * (Jr.T @ Jr)
        if i is not None:
            Me[i, i] += inertia
    robot = d.robot
    rows = ((after[0], "t"), (after[0], "n"), *constraint_rows(robot, after))
    E = ca.jacobian(_row_expressions(d, rows, pe), qe)
    v_rel = [ca.jacobian(ca.dot(d.n_ground, d.contacts[c] + pe), qe) for c in released]
    # None depends on the base position: drop it from the expressions.
    Me, E = (ca.substitute(x, pe, ca.DM.zeros(2)) for x in (Me, E))
    v_rel = [ca.substitute(x, pe, ca.DM.zeros(2)) for x in v_rel]
    dqe_minus = ca.vertcat(dq, ca.SX.zeros(2))
    X = d.spd_solve(Me, E.T)
    Lam = -ca.solve(E @ X, E @ dqe_minus)
    dqe_plus = dqe_minus + X @ Lam
    impulse = _spread(rows[2:], after, Lam[2:])
    impulse[0], impulse[1] = Lam[0], Lam[1]
    v_out = ca.vertcat(*[J @ dqe_plus for J in v_rel]) if v_rel else ca.SX(0, 1)
    return [
        ("q_plus", q),
        ("dq_plus", dqe_plus[:nq]),
        ("impulse", ca.vertcat(*impulse)),
        ("v_released", v_out),
    ]


def domain(model: BipedModel, contacts: Any) -> ContactDomain:
    """``model``'s :class:`ContactDomain` for ``contacts`` (cached per model)."""
    names = check_contacts(model.robot, contacts)
    key = ("domain", names)
    cache = model._contact_cache
    if key not in cache:
        cache[key] = ContactDomain(model, names)
    out: ContactDomain = cache[key]
    return out


def reset_map(model: BipedModel, kind: str, S_minus: Any, S_plus: Any) -> ResetMap:
    """``model``'s :class:`ResetMap` of ``kind`` from ``S_minus`` to ``S_plus`` (cached)."""
    before = check_contacts(model.robot, S_minus, "S_minus")
    after = check_contacts(model.robot, S_plus, "S_plus")
    key = (kind, before, after)
    cache = model._contact_cache
    if key not in cache:
        cache[key] = ResetMap(model, kind, before, after)
    out: ResetMap = cache[key]
    return out
