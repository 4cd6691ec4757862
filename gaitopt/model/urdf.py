"""Import a planar biped from a URDF file into a :class:`~gaitopt.model.robot.RobotSpec`.

The URDF is parsed by `yourdfpy <https://github.com/clemense/yourdfpy>`_ (the
optional ``urdf`` extra: ``pip install "gaitopt[urdf]"``) from an XML tree
that this module reads itself with a hardened parser: no DTD, no entities, no
network, no meshes. Loading a URDF never runs code and never opens another
file.

What is imported
----------------
The frames follow ROS (REP 103): in the root link's frame, ``x`` points
forward (the walking direction), ``z`` up and ``y`` to the robot's left, so
the sagittal plane is ``x``-``z`` and its normal is ``y``. At the URDF's zero
configuration:

* links joined by ``fixed`` joints are one rigid body: their masses, centres
  of mass and inertias are combined (massless frames, such as a foot or a
  sensor frame, are fine);
* every ``revolute`` or ``continuous`` joint must turn about ``+y`` or ``-y``
  (its axis, expressed in the root frame); a joint about another axis is
  refused unless it is locked (``lock``), and ``prismatic``, ``planar`` and
  ``floating`` joints are refused unless locked;
* the bodies must form a torso (the root body) carrying two legs, each a chain
  of bodies; both hips must sit at the same point of the sagittal plane;
* each body becomes one :class:`~gaitopt.model.robot.Link`: a segment from its
  proximal joint to the next joint down the leg (to the contact point, for the
  last body of a leg; to the farthest frame fixed to it, for the torso). Its
  mass and centre of mass are projected onto the sagittal plane, and its
  inertia is the moment about the ``y`` axis through the centre of mass; the
  centre of mass may lie off the segment (``com_normal``).

The model's angles are the absolute angles of these segments from the
vertical (see :mod:`gaitopt.model.biped`); :class:`URDFImport` maps them to
and from the URDF's joint positions.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import unicodedata
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util.validate import WrongType, boolean, show
from .robot import MAX_LINKS, Contact, Link, RobotSpec, read_description

__all__ = ["URDFImport", "URDFJoint", "import_urdf"]

#: Relative tolerance of the planarity and symmetry checks.
TOLERANCE = 1e-9
#: Significant digits kept of every imported number (so that mirror-image
#: legs give bit-identical links despite rounding in the transforms).
DIGITS = 12
#: Most ``<link>`` plus ``<joint>`` elements of a URDF.
MAX_ELEMENTS = 4 * MAX_LINKS

_EXTRA = 'URDF import needs the optional extra: pip install "gaitopt[urdf]" (yourdfpy)'
#: A number as URDF files write them (ASCII, no digit separators).
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
#: The numeric attributes of a joint's sub-elements (checked; yourdfpy would parse them).
_JOINT_NUMBERS = {
    "limit": ("lower", "upper", "effort", "velocity"),
    "dynamics": ("damping", "friction"),
    "safety_controller": ("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity"),
    "calibration": ("rising", "falling"),
}
#: The numeric attributes of geometry shapes, with their counts.
_SHAPE_NUMBERS = {
    "box": {"size": 3},
    "cylinder": {"radius": 1, "length": 1},
    "sphere": {"radius": 1},
    "mesh": {"scale": 3},
}
_SUPPORTED = ("revolute", "continuous")
_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


@dataclass(frozen=True)
class URDFJoint:
    """How one URDF joint maps onto the model's coordinates.

    The URDF joint position is ``sign * (q[child] - q[parent] - offset)``,
    where ``q`` are the model's absolute link angles.

    Parameters
    ----------
    name : str
        The URDF joint's name (the model's joint name, made an identifier).
    parent, child : str
        The model links it joins.
    sign : float
        ``+1`` if the joint turns about ``+y``, ``-1`` about ``-y``; the URDF
        torque is ``sign`` times the model's input.
    offset : float
        ``q[child] - q[parent]`` at the URDF's zero position, rad.
    actuated : bool
        Whether it is one of the model's inputs.
    """

    name: str
    parent: str
    child: str
    sign: float
    offset: float
    actuated: bool


@dataclass(frozen=True)
class URDFImport:
    """A URDF imported as a planar biped: the robot and its map to the URDF.

    Parameters
    ----------
    robot : RobotSpec
        The robot description, ready for :func:`gaitopt.build_model`.
    joints : tuple of URDFJoint
        The URDF's moving joints, in the model's link order of their children.
    angles_at_zero : dict
        Each model link's absolute angle at the URDF's zero configuration with
        the root upright, rad.
    bodies : dict
        Each model link's URDF links (the rigid body it merges).
    locked : dict
        The locked joints and the positions they are locked at (rad or m).
    file : str
        The file imported.
    """

    robot: RobotSpec
    joints: tuple[URDFJoint, ...]
    angles_at_zero: Mapping[str, float]
    bodies: Mapping[str, tuple[str, ...]]
    locked: Mapping[str, float] = field(default_factory=dict)
    file: str = ""

    def to_urdf(self, q: Sequence[float]) -> tuple[float, dict[str, float]]:
        """The URDF configuration of the model's angles ``q``.

        Returns
        -------
        root_pitch : float
            The root link's rotation about ``+y`` from upright, rad.
        positions : dict
            Each moving joint's URDF position, rad.
        """
        qa = _angles(q, self.robot)
        idx = {link.name: i for i, link in enumerate(self.robot.links)}
        root = next(link.name for link in self.robot.links if link.parent is None)
        pitch = float(qa[idx[root]] - self.angles_at_zero[root])
        out = {
            j.name: float(j.sign * (qa[idx[j.child]] - qa[idx[j.parent]] - j.offset))
            for j in self.joints
        }
        return pitch, out

    def from_urdf(self, root_pitch: float, positions: Mapping[str, float]) -> np.ndarray:
        """The model's angles of a URDF configuration (the inverse of :meth:`to_urdf`)."""
        links = self.robot.links
        idx = {link.name: i for i, link in enumerate(links)}
        missing = sorted({j.name for j in self.joints} - set(positions))
        if missing:
            raise ValueError(f"positions: missing joints {missing}")
        by_child = {j.child: j for j in self.joints}
        q = np.zeros(len(links))
        root = next(link.name for link in links if link.parent is None)
        q[idx[root]] = float(root_pitch) + self.angles_at_zero[root]
        done = {root}
        while len(done) < len(links):
            for link in links:
                if link.name in done or link.parent not in done:
                    continue
                j = by_child[link.name]
                q[idx[link.name]] = q[idx[link.parent]] + j.offset + j.sign * positions[j.name]
                done.add(link.name)
        return q

    def summary(self) -> str:
        """The coordinate map as text, one line per joint."""
        lines = [f"{self.robot.name}: imported from {self.file}"]
        for name, parts in self.bodies.items():
            zero = self.angles_at_zero[name]
            lines.append(
                f"  link {name}: URDF links {', '.join(parts)}; angle at zero {zero + 0.0:+.6g} rad"
            )
        for j in self.joints:
            shift = (
                f" - {j.offset:.6g}" if j.offset > 0 else f" + {-j.offset:.6g}" if j.offset else ""
            )
            lines.append(
                f"  joint {j.name} = {'' if j.sign > 0 else '-'}(q[{j.child}] - q[{j.parent}]"
                f"{shift}){'' if j.actuated else ' (passive)'}"
            )
        for name, value in self.locked.items():
            lines.append(f"  locked {name} at {value:g}")
        for c in self.robot.contacts:
            lines.append(
                f"  contact {c.name} on link {c.link}: "
                f"{'at its end' if c.distance is None else f'{c.distance:.6g} m along it'}"
                f"{'' if not c.normal else f', {c.normal:+.6g} m off its line'}"
            )
        return "\n".join(lines)


