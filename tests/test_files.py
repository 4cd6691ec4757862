"""gaitopt.files: a saved file's kind from its own format field, never its name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gaitopt import files

DATA = Path(__file__).parent / "data"


def test_a_version_1_library_file_is_a_library(tmp_path: Path) -> None:
    renamed = tmp_path / "not_a_library_by_name.json"
    renamed.write_bytes((DATA / "library_v1.h5").read_bytes())
    assert files.kind(renamed) == "library"
    what, lib = files.load(renamed)
    assert what == "library" and len(lib.summary(as_pandas=False)) == 6


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"", "neither HDF5 nor JSON"),
        (b"\x89HDF\r\n\x1a\n" + b"\0" * 100, "damaged"),
        (json.dumps({"format": "gaitopt.robot"}).encode(), "'gaitopt.robot'"),
        (b"[1, 2", "neither HDF5 nor JSON"),
        (b"[" * 100000, "neither HDF5 nor JSON"),
    ],
)
def test_files_that_are_not_gaitopt_files_are_named(
    tmp_path: Path, content: bytes, needle: str
) -> None:
    path = tmp_path / "x.h5"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=r"x\.h5") as info:
        files.kind(path)
    assert needle in str(info.value)


def test_a_folder_without_an_index_and_a_missing_path(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"has no index\.sqlite"):
        files.kind(tmp_path)
    with pytest.raises(FileNotFoundError, match="nope"):
        files.kind(tmp_path / "nope")
