"""The library viewer page (gaitopt.viz.viewer, `gaitopt library view`): self-contained,
its embedded data equal to the library's, hostile strings kept inert, bad input refused.

The page in a real browser: tests/test_viewer_browser.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sqlite3
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gaitopt.apps.cli import main
from gaitopt.library import GaitLibrary, migrate
from gaitopt.model.biped import build_model
from gaitopt.viz import viewer
from gaitopt.viz.animation import frames

V1 = Path(__file__).resolve().parent / "data" / "library_v1.h5"
HOSTILE = "</script><script>alert(1)</script>"
DATA_RE = re.compile(r'<script type="application/json" id="gaitopt-data">(.*?)</script>', re.DOTALL)


def page_data(page: str) -> dict[str, Any]:
    blobs = DATA_RE.findall(page)
    assert len(blobs) == 1
    return json.loads(blobs[0])  # type: ignore[no-any-return]


def nan_to_none(x: Any) -> Any:
    return None if isinstance(x, float) and not np.isfinite(x) else x


@pytest.fixture(scope="module")
def v1_page() -> str:
    return viewer.library_html(V1)


@pytest.fixture(scope="module")
def v1() -> GaitLibrary:
    return GaitLibrary(V1)


def v2_copy(tmp_path: Path, name: str = "lib") -> Path:
    return migrate(V1, tmp_path / name)


def test_page_fetches_nothing(v1_page: str) -> None:
    attrs = re.findall(
        r"""\b(?:src|href|action|srcset|poster|data)\s*=\s*["']?([^"'\s>]*)""", v1_page
    )
    assert not [a for a in attrs if "//" in a or ":" in a]
    assert "<link" not in v1_page.lower()
    assert "<iframe" not in v1_page.lower() and "<img" not in v1_page.lower()
    assert "url(" not in v1_page.lower() and "@import" not in v1_page.lower()
    assert not re.search(r"<script[^>]*\bsrc\s*=", v1_page, re.IGNORECASE)
    assert "http://" not in v1_page and "https://" not in v1_page
    # Two scripts: the data (not executed) and the page's own code.
    assert re.findall(r"<script\b[^>]*>", v1_page) == [
        '<script type="application/json" id="gaitopt-data">',
        "<script>",
    ]
    # The content security policy forbids any fetch even if something slipped through.
    assert "default-src 'none'" in v1_page


def test_data_equal_the_library(v1_page: str, v1: GaitLibrary) -> None:
    data = page_data(v1_page)
    d, dt = viewer.DECIMALS_STATE, viewer.DECIMALS_TORQUE
    assert [a["name"] for a in data["axes"]] == list(v1.grid.names)
    assert [a["values"] for a in data["axes"]] == [list(v) for v in v1.grid.axes.values()]
    assert data["links"] == [lk.name for lk in v1.robot.links]
    assert data["roles"] == ["stance", "swing"]  # stance_leg, swing_leg
    assert data["inputs"] == ["hip_joint"]
    assert data["library"]["robot"] == "compass_gait"
    assert (data["library"]["stored"], data["library"]["solved"]) == (6, 5)
    assert len(data["points"]) == len(v1.grid) == 6
    entries = dict(v1.entries.items())
    for p in data["points"]:
        row = entries[p["key"]]
        assert p["index"] == list(row["index"])
        assert p["point"] == row["point"]
        assert (p["entry_status"], p["status"], p["message"]) == (
            row["entry_status"],
            row["status"],
            row["message"],
        )
        metrics = {m[0]: m[1] for m in p["metrics"]}
        assert metrics["cost"] == row["cost"] and metrics["iterations"] == row["iterations"]
        for k, v in row["metrics"].items():
            if not k.startswith("stability_"):
                assert metrics[k] == nan_to_none(v), k
        gait = v1.gait(p["key"])
        i = viewer.downsample_index(gait.t.size)
        assert i.size == gait.t.size == 41  # kept whole: 41 <= MAX_SAMPLES
        g = p["gait"]
        assert g["t"] == np.round(gait.t, d).tolist()
        assert g["q"] == np.round(gait.q, d).tolist()
        assert np.array_equal(gait.t_u, gait.t) and g["t_u"] is None  # the same times
        assert g["u"] == np.round(gait.u, dt).tolist()
        st = v1.stability(p["key"])
        if st is None:
            assert p["stability"] is None
        else:
            s = p["stability"]
            assert s["stable"] is bool(st["stable"]) and s["status"] == st["status"]
            assert s["max_abs"] == nan_to_none(st["max_abs"])
            assert s["eigenvalues_abs"] == np.abs(st["eigenvalues"]).tolist()
            if s["eigenvalues_abs"]:
                assert max(s["eigenvalues_abs"]) == pytest.approx(st["max_abs"], rel=1e-12)
    failed = [p for p in data["points"] if p["entry_status"] == "failed"]
    assert [p["key"] for p in failed] == ["speed=0.5,slope=-0.02"]
    assert failed[0]["status"] == "max_iterations" and failed[0]["stability"] is None
    first = data["points"][data["first"]]
    assert first["entry_status"] == "solved"


