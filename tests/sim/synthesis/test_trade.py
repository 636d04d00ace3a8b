"""CLEVR's trade of shapes (:func:`.stacks.trade_shapes`): a slab under a cube read as a cube under a slab,
on a bundled CLEVR scene whose truth is known, is mended in one move; with ``trade`` off the move does
nothing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from core_model.sim.synthesis import stacks
from tests.sim.synthesis.test_lego_moves import as_prediction, open_world, search_of
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000004"
LOW, UP = 1, 4  # a grid_green slab on the ground and the cyan cube standing on it


@pytest.fixture(scope="module")
def world():
    yield from open_world(SCENE, {LOW: "slab", UP: "cube"})


def misread(scene, lib):
    """The truth as a confident network gives it, with the slab read as a cube and the cube as a slab (the
    true shapes second)."""
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    for t, wrong in ((LOW, "cube"), (UP, "slab")):
        sp = np.full(len(lib.shapes), 0.02)
        sp[lib.shapes[wrong].index], sp[lib.shapes[scene.bricks[t].shape].index] = 0.55, 0.35
        bricks[t] = dataclasses.replace(bricks[t], shape=wrong, shape_probs=sp / sp.sum())
    return as_prediction(scene, bricks)


def of(s, t):
    return next(b for b in s.cur if b.source == t)


def test_the_pair_trades_shapes(world):
    scene, lib, labels = world
    s = search_of(misread(scene, lib), scene, lib, labels)
    assert (of(s, LOW).shape, of(s, UP).shape) == ("cube", "slab")
    before = s.cur_cost
    assert stacks.trade_shapes(s) == 1
    assert (of(s, LOW).shape, of(s, UP).shape) == ("slab", "cube")
    assert s.cur_cost < before
    for t in (LOW, UP):  # each keeps its x, y and texture; restacked onto what lies under it
        b, truth = of(s, t), scene.bricks[t]
        assert b.texture == truth.texture
        assert np.allclose(b.position, truth.position, atol=1e-3)


def test_the_trade_is_off_when_asked(world):
    scene, lib, labels = world
    s = search_of(misread(scene, lib), scene, lib, labels)
    s.p = dataclasses.replace(s.p, trade=False)
    assert stacks.trade_shapes(s) == 0
    assert (of(s, LOW).shape, of(s, UP).shape) == ("cube", "slab")
