"""The raster's fast paths give exactly what the plain formulation gives (the search's costs depend on it)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core_model.library import load_library
from core_model.scene import load_scene
from core_model.sim.synthesis.cast import NEAR, _cast_convex
from core_model.sim.synthesis.labels import RasterLabels, box_proxy
from core_model.sim.synthesis.raster import Rasterizer, View, render_layers
from tests.fixtures.scenes import SAMPLES


def _reference_cast(n, e, Kinv, shade, boxes):
    """The plain formulation (planes on the last axis), pixel by pixel of each piece's own box."""
    out = []
    for p in range(len(n)):
        y0, y1, x0, x1 = boxes[p]
        coef = (n[p] @ Kinv[p]).astype(np.float32)
        u = (x0 + np.arange(x1 - x0) + 0.5).astype(np.float32)
        v = (y0 + np.arange(y1 - y0) + 0.5).astype(np.float32)
        den = u[None, :, None] * coef[:, 0] + v[:, None, None] * coef[:, 1] + coef[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = e[p].astype(np.float32) / den
        lower = np.where(den < 0, bound, -np.inf)
        upper = np.where(den > 0, bound, np.where(den == 0, bound, np.inf))
        face = lower.argmax(axis=-1)
        t_in = np.maximum(np.take_along_axis(lower, face[..., None], -1)[..., 0], NEAR)
        out.append((np.where(t_in <= upper.min(axis=-1), t_in, np.inf), shade[p][face]))
    return out


@pytest.mark.parametrize("lib", ["clevr", "lego_proxy"])
def test_cast_convex_matches_the_plain_formulation_bit_for_bit(lib):
    """Both casts (every plane; and by slabs, a box's or an even prism's planes paired, for the depth) give
    the plain formulation's depths exactly."""
    rng = np.random.default_rng(0)
    ras = Rasterizer("clevr" if lib == "clevr" else box_proxy(load_library("lego")))
    slabs = 0
    for shape in ras.library.shapes:
        for part in ras.parts(shape):
            if part.triangles is not None:
                continue
            P = 5
            R = np.linalg.qr(rng.normal(size=(P, 3, 3)))[0]
            t = np.column_stack([rng.normal(0, 0.3, (P, 2)), rng.uniform(3, 8, P)])
            sidx = rng.integers(0, len(part.normals), P)
            n = np.einsum("pij,pfj->pfi", R, part.normals[sidx])
            e = part.offsets[sidx] + np.einsum("pfi,pi->pf", n, t)
            K = np.array([[120.0, 0, 40], [0, 120, 35], [0, 0, 1]])
            Kinv = np.repeat(np.linalg.inv(K)[None], P, 0)
            shade = rng.uniform(0.2, 1, (P, n.shape[1])).astype(np.float32)
            centre = (t @ K.T)[:, :2] / t[:, 2:]  # the piece's centre in pixels: boxes of several sizes around it
            x0, y0 = (centre - rng.integers(1, 20, (P, 2))).astype(int).T
            boxes = np.column_stack([y0, y0 + rng.integers(2, 40, P), x0, x0 + rng.integers(2, 40, P)])
            depth, sh = _cast_convex(n, e, Kinv, shade, boxes)
            alone, _ = _cast_convex(n, e, Kinv, None, boxes)
            by_slabs = _cast_convex(n, e, Kinv, None, boxes, part.pairs)[0] if part.pairs is not None else alone
            slabs += part.pairs is not None
            for p, (d_ref, s_ref) in enumerate(_reference_cast(n, e, Kinv, shade, boxes)):
                h, w = d_ref.shape
                assert np.array_equal(depth[p, :h, :w], d_ref) and np.array_equal(alone[p, :h, :w], d_ref)
                assert np.array_equal(by_slabs[p, :h, :w], d_ref)
                hit = np.isfinite(d_ref)
                assert hit.any()
                assert np.array_equal(sh[p, :h, :w][hit], s_ref[hit])
    # every LEGO proxy and CLEVR's boxes and cylinder pair up (the triangular prism does not)
    assert slabs == len(ras.library.shapes) - (lib == "clevr")


@pytest.mark.parametrize("slabs", [False, True])
def test_a_ray_along_a_face_does_not_cut_the_box(slabs):
    """Camera looking straight at a box, the column of pixel centres through the principal point parallel
    to two side faces (denominators exactly 0; by slabs, plane b's would be -0.0 if taken as minus plane a's).
    Inside their slab that column must hit the box like its neighbours, outside it must not."""
    ras = Rasterizer(box_proxy(load_library("lego")), shade=False)
    part = ras.parts("brick_2x2")[0]
    assert part.pairs is not None
    K = np.array([[128.0, 0, 40.5], [0, 128, 30.5], [0, 0, 1]])  # powers of two: exact zeros
    Kinv = np.linalg.inv(K)[None]
    half = float(ras.library.shapes["brick_2x2"].size[0]) / 2
    for x_shift in (0.0, half + 0.5):  # the column inside the slab, then outside it (no hit)
        n = part.normals.copy()  # brick frame = camera frame, the brick 5 units in front
        t = np.array([x_shift, 0.0, 5.0])
        e = part.offsets + np.einsum("pfi,i->pf", n, t)
        boxes = np.array([[0, 61, 0, 81]])
        depth = _cast_convex(n, e, Kinv, None, boxes, part.pairs if slabs else None)[0][0]
        ref = _reference_cast(n, e, Kinv, np.ones((1, n.shape[1]), np.float32), boxes)[0][0]
        assert np.array_equal(depth, ref)
        column = depth[:, 40]  # pixel centre u = 40.5 = cx
        neighbour = depth[:, 39]
        if x_shift == 0.0:
            assert np.isfinite(neighbour).any() and np.array_equal(np.isfinite(column), np.isfinite(neighbour))
        else:
            assert not np.isfinite(column).any() and np.isfinite(depth[:, 41:]).any()


@pytest.mark.parametrize("lib", ["clevr", "lego"])
def test_depth_only_layers_and_batches_match_single_full_layers(lib):
    scene = load_scene(sorted((SAMPLES / lib).glob("scene_*"))[0])
    full, depth_only = Rasterizer(lib), Rasterizer(lib, shade=False)
    views = [View.of(c, scale=0.5) for c in scene.cameras]
    batch = depth_only.layers(views, scene.bricks)
    with_shade = full.layers(views, scene.bricks)
    for k, view in enumerate(views):
        for i, b in enumerate(scene.bricks):
            one = render_layers(full.parts(b.shape), [(b.position, b.quaternion, view)])[0]
            for lay in (batch[k][i], with_shade[k][i]):
                assert (lay.y0, lay.y1, lay.x0, lay.x1) == (one.y0, one.y1, one.x0, one.x1)
                assert np.array_equal(lay.depth, one.depth)
            assert batch[k][i].shade is None and np.array_equal(with_shade[k][i].shade, one.shade)
    with pytest.raises(ValueError, match="depth only"):
        depth_only.render(views, scene.bricks)


@pytest.mark.parametrize("lib", ["clevr", "lego"])
def test_crops_over_a_kept_composite_match_crops(lib):
    scene = load_scene(sorted((SAMPLES / lib).glob("scene_*"))[0])
    library = box_proxy(scene.library if not isinstance(scene.library, str) else load_library(scene.library))
    lab = RasterLabels(library)
    cams = [dataclasses.replace(c) for c in scene.cameras]
    first = scene.bricks[0]
    twin = dataclasses.replace(first)  # the same pose: every pixel a tie, the one first in the list shows
    bricks = [*scene.bricks, twin]
    rng = np.random.default_rng(5)
    fixed_sets = [list(range(1, len(bricks))), [0, len(bricks) - 1], [], list(range(len(bricks)))]
    for _ in range(3):
        fixed_sets.append(sorted(rng.choice(len(bricks), size=len(bricks) // 2, replace=False).tolist()))
    for fixed in fixed_sets:
        for _ in range(2):  # the second time from the kept composite
            boxes = [(k, 0, 0, c.width, c.height) for k, c in enumerate(cams)]
            for _ in range(6):
                k = int(rng.integers(len(cams)))
                w, h = cams[k].width, cams[k].height
                x0, y0 = int(rng.integers(0, w - 20)), int(rng.integers(0, h - 20))
                boxes.append((k, x0, y0, int(rng.integers(x0 + 5, w + 1)), int(rng.integers(y0 + 5, h + 1))))
            for a, b in zip(lab.crops(cams, boxes, bricks), lab.crops_over(cams, boxes, bricks, fixed)):
                assert a.dtype == b.dtype and np.array_equal(a, b)
    whole = lab.full(cams, bricks)
    assert any((m == 1).any() for m in whole) and not any((m == len(bricks)).any() for m in whole)


@pytest.mark.parametrize("lib", ["clevr", "lego"])
def test_a_batch_of_near_and_far_poses_matches_each_pose_alone(lib):
    """A move's candidates are rendered in one batch (``RasterLabels.crops_many``); pieces are cast in buckets
    of about the same box size. Bricks of one shape near the camera and far from it, in one batch, give
    exactly the layers each gives alone."""
    scene = load_scene(sorted((SAMPLES / lib).glob("scene_*"))[0])
    ras = Rasterizer(lib, shade=False)
    view = View.of(scene.cameras[0], scale=0.5)
    b = scene.bricks[0]
    eye = np.asarray(scene.cameras[0].world_from_camera, float)[:3, 3]
    poses = [(eye + f * (np.asarray(b.position, float) - eye), b.quaternion, view) for f in (0.45, 0.6, 1.0, 1.7)]
    parts = ras.parts(b.shape)
    batch = render_layers(parts, poses, shade=False)
    sizes = {(lay.y1 - lay.y0) * (lay.x1 - lay.x0) for lay in batch}
    assert max(sizes) > 4 * min(sizes)  # the boxes differ enough to fall into different buckets
    for pose, lay in zip(poses, batch):
        one = render_layers(parts, [pose], shade=False)[0]
        assert (lay.y0, lay.y1, lay.x0, lay.x1) == (one.y0, one.y1, one.x0, one.x1)
        assert np.array_equal(lay.depth, one.depth)


@pytest.mark.parametrize("shade", [False, True])
@pytest.mark.parametrize("lib", ["clevr", "lego_proxy"])
def test_shapes_of_one_family_are_rendered_in_one_batch_with_the_same_layers(lib, shade, monkeypatch):
    """Shapes whose mesh is one convex piece with the same plane structure (the LEGO box proxy's twelve,
    CLEVR's four boxes) are cast in one batch (``Rasterizer.layers``): one call for every shape of the family,
    and each layer exactly what its shape alone gives."""
    from core_model.sim.synthesis import raster

    library = load_library("clevr") if lib == "clevr" else box_proxy(load_library("lego"))
    scene = load_scene(sorted((SAMPLES / ("clevr" if lib == "clevr" else "lego")).glob("scene_*"))[0])
    views = [View.of(c, scale=0.5) for c in scene.cameras]
    b = scene.bricks[0]
    bricks = [dataclasses.replace(b, shape=name, position=np.asarray(b.position, float) + [0.3 * i, -0.2 * i, 0.0])
              for i, name in enumerate(library.shapes)]
    calls = []
    real = raster.render_layers
    monkeypatch.setattr(raster, "render_layers", lambda *a, **k: calls.append(len(a[1])) or real(*a, **k))
    ras = Rasterizer(library, shade=shade)
    rows = ras.layers(views, bricks)
    families = {ras._kin(name)[0] for name in library.shapes if ras._kin(name) is not None}
    alone = len(library.shapes) - sum(ras._kin(name) is not None for name in library.shapes)
    assert len(calls) == len(families) + alone < len(library.shapes)
    for k, view in enumerate(views):
        for i, brick in enumerate(bricks):
            one = real(ras.parts(brick.shape), [(brick.position, brick.quaternion, view)], shade=shade)[0]
            lay = rows[k][i]
            assert (lay.y0, lay.y1, lay.x0, lay.x1) == (one.y0, one.y1, one.x0, one.x1)
            assert np.array_equal(lay.depth, one.depth)
            assert (lay.shade is None and one.shade is None) or np.array_equal(lay.shade, one.shade)
    assert any(not lay.empty for row in rows for lay in row)
