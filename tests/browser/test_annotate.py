"""Real-browser test of the annotation UI: it opens framed on the capture with a first-step hint (screenshot
``artifacts/annotate_first_minute.png``), then add a brick, move it, export (headless Chromium, ``browser``)."""

from __future__ import annotations

import io

import numpy as np
import pytest

from core_model.scene import load_scene
from core_model.validate import validate_scene
from tests.fixtures.browser import record_console, save_screenshot, wait_connected, wait_drawn
from tests.fixtures.scenes import capture_from_scene, generated_scene

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _capture_pixels(page) -> int:
    """Pixels of the 3D canvas that only the capture's frustums and photos draw: near-black (the frustum
    edges; the grid's lines are mid-grey) or saturated (max - min channel > 60: the bricks in the photos).
    The side panel (its blue buttons), the bottom-left axes widget and viser's top-left notices are left out."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(page.locator("canvas").first.screenshot())).convert("RGB")).astype(int)
    img[-120:, :120] = 255  # the axes widget
    img[:220, :340] = 255  # "Software WebGL rendering" and similar notices
    img[:, -350:] = 255  # the side panel (320 px wide, at the right)
    return int(((img.max(axis=2) < 70) | (img.max(axis=2) - img.min(axis=2) > 60)).sum())


def _client_camera(ui, page, eye, target, timeout_ms: int = 15_000) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) that the one connected browser reports for its camera, once it reports the framing
    (eye, target), or the last one it reported when the timeout ends. A client may first report viser's default
    camera (3, 3, 3) before it applies the initial camera that the server sent it on connect, so the first
    report alone is not the camera the user sees."""
    last = None
    tol = 1e-3 * np.linalg.norm(eye)
    for _ in range(timeout_ms // 100):
        clients = list(ui.server.get_clients().values())
        if clients and clients[0].camera._state.update_timestamp:
            last = np.array(clients[0].camera.position), np.array(clients[0].camera.look_at)
            if np.allclose(last[0], eye, atol=tol) and np.allclose(last[1], target, atol=tol):
                return last
        page.wait_for_timeout(100)
    if last is None:
        raise AssertionError("the browser never reported its camera")
    return last


def test_opens_framed_on_the_capture(browser_page, live_server, tmp_path):
    """The first minute: the browser's camera is the UI's framing of the capture (not viser's default), the
    photos on the frustums are on screen, and the panel's first line says what to do."""
    from annotation.ui import AnnotatorUI, initial_view

    cap = capture_from_scene(generated_scene(tmp_path / "gen"), tmp_path / "capture")
    url, ui = live_server(lambda port: AnnotatorUI(cap, dataset=tmp_path / "ds", port=port, verbose=False))
    page = browser_page
    page.goto(url)
    wait_connected(page)
    page.get_by_text("Start here:").first.wait_for(timeout=15_000)
    eye, target = initial_view(ui.ann.scene.cameras, float(ui.server.initial_camera.fov))
    position, look = _client_camera(ui, page, eye, target)
    np.testing.assert_allclose(position, eye, atol=1e-3 * np.linalg.norm(eye))
    np.testing.assert_allclose(look, target, atol=1e-3 * np.linalg.norm(eye))
    wait_drawn(page)
    page.wait_for_timeout(1500)  # the photos are textures: decoded after the first frame
    save_screenshot(page, "annotate_first_minute.png")
    framed = _capture_pixels(page)
    # control: the same page at viser's default camera (what the UI opened on before): the photos are off screen
    other = page.context.new_page()
    record_console(other)
    other.goto(url + "/?initialCameraPosition=3,3,3&initialCameraLookAt=0,0,0")
    wait_connected(other)
    wait_drawn(other)
    other.wait_for_timeout(1500)
    save_screenshot(other, "annotate_viser_default_camera.png")
    default = _capture_pixels(other)
    assert framed >= 300 and default <= 30, (framed, default)  # measured: 937 and 0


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
