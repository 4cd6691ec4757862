"""`gaitopt robot check FILE`: the facts of a robot file, its drawing, its mistakes."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.apps.cli import main
from gaitopt.viz.animation import poses

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
THREE_LINK = ROOT / "examples" / "robots" / "three_link.toml"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fact(out: str, label: str) -> str:
    m = re.search(rf"^{re.escape(label)}: (.*)$", out, re.M)
    assert m, (label, out)
    return m.group(1)


def _check(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["robot", "check", *argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_the_facts_of_the_example_are_the_file_s_numbers(capsys) -> None:
    with open(THREE_LINK, "rb") as fh:
        data = tomllib.load(fh)
    rc, out, err = _check(capsys, str(THREE_LINK))
    assert rc == 0, err
    assert _fact(out, "name") == data["name"] == "three_link"
    assert _fact(out, "source") == data["source"]
    # Total mass: the links' masses and the point masses, summed from the file itself.
    mass = sum(link["mass"] for link in data["links"])
    mass += sum(pm["mass"] for pm in data.get("point_masses", []))
    assert float(_fact(out, "total mass").removesuffix(" kg")) == pytest.approx(mass, rel=1e-9)
    assert mass == 20.0
    # Leg length: hip (the legs' offset 0 on the torso's proximal joint) to the stance
    # foot at the stance leg's distal end.
    assert float(_fact(out, "leg length").removesuffix(" m")) == pytest.approx(0.8, rel=1e-9)
    assert _fact(out, "actuated joints (inputs u, in order)") == "stance_hip, swing_hip"
    assert _fact(out, "coordinates (q, in order)") == "torso, stance_leg, swing_leg"
    assert _fact(out, "stance foot") == "stance_foot (0.8 m along stance_leg)"
    assert _fact(out, "swing foot") == "swing_foot (0.8 m along swing_leg)"
    assert _fact(out, "symmetric") == "yes"
    # One table row per link, with its numbers.
    rows = {
        cells[0]: cells
        for line in out.splitlines()
        if line.startswith("| ") and not line.startswith("| link")
        for cells in [[c.strip() for c in line.strip("|").split("|")]]
    }
    assert list(rows) == [link["name"] for link in data["links"]]
    for link in data["links"]:
        _, parent, joint, length, m, com, inertia, actuated, direction = rows[link["name"]]
        assert parent == link.get("parent", "-")
        assert joint == (link["joint"] if "parent" in link else "-")
        assert [float(length), float(m), float(com), float(inertia)] == [
            link["length"],
            link["mass"],
            link["com"],
            link["inertia"],
        ]
        assert actuated == ("yes" if link.get("actuated", True) and "parent" in link else "-")
        assert direction == link.get("direction", "down")


@pytest.mark.parametrize("name", ["compass_gait", "five_link", "rabbit"])
def test_the_facts_of_every_preset_are_its_model_s(name: str, tmp_path, capsys) -> None:
    robot = problems.get(name)
    path = robot.save(tmp_path / f"{name}.json")
    rc, out, _ = _check(capsys, str(path))
    assert rc == 0
    model = gaitopt.build_model(robot)
    total = sum(link.mass for link in robot.links) + sum(p.mass for p in robot.point_masses)
    assert float(_fact(out, "total mass").removesuffix(" kg")) == pytest.approx(total, rel=1e-9)
    # The leg length is the hip's height above the stance foot at zero angles.
    hip = np.asarray(model.points(q=np.zeros(model.nq))["hip"]).ravel()
    assert float(_fact(out, "leg length").removesuffix(" m")) == pytest.approx(hip[1], rel=1e-9)
    inputs = _fact(out, "actuated joints (inputs u, in order)")
    assert inputs == (", ".join(model.input_names) or "none (a passive walker)")
    assert _fact(out, "coordinates (q, in order)") == ", ".join(model.coordinate_names)
    assert _fact(out, "symmetric") == "yes"


def test_an_asymmetric_robot_with_a_point_mass_is_reported(tmp_path, capsys) -> None:
    robot = problems.get("compass_gait").with_link("swing_leg", mass=6.0)
    rc, out, _ = _check(capsys, str(robot.save(tmp_path / "lopsided.toml")))
    assert rc == 0
    assert _fact(out, "symmetric").startswith("no (the legs are not mirror images")
    (pm,) = robot.point_masses
    assert f"point mass {pm.name}: {pm.mass:g} kg on {pm.link} at {pm.distance:g} m" in out
    assert float(_fact(out, "total mass").removesuffix(" kg")) == pytest.approx(5 + 6 + 10)
    assert _fact(out, "actuated joints (inputs u, in order)") == "none (a passive walker)"


def _image(path: Path) -> np.ndarray:
    assert path.read_bytes()[:8] == PNG_MAGIC
    return mpimg.imread(path)


def test_out_draws_the_zero_pose_and_the_given_pose_side_by_side(tmp_path, capsys) -> None:
    one, two = tmp_path / "one.png", tmp_path / "two.png"
    rc, out, err = _check(capsys, str(THREE_LINK), "--out", str(one))
    assert rc == 0, err
    assert f"saved {one}" in out
    rc, out, err = _check(capsys, str(THREE_LINK), "--pose", "-0.2, 0.3, -0.3", "--out", str(two))
    assert rc == 0, err
    a, b = _image(one), _image(two)
    # Not blank: the figure has dark ink (links) and colour (feet, centres of mass).
    for img in (a, b):
        rgb = img[..., :3]
        assert (rgb.max(axis=-1) < 0.3).mean() > 1e-3
        assert np.ptp(rgb, axis=-1).max() > 0.5
    # Two panels are twice as wide as one, at the same height.
    assert a.shape[0] == b.shape[0] and b.shape[1] == 2 * a.shape[1]
    assert not list(tmp_path.glob("*.tmp*"))
    # No replacement without --overwrite, and a PNG only.
    rc, _, err = _check(capsys, str(THREE_LINK), "--out", str(one))
    assert rc == 2 and "--overwrite" in err
    rc, _, err = _check(capsys, str(THREE_LINK), "--out", str(tmp_path / "x.pdf"))
    assert rc == 2 and "--out: the drawing is a .png file" in err


def test_the_drawing_puts_every_point_where_the_model_does() -> None:
    """The figure's links end at the model's points, the feet are labelled stance and
    swing, and a pose given in degrees is that pose in radians."""
    model = gaitopt.build_model(problems.get("five_link"))
    q = np.array([0.2, 0.3, 0.1, -0.3, -0.1])
    fig = poses(model, [np.zeros(5), q], titles=["zero", "posed"])
    assert len(fig.axes) == 2
    ax = fig.axes[1]
    lines = {line.get_gid(): line for line in ax.get_lines() if line.get_gid()}
    pts = {k: np.asarray(v).ravel() for k, v in model.points(q=q).items()}
    for name in model.coordinate_names:
        xy = lines[f"link:{name}"].get_xydata()
        np.testing.assert_allclose(xy[1], pts[f"{name}_end"], atol=1e-12)
        np.testing.assert_allclose(np.hypot(*(xy[1] - xy[0])), model.robot.link_map[name].length)
        np.testing.assert_allclose(lines[f"com:{name}"].get_xydata()[0], pts[f"{name}_com"])
    np.testing.assert_allclose(lines["foot:stance"].get_xydata()[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(lines["foot:swing"].get_xydata()[0], pts["swing_foot"])
    np.testing.assert_allclose(lines["com"].get_xydata()[0], pts["com"])
    for joint in model.input_names:
        np.testing.assert_allclose(lines[f"joint:{joint}"].get_xydata()[0], pts[joint])
    # The stance leg is drawn darker than the swing leg; the torso in the body's colour.
    colour = {name: lines[f"link:{name}"].get_color() for name in model.coordinate_names}
    assert [colour[n] for n in ("stance_shin", "stance_thigh", "torso")] == ["C0", "C0", "0.15"]
    assert colour["swing_thigh"] == colour["swing_shin"] != "C0"
    texts = [t.get_text() for t in ax.texts]
    assert "stance: stance_foot" in texts and "swing: swing_foot" in texts
    assert "stance_hip, swing_hip" in texts  # the two hips coincide: one label
    ground = lines["ground"].get_xydata()
    np.testing.assert_allclose(ground[:, 1], 0.0)  # level ground through the stance foot
    # Standing upright, both feet are at the origin: one joined label.
    zero = {line.get_gid(): line for line in fig.axes[0].get_lines() if line.get_gid()}
    np.testing.assert_allclose(zero["foot:swing"].get_xydata()[0], [0.0, 0.0], atol=1e-12)
    assert [t.get_text() for t in fig.axes[0].texts].count(
        "stance: stance_foot\nswing: swing_foot"
    ) == 1


def test_a_pose_in_degrees_is_the_pose_in_radians(tmp_path, capsys, monkeypatch) -> None:
    from gaitopt.viz import animation

    drawn: list[list[list[float]]] = []

    def spy(model, qs, path=None, titles=None, dpi=100):
        drawn.append([list(map(float, q)) for q in qs])
        return animation_poses(model, qs, path, titles=titles, dpi=dpi)

    animation_poses = animation.poses
    monkeypatch.setattr(animation, "poses", spy)
    angles = [-20.0, 30.0, -25.0]
    text = ",".join(f"{a:g}" for a in angles)
    argv = ["robot", "check", str(THREE_LINK), f"--pose={text}", "--degrees"]
    assert main([*argv, "--out", str(tmp_path / "deg.png")]) == 0
    radians = [math.radians(a) for a in angles]
    argv = ["robot", "check", str(THREE_LINK), "--pose=" + ",".join(map(repr, radians))]
    assert main([*argv, "--out", str(tmp_path / "rad.png")]) == 0
    out = capsys.readouterr().out
    assert drawn[0][0] == drawn[1][0] == [0.0, 0.0, 0.0]  # the zero pose first
    np.testing.assert_allclose(drawn[0][1], radians, rtol=1e-15)
    assert drawn[1][1] == radians
    a, b = _image(tmp_path / "deg.png"), _image(tmp_path / "rad.png")
    assert a.shape == b.shape and np.abs(a - b).max() > 0  # the titles differ
    assert out.count("saved ") == 2


@pytest.mark.parametrize(
    ("pose", "message"),
    [
        (
            "0.1,0.2",
            "--pose: expected 3 comma-separated link angles in rad (torso, stance_leg, "
            "swing_leg), got 2 values: '0.1,0.2'",
        ),
        ("0.1,0.2,0.3,0.4", "got 4 values"),
        (
            "0.1,abc,0.3",
            "--pose: expected 3 comma-separated link angles in rad (torso, "
            "stance_leg, swing_leg), got '0.1,abc,0.3'",
        ),
        ("0.1,,0.3", "--pose: expected 3"),
        ("0.1,nan,0.3", "got 'nan' in"),
        ("0.1,inf,0.3", "got 'inf' in"),
        ("", "--pose: expected 3"),
    ],
)
def test_a_bad_pose_is_one_line_naming_the_flag_and_the_coordinates(
    pose: str, message: str, capsys
) -> None:
    rc, out, err = _check(capsys, str(THREE_LINK), f"--pose={pose}")
    assert rc == 2
    assert err.startswith("gaitopt: error: --pose: ") and err.count("\n") == 1, err
    assert message in err
    assert out == ""  # refused before the facts are printed


def test_degrees_without_a_pose_is_refused(capsys) -> None:
    rc, _, err = _check(capsys, str(THREE_LINK), "--degrees")
    assert rc == 2 and "--degrees" in err and "--pose" in err


def test_a_negative_first_angle_is_a_value_not_an_option(capsys) -> None:
    rc, _, err = _check(capsys, str(THREE_LINK), "--pose", "-0.2,0.3,-0.3")
    assert rc == 0, err


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("bad.toml", "name = 'x'\n[[links]\n", r"bad\.toml: not valid TOML"),
        ("bad.json", '{"name": "x", "links": [', r"bad\.json: not valid JSON"),
        ("com.toml", None, r"com\.toml: links\['torso'\]\.com: must lie in \[0, length\]"),
        ("robot.yaml", "name: x\n", r"robot\.yaml: suffix must be \.toml, \.json or \.urdf"),
        ("missing.toml", "", r"missing\.toml: .*No such file or directory"),
    ],
)
def test_a_bad_file_is_one_line_exit_2(name: str, text: str | None, message: str, tmp_path) -> None:
    path = tmp_path / name
    if text is None:
        text = THREE_LINK.read_text().replace("com = 0.2 ", "com = 0.7 ")
        assert "com = 0.7" in text
    if name != "missing.toml":
        path.write_text(text)
    proc = subprocess.run(
        [sys.executable, "-m", "gaitopt", "robot", "check", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert re.match(r"gaitopt: error: .*" + message, proc.stderr), proc.stderr


def test_gaitopt_robot_alone_prints_its_help(capsys) -> None:
    assert main(["robot"]) == 0
    out = capsys.readouterr().out
    assert "check" in out and "schema" in out


def test_points_off_the_line_are_reported_and_drawn_where_they_are(tmp_path, capsys) -> None:
    """A torso centre of mass 5 cm ahead of its line and a stance toe 2 cm ahead: the
    table gets a com_normal column, the foot its offset, and the leg length is the
    hip-to-toe distance."""
    text = THREE_LINK.read_text().replace(
        'joint = "torso_joint"', 'joint = "torso_joint"\ncom_normal = 0.05'
    )
    text = text.replace('link = "stance_leg"   #', 'link = "stance_leg"\nnormal = 0.02   #')
    path = tmp_path / "toe.toml"
    path.write_text(text)
    robot = gaitopt.load_robot(path)
    assert robot.link_map["torso"].com_normal == 0.05 and robot.feet[0].normal == 0.02
    rc, out, err = _check(capsys, str(path), "--out", str(tmp_path / "toe.png"))
    assert rc == 0, err
    header = next(line for line in out.splitlines() if line.startswith("| link"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    torso = next(line for line in out.splitlines() if line.startswith("| torso"))
    cells = dict(zip(cols, (c.strip() for c in torso.strip("|").split("|"))))
    assert float(cells["com_normal [m]"]) == 0.05
    assert _fact(out, "stance foot") == "stance_foot (0.8 m along stance_leg, 0.02 m off its line)"
    leg = float(_fact(out, "leg length").removesuffix(" m"))
    assert leg == pytest.approx(math.hypot(0.8, 0.02), rel=1e-9)
    # Drawn: the torso's centre of mass ahead (+x) of the upright torso, 0.2 m up it.
    model = gaitopt.build_model(robot)
    fig = poses(model, [np.zeros(3)])
    (ax,) = fig.axes
    com = next(line for line in ax.get_lines() if line.get_gid() == "com:torso").get_xydata()[0]
    hip = next(line for line in ax.get_lines() if line.get_gid() == "joint:stance_hip")
    np.testing.assert_allclose(com - hip.get_xydata()[0], [0.05, 0.2], atol=1e-12)
