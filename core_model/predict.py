"""Inference: network outputs (:class:`RawOutputs`) -> bricks with 3D poses and an assembly order (:class:`Prediction`).

    from core_model.predict import predict_scene, repose, predict_path
    pred = predict_scene(raw, scene, library, threshold=0.66)   # select, triangulate, order
    pred2 = repose(pred, scene, library, threshold=0.8)        # same, from the stored per-view outputs
    predict_path("scenes/", loaded_model)                       # runs the model, writes prediction.json

Steps (paper sections 3.4-3.5, choices in docs/metrics.md):

1. keep the top round(count) queries by ``exist``; shape and texture by argmax;
2. each view's world yaw from (sin m phi, cos m phi) and the camera heading (geometry.view_yaws);
3. per brick, the views whose confidence exceeds ``threshold``; the rays through their keypoints;
   the point minimising the sum of distances to the rays (geometry.triangulate, confidence weights);
   the yaw as the circular mean of m * yaw over those views;
4. fallbacks (``PredictedBrick.fallback``): fewer than 2 confident views -> the two most confident
   views (``"two_most_confident"``); a single camera or near-parallel rays -> the most confident ray
   meets the plane z = h/2 (``"ground_plane"``) or the top of the predicted supporting brick
   (``"support_plane"``);
5. LEGO libraries: x, y snapped to the stud grid (grid cells [i, i+1), stud centres at half-integer
   coordinates, as ``sample_scenes/lego.py``), z to plate layers, yaw to 90-degree steps by a confidence-weighted vote over the views;
6. the edge probabilities of the kept queries -> graph.assembly_order.

``repose`` runs steps 3-6 only, from what a :class:`Prediction` stores, so the inspector's threshold
slider and ``evaluate`` share one code path.

View subsets (``--num-views K`` / ``--views 0,2``): :func:`resolve_views` checks the choice against a scene,
:func:`scene_views` is the scene seen by those cameras only (its bricks' keypoints and visibility too), and
a prediction made on it triangulates from those views and is scored on their masks and keypoints.
:func:`expand_prediction` writes it back over every camera of the scene for ``prediction.json``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Callable, Iterable, Sequence

import numpy as np

from . import geometry, studs
from .errors import InputError
from .graph import assembly_order
from .library import BrickLibrary
from .dataset import scene_dirs
from .prediction import DEFAULT_THRESHOLD, PREDICTION_NETWORK_FILE, PredictedBrick, Prediction, RawOutputs, save_prediction
from .scene import Scene, load_scene

MASK_THRESHOLD = 0.5
#: Triangulation weights are the view confidences, clipped to at least this.
MIN_RAY_WEIGHT = 0.05


class PredictError(InputError):
    """Inputs to inference do not fit together; the message is one line naming what is wrong."""


# ----------------------------------------------------------------------------- view subsets


def parse_views(text: str, where: str = "views") -> list[int]:
    """``"0,2"`` -> ``[0, 2]`` (comma-separated view indices); :class:`PredictError` naming ``where`` otherwise."""
    parts = [t.strip() for t in str(text).split(",")]
    if not all(t.lstrip("-").isdigit() for t in parts):
        raise PredictError(f"{where}: expected comma-separated view indices such as 0,2, got {text!r:.60}")
    return [int(t) for t in parts]


def check_view_choice(num_views: int | None = None, views: Sequence[int] | None = None, where: str = "scene") -> None:
    """The checks of :func:`resolve_views` that need no scene: not both, K >= 1, a non-empty list of
    distinct indices >= 0. :class:`PredictError` (one line starting with ``where``)."""
    if num_views is not None and views is not None:
        raise PredictError(f"{where}: num_views and views: give one of them, not both")
    if num_views is not None and int(num_views) < 1:
        raise PredictError(f"{where}: num_views: expected at least 1 view, got {num_views}")
    if views is None:
        return
    chosen = [int(v) for v in views]
    if not chosen:
        raise PredictError(f"{where}: views: expected at least one view index")
    for i, v in enumerate(chosen):
        if v < 0:
            raise PredictError(f"{where}: views: view indices start at 0, got {v}")
        if v in chosen[:i]:
            raise PredictError(f"{where}: views: view {v} is named twice in {chosen}")


def resolve_views(available: int, num_views: int | None = None, views: Sequence[int] | None = None,
                  where: str = "scene") -> list[int]:
    """The view indices to use of a scene with ``available`` cameras: ``views`` as given (in that order),
    the first ``num_views``, or all of them. :class:`PredictError` (one line, starting with ``where``) for
    both at once, K < 1, K > ``available``, an empty list, a repeated or an out-of-range index."""
    check_view_choice(num_views, views, where)
    chosen = [int(v) for v in views] if views is not None else list(range(available if num_views is None else int(num_views)))
    if views is None and len(chosen) > available:
        raise PredictError(f"{where}: num_views: {num_views} views asked, the scene has {available}")
    for v in chosen:
        if v >= available:
            raise PredictError(f"{where}: views: view {v} does not exist (the scene has {available} views, 0..{available - 1})")
    return chosen


def scene_views(scene: Scene, views: Sequence[int]) -> Scene:
    """The scene as seen by the cameras ``views`` only (view k of the result = camera ``views[k]``).

    Cameras keep their image/mask/depth file names, so the images and masks read are those of the chosen
    views; each true brick keeps only those views' keypoints, visible pixels and visible fractions.
    The scene itself is returned when ``views`` is every view in order.
    """
    views = [int(v) for v in views]
    if views == list(range(scene.num_views)):
        return scene
    bricks = [dataclasses.replace(b, keypoints=np.asarray(b.keypoints)[views],
                                  visible_pixels=np.asarray(b.visible_pixels)[views],
                                  visible_fraction=np.asarray(b.visible_fraction)[views]) for b in scene.bricks]
    return dataclasses.replace(scene, cameras=[scene.cameras[k] for k in views], bricks=bricks)


def expand_prediction(pred: Prediction, scene: Scene, views: Sequence[int]) -> Prediction:
    """A prediction made on ``scene_views(scene, views)`` laid out over every camera of ``scene``.

    The views the network did not see get confidence 0 (so ``repose`` never uses them above any threshold),
    the projection of the predicted centre as keypoint, the fused yaw as their view yaw and an empty
    predicted mask; ``views_used`` names the scene's camera indices; ``checkpoint["input_views"]`` records
    ``views``. Returns ``pred`` itself when ``views`` is every view in order.
    """
    views = [int(v) for v in views]
    k_all = scene.num_views
    if views == list(range(k_all)):
        return pred
    bricks = []
    for b in pred.bricks:
        kps = np.array([cam.project(np.asarray(b.position, np.float64)[None])[0, :2] for cam in scene.cameras])
        conf, vyaw = np.zeros(k_all), np.full(k_all, float(b.yaw))
        kps[views], conf[views], vyaw[views] = b.keypoints, b.confidence, b.view_yaw
        miou = None if b.mask_iou_pred is None else np.zeros(k_all)
        if miou is not None:
            miou[views] = b.mask_iou_pred
        bricks.append(dataclasses.replace(b, keypoints=kps, confidence=conf, view_yaw=vyaw, mask_iou_pred=miou,
                                          views_used=[views[v] for v in b.views_used]))
    masks = None
    if pred.masks is not None:
        masks = [np.zeros((cam.height, cam.width), np.int32) for cam in scene.cameras]
        for v, m in zip(views, pred.masks):
            masks[v] = m
    return dataclasses.replace(pred, bricks=bricks, masks=masks,
                               checkpoint={**pred.checkpoint, "input_views": views})


def restrict_prediction(pred: Prediction, views: Sequence[int]) -> Prediction:
    """The inverse of :func:`expand_prediction`: ``pred`` (over every camera) kept to the cameras ``views``.

    Per-view arrays and masks are indexed by ``views``; ``views_used`` keeps the used views among them
    (renumbered). Poses are not recomputed: :func:`repose` them when ``views`` drops a view they used.
    """
    views = [int(v) for v in views]
    where = {v: k for k, v in enumerate(views)}
    bricks = [dataclasses.replace(
        b, keypoints=np.asarray(b.keypoints)[views], confidence=np.asarray(b.confidence)[views],
        view_yaw=np.asarray(b.view_yaw)[views],
        mask_iou_pred=None if b.mask_iou_pred is None else np.asarray(b.mask_iou_pred)[views],
        views_used=[where[v] for v in b.views_used if v in where]) for b in pred.bricks]
    masks = None if pred.masks is None else [pred.masks[v] for v in views]
    return dataclasses.replace(pred, bricks=bricks, masks=masks)


# ----------------------------------------------------------------------------- checks


def check_raw(raw: RawOutputs, scene: Scene, library: BrickLibrary) -> None:
    """Raise :class:`PredictError` when the arrays of ``raw`` do not fit the scene and the library.

    ``scene`` is the scene the network saw: for a view subset, ``scene_views(scene, views)``.
    """
    n = int(np.asarray(raw.exist).reshape(-1).shape[0])
    k = scene.num_views
    s, t = len(library.shapes), len(library.textures)
    expect = {
        "shape_probs": (n, s), "texture_probs": (n, t), "keypoints": (n, k, 2), "keypoint_score": (n, k),
        "rotation": (n, k, 2), "confidence": (n, k), "edge_probs": (n, n),
    }
    for name, shape in expect.items():
        got = tuple(np.shape(getattr(raw, name)))
        if got != shape:
            raise PredictError(
                f"RawOutputs.{name}: expected shape {list(shape)} (N={n} queries, K={k} views, "
                f"{s} shapes, {t} textures of library '{library.name}'), got {list(got)}"
            )
    m = np.shape(raw.masks) if raw.masks is not None else (n, k, 0, 0)  # None: a network without masks (DETR3D)
    if len(m) != 4 or m[:2] != (n, k):
        raise PredictError(f"RawOutputs.masks: expected shape [{n}, {k}, H, W], got {list(m)}")
    if not np.isfinite(float(raw.count)):
        raise PredictError("RawOutputs.count: not a finite number")


# ----------------------------------------------------------------------------- predict


def label_masks(masks: np.ndarray, threshold: float = MASK_THRESHOLD) -> list[np.ndarray]:
    """Per-view label maps from per-brick mask probabilities.

    Args:
        masks: (B, K, H, W) probabilities of the kept bricks.
    Returns:
        K arrays (H, W) int32: index + 1 of the most probable brick where its probability exceeds
        ``threshold``, 0 elsewhere (the same convention as the scene's ``mask_{k}.png``).
    """
    m = np.asarray(masks, dtype=np.float32)
    b, k, h, w = m.shape
    if b == 0:
        return [np.zeros((h, w), dtype=np.int32) for _ in range(k)]
    best = m.argmax(axis=0)  # (K, H, W)
    peak = m.max(axis=0)
    lab = np.where(peak > threshold, best + 1, 0).astype(np.int32)
    return [lab[v] for v in range(k)]


def predict_scene(
    raw: RawOutputs, scene: Scene, library: BrickLibrary, threshold: float = DEFAULT_THRESHOLD,
    views: Sequence[int] | None = None,
) -> Prediction:
    """Turn one scene's network outputs into a :class:`Prediction` (bricks, poses, edges, order, masks).

    Args:
        raw: the network outputs of the scene (N queries, K views: those of ``views``).
        scene: the scene (its cameras are used; its bricks, if any, are not).
        library: the brick library the network was trained on.
        threshold: a view is used for a brick when its confidence (predicted mask IoU) exceeds this.
        views: the scene's views ``raw`` was computed from (``LoadedModel.run(scene, views=...)``). Default:
            the first K, K = the views of ``raw`` (all of the scene's, or ``LoadedModel.run(scene, num_views=K)``).
            The prediction then holds those K views (view k = camera ``views[k]``): score it against
            ``scene_views(scene, views)``; :func:`expand_prediction` lays it out over every camera.
    """
    t0 = time.perf_counter()
    if views is None:
        k_raw = np.shape(raw.confidence)[1] if np.ndim(raw.confidence) == 2 else scene.num_views
        views = list(range(k_raw)) if 1 <= k_raw < scene.num_views else None
    if views is not None:
        scene = scene_views(scene, resolve_views(scene.num_views, views=views, where=f"scene {scene.name}"))
    check_raw(raw, scene, library)
    exist = np.asarray(raw.exist, dtype=np.float64).reshape(-1)
    n_sel = int(np.clip(round(float(raw.count)), 0, len(exist)))
    truncated = round(float(raw.count)) > len(exist) or len(scene.bricks) > len(exist)
    sel = np.argsort(-exist, kind="stable")[:n_sel]
    shape_names, texture_names = list(library.shapes), list(library.textures)
    cam_yaws = np.array([geometry.camera_yaw(c.world_from_camera) for c in scene.cameras])
    bricks = []
    for q in sel:
        sp, tp = np.asarray(raw.shape_probs[q], np.float64), np.asarray(raw.texture_probs[q], np.float64)
        shape = shape_names[int(np.argmax(sp))]
        conf = np.asarray(raw.confidence[q], np.float64)
        bricks.append(
            PredictedBrick(
                shape=shape, texture=texture_names[int(np.argmax(tp))], shape_probs=sp, texture_probs=tp,
                keypoints=np.asarray(raw.keypoints[q], np.float64),
                confidence=conf,
                view_yaw=geometry.view_yaws(raw.rotation[q], cam_yaws, library.shapes[shape].symmetry),
                position=np.zeros(3), yaw=0.0, quaternion=np.array([1.0, 0, 0, 0]), views_used=[],
                residual=0.0, query=int(q), exist=float(exist[q]), mask_iou_pred=conf.copy(),
            )
        )
    pred = Prediction(
        scene=scene.name, library=library.name, bricks=bricks,
        edge_probs=np.asarray(raw.edge_probs, np.float64)[np.ix_(sel, sel)], edges=[], order=[],
        count=float(raw.count), threshold=float(threshold), masks=None if raw.masks is None else label_masks(np.asarray(raw.masks)[sel]),
        truncated_to_queries=bool(truncated),
    )
    out = repose(pred, scene, library, threshold)
    out.timing = {**out.timing, "inference_s": time.perf_counter() - t0}
    return out


# ----------------------------------------------------------------------------- poses


def _snap_lego(position: np.ndarray, view_yaw: np.ndarray, weights: np.ndarray, shape) -> tuple[np.ndarray, float]:
    """LEGO: yaw by a weighted vote over 90-degree steps, then the centre onto the stud grid (:mod:`.studs`)."""
    m = shape.symmetry if shape.symmetry in (1, 2, 4) else 1
    n_bins = 4 // m
    votes = np.zeros(n_bins)
    for y, w in zip(view_yaw, weights):
        votes[studs.quarter_turns(y) % n_bins] += w
    k = int(np.argmax(votes))  # ties -> the smallest step
    yaw = float(geometry.wrap_angle(m * k * math.pi / 2) / m)
    return studs.snap_position(shape, position, yaw), yaw


def repose(
    pred: Prediction, scene: Scene, library: BrickLibrary, threshold: float = DEFAULT_THRESHOLD,
) -> Prediction:
    """Recompute poses and order of ``pred`` at a new confidence ``threshold``, without the network.

    Uses only what a prediction stores per brick (keypoints, confidences, per-view yaws) plus the
    scene's cameras and ``pred.edge_probs``. Returns a new :class:`Prediction` (``pred`` is unchanged).
    """
    t0 = time.perf_counter()
    cams = scene.cameras
    for i, b in enumerate(pred.bricks):
        if len(b.confidence) != len(cams) or np.shape(b.keypoints) != (len(cams), 2):
            raise PredictError(
                f"prediction {pred.scene}: bricks[{i}]: {len(b.confidence)} views, scene has {len(cams)} cameras"
            )
        if b.shape not in library.shapes:
            raise PredictError(f"prediction {pred.scene}: bricks[{i}].shape: unknown shape {b.shape!r} "
                               f"in library '{library.name}'")
    edges, order = assembly_order(pred.edge_probs)
    parents: dict[int, list[int]] = {}
    for i, j in edges:
        parents.setdefault(j, []).append(i)
    bricks = [dataclasses.replace(b) for b in pred.bricks]
    plane_bricks = _triangulate_all(bricks, cams, library, threshold)
    # Plane fallbacks last, in build order, so a supporting brick's top is known before it is used.
    rank = {v: r for r, v in enumerate(order)}
    for idx in sorted(plane_bricks, key=lambda v: rank[v]):
        b = bricks[idx]
        shape = library.shapes[b.shape]
        tops = [bricks[p].position[2] + library.shapes[bricks[p].shape].height / 2 for p in parents.get(idx, [])]
        z = (max(tops) if tops else 0.0) + shape.height / 2
        b.fallback = "support_plane" if tops else "ground_plane"
        k = int(np.argmax(b.confidence))
        o, d = geometry.pixel_rays(cams[k].K, cams[k].world_from_camera, b.keypoints[k])
        hit = geometry.ray_plane_intersection(o[0], d[0], z)
        if hit is None:  # ray parallel to or away from the plane: closest approach to the scene centre
            hit, _ = geometry.triangulate(o, d)
        b.position, b.views_used, b.residual = hit, [k], float(geometry.point_ray_distance(hit, o, d)[0])
        b.yaw = geometry.fuse_yaws(b.view_yaw[[k]], shape.symmetry)
    for b in bricks:
        shape = library.shapes[b.shape]
        if library.kind == "lego":
            w = np.zeros(len(cams))
            w[b.views_used] = np.maximum(b.confidence[b.views_used], MIN_RAY_WEIGHT)
            b.position, b.yaw = _snap_lego(b.position, b.view_yaw, w, shape)
        b.quaternion = geometry.quat_from_yaw(b.yaw)
    timing = dict(pred.timing)
    timing["repose_s"] = time.perf_counter() - t0
    return dataclasses.replace(pred, bricks=bricks, edges=edges, order=order, threshold=float(threshold),
                               timing=timing)


def _triangulate_all(bricks: list[PredictedBrick], cams, library: BrickLibrary, threshold: float) -> list[int]:
    """Set position/yaw/views_used/residual/fallback of every brick whose rays fix a point (one batched solve).

    Returns the indices of the bricks that need a plane fallback (one camera, or near-parallel rays).
    """
    n, k = len(bricks), len(cams)
    if n == 0:
        return []
    if k < 2:
        return list(range(n))
    kps = np.stack([b.keypoints for b in bricks])  # (B, K, 2)
    conf = np.stack([np.asarray(b.confidence, dtype=np.float64) for b in bricks])  # (B, K)
    origins, dirs = np.zeros((n, k, 3)), np.zeros((n, k, 3))
    for v, cam in enumerate(cams):
        origins[:, v], dirs[:, v] = geometry.pixel_rays(cam.K, cam.world_from_camera, kps[:, v])
    used = conf > threshold
    few = used.sum(axis=1) < 2
    if np.any(few):
        top2 = np.argsort(-conf[few], axis=1, kind="stable")[:, :2]
        used[few] = False
        used[np.flatnonzero(few)[:, None], top2] = True
    w = np.where(used, np.maximum(conf, MIN_RAY_WEIGHT), 0.0)
    ok = geometry.ray_conditioning(dirs, w) >= geometry.PARALLEL_RAYS_CONDITION
    pts, res = (geometry.triangulate_batch(origins[ok], dirs[ok], w[ok]) if np.any(ok)
                else (np.zeros((0, 3)), np.zeros(0)))
    for row, i in enumerate(np.flatnonzero(ok)):
        b = bricks[i]
        views = np.flatnonzero(used[i])
        b.position, b.residual = pts[row], float(res[row])
        b.views_used = [int(v) for v in views]
        b.fallback = "two_most_confident" if few[i] else ""
        b.yaw = geometry.fuse_yaws(b.view_yaw[views], library.shapes[b.shape].symmetry, w[i, views])
    return [int(i) for i in np.flatnonzero(~ok)]


def brick_rays(pred_brick: PredictedBrick, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """((U, 3) origins, (U, 3) directions) of the rays a brick's position was computed from (views_used order)."""
    cams = scene.cameras
    rays = [geometry.pixel_rays(cams[k].K, cams[k].world_from_camera, pred_brick.keypoints[k])
            for k in pred_brick.views_used]
    if not rays:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate([r[0] for r in rays]), np.concatenate([r[1] for r in rays])


# ----------------------------------------------------------------------------- files


def predict_path(
    path: str | os.PathLike,
    model,
    threshold: float = DEFAULT_THRESHOLD,
    *,
    split: str | None = None,
    progress: Callable[[Iterable], Iterable] | None = None,
    warn: Callable[[str], None] | None = None,
    num_views: int | None = None,
    views: Sequence[int] | None = None,
    refine=None,
) -> list[Prediction]:
    """Run ``model`` on a scene folder or every scene of a dataset; write ``prediction.json`` beside each.

    Args:
        model: a loaded model (``core_model.checkpoint.load_model``): ``.run(scene) -> RawOutputs``,
            ``.library`` (BrickLibrary) and ``.meta`` (dict, stored as ``prediction.checkpoint``).
        progress: optional wrapper for the scene iterator (e.g. ``tqdm``).
        warn: called once at the end with one line (:func:`truncation_warning`) when some scenes may hold
            more bricks than the network has queries.
        num_views, views: feed the network only the first ``num_views`` views, or the views ``views``
            (:func:`resolve_views`); poses are triangulated from those alone. The file lists every camera
            (:func:`expand_prediction`: the others get confidence 0 and ``checkpoint.input_views`` names
            the views used).
        refine: ``RefineParams``: refined by synthesis as prediction.json, the network's beside (docs/format.md).
    Returns the predictions (their ``.path`` is the scene folder).
    """
    dirs = scene_dirs(path, split)
    library = model.library
    out = []
    queries = 0
    for d in progress(dirs) if progress else dirs:
        scene = load_scene(d)
        if scene.library != library.name:
            raise PredictError(f"{d / 'scene.json'}: library: scene uses '{scene.library}', "
                               f"the checkpoint was trained on '{library.name}'")
        chosen = resolve_views(scene.num_views, num_views, views, where=str(d / "scene.json"))
        seen = scene_views(scene, chosen)
        t0 = time.perf_counter()
        raw = model.run(seen)
        t_forward = time.perf_counter() - t0
        queries = int(np.asarray(raw.exist).reshape(-1).shape[0])
        pred = predict_scene(raw, seen, library, threshold)
        pred.timing = {"forward_s": t_forward, **pred.timing}
        pred.checkpoint = dict(getattr(model, "meta", {}) or {})
        net = expand_prediction(pred, scene, chosen)
        if refine is not None:  # lazily: the simulator imports PyBullet
            from .sim.synthesis.refiner import refined

            save_prediction(net, d, PREDICTION_NETWORK_FILE)
            net = expand_prediction(refined(pred, seen, raw, library, refine), scene, chosen)
        save_prediction(net, d)
        out.append(net)
    line = truncation_warning(out, queries)
    if line and warn is not None:
        warn(line)
    return out


def truncation_warning(preds: list[Prediction], queries: int) -> str:
    """One line naming the scenes that may hold more bricks than the network's ``queries`` ("" when none).

    A scene is named when its predicted count rounds above ``queries`` or its ``scene.json`` lists more
    bricks than that (``Prediction.truncated_to_queries``): the network can find at most ``queries`` bricks.
    """
    cut = [p for p in preds if p.truncated_to_queries]
    if not cut:
        return ""
    shown = ", ".join(f"{p.scene} (count {p.count:.1f}, kept {p.num_bricks})" for p in cut[:3])
    more = f" and {len(cut) - 3} more" if len(cut) > 3 else ""
    return (f"warning: {len(cut)} of {len(preds)} scene(s) may hold more bricks than the model's {queries} "
            f"queries, so at most {queries} were found: {shown}{more} (prediction.json: truncated_to_queries)")
