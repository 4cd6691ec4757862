"""Robot descriptions: planar trees of rigid links as plain, validated data.

A :class:`RobotSpec` is everything :func:`gaitopt.build_model` needs to derive
the equations of motion of a planar biped: links (length, mass, centre of
mass, inertia), how they attach to each other, which joints are actuated,
extra point masses, the two feet, gravity and the ground slope.

Geometry of a description
-------------------------
* Every link is a straight segment from its *proximal* joint to its *distal*
  end. ``com`` is the distance of its centre of mass from the proximal joint,
  measured along the segment, and ``inertia`` is its moment of inertia about
  that centre of mass (kg m^2).
* The tree has exactly one root link (``parent=None``). Every other link's
  proximal joint sits on its parent at ``offset`` metres from the parent's
  proximal joint (default: the parent's distal end). A revolute joint joins
  every link to its parent; ``actuated`` says whether a motor drives it.
* ``direction`` is the link's pose at zero angle: ``"down"`` hangs from its
  proximal joint (leg segments), ``"up"`` stands on it (a torso). With every
  angle zero the robot stands upright.
* ``feet`` are exactly two contact points; ``feet[0]`` is the stance foot and
  ``feet[1]`` the swing foot in the model's labelling. The *legs* are the links
  on the path from each foot to the point where the two paths meet (the hip).
  The two legs must have the same number of links, so that the impact map can
  relabel them.

Descriptions load from and save to TOML or JSON; loading parses plain data and
never executes code. :func:`robot_schema` returns the JSON Schema (draft
2020-12) of a description's plain data, the file ``robot.schema.json`` shipped
beside this module; the checks that span several fields (a centre of mass
within its link, one root, known parents, legs of equal length) are the
dataclasses' alone.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import stat
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from .._util import atomic
from .._util.validate import WrongType, boolean, check_depth, is_number, number, show

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10: the standard library's backport
    import tomli as tomllib

__all__ = [
    "Contact",
    "Link",
    "PointMass",
    "RobotSpec",
    "load_robot",
    "robot_schema",
]

Direction = Literal["down", "up"]

_SLOPE_LIMIT = math.pi / 4


#: Most bytes of a robot description file.
MAX_FILE_BYTES = 10 * 1024 * 1024
#: Deepest nesting of a robot description's plain data (the schema needs 3).
MAX_DEPTH = 8
#: Most links (and, separately, point masses) of a description.
MAX_LINKS = 100


def _check_number(field_name: str, value: Any, allowed: str = "") -> float:
    """``value`` as a float, or raise naming the field.

    A value that is not a real number (a string, a bool, ``None``) is rejected,
    not converted (the house rule of :mod:`gaitopt._util.validate`; the message
    says "real number" as it always has, and ``allowed`` the range).
    """
    if not is_number(value):
        extra = f" {allowed}" if allowed else ""
        raise WrongType(f"{field_name}: must be a real number{extra}, got {show(value)}")
    if not math.isfinite(float(value) if abs(value) < 1e308 else math.inf):
        extra = f" ({allowed})" if allowed else ""
        raise ValueError(f"{field_name}: must be finite{extra}, got {show(value)}")
    return number(field_name, value)


#: Largest distance of a point from its link's line, m.
MAX_NORMAL = 100.0


def _normal(field_name: str, value: Any) -> float:
    """A distance from a link's line, m, in [-MAX_NORMAL, MAX_NORMAL]."""
    allowed = f"in [-{MAX_NORMAL:g}, {MAX_NORMAL:g}] m or None"
    out = _check_number(field_name, value, allowed)
    if abs(out) > MAX_NORMAL:
        raise ValueError(f"{field_name}: must lie {allowed}, got {out}")
    return out


#: A name: an ASCII letter, then ASCII letters and digits in words joined by single
#: underscores (names become C symbols of the generated code, which allow no more).
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9]*(?:_[A-Za-z0-9]+)*")


def _check_name(field_name: str, value: Any) -> str:
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise ValueError(
            f"{field_name}: must be a non-empty identifier (an ASCII letter, then letters, "
            f"digits and single underscores, not ending in one), got {show(value)}"
        )
    return value


