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
            yield SimpleNamespace(page=pg, errors=errors, requests=requests)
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


def test_speed_selector(page):
    page.select_option("#speed", "0.25")
    assert page.evaluate("equilibristPlayer.speed") == 0.25
    page.evaluate("equilibristPlayer.setFrame(0)")
    page.click("#play")
    page.wait_for_timeout(600)
    page.click("#play")
    slow = page.evaluate("equilibristPlayer.state().t")
    page.select_option("#speed", "2")
    page.evaluate("equilibristPlayer.setFrame(0)")
    page.click("#play")
    page.wait_for_timeout(600)
    page.click("#play")
    fast = page.evaluate("equilibristPlayer.state().t")
    assert 0.0 <= slow < 0.35 and fast > 3 * slow  # 0.25x vs 2x over the same wall time
    page.select_option("#speed", "1")
