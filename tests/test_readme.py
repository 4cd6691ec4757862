"""The README's code runs, as written (up to the listed substitutions), and its numbers hold.

* Every ```python block runs, in README order, in a fresh interpreter per *group*
  of sections (:data:`GROUPS`) in a temporary folder. A section whose code uses
  names it does not define is *not self-contained*; it runs after the sections
  that define them, and :data:`NOT_SELF_CONTAINED` lists it (the test checks the
  list against the code). After a section, the test's own checks
  (:data:`CHECKS`) assert on the numbers it computed.
* Every command of the ```bash / ```sh / ```console blocks: the ones that
  install (``python3 -m venv``, ``pip install``) and the full test suite are what
  ``.ci/run`` runs; they are checked for their text (the same command as
  ``.ci/run``, extras that exist), not run. The others run in a temporary folder
  with this interpreter's ``bin/`` first on the PATH (``.venv/bin/gaitopt`` is the
  venv's ``gaitopt``) and their printed numbers are compared with the README's.
* :data:`SUBSTITUTIONS` maps exact README strings to what the test runs instead,
  each with its reason; every one must still occur in the README.
* A section listed in :data:`FILES` has its ```toml block written to the named
  file; the file is loaded (``gaitopt.load_robot``) and the section's commands
  run beside it, and their output and files are checked against the file and
  the section's text (:func:`test_own_robot_section_runs`).

Untagged ``` blocks (the command-line synopsis, with ``[--option]`` placeholders)
are not run.
"""

from __future__ import annotations

import ast
import builtins
import os
import re
import shlex
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from helpers import check_demo_outputs

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10: the standard library's backport
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
BIN = Path(sys.executable).parent

#: README string -> (what runs instead, why). Each must occur in the README.
SUBSTITUTIONS: dict[str, tuple[str, str]] = {
    '{"speed": [0.6, 0.7, 0.8, 0.9], "slope": [0.0, 0.02]}': (
        '{"speed": [0.7, 0.8], "slope": [0.0, 0.02]}',
        "size: 4 gaits instead of 8; the query (0.72, 0.01) and the interpolation "
        "(0.75, 0.01) still fall inside the grid",
    ),
    ".venv/bin/gaitopt demo": (
        "gaitopt demo --quick",
        "size: the demo's documented --quick option (6 steps per run, a 2 s animation); "
        "the venv's gaitopt is first on the PATH",
    ),
}

#: Sections whose ```toml block is a robot file: section -> the file name it is
#: written to (the name the section's commands use).
FILES: dict[str, str] = {"Your own robot": "my_robot.toml"}

#: Groups of sections run in one interpreter, in README order; every section with
#: python code is in exactly one group.
GROUPS: tuple[tuple[str, ...], ...] = (
    ("In ten lines",),
    ("A model in a few lines", "Gait libraries"),
    ("Gait optimisation",),
    ("Closed-loop simulation and stability", "The paper's controllers and experiments"),
    ("Gait transitions",),
    ("Feet and gaits of several contact domains",),
)

#: Sections whose code needs names an earlier section defines (section -> names).
NOT_SELF_CONTAINED: dict[str, set[str]] = {
    "The paper's controllers and experiments": {"gait", "gaitopt", "model", "problems"},
}

