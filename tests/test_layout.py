"""The package's layout: import layering, the installed names, the wheel, the entry points.

Layer order (an import may only point to the same or an earlier layer, function-level
imports included): ``_util < model < optim < controllers < sim < library < viz <
problems < apps`` (``gaitopt.hybrid``, the gait's hybrid description, is at the model's
layer); the top-level namespace (``gaitopt/__init__.py``, ``__main__.py``) comes after
all of them. ``controllers/`` and ``problems/`` are installed as
``gaitopt.controllers`` and ``gaitopt.problems``; nothing may import them by their
old top-level names.
"""

from __future__ import annotations

import ast
import functools
import importlib.metadata
import inspect
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

import gaitopt

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("_util", "model", "optim", "controllers", "sim", "library", "viz", "problems", "apps")
TOP = len(LAYERS)  # gaitopt/__init__.py and gaitopt/__main__.py
#: Top-level modules that read or write every kind of result (gait, simulation, library,
#: tuning): at the layer of the apps, which use them.
READERS = ("files", "export")
#: Upward imports made on purpose, each inside one method: (module, target) -> why.
UPWARD = {
    ("gaitopt.optim.gait", "gaitopt.export"): "Gait.to_dataframe delegates to gaitopt.export",
    ("gaitopt.sim.simulation", "gaitopt.export"): (
        "SimResult.to_dataframe delegates to gaitopt.export"
    ),
}
#: Where each installed package's sources are (see [tool.setuptools.package-dir]).
SOURCES = {"gaitopt": ROOT / "gaitopt", "gaitopt.controllers": ROOT / "controllers"}
SOURCES["gaitopt.problems"] = ROOT / "problems"


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, e.g. gaitopt.library.generate
    target: str  # what it imports, resolved to a module, e.g. gaitopt.sim.poincare
    line: int
    text: str  # the statement as written


def source_modules() -> dict[str, Path]:
    """Every module of the installed package by its dotted name."""
    out: dict[str, Path] = {}
    for package, folder in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("").parts
            if package == "gaitopt" and rel[0] in ("controllers", "problems"):
                continue  # pragma: no cover - they live in their own folders
            parts = [*package.split("."), *rel]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def layer(module: str) -> int | None:
    """The layer index of a gaitopt module (None for other packages)."""
    parts = module.split(".")
    if parts[0] != "gaitopt":
        return None
    if len(parts) == 1 or parts[1] in ("__main__",):
        return TOP
    if parts[1] == "_version":
        return 0  # a leaf: the version string
    if parts[1] == "hybrid":
        return LAYERS.index("model")  # the hybrid description: data beside the robot's
    if parts[1] in READERS:
        return LAYERS.index("apps")
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else TOP


def imports_of(module: str, source: str, is_package: bool, known: set[str]) -> list[Import]:
    """Every import statement of ``source`` (at any depth), resolved to module names.

    ``from package import name`` resolves to ``package.name`` when that is a
    module, else to ``package`` (``from gaitopt import __version__`` is the
    version module).
    """
    package = module if is_package else module.rpartition(".")[0]
    out = []
    lines = source.splitlines()
    for node in ast.walk(ast.parse(source)):
        text = lines[node.lineno - 1].strip() if isinstance(node, ast.stmt) else ""
        if isinstance(node, ast.Import):
            out += [Import(module, a.name, node.lineno, text) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                base_name = ".".join(base + ([node.module] if node.module else []))
            else:
                base_name = node.module or ""
            for a in node.names:
                full = f"{base_name}.{a.name}"
                if full in known:
                    target = full
                elif base_name == "gaitopt" and a.name == "__version__":
                    target = "gaitopt._version"
                else:
                    target = base_name
                out.append(Import(module, target, node.lineno, text))
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and not node.args[0].value.startswith(".")
        ):
            out.append(Import(module, node.args[0].value, node.lineno, "import_module(...)"))
    return out


@functools.lru_cache(maxsize=1)
def all_imports() -> list[Import]:
    modules = source_modules()
    known = set(modules)
    out = []
    for name, path in modules.items():
        out += imports_of(name, path.read_text(encoding="utf-8"), path.name == "__init__.py", known)
    return out


