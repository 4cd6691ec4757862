"""Damaged, edited or hostile saved files, and output paths that cannot be written.

Every case goes through the Python API (a ``ValueError`` or ``OSError`` naming the
file and the field) and, where a command reads or writes it, through the CLI (exit
status 2, one line starting ``gaitopt: error:``, no traceback).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt._util import atomic
from gaitopt._util.h5io import atomic_h5
from gaitopt.apps import cli
from gaitopt.apps.cli import main
from gaitopt.apps.evaluation import load_tuning
from gaitopt.library import GaitLibrary
from gaitopt.library.store import migrate
from gaitopt.model.biped import model_hash
from gaitopt.model.robot import RobotSpec
from gaitopt.optim.spec import SolverOptions
from gaitopt.sim.simulation import load_sim

DATA = Path(__file__).resolve().parent / "data" / "pre_refactor"
#: The compass gait's default problem, solved in about 0.1 s.
OPTIMIZE = ["optimize", "--problem", "compass_gait", "--compile", "no", "--print-level", "0"]


@pytest.fixture(scope="session")
def gait_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A valid compass-gait gait file, solved once per session."""
    mod = problems.module("compass_gait")
    model = gaitopt.build_model(problems.get("compass_gait", **mod.DEFAULT_GAIT_ROBOT))
    spec = problems.default_gait("compass_gait")
    gait = gaitopt.optimize_gait(model, spec.replace(solver=SolverOptions(compile="no")))
    assert gait.success, gait.message
    return gait.save(tmp_path_factory.mktemp("good") / "gait.h5")


def _mutant(src: Path, tmp_path: Path, mutate: Callable[[h5py.File], None]) -> Path:
    path = tmp_path / "bad.h5"
    shutil.copyfile(src, path)
    with h5py.File(path, "a") as fh:
        mutate(fh)
    return path


def _set_attr(key: str, value) -> Callable[[h5py.File], None]:
    def f(fh: h5py.File) -> None:
        fh.attrs[key] = value

    return f


def _edit_json(key: str, edit: Callable[[dict], object]) -> Callable[[h5py.File], None]:
    def f(fh: h5py.File) -> None:
        d = json.loads(fh.attrs[key])
        out = edit(d)
        fh.attrs[key] = json.dumps(d if out is None else out)

    return f


def _set_data(name: str, edit: Callable[[np.ndarray], np.ndarray]) -> Callable[[h5py.File], None]:
    def f(fh: h5py.File) -> None:
        a = edit(np.array(fh[name][()]))
        del fh[name]
        fh[name] = a

    return f


def _nan_at(i: int) -> Callable[[np.ndarray], np.ndarray]:
    def f(a: np.ndarray) -> np.ndarray:
        a[..., i] = np.nan
        return a

    return f


def _hzd_group(bezier_cols: int, phase_range) -> Callable[[h5py.File], None]:
    def f(fh: h5py.File) -> None:
        nu = fh["trajectory/u"].shape[0]
        g = fh.create_group("hzd")
        g["bezier"] = np.zeros((nu, bezier_cols))
        g["phase_range"] = np.asarray(phase_range, float)

    return f


def _thigh_mass_99(robot: dict) -> None:
    robot["links"][-1]["mass"] = 99.0


