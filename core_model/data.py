"""Training data: a torch Dataset over scene folders, its targets, and the padding collate.

    from core_model.data import SceneDataset, collate, library_tensors
    ds = SceneDataset("data/clevr", cfg, split="train", augment=True)
    batch = collate([ds[0], ds[1]], num_queries=cfg.num_queries)

Per scene (M bricks, K views, (R, R) = cfg.image_size, (Hh, Wh) = cfg.heatmap_size):

    images     (K, 3, R, R) float in [0, 1], views resized anisotropically to R x R
    heatmap    (M, K, Hh, Wh) Gaussian (sigma = cfg.heatmap_sigma cells) around the keypoint, 1 at its cell
    mask       (M, K, Hh, Wh) 1 where the brick's visible mask (mask_{k}.png) covers >= half of the cell
    keypoints  (M, K, 2) keypoint (u + 0.5) / W, (v + 0.5) / H: normalised image coordinates
    kp_valid   (M, K) bool: the brick is visible in view k and its keypoint lies inside the image
    visible    (M, K) bool: the brick has visible pixels in view k
    rotation   (M, K, 2) (sin(m phi), cos(m phi)), phi = yaw - camera_yaw(view k), m = shape symmetry
    rot_valid  (M,) bool: False for continuous symmetry (no rotation loss)
    shape, texture (M,) long library indices; adjacency (M, M) float [i, j] = 1 if j rests on i
    count      () float

``collate`` pads M to N queries and adds ``valid`` (B, N) bool.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .config import ModelConfig
from .dataset import scene_dirs
from .geometry import camera_yaw
from .library import BrickLibrary, load_library
from .scene import Problem, Scene, SceneFormatError, load_scene


def select_views(available: int, k: int, rng: np.random.Generator | None = None) -> list[int]:
    """Which views to feed: the first k (inference), or a sorted random k-subset when ``rng`` is given."""
    k = min(k, available)
    if rng is None:
        return list(range(k))
    return sorted(rng.choice(available, size=k, replace=False).tolist())


def library_tensors(library: BrickLibrary, cfg: ModelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(points (S, 1024, 3) scaled by the library's largest extent, textures (T, 3, R, R) in [0, 1])."""
    pts = torch.from_numpy(library.shape_points())
    pts = pts / pts.abs().max().clamp(min=1e-6)
    tex = torch.from_numpy(library.texture_images()).permute(0, 3, 1, 2).float() / 255.0
    tex = F.interpolate(tex, size=(cfg.texture_size, cfg.texture_size), mode="area")
    return pts, tex


def scene_images(scene: Scene, views: list[int], size: int) -> torch.Tensor:
    """(K, 3, size, size) float in [0, 1]: the chosen views resized."""
    out = []
    for k in views:
        img = torch.from_numpy(np.ascontiguousarray(scene.image(k))).permute(2, 0, 1).float().unsqueeze(0) / 255.0
        out.append(F.interpolate(img, size=(size, size), mode="bilinear", align_corners=False, antialias=True)[0])
    return torch.stack(out)


def color_jitter(img: torch.Tensor, rng: np.random.Generator, strength: float) -> torch.Tensor:
    """Brightness, contrast and saturation jitter of one (3, H, W) image by factors in 1 +- strength."""
    b, c, s = (1 + strength * (2 * rng.random(3) - 1)).tolist()
    img = img * b
    mean = img.mean()
    img = (img - mean) * c + mean
    gray = img.mean(dim=0, keepdim=True)
    img = (img - gray) * s + gray
    return img.clamp(0, 1)


def keypoint_heatmap(xy: np.ndarray, size: tuple[int, int], sigma: float) -> np.ndarray:
    """(Hh, Wh) Gaussian around cell coordinates xy (x, y) (cell centres at integers), 1 at the nearest cell."""
    hh, wh = size
    ys, xs = np.mgrid[0:hh, 0:wh]
    g = np.exp(-((xs - xy[0]) ** 2 + (ys - xy[1]) ** 2) / (2 * sigma**2)).astype(np.float32)
    cx, cy = int(round(xy[0])), int(round(xy[1]))
    if 0 <= cx < wh and 0 <= cy < hh:
        g[cy, cx] = 1.0
    return g


