"""Speed of the render-and-compare half of inference by synthesis (issue 12): the light renderer and the score.

Run with ``pytest tests/benchmarks/test_synthesis_bench.py --benchmark-enable``. A scene of 8 bricks and 4
views (224 x 224 cameras), rendered at the score's working resolution (scale 0.5: 112 x 112): the light
renderer from scratch and after a one-brick move, TinyRenderer on the same cameras as the baseline, and the
score of a one-brick move. Figures: docs/synthesis.md ("Render and score").
"""

from __future__ import annotations

import copy
import dataclasses
import itertools

import numpy as np
import pytest

from core_model.library import load_library
from core_model.sim.render import BrickWorldRenderer, PyBulletRenderer
from core_model.sim.synthesis.raster import Rasterizer, View
from core_model.sim.synthesis.score import SceneScorer, ScoreConfig
from tests.fixtures.scenes import synthetic_scene

SCALE = ScoreConfig().scale


@pytest.fixture(scope="module", params=["clevr", "lego"])
def scene(request):
    lib = load_library(request.param)
    return lib, synthetic_scene(lib, 8, 4, seed=0)


def _moves(bricks):
    """An endless series of hypotheses, each with brick 0 at a new position (so its layer is never cached)."""
    for step in itertools.count(1):
        moved = copy.copy(bricks[0])
        moved.position = bricks[0].position + np.array([1e-4 * step, 0.0, 0.0])
        yield [moved, *bricks[1:]]


def test_raster_from_scratch(benchmark, scene):
    lib, s = scene
    ras = Rasterizer(lib, cache_size=0)  # nothing cached: every brick rendered in every view
    views = [View.of(c, SCALE) for c in s.cameras]
    out = benchmark(ras.render, views, s.bricks, colour=False)
    assert len(out.masks) == 4 and out.masks[0].shape == (112, 112) and len(np.unique(out.masks[0])) > 4


def test_raster_one_brick_move(benchmark, scene):
    lib, s = scene
    ras = Rasterizer(lib)
    views = [View.of(c, SCALE) for c in s.cameras]
    ras.render(views, s.bricks)
    moves = _moves(s.bricks)
    calls = []

    def move():
        calls.append(1)
        return ras.render(views, next(moves), colour=False)

    before = ras.layers_rendered
    benchmark(move)
    assert ras.layers_rendered - before == 4 * len(calls)  # one layer per view and move


def test_tinyrenderer_baseline(benchmark, scene):
    lib, s = scene
    pbr = PyBulletRenderer(lib)
    cams = [dataclasses.replace(c, K=np.diag([SCALE, SCALE, 1.0]) @ c.K, width=112, height=112) for c in s.cameras]
    out = benchmark(pbr.render, cams, s.bricks)
    pbr.close()
    assert out.masks[0].shape == (112, 112)


@pytest.fixture(scope="module")
def scorer(scene):
    lib, s = scene
    world = BrickWorldRenderer(lib)
    photos = world.render(s.cameras, s.bricks).rgb
    world.close()
    return lib, s, photos, SceneScorer(s.cameras, photos, lib)


def test_score_one_brick_move(benchmark, scorer):
    lib, s, _, sc = scorer
    sc.score(s.bricks)
    moves = _moves(s.bricks)
    out = benchmark(lambda: sc.score(next(moves)))
    assert out.per_brick.shape == (8,) and np.isfinite(out.total)


def test_score_evidence(benchmark, scorer):
    """Once per scene: the background models, features and foreground of the 4 views."""
    lib, s, photos, _ = scorer
    out = benchmark(SceneScorer, s.cameras, photos, lib)
    assert len(out.evidence) == 4


def test_texture_costs(benchmark, scorer):
    lib, s, _, sc = scorer
    out = benchmark(sc.texture_costs, s.bricks)
    assert out.shape == (8, len(lib.textures))
