"""The hybrid description (gaitopt.hybrid): domains, guards, resets and their cycle as
data; the rules of a cycle, checked as data and against a robot; the constructors; the
versioned plain data, its JSON Schema and hostile documents."""

from __future__ import annotations

import copy
import dataclasses
import doctest
import functools
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import pytest

import gaitopt
from gaitopt import hybrid, problems
from gaitopt.hybrid import (
    GUARD_KINDS,
    HYBRID_FORMAT,
    HYBRID_FORMAT_VERSION,
    MAX_CONTACTS,
    MAX_DOMAINS,
    MAX_FRICTION,
    RESET_KINDS,
    Domain,
    Guard,
    HybridGait,
    Reset,
    hybrid_schema,
)
from gaitopt.model import robot as robot_module
from gaitopt.model.robot import Contact, RobotSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
SCHEMA = hybrid_schema()
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)
HEEL_BACK, TOE_AHEAD = 0.05, 0.15


@functools.cache
def feet_robot(ankle_actuated: bool = True) -> RobotSpec:
    """five_link with a heel 5 cm behind and a toe 15 cm ahead of each shin's end (a
    foot rigid with the shin); with ``ankle_actuated=False`` the stance knee, the
    joint nearest the stance foot, is passive."""
    base = problems.get("five_link")
    length = base.link_map["stance_shin"].length
    contacts = tuple(
        Contact(f"{side}_{what}", f"{leg}_shin", length, normal)
        for side, leg in (("st", "stance"), ("sw", "swing"))
        for what, normal in (("heel", -HEEL_BACK), ("toe", TOE_AHEAD))
    )
    robot = base.replace(contacts=contacts)
    if not ankle_actuated:
        robot = robot.with_link("stance_shin", actuated=False)
    return robot


def heel_toe_data() -> dict[str, Any]:
    return HybridGait.heel_toe(feet_robot()).to_dict()


# ------------------------------------------------------------ constructors
#: Every preset: those of problems.names() and the robots with feet.
PRESETS = (*problems.names(), "seven_link", "seven_link_passive")


@pytest.mark.parametrize("name", PRESETS)
def test_point_foot_is_todays_gait_on_every_preset(name: str) -> None:
    robot = problems.get(name)
    gait = HybridGait.point_foot(robot)
    stance, swing = robot.feet[0].name, robot.feet[1].name
    assert len(gait) == 1
    assert gait.domains[0].contacts == (stance,) and gait.domains[0].anchor == stance
    assert gait.guards == (Guard("touchdown", (swing,)),)
    assert gait.resets == (Reset("impact", relabel=True),)
    # The impact puts the swing foot down and lifts the stance foot.
    assert gait.reset_targets(robot) == ((swing,),)
    assert gait.released(robot) == ((stance,),)
    # One coordinate per link, one actuator per actuated joint: underactuated by one
    # on a point foot (the compass gait by two: it has no actuator; the passive
    # ankles by three).
    dof = gait.domains[0].degrees_of_freedom(robot)
    assert dof == len(robot.links)
    extra = {"compass_gait": 2, "seven_link_passive": 3}.get(name, 1)
    assert dof - len(robot.actuated_joints) == extra
    assert gait.fully_actuated(robot) == (False,)
    # A model is accepted for its robot.
    assert HybridGait.point_foot(_FakeModel(robot)) == gait


class _FakeModel:
    """Stands for a BipedModel (what the constructors read of one: ``.robot``)."""

    def __init__(self, robot: RobotSpec) -> None:
        self.robot = robot


def test_heel_toe_is_the_cycle_of_the_design() -> None:
    robot = feet_robot()
    gait = HybridGait.heel_toe(robot)
    assert [(d.name, d.contacts) for d in gait.domains] == [
        ("flat", ("st_heel", "st_toe")),
        ("toe", ("st_toe",)),
        ("heel", ("st_heel",)),
    ]
    assert [(g.kind, g.contacts) for g in gait.guards] == [
        ("liftoff", ("st_heel",)),
        ("touchdown", ("sw_heel",)),
        ("touchdown", ("st_toe",)),
    ]
    assert [(r.kind, r.relabel) for r in gait.resets] == [
        ("release", False),
        ("impact", True),
        ("impact", False),
    ]
    # Before the heel strike's relabelling the new stance heel is the swing heel.
    assert gait.reset_targets(robot) == (("st_toe",), ("sw_heel",), ("st_heel", "st_toe"))
    # The heel lifts, the rear toe leaves the ground at the heel strike, nothing at
    # the foot's landing.
    assert gait.released(robot) == (("st_heel",), ("st_toe",), ())
    # Flat foot: the shin is held, its 4 joints are the degrees of freedom.
    assert [d.constraint_rows(robot) for d in gait.domains] == [1, 0, 0]
    assert [d.degrees_of_freedom(robot) for d in gait.domains] == [4, 5, 5]
    assert gait.fully_actuated(robot) == (True, False, False)
    assert HybridGait.heel_toe(feet_robot(False)).fully_actuated(feet_robot(False)) == (
        False,
        False,
        False,
    )


