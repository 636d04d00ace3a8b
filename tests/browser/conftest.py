"""Real-browser fixtures: Debian's Chromium driven by Playwright (warmed up once), and live viser servers.

    @pytest.mark.browser
    def test_x(browser_page, live_server):          # live_server: a callable(factory) -> (url, app)
        url, app = live_server(lambda port: MyViserApp(port=port))
        browser_page.goto(url); wait_connected(browser_page)

Helpers (waits, canvas, screenshots) are in :mod:`tests.fixtures.browser`.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS, record_console, warm_up
from tests.fixtures.viser import free_port


@pytest.fixture(scope="session")
def chromium():
    """A headless Chromium (session-wide), warmed up on a bare viser page; skips when Playwright or Chromium
    is missing. A cold start that fails is reported as the warm-up's failure, with what the page showed."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} not found (install Debian's chromium: scripts/system_deps.sh)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            warm_up(browser)
            yield browser
        finally:
            browser.close()


@pytest.fixture
def browser_page(chromium):
    """A fresh 1280x800 page (its console lines are kept for failure messages)."""
    ctx = chromium.new_context(viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    record_console(page)
    yield page
    ctx.close()


@pytest.fixture
def live_server():
    """Start servers on free ports: ``url, app = live_server(lambda port: obj_with_stop())``; each ``app`` is
    stopped after the test."""
    started = []

    def start(factory):
        port = free_port()
        started.append(factory(port))
        return f"http://127.0.0.1:{port}", started[-1]

    yield start
    for s in started:
        s.stop()