def test_animation_is_the_gaits_kinematics(v1_page: str, v1: GaitLibrary) -> None:
    data = page_data(v1_page)
    model = build_model(v1.robot)
    for p in data["points"]:
        gait, a = v1.gait(p["key"]), p["animation"]
        fps = min(viewer.ANIMATION_FPS, viewer.MAX_FRAMES / gait.duration)
        f = frames(gait, model, fps=fps)
        assert a["unit"] == viewer.FIGURE_UNIT == 1e-3
        segs = np.asarray(a["segments"])
        assert segs.dtype == np.int64
        assert segs.shape == (f["t"].size, 2 * 2 * 2) and segs.shape[0] <= viewer.MAX_FRAMES + 1
        assert segs.tolist() == np.round(f["segments"].reshape(segs.shape[0], -1) / 1e-3).tolist()
        segs = segs * 1e-3
        assert a["dt"] == pytest.approx(gait.duration / (segs.shape[0] - 1), rel=1e-12)
        assert a["slope"] == gait.robot.slope == p["point"]["slope"]
        # The next step's stance foot: where the swing foot is just before impact
        # (the swing leg's distal end in the last frame), a step length away from the
        # stance foot at the origin, on the ground of the point's slope.
        advance = np.asarray(a["advance"]) * 1e-3
        swing_end = segs[-1].reshape(2, 2, 2)[1, 1]
        stance_end = segs[0].reshape(2, 2, 2)[0, 1]
        assert np.abs(stance_end).max() <= 1e-3
        assert np.abs(swing_end - advance).max() <= 1e-3
        assert np.hypot(*advance) == pytest.approx(gait.metrics["step_length"], abs=1e-3)
        if p["entry_status"] == "solved":  # the failed solve ends off the ground
            assert advance[1] == pytest.approx(-np.tan(gait.robot.slope) * advance[0], abs=1e-3)


def test_long_trajectories_are_downsampled(monkeypatch: pytest.MonkeyPatch) -> None:
    idx = viewer.downsample_index(1000)
    assert idx.size == viewer.MAX_SAMPLES and (idx[0], idx[-1]) == (0, 999)
    assert np.ptp(np.diff(idx)) <= 1  # evenly spaced (to one sample)
    assert viewer.downsample_index(41).tolist() == list(range(41))
    monkeypatch.setattr(viewer, "MAX_SAMPLES", 10)
    lib = GaitLibrary(V1)
    data = viewer.library_data(lib)
    for p in data["points"]:
        gait = lib.gait(p["key"])
        i = np.unique(np.round(np.linspace(0, 40, 10)).astype(int))
        assert len(p["gait"]["t"]) == 10
        assert p["gait"]["t"] == np.round(gait.t[i], 4).tolist()
        assert p["gait"]["q"] == np.round(gait.q[:, i], 4).tolist()
        assert p["gait"]["u"] == np.round(gait.u[:, i], 3).tolist()