@pytest.mark.parametrize("name", ["seven_link", "seven_link_passive"])
def test_the_cycles_of_the_seven_link_robots(name: str) -> None:
    """Feet with heel and toe on a foot link, ankles actuated or passive: the flat foot
    holds the foot link (6 degrees of freedom for 7 links), fully actuated only when
    the ankles are actuated; on the heel or the toe alone, 7."""
    robot = problems.get(name)
    actuated = name == "seven_link"
    assert len(robot.actuated_joints) == (6 if actuated else 4)
    heel_toe = HybridGait.heel_toe(robot)
    assert [d.degrees_of_freedom(robot) for d in heel_toe.domains] == [6, 7, 7]
    assert heel_toe.fully_actuated(robot) == (actuated, False, False)
    assert heel_toe.guards[1] == Guard.touchdown("sw_heel")
    flat = HybridGait.flat_foot(robot)
    assert flat.fully_actuated(robot) == (actuated,)
    assert flat.guards[0] == Guard.touchdown("sw_heel", "sw_toe")
    # The swing foot's three points keep the clearance; the stance foot's heel and toe
    # only stay above the ground when it stands on its sole point.
    point = HybridGait.point_foot(robot)
    for d in (*heel_toe.domains, *flat.domains, *point.domains):
        assert d.swing_contacts(robot) == ("swing_sole", "sw_heel", "sw_toe")
    for gait in (heel_toe, flat, point):
        assert HybridGait.from_dict(gait.to_dict()).validate_against(robot) == gait


def test_flat_foot_is_a_sole_strike_and_fully_actuated_throughout() -> None:
    robot = feet_robot()
    gait = HybridGait.flat_foot(robot)
    assert gait.domains == (Domain("flat", ("st_heel", "st_toe")),)
    assert gait.guards == (Guard.touchdown("sw_heel", "sw_toe"),)
    assert gait.resets == (Reset("impact", True),)
    assert gait.reset_targets(robot) == (("sw_heel", "sw_toe"),)
    assert gait.released(robot) == (("st_heel", "st_toe"),)
    assert gait.fully_actuated(robot) == (True,)
    assert gait.fully_actuated(feet_robot(False)) == (False,)


def test_constructors_take_the_contact_names_and_the_domain_options() -> None:
    base = feet_robot()
    names = {"st_heel": "a_heel", "st_toe": "a_toe", "sw_heel": "b_heel", "sw_toe": "b_toe"}
    robot = base.replace(
        contacts=tuple(dataclasses.replace(c, name=names[c.name]) for c in base.contacts)
    )
    gait = HybridGait.heel_toe(robot, heel="a_heel", toe="a_toe", friction=0.5, clearance=None)
    assert gait.guards[1] == Guard.touchdown("b_heel")
    assert {(d.friction, d.min_normal_force, d.clearance) for d in gait.domains} == {
        (0.5, 1.0, None)
    }
    flat = HybridGait.flat_foot(robot, heel="a_heel", toe="a_toe", min_normal_force=0.0)
    assert flat.guards[0].contacts == ("b_heel", "b_toe")
    assert flat.domains[0].min_normal_force == 0.0
    with pytest.raises(ValueError, match=r"^domains\[0\]\.contacts\[0\]: unknown contact 'a_heel'"):
        HybridGait.heel_toe(robot, heel="a_heel", toe="a_toe").validate_against(base)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"heel": "st_hel"}, r"^heel: unknown contact 'st_hel'; known contacts: stance_foot, "),
        ({"toe": 3}, r"^toe: must be a contact name"),
        ({"toe": "st_heel"}, r"^toe: must differ from heel"),
        ({"toe": "sw_toe"}, r"^toe: 'sw_toe' is on link 'swing_shin', the heel 'st_heel' on"),
        ({"heel": "stance_foot", "toe": "swing_foot"}, r"^toe: 'swing_foot' is on link"),
        ({"friction": 0.0}, r"^friction: must be > 0"),
        ({"friction": True}, r"^friction: must be a number"),
        ({"clearance": -0.1}, r"^clearance: must be >= 0"),
    ],
)
def test_constructor_errors_name_the_parameter(kwargs: dict[str, Any], message: str) -> None:
    for make in (HybridGait.heel_toe, HybridGait.flat_foot):
        with pytest.raises(ValueError, match=message):
            make(feet_robot(), **kwargs)


def test_a_heel_off_the_legs_is_refused() -> None:
    base = feet_robot()
    robot = base.replace(
        contacts=(
            *base.contacts,
            Contact("back", "torso", 0.1, -0.1),
            Contact("front", "torso", 0.1, 0.1),
        )
    )
    with pytest.raises(
        ValueError, match=r"^heel: 'back' is on link 'torso', which is not on a leg"
    ):
        HybridGait.heel_toe(robot, heel="back", toe="front")
    with pytest.raises(ValueError, match=r"^robot: must be a RobotSpec or a BipedModel"):
        HybridGait.point_foot("five_link")  # type: ignore[arg-type]


