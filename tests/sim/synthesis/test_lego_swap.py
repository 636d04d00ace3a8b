"""LEGO moves of a column (core_model/sim/synthesis/lego.py): the height swap (a brick under a plate read as
a plate under a brick keeps the tower's height, so no move of one brick mends it: the thin one grown lifts
the other off the photos) and the repartition (a column split again into the bricks and plates of its
footprints, its bottom and top kept). On a bundled LEGO scene whose truth is known."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from core_model.sim.synthesis import lego
from core_model.sim.synthesis.search import refine_prediction
from tests.sim.synthesis.test_lego_moves import _ambiguous, as_prediction, has, mistaken, open_world, search_of
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "lego" / "scene_000002"
LOWER, UPPER = 3, 5  # brick_2x3 (z 1.6..2.8) and the plate_1x1 on it (2.8..3.2), nothing else on the brick


def swapped(scene, lib):
    """The truth as a confident network gives it, with the lower brick read as a plate_2x3 and the plate on
    it as a brick_1x1 whose top is the plate's (each with the true shape a close second)."""
    bricks = [network_brick(scene, lib, j) for j in range(len(scene.bricks))]
    lo, up = scene.bricks[LOWER], scene.bricks[UPPER]
    assert (lo.shape, up.shape) == ("brick_2x3", "plate_1x1") and (LOWER, UPPER) in scene.edges
    bottom = lo.position[2] - 0.6
    bricks[LOWER] = _ambiguous(bricks[LOWER], lib, "plate_2x3", "brick_2x3", [*lo.position[:2], bottom + 0.2])
    bricks[UPPER] = _ambiguous(bricks[UPPER], lib, "brick_1x1", "plate_1x1", [*up.position[:2], bottom + 1.0])
    return as_prediction(scene, bricks)


@pytest.fixture(scope="module")
def world():
    yield from open_world(SCENE)


def test_the_swap_trades_the_heights_back(world):
    scene, lib, labels = world
    s = search_of(swapped(scene, lib), scene, lib, labels)
    assert not has(s.cur, scene, LOWER) and not has(s.cur, scene, UPPER)
    before = s.cur_cost
    assert lego.swap_heights(s) == 1
    assert has(s.cur, scene, LOWER) and has(s.cur, scene, UPPER) and len(s.cur) == len(scene.bricks)
    assert s.cur_cost < before


def test_the_refinement_mends_the_pair_only_with_a_move_of_the_column(world, monkeypatch):
    """The swap mends it alone (the repartition, which also tries the swap, and the absorption, which grows the
    plate through the brick on it, off); without them the pair is a local minimum of every other move."""
    scene, lib, _ = world
    pred = swapped(scene, lib)
    assert has(refine_prediction(pred, scene, lib).bricks, scene, LOWER)
    monkeypatch.setattr(lego, "repartition", lambda s: 0)
    monkeypatch.setattr(lego, "absorb_bricks", lambda s: 0)
    refined = refine_prediction(pred, scene, lib)
    assert has(refined.bricks, scene, LOWER) and has(refined.bricks, scene, UPPER)
    assert len(refined.bricks) == len(scene.bricks)
    monkeypatch.setattr(lego, "swap_heights", lambda s: 0)
    without = refine_prediction(pred, scene, lib)
    assert not (has(without.bricks, scene, LOWER) and has(without.bricks, scene, UPPER))


def three_plates(scene, lib):
    """The truth as a confident network gives it, with the lower brick (orange brick_2x3) read as three
    orange plate_2x3 stacked, the middle one white (so no absorption of plates of one colour mends it)."""
    lo = scene.bricks[LOWER]
    bottom = lo.position[2] - 0.6
    pred = mistaken(scene, lib, LOWER, [("plate_2x3", [*lo.position[:2], bottom + 0.2 + 0.4 * k]) for k in range(3)])
    plates = [k for k, b in enumerate(pred.bricks) if b.shape == "plate_2x3"]
    middle = max(plates, key=lambda k: -abs(pred.bricks[k].position[2] - lo.position[2]))
    pred.bricks[middle] = dataclasses.replace(pred.bricks[middle], texture="white")
    return pred


def test_a_column_split_again_rebuilds_the_brick(world):
    scene, lib, labels = world
    s = search_of(three_plates(scene, lib), scene, lib, labels)
    assert len(s.cur) == len(scene.bricks) + 2 and not has(s.cur, scene, LOWER) and has(s.cur, scene, UPPER)
    before = s.cur_cost
    assert lego.repartition(s) >= 1
    assert has(s.cur, scene, LOWER) and has(s.cur, scene, UPPER) and len(s.cur) == len(scene.bricks)
    assert s.cur_cost < before


def test_the_refinement_rebuilds_the_brick_read_as_plates_of_two_colours(world):
    scene, lib, _ = world
    refined = refine_prediction(three_plates(scene, lib), scene, lib)
    assert has(refined.bricks, scene, LOWER) and has(refined.bricks, scene, UPPER)
    assert len(refined.bricks) == len(scene.bricks)


def test_the_absorption_takes_the_place_of_plates_of_two_colours(world):
    """A brick at the bottom plate's place that the plates above it, one of another colour, make way for: the
    absorption of bricks of any colour (on LEGO validation scenes most extra bricks were of this kind)."""
    scene, lib, labels = world
    s = search_of(three_plates(scene, lib), scene, lib, labels)
    s.p = dataclasses.replace(s.p, absorb_any=False)  # the rule before: a taller brick, bricks of its colour
    assert lego.absorb_bricks(s) == 0
    s.p = dataclasses.replace(s.p, absorb_any=True)
    before = s.cur_cost
    assert lego.absorb_bricks(s) >= 1
    assert has(s.cur, scene, LOWER) and has(s.cur, scene, UPPER) and len(s.cur) == len(scene.bricks)
    assert s.cur_cost < before
