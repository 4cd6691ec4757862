"""Damaged gait files are errors that name the file, never crashes or tracebacks."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import h5py
import pytest

import gaitopt
from gaitopt._util import h5io
from gaitopt._util.h5io import LIBVER

ROOT = Path(__file__).resolve().parent.parent


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fuzz", ROOT / "benchmarks/bench_fuzz.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def test_files_are_written_with_checksummed_metadata(five_link_hzd, tmp_path) -> None:
    _, gait = five_link_hzd
    path = gait.save(tmp_path / "g.h5")
    assert LIBVER == ("v110", "latest")
    # The superblock's version byte (after the 8-byte signature): versions 2 and 3
    # carry checksums (version 0, HDF5's default, does not).
    assert path.read_bytes()[8] in (2, 3)
    with h5py.File(path) as fh:
        # Strings are fixed-length, in the (checksummed) object headers: none is in
        # the global heap, which has no checksums.
        assert fh.attrs["format"].decode() == "gaitopt.gait"
        assert not h5io._has_variable_length(fh)
        # Arrays carry a Fletcher-32 checksum (HDF5 does not checksum raw data).
        assert fh["trajectory/q"].fletcher32 and fh["solver/w"].fletcher32
    data = bytearray(path.read_bytes())
    with h5py.File(path) as fh:
        at = fh["trajectory/q"].id.get_chunk_info(0).byte_offset
    data[at + 17] ^= 0x01  # one bit of one joint angle
    damaged = tmp_path / "bit.h5"
    damaged.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"bit\.h5: damaged"):
        gaitopt.load_gait(damaged)


def test_a_damaged_heap_in_an_old_style_file_is_an_error_not_a_hang(
    five_link_hzd, tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Variable-length strings (older or foreign files) live in the unchecksummed
    global heap: shortening the robot's JSON there by 12 bytes makes HDF5 loop for
    ever when the attributes are read. Such files are read once in a child process
    with a time limit, so the damage is an error."""
    _, gait = five_link_hzd
    with monkeypatch.context() as m:
        m.setattr(h5io, "_fixed", lambda value: value)  # h5py's default: variable-length
        path = gait.save(tmp_path / "old.h5")
    with h5py.File(path) as fh:
        assert h5io._has_variable_length(fh)
        raw = fh.attrs["robot_json"].encode()
    data = bytearray(path.read_bytes())
    at = data.index(raw[:40])
    assert int.from_bytes(data[at - 8 : at], "little") == len(raw)  # the heap object's size
    good = bytes(data)
    data[at - 8 : at] = (len(raw) - 12).to_bytes(8, "little")
    path.write_bytes(bytes(data))
    with monkeypatch.context() as m:
        m.setattr(h5io, "SANDBOX_TIMEOUT", 3.0)
        with pytest.raises(ValueError, match=r"old\.h5: damaged.*did not finish within 3 s"):
            gaitopt.load_gait(path)
    # The undamaged old-style file still reads (through the same child).
    (tmp_path / "good.h5").write_bytes(good)
    assert gaitopt.load_gait(tmp_path / "good.h5").robot == gait.robot


def test_one_byte_mutants_give_errors_not_crashes(five_link_hzd, tmp_path) -> None:
    """200 one-byte mutants of a gait file, each read in a child process: none
    crashes the interpreter or escapes as anything but a ValueError/OSError."""
    _, gait = five_link_hzd
    path = gait.save(tmp_path / "g.h5")
    counts = _bench().fuzz(path, 200, seed=3)
    assert sum(counts.values()) == 200
    assert counts.get("crash", 0) == 0 and counts.get("hang", 0) == 0, counts
    assert not [k for k in counts if k.startswith("uncaught")], counts
    assert counts.get("error", 0) > 0  # the checksums catch damaged metadata


def test_a_truncated_file_names_the_file(five_link_hzd, tmp_path) -> None:
    _, gait = five_link_hzd
    path = gait.save(tmp_path / "g.h5")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"g\.h5"):
        gaitopt.load_gait(path)
    with pytest.raises(OSError, match="no such file"):
        gaitopt.load_gait(tmp_path / "missing.h5")