#: (case, mutation, what the message must say after the file's name).
CASES = [
    ("spec-null", _set_attr("spec_json", "null"), r"spec_json: must hold a JSON object, got null"),
    (
        "spec-list",
        _set_attr("spec_json", "[1, 2]"),
        r"spec_json: must hold a JSON object, got an array",
    ),
    ("spec-not-json", _set_attr("spec_json", "{oops"), r"spec_json: not valid JSON"),
    ("spec-not-text", _set_attr("spec_json", 3.0), r"spec_json: must be a string"),
    (
        "spec-unknown-key",
        _edit_json("spec_json", lambda d: d.update(pwned=1)),
        r"spec_json: .*unknown keys \['pwned'\]",
    ),
    (
        "spec-unknown-hzd-key",
        _edit_json("spec_json", lambda d: d.update(hzd={"bezier": 5})),
        r"spec_json: .*bezier",
    ),
    (
        "spec-unknown-cost",
        _edit_json("spec_json", lambda d: d.update(cost="free_lunch")),
        r"spec_json: .*cost.*free_lunch",
    ),
    ("robot-null", _set_attr("robot_json", "null"), r"robot_json: must hold a JSON object"),
    (
        "robot-edited",
        _edit_json("robot_json", _thigh_mass_99),
        r"robot_json does not match model_hash .* \(the file was edited or damaged\)",
    ),
    (
        "version-list",
        _set_attr("version", [1, 2]),
        r"version: must be a scalar integer, got an array",
    ),
    ("version-str", _set_attr("version", "1"), r"version: must be a scalar integer, got str '1'"),
    ("version-float", _set_attr("version", 1.5), r"version: must be a scalar integer, got"),
    ("version-bool", _set_attr("version", True), r"version: must be a scalar integer, got bool"),
    ("success-str", _set_attr("success", "no"), r"success: must be a boolean, got str 'no'"),
    ("success-int", _set_attr("success", 1), r"success: must be a boolean"),
    ("status-unknown", _set_attr("status", "pwned"), r"status: must be one of optimal, .*'pwned'"),
    (
        "status-success-mismatch",
        _set_attr("status", "max_iterations"),
        r"success: true, but the status is 'max_iterations'",
    ),
    ("duration-negative", _set_attr("duration", -1.0), r"duration: must be finite and > 0"),
    ("duration-zero", _set_attr("duration", 0.0), r"duration: must be finite and > 0"),
    ("duration-nan", _set_attr("duration", np.nan), r"duration: must be finite and > 0"),
    ("duration-inf", _set_attr("duration", np.inf), r"duration: must be finite and > 0"),
    ("duration-str", _set_attr("duration", "0.5"), r"duration: must be a number"),
    ("intervals-float", _set_attr("intervals", 25.0), r"intervals: must be an integer"),
    ("scheme-unknown", _set_attr("scheme", "euler"), r"scheme: "),
    (
        "q-nan",
        _set_data("trajectory/q", _nan_at(3)),
        r"/trajectory/q: nan at index \(0, 3\); every entry must be finite",
    ),
    (
        "u-inf",
        _set_data("trajectory/u", lambda a: a + np.inf),
        r"/trajectory/u: inf at index \(0, 0\)",
    ),
    (
        "q-text",
        _set_data("trajectory/q", lambda a: np.full(a.shape, b"x")),
        r"/trajectory/q: must hold real numbers",
    ),
    (
        "dq-shape",
        _set_data("trajectory/dq", lambda a: a[:, :-1]),
        r"/trajectory/dq has shape \(\d+, \d+\), expected",
    ),
    (
        "impulse-shape",
        _set_data("impact/impulse", lambda a: np.zeros(3)),
        r"/impact/impulse has shape \(3,\), expected \(2,\)",
    ),
    (
        "x-minus-shape",
        _set_data("impact/x_minus", lambda a: a[:, None]),
        r"/impact/x_minus has shape \(\d+, 1\), expected",
    ),
    (
        "impulse-nan",
        _set_data("impact/impulse", _nan_at(1)),
        r"/impact/impulse: nan at index 1",
    ),
    (
        "phase-range-shape",
        _hzd_group(4, [0.0, 0.5, 1.0]),
        r"/hzd/phase_range has shape \(3,\), expected \(2,\)",
    ),
    ("bezier-missing", lambda fh: fh.create_group("hzd"), r"/hzd/bezier: missing dataset"),
    (
        "t-not-from-zero",
        _set_data("trajectory/t", lambda a: a + 0.01),
        r"/trajectory/t: must run from 0 to the duration",
    ),
    (
        "t-not-to-duration",
        _set_data("trajectory/t", lambda a: a * 0.5),
        r"/trajectory/t: must run from 0 to the duration",
    ),
    (
        "t-decreasing",
        _set_data("trajectory/t", lambda a: np.concatenate([[0.0], a[2:3], a[1:2], a[3:]])),
        r"/trajectory/t: must increase strictly, t\[2\] = .* after t\[1\]",
    ),
    ("group-missing", lambda fh: fh.__delitem__("impact"), r"/impact: missing group"),
    (
        "metric-str",
        lambda fh: fh["metrics"].attrs.__setitem__("speed", "fast"),
        r"/metrics: speed: must be a number, got str 'fast'",
    ),
]


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gaitopt: error: ") and "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(("case", "mutate", "expect"), CASES, ids=[c[0] for c in CASES])
def test_damaged_gait_file_is_refused_naming_file_and_field(
    gait_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case, mutate, expect
) -> None:
    path = _mutant(gait_file, tmp_path, mutate)
    with pytest.raises(ValueError, match=f"^{path}: {expect}") as info:
        gaitopt.load_gait(path)
    assert "got 4" not in str(info.value)
    assert main(["show", str(path)]) == 2
    line = _one_error_line(capsys)
    assert line == f"gaitopt: error: {info.value}"


