"""Tiny synthetic scenes for the network tests (until sample_scenes' generators land).

Bricks are drawn as flat squares in their texture's mean colour around their projected centre,
nearest first, so masks, visibility and keypoints are consistent with the cameras.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core_model.geometry import intrinsics, look_at, project, quat_from_yaw
from core_model.library import load_library
from core_model.dataset import save_dataset_index
from core_model.scene import Brick, Camera, Scene, load_scene, save_scene


def make_synthetic_scene(rng: np.random.Generator, *, n_bricks: int = 2, n_views: int = 4, width: int = 80,
                         height: int = 64, library: str = "clevr") -> tuple[Scene, list, list]:
    lib = load_library(library)
    shapes, textures = list(lib.shapes), list(lib.textures)
    cams = []
    for k in range(n_views):
        az = math.radians(45 + 90 * k + rng.uniform(-10, 10))
        eye = np.array([9 * math.cos(az), 9 * math.sin(az), 7.0])
        cams.append(Camera(K=intrinsics(width, height, 40), world_from_camera=look_at(eye, [0, 0, 0.8]),
                           width=width, height=height, image=f"view_{k}.png", mask=f"mask_{k}.png"))
    base = rng.uniform(-1.5, 1.5, 2)
    specs = []
    for i in range(n_bricks):
        xy = base + (rng.uniform(-0.2, 0.2, 2) if i else 0) + (np.array([2.2 * i, 0]) if i % 2 == 0 and i else 0)
        z = 0.5 + (1.0 if i == 1 else 0.0)
        specs.append((shapes[int(rng.integers(len(shapes)))], textures[int(rng.integers(len(textures)))],
                      np.array([xy[0], xy[1], z]), float(rng.uniform(-math.pi, math.pi))))
    images, masks = [], []
    vis = np.zeros((n_bricks, n_views), np.int64)
    kps_all = np.zeros((n_bricks, n_views, 2))
    for k, c in enumerate(cams):
        img = np.full((height, width, 3), 40, np.uint8)
        m = np.zeros((height, width), np.uint8)
        depth = [float(c.project(p)[0, 2]) for _, _, p, _ in specs]
        for i in sorted(range(n_bricks), key=lambda j: -depth[j]):  # far first, near overwrites
            u, v = project(c.K, c.world_from_camera, specs[i][2])[0]
            kps_all[i, k] = (u, v)
            r = max(2, int(round(40 / depth[i] * 1.5)))
            ui, vi = int(round(u)), int(round(v))
            sl = (slice(max(vi - r, 0), max(vi + r + 1, 0)), slice(max(ui - r, 0), max(ui + r + 1, 0)))
            img[sl] = (np.array(lib.textures[specs[i][1]].color) * 255).astype(np.uint8)
            m[sl] = i + 1
        for i in range(n_bricks):
            vis[i, k] = int((m == i + 1).sum())
        images.append(img)
        masks.append(m)
    bricks = [Brick(s, t, p, quat_from_yaw(y), y, kps_all[i], vis[i], np.minimum(vis[i] / max(vis[i].max(), 1), 1.0))
              for i, (s, t, p, y) in enumerate(specs)]
    edges = [(0, 1)] if n_bricks >= 2 else []
    order = list(range(n_bricks))
    return Scene(library, cams, bricks, edges=edges, order=order, source={"generator": "test_network_synth"}), images, masks


def make_dataset(root: Path, n_scenes: int = 4, seed: int = 0, **kw) -> Path:
    rng = np.random.default_rng(seed)
    names = []
    for s in range(n_scenes):
        scene, images, masks = make_synthetic_scene(rng, n_bricks=int(rng.integers(2, 4)), **kw)
        name = f"scene_{s:04d}"
        save_scene(scene, root / name, images=images, masks=masks)
        names.append(name)
    n_val = max(1, n_scenes // 4)
    save_dataset_index(root, library=kw.get("library", "clevr"), splits={"train": names[:-n_val], "val": names[-n_val:]})
    return root


def test_synthetic_scenes_are_valid(tmp_path: Path):
    root = make_dataset(tmp_path / "ds", n_scenes=2)
    for name in ("scene_0000", "scene_0001"):
        sc = load_scene(root / name)
        assert sc.num_views == 4 and len(sc.bricks) >= 2
        assert sc.mask(0).max() >= 1
