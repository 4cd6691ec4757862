"""The command line: help, version, errors, code export."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import gaitopt
from gaitopt.apps.cli import main


def test_help_and_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "codegen" in out
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"gaitopt {gaitopt.__version__}"


def test_unknown_problem_lists_the_known_ones(capsys, tmp_path) -> None:
    assert main(["codegen", "--problem", "hexapod", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown problem 'hexapod'" in err
    assert "compass_gait, five_link, rabbit" in err


def test_console_script_is_installed() -> None:
    # The installer puts the script beside the interpreter (the venv's bin/).
    script = Path(sys.executable).parent / "gaitopt"
    assert script.exists(), f"no console script at {script}"
    out = subprocess.run([str(script), "--version"], capture_output=True, text=True, check=True)
    assert gaitopt.__version__ in out.stdout


def test_codegen_writes_sources_that_compile(tmp_path) -> None:
    assert main(["codegen", "--problem", "rabbit", "--out", str(tmp_path)]) == 0
    c_file, h_file = tmp_path / "rabbit.c", tmp_path / "rabbit.h"
    assert c_file.exists() and h_file.exists()
    header = h_file.read_text()
    assert "rabbit_forward_dynamics" in header and "rabbit_impact" in header
    obj = tmp_path / "rabbit.o"
    subprocess.run(["cc", "-O2", "-c", str(c_file), "-o", str(obj)], check=True)
    assert obj.stat().st_size > 0


def test_problems_lists_presets(capsys) -> None:
    assert main(["problems"]) == 0
    out = capsys.readouterr().out
    assert "five_link: torso_length=0.204" in out
    # The presets with feet are listed, marked as having an interim default problem.
    assert "seven_link (interim default problem): " in out
    assert "seven_link_passive (interim default problem): " in out


def test_module_entry_point() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "gaitopt", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert gaitopt.__version__ in out.stdout


def test_the_cli_imports_no_simulator_until_a_command_needs_it() -> None:
    """A bad argument is refused without a second of imports: the simulator, the
    limit-cycle search (scipy.integrate) and the experiments load in the commands."""
    import subprocess
    import sys

    code = (
        "import sys, gaitopt.apps.cli; "
        "print([m for m in ('scipy.integrate', 'gaitopt.sim.simulation', "
        "'gaitopt.apps.evaluation') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    from gaitopt.apps import cli, evaluation

    assert cli.FAMILY_NAMES == tuple(evaluation.FAMILIES)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["optimize", "--problem", "compass_gait", "--intervals", "1.5"], "--intervals"),
        (["simulate", "--gait", "g.h5", "--t-final", "ten"], "--t-final"),
        (["optimize", "--problem", "compass_gait", "--no-such-flag"], "--no-such-flag"),
        (["bogus"], "COMMAND"),
    ],
)
def test_usage_errors_are_one_line_naming_the_flag(argv, flag, capsys) -> None:
    from gaitopt.apps.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("gaitopt") and ": error: " in err and flag in err
    assert "Traceback" not in err
