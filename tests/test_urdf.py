"""URDF import: the physics of the imported model against independent routes, and bad files.

The independent routes are the five-link preset (hand-written, not imported),
the hand-computed mass and centre of mass of the seven-link biped, and 3-D
rigid-body kinetic energy from yourdfpy's own forward kinematics of the URDF
(full inertia tensors, rotated frames), which shares no code with the import.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import gaitopt
from gaitopt import build_model, problems
from gaitopt.model.urdf import import_urdf

yourdfpy = pytest.importorskip("yourdfpy")

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ROOT / "examples" / "robots"
FIVE_LINK = ROBOTS / "five_link.urdf"
SEVEN_LINK = ROBOTS / "seven_link.urdf"

#: The preset's coordinates of each imported five_link link (legs by role: left stands).
ROLES = {
    "left_shin": "stance_shin",
    "left_thigh": "stance_thigh",
    "torso": "torso",
    "right_thigh": "swing_thigh",
    "right_shin": "swing_shin",
}


def _permutation(
    imported: gaitopt.BipedModel, preset: gaitopt.BipedModel, roles: dict[str, str] = ROLES
) -> np.ndarray:
    """P with q_preset = P q_imported (``roles``: the preset's coordinate of each imported
    link)."""
    P = np.zeros((preset.nq, imported.nq))
    for i, name in enumerate(imported.coordinate_names):
        P[preset.coordinate_names.index(roles[name]), i] = 1.0
    return P


def _worst_mismatch(
    imported: gaitopt.BipedModel,
    preset: gaitopt.BipedModel,
    P: np.ndarray,
    *,
    seed: int,
    n: int,
    q_span: float,
    points: dict[str, str] | None = None,
) -> float:
    """The largest difference, relative to max(1, |preset's|), of M, C, G, the impact
    map (q+ and dq+ through P, the impulse and the lift-off velocity as they are) and
    the ``points`` (imported frame -> preset point) of the two models at ``n`` random
    states (angles uniform in +-``q_span`` rad, rates normal of 2 rad/s; ``seed``)."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n):
        q = rng.uniform(-q_span, q_span, imported.nq)
        dq = rng.normal(0.0, 2.0, imported.nq)
        qp, dqp = P @ q, P @ dq
        pairs = [
            (P @ np.array(imported.M(q)) @ P.T, np.array(preset.M(qp))),
            (P @ np.array(imported.C(q, dq)) @ P.T, np.array(preset.C(qp, dqp))),
            (P @ np.array(imported.G(q)).ravel(), np.array(preset.G(qp)).ravel()),
        ]
        after_p = [np.array(v).ravel() for v in preset.impact(qp, dqp)]
        after_i = [np.array(v).ravel() for v in imported.impact(q, dq)]
        pairs += [(P @ after_i[k], after_p[k]) for k in (0, 1)]  # q+, dq+
        pairs += [(after_i[k], after_p[k]) for k in (2, 3)]  # impulse (world), lift-off
        for frame, point in (points or {}).items():
            pairs.append((imported.point(frame, q), preset.point(point, qp)))
        for a, b in pairs:
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            worst = max(worst, float(np.abs(a - b).max() / max(1.0, np.abs(b).max())))
    return worst


def _assert_same_actuators(
    imported: gaitopt.BipedModel, preset: gaitopt.BipedModel, P: np.ndarray
) -> None:
    """The same actuated joints by role (left stands), with the same signs."""
    names = [n.replace("left", "stance").replace("right", "swing") for n in imported.input_names]
    assert names == list(preset.input_names)
    assert np.array_equal(P @ imported.B, preset.B)


def test_the_imported_five_link_urdf_is_the_preset_to_1e_12() -> None:
    """M, C, G, B and the impact map of the imported URDF equal the preset's after the
    coordinate map, at random states."""
    imported = build_model(import_urdf(FIVE_LINK).robot)
    preset = build_model(problems.get("five_link"))
    P = _permutation(imported, preset)
    assert sorted(ROLES) == sorted(imported.coordinate_names)
    assert imported.symmetric
    assert _worst_mismatch(imported, preset, P, seed=7, n=25, q_span=1.2) < 1e-12
    # The actuators: the same joints by role, the same signs.
    _assert_same_actuators(imported, preset, P)


#: The seven_link preset's coordinates of each imported seven_link.urdf link (left stands).
SEVEN_ROLES = {
    "left_foot": "stance_foot",
    "left_shank": "stance_shin",
    "left_thigh": "stance_thigh",
    "torso": "torso",
    "right_thigh": "swing_thigh",
    "right_shank": "swing_shin",
    "right_foot": "swing_foot",
}
#: The preset's contact points of the URDF's sole, heel and toe frames.
SEVEN_POINTS = {
    "left_sole": "stance_sole",
    "right_sole": "swing_sole",
    "left_heel": "st_heel",
    "left_toe": "st_toe",
    "right_heel": "sw_heel",
    "right_toe": "sw_toe",
}
HEEL_TOE = ["left_heel", "left_toe", "right_heel", "right_toe"]


def test_the_seven_link_preset_is_the_imported_urdf_to_1e_12(seven) -> None:
    """The seven_link preset (hand-written from Winter's table) and the import of
    seven_link.urdf with its heel and toe frames as extra contacts: the same M, C, G, B,
    impact map and contact points after the coordinate map, at random states. The
    URDF's frames differ from the model's only by name (the links are the same
    segments, the feet's centre of mass off the line by the same com_normal)."""
    imported = build_model(import_urdf(SEVEN_LINK, extra_contacts=HEEL_TOE).robot)
    preset = seven
    P = _permutation(imported, preset, SEVEN_ROLES)
    assert sorted(SEVEN_ROLES) == sorted(imported.coordinate_names)
    assert list(imported.robot.contact_points) == list(SEVEN_POINTS)
    worst = _worst_mismatch(imported, preset, P, seed=11, n=20, q_span=1.0, points=SEVEN_POINTS)
    assert worst < 1e-12
    _assert_same_actuators(imported, preset, P)
    # At the zero pose the heel is 5 cm behind and the toe 21.6 cm ahead of the sole point,
    # on the ground.
    zero = np.zeros(7)
    assert np.asarray(preset.point("st_heel", zero), dtype=float).ravel() == pytest.approx(
        [-0.05, 0.0], abs=1e-15
    )
    assert np.asarray(preset.point("sw_toe", zero), dtype=float).ravel() == pytest.approx(
        [0.216, 0.0], abs=1e-15
    )


def test_extra_contacts_come_from_the_option_or_the_annotation_and_change_nothing_else(
    tmp_path: Path,
) -> None:
    """Without extra contacts the import is what it always was (no contacts, so the same
    description and model hash); with them, only ``contacts`` differs, and the
    <gaitopt extra_contacts> attribute gives the same robot as the option."""
    plain = import_urdf(SEVEN_LINK).robot
    assert plain.contacts == () and "contacts" not in plain.to_dict()
    extra = import_urdf(SEVEN_LINK, extra_contacts=HEEL_TOE).robot
    assert extra.replace(contacts=()) == plain
    assert [(c.name, c.link, c.distance, c.normal) for c in extra.contacts] == [
        ("left_heel", "left_foot", None, -0.05),
        ("left_toe", "left_foot", None, 0.216),
        ("right_heel", "right_foot", None, -0.05),
        ("right_toe", "right_foot", None, 0.216),
    ]
    assert extra.contact_mirror["left_heel"] == "right_heel"
    text = SEVEN_LINK.read_text().replace(
        '<gaitopt contacts="left_sole right_sole"/>',
        f'<gaitopt contacts="left_sole right_sole" extra_contacts="{" ".join(HEEL_TOE)}"/>',
    )
    path = tmp_path / "seven.urdf"
    path.write_text(text)
    assert gaitopt.load_robot(path) == extra  # the annotation
    assert import_urdf(path, extra_contacts=()).robot == plain  # the option wins
    assert "contact left_toe on link left_foot" in import_urdf(path).summary()
    # A point given in a frame: 10 cm up the foot from the sole, 3 cm ahead.
    mid = import_urdf(
        SEVEN_LINK,
        extra_contacts=[("left_sole", (0.03, 0.0, 0.01)), ("right_sole", (0.03, 0.0, 0.01))],
    ).robot
    c = mid.contacts[0]
    assert (c.name, c.link) == ("left_sole_contact", "left_foot")
    assert c.distance == pytest.approx(0.06825 - 0.01, abs=1e-12)
    assert c.normal == pytest.approx(0.03, abs=1e-12)


def test_the_seven_link_urdf_has_the_hand_computed_mass_and_centre_of_mass() -> None:
    """Total mass and the CoM at the zero pose (stance sole at the origin), by hand from the
    numbers written in the file's comment (Winter's table for a 70 kg, 1.75 m adult)."""
    robot = import_urdf(SEVEN_LINK).robot
    model = build_model(robot)
    torso, thigh, shank, foot = 47.46, 7.0, 3.255, 1.015
    total = torso + 2 * (thigh + shank + foot)
    assert robot.total_mass == pytest.approx(total, rel=1e-12)
    assert total == pytest.approx(70.0, rel=1e-12)
    ankle = 0.06825
    knee = ankle + 0.4305
    hip = knee + 0.42875
    x = 2 * foot * 0.075 / total
    y = (
        torso * (hip + 0.3155)
        + 2 * thigh * (hip - 0.1856)
        + 2 * shank * (knee - 0.1864)
        + 2 * foot * (ankle - 0.034)
    ) / total
    com = np.array(model.com(np.zeros(7), np.zeros(7))[0]).ravel()
    assert com == pytest.approx([x, y], abs=1e-12)
    assert robot.leg_length == pytest.approx(hip, abs=1e-12)
    assert model.input_names == (
        "left_ankle",
        "left_knee",
        "left_hip",
        "right_hip",
        "right_knee",
        "right_ankle",
    )


# ------------------------------------------------------------------ 3-D energy
def _twisted_urdf(path: Path) -> Path:
    """A five-link URDF written the awkward way real files often are: the right leg's frames
    turned 180 degrees about z (so its joints turn about -y in its own frame), a knee bent
    in the zero configuration by its origin's pitch, inertial frames rotated (full tensors),
    and a massive sensor on a fixed joint with an off-axis centre of mass."""
    text = """<?xml version="1.0"?>
<robot name="twisted">
  <link name="pelvis">
    <inertial><origin xyz="0.01 0 0.12" rpy="0.3 0.2 0.1"/><mass value="6.0"/>
      <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.025" iyz="-0.001" izz="0.01"/></inertial>
  </link>
  <link name="imu">
    <inertial><origin xyz="0.02 0.01 0.0" rpy="0 0 0"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0015"/></inertial>
  </link>
  <joint name="imu_mount" type="fixed"><parent link="pelvis"/><child link="imu"/>
    <origin xyz="0.03 0 0.25" rpy="0 0.4 0"/></joint>
  <link name="head"/>
  <joint name="head_frame" type="fixed"><parent link="pelvis"/><child link="head"/>
    <origin xyz="0 0 0.3"/></joint>
  <link name="l_thigh">
    <inertial><origin xyz="0.004 0 -0.2" rpy="0 0.1 0"/><mass value="10.0"/>
      <inertia ixx="0.4" ixy="0.01" ixz="0.02" iyy="0.38" iyz="0.005" izz="0.06"/></inertial>
  </link>
  <link name="l_shin">
    <inertial><origin xyz="0.0 0 -0.19"/><mass value="5.0"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.21" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="l_foot"/>
  <joint name="l_hip" type="revolute"><parent link="pelvis"/><child link="l_thigh"/>
    <origin xyz="0 0.1 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="10"/></joint>
  <joint name="l_knee" type="continuous"><parent link="l_thigh"/><child link="l_shin"/>
    <origin xyz="0 0 -0.4" rpy="0 -0.3 0"/><axis xyz="0 1 0"/></joint>
  <joint name="l_ankle" type="fixed"><parent link="l_shin"/><child link="l_foot"/>
    <origin xyz="0 0 -0.38"/></joint>
  <link name="r_thigh">
    <inertial><origin xyz="-0.004 0 -0.2" rpy="0 -0.1 0"/><mass value="10.0"/>
      <inertia ixx="0.4" ixy="0.01" ixz="0.02" iyy="0.38" iyz="0.005" izz="0.06"/></inertial>
  </link>
  <link name="r_shin">
    <inertial><origin xyz="0.0 0 -0.19"/><mass value="5.0"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.21" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="r_foot"/>
  <joint name="r_hip" type="revolute"><parent link="pelvis"/><child link="r_thigh"/>
    <origin xyz="0 -0.1 0" rpy="0 0 3.141592653589793"/><axis xyz="0 -1 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="10"/></joint>
  <joint name="r_knee" type="continuous"><parent link="r_thigh"/><child link="r_shin"/>
    <origin xyz="0 0 -0.4" rpy="0 0.3 0"/><axis xyz="0 -1 0"/></joint>
  <joint name="r_ankle" type="fixed"><parent link="r_shin"/><child link="r_foot"/>
    <origin xyz="0 0 -0.38"/></joint>
</robot>
"""
    path.write_text(text)
    return path


def _energy_3d(urdf_path: Path, imp, q: np.ndarray, dq: np.ndarray) -> tuple[float, float]:
    """Kinetic and potential energy of the URDF's 3-D rigid bodies at the model state
    (q, dq): yourdfpy's forward kinematics of the mapped joint positions, the root placed so
    the stance contact is at the origin, velocities by central differences."""
    # (The chain of yourdfpy's joint transforms, not its scene graph: the scene graph's
    # transform cache does not always see updates as small as the difference step.)
    urdf = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=False, load_meshes=False)
    parent_joint = {j.child: j for j in urdf.robot.joints}
    stance = imp.robot.feet[0].name

    def chain(link: str, joints: dict[str, float]) -> np.ndarray:
        T = np.eye(4)
        while link in parent_joint:
            j = parent_joint[link]
            T = urdf._forward_kinematics_joint(j, q=joints.get(j.name, 0.0))[0] @ T
            link = j.parent
        return T

    def poses(qq: np.ndarray) -> dict[str, np.ndarray]:
        pitch, joints = imp.to_urdf(qq)
        c, s = math.cos(pitch), math.sin(pitch)
        T0 = np.eye(4)
        T0[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        foot = T0 @ chain(stance, joints)
        T0[:3, 3] = -foot[:3, 3]
        out = {}
        for link in urdf.robot.links:
            if link.inertial is None or not link.inertial.mass:
                continue
            out[link.name] = T0 @ chain(link.name, joints) @ link.inertial.origin
        return out

    h = 1e-6
    at, plus, minus = poses(q), poses(q + h * dq), poses(q - h * dq)
    kinetic = potential = 0.0
    for link in urdf.robot.links:
        if link.name not in at:
            continue
        m = float(link.inertial.mass)
        T = at[link.name]
        v = (plus[link.name][:3, 3] - minus[link.name][:3, 3]) / (2 * h)
        Rdot = (plus[link.name][:3, :3] - minus[link.name][:3, :3]) / (2 * h)
        W = Rdot @ T[:3, :3].T
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        I_world = T[:3, :3] @ np.asarray(link.inertial.inertia) @ T[:3, :3].T
        kinetic += 0.5 * m * float(v @ v) + 0.5 * float(w @ I_world @ w)
        potential += m * imp.robot.g * float(T[2, 3])
    return kinetic, potential


@pytest.mark.parametrize("which", ["seven_link", "twisted"])
def test_energy_of_the_imported_model_equals_the_urdfs_3d_rigid_bodies(
    which: str, tmp_path: Path
) -> None:
    """½ dq' M dq and the potential equal the sum over the URDF's links of
    ½ m |v|² + ½ ω' I ω and m g z, with full tensors in rotated frames."""
    path = SEVEN_LINK if which == "seven_link" else _twisted_urdf(tmp_path / "twisted.urdf")
    imp = import_urdf(path)
    model = build_model(imp.robot)
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = rng.uniform(-0.6, 0.6, model.nq)
        dq = rng.normal(0.0, 1.5, model.nq)
        kinetic, potential = (float(v) for v in model.energy(q, dq)[:2])
        k3, p3 = _energy_3d(path, imp, q, dq)
        assert kinetic == pytest.approx(k3, rel=1e-7, abs=1e-9)
        assert potential == pytest.approx(p3, rel=1e-12, abs=1e-10)


def test_twisted_coordinate_map(tmp_path: Path) -> None:
    """Joints about -y in turned frames get their sign in the root frame; a knee bent at
    zero shows as an offset; the coordinate map round-trips; a sensor merges."""
    imp = import_urdf(_twisted_urdf(tmp_path / "twisted.urdf"))
    signs = {j.name: j.sign for j in imp.joints}
    # The right leg's frame is turned about z, so its -y axis is +y in the root frame.
    assert signs == {"l_hip": 1.0, "l_knee": 1.0, "r_hip": 1.0, "r_knee": 1.0}
    offsets = {j.name: j.offset for j in imp.joints}
    # The left knee's origin pitch -0.3 bends the shin back by 0.3 rad at zero; the right
    # knee's +0.3 about its own (turned) y is the same bend in the root frame.
    assert offsets["l_knee"] == pytest.approx(-0.3, abs=1e-12)
    assert offsets["r_knee"] == pytest.approx(-0.3, abs=1e-12)
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, len(imp.robot.links))
    pitch, joints = imp.to_urdf(q)
    assert imp.from_urdf(pitch, joints) == pytest.approx(q, abs=1e-14)
    # The sensor's mass joins the pelvis, and the torso's segment runs from the hip through
    # the merged centre of mass: its angle at zero is that centre's lean, by hand.
    torso = imp.robot.link_map["pelvis"]
    assert torso.mass == pytest.approx(6.5)
    assert torso.com_normal is None
    x = (6.0 * 0.01 + 0.5 * (0.03 + 0.02 * math.cos(0.4))) / 6.5
    z = (6.0 * 0.12 + 0.5 * (0.25 - 0.02 * math.sin(0.4))) / 6.5
    assert imp.angles_at_zero["pelvis"] == pytest.approx(math.atan2(x, z), abs=1e-12)
    assert torso.com == pytest.approx(math.hypot(x, z), abs=1e-12)
    assert imp.bodies["pelvis"] == ("pelvis", "imu", "head")
    assert imp.robot.link_map["l_shin"].actuated  # no effort="0": actuated by default


