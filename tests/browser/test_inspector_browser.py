"""Real-browser test of the inspector: headless Chromium against a live server (marked ``browser``)."""

from __future__ import annotations

import json
import time

import pytest

from tests.fixtures.browser import ARTIFACTS, canvas_variance, save_screenshot, wait_connected, wait_drawn
from tests.fixtures.rendered import make_dataset

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def browser_dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("browser") / "ds", n=2)


def test_inspector_in_chromium(browser_page, live_server, browser_dataset):
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    entries = open_path(browser_dataset, run_model=False)
    url, ins = live_server(lambda port: Inspector(entries, port=port, verbose=False))
    page = browser_page
    t0 = time.perf_counter()
    page.goto(url)
    wait_connected(page)
    t_connected = time.perf_counter() - t0
    wait_drawn(page)
    t_drawn = time.perf_counter() - t0
    assert canvas_variance(page) > 50.0, "the canvas is blank"
    page.get_by_text("scene_000").first.wait_for()

    # the threshold slider: End moves it to 1.0, no view passes, the UI says so
    assert page.get_by_text("has no view above the threshold").count() == 0
    slider = page.get_by_role("slider").first
    slider.focus()
    page.keyboard.press("End")
    page.get_by_text("has no view above the threshold").first.wait_for(timeout=10_000)
    assert ins.cur.pred.threshold == pytest.approx(1.0)
    page.keyboard.press("Home")
    page.wait_for_timeout(300)

    # the dataset browser: Next switches the scene
    page.get_by_role("tab", name="Dataset").click()
    page.get_by_role("button", name="Next").click()
    page.get_by_text("scene_001 (2/2)").first.wait_for(timeout=10_000)
    assert ins.index == 1
    page.wait_for_timeout(500)
    assert canvas_variance(page) > 50.0
    shot = save_screenshot(page, "inspector.png")
    assert shot.stat().st_size > 10_000
    (ARTIFACTS / "inspector_browser_timing.json").write_text(json.dumps(
        {"page_load_to_connected_s": round(t_connected, 3), "page_load_to_first_drawn_scene_s": round(t_drawn, 3)}))
