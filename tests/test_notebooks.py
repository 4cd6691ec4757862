"""The notebooks run from top to bottom at small sizes (none of them rots)."""

from __future__ import annotations

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_the_four_notebooks_exist() -> None:
    assert [p.stem for p in NOTEBOOKS] == [
        "01_optimise_a_gait",
        "02_compare_gaits",
        "03_tracking_under_disturbance",
        "04_speed_transitions",
    ]


def _outputs(book: nbformat.NotebookNode) -> str:
    text = []
    for cell in book.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                text.append(out.get("text", ""))
            elif "data" in out:
                text.append(out["data"].get("text/plain", ""))
    return "\n".join(text)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GAITOPT_SMALL", "1")
    book = nbformat.read(path, as_version=4)
    client = NotebookClient(
        book, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute(env=dict(os.environ))
    text = _outputs(book)
    images = sum(
        1 for c in book.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})
    )
    assert images >= 2, f"{path.name}: the figures were not displayed"
    if path.stem.startswith("01"):
        assert "optimal" in text and "stable: True" in text
    elif path.stem.startswith("02"):
        assert "solved now" in text and "interpolated" in text
    elif path.stem.startswith("04"):
        assert "steps to within 5%" in text and "run: max_steps" in text
        assert "reference updates: 23" in text  # every impact but the last, one loop
    else:
        assert "adaptive-smc+rnn" in text and "walked 6" in text
