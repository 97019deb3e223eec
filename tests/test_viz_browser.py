"""The report's player in a real browser: headless Chromium driven by Playwright.

Skipped, with the reason, where ``/usr/bin/chromium`` (or $EQUILIBRIST_CHROMIUM) or the
``playwright`` package is missing (CI installs both: ``apt-get install chromium`` and
``pip install playwright``; Playwright's own browser download is never used).
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.reproduce import reproduce
from equilibrist.viz import write_report

from .test_viz_trajectories import artifact_dir, slow_run

#: The browser to drive; EQUILIBRIST_CHROMIUM overrides it (e.g. /usr/bin/chromium-browser).
CHROMIUM = Path(os.environ.get("EQUILIBRIST_CHROMIUM", "/usr/bin/chromium"))
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - depends on the machine
    sync_playwright = None

pytestmark = [
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    ),
    pytest.mark.skipif(
        sync_playwright is None, reason="playwright is not installed (pip install playwright)"
    ),
]

P = RobotParams()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """The report open in Chromium, with the page's errors and requests logged."""
    folder = tmp_path_factory.mktemp("browser")
    t, x, u = slow_run()
    report = write_report(
        folder / "report.html", P, repro_rows=reproduce(P), trajectories={"slow": (t, x, u)}, fps=30
    )
    profile = folder / "profile"
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile),
            executable_path=str(CHROMIUM),
            args=CHROMIUM_ARGS,
            headless=True,
            viewport={"width": 1000, "height": 800},
        )
        try:
            pg = ctx.new_page()
            errors: list[str] = []
            requests: list[str] = []
            pg.on("pageerror", lambda e: errors.append(str(e)))
            pg.on("request", lambda r: requests.append(r.url))
            pg.goto(report.as_uri())
            pg.wait_for_function("window.equilibristPlayer !== undefined")
            yield SimpleNamespace(
                page=pg, errors=errors, requests=requests, context=ctx, folder=folder
            )
        finally:
            ctx.close()


def _canvas(pg) -> str:
    return pg.evaluate("document.getElementById('canvas').toDataURL('image/png')")


@pytest.fixture
def page(browser):
    return browser.page


def test_loads_offline_without_errors(browser, page):
    assert browser.errors == []
    assert all(url.startswith("file://") for url in browser.requests), browser.requests
    player = page.evaluate("[equilibristPlayer.frame, equilibristPlayer.nFrames]")
    assert player == [0, 181]


def test_play_draws_frames(page, tmp_path):
    before = page.evaluate("equilibristPlayer.drawnFrames")
    page.click("#play")
    page.wait_for_function(f"equilibristPlayer.drawnFrames > {before} + 5", timeout=10_000)
    page.click("#play")  # pause
    assert page.evaluate("equilibristPlayer.playing") is False
    frame = page.evaluate("equilibristPlayer.frame")
    assert frame > 0
    assert page.text_content("#clock") == page.evaluate(
        "'t = ' + equilibristPlayer.state().t.toFixed(3) + ' s'"
    )
    page.locator("#player").screenshot(path=str(artifact_dir(tmp_path) / "viz_player.png"))


def test_scrub_changes_state_and_pixels(page):
    page.evaluate("equilibristPlayer.setFrame(0)")
    state0 = page.evaluate("equilibristPlayer.state()")
    pixels0 = _canvas(page)
    drawn0 = page.evaluate("equilibristPlayer.drawnFrames")
    page.evaluate(
        """() => { const s = document.getElementById('scrub');
                   s.value = String(Math.floor(equilibristPlayer.nFrames * 0.6));
                   s.dispatchEvent(new Event('input', {bubbles: true})); }"""
    )
    state1 = page.evaluate("equilibristPlayer.state()")
    assert state1["frame"] == page.evaluate("equilibristPlayer.frame") == 108
    assert page.evaluate("equilibristPlayer.drawnFrames") == drawn0 + 1
    assert state1["t"] == pytest.approx(3.6)
    assert (state1["alpha"], state1["beta"], state1["phi"]) != (
        state0["alpha"],
        state0["beta"],
        state0["phi"],
    )
    t, x, _ = slow_run()
    assert state1["phi"] == pytest.approx(np.interp(3.6, t, x[:, 2]), abs=1e-8)
    assert _canvas(page) != pixels0


