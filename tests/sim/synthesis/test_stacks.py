"""CLEVR's two-brick move (core_model/sim/synthesis/stacks.py), on a bundled CLEVR scene whose truth is known:
a pillar read as two stacked cubes becomes the pillar again, by the move alone and in the whole refinement;
bricks side by side, or a pair whose heights add up to no library shape, are never fused."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from core_model.sim.synthesis import stacks
from core_model.sim.synthesis.hypothesis import on_top
from core_model.sim.synthesis.scene_moves import remove_bricks
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_lego_moves import has, mistaken, open_world, search_of

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000006"
PILLAR = 1  # pillar stripes_gray at (-1.43, 1.48, 1.0): z in [0, 2)
CUBES = [("cube", [-1.43, 1.48, 0.5]), ("cube", [-1.43, 1.48, 1.5])]


def pillars(bricks, scene) -> list:
    """The bricks standing where the true pillar stands, as the pillar (within 0.1 world units)."""
    t = scene.bricks[PILLAR]
    return [b for b in bricks if b.shape == t.shape and b.texture == t.texture
            and np.linalg.norm(np.asarray(b.position, float) - t.position) < 0.1]


@pytest.fixture(scope="module")
def world():
    yield from open_world(SCENE, {PILLAR: "pillar"})


def test_the_move_rebuilds_the_pillar(world):
    scene, lib, labels = world
    s = search_of(mistaken(scene, lib, PILLAR, CUBES), scene, lib, labels)
    assert len(s.cur) == len(scene.bricks) + 1 and not has(s.cur, scene, PILLAR)
    before = s.cur_cost
    stacks.fuse_stacks(s, remove_bricks)
    assert len(s.cur) == len(scene.bricks)
    assert len(pillars(s.cur, scene)) == 1
    assert s.cur_cost < before


def test_only_a_brick_on_another_is_fused(world):
    scene, lib, labels = world
    side = [("cube", [-1.43, 1.48, 0.5]), ("cube", [-0.43, 1.48, 0.5])]
    s = search_of(mistaken(scene, lib, PILLAR, side), scene, lib, labels)
    a, b = (i for i, x in enumerate(s.cur) if x.shape == "cube" and abs(x.position[1] - 1.48) < 1e-6)
    assert b not in on_top(s.cur, lib, a) and a not in on_top(s.cur, lib, b)
    s = search_of(mistaken(scene, lib, PILLAR, CUBES), scene, lib, labels)
    lo, hi = sorted((i for i, x in enumerate(s.cur) if x.shape == "cube" and abs(x.position[1] - 1.48) < 1e-6),
                    key=lambda i: s.cur[i].position[2])
    assert hi in on_top(s.cur, lib, lo) and lo not in on_top(s.cur, lib, hi)
    assert {c.shape for c in stacks.fused(s, lo, hi)} == {"pillar"}  # 1 + 1: only the pillar is 2 tall
    s.p = dataclasses.replace(s.p, fuse_tol=0.0)
    assert stacks.fuse_stacks(s, remove_bricks) == [] and len(s.cur) == len(scene.bricks) + 1


@pytest.mark.parametrize("fuse_tol", [RefineParams().fuse_tol, 0.0], ids=["fused", "move off"])
def test_the_refinement_rebuilds_the_pillar(world, fuse_tol):
    scene, lib, _ = world
    refined = refine_prediction(mistaken(scene, lib, PILLAR, CUBES), scene, lib,
                                params=RefineParams(fuse_tol=fuse_tol))
    rebuilt = len(refined.bricks) == len(scene.bricks) and len(pillars(refined.bricks, scene)) == 1
    assert rebuilt == (fuse_tol > 0)
