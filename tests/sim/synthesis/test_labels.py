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


@pytest.mark.parametrize("kind", ["raster", "tiny"])
def test_many_trials_drawn_together_equal_each_drawn_alone(both, kind):
    """A move's trials are drawn together (``crops_many``, what the search prices a move's candidates with)
    over the same boxes: each trial's labels equal those it gets drawn alone over the same kept
    bricks (``crops_over``), ties between bricks at one depth included (a trial whose moved brick is a copy
    of a kept one)."""
    scene, lib, ras, tiny = both
    lab = RasterLabels(lib) if kind == "raster" else tiny
    bricks = list(scene.bricks)
    trials = [[dataclasses.replace(bricks[0], position=np.asarray(bricks[0].position) + [dx, dy, 0.0]),
               dataclasses.replace(bricks[1], position=np.asarray(bricks[1].position) + [dy, dx, 0.0]), *bricks[2:]]
              for dx, dy in ((0.37, 0.0), (-0.41, 0.2), (0.0, 0.0), (0.53, -0.3))]
    trials.append([bricks[2], bricks[1], *bricks[2:]])  # brick 0 where brick 2 is: the tie goes to the first
    fixed = list(range(2, len(bricks)))
    boxes = [(k, 0, 0, c.width, c.height) for k, c in enumerate(scene.cameras)]
    boxes.append((1, 5, 7, scene.cameras[1].width // 2, scene.cameras[1].height - 3))
    before = lab.rasterizer.layers_rendered if kind == "raster" else 0
    many = lab.crops_many(scene.cameras, boxes, trials, fixed)
    if kind == "raster":  # every moved brick's layer once in each view, the kept bricks' with them, in one go
        assert lab.rasterizer.layers_rendered - before <= (2 * 4 + len(fixed)) * scene.num_views
    assert len(many) == len(boxes)
    for b, (k, x0, y0, x1, y1) in enumerate(boxes):
        assert many[b].shape == (len(trials), y1 - y0, x1 - x0)
    for t, trial in enumerate(trials):
        alone = lab.crops_over(scene.cameras, boxes, trial, fixed)
        for b in range(len(boxes)):
            assert np.array_equal(many[b][t], alone[b])
    if kind == "raster":  # brick 0 shows where it and brick 2 coincide (TinyRenderer's z-fight is its own)
        tie = many[0][-1]
        assert (tie == 1).any() and not (tie == 3).any()


@pytest.mark.parametrize("changed", [(0,), (0, 1), (1, 3)])
def test_trials_drawn_over_the_others_equal_them_drawn_together(both, changed):
    """What the search prices a move's trials with (``RasterLabels.over_base``): the others' labels alone,
    and over each trial's own window the brick each pixel shows. Put together they are the labels
    ``crops_many`` gives the same trials over whole views, ties included (a changed brick moved onto a kept
    one: the first in the list shows), and layers that fall outside a view."""
    scene, lib, _, _ = both
    lab = RasterLabels(lib)
    bricks = list(scene.bricks)
    shifts = ((0.37, 0.0), (-0.41, 0.2), (0.0, 0.0), (0.53, -0.3), (40.0, 0.0))  # the last: out of every view
    trials = []
    for dx, dy in shifts:
        t = list(bricks)
        for q, j in enumerate(changed):
            t[j] = dataclasses.replace(bricks[j], position=np.asarray(bricks[j].position) + [dx, dy * (q + 1), 0.0])
        trials.append(t)
    tie = list(bricks)
    tie[changed[0]] = bricks[2]  # a copy of a kept brick's pose: the tie goes to the first in the list
    trials.append(tie)
    fixed = [i for i in range(len(bricks)) if i not in changed]
    ks = list(range(scene.num_views))
    boxes = [(k, 0, 0, c.width, c.height) for k, c in enumerate(scene.cameras)]
    many = lab.crops_many(scene.cameras, boxes, trials, fixed)
    behind, drawn = lab.over_base(scene.cameras, ks, bricks, changed, [[t[j] for j in changed] for t in trials])
    assert drawn  # the trials show somewhere
    for k in ks:
        for n in range(len(trials)):
            labels = behind[k].copy()
            if k in drawn:
                y0, x0, shows = drawn[k]
                assert len(shows) == len(changed)
                H, W = shows[0].shape[1:]
                assert 0 <= y0[n] <= labels.shape[0] - H and 0 <= x0[n] <= labels.shape[1] - W
                inside = labels[y0[n]:y0[n] + H, x0[n]:x0[n] + W]
                assert not (sum(s[n].astype(int) for s in shows) > 1).any()  # one brick a pixel
                for j, s in zip(changed, shows):
                    inside[s[n]] = j + 1
            assert np.array_equal(labels, many[k][n]), (k, n)
    # the tie: brick 2's copy, earlier in the list, shows wherever brick 2 would
    assert any((many[k][-1] == changed[0] + 1).any() for k in ks) and not any((many[k][-1] == 3).any() for k in ks)
