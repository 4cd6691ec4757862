"""Contact domains as the simulator runs them: the modes of a hybrid gait and their physics.

A hybrid gait (:class:`gaitopt.hybrid.HybridGait`) is a cycle of contact
domains; the simulator turns it into a :class:`Cycle`: the planned
:class:`Mode` s and, for each, its planned :class:`Switch`, plus every mode
the feet can roll into though the cycle did not plan it (a flat foot whose
centre of pressure leaves the sole at the toe rolls onto the toe, and at the
heel onto the heel; a rolled foot that comes down again is flat). The point
foot gait is the cycle of one mode, ``(feet[0],)``, whose switch is the
touchdown of ``feet[1]`` with an impact and the relabelling.

:class:`ModePhysics` gives the symbolic dynamics of one mode for the compiled
closed loop. For the point foot it *is* the model's own functions
(``forward_dynamics_ext``, ``contact_force``, ``energy``, ``swing_foot``), so
the point-foot loop is today's loop expression for expression.

The other modes' physics are their contact domains'
(:mod:`gaitopt.model.contact`): the constrained dynamics about the anchor,
the contact wrench, and the impact and release maps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, cast

import casadi as ca

from .._util.validate import WrongType, show
from ..model.biped import BipedModel

__all__ = ["Cycle", "Mode", "ModePhysics", "Switch", "cycle_for"]

GuardKind = Literal["touchdown", "liftoff"]
ResetKind = Literal["impact", "release"]


@dataclass(frozen=True)
class Mode:
    """One contact domain the simulator may be in.

    Attributes
    ----------
    name : str
        The domain's name (an unplanned one's says which contacts it has).
    contacts : tuple of str
        The contacts on the ground, the anchor first.
    friction : float or None
        The friction coefficient of the friction cone check (None: no check).
    min_normal_force : float
        The least normal force of the plan, N: a planned liftoff (the domain's
        guard) happens when its contact's normal force reaches it; an unplanned
        one (a contact the plan keeps on the ground) at 0 N
        (:meth:`Cycle.liftoff_level`).
    planned : bool
        Whether the hybrid gait's cycle has this domain.
    """

    name: str
    contacts: tuple[str, ...]
    friction: float | None = None
    min_normal_force: float = 0.0
    planned: bool = True


@dataclass(frozen=True)
class Switch:
    """A transition between modes: the event, the reset and the mode entered.

    ``kind`` ``"touchdown"`` (``contact`` reaches the ground going down) or
    ``"liftoff"`` (its normal force reaches the mode's minimum); ``reset``
    ``"impact"`` (plastic, at the new contacts) or ``"release"`` (velocities
    unchanged); ``relabel``: the legs swap names after the reset (a step
    ends); ``target``: the index of the mode entered in :attr:`Cycle.modes`.
    """

    kind: GuardKind
    contact: str
    reset: ResetKind
    relabel: bool
    target: int
    planned: bool = True


@dataclass(frozen=True)
class Cycle:
    """The modes of a hybrid gait and how they switch (see the module docstring).

    Attributes
    ----------
    modes : tuple of Mode
        The planned modes in cycle order, then the unplanned ones.
    planned : tuple of tuple of Switch
        Per mode, the planned switches (one for a planned mode; several
        contacts of one guard give one switch each; none for an unplanned
        mode).
    watched : tuple of str
        The contact points whose touchdown and liftoff are watched (those of
        the cycle and their mirror images), in the robot's order.
    point_foot : bool
        Whether this is the point-foot gait (one mode, today's loop).
    """

    modes: tuple[Mode, ...]
    planned: tuple[tuple[Switch, ...], ...]
    watched: tuple[str, ...]
    point_foot: bool
    #: Contact name -> the link that carries it, and -> its mirror image's name.
    links: dict[str, str] = field(default_factory=dict)
    mirror: dict[str, str] = field(default_factory=dict)

    def resolve(self, i: int, kind: str, contact: str) -> Switch | None:
        """The switch out of mode ``i`` when ``contact`` touches down or lifts off
        (``kind``); None when no mode follows (the last contact lifts off).

        The mode's planned switch for this event; else a liftoff releases the
        contact (the foot rolls onto its other contacts), a touchdown on a link
        of the mode is an impact into the mode with it (the foot comes down), a
        touchdown of another contact ends the step as a planned touchdown of it
        elsewhere in the cycle does, or as an impact into the mode of its
        mirror image alone (with the relabelling).
        """
        m = self.modes[i]
        if (kind == "liftoff") != (contact in m.contacts):
            return None
        for s in self.planned[i]:
            if s.kind == kind and s.contact == contact:
                return s
        if kind == "liftoff":
            rest = tuple(c for c in m.contacts if c != contact)
            j = self.index(rest) if rest else None
            return None if j is None else Switch("liftoff", contact, "release", False, j, False)
        if self.links.get(contact) in {self.links.get(c) for c in m.contacts}:
            j = self.index((*m.contacts, contact))
            return None if j is None else Switch("touchdown", contact, "impact", False, j, False)
        for sws in self.planned:
            for s in sws:
                if s.kind == "touchdown" and s.contact == contact:
                    return Switch("touchdown", contact, s.reset, s.relabel, s.target, False)
        j = self.index((self.mirror.get(contact, contact),))
        return None if j is None else Switch("touchdown", contact, "impact", True, j, False)

    def liftoff_level(self, i: int, contact: str) -> float:
        """The normal force, N, at which ``contact`` of mode ``i`` lifts off: the
        mode's ``min_normal_force`` when its planned switch is that liftoff (the
        plan's guard), else 0 (an unplanned release: the ground lets a contact go
        only when it would have to pull; the plan's least force is a margin, and
        releasing a contact that still presses the ground would drive it into
        the ground in the released mode)."""
        if any(s.kind == "liftoff" and s.contact == contact for s in self.planned[i]):
            return self.modes[i].min_normal_force
        return 0.0

    def new_contacts(self, i: int, s: Switch) -> list[str]:
        """The contacts that switch ``s`` out of mode ``i`` puts on the ground besides
        its guard's contact (names before any relabelling)."""
        target = self.modes[s.target].contacts
        names = [self.mirror[c] for c in target] if s.relabel else list(target)
        here = set(self.modes[i].contacts)
        return [c for c in names if c not in here and c != s.contact]

    def alone(self, i: int, s: Switch) -> Switch | None:
        """For a touchdown ``s`` out of mode ``i`` that puts further contacts on the
        ground (a sole strike): the impact into its guard's contact alone (with
        the same relabelling), for when the others are still above the ground;
        None if there are none or the gait has no such domain."""
        if s.kind != "touchdown" or s.reset != "impact" or not self.new_contacts(i, s):
            return None
        here = self.modes[i].contacts
        alone = (self.mirror[s.contact],) if s.relabel else (*here, s.contact)
        j = self.index(alone)
        return None if j is None else Switch("touchdown", s.contact, "impact", s.relabel, j, False)

    def key(self) -> str:
        """What the compiled loop depends on (not the friction coefficients and least
        normal forces: the loop's checks, outside the compiled code)."""
        parts = [f"{m.name}:{','.join(m.contacts)}" for m in self.modes]
        parts += [
            f"{i}>{s.kind}:{s.contact}:{s.reset}:{int(s.relabel)}:{s.target}"
            for i, sw in enumerate(self.planned)
            for s in sw
        ]
        return "cycle[" + ";".join(parts) + "|" + ",".join(self.watched) + "]"

    def index(self, contacts: tuple[str, ...] | frozenset[str]) -> int | None:
        """The mode with these contacts (as a set), or None."""
        want = frozenset(contacts)
        for i, m in enumerate(self.modes):
            if frozenset(m.contacts) == want:
                return i
        return None

    @classmethod
    def point(cls, model: BipedModel) -> Cycle:
        """Today's gait: one mode ``(feet[0],)``, touchdown of ``feet[1]``, impact + relabel."""
        f0, f1 = (f.name for f in model.robot.feet)
        robot = model.robot
        return cls(
            modes=(Mode("point_foot", (f0,)),),
            planned=((Switch("touchdown", f1, "impact", True, 0),),),
            watched=(f0, f1),
            point_foot=True,
            links={c.name: c.link for c in robot.contact_points.values()},
            mirror=dict(robot.contact_mirror),
        )


def cycle_for(model: BipedModel, gait: Any) -> Cycle:
    """The :class:`Cycle` of a hybrid gait (a :class:`gaitopt.hybrid.HybridGait`) on ``model``.

    The gait is checked against the robot
    (:meth:`~gaitopt.hybrid.HybridGait.validate_against`); its domains
    (``name``, ``contacts``, ``friction``, ``min_normal_force``), guards and
    resets become the planned modes and switches (a guard of several
    contacts: the first of them to touch down), then the unplanned modes the
    stance foot can roll into are added (see the module docstring).

    Raises
    ------
    WrongType
        If ``gait`` is not a HybridGait.
    ValueError
        If it does not fit the robot (the message names the field).
    """
    from ..hybrid import HybridGait  # here: the description does not need the simulator

    if not isinstance(gait, HybridGait):
        raise WrongType(
            f"hybrid: expected a HybridGait (gaitopt.hybrid) or None, got "
            f"{type(gait).__name__} {show(gait)}"
        )
    robot = model.robot
    gait.validate_against(robot)
    known = robot.contact_points
    mirror = robot.contact_mirror
    doms = list(gait.domains)
    guards = list(gait.guards)
    resets = list(gait.resets)
    modes: list[Mode] = []
    for d in doms:
        fr = None if d.friction is None else float(d.friction)
        modes.append(Mode(d.name, tuple(d.contacts), fr, float(d.min_normal_force)))
    n = len(modes)
    planned: list[tuple[Switch, ...]] = []
    for i in range(n):
        g, r = guards[i], resets[i]
        kind = cast(GuardKind, g.kind)
        reset = cast(ResetKind, r.kind)
        planned.append(
            tuple(Switch(kind, c, reset, bool(r.relabel), (i + 1) % n) for c in g.contacts)
        )
    f0, f1 = (f.name for f in robot.feet)
    if (
        n == 1
        and modes[0].contacts == (f0,)
        and [(s.kind, s.contact, s.reset, s.relabel) for s in planned[0]]
        == [("touchdown", f1, "impact", True)]
    ):
        return Cycle(
            (Mode(modes[0].name, (f0,), modes[0].friction, modes[0].min_normal_force),),
            tuple(planned),
            (f0, f1),
            True,
            {c: known[c].link for c in known},
            dict(mirror),
        )
    used = {c for m in modes for c in m.contacts} | {s.contact for sw in planned for s in sw}
    used |= {mirror[c] for c in list(used)}
    watched = tuple(c for c in known if c in used)
    # The unplanned modes: the stance foot rolls (a contact of a link with several
    # lifts off) and comes down again, from every mode reached.
    base = modes[0]
    k = 0
    while k < len(modes):
        m = modes[k]
        sets = []
        links: dict[str, list[str]] = {}
        for c in m.contacts:
            links.setdefault(known[c].link, []).append(c)
        for cs in links.values():
            if len(cs) > 1:
                for c in cs:
                    sets.append(tuple(x for x in m.contacts if x != c))
        for c in watched:
            if c not in m.contacts and known[c].link in links:
                sets.append((*m.contacts, c))
        for s in sets:
            if not any(frozenset(s) == frozenset(x.contacts) for x in modes):
                modes.append(
                    Mode(
                        "+".join(s),
                        s,
                        base.friction,
                        base.min_normal_force,
                        planned=False,
                    )
                )
        k += 1
    planned += [()] * (len(modes) - n)
    return Cycle(
        tuple(modes),
        tuple(planned),
        watched,
        False,
        {c: known[c].link for c in known},
        dict(mirror),
    )


# --------------------------------------------------------------------- physics
class ModePhysics:
    """The symbolic dynamics of one mode for the compiled closed loop.

    The point-foot mode ``(feet[0],)`` uses the model's own functions (today's
    loop, expression for expression); every other mode its
    :meth:`~gaitopt.model.biped.BipedModel.domain`'s (constrained dynamics
    about the anchor, contact wrench, energy, points and heights) and the
    model's :meth:`~gaitopt.model.biped.BipedModel.impact_map` and
    :meth:`~gaitopt.model.biped.BipedModel.release_map`. Every method takes
    symbolic expressions and the physical parameters ``p``.

    Parameters
    ----------
    model : BipedModel
    contacts : tuple of str
        The mode's contacts, the anchor first.
    watched : tuple of str
        The contact points whose heights and forces the diagnostics report.
    """

    def __init__(self, model: BipedModel, contacts: tuple[str, ...], watched: tuple[str, ...]):
        self.model = model
        self.contacts = tuple(contacts)
        self.watched = tuple(watched)
        robot = model.robot
        self.point_foot = self.contacts == (robot.feet[0].name,)
        #: The points :meth:`heights` reports: the watched contacts, then feet[1].
        self.track = self.watched + tuple(f for f in (robot.feet[1].name,) if f not in self.watched)
        self.domain = model.domain(self.contacts)
        self._order = [list(robot.contact_points).index(c) for c in self.track]
        self._jacobians: ca.Function | None = None

    def point_jacobians(self, q: ca.SX, p: ca.SX) -> dict[str, ca.SX]:
        """Every named point's Jacobian relative to the anchor, ``J_P - J_A`` (``2 x nq``):
        the point's world velocity is ``(J_P - J_A) dq`` while the anchor is pinned."""
        if self.point_foot:
            return self.model.parametric["point_jacobians"](q=q, p=p)
        if self._jacobians is None:
            qs = ca.SX.sym("q", self.model.nq)
            ps = ca.SX.sym("p", len(self.model.param_names))
            pts = self.domain.parametric["points"](q=qs, p=ps)
            names = list(pts)
            self._jacobians = ca.Function(
                "point_jacobians",
                [qs, ps],
                [ca.jacobian(pts[n], qs) for n in names],
                ["q", "p"],
                names,
            )
        return self._jacobians(q=q, p=p)

    def point_load(
        self, forces: tuple[tuple[str, ca.SX], ...], q: ca.SX, p: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        """``(Q, F)`` of forces at named points (``(point, (Fx, Fy))`` pairs, world
        frame, N): the generalised force ``sum_P (J_P - J_A)^T F_P`` (:meth:`point_jacobians`)
        and their sum ``F``, which the ground does not carry."""
        nq = self.model.nq
        if not forces:
            return ca.SX.zeros(nq), ca.SX.zeros(2)
        J = self.point_jacobians(q, p)
        Q, F = ca.SX.zeros(nq), ca.SX.zeros(2)
        for name, f in forces:
            Q += J[name].T @ f
            F += f
        return Q, F

    def relative(self, q: ca.SX, p: ca.SX) -> dict[str, ca.SX]:
        """Every point of the model relative to the anchor."""
        if self.point_foot:
            return self.model.parametric["points"](q=q, p=p)
        return self.domain.parametric["points"](q=q, p=p)

    def energy(self, q: ca.SX, dq: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Kinetic, potential (from the anchor) and total energy, J."""
        fns = self.model.parametric if self.point_foot else self.domain.parametric
        en = fns["energy"](q=q, dq=dq, p=p)
        return en["kinetic"], en["potential"], en["total"]

    def heights(self, q: ca.SX, dq: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Heights above the ground line through the anchor, their rates, and the
        distances along the ground from the anchor, of the points of :attr:`track`."""
        hh = self.domain.parametric["heights"](q=q, dq=dq, p=p)
        pts = self.domain.parametric["points"](q=q, p=p)
        slope = p[self.model.param_names.index("slope")]
        t_g = ca.vertcat(ca.cos(slope), -ca.sin(slope))
        h = ca.vertcat(*[hh["height"][i] for i in self._order])
        r = ca.vertcat(*[hh["height_rate"][i] for i in self._order])
        d = ca.vertcat(*[ca.dot(t_g, pts[c]) for c in self.track])
        return h, r, d

    def dynamics(self, q: ca.SX, dq: ca.SX, u: ca.SX, tau: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``(ddq, force)``: accelerations and the contact wrench (2 per contact, (t, n), N)."""
        P = self.model.parametric
        if self.point_foot:
            ddq = P["forward_dynamics_ext"](q, dq, u, tau, p)
            cf = P["contact_force"](q=q, dq=dq, ddq=ddq, p=p)
            return ddq, ca.vertcat(cf["tangential"], cf["normal"])
        out = self.domain.parametric["dynamics_ext"](q=q, dq=dq, u=u, tau=tau, p=p)
        return out["ddq"], out["force"]

    def reset(
        self, target: tuple[str, ...], kind: str, q: ca.SX, dq: ca.SX, p: ca.SX
    ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """``(dq_plus, impulse, anchor_shift, v_released)`` of a switch from this mode
        into the contacts ``target`` (named before any relabelling): ``impulse`` 2
        per contact of the target, ``(t, n)``, N s (zeros for a release);
        ``anchor_shift`` the world position of the target's anchor relative to
        this one's, m; ``v_released`` the normal velocity after an impact of each
        contact of this mode not in the target, m/s (empty for a release)."""
        if kind == "release":
            r = self.model.release_map(self.contacts, target).parametric(q=q, dq=dq, p=p)
            return r["dq_plus"], ca.SX.zeros(2 * len(target)), r["anchor_shift"], ca.SX(0, 1)
        r = self.model.impact_map(self.contacts, target).parametric(q=q, dq=dq, p=p)
        return r["dq_plus"], r["impulse"], r["anchor_shift"], r["v_released"]
