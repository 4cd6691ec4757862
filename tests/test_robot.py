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


# ------------------------------------------------- the seven-link presets (feet)
SEVEN = ("seven_link", "seven_link_passive")


def test_the_seven_link_presets_are_reachable_but_not_listed() -> None:
    """get, module, parameters and default_problem take their names; names() does not
    list them. seven_link's default problem is the flat-foot cycle with margins (100 N
    on the heel and on the toe, 130 N m of the plant's 150, 1.5 cm of swing
    clearance); seven_link_passive's stays the pivot on the sole (with passive ankles a
    flat foot is not fully actuated)."""
    assert set(SEVEN) == set(problems.INTERIM)
    assert not set(SEVEN) & set(problems.names())
    for name in SEVEN:
        robot, spec = problems.default_problem(name)
        assert robot == problems.get(name) and robot.name == name
        assert spec == problems.default_gait(name)
        assert problems.parameters(name)["ankle_height"] == 0.06825
    flat = problems.default_gait("seven_link")
    assert flat.hzd is None and flat.hybrid is not None
    (domain,) = flat.hybrid.domains
    assert domain.name == "flat" and domain.contacts == ("st_heel", "st_toe")
    assert domain.min_normal_force == 100.0 and domain.clearance == 0.015
    assert flat.torque_limit == 130.0
    passive = problems.default_gait("seven_link_passive")
    assert passive.hzd is None and passive.hybrid is None
    assert "not fully actuated" in (
        problems.module("seven_link_passive").default_gait.__doc__ or ""
    )
    with pytest.raises(
        ValueError, match=r"known problems: .*rabbit, seven_link, seven_link_passive"
    ):
        problems.get("eight_link")


def test_the_seven_link_preset_is_winters_adult_with_heels_and_toes() -> None:
    """Winter's Table 4.1 for 70 kg and 1.75 m: segment masses as fractions of the total,
    lengths as fractions of the height; the feet's contact points under the ankle, at the
    heel and at the toe, mirrored; the passive variant differs only in its ankles."""
    robot = problems.get("seven_link")
    M, H = 70.0, 1.75
    by = robot.link_map
    assert robot.total_mass == pytest.approx(M, rel=1e-12)
    for part, mass, length in (
        ("torso", 0.678, 0.288),
        ("stance_thigh", 0.100, 0.245),
        ("stance_shin", 0.0465, 0.246),
        ("swing_foot", 0.0145, 0.039),
    ):
        assert by[part].mass == pytest.approx(mass * M, rel=1e-12), part
        assert by[part].length == pytest.approx(length * H, rel=1e-12), part
    assert by["stance_thigh"].com == pytest.approx(0.433 * 0.245 * H, abs=5e-5)
    assert robot.legs == (
        ("stance_foot", "stance_shin", "stance_thigh"),
        ("swing_foot", "swing_shin", "swing_thigh"),
    )
    assert robot.leg_length == pytest.approx(0.06825 + 0.4305 + 0.42875, rel=1e-12)
    assert problems.module("seven_link").LEG_LENGTH == pytest.approx(robot.leg_length, rel=1e-15)
    assert robot.actuated_joints == (
        "stance_ankle",
        "stance_knee",
        "stance_hip",
        "swing_hip",
        "swing_knee",
        "swing_ankle",
    )
    assert list(robot.contact_points) == [
        "stance_sole",
        "swing_sole",
        "st_heel",
        "st_toe",
        "sw_heel",
        "sw_toe",
    ]
    assert robot.contact_mirror == {
        "stance_sole": "swing_sole",
        "swing_sole": "stance_sole",
        "st_heel": "sw_heel",
        "st_toe": "sw_toe",
        "sw_heel": "st_heel",
        "sw_toe": "st_toe",
    }
    # The foot is heel_length + toe_length long (Winter: 0.152 H), the toe ahead.
    pts = robot.contact_points
    assert pts["st_toe"].normal - pts["st_heel"].normal == pytest.approx(0.152 * H, abs=1e-3)
    passive = problems.get("seven_link_passive")
    assert passive.actuated_joints == ("stance_knee", "stance_hip", "swing_hip", "swing_knee")
    assert passive.replace(name="seven_link", source=robot.source) == robot.replace(
        links=passive.links
    )
    assert [lk.actuated for lk in passive.links if lk.name.endswith("foot")] == [False, False]


def test_the_seven_link_parameters_move_the_contacts_and_are_checked() -> None:
    longer = problems.get("seven_link", heel_length=0.08, toe_length=0.2, ankle_height=0.07)
    pts = longer.contact_points
    assert (pts["sw_heel"].normal, pts["sw_toe"].normal) == (-0.08, 0.2)
    assert longer.link_map["swing_foot"].length == 0.07
    with pytest.raises(ValueError, match=r"foot_com: must lie in \[0, ankle_height = 0.06825\]"):
        problems.get("seven_link", foot_com=0.07)
    with pytest.raises(ValueError, match=r"heel_length: must be a finite number in \(0, 100\]"):
        problems.get("seven_link_passive", heel_length=0.0)
    with pytest.raises(ValueError, match=r"toe_length: must be a finite number"):
        problems.get("seven_link", toe_length="0.2")
    with pytest.raises(ValueError, match=r"unknown parameter of problem 'seven_link'"):
        problems.get("seven_link", foot_length=0.3)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("name", SEVEN)
def test_round_trip_with_contacts(tmp_path, name: str, suffix: str) -> None:
    robot = problems.get(name)
    path = robot.save(tmp_path / f"robot{suffix}")
    back = load_robot(path)
    assert back == robot and back.contacts == robot.contacts
    assert back.to_dict()["contacts"] == robot.to_dict()["contacts"]
    assert [c["name"] for c in back.to_dict()["contacts"]] == [
        "st_heel",
        "st_toe",
        "sw_heel",
        "sw_toe",
    ]