@dataclass(frozen=True)
class Link:
    """One rigid link of a planar tree.

    Parameters
    ----------
    name : str
        Unique identifier of the link.
    length : float
        Distance from the proximal joint to the distal end, m; must be > 0.
    mass : float
        Mass, kg; must be >= 0.
    com : float
        Distance of the centre of mass from the proximal joint along the link,
        m; must lie in [0, length].
    inertia : float
        Moment of inertia about the centre of mass, kg m^2; must be >= 0.
    parent : str or None
        Name of the parent link; ``None`` for the root link.
    offset : float or None
        Where the proximal joint sits on the parent, m from the parent's
        proximal joint, in [0, parent length]. ``None`` means the parent's
        distal end. Ignored (must be ``None``) for the root.
    direction : {"down", "up"}
        Pose at zero angle: hanging from (``"down"``) or standing on
        (``"up"``) the proximal joint.
    actuated : bool
        Whether a motor drives the joint to the parent. Must be ``False`` for
        the root, which has no joint (point-foot contact is unactuated).
    joint : str or None
        Name of the joint to the parent (default ``"<name>_joint"``), used for
        the model's input names and joint points.
    com_normal : float or None
        Distance of the centre of mass from the link's line, m, along the
        link's normal that points forward (+x) when the link is at zero
        angle; ``None`` (the default) means 0, the centre of mass on the line.
        Within [-100, 100] m. An imported URDF link whose centre of mass is off
        the line between its joints sets it.
    """

    name: str
    length: float
    mass: float
    com: float
    inertia: float = 0.0
    parent: str | None = None
    offset: float | None = None
    direction: Direction = "down"
    actuated: bool = True
    joint: str | None = None
    com_normal: float | None = None

    def __post_init__(self) -> None:
        name = _check_name("links[].name", self.name)
        where = f"links['{name}']"
        set_ = object.__setattr__
        allowed = {"length": "> 0 m", "mass": ">= 0 kg", "com": "in [0, length] m"}
        for attr in ("length", "mass", "com", "inertia"):
            set_(
                self,
                attr,
                _check_number(
                    f"{where}.{attr}", getattr(self, attr), allowed.get(attr, ">= 0 kg m^2")
                ),
            )
        if self.length <= 0.0:
            raise ValueError(f"{where}.length: must be > 0 m, got {self.length}")
        if self.mass < 0.0:
            raise ValueError(f"{where}.mass: must be >= 0 kg, got {self.mass}")
        if self.inertia < 0.0:
            raise ValueError(f"{where}.inertia: must be >= 0 kg m^2, got {self.inertia}")
        if not 0.0 <= self.com <= self.length:
            raise ValueError(
                f"{where}.com: must lie in [0, length] = [0, {self.length}] m, got {self.com}"
            )
        if not isinstance(self.direction, str) or self.direction not in ("down", "up"):
            raise ValueError(
                f"{where}.direction: must be 'down' or 'up', got {show(self.direction)}"
            )
        if self.parent is not None:
            _check_name(f"{where}.parent", self.parent)
        if self.offset is not None:
            set_(
                self,
                "offset",
                _check_number(f"{where}.offset", self.offset, "in [0, parent length] m or None"),
            )
            if self.parent is None:
                raise ValueError(f"{where}.offset: the root link (parent=None) takes no offset")
        set_(self, "actuated", boolean(f"{where}.actuated", self.actuated))
        if self.parent is None and self.actuated:
            set_(self, "actuated", False)
        if self.joint is None:
            set_(self, "joint", f"{name}_joint")
        else:
            _check_name(f"{where}.joint", self.joint)
        if self.com_normal is not None:
            set_(self, "com_normal", _normal(f"{where}.com_normal", self.com_normal))


