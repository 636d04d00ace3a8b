"""Small synthetic scenes and noisy predictions for the viewers' tests, benchmarks and examples.

Not a generator (that is ``sample_scenes``): a few bricks on the ground, some stacked, flat-shaded
silhouettes rendered with OpenCV, and a :class:`~core_model.prediction.Prediction` made from the
ground truth plus noise, so a viewer can be exercised without the network::

    from viewers.testing import make_scene, noisy_prediction
    scene = make_scene(tmp_path / "scene_0", n_bricks=8, n_views=4, seed=0)
    pred = noisy_prediction(scene, seed=0)
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from core_model.geometry import intrinsics, look_at, project, quat_from_yaw, quat_to_matrix
from core_model.library import BrickLibrary, load_library
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import Brick, Camera, Scene, load_scene, save_scene


def _render(scene: Scene, lib: BrickLibrary, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Painter's-algorithm silhouettes of view k: (H, W, 3) uint8 image, (H, W) mask, (B,) solo pixels."""
    cam = scene.cameras[k]
    img = np.full((cam.height, cam.width, 3), 200, np.uint8)
    img[cam.height // 2:] = 170  # a horizon, so the image is not flat
    mask = np.zeros((cam.height, cam.width), np.uint8)
    depth = [float(cam.project(b.position)[0, 2]) for b in scene.bricks]
    solo = np.zeros(len(scene.bricks), np.int64)
    for i in sorted(range(len(scene.bricks)), key=lambda i: -depth[i]):
        b = scene.bricks[i]
        verts = np.asarray(lib.shapes[b.shape].mesh.vertices) @ quat_to_matrix(b.quaternion).T + b.position
        uv = project(cam.K, cam.world_from_camera, verts)
        if np.isnan(uv).any():
            continue
        hull = cv2.convexHull(np.round(uv).astype(np.int32))
        colour = tuple(int(255 * c) for c in lib.textures[b.texture].color)
        cv2.fillConvexPoly(img, hull, colour)
        cv2.polylines(img, [hull], True, (40, 40, 40), 1)
        cv2.fillConvexPoly(mask, hull, i + 1)
        alone = np.zeros_like(mask)
        cv2.fillConvexPoly(alone, hull, 1)
        solo[i] = int(alone.sum())
    return img, mask, solo


def make_scene(
    folder: str | Path,
    *,
    n_bricks: int = 8,
    n_views: int = 4,
    seed: int = 0,
    library: str = "clevr",
    width: int = 320,
    height: int = 240,
    ground_truth: bool = True,
) -> Scene:
    """Write a synthetic scene folder and return it loaded.

    Bricks (library units) sit on a 3 x 3 grid of spacing 2.5 on the ground; every third brick is
    stacked on the previous one (edge ``(i - 1, i)``). Cameras look at the centre from a ring of radius
    9 at height 6 (``n_views`` evenly spaced yaws). With ``ground_truth=False`` the bricks, edges and
    order are left out of ``scene.json`` (a capture without labels); the images still show them.
    """
    rng = np.random.default_rng(seed)
    lib = load_library(library)
    shapes = [s for s in lib.shapes.values() if s.size[2] <= 1.0]
    textures = list(lib.textures)
    cams = []
    for k in range(n_views):
        a = 2 * math.pi * k / n_views + 0.4
        eye = np.array([9 * math.cos(a), 9 * math.sin(a), 6.0])
        cams.append(Camera(K=intrinsics(width, height, 50.0), world_from_camera=look_at(eye, (0, 0, 0.5)),
                           width=width, height=height, image=f"view_{k}.png", mask=f"mask_{k}.png",
                           name=f"view_{k}"))
    bricks: list[Brick] = []
    edges: list[tuple[int, int]] = []
    slots = [(x, y) for x in (-2.5, 0.0, 2.5) for y in (-2.5, 0.0, 2.5)]
    rng.shuffle(slots)
    slot = 0
    for i in range(n_bricks):
        shape = shapes[int(rng.integers(len(shapes)))]
        yaw = float(rng.uniform(-math.pi, math.pi))
        if i % 3 == 2 and bricks:
            below = bricks[-1]
            z = below.position[2] + lib.shapes[below.shape].size[2] / 2 + shape.size[2] / 2
            pos = np.array([below.position[0], below.position[1], z])
            edges.append((i - 1, i))
        else:
            x, y = slots[slot % len(slots)]
            slot += 1
            pos = np.array([x + rng.uniform(-0.3, 0.3), y + rng.uniform(-0.3, 0.3), shape.size[2] / 2])
        bricks.append(Brick(shape=shape.name, texture=textures[int(rng.integers(len(textures)))], position=pos,
                            quaternion=quat_from_yaw(yaw), yaw=yaw, keypoints=np.zeros((n_views, 2)),
                            visible_pixels=np.zeros(n_views, np.int64), visible_fraction=np.zeros(n_views)))
    scene = Scene(library=library, cameras=cams, bricks=bricks, edges=edges, order=list(range(n_bricks)))
    images, masks = [], []
    for k, cam in enumerate(cams):
        img, mask, solo = _render(scene, lib, k)
        images.append(img)
        masks.append(mask)
        for i, b in enumerate(bricks):
            b.keypoints[k] = cam.project(b.position)[0, :2]
            b.visible_pixels[k] = int((mask == i + 1).sum())
            b.visible_fraction[k] = min(1.0, b.visible_pixels[k] / max(solo[i], 1))
    if not ground_truth:
        scene.bricks, scene.edges, scene.order = [], [], []
        for c in cams:
            c.mask = None
        masks = None
    save_scene(scene, folder, images=images, masks=masks)
    return load_scene(folder)


def noisy_prediction(
    scene: Scene,
    *,
    seed: int = 0,
    position_noise: float = 0.05,
    keypoint_noise: float = 1.5,
    wrong: tuple[int, ...] = (),
    threshold: float = 0.5,
) -> Prediction:
    """A :class:`Prediction` from the scene's ground truth plus noise (for tests, without the network).

    Confidence per view is the true visible fraction plus noise (clipped to [0.02, 0.99]), keypoints are
    the true ones plus ``keypoint_noise`` pixels of Gaussian noise, positions the true ones plus
    ``position_noise`` (world units). Bricks in ``wrong`` get the next texture and are moved by 1.5 units.
    Predicted bricks are listed in reverse true order, so index i of the prediction is true brick B-1-i
    (tests must go through the matching, as ``evaluate`` does). Masks are the true masks relabelled.
    """
    rng = np.random.default_rng(seed)
    lib = load_library(scene.library)
    tex_names = list(lib.textures)
    n = len(scene.bricks)
    perm = list(range(n))[::-1]  # pred index -> true index
    bricks = []
    for p, t in enumerate(perm):
        b = scene.bricks[t]
        shape_probs = np.full(len(lib.shapes), 0.02)
        shape_probs[lib.shapes[b.shape].index] = 1.0
        texture = b.texture
        pos = b.position + rng.normal(0, position_noise, 3)
        if t in wrong:
            texture = tex_names[(lib.textures[b.texture].index + 1) % len(tex_names)]
            pos = pos + np.array([1.5, 0.0, 0.0])
        texture_probs = np.full(len(tex_names), 0.02)
        texture_probs[lib.textures[texture].index] = 1.0
        texture_probs[(lib.textures[texture].index + 3) % len(tex_names)] = 0.3
        conf = np.clip(b.visible_fraction + rng.normal(0, 0.05, scene.num_views), 0.02, 0.99)
        yaw = b.yaw + float(rng.normal(0, 0.03))
        bricks.append(PredictedBrick(
            shape=b.shape, texture=texture, shape_probs=shape_probs / shape_probs.sum(),
            texture_probs=texture_probs / texture_probs.sum(),
            keypoints=b.keypoints + rng.normal(0, keypoint_noise, b.keypoints.shape), confidence=conf,
            view_yaw=np.full(scene.num_views, yaw), position=pos, yaw=yaw, quaternion=quat_from_yaw(yaw),
            views_used=[k for k in range(scene.num_views) if conf[k] >= threshold], residual=0.01, query=p,
            exist=0.95,
        ))
    inv = {t: p for p, t in enumerate(perm)}
    edges = [(inv[i], inv[j]) for i, j in scene.edges]
    ep = np.full((n, n), 0.03)
    for i, j in edges:
        ep[i, j] = 0.9
    np.fill_diagonal(ep, 0.0)
    order = [inv[t] for t in scene.order]
    masks = []
    for k in range(scene.num_views):
        m = scene.mask(k)
        out = np.zeros_like(m) if m is not None else np.zeros((scene.cameras[k].height, scene.cameras[k].width), np.int32)
        if m is not None:
            for t in range(n):
                out[m == t + 1] = inv[t] + 1
        masks.append(out)
    return Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=ep, edges=edges,
                      order=order, count=float(n), threshold=threshold, masks=masks)
