"""The panel in real headless Chromium (Debian's) against `linelander demo`: log in, see
the state live, slide to start a TSLS landing, screenshot it, press ABORT, see CLIMB_OUT."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.companion.conftest import free_port as _free_port
from tests.panel.stack import DemoProcess

pytestmark = [pytest.mark.network, pytest.mark.slow]

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
OUTPUT = Path(__file__).resolve().parent / "output"
TOKEN = "browser-test-pin"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture
def browser() -> Iterator[Any]:
    """Debian's chromium driven by Playwright (skipped when either is missing)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("chromium not installed (apt-get install -y chromium)")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, timeout=60_000)
        try:
            yield b
        finally:
            b.close()


def _slide(page: Any) -> None:
    thumb = page.locator("#thumb").bounding_box()
    track = page.locator("#slider").bounding_box()
    assert thumb is not None
    assert track is not None
    y = thumb["y"] + thumb["height"] / 2
    page.mouse.move(thumb["x"] + thumb["width"] / 2, y)
    page.mouse.down()
    page.mouse.move(track["x"] + track["width"] - 5, y, steps=12)
    page.mouse.up()


def test_land_and_abort_from_the_panel(browser: Any) -> None:
    """Log in, watch live data, slide to land, screenshot mid-landing, abort → CLIMB_OUT;
    with the companion stopped the panel shows its data as stale."""
    OUTPUT.mkdir(exist_ok=True)
    port = _free_port()
    with DemoProcess("--port", str(port), "--token", TOKEN) as demo:
        url = demo.wait_line("panel:", 90.0).split()[-1]
        # bypass_csp: the test's own wait_for_function predicates are eval'd strings
        page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
        page.set_default_timeout(30_000)
        page.goto(url)
        page.locator("#token").fill("wrong-pin")
        page.locator("#login-button").click()
        page.wait_for_function("document.getElementById('login-error').textContent.length > 0")
        page.locator("#token").fill(TOKEN)
        page.locator("#login-button").click()
        page.locator("#panel").wait_for(state="visible")
        page.wait_for_function("typeof state !== 'undefined' && state !== null")
        t0 = page.evaluate("state.t_s")
        page.wait_for_function(f"state.t_s > {t0} + 0.5")          # live updates
        assert page.locator("#stale").is_hidden()
        demo.wait_line("ready:", 150.0)
        page.wait_for_function("state.checklist.every(i => i.passed)", timeout=45_000)
        page.screenshot(path=str(OUTPUT / "panel-ready.png"))
        _slide(page)
        page.wait_for_function("state.activity === 'landing'", timeout=15_000)
        page.wait_for_function("['GATE', 'DESCEND'].includes(state.phase)", timeout=30_000)
        page.wait_for_timeout(500)
        page.screenshot(path=str(OUTPUT / "panel-mid-landing.png"))
        page.locator("#abort").click()
        page.wait_for_function(
            "document.getElementById('phase').textContent === 'CLIMB_OUT'", timeout=10_000)
        page.screenshot(path=str(OUTPUT / "panel-climb-out.png"))
        assert page.locator("#abort").is_visible()
    # the companion is gone: the panel says so instead of showing frozen numbers
    page.locator("#stale").wait_for(state="visible", timeout=10_000)
    page.screenshot(path=str(OUTPUT / "panel-stale.png"))
    assert (OUTPUT / "panel-mid-landing.png").stat().st_size > 10_000
