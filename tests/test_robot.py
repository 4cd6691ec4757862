"""Robot descriptions: validation, topology, serialisation, presets."""

from __future__ import annotations

import json
import math

import pytest

from gaitopt import problems
from gaitopt.model.robot import Contact, Link, PointMass, RobotSpec, load_robot


def two_leg(**kw) -> RobotSpec:
    links = kw.pop(
        "links",
        (
            Link("a", 1.0, 5.0, 0.5),
            Link("b", 1.0, 5.0, 0.5, parent="a", offset=0.0),
        ),
    )
    feet = kw.pop("feet", (Contact("f1", "a"), Contact("f2", "b")))
    return RobotSpec("r", links=links, feet=feet, **kw)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Link("a", 0.0, 1.0, 0.0), r"links\['a'\]\.length: must be > 0"),
        (lambda: Link("a", -1.0, 1.0, 0.0), r"links\['a'\]\.length: must be > 0"),
        (lambda: Link("a", 1.0, -1.0, 0.5), r"links\['a'\]\.mass: must be >= 0"),
        (lambda: Link("a", 1.0, 1.0, 0.5, inertia=-0.1), r"links\['a'\]\.inertia: must be >= 0"),
        (lambda: Link("a", 1.0, 1.0, 1.5), r"links\['a'\]\.com: must lie in \[0, length\]"),
        (lambda: Link("a", 1.0, 1.0, -0.1), r"links\['a'\]\.com: must lie in \[0, length\]"),
        (lambda: Link("a", math.nan, 1.0, 0.5), r"links\['a'\]\.length: must be finite"),
        (lambda: Link("a", 1.0, math.inf, 0.5), r"links\['a'\]\.mass: must be finite"),
        (lambda: Link("a", 1.0, 1.0, 0.5, direction="left"), r"direction: must be 'down' or 'up'"),
        (lambda: Link("", 1.0, 1.0, 0.5), r"links\[\]\.name"),
        (lambda: PointMass("h", "a", 0.0, 0.0), r"point_masses\['h'\]\.mass: must be > 0"),
        (
            lambda: PointMass("h", "a", math.nan, 1.0),
            r"point_masses\['h'\]\.distance: must be finite",
        ),
        (lambda: two_leg(slope=0.8), r"slope: must lie in \(-pi/4, pi/4\)"),
        (lambda: two_leg(slope=-math.pi / 4), r"slope: must lie in \(-pi/4, pi/4\)"),
        (lambda: two_leg(g=0.0), r"g: must be > 0"),
        (lambda: two_leg(g=math.nan), r"g: must be finite"),
        (
            lambda: two_leg(links=(Link("a", 1, 1, 0.5), Link("b", 1, 1, 0.5, parent="zz"))),
            r"links\['b'\]\.parent: unknown link 'zz'",
        ),
        (
            lambda: two_leg(links=(Link("a", 1, 1, 0.5), Link("a", 1, 1, 0.5, parent="a"))),
            r"links: duplicate link name 'a'",
        ),
        (
            lambda: two_leg(
                links=(
                    Link("a", 1, 1, 0.5),
                    Link("b", 1, 1, 0.5, parent="c"),
                    Link("c", 1, 1, 0.5, parent="b"),
                )
            ),
            r"cycle",
        ),
        (
            lambda: two_leg(links=(Link("a", 1, 1, 0.5), Link("b", 1, 1, 0.5))),
            r"exactly one link must have parent=None",
        ),
        (
            lambda: two_leg(links=(Link("a", 1, 0, 0.5), Link("b", 1, 1, 0.5, parent="a"))),
            r"links\['a'\]: has no inertia at all",
        ),
        (lambda: two_leg(feet=(Contact("f1", "a"),)), r"feet: need exactly 2 contact points"),
        (lambda: two_leg(feet=()), r"feet: need exactly 2 contact points"),
        (
            lambda: two_leg(feet=(Contact("f1", "a"), Contact("f2", "zz"))),
            r"feet\['f2'\]\.link: unknown link 'zz'",
        ),
        (
            lambda: two_leg(feet=(Contact("f1", "a"), Contact("f2", "b", 2.0))),
            r"feet\['f2'\]\.distance: must lie in \[0, 1\.0\]",
        ),
        (
            lambda: two_leg(
                links=(Link("a", 1, 1, 0.5), Link("b", 1, 1, 0.5, parent="a", offset=1.5))
            ),
            r"links\['b'\]\.offset: must lie in \[0, 1\.0\]",
        ),
        (
            lambda: two_leg(point_masses=(PointMass("h", "zz", 0.0, 1.0),)),
            r"point_masses\['h'\]\.link: unknown link 'zz'",
        ),
        (
            lambda: two_leg(point_masses=(PointMass("h", "a", 3.0, 1.0),)),
            r"point_masses\['h'\]\.distance: must lie in \[0, 1\.0\]",
        ),
        (
            lambda: two_leg(
                links=(
                    Link("t", 1, 1, 0.5, direction="up"),
                    Link("a", 1, 1, 0.5, parent="t", offset=0.0),
                    Link("a2", 1, 1, 0.5, parent="a"),
                    Link("b", 1, 1, 0.5, parent="t", offset=0.0),
                ),
                feet=(Contact("f1", "a2"), Contact("f2", "b")),
            ),
            r"leg relabelling at impact needs legs with the same number of links",
        ),
    ],
)
def test_bad_input_names_field_and_range(make, match) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_presets_legs_and_mirror() -> None:
    five = problems.get("five_link")
    assert five.legs == (("stance_shin", "stance_thigh"), ("swing_shin", "swing_thigh"))
    assert five.mirror["torso"] == "torso"
    assert five.mirror["stance_shin"] == "swing_shin"
    cg = problems.get("compass_gait")
    assert cg.legs == (("stance_leg",), ("swing_leg",))
    assert cg.leg_length == pytest.approx(1.0)
    assert five.leg_length == pytest.approx(0.412 + 0.385)
    assert five.total_mass == pytest.approx(5.9 + 2 * 13.2 + 2 * 7.7)
    assert problems.get("rabbit").total_mass == pytest.approx(12 + 2 * 6.8 + 2 * 3.2)


