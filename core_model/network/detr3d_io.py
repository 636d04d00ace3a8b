"""What DETR3D needs beside the house's data and what it gives back: cameras in, RawOutputs out.

    from core_model.network.detr3d_io import DETR3DSceneDataset, detr3d_collate, camera_tensors, detr3d_raw_outputs

* :class:`DETR3DSceneDataset` - :class:`~core_model.data.SceneDataset` items plus the cameras of the chosen
  views and the world-frame targets: ``intrinsics`` (K, 3, 3) and ``world_from_camera`` (K, 4, 4) as stored
  in the scene (pixels of each view's own image, OpenCV), ``image_wh`` (K, 2), ``position`` (M, 3) brick
  centres (world units), ``yaw_world`` (M, 2) = (sin(m yaw), cos(m yaw)), m = the shape's symmetry order
  (1 for none; zeros and ``rot_valid`` False for continuous symmetry, as the house's rotation target).
* :func:`detr3d_collate` - :func:`~core_model.data.collate` plus those keys (bricks padded to N queries).
* :func:`detr3d_raw_outputs` - the network's dict -> :class:`~core_model.prediction.RawOutputs`, so that
  ``core_model.predict`` turns DETR3D's outputs into a Prediction like the Neural Assembler's.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .. import geometry
from ..data import SceneDataset, collate, select_views
from ..prediction import RawOutputs
from ..scene import load_scene

CAMERA_KEYS = ("intrinsics", "world_from_camera", "image_wh")


def camera_tensors(cameras: list) -> dict[str, torch.Tensor]:
    """The chosen views' :class:`~core_model.scene.Camera` objects -> {intrinsics (K, 3, 3), world_from_camera
    (K, 4, 4), image_wh (K, 2)} float32."""
    return {"intrinsics": torch.tensor(np.stack([c.K for c in cameras]), dtype=torch.float32),
            "world_from_camera": torch.tensor(np.stack([c.world_from_camera for c in cameras]), dtype=torch.float32),
            "image_wh": torch.tensor([[c.width, c.height] for c in cameras], dtype=torch.float32)}


def yaw_targets(scene, library) -> np.ndarray:
    """(M, 2) world-frame (sin(m yaw), cos(m yaw)) per brick, m = its shape's symmetry (1 for none; zeros
    for continuous symmetry)."""
    out = np.zeros((len(scene.bricks), 2), np.float32)
    for i, b in enumerate(scene.bricks):
        sym = library.shapes[b.shape].symmetry
        if sym != 0:
            m = sym if sym > 0 else 1
            out[i] = (math.sin(m * b.yaw), math.cos(m * b.yaw))
    return out


class DETR3DSceneDataset(SceneDataset):
    """A :class:`~core_model.data.SceneDataset` whose items also carry the cameras and world-frame targets."""

    def __getitem__(self, idx: int) -> dict:
        out = super().__getitem__(idx)
        scene = load_scene(self.paths[idx])
        # The same draw as SceneDataset.__getitem__ (select_views is the first use of this generator there).
        rng = np.random.default_rng((self.seed, self.epoch, idx)) if self.augment else None
        views = select_views(scene.num_views, self.cfg.num_views, rng)
        out.update(camera_tensors([scene.cameras[v] for v in views]))
        out["position"] = torch.tensor(np.array([b.position for b in scene.bricks], np.float32).reshape(-1, 3))
        out["yaw_world"] = torch.from_numpy(yaw_targets(scene, self.library))
        return out


def detr3d_collate(items: list[dict], num_queries: int) -> dict[str, torch.Tensor]:
    """:func:`~core_model.data.collate` plus the cameras (B, K, ...) and position / yaw_world (B, N, ...)."""
    out = collate(items, num_queries)
    for key in CAMERA_KEYS:
        out[key] = torch.stack([it[key] for it in items])
    for key in ("position", "yaw_world"):
        buf = torch.zeros(len(items), num_queries, items[0][key].shape[-1])
        for b, it in enumerate(items):
            buf[b, : len(it[key])] = it[key]
        out[key] = buf
    return out


def forward_batch(net: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Run DETR3D (or its DDP wrapper) on a :func:`detr3d_collate` batch."""
    return net(batch["images"], *(batch[k] for k in CAMERA_KEYS))


@torch.no_grad()
def detr3d_raw_outputs(out: dict[str, torch.Tensor], scenes: list, views: list[list[int]], library) -> list[RawOutputs]:
    """DETR3D's outputs for B scenes (views ``views[b]`` of scene b) -> one RawOutputs each.

    DETR3D predicts each brick's centre and world yaw directly; RawOutputs speaks per view, so:

    * keypoints (N, K, 2): the predicted centre projected into each view (``geometry.project_with_depth``;
      a point behind a camera keeps its mirrored pixel, which still lies on the line through the camera
      centre and the point). Triangulating them gives the predicted centre back (every line passes through
      it), so ``core_model.predict`` and its threshold slider see the network's centre.
    * confidence, keypoint_score (N, K): 1 where the centre projects inside the view and in front of it
      (``view_valid``), 0 elsewhere: the views a brick's pose is read from (the fallback to the two most
      confident views still lands on the same centre).
    * rotation (N, K, 2): the world yaw as each view's (sin(m phi), cos(m phi)), phi = yaw - camera_yaw,
      m = the symmetry of the query's most probable shape (the shape ``predict`` picks).
    * count: the number of queries with sigmoid(exist) > 0.5 (DETR's rule; DETR3D has no count head).
    * masks: None (DETR3D predicts none; ``core_model.predict`` then stores no masks and mIoU reads "-").
    """
    syms = [library.shapes[name].symmetry for name in library.shapes]
    results = []
    for b, scene in enumerate(scenes):
        cams = [scene.cameras[v] for v in views[b]]
        pos = out["position"][b].double().numpy()  # (N, 3)
        n, k = pos.shape[0], len(cams)
        kps = np.zeros((n, k, 2))
        for j, cam in enumerate(cams):
            uvz = geometry.project_with_depth(cam.K, cam.world_from_camera, pos)
            bad = ~np.isfinite(uvz[:, :2]).all(axis=1)
            kps[:, j] = np.where(bad[:, None], [cam.K[0, 2], cam.K[1, 2]], uvz[:, :2])
        shape_probs = out["shape_logits"][b].float().softmax(-1).numpy()
        rsc = torch.nn.functional.normalize(out["rotation"][b].double(), dim=-1).numpy()
        rot = np.zeros((n, k, 2))
        cam_yaws = [geometry.camera_yaw(c.world_from_camera) for c in cams]
        for q in range(n):
            sym = syms[int(np.argmax(shape_probs[q]))]
            m = sym if sym > 0 else 1
            yaw = math.atan2(rsc[q, 0], rsc[q, 1]) / m
            for j, cy in enumerate(cam_yaws):
                rot[q, j] = geometry.yaw_sincos(yaw, cy, m)
        valid = out["view_valid"][b].float().numpy()
        exist = torch.sigmoid(out["exist"][b].float()).numpy()
        edge = torch.sigmoid(out["edge_logits"][b].float())
        edge.fill_diagonal_(0.0)
        results.append(RawOutputs(
            exist=exist.astype(np.float32), count=float((exist > 0.5).sum()),
            shape_probs=shape_probs.astype(np.float32),
            texture_probs=out["texture_logits"][b].float().softmax(-1).numpy().astype(np.float32),
            keypoints=kps, keypoint_score=valid.astype(np.float32), masks=None,
            rotation=rot.astype(np.float32), confidence=valid.astype(np.float32),
            edge_probs=edge.numpy().astype(np.float32),
        ))
    return results
