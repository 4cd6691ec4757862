"""Bad URDF files: one clear error naming the file and the element, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

import gaitopt
from gaitopt import build_model
from gaitopt.apps.cli import main
from gaitopt.model.urdf import import_urdf

pytest.importorskip("yourdfpy")

ROOT = Path(__file__).resolve().parent.parent
FIVE_LINK = ROOT / "examples" / "robots" / "five_link.urdf"
TEXT = FIVE_LINK.read_text()

LEFT_HIP = """  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_thigh"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>"""

ROLL = """  <link name="left_hip_roll_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="left_hip_roll" type="revolute">
    <parent link="torso"/>
    <child link="left_hip_roll_link"/>
    <origin xyz="0 0.1 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="50" velocity="5"/>
  </joint>
  <joint name="left_hip" type="revolute">
    <parent link="left_hip_roll_link"/>
    <child link="left_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>"""

ARM = """  <link name="arm">
    <inertial><origin xyz="0 0 -0.2"/><mass value="2.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.001"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="torso"/><child link="arm"/><origin xyz="0 0.2 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="20" velocity="5"/>
  </joint>
</robot>"""


def _file(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _mutated(tmp_path: Path, old: str, new: str) -> Path:
    """The five-link URDF with ``old`` replaced (once; ``old`` may list several, "|"-separated,
    with as many ``new``)."""
    text = TEXT
    for a, b in zip(old.split("|"), new.split("|"), strict=True):
        assert a in text, a
        text = text.replace(a, b, 1)
    return _file(tmp_path, text)


# (description, old, new, expected words in the one-line message)
CASES = [
    ("truncated", None, None, ["not valid XML"]),
    (
        "external entity",
        '<?xml version="1.0"?>',
        '<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY secret SYSTEM "file:///etc/hostname">]>',
        ["DOCTYPE"],
    ),
    (
        "no inertial on a moving link",
        """  <link name="left_thigh">
    <inertial>
      <origin xyz="0 0 -0.206"/>
      <mass value="13.2"/>
      <inertia ixx="0.56" ixy="0" ixz="0" iyy="0.56" iyz="0" izz="0.005"/>
    </inertial>
""",
        '  <link name="left_thigh">\n',
        ["left_thigh", "no <inertial>", "left_hip", "only geometry"],
    ),
    (
        "mesh-only link",
        """  <link name="right_shin">
    <inertial>
      <origin xyz="0 0 -0.1925"/>
      <mass value="7.7"/>
      <inertia ixx="0.28" ixy="0" ixz="0" iyy="0.28" iyz="0" izz="0.003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1925"/>
      <geometry><cylinder radius="0.03" length="0.385"/></geometry>""",
        """  <link name="right_shin">
    <visual>
      <origin xyz="0 0 -0.1925"/>
      <geometry><mesh filename="package://robot/meshes/shin.stl"/></geometry>""",
        ["right_shin", "no <inertial>", "meshes"],
    ),
    ("a joint about x", LEFT_HIP, ROLL, ["left_hip_roll", "not about the sagittal-plane", "lock"]),
    (
        "prismatic joint",
        '<joint name="left_knee" type="revolute">',
        '<joint name="left_knee" type="prismatic">',
        ["left_knee", "prismatic", "lock"],
    ),
    (
        "floating joint",
        '<joint name="left_knee" type="revolute">',
        '<joint name="left_knee" type="floating">',
        ["left_knee", "floating"],
    ),
    (
        "a loop",
        "</robot>",
        """  <joint name="loop" type="revolute"><parent link="right_shin"/><child link="left_shin"/>
    <axis xyz="0 1 0"/></joint>
</robot>""",
        ["left_shin", "loop"],
    ),
    ("an arm: not two legs and a torso", "</robot>", ARM, ["not a torso on two legs", "lock"]),
    (
        "legs that differ",
        '<mass value="13.2"/>',
        '<mass value="13.0"/>',
        ["the legs differ", "mass", "asymmetric=True", "mirror image"],
    ),
    (
        "a mass as text",
        '<mass value="5.9"/>',
        '<mass value="heavy"/>',
        ["torso", "mass", "1 finite number"],
    ),
    ("a mass NaN", '<mass value="5.9"/>', '<mass value="nan"/>', ["torso", "finite"]),
    ("a digit separator", '<mass value="5.9"/>', '<mass value="5_9"/>', ["torso", "finite"]),
    ("a limit as text", 'effort="150"', 'effort="abc"', ["left_hip", "<limit effort>"]),
    ("a NaN limit", 'lower="-2.6"', 'lower="nan"', ["left_hip", "<limit lower>", "finite"]),
    (
        "a box of text",
        '<cylinder radius="0.03" length="0.204"/>',
        '<box size="a b c"/>',
        ["torso", "<box size>", "3 finite numbers"],
    ),
    (
        "a NaN visual origin",
        '<visual>\n      <origin xyz="0 0 0.102"/>',
        '<visual>\n      <origin xyz="0 nan 0.102"/>',
        ["torso", "<visual> <origin xyz>"],
    ),
    (
        "legs that differ in actuation",
        """<child link="right_shin"/>
    <origin xyz="0 0 -0.412" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="10"/>""",
        """<child link="right_shin"/>
    <origin xyz="0 0 -0.412" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="0" velocity="10"/>""",
        ["the legs differ", "actuated"],
    ),
    ("a negative mass", '<mass value="5.9"/>', '<mass value="-5.9"/>', ["torso", ">= 0"]),
    (
        "an inertia without izz",
        'iyy="0.0204612" iyz="0" izz="0.001"',
        'iyy="0.0204612" iyz="0"',
        ["torso", "izz"],
    ),
    (
        "an impossible inertia",
        'ixx="0.0204612" ixy="0" ixz="0" iyy="0.0204612" iyz="0" izz="0.001"',
        'ixx="0.0204612" ixy="0" ixz="0" iyy="0.0204612" iyz="0" izz="0.1"',
        ["torso", "triangle inequality"],
    ),
    (
        "an origin of two numbers",
        '<origin xyz="0 0 -0.412" rpy="0 0 0"/>',
        '<origin xyz="0 -0.412" rpy="0 0 0"/>',
        ["left_knee", "origin xyz", "3 finite numbers"],
    ),
    (
        "a mimic joint",
        '<joint name="left_knee" type="revolute">',
        '<joint name="left_knee" type="revolute"><mimic joint="right_knee"/>',
        ["left_knee", "mimic"],
    ),
    ("a joint without a child", '<child link="left_shin"/>', "", ["left_knee", "<child"]),
    ("an unknown link", '<child link="left_shin"/>', '<child link="left_calf"/>', ["left_calf"]),
    ("not a robot", "<robot name=|</robot>", "<model name=|</model>", ["<robot>"]),
    (
        "a bad annotation",
        '<robot name="five_link">',
        '<robot name="five_link">\n  <gaitopt contacts="left_foot"/>',
        ["<gaitopt contacts>", "2 frame names"],
    ),
    (
        "an unknown extra contact",
        '<robot name="five_link">',
        '<robot name="five_link">\n  <gaitopt extra_contacts="left_heel right_heel"/>',
        ["extra_contacts[0]", "unknown link 'left_heel'"],
    ),
    (
        "an extra contact without its mirror",
        '<robot name="five_link">',
        '<robot name="five_link">\n  <gaitopt extra_contacts="torso_top left_thigh"/>',
        ["contacts['left_thigh_contact']", "no mirror image", "right_thigh"],
    ),
    (
        "an unknown annotation",
        '<robot name="five_link">',
        '<robot name="five_link">\n  <gaitopt extra_contact="left_foot right_foot"/>',
        ["<gaitopt>: unknown attributes ['extra_contact']", "'extra_contacts'"],
    ),
]


@pytest.mark.parametrize(("what", "old", "new", "words"), CASES, ids=[c[0] for c in CASES])
def test_a_bad_urdf_gets_one_clear_error(
    what: str, old: str | None, new: str | None, words: list[str], tmp_path: Path, capsys
) -> None:
    if old is None:
        path = _file(tmp_path, TEXT[: len(TEXT) // 2])
    else:
        path = _mutated(tmp_path, old, new if new is not None else "")
    with pytest.raises(ValueError) as info:
        import_urdf(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)
    # The same through the CLI: one line, exit 2, no traceback.
    code = main(["codegen", "--robot", str(path), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err and words[0] in err


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ("left_foot", ["extra_contacts: must be a list", "'left_foot'"]),
        ([3], ["extra_contacts[0]: must be a URDF link name or (link, (x, y, z))", "3"]),
        ([("left_foot", (0.0, 0.0))], ["extra_contacts[0]", "(link, (x, y, z))"]),
        ([("left_foot", (0.0, 0.0, float("nan")))], ["extra_contacts[0]", "(link, (x, y, z))"]),
        (
            [("left_foot", (0.0, 0.0, -0.1)), ("right_foot", (0.0, 0.0, -0.1))],
            ["extra_contacts[0]: 'left_foot' lies 0.485 m along", "'left_shin'", "length 0.385"],
        ),
        (
            [("left_foot", (0.02, 0.0, 0.0)), ("right_foot", (0.03, 0.0, 0.0))],
            ["contacts['left_foot_contact']: has no mirror image", "normal 0.02"],
        ),
        (
            [("left_foot", (0.02, 0.0, 0.0)), ("right_foot", (0.02, 0.0, 0.0))] * 2,
            [
                "extra_contacts[2]: 'left_foot' is at the place of extra_contacts[0] 'left_foot' "
                "on link 'left_shin'; give each contact point once"
            ],
        ),
        (
            ["left_foot", "right_foot"],
            [
                "extra_contacts[0]: 'left_foot' is at the foot point 'left_foot' of link "
                "'left_shin', which is a contact already"
            ],
        ),
        (
            [("left_foot", (0.0, 0.3, 0.0)), ("right_foot", (0.0, -0.3, 0.0))],
            [
                "extra_contacts[0]: the point (0.0, 0.3, 0.0) of 'left_foot' is 0.3 m off its "
                "frame along y, out of the sagittal plane (x-z)"
            ],
        ),
    ],
    ids=[
        "a-string",
        "a-number",
        "two-coordinates",
        "nan",
        "beyond-the-shin",
        "no-mirror",
        "twice",
        "the-foot",
        "out-of-plane",
    ],
)
def test_bad_extra_contacts_are_one_clear_error(extra, words: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        import_urdf(FIVE_LINK, extra_contacts=extra)
    message = str(info.value)
    assert message.startswith(str(FIVE_LINK)) and "\n" not in message, message
    for word in words:
        assert word in message, (word, message)


def test_an_entity_is_never_expanded(tmp_path: Path) -> None:
    """A DTD's entities are neither read nor expanded (no file contents in any message)."""
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET")
    text = TEXT.replace(
        '<?xml version="1.0"?>',
        f'<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY s SYSTEM "file://{secret}">]>',
    ).replace('<robot name="five_link">', '<robot name="five_link&s;">')
    with pytest.raises(ValueError) as info:
        import_urdf(_file(tmp_path, text))
    assert "TOPSECRET" not in str(info.value)


def test_deep_xml_is_refused_without_recursion(tmp_path: Path) -> None:
    deep = "<a>" * 100_000 + "</a>" * 100_000
    path = _file(tmp_path, TEXT.replace("</robot>", deep + "</robot>"))
    with pytest.raises(ValueError, match="not valid XML"):
        import_urdf(path)


def test_locking_makes_the_refused_robots_planar(tmp_path: Path) -> None:
    """The joint about x and the arm import once locked; the locked arm's mass joins the
    torso; asymmetric legs import with asymmetric=True, and the model says so."""
    roll = import_urdf(_mutated(tmp_path, LEFT_HIP, ROLL), lock=["left_hip_roll"])
    assert roll.locked == {"left_hip_roll": 0.0}
    # The roll link's 0.1 kg is now part of the torso.
    assert roll.robot.link_map["torso"].mass == pytest.approx(6.0)
    arm = import_urdf(_mutated(tmp_path, "</robot>", ARM), lock={"shoulder": 0.3})
    assert arm.robot.link_map["torso"].mass == pytest.approx(7.9)
    asym = import_urdf(
        _mutated(tmp_path, '<mass value="13.2"/>', '<mass value="13.0"/>'), asymmetric=True
    )
    assert not build_model(asym.robot).symmetric


def test_bad_options_name_the_option(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"contacts\[0\]: unknown link 'nowhere'"):
        import_urdf(FIVE_LINK, contacts=("nowhere", "right_foot"))
    with pytest.raises(ValueError, match="both contacts are on the same leg"):
        import_urdf(FIVE_LINK, contacts=("left_foot", "left_shin"))
    with pytest.raises(ValueError, match="not on the last body of a leg"):
        import_urdf(FIVE_LINK, contacts=("left_thigh", "right_foot"))
    with pytest.raises(ValueError, match=r"actuated: unknown joints \['elbow'\]"):
        import_urdf(FIVE_LINK, actuated=["elbow"])
    with pytest.raises(TypeError, match="contacts: must be a pair"):
        import_urdf(FIVE_LINK, contacts="left_foot")
    with pytest.raises(TypeError, match="lock: must be a list"):
        import_urdf(FIVE_LINK, lock=5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="asymmetric"):
        import_urdf(FIVE_LINK, asymmetric="yes")  # type: ignore[arg-type]
    toml = tmp_path / "r.toml"
    gaitopt.problems.get("five_link").save(toml)
    with pytest.raises(ValueError, match="apply to URDF files only"):
        gaitopt.load_robot(toml, contacts=("a", "b"))


def test_ambiguous_contacts_ask_for_them(tmp_path: Path) -> None:
    """A leg ending in several frames needs contacts: the message says how to give them."""
    text = TEXT.replace(
        "</robot>",
        """  <link name="left_toe"/>
  <joint name="left_toe_frame" type="fixed"><parent link="left_shin"/><child link="left_toe"/>
    <origin xyz="0.1 0 -0.385"/></joint>
</robot>""",
    )
    with pytest.raises(ValueError, match="pass contacts=") as info:
        import_urdf(_file(tmp_path, text))
    assert "left_foot" in str(info.value) and "left_toe" in str(info.value)


def test_mutated_urdfs_import_or_raise_one_clear_error(tmp_path: Path) -> None:
    """Random byte edits of both example URDFs (flips, deletions, duplications): each file
    imports, or raises ValueError naming the file; never another exception."""
    import random

    rng = random.Random(2026)
    outcomes = {"imported": 0, "refused": 0}
    for source in (FIVE_LINK, ROOT / "examples" / "robots" / "seven_link.urdf"):
        data = source.read_bytes()
        for k in range(150):
            raw = bytearray(data)
            at = rng.randrange(len(raw))
            kind = k % 3
            if kind == 0:
                raw[at] = rng.randrange(256)
            elif kind == 1:
                del raw[at : at + rng.randrange(1, 40)]
            else:
                raw[at:at] = raw[at : at + rng.randrange(1, 40)]
            path = tmp_path / f"m{k}.urdf"
            path.write_bytes(bytes(raw))
            try:
                import_urdf(path)
            except ValueError as exc:
                assert str(exc).startswith(str(path)), exc
                assert "\n" not in str(exc)
                outcomes["refused"] += 1
            else:
                outcomes["imported"] += 1
    # Both outcomes occur (edits inside comments or visuals are harmless).
    assert outcomes["refused"] > 50 and outcomes["imported"] > 10, outcomes


def test_a_pipe_or_a_folder_is_not_read(tmp_path: Path) -> None:
    """A FIFO would block for ever, a device never end: only regular files are read."""
    import os

    for suffix in (".urdf", ".toml", ".json"):
        fifo = tmp_path / f"pipe{suffix}"
        os.mkfifo(fifo)
        with pytest.raises(ValueError, match="not a regular file"):
            gaitopt.load_robot(fifo)
    folder = tmp_path / "folder.urdf"
    folder.mkdir()
    with pytest.raises(ValueError, match="not a regular file"):
        gaitopt.load_robot(folder)


def test_without_the_extra_the_error_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "lxml", None)
    monkeypatch.setitem(sys.modules, "yourdfpy", None)
    with pytest.raises(ValueError, match=r'pip install "gaitopt\[urdf\]"'):
        import_urdf(FIVE_LINK)
    assert main(["robot", "check", str(FIVE_LINK)]) == 2
    assert 'pip install "gaitopt[urdf]"' in capsys.readouterr().err


def test_names_become_c_symbols(tmp_path: Path) -> None:
    """URDF names with spaces or accents become ASCII words joined by single underscores,
    and the model's C compiles; a robot file with such a name is refused."""
    path = _mutated(tmp_path, '<robot name="five_link">', '<robot name="thrée  link-robot">')
    robot = import_urdf(path).robot
    assert robot.name == "three_link_robot"
    assert main(["codegen", "--robot", str(path), "--out", str(tmp_path / "c")]) == 0
    data = robot.to_dict()
    for bad in ("thrée", "_walker", "two__words", "walker_"):
        with pytest.raises(ValueError, match="name: must be a non-empty identifier"):
            gaitopt.RobotSpec.from_dict({**data, "name": bad})


def test_a_frame_on_the_torso_does_not_tilt_it(tmp_path: Path) -> None:
    """The torso's segment runs through its centre of mass, so a camera frame ahead of it
    leaves the torso upright at zero (and the default torso limit meaningful)."""
    path = _mutated(
        tmp_path,
        "</robot>",
        """  <link name="camera"/>
  <joint name="camera_mount" type="fixed"><parent link="torso"/><child link="camera"/>
    <origin xyz="0.25 0 0.1"/></joint>
</robot>""",
    )
    imp = import_urdf(path)
    assert imp.angles_at_zero["torso"] == 0.0
    assert imp.robot.link_map["torso"] == import_urdf(FIVE_LINK).robot.link_map["torso"]
