"""The library viewer page in a headless Chromium (Playwright): choosing a point updates
the plots, the tables and the stick figure, which walks; failed points say so; no
console error, no page error, no request beyond the file itself.

Skipped where Chromium (/usr/bin/chromium, or `chromium` on PATH) or the Python
package playwright (the `browser` extra) is missing.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gaitopt.library import GaitLibrary, migrate
from gaitopt.viz import viewer

pytestmark = pytest.mark.browser

V1 = Path(__file__).resolve().parent / "data" / "library_v1.h5"
HOSTILE = "</script><script>alert(1)</script>"
CHROMIUM = "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else shutil.which("chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

if CHROMIUM is None:
    pytest.skip("no Chromium (/usr/bin/chromium, or chromium on PATH)", allow_module_level=True)
if importlib.util.find_spec("playwright") is None:
    pytest.skip(
        "the playwright Python package is missing (pip install 'gaitopt[browser]')",
        allow_module_level=True,
    )

from playwright.sync_api import sync_playwright  # noqa: E402


def metrics_shown(page: Any) -> dict[str, float]:
    out = {}
    for row in page.locator("#metrics tr").all():
        name = row.get_attribute("data-metric")
        cells = row.locator("td").all_text_contents()
        out[name] = float(cells[1]) if cells[1] != "–" else float("nan")
    return out


def torque_path(page: Any) -> str:
    return page.locator("#torques path.series").first.get_attribute("d")  # type: ignore[no-any-return]


def vertices(d: str) -> np.ndarray:
    return np.array([float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", d)]).reshape(-1, 2)


def figure(page: Any) -> np.ndarray:
    """The stick figure's line end points (links x 4), in figure units, y up."""
    xy = page.eval_on_selector_all(
        "#walk line.link",
        "ls => ls.map(l => ['x1', 'y1', 'x2', 'y2'].map(a => Number(l.getAttribute(a))))",
    )
    a = np.asarray(xy, float)
    a[:, [1, 3]] *= -1.0
    return a


def is_a_frame(fig: np.ndarray, anim: dict[str, Any], steps: int = 4) -> bool:
    """Whether ``fig`` is one of the animation's frames, its step ``k`` shifted by ``k``
    times the stance foot's advance."""
    segs = np.asarray(anim["segments"])
    adv = np.tile(anim["advance"], 2)
    for k in range(steps):
        d = np.abs(segs - (fig - k * adv).ravel()[None, :]).max(axis=1)
        if d.min() == 0:  # integers
            return True
    return False


def hostile_page(tmp_path: Path) -> Path:
    """The viewer of a library whose failed point's message is markup."""
    lib = migrate(V1, tmp_path / "hostile")
    db = sqlite3.connect(lib / "index.sqlite")
    with db:
        db.execute(
            "UPDATE entries SET message = ? WHERE entry_status = 'failed'",
            (HOSTILE + "<b>bold</b><img src=x onerror=alert(2)>",),
        )
    db.close()
    return viewer.write_viewer(lib, tmp_path / "hostile.html")


def check_metrics(page: Any, row: dict[str, Any]) -> None:
    shown = metrics_shown(page)
    want = {"cost": row["cost"], "iterations": row["iterations"], **row["metrics"]}
    for name in ("cost", "cost_of_transport", "speed", "step_length", "peak_torque", "iterations"):
        assert shown[name] == pytest.approx(want[name], rel=6e-4), name


