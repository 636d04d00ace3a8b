"""The last pass (RefineParams.last_pass, :func:`.brick_moves.last_pass`): at the very end every brick's
moves run once more on the final hypothesis (LEGO: the shape move; CLEVR: all the per-brick moves), so a
brick judged beside neighbours that later changed is judged again beside the ones that stay."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import yaw_error
from core_model.sim.synthesis import brick_moves
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_lego_moves import SPLIT, as_prediction, has, mistaken, open_world, search_of
from tests.sim.synthesis.test_search import network_brick

ROOT = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"
CUBE = 6  # clevr/scene_000004: a green cube standing alone, fully visible
SLAB = 3  # clevr/scene_000004: a grid_green slab on the red cube, a prism on it


@pytest.fixture(scope="module")
def lego_world():
    yield from open_world(ROOT / "lego" / "scene_000003")


@pytest.fixture(scope="module")
def clevr_world():
    yield from open_world(ROOT / "clevr" / "scene_000004", {CUBE: "cube", SLAB: "slab"})


def test_lego_pass_corrects_a_wrong_footprint_and_tries_every_brick(lego_world):
    scene, lib, labels = lego_world
    # the yellow 1x2 plate read as a 1x1 plate on one of its two cells (half a stud off)
    s = search_of(mistaken(scene, lib, SPLIT, [("plate_1x1", [0.5, 0.5, 1.4])]), scene, lib, labels)
    assert not has(s.cur, scene, SPLIT)
    before, tried = s.cur_cost, {}
    brick_moves.last_pass(s, tried)
    assert has(s.cur, scene, SPLIT)
    assert s.cur_cost < before
    assert sorted(tried) == sorted(b.source for b in s.cur)  # every brick had its shape move
    assert all(t.get("shape", 0) > 0 for t in tried.values())


def test_clevr_pass_corrects_a_wrong_shape_and_turns_it(clevr_world):
    scene, lib, labels = clevr_world
    true = scene.bricks[CUBE]
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    sp = np.full(len(lib.shapes), 0.02)
    sp[lib.shapes["cylinder"].index], sp[lib.shapes["cube"].index] = 0.55, 0.35
    bricks[CUBE] = bricks[CUBE].__class__(**{**bricks[CUBE].__dict__, "shape": "cylinder", "shape_probs": sp / sp.sum()})
    s = search_of(as_prediction(scene, bricks), scene, lib, labels)
    tried = {}
    brick_moves.last_pass(s, tried)
    b = next(x for x in s.cur if x.source == CUBE)
    assert b.shape == "cube" and np.allclose(b.position, true.position, atol=1e-3)
    assert tried[CUBE].get("yaw", 0) > 0


def test_clevr_pass_turns_and_walks_a_slab(clevr_world):
    """A slab read a quarter turn off and 0.25 aside, under the prism resting on it: the pass turns it and
    walks it back (a turn alone leaves it aside)."""
    scene, lib, labels = clevr_world
    true = scene.bricks[SLAB]
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    bricks[SLAB] = network_brick(scene, lib, SLAB, yaw=true.yaw + math.pi / 2, position=true.position + [0.25, 0.0, 0.0])
    s = search_of(as_prediction(scene, bricks), scene, lib, labels)
    before = s.cur_cost
    brick_moves.last_pass(s, {})
    b = next(x for x in s.cur if x.source == SLAB)
    assert math.degrees(yaw_error(b.yaw, true.yaw, lib.shapes["slab"].symmetry)) < 5.0
    assert np.linalg.norm(b.position[:2] - true.position[:2]) < 0.06
    assert s.cur_cost < before


def test_refinement_runs_the_pass_only_when_asked(lego_world):
    scene, lib, labels = lego_world
    pred = mistaken(scene, lib, SPLIT, [("plate_1x1", [0.5, 0.5, 1.4])])
    shape_trials = {}
    for on in (False, True):
        out = refine_prediction(pred, scene, lib, params=RefineParams(last_pass=on, physics=False), labeller=labels)
        shape_trials[on] = sum(r["moves_tried"].get("shape", 0) for r in out.refinement["bricks"])
        assert has(out.bricks, scene, SPLIT)
    assert shape_trials[True] > shape_trials[False]


TOP = 4  # lego/scene_000003: brick_1x2 red at (1.5, 1.0, 3.0), nothing on it


def test_the_removals_run_again_after_the_last_texture_fit_changes_a_brick(lego_world, monkeypatch):
    """The texture fit at the end may leave a brick redundant (its removal was judged beside a neighbour in a
    wrong colour, as on LEGO validation scenes where an extra plate outlived the fit), so a fit that changes
    any brick is followed by the removals and the pair moves. Here the last pass is made to leave the top
    brick in a wrong colour, which only the last fit mends."""
    from core_model.sim.synthesis import search

    scene, lib, labels = lego_world
    assert (scene.bricks[TOP].shape, scene.bricks[TOP].texture) == ("brick_1x2", "red")
    events = []
    real_pass, real_prune, real_fit = brick_moves.last_pass, search.prune, search._Search.fit_textures

    def last_pass_leaving_a_wrong_colour(s, tried):
        real_pass(s, tried)
        s.commit([b.moved(texture="blue") if b.source == TOP else b for b in s.cur])
        events.append("pass")

    def prune(s):
        events.append("prune")
        return real_prune(s)

    def fit_textures(s):
        was = s.cur
        real_fit(s)
        events.append("fit changed" if s.cur is not was else "fit")

    monkeypatch.setattr(brick_moves, "last_pass", last_pass_leaving_a_wrong_colour)
    monkeypatch.setattr(search, "prune", prune)
    monkeypatch.setattr(search._Search, "fit_textures", fit_textures)
    pred = mistaken(scene, lib, TOP, [("brick_1x1", [1.5, 0.5, 3.0])])  # mended by the shape moves
    out = refine_prediction(pred, scene, lib, params=RefineParams(physics=False), labeller=labels)
    after_pass = events[events.index("pass"):]
    assert "fit changed" in after_pass  # the fit mended the colour ...
    assert "prune" in after_pass[after_pass.index("fit changed"):]  # ... and the removals ran after it
    assert has(out.bricks, scene, TOP) and len(out.bricks) == len(scene.bricks)
