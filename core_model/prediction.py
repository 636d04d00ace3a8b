"""Typed prediction objects: what the network says about one scene, and what inference derives from it.

Two layers, so that the network, the inference step and the viewers stay decoupled:

* :class:`RawOutputs` - the network's per-query outputs for one scene, as numpy arrays in the
  scene's own pixel coordinates. Produced by the model (``core_model.network``), consumed by
  ``core_model.predict``.
* :class:`Prediction` / :class:`PredictedBrick` - the selected bricks with their triangulated
  poses, the support graph and the assembly order. Produced by ``core_model.predict``, stored as
  ``prediction.json`` (+ ``pred_mask_{k}_{token}.png``) beside the scene, read by the viewers, ``evaluate``
  and playback. See docs/format.md.

Shapes: N queries (or selected bricks), K views, S shapes, T textures, (H, W) image size.
"""

from __future__ import annotations

import math
import os
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .graph import check_order, find_cycle
from .io import UnreadableFileError, atomic_write_json, first_nonfinite, read_image, read_json_file, write_png

PREDICTION_FORMAT = "neural-assembler-prediction"
PREDICTION_VERSION = 1
PREDICTION_FILE = "prediction.json"
#: Beside a refined ``prediction.json`` (``predict --refine``): the network's own prediction, same format.
PREDICTION_NETWORK_FILE = "prediction_network.json"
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
        masks: (N, K, H, W) float32 mask probabilities at the image resolution, or None for a network that
            predicts no masks (the DETR3D baseline).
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
    #: True when the scene may hold more bricks than the network has queries (its predicted count, or the
    #: scene's own brick list, exceeds them): every query was kept and bricks beyond them are missing.
    truncated_to_queries: bool = False
    #: The inference-by-synthesis record (``core_model.sim.synthesis``; docs/format.md "refinement"), or
    #: None for the network's own prediction.
    refinement: dict | None = None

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
        "truncated_to_queries": bool(pred.truncated_to_queries),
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
        **({"refinement": pred.refinement} if pred.refinement is not None else {}),
    }


#: Mask file prefix per prediction file: ``{prefix}_{k}.png`` (before per-write tokens) or
#: ``{prefix}_{k}_{token}.png``.
MASK_PREFIX = {PREDICTION_FILE: "pred_mask", PREDICTION_NETWORK_FILE: "pred_network_mask"}


def _mask_file(prefix: str) -> re.Pattern:
    return re.compile(re.escape(prefix) + r"_\d+(?:_[0-9a-f]{8})?\.png")


def save_prediction(pred: Prediction, scene_dir: str | os.PathLike, file: str = PREDICTION_FILE) -> Path:
    """Write ``prediction.json`` (or ``file``, one of :data:`MASK_PREFIX`) and its mask files into
    ``scene_dir`` as one unit.

    The masks get names of their own for this write (``pred_mask_{k}_{token}.png``, ``token`` 8 hex
    digits; ``pred_network_mask_...`` for ``prediction_network.json``), then the file naming them replaces
    the old one (atomic rename), and only then are the masks of its earlier writes removed. A reader
    therefore sees the old pair or the new pair, never new masks with an old file, whenever the process
    is killed.
    """
    folder = Path(scene_dir)
    prefix = MASK_PREFIX[file]
    if (folder / file).is_dir():
        raise PredictionFormatError(f"{folder / file}: is a folder: cannot write the prediction there")
    d = prediction_to_dict(pred)
    if pred.masks is not None:
        token = secrets.token_hex(4)
        while any(folder.glob(f"{prefix}_*_{token}.png")):  # never overwrite the masks the file names now
            token = secrets.token_hex(4)
        d["masks"] = [f"{prefix}_{k}_{token}.png" for k in range(len(pred.masks))]
        for name, m in zip(d["masks"], pred.masks):
            write_png(folder / name, np.asarray(m).astype(np.uint8))
    if file == PREDICTION_FILE and pred.refinement is None:  # the network's own: a refinement's copy is stale
        remove_network_prediction(folder)
    out = atomic_write_json(folder / file, d)
    keep = set(d["masks"] or [])
    pattern = _mask_file(prefix)
    for old in folder.iterdir():
        if pattern.fullmatch(old.name) and old.name not in keep:
            old.unlink(missing_ok=True)
    pred.path = folder
    return out