# ------------------------------------------------------------- round trips
def _all_gaits() -> list[tuple[HybridGait, RobotSpec]]:
    out = [(HybridGait.point_foot(problems.get(n)), problems.get(n)) for n in problems.names()]
    robot = feet_robot()
    out.append((HybridGait.heel_toe(robot, friction=1.5, clearance=None), robot))
    out.append((HybridGait.flat_foot(robot, min_normal_force=0.0, clearance=0.02), robot))
    return out


def test_round_trips_through_json_are_exact() -> None:
    for gait, robot in _all_gaits():
        data = gait.to_dict()
        text = json.dumps(data, allow_nan=False)  # JSON-safe: no NaN, no tuples needed
        back = HybridGait.from_dict(json.loads(text))
        assert back == gait and hash(back) == hash(gait)
        assert back.to_dict() == data
        assert back.validate_against(robot) is back
        VALIDATOR.validate(data)
        for d in gait.domains:
            assert Domain.from_dict(json.loads(json.dumps(d.to_dict()))) == d
        for g in gait.guards:
            assert Guard.from_dict(g.to_dict()) == g
        for r in gait.resets:
            assert Reset.from_dict(r.to_dict()) == r
    data = heel_toe_data()
    assert data["format"] == HYBRID_FORMAT == "gaitopt.hybrid"
    assert data["version"] == HYBRID_FORMAT_VERSION == 1
    assert data["domains"][1] == {
        "name": "toe",
        "contacts": ["st_toe"],
        "friction": 0.8,
        "min_normal_force": 1.0,
        "clearance": 0.0,
    }
    assert data["resets"][1] == {"kind": "impact", "relabel": True}


def test_defaults_are_gaitspecs_and_optional_keys_may_be_left_out() -> None:
    spec = gaitopt.GaitSpec(step_length=0.5)
    domain = Domain("d", ("stance_foot",))
    assert (domain.friction, domain.min_normal_force, domain.clearance) == (
        spec.mu,
        spec.min_normal_force,
        spec.min_clearance,
    )
    data = {
        "format": "gaitopt.hybrid",
        "version": 1,
        "domains": [{"name": "d", "contacts": ["stance_foot"]}],
        "guards": [{"kind": "touchdown", "contacts": ["swing_foot"]}],
        "resets": [{"kind": "impact", "relabel": True}],
    }
    assert HybridGait.from_dict(data) == HybridGait(
        [Domain("d", ("stance_foot",))], [Guard.touchdown("swing_foot")], [Reset("impact", True)]
    )
    VALIDATOR.validate(data)


@pytest.mark.parametrize("name", problems.names())
def test_point_foot_takes_a_gait_specs_bounds(name: str) -> None:
    """Every preset's default problem: its friction, least normal force and clearance
    (None for the compass gait's) are the point-foot domain's."""
    robot, spec = problems.default_problem(name)
    assert spec.mu is not None
    gait = HybridGait.point_foot(
        robot,
        friction=spec.mu,
        min_normal_force=spec.min_normal_force,
        clearance=spec.min_clearance,
    )
    d = gait.domains[0]
    assert (d.friction, d.min_normal_force, d.clearance) == (
        spec.mu,
        spec.min_normal_force,
        spec.min_clearance,
    )
    assert HybridGait.from_dict(json.loads(json.dumps(gait.to_dict()))) == gait
    assert (d.clearance is None) == (name == "compass_gait")
    assert gait == HybridGait.point_foot(robot, clearance=spec.min_clearance)  # the defaults


def test_frozen_and_normalised() -> None:
    gait = HybridGait(
        [{"name": "s", "contacts": ["stance_foot"]}],
        [Guard("touchdown", ["swing_foot"])],
        [Reset("impact", relabel=True)],
    )
    assert isinstance(gait.domains, tuple) and isinstance(gait.domains[0], Domain)
    assert gait.guards[0].contacts == ("swing_foot",)
    assert type(gait.domains[0].friction) is float
    assert Domain("d", ["a"], friction=1).friction == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        gait.domains[0].friction = 2.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        gait.resets = ()  # type: ignore[misc]


