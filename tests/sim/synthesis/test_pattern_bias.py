"""The texture fit's plain/patterned balance (RefineParams.pattern_bias): with the network saying nothing of the
textures, the bricks seen well keep their true textures, plain and patterned, at the default bias; a bias far
too large turns every patterned brick plain (so the bias is what the fit weighs)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from core_model.library import load_library
from core_model.prediction import Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis.labels import labeller
from core_model.sim.synthesis.search import RefineParams
from tests.sim.synthesis.test_lego_moves import search_of
from tests.sim.synthesis.test_search import network_brick

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr"


def _blind(scene, lib) -> Prediction:
    """The truth as the network gives it, but with uniform texture probabilities."""
    nt = len(lib.textures)
    bricks = [dataclasses.replace(network_brick(scene, lib, t), texture_probs=np.full(nt, 1.0 / nt))
              for t in range(len(scene.bricks))]
    n = len(bricks)
    return Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)), edges=[],
                      order=list(range(n)), count=float(n), threshold=0.5,
                      masks=[scene.mask(k) for k in range(scene.num_views)])


@pytest.mark.parametrize("name", ["scene_000003", "scene_000004"])
def test_the_bias_keeps_true_textures_and_weighs(name):
    scene = load_scene(SAMPLES / name)
    lib = load_library(scene.library)
    seen = [t for t, b in enumerate(scene.bricks) if b.visible_fraction.min() > 0.7]
    kinds = {lib.textures[scene.bricks[t].texture].kind for t in seen}
    assert kinds == {"image", "color"}  # both plain and patterned bricks are checked
    labels = labeller(lib, "raster")
    try:
        for bias, expect in ((RefineParams().pattern_bias, "truth"), (5.0, "plain")):
            s = search_of(_blind(scene, lib), scene, lib, labels)
            s.p = dataclasses.replace(s.p, pattern_bias=bias)
            s.fit_textures()
            got = {b.source: b.texture for b in s.cur}
            for t in seen:
                true = scene.bricks[t].texture
                if expect == "truth":
                    assert got[t] == true, (name, t, true, got[t])
                else:
                    assert lib.textures[got[t]].kind == "color", (name, t, got[t])
    finally:
        labels.close()
