"""Server-level tests of the Robot tab (no browser): the arm's link nodes, a step with its verdict, going back,
a scene switch. Short scenes (2 bricks) keep them fast: one robot step is about a second of CPU."""

from __future__ import annotations

import time

import numpy as np
import pytest
from viser import _messages

from core_model.geometry import quat_to_matrix
from core_model.library import load_library
from tests.fixtures.rendered import make_scene
from tests.fixtures.viser import buffered, free_port, wait_until
from viewers.robot_tab import RobotTab, panda_parts, panda_urdf


@pytest.fixture(scope="module")
def short_scene(tmp_path_factory):
    """Two CLEVR bricks side by side on the ground (no stacking), with rendered views."""
    return make_scene(tmp_path_factory.mktemp("robot_tab") / "scene", n_bricks=2, seed=3)


@pytest.fixture
def tab(short_scene):
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    lib = load_library(short_scene.library)
    t = RobotTab(server, lambda: (short_scene, None, lib))
    t.gui_speed.value = 8.0
    t.goto(0)
    t.wait()
    yield t
    t.stop()
    server.stop()


def _link_poses(tab):
    return np.array([np.r_[n.position, n.wxyz] for n in tab.arm_nodes])


def test_the_urdf_links_are_in_pybullets_order_and_carry_meshes():
    import pybullet as pb

    from core_model.sim.robot.panda import PANDA_URDF
    from core_model.sim.robot.scale import METRES_PER_UNIT

    names, parts, base_in_com = panda_parts(str(panda_urdf()), METRES_PER_UNIT)
    assert panda_urdf().parts[-2:] == tuple(PANDA_URDF.split("/"))
    c = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(panda_urdf()), useFixedBase=True, physicsClientId=c)
        truth = [pb.getBodyInfo(body, physicsClientId=c)[0].decode()] + [
            pb.getJointInfo(body, j, physicsClientId=c)[12].decode() for j in range(pb.getNumJoints(body, physicsClientId=c))]
    finally:
        pb.disconnect(c)
    assert names == truth
    assert all(parts[k] for k in (0, 1, 7, 9, 10, 11)) and not parts[12]  # grasp target: no mesh
    hand = np.concatenate([v for v, _, _ in parts[9]])
    assert 0.18 / METRES_PER_UNIT < np.ptp(hand, axis=0).max() < 0.22 / METRES_PER_UNIT  # the 20 cm hand, in units
    assert {rgb for _, _, rgb in parts[3]} >= {(255, 255, 255), (64, 64, 64)}  # white shell, dark joint ring
    np.testing.assert_allclose(base_in_com[:3, 3], [0, 0, -0.05 / METRES_PER_UNIT])  # link0's inertial origin


def test_start_shows_the_arm_the_target_the_tray_ghosts_and_the_areas(tab, short_scene):
    cell = tab.cell
    assert tab.step == 0 and tab.length == 2 and "nothing built yet" in tab.gui_verdict.content
    assert {f"/robot/areas/{a}" for a in ("detection", "tray", "assembly")} <= set(tab.nodes)
    ghosts = sorted(k for k in tab.nodes if k.startswith("/robot/ghosts/"))
    assert ghosts == ["/robot/ghosts/step_0", "/robot/ghosts/step_1"]
    msgs = buffered(tab.server, _messages.MeshMessage)
    assert all(msgs[g].props.opacity < 0.5 for g in ghosts)
    np.testing.assert_allclose(tab.nodes["/robot/ghosts/step_0"].position, cell.items[0].position + cell.assembly)
    bricks = [k for k in tab.nodes if k.startswith("/robot/bricks/")]
    assert len(bricks) == 2 * len(short_scene.bricks)  # the target in the Detection Area and the tray
    for k, h in enumerate(cell.target_handles):  # the cell is drawn so that its target stands on the scene
        world = np.asarray(tab.root.position) + tab.nodes[f"/robot/bricks/{h}"].position
        np.testing.assert_allclose(world, short_scene.bricks[k].position, atol=1e-3)
    assert sum(k.startswith("/robot/arm/") for k in msgs) >= 12  # the links' visual meshes
    frame = cell.frame()
    np.testing.assert_allclose(tab.arm_nodes[0].position, cell.arm.base, atol=1e-6)  # base frame, not its COM
    for k in range(1, 13):
        np.testing.assert_allclose(tab.arm_nodes[k].position, frame.link_positions[k], atol=1e-5)
        np.testing.assert_allclose(quat_to_matrix(tab.arm_nodes[k].wxyz), quat_to_matrix(frame.link_quaternions[k]),
                                   atol=1e-5)


