"""Real-browser test of the Playback tab: headless Chromium plays a scene to the end (marked ``browser``)."""

from __future__ import annotations

import pytest

from tests.fixtures.browser import canvas_variance, save_screenshot, wait_connected, wait_drawn
from tests.fixtures.rendered import make_dataset

pytestmark = [pytest.mark.browser, pytest.mark.slow]


class _App:
    """A viser server holding only the Playback tab for one scene."""

    def __init__(self, port: int, entry):
        import viser

        from viewers.playback_tab import PlaybackTab

        self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        lib = __import__("core_model.library", fromlist=["load_library"]).load_library(entry.scene.library)
        tabs = self.server.gui.add_tab_group()
        with tabs.add_tab("Playback"):
            self.tab = PlaybackTab(self.server, lambda: (entry.scene, entry.prediction, lib))
        self.tab.load()

    def stop(self):
        self.tab.stop()
        self.server.stop()


def test_playback_plays_a_scene_to_the_end_in_chromium(browser_page, live_server, tmp_path):
    from viewers.loading import open_path

    entry = open_path(make_dataset(tmp_path / "ds", n=1), run_model=False)[0]
    url, app = live_server(lambda port: _App(port, entry))
    page = browser_page
    page.goto(url)
    wait_connected(page)
    wait_drawn(page)
    page.get_by_text("nothing placed yet").first.wait_for(timeout=10_000)
    page.get_by_role("button", name="Play").click()
    page.get_by_text("predicted at the end").first.wait_for(timeout=60_000)
    tab = app.tab
    tab.wait()
    assert tab.step == len(tab.players["predicted"]) == 8
    assert page.get_by_text("the structure stands").count() >= 1
    assert tab.fps() > 20  # streamed close to the 30 frames/s of real time
    assert canvas_variance(page) > 50.0
    save_screenshot(page, "playback_end.png")