@pytest.mark.parametrize(
    "case", ["spec-null", "version-list", "spec-unknown-hzd-key", "spec-unknown-cost"]
)
def test_simulate_and_stability_refuse_a_damaged_gait_in_one_line(
    gait_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    _, mutate, _ = next(c for c in CASES if c[0] == case)
    path = _mutant(gait_file, tmp_path, mutate)
    assert main(["simulate", "--gait", str(path), "--t-final", "0.1"]) == 2
    assert _one_error_line(capsys).startswith(f"gaitopt: error: --gait: {path}: ")
    assert main(["stability", "--gait", str(path)]) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"gaitopt: error: --gait: {path}: ")
    assert len(line.split(f"{path}: ", 1)[1]) > 10  # says what is wrong


def test_edited_robot_is_refused_with_a_model_given(gait_file: Path, tmp_path: Path) -> None:
    mod = problems.module("compass_gait")
    model = gaitopt.build_model(problems.get("compass_gait", **mod.DEFAULT_GAIT_ROBOT))
    assert gaitopt.load_gait(gait_file, model).success
    path = _mutant(gait_file, tmp_path, _edit_json("robot_json", _thigh_mass_99))
    with pytest.raises(ValueError, match="robot_json does not match model_hash"):
        gaitopt.load_gait(path, model)
    # The hash edited to the edited robot's: the given model still refuses it.
    with h5py.File(path, "a") as fh:
        fh.attrs["model_hash"] = model_hash(RobotSpec.from_dict(json.loads(fh.attrs["robot_json"])))
    assert gaitopt.load_gait(path).robot.links[-1].mass == 99.0
    with pytest.raises(ValueError, match="does not match the given model's"):
        gaitopt.load_gait(path, model)


# ------------------------------------------------------- files that reach out
def _external_link(target: str) -> Callable[[h5py.File], None]:
    def f(fh: h5py.File) -> None:
        del fh["trajectory/u"]
        fh["trajectory/u"] = h5py.ExternalLink(target, "/trajectory/u")

    return f


def _soft_link(fh: h5py.File) -> None:
    del fh["trajectory/u"]
    fh["trajectory/u"] = h5py.SoftLink("/trajectory/q")


def _virtual(fh: h5py.File) -> None:
    shape = fh["trajectory/u"].shape
    layout = h5py.VirtualLayout(shape=shape, dtype=float)
    layout[...] = h5py.VirtualSource("/nonexistent/other.h5", "/trajectory/u", shape=shape)
    del fh["trajectory/u"]
    fh["trajectory"].create_virtual_dataset("u", layout, fillvalue=0.0)


def _external_storage(fh: h5py.File) -> None:
    shape = fh["trajectory/u"].shape
    del fh["trajectory/u"]
    fh["trajectory"].create_dataset(
        "u", shape=shape, dtype=float, external=[("/nonexistent/raw.bin", 0, h5py.h5f.UNLIMITED)]
    )


REACH_OUT = [
    ("external-missing", _external_link("/nonexistent/gait.h5"), "is an external link"),
    ("soft", _soft_link, "is a soft link"),
    ("virtual", _virtual, "is a virtual dataset"),
    ("external-storage", _external_storage, "is a dataset stored in external files"),
]


