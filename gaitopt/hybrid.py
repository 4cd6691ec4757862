"""Hybrid gaits as data: the cycle of contact domains a gait steps through.

A walking step is a cycle of continuous phases, the *domains*, each with a set of
contact points on the ground, joined by discrete transitions: a *guard* ends a
domain (a contact touches down, or one lifts off) and a *reset* maps the state into
the next domain (a plastic impact, or a release that leaves the velocity
unchanged), optionally swapping the legs' labels (*relabelling*). This module
describes such a cycle as frozen, validated plain data; the physics of a domain
(its constrained dynamics, contact forces, impact maps) is the model's.

:class:`Domain`
    A named contact set with its friction coefficient, least normal force and
    swing clearance.
:class:`Guard`
    ``"touchdown"`` of contacts not on the ground, or ``"liftoff"`` of a contact
    that is.
:class:`Reset`
    ``"impact"`` or ``"release"``, with or without relabelling.
:class:`HybridGait`
    The cycle: ``guards[i]`` ends ``domains[i]`` and ``resets[i]`` maps
    ``domains[i]`` into ``domains[(i + 1) % n]``. Checked as data when built, and
    against a robot's contact points by :meth:`HybridGait.validate_against`.

Today's point-foot gait is the one-domain cycle :meth:`HybridGait.point_foot`; a
foot that rolls from heel to toe is :meth:`HybridGait.heel_toe`, a foot that
stays flat :meth:`HybridGait.flat_foot`.

Plain data (:meth:`HybridGait.to_dict`, :meth:`HybridGait.from_dict`) is JSON: an
object with ``format = "gaitopt.hybrid"``, ``version = 1`` and the lists
``domains``, ``guards`` and ``resets``; :func:`hybrid_schema` returns its JSON
Schema (draft 2020-12), the file ``hybrid.schema.json`` shipped beside this
module. Reading refuses unknown keys and values of the wrong type (never
coerced), and every error is one :class:`ValueError` naming the field, for
example ``domains[1].contacts[0]: unknown contact 'st_hel'; known contacts:
stance_foot, swing_foot, st_heel, ...``.

>>> from gaitopt import problems
>>> gait = HybridGait.point_foot(problems.get("five_link"))
>>> [d.contacts for d in gait.domains], gait.guards[0].contacts, gait.resets[0].relabel
([('stance_foot',)], ('swing_foot',), True)
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import TYPE_CHECKING, Any

from ._util.validate import WrongType, boolean, choice, mapping_keys, number, show

if TYPE_CHECKING:
    from .model.biped import BipedModel
    from .model.robot import RobotSpec

__all__ = [
    "GUARD_KINDS",
    "HYBRID_FORMAT",
    "HYBRID_FORMAT_VERSION",
    "RESET_KINDS",
    "Domain",
    "Guard",
    "HybridGait",
    "Reset",
    "hybrid_schema",
]

#: The ``format`` of a hybrid gait's plain data.
HYBRID_FORMAT = "gaitopt.hybrid"
#: The version of that format that this module writes and reads.
HYBRID_FORMAT_VERSION = 1
#: The kinds of :class:`Guard`.
GUARD_KINDS = ("touchdown", "liftoff")
#: The kinds of :class:`Reset`.
RESET_KINDS = ("impact", "release")
#: Most domains of a cycle.
MAX_DOMAINS = 32
#: Most contacts of a domain or a guard.
MAX_CONTACTS = 32
#: Largest friction coefficient.
MAX_FRICTION = 10.0
#: Defaults of a domain, those of :class:`gaitopt.GaitSpec` (``mu``,
#: ``min_normal_force``, ``min_clearance``).
DEFAULT_FRICTION = 0.8
DEFAULT_MIN_NORMAL_FORCE = 1.0
DEFAULT_CLEARANCE = 0.0
#: Largest :attr:`Domain.min_normal_force`, N (a hundred tonnes' weight).
MAX_MIN_NORMAL_FORCE = 1e5
#: Largest :attr:`Domain.clearance`, m.
MAX_CLEARANCE = 1.0
#: The JSON Schema of the plain data, package data beside this module.
SCHEMA_FILE = "hybrid.schema.json"

#: A name: the robot description's identifiers (``gaitopt.model.robot.NAME_PATTERN``,
#: repeated here so that this module loads without the model).
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9]*(?:_[A-Za-z0-9]+)*")


def _name(field: str, value: Any, what: str = "a name") -> str:
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise (WrongType if not isinstance(value, str) else ValueError)(
            f"{field}: must be {what}, a non-empty identifier (an ASCII letter, then letters, "
            f"digits and single underscores, not ending in one), got {show(value)}"
        )
    return value


def _names(field: str, value: Any, *, what: str) -> tuple[str, ...]:
    """A non-empty tuple of distinct contact names (a list or a tuple; never a string,
    a dict or a set, whose characters, keys or arbitrary order would be used)."""
    if not isinstance(value, (list, tuple)):
        raise WrongType(
            f"{field}: must be a list or tuple of {what}, got {type(value).__name__} {show(value)}"
        )
    if not value:
        raise ValueError(f"{field}: must name at least one contact, got an empty list")
    if len(value) > MAX_CONTACTS:
        raise ValueError(f"{field}: at most {MAX_CONTACTS} contacts, got {len(value)}")
    out = tuple(_name(f"{field}[{i}]", v, "a contact name") for i, v in enumerate(value))
    for i, v in enumerate(out):
        if v in out[:i]:
            raise ValueError(f"{field}[{i}]: duplicate contact {v!r}")
    return out


def _fields(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _required(cls: type) -> list[str]:
    return [
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]


def _from_mapping(field: str, cls: type, data: Any) -> Any:
    """``cls(**data)`` for a mapping of its fields, errors prefixed with ``field``."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise WrongType(
            f"{field}: must be a {cls.__name__}(...) or a mapping with keys "
            f"{{{', '.join(_fields(cls))}}}, got {type(data).__name__} {show(data)}"
        )
    mapping_keys(field, data, _fields(cls))
    missing = [k for k in _required(cls) if k not in data]
    if missing:
        raise ValueError(f"{field}: missing required keys {missing}")
    try:
        return cls(**data)
    except ValueError as exc:
        raise type(exc)(f"{field}.{exc}") from None


