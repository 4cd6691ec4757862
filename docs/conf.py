"""Sphinx configuration of the gaitopt documentation.

Build (offline; every warning is an error):

    sphinx-build -W --keep-going -b html docs docs/_build/html

Nothing is fetched from the network at build time: no intersphinx, and the
equations are typeset by MathJax in the reader's browser.
"""

from __future__ import annotations

import importlib
import inspect
import shutil
from pathlib import Path

import gaitopt

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent

# -- Project -----------------------------------------------------------------
project = "gaitopt"
author = "the gaitopt developers"
copyright = "2026, the gaitopt developers"
release = gaitopt.__version__
version = ".".join(release.split(".")[:2])

# -- Extensions --------------------------------------------------------------
extensions = [
    "myst_nb",  # Markdown pages (MyST) and notebooks; includes myst_parser
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "**.ipynb_checkpoints", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

# -- MyST / notebooks --------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# The notebooks are stored without outputs (tests/test_notebooks.py runs them);
# the docs build executes them at full size (each within about 2 min on two
# cores), so the rendered pages show the outputs of the code as it is. A
# notebook that fails fails the build. They write into temporary folders (or
# GAITOPT_OUTPUT), never into docs/notebooks/.
nb_execution_mode = "force"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True

# -- Autodoc / autosummary / napoleon ----------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented_params"
autodoc_preserve_defaults = True
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
# Attributes sections as field lists, so they never duplicate autodoc entries.
napoleon_use_ivar = True
napoleon_preprocess_types = False
add_module_names = False
# The words of a shape in a numpy type field (``array, shape (n, nq)``) are looked up
# as Python names; where several classes have an attribute of that name (``n``,
# ``nq``) Sphinx warns that the target is ambiguous. Those words are not references:
# the ambiguity warnings alone are silenced (a missing reference still warns).
suppress_warnings = ["ref.python"]

# -- HTML --------------------------------------------------------------------
html_theme = "furo"
html_title = f"gaitopt {release}"
html_static_path = ["_static"]
html_css_files = ["gaitopt.css"]


# -- The notebooks -----------------------------------------------------------
# The notebooks live in ../notebooks (the tests execute them there); each
# build copies them (and the figures they use) into docs/notebooks/, which is
# git-ignored, so that they are pages of this site.
def _copy_notebooks() -> None:
    src, dst = ROOT / "notebooks", DOCS / "notebooks"
    dst.mkdir(exist_ok=True)
    for stale in dst.glob("*.ipynb"):  # removed or renamed since the last build
        if not (src / stale.name).exists():
            stale.unlink()
    for nb in sorted(src.glob("*.ipynb")):
        target = dst / nb.name
        if not target.exists() or target.read_bytes() != nb.read_bytes():
            shutil.copyfile(nb, target)
    if (src / "figures").is_dir():
        shutil.copytree(src / "figures", dst / "figures", dirs_exist_ok=True)


_copy_notebooks()

# autosummary writes the API pages into api/generated/ (git-ignored); start each
# build from an empty folder, so that a removed or renamed module leaves no page.
shutil.rmtree(DOCS / "api" / "generated", ignore_errors=True)


# -- Modules shadowed by a package attribute -----------------------------------
# A package may export a function under its submodule's name (gaitopt.library
# exports the function ``generate`` of the module gaitopt.library.generate).
# autosummary then documents the function in place of the module; after it has
# generated its pages, rewrite such pages as module pages.
def _module_page(name: str) -> str:
    mod = importlib.import_module(name)
    members = [
        (key, obj)
        for key, obj in vars(mod).items()
        if not key.startswith("_") and getattr(obj, "__module__", None) == name
    ]
    classes = [key for key, obj in members if inspect.isclass(obj)]
    functions = [key for key, obj in members if inspect.isfunction(obj)]
    lines = [name, "=" * len(name), "", f".. automodule:: {name}", "   :no-members:", ""]
    if classes or functions:
        lines += [".. rubric:: Summary", "", ".. autosummary::", "   :nosignatures:", ""]
        lines += [f"   {key}" for key in classes + functions] + [""]
    lines += [f".. autoclass:: {key}\n" for key in classes]
    lines += [f".. autofunction:: {key}\n" for key in functions]
    return "\n".join(lines)


def _fix_shadowed_modules(app) -> None:
    for page in sorted((DOCS / "api" / "generated").glob("*.rst")):
        name = page.stem
        parent, _, last = name.rpartition(".")
        if not parent:
            continue
        try:
            mod = importlib.import_module(name)
            pkg = importlib.import_module(parent)
        except ImportError:
            continue
        if getattr(pkg, last, mod) is not mod:
            page.write_text(_module_page(name))


# -- The top-level API table --------------------------------------------------
# api/index.md includes a table of gaitopt.__all__ with links to where each name
# is defined; it is written at each build, so it follows the code.
def _toplevel_table(app) -> None:
    rows = []
    for key in gaitopt.__all__:
        obj = getattr(gaitopt, key)
        module = getattr(obj, "__module__", None)
        if key.startswith("_") or not module or not module.startswith("gaitopt."):
            continue
        role = "class" if inspect.isclass(obj) else "func"
        doc = (inspect.getdoc(obj) or "").split("\n\n")[0].replace("\n", " ")
        doc = doc.replace(" (see the module docstring)", "")
        rows.append(
            f"   * - :py:{role}:`gaitopt.{key} <{module}.{obj.__qualname__}>`\n"
            f"     - :py:mod:`{module}`\n"
            f"     - {doc}"
        )
    head = ".. list-table::\n   :header-rows: 1\n   :widths: 25 25 50\n\n"
    head += "   * - name\n     - defined in\n     - what it is\n"
    out = DOCS / "api" / "generated"
    out.mkdir(parents=True, exist_ok=True)
    (out / "toplevel.rst.inc").write_text(head + "\n".join(rows) + "\n")


def setup(app) -> None:
    app.connect("builder-inited", _toplevel_table, priority=400)
    # After autosummary's own builder-inited handler (priority 500).
    app.connect("builder-inited", _fix_shadowed_modules, priority=900)
