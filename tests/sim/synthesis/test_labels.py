"""The search's labellers (core_model.sim.synthesis.labels): crops equal the whole view's labels cut to the
box, the numpy raster agrees with TinyRenderer, LEGO draws its box proxy, a bad name is refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core_model.library import load_library
from core_model.scene import load_scene
from core_model.sim.synthesis.labels import RasterLabels, TinyLabels, box_proxy, labeller
from tests.fixtures.scenes import SAMPLES


def _scene(lib: str):
    return load_scene(sorted((SAMPLES / lib).glob("scene_*"))[1])


@pytest.fixture(scope="module", params=["clevr", "lego"])
def both(request):
    scene = _scene(request.param)
    lib = load_library(scene.library)
    ras, tiny = labeller(lib, "raster"), labeller(lib, "tiny")
    yield scene, lib, ras, tiny
    ras.close()
    tiny.close()


def test_kinds(both):
    scene, lib, ras, tiny = both
    assert isinstance(ras, RasterLabels) and isinstance(tiny, TinyLabels)
    if lib.kind == "lego":  # both draw the bricks without studs
        shape = lib.shapes[scene.bricks[0].shape]
        assert len(ras.rasterizer.library.shapes[shape.name].mesh.vertices) == 8
    with pytest.raises(ValueError, match="labels"):
        labeller(lib, "opengl")


def test_raster_agrees_with_tinyrenderer(both):
    scene, _, ras, tiny = both
    a, b = ras.full(scene.cameras, scene.bricks), tiny.full(scene.cameras, scene.bricks)
    for k in range(scene.num_views):
        assert a[k].shape == b[k].shape == (scene.cameras[k].height, scene.cameras[k].width)
        assert len(np.unique(a[k])) > 2  # bricks are seen
        assert (a[k] == b[k]).mean() >= 0.995


@pytest.mark.parametrize("kind", ["raster", "tiny"])
def test_crops_are_the_whole_view_cut(both, kind):
    scene, _, ras, tiny = both
    lab = ras if kind == "raster" else tiny
    full = lab.full(scene.cameras, scene.bricks)
    rng = np.random.default_rng(3)
    boxes = []
    for _ in range(6):
        k = int(rng.integers(scene.num_views))
        w, h = scene.cameras[k].width, scene.cameras[k].height
        x0, y0 = int(rng.integers(0, w - 20)), int(rng.integers(0, h - 20))
        boxes.append((k, x0, y0, int(rng.integers(x0 + 5, w + 1)), int(rng.integers(y0 + 5, h + 1))))
    over = lab.crops_over(scene.cameras, boxes, scene.bricks, list(range(1, len(scene.bricks))))
    for a, b in zip(over, lab.crops(scene.cameras, boxes, scene.bricks)):  # the search's call: the same labels
        assert np.array_equal(a, b)
    for (k, x0, y0, x1, y1), crop in zip(boxes, lab.crops(scene.cameras, boxes, scene.bricks)):
        cut = full[k][y0:y1, x0:x1]
        assert crop.shape == cut.shape
        if kind == "raster":
            assert np.array_equal(crop, cut)
        else:  # TinyRenderer samples a shifted frame: edges may move by float error
            assert (crop == cut).mean() >= 0.99


def test_a_moved_brick_renders_one_layer(both):
    scene, lib, _, _ = both
    ras = RasterLabels(box_proxy(lib))
    ras.full(scene.cameras, scene.bricks)
    before = ras.rasterizer.layers_rendered
    moved = list(scene.bricks)
    b = moved[0]
    moved[0] = dataclasses.replace(b, position=np.asarray(b.position, float) + [0.1, 0.0, 0.0])
    ras.full(scene.cameras, moved)
    assert ras.rasterizer.layers_rendered - before == scene.num_views


def test_prefetch_draws_the_candidates_in_one_batch_and_changes_no_label(both):
    """A move's candidates are drawn before they are judged (``prefetch``): the crops judged after it are
    drawn from the cache, and equal those of a labeller that was not asked to prefetch."""
    scene, lib, _, _ = both
    moved = [dataclasses.replace(b, position=np.asarray(b.position) + [dx, 0.0, 0.0])
             for b in scene.bricks[:2] for dx in (0.37, -0.41, 0.53)]
    cold, warm = RasterLabels(lib), RasterLabels(lib)
    rest = list(scene.bricks[2:])
    warm.prefetch(scene.cameras, moved + rest)
    assert warm.rasterizer.layers_rendered == (len(moved) + len(rest)) * scene.num_views
    boxes = [(k, 0, 0, c.width, c.height) for k, c in enumerate(scene.cameras)]
    for b in moved:
        bricks = [b, *rest]
        before = warm.rasterizer.layers_rendered
        got = warm.crops_over(scene.cameras, boxes, bricks, [])
        assert warm.rasterizer.layers_rendered == before  # every layer came from the cache
        for a, c in zip(got, cold.crops_over(scene.cameras, boxes, bricks, [])):
            assert np.array_equal(a, c)
    TinyLabels(None).prefetch(scene.cameras, moved)  # nothing to do, nothing drawn
