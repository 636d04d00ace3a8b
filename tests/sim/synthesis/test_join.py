"""CLEVR's side-by-side join (core_model/sim/synthesis/stacks.py, join_sides), on a bundled CLEVR scene whose
truth is known: a plate read as two slabs side by side becomes the plate again, by the move alone and in the
whole refinement (not without the move); bricks of other heights, or apart, are never joined."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from core_model.sim.synthesis import stacks
from core_model.sim.synthesis.scene_moves import remove_bricks
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_lego_moves import has, mistaken, open_world, search_of

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000003"
PLATE = 4  # plate purple at (2.21, -0.32, 0.25), nothing on it, seen in every view


def halves(scene, gap: float = 0.0) -> list[tuple[str, list[float]]]:
    """The plate as two slabs side by side (each 2 x 1: the plate cut across its second axis), ``gap`` apart."""
    t = scene.bricks[PLATE]
    across = np.array([-math.sin(t.yaw), math.cos(t.yaw), 0.0]) * (0.5 + gap / 2)
    return [("slab", list(t.position + across)), ("slab", list(t.position - across))]


@pytest.fixture(scope="module")
def world():
    yield from open_world(SCENE, {PLATE: "plate"})


def test_the_move_rebuilds_the_plate(world):
    scene, lib, labels = world
    s = search_of(mistaken(scene, lib, PLATE, halves(scene, 0.1)), scene, lib, labels)
    assert len(s.cur) == len(scene.bricks) + 1 and not has(s.cur, scene, PLATE)
    before = s.cur_cost
    stacks.join_sides(s, remove_bricks)
    assert len(s.cur) == len(scene.bricks)
    t = scene.bricks[PLATE]
    plates = [b for b in s.cur if b.shape == "plate" and b.texture == t.texture
              and np.linalg.norm(b.position - t.position) < 0.1]
    assert len(plates) == 1 and s.cur_cost < before


def test_only_bricks_of_one_height_side_by_side_are_joined(world):
    scene, lib, labels = world
    s = search_of(mistaken(scene, lib, PLATE, halves(scene)), scene, lib, labels)
    a, b = (i for i, x in enumerate(s.cur) if x.shape == "slab" and x.texture == scene.bricks[PLATE].texture)
    assert {c.shape for c in stacks.joined(s, a, b)} == {"plate"}  # 2 + 2: only the plate is 2 x 2, half a unit tall
    slab = s.cur[b]
    for other in (slab.moved(shape="cube", position=[*slab.position[:2], 0.5]),  # another height
                  slab.moved(position=slab.position + [3.0, 0.0, 0.0])):  # apart
        s.cur = [other if k == b else x for k, x in enumerate(s.cur)]
        assert stacks.joined(s, a, b) == []
    s.p = dataclasses.replace(s.p, join=False)
    assert stacks.join_sides(s, remove_bricks) == []


@pytest.mark.parametrize("join", [True, False], ids=["joined", "move off"])
def test_the_refinement_rebuilds_the_plate(world, join):
    scene, lib, _ = world
    refined = refine_prediction(mistaken(scene, lib, PLATE, halves(scene, 0.1)), scene, lib,
                                params=RefineParams(join=join))
    t = scene.bricks[PLATE]
    rebuilt = len(refined.bricks) == len(scene.bricks) and any(
        b.shape == "plate" and b.texture == t.texture and np.linalg.norm(b.position - t.position) < 0.1
        for b in refined.bricks)
    assert rebuilt == join


def test_the_record_lists_the_slab_joined_away(world):
    """Every network brick is either a refined brick's source or in the record's ``removed``, once: the slab
    whose source the joined plate does not keep is listed as removed."""
    scene, lib, _ = world
    pred = mistaken(scene, lib, PLATE, halves(scene, 0.1))
    rec = refine_prediction(pred, scene, lib).refinement
    kept = [r["source"] for r in rec["bricks"] if r["source"] >= 0]
    gone = [r["source"] for r in rec["removed"]]
    assert sorted(kept + gone) == list(range(len(pred.bricks)))
    slabs = [i for i, b in enumerate(pred.bricks) if b.shape == "slab" and b.texture == scene.bricks[PLATE].texture]
    assert len(set(slabs) & set(gone)) == 1
