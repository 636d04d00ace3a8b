"""Shared real-browser fixtures: Debian's Chromium driven by Playwright, and a live viser server.

    @pytest.mark.browser
    def test_x(browser_page, live_server):          # live_server: a callable(start) -> url
        url = live_server(lambda port: MyViserApp(port=port))
        browser_page.goto(url); wait_connected(browser_page)

Screenshots go to ``artifacts/`` (git-ignored) through :func:`save_screenshot`.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def chromium():
    """A headless Chromium (session-wide); skips when Playwright or Chromium is missing."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} not found (install Debian's chromium: scripts/system_deps.sh)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        yield browser
        browser.close()


@pytest.fixture
def browser_page(chromium):
    """A fresh 1280x800 page."""
    ctx = chromium.new_context(viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    yield page
    ctx.close()


@pytest.fixture
def live_server():
    """Start servers on free ports: ``url = live_server(lambda port: obj_with_stop())``; stopped after the test."""
    started = []

    def start(factory) -> str:
        port = free_port()
        started.append(factory(port))
        return f"http://127.0.0.1:{port}"

    yield start
    for s in started:
        s.stop()


def wait_connected(page, timeout_s: float = 90.0) -> None:
    """Wait until viser's client shows "Connected"."""
    page.get_by_text("Connected").first.wait_for(timeout=timeout_s * 1000)


def canvas_variance(page) -> float:
    """Pixel variance of a screenshot of the 3D canvas (0 for a blank canvas)."""
    import io

    from PIL import Image

    png = page.locator("canvas").first.screenshot()
    return float(np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float64).var())


def wait_drawn(page, min_variance: float = 50.0, timeout_s: float = 90.0) -> float:
    """Seconds until the canvas is not blank (variance above ``min_variance``); fails on timeout."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        if page.locator("canvas").count() and canvas_variance(page) > min_variance:
            return time.perf_counter() - t0
        page.wait_for_timeout(100)
    raise AssertionError(f"the 3D canvas stayed blank for {timeout_s} s")


def save_screenshot(page, name: str) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    page.screenshot(path=str(path))
    return path