def _angles(q: Sequence[float], robot: RobotSpec) -> np.ndarray:
    qa = np.asarray(q, dtype=float).ravel()
    if qa.shape != (len(robot.links),):
        raise ValueError(f"q: expected {len(robot.links)} angles, got shape {np.shape(q)}")
    return qa


# ----------------------------------------------------------------- reading
class _Fail(ValueError):
    """A URDF that cannot be imported; the message names the element."""


def _parse_xml(path: Path, raw: bytes) -> Any:
    """The XML root element of ``raw``, parsed without DTDs, entities or network."""
    try:
        from lxml import etree
    except ImportError:
        raise _Fail(_EXTRA) from None

    parser = etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=False,
        remove_comments=True,
        remove_pis=True,
    )
    try:
        root = etree.fromstring(raw, parser=parser)
    except etree.XMLSyntaxError as exc:
        raise _Fail(f"not valid XML: {exc}") from None
    tree = root.getroottree()
    if tree.docinfo.doctype or tree.docinfo.internalDTD is not None:
        raise _Fail("a URDF may not carry a DOCTYPE or DTD (entities are not read)")
    if not isinstance(root.tag, str) or root.tag != "robot":
        raise _Fail(f"the root element must be <robot>, got <{root.tag}>")
    return root


def _floats(where: str, text: Any, n: int) -> np.ndarray:
    """``n`` finite numbers from an attribute's text."""
    what = f"{n} finite number{'s' if n > 1 else ''}"
    if not isinstance(text, str):
        raise _Fail(f"{where}: expected {what}, got nothing")
    parts = text.split()
    if len(parts) != n or not all(_NUMBER.fullmatch(p) for p in parts):
        raise _Fail(f"{where}: expected {what}, got {show(text)}")
    values = np.array([float(p) for p in parts])
    if not np.all(np.isfinite(values)):
        raise _Fail(f"{where}: expected {what}, got {show(text)}")
    return values


def _check_elements(root: Any) -> None:
    """Check what yourdfpy would silently default: names, required children, numbers."""
    links = root.findall("link")
    joints = root.findall("joint")
    if len(links) + len(joints) > MAX_ELEMENTS:
        raise _Fail(f"too many elements for a planar biped (more than {MAX_ELEMENTS})")
    if not links:
        raise _Fail("<robot> has no <link>")
    seen: set[str] = set()
    for kind, elems in (("link", links), ("joint", joints)):
        for el in elems:
            name = el.get("name")
            if not name:
                raise _Fail(f"a <{kind}> (line {el.sourceline}) has no name")
            key = f"{kind}:{name}"
            if key in seen:
                raise _Fail(f"<{kind} name={name!r}>: duplicate name")
            seen.add(key)
    for el in links:
        where = f"<link name={el.get('name')!r}>"
        inertials = el.findall("inertial")
        if len(inertials) > 1:
            raise _Fail(f"{where}: more than one <inertial>")
        for inertial in inertials:
            mass = inertial.find("mass")
            if mass is None or mass.get("value") is None:
                raise _Fail(f"{where}: <inertial> needs <mass value=...>")
            m = _floats(f"{where} <mass value>", mass.get("value"), 1)[0]
            if m < 0:
                raise _Fail(f"{where} <mass value>: must be >= 0 kg, got {m:g}")
            inertia = inertial.find("inertia")
            if inertia is None:
                raise _Fail(f"{where}: <inertial> needs <inertia ixx= ixy= ixz= iyy= iyz= izz=>")
            for attr in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if inertia.get(attr) is None:
                    raise _Fail(f"{where} <inertia>: missing attribute {attr!r}")
                _floats(f"{where} <inertia {attr}>", inertia.get(attr), 1)
            _check_origin(f"{where} <inertial>", inertial.find("origin"))
    for el in joints:
        where = f"<joint name={el.get('name')!r}>"
        kind = el.get("type")
        if kind not in _TYPES:
            raise _Fail(f"{where}: type must be one of {list(_TYPES)}, got {show(kind)}")
        for tag in ("parent", "child"):
            sub = el.find(tag)
            if sub is None or not sub.get("link"):
                raise _Fail(f"{where}: needs <{tag} link=...>")
        _check_origin(where, el.find("origin"))
        axis = el.find("axis")
        if axis is not None:
            a = _floats(f"{where} <axis xyz>", axis.get("xyz"), 3)
            if np.linalg.norm(a) < 1e-12:
                raise _Fail(f"{where} <axis xyz>: must not be zero")
        if el.find("mimic") is not None:
            raise _Fail(f"{where}: <mimic> joints are not supported; lock or remove it")
        for tag, attrs in _JOINT_NUMBERS.items():
            for sub in el.findall(tag):
                for attr in attrs:
                    if sub.get(attr) is not None:
                        _floats(f"{where} <{tag} {attr}>", sub.get(attr), 1)
    for el in links:
        where = f"<link name={el.get('name')!r}>"
        for kind in ("visual", "collision"):
            for part in el.findall(kind):
                _check_origin(f"{where} <{kind}>", part.find("origin"))
                geometry = part.find("geometry")
                for shape in [] if geometry is None else list(geometry):
                    for attr, n in _SHAPE_NUMBERS.get(shape.tag, {}).items():
                        if shape.get(attr) is not None:
                            _floats(f"{where} <{kind}> <{shape.tag} {attr}>", shape.get(attr), n)