def test_a_diverged_solve_has_no_figure(monkeypatch: pytest.MonkeyPatch) -> None:
    # A failed solve whose stored states are not finite: its finite samples are
    # plotted, the others null (JSON has no NaN), and no figure is drawn from it.
    read = GaitLibrary.gait

    def gait(self: GaitLibrary, key: str) -> Any:
        g = read(self, key)
        if key != "speed=0.5,slope=-0.02":
            return g
        q = g.q.copy()
        q[1, 5:9] = np.nan
        return dataclasses.replace(g, q=q)

    monkeypatch.setattr(GaitLibrary, "gait", gait)
    data = viewer.library_data(V1)
    by_key = {p["key"]: p for p in data["points"]}
    bad = by_key["speed=0.5,slope=-0.02"]
    assert bad["animation"] is None
    assert bad["gait"]["q"][1][4] is not None and bad["gait"]["q"][1][5:9] == [None] * 4
    assert by_key["speed=0.5,slope=0"]["animation"] is not None
    json.loads(viewer._json_for_script(data))  # strict JSON


def test_a_version_2_library_gives_the_same_page_data(v1_page: str, tmp_path: Path) -> None:
    a, b = page_data(v1_page), page_data(viewer.library_html(v2_copy(tmp_path)))
    assert (a["library"]["version"], b["library"]["version"]) == (1, 2)
    for d in (a, b):
        del d["library"]
    assert a == b


def test_points_not_generated_are_marked(tmp_path: Path) -> None:
    lib = v2_copy(tmp_path)
    db = sqlite3.connect(lib / "index.sqlite")
    with db:
        db.execute("DELETE FROM entries WHERE key = 'speed=0.4,slope=0'")
    db.close()
    data = viewer.library_data(lib)
    assert len(data["points"]) == 6 and data["library"]["stored"] == 5
    missing = [p for p in data["points"] if p["entry_status"] == "missing"]
    assert [p["index"] for p in missing] == [[1, 1]]
    assert missing[0]["gait"] is None and "not been generated" in missing[0]["message"]


def test_hostile_strings_stay_text(tmp_path: Path) -> None:
    # A message from the library (as a damaged or hostile index would hold it) and a
    # folder name with markup in it.
    lib = v2_copy(tmp_path, "<b>lib&co")
    db = sqlite3.connect(lib / "index.sqlite")
    with db:
        db.execute(
            "UPDATE entries SET message = ?, entry_message = ? WHERE entry_status = 'failed'",
            (HOSTILE + "\u2028\u2029&amp;", HOSTILE),
        )
    db.close()
    page = viewer.library_html(lib)
    assert len(re.findall(r"<script\b", page, re.IGNORECASE)) == 2
    assert page.lower().count("</script>") == 2
    assert "alert" not in page.split('id="gaitopt-data">', 1)[0]
    assert "<b>" not in page and "\u2028" not in page and "\u2029" not in page
    assert "<title>gaitopt library: compass_gait (&lt;b&gt;lib&amp;co)</title>" in page
    data = page_data(page)  # the strings come back unchanged
    (failed,) = [p for p in data["points"] if p["entry_status"] == "failed"]
    assert failed["message"] == HOSTILE + "\u2028\u2029&amp;"
    assert data["library"]["name"] == "<b>lib&co"
    # Any string at all, anywhere in the data (robot and link names too).
    data["library"]["robot"] = data["links"][0] = data["inputs"][0] = HOSTILE + "<!--"
    page = viewer.render(data)
    assert len(re.findall(r"<script\b", page, re.IGNORECASE)) == 2 and "<!--" not in page
    assert page_data(page) == data
    # And the page's script inserts data as text only.
    code = page.rsplit("<script>", 1)[1]
    assert "innerHTML" not in code and "insertAdjacentHTML" not in code
    assert "document.write" not in code and "eval(" not in code


