"""The refiner of a dataset (core_model/sim/synthesis/refiner.py): what every scene's search reads of the
library is worked out when it is built, so the first scene costs what the others cost."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from core_model.library import load_library
from core_model.scene import load_scene
from core_model.sim.synthesis import parts
from core_model.sim.synthesis.refiner import Refiner
from tests.sim.synthesis.test_lego_moves import as_prediction
from tests.sim.synthesis.test_search import network_brick

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"


def test_the_first_scene_does_not_cut_the_library_into_parts(monkeypatch):
    lib = load_library("lego")  # with shapes the process has not met (new objects)
    lib = dataclasses.replace(lib, shapes={n: dataclasses.replace(sh) for n, sh in lib.shapes.items()})
    cut = []
    real = parts._parts
    monkeypatch.setattr(parts, "_parts", lambda shape: cut.append(shape.name) or real(shape))
    with Refiner(lib) as refiner:
        assert sorted(cut) == sorted(list(lib.shapes) * 2)  # the library's and its box proxy's (the labels'), once
        cut.clear()
        scene = load_scene(SAMPLES / "lego" / "scene_000003")
        pred = as_prediction(scene, [network_brick(scene, lib, j) for j in range(len(scene.bricks))])
        out = refiner.refine(pred, scene)
    assert out.refinement is not None and not cut