@pytest.mark.parametrize(("case", "mutate", "expect"), REACH_OUT, ids=[c[0] for c in REACH_OUT])
def test_file_that_reaches_outside_itself_is_refused(
    gait_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case, mutate, expect
) -> None:
    path = _mutant(gait_file, tmp_path, mutate)
    message = f"{path}: /trajectory/u {expect}, which reaches outside the file; refused"
    with pytest.raises(ValueError, match=f"^{message}"):
        gaitopt.load_gait(path)
    assert main(["show", str(path)]) == 2
    assert message in _one_error_line(capsys)


def test_external_link_target_is_never_opened(gait_file: Path, tmp_path: Path) -> None:
    # The target is a FIFO: opening it would block, so a passing test shows it was not.
    fifo = tmp_path / "target.h5"
    os.mkfifo(fifo)
    other = tmp_path / "other.h5"
    shutil.copyfile(gait_file, other)
    path = _mutant(gait_file, tmp_path, _external_link(str(fifo)))
    with pytest.raises(ValueError, match="/trajectory/u is an external link"):
        gaitopt.load_gait(path)
    path = _mutant(gait_file, tmp_path, _external_link(str(other)))  # a valid gait file
    with pytest.raises(ValueError, match="/trajectory/u is an external link"):
        gaitopt.load_gait(path)
    # A FIFO given as the gait file itself is refused without reading it.
    with pytest.raises(ValueError, match=f"^{fifo}: is not a regular file"):
        gaitopt.load_gait(fifo)


def test_simulation_and_library_files_that_reach_out_are_refused(tmp_path: Path) -> None:
    sim = tmp_path / "sim.h5"
    shutil.copyfile(DATA / "sim_computed_torque.h5", sim)
    assert load_sim(sim).status == "completed"
    with h5py.File(sim, "a") as fh:
        fh["signals/leak"] = h5py.ExternalLink("/nonexistent/x.h5", "/t")
    with pytest.raises(ValueError, match=f"^{sim}: /signals/leak is an external link"):
        load_sim(sim)
    lib = tmp_path / "lib.h5"
    shutil.copyfile(DATA / "library.h5", lib)
    with h5py.File(lib, "a") as fh:
        fh["leak"] = h5py.ExternalLink("/nonexistent/x.h5", "/")
    with pytest.raises(ValueError, match=f"^{lib}: /leak is an external link"):
        GaitLibrary(lib)
    # A library folder's shard: the gait read is checked (its group and what it
    # holds, reached by hard links), so a link in it, or a group that is a link, is
    # refused; the shard's other gaits still read.
    folder = migrate(DATA / "library.h5", tmp_path / "lib")
    (shard,) = (folder / "shards").iterdir()
    first, second = sorted(GaitLibrary(folder).entries)[:2]
    with h5py.File(shard, "a") as fh:
        fh[f"gaits/{first}/trajectory/leak"] = h5py.ExternalLink("/nonexistent/x.h5", "/")
    lib2 = GaitLibrary(folder)
    leak = f"/gaits/{first}/trajectory/leak"
    with pytest.raises(ValueError, match=f"^{re.escape(str(shard))}: {re.escape(leak)} is an ext"):
        lib2.gait(first)
    assert lib2.gait(second).success
    with h5py.File(shard, "a") as fh:
        fh.move(f"gaits/{second}", "moved")
        fh[f"gaits/{second}"] = h5py.SoftLink("/moved")
    with pytest.raises(ValueError, match="reached through a link that is not a hard link"):
        GaitLibrary(folder).gait(second)
    for mutate, expect in (
        (_set_attr("status", "pwned"), "status: must be one of completed"),
        (_set_attr("info_json", "null"), "info_json: must hold a JSON object"),
        (_set_data("energy", lambda a: a[:-1]), r"/energy has shape"),
    ):
        bad = _mutant(DATA / "sim_computed_torque.h5", tmp_path, mutate)
        with pytest.raises(ValueError, match=f"^{bad}: {expect}"):
            load_sim(bad)


