"""The last shape pass (RefineParams.last_shapes, :func:`.brick_moves.last_shapes`): at the very end every
brick's shape move runs once more on the final hypothesis, so a brick whose shape was judged beside
neighbours that later changed is judged again beside the ones that stay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.sim.synthesis import brick_moves
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_lego_moves import SPLIT, as_prediction, has, mistaken, open_world, search_of
from tests.sim.synthesis.test_search import network_brick

ROOT = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"
CUBE = 6  # clevr/scene_000004: a green cube standing alone, fully visible


@pytest.fixture(scope="module")
def lego_world():
    yield from open_world(ROOT / "lego" / "scene_000003")


@pytest.fixture(scope="module")
def clevr_world():
    yield from open_world(ROOT / "clevr" / "scene_000004")


def test_lego_pass_corrects_a_wrong_footprint_and_tries_every_brick(lego_world):
    scene, lib, labels = lego_world
    # the yellow 1x2 plate read as a 1x1 plate on one of its two cells (half a stud off)
    s = search_of(mistaken(scene, lib, SPLIT, [("plate_1x1", [0.5, 0.5, 1.4])]), scene, lib, labels)
    assert not has(s.cur, scene, SPLIT)
    before, tried = s.cur_cost, {}
    brick_moves.last_shapes(s, tried)
    assert has(s.cur, scene, SPLIT)
    assert s.cur_cost < before
    assert sorted(tried) == sorted(b.source for b in s.cur)  # every brick had its shape move
    assert all(t.get("shape", 0) > 0 for t in tried.values())


def test_clevr_pass_corrects_a_wrong_shape_and_turns_it(clevr_world):
    scene, lib, labels = clevr_world
    true = scene.bricks[CUBE]
    assert true.shape == "cube"
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    sp = np.full(len(lib.shapes), 0.02)
    sp[lib.shapes["cylinder"].index], sp[lib.shapes["cube"].index] = 0.55, 0.35
    bricks[CUBE] = bricks[CUBE].__class__(**{**bricks[CUBE].__dict__, "shape": "cylinder", "shape_probs": sp / sp.sum()})
    s = search_of(as_prediction(scene, bricks), scene, lib, labels)
    tried = {}
    brick_moves.last_shapes(s, tried)
    b = next(x for x in s.cur if x.source == CUBE)
    assert b.shape == "cube" and np.allclose(b.position, true.position, atol=1e-3)
    assert tried[CUBE].get("yaw", 0) > 0  # its shape changed: turned again


def test_refinement_runs_the_pass_only_when_asked(lego_world):
    scene, lib, labels = lego_world
    pred = mistaken(scene, lib, SPLIT, [("plate_1x1", [0.5, 0.5, 1.4])])
    shape_trials = {}
    for on in (False, True):
        out = refine_prediction(pred, scene, lib, params=RefineParams(last_shapes=on, physics=False), labeller=labels)
        shape_trials[on] = sum(r["moves_tried"].get("shape", 0) for r in out.refinement["bricks"])
        assert has(out.bricks, scene, SPLIT)
    assert shape_trials[True] > shape_trials[False]
