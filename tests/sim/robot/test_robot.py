"""The robot cell (issue #14): a Franka Panda builds scenes from instructions, and says why a step fails."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.library import load_library
from core_model.scene import load_scene
from core_model.sim.player import Item, truth_sequence
from core_model.sim.robot.assemble import assemble_scene
from core_model.sim.robot.cell import Cell, CellParams
from core_model.sim.robot.scale import DENSITY, GRAVITY, METRES_PER_UNIT

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"


@pytest.fixture(scope="module")
def clevr():
    return load_library("clevr")


def _cube(lib, position, yaw=0.3, texture="red") -> Item:
    return Item(0, "cube", texture, np.asarray(position, float), quat_from_yaw(yaw))


def test_physical_scale_is_consistent():
    assert METRES_PER_UNIT == pytest.approx(0.03)
    assert GRAVITY == pytest.approx(9.81 / 0.03)
    assert DENSITY * 1.0 == pytest.approx(1050 * 0.03 ** 3)  # a CLEVR cube of 3 cm weighs 28 g


def test_a_bundled_clevr_scene_is_built_from_its_true_sequence(clevr):
    scene = load_scene(SAMPLES / "clevr" / "scene_000004")
    report = assemble_scene(scene, clevr, "truth")
    assert report["first_failure"] is None, report["first_failure"]
    assert report["steps_ok"] == report["num_steps"] == len(scene.bricks)
    assert report["replica"]["standing"] and report["replica"]["matching"]
    assert report["success"]
    assert all(s["picked"] and s["carried"] and s["placed"] and s["standing"] for s in report["steps"])
    json.dumps(report, default=float)  # serialisable once numpy values are converted


def test_a_bundled_lego_scene_is_built_with_stud_connections():
    lego = load_library("lego")
    scene = load_scene(SAMPLES / "lego" / "scene_000002")
    report = assemble_scene(scene, lego, "truth")
    assert report["success"], report["first_failure"]
    assert report["steps_ok"] == len(scene.bricks)
    assert all(s["connected_to"] for s in report["steps"])  # every brick plugged onto studs (or the baseplate)
    assert all(s["position_error"] < 0.05 for s in report["steps"])  # snapped onto the stud grid


def test_a_wrong_shape_is_reported_as_no_such_brick(clevr):
    scene = load_scene(SAMPLES / "clevr" / "scene_000004")
    present = {b.shape for b in scene.bricks}
    wrong = next(s for s in clevr.shapes if s not in present)
    item = truth_sequence(scene)[0]
    item.shape = wrong
    with Cell(clevr, [item], scene=scene) as cell:
        tray_before = cell.world.poses()[0].copy()
        v = cell.forward()
        assert v.cause == "no_brick" and wrong in v.detail and "Brick Library" in v.detail
        assert not v.picked and v.physics_steps == 0
        assert np.array_equal(cell.world.poses()[0], tray_before)
    item.shape = "no_such_shape"
    with Cell(clevr, [item], scene=scene) as cell:
        v = cell.forward()
        assert v.cause == "no_brick" and "not in the clevr library" in v.detail


def test_a_pose_that_cannot_be_built_is_reported_and_not_attempted(clevr):
    """NaN, out-of-bounds and zero-rotation instructions get a bad_pose verdict with the player's reason
    (core_model.sim.player.invalid_pose), in the planned order too, and the arm never moves."""
    items = [_cube(clevr, (np.nan, 0.0, 0.5)), _cube(clevr, (1e9, 0.0, 0.5)), _cube(clevr, (0.0, 0.0, 0.5))]
    items[2].quaternion = np.zeros(4)
    with Cell(clevr, items) as cell:
        joints = cell.arm.joints()
        details = []
        while (v := cell.forward()) is not None:
            assert v.cause == "bad_pose" and not v.picked and v.physics_steps == 0
            details.append(v.detail)
        assert np.array_equal(cell.arm.joints(), joints)
    assert sorted(details) == sorted(["position or rotation is not finite (NaN/inf)",
                                      "position [1000000000.0, 0.0, 0.5] is beyond ±100", "rotation quaternion is zero"])


def test_an_unreachable_pose_is_reported_and_not_attempted(clevr):
    with Cell(clevr, [_cube(clevr, (60.0, 0.0, 0.5))]) as cell:  # 1.8 m from the Assembly Area
        joints = cell.arm.joints()
        bricks = cell.world.poses()[0].copy()
        v = cell.forward()
        assert v.cause == "unreachable" and "out of reach" in v.detail
        assert v.physics_steps == 0 and not v.picked
        assert np.array_equal(cell.arm.joints(), joints)  # the arm never moved
        assert np.array_equal(cell.world.poses()[0], bricks)


def test_a_brick_released_in_the_air_falls_and_the_verdict_catches_it(clevr):
    with Cell(clevr, [_cube(clevr, (0.0, 0.0, 3.0))]) as cell:
        v = cell.forward()
        assert v.picked and v.carried  # the motion went through ...
        assert not v.placed and v.cause == "fell"  # ... but nothing holds the brick up there
        assert v.drop == pytest.approx(2.5, abs=0.2)


def test_the_cell_steps_streams_frames_and_goes_back(clevr):
    items = [_cube(clevr, (0.0, 0.0, 0.5), texture="red"), _cube(clevr, (0.0, 0.0, 1.5), 0.6, texture="blue")]
    frames = []
    with Cell(clevr, items) as cell:
        start = cell.frame()
        assert start.link_positions.shape == (13, 3) and start.arm_joints.shape == (9,)
        assert start.roles == ["tray", "tray"]
        v0 = cell.forward(lambda c, phase: frames.append(c.frame()))
        assert v0.ok, v0.message()
        phases = {f.phase for f in frames}
        assert {"approach", "grasp", "lift", "carry", "place", "release", "retreat", "settle"} <= phases
        assert len(frames) / frames[-1].sim_time_s >= 20  # frames per simulated second
        after_one = cell.frame()
        assert after_one.roles.count("built") == 1
        v1 = cell.forward()
        assert v1.ok, v1.message()
        cell.goto(1)  # back: the saved state after one step, exactly
        again = cell.frame()
        assert cell.current == 1 and again.roles == after_one.roles
        np.testing.assert_allclose(again.positions, after_one.positions, atol=1e-9)
        cell.goto(0)
        np.testing.assert_allclose(cell.frame().positions, start.positions, atol=1e-9)
        assert cell.verdicts == [] and cell.built == []


def test_the_tray_leaves_every_grasp_clear_of_the_neighbouring_bricks(clevr):
    """The Brick Library of CLEVR 7601 scene_000011: 2 units between a pillar and a slab let the slab's end
    grasp (its hand spans 3.5 units each way along the row) knock the pillar over; every open hand of
    every grasp of every tray brick now keeps off the other bricks, and bricks without such a conflict
    keep the plain spacing (tray_gap)."""
    from core_model.sim.robot.cell import CellLayout, tray_layout
    from core_model.sim.robot.motion import boxes_overlap, grasp_heights, grasp_options, placed_hand_boxes

    hand = {"max_opening": 8 / 3, "margin": 0.25, "tip_below": 0.25}
    bricks = [("cube", "red")] * 5 + [("pillar", "blue"), ("slab", "red"), ("slab", "blue"), ("plate", "red"),
                                      ("prism", "red")]
    slots = tray_layout(clevr, bricks, CellLayout(), **hand)
    bodies = []
    for shape, _, centre, yaw in slots:
        size = np.asarray(clevr.shapes[shape].size, float)
        half = (size[[1, 0, 2]] if yaw else size) / 2
        bodies.append((centre - half, centre + half))
    for k, (shape, _, centre, yaw) in enumerate(slots):
        s = clevr.shapes[shape]
        for opt in grasp_options(s, hand["max_opening"], hand["margin"]):
            for gz in grasp_heights(s):
                boxes = placed_hand_boxes(centre, yaw, opt, gz, hand["margin"], hand["tip_below"])
                others = bodies[:k] + bodies[k + 1:]
                assert boxes_overlap(boxes, others) == 0, (shape, opt, gz)
    cubes = [centre for shape, _, centre, _ in slots if shape == "cube"]
    assert np.allclose(np.diff([c[0] for c in cubes]), 1.0 + CellLayout().tray_gap)


def test_a_brick_held_at_its_end_is_aimed_again_after_the_carry():
    """LEGO 7901 scene_000013, reduced to two bricks: a 2x4 brick set flush beside a 2x3 one (0.025 units of
    play between them) can only be held 0.6 units from its end (fingers across it at the centre would enter
    the 2x3). The carry's turn moves the brick in the hand by 0.05 units or more and turns it by a degree,
    which put its far end onto the 2x3's edge: it ended 0.5 units up, turned 39 degrees. The descent is now
    aimed again at where the brick sits in the hand after the carry."""
    lego = load_library("lego")
    items = [Item(0, "brick_2x3", "yellow", np.array([-2.0, 2.5, 0.6]), quat_from_yaw(np.pi)),
             Item(1, "brick_2x4", "white", np.array([0.0, 1.0, 0.6]), quat_from_yaw(0.0))]
    with Cell(lego, items, CellParams(order="given")) as cell:
        assert cell.forward().ok
        v = cell.forward()
        assert v.slip > 2 * cell.params.lego_play  # the brick did move in the hand: the case this is about
        assert v.ok, v.message()
        assert v.position_error < 0.05 and v.connected_to == [-1]


def test_a_wrist_left_at_its_limit_takes_the_brick_with_the_hand_turned_half_a_turn():
    """The Panda's last joint turns +-2.97 rad. Left at -2.9 by the previous step (LEGO 7511 scene_000007,
    7701 scene_000011), the hand cannot turn to the yaw nearest the base-to-brick direction on its way to the
    tray; the other yaw, half a turn away, is the same grasp with the fingers swapped, and is taken."""
    lego = load_library("lego")
    items = [Item(0, "brick_1x2", "red", np.array([0.5, 0.0, 0.6]), quat_from_yaw(0.0))]
    with Cell(lego, items) as cell:
        q = cell.arm.rest.copy()
        q[6] = -2.9
        cell.arm.reset(q)
        cell.world.step(1)
        v = cell.forward()
        assert v.ok, v.message()
        # the hand went half a turn from the yaw tried first, which is out of reach from there
        from core_model.sim.robot.execute import StepRunner, _near
        cell.goto(0)
        cell.arm.reset(q)
        runner = StepRunner(cell, 0, items[0], None)
        assert runner.prepare()
        plan, b_pos = runner._prepared["plan"], runner._prepared["b_pos"]
        yaw = _near(plan["option"].hand_yaw(plan["brick_yaw"]), np.arctan2(b_pos[1], b_pos[0]), np.pi)
        assert abs(np.remainder(plan["pick_yaw"] - yaw, 2 * np.pi) - np.pi) < 1e-6
        first = runner._plan_yaw(plan["option"], plan["rotation"], b_pos, plan["brick_yaw"],
                                 runner._prepared["target_pos"], plan["grasp_z"], plan["safe"], yaw)
        assert not first["ok"] and "out of reach" in first["why"]
