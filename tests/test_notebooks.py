"""The notebooks run from top to bottom at small sizes (none of them rots), write
only into their output folder, and print the numbers they claim."""

from __future__ import annotations

import itertools
import os
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

FOLDER = Path(__file__).parent.parent / "notebooks"
NOTEBOOKS = sorted(FOLDER.glob("*.ipynb"))


def test_the_notebooks_exist() -> None:
    assert [p.stem for p in NOTEBOOKS] == [
        "01_optimise_a_gait",
        "02_compare_gaits",
        "03_tracking_under_disturbance",
        "04_speed_transitions",
        "05_free_against_hzd",
        "06_schemes_and_meshes",
        "07_robots",
        "08_controllers",
        "09_feet",
    ]


def test_the_notebooks_are_stored_without_outputs() -> None:
    for path in NOTEBOOKS:
        book = nbformat.read(path, as_version=4)
        for cell in book.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None, path.name


def _outputs(book: nbformat.NotebookNode) -> str:
    text = []
    for cell in book.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                text.append(out.get("text", ""))
            elif "data" in out:
                text.append(out["data"].get("text/plain", ""))
    return "\n".join(text)


def _rows(text: str, *words: str) -> list[list[str]]:
    """The rows of the table printed after the first header line with all ``words``
    (lines of an integer index and whitespace-separated values), as tokens."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if all(w in line for w in words))
    rows = []
    for line in lines[start + 1 :]:
        tokens = line.split()
        if not tokens or not tokens[0].isdigit():
            break
        rows.append(tokens[1:])
    assert rows, f"no rows after the header with {words}"
    return rows


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GAITOPT_SMALL", "1")
    # No GAITOPT_OUTPUT: each notebook makes its own temporary output folder,
    # here under tmp_path/tmp, and runs in the empty working folder tmp_path/cwd.
    monkeypatch.delenv("GAITOPT_OUTPUT", raising=False)
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    before = _files(FOLDER)
    book = nbformat.read(path, as_version=4)
    client = NotebookClient(
        book, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}
    )
    client.execute(env=dict(os.environ))
    # Nothing new in the working folder or the repository's notebooks/.
    assert list(cwd.iterdir()) == []
    assert _files(FOLDER) == before
    saved = sorted(p.name for p in tmp.glob("gaitopt-nb-*/*"))
    text = _outputs(book)
    images = sum(
        1 for c in book.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})
    )
    assert images >= 2, f"{path.name}: the figures were not displayed"
    CHECKS[path.stem[:2]](text, images, saved)


def _check_01(text: str, images: int, saved: list[str]) -> None:
    assert "optimal" in text and "stable: True" in text
    assert saved == ["five_link_hzd.h5"] and "-> optimal" in text


def _check_02(text: str, images: int, saved: list[str]) -> None:
    assert "solved now" in text and "interpolated" in text
    assert saved == ["speeds"]
    rows = _rows(text, "speed", "max_abs_eigenvalue")
    # speed status cost duration step_length cost_of_transport peak_torque
    # min_clearance stable max_abs_eigenvalue
    assert [float(r[0]) for r in rows] == [0.8, 0.9]
    for r in rows:
        assert r[1] == "optimal" and r[8] == "True" and float(r[9]) < 1.0
        # The step of the five-link problem is 0.5 m: speed = step / duration.
        assert float(r[0]) * float(r[3]) == pytest.approx(0.5, rel=1e-3)
        assert float(r[4]) == pytest.approx(0.5, rel=1e-3)
    # Metrics, stability, joint angles, phase portraits, torques: one figure
    # each; the two gaits' stick figures in one.
    assert images == 6


def _check_03(text: str, images: int, saved: list[str]) -> None:
    assert saved == []
    assert "adaptive-smc+rnn" in text and "walked 6" in text


def _check_04(text: str, images: int, saved: list[str]) -> None:
    assert saved == ["rabbit_speeds"]
    assert "steps to within 5%" in text and "run: max_steps" in text
    assert "reference updates: 23" in text  # every impact but the last, one loop


def _check_05(text: str, images: int, saved: list[str]) -> None:
    assert saved == ["rabbit_hzd.h5"]
    assert "solved: 4 of 4" in text
    rows = _rows(text, "robot", "radius")
    # robot gait speed step T cost CoT peak height method radius stable
    by = {(r[0], r[1], float(r[2])): r for r in rows}
    assert len(by) == len(rows) == 4
    for robot in ("five_link", "rabbit"):
        for v in (0.7,):
            hzd, free = by[robot, "HZD", v], by[robot, "free", v]
            # The free problem relaxes the HZD one: its optimum is no dearer.
            assert float(hzd[5]) >= float(free[5]), (robot, v)
            for r in (hzd, free):  # the average speed is the one asked for
                assert float(r[3]) / float(r[4]) == pytest.approx(v, rel=1e-4)
            # The HZD gait by the restricted map, the free one in closed loop.
            assert hzd[9] == "restricted_map" and free[9] == "closed_loop"
            assert float(hzd[10]) < 1.0 and hzd[11] == "True"  # the presets' HZD gaits
            assert (float(free[10]) < 1.0) == (free[11] == "True")
    assert "HZD costs at least the free gait at every speed: True" in text
    stable = sum(r[11] == "True" for r in rows if r[1] == "HZD")
    assert f"stable: {stable} of 2 HZD gaits" in text


def _check_06(text: str, images: int, saved: list[str]) -> None:
    assert saved == [] and images == 2
    rows = _rows(text, "scheme", "resim error")
    # scheme N status cost iterations solve total resim rel change
    table: dict[str, dict[int, list[str]]] = {}
    for r in rows:
        assert r[2] == "optimal", r
        table.setdefault(r[0], {})[int(r[1])] = r
    assert list(table) == ["trapezoidal", "hermite-simpson", "radau"]
    finest = max(table["radau"])
    costs = [float(table[s][finest][3]) for s in table]
    assert (max(costs) - min(costs)) / max(costs) < 1e-2
    hs = [float(table["hermite-simpson"][n][3]) for n in sorted(table["hermite-simpson"])]
    changes = [abs(b - a) for a, b in itertools.pairwise(hs)]
    assert all(b < a for a, b in itertools.pairwise(changes)), changes
    # On the finest mesh the higher-order schemes re-simulate closer.
    resim = [float(table[s][finest][7]) for s in table]
    assert resim[0] > resim[1] > resim[2], resim
    m = re.search(r"relative spread ([0-9.e+-]+)", text)
    assert m and float(m.group(1)) == pytest.approx((max(costs) - min(costs)) / costs[2], rel=1e-2)


def _check_07(text: str, images: int, saved: list[str]) -> None:
    assert saved == [] and images == 2
    assert "all solved: True" in text
    rows = _rows(text, "target Fr", "CoT")
    robots = set()
    for r in rows:
        k = next(i for i, t in enumerate(r) if t in ("optimal", "acceptable"))
        target, leg, g, v, fr = (float(t) for t in r[k - 5 : k])
        robots.add(" ".join(r[: k - 5]))
        assert fr == pytest.approx(v**2 / (g * leg), rel=1e-3), r
        assert fr == pytest.approx(target, rel=1e-3), r
    assert robots == {"compass_gait", "five_link", "rabbit", "three_link (file)"}


def _check_08(text: str, images: int, saved: list[str]) -> None:
    assert saved == ["robustness"]
    assert "Robustness: the share of each map's runs walked" in text
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if "all maps" in line and "runs walked" in line)
    share = {}
    for line in lines[start + 1 : start + 6]:
        row = r"(\S+)\s+(\d+)%\s+(\d+)%\s+(\d+)%\s+(\d+)%\s+(\d+) of (\d+)"
        m = re.fullmatch(row, line.strip())
        assert m, line
        walked, runs = int(m.group(6)), int(m.group(7))
        assert runs == 18  # the small maps: 3 x 2 runs each
        assert int(m.group(5)) == round(100 * walked / runs)
        # The share of all runs is the mean of the three maps' (of equal size).
        maps = [int(m.group(k)) for k in (2, 3, 4)]
        assert abs(sum(maps) / 3 - 100 * walked / runs) <= 1.0
        share[m.group(1)] = walked
    assert set(share) == {"pd", "computed-torque", "smc", "adaptive-smc", "adaptive-smc+rnn"}
    best = max(share.values())
    leaders = [c for c, k in share.items() if k == best]
    verb = "survive" if len(leaders) > 1 else "survives"
    assert f"{' and '.join(leaders)} {verb} the most ({best / 18:.0%} walked)" in text
    # The table of robustness() says the same for each map.
    for c in share:
        assert re.search(rf"\| {re.escape(c)}\s+\| \d+%\s+\| \d+%\s+\| \d+%\s+\|", text), c


def _check_09(text: str, images: int, saved: list[str]) -> None:
    assert saved == ["rolled_foot.png"] and images == 8
    m = re.search(r"on the flat foot: (\d+) degrees of freedom, (\d+) torques", text)
    assert m and m.group(1) == m.group(2) == "6"  # fully actuated
    # controller (two words) status domains margin heel toe friction end_fn/mg end_y
    rows = _rows(text, "controller", "CoP margin")
    assert [" ".join(r[:2]) for r in rows] == ["computed torque", "sliding mode"]
    for r in rows:
        assert r[2:4] == ["completed", "flat"], r
        margin, heel, toe, use, weight, y = (float(v) for v in r[4:])
        assert margin > 0.01 and heel > 50 and toe > 50 and use < 0.5, r
        assert weight == pytest.approx(1.0, abs=1e-3) and y < 1e-3, r
    assert "both laws stand on the flat foot, the CoP inside the sole: True" in text
    # The lean beyond the toe rolls the foot: an unplanned liftoff of the heel ...
    assert "domains: ('flat', 'st_toe')" in text
    assert "exits: ('liftoff st_heel', '') | planned: [False, True]" in text
    # ... with the centre of pressure at the toe's edge and the heel's force at zero (an
    # unplanned release: the domain's least force is the plan's margin).
    m = re.search(r"([0-9.]+) mm short of the toe edge", text)
    assert m and 0.0 <= float(m.group(1)) < 2.0
    m = re.search(r"heel normal force ([0-9.]+) N \(an unplanned release: at 0 N", text)
    assert m and float(m.group(1)) == pytest.approx(0.0, abs=1e-3)
    heel = re.search(r"heel height \[mm\]:\s+\[(.*)\]", text)
    toe = re.search(r"toe height \[mm\]:\s+\[(.*)\]", text)
    assert heel and toe
    hs = [float(v) for v in heel.group(1).split(",")]
    assert hs[0] == 0.0 and all(b > a for a, b in itertools.pairwise(hs[1:])) and hs[-1] > 5
    assert all(float(v) == 0.0 for v in toe.group(1).split(","))
    # The optimised flat-foot step keeps to its path constraints.
    (r,) = _rows(text, "solve [s]", "max friction use")
    assert r[0] == "optimal"
    heel_n, toe_n, cop_lo, cop_hi, sole, use = (float(v) for v in r[4:])
    assert heel_n > 0 and toe_n > 0 and use < 1.0
    assert sole == pytest.approx(0.266) and 0.0 <= cop_lo <= cop_hi <= sole
    assert "notebook ran in" in text


CHECKS = {
    "01": _check_01,
    "02": _check_02,
    "03": _check_03,
    "04": _check_04,
    "05": _check_05,
    "06": _check_06,
    "07": _check_07,
    "08": _check_08,
    "09": _check_09,
}


def test_every_notebook_has_its_checks() -> None:
    assert sorted(CHECKS) == sorted(p.stem[:2] for p in NOTEBOOKS)
