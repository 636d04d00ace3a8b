"""Real-browser test of the Robot tab: headless Chromium watches the Panda build a step (marked ``browser``);
the screenshot is artifacts/robot_tab_step1.png."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.fixtures.browser import canvas_variance, save_screenshot, wait_connected, wait_drawn

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SCENE = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr" / "scene_000004"


class _App:
    """A viser server holding only the Robot tab for one bundled scene, the camera over the cell."""

    def __init__(self, port: int):
        import viser

        from core_model.library import load_library
        from core_model.scene import load_scene
        from viewers.robot_tab import RobotTab

        scene = load_scene(SCENE)
        lib = load_library(scene.library)
        self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        tabs = self.server.gui.add_tab_group()
        with tabs.add_tab("Robot"):
            self.tab = RobotTab(self.server, lambda: (scene, None, lib))
        self.tab.goto(0)
        self.tab.wait()
        base = np.asarray(self.tab.root.position)  # the Panda's base, where the cell is drawn
        self.server.initial_camera.position, self.server.initial_camera.look_at = base + (4, -30, 22), base + (0, 0, 2)

    def stop(self):
        self.tab.stop()
        self.server.stop()


def test_the_arm_builds_a_step_in_chromium(browser_page, live_server):
    url, app = live_server(_App)
    page = browser_page
    page.goto(url)
    wait_connected(page)
    wait_drawn(page)
    page.get_by_text("nothing built yet").first.wait_for(timeout=10_000)
    before = canvas_variance(page)
    app.tab.gui_speed.value = 4.0
    page.get_by_role("button", name="Next").click()
    page.get_by_text("✓ step 0").first.wait_for(timeout=60_000)
    app.tab.wait()
    assert app.tab.step == 1 and app.tab.cell.verdicts[0].ok
    assert page.get_by_text("frames/s").count() >= 1
    assert before > 50.0 and canvas_variance(page) > 50.0
    save_screenshot(page, "robot_tab_step1.png")
