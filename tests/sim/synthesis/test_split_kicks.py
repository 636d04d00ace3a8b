"""CLEVR split kicks (core_model/sim/synthesis/stacks.py ``split_trials``, kicks.py): a brick read where two
stacked ones lie (a pillar where two cubes stand) is split again into two, each then turned and coloured.

The scene is the bundled CLEVR scene_000007 with its marble pillar (z 3 to 5, a cube on it) rebuilt as two
cubes: a marble one at the pillar's bottom, at its yaw, and a yellow one on it turned 25 degrees, rendered
by the simulator as the generators render. The network reads the pillar: one brick where two lie, the
count one short."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.library import load_library
from core_model.metrics import per_scene_metrics
from core_model.scene import Brick, load_scene, save_scene
from core_model.sim.synthesis import stacks
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from core_model.sim.visibility import visibility
from core_model.sim.world import BrickWorld
from tests.sim.synthesis.test_lego_moves import as_prediction, search_of
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000007"
PILLAR = 2  # pillar marble_cyan, z 3 to 5, a green cube on it
LOWER, UPPER = 2, 5  # the two cubes in the rebuilt scene: the lower one in the pillar's place, the upper last


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """(scene with two cubes where the pillar stood, library, the pillar as the network reads it)."""
    base = load_scene(SCENE)
    lib = load_library(base.library)
    p = base.bricks[PILLAR]
    assert p.shape == "pillar" and abs(p.position[2] - 4.0) < 0.05
    bricks = [dataclasses.replace(b) for b in base.bricks]
    bottom = p.position[2] - 1.0
    lower = dataclasses.replace(p, shape="cube", position=np.array([*p.position[:2], bottom + 0.5]))
    yaw = p.yaw + math.radians(25.0)
    upper = dataclasses.replace(p, shape="cube", texture="yellow", position=np.array([*p.position[:2], bottom + 1.5]),
                                yaw=yaw, quaternion=quat_from_yaw(yaw))
    bricks[LOWER] = lower
    bricks.append(upper)
    with BrickWorld(lib) as w:
        for b in bricks:
            w.add_brick(lib.shapes[b.shape], lib.textures[b.texture], b.position, b.quaternion, fixed=True)
        images, masks = w.render(base.cameras)
        pixels, frac = visibility(w, base.cameras, masks)
    for i, b in enumerate(bricks):
        bricks[i] = dataclasses.replace(b, keypoints=np.stack([c.project(b.position)[0, :2] for c in base.cameras]),
                                        visible_pixels=pixels[i], visible_fraction=frac[i])
    scene = dataclasses.replace(base, bricks=bricks, edges=[], order=list(range(len(bricks))))
    folder = save_scene(scene, tmp_path_factory.mktemp("split") / "scene", images=images,
                        masks=[m.astype(np.uint8) for m in masks])
    scene = load_scene(folder)
    read = [network_brick(scene, lib, t) for t in range(len(scene.bricks) - 1)]
    read[LOWER] = network_brick(base, lib, PILLAR)  # the pillar, where it stood, as the network saw it
    return scene, lib, as_prediction(scene, read)


def right(pred, scene, lib) -> list[bool]:
    m = per_scene_metrics(pred, scene, lib)
    return [bool(b["correct"]) for b in m["brick"]]


def test_split_trials_give_each_brick_as_two_stacked_ones(world):
    """Each brick as each pair of library shapes whose heights together are within ``fuse_tol`` of its own,
    stacked from its bottom at its x, y, yaw and texture; the lower keeps its network say, the upper is new;
    once per brick."""
    from core_model.sim.synthesis.labels import labeller

    scene, lib, pred = world
    labels = labeller(lib, RefineParams().labels)
    try:
        s = search_of(pred, scene, lib, labels)
        seen = {}
        made = stacks.split_trials(s, seen)
        pillar = next(b for b in s.cur if b.shape == "pillar")
        pairs = set()
        for bricks, mapping in made:
            assert len(bricks) == len(s.cur) + 1 and mapping == list(range(len(s.cur))) + [-1]
            changed = [k for k, b in enumerate(bricks[:-1]) if b is not s.cur[k]]
            assert len(changed) == 1
            old, lower, upper = s.cur[changed[0]], bricks[changed[0]], bricks[-1]
            h = lib.shapes[old.shape].height
            hl, hu = lib.shapes[lower.shape].height, lib.shapes[upper.shape].height
            assert abs(hl + hu - h) <= s.p.fuse_tol + 1e-9
            assert lower.position[2] - hl / 2 == pytest.approx(old.position[2] - h / 2)
            assert upper.position[2] - hu / 2 == pytest.approx(lower.position[2] + hl / 2)
            assert np.allclose(upper.position[:2], old.position[:2]) and upper.yaw == lower.yaw == old.yaw
            assert lower.texture == upper.texture == old.texture
            assert lower.source == old.source and s.net(upper).fallback == "synthesis_added"
            if old is pillar:
                pairs.add((lower.shape, upper.shape))
        assert ("cube", "cube") in pairs and ("cylinder", "cube") in pairs
        assert stacks.split_trials(s, seen) == []  # each brick once
    finally:
        labels.close()


def test_a_pillar_where_two_cubes_stand_is_split(world):
    """The refinement splits the pillar into the two cubes, the upper turned and yellow: every brick right;
    with ``kick_splits=0`` the pillar stays, the count one short."""
    scene, lib, pred = world
    assert not all(right(pred, scene, lib))
    refined = refine_prediction(pred, scene, lib, candidates=[])
    assert len(refined.bricks) == len(scene.bricks) and all(right(refined, scene, lib))
    off = refine_prediction(pred, scene, lib, candidates=[], params=RefineParams(kick_splits=0))
    assert len(off.bricks) == len(scene.bricks) - 1
