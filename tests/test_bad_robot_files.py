"""Bad robot description files: truncated, mistyped, nested too deeply, given where a
preset name goes. Each is one ValueError naming the file (and the field), and on the
command line one line with exit status 2 and no traceback."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gaitopt import problems
from gaitopt.apps.cli import main
from gaitopt.model.robot import load_robot

ROOT = Path(__file__).resolve().parent.parent
THREE_LINK = ROOT / "examples" / "robots" / "three_link.toml"
TOML_TEXT = THREE_LINK.read_text(encoding="utf-8")
#: The end of the example's last key (what follows is comments): a cut before it
#: leaves an incomplete description.
TOML_END = TOML_TEXT.rindex('link = "swing_leg"') + len('link = "swing_leg"')
JSON_TEXT = json.dumps(problems.get("five_link").to_dict(), indent=2)


def _cli(capsys, path: Path) -> str:
    """``gaitopt robot check path``: exit 2 and the one line of stderr."""
    rc = main(["robot", "check", str(path)])
    cap = capsys.readouterr()
    assert rc == 2, cap.out
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err, cap.err
    assert cap.err.startswith(f"gaitopt: error: {path}: "), cap.err
    return cap.err


def _api(path: Path) -> str:
    with pytest.raises(ValueError) as info:
        load_robot(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "\n" not in text, text
    assert not isinstance(info.value, RecursionError)
    return text


# ----------------------------------------------------------------- truncated
@pytest.mark.parametrize("cut", range(0, TOML_END, 23))
def test_a_truncated_toml_file_is_one_line_naming_it(cut: int, tmp_path) -> None:
    path = tmp_path / "cut.toml"
    path.write_text(TOML_TEXT[:cut], encoding="utf-8")
    text = _api(path)
    # Invalid TOML, or valid TOML that is not yet a whole description.
    assert re.match(
        r".*: (not valid TOML: |robot description: missing required key |feet: need exactly 2|"
        r"links\[\d\]: missing required keys|links\['\w+'\]: has no inertia|"
        r"links\['\w+'\]\.parent: unknown link|feet\['\w+'\]\.link: unknown link|links\[\d\]\.|"
        r"feet\[\d\]: missing|links: exactly one link|links\['\w+'\]\.\w+: must|links\[\]\.name)",
        text,
    ), text


@pytest.mark.parametrize("cut", range(0, len(JSON_TEXT), 97))
def test_a_truncated_json_file_is_one_line_naming_it(cut: int, tmp_path) -> None:
    path = tmp_path / "cut.json"
    path.write_text(JSON_TEXT[:cut], encoding="utf-8")
    assert re.match(rf"{re.escape(str(path))}: not valid JSON: .* line \d+ column \d+", _api(path))


def test_truncated_files_on_the_command_line(tmp_path, capsys) -> None:
    toml = tmp_path / "cut.toml"
    toml.write_text(TOML_TEXT[: TOML_TEXT.index("[[feet]]") + 4], encoding="utf-8")
    assert "not valid TOML" in _cli(capsys, toml)
    js = tmp_path / "cut.json"
    js.write_text(JSON_TEXT[: len(JSON_TEXT) // 2], encoding="utf-8")
    assert "not valid JSON" in _cli(capsys, js)
    # A cut between tables: valid TOML, an incomplete description.
    whole = tmp_path / "nofeet.toml"
    whole.write_text(TOML_TEXT[: TOML_TEXT.index("[[feet]]")], encoding="utf-8")
    assert "robot description: missing required key 'feet'" in _cli(capsys, whole)


# -------------------------------------------------------- wrong value types
def test_a_mass_as_a_string_or_a_bool_is_refused_naming_the_link(tmp_path, capsys) -> None:
    data = problems.get("five_link").to_dict()
    data["links"][0]["mass"] = "7.7"
    js = tmp_path / "m.json"
    js.write_text(json.dumps(data), encoding="utf-8")
    name = data["links"][0]["name"]
    want = f"links['{name}'].mass: must be a real number >= 0 kg, got '7.7'"
    assert want in _api(js)
    assert want in _cli(capsys, js)
    toml = tmp_path / "m.toml"
    toml.write_text(TOML_TEXT.replace("mass = 10.0", "mass = true"), encoding="utf-8")
    want = "links['torso'].mass: must be a real number >= 0 kg, got True"
    assert want in _api(toml)
    assert want in _cli(capsys, toml)
    quoted = tmp_path / "q.toml"
    quoted.write_text(TOML_TEXT.replace("mass = 10.0", 'mass = "10.0"'), encoding="utf-8")
    assert "links['torso'].mass: must be a real number >= 0 kg, got '10.0'" in _cli(capsys, quoted)


HEELS = """
[[contacts]]
name = "st_heel"
link = "stance_leg"
normal = -0.05