@dataclass(frozen=True)
class PointMass:
    """A point mass fixed on a link (for example a compass gait's hip mass).

    Parameters
    ----------
    name : str
        Unique identifier.
    link : str
        The link that carries it.
    distance : float
        Distance from the link's proximal joint along the link, m, in
        [0, link length].
    mass : float
        Mass, kg; must be > 0.
    """

    name: str
    link: str
    distance: float
    mass: float

    def __post_init__(self) -> None:
        name = _check_name("point_masses[].name", self.name)
        where = f"point_masses['{name}']"
        _check_name(f"{where}.link", self.link)
        object.__setattr__(
            self,
            "distance",
            _check_number(f"{where}.distance", self.distance, "in [0, link length] m"),
        )
        object.__setattr__(self, "mass", _check_number(f"{where}.mass", self.mass, "> 0 kg"))
        if self.mass <= 0.0:
            raise ValueError(f"{where}.mass: must be > 0 kg, got {self.mass}")


@dataclass(frozen=True)
class Contact:
    """A named contact point (a point foot) on a link.

    Parameters
    ----------
    name : str
        Unique identifier.
    link : str
        The link that carries it.
    distance : float or None
        Distance from the link's proximal joint, m, in [0, link length];
        ``None`` means the distal end.
    normal : float or None
        Distance from the link's line, m, along the link's normal that points
        forward (+x) when the link is at zero angle (a toe ahead of the
        ankle, for example); ``None`` (the default) means 0, on the line.
        Within [-100, 100] m.
    """

    name: str
    link: str
    distance: float | None = None
    normal: float | None = None

    def __post_init__(self) -> None:
        name = _check_name("feet[].name", self.name)
        _check_name(f"feet['{name}'].link", self.link)
        if self.distance is not None:
            object.__setattr__(
                self,
                "distance",
                _check_number(
                    f"feet['{name}'].distance", self.distance, "in [0, link length] m or None"
                ),
            )
        if self.normal is not None:
            object.__setattr__(self, "normal", _normal(f"feet['{name}'].normal", self.normal))


def _in_list(exc: ValueError, field_name: str) -> ValueError:
    """A :class:`Contact`'s own error (which names its field as ``feet[...]``) naming the
    list the contact is an entry of instead (``contacts['st_heel'].distance: ...``)."""
    text = str(exc)
    if text.startswith("feet["):
        text = field_name + text[len("feet") :]
    return type(exc)(text)


