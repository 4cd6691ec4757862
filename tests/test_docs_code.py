"""The Python blocks of the documentation run, page by page, as written.

Each page of ``docs/`` with ```python blocks runs them in order in one fresh
interpreter, in a temporary folder, with its ```toml blocks written first to
the file its code loads (:data:`FILES`). Blocks that cannot run here are listed
in :data:`SKIP` with the reason, and each must still be in the docs; size
substitutions are in :data:`SUBSTITUTIONS`, each with its reason.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"

#: (page, text the block starts with) -> why it is not run.
SKIP: dict[tuple[str, str], str] = {
    ("howto/library.md", "from distributed import Client"): (
        "needs a running Dask scheduler at tcp://scheduler:8786 "
        "(tests/test_library.py runs a LocalCluster instead)"
    ),
    ("howto/limit-cycle.md", "zd = gaitopt.restricted_map(model_hzd, gait_hzd)"): (
        "a fragment: model_hzd and gait_hzd stand for the HZD page's model and gait"
    ),
}

#: page -> {docs text: (what runs instead, why)}.
SUBSTITUTIONS: dict[str, dict[str, tuple[str, str]]] = {
    "howto/library.md": {
        '{"speed": [0.6, 0.7, 0.8, 0.9], "slope": [0.0, 0.02]}': (
            '{"speed": [0.7, 0.8], "slope": [0.0, 0.02]}',
            "size: 4 gaits instead of 8; the lookups (0.72, 0.01) and (0.75, 0.01) stay inside",
        ),
    },
}

#: page -> (file name, index of the page's ```toml block written to it).
FILES: dict[str, tuple[str, int]] = {"howto/robot-file.md": ("three_link.toml", 0)}

#: page -> repository files copied into its folder first (the examples it loads).
COPIES: dict[str, tuple[str, ...]] = {
    "howto/urdf.md": ("examples/robots/seven_link.urdf", "examples/robots/five_link.urdf"),
}

#: Pages whose code reads files other pages write: page -> (pages to run first, and
#: the files they write that the page reads under another name: {written: read}).
NEEDS: dict[str, tuple[tuple[str, ...], dict[str, str]]] = {
    # The schemas page reads "a gait file" and "a library": the HZD how-to writes
    # five_link_hzd.h5, the library how-to the library folder lib.
    "schemas.md": (("howto/hzd-gait.md", "howto/library.md"), {"five_link_hzd.h5": "gait.h5"}),
    # The viewer page views the library the library how-to writes (lib).
    "howto/viewer.md": (("howto/library.md",), {}),
}

FENCE = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)


def pages() -> list[str]:
    out = []
    for path in sorted(DOCS.rglob("*.md")):
        if "_build" in path.parts or "notebooks" in path.relative_to(DOCS).parts[:1]:
            continue
        if "```python" in path.read_text(encoding="utf-8"):
            out.append(path.relative_to(DOCS).as_posix())
    return out


def code_of(page: str) -> tuple[str, list[str]]:
    """The page's runnable code (substitutions applied) and its toml blocks."""
    text = (DOCS / page).read_text(encoding="utf-8")
    for old, (new, _) in SUBSTITUTIONS.get(page, {}).items():
        assert old in text, f"{page}: substitution {old!r} no longer matches the docs"
        text = text.replace(old, new)
    python, toml = [], []
    for lang, body in FENCE.findall(text):
        if lang == "toml":
            toml.append(body)
        elif lang == "python" and not any(
            p == page and body.startswith(start) for p, start in SKIP
        ):
            python.append(body)
    return "\n".join(python), toml


def run_page(page: str, folder: Path) -> None:
    code, toml = code_of(page)
    for name in COPIES.get(page, ()):
        shutil.copyfile(ROOT / name, folder / Path(name).name)
    if page in FILES:
        name, k = FILES[page]
        (folder / name).write_text(toml[k], encoding="utf-8")
    script = folder / (page.replace("/", "_") + ".py")
    script.write_text(code, encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, script.name], cwd=folder, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, f"{page}:\n{proc.stderr[-4000:]}"


def test_skips_still_match_the_docs() -> None:
    for (page, start), why in SKIP.items():
        assert why
        blocks = [b for lang, b in FENCE.findall((DOCS / page).read_text()) if lang == "python"]
        assert any(b.startswith(start) for b in blocks), f"{page}: {start!r} is gone"


#: page -> the folder its code ran in during this session (the files it wrote).
_RAN: dict[str, Path] = {}


@pytest.mark.parametrize("page", pages())
def test_page_code_runs(page: str, tmp_path: Path) -> None:
    before, renames = NEEDS.get(page, ((), {}))
    for other in before:
        if other in _RAN:  # its own test ran it already: reuse what it wrote
            for path in _RAN[other].iterdir():
                if path.is_file() and path.suffix != ".py":
                    shutil.copyfile(path, tmp_path / path.name)
                elif path.is_dir() and (path / "index.sqlite").is_file():  # a library
                    shutil.copytree(path, tmp_path / path.name)
        else:
            run_page(other, tmp_path)
    for written, read in renames.items():
        shutil.copyfile(tmp_path / written, tmp_path / read)
    run_page(page, tmp_path)
    _RAN[page] = tmp_path
