"""The light renderer (core_model.sim.synthesis.raster) against PyBullet's TinyRenderer and the scenes' masks."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from core_model.library import load_library
from core_model.scene import load_scene
from core_model.sim.render import BrickWorldRenderer, PyBulletRenderer
from core_model.sim.synthesis.raster import RasterRenderer, Rasterizer, View, _Part, render_layer
from tests.fixtures.scenes import SAMPLES, synthetic_cameras

MIN_PIXELS = 30  # below this a brick's IoU is a matter of one or two edge pixels


def _scenes(lib: str):
    return [load_scene(d) for d in sorted((SAMPLES / lib).glob("scene_*"))]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.fixture(scope="module", params=["clevr", "lego"])
def rendered(request):
    """(library, scenes, raster renders, TinyRenderer renders) of every bundled sample of one library."""
    lib = load_library(request.param)
    pbr = PyBulletRenderer(lib)
    ras = Rasterizer(lib)
    scenes = _scenes(request.param)
    out = [(s, ras.render([View.of(c) for c in s.cameras], s.bricks), pbr.render(s.cameras, s.bricks)) for s in scenes]
    pbr.close()
    return lib, out


def test_masks_agree_with_tinyrenderer_and_the_scenes(rendered):
    _, out = rendered
    checked = 0
    for scene, ras, pb in out:
        for k in range(scene.num_views):
            own = scene.mask(k)
            assert ras.masks[k].shape == own.shape and ras.masks[k].dtype == np.int32
            for i in range(len(scene.bricks)):
                a = ras.masks[k] == i + 1
                for ref in (pb.masks[k] == i + 1, own == i + 1):
                    if max(a.sum(), ref.sum()) >= MIN_PIXELS:
                        assert _iou(a, ref) >= 0.95, (scene.path, k, i)
                        checked += 1
            assert (ras.masks[k] == own).mean() >= 0.995
    assert checked > 100


def test_depth_agrees_with_tinyrenderer(rendered):
    _, out = rendered
    for scene, ras, pb in out:
        for k in range(scene.num_views):
            both = np.isfinite(ras.depth[k]) & np.isfinite(pb.depth[k])
            assert np.array_equal(np.isinf(ras.depth[k]), ras.masks[k] == 0)
            err = np.abs(ras.depth[k][both] - pb.depth[k][both])
            assert np.median(err) < 1e-3 and np.quantile(err, 0.99) < 0.05


def test_colour_is_the_texture_mean_times_the_shade(rendered):
    lib, out = rendered
    scene, ras, _ = out[0]
    for k in range(scene.num_views):
        for i, b in enumerate(scene.bricks):
            sel = ras.masks[k] == i + 1
            if not sel.any():
                continue
            want = np.asarray(lib.textures[b.texture].color)[None] * 255 * ras.shade[k][sel][:, None]
            assert np.abs(ras.rgb[k][sel].astype(float) - want).max() <= 1.0
            assert (ras.shade[k][sel] > 0.5).all()  # at least the ambient term
        assert (ras.rgb[k][ras.masks[k] == 0] == 0).all()
    # and the colour is what the generators' photos show (the brick world's lighting) on plain textures
    plain = [t.name for t in lib.textures.values() if np.ptp(t.image().reshape(-1, 3), axis=0).max() <= 2]
    for scene, ras, _ in out:
        for k in range(scene.num_views):
            sel = np.isin(ras.masks[k], [i + 1 for i, b in enumerate(scene.bricks) if b.texture in plain])
            diff = np.abs(scene.image(k)[sel].astype(float) - ras.rgb[k][sel])
            assert np.median(diff) <= 2.0 and np.quantile(diff, 0.9) <= 12.0, (scene.path, k)


def test_scale_samples_the_same_rays_and_crop_is_a_window():
    scene = _scenes("clevr")[2]
    ras = Rasterizer("clevr")
    full = ras.render([View.of(c) for c in scene.cameras], scene.bricks)
    third = ras.render([View.of(c, scale=1 / 3) for c in scene.cameras], scene.bricks)
    for k in range(scene.num_views):
        # pixel i at scale 1/3 samples the continuous point 3 i + 1.5: the centre of full-resolution pixel 3 i + 1
        m = third.masks[k]
        assert m.shape == (75, 75)
        sub = full.masks[k][1::3, 1::3]
        assert (m[:sub.shape[0], :sub.shape[1]] == sub).mean() >= 0.998
        crop = (40, 60, 170, 150)
        win = ras.render([View.of(scene.cameras[k], crop=crop)], scene.bricks)
        assert win.masks[0].shape == (90, 130)
        assert (win.masks[0] == full.masks[k][60:150, 40:170]).mean() >= 0.999
    with pytest.raises(ValueError, match="crop"):
        View.of(scene.cameras[0], crop=(0, 0, 300, 10))
    with pytest.raises(ValueError, match="scale"):
        View.of(scene.cameras[0], scale=0)


def test_subsets_and_the_layer_cache():
    scene = _scenes("lego")[0]
    ras = Rasterizer("lego")
    views = [View.of(c, scale=0.5) for c in scene.cameras]
    whole = ras.render(views, scene.bricks)
    assert ras.layers_rendered == len(views) * len(scene.bricks)
    part = ras.render(views, scene.bricks[2:5])  # cached layers, labels renumbered from 1
    assert ras.layers_rendered == len(views) * len(scene.bricks)
    for k in range(len(views)):
        assert set(np.unique(part.masks[k])) <= {0, 1, 2, 3}
        for j, i in enumerate(range(2, 5)):
            assert ((whole.masks[k] == i + 1) <= (part.masks[k] == j + 1)).all()  # alone, it shows at least as much
    moved = copy.copy(scene.bricks[4])
    moved.position = moved.position + np.array([1.0, 0.0, 0.0])
    bricks = list(scene.bricks)
    bricks[4] = moved
    again = ras.render(views, bricks)
    assert ras.layers_rendered == len(views) * (len(scene.bricks) + 1)  # one brick re-rendered per view
    fresh = Rasterizer("lego").render(views, bricks)
    for k in range(len(views)):
        assert np.array_equal(again.masks[k], fresh.masks[k]) and np.array_equal(again.depth[k], fresh.depth[k])
    assert any(not np.array_equal(again.masks[k], whole.masks[k]) for k in range(len(views)))
    retextured = copy.copy(bricks[0])
    retextured.texture = "blue" if bricks[0].texture != "blue" else "red"
    ras.render(views, [retextured, *bricks[1:]])
    assert ras.layers_rendered == len(views) * (len(scene.bricks) + 1)  # a texture change renders nothing


def test_ground_hides_what_is_below_it():
    lib = load_library("clevr")
    cams = synthetic_cameras(3, width=96, height=96, seed=1)
    sunk = [copy.copy(_scenes("clevr")[0].bricks[0])]
    sunk[0].position = np.array([0.3, -0.2, 0.1])  # a unit cube, 0.4 of it below the ground
    world = BrickWorldRenderer(lib)
    ref = world.render(cams, sunk)
    world.close()
    with_ground = RasterRenderer(lib).render(cams, sunk)
    without = RasterRenderer(lib, ground=False).render(cams, sunk)
    for k in range(3):
        assert _iou(with_ground.masks[k] == 1, ref.masks[k] == 1) >= 0.95
        assert without.masks[k].astype(bool).sum() > with_ground.masks[k].astype(bool).sum()


def test_triangle_fallback_matches_the_planes_and_nothing_behind_the_camera():
    lib = load_library("clevr")
    scene = _scenes("clevr")[0]
    ras = Rasterizer(lib)
    for b in scene.bricks[:3]:
        mesh = lib.shapes[b.shape].mesh
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        soup = [_Part(verts[None], mesh.face_normals[None], np.zeros((1, len(mesh.faces))), verts[mesh.faces])]
        for cam in scene.cameras[:2]:
            view = View.of(cam)
            planes = render_layer(ras.parts(b.shape), b.position, b.quaternion, view)
            tris = render_layer(soup, b.position, b.quaternion, view)
            assert (planes.y0, planes.y1, planes.x0, planes.x1) == (tris.y0, tris.y1, tris.x0, tris.x1)
            assert (np.isfinite(planes.depth) == np.isfinite(tris.depth)).mean() >= 0.995
            both = np.isfinite(planes.depth) & np.isfinite(tris.depth)
            assert np.abs(planes.depth[both] - tris.depth[both]).max() < 1e-3
    cam = scene.cameras[0]
    behind = copy.copy(scene.bricks[0])
    behind.position = cam.world_from_camera[:3, :3] @ np.array([0.0, 0.0, -3.0]) + cam.center
    assert not ras.render([View.of(cam)], [behind], colour=False).masks[0].any()
    at_eye = copy.copy(behind)
    at_eye.position = cam.center + cam.world_from_camera[:3, 2] * 0.3  # the camera inside the brick
    out = Rasterizer(lib, ground=False).render([View.of(cam)], [at_eye])
    assert out.masks[0].all() and np.allclose(out.depth[0], 0.05)