def test_next_executes_one_step_moves_the_arm_in_place_and_shows_the_verdict(tab):
    before = _link_poses(tab)
    handles = list(tab.arm_nodes)
    added = []
    add = tab.server.scene.add_mesh_simple
    tab.server.scene.add_mesh_simple = lambda name, *a, **k: (added.append(name), add(name, *a, **k))[1]
    seen = []
    stream = tab._stream
    tab._stream = lambda frame: (stream(frame), seen.append(_link_poses(tab)))
    try:
        tab.next()
        tab.wait()
    finally:
        del tab.server.scene.add_mesh_simple, tab._stream
    assert tab.step == 1 and tab.cell.verdicts[0].ok, tab.cell.verdicts[0].message()
    assert "✓ step 0" in tab.gui_verdict.content and "placed" in tab.gui_verdict.content
    assert tab.gui_step.value == 1 and "frames/s" in tab.gui_summary.content
    assert len(tab.frame_times) >= 5 and tab.fps() > 0
    assert not [n for n in added if n.startswith("/robot/arm")]  # moved, never re-added
    assert tab.arm_nodes == handles
    travel = max(np.abs(s - before)[:, :3].max() for s in seen)
    assert travel > 5.0  # the hand went to the tray and to the Assembly Area (units)
    assert len({s.tobytes() for s in seen}) > 10  # and was streamed on its way, not only at the end
    assert "/robot/ghosts/step_0" not in tab.nodes and "/robot/ghosts/step_1" in tab.nodes
    built = tab.cell.built[0]
    pos, _ = tab.cell.brick_pose(built)
    np.testing.assert_allclose(tab.nodes[f"/robot/bricks/{built}"].position, pos, atol=1e-3)


def test_previous_goes_back_and_play_reaches_the_end(tab):
    tab.next()
    tab.wait()
    tab.prev()
    tab.wait()
    assert tab.step == 0 and "nothing built yet" in tab.gui_verdict.content
    assert "/robot/ghosts/step_0" in tab.nodes
    tab.play()
    tab.wait()
    assert tab.step == 2 and "at the end" in tab.gui_summary.content
    assert "2/2 steps ok" in tab.gui_summary.content and "the target is rebuilt" in tab.gui_summary.content


def test_a_predicted_brick_the_tray_lacks_fails_as_no_brick_and_is_shown(short_scene):
    import viser

    from tests.fixtures.rendered import noisy_prediction
    from viewers.playback_tab import FAIL_RGB

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    pred = noisy_prediction(short_scene, wrong=(0, 1))  # every brick gets a texture the tray does not hold
    t = RobotTab(server, lambda: (short_scene, pred, load_library(short_scene.library)))
    try:
        t.gui_sequence.value = "predicted"
        t.next()
        t.wait()
        v = t.cell.verdicts[0]
        assert t.step == 1 and v.cause == "no_brick" and not v.picked
        assert "✗ step 0" in t.gui_verdict.content and "first failure: step 0, no_brick" in t.gui_verdict.content
        assert buffered(server, _messages.MeshMessage)["/robot/ghosts/step_0"].props.color == FAIL_RGB
    finally:
        t.stop()
        server.stop()


def test_a_missing_sequence_is_reported_not_fatal(tab):
    tab.gui_sequence.value = "predicted"  # this source has no prediction
    tab.wait()
    assert tab.cell is None and "No prediction" in tab.gui_verdict.content
    tab.next()
    tab.wait()
    assert tab.step == 0


def test_the_inspector_tab_hides_its_layers_and_a_scene_switch_stops_the_running_step(inspector):
    tab = inspector.robot
    assert isinstance(tab, RobotTab)
    labels = [m.props._tab_labels for m in buffered(inspector, _messages.GuiTabGroupMessage).values()]
    assert any("Robot" in ls and "Playback" in ls for ls in labels)
    tab.gui_speed.value = 0.25  # slow: the step is still running when the scene switches
    try:
        tab.next()
        wait_until(lambda: tab.phase, timeout_s=60, what="the arm starting its step")
        assert not inspector.layer_visible("predicted")  # the inspector's own layers make room
        first, t0 = tab.cell, time.perf_counter()
        inspector.show(1)
        assert time.perf_counter() - t0 < 3.0  # the UI does not wait for the robot's thread
        tab.wait()
        assert time.perf_counter() - t0 < 8.0  # abandoned: at speed 0.25 the step alone lasts over 10 s
        assert tab.cell is not first and tab.cell.scene is inspector.cur.scene
        assert tab.step == 0 and not tab.phase and "nothing built yet" in tab.gui_verdict.content
    finally:
        tab.stop()