def violations(imports: list[Import]) -> list[str]:
    bad = []
    for imp in imports:
        src, dst = layer(imp.module), layer(imp.target)
        if imp.target.split(".")[0] in ("controllers", "problems"):
            bad.append(f"{imp.module}:{imp.line}: old top-level name: {imp.text}")
        elif (imp.module, imp.target) in UPWARD:
            continue
        elif src is not None and dst is not None and dst > src:
            bad.append(
                f"{imp.module}:{imp.line}: layer {LAYERS[src] if src < TOP else 'top'} imports "
                f"{imp.target} (layer {LAYERS[dst] if dst < TOP else 'top'}): {imp.text}"
            )
    return bad


# ------------------------------------------------------------------ layering
def test_every_module_is_found() -> None:
    modules = source_modules()
    for name in (
        "gaitopt",
        "gaitopt._util.validate",
        "gaitopt.model.biped",
        "gaitopt.controllers",
        "gaitopt.controllers.rnn",
        "gaitopt.problems.scenarios",
        "gaitopt.apps.cli",
    ):
        assert name in modules
    assert all(layer(m) is not None for m in modules)


def test_imports_point_to_the_same_or_an_earlier_layer() -> None:
    imports = all_imports()
    assert len(imports) > 200  # function-level imports included
    assert violations(imports) == []
    found = {(imp.module, imp.target) for imp in imports}
    assert set(UPWARD) <= found  # no stale exemption


def test_no_core_module_imports_problems() -> None:
    core = [
        imp
        for imp in all_imports()
        if layer(imp.module) is not None
        and layer(imp.module) < LAYERS.index("problems")
        and imp.target.startswith(("gaitopt.problems", "problems"))
    ]
    assert core == []


def _user_code() -> list[tuple[str, str]]:
    """(where, code) of everything users and tests run beside the package: the tests,
    benchmarks and examples (and the code in their strings, which runs in subprocesses),
    the notebooks' cells, and the Python blocks of the README and the docs."""
    out: list[tuple[str, str]] = []
    for folder in ("tests", "benchmarks", "examples"):
        for path in sorted((ROOT / folder).glob("*.py")):
            source = path.read_text(encoding="utf-8")
            out.append((path.name, source))
            if path.name == "test_layout.py":
                continue  # its strings plant violations on purpose (the checker's test)
            for node in ast.walk(ast.parse(source)):
                if isinstance(node, ast.Constant) and isinstance(node.value, str):
                    try:
                        ast.parse(textwrap.dedent(node.value))
                    except SyntaxError:
                        continue
                    out.append(
                        (f"{path.name}:{node.lineno} (a string)", textwrap.dedent(node.value))
                    )
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        for k, cell in enumerate(cells):
            if cell["cell_type"] == "code":
                out.append((f"{path.name} cell {k}", "".join(cell["source"])))
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        if "_build" in path.parts:
            continue
        text = path.read_text(encoding="utf-8")
        for k, block in enumerate(re.findall(r"```python\n(.*?)```", text, re.S)):
            out.append((f"{path.relative_to(ROOT)} block {k}", block))
    return out


def test_no_module_imports_the_old_top_level_names() -> None:
    old = [i for i in all_imports() if i.target.split(".")[0] in ("controllers", "problems")]
    assert old == []
    # Nor does any code beside the package.
    for where, code in _user_code():
        try:
            found = imports_of("user", code, False, set())
        except SyntaxError:
            continue  # a fragment (for example a notebook's magic)
        for imp in found:
            assert imp.target.split(".")[0] not in ("controllers", "problems"), (
                f"{where}:{imp.line}: {imp.text}"
            )


def test_the_checker_sees_violations() -> None:
    """The checker itself: function-level, relative, aliased and old-name imports."""
    known = set(source_modules())
    src = (
        "import numpy\n"
        "from ..optim import spec\n"
        "def f():\n"
        "    from ..sim.poincare import find_limit_cycle\n"
        "    from .. import problems as presets\n"
        "    import controllers\n"
        "    from gaitopt import __version__\n"
    )
    imps = imports_of("gaitopt.model.x", src, False, known)
    assert [i.target for i in imps] == [
        "numpy",
        "gaitopt.optim.spec",
        "gaitopt.sim.poincare",
        "gaitopt.problems",
        "controllers",
        "gaitopt._version",
    ]
    bad = violations(imps)
    assert len(bad) == 4 and "old top-level name" in bad[3]
    assert (
        violations(imports_of("gaitopt.apps.x", src.replace("controllers", "os"), False, known))
        == []
    )