[[contacts]]
name = "sw_heel"
link = "swing_leg"
normal = -0.05
"""


@pytest.mark.parametrize(
    ("old", "new", "want"),
    [
        ("", "", None),
        ('name = "sw_heel"', 'name = "st_heel"', "contacts[1].name: duplicate contact name"),
        ('name = "sw_heel"', 'name = "stance_hip"', "contacts[1].name: 'stance_hip' is already a"),
        (
            'link = "swing_leg"\nnormal',
            'link = "shin"\nnormal',
            "contacts['sw_heel'].link: unknown",
        ),
        (
            "normal = -0.05\n",
            "normal = -0.05\ndistance = 0.9\n",
            "contacts['st_heel'].distance: mu",
        ),
        ("normal = -0.05\n", 'normal = "-0.05"\n', "contacts['st_heel'].normal: must be a real"),
        ("normal = -0.05\n", "normal = nan\n", "contacts['st_heel'].normal: must be finite"),
        ("normal = -0.05\n", "normal = -0.05\ncolour = 1\n", "contacts[0]: unknown keys"),
    ],
    ids=["valid", "duplicate", "a-joint-name", "unknown-link", "too-far", "string", "nan", "key"],
)
def test_a_toml_file_with_bad_contacts_is_one_line_naming_the_contact(
    old: str, new: str, want: str | None, tmp_path, capsys
) -> None:
    path = tmp_path / "heels.toml"
    path.write_text(TOML_TEXT + HEELS.replace(old, new, 1), encoding="utf-8")
    if want is None:  # the unedited corpus loads, with its contacts
        robot = load_robot(path)
        assert [c.name for c in robot.contacts] == ["st_heel", "sw_heel"]
        assert robot.contact_mirror["st_heel"] == "sw_heel"
        return
    assert want in _api(path)
    assert want in _cli(capsys, path)


def test_a_json_file_of_the_seven_link_without_a_mirror_is_one_line(tmp_path, capsys) -> None:
    data = problems.get("seven_link").to_dict()
    data["contacts"] = [c for c in data["contacts"] if c["name"] != "sw_toe"]
    path = tmp_path / "seven.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    want = "contacts['st_toe']: has no mirror image: no contact on link 'swing_foot'"
    assert want in _api(path)
    assert want in _cli(capsys, path)
    # A contact's own check (a foot's wording stays the feet's).
    data = problems.get("seven_link").to_dict()
    data["contacts"][3]["normal"] = 1000.0
    data["feet"][1]["normal"] = 1000.0
    path.write_text(json.dumps(data), encoding="utf-8")
    text = _api(path)
    assert "feet['swing_sole'].normal: must lie in [-100, 100] m or None, got 1000.0" in text
    data["feet"][1].pop("normal")
    path.write_text(json.dumps(data), encoding="utf-8")
    assert "contacts['sw_toe'].normal: must lie in [-100, 100] m or None" in _cli(capsys, path)


def test_two_contact_points_at_one_place_are_refused_naming_both(tmp_path, capsys) -> None:
    """Two names for one point would break the relabelling (the mirror of one of them is
    the first found): a second heel at the heel's place, a contact at a foot point."""
    path = tmp_path / "seven.json"
    base = problems.get("seven_link").to_dict()
    cases = [
        (
            [{**c, "name": c["name"] + "2"} for c in base["contacts"] if "heel" in c["name"]],
            "contacts['st_heel2']: at the same place as the contact 'st_heel' on link "
            "'stance_foot' (distance 0.",
        ),
        (
            [
                {"name": "st_mid", "link": "stance_foot"},
                {"name": "sw_mid", "link": "swing_foot"},
            ],
            "contacts['st_mid']: at the same place as the foot 'stance_sole' on link "
            "'stance_foot' (distance 0.",
        ),
    ]
    for extra, want in cases:
        data = {**base, "contacts": base["contacts"] + extra}
        path.write_text(json.dumps(data), encoding="utf-8")
        assert want in _api(path)
        assert want in _cli(capsys, path)
        assert "normal " in _api(path) and "two contact points at one place" in _api(path)


def test_toml_nan_and_inf_are_refused(tmp_path, capsys) -> None:
    for value in ("nan", "inf", "-inf"):
        path = tmp_path / f"{value}.toml"
        path.write_text(TOML_TEXT.replace("length = 0.5 ", f"length = {value} "), encoding="utf-8")
        assert "links['torso'].length: must be finite" in _cli(capsys, path)


# ------------------------------------------------------------ nested deeply
@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("deep.json", "[" * 100_000 + "]" * 100_000),
        ("deep_object.json", '{"a": ' * 100_000 + "1" + "}" * 100_000),
        ("deep.toml", "a = " + "[" * 100_000 + "]" * 100_000),
    ],
)
def test_nesting_100000_deep_is_one_line_not_a_recursion_error(
    name: str, text: str, tmp_path, capsys
) -> None:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    assert "nested too deeply" in _api(path)
    assert "nested too deeply" in _cli(capsys, path)


def test_nesting_100000_deep_in_a_fresh_process(tmp_path) -> None:
    """As a user runs it: exit 2, one line, no traceback (the default recursion limit)."""
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000, encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, "-m", "gaitopt", "robot", "check", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr == f"gaitopt: error: {path}: nested too deeply to be a robot description\n"


# ------------------------------------------------ a robot file as --problem
@pytest.mark.parametrize(
    "argv",
    [
        ["optimize", "--problem", "{file}"],
        ["codegen", "--problem", "{file}", "--out", "{dir}"],
        ["library", "generate", "--problem", "{file}", "--speed", "0.5", "--out", "{dir}/l.h5"],
        ["stability", "--problem", "{file}"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_a_robot_file_given_as_problem_says_use_robot(argv: list[str], tmp_path, capsys) -> None:
    args = [a.format(file=THREE_LINK, dir=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("gaitopt: error: --problem: ") and "looks like a robot file" in err
    assert f"--robot {THREE_LINK}" in err