# ------------------------------------------------------------ field errors
def _with(path: str, value: Any, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """A copy of the heel-toe document with the item at ``path`` ("domains.1.contacts")
    set to ``value`` (``_DELETE`` removes it)."""
    data = copy.deepcopy(base if base is not None else heel_toe_data())
    *parents, last = path.split(".")
    node: Any = data
    for p in parents:
        node = node[int(p)] if isinstance(node, list) else node[p]
    key: Any = int(last) if isinstance(node, list) else last
    if value is _DELETE:
        del node[key]
    else:
        node[key] = value
    return data


_DELETE = object()

#: (what is changed, the value, the start of the message).
FIELD_ERRORS = [
    ("format", "gaitopt.gait", r"^format: must be 'gaitopt\.hybrid', got 'gaitopt\.gait'"),
    ("format", ["gaitopt.hybrid"], r"^format: must be 'gaitopt\.hybrid'"),
    ("version", 2, r"^version: gaitopt\.hybrid version 2 is not known"),
    ("version", True, r"^version: must be an integer, got True"),
    ("version", "1", r"^version: must be an integer, got '1'"),
    ("version", 1.0, r"^version: must be an integer, got 1\.0"),
    ("version", _DELETE, r"^hybrid gait: missing required keys \['version'\]"),
    ("extra", 1, r"^hybrid gait: unknown keys \['extra'\]"),
    ("domains", "flat", r"^domains: must be a list or tuple of Domain"),
    ("domains", {"0": {}}, r"^domains: must be a list or tuple of Domain"),
    ("domains", [], r"^domains: must hold at least one Domain"),
    ("guards", None, r"^guards: must be a list or tuple of Guard"),
    ("domains.1", "toe", r"^domains\[1\]: must be a Domain\(\.\.\.\) or a mapping"),
    ("domains.1.name", "to e", r"^domains\[1\]\.name: must be a domain name"),
    ("domains.1.name", "flat", r"^domains\[1\]\.name: duplicate domain name 'flat'"),
    ("domains.1.name", 7, r"^domains\[1\]\.name: must be a domain name"),
    ("domains.1.name", _DELETE, r"^domains\[1\]: missing required keys \['name'\]"),
    ("domains.1.colour", "red", r"^domains\[1\]: unknown keys \['colour'\]"),
    ("domains.1.contacts", "st_toe", r"^domains\[1\]\.contacts: must be a list or tuple"),
    ("domains.1.contacts", {"st_toe": 1}, r"^domains\[1\]\.contacts: must be a list or tuple"),
    ("domains.1.contacts", [], r"^domains\[1\]\.contacts: must name at least one contact"),
    ("domains.1.contacts", ["st_toe", "st_toe"], r"^domains\[1\]\.contacts\[1\]: duplicate"),
    ("domains.1.contacts", [["st_toe"]], r"^domains\[1\]\.contacts\[0\]: must be a contact name"),
    ("domains.1.contacts", ["st toe"], r"^domains\[1\]\.contacts\[0\]: must be a contact name"),
    ("domains.0.friction", 0.0, r"^domains\[0\]\.friction: must be > 0, got 0\.0"),
    ("domains.0.friction", 10.5, r"^domains\[0\]\.friction: must be <= 10, got 10\.5"),
    ("domains.0.friction", math.nan, r"^domains\[0\]\.friction: must be finite"),
    ("domains.0.friction", "0.8", r"^domains\[0\]\.friction: must be a number in \(0, 10\]"),
    ("domains.0.friction", [0.8], r"^domains\[0\]\.friction: must be a number"),
    ("domains.0.friction", None, r"^domains\[0\]\.friction: must be a number"),
    ("domains.2.min_normal_force", -1.0, r"^domains\[2\]\.min_normal_force: must be >= 0"),
    ("domains.2.min_normal_force", math.inf, r"^domains\[2\]\.min_normal_force: must be finite"),
    ("domains.2.min_normal_force", False, r"^domains\[2\]\.min_normal_force: must be a number"),
    ("domains.2.clearance", -0.01, r"^domains\[2\]\.clearance: must be >= 0"),
    ("domains.2.clearance", math.nan, r"^domains\[2\]\.clearance: must be finite"),
    ("domains.2.clearance", [0.1], r"^domains\[2\]\.clearance: must be a number"),
    ("guards.0", ["liftoff"], r"^guards\[0\]: must be a Guard\(\.\.\.\) or a mapping"),
    ("guards.0.kind", "lift", r"^guards\[0\]\.kind: must be one of 'touchdown', 'liftoff'"),
    ("guards.0.kind", _DELETE, r"^guards\[0\]: missing required keys \['kind'\]"),
    ("guards.0.contacts", ["st_heel", "st_toe"], r"^guards\[0\]\.contacts: a liftoff guard names"),
    ("guards.0.contacts", ("st_heel",), None),  # a tuple is a list: accepted
    ("guards.1.contacts", "sw_heel", r"^guards\[1\]\.contacts: must be a list or tuple"),
    ("guards.1.contacts", {"sw_heel"}, r"^guards\[1\]\.contacts: must be a list or tuple"),
    ("guards.1.when", 0, r"^guards\[1\]: unknown keys \['when'\]"),
    ("resets.0.kind", "Release", r"^resets\[0\]\.kind: must be one of 'impact', 'release'"),
    ("resets.1.relabel", 1, r"^resets\[1\]\.relabel: must be true or false \(a bool\), got 1"),
    ("resets.1.relabel", "yes", r"^resets\[1\]\.relabel: must be true or false"),
    ("resets.0.relabel", _DELETE, None),  # relabel defaults to False
    ("resets", [{"kind": "release"}], r"^resets: need one per domain \(3\), got 1"),
]


@pytest.mark.parametrize(("path", "value", "message"), FIELD_ERRORS)
def test_every_field_error_names_its_field(path: str, value: Any, message: str | None) -> None:
    data = _with(path, value)
    if message is None:
        back = HybridGait.from_dict(data)
        assert back.to_dict() == HybridGait.from_dict(back.to_dict()).to_dict()
        plain = json.loads(json.dumps(data))  # tuples as lists
        assert back.to_dict() == {**plain, "resets": [r.to_dict() for r in back.resets]}
        return
    with pytest.raises(ValueError, match=message) as info:
        HybridGait.from_dict(data)
    text = str(info.value)
    assert "\n" not in text and len(text) < 600


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("domains", "flat"),
        ("domains.1", "toe"),
        ("domains.1.name", 7),
        ("domains.1.contacts", "st_toe"),
        ("domains.0.friction", "0.8"),
        ("domains.2.clearance", [0.1]),
        ("guards.1.contacts", {"sw_heel"}),
        ("resets.1.relabel", 1),
        ("version", True),
    ],
)
def test_a_wrong_type_is_a_type_error_too(path: str, value: Any) -> None:
    with pytest.raises(TypeError):
        HybridGait.from_dict(_with(path, value))
    with pytest.raises(TypeError, match=r"^hybrid gait: must be a mapping \(a JSON object\)"):
        HybridGait.from_dict([heel_toe_data()])  # type: ignore[arg-type]