def test_speed_selector(browser):
    # the page's clock is Playwright's fake one (Date, performance, requestAnimationFrame),
    # paused: 600 ms of playback are 600 ms of the page's time, however loaded the machine
    pg = browser.context.new_page()
    try:
        pg.clock.install(time=0)
        pg.goto((browser.folder / "report.html").as_uri())
        pg.wait_for_function("window.equilibristPlayer !== undefined")
        pg.clock.pause_at(120_000)  # from here the page's time moves by run_for only
        played = {}
        for speed in ("0.25", "2"):
            pg.select_option("#speed", speed)
            assert pg.evaluate("equilibristPlayer.speed") == float(speed)
            pg.evaluate("equilibristPlayer.setFrame(0)")
            pg.click("#play")
            pg.clock.run_for(600)
            pg.click("#play")
            played[speed] = pg.evaluate("equilibristPlayer.state().t")
        # sim time = speed x 600 ms of page time, less up to two animation frames (16 ms
        # each: the first tick only starts the count) and the frame grid (1/30 s)
        for speed, t in played.items():
            assert t == pytest.approx(float(speed) * 0.6, abs=float(speed) * 2 / 60 + 1 / 30)
        assert played["2"] > 6 * played["0.25"]
    finally:
        pg.close()


@pytest.fixture(scope="module")
def scenes(browser):
    """A report whose first scene is two recordings side by side, angles drawn x5, with
    a finding that links to the second scene."""
    from equilibrist.viz.animate import Panel
    from equilibrist.viz.report import Finding, Scene

    t, x, u = slow_run()
    tf, xf, uf = slow_run(0.01, 3.0, 301)
    pair = Scene(
        (Panel("balances", t, x, u), Panel("falls", tf, xf, uf, note="fell at 3 s")),
        exaggeration=5.0,
        caption="same design, two starts",
    )
    report = write_report(
        browser.folder / "scenes.html",
        P,
        scenes={"pair": pair},
        trajectories={"alone": (t, x, u)},
        findings=[Finding("Alone", "the balancing run by itself", scene="alone")],
        fps=30,
    )
    pg = browser.context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(report.as_uri())
    pg.wait_for_function("window.equilibristPlayer !== undefined")
    yield SimpleNamespace(page=pg, errors=errors)
    pg.close()


def test_a_scene_draws_its_panels_side_by_side_on_one_clock(scenes):
    pg = scenes.page
    assert scenes.errors == []
    assert pg.evaluate("[equilibristPlayer.trajectory, equilibristPlayer.exaggeration]") == [
        "pair",
        5,
    ]
    assert pg.text_content("#exaggeration") == "angles drawn x5"
    assert pg.text_content("#caption") == "same design, two starts"
    pg.evaluate("equilibristPlayer.setFrame(60)")  # t = 2 s: both running
    s = pg.evaluate("equilibristPlayer.state()")
    assert s["t"] == pytest.approx(2.0) and [p["ended"] for p in s["panels"]] == [False, False]
    t, x, _ = slow_run()
    tf, xf, _ = slow_run(0.01, 3.0, 301)
    # the true angles, not the exaggerated ones
    assert s["panels"][0]["alpha"] == pytest.approx(np.interp(2.0, t, x[:, 0]), abs=1e-8)
    assert s["panels"][1]["alpha"] == pytest.approx(np.interp(2.0, tf, xf[:, 0]), abs=1e-8)
    pg.evaluate("equilibristPlayer.setFrame(150)")  # t = 5 s: the fall ended at 3 s
    s = pg.evaluate("equilibristPlayer.state()")
    assert [p["ended"] for p in s["panels"]] == [False, True]
    assert s["panels"][1]["alpha"] == pytest.approx(xf[-1, 0], abs=1e-8)
    # the two halves of the canvas show different robots
    halves = pg.evaluate(
        """() => { const c = document.getElementById('canvas'), g = c.getContext('2d');
                   const w = c.width / 2, h = c.height - 40;
                   const a = g.getImageData(0, 60, w, h - 60).data;
                   const b = g.getImageData(w, 60, w, h - 60).data;
                   let d = 0; for (let i = 0; i < a.length; i++) d += a[i] !== b[i];
                   return d; }"""
    )
    assert halves > 1000


def test_a_finding_button_selects_its_scene(scenes):
    pg = scenes.page
    pg.click("button.show-scene[data-scene='alone']")
    assert pg.evaluate("equilibristPlayer.trajectory") == "alone"
    assert pg.evaluate("equilibristPlayer.exaggeration") == 1
    assert pg.text_content("#exaggeration") == ""
    assert len(pg.evaluate("equilibristPlayer.state().panels")) == 1
    assert scenes.errors == []
