"""The second shape move (RefineParams.reshape): a brick whose shape the network got wrong and whose
position it got 0.7 units off is judged again where the position moves put it. Judged only where the
network put it, the wrong shape wins there (a cylinder costs less than a cube at the wrong place)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core_model.geometry import yaw_error
from core_model.library import load_library
from core_model.prediction import Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000004"
CUBE = 6  # a green cube standing alone, fully visible
OFFSET = np.array([0.7, 0.0, 0.0])


def test_a_wrong_shape_far_off_is_corrected_where_the_brick_comes_to_lie():
    scene = load_scene(SCENE)
    lib = load_library(scene.library)
    true = scene.bricks[CUBE]
    assert true.shape == "cube"
    bricks = [network_brick(scene, lib, t, position=b.position + (OFFSET if t == CUBE else 0.0))
              for t, b in enumerate(scene.bricks)]
    sp = np.full(len(lib.shapes), 0.02)
    sp[lib.shapes["cylinder"].index], sp[lib.shapes["cube"].index] = 0.55, 0.35
    bricks[CUBE] = bricks[CUBE].__class__(**{**bricks[CUBE].__dict__, "shape": "cylinder", "shape_probs": sp / sp.sum()})
    n = len(bricks)
    pred = Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)), edges=[],
                      order=list(range(n)), count=float(n), threshold=0.5,
                      masks=[scene.mask(k) for k in range(scene.num_views)])
    refined = refine_prediction(pred, scene, lib, params=RefineParams())
    b = min(refined.bricks, key=lambda x: np.linalg.norm(x.position - true.position))
    assert b.shape == "cube"
    assert np.linalg.norm(b.position - true.position) < 0.25
    assert math.degrees(yaw_error(b.yaw, true.yaw, lib.shapes["cube"].symmetry)) < 10.0