def test_kinetic_energy_from_M_is_the_sum_of_each_links_energy() -> None:
    """½ dq' M dq = Σ ½ m |v_com|² + ½ I θ̇², with each link's projected inertial (mass, CoM
    off its line, inertia about y), on the seven-link biped."""
    robot = import_urdf(SEVEN_LINK).robot
    model = build_model(robot)
    names = list(model.point_names)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = rng.uniform(-0.8, 0.8, model.nq)
        dq = rng.normal(0.0, 2.0, model.nq)
        v = model.point_velocities(q, dq)
        total = 0.0
        for i, link in enumerate(robot.links):
            vc = np.array(v[names.index(f"{link.name}_com")]).ravel()
            total += 0.5 * link.mass * float(vc @ vc) + 0.5 * link.inertia * dq[i] ** 2
        assert float(model.energy(q, dq)[0]) == pytest.approx(total, rel=1e-12)


def test_load_robot_and_the_annotation_choose_the_contacts() -> None:
    """load_robot reads URDFs; the file's <gaitopt contacts> picks the soles; options win."""
    robot = gaitopt.load_robot(SEVEN_LINK)
    assert [f.name for f in robot.feet] == ["left_sole", "right_sole"]
    swapped = gaitopt.load_robot(SEVEN_LINK, contacts=("right_toe", "left_toe"))
    assert swapped.legs[0][0] == "right_foot"
    foot = swapped.link_map["right_foot"]
    # The toe is 0.216 m ahead of the ankle and 0.06825 m below it: the segment goes there.
    assert foot.length == pytest.approx(math.hypot(0.216, 0.06825), rel=1e-12)
    passive = gaitopt.load_robot(FIVE_LINK, actuated=["left_hip", "right_hip"])
    assert build_model(passive).input_names == ("left_hip", "right_hip")
    assert passive.actuated_joints == ("left_hip", "right_hip")


