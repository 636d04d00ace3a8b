"""LEGO scene moves of the search (core_model/sim/synthesis/lego.py), on a bundled LEGO scene whose truth is
known: two 1x1 plates read where a 1x2 plate lies become that plate (merge); three plates stacked where a
brick lies become that brick (absorb). Each move is run on a search holding the mistaken hypothesis, and the
whole refinement is run too."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.library import load_library
from core_model.prediction import Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis import lego
from core_model.sim.synthesis.moves import start_brick
from core_model.sim.synthesis.labels import labeller
from core_model.sim.synthesis.search import RefineParams, _Search, refine_prediction
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "lego" / "scene_000003"
SPLIT = 1  # plate_1x2 yellow at (0, 0.5, 1.4), turned: cells x in [-1, 1), y in [0, 1)
STACKED = 4  # brick_1x2 red at (1.5, 1.0, 3.0): three plates tall, z in [2.4, 3.6)


def _ambiguous(brick, lib, shape: str, other: str, position):
    """``brick`` read as ``shape`` at ``position``, with ``other`` a close second."""
    sp = np.full(len(lib.shapes), 0.01)
    sp[lib.shapes[shape].index], sp[lib.shapes[other].index] = 0.5, 0.4
    kps = brick.keypoints
    return brick.__class__(**{**brick.__dict__, "shape": shape, "shape_probs": sp / sp.sum(),
                              "position": np.asarray(position, float), "keypoints": kps})


def mistaken(scene, lib, t: int, parts: list[tuple[str, list[float]]]):
    """The scene's truth as a confident network gives it, with true brick t read as ``parts`` (shape,
    centre): returns the prediction."""
    bricks = []
    for j in range(len(scene.bricks)):
        b = network_brick(scene, lib, j)
        if j == t:
            bricks += [_ambiguous(b, lib, shape, scene.bricks[t].shape, pos) for shape, pos in parts]
        else:
            bricks.append(b)
    return as_prediction(scene, bricks)


def as_prediction(scene, bricks) -> Prediction:
    """A prediction of ``scene`` holding ``bricks`` (no edges, the scene's true masks, threshold 0.5)."""
    n = len(bricks)
    return Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)),
                      edges=[], order=list(range(n)), count=float(n), threshold=0.5,
                      masks=[scene.mask(k) for k in range(scene.num_views)])


def open_world(path, shapes: dict[int, str] | None = None):
    """(scene, library, labeller) of the bundled scene at ``path`` for a module's fixture, its true bricks
    checked to have the ``shapes`` ({index: shape}) the module's cases are built on; closes the labeller."""
    scene = load_scene(path)
    for t, shape in (shapes or {}).items():
        assert scene.bricks[t].shape == shape, (path, t, scene.bricks[t].shape)
    lib = load_library(scene.library)
    labels = labeller(lib, RefineParams().labels)
    yield scene, lib, labels
    labels.close()


@pytest.fixture(scope="module")
def world():
    yield from open_world(SCENE)


def search_of(pred, scene, lib, renderer) -> _Search:
    s = _Search(pred, scene, lib, RefineParams(), [], renderer)
    s.snap = None  # gravity: every brick rests
    s.commit(s.restack([start_brick(b, i, lib) for i, b in enumerate(pred.bricks)]))
    return s


def has(bricks, scene, t: int) -> bool:
    tb = scene.bricks[t]
    return any(b.shape == tb.shape and b.texture == tb.texture and np.allclose(b.position, tb.position, atol=1e-6)
               for b in bricks)


HALVES = [("plate_1x1", [-0.5, 0.5, 1.4]), ("plate_1x1", [0.5, 0.5, 1.4])]
PLATES = [("plate_1x2", [1.5, 1.0, z]) for z in (2.6, 3.0, 3.4)]


@pytest.mark.parametrize("t, parts, move", [(SPLIT, HALVES, lego.merge_bricks), (STACKED, PLATES, lego.absorb_bricks)],
                         ids=["two plates where one lies are merged", "a stack of plates where a brick lies is absorbed"])
def test_the_move_rebuilds_the_brick(world, t, parts, move):
    scene, lib, renderer = world
    s = search_of(mistaken(scene, lib, t, parts), scene, lib, renderer)
    assert len(s.cur) == len(scene.bricks) + len(parts) - 1 and not has(s.cur, scene, t)
    before = s.cur_cost
    assert move(s) == 1
    assert len(s.cur) == len(scene.bricks) and has(s.cur, scene, t)
    assert s.cur_cost < before


def test_merging_does_not_join_bricks_of_another_height(world):
    scene, lib, renderer = world
    s = search_of(mistaken(scene, lib, SPLIT, [("plate_1x1", [-0.5, 0.5, 1.4]), ("brick_1x1", [0.5, 0.5, 1.8])]),
                  scene, lib, renderer)
    a, b = (x for x in s.cur if x.shape in ("plate_1x1", "brick_1x1"))
    assert lego._merged(a, b, s) == []


@pytest.mark.parametrize("t, parts", [(SPLIT, HALVES), (STACKED, PLATES)], ids=["merge", "absorb"])
def test_the_refinement_rebuilds_the_brick(world, t, parts):
    scene, lib, renderer = world
    refined = refine_prediction(mistaken(scene, lib, t, parts), scene, lib)
    assert len(refined.bricks) == len(scene.bricks)
    assert has(refined.bricks, scene, t)


def test_an_absorbing_brick_takes_the_place_only_of_bricks_half_inside_it(world):
    """lego/scene_000003's gray plate_2x2 (cells x 0..2, y -3..-1, z 2.4..2.8): a 2x2 brick on its place absorbs
    it; a 1x1 brick on one of its four cells does not (the plate would be cut, not replaced)."""
    scene, lib, renderer = world
    s = search_of(as_prediction(scene, [network_brick(scene, lib, t) for t in range(len(scene.bricks))]),
                  scene, lib, renderer)
    plate = next(k for k, b in enumerate(s.cur) if b.shape == "plate_2x2")
    red = next(k for k, b in enumerate(s.cur) if b.shape == "brick_1x2")  # the brick the candidate replaces
    assert np.allclose(s.cur[plate].position, [1.0, -2.0, 2.6])
    whole = s.cur[red].moved(shape="brick_2x2", yaw=0.0, position=[1.0, -2.0, 3.0])
    corner = s.cur[red].moved(shape="brick_1x1", yaw=0.0, position=[1.5, -1.5, 3.0])
    assert lego._absorbed(s, whole, red) == [plate]
    assert lego._absorbed(s, corner, red) == []
