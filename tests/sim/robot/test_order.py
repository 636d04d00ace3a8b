"""The robot cell's build order (core_model/sim/robot/order.py): a linear extension of the instructions'
support DAG that the hand can execute; the report stays per instruction step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.graph import is_valid_order
from core_model.library import load_library
from core_model.scene import load_scene
from core_model.sim.player import Item, truth_sequence
from core_model.sim.robot.assemble import assemble_scene
from core_model.sim.robot.cell import Cell, CellParams
from core_model.sim.robot.order import Solid, planned_order, precedence_edges

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"
HAND = {"max_opening": 8 / 3, "margin": 0.25, "tip_below": 0.25}  # the Panda at 0.03 m per unit


def _item(k: int, shape: str, xyz, yaw: float = 0.0, texture: str = "red") -> Item:
    return Item(k, shape, texture, np.asarray(xyz, float), quat_from_yaw(yaw))


def _boxed_in_cube() -> list[Item]:
    """A cube given last between two pillars standing 0.03 units from it (0.9 mm): one beside its -x face,
    one beside its +y face, so the fingers meet a pillar along either axis of the cube."""
    return [_item(0, "pillar", (0.0, 0.0, 1.0), texture="blue"), _item(1, "pillar", (1.03, 1.03, 1.0), texture="green"),
            _item(2, "cube", (1.03, 0.0, 0.5))]


def test_the_planned_order_is_a_linear_extension_of_the_support_graph():
    for kind, name in (("clevr", "scene_000004"), ("clevr", "scene_000007"), ("lego", "scene_000002")):
        scene = load_scene(SAMPLES / kind / name)
        lib = load_library(kind)
        items = truth_sequence(scene)
        at = {it.source: k for k, it in enumerate(items)}
        edges = [(at[a], at[b]) for a, b in scene.edges]
        order = planned_order(items, lib, given_edges=edges, **HAND)
        assert is_valid_order(len(items), edges, order), (name, order)
        assert is_valid_order(len(items), precedence_edges(items, lib, edges), order)


def test_the_given_order_is_kept_where_the_hand_can_execute_it():
    lib = load_library("clevr")
    apart = [_item(k, "cube", (3.0 * k, 0.0, 0.5)) for k in range(4)] + [_item(4, "cube", (0.0, 0.0, 1.5))]
    assert planned_order(apart, lib, **HAND) == [0, 1, 2, 3, 4]


def test_a_brick_boxed_in_by_taller_neighbours_goes_first():
    lib = load_library("clevr")
    assert planned_order(_boxed_in_cube(), lib, **HAND) == [2, 0, 1]


def test_a_brick_under_an_overhang_goes_before_the_overhang():
    lego = load_library("lego")
    items = [_item(0, "brick_2x2", (0.0, 0.0, 0.6)),  # the pier
             _item(1, "plate_2x4", (1.0, 0.0, 1.4), yaw=np.pi / 2),  # on it, reaching over x = 1..3
             _item(2, "plate_2x2", (2.0, 0.0, 0.2))]  # on the ground under the overhang, given after it
    assert (2, 1) in precedence_edges(items, lego)  # not a support edge: the plate does not reach the overhang
    assert planned_order(items, lego, **HAND) == [0, 2, 1]


def test_solid_is_exact_for_a_turned_cube():
    cube = Solid(_item(0, "cube", (0.0, 0.0, 0.5), yaw=0.3), load_library("clevr"))
    # the face at x' = 0.5 crosses y = 0 at x = 0.5 / cos 0.3 = 0.523; the corner region near (0.6, 0.6) is outside
    assert cube.hits(np.array([0.5, -0.1, 0.0]), np.array([1.0, 0.1, 1.0]))
    assert not cube.hits(np.array([0.6, 0.6, 0.0]), np.array([1.0, 1.0, 1.0]))
    assert not cube.hits(np.array([0.6, -0.1, 0.0]), np.array([1.0, 0.1, 1.0]))  # 0.554 at y = -0.1


def test_a_boxed_in_cube_is_built_in_the_planned_order_not_the_given_one():
    lib = load_library("clevr")
    with Cell(lib, _boxed_in_cube(), CellParams(order="given")) as cell:
        cell.goto(3)
        given = cell.verdicts[-1]
        assert given.step == 2 and given.cause == "collided", given.message()  # the fingers meet a pillar
    with Cell(lib, _boxed_in_cube()) as cell:
        assert cell.order == [2, 0, 1]
        cell.goto(3)
        assert [v.step for v in cell.verdicts] == [2, 0, 1]
        assert all(v.ok for v in cell.verdicts), [v.message() for v in cell.verdicts]
        assert cell.verdict_of(2) is cell.verdicts[0]


def test_the_report_is_per_instruction_step_with_the_executed_order():
    scene = load_scene(SAMPLES / "clevr" / "scene_000004")
    lib = load_library("clevr")
    planned = assemble_scene(scene, lib, "truth")
    assert planned["order"] == "planned" and sorted(planned["executed_order"]) == list(range(len(scene.bricks)))
    assert [s["step"] for s in planned["steps"]] == list(range(len(scene.bricks)))
    given = assemble_scene(scene, lib, "truth", CellParams(order="given"))
    assert given["executed_order"] == list(range(len(scene.bricks)))
    with pytest.raises(ValueError, match="order"):
        Cell(lib, truth_sequence(scene), CellParams(order="sideways")).order


def test_two_plates_side_by_side_the_second_let_go_above_the_first():
    """Two LEGO plates of one height, flush on the only axis the hand can close along (a 2x4 plate is too
    long across): whichever goes second has a finger over the first, so it is let go higher and seated."""
    lego = load_library("lego")
    items = [_item(0, "plate_1x4", (0.5, 0.0, 0.2), texture="white"), _item(1, "plate_2x4", (2.0, 0.0, 0.2))]
    with Cell(lego, items) as cell:
        cell.goto(2)
        first, second = cell.verdicts
        assert first.ok and second.ok, [v.message() for v in cell.verdicts]
        assert first.let_go_above == pytest.approx(cell.params.release_gap)
        assert 0.3 < second.let_go_above <= cell.params.max_drop + cell.params.release_gap
        assert second.connected_to and second.position_error < 0.05  # seated on the ground's studs


def test_a_step_the_twin_finds_too_close_is_put_off_for_a_ready_one(monkeypatch):
    """Forward: when every planned path of the next step comes too close to the structure in the twin, the
    next step whose supports are built and whose path is clear goes first; a brick never before its support."""
    from core_model.sim.robot import execute

    real = execute.StepRunner.prepare
    monkeypatch.setattr(execute.StepRunner, "prepare", lambda self: real(self) and self.s != 0)  # step 0: too close
    lib = load_library("clevr")
    apart = [_item(0, "cube", (0.0, 0.0, 0.5)), _item(1, "cube", (3.0, 0.0, 0.5), texture="blue")]
    with Cell(lib, apart) as cell:
        cell.goto(2)
        assert cell.order == [1, 0] and [v.step for v in cell.verdicts] == [1, 0]
        assert all(v.ok for v in cell.verdicts), [v.message() for v in cell.verdicts]
    stacked = [_item(0, "cube", (0.0, 0.0, 0.5)), _item(1, "cube", (0.0, 0.0, 1.5), texture="blue")]
    with Cell(lib, stacked) as cell:
        cell.goto(1)
        assert cell.order == [0, 1] and cell.verdicts[0].step == 0  # the cube on top waits for its support
    with Cell(lib, apart, CellParams(defer=0)) as cell:
        cell.goto(1)
        assert cell.order == [0, 1]


def test_a_put_off_step_is_not_overtaken_by_a_brick_that_blocks_its_grasps(monkeypatch):
    """Forward: a step put off (here: always too close in the twin) lets a ready step go first only if that
    brick leaves its grasps as free as they are. The cube boxed in by two pillars goes before the second
    pillar, not after both (which left it no grasp: CLEVR 7601 scene_000011, where a slab beside a tower was
    put off until the tower above its neighbour stood, and the hand pressed on it with 14 N)."""
    from core_model.sim.robot import execute
    from core_model.sim.robot.order import grasp_blockers, grasp_level

    items = _boxed_in_cube()[2:] + _boxed_in_cube()[:2]  # the cube first, then the two pillars
    blockers = grasp_blockers(items, load_library("clevr"), clearance=0.1, **HAND)
    assert grasp_level(0, 0b000, blockers) == 0 and grasp_level(0, 0b110, blockers) == 2
    real = execute.StepRunner.prepare
    monkeypatch.setattr(execute.StepRunner, "prepare", lambda self: real(self) and self.s != 0)  # step 0: too close
    with Cell(load_library("clevr"), items) as cell:
        assert cell.order[0] == 0
        cell.goto(3)
        executed = [v.step for v in cell.verdicts]
        assert executed.index(0) < 2, executed  # never after both pillars
        assert all(v.ok for v in cell.verdicts), [v.message() for v in cell.verdicts]
