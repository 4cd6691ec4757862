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


def test_a_link_in_place_of_the_index_makes_a_library_folder_that_refuses_it(
    tmp_path: Path,
) -> None:
    from gaitopt.library.store import open_store

    (tmp_path / "index.sqlite").symlink_to(tmp_path / "elsewhere.sqlite")  # dangling
    assert files.kind(tmp_path) == "library"  # then opening it names the link
    with pytest.raises(ValueError, match=r"index\.sqlite: is not a regular file \(a link"):
        open_store(tmp_path)


def test_each_kind_is_read_from_the_file(tmp_path: Path) -> None:
    from gaitopt.apps import evaluation

    for name, want in [
        ("five_link_hzd.h5", "gait"),
        ("sim_computed_torque.h5", "simulation"),
        ("library.h5", "library"),
    ]:
        renamed = tmp_path / f"{want}.json"  # the name says nothing
        renamed.write_bytes((DATA / "pre_refactor" / name).read_bytes())
        assert files.kind(renamed) == want
    assert files.kind(evaluation.SHIPPED) == "tuning"


@pytest.mark.parametrize("hdf5", [True, False])
def test_a_foreign_format_field_is_shown_short_and_on_one_line(tmp_path: Path, hdf5) -> None:
    # Before: the field's repr as is (a numpy array over several lines, a 1 MB string).
    import h5py
    import numpy as np

    path = tmp_path / "x.h5"
    if hdf5:
        with h5py.File(path, "w") as fh:
            fh.attrs["format"] = np.arange(1000)
    else:
        path.write_text(json.dumps({"format": "x" * 1_000_000}))
    with pytest.raises(ValueError, match=r"x\.h5") as info:
        files.kind(path)
    text = str(info.value)
    assert "\n" not in text and len(text) < 400, text


def test_read_is_load_for_a_kind_found_already() -> None:
    path = DATA / "library_v1.h5"
    what, lib = files.load(path)
    again = files.read(path, what)
    assert type(again) is type(lib) and len(again) == len(lib) == 5
    with pytest.raises(ValueError, match="what: must be one of gait, simulation, library"):
        files.read(path, "robot")