def test_five_link_matches_table_1() -> None:
    r = problems.get("five_link").link_map
    assert (r["torso"].length, r["torso"].mass) == (0.204, 5.9)
    assert r["torso"].inertia == pytest.approx(5.9 * 0.204**2 / 12)
    assert (r["stance_thigh"].length, r["stance_thigh"].mass, r["stance_thigh"].inertia) == (
        0.412,
        13.2,
        0.56,
    )
    assert (r["swing_shin"].length, r["swing_shin"].mass, r["swing_shin"].inertia) == (
        0.385,
        7.7,
        0.28,
    )
    assert r["stance_shin"].com == pytest.approx(0.385 / 2)


def test_overrides_and_unknown_names() -> None:
    r = problems.get("compass_gait", slope=0.05, g=9.8)
    assert (r.slope, r.g) == (0.05, 9.8)
    assert problems.get("compass_gait", m_h=12.0).point_masses[0].mass == 12.0
    with pytest.raises(ValueError, match=r"unknown problem 'walker'; known problems: compass_gait"):
        problems.get("walker")
    with pytest.raises(ValueError, match=r"mass_of_moon: unknown parameter of problem 'rabbit'"):
        problems.get("rabbit", mass_of_moon=1.0)
    with pytest.raises(ValueError, match=r"slope: must lie in"):
        problems.get("five_link", slope=1.0)
    assert problems.get("compass_gait", actuated=True).links[1].actuated


@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("name", problems.names())
def test_round_trip(tmp_path, name: str, suffix: str) -> None:
    robot = problems.get(name)
    path = robot.save(tmp_path / f"robot{suffix}")
    back = load_robot(path)
    assert back == robot
    assert back.to_dict() == robot.to_dict()
    assert not list(tmp_path.glob("*.tmp"))


def test_loading_is_plain_data(tmp_path) -> None:
    path = tmp_path / "bad.json"
    data = problems.get("compass_gait").to_dict()
    data["links"][0]["length"] = "__import__('os').system('echo hacked')"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"links\['stance_leg'\]\.length: must be a real number"):
        load_robot(path)
    data = problems.get("compass_gait").to_dict()
    data["links"][0]["colour"] = "red"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"links\[0\]: unknown keys \['colour'\]"):
        load_robot(path)
    with pytest.raises(ValueError, match=r"suffix must be \.toml, \.json or \.urdf"):
        load_robot(tmp_path / "robot.yaml")


def test_with_link_revalidates() -> None:
    robot = problems.get("five_link")
    heavier = robot.with_link("stance_thigh", mass=13.2 * 1.3)
    assert heavier.link_map["stance_thigh"].mass == pytest.approx(17.16)
    with pytest.raises(ValueError, match=r"links\['torso'\]\.com"):
        robot.with_link("torso", com=1.0)
    with pytest.raises(ValueError, match=r"unknown link 'head'"):
        robot.with_link("head", mass=1.0)


def test_actuated_joints_are_the_inputs_in_link_order() -> None:
    five = problems.get("five_link")
    # The root (the torso) has no joint; the knees and hips are driven, in link order.
    assert five.actuated_joints == ("stance_knee", "stance_hip", "swing_hip", "swing_knee")
    passive_knee = five.with_link("swing_shin", actuated=False)
    assert passive_knee.actuated_joints == ("stance_knee", "stance_hip", "swing_hip")
    r = two_leg(
        links=(Link("a", 1.0, 5.0, 0.5), Link("b", 1, 5, 0.5, parent="a", offset=0.0, joint="hip"))
    )
    assert r.actuated_joints == ("hip",)
    assert (
        two_leg(
            links=(
                Link("a", 1.0, 5.0, 0.5),
                Link("b", 1, 5, 0.5, parent="a", offset=0.0, actuated=False),
            )
        ).actuated_joints
        == ()
    )