def test_bad_tuning_fields_are_refused(tmp_path: Path) -> None:
    from gaitopt.apps.evaluation import SHIPPED

    good = json.loads(SHIPPED.read_text())
    for edit, expect in (
        (lambda d: d["results"]["pd"].update(status="pwned"), "results.pd.status: must be"),
        (lambda d: d["results"]["pd"].update(evaluations=True), "results.pd.evaluations: must"),
        (lambda d: d["results"]["pd"].update(message=None), "results.pd.message: must be"),
    ):
        d = json.loads(json.dumps(good))
        edit(d)
        path = tmp_path / "tuning.json"
        path.write_text(json.dumps(d))
        with pytest.raises(ValueError, match=f"^{path}: {expect}"):
            load_tuning(path)


# ------------------------------------------------------------------- outputs
def test_existing_output_is_refused_before_the_work(
    gait_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "existing.h5"
    shutil.copyfile(gait_file, out)
    before = out.read_bytes()
    assert main([*OPTIMIZE, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # refused before the solve
    assert captured.err.strip() == (
        f"gaitopt: error: --out: {out} exists; give --overwrite to replace it (a failed "
        "result is then written beside it, and the file kept)"
    )
    assert main(["simulate", "--gait", str(gait_file), "--out", str(out)]) == 2
    assert "give --overwrite" in _one_error_line(capsys)
    (tmp_path / "compass_gait.c").write_text("int x;\n")
    assert main(["codegen", "--problem", "compass_gait", "--out", str(tmp_path)]) == 2
    assert "already holds compass_gait.c; give --overwrite" in _one_error_line(capsys)
    (tmp_path / "paper.csv").write_text("x\n")
    assert main(["experiment", "paper", "--gait", str(gait_file), "--out", str(tmp_path)]) == 2
    assert "already holds paper.csv; give --overwrite" in _one_error_line(capsys)
    (tmp_path / "gait.h5").write_text("x\n")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert "already holds gait.h5; give --overwrite" in _one_error_line(capsys)
    assert out.read_bytes() == before
    assert main([*OPTIMIZE, "--out", ""]) == 2
    assert _one_error_line(capsys) == "gaitopt: error: --out: must name a file, got an empty path"


def test_failed_result_never_replaces_a_file(
    gait_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "existing.h5"
    shutil.copyfile(gait_file, out)
    before = out.read_bytes()
    assert main([*OPTIMIZE, "--max-iter", "1", "--overwrite", "--out", str(out)]) == 1
    failed = tmp_path / "existing.failed.h5"
    text = capsys.readouterr().err  # a warning
    assert f"the result failed: {out} kept, the failed result written to {failed}" in text
    assert out.read_bytes() == before
    assert gaitopt.load_gait(failed).status == "max_iterations"
    # A new path receives the failed result itself.
    new = tmp_path / "new.h5"
    assert main([*OPTIMIZE, "--max-iter", "1", "--out", str(new)]) == 1
    assert gaitopt.load_gait(new).status == "max_iterations"
    # A successful result replaces a file with --overwrite.
    assert main([*OPTIMIZE, "--overwrite", "--out", str(new)]) == 0
    assert gaitopt.load_gait(new).status == "optimal"


@pytest.mark.parametrize("kind", ["folder", "under-file", "proc", "read-only"])
def test_unwritable_output_is_refused_before_the_work(
    gait_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    folder = tmp_path / "folder"
    folder.mkdir()
    if kind == "read-only":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders")
        folder.chmod(0o555)
    file_out, dir_out, reason = {
        "folder": (folder, plain, "is not a folder"),
        "under-file": (plain / "x.h5", plain / "sub", f"{plain} is not a folder"),
        "proc": (Path("/proc/x.h5"), Path("/proc/gaitopt-out"), "cannot create a file in /proc"),
        "read-only": (folder / "x.h5", folder / "sub", f"cannot create a file in {folder}"),
    }[kind]
    if kind == "folder":
        reason_file = "it is a folder"
        reason_dir = "it exists and is not a folder"
    else:
        reason_file = reason_dir = reason
    commands = [
        ([*OPTIMIZE, "--out", str(file_out)], file_out, reason_file),
        (["simulate", "--gait", str(gait_file), "--out", str(file_out)], file_out, reason_file),
        (["experiment", "tune", "--out", str(file_out.with_suffix(".json"))], None, reason_file),
        (["codegen", "--problem", "compass_gait", "--out", str(dir_out)], dir_out, reason_dir),
        (["experiment", "paper", "--out", str(dir_out)], dir_out, reason_dir),
        (["experiment", "robustness", "--out", str(dir_out)], dir_out, reason_dir),
        (["demo", "--out", str(dir_out)], dir_out, reason_dir),
    ]
    for argv, target, why in commands:
        if kind == "folder" and argv[1] == "tune":
            continue  # x.json is not the folder
        assert main(argv) == 2, argv
        captured = capsys.readouterr()
        assert captured.out == "", argv  # nothing done
        line = captured.err.strip()
        assert "\n" not in line and "Traceback" not in line
        shown = target if target is not None else file_out.with_suffix(".json")
        assert line.startswith(f"gaitopt: error: --out: cannot write {shown}: "), line
        assert why in line, line


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_written_files_respect_the_umask(gait_file: Path, tmp_path: Path, umask: int) -> None:
    gait = gaitopt.load_gait(gait_file)
    sim = load_sim(DATA / "sim_computed_torque.h5")
    old = os.umask(umask)
    try:
        paths = [
            gait.save(tmp_path / "gait.h5"),
            sim.save(tmp_path / "sim.h5"),
            load_tuning(gaitopt.apps.evaluation.SHIPPED).save(tmp_path / "tuning.json"),
            atomic.write_text(tmp_path / "table.csv", "a,b\n"),
            atomic.write_with(tmp_path / "fig.png", lambda p: p.write_bytes(b"\x89PNG")),
        ]
        with atomic_h5(tmp_path / "lib.h5") as fh:
            fh.attrs["format"] = "x"
        paths.append(tmp_path / "lib.h5")
    finally:
        os.umask(old)
    for p in paths:
        assert p.stat().st_mode & 0o777 == 0o666 & ~umask, p


def test_api_writers_never_replace_a_folder_or_a_device(gait_file: Path, tmp_path: Path) -> None:
    gait = gaitopt.load_gait(gait_file)
    with pytest.raises(IsADirectoryError, match=f"^{tmp_path}: is a folder"):
        gait.save(tmp_path)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match=f"^{fifo}: exists and is not a regular file"):
        atomic.write_text(fifo, "x")
    assert fifo.is_fifo()


def test_unexpected_exception_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def boom(args) -> int:
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(cli, "cmd_problems", boom)
    monkeypatch.delenv("GAITOPT_DEBUG", raising=False)
    assert main(["problems"]) == 1
    err = capsys.readouterr().err
    assert err == (
        "gaitopt: internal error: RuntimeError: boom second line "
        "(set GAITOPT_DEBUG=1 for the traceback)\n"
    )
    monkeypatch.setenv("GAITOPT_DEBUG", "1")
    assert main(["problems"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_link_walk_runs_once_per_file_version(
    gait_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from gaitopt._util import h5io

    walks: list[str] = []
    walk = h5io.check_contained
    monkeypatch.setattr(
        h5io, "check_contained", lambda fh, p, *a: (walks.append(str(p)), walk(fh, p, *a))
    )
    monkeypatch.setattr(h5io, "_SETTLED", -1.0)  # every file counts as settled
    path = tmp_path / "g.h5"
    shutil.copyfile(gait_file, path)
    gaitopt.load_gait(path)
    gaitopt.load_gait(path)
    assert walks == [str(path)]
    # Edited in place, with its modification time put back: walked again, and refused.
    st = path.stat()
    with h5py.File(path, "a") as fh:
        fh["leak"] = h5py.ExternalLink("/nonexistent/x.h5", "/")
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    with pytest.raises(ValueError, match="/leak is an external link"):
        gaitopt.load_gait(path)
    assert walks == [str(path)] * 2