#: Refused by the classes, not by the schema: rules across fields, and 1.0, which is
#: the integer 1 to JSON Schema (a JSON number has no integer type of its own).
SCHEMA_BLIND = {
    ("domains.1.name", "'flat'"),
    ("resets", "[{'kind': 'release'}]"),
    ("version", "1.0"),
}


def test_the_schema_refuses_what_from_dict_refuses_field_by_field() -> None:
    """Every error of one field that JSON can hold, the schema sees too (types, ranges,
    unknown and missing keys, lengths, duplicate contacts)."""
    checked = 0
    for path, value, message in FIELD_ERRORS:
        try:
            data = json.loads(json.dumps(_with(path, value), allow_nan=False))
        except (TypeError, ValueError):
            continue  # not JSON (NaN, infinities, sets): no document holds it
        if message is None:
            VALIDATOR.validate(data)
        elif (path, repr(value)) not in SCHEMA_BLIND:
            assert not VALIDATOR.is_valid(data), (path, value)
            checked += 1
    assert checked >= 35


# ------------------------------------------------------------- cycle rules
def _cycle(
    domains: list[tuple[str, tuple[str, ...]]],
    guards: list[tuple[str, tuple[str, ...]]],
    resets: list[tuple[str, bool]],
) -> HybridGait:
    return HybridGait(
        [Domain(n, c) for n, c in domains],
        [Guard(k, c) for k, c in guards],
        [Reset(k, r) for k, r in resets],
    )


FLAT = ("flat", ("st_heel", "st_toe"))
TOE = ("toe", ("st_toe",))
HEEL = ("heel", ("st_heel",))

