"""Typed prediction objects: what the network says about one scene, and what inference derives from it.

Two layers, so that the network, the inference step and the viewers stay decoupled:

* :class:`RawOutputs` - the network's per-query outputs for one scene, as numpy arrays in the
  scene's own pixel coordinates. Produced by the model (``core_model.network``), consumed by
  ``core_model.predict``.
* :class:`Prediction` / :class:`PredictedBrick` - the selected bricks with their triangulated
  poses, the support graph and the assembly order. Produced by ``core_model.predict``, stored as
  ``prediction.json`` (+ ``pred_mask_{k}.png``) beside the scene, read by the viewers, ``evaluate``
  and playback. See docs/format.md.

Shapes: N queries (or selected bricks), K views, S shapes, T textures, (H, W) image size.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .io import atomic_write_json, read_image, write_png

PREDICTION_FORMAT = "neural-assembler-prediction"
PREDICTION_VERSION = 1
PREDICTION_FILE = "prediction.json"
#: The view-confidence threshold (the paper's 0.66): a view is used for a brick's pose when its
#: confidence (predicted mask IoU) exceeds it. Inference, evaluation, training's validation metrics and
#: the inspector's slider start from it; a ``prediction.json`` without a ``threshold`` field reads as it.
DEFAULT_THRESHOLD = 0.66


@dataclass
class RawOutputs:
    """Network outputs for one scene (numpy, N queries, K views).

    Attributes:
        exist: (N,) probability that query n is a brick of the scene.
        count: predicted number of bricks (float, before rounding).
        shape_probs: (N, S) softmax over the library's shapes (library index order).
        texture_probs: (N, T) softmax over the library's textures.
        keypoints: (N, K, 2) keypoint (projected brick centre) in pixels (u, v) of view k's image.
        keypoint_score: (N, K) peak value of the keypoint heatmap (0..1).
        masks: (N, K, H, W) float32 mask probabilities at the image resolution.
        rotation: (N, K, 2) (sin(m phi), cos(m phi)) where phi = yaw - camera_yaw(view k) and m is the
            z-symmetry order of the brick's shape (m = 1 when the shape has none; meaningless for
            continuous symmetry). See ``core_model.geometry.camera_yaw``.
        confidence: (N, K) predicted IoU of the predicted mask with the true one, per view.
        edge_probs: (N, N) [i, j] = probability that brick j rests on brick i.
    """

    exist: np.ndarray
    count: float
    shape_probs: np.ndarray
    texture_probs: np.ndarray
    keypoints: np.ndarray
    keypoint_score: np.ndarray
    masks: np.ndarray
    rotation: np.ndarray
    confidence: np.ndarray
    edge_probs: np.ndarray


@dataclass
class PredictedBrick:
    """One predicted brick.

    ``shape_probs``/``texture_probs`` are over the library (index order) so viewers can show the top
    alternatives. ``views_used`` are the views whose confidence passed the threshold (or the fallback,
    see docs/metrics.md), ``residual`` the mean distance of the used rays to the triangulated point.
    ``query`` is the index of the network query the brick came from.
    """

    shape: str
    texture: str
    shape_probs: np.ndarray  # (S,)
    texture_probs: np.ndarray  # (T,)
    keypoints: np.ndarray  # (K, 2) pixels
    confidence: np.ndarray  # (K,)
    view_yaw: np.ndarray  # (K,) world yaw (radians) read from each view
    position: np.ndarray  # (3,)
    yaw: float
    quaternion: np.ndarray  # (4,) w, x, y, z
    views_used: list[int]
    residual: float
    fallback: str = ""  # "" | "two_most_confident" | "ground_plane" | ... (docs/metrics.md)
    query: int = -1
    exist: float = 1.0
    mask_iou_pred: np.ndarray | None = None  # (K,) same as confidence, kept for clarity in viewers


@dataclass
class Prediction:
    """The prediction for one scene."""

    scene: str
    library: str
    bricks: list[PredictedBrick]
    edge_probs: np.ndarray  # (B, B) over the predicted bricks: [i, j] = P(j rests on i)
    edges: list[tuple[int, int]]
    order: list[int]
    count: float
    threshold: float
    masks: list[np.ndarray] | None = None  # per view (H, W) int: predicted brick index + 1, 0 = none
    checkpoint: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    path: Path | None = None

    @property
    def num_bricks(self) -> int:
        return len(self.bricks)


def _arr(x) -> list:
    return np.asarray(x, dtype=np.float64).round(6).tolist()


def prediction_to_dict(pred: Prediction) -> dict:
    return {
        "format": PREDICTION_FORMAT,
        "version": PREDICTION_VERSION,
        "scene": pred.scene,
        "library": pred.library,
        "count": float(pred.count),
        "threshold": float(pred.threshold),
        "checkpoint": pred.checkpoint,
        "timing": pred.timing,
        "bricks": [
            {
                "shape": b.shape, "texture": b.texture,
                "shape_probs": _arr(b.shape_probs), "texture_probs": _arr(b.texture_probs),
                "pixel_coords": _arr(b.keypoints), "confidence": _arr(b.confidence),
                "view_yaw": _arr(b.view_yaw), "3d_coords": _arr(b.position), "yaw": float(b.yaw),
                "quaternion": _arr(b.quaternion), "views_used": [int(v) for v in b.views_used],
                "residual": float(b.residual), "fallback": b.fallback, "query": int(b.query),
                "exist": float(b.exist),
            }
            for b in pred.bricks
        ],
        "edge_probs": _arr(pred.edge_probs) if len(pred.bricks) else [],
        "edges": [[int(i), int(j)] for i, j in pred.edges],
        "order": [int(x) for x in pred.order],
        "masks": [f"pred_mask_{k}.png" for k in range(len(pred.masks))] if pred.masks is not None else None,
    }


def save_prediction(pred: Prediction, scene_dir: str | os.PathLike) -> Path:
    """Write ``prediction.json`` and ``pred_mask_{k}.png`` into ``scene_dir`` (each file atomically)."""
    folder = Path(scene_dir)
    if pred.masks is not None:
        for k, m in enumerate(pred.masks):
            write_png(folder / f"pred_mask_{k}.png", np.asarray(m).astype(np.uint8))
    out = atomic_write_json(folder / PREDICTION_FILE, prediction_to_dict(pred))
    pred.path = folder
    return out


class PredictionFormatError(InputError):
    """``prediction.json`` is malformed; the message names the file and the field."""


def load_prediction(scene_dir: str | os.PathLike) -> Prediction:
    folder = Path(scene_dir)
    f = folder / PREDICTION_FILE if folder.is_dir() else folder
    folder = f.parent
    try:
        d = json.loads(f.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PredictionFormatError(f"{f}: file not found") from None
    except json.JSONDecodeError as e:
        raise PredictionFormatError(f"{f}: invalid JSON at line {e.lineno}: {e.msg}") from None
    if not isinstance(d, dict) or d.get("format") != PREDICTION_FORMAT:
        raise PredictionFormatError(f"{f}: format: expected '{PREDICTION_FORMAT}'")
    bricks = []
    for i, b in enumerate(d.get("bricks", [])):
        try:
            bricks.append(
                PredictedBrick(
                    shape=b["shape"], texture=b["texture"],
                    shape_probs=np.asarray(b["shape_probs"], dtype=np.float64),
                    texture_probs=np.asarray(b["texture_probs"], dtype=np.float64),
                    keypoints=np.asarray(b["pixel_coords"], dtype=np.float64).reshape(-1, 2),
                    confidence=np.asarray(b["confidence"], dtype=np.float64),
                    view_yaw=np.asarray(b["view_yaw"], dtype=np.float64),
                    position=np.asarray(b["3d_coords"], dtype=np.float64),
                    yaw=float(b["yaw"]), quaternion=np.asarray(b["quaternion"], dtype=np.float64),
                    views_used=[int(v) for v in b["views_used"]], residual=float(b["residual"]),
                    fallback=str(b.get("fallback", "")), query=int(b.get("query", -1)),
                    exist=float(b.get("exist", 1.0)),
                )
            )
        except (KeyError, TypeError, ValueError) as e:
            raise PredictionFormatError(f"{f}: bricks[{i}]: missing or malformed field {e}") from None
    masks = None
    if d.get("masks"):
        masks = []
        for k, name in enumerate(d["masks"]):
            p = folder / name
            if not p.exists():
                raise PredictionFormatError(f"{p}: masks[{k}]: file not found")
            masks.append(read_image(p).astype(np.int32))
    n = len(bricks)
    ep = np.asarray(d.get("edge_probs", []), dtype=np.float64)
    if n and ep.shape != (n, n):
        raise PredictionFormatError(f"{f}: edge_probs: expected {n}x{n}, got {list(ep.shape)}")
    return Prediction(
        scene=str(d.get("scene", folder.name)), library=str(d.get("library", "")), bricks=bricks,
        edge_probs=ep.reshape(n, n), edges=[tuple(e) for e in d.get("edges", [])],
        order=[int(x) for x in d.get("order", [])], count=float(d.get("count", n)),
        threshold=float(d.get("threshold", DEFAULT_THRESHOLD)), masks=masks, checkpoint=d.get("checkpoint", {}),
        timing=d.get("timing", {}), path=folder,
    )