#: The test's checks, run after a section in the same namespace (section -> code).
CHECKS: dict[str, str] = {
    "In ten lines": """
        import os
        assert gait.success and gait.bezier is not None, gait.message
        assert abs(gait.metrics["step_length"] - 0.5) < 1e-6  # the preset's 0.5 m step
        assert run.status == "completed", run.message  # 10 s under a +30 % thigh mass
        assert run.n_steps >= 10, run.n_steps  # 0.6 s steps
        assert os.path.getsize("tracking.png") > 0
    """,
    "A model in a few lines": """
        import numpy as np
        # Upright at rest: the hip is a leg length above the stance foot; the impact
        # of a foot at rest changes nothing and needs no impulse.
        np.testing.assert_allclose(np.ravel(hip), [0.0, model.leg_length], atol=1e-12)
        np.testing.assert_allclose(np.ravel(dq_plus), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.ravel(impulse), 0.0, atol=1e-9)
        np.testing.assert_allclose(np.ravel(q_plus), model.R @ q, atol=1e-15)
        # The compiled functions are the symbolic ones.
        np.testing.assert_allclose(
            np.ravel(fast.forward_dynamics(q, dq, u)), np.ravel(ddq), rtol=1e-12, atol=1e-12
        )
    """,
    "Gait optimisation": """
        assert gait.success and gait2.success, (gait.message, gait2.message)
        assert abs(gait.metrics["speed"] - 0.8) < 1e-6  # the rabbit preset's 0.8 m/s
        assert abs(gait2.metrics["step_length"] - 0.5) < 1e-6
        assert abs(gait2.duration - 0.6) < 1e-12
        assert abs(gait2.q[2]).max() <= 0.3 + 1e-6  # the torso's angle limit
        back = gaitopt.load_gait("rabbit.h5")
        assert back.cost == gait.cost and back.status == gait.status
        assert x.shape == (2 * model.nq, 2)
    """,
    "Closed-loop simulation and stability": """
        import numpy as np
        assert run.status == "completed", run.message
        assert cycle.success and cycle.stable
        assert np.abs(cycle.eigenvalues).max() < 1
        # Computed torque tracking the HZD gait: its limit cycle is the gait (the
        # phase-based outputs vanish on it), to the outputs' discretisation error.
        assert abs(cycle.step_length - 0.5) < 1e-6
        assert abs(cycle.period - gait.duration) < 1e-3
        assert np.abs(cycle.state - gait.x_plus).max() < 1e-3
        assert np.allclose(run.events["step_length"][-3:], 0.5, atol=0.01)
    """,
    "The paper's controllers and experiments": """
        import numpy as np
        assert run.status == "completed", run.message  # walks through B +30 %
        assert np.all(np.isfinite(run.signals["signal_delta_hat"]))
    """,
    "Gait transitions": """
        import numpy as np
        assert run.status == "max_steps", run.message
        settle = report.settling()
        assert list(settle["target_speed"]) == [0.4, 0.9, 0.5]
        assert np.all(settle["steps_to_target"] >= 0) and np.all(settle["steps_to_target"] <= 12)
        assert run.info["reference_updates"] == 29
    """,
    "Feet and gaits of several contact domains": """
        import numpy as np
        assert flat.force_names == ("st_heel.t", "st_heel.n", "st_toe.t", "st_toe.n")
        assert np.abs(J @ ddq + dJdq).max() < 1e-10  # the contacts do not accelerate
        # The flat foot is fully actuated (six free angles, six torques); on the toe
        # or the heel the foot pivots, unactuated about the ground.
        assert [d.name for d in cycle.domains] == ["flat", "toe", "heel"]
        assert [d.fully_actuated(robot) for d in cycle.domains] == [True, False, False]
    """,
    "Gait libraries": """
        import math, os
        from gaitopt.library.query import INTERPOLATION_STATUSES
        assert report.solved == report.total == 4 and not report.failed
        assert len(lib) == 4
        # A folder (version 2) holding its index; the two points nearest (0.72, 0.01)
        # are 0.2 speed steps and 0.5 slope steps away, in the grid's order.
        assert lib.version == 2 and os.path.isfile("lib/index.sqlite")
        assert [k for k, _ in near] == ["speed=0.7,slope=0", "speed=0.7,slope=0.02"], near
        assert all(abs(d - math.hypot(0.2, 0.5)) < 1e-9 for _, d in near), near
        assert (gait.spec.speed, gait.robot.slope) == (0.7, 0.0)
        assert between.status in INTERPOLATION_STATUSES
        assert abs(between.duration - gait.spec.step_length / 0.75) < 1e-9
        # As the README says: the blend does not close there, the refined gait does.
        assert between.status == "not_periodic", between.message
        assert 0.05 < between.metrics["periodicity_residual"] < 0.1
        assert refined.status == "optimal", refined.message
        assert refined.message.startswith("refined from the interpolant")
        assert refined.metrics["periodicity_residual"] < 1e-9
        assert abs(refined.metrics["speed"] - 0.75) < 1e-9
    """,
}


@dataclass
class Block:
    section: str
    lang: str
    code: str


def blocks() -> list[Block]:
    out: list[Block] = []
    section, lang, buf = "", "", None
    for line in README.read_text(encoding="utf-8").splitlines():
        if buf is None:
            m = re.match(r"^```(\S*)\s*$", line)
            if m:
                lang, buf = m.group(1), []
            elif line.startswith("## "):
                section = line[3:].strip()
        elif line.startswith("```"):
            out.append(Block(section, lang, "\n".join(buf)))
            buf = None
        else:
            buf.append(line)
    assert buf is None, "README.md: an unclosed code block"
    return out