#: Cycles that break one rule as data (no robot needed), with the message's start.
DATA_ERRORS = [
    (  # touchdown then release
        [FLAT],
        [("touchdown", ("sw_heel", "sw_toe"))],
        [("release", True)],
        r"^resets\[0\]\.kind: a touchdown guard \(guards\[0\]\) is followed by 'impact'",
    ),
    (  # liftoff then impact
        [FLAT, TOE, HEEL],
        [("liftoff", ("st_heel",)), ("touchdown", ("sw_heel",)), ("touchdown", ("st_toe",))],
        [("impact", False), ("impact", True), ("impact", False)],
        r"^resets\[0\]\.kind: a liftoff guard \(guards\[0\]\) is followed by 'release'",
    ),
    (  # a contact on the ground touches down
        [FLAT],
        [("touchdown", ("sw_heel", "st_toe"))],
        [("impact", True)],
        r"^guards\[0\]\.contacts\[1\]: 'st_toe' touches down at the end of domains\[0\] 'flat' "
        r"but is already on the ground there",
    ),
    (  # a contact off the ground lifts off
        [FLAT, TOE, HEEL],
        [("liftoff", ("st_ball",)), ("touchdown", ("sw_heel",)), ("touchdown", ("st_toe",))],
        [("release", False), ("impact", True), ("impact", False)],
        r"^guards\[0\]\.contacts\[0\]: 'st_ball' lifts off at the end of domains\[0\] 'flat' "
        r"but is not one of its contacts \(st_heel, st_toe\)",
    ),
    (  # the liftoff keeps the wrong contact
        [FLAT, HEEL, ("toe", ("st_toe",))],
        [("liftoff", ("st_heel",)), ("touchdown", ("sw_heel",)), ("touchdown", ("st_toe",))],
        [("release", False), ("impact", True), ("impact", False)],
        r"^domains\[1\]\.contacts: after the liftoff of 'st_heel' from domains\[0\] 'flat' the "
        r"next domain's contacts are st_toe \(a release keeps the others\), got st_heel",
    ),
    (  # the touchdown contact is not in the next domain (no relabelling)
        [FLAT, TOE, HEEL],
        [("liftoff", ("st_heel",)), ("touchdown", ("sw_heel",)), ("touchdown", ("sw_toe",))],
        [("release", False), ("impact", True), ("impact", False)],
        r"^guards\[2\]\.contacts\[0\]: 'sw_toe' touches down at the end of domains\[2\] 'heel' "
        r"but is not a contact of the next domain, domains\[0\] 'flat'",
    ),
    (  # the next domain has a contact that is not on the ground
        [HEEL, ("both", ("st_heel", "st_toe", "sw_toe"))],
        [("touchdown", ("st_toe",)), ("touchdown", ("sw_heel",))],
        [("impact", False), ("impact", True)],
        r"^domains\[1\]\.contacts\[2\]: 'sw_toe' is not on the ground after domains\[0\] 'heel'",
    ),
    (  # across a relabelling only the sizes are checked as data
        [FLAT, ("four", ("st_heel", "st_toe", "sw_heel", "sw_toe"))],
        [("touchdown", ("sw_heel",)), ("liftoff", ("sw_toe",))],
        [("impact", True), ("release", False)],
        r"^domains\[1\]\.contacts: after the touchdown of 1 contacts at the end of domains\[0\] "
        r"'flat' \(2 on the ground\), the next domain has 1 to 3 contacts, got 4",
    ),
    (  # the relabelling on the landing of the foot instead of on the heel strike
        [FLAT, TOE, HEEL],
        [("liftoff", ("st_heel",)), ("touchdown", ("sw_heel",)), ("touchdown", ("st_toe",))],
        [("release", False), ("impact", False), ("impact", True)],
        r"^guards\[1\]\.contacts\[0\]: 'sw_heel' touches down at the end of domains\[1\] 'toe' "
        r"but is not a contact of the next domain, domains\[2\] 'heel'$",
    ),
    (  # no relabelling
        [FLAT, TOE, HEEL],
        [("liftoff", ("st_heel",)), ("touchdown", ("st_heel",)), ("touchdown", ("st_toe",))],
        [("release", False), ("impact", False), ("impact", False)],
        r"^resets: no reset relabels; a cycle is one step",
    ),
    (  # names
        [FLAT, ("flat", ("st_toe",))],
        [("liftoff", ("st_heel",)), ("touchdown", ("sw_heel",))],
        [("release", False), ("impact", True)],
        r"^domains\[1\]\.name: duplicate domain name 'flat' \(domains\[0\]\)",
    ),
    (  # a liftoff from a single contact would leave nothing on the ground
        [TOE],
        [("liftoff", ("st_toe",))],
        [("release", True)],
        r"^domains\[0\]\.contacts: after the liftoff of 'st_toe' from domains\[0\] 'toe' \(1 "
        r"contacts\) the next domain has 0, got 1",
    ),
]


@pytest.mark.parametrize(("domains", "guards", "resets", "message"), DATA_ERRORS)
def test_the_cycle_rules_are_checked_as_data(domains, guards, resets, message) -> None:
    with pytest.raises(ValueError, match=message):
        _cycle(domains, guards, resets)


def test_lengths_and_sizes() -> None:
    with pytest.raises(ValueError, match=r"^guards: need one per domain \(1\), got 2"):
        HybridGait(
            [Domain("a", ("stance_foot",))],
            [Guard.touchdown("swing_foot")] * 2,
            [Reset("impact", True)],
        )
    many = [Domain(f"d{i}", ("stance_foot",)) for i in range(MAX_DOMAINS + 1)]
    with pytest.raises(ValueError, match=rf"^domains: at most {MAX_DOMAINS} entries, got 33"):
        HybridGait(many, [], [])
    names = [f"c{i}" for i in range(MAX_CONTACTS + 1)]
    with pytest.raises(ValueError, match=rf"^contacts: at most {MAX_CONTACTS} contacts, got 33"):
        Domain("d", names)
    assert len(Domain("d", names[:-1]).contacts) == MAX_CONTACTS


