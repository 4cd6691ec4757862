"""The JSON Schema of robot descriptions: the dataclasses' fields, the presets valid,
bad documents refused by the schema and by RobotSpec alike."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from gaitopt import problems
from gaitopt.apps.cli import main
from gaitopt.model import robot as robot_module
from gaitopt.model.robot import (
    MAX_LINKS,
    MAX_NORMAL,
    Contact,
    Link,
    PointMass,
    RobotSpec,
    load_robot,
    robot_schema,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
THREE_LINK = ROOT / "examples" / "robots" / "three_link.toml"
SCHEMA = robot_schema()
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)

#: The schema's object for each dataclass.
OBJECTS: dict[type, dict[str, Any]] = {
    RobotSpec: SCHEMA,
    Link: SCHEMA["$defs"]["link"],
    Contact: SCHEMA["$defs"]["contact"],
    PointMass: SCHEMA["$defs"]["point_mass"],
}


def _init_fields(kind: type) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(kind) if f.init]


def _required(kind: type) -> set[str]:
    return {
        f.name
        for f in _init_fields(kind)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }


# ------------------------------------------------------- (a) no drift
def test_the_schema_is_a_valid_draft_2020_12_schema() -> None:
    assert SCHEMA["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    # A fresh copy each call: editing one does not change the next.
    robot_schema()["properties"].clear()
    assert robot_schema() == SCHEMA


def test_the_schema_file_is_the_package_data_and_pyproject_ships_it() -> None:
    path = Path(robot_module.__file__).with_name(robot_module.SCHEMA_FILE)
    assert json.loads(path.read_text(encoding="utf-8")) == SCHEMA
    with open(ROOT / "pyproject.toml", "rb") as fh:
        data = tomllib.load(fh)
    assert "robot.schema.json" in data["tool"]["setuptools"]["package-data"]["gaitopt.model"]
    assert any(d.startswith("jsonschema") for d in data["project"]["optional-dependencies"]["dev"])


@pytest.mark.parametrize("kind", list(OBJECTS), ids=lambda k: k.__name__)
def test_properties_and_required_are_the_dataclass_fields(kind: type) -> None:
    obj = OBJECTS[kind]
    assert obj["type"] == "object" and obj["additionalProperties"] is False
    assert set(obj["properties"]) == {f.name for f in _init_fields(kind)}
    assert set(obj["required"]) == _required(kind)
    # Every documented default is the dataclass's default.
    for f in _init_fields(kind):
        prop = obj["properties"][f.name]
        assert prop.get("description"), (kind.__name__, f.name)
        if f.name in obj["required"]:
            assert "default" not in prop, (kind.__name__, f.name)
            continue
        want = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        want = list(want) if isinstance(want, tuple) else want
        assert prop["default"] == want, (kind.__name__, f.name)


def _types(prop: dict[str, Any]) -> set[str]:
    """The JSON types a property allows (following ``$ref`` and ``anyOf``)."""
    if "$ref" in prop:
        ref = SCHEMA["$defs"][prop["$ref"].rsplit("/", 1)[1]]
        return _types({**ref, **{k: v for k, v in prop.items() if k != "$ref"}})
    if "anyOf" in prop:
        return set().union(*(_types(p) for p in prop["anyOf"]))
    if "enum" in prop:
        return {"string"} if all(isinstance(v, str) for v in prop["enum"]) else {"?"}
    kinds = prop["type"]
    return {kinds} if isinstance(kinds, str) else set(kinds)


#: A dataclass annotation -> the JSON types of its schema property.
ANNOTATION_TYPES = {
    "str": {"string"},
    "str | None": {"string", "null"},
    "float": {"number"},
    "float | None": {"number", "null"},
    "bool": {"boolean"},
    "Direction": {"string"},
    "tuple[Link, ...]": {"array"},
    "tuple[Contact, ...]": {"array"},
    "tuple[PointMass, ...]": {"array"},
}


@pytest.mark.parametrize("kind", list(OBJECTS), ids=lambda k: k.__name__)
def test_the_types_are_the_dataclass_annotations(kind: type) -> None:
    """A float field is a JSON number (never a string or a bool), an optional one may
    be null, a name is an identifier string."""
    obj = OBJECTS[kind]
    for f in _init_fields(kind):
        assert _types(obj["properties"][f.name]) == ANNOTATION_TYPES[str(f.type)], f.name
        if str(f.type).startswith("str") and f.name != "source":  # a name: an identifier
            assert "#/$defs/identifier" in json.dumps(obj["properties"][f.name]), f.name


def test_the_limits_are_the_modules_constants() -> None:
    props = SCHEMA["properties"]
    assert props["links"]["maxItems"] == props["point_masses"]["maxItems"] == MAX_LINKS
    assert props["contacts"]["maxItems"] == MAX_LINKS
    assert props["contacts"]["items"] == props["feet"]["items"]  # one item schema
    assert props["feet"]["minItems"] == props["feet"]["maxItems"] == 2
    assert props["links"]["minItems"] == 1
    assert props["slope"]["exclusiveMaximum"] == -props["slope"]["exclusiveMinimum"] == math.pi / 4
    normal = SCHEMA["$defs"]["normal"]
    assert normal["maximum"] == -normal["minimum"] == MAX_NORMAL
    assert SCHEMA["$defs"]["link"]["properties"]["direction"]["enum"] == ["down", "up"]


# --------------------------------------------------- (b) valid files
@pytest.mark.parametrize(
    "name", ["compass_gait", "five_link", "rabbit", "seven_link", "seven_link_passive"]
)
def test_every_preset_validates(name: str) -> None:
    assert set(problems.names()) | set(problems.INTERIM) >= {
        "compass_gait",
        "five_link",
        "rabbit",
        "seven_link",
        "seven_link_passive",
    }
    VALIDATOR.validate(problems.get(name).to_dict())


def test_the_example_file_and_a_robot_with_every_field_validate() -> None:
    with open(THREE_LINK, "rb") as fh:
        data = tomllib.load(fh)
    VALIDATOR.validate(data)
    full = _full_doc()
    VALIDATOR.validate(full)
    RobotSpec.from_dict(full)
    VALIDATOR.validate(json.loads(json.dumps(RobotSpec.from_dict(full).to_dict())))


def _full_doc() -> dict[str, Any]:
    """The example, with every optional field set (nulls where None is allowed)."""
    with open(THREE_LINK, "rb") as fh:
        data = tomllib.load(fh)
    data["links"][0].update(parent=None, offset=None, actuated=False, com_normal=0.01)
    data["links"][1].update(com_normal=-0.02)
    data["links"][2].update(com_normal=-0.02, joint=None)
    data["feet"][0].update(distance=0.8, normal=None)
    data["feet"][1].update(distance=None, normal=0.0)
    data["point_masses"] = [{"name": "hip_mass", "link": "torso", "distance": 0.0, "mass": 2.0}]
    data["contacts"] = [
        {"name": "st_heel", "link": "stance_leg", "distance": 0.8, "normal": -0.05},
        {"name": "sw_heel", "link": "swing_leg", "distance": None, "normal": -0.05},
        {"name": "head", "link": "torso"},
    ]
    return data


def _contacts(d: dict[str, Any]) -> None:
    """A heel on each leg (mirror images) and a head on the torso (needs no mirror)."""
    d["contacts"] = [
        {"name": "st_heel", "link": "stance_leg", "normal": -0.05},
        {"name": "sw_heel", "link": "swing_leg", "normal": -0.05},
        {"name": "head", "link": "torso"},
    ]


def _contact(index: int, key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def fn(d: dict[str, Any]) -> None:
        _contacts(d)
        d["contacts"][index][key] = value

    return fn


def _contact_drop(index: int, key: str) -> Callable[[dict[str, Any]], None]:
    def fn(d: dict[str, Any]) -> None:
        _contacts(d)
        d["contacts"][index].pop(key)

    return fn


# ------------------------------------------------ (c) bad documents
def _edit(fn: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    with open(THREE_LINK, "rb") as fh:
        data = tomllib.load(fh)
    fn(data)
    return data


def _set(where: str, index: int, key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def fn(d: dict[str, Any]) -> None:
        d[where][index][key] = value

    return fn


def _top(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def fn(d: dict[str, Any]) -> None:
        d[key] = value

    return fn


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda d: d.pop(key)


def _many_links(d: dict[str, Any]) -> None:
    d["links"] += [
        {"name": f"extra{i}", "parent": "torso", "length": 0.1, "mass": 1.0, "com": 0.05}
        for i in range(MAX_LINKS - 2)
    ]


def _three_feet(d: dict[str, Any]) -> None:
    d["feet"].append({"name": "third_foot", "link": "torso"})


#: (id, edit, what RobotSpec's message starts with or holds).
BAD: list[tuple[str, Callable[[dict[str, Any]], None], str]] = [
    ("mass-string", _set("links", 1, "mass", "7.7"), "links['stance_leg'].mass: must be a real"),
    ("mass-bool", _set("links", 1, "mass", True), "links['stance_leg'].mass: must be a real"),
    ("mass-negative", _set("links", 1, "mass", -1.0), "links['stance_leg'].mass: must be >= 0"),
    ("length-negative", _set("links", 0, "length", -0.5), "links['torso'].length: must be > 0"),
    ("length-zero", _set("links", 0, "length", 0), "links['torso'].length: must be > 0"),
    ("com-outside", _set("links", 2, "com", -0.1), "links['swing_leg'].com: must lie in [0,"),
    ("inertia-negative", _set("links", 2, "inertia", -1e-3), "links['swing_leg'].inertia"),
    ("inertia-list", _set("links", 2, "inertia", [0.2]), "links['swing_leg'].inertia"),
    ("offset-negative", _set("links", 1, "offset", -0.1), "links['stance_leg'].offset"),
    ("offset-string", _set("links", 1, "offset", "end"), "links['stance_leg'].offset"),
    ("direction-wrong", _set("links", 0, "direction", "left"), "links['torso'].direction"),
    ("direction-upper", _set("links", 0, "direction", "UP"), "links['torso'].direction"),
    ("actuated-int", _set("links", 1, "actuated", 1), "links['stance_leg'].actuated"),
    ("actuated-string", _set("links", 1, "actuated", "yes"), "links['stance_leg'].actuated"),
    ("com-normal-far", _set("links", 0, "com_normal", 200.0), "links['torso'].com_normal"),
    ("com-normal-str", _set("links", 0, "com_normal", "0.1"), "links['torso'].com_normal"),
    ("link-name-space", _set("links", 0, "name", "my torso"), "links[].name"),
    ("link-name-int", _set("links", 0, "name", 3), "links[].name"),
    ("parent-int", _set("links", 1, "parent", 0), "links['stance_leg'].parent"),
    ("joint-empty", _set("links", 1, "joint", ""), "links['stance_leg'].joint"),
    ("link-unknown-key", _set("links", 1, "colour", "red"), "links[1]: unknown keys ['colour']"),
    ("link-missing-mass", lambda d: d["links"][1].pop("mass"), "links[1]: missing required keys"),
    ("foot-normal-far", _set("feet", 0, "normal", -101.0), "feet['stance_foot'].normal"),
    ("foot-normal-bool", _set("feet", 0, "normal", False), "feet['stance_foot'].normal"),
    ("foot-distance-neg", _set("feet", 1, "distance", -0.2), "feet['swing_foot'].distance"),
    ("foot-distance-str", _set("feet", 1, "distance", "0.8"), "feet['swing_foot'].distance"),
    ("foot-unknown-key", _set("feet", 1, "radius", 0.02), "feet[1]: unknown keys ['radius']"),
    ("foot-missing-link", lambda d: d["feet"][1].pop("link"), "feet[1]: missing required keys"),
    ("three-feet", _three_feet, "feet: need exactly 2 contact points"),
    ("one-foot", lambda d: d["feet"].pop(), "feet: need exactly 2 contact points"),
    ("no-links", _top("links", []), "links: need at least one link"),
    ("links-a-table", _top("links", {"torso": {}}), "links: must be a list"),
    ("too-many-links", _many_links, f"links: at most {MAX_LINKS} entries"),
    (
        "point-mass-zero",
        _top("point_masses", [{"name": "m", "link": "torso", "distance": 0.0, "mass": 0}]),
        "point_masses['m'].mass: must be > 0",
    ),
    (
        "point-mass-no-distance",
        _top("point_masses", [{"name": "m", "link": "torso", "mass": 1.0}]),
        "point_masses[0]: missing required keys ['distance']",
    ),
    ("unknown-key", _top("colour", "red"), "robot description: unknown keys ['colour']"),
    ("missing-name", _drop("name"), "robot description: missing required key 'name'"),
    ("missing-feet", _drop("feet"), "robot description: missing required key 'feet'"),
    ("name-not-identifier", _top("name", "my robot"), "name: must be a non-empty identifier"),
    ("g-zero", _top("g", 0.0), "g: must be > 0"),
    ("g-string", _top("g", "9.81"), "g: must be a real number"),
    ("slope-steep", _top("slope", 0.8), "slope: must lie in (-pi/4, pi/4)"),
    ("slope-bool", _top("slope", False), "slope: must be a real number"),
    ("source-number", _top("source", 1.0), "source: must be a string"),
    # Contacts: the items are the feet's, and the messages name the contacts list.
    ("contact-distance-str", _contact(0, "distance", "0.8"), "contacts['st_heel'].distance"),
    ("contact-distance-neg", _contact(1, "distance", -0.1), "contacts['sw_heel'].distance"),
    ("contact-normal-far", _contact(0, "normal", 150.0), "contacts['st_heel'].normal: must lie"),
    ("contact-normal-bool", _contact(0, "normal", True), "contacts['st_heel'].normal"),
    ("contact-name-space", _contact(0, "name", "st heel"), "contacts[].name"),
    ("contact-link-int", _contact(2, "link", 0), "contacts['head'].link"),
    ("contact-unknown-key", _contact(2, "radius", 0.1), "contacts[2]: unknown keys ['radius']"),
    ("contact-missing-link", _contact_drop(1, "link"), "contacts[1]: missing required keys"),
    ("contacts-a-table", _top("contacts", {"st_heel": {}}), "contacts: must be a list"),
    ("contacts-a-string", _top("contacts", "st_heel"), "contacts: must be a list"),
    ("contact-a-number", _top("contacts", [1.0]), "contacts[0]: expected Contact or a table"),
]


@pytest.mark.parametrize(("edit", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_documents_are_refused_by_the_schema_and_by_robotspec(
    edit: Callable[[dict[str, Any]], None], message: str
) -> None:
    doc = _edit(edit)
    errors = list(VALIDATOR.iter_errors(copy.deepcopy(doc)))
    assert errors, "the schema accepts it"
    with pytest.raises(ValueError) as info:
        RobotSpec.from_dict(doc)
    text = str(info.value)
    assert message in text, text
    assert "\n" not in text


#: Contacts the schema accepts and RobotSpec refuses (checks across fields): (id, edit,
#: what the message holds).
CROSS: list[tuple[str, Callable[[dict[str, Any]], None], str]] = [
    ("unknown-link", _contact(2, "link", "head_link"), "contacts['head'].link: unknown link"),
    (
        "missing-mirror",
        lambda d: (_contacts(d), d["contacts"].pop(1)),
        "contacts['st_heel']: has no mirror image: no contact on link 'swing_leg'",
    ),
    (
        "mirror-elsewhere",
        _contact(1, "normal", 0.05),
        "contacts['st_heel']: has no mirror image",
    ),
    ("duplicate", _contact(2, "name", "st_heel"), "contacts[2].name: duplicate contact name"),
    ("a-foot-name", _contact(2, "name", "swing_foot"), "contacts[2].name: duplicate contact"),
    ("the-hip", _contact(2, "name", "hip"), "contacts[2].name: 'hip' is already a point"),
    ("a-link-com", _contact(2, "name", "torso_com"), "contacts[2].name: 'torso_com' is already"),
    ("a-joint", _contact(2, "name", "swing_hip"), "contacts[2].name: 'swing_hip' is already"),
    (
        "beyond-the-link",
        _contact(2, "distance", 0.6),
        "contacts['head'].distance: must lie in [0, 0.5] m, got 0.6",
    ),
]


@pytest.mark.parametrize(("edit", "message"), [c[1:] for c in CROSS], ids=[c[0] for c in CROSS])
def test_contact_checks_across_fields_are_robotspecs(
    edit: Callable[[dict[str, Any]], None], message: str
) -> None:
    """The schema's documented limit: it cannot see names, links and mirrors across the
    document, so it accepts these; RobotSpec refuses each, naming the contact."""
    doc = _edit(edit)
    VALIDATOR.validate(copy.deepcopy(doc))
    with pytest.raises(ValueError) as info:
        RobotSpec.from_dict(doc)
    text = str(info.value)
    assert message in text and "\n" not in text, text
    # The corpus's base, with the contacts but without the edit, is valid.
    ok = _edit(_contacts)
    assert [c.name for c in RobotSpec.from_dict(ok).contacts] == ["st_heel", "sw_heel", "head"]


def test_the_unedited_document_of_the_corpus_is_valid() -> None:
    """The corpus's base is valid for both: each rejection is its edit's."""
    doc = _edit(lambda d: None)
    VALIDATOR.validate(doc)
    assert RobotSpec.from_dict(doc).name == "three_link"


# ------------------------------------------------------------ the CLI
def test_gaitopt_robot_schema_prints_the_schema(capsys) -> None:
    assert main(["robot", "schema"]) == 0
    assert json.loads(capsys.readouterr().out) == SCHEMA


def test_gaitopt_robot_schema_validates_a_saved_robot_in_a_fresh_process(tmp_path) -> None:
    """The printed schema is what a third-party validator reads (`gaitopt robot schema >
    robot.schema.json`), and a description saved as JSON validates against it."""
    out = subprocess.run(
        [sys.executable, "-m", "gaitopt", "robot", "schema"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    schema = json.loads(out)
    saved = problems.get("rabbit").save(tmp_path / "rabbit.json")
    jsonschema.Draft202012Validator(schema).validate(json.loads(saved.read_text()))
    assert load_robot(saved) == problems.get("rabbit")