# ------------------------------------------------------------ public names
def test_public_names_are_sorted_and_resolve() -> None:
    names = gaitopt.__all__
    assert len(set(names)) == len(names)
    for name in names:
        assert getattr(gaitopt, name) is not None

    # ruff's isort-style order (RUF022): CONSTANTS, then Classes, then the rest.
    def group(n: str) -> int:
        return 0 if n.isupper() and len(n) > 1 else 1 if n[0].isupper() else 2

    assert names == sorted(names, key=lambda n: (group(n), n))
    assert gaitopt.problems is importlib.import_module("gaitopt.problems")
    assert gaitopt.controllers.ComputedTorque.__module__ == "gaitopt.controllers.computed_torque"
    assert gaitopt.plots is importlib.import_module("gaitopt.viz.plots")


def test_import_gaitopt_loads_nothing_heavy() -> None:
    """The namespace is lazy: ``import gaitopt`` loads no numerics (nor pandas, nor the
    export module), and the optimiser alone loads neither SciPy's integrators nor
    matplotlib."""
    heavy = ("casadi", "scipy", "matplotlib", "h5py", "pandas", "gaitopt.export")
    code = (
        f"import sys, gaitopt; print([m for m in {heavy!r} if m in sys.modules]); "
        "gaitopt.optimize_gait; print([m for m in ('scipy.integrate', 'matplotlib') "
        "if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "[]"], out.stdout


@pytest.mark.parametrize("package", ["gaitopt", "gaitopt.sim"])
def test_lazy_exports_match_the_static_imports(package: str) -> None:
    """``_EXPORTS`` (what ``package.<name>`` loads), the ``TYPE_CHECKING`` imports (what
    IDEs and mypy see) and ``__all__`` name the same things, and the same objects."""
    pkg = importlib.import_module(package)
    tree = ast.parse(Path(pkg.__file__).read_text())
    static: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for stmt in node.body:
                assert isinstance(stmt, ast.ImportFrom) and stmt.level == 1, ast.unparse(stmt)
                base = package + ("." + stmt.module if stmt.module else "")
                for alias in stmt.names:
                    static[alias.asname or alias.name] = f"{base}:{alias.name}"
    exports = pkg._EXPORTS
    assert set(static) == set(exports) == set(pkg.__all__) - {"__version__"}
    for name, (module, attribute) in exports.items():
        target = importlib.import_module(module)
        expected = target if attribute is None else getattr(target, attribute)
        base, _, leaf = static[name].partition(":")
        parent = importlib.import_module(base)
        found = getattr(parent, leaf, None) or importlib.import_module(f"{base}.{leaf}")
        assert getattr(pkg, name) is expected is found, name


def test_one_module_of_a_package_does_not_load_the_package() -> None:
    """The presets' scenarios need the disturbances, not the simulator (nor SciPy)."""
    code = "import sys; from gaitopt import problems; print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_model_functions_are_declared_attributes(models) -> None:
    """BipedModel's functions are properties with docstrings (dir(), IDEs, autodoc), the
    same objects as ``model.functions[name]``, and exactly the functions it builds."""
    from gaitopt.model.biped import BipedModel

    model = models["compass_gait"]
    declared = {
        n for n, v in vars(BipedModel).items() if isinstance(v, property) and n in model.functions
    }
    assert declared == set(model.functions) == set(BipedModel._FUNCTION_NAMES)
    for name in model.functions:
        prop = inspect.getattr_static(BipedModel, name)
        assert prop.__doc__ and name in prop.__doc__
        assert getattr(model, name) is model.functions[name]
        assert name in dir(model)
    assert "robot" in BipedModel.__annotations__ and "p_nominal" in BipedModel.__annotations__
    with pytest.raises(AttributeError):
        model.not_a_function  # noqa: B018
    with pytest.raises(AttributeError, match="immutable"):
        model.M = None


# ------------------------------------------------------------------- wheel
def _setuptools_version() -> tuple[int, ...]:
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return (0,)
    return tuple(int(p) for p in version.split(".")[:2] if p.isdigit())


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    if _setuptools_version() < (77,):
        pytest.skip("building the wheel without build isolation needs setuptools >= 77")
    if importlib.util.find_spec("wheel") is None and _setuptools_version() < (70, 1):
        pytest.skip("building the wheel with setuptools < 70.1 needs the wheel package")
    # Build from a clean copy of the sources (no build/ or egg-info in the worktree).
    src = tmp_path_factory.mktemp("src")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for folder in ("gaitopt", "controllers", "problems"):
        shutil.copytree(ROOT / folder, src / folder, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation"]
    proc = subprocess.run([*cmd, "-q", "-w", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("gaitopt-*.whl")
    return path


def test_wheel_holds_only_the_gaitopt_package(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
    dist_info = f"gaitopt-{gaitopt.__version__}.dist-info/"
    stray = [n for n in names if not n.startswith(("gaitopt/", dist_info))]
    assert stray == []
    for required in ("gaitopt/controllers/__init__.py", "gaitopt/problems/__init__.py"):
        assert required in names
    assert "gaitopt/py.typed" in names
    # The package data: the robot file schema (robot_schema() reads it) and the tuning.
    assert "gaitopt/model/robot.schema.json" in names
    assert "gaitopt/apps/data/five_link_tuning.json" in names
    assert "gaitopt/viz/data/viewer.html" in names  # the library viewer's page
    # Every source module is in it, under its installed name.
    for module, path in source_modules().items():
        rel = module.replace(".", "/") + ("/__init__.py" if path.name == "__init__.py" else ".py")
        assert rel in names, rel


def test_wheel_entry_point_is_the_cli(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as zf:
        text = zf.read(f"gaitopt-{gaitopt.__version__}.dist-info/entry_points.txt").decode()
    assert "[console_scripts]" in text
    assert "gaitopt = gaitopt.apps.cli:main" in text


# ------------------------------------------------------------- entry points
def test_installed_console_script_is_the_cli() -> None:
    (ep,) = [
        e for e in importlib.metadata.entry_points(group="console_scripts") if e.name == "gaitopt"
    ]
    assert ep.value == "gaitopt.apps.cli:main"
    from gaitopt.apps import cli

    assert ep.load() is cli.main


def test_python_m_gaitopt_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "gaitopt", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == f"gaitopt {gaitopt.__version__}"


# ---------------------------------------------------------------- progress
def test_progress_is_one_convention() -> None:
    """Every public ``progress`` parameter is a ``Progress`` (``bool | Callable[[str],
    None]``), documented the same way, and the convention's sink behaves as documented."""
    from gaitopt._util.progress import line_sink
    from gaitopt.apps import demo, experiments
    from gaitopt.library import generate

    for f in (generate, demo.run, demo.model_table, experiments.paper):
        param = inspect.signature(f).parameters["progress"]
        assert param.annotation == "Progress", f.__qualname__
        assert "progress : bool or callable" in (f.__doc__ or ""), f.__qualname__
    assert line_sink(False) is None and line_sink(None) is None
    lines: list[str] = []
    assert line_sink(lines.append) == lines.append
    assert callable(line_sink(True))
    with pytest.raises(ValueError, match="progress: must be True, False or a callable"):
        line_sink("yes")


def test_progress_true_prints_the_lines(capsys) -> None:
    from gaitopt._util.progress import line_sink

    line_sink(True)("a line")
    assert capsys.readouterr() == ("", "a line\n")  # progress on stderr, never stdout


def test_solving_and_simulating_load_no_h5py_nor_matplotlib(tmp_path) -> None:
    """h5py and matplotlib load when a file is written or a plot drawn, not to solve a
    gait or simulate it; saving the gait then loads h5py (the check can fail)."""
    code = (
        "import sys, gaitopt\n"
        "from gaitopt import problems\n"
        "robot, spec = problems.default_problem('compass_gait')\n"
        "model = gaitopt.build_model(robot)\n"
        "gait = gaitopt.optimize_gait(model, spec)\n"
        "sim = gaitopt.simulate(model, reference=gait, t_final=0.5)\n"
        "print(gait.success, sim.status != '', "
        "[m for m in ('h5py', 'matplotlib') if m in sys.modules])\n"
        f"gait.save({str(tmp_path / 'g.h5')!r})\n"
        "print([m for m in ('h5py', 'matplotlib') if m in sys.modules])\n"
    )
    env = {**os.environ, "GAITOPT_NLP_COMPILE": "no"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.splitlines() == ["True True []", "['h5py']"], out.stdout + out.stderr