#: Cycles valid as data that break a rule through the robot's contact mirror.
ROBOT_ERRORS = [
    (  # the heel domain written in the labels before the relabelling
        [FLAT, TOE, ("heel", ("sw_heel",))],
        [
            ("liftoff", ("st_heel",)),
            ("touchdown", ("sw_heel",)),
            ("touchdown", ("st_heel", "st_toe")),
        ],
        [("release", False), ("impact", True), ("impact", False)],
        r"^guards\[1\]\.contacts\[0\]: 'sw_heel' touches down at the end of domains\[1\] 'toe' "
        r"but is not a contact of the next domain, domains\[2\] 'heel' \(its contacts sw_heel "
        r"in the labels before resets\[1\]'s relabelling: st_heel\)",
    ),
    (  # a sole strike whose next domain keeps the old stance toe
        [FLAT, ("three", ("st_heel", "st_toe", "sw_heel"))],
        [("touchdown", ("sw_heel",)), ("liftoff", ("sw_heel",))],
        [("impact", True), ("release", False)],
        r"^domains\[1\]\.contacts\[1\]: 'st_toe' \('sw_toe' before the relabelling\) is not on "
        r"the ground after domains\[0\] 'flat'",
    ),
    (  # double support: the wrong foot lifts off
        [("single", ("stance_foot",)), ("double", ("swing_foot", "stance_foot"))],
        [("touchdown", ("swing_foot",)), ("liftoff", ("swing_foot",))],
        [("impact", False), ("release", True)],
        r"^domains\[0\]\.contacts: after the liftoff of 'swing_foot' from domains\[1\] 'double' "
        r"the next domain's contacts are stance_foot \(a release keeps the others\), got "
        r"stance_foot \(its contacts stance_foot in the labels before resets\[1\]'s "
        r"relabelling: swing_foot\)$",
    ),
]


@pytest.mark.parametrize(("domains", "guards", "resets", "message"), ROBOT_ERRORS)
def test_the_cycle_closes_through_the_contact_mirror(domains, guards, resets, message) -> None:
    gait = _cycle(domains, guards, resets)  # valid as data
    assert HybridGait.from_dict(gait.to_dict()) == gait
    with pytest.raises(ValueError, match=message):
        gait.validate_against(feet_robot())


def test_a_double_support_cycle_with_a_relabelled_release_is_valid() -> None:
    """Point feet with a double-support phase: single support, the swing foot lands
    (impact into both feet), the rear foot lifts off (a release) and the legs swap."""
    robot = problems.get("five_link")
    gait = _cycle(
        [("single", ("stance_foot",)), ("double", ("swing_foot", "stance_foot"))],
        [("touchdown", ("swing_foot",)), ("liftoff", ("stance_foot",))],
        [("impact", False), ("release", True)],
    )
    assert gait.validate_against(robot) is gait
    assert gait.reset_targets(robot) == (("swing_foot", "stance_foot"), ("swing_foot",))
    assert gait.released(robot) == ((), ("stance_foot",))
    # Double support: 2 more constraints; 3 degrees of freedom, 4 actuators.
    assert [d.degrees_of_freedom(robot) for d in gait.domains] == [5, 3]
    assert gait.fully_actuated(robot) == (False, False)


def test_robot_errors_name_the_field_and_list_the_contacts() -> None:
    robot = feet_robot()
    known = "known contacts: stance_foot, swing_foot, st_heel, st_toe, sw_heel, sw_toe$"
    gait = _cycle(
        [("flat", ("st_hel", "st_toe"))], [("touchdown", ("sw_heel", "sw_toe"))], [("impact", True)]
    )
    with pytest.raises(
        ValueError, match=r"^domains\[0\]\.contacts\[0\]: unknown contact 'st_hel'; " + known
    ):
        gait.validate_against(robot)
    gait = _cycle([FLAT], [("touchdown", ("sw_heel", "sw_tow"))], [("impact", True)])
    with pytest.raises(
        ValueError, match=r"^guards\[0\]\.contacts\[1\]: unknown contact 'sw_tow'; " + known
    ):
        gait.validate_against(robot)
    # Two names for one point of a link.
    same = robot.replace(
        contacts=(
            *robot.contacts,
            Contact("st_end", "stance_shin", None, 0.0),
            Contact("sw_end", "swing_shin", None, 0.0),
        )
    )
    gait = _cycle(
        [("flat", ("stance_foot", "st_end"))], [("touchdown", ("swing_foot",))], [("impact", True)]
    )
    with pytest.raises(
        ValueError,
        match=r"^domains\[0\]\.contacts\[1\]: 'st_end' is the same point of link 'stance_shin' "
        r"as 'stance_foot'",
    ):
        gait.validate_against(same)
    with pytest.raises(ValueError, match=r"^contacts\[0\]: unknown contact 'st_hel'"):
        Domain("d", ("st_hel",)).degrees_of_freedom(robot)


def test_swing_contacts_are_those_off_the_links_on_the_ground() -> None:
    robot = feet_robot()
    flat, toe, heel = HybridGait.heel_toe(robot).domains
    # The shin carries the stance foot, its heel and toe: none of them is a swing
    # contact of a domain on that shin.
    assert flat.swing_contacts(robot) == ("swing_foot", "sw_heel", "sw_toe")
    assert toe.swing_contacts(robot) == heel.swing_contacts(robot) == flat.swing_contacts(robot)
    double = Domain("double", ("stance_foot", "swing_foot"))
    assert double.swing_contacts(robot) == ()


