"""Server-level tests of the Playback tab (no browser): scene nodes, saved-state stepping, verdict panels."""

from __future__ import annotations

import numpy as np
import pytest
from viser import _messages

from tests.fixtures.viser import buffered
from viewers.playback_tab import PlaybackTab, add_playback_tab


@pytest.fixture
def tab(inspector):
    t = PlaybackTab(inspector.server, lambda: (inspector.cur.scene, inspector.cur.base, inspector.cur.library))
    t.gui_speed.value = 16.0
    t.load()
    yield t
    t.stop()


def brick_keys(tab, name="predicted"):
    return sorted(k for k in tab.nodes if k.startswith(f"/playback/{name}/brick_"))


def test_step_zero_shows_the_whole_target_as_ghosts(tab, inspector):
    n = inspector.cur.base.num_bricks
    ghosts = [k for k in tab.nodes if "/ghost_" in k]
    assert len(ghosts) == n and not brick_keys(tab)
    assert tab.gui_step.max == n and tab.gui_step.value == 0
    msgs = buffered(inspector, _messages.MeshMessage)
    assert all(msgs[g].props.opacity < 0.5 for g in ghosts)
    assert "nothing placed yet" in tab.gui_verdict.content


def test_next_places_one_brick_streams_frames_and_judges_it(tab, inspector):
    tab.next()
    tab.wait()
    assert tab.step == 1 and brick_keys(tab) == ["/playback/predicted/brick_0"]
    assert "/playback/predicted/ghost_0" not in tab.nodes and "/playback/predicted/current" in tab.nodes
    assert len(tab.frame_times) >= 3  # the fall was streamed, not just the end pose
    player = tab.players["predicted"]
    np.testing.assert_allclose(tab.nodes["/playback/predicted/brick_0"].position, player.state().positions[0],
                               atol=1e-6)
    assert "step 0" in tab.gui_verdict.content and tab.gui_step.value == 1
    m = buffered(inspector, _messages.MeshMessage)["/playback/predicted/current"]
    assert m.props.wireframe  # the brick being placed is highlighted


def test_going_back_restores_the_saved_poses_and_play_reaches_the_end(tab):
    tab.goto(4)
    tab.wait()
    player = tab.players["predicted"]
    at4 = player.state(4)
    tab.prev()
    tab.wait()
    assert tab.step == 3 and len(brick_keys(tab)) == 3
    for i, s in enumerate(player.state().steps):
        np.testing.assert_array_equal(tab.nodes[f"/playback/predicted/brick_{s}"].position, player.state().positions[i])
    tab.gui_step.value = 4  # the slider moves the playback too
    tab.wait()
    assert tab.step == 4 and player.state(4).same_as(at4)
    tab.play()
    tab.wait()
    assert tab.step == len(player) and "at the end" in tab.gui_summary.content
    assert "the structure stands" in tab.gui_summary.content and "Complete Rate" in tab.gui_summary.content


def test_side_by_side_and_overlay(tab):
    tab.gui_mode.value = "side by side"
    tab._spawn(lambda: None)
    tab.wait()
    assert set(tab.players) == {"predicted", "truth"} and tab.offsets["truth"][0] > 0
    tab.next()
    tab.wait()
    pos_t = tab.nodes["/playback/truth/brick_0"].position
    truth0 = tab.players["truth"].state().positions[0]
    np.testing.assert_allclose(pos_t, truth0 + tab.offsets["truth"], atol=1e-6)
    tab.gui_mode.value = "overlay"
    tab._spawn(lambda: None)
    tab.wait()
    assert not any(k.startswith("/playback/truth/ghost") for k in tab.nodes)
    tab.next()
    tab.wait()
    assert tab.step == 1 and "/playback/truth/brick_0" in tab.nodes


def test_a_broken_prediction_is_reported_not_fatal(inspector):
    cur = inspector.cur
    pred = cur.base
    pred.bricks[pred.order[0]].position = np.array([np.nan, 0.0, 0.0])
    pred.bricks[pred.order[1]].shape = "no_such_shape"
    t = PlaybackTab(inspector.server, lambda: (cur.scene, pred, cur.library))
    t.gui_speed.value = 16.0
    t.load()
    t.goto(3)
    t.wait()
    assert t.step == 3 and "not finite" in t.players["predicted"].verdicts[0].problem
    assert "no_such_shape" in t.players["predicted"].verdicts[1].problem
    assert brick_keys(t) == ["/playback/predicted/brick_2"]
    t.stop()


def test_add_playback_tab_reloads_when_the_inspector_switches_scene(inspector):
    with inspector.server.gui.add_folder("host"):
        tabs = inspector.server.gui.add_tab_group()
    t = add_playback_tab(inspector, tabs)
    t.gui_speed.value = 16.0
    t.next()
    t.wait()
    first = t.players["predicted"].scene
    assert not inspector.layer_visible("predicted")  # the inspector's own layers make room
    assert inspector._groups["/cameras"].visible  # but not its cameras
    inspector.show(1)
    t.next()
    t.wait()
    assert t.players["predicted"].scene is inspector.cur.scene is not first and t.step == 1
    t.stop()