def remove_network_prediction(scene_dir: str | os.PathLike) -> None:
    """Remove a ``prediction_network.json`` and its masks from ``scene_dir`` (:func:`save_prediction` does it
    before it writes a network's prediction as ``prediction.json``: an older refinement's copy is stale)."""
    folder = Path(scene_dir)
    (folder / PREDICTION_NETWORK_FILE).unlink(missing_ok=True)
    pattern = _mask_file(MASK_PREFIX[PREDICTION_NETWORK_FILE])
    for old in folder.iterdir():
        if pattern.fullmatch(old.name):
            old.unlink(missing_ok=True)


class PredictionFormatError(InputError):
    """``prediction.json`` is malformed; the message names the file and the field."""


def _field(f: Path, where: str, what: str) -> PredictionFormatError:
    return PredictionFormatError(f"{f}: {where}: {what}")


#: Largest magnitude of any number in prediction.json (world units, pixels, radians): far beyond any real
#: scene, small enough that squares and norms of it never overflow float64.
MAX_MAGNITUDE = 1e6


def _number(v, f: Path, where: str, lo: float = -MAX_MAGNITUDE, hi: float = MAX_MAGNITUDE) -> float:
    """A finite real in [lo, hi] (not a bool, not NaN), else PredictionFormatError naming ``where``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise _field(f, where, f"expected a finite number in [{lo:g}, {hi:g}], got {v!r:.60}")
    return float(v)


def _integer(v, f: Path, where: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _field(f, where, f"expected an integer in [{lo}, {hi}], got {v!r:.60}")
    return v


def _array(v, f: Path, where: str, shape: tuple, lo: float = -MAX_MAGNITUDE, hi: float = MAX_MAGNITUDE) -> np.ndarray:
    """A finite float64 array of ``shape`` (None = any length) with values in [lo, hi]."""
    bad = f"expected {'x'.join('N' if n is None else str(n) for n in shape)} finite numbers"
    if not isinstance(v, list):
        raise _field(f, where, f"{bad}, got {type(v).__name__}")
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise _field(f, where, f"{bad}, got a list of other values") from None
    if a.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, a.shape)):
        raise _field(f, where, f"{bad}, got shape {list(a.shape)}")
    if not np.isfinite(a).all() or (a.size and (a.min() < lo or a.max() > hi)):
        raise _field(f, where, f"{bad} in [{lo:g}, {hi:g}]")
    return a


def _text(v, f: Path, where: str) -> str:
    if not isinstance(v, str):
        raise _field(f, where, f"expected a string, got {v!r:.60}")
    return v


def _read_json(f: Path):
    """The parsed file (``core_model.io.read_json_file``: a regular file, bounded size and nesting, UTF-8),
    or PredictionFormatError with its one line."""
    try:
        return read_json_file(f)
    except UnreadableFileError as e:
        raise PredictionFormatError(str(e)) from None


def _load_brick(b, i: int, f: Path, K: int | None) -> PredictedBrick:
    """One entry of ``bricks``, every field checked; K = the view count of bricks[0] (None for the first)."""
    w = f"bricks[{i}]"
    if not isinstance(b, dict):
        raise _field(f, w, f"expected an object, got {type(b).__name__}")
    for key in ("shape", "texture", "shape_probs", "texture_probs", "pixel_coords", "confidence", "view_yaw",
                "3d_coords", "yaw", "quaternion", "views_used", "residual"):
        if key not in b:
            raise _field(f, f"{w}.{key}", "missing")
    kp = _array(b["pixel_coords"], f, f"{w}.pixel_coords", (K, 2))
    K = kp.shape[0]
    if K < 1:
        raise _field(f, f"{w}.pixel_coords", "expected at least one view")
    quat = _array(b["quaternion"], f, f"{w}.quaternion", (4,))
    if np.linalg.norm(quat) < 1e-9:
        raise _field(f, f"{w}.quaternion", "must not be zero")
    views = b["views_used"]
    if not isinstance(views, list):
        raise _field(f, f"{w}.views_used", f"expected a list of view indices, got {views!r:.60}")
    return PredictedBrick(
        shape=_text(b["shape"], f, f"{w}.shape"), texture=_text(b["texture"], f, f"{w}.texture"),
        shape_probs=_array(b["shape_probs"], f, f"{w}.shape_probs", (None,), 0.0, 1.0),
        texture_probs=_array(b["texture_probs"], f, f"{w}.texture_probs", (None,), 0.0, 1.0),
        keypoints=kp, confidence=_array(b["confidence"], f, f"{w}.confidence", (K,), 0.0, 1.0),
        view_yaw=_array(b["view_yaw"], f, f"{w}.view_yaw", (K,)),
        position=_array(b["3d_coords"], f, f"{w}.3d_coords", (3,)), yaw=_number(b["yaw"], f, f"{w}.yaw"),
        quaternion=quat / np.linalg.norm(quat),
        views_used=[_integer(v, f, f"{w}.views_used[{k}]", 0, K - 1) for k, v in enumerate(views)],
        residual=_number(b["residual"], f, f"{w}.residual", 0.0),
        fallback=_text(b.get("fallback", ""), f, f"{w}.fallback"),
        query=_integer(b.get("query", -1), f, f"{w}.query", -1, 10**6),
        exist=_number(b.get("exist", 1.0), f, f"{w}.exist", 0.0, 1.0),
    )


def _load_masks(d: dict, f: Path, n: int) -> list[np.ndarray] | None:
    """The per-view mask images ``masks`` names: plain names inside the scene folder, 2-D, labels <= n."""
    names = d.get("masks")
    if names is None:
        return None
    if not isinstance(names, list):
        raise _field(f, "masks", f"expected a list of file names or null, got {names!r:.60}")
    masks = []
    for k, name in enumerate(names):
        if not isinstance(name, str) or not name:
            raise _field(f, f"masks[{k}]", f"expected a file name, got {name!r:.60}")
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise _field(f, f"masks[{k}]", f"file name {name!r:.80} must stay inside the scene folder")
        try:
            m = read_image(f.parent / name)
        except UnreadableFileError as e:
            raise _field(f, f"masks[{k}]", f"{name}: {e.reason}") from None
        if m.ndim != 2 or not np.issubdtype(m.dtype, np.integer) or (m.size and (m.min() < 0 or m.max() > n)):
            raise _field(f, f"masks[{k}]", f"{name}: expected a one-channel label image with values 0..{n}")
        masks.append(m.astype(np.int32))
    return masks


def _beside_scene(folder: Path) -> tuple[str | None, int | None]:
    """(library, number of cameras) from the scene.json beside a prediction, None where unreadable
    (the scene loader reports a broken scene.json itself)."""
    from .scene import read_scene_json

    try:
        raw, _ = read_scene_json(folder / "scene.json")
    except (OSError, RecursionError, ValueError):
        return None, None
    if not isinstance(raw, dict):
        return None, None
    lib, cams = raw.get("library"), raw.get("cameras")
    return (lib if isinstance(lib, str) else None), (len(cams) if isinstance(cams, list) else None)


def _check_names(bricks: list[PredictedBrick], library: str | None, f: Path) -> None:
    """Shapes and textures must be the library's, their probabilities one per library entry (bundled
    libraries only: a library name in a user's file never makes us read another folder)."""
    from .library import bundled_libraries, load_library

    if not bricks or library not in bundled_libraries():
        return
    lib = load_library(library)
    for i, b in enumerate(bricks):
        for key, name, probs, names in (("shape", b.shape, b.shape_probs, lib.shapes),
                                        ("texture", b.texture, b.texture_probs, lib.textures)):
            if name not in names:
                raise _field(f, f"bricks[{i}].{key}", f"{name!r:.60} is not in library '{library}'")
            if len(probs) != len(names):
                raise _field(f, f"bricks[{i}].{key}_probs", f"expected {len(names)} values (one per {key} of "
                             f"'{library}'), got {len(probs)}")


