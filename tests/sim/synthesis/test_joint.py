"""CLEVR's joint move and polish (core_model/sim/synthesis/brick_moves.py): a brick both shifted and turned, a
local minimum of the one-coordinate moves (they leave it 0.05 units and 2.5 degrees off), is put back where it
stands by trying x, y and yaw together; the last 0.05 units are walked by the polish at the end."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from core_model.library import load_library
from core_model.prediction import Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis import brick_moves
from core_model.sim.synthesis.labels import labeller
from core_model.sim.synthesis.search import RefineParams
from tests.sim.synthesis.test_lego_moves import search_of
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000004"
CUBE = 6  # cube green at (2.78, -1.4, 0.5), fully visible in every view
SHIFT, TURN = np.array([0.15, -0.15, 0.0]), math.radians(30.0)


@pytest.fixture(scope="module")
def world():
    scene = load_scene(SCENE)
    lib = load_library(scene.library)
    labels = labeller(lib, "raster")
    yield scene, lib, labels
    labels.close()


def _shifted(scene, lib, shift=SHIFT, turn=TURN):
    bricks = [network_brick(scene, lib, t) if t != CUBE else
              network_brick(scene, lib, t, position=scene.bricks[t].position + shift, yaw=scene.bricks[t].yaw + turn)
              for t in range(len(scene.bricks))]
    n = len(bricks)
    return Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)), edges=[],
                      order=list(range(n)), count=float(n), threshold=0.5,
                      masks=[scene.mask(k) for k in range(scene.num_views)])


@pytest.mark.parametrize("joint", [RefineParams().joint, 0.0], ids=["joint", "off"])
def test_a_shifted_and_turned_brick_is_put_back(world, joint):
    scene, lib, labels = world
    assert scene.bricks[CUBE].shape == "cube" and scene.bricks[CUBE].visible_fraction.min() > 0.9
    s = search_of(_shifted(scene, lib), scene, lib, labels)
    s.p = dataclasses.replace(s.p, joint=joint)
    i = next(k for k, b in enumerate(s.cur) if b.source == CUBE)
    before, tried = s.cur_cost, {}
    brick_moves.refine_brick(s, i, tried)  # every per-brick move; without the joint one 0.05 units stay
    b, t = s.cur[i], scene.bricks[CUBE]
    back = np.allclose(b.position[:2], t.position[:2], atol=1e-6) and \
        abs((b.yaw - t.yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4) < 1e-6  # a cube: a quarter turn is itself
    assert back == (joint > 0)
    if joint > 0:
        assert s.cur_cost < before


def test_the_polish_walks_the_last_bit(world):
    """A brick 0.05 units off, what the 0.2 / 0.1 steps leave, is walked onto its place at the end."""
    scene, lib, labels = world
    s = search_of(_shifted(scene, lib, np.array([0.05, -0.05, 0.0]), 0.0), scene, lib, labels)
    i = next(k for k, b in enumerate(s.cur) if b.source == CUBE)
    before = s.cur_cost
    brick_moves.polish(s, (0.1,), {})
    assert not np.allclose(s.cur[i].position[:2], scene.bricks[CUBE].position[:2], atol=1e-3)  # 0.1 overshoots
    tried = {}
    brick_moves.polish(s, RefineParams().polish, tried)
    assert np.allclose(s.cur[i].position[:2], scene.bricks[CUBE].position[:2], atol=1e-6)
    assert s.cur_cost < before and tried[CUBE]["position"] >= 8  # the brick's card counts the polish