# ------------------------------------------------------------ hostile data
def test_hostile_documents_are_one_clean_error() -> None:
    base = heel_toe_data()
    deep: Any = "st_toe"
    for _ in range(100_000):
        deep = [deep]
    hostile: list[Any] = [
        None,
        [],
        "gaitopt.hybrid",
        {1: "x"},
        _with("domains", [base["domains"][0]] * 1_000_000),
        _with("domains.0.contacts", ["st_heel"] * 1_000_000),
        _with("domains.0.contacts", deep),
        _with("domains.0.contacts", [deep]),
        _with("guards.0", {"kind": "liftoff", "contacts": ["st_heel"], "x": deep}),
        _with("domains.0.name", "a" * 1_000_000 + " "),
        _with("domains.0.friction", 10**400),
        _with("domains.0.friction", -(10**400)),
        _with("domains.0.friction", float("nan")),
        _with("domains.0", {**base["domains"][0], None: 1}),
        _with("version", 10**100),
    ]
    for data in hostile:
        with pytest.raises(ValueError) as info:
            HybridGait.from_dict(data)
        text = str(info.value)
        assert "\n" not in text and len(text) < 600, text[:200]
        assert text.split(":")[0] in {
            "hybrid gait",
            "domains",
            "domains[0]",
            "domains[0].contacts",
            "domains[0].contacts[0]",
            "domains[0].name",
            "domains[0].friction",
            "guards[0]",
            "version",
        }, text


def test_import_is_light_and_the_names_are_exported() -> None:
    code = (
        "import sys, gaitopt.hybrid\n"
        "heavy = [m for m in ('casadi', 'scipy', 'matplotlib', 'gaitopt.model') "
        "if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    for name in ("Domain", "Guard", "HybridGait", "Reset"):
        assert getattr(gaitopt, name) is getattr(hybrid, name)
    assert hybrid.NAME_PATTERN.pattern == robot_module.NAME_PATTERN.pattern


def test_the_module_docstring_example_runs() -> None:
    result = doctest.testmod(hybrid, raise_on_error=False, verbose=False)
    assert result.attempted >= 2 and result.failed == 0


# ----------------------------------------------------------------- schema
def test_the_schema_is_valid_shipped_and_matches_the_classes() -> None:
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    hybrid_schema()["properties"].clear()
    assert hybrid_schema() == SCHEMA
    path = Path(hybrid.__file__).with_name(hybrid.SCHEMA_FILE)
    assert json.loads(path.read_text(encoding="utf-8")) == SCHEMA
    with open(ROOT / "pyproject.toml", "rb") as fh:
        data = tomllib.load(fh)
    assert hybrid.SCHEMA_FILE in data["tool"]["setuptools"]["package-data"]["gaitopt"]
    props = SCHEMA["properties"]
    assert props["format"]["const"] == HYBRID_FORMAT
    assert props["version"]["const"] == HYBRID_FORMAT_VERSION
    for key in ("domains", "guards", "resets"):
        assert props[key]["maxItems"] == MAX_DOMAINS and props[key]["minItems"] == 1
    defs = SCHEMA["$defs"]
    assert defs["contacts"]["maxItems"] == MAX_CONTACTS
    assert (
        defs["identifier"]["pattern"]
        == "^" + robot_module.NAME_PATTERN.pattern.replace("(?:", "(") + "$"
    )
    assert defs["guard"]["properties"]["kind"]["enum"] == list(GUARD_KINDS)
    assert defs["reset"]["properties"]["kind"]["enum"] == list(RESET_KINDS)
    assert defs["domain"]["properties"]["friction"]["maximum"] == MAX_FRICTION
    for kind, obj in ((Domain, defs["domain"]), (Guard, defs["guard"]), (Reset, defs["reset"])):
        assert obj["additionalProperties"] is False
        fields = dataclasses.fields(kind)
        assert set(obj["properties"]) == {f.name for f in fields}
        required = {f.name for f in fields if f.default is dataclasses.MISSING}
        assert set(obj["required"]) == required
        for f in fields:
            if f.name not in required:
                assert obj["properties"][f.name]["default"] == f.default, (kind, f.name)


def test_the_schemas_page_example_is_the_heel_toe_cycle() -> None:
    text = (ROOT / "docs" / "schemas.md").read_text(encoding="utf-8")
    section = text.split("## Hybrid gaits (`gaitopt.hybrid`, JSON)", 1)[1]
    block = section.split("```json\n", 1)[1].split("```", 1)[0]
    data = json.loads(block)
    VALIDATOR.validate(data)
    assert HybridGait.from_dict(data) == HybridGait.heel_toe(feet_robot())
    with pytest.raises(ValueError, match=r"^domains\[0\]\.friction: must be <= 10, got 12\.0$"):
        HybridGait.from_dict(_with("domains.0.friction", 12.0, data))