def load_prediction(scene_dir: str | os.PathLike, scene=None) -> Prediction:
    """Read and check ``prediction.json`` (a scene folder or the file itself); PredictionFormatError.

    Every field is checked by type, size and range (docs/format.md): finite numbers, probabilities and
    confidences in [0, 1], one view count for every brick, edges between existing bricks without a
    cycle, ``order`` a valid assembly order of them, mask names inside the scene folder. The prediction
    must fit its scene (``scene`` when given, else the ``scene.json`` beside it): the same library and
    as many views.
    """
    folder = Path(scene_dir)
    f = folder / PREDICTION_FILE if folder.is_dir() else folder
    folder = f.parent
    d = _read_json(f)
    if not isinstance(d, dict) or d.get("format") != PREDICTION_FORMAT:
        raise PredictionFormatError(f"{f}: format: expected '{PREDICTION_FORMAT}'")
    raw_bricks = d.get("bricks", [])
    if not isinstance(raw_bricks, list):
        raise _field(f, "bricks", f"expected a list, got {raw_bricks!r:.60}")
    bricks: list[PredictedBrick] = []
    for i, b in enumerate(raw_bricks):
        bricks.append(_load_brick(b, i, f, bricks[0].keypoints.shape[0] if bricks else None))
    n = len(bricks)
    library = _text(d.get("library", ""), f, "library")
    lib_s, views_s = (scene.library, scene.num_views) if scene is not None else _beside_scene(folder)
    if lib_s is not None and library and library != lib_s:
        raise _field(f, "library", f"'{library}', but the scene beside it uses '{lib_s}'")
    if views_s is not None and n and bricks[0].keypoints.shape[0] != views_s:
        raise _field(f, "bricks[0].pixel_coords", f"{bricks[0].keypoints.shape[0]} views, the scene has {views_s}")
    _check_names(bricks, library or lib_s, f)
    ep = _array(d.get("edge_probs", []), f, "edge_probs", (n, n) if n else (None,), 0.0, 1.0).reshape(n, n)
    edges, order = d.get("edges", []), d.get("order", list(range(n)))
    for key, val in (("edges", edges), ("order", order)):
        if not isinstance(val, list):
            raise _field(f, key, f"expected a list, got {val!r:.60}")
    pairs = []
    for k, e in enumerate(edges):
        if not isinstance(e, list) or len(e) != 2:
            raise _field(f, f"edges[{k}]", f"expected a pair [i, j] of brick indices, got {e!r:.60}")
        i, j = (_integer(x, f, f"edges[{k}]", 0, max(n - 1, 0)) for x in e)
        if n == 0 or i == j:
            raise _field(f, f"edges[{k}]", f"expected two different brick indices below {n}, got {e!r:.60}")
        pairs.append((i, j))
    order = [_integer(x, f, f"order[{k}]", 0, max(n - 1, 0)) for k, x in enumerate(order)]
    cycle = find_cycle(n, pairs)
    if cycle:
        raise _field(f, "edges", "cycle " + " -> ".join(str(v) for v in cycle + cycle[:1]))
    why = check_order(n, pairs, order)
    if why:
        raise _field(f, "order", why)
    for key in ("checkpoint", "timing"):
        if not isinstance(d.get(key, {}), dict):
            raise _field(f, key, f"expected an object, got {d[key]!r:.60}")
        bad = first_nonfinite(d.get(key, {}), key)
        if bad:
            raise _field(f, bad, "not a finite number")
    refinement = d.get("refinement")
    if refinement is not None and not isinstance(refinement, dict):
        raise _field(f, "refinement", f"expected an object or null, got {refinement!r:.60}")
    bad = first_nonfinite(refinement or {}, "refinement")
    if bad:
        raise _field(f, bad, "not a finite number")
    return Prediction(
        scene=_text(d.get("scene", folder.name), f, "scene"), library=library, bricks=bricks,
        edge_probs=ep, edges=pairs, order=order, count=_number(d.get("count", n), f, "count", 0.0, 1e6),
        threshold=_number(d.get("threshold", DEFAULT_THRESHOLD), f, "threshold", 0.0, 1.0),
        masks=_load_masks(d, f, n), checkpoint=d.get("checkpoint", {}), timing=d.get("timing", {}), path=folder,
        truncated_to_queries=d.get("truncated_to_queries") is True, refinement=refinement,
    )
