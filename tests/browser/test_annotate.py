"""Real-browser test of the annotation UI: add a brick, move it, export (headless Chromium, marked ``browser``)."""

from __future__ import annotations

import pytest

from core_model.scene import load_scene
from core_model.validate import validate_scene
from tests.fixtures.browser import save_screenshot, wait_connected
from tests.fixtures.scenes import capture_from_scene, generated_scene

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_annotate_in_chromium(browser_page, live_server, tmp_path):
    from annotation.ui import AnnotatorUI

    cap = capture_from_scene(generated_scene(tmp_path / "gen"), tmp_path / "capture")
    url, ui = live_server(lambda port: AnnotatorUI(cap, dataset=tmp_path / "ds", annotator="browser", port=port,
                                                   verbose=False))
    page = browser_page
    page.goto(url)
    wait_connected(page)
    page.get_by_role("button", name="Add brick").click()
    for _ in range(100):
        if ui.ann.bricks:
            break
        page.wait_for_timeout(100)
    assert len(ui.ann.bricks) == 1
    x0 = float(ui.ann.bricks[0].position[0])
    page.get_by_role("button", name="x+").click()
    for _ in range(100):
        if float(ui.ann.bricks[0].position[0]) != x0:
            break
        page.wait_for_timeout(100)
    assert ui.ann.bricks[0].position[0] > x0
    page.get_by_role("tab", name="Export").click()
    page.get_by_role("button", name="Export").click()
    folder = tmp_path / "ds" / "capture"
    for _ in range(150):
        if (folder / "scene.json").exists():
            break
        page.wait_for_timeout(100)
    page.get_by_text("Exported to").first.wait_for(timeout=15_000)
    save_screenshot(page, "annotate.png")
    assert validate_scene(folder) == []
    out = load_scene(folder)
    assert len(out.bricks) == 1 and out.annotation["annotator"] == "browser"