def substituted(code: str) -> str:
    for old, (new, _) in SUBSTITUTIONS.items():
        code = code.replace(old, new)
    return code


def python_sections() -> dict[str, str]:
    out: dict[str, str] = {}
    for b in blocks():
        if b.lang == "python":
            out[b.section] = out.get(b.section, "") + b.code + "\n"
    return out


def free_names(code: str, defined: set[str]) -> set[str]:
    """Names ``code`` reads before it (or ``defined``) binds them (top-level statements)."""
    free: set[str] = set()
    known = set(defined) | set(dir(builtins))
    for stmt in ast.parse(code).body:
        stores: set[str] = set()
        loads: set[str] = set()
        for node in ast.walk(stmt):
            if isinstance(node, ast.Name):
                (stores if isinstance(node.ctx, ast.Store) else loads).add(node.id)
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                stores |= {(a.asname or a.name).split(".")[0] for a in node.names}
            elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                stores.add(node.name)
            elif isinstance(node, ast.arg):
                stores.add(node.arg)
        free |= loads - known - stores
        known |= stores
    return free


def defined_names(code: str) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return names


def run(cmd: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


# ------------------------------------------------------------- the tables
def test_every_substitution_still_matches_the_readme() -> None:
    text = README.read_text(encoding="utf-8")
    for old, (new, why) in SUBSTITUTIONS.items():
        assert old in text, f"substitution no longer needed (not in the README): {old!r}"
        assert new != old and why


def test_groups_cover_every_python_section_once() -> None:
    sections = list(python_sections())
    grouped = [s for g in GROUPS for s in g]
    assert sorted(grouped) == sorted(sections)
    for g in GROUPS:  # README order within a group
        assert [sections.index(s) for s in g] == sorted(sections.index(s) for s in g)
    assert set(CHECKS) == set(sections)


def test_not_self_contained_sections_are_the_listed_ones() -> None:
    """Each section's free names are exactly NOT_SELF_CONTAINED's, and an earlier
    section of its group defines them."""
    sections = {k: substituted(v) for k, v in python_sections().items()}
    for group in GROUPS:
        defined: set[str] = set()
        for name in group:
            free = free_names(sections[name], set())
            assert free == NOT_SELF_CONTAINED.get(name, set()), (name, free)
            assert free <= defined, (name, free - defined)
            defined |= defined_names(sections[name])


# ----------------------------------------------------------- python blocks
@pytest.mark.parametrize("group", GROUPS, ids=[g[0] for g in GROUPS])
def test_python_blocks_run(group: tuple[str, ...], tmp_path: Path) -> None:
    sections = python_sections()
    parts = []
    for name in group:
        parts.append(f"print({'=== ' + name!r}, flush=True)")
        parts.append(substituted(sections[name]))
        parts.append(textwrap.dedent(CHECKS[name]))
    script = tmp_path / "readme_snippets.py"
    script.write_text("\n".join(parts), encoding="utf-8")
    # Run as `python -c` executing the file: tracebacks name readme_snippets.py and
    # its lines, and a process pool's spawned workers do not re-run the snippets
    # (the README's code is what one types at a prompt; scripts need the
    # `if __name__ == "__main__":` guard the README's library section mentions).
    driver = (
        "import sys; p = sys.argv[1]; "
        "exec(compile(open(p, encoding='utf-8').read(), p, 'exec'), {'__name__': '__main__'})"
    )
    proc = run([sys.executable, "-c", driver, str(script)], tmp_path)
    assert proc.returncode == 0, f"{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    for name in group:
        assert f"=== {name}" in proc.stdout


# ------------------------------------------------------------ shell blocks
def section_commands() -> list[tuple[str, str]]:
    """(section, command) of every command of the shell blocks, in README order."""
    out = []
    for b in blocks():
        if b.lang in ("bash", "sh", "console"):
            for line in b.code.splitlines():
                line = line.strip()
                if b.lang == "console":
                    if not line.startswith("$ "):
                        continue  # output lines
                    line = line[2:]
                if line and not line.startswith("#"):
                    out += [(b.section, part.strip()) for part in line.split("&&")]
    return out


def shell_commands() -> list[str]:
    return [command for _, command in section_commands()]


def kind(command: str) -> str:
    words = shlex.split(command)
    if words[:3] == ["python3", "-m", "venv"]:
        return "venv"
    if len(words) >= 3 and words[0].endswith("pip") and words[1] == "install":
        return "install"
    if len(words) >= 3 and words[1:3] == ["-m", "pytest"]:
        return "suite"
    return "run"


def test_install_and_suite_commands_are_what_ci_runs() -> None:
    commands = shell_commands()
    kinds = [kind(c) for c in commands]
    assert {"venv", "install", "suite"} <= set(kinds)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    ci_commands = [c.strip() for line in ci.splitlines() for c in line.split("&&")]
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    for command, k in zip(commands, kinds):
        if k == "venv":
            assert command == "python3 -m venv .venv"
        elif k == "install":
            (target,) = [w for w in shlex.split(command)[2:] if not w.startswith("-")]
            assert target == "." or re.fullmatch(r"\.\[[a-z,]+\]", target), command
            for extra in re.findall(r"[a-z]+", target[2:-1]) if target != "." else []:
                assert re.search(rf"^{extra} = \[", pyproject, re.M), f"no extra {extra!r}"
        elif k == "suite":
            # The full suite: no test selection, the default options of pyproject.toml.
            assert command == ".venv/bin/python -m pytest"
    # The test command of the README is, verbatim, .ci/run's.
    suite_line = next(
        line
        for b in blocks()
        if b.lang == "bash"
        for line in b.code.splitlines()
        if "pytest" in line
    )
    assert suite_line.strip() in ci
    assert all(c in ci_commands for c in (x.strip() for x in suite_line.split("&&")))


def test_shell_commands_run(tmp_path: Path) -> None:
    commands = [
        substituted(c) for sec, c in section_commands() if kind(c) == "run" and sec not in FILES
    ]
    assert commands == ["gaitopt demo --quick"]
    readme = README.read_text(encoding="utf-8")
    for command in commands:
        proc = run(shlex.split(command), tmp_path)
        assert proc.returncode == 0, f"{command}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    out = proc.stdout
    # The demo's numbers are the README's: max |lambda|, delta^2, step length and speed.
    claims = {
        "max_abs": re.search(r"max \|λ\| = ([0-9.]+)", readme),
        "delta2": re.search(r"δ² = ([0-9.]+)", readme),
        "steps": re.search(r"([0-9.]+) m steps\s+at ([0-9.]+) m/s", readme),
    }
    assert all(claims.values()), claims
    printed = {
        "max_abs": re.search(r"Poincaré max \|λ\| \(computed torque\)\s*\|\s*([0-9.]+)", out),
        "delta2": re.search(r"restricted map δ² \(zero dynamics\)\s*\|\s*([0-9.]+)", out),
        "step": re.search(r"step length \[m\]\s*\|\s*([0-9.]+)", out),
        "speed": re.search(r"speed \[m/s\]\s*\|\s*([0-9.]+)", out),
    }
    assert all(printed.values()), out[-3000:]

    def same(readme_value: str, printed_value: str) -> bool:
        digits = len(readme_value.split(".")[1])
        return round(float(printed_value), digits) == float(readme_value)

    assert same(claims["max_abs"].group(1), printed["max_abs"].group(1))
    assert same(claims["delta2"].group(1), printed["delta2"].group(1))
    assert same(claims["steps"].group(1), printed["step"].group(1))
    assert same(claims["steps"].group(2), printed["speed"].group(1))
    for name in ("summary.md", "summary.csv", "gait.h5", "walk.gif", "filmstrip.png"):
        assert (tmp_path / "results" / name).stat().st_size > 0
    check_demo_outputs(tmp_path / "results", out)


# ----------------------------------------------------------- robot files
def _toml_block(section: str) -> str:
    (code,) = [b.code + "\n" for b in blocks() if b.section == section and b.lang == "toml"]
    return code


def test_the_robot_file_of_the_readme_sets_and_comments_every_field(tmp_path: Path) -> None:
    """The example is complete: every field of the schema appears, with a comment (its
    unit and meaning) where it is first set, and it is valid."""
    from gaitopt.model.robot import load_robot, robot_schema

    schema = robot_schema()
    for section in FILES:
        text = _toml_block(section)
        data = tomllib.loads(text)
        assert set(data) == set(schema["properties"])
        for key, kind_ in (("links", "link"), ("feet", "contact"), ("point_masses", "point_mass")):
            used = {k for item in data[key] for k in item}
            assert used == set(schema["$defs"][kind_]["properties"]), (section, key)
        # Every key's first occurrence carries a comment.
        seen: set[str] = set()
        for line in text.splitlines():
            m = re.match(r"^(\w+) = ", line)
            if m and m.group(1) not in seen:
                seen.add(m.group(1))
                assert "#" in line, f"{section}: {m.group(1)} has no comment where it is first set"
        path = tmp_path / FILES[section]
        path.write_text(text, encoding="utf-8")
        robot = load_robot(path)  # valid, and every value is the file's
        for key in ("links", "feet", "point_masses"):
            for item, obj in zip(data[key], getattr(robot, key), strict=True):
                assert {k: getattr(obj, k) for k in item} == item, (section, item)


@pytest.mark.parametrize("section", list(FILES))
def test_own_robot_section_runs(section: str, tmp_path: Path) -> None:
    """The section's robot file loads, `gaitopt robot check` prints its facts (the
    numbers computed here from the file, and the ones the section states) and draws
    it, and `gaitopt optimize --robot` solves a gait of it at the section's speed."""
    import matplotlib.image as mpimg
    import numpy as np

    import gaitopt

    text = _toml_block(section)
    path = tmp_path / FILES[section]
    path.write_text(text, encoding="utf-8")
    robot = gaitopt.load_robot(path)
    data = tomllib.loads(text)
    commands = [substituted(c) for sec, c in section_commands() if sec == section]
    assert [shlex.split(c)[:3] for c in commands] == [
        ["gaitopt", "robot", "check"],
        ["gaitopt", "optimize", "--robot"],
    ]
    assert all(FILES[section] in shlex.split(c) for c in commands)
    outputs = []
    for command in commands:
        proc = run(shlex.split(command), tmp_path)
        assert proc.returncode == 0, f"{command}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        outputs.append(proc.stdout)
    check, optimize = outputs
    # The facts: computed from the file, and as the section states them.
    mass = sum(x["mass"] for x in data["links"]) + sum(x["mass"] for x in data["point_masses"])
    printed = float(re.search(r"^total mass: ([0-9.]+) kg$", check, re.M).group(1))
    assert printed == pytest.approx(mass, rel=1e-9)
    leg = float(re.search(r"^leg length: ([0-9.]+) m$", check, re.M).group(1))
    assert leg == pytest.approx(robot.leg_length, rel=1e-9)
    coords = re.search(r"^coordinates \(q, in order\): (.*)$", check, re.M).group(1)
    assert coords.split(", ") == [x["name"] for x in data["links"]]
    inputs = re.search(r"^actuated joints \(inputs u, in order\): (.*)$", check, re.M).group(1)
    claims = README.read_text(encoding="utf-8").split(f"## {section}")[1].split("\n## ")[0]
    claimed = re.search(r"total mass\s+([0-9.]+) kg, leg length ([0-9.]+) m", claims)
    assert claimed, "the section states the total mass and the leg length"
    assert float(claimed.group(1)) == pytest.approx(mass) and float(claimed.group(2)) == leg
    joints = re.search(r"the (\w+) actuated joints ([\w,\s]+?) in input order", claims)
    assert joints and re.split(r",\s*", joints.group(2)) == inputs.split(", ")
    assert joints.group(1) == {4: "four", 2: "two", 3: "three", 6: "six"}[len(inputs.split(", "))]
    assert re.search(r"^symmetric: yes$", check, re.M)
    png = tmp_path / "my_robot.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(png)
    assert (img[..., :3].max(axis=-1) < 0.3).mean() > 1e-3  # drawn, not blank
    # The gait: solved, of this robot, at the speed of the command.
    speed = float(shlex.split(commands[1])[shlex.split(commands[1]).index("--speed") + 1])
    gait = gaitopt.load_gait(tmp_path / "my_gait.h5")
    assert gait.success, gait.message
    assert gait.robot == robot
    assert abs(gait.metrics["speed"] - speed) < 1e-6
    assert "stability: stable" in optimize
    assert np.all(np.isfinite(gait.u))


# ----------------------------------------------------- command-line synopses
def synopsis_lines() -> list[str]:
    """The ``gaitopt ...`` lines of the untagged blocks, continuation lines joined,
    comments dropped, each optional ``[a | b]`` replaced by its first alternative and
    the placeholders by :data:`PLACEHOLDERS`."""
    out = []
    for b in blocks():
        if b.lang:
            continue
        text = re.sub(r"\\\n\s*", " ", b.code)
        for line in text.splitlines():
            line = line.split("#")[0].strip()
            if not line.startswith("gaitopt "):
                continue
            line = re.sub(r"\[([^\]|]*)(\|[^\]]*)?\]", lambda m: m.group(1), line)
            if "|" not in line:  # `gaitopt --help | --version` is no single command
                out.append(" ".join(PLACEHOLDERS.get(w, w) for w in line.split()))
    return out


#: The synopses' placeholders and the sample values the parser gets for them.
PLACEHOLDERS = {"N": "2", "DIR": "out", "ADDRESS": "tcp://127.0.0.1:8786"}


def test_command_line_synopses_parse() -> None:
    """Every command the README shows is one the parser accepts, options included."""
    from gaitopt.apps.cli import parse_args

    lines = synopsis_lines()
    assert len(lines) >= 14
    for line in lines:
        args = parse_args(shlex.split(line)[1:])
        assert callable(args.func), line
    # A range below zero is a value, not an option (the library section's --slope).
    args = parse_args(
        ["library", "generate", "--problem", "x", "--out", "y", "--slope", "-0.05:0:0.05"]
    )
    assert args.slope == "-0.05:0:0.05"


def test_command_line_walkthrough_runs(tmp_path: Path, monkeypatch, capsys) -> None:
    """The synopsis's walkthrough of ``gait.h5`` runs as written: the five-link
    walker's default gait is optimised, walks 20 steps under computed torque and
    the paper's disturbance, and its limit cycle is stable, as the README says."""
    from gaitopt import load_sim
    from gaitopt.apps.cli import main

    lines = [line for line in synopsis_lines() if re.search(r"(^| )(gait|walk|sim)\.h5\b", line)]
    assert [shlex.split(line)[1] for line in lines] == [
        "optimize",
        "show",
        "simulate",
        "simulate",
        "stability",
        "show",
        "export",
        "plot",
        "animate",
    ]
    # The getting-started page shows the same walkthrough.
    page = (ROOT / "docs" / "getting-started.md").read_text(encoding="utf-8")
    block = re.sub(r"\\\n\s*", " ", page.split("## The command line")[1].split("```")[1])
    shown = [" ".join(x.split("#")[0].split()) for x in block.splitlines()]
    assert all(" ".join(line.split()) in shown for line in lines), (lines, shown)
    monkeypatch.chdir(tmp_path)
    printed = []
    for line in lines:
        rc = main(shlex.split(line)[1:])
        out = capsys.readouterr().out
        assert rc == 0, f"{line}:\n{out[-3000:]}"
        printed.append(out)
    walk = load_sim(tmp_path / "walk.h5")
    assert walk.status == "max_steps" and walk.n_steps == 20, walk.message
    disturbed = load_sim(tmp_path / "sim.h5")
    assert disturbed.status == "completed", disturbed.message
    # The saved walk, read back by the commands for any saved file.
    assert printed[5].strip() == walk.summary().strip(), printed[5]
    samples = np.genfromtxt(tmp_path / "walk.csv", delimiter=",", names=True)
    assert len(samples) == walk.t.size and np.array_equal(samples["t"], walk.t)
    events = np.genfromtxt(tmp_path / "walk.events.csv", delimiter=",", names=True)
    assert np.array_equal(np.atleast_1d(events["t"]), walk.events["t"])
    assert (tmp_path / "tracking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    from gaitopt import load_gait
    from gaitopt.viz.animation import frames

    with Image.open(tmp_path / "step.gif") as gif:
        n_frames = gif.n_frames
    assert n_frames == len(frames(load_gait(tmp_path / "gait.h5"), fps=25.0)["t"])  # animate's fps
    stability = printed[4]
    assert re.search(r"^\| stable\s*\| yes\s*\|$", stability, re.M), stability
    lam = float(re.search(r"^\| max \|eigenvalue\|\s*\|\s*([0-9.]+)", stability, re.M).group(1))
    claim = re.search(r"stable: yes \(\|λ\| ([0-9.]+)\)", README.read_text(encoding="utf-8"))
    assert claim and round(lam, 3) == float(claim.group(1)), (lam, claim)
