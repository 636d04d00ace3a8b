"""Shared fixtures: a tiny valid scene written with the public API (no generator needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import intrinsics, look_at, project, quat_from_yaw
from core_model.scene import Brick, Camera, Scene, save_scene

REPO = Path(__file__).resolve().parents[1]


def make_scene(n_views: int = 2, size: int = 32, library: str = "clevr") -> tuple[Scene, list, list]:
    """A two-brick scene (cube on the ground, slab on top) with random images and coarse masks."""
    rng = np.random.default_rng(0)
    cams = []
    for k in range(n_views):
        az = math.radians(45 + 90 * k)
        eye = np.array([8 * math.cos(az), 8 * math.sin(az), 6.0])
        cams.append(Camera(K=intrinsics(size, size, 45), world_from_camera=look_at(eye, [0, 0, 0.5]),
                           width=size, height=size, image=f"view_{k}.png", mask=f"mask_{k}.png"))
    poses = [("cube", "red", np.array([0.0, 0.0, 0.5]), 0.3), ("slab", "blue", np.array([0.2, 0.0, 1.25]), 1.0)]
    bricks = []
    for shape, tex, pos, yaw in poses:
        kps = np.stack([project(c.K, c.world_from_camera, pos)[0] for c in cams])
        bricks.append(Brick(shape, tex, pos, quat_from_yaw(yaw), yaw, kps,
                            np.full(n_views, 20), np.full(n_views, 0.8)))
    scene = Scene("clevr", cams, bricks, edges=[(0, 1)], order=[0, 1], source={"generator": "test"})
    images = [rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for _ in cams]
    masks = []
    for c in cams:
        m = np.zeros((size, size), np.uint8)
        for i, b in enumerate(bricks):
            u, v = np.round(project(c.K, c.world_from_camera, b.position)[0]).astype(int)
            m[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3] = i + 1
        masks.append(m)
    return scene, images, masks


@pytest.fixture
def tiny_scene_dir(tmp_path: Path) -> Path:
    scene, images, masks = make_scene()
    return save_scene(scene, tmp_path / "scene_0000", images=images, masks=masks)