def test_a_massless_base_link_takes_the_torsos_name(tmp_path: Path) -> None:
    """ROS files often root the tree at a massless base_link fixed to the torso: the
    merged body is named after its massive link, and the physics is unchanged."""
    text = FIVE_LINK.read_text().replace(
        '<robot name="five_link">',
        """<robot name="five_link">
  <link name="base_link"/>
  <joint name="base_to_torso" type="fixed"><parent link="base_link"/><child link="torso"/>
    <origin xyz="0 0 0"/></joint>""",
    )
    path = tmp_path / "base.urdf"
    path.write_text(text)
    imp = import_urdf(path)
    assert imp.bodies["torso"] == ("base_link", "torso", "torso_top")
    plain = build_model(import_urdf(FIVE_LINK).robot)
    based = build_model(imp.robot)
    q = np.array([0.1, -0.2, 0.3, 0.4, -0.5])
    assert np.array(based.M(q)) == pytest.approx(np.array(plain.M(q)), abs=1e-14)


def test_robot_import_writes_a_robot_file_with_the_same_physics(tmp_path: Path, capsys) -> None:
    """`gaitopt robot import` with options writes a TOML robot file whose model is the
    import's; `robot check` of the URDF prints the coordinate map; bad options exit 2."""
    from gaitopt.apps.cli import main

    out = tmp_path / "seven_toe.toml"
    args = ["robot", "import", str(SEVEN_LINK), "--contacts", "left_toe", "right_toe"]
    args += ["--actuated", "left_hip", "left_knee", "right_hip", "right_knee", "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "joint left_ankle = (q[left_foot] - q[left_shank] + 1.26475) (passive)" in printed
    direct = import_urdf(
        SEVEN_LINK,
        contacts=("left_toe", "right_toe"),
        actuated=["left_hip", "left_knee", "right_hip", "right_knee"],
    ).robot
    assert gaitopt.load_robot(out) == direct
    # The ankle's offset is the toe's direction: atan(0.216 / 0.06825) ahead of the vertical.
    assert import_urdf(SEVEN_LINK, contacts=("left_toe", "right_toe")).angles_at_zero[
        "left_foot"
    ] == pytest.approx(-math.atan2(0.216, 0.06825), abs=1e-12)
    assert main(args) == 2  # exists, no --overwrite
    assert "exists" in capsys.readouterr().err
    bad = ["robot", "import", str(SEVEN_LINK), "--lock", "left_knee=abc", "--out", str(out)]
    assert main([*bad, "--overwrite"]) == 2
    assert "--lock left_knee=abc: VALUE must be a number" in capsys.readouterr().err
    assert main(["robot", "check", str(FIVE_LINK)]) == 0
    assert "joint left_knee = (q[left_shin] - q[left_thigh])" in capsys.readouterr().out