def _check_origin(where: str, origin: Any) -> None:
    if origin is None:
        return
    for attr in ("xyz", "rpy"):
        if origin.get(attr) is not None:
            _floats(f"{where} <origin {attr}>", origin.get(attr), 3)


def _parse_robot(root: Any) -> Any:
    """yourdfpy's ``Robot`` of a checked XML tree (no meshes, no scene graph)."""
    try:
        from yourdfpy import URDF
    except ImportError:
        raise _Fail(_EXTRA) from None
    try:
        robot = URDF._parse_robot(xml_element=root)
    except (KeyError, AttributeError, ValueError, TypeError) as exc:
        raise _Fail(f"not a URDF yourdfpy can read: {type(exc).__name__}: {exc}") from None
    return robot


# --------------------------------------------------------------- geometry
def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` about the unit vector ``axis`` (Rodrigues)."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def _identifier(name: str) -> str:
    """``name`` as a robot-file name: ASCII letters and digits in words joined by single
    underscores, starting with a letter (accents dropped, other characters as underscores)."""
    ascii_text = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode()
    words = [w for w in re.split(r"[^A-Za-z0-9]+", ascii_text) if w]
    out = "_".join(words)
    if not out or not out[0].isalpha():
        out = "x_" + out if out else "x"
    return out


def _round(x: float, scale: float = 1.0) -> float:
    if abs(x) <= TOLERANCE * scale:
        return 0.0
    return float(f"{x:.{DIGITS}g}")


@dataclass
class _Body:
    """A rigid body: URDF links joined by fixed (or locked) joints."""

    anchor: str
    links: list[str]
    joint: Any = None  # the moving joint to the parent body (None at the root)
    parent: str | None = None
    children: list[str] = field(default_factory=list)
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia_yy: float = 0.0


def _points(option: str, points: Any) -> list[tuple[str, np.ndarray]]:
    """The contact points of option ``option``: each a frame name (its origin) or
    ``(link, (x, y, z))``, as ``(frame, point in that frame)``."""
    out = []
    for i, c in enumerate(points):
        if isinstance(c, str):
            out.append((c, np.zeros(3)))
        elif (
            isinstance(c, Sequence)
            and len(c) == 2
            and isinstance(c[0], str)
            and isinstance(c[1], Sequence)
            and len(c[1]) == 3
            and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in c[1]
            )
        ):
            out.append((c[0], np.asarray(c[1], dtype=float)))
        else:
            raise WrongType(
                f"{option}[{i}]: must be a URDF link name or (link, (x, y, z)), got {show(c)}"
            )
    return out


def _options(
    contacts: Any,
    actuated: Any,
    lock: Any,
    asymmetric: Any,
    torso: Any,
    name: Any,
    extra_contacts: Any = None,
) -> tuple[Any, Any, dict[str, float], bool, Any, Any, list[tuple[str, np.ndarray]]]:
    extra: list[tuple[str, np.ndarray]] = []
    if extra_contacts is not None:
        if isinstance(extra_contacts, (str, bytes)) or not isinstance(extra_contacts, Sequence):
            raise WrongType(
                f"extra_contacts: must be a list of frame names or (link, (x, y, z)) points, "
                f"got {show(extra_contacts)}"
            )
        if len(extra_contacts) > MAX_LINKS:
            raise ValueError(
                f"extra_contacts: at most {MAX_LINKS} entries, got {len(extra_contacts)}"
            )
        extra = _points("extra_contacts", extra_contacts)
    if contacts is not None:
        if isinstance(contacts, (str, bytes)) or not isinstance(contacts, Sequence):
            raise WrongType(
                f"contacts: must be a pair (stance, swing) of frame names or (link, (x, y, z)) "
                f"points, got {show(contacts)}"
            )
        if len(contacts) != 2:
            raise ValueError(f"contacts: need exactly 2 (stance, swing), got {len(contacts)}")
    if actuated is not None:
        if isinstance(actuated, (str, bytes)) or not isinstance(actuated, Iterable):
            raise WrongType(f"actuated: must be a list of joint names, got {show(actuated)}")
        actuated = list(actuated)
        for a in actuated:
            if not isinstance(a, str):
                raise WrongType(f"actuated: joint names must be strings, got {show(a)}")
    if isinstance(lock, Mapping):
        locked = {}
        for k, v in lock.items():
            if not isinstance(k, str):
                raise WrongType(f"lock: joint names must be strings, got {show(k)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise WrongType(f"lock[{k!r}]: must be a finite number (rad or m), got {show(v)}")
            locked[k] = float(v)
    elif isinstance(lock, (str, bytes)) or not isinstance(lock, Iterable):
        raise WrongType(
            f"lock: must be a list of joint names or a mapping name -> position, got {show(lock)}"
        )
    else:
        locked = {}
        for k in lock:
            if not isinstance(k, str):
                raise WrongType(f"lock: joint names must be strings, got {show(k)}")
            locked[k] = 0.0
    asym = boolean("asymmetric", asymmetric)
    if torso is not None and not isinstance(torso, str):
        raise WrongType(f"torso: must be a URDF link name, got {show(torso)}")
    if name is not None and not isinstance(name, str):
        raise WrongType(f"name: must be a string, got {show(name)}")
    return contacts, actuated, locked, asym, torso, name, extra


def _annotations(root: Any) -> dict[str, Any]:
    """Import options written in the URDF itself: ``<gaitopt contacts="a b" .../>``."""
    els = root.findall("gaitopt")
    if not els:
        return {}
    if len(els) > 1:
        raise _Fail("more than one <gaitopt> element")
    el = els[0]
    allowed = {"contacts", "extra_contacts", "actuated", "lock", "torso", "asymmetric"}
    unknown = sorted(set(el.attrib) - allowed)
    if unknown:
        raise _Fail(f"<gaitopt>: unknown attributes {unknown}; allowed: {sorted(allowed)}")
    out: dict[str, Any] = {}
    if "contacts" in el.attrib:
        parts = el.get("contacts").split()
        if len(parts) != 2:
            raise _Fail(f"<gaitopt contacts>: need 2 frame names, got {show(el.get('contacts'))}")
        out["contacts"] = parts
    for key in ("actuated", "lock", "extra_contacts"):
        if key in el.attrib:
            out[key] = el.get(key).split()
    if "torso" in el.attrib:
        out["torso"] = el.get("torso")
    if "asymmetric" in el.attrib:
        text = el.get("asymmetric")
        if text not in ("true", "false"):
            raise _Fail(f"<gaitopt asymmetric>: must be 'true' or 'false', got {show(text)}")
        out["asymmetric"] = text == "true"
    return out


# ----------------------------------------------------------------- import
def import_urdf(
    path: str | os.PathLike[str],
    *,
    contacts: Sequence[Any] | None = None,
    actuated: Iterable[str] | None = None,
    lock: Iterable[str] | Mapping[str, float] = (),
    torso: str | None = None,
    asymmetric: bool = False,
    name: str | None = None,
    g: float = 9.81,
    extra_contacts: Sequence[Any] | None = None,
) -> URDFImport:
    """Import the planar biped of a URDF file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.urdf`` file.
    contacts : pair, optional
        The stance and swing contact points: each a URDF link (frame) name,
        meaning its origin, or ``(link, (x, y, z))``, a point in that link's
        frame, m. Default: the ``contacts`` of a ``<gaitopt>`` element of the
        file, else each leg's one leaf frame (a link without children at the
        end of the leg, such as a foot frame); the first leg in the file's
        joint order stands.
    actuated : iterable of str, optional
        The actuated joints. Default: every moving joint except those with
        ``<limit effort="0">``.
    lock : iterable of str, or mapping of str to float
        Joints to treat as fixed, at position 0 or at the given position (rad,
        or m for a prismatic joint): joints about other axes, an arm, a
        prismatic joint.
    torso : str, optional
        The torso: the URDF's root link (checked). Default: the root.
    asymmetric : bool
        Accept legs that are not mirror images. At each impact the model
        relabels the legs (the swing leg becomes the stance leg), so the
        model's one-step gait of an asymmetric robot alternates between the
        robot and its mirror image: on the real robot, a periodic gait is then
        two steps long.
    name : str, optional
        The robot's name (default: the URDF's, made an identifier).
    g : float
        Gravity, m/s^2.
    extra_contacts : sequence, optional
        Further contact points (a heel, a toe), which become
        :attr:`RobotSpec.contacts <gaitopt.model.robot.RobotSpec.contacts>`
        under their frames' names (made identifiers, like the feet's): each a
        URDF link (frame) name or ``(link, (x, y, z))``, as in ``contacts``,
        on any body. Each must lie within its body's segment (from its joint
        to its far end) along it, and every one on a leg needs its mirror
        image on the other leg (the same place on the mirrored link). Default:
        the ``extra_contacts`` of a ``<gaitopt>`` element of the file
        (``extra_contacts="left_heel left_toe right_heel right_toe"``), else
        none.

    Returns
    -------
    URDFImport

    Raises
    ------
    ValueError
        Naming the file and the element: invalid XML, a DTD, missing or
        malformed inertials, a joint about another axis, an unsupported joint
        type, a loop, a tree that is not a torso on two legs, legs that differ
        (without ``asymmetric=True``), or an unknown name in the options.
    OSError
        If the file cannot be read.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise WrongType(f"path: must be a str or os.PathLike, got {type(path).__name__}")
    path = Path(path)
    raw = read_description(path)
    try:
        xml = _parse_xml(path, raw)
        _check_elements(xml)
        notes = _annotations(xml)
        contacts = notes.get("contacts") if contacts is None else contacts
        actuated = notes.get("actuated") if actuated is None else actuated
        if extra_contacts is None:
            extra_contacts = notes.get("extra_contacts")
        if not lock and "lock" in notes:
            lock = notes["lock"]
        torso = notes.get("torso") if torso is None else torso
        if not asymmetric:
            asymmetric = notes.get("asymmetric", False)
        opts = _options(contacts, actuated, lock, asymmetric, torso, name, extra_contacts)
        urdf = _parse_robot(xml)
        result = _Importer(urdf, *opts, g=g).run()
    except WrongType as exc:
        raise WrongType(f"{path}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return URDFImport(
        robot=result[0],
        joints=result[1],
        angles_at_zero=result[2],
        bodies=result[3],
        locked=result[4],
        file=str(path),
    )


class _Importer:
    """The steps of :func:`import_urdf` on a parsed URDF."""

    def __init__(
        self,
        urdf: Any,
        contacts: Any,
        actuated: list[str] | None,
        locked: dict[str, float],
        asymmetric: bool,
        torso: str | None,
        name: str | None,
        extra: list[tuple[str, np.ndarray]],
        g: float,
    ) -> None:
        self.urdf = urdf
        self.extra = extra
        self.contacts = contacts
        self.actuated = actuated
        self.locked = locked
        self.asymmetric = asymmetric
        self.torso = torso
        self.name = name
        self.g = g
        self.links = {lk.name: lk for lk in urdf.links}
        self.joints = {j.name: j for j in urdf.joints}

    # ---------------------------------------------------------- the tree
    def tree(self) -> str:
        """Check the joints form a tree; return its root link."""
        child_of: dict[str, str] = {}
        for j in self.urdf.joints:
            for end in (j.parent, j.child):
                if end not in self.links:
                    raise _Fail(f"<joint name={j.name!r}>: unknown link {end!r}")
            if j.child in child_of:
                raise _Fail(
                    f"<link name={j.child!r}> is the child of joints {child_of[j.child]!r} and "
                    f"{j.name!r}: a kinematic loop, which a URDF tree cannot have"
                )
            child_of[j.child] = j.name
        roots = [n for n in self.links if n not in child_of]
        if len(roots) != 1:
            raise _Fail(
                "the joints do not form one tree: "
                + (
                    f"roots {roots}"
                    if roots
                    else f"every link is the child of a joint (a loop of joints "
                    f"{sorted(child_of.values())})"
                )
            )
        self.parent_joint = {c: self.joints[j] for c, j in child_of.items()}
        self.children: dict[str, list[Any]] = {n: [] for n in self.links}
        for j in self.urdf.joints:
            self.children[j.parent].append(j)
        # Reachability (a cycle detached from the root would leave links unreached).
        seen = {roots[0]}
        stack = [roots[0]]
        while stack:
            for j in self.children[stack.pop()]:
                seen.add(j.child)
                stack.append(j.child)
        if len(seen) != len(self.links):
            raise _Fail(f"links {sorted(set(self.links) - seen)} are in a loop of joints")
        return roots[0]

    def world_axis(self, j: Any) -> np.ndarray:
        """A moving joint's unit axis in the root frame at zero (URDF's default axis: x)."""
        axis = np.array([1.0, 0.0, 0.0] if j.axis is None else j.axis, dtype=float)
        origin = np.eye(3) if j.origin is None else np.array(j.origin)[:3, :3]
        axis = self.world[j.parent][:3, :3] @ (origin @ axis)
        return axis / np.linalg.norm(axis)

    def moving(self, j: Any) -> bool:
        return j.type != "fixed" and j.name not in self.locked

    def transform(self, j: Any) -> np.ndarray:
        """The joint's parent-to-child transform at zero (or at its locked position)."""
        T = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
        if j.name in self.locked and j.type != "fixed":
            axis = np.array([1.0, 0.0, 0.0] if j.axis is None else j.axis, dtype=float)
            value = self.locked[j.name]
            M = np.eye(4)
            if j.type == "prismatic":
                M[:3, 3] = value * axis / np.linalg.norm(axis)
            elif j.type in ("revolute", "continuous"):
                M[:3, :3] = _axis_angle(axis, value)
            elif value != 0.0:
                raise _Fail(f"lock[{j.name!r}]: a {j.type} joint can only be locked at 0")
            T = T @ M
        return T

    def run(self) -> tuple[RobotSpec, tuple[URDFJoint, ...], dict, dict, dict]:
        root = self.tree()
        for opt, names in (("lock", self.locked), ("actuated", self.actuated or ())):
            unknown = sorted(set(names) - set(self.joints))
            if unknown:
                raise _Fail(f"{opt}: unknown joints {unknown}; joints: {sorted(self.joints)}")
        if self.torso is not None and self.torso != root:
            if self.torso not in self.links:
                raise _Fail(f"torso: unknown link {self.torso!r}; links: {sorted(self.links)}")
        # World (root-frame) transforms at zero.
        world = {root: np.eye(4)}
        order = [root]
        for name in order:
            for j in self.children[name]:
                world[j.child] = world[name] @ self.transform(j)
                order.append(j.child)
        self.world = world
        for j in self.urdf.joints:
            if j.name in self.locked:
                continue
            if j.type in ("prismatic", "planar", "floating"):
                raise _Fail(
                    f"<joint name={j.name!r}>: {j.type} joints are not supported in a planar "
                    f"biped; lock it (lock=[{j.name!r}]) to import the robot without it"
                )
        bodies = self.bodies(root, order)
        if self.torso is not None:
            torso_body = self.body_of[self.torso]
            if torso_body != self.body_of[root]:
                raise _Fail(
                    f"torso: {self.torso!r} is not rigidly attached to the URDF's root link "
                    f"{root!r}; the torso must be the root of the tree"
                )
        legs = self.legs(bodies, self.body_of[root])
        return self.build(bodies, self.body_of[root], legs)

    def bodies(self, root: str, order: list[str]) -> dict[str, _Body]:
        """Merge links joined by fixed or locked joints into bodies, with their inertia."""
        body_of: dict[str, str] = {root: root}
        bodies = {root: _Body(anchor=root, links=[root])}
        for name in order[1:]:
            j = self.parent_joint[name]
            if self.moving(j):
                if j.type not in _SUPPORTED:  # pragma: no cover - refused in run()
                    raise _Fail(f"<joint name={j.name!r}>: unsupported type {j.type}")
                axis = self.world_axis(j)
                if abs(abs(axis[1]) - 1.0) > TOLERANCE:
                    raise _Fail(
                        f"<joint name={j.name!r}>: turns about {np.round(axis, 6).tolist()} in the "
                        f"root frame, not about the sagittal-plane normal y; lock it "
                        f"(lock=[{j.name!r}]) to import the robot as planar"
                    )
                body_of[name] = name
                bodies[name] = _Body(anchor=name, links=[name], joint=j, parent=body_of[j.parent])
                bodies[body_of[j.parent]].children.append(name)
            else:
                body_of[name] = body_of[j.parent]
                bodies[body_of[name]].links.append(name)
        self.body_of = body_of
        for body in bodies.values():
            self.inertia(body)
        return bodies

    def inertia(self, body: _Body) -> None:
        """Mass, centre of mass (root frame, zero pose) and inertia about y of a body."""
        parts = []
        for name in body.links:
            inertial = self.links[name].inertial
            if inertial is None or not inertial.mass:
                continue
            T = self.world[name] @ (
                np.eye(4) if inertial.origin is None else np.array(inertial.origin, dtype=float)
            )
            R = T[:3, :3]
            I_world = R @ np.array(inertial.inertia, dtype=float) @ R.T
            parts.append((float(inertial.mass), T[:3, 3], float(I_world[1, 1]), name))
            eig = np.linalg.eigvalsh(np.array(inertial.inertia, dtype=float))
            tr = float(np.sum(eig))
            if eig[0] < -TOLERANCE * max(tr, 1.0) or any(
                2 * e > tr * (1 + TOLERANCE) + 1e-15 for e in eig
            ):
                raise _Fail(
                    f"<link name={name!r}> <inertia>: not a physical inertia tensor (its principal "
                    f"moments {np.round(eig, 9).tolist()} must be >= 0 and obey the triangle "
                    f"inequality)"
                )
        mass = sum(m for m, _, _, _ in parts)
        if mass <= 0.0:
            anchor = self.links[body.anchor]
            geometry = (
                " (only geometry: gaitopt does not compute inertia from meshes)"
                if (anchor.visuals or anchor.collisions)
                else ""
            )
            what = (
                "the root link"
                if body.joint is None
                else (f"the child of joint {body.joint.name!r}")
            )
            raise _Fail(
                f"<link name={body.anchor!r}> ({what}) has no <inertial> with mass > 0{geometry}; "
                f"give it one: only frames attached by fixed joints may be massless"
            )
        com = sum((m * c for m, c, _, _ in parts), np.zeros(3)) / mass
        inertia = 0.0
        for m, c, iyy, _ in parts:
            d = c - com
            inertia += iyy + m * (d[0] ** 2 + d[2] ** 2)
        body.mass, body.com, body.inertia_yy = mass, com, inertia

    # -------------------------------------------------------- structure
    def joint_point(self, body: _Body) -> np.ndarray:
        """Where a body's moving joint is (root frame, zero pose, x-z)."""
        return self.world[body.anchor][:3, 3][[0, 2]]

    def legs(self, bodies: dict[str, _Body], root: str) -> list[list[str]]:
        """The two legs, each a chain of bodies from the hip down."""
        torso = bodies[root]
        if len(torso.children) != 2:
            raise _Fail(
                f"not a torso on two legs: the root body {root!r} carries {len(torso.children)} "
                f"jointed bodies {torso.children}; lock the joints of extra limbs (arms, a head) "
                f"with lock=[...]"
            )
        legs = []
        for first in torso.children:
            chain = [first]
            while bodies[chain[-1]].children:
                kids = bodies[chain[-1]].children
                if len(kids) != 1:
                    raise _Fail(
                        f"not a torso on two legs: body {chain[-1]!r} of a leg carries "
                        f"{len(kids)} jointed bodies {kids}; a leg is a chain"
                    )
                chain.append(kids[0])
            legs.append(chain)
        if len(legs[0]) != len(legs[1]):
            raise _Fail(
                f"the legs have {len(legs[0])} and {len(legs[1])} bodies ({legs[0]}, {legs[1]}); "
                f"the relabelling at impact needs legs of the same length"
            )
        h0, h1 = (self.joint_point(bodies[leg[0]]) for leg in legs)
        scale = max(1.0, float(np.abs(h0).max()))
        if np.abs(h0 - h1).max() > 1e-6 * scale:
            raise _Fail(
                f"the hips {bodies[legs[0][0]].joint.name!r} and {bodies[legs[1][0]].joint.name!r} "
                f"are at different points of the sagittal plane (x, z = {h0.tolist()} and "
                f"{h1.tolist()}); a planar biped's legs share one hip point"
            )
        return legs

    def contact_points(self, bodies: dict[str, _Body], legs: list[list[str]]) -> list[np.ndarray]:
        """Each leg's contact point (root frame, zero pose, x-z), stance leg first."""
        points = []
        if self.contacts is None:
            for leg in legs:
                body = bodies[leg[-1]]
                leaves = [n for n in body.links if n != body.anchor and not self.children[n]]
                if len(leaves) != 1:
                    raise _Fail(
                        f"contacts: cannot tell the contact of the leg ending in {leg[-1]!r}: "
                        f"its leaf frames are {leaves or 'none'}; pass contacts=(stance, swing) "
                        f'or write <gaitopt contacts="STANCE SWING"/> in the URDF'
                    )
                points.append((leaves[0], np.zeros(3)))
        else:
            points = _points("contacts", self.contacts)
        out = []
        self.contact_names = [frame for frame, _ in points]
        leg_of = {b: k for k, leg in enumerate(legs) for b in leg}
        found = []
        for i, (frame, local) in enumerate(points):
            if frame not in self.links:
                raise _Fail(f"contacts[{i}]: unknown link {frame!r}; links: {sorted(self.links)}")
            owner = self.body_of[frame]
            if owner not in leg_of or legs[leg_of[owner]][-1] != owner:
                raise _Fail(
                    f"contacts[{i}]: {frame!r} is not on the last body of a leg "
                    f"({[leg[-1] for leg in legs]})"
                )
            found.append(leg_of[owner])
            p = self.world[frame] @ np.append(local, 1.0)
            out.append(p[[0, 2]])
        if found[0] == found[1]:
            raise _Fail("contacts: both contacts are on the same leg")
        if found != [0, 1]:
            legs.reverse()
        return out

    def build(
        self, bodies: dict[str, _Body], root: str, legs: list[list[str]]
    ) -> tuple[RobotSpec, tuple[URDFJoint, ...], dict, dict, dict]:
        feet_xz = self.contact_points(bodies, legs)
        scale = max(
            1e-3, float(np.abs(np.array([self.joint_point(bodies[b]) for b in legs[0]])).max())
        )
        prox: dict[str, np.ndarray] = {b: self.joint_point(bodies[b]) for b in bodies if b != root}
        prox[root] = self.joint_point(bodies[legs[0][0]])
        dist: dict[str, np.ndarray] = {}
        for k, leg in enumerate(legs):
            for a, b in itertools.pairwise(leg):
                dist[a] = prox[b]
            dist[leg[-1]] = feet_xz[k]
        dist[root] = self.torso_end(bodies[root], prox[root])
        names = {b: _identifier(self.body_name(bodies[b])) for b in bodies}
        if len(set(names.values())) != len(names):
            raise _Fail(f"link names collide once made identifiers: {sorted(names.values())}")
        moving = [bodies[b].joint for b in bodies if bodies[b].joint is not None]
        if self.actuated is None:
            act = {
                j.name
                for j in moving
                if not (j.limit is not None and j.limit.effort is not None and j.limit.effort == 0)
            }
        else:
            act = set(self.actuated)
            not_moving = sorted(act - {j.name for j in moving})
            if not_moving:
                raise _Fail(f"actuated: joints {not_moving} are fixed or locked")
        alpha: dict[str, float] = {}
        links: dict[str, Link] = {}
        for b, body in bodies.items():
            P, D = prox[b], dist[b]
            seg = D - P
            length = float(np.hypot(*seg))
            if length <= TOLERANCE * scale:
                hint = (
                    "; the contact (the origin of the frame named in contacts, or the point "
                    "given) must lie away from the link's joint, e.g. a foot frame at its end"
                    if b in {leg[-1] for leg in legs}
                    else ""
                )
                raise _Fail(
                    f"<link name={b!r}>: its joint and its far end (the next joint or the contact) "
                    f"coincide; a link needs a length{hint}"
                )
            u = seg / length
            up = u[1] > 0.0 if abs(u[1]) > TOLERANCE else b == root
            angle = math.atan2(u[0], u[1]) if up else math.atan2(-u[0], -u[1])
            alpha[b] = angle
            f = np.array([math.cos(angle), -math.sin(angle)])
            c = body.com[[0, 2]] - P
            com, com_n = float(c @ u), float(c @ f)
            if not -TOLERANCE * length <= com <= length * (1 + TOLERANCE):
                raise _Fail(
                    f"<link name={b!r}>: its centre of mass lies {com:.6g} m along its segment "
                    f"of length {length:.6g} m (from its joint to its far end), outside it; a "
                    f"link's centre of mass must project onto its segment"
                )
            j = body.joint
            links[b] = Link(
                names[b],
                length=_round(length, scale),
                mass=_round(body.mass, 0.0),
                com=min(max(_round(com, scale), 0.0), _round(length, scale)),
                inertia=max(_round(body.inertia_yy, body.mass * scale**2), 0.0),
                parent=None if body.parent is None else names[body.parent],
                offset=None if j is None else self.offset(b, body, prox, dist, alpha, scale),
                direction="up" if up else "down",
                actuated=j is not None and j.name in act,
                joint=None if j is None else _identifier(j.name),
                com_normal=_round(com_n, scale) or None,
            )
        feet = []
        taken = set(names.values()) | {"stance_foot", "swing_foot", "hip", "com"}
        for k, leg in enumerate(legs):
            foot = _identifier(self.contact_names[k])
            if foot in taken:
                foot = f"{foot}_contact"
            taken.add(foot)
            feet.append(Contact(foot, names[leg[-1]]))
        contacts = self.extra_contacts(links, names, prox, dist, alpha, scale, taken)
        order = [*reversed(legs[0]), root, *legs[1]]
        robot = RobotSpec(
            name=_identifier(self.name or self.urdf.name),
            links=tuple(links[b] for b in order),
            feet=tuple(feet),
            g=self.g,
            source=f"imported from URDF robot {self.urdf.name!r}",
            contacts=contacts,
        )
        self.check_symmetry(robot)
        joints = []
        for b in order:
            body = bodies[b]
            if body.joint is None:
                continue
            j = body.joint
            axis = self.world_axis(j)
            joints.append(
                URDFJoint(
                    name=_identifier(j.name),
                    parent=names[body.parent or root],
                    child=names[b],
                    sign=1.0 if axis[1] > 0 else -1.0,
                    offset=alpha[b] - alpha[body.parent or root],
                    actuated=j.name in act,
                )
            )
        return (
            robot,
            tuple(joints),
            {names[b]: alpha[b] for b in order},
            {names[b]: tuple(bodies[b].links) for b in order},
            dict(self.locked),
        )

    def extra_contacts(
        self,
        links: dict[str, Link],
        names: dict[str, str],
        prox: dict[str, np.ndarray],
        dist: dict[str, np.ndarray],
        alpha: dict[str, float],
        scale: float,
        taken: set[str],
    ) -> tuple[Contact, ...]:
        """The ``extra_contacts`` as contacts on their bodies' links (names: the frames',
        made identifiers, with ``_contact`` appended where that is another point's)."""
        taken = set(taken)
        for link in links.values():
            taken |= {f"{link.name}_com", f"{link.name}_end"}
            if link.parent is not None:
                taken.add(str(link.joint))
        out = []
        feet = {names[self.body_of[f]]: f for f in self.contact_names}
        placed: dict[tuple[str, float | None, float | None], tuple[int, str]] = {}
        for i, (frame, local) in enumerate(self.extra):
            if frame not in self.links:
                raise _Fail(
                    f"extra_contacts[{i}]: unknown link {frame!r}; links: {sorted(self.links)}"
                )
            b = self.body_of[frame]
            P, D = prox[b], dist[b]
            length = float(np.hypot(*(D - P)))
            u = (D - P) / length
            f = np.array([math.cos(alpha[b]), -math.sin(alpha[b])])
            off = self.world[frame][:3, :3] @ local
            if abs(off[1]) > TOLERANCE * scale:
                raise _Fail(
                    f"extra_contacts[{i}]: the point {tuple(local.tolist())} of {frame!r} is "
                    f"{off[1]:.6g} m off its frame along y, out of the sagittal plane (x-z); a "
                    f"contact point's offset must lie in the plane (|y| <= "
                    f"{TOLERANCE * scale:.3g} m)"
                )
            r = (self.world[frame] @ np.append(local, 1.0))[[0, 2]] - P
            s, n = float(r @ u), float(r @ f)
            if not -TOLERANCE * scale <= s <= length + TOLERANCE * scale:
                raise _Fail(
                    f"extra_contacts[{i}]: {frame!r} lies {s:.6g} m along the segment of "
                    f"{names[b]!r} (length {length:.6g} m, from its joint to its far end), "
                    f"outside it; a contact must lie within its link's length"
                )
            distance = (
                None
                if abs(s - length) <= TOLERANCE * scale
                else min(max(_round(s, scale), 0.0), links[b].length)
            )
            normal = _round(n, scale) or None
            if distance is None and normal is None and names[b] in feet:
                raise _Fail(
                    f"extra_contacts[{i}]: {frame!r} is at the foot point "
                    f"{feet[names[b]]!r} of link {names[b]!r}, which is a contact already "
                    f"(the feet are contacts); leave it out"
                )
            j, first = placed.setdefault((names[b], distance, normal), (i, frame))
            if j != i:
                raise _Fail(
                    f"extra_contacts[{i}]: {frame!r} is at the place of extra_contacts[{j}] "
                    f"{first!r} on link {names[b]!r}; give each contact point once"
                )
            name = _identifier(frame)
            if name in taken:
                name = f"{name}_contact"
            if name in taken:
                raise _Fail(f"extra_contacts[{i}]: {frame!r} names a contact twice")
            taken.add(name)
            out.append(Contact(name, names[b], distance=distance, normal=normal))
        return tuple(out)

    def body_name(self, body: _Body) -> str:
        """A body's name: its anchor link's, or, when the anchor is a massless frame (a
        ``base_link``), its most massive link's."""
        inertial = self.links[body.anchor].inertial
        if inertial is not None and inertial.mass:
            return body.anchor
        masses = [
            (float(self.links[n].inertial.mass), n)
            for n in body.links
            if self.links[n].inertial is not None and self.links[n].inertial.mass
        ]
        return max(masses)[1] if masses else body.anchor

    def offset(
        self,
        b: str,
        body: _Body,
        prox: dict[str, np.ndarray],
        dist: dict[str, np.ndarray],
        alpha: dict[str, float],
        scale: float,
    ) -> float | None:
        """Where the body's joint sits on its parent's segment (None: the parent's end)."""
        parent = body.parent
        assert parent is not None
        P, D = prox[parent], dist[parent]
        seg = D - P
        length = float(np.hypot(*seg))
        u = seg / length
        r = prox[b] - P
        s = float(r @ u)
        off = float(r @ np.array([u[1], -u[0]]))
        if abs(off) > 1e-6 * scale:
            raise _Fail(
                f"<joint name={body.joint.name!r}>: sits {off:.6g} m off the line of its parent "
                f"link {parent!r} (from its joint to its far end); gaitopt links carry their "
                f"joints on that line"
            )
        if abs(s - length) <= TOLERANCE * scale:
            return None
        return min(max(_round(s, scale), 0.0), _round(length, scale))

    def torso_end(self, body: _Body, hip: np.ndarray) -> np.ndarray:
        """The torso's far end. The segment runs from the hip through the torso's centre of
        mass (so that its angle, which the default problem bounds, is the lean of the mass
        over the hip, whatever frames the torso carries), as far as its farthest fixed
        frame reaches along that line, or to twice the centre of mass without one. A
        torso whose centre of mass is at the hip points to its farthest frame."""
        c = body.com[[0, 2]] - hip
        reach = float(np.hypot(*c))
        frames = [self.world[name][:3, 3][[0, 2]] - hip for name in body.links]
        if reach > 1e-9:
            u = c / reach
            along = max(float(p @ u) for p in frames)
            return hip + (along if along >= reach else 2.0 * reach) * u
        best = max(frames, key=lambda p: float(np.hypot(*p)))
        if float(np.hypot(*best)) > 1e-9:
            return hip + best
        raise _Fail(
            f"<link name={body.anchor!r}>: cannot tell the torso's length (its centre of mass "
            f"and frames are at the hip); add a frame at its top (a fixed joint to a massless "
            f"link)"
        )

    def check_symmetry(self, robot: RobotSpec) -> None:
        if self.asymmetric:
            return
        by = robot.link_map
        fields = (
            "length",
            "mass",
            "com",
            "inertia",
            "direction",
            "com_normal",
            "offset",
            "actuated",
        )
        for a, b in zip(*robot.legs, strict=False):
            for f in fields:
                va, vb = getattr(by[a], f), getattr(by[b], f)
                if va != vb:
                    raise _Fail(
                        f"the legs differ: {a}.{f} = {va} but {b}.{f} = {vb}; pass "
                        f'asymmetric=True (or <gaitopt asymmetric="true"/>) to import an '
                        f"asymmetric robot: at each impact the model relabels the legs, so its "
                        f"one-step gait alternates between the robot and its mirror image, and a "
                        f"periodic gait of the real robot is two steps long"
                    )