def test_viewer_in_chromium(tmp_path: Path) -> None:
    lib = GaitLibrary(V1)
    entries = dict(lib.entries.items())
    data = viewer.library_data(lib)
    by_key = {p["key"]: p for p in data["points"]}
    out = viewer.write_viewer(lib, tmp_path / "lib.html")
    console: list[tuple[str, str]] = []
    errors: list[str] = []
    requests: list[str] = []
    dialogs: list[str] = []
    blocked: list[str] = []

    def route(r: Any) -> None:
        if r.request.url.startswith("file://"):
            r.continue_()
        else:
            blocked.append(r.request.url)
            r.abort()

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=CHROMIUM,
            headless=True,
            args=ARGS,
            viewport={"width": 1280, "height": 900},
        )
        try:
            ctx.route("**/*", route)
            # The context's own tab: a second one would be in the background, where
            # Chromium does not run animation frames.
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.on("console", lambda m: console.append((m.type, m.text)))
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(out.as_uri())
            page.wait_for_selector("#torques path.series")

            # The first solved point, shown.
            first = data["points"][data["first"]]
            assert first["key"] == "speed=0.3,slope=-0.02"
            assert page.title() == "gaitopt library: compass_gait (lib.html)".replace(
                "lib.html", lib.path.name
            )
            check_metrics(page, entries[first["key"]])
            assert page.locator("#status .head").text_content() == "solved — optimal"
            legend = page.locator("#angles .legend text").all_text_contents()
            assert legend == ["stance_leg", "swing_leg"]
            assert page.locator("#torques .legend text").all_text_contents() == ["hip_joint"]
            assert "32.07" in page.locator("#stability").text_content()
            d0 = torque_path(page)
            assert len(vertices(d0)) == len(first["gait"]["u"][0])

            # The stick figure walks: its lines move, and each drawing is a frame.
            a = figure(page)
            page.wait_for_timeout(400)
            b = figure(page)
            assert np.abs(a - b).max() >= 1
            assert is_a_frame(a, first["animation"]) and is_a_frame(b, first["animation"])

            # Another speed: the plots and the metrics follow.
            page.locator("#axis-0").press("ArrowRight")
            p = by_key["speed=0.4,slope=-0.02"]
            d1 = torque_path(page)
            assert d1 != d0 and len(vertices(d1)) == len(p["gait"]["u"][0])
            check_metrics(page, entries[p["key"]])
            assert page.locator("#axis-0 + .value").text_content() == "0.4 m/s"
            page.wait_for_timeout(100)
            assert is_a_frame(figure(page), p["animation"])
            assert page.locator("#stability").text_content().count("not stored") == 0

            # The failed point says so, with its status and message.
            page.locator("#axis-0").press("ArrowRight")
            st = page.locator("#status")
            assert st.get_attribute("data-status") == "failed"
            assert st.locator(".head").text_content() == "failed — max_iterations"
            assert entries["speed=0.5,slope=-0.02"]["message"] in st.text_content()
            assert "not stored for this point" in page.locator("#stability").text_content()
            failed_row = page.locator('#points tr[data-key="speed=0.5,slope=-0.02"] .tag')
            assert failed_row.text_content() == "failed"

            # Picking a point in the table moves the sliders.
            page.locator('#points tr[data-key="speed=0.5,slope=0"]').click()
            assert page.locator("#axis-0").input_value() == "2"
            assert page.locator("#axis-1").input_value() == "1"
            check_metrics(page, entries["speed=0.5,slope=0"])
            assert "1.213" in page.locator("#stability").text_content()
            assert torque_path(page) not in (d0, d1)
            page.wait_for_timeout(300)
            shot = page.screenshot(path=str(tmp_path / "viewer.png"), full_page=True)

            # A hostile message is shown as text: no script runs, no element is added.
            page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
            page.goto(hostile_page(tmp_path).as_uri())
            page.locator('#points tr[data-key="speed=0.5,slope=-0.02"]').click()
            assert HOSTILE in page.locator("#status .msg").text_content()
            assert page.locator("script").count() == 2 and page.locator("b").count() == 0
        finally:
            ctx.close()

    art = os.environ.get("GAITOPT_ARTIFACTS")
    if art:
        Path(art).mkdir(parents=True, exist_ok=True)
        (Path(art) / "viewer.png").write_bytes(shot)
    assert shot[:8] == b"\x89PNG\r\n\x1a\n"
    assert not blocked, blocked
    assert requests == [out.as_uri(), (tmp_path / "hostile.html").as_uri()]
    assert not dialogs, dialogs
    assert not errors, errors
    assert not [m for m in console if m[0] in ("error", "warning")], console


def test_the_soles_of_a_robot_with_feet_are_drawn(tmp_path: Path, seven) -> None:
    """A seven-link gait (made-up angles) in the page: each sole is a polygon of the
    exported frames' points, in its leg's colour, with a dot per contact."""
    from test_viz_feet import fake_seven_gait

    from gaitopt.viz.animation import link_roles

    gait = fake_seven_gait(seven)
    data = viewer.library_data(V1)
    point = data["points"][data["first"]]
    point["animation"] = viewer._animation(gait, seven)
    point["gait"] = viewer._trajectories(gait)
    data.update(
        links=[lk.name for lk in seven.robot.links],
        roles=link_roles(seven.robot),
        inputs=list(seven.input_names),
    )
    out = tmp_path / "feet.html"
    out.write_text(viewer.render(data), "utf-8")
    anim = point["animation"]
    errors: list[str] = []
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, headless=True, args=ARGS
        )
        try:
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(out.as_uri())
            page.wait_for_selector("#walk polygon.sole")
            seen = []
            for _ in range(2):  # twice: the figure walks
                page.wait_for_timeout(300)
                # One script reads everything: no animation frame runs in between.
                shown, lines, dots = page.evaluate(
                    """() => [
                      [...document.querySelectorAll('#walk polygon.sole')].map(p =>
                        [p.getAttribute('data-link'), p.getAttribute('points'),
                         p.getAttribute('fill')]),
                      [...document.querySelectorAll('#walk line.link')].map(l =>
                        [l.getAttribute('data-link'), l.getAttribute('stroke')]),
                      [...document.querySelectorAll('#walk circle.contact')].map(c =>
                        [c.getAttribute('data-contact'), Number(c.getAttribute('cx')),
                         -Number(c.getAttribute('cy'))])]"""
                )
                strokes = dict(lines)
                assert [s[0] for s in shown] == ["stance_foot", "swing_foot"]
                assert [d[0] for d in dots] == ["st_heel", "st_toe", "sw_heel", "sw_toe"]
                xy = [
                    np.array([[float(v) for v in p.split(",")] for p in s[1].split()]) * [1, -1]
                    for s in shown
                ]
                # One frame f of one step k: every polygon (and its dots) is that frame's
                # points shifted by k advances.
                found = False
                for k in range(4):
                    for f in range(len(anim["segments"])):
                        want = [
                            np.asarray(s["points"][f], float).reshape(-1, 2)
                            + k * np.asarray(anim["advance"], float)
                            for s in anim["soles"]
                        ]
                        if all(np.array_equal(a, b) for a, b in zip(xy, want)):
                            found = True
                            got = np.array([d[1:] for d in dots])
                            assert np.array_equal(got, np.vstack([w[1:] for w in want]))
                assert found
                for link, _, fill in shown:
                    assert fill == strokes[link]
                seen.append([s[1] for s in shown])
            assert seen[0] != seen[1]
        finally:
            ctx.close()
    assert not errors, errors