def _robot(robot: Any) -> RobotSpec:
    """The :class:`~gaitopt.RobotSpec` of ``robot`` (a robot description or a model)."""
    from .model.robot import RobotSpec

    if isinstance(robot, RobotSpec):
        return robot
    spec = getattr(robot, "robot", None)
    if isinstance(spec, RobotSpec):
        return spec
    raise WrongType(f"robot: must be a RobotSpec or a BipedModel, got {show(robot)}")


def _listing(names: Iterable[str]) -> str:
    return ", ".join(names)


# ---------------------------------------------------------------- domains
@dataclass(frozen=True)
class Domain:
    """A contact domain: a continuous phase with a fixed set of contacts on the ground.

    Parameters
    ----------
    name : str
        An identifier, unique in its cycle (``"flat"``, ``"toe"``, ...).
    contacts : list or tuple of str
        The contact points on the ground (names of ``robot.contact_points``),
        distinct, at least one. ``contacts[0]`` is the *anchor*, the point the
        domain's coordinates are pinned at. A flat foot is an anchor and a
        second contact on the anchor's link (``("st_heel", "st_toe")``). Not a
        string (its characters would be taken for names).
    friction : float
        Friction coefficient of every contact's cone, ``|f_t| <= friction *
        f_n``, in (0, 10] (default 0.8, as :attr:`GaitSpec.mu
        <gaitopt.GaitSpec>`).
    min_normal_force : float
        Least normal force of every contact of the domain, N, >= 0 (default
        1, as :attr:`GaitSpec.min_normal_force <gaitopt.GaitSpec>`). A liftoff
        guard ends the domain when its contact's normal force falls to this
        value. In simulation a contact the domain keeps on the ground that
        lifts off unplanned does so at 0 N: this bound is the plan's margin,
        not the ground's.
    clearance : float or None
        The least height above the ground, m, >= 0, of the domain's *swing
        contacts* (:meth:`swing_contacts`: every contact point of the robot
        that is not in ``contacts`` and is not on a link that carries one of
        ``contacts``), at every instant of the domain but its first (where
        the heights are the reset's: a contact may just have left the
        ground) and, for the contacts of a touchdown guard, its last (where
        they reach the ground). In a transcription: at every collocation
        point of the domain's mesh but the first, and but the last for the
        touchdown contacts; for the point foot that is
        :attr:`GaitSpec.min_clearance <gaitopt.GaitSpec>` on the swing foot.
        The other contact points not in ``contacts``, those on a link that
        carries one of them (the toe of a foot that rolls on its heel, the
        heel of a foot on its toe), leave or meet the ground as the foot
        rolls: they only stay at or above the ground (height >= 0). Default
        0: no contact point goes below the ground. ``None`` drops the swing
        contacts' bound (the idealisation of walkers without knees, whose
        swing foot passes through the ground mid-step).

    Raises
    ------
    ValueError
        For a bad field (the message names it and the allowed range); a value
        of the wrong type raises :class:`~gaitopt._util.validate.WrongType`, a
        ``ValueError``.
    """

    name: str
    contacts: tuple[str, ...]
    friction: float = DEFAULT_FRICTION
    min_normal_force: float = DEFAULT_MIN_NORMAL_FORCE
    clearance: float | None = DEFAULT_CLEARANCE

    def __post_init__(self) -> None:
        s = object.__setattr__
        _name("name", self.name, "a domain name")
        s(self, "contacts", _names("contacts", self.contacts, what="contact names"))
        s(
            self,
            "friction",
            number("friction", self.friction, lo=0.0, hi=MAX_FRICTION, lo_open=True),
        )
        s(
            self,
            "min_normal_force",
            number("min_normal_force", self.min_normal_force, lo=0.0, hi=MAX_MIN_NORMAL_FORCE),
        )
        if self.clearance is not None:
            s(self, "clearance", number("clearance", self.clearance, lo=0.0, hi=MAX_CLEARANCE))

    @property
    def anchor(self) -> str:
        """The contact the domain is pinned at, ``contacts[0]``."""
        return self.contacts[0]

    def swing_contacts(self, robot: RobotSpec | BipedModel) -> tuple[str, ...]:
        """The contact points that keep :attr:`clearance`: those of the robot not in
        :attr:`contacts` and not on a link that carries one of them, in
        ``robot.contact_points`` order."""
        spec = _robot(robot)
        self._check_known(spec, "contacts")
        points = spec.contact_points
        held = {points[c].link for c in self.contacts}
        return tuple(n for n, c in points.items() if n not in self.contacts and c.link not in held)

    def constraint_rows(self, robot: RobotSpec | BipedModel) -> int:
        """The number of independent contact constraints beyond the anchor's pin.

        The count of the model's contact domains: grouped by link, every further
        contact on the anchor's link adds one (its height), the first contact on
        another link two (its position) and every further one on that link one.
        A flat foot (anchor and a second contact on its link) has one.
        """
        spec = _robot(robot)
        self._check_known(spec, "contacts")
        points = spec.contact_points
        anchor_link = points[self.anchor].link
        rows = 0
        seen: set[str] = {anchor_link}
        for c in self.contacts[1:]:
            link = points[c].link
            rows += 1 if link in seen else 2
            seen.add(link)
        return rows

    def degrees_of_freedom(self, robot: RobotSpec | BipedModel) -> int:
        """The robot's degrees of freedom in this domain: its coordinates (one angle
        per link) minus :meth:`constraint_rows`."""
        spec = _robot(robot)
        return len(spec.links) - self.constraint_rows(spec)

    def fully_actuated(self, robot: RobotSpec | BipedModel) -> bool:
        """Whether the robot is fully actuated in this domain: as many actuated
        joints as :meth:`degrees_of_freedom`.

        A point (or a foot on its heel or toe alone) leaves the stance link free
        to rotate about it, one degree of freedom more than there are joints:
        underactuated. A flat foot (the anchor and a second contact on its link)
        holds its link, and the joints are the degrees of freedom: fully actuated
        when every joint, the stance ankle included, is actuated. Contacts on
        further links (double support) leave fewer degrees of freedom than
        actuated joints (overactuated: not fully actuated in this sense).
        """
        spec = _robot(robot)
        return self.degrees_of_freedom(spec) == len(spec.actuated_joints)

    def _check_known(self, spec: RobotSpec, field: str) -> None:
        points = spec.contact_points
        for j, c in enumerate(self.contacts):
            if c not in points:
                raise ValueError(
                    f"{field}[{j}]: unknown contact {c!r}; known contacts: {_listing(points)}"
                )

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON friendly): every field, ``contacts`` a list."""
        return {
            "name": self.name,
            "contacts": list(self.contacts),
            "friction": self.friction,
            "min_normal_force": self.min_normal_force,
            "clearance": self.clearance,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Domain:
        """Inverse of :meth:`to_dict` (unknown keys refused, every field checked;
        ``friction``, ``min_normal_force`` and ``clearance`` may be left out for
        their defaults)."""
        out: Domain = _from_mapping("domain", cls, data)
        return out


# ----------------------------------------------------------------- guards
@dataclass(frozen=True)
class Guard:
    """What ends a domain.

    Parameters
    ----------
    kind : {"touchdown", "liftoff"}
        ``"touchdown"``: the guard's contacts, none of them on the ground in the
        domain, reach the ground: the height above the ground of the lowest of
        them reaches 0 while it moves down. Several contacts touch down together
        (a flat sole striking the ground with heel and toe): a gait designed
        with such a guard has all of them at height 0 at the domain's end.
        ``"liftoff"``: the guard's one contact, on the ground in the domain,
        leaves it: its normal force falls to the domain's
        :attr:`~Domain.min_normal_force`. For a foot on its heel and toe that is
        the centre of pressure reaching the edge of the support at the other
        contact (within the least normal force): the heel lifts when the
        centre of pressure reaches the toe.
    contacts : list or tuple of str
        The contacts that touch down (one or more) or the one that lifts off;
        distinct contact names, not a string.
    """

    kind: str
    contacts: tuple[str, ...]

    def __post_init__(self) -> None:
        choice("kind", self.kind, GUARD_KINDS)
        object.__setattr__(
            self, "contacts", _names("contacts", self.contacts, what="contact names")
        )
        if self.kind == "liftoff" and len(self.contacts) != 1:
            raise ValueError(
                f"contacts: a liftoff guard names exactly one contact (normal forces do not "
                f"reach their minimum together), got {len(self.contacts)}: {show(self.contacts)}"
            )

    @classmethod
    def touchdown(cls, *contacts: str) -> Guard:
        """``Guard("touchdown", contacts)``."""
        return cls("touchdown", contacts)

    @classmethod
    def liftoff(cls, contact: str) -> Guard:
        """``Guard("liftoff", (contact,))``."""
        return cls("liftoff", (contact,))

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON friendly)."""
        return {"kind": self.kind, "contacts": list(self.contacts)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Guard:
        """Inverse of :meth:`to_dict` (unknown keys refused, every field checked)."""
        out: Guard = _from_mapping("guard", cls, data)
        return out


# ----------------------------------------------------------------- resets
@dataclass(frozen=True)
class Reset:
    """The map from the end of a domain into the next.

    Parameters
    ----------
    kind : {"impact", "release"}
        ``"impact"`` (after a touchdown): a plastic impact into the next
        domain's contacts. The velocities jump so that every contact of the next
        domain is at rest; the contacts of the current domain that are not in
        the next leave the ground; the angles are continuous. ``"release"``
        (after a liftoff): the velocities are unchanged; the next domain's
        contacts are the current ones but the guard's (its anchor may change).
    relabel : bool
        Swap the legs' labels after the map (default False): the angles map
        through the model's relabelling and every contact name through
        ``robot.contact_mirror`` (the swing heel becomes the stance heel). The
        next domain's contacts are written in the new labels. A cycle of one
        step has one relabelling.
    """

    kind: str
    relabel: bool = False

    def __post_init__(self) -> None:
        choice("kind", self.kind, RESET_KINDS)
        object.__setattr__(self, "relabel", boolean("relabel", self.relabel))

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON friendly)."""
        return {"kind": self.kind, "relabel": self.relabel}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Reset:
        """Inverse of :meth:`to_dict` (``relabel`` may be left out for False)."""
        out: Reset = _from_mapping("reset", cls, data)
        return out


# ------------------------------------------------------------------ cycle
def _items(field: str, value: Any, kind: type) -> tuple[Any, ...]:
    if not isinstance(value, (list, tuple)):
        raise WrongType(
            f"{field}: must be a list or tuple of {kind.__name__} (or of mappings of its "
            f"fields), got {type(value).__name__} {show(value)}"
        )
    if not value:
        raise ValueError(f"{field}: must hold at least one {kind.__name__}, got an empty list")
    if len(value) > MAX_DOMAINS:
        raise ValueError(f"{field}: at most {MAX_DOMAINS} entries, got {len(value)}")
    return tuple(_from_mapping(f"{field}[{i}]", kind, v) for i, v in enumerate(value))


@dataclass(frozen=True)
class HybridGait:
    """A gait's cycle of contact domains, guards and resets.

    ``guards[i]`` ends ``domains[i]`` and ``resets[i]`` maps ``domains[i]`` into
    ``domains[(i + 1) % n]``; the cycle is one step (it has a relabelling).

    Parameters
    ----------
    domains : list or tuple of Domain
        At least one, at most 32, with distinct names (mappings of a domain's
        fields are accepted, as :meth:`Domain.from_dict`).
    guards : list or tuple of Guard
        One per domain.
    resets : list or tuple of Reset
        One per domain.

    Notes
    -----
    The rules of a cycle. Write ``S`` for the contacts of ``domains[i]``, ``C``
    for those of ``guards[i]``, and ``T`` for the next domain's contacts in the
    labels of ``domains[i]``: the next domain's contacts, mapped through
    ``robot.contact_mirror`` when ``resets[i].relabel``. As sets:

    1. ``domains``, ``guards`` and ``resets`` have the same length; the domain
       names are distinct.
    2. A touchdown guard is followed by an impact, a liftoff guard by a release.
    3. Touchdown: no contact of ``C`` is in ``S`` (they are off the ground), all
       of ``C`` is in ``T`` (they are on the ground next), and ``T`` holds
       nothing but ``C`` and contacts of ``S``: ``C <= T <= S | C``. The contacts
       of ``S`` not in ``T`` leave the ground at the impact (the old stance
       foot's toe at a heel strike).
    4. Liftoff: the one contact of ``C`` is in ``S`` and ``T == S - C``.
    5. At least one reset relabels: a cycle is a step, after which the legs
       have swapped. (A stride of an asymmetric gait is a cycle of two steps,
       with two relabellings.)

    Rules 1, 2, 5 and the parts of 3 and 4 that need no relabelling (``C`` and
    ``S``; ``T`` when the reset does not relabel; the sizes of ``T`` when it
    does) are checked when the cycle is built. :meth:`validate_against` checks
    the rest with a robot: every contact is one of its contact points, no two
    contacts of a domain are the same point, and rules 3 and 4 through the
    robot's contact mirror, which closes the cycle.
    """

    domains: tuple[Domain, ...]
    guards: tuple[Guard, ...]
    resets: tuple[Reset, ...]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "domains", _items("domains", self.domains, Domain))
        s(self, "guards", _items("guards", self.guards, Guard))
        s(self, "resets", _items("resets", self.resets, Reset))
        n = len(self.domains)
        for field in ("guards", "resets"):
            if len(getattr(self, field)) != n:
                raise ValueError(
                    f"{field}: need one per domain ({n}), got {len(getattr(self, field))}"
                )
        for i, d in enumerate(self.domains):
            for j in range(i):
                if self.domains[j].name == d.name:
                    raise ValueError(
                        f"domains[{i}].name: duplicate domain name {d.name!r} (domains[{j}])"
                    )
        if not any(r.relabel for r in self.resets):  # first: the transitions assume one
            raise ValueError(
                "resets: no reset relabels; a cycle is one step, after which the legs have "
                "swapped: set relabel=True on the reset that puts the swing leg on the ground"
            )
        for i in range(n):
            self._check_transition(i, None)

    def __len__(self) -> int:
        """The number of domains."""
        return len(self.domains)

    # ------------------------------------------------------------ checks
    def _next(self, i: int) -> int:
        return (i + 1) % len(self.domains)

    def _check_transition(self, i: int, mirror: Mapping[str, str] | None) -> None:
        """The rules 2 to 4 for transition ``i``; with ``mirror`` None, the parts that
        need no relabelling."""
        here, guard, reset = self.domains[i], self.guards[i], self.resets[i]
        k = self._next(i)
        there = self.domains[k]
        want = "impact" if guard.kind == "touchdown" else "release"
        if reset.kind != want:
            raise ValueError(
                f"resets[{i}].kind: a {guard.kind} guard (guards[{i}]) is followed by "
                f"{want!r}, got {reset.kind!r}"
            )
        S, C = set(here.contacts), set(guard.contacts)
        name_i = f"domains[{i}] {here.name!r}"
        name_k = f"domains[{k}] {there.name!r}"
        relabelled = reset.relabel
        T: set[str] | None
        via = ""
        if not relabelled:
            T = set(there.contacts)
        elif mirror is None:
            T = None
        else:
            T = {mirror[c] for c in there.contacts}
            via = (
                f" (its contacts {', '.join(there.contacts)} in the labels before "
                f"resets[{i}]'s relabelling: {', '.join(mirror[c] for c in there.contacts)})"
            )
        if guard.kind == "touchdown":
            for j, c in enumerate(guard.contacts):
                if c in S:
                    raise ValueError(
                        f"guards[{i}].contacts[{j}]: {c!r} touches down at the end of {name_i} "
                        f"but is already on the ground there"
                    )
            if T is None:
                if not len(C) <= len(there.contacts) <= len(S | C):
                    raise ValueError(
                        f"domains[{k}].contacts: after the touchdown of {len(C)} contacts at "
                        f"the end of {name_i} ({len(S)} on the ground), the next domain has "
                        f"{len(C)} to {len(S | C)} contacts, got {len(there.contacts)}"
                    )
                return
            for j, c in enumerate(guard.contacts):
                if c not in T:
                    raise ValueError(
                        f"guards[{i}].contacts[{j}]: {c!r} touches down at the end of {name_i} "
                        f"but is not a contact of the next domain, {name_k}{via}"
                    )
            for j, c in enumerate(there.contacts):
                c_here = mirror[c] if relabelled and mirror is not None else c
                if c_here not in S | C:
                    shown = f"{c!r} ({c_here!r} before the relabelling)" if relabelled else repr(c)
                    raise ValueError(
                        f"domains[{k}].contacts[{j}]: {shown} is not on the ground after "
                        f"{name_i}: neither a contact of it nor one that touches down "
                        f"(guards[{i}])"
                    )
        else:
            (c,) = guard.contacts
            if c not in S:
                raise ValueError(
                    f"guards[{i}].contacts[0]: {c!r} lifts off at the end of {name_i} but is "
                    f"not one of its contacts ({', '.join(here.contacts)})"
                )
            if T is None:
                if len(there.contacts) != len(S) - 1:
                    raise ValueError(
                        f"domains[{k}].contacts: after the liftoff of {c!r} from {name_i} "
                        f"({len(S)} contacts) the next domain has {len(S) - 1}, got "
                        f"{len(there.contacts)}"
                    )
                return
            if T != S - C:
                raise ValueError(
                    f"domains[{k}].contacts: after the liftoff of {c!r} from {name_i} the next "
                    f"domain's contacts are {', '.join(sorted(S - C))} (a release keeps the "
                    f"others), got {', '.join(there.contacts)}{via}"
                )

    def validate_against(self, robot: RobotSpec | BipedModel) -> HybridGait:
        """Check the cycle against a robot; returns the cycle itself.

        Every contact of every domain and guard is one of ``robot.contact_points``
        (distinct points: a robot has no two contact points at one place of a
        link), and every
        transition keeps the rules of :class:`HybridGait` with the next domain's
        contacts mapped through ``robot.contact_mirror`` where a reset relabels:
        the cycle closes.

        Parameters
        ----------
        robot : RobotSpec or BipedModel

        Raises
        ------
        ValueError
            Naming the field: ``domains[1].contacts[0]: unknown contact 'st_hel';
            known contacts: ...``.
        """
        spec = _robot(robot)
        points = spec.contact_points
        for i, d in enumerate(self.domains):
            d._check_known(spec, f"domains[{i}].contacts")
        for i, g in enumerate(self.guards):
            for j, c in enumerate(g.contacts):
                if c not in points:
                    raise ValueError(
                        f"guards[{i}].contacts[{j}]: unknown contact {c!r}; known contacts: "
                        f"{_listing(points)}"
                    )
        mirror = spec.contact_mirror
        for i in range(len(self.domains)):
            self._check_transition(i, mirror)
        return self

    # ----------------------------------------------------------- queries
    def reset_targets(self, robot: RobotSpec | BipedModel) -> tuple[tuple[str, ...], ...]:
        """For each reset, the next domain's contacts in the labels of the domain it
        ends (``S_plus`` of the model's impact or release map, before relabelling),
        in the next domain's order (anchor first)."""
        spec = _robot(robot)
        self.validate_against(spec)
        mirror = spec.contact_mirror
        out = []
        for i, reset in enumerate(self.resets):
            there = self.domains[self._next(i)].contacts
            out.append(tuple(mirror[c] for c in there) if reset.relabel else there)
        return tuple(out)

    def released(self, robot: RobotSpec | BipedModel) -> tuple[tuple[str, ...], ...]:
        """For each reset, the contacts that leave the ground at it, in the labels of
        the domain it ends: a liftoff's contact; at an impact, the domain's contacts
        that are not in the next domain (the rear toe at a heel strike)."""
        targets = self.reset_targets(robot)
        out = []
        for i, target in enumerate(targets):
            here = self.domains[i].contacts
            out.append(tuple(c for c in here if c not in target))
        return tuple(out)

    def fully_actuated(self, robot: RobotSpec | BipedModel) -> tuple[bool, ...]:
        """:meth:`Domain.fully_actuated` of each domain."""
        spec = _robot(robot)
        self.validate_against(spec)
        return tuple(d.fully_actuated(spec) for d in self.domains)

    # ------------------------------------------------------ constructors
    @classmethod
    def point_foot(
        cls,
        robot: RobotSpec | BipedModel,
        *,
        friction: float = DEFAULT_FRICTION,
        min_normal_force: float = DEFAULT_MIN_NORMAL_FORCE,
        clearance: float | None = DEFAULT_CLEARANCE,
    ) -> HybridGait:
        """Today's point-foot gait: one domain ``"single_support"`` on the stance foot
        ``feet[0]``, ended by the touchdown of the swing foot ``feet[1]``, an impact
        and a relabelling.

        Parameters
        ----------
        robot : RobotSpec or BipedModel
        friction, min_normal_force, clearance
            The domain's (:class:`Domain`).
        """
        spec = _robot(robot)
        stance, swing = (f.name for f in spec.feet)
        gait = cls(
            (Domain("single_support", (stance,), friction, min_normal_force, clearance),),
            (Guard("touchdown", (swing,)),),
            (Reset("impact", relabel=True),),
        )
        return gait.validate_against(spec)

    @classmethod
    def heel_toe(
        cls,
        robot: RobotSpec | BipedModel,
        *,
        heel: str = "st_heel",
        toe: str = "st_toe",
        friction: float = DEFAULT_FRICTION,
        min_normal_force: float = DEFAULT_MIN_NORMAL_FORCE,
        clearance: float | None = DEFAULT_CLEARANCE,
    ) -> HybridGait:
        """A foot that rolls from heel to toe: three domains.

        1. ``"flat"`` on ``(heel, toe)`` (anchored at the heel), until the heel
           lifts off (the centre of pressure reaches the toe); a release into
        2. ``"toe"`` on ``(toe,)``, until the swing heel (``heel``'s mirror)
           touches down; an impact into the swing heel, and the relabelling, into
        3. ``"heel"`` on ``(heel,)``, until the toe touches down (the foot lands
           flat); an impact into ``(heel, toe)``, back to ``"flat"``.

        The stance toe leaves the ground at the heel strike. With actuated joints
        throughout (ankles too) ``"flat"`` is fully actuated, ``"toe"`` and
        ``"heel"`` underactuated by one (:meth:`fully_actuated`).

        Parameters
        ----------
        robot : RobotSpec or BipedModel
        heel, toe : str
            The stance foot's heel and toe, two contact points of one link of the
            stance leg, the toe ahead of the heel (a larger ``normal``); the swing
            foot's are their mirror images (``robot.contact_mirror``). A heel and
            toe of the swing leg, or a toe not ahead of the heel, raise a
            ``ValueError`` naming them.
        friction, min_normal_force, clearance
            Every domain's (:class:`Domain`).
        """
        spec = _robot(robot)
        sw_heel, _ = _foot(spec, heel, toe)
        opts = (friction, min_normal_force, clearance)
        gait = cls(
            (
                Domain("flat", (heel, toe), *opts),
                Domain("toe", (toe,), *opts),
                Domain("heel", (heel,), *opts),
            ),
            (Guard("liftoff", (heel,)), Guard("touchdown", (sw_heel,)), Guard("touchdown", (toe,))),
            (Reset("release"), Reset("impact", relabel=True), Reset("impact")),
        )
        return gait.validate_against(spec)

    @classmethod
    def flat_foot(
        cls,
        robot: RobotSpec | BipedModel,
        *,
        heel: str = "st_heel",
        toe: str = "st_toe",
        friction: float = DEFAULT_FRICTION,
        min_normal_force: float = DEFAULT_MIN_NORMAL_FORCE,
        clearance: float | None = DEFAULT_CLEARANCE,
    ) -> HybridGait:
        """A foot that stays flat: one domain ``"flat"`` on ``(heel, toe)`` (anchored at
        the heel), until the swing foot's heel and toe touch down together (a sole
        strike); an impact into them, and the relabelling.

        Fully actuated throughout when every joint (the ankles too) is actuated,
        so that a fully actuated control law applies as it is.

        Parameters
        ----------
        robot : RobotSpec or BipedModel
        heel, toe : str
            The stance foot's heel and toe, two contact points of one link of the
            stance leg, the toe ahead of the heel (a larger ``normal``); the swing
            foot's are their mirror images (``robot.contact_mirror``). A heel and
            toe of the swing leg, or a toe not ahead of the heel, raise a
            ``ValueError`` naming them.
        friction, min_normal_force, clearance
            The domain's (:class:`Domain`).
        """
        spec = _robot(robot)
        sw_heel, sw_toe = _foot(spec, heel, toe)
        gait = cls(
            (Domain("flat", (heel, toe), friction, min_normal_force, clearance),),
            (Guard("touchdown", (sw_heel, sw_toe)),),
            (Reset("impact", relabel=True),),
        )
        return gait.validate_against(spec)

    # ----------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON: ``json.dumps(..., allow_nan=False)`` writes it), versioned:
        ``{"format": "gaitopt.hybrid", "version": 1, "domains": [...], "guards":
        [...], "resets": [...]}``."""
        return {
            "format": HYBRID_FORMAT,
            "version": HYBRID_FORMAT_VERSION,
            "domains": [d.to_dict() for d in self.domains],
            "guards": [g.to_dict() for g in self.guards],
            "resets": [r.to_dict() for r in self.resets],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HybridGait:
        """Inverse of :meth:`to_dict`.

        Strict: ``format`` and ``version`` must be this module's, unknown keys are
        refused at every level, every value has its type (a list, not a string or
        a dict; a number, not a string or a bool), and the cycle is checked as in
        :class:`HybridGait` (not against a robot: :meth:`validate_against`).

        Raises
        ------
        ValueError
            Naming the field (``domains[0].friction: must be ...``).
        """
        if not isinstance(data, Mapping):
            raise WrongType(
                f"hybrid gait: must be a mapping (a JSON object), got {type(data).__name__} "
                f"{show(data)}"
            )
        keys = ("format", "version", "domains", "guards", "resets")
        mapping_keys("hybrid gait", data, keys)
        missing = [k for k in keys if k not in data]
        if missing:
            raise ValueError(f"hybrid gait: missing required keys {missing}")
        if not isinstance(data["format"], str) or data["format"] != HYBRID_FORMAT:
            raise ValueError(f"format: must be {HYBRID_FORMAT!r}, got {show(data['format'])}")
        version = data["version"]
        if isinstance(version, bool) or not isinstance(version, int):
            raise WrongType(f"version: must be an integer, got {show(version)}")
        if version != HYBRID_FORMAT_VERSION:
            raise ValueError(
                f"version: {HYBRID_FORMAT} version {version} is not known (this gaitopt reads "
                f"version {HYBRID_FORMAT_VERSION})"
            )
        return cls(data["domains"], data["guards"], data["resets"])


def _foot(spec: RobotSpec, heel: Any, toe: Any) -> tuple[str, str]:
    """The swing heel and toe of a stance foot's ``heel`` and ``toe``, checked."""
    points = spec.contact_points
    for field, value in (("heel", heel), ("toe", toe)):
        _name(field, value, "a contact name")
        if value not in points:
            raise ValueError(
                f"{field}: unknown contact {value!r}; known contacts: {_listing(points)}"
            )
    if heel == toe:
        raise ValueError(f"toe: must differ from heel, got {toe!r} for both")
    if points[heel].link != points[toe].link:
        raise ValueError(
            f"toe: {toe!r} is on link {points[toe].link!r}, the heel {heel!r} on "
            f"{points[heel].link!r}; a foot's heel and toe are on one link"
        )
    mirror = spec.contact_mirror
    if mirror[heel] == heel:
        raise ValueError(
            f"heel: {heel!r} is on link {points[heel].link!r}, which is not on a leg (it is "
            f"its own mirror image); give the stance foot's heel and toe"
        )
    link = points[heel].link
    if link not in spec.legs[0]:
        raise ValueError(
            f"heel: {heel!r} and toe {toe!r} are on link {link!r} of the swing leg; give the "
            f"stance foot's heel and toe (on {spec.legs[0][0]!r}: "
            f"{mirror[heel]!r}, {mirror[toe]!r})"
        )
    ahead = (points[heel].normal or 0.0, points[toe].normal or 0.0)
    if not ahead[1] > ahead[0]:
        raise ValueError(
            f"toe: {toe!r} (normal {ahead[1]:g} m) is not ahead of the heel {heel!r} (normal "
            f"{ahead[0]:g} m): the toe must be ahead of the heel along the foot's forward "
            f"normal (a toe-first cycle is not a heel-toe or flat-foot cycle)"
        )
    return mirror[heel], mirror[toe]


def hybrid_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of :meth:`HybridGait.to_dict`'s plain data.

    Every field's type, range and default, unknown keys refused; the rules that
    span several fields (one guard and reset per domain, distinct names, the
    cycle's rules) and the robot's contact names are :class:`HybridGait`'s alone.

    Returns
    -------
    dict
        A fresh copy, read from the package data file ``hybrid.schema.json``
        (parsed as JSON; nothing is executed).
    """
    text = resources.files("gaitopt").joinpath(SCHEMA_FILE).read_text(encoding="utf-8")
    out: dict[str, Any] = json.loads(text)
    return out