def test_write_viewer(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "lib.html"
    old = os.umask(0o027)
    try:
        assert viewer.write_viewer(V1, out) == out
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o640
    assert page_data(out.read_text("utf-8"))["library"]["robot"] == "compass_gait"
    assert list(out.parent.iterdir()) == [out]  # no temporary left
    out.write_text("keep")
    with pytest.raises(FileExistsError, match=r"lib\.html: exists; pass overwrite=True"):
        viewer.write_viewer(V1, out)
    assert out.read_text() == "keep"
    viewer.write_viewer(GaitLibrary(V1), out, overwrite=True)
    assert out.read_text().startswith("<!DOCTYPE html>")


def test_bad_libraries(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ValueError, match=r"notes\.txt"):
        viewer.library_html(text)
    empty = v2_copy(tmp_path)
    db = sqlite3.connect(empty / "index.sqlite")
    with db:
        db.execute("DELETE FROM entries")
    db.close()
    with pytest.raises(ValueError, match=r"lib: an empty library \(no point stored yet\)"):
        viewer.library_html(empty)
    with pytest.raises(ValueError, match="no point stored"):
        viewer.write_viewer(empty, tmp_path / "x.html")
    assert not (tmp_path / "x.html").exists()


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(["library", "view", *argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "lib.html"
    rc, stdout, _ = run_cli(capsys, str(V1), "--out", str(out))
    assert rc == 0 and f"wrote {out}" in stdout
    assert page_data(out.read_text("utf-8"))["points"][0]["key"] == "speed=0.3,slope=-0.02"
    before = out.read_bytes()

    def error(*argv: str) -> str:
        rc, _, err = run_cli(capsys, *argv)
        assert rc == 2 and err.count("\n") == 1 and err.startswith("gaitopt: error: "), err
        return err

    assert "exists; give --overwrite" in error(str(V1), "--out", str(out))
    assert out.read_bytes() == before
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    assert "notes.txt: not a gaitopt file" in error(str(text), "--out", str(tmp_path / "a.html"))
    assert "nothing: no such file or folder" in error(
        str(tmp_path / "nothing"), "--out", str(tmp_path / "a.html")
    )
    tuning = tmp_path / "t.json"
    tuning.write_text('{"format": "gaitopt.tuning"}')
    assert "t.json: a tuning file, not a gait library" in error(
        str(tuning), "--out", str(tmp_path / "a.html")
    )
    assert "--out:" in error(str(V1), "--out", str(text / "a.html"))  # under a file
    empty = v2_copy(tmp_path)
    shutil.rmtree(empty / "shards")
    db = sqlite3.connect(empty / "index.sqlite")
    with db:
        db.execute("DELETE FROM entries")
    db.close()
    assert "an empty library" in error(str(empty), "--out", str(tmp_path / "a.html"))
    assert not (tmp_path / "a.html").exists()
    rc, stdout, _ = run_cli(capsys, str(V1), "--out", str(out), "--overwrite")
    assert rc == 0


def test_a_library_named_with_undecodable_bytes(tmp_path: Path, capsys) -> None:
    # A folder name that is not UTF-8 (lone surrogates in Python) went into the page's
    # title as is, and writing the page failed with an internal error.
    lib = v2_copy(tmp_path, os.fsdecode(b"lib\xff"))
    out = tmp_path / "v.html"
    rc, _, err = run_cli(capsys, str(lib), "--out", str(out))
    assert rc == 0, err
    page = out.read_bytes().decode("utf-8")
    assert "<title>gaitopt library: compass_gait (lib\ufffd)</title>" in page
    assert page_data(page)["library"]["name"] == "lib\ufffd"


def test_a_page_that_appears_meanwhile_is_kept(tmp_path: Path, capsys, monkeypatch) -> None:
    # Before: the page replaced a file created while it was built, without --overwrite.
    import gaitopt.viz.viewer as viewer

    out = tmp_path / "v.html"
    real = viewer.library_html

    def slow(lib: Any) -> str:
        out.write_text("someone else's page")
        return real(lib)

    monkeypatch.setattr(viewer, "library_html", slow)
    rc, stdout, stderr = run_cli(capsys, str(V1), "--out", str(out))
    assert rc == 0
    assert out.read_text() == "someone else's page"
    new = tmp_path / "v.new.html"
    assert f"wrote {new}" in stdout and "appeared meanwhile" in stderr  # a warning
    assert page_data(new.read_text("utf-8"))["library"]["solved"] == 5


def test_a_page_inside_the_library_folder_is_refused(tmp_path: Path, capsys) -> None:
    # Before: --out lib/index.sqlite --overwrite replaced the library's index.
    lib = v2_copy(tmp_path)
    index = lib / "index.sqlite"
    before = index.read_bytes()
    rc, _, err = run_cli(capsys, str(lib), "--out", str(index), "--overwrite")
    assert rc == 2 and "is inside the library folder" in err, err
    assert index.read_bytes() == before