def _as_tuple(items: Iterable[Any], kind: type, field_name: str) -> tuple[Any, ...]:
    """``items`` (a list or tuple of ``kind`` or of tables of its fields) as a tuple.

    A dict, a set or a string is refused: iterating it would use its keys, an
    arbitrary order or its characters.
    """
    if not isinstance(items, (list, tuple)):
        raise WrongType(
            f"{field_name}: must be a list of {kind.__name__} (or of tables), got "
            f"{type(items).__name__} {show(items)}"
        )
    if len(items) > MAX_LINKS:
        raise ValueError(f"{field_name}: at most {MAX_LINKS} entries, got {len(items)}")
    out = []
    fields = dataclasses.fields(kind)
    known = {f.name for f in fields}
    required = [
        f.name
        for f in fields
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    for i, item in enumerate(items):
        if isinstance(item, kind):
            out.append(item)
        elif isinstance(item, Mapping):
            bad = [k for k in item if not isinstance(k, str)]
            if bad:
                raise ValueError(f"{field_name}[{i}]: keys must be strings, got {show(bad[0])}")
            unknown = sorted(set(item) - known)
            if unknown:
                raise ValueError(
                    f"{field_name}[{i}]: unknown keys {unknown}; allowed: {sorted(known)}"
                )
            missing = [k for k in required if k not in item]
            if missing:
                raise ValueError(
                    f"{field_name}[{i}]: missing required keys {missing} (required: {required})"
                )
            try:
                out.append(kind(**item))
            except ValueError as exc:
                if kind is not Contact or field_name == "feet":
                    raise
                raise _in_list(exc, field_name) from None
        else:
            raise WrongType(
                f"{field_name}[{i}]: expected {kind.__name__} or a table, got {show(item)}"
            )
    return tuple(out)


@dataclass(frozen=True)
class RobotSpec:
    """A planar biped: a tree of links, two point feet, gravity and ground slope.

    Parameters
    ----------
    name : str
        Identifier of the robot.
    links : sequence of Link
        The links; exactly one is the root (``parent=None``).
    feet : sequence of Contact
        Exactly two feet: ``feet[0]`` is the stance foot, ``feet[1]`` the swing
        foot, in the model's labelling. They are the feet's reference points:
        the point that is pinned in single support on a point foot.
    contacts : sequence of Contact
        Further named contact points (for example the heel and toe of each
        foot), which contact domains may put on the ground. Every contact on a
        leg link needs its mirror image, a contact at the same ``distance``
        and ``normal`` on the mirrored link of the other leg, so that the
        relabelling maps contact sets to contact sets. No two contact points
        (the feet included) may be at one place on one link. Empty by default.
    point_masses : sequence of PointMass
        Extra point masses.
    g : float
        Gravitational acceleration, m/s^2, > 0.
    slope : float
        Ground slope, rad, in (-pi/4, pi/4); positive is downhill in the
        walking direction (+x).
    source : str
        Free text: where the numbers come from.

    Raises
    ------
    ValueError
        On any invalid field; the message names the field and the allowed
        range.
    """

    name: str
    links: tuple[Link, ...]
    feet: tuple[Contact, ...]
    point_masses: tuple[PointMass, ...] = ()
    g: float = 9.81
    slope: float = 0.0
    source: str = ""
    contacts: tuple[Contact, ...] = ()
    _legs: tuple[tuple[str, ...], tuple[str, ...]] = field(
        default=((), ()), init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        _check_name("name", self.name)
        set_(self, "links", _as_tuple(self.links, Link, "links"))
        set_(self, "feet", _as_tuple(self.feet, Contact, "feet"))
        set_(self, "point_masses", _as_tuple(self.point_masses, PointMass, "point_masses"))
        set_(self, "contacts", _as_tuple(self.contacts, Contact, "contacts"))
        set_(self, "g", _check_number("g", self.g, "> 0 m/s^2"))
        set_(self, "slope", _check_number("slope", self.slope, "in (-pi/4, pi/4) rad"))
        if not isinstance(self.source, str):
            raise WrongType(f"source: must be a string, got {show(self.source)}")
        if self.g <= 0.0:
            raise ValueError(f"g: must be > 0 m/s^2, got {self.g}")
        if not -_SLOPE_LIMIT < self.slope < _SLOPE_LIMIT:
            raise ValueError(f"slope: must lie in (-pi/4, pi/4) rad, got {self.slope}")
        self._check_tree()
        self._check_attachments()
        set_(self, "_legs", self._derive_legs())
        self._check_contacts()

    # ------------------------------------------------------------------ checks
    def _check_tree(self) -> None:
        if not self.links:
            raise ValueError("links: need at least one link")
        names = [link.name for link in self.links]
        seen: set[str] = set()
        for n in names:
            if n in seen:
                raise ValueError(f"links: duplicate link name {n!r}")
            seen.add(n)
        by_name = self.link_map
        roots = [link.name for link in self.links if link.parent is None]
        if len(roots) != 1:
            raise ValueError(
                f"links: exactly one link must have parent=None (the root), got {len(roots)}: "
                f"{roots}"
            )
        for link in self.links:
            if link.parent is not None and link.parent not in by_name:
                raise ValueError(
                    f"links['{link.name}'].parent: unknown link {link.parent!r}; "
                    f"known links: {names}"
                )
        for link in self.links:
            visited = {link.name}
            cur = link
            while cur.parent is not None:
                if cur.parent in visited:
                    raise ValueError(
                        f"links['{link.name}'].parent: the parent chain has a cycle through "
                        f"{cur.parent!r}"
                    )
                visited.add(cur.parent)
                cur = by_name[cur.parent]
        joints = [link.joint for link in self.links if link.parent is not None]
        if len(set(joints)) != len(joints):
            raise ValueError(f"links[].joint: joint names must be unique, got {joints}")

    def _check_attachments(self) -> None:
        by_name = self.link_map
        for link in self.links:
            if link.parent is not None and link.offset is not None:
                plen = by_name[link.parent].length
                if not 0.0 <= link.offset <= plen:
                    raise ValueError(
                        f"links['{link.name}'].offset: must lie in [0, {plen}] m (the parent "
                        f"{link.parent!r}'s length), got {link.offset}"
                    )
        names = set()
        for pm in self.point_masses:
            if pm.name in names:
                raise ValueError(f"point_masses: duplicate name {pm.name!r}")
            names.add(pm.name)
            if pm.link not in by_name:
                raise ValueError(
                    f"point_masses['{pm.name}'].link: unknown link {pm.link!r}; "
                    f"known links: {list(by_name)}"
                )
            plen = by_name[pm.link].length
            if not 0.0 <= pm.distance <= plen:
                raise ValueError(
                    f"point_masses['{pm.name}'].distance: must lie in [0, {plen}] m, "
                    f"got {pm.distance}"
                )
        carried = {pm.link for pm in self.point_masses}
        for link in self.links:
            if link.mass == 0.0 and link.inertia == 0.0 and link.name not in carried:
                raise ValueError(
                    f"links['{link.name}']: has no inertia at all (mass = 0, inertia = 0 and no "
                    f"point mass on it); need mass > 0 or inertia > 0"
                )
        if len(self.feet) != 2:
            raise ValueError(
                f"feet: need exactly 2 contact points (stance foot, swing foot), got "
                f"{len(self.feet)}"
            )
        if self.feet[0].name == self.feet[1].name:
            raise ValueError(f"feet: duplicate name {self.feet[0].name!r}")
        for foot in self.feet:
            if foot.link not in by_name:
                raise ValueError(
                    f"feet['{foot.name}'].link: unknown link {foot.link!r}; "
                    f"known links: {list(by_name)}"
                )
            plen = by_name[foot.link].length
            if foot.distance is not None and not 0.0 <= foot.distance <= plen:
                raise ValueError(
                    f"feet['{foot.name}'].distance: must lie in [0, {plen}] m, got {foot.distance}"
                )

    def _check_contacts(self) -> None:
        by_name = self.link_map
        taken = {f.name for f in self.feet}
        reserved = {"stance_foot", "swing_foot", "hip", "com"}
        reserved |= {f"{lk.name}_{s}" for lk in self.links for s in ("com", "end")}
        reserved |= {str(lk.joint) for lk in self.links if lk.parent is not None}
        reserved |= {pm.name for pm in self.point_masses}
        for i, c in enumerate(self.contacts):
            where = f"contacts['{c.name}']"
            if c.name in taken:
                raise ValueError(f"contacts[{i}].name: duplicate contact name {c.name!r}")
            if c.name in reserved:
                raise ValueError(
                    f"contacts[{i}].name: {c.name!r} is already a point of the model (a foot, "
                    f"joint, point mass, hip, com, <link>_com or <link>_end); choose another"
                )
            taken.add(c.name)
            if c.link not in by_name:
                raise ValueError(
                    f"{where}.link: unknown link {c.link!r}; known links: {list(by_name)}"
                )
            plen = by_name[c.link].length
            if c.distance is not None and not 0.0 <= c.distance <= plen:
                raise ValueError(f"{where}.distance: must lie in [0, {plen}] m, got {c.distance}")
        seen: dict[tuple[str, float, float], Contact] = {}
        for c in (*self.feet, *self.contacts):
            at = self._place(c)
            other = seen.setdefault((c.link, *at), c)
            if other is not c:
                kind = "foot" if any(other is f for f in self.feet) else "contact"
                raise ValueError(
                    f"contacts['{c.name}']: at the same place as the {kind} {other.name!r} on "
                    f"link {c.link!r} (distance {at[0]:g} m, normal {at[1]:g} m); two contact "
                    f"points at one place would be one point with two names"
                )
        mirror = self.mirror
        for c in self.contacts:
            if mirror[c.link] == c.link:
                continue
            if self.contact_mirror_of(c) is None:
                raise ValueError(
                    f"contacts['{c.name}']: has no mirror image: no contact on link "
                    f"{mirror[c.link]!r} at distance {c.distance} and normal {c.normal} (every "
                    f"contact on a leg needs one on the other leg, for the relabelling)"
                )

    def contact_mirror_of(self, contact: Contact) -> Contact | None:
        """The contact (among :attr:`feet` and :attr:`contacts`) that is ``contact``'s
        mirror image: the same place on the mirrored link; ``None`` if there is none."""
        target = self.mirror[contact.link]
        for c in (*self.feet, *self.contacts):
            if c.link == target and self._place(c) == self._place(contact):
                return c
        return None

    def _place(self, c: Contact) -> tuple[float, float]:
        """A contact's place on its link, (distance, normal), rounded to 1e-12 m."""
        d = self.link_map[c.link].length if c.distance is None else c.distance
        return (round(d, 12), round(c.normal or 0.0, 12))

    @property
    def contact_points(self) -> dict[str, Contact]:
        """Every named contact point: the two feet, then :attr:`contacts`, by name."""
        return {c.name: c for c in (*self.feet, *self.contacts)}

    @property
    def contact_mirror(self) -> dict[str, str]:
        """The relabelling of contact points: each contact's name mapped to its mirror's."""
        out: dict[str, str] = {}
        for c in (*self.feet, *self.contacts):
            m = self.contact_mirror_of(c)
            out[c.name] = c.name if m is None else m.name
        out[self.feet[0].name] = self.feet[1].name
        out[self.feet[1].name] = self.feet[0].name
        return out

    # --------------------------------------------------------------- topology
    def _point_key(self, link_name: str, s: float) -> tuple[str, float]:
        """Canonical key of the point at distance ``s`` along ``link_name``."""
        by_name = self.link_map
        tol = 1e-12
        while True:
            link = by_name[link_name]
            if abs(s) > tol * max(1.0, link.length):
                return (link_name, round(s, 12))
            if link.parent is None:
                return ("<root>", 0.0)
            parent = by_name[link.parent]
            s = parent.length if link.offset is None else link.offset
            link_name = parent.name

    def _foot_path(self, foot: Contact) -> list[tuple[str, tuple[str, float]]]:
        """Links from a foot up to the root, each with its proximal point's key."""
        by_name = self.link_map
        path = []
        link = by_name[foot.link]
        while True:
            path.append((link.name, self._point_key(link.name, 0.0)))
            if link.parent is None:
                return path
            link = by_name[link.parent]

    def _derive_legs(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        path1 = self._foot_path(self.feet[0])
        path2 = self._foot_path(self.feet[1])
        foot_keys = [
            (
                self._point_key(
                    f.link, self.link_map[f.link].length if f.distance is None else f.distance
                ),
                round(f.normal or 0.0, 12),
            )
            for f in self.feet
        ]
        if foot_keys[0] == foot_keys[1]:
            raise ValueError("feet: the two feet are the same point of the robot")
        # The hip is the first proximal point on foot 1's path that foot 2's path reaches.
        points2 = [key for _, key in path2]
        legs: list[list[str]] = [[], []]
        hip = None
        for name, key in path1:
            legs[0].append(name)
            if key in points2:
                hip = key
                break
        if hip is None:  # pragma: no cover - the root's proximal point is always shared
            raise ValueError("feet: the feet's paths to the root never meet")
        for name, key in path2:
            legs[1].append(name)
            if key == hip:
                break
        shared = set(legs[0]) & set(legs[1])
        if shared:
            raise ValueError(
                f"feet: the two legs share links {sorted(shared)}; each foot needs its own leg"
            )
        if len(legs[0]) != len(legs[1]):
            raise ValueError(
                f"feet: the leg of {self.feet[0].name!r} has {len(legs[0])} links {legs[0]} "
                f"but the leg of {self.feet[1].name!r} has {len(legs[1])} {legs[1]}; the leg "
                f"relabelling at impact needs legs with the same number of links"
            )
        return tuple(legs[0]), tuple(legs[1])

    # ------------------------------------------------------------- accessors
    @property
    def link_map(self) -> dict[str, Link]:
        """Links by name, in description order."""
        return {link.name: link for link in self.links}

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        """Names of the actuated joints, in link order: the order of the inputs ``u``
        (:attr:`gaitopt.BipedModel.input_names`)."""
        return tuple(str(lk.joint) for lk in self.links if lk.parent is not None and lk.actuated)

    @property
    def legs(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Link names of the stance and swing legs, each ordered from foot to hip."""
        return self._legs

    @property
    def mirror(self) -> dict[str, str]:
        """The leg relabelling: each link's name mapped to its mirror image."""
        out = {link.name: link.name for link in self.links}
        for a, b in zip(*self._legs, strict=False):
            out[a] = b
            out[b] = a
        return out

    @property
    def total_mass(self) -> float:
        """Sum of link and point masses, kg."""
        return sum(link.mass for link in self.links) + sum(pm.mass for pm in self.point_masses)

    @property
    def leg_length(self) -> float:
        """Hip-to-stance-foot distance with the stance leg straight (every angle zero), m."""
        by_name = self.link_map
        foot = self.feet[0]
        leg = self._legs[0]
        total = 0.0
        for i, name in enumerate(leg):
            link = by_name[name]
            if i == 0:
                total += link.length if foot.distance is None else foot.distance
            else:
                child = by_name[leg[i - 1]]
                total += link.length if child.offset is None else child.offset
        return math.hypot(total, foot.normal or 0.0)

    # --------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain-data dictionary (JSON/TOML friendly; ``None`` fields omitted)."""

        def clean(obj: Any) -> dict[str, Any]:
            return {k: v for k, v in dataclasses.asdict(obj).items() if v is not None}

        return {
            "name": self.name,
            "g": self.g,
            "slope": self.slope,
            "source": self.source,
            "links": [clean(link) for link in self.links],
            "feet": [clean(f) for f in self.feet],
            "point_masses": [clean(p) for p in self.point_masses],
            # Omitted when empty, so that the descriptions (and model hashes) of
            # robots without extra contacts are unchanged.
            **({"contacts": [clean(c) for c in self.contacts]} if self.contacts else {}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RobotSpec:
        """Build from :meth:`to_dict` output (validates every field)."""
        if not isinstance(data, Mapping):
            raise ValueError(
                f"robot description: expected a table/object, got {type(data).__name__}"
            )
        check_depth("robot description", data, MAX_DEPTH)
        allowed = {"name", "g", "slope", "source", "links", "feet", "point_masses", "contacts"}
        bad = [k for k in data if not isinstance(k, str)]
        if bad:
            raise ValueError(f"robot description: keys must be strings, got {show(bad[0])}")
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(
                f"robot description: unknown keys {unknown}; allowed: {sorted(allowed)}"
            )
        for key in ("name", "links", "feet"):
            if key not in data:
                raise ValueError(f"robot description: missing required key {key!r}")
        return cls(
            name=data["name"],
            links=data["links"],
            feet=data["feet"],
            point_masses=data.get("point_masses", ()),
            g=data.get("g", 9.81),
            slope=data.get("slope", 0.0),
            source=data.get("source", ""),
            contacts=data.get("contacts", ()),
        )

    def replace(self, **changes: Any) -> RobotSpec:
        """A copy with top-level fields changed (validated again)."""
        _check_changes("RobotSpec.replace", changes, self)
        return dataclasses.replace(self, **changes)

    def with_link(self, name: str, **changes: Any) -> RobotSpec:
        """A copy with one link's fields changed, e.g. ``with_link("torso", mass=6.0)``."""
        if not isinstance(name, str) or name not in self.link_map:
            raise ValueError(f"link: unknown link {show(name)}; known links: {list(self.link_map)}")
        _check_changes(f"links['{name}']", changes, self.link_map[name])
        links = tuple(
            dataclasses.replace(link, **changes) if link.name == name else link
            for link in self.links
        )
        return self.replace(links=links)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write to ``.toml`` or ``.json`` (chosen by suffix), atomically."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".json":
            text = json.dumps(self.to_dict(), indent=2) + "\n"
        elif suffix == ".toml":
            text = _to_toml(self.to_dict())
        else:
            raise ValueError(f"path: suffix must be .toml or .json, got {path.suffix!r}")
        atomic.write_text(path, text)
        return path


def _check_changes(where: str, changes: Mapping[str, Any], obj: Any) -> None:
    """Raise unless every key of ``changes`` is an init field of ``obj``'s dataclass."""
    known = sorted(f.name for f in dataclasses.fields(obj) if f.init)
    unknown = sorted(set(changes) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown fields {unknown}; allowed: {known}")


def read_description(path: Path) -> bytes:
    """The bytes of a robot description file: a regular file (not a pipe, a device or a
    folder, which could block or never end) of at most :data:`MAX_FILE_BYTES`."""
    if not stat.S_ISREG(os.stat(path).st_mode):
        raise ValueError(f"{path}: not a regular file")
    with open(path, "rb") as fh:
        raw = fh.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ValueError(
            f"{path}: too large for a robot description (more than {MAX_FILE_BYTES} bytes)"
        )
    return raw


def load_robot(path: str | os.PathLike[str], **urdf_options: Any) -> RobotSpec:
    """Read a robot description from a ``.toml``, ``.json`` or ``.urdf`` file.

    TOML and JSON files hold the plain data of :meth:`RobotSpec.to_dict`. A
    URDF is imported as a planar biped by :func:`gaitopt.model.urdf.import_urdf`
    (the optional ``urdf`` extra), which takes ``urdf_options`` (``contacts``,
    ``extra_contacts``, ``actuated``, ``lock``, ``torso``, ``asymmetric``,
    ``name``, ``g``).
    Loading never executes code.

    Raises
    ------
    ValueError
        Naming the file: a wrong suffix, a file over :data:`MAX_FILE_BYTES`,
        text that is not UTF-8, JSON, TOML or XML, data nested too deeply, or
        an invalid description (the message names the field or the element).
    OSError
        If the file cannot be read.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise WrongType(f"path: must be a str or os.PathLike, got {type(path).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".urdf":
        from .urdf import import_urdf

        return import_urdf(path, **urdf_options).robot
    if urdf_options:
        raise ValueError(f"{path}: options {sorted(urdf_options)} apply to URDF files only")
    if suffix not in (".json", ".toml"):
        raise ValueError(f"{path}: suffix must be .toml, .json or .urdf, got {path.suffix!r}")
    raw = read_description(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = json.loads(text) if suffix == ".json" else tomllib.loads(text)
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply to be a robot description") from None
    except ValueError as exc:  # json.JSONDecodeError, tomllib.TOMLDecodeError, int limits
        kind = "JSON" if suffix == ".json" else "TOML"
        raise ValueError(f"{path}: not valid {kind}: {exc}") from None
    try:
        return RobotSpec.from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


#: The JSON Schema of a description, package data beside this module.
SCHEMA_FILE = "robot.schema.json"


def robot_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a robot description's plain data.

    The schema of what :meth:`RobotSpec.to_dict` writes and
    :meth:`RobotSpec.from_dict` reads: every field's type, range, default and
    required-ness, with unknown keys refused. The checks that span several
    fields (``com`` within ``[0, length]``, offsets and distances within their
    link, one root, known parent links, no cycles, unique names, two legs with
    the same number of links) are :class:`RobotSpec`'s alone.

    Returns
    -------
    dict
        A fresh copy of the schema, read from the package data file
        ``robot.schema.json`` (parsed as JSON; nothing is executed).
    """
    text = resources.files("gaitopt.model").joinpath(SCHEMA_FILE).read_text(encoding="utf-8")
    out: dict[str, Any] = json.loads(text)
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        # JSON string escapes are a subset of TOML basic-string escapes.
        return json.dumps(value, ensure_ascii=False)
    raise TypeError(f"cannot write {value!r} to TOML")


def _to_toml(data: Mapping[str, Any]) -> str:
    """TOML for the flat schema of :meth:`RobotSpec.to_dict` (scalars + arrays of tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, list)]
    for key, items in data.items():
        if not isinstance(items, list):
            continue
        for item in items:
            lines.append("")
            lines.append(f"[[{key}]]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in item.items())
    return "\n".join(lines) + "\n"