def scene_targets(scene: Scene, library: BrickLibrary, cfg: ModelConfig, views: list[int]) -> dict[str, torch.Tensor]:
    """Targets of one scene for the chosen views (module docstring)."""
    m, k = len(scene.bricks), len(views)
    hh = wh = cfg.heatmap_size
    heat = np.zeros((m, k, hh, wh), np.float32)
    masks = torch.zeros(m, k, hh, wh)
    kps = np.zeros((m, k, 2), np.float32)
    kp_valid = np.zeros((m, k), bool)
    visible = np.zeros((m, k), bool)
    rot = np.zeros((m, k, 2), np.float32)
    rot_valid = np.zeros(m, bool)
    shape_idx = np.zeros(m, np.int64)
    tex_idx = np.zeros(m, np.int64)
    for i, b in enumerate(scene.bricks):
        shape = library.shapes[b.shape]
        shape_idx[i], tex_idx[i] = shape.index, library.textures[b.texture].index
        sym = shape.symmetry
        rot_valid[i] = sym != 0
        for j, v in enumerate(views):
            cam = scene.cameras[v]
            u, vv = b.keypoints[v]
            kps[i, j] = ((u + 0.5) / cam.width, (vv + 0.5) / cam.height)
            visible[i, j] = b.visible_pixels[v] > 0
            inside = 0 <= u < cam.width and 0 <= vv < cam.height
            kp_valid[i, j] = visible[i, j] and inside
            if kp_valid[i, j]:
                cell = ((u + 0.5) * wh / cam.width - 0.5, (vv + 0.5) * hh / cam.height - 0.5)
                heat[i, j] = keypoint_heatmap(np.array(cell), (hh, wh), cfg.heatmap_sigma)
            if sym != 0:
                phi = (sym if sym > 0 else 1) * (b.yaw - camera_yaw(cam.world_from_camera))
                rot[i, j] = (math.sin(phi), math.cos(phi))
    for j, v in enumerate(views):
        mk = scene.mask(v)
        if mk is None or m == 0:
            continue
        onehot = torch.from_numpy(mk)[None] == torch.arange(1, m + 1)[:, None, None]  # (M, H, W)
        masks[:, j] = (F.interpolate(onehot[None].float(), size=(hh, wh), mode="area")[0] >= 0.5).float()
    adj = np.zeros((m, m), np.float32)
    for a, c in scene.edges:
        adj[a, c] = 1.0
    t = lambda x: torch.from_numpy(x)  # noqa: E731
    return {"heatmap": t(heat), "mask": masks, "keypoints": t(kps), "kp_valid": t(kp_valid), "visible": t(visible),
            "rotation": t(rot), "rot_valid": t(rot_valid), "shape": t(shape_idx), "texture": t(tex_idx),
            "adjacency": t(adj), "count": torch.tensor(float(m))}


class SceneDataset(torch.utils.data.Dataset):
    """Scenes of a dataset folder (or an explicit list of scene folders) as network inputs + targets.

    ``augment`` samples a random K-subset of the views and jitters colours; otherwise the first K views.
    """

    def __init__(self, data: str | os.PathLike | list, cfg: ModelConfig, *, split: str = "all",
                 library: BrickLibrary | None = None, augment: bool = False, jitter: float = 0.2,
                 max_scenes: int | None = None, seed: int = 0):
        self.paths = [Path(x) for x in data] if isinstance(data, (list, tuple)) else scene_dirs(data, split)
        if max_scenes is not None:
            self.paths = self.paths[:max_scenes]
        if not self.paths:
            raise SceneFormatError(Problem(str(data), "splits", f"split {split!r} holds no scenes"))
        self.cfg, self.augment, self.jitter, self.seed = cfg, augment, jitter, seed
        first = load_scene(self.paths[0])
        self.library = library or load_library(first.library)
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.paths)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __getitem__(self, idx: int) -> dict:
        scene = load_scene(self.paths[idx])
        f = str(scene.path / "scene.json")
        if scene.library != self.library.name:
            raise SceneFormatError(Problem(f, "library", f"is {scene.library!r}, the dataset uses {self.library.name!r}"))
        if len(scene.bricks) > self.cfg.num_queries:
            raise SceneFormatError(Problem(f, "bricks", f"{len(scene.bricks)} bricks, more than the model's "
                                           f"{self.cfg.num_queries} queries (num_queries)"))
        if scene.num_views < self.cfg.num_views:
            raise SceneFormatError(Problem(f, "cameras", f"{scene.num_views} views, the config needs num_views="
                                           f"{self.cfg.num_views}"))
        rng = np.random.default_rng((self.seed, self.epoch, idx)) if self.augment else None
        views = select_views(scene.num_views, self.cfg.num_views, rng)
        images = scene_images(scene, views, self.cfg.image_size)
        if self.augment and self.jitter > 0:
            images = torch.stack([color_jitter(im, rng, self.jitter) for im in images])
        out = scene_targets(scene, self.library, self.cfg, views)
        out["images"] = images
        out["index"] = torch.tensor(idx)
        return out


def collate(items: list[dict], num_queries: int) -> dict[str, torch.Tensor]:
    """Stack scenes, padding the brick axis M to ``num_queries``; adds ``valid`` (B, N) bool."""
    n = num_queries
    out: dict[str, torch.Tensor] = {"images": torch.stack([it["images"] for it in items]),
                                    "count": torch.stack([it["count"] for it in items]),
                                    "index": torch.stack([it["index"] for it in items])}
    valid = torch.zeros(len(items), n, dtype=torch.bool)
    for b, it in enumerate(items):
        valid[b, : len(it["shape"])] = True
    out["valid"] = valid
    for key in ("heatmap", "mask", "keypoints", "kp_valid", "visible", "rotation", "rot_valid", "shape", "texture"):
        first = items[0][key]
        buf = torch.zeros((len(items), n) + tuple(first.shape[1:]), dtype=first.dtype)
        for b, it in enumerate(items):
            buf[b, : len(it[key])] = it[key]
        out[key] = buf
    adj = torch.zeros(len(items), n, n)
    for b, it in enumerate(items):
        m = len(it["shape"])
        adj[b, :m, :m] = it["adjacency"]
    out["adjacency"] = adj
    return out
