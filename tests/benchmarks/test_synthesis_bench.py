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


# ---------------------------------------------------------------------------------------------- pricing


@pytest.fixture(scope="module")
def shape_move():
    """(a fresh search of a bundled LEGO sample holding its truth, the top brick's index, its shape move's
    candidates: every shape at both quarter turns on the seats within a stud) for each round."""
    from pathlib import Path

    from core_model.sim.synthesis import moves
    from tests.sim.synthesis.test_lego_moves import as_prediction, open_world, search_of
    from tests.sim.synthesis.test_search import network_brick

    world = open_world(Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "lego" / "scene_000003")
    scene, lib, _ = next(world)

    def fresh():
        from core_model.sim.synthesis.labels import labeller

        pred = as_prediction(scene, [network_brick(scene, lib, j) for j in range(len(scene.bricks))])
        s = search_of(pred, scene, lib, labeller(lib, "raster"))  # its own layer cache: nothing drawn yet
        i = len(s.cur) - 1
        return (s, i, moves.lego_shape_candidates(s.cur[i], list(lib.shapes), lib, 1.0)), {}

    yield fresh
    next(world, None)


def test_shape_move_priced_together(benchmark, shape_move):
    """A LEGO shape move's trials (about 60) priced as the search prices them (``_Search.costs_of``: drawn
    in one batch, composited together). Compare with the next benchmark, run in the same process."""
    def price(s, i, cands):
        return s.costs_of(i, cands)[1]

    costs = benchmark.pedantic(price, setup=shape_move, rounds=10)
    assert len(costs) > 40


def test_shape_move_priced_one_by_one(benchmark, shape_move):
    """The baseline: the same trials priced one at a time (``_Search.trial_cost``: each drawn over its own
    boxes), as the search did before the ninth session."""
    def price(s, i, cands):
        return [s.trial_cost(s.restack(s.cur[:i] + [c] + s.cur[i + 1:]), list(range(len(s.cur)))) for c in cands]

    costs = benchmark.pedantic(price, setup=shape_move, rounds=10)
    assert len(costs) > 40


# ---------------------------------------------------------------------------------------------- layers


@pytest.fixture(scope="module")
def shape_move_poses():
    """The views of a bundled LEGO sample and its top brick's shape-move candidates (every box-proxy shape
    at both quarter turns on the seats within a stud: the layers a shape move asks for)."""
    from pathlib import Path

    from core_model.scene import load_scene
    from core_model.sim.synthesis import moves
    from core_model.sim.synthesis.hypothesis import HypBrick
    from core_model.sim.synthesis.labels import box_proxy

    scene = load_scene(Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "lego" / "scene_000003")
    lib = box_proxy(load_library("lego"))
    b = scene.bricks[-1]
    top = HypBrick(b.shape, b.texture, np.asarray(b.position, float), float(b.yaw), 0)
    cands = moves.lego_shape_candidates(top, list(lib.shapes), lib, 1.0)
    return lib, [View.of(c, scale=SCALE) for c in scene.cameras], cands


def _layers_of(lib, views, cands, batched: bool):
    ras = Rasterizer(lib, shade=False)  # nothing cached
    if not batched:  # one batch per shape, every plane cast (the ninth session's renderer)
        ras._kin = lambda shape: None
        for name in lib.shapes:
            ras._parts[name] = [dataclasses.replace(p, pairs=None) for p in ras.parts(name)]
    return ras.layers(views, cands)


def test_shape_move_layers_by_families_and_slabs(benchmark, shape_move_poses):
    """A LEGO shape move's layers (about 60 candidates x 4 views) as the labels draw them: the one-piece
    shapes in one batch (``Rasterizer._kin``), the boxes cast by slabs (``cast._cast_slabs``). Compare with
    the next benchmark, run in the same process."""
    lib, views, cands = shape_move_poses
    rows = benchmark.pedantic(_layers_of, args=(lib, views, cands, True), rounds=10)
    assert len(rows) == len(views) and len(rows[0]) == len(cands) > 40


def test_shape_move_layers_one_batch_per_shape(benchmark, shape_move_poses):
    """The baseline: the same layers, one batch per shape, every plane cast."""
    lib, views, cands = shape_move_poses
    rows = benchmark.pedantic(_layers_of, args=(lib, views, cands, False), rounds=10)
    ref = _layers_of(lib, views, cands, True)
    assert all(np.array_equal(a.depth, b.depth) for ra, rb in zip(rows, ref) for a, b in zip(ra, rb))
