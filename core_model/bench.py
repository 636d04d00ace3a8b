"""Timing of prediction (``neural-assembler bench predict``): T1 forward pass, T2 triangulation + order.

The paper (appendix, RTX 3090) reports T1 = 0.24 s and T2 = 1.79 s per scene. Targets on a CPU here:
T1 < 150 ms (small config), T2 < 5 ms. T2 is timed on synthetic scenes whose network outputs are
made from the ground truth plus keypoint noise (:func:`raw_from_truth`), so it needs no checkpoint;
the paper's gradient-descent solver runs on the same rays in the same run, and the report gives the
speed ratio and both solvers' position errors.

    from core_model.bench import Config, run
    figures = measure(Config(scenes=20))   # dict: medians (ms) and position errors
    run(Config(scenes=20))                 # the same, printed (the bench CLI)

:func:`synthetic_scene` and :func:`raw_from_truth` are also what the tests use to build known cases.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import geometry
from .graph import assembly_order
from .library import LEGO_PLATE_HEIGHT, BrickLibrary, load_library
from .prediction import RawOutputs
from .scene import Brick, Camera, Scene

# ----------------------------------------------------------------------------- synthetic scenes


def synthetic_cameras(n_views: int = 4, *, width: int = 224, height: int = 224, distance: float = 12.0,
                      elevation_deg: float = 35.0, fov_deg: float = 40.0, seed: int = 0) -> list[Camera]:
    """``n_views`` cameras around the origin (azimuths 45 + 360 k / n degrees, jittered), looking at (0, 0, 1)."""
    rng = np.random.default_rng(seed)
    K = geometry.intrinsics(width, height, fov_deg)
    cams = []
    for k in range(n_views):
        az = math.radians(45 + 360 * k / n_views + rng.uniform(-10, 10))
        el = math.radians(elevation_deg + rng.uniform(-5, 5))
        eye = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        cams.append(Camera(K=K.copy(), world_from_camera=geometry.look_at(eye, (0.0, 0.0, 1.0)), width=width,
                           height=height, image=f"view_{k}.png", mask=None, name=f"view_{k}"))
    return cams


def synthetic_scene(library: BrickLibrary | str = "clevr", n_bricks: int = 8, n_views: int = 4, *,
                    seed: int = 0, width: int = 224, height: int = 224, stack_prob: float = 0.5) -> Scene:
    """A scene in memory (no files): bricks on the ground or stacked on an earlier brick, true edges and order.

    CLEVR: ground bricks at least 1.8 apart inside [-3, 3]^2, any yaw. LEGO: on the stud grid (stud
    centres at half-integer x, y, as sample_scenes/lego.py), plate layers, yaws in 90-degree steps.
    Every brick is marked fully visible.
    Not a physically checked generator (that is ``sample_scenes``): it gives known answers for tests
    and benchmarks.
    """
    lib = load_library(library) if isinstance(library, str) else library
    rng = np.random.default_rng(seed)
    cams = synthetic_cameras(n_views, width=width, height=height, seed=seed)
    flat = [s for s in lib.shapes.values() if s.kind != "prism"]
    bricks: list[Brick] = []
    edges: list[tuple[int, int]] = []
    lego = lib.kind == "lego"
    for i in range(n_bricks):
        shape = list(lib.shapes.values())[rng.integers(len(lib.shapes))]
        texture = list(lib.textures)[rng.integers(len(lib.textures))]
        yaw = float(rng.integers(4) * math.pi / 2) if lego else float(rng.uniform(-math.pi, math.pi))
        parents = [p for p, b in enumerate(bricks) if lib.shapes[b.shape] in flat]
        if parents and rng.random() < stack_prob:
            p = int(rng.choice(parents))
            pb = bricks[p]
            xy = pb.position[:2] + rng.uniform(-0.3, 0.3, 2)
            z = pb.position[2] + lib.shapes[pb.shape].height / 2 + shape.height / 2
            edges.append((p, i))
        else:
            for _ in range(200):
                xy = rng.uniform(-3, 3, 2)
                ground = [b.position[:2] for b in bricks if abs(b.position[2] - lib.shapes[b.shape].height / 2) < 1e-6]
                if all(np.linalg.norm(xy - g) > 1.8 for g in ground):
                    break
            z = shape.height / 2
        if lego:
            nx, ny = shape.size[:2]
            if round(yaw / (math.pi / 2)) % 2 == 1:
                nx, ny = ny, nx
            off = [0.5 if int(e) % 2 else 0.0 for e in (nx, ny)]  # stud centres at half-integers
            xy = np.array([round(xy[0] - off[0]) + off[0], round(xy[1] - off[1]) + off[1]])
            z = round((z - shape.height / 2) / LEGO_PLATE_HEIGHT) * LEGO_PLATE_HEIGHT + shape.height / 2
        pos = np.array([xy[0], xy[1], z], dtype=np.float64)
        kps = np.array([c.project(pos)[0, :2] for c in cams])
        bricks.append(Brick(shape=shape.name, texture=texture, position=pos, quaternion=geometry.quat_from_yaw(yaw),
                            yaw=yaw, keypoints=kps, visible_pixels=np.full(n_views, 100, dtype=np.int64),
                            visible_fraction=np.ones(n_views)))
    return Scene(library=lib.name, cameras=cams, bricks=bricks, edges=edges, order=list(range(n_bricks)),
                 name=f"synthetic_{seed:04d}")


def box_masks(scene: Scene, half: int = 3) -> list[np.ndarray]:
    """Per-view label masks (H, W) int32: a (2 half + 1)^2 square of brick index + 1 around each keypoint.

    Later bricks overwrite earlier ones. A stand-in for rendered masks in tests.
    """
    out = []
    for k, cam in enumerate(scene.cameras):
        m = np.zeros((cam.height, cam.width), dtype=np.int32)
        for i, b in enumerate(scene.bricks):
            u, v = np.round(b.keypoints[k]).astype(int)
            m[max(v - half, 0):max(v + half + 1, 0), max(u - half, 0):max(u + half + 1, 0)] = i + 1
        out.append(m)
    return out


def raw_from_truth(
    scene: Scene, library: BrickLibrary, *, extra_queries: int = 4, noise_px: float = 0.0,
    confidence: np.ndarray | None = None, masks: list[np.ndarray] | None = None, seed: int = 0,
    return_slots: bool = False,
) -> RawOutputs | tuple[RawOutputs, np.ndarray]:
    """Network outputs that a perfect network (plus keypoint noise) would give for ``scene``.

    The true bricks sit at random query slots among ``extra_queries`` empty ones (exist 0.05).
    ``confidence``: (n_bricks, K) per-view confidences (default 0.9 everywhere). ``masks``: per-view label
    maps (default: the scene's mask files, else :func:`box_masks`). Edge probabilities are 0.95 on the
    true edges and 0.05 elsewhere. With ``return_slots``, also returns (n_bricks,) the query of each true brick.
    """
    rng = np.random.default_rng(seed)
    n, k = len(scene.bricks), scene.num_views
    N = n + extra_queries
    slots = rng.permutation(N)[:n]  # slots[i] = query of true brick i
    S, T = len(library.shapes), len(library.textures)
    if masks is None:
        masks = [scene.mask(v) for v in range(k)] if scene.path is not None else [None] * k
        if any(m is None for m in masks):
            masks = box_masks(scene)
    h, w = masks[0].shape
    conf = np.full((n, k), 0.9) if confidence is None else np.asarray(confidence, dtype=np.float64)
    cam_yaws = [geometry.camera_yaw(c.world_from_camera) for c in scene.cameras]
    exist = np.full(N, 0.05)
    shape_probs = np.full((N, S), 0.1 / max(S - 1, 1))
    texture_probs = np.full((N, T), 0.1 / max(T - 1, 1))
    keypoints = rng.uniform(0, min(w, h), (N, k, 2))
    rotation = np.tile([0.0, 1.0], (N, k, 1))
    confs = np.full((N, k), 0.05)
    mask_probs = np.zeros((N, k, h, w), dtype=np.float32)
    for i, b in enumerate(scene.bricks):
        q = slots[i]
        exist[q] = 0.95
        shape_probs[q] = 0.1 / max(S - 1, 1)
        shape_probs[q, library.shapes[b.shape].index] = 0.9
        texture_probs[q, library.textures[b.texture].index] = 0.9
        keypoints[q] = b.keypoints + rng.normal(0, noise_px, (k, 2)) if noise_px else b.keypoints
        sym = library.shapes[b.shape].symmetry
        rotation[q] = [geometry.yaw_sincos(b.yaw, cy, sym) for cy in cam_yaws]
        confs[q] = conf[i]
        for v in range(k):
            mask_probs[q, v] = (masks[v] == i + 1).astype(np.float32) * 0.9
    edge_probs = np.full((N, N), 0.05)
    for i, j in scene.edges:
        edge_probs[slots[i], slots[j]] = 0.95
    np.fill_diagonal(edge_probs, 0.0)
    raw = RawOutputs(exist=exist, count=float(n), shape_probs=shape_probs, texture_probs=texture_probs,
                     keypoints=keypoints, keypoint_score=np.ones((N, k)), masks=mask_probs, rotation=rotation,
                     confidence=confs, edge_probs=edge_probs)
    return (raw, slots) if return_slots else raw


# ----------------------------------------------------------------------------- benchmark


@dataclass
class Config:
    """``neural-assembler bench predict``: T1 (forward) and T2 (triangulation + order) medians per scene."""

    scenes: int = 20
    """Number of synthetic scenes timed (T2) and, with a model, forwarded (T1)."""
    bricks: int = 8
    """Bricks per synthetic scene (the paper's datasets average 7.5)."""
    views: int = 4
    """Views per scene."""
    library: str = "clevr"
    """Brick library of the synthetic scenes (clevr or lego)."""
    noise_px: float = 1.0
    """Keypoint noise (pixels, standard deviation) added to the true keypoints."""
    checkpoint: Path | None = None
    """Checkpoint for T1; default: the bundled one when core_model.checkpoint provides it, else T1 is skipped."""
    t1: bool = True
    """Time the forward pass (T1) when a model can be loaded."""
    seed: int = 0
    json: Path | None = None
    """Also write the figures to this JSON file."""


def _median_ms(xs: list[float]) -> float:
    return 1000.0 * statistics.median(xs) if xs else float("nan")


def time_t2(cfg: Config) -> dict:
    """T2 per scene: ``repose`` (rays, Weiszfeld triangulation, yaw, order); and both solvers on the same rays."""
    from .predict import brick_rays, predict_scene, repose

    lib = load_library(cfg.library)
    t_repose, t_ours, t_grad = [], [], []
    err_ours, err_grad, obj_ours, obj_grad = [], [], [], []
    for s in range(cfg.scenes):
        scene = synthetic_scene(lib, cfg.bricks, cfg.views, seed=cfg.seed + s, width=224, height=224)
        raw, slots = raw_from_truth(scene, lib, noise_px=cfg.noise_px, seed=cfg.seed + s, return_slots=True,
                                    masks=[np.zeros((8, 8), np.int32)] * cfg.views)
        pred = predict_scene(raw, scene, lib)
        t0 = time.perf_counter()
        repose(pred, scene, lib)
        t_repose.append(time.perf_counter() - t0)
        rays = [brick_rays(b, scene) + (np.maximum(b.confidence[b.views_used], 0.05),) for b in pred.bricks]
        true_of_query = {int(q): i for i, q in enumerate(slots)}
        true_pos = [scene.bricks[true_of_query[b.query]].position for b in pred.bricks]
        L = max(len(r[0]) for r in rays)
        O, D, W = np.zeros((len(rays), L, 3)), np.tile([0.0, 0.0, 1.0], (len(rays), L, 1)), np.zeros((len(rays), L))
        for i, (o, d, w) in enumerate(rays):
            O[i, :len(o)], D[i, :len(o)], W[i, :len(o)] = o, d, w
        t0 = time.perf_counter()  # ours, as repose runs it: one batched solve for all bricks
        pts, _ = geometry.triangulate_batch(O, D, W)
        assembly_order(pred.edge_probs)
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()  # the paper's solver, brick by brick
        pts_g = [geometry.triangulate(o, d, w, method="gradient")[0] for o, d, w in rays]
        assembly_order(pred.edge_probs)
        t_grad.append(time.perf_counter() - t0)
        for p, q, t, (o, d, w) in zip(pts, pts_g, true_pos, rays):
            err_ours.append(float(np.linalg.norm(p - t)))
            err_grad.append(float(np.linalg.norm(q - t)))
            obj_ours.append(geometry.ray_distance_objective(p, o, d, w))
            obj_grad.append(geometry.ray_distance_objective(q, o, d, w))
    return {
        "t2_ms": _median_ms(t_repose),
        "t2_solver_ms": _median_ms(t_ours),
        "t2_gradient_ms": _median_ms(t_grad),
        "gradient_over_ours": statistics.median(t_grad) / statistics.median(t_ours),
        "pos_error_ours": float(np.mean(err_ours)),
        "pos_error_gradient": float(np.mean(err_grad)),
        "objective_ours": float(np.mean(obj_ours)),
        "objective_gradient": float(np.mean(obj_grad)),
        "scenes": cfg.scenes, "bricks": cfg.bricks, "views": cfg.views, "library": cfg.library,
    }


def _t1_model(cfg: Config):
    """(loaded model, description) for T1: --checkpoint, else the bundled one, else an untrained small model."""
    from .checkpoint import CheckpointError, LoadedModel, load_model

    if cfg.checkpoint is not None:
        return load_model(cfg.checkpoint), f"checkpoint {cfg.checkpoint}"
    try:
        return load_model(None), "bundled checkpoint"
    except CheckpointError:
        from .config import preset
        from .network import NeuralAssembler

        conf = preset("small")
        model = NeuralAssembler(conf).eval()
        return (LoadedModel(model=model, config=conf, meta={"config": "small"}, library=load_library(cfg.library)),
                "untrained 'small' config (no checkpoint; random weights time the same)")


def time_t1(cfg: Config) -> dict:
    """T1: median forward pass per scene (``LoadedModel.run``: image loading, resize, network, to RawOutputs)."""
    import tempfile

    import torch

    from .scene import load_scene, save_scene

    try:
        model, what = _t1_model(cfg)
    except Exception as e:  # noqa: BLE001 - reported; the bench goes on with T2
        return {"t1_ms": None, "t1_note": f"no model: {e}"}
    lib = model.library
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in range(cfg.scenes + 1):
            scene = synthetic_scene(lib, cfg.bricks, cfg.views, seed=cfg.seed + s)
            rng = np.random.default_rng(s)
            imgs = [rng.integers(0, 255, (c.height, c.width, 3), dtype=np.uint8) for c in scene.cameras]
            scene = load_scene(save_scene(scene, Path(tmp) / f"s{s}", images=imgs))
            t0 = time.perf_counter()
            model.run(scene)
            if s > 0:  # the first call warms up
                times.append(time.perf_counter() - t0)
    return {"t1_ms": _median_ms(times), "t1_note": f"{what}; {torch.get_num_threads()} torch threads"}


def measure(cfg: Config) -> dict:
    """T1 (when a model is available) and T2 figures (milliseconds, medians per scene)."""
    out = time_t2(cfg)
    if cfg.t1:
        out.update(time_t1(cfg))
    return out


def run(cfg: Config) -> int:
    """``neural-assembler bench predict``: measure, print a short table (and --json), return 0."""
    out = measure(cfg)
    t1 = out.get("t1_ms")
    out.setdefault("t1_note", "not timed (t1=False)")
    print(f"T1 forward / scene (median):            {'%.1f ms' % t1 if t1 is not None else 'n/a (' + str(out.get('t1_note')) + ')'}"
          "   target < 150 ms, paper 240 ms (RTX 3090)")
    if t1 is not None:
        print(f"   ({out['t1_note']})")
    print(f"T2 triangulation + order / scene:       {out['t2_ms']:.2f} ms   target < 5 ms, paper 1790 ms")
    print(f"   solver + order, ours / gradient:     {out['t2_solver_ms']:.2f} ms / {out['t2_gradient_ms']:.1f} ms"
          f"   (gradient is {out['gradient_over_ours']:.0f}x slower)")
    print(f"   mean position error vs truth:        {out['pos_error_ours']:.4f} / {out['pos_error_gradient']:.4f} units"
          f"   ({cfg.scenes} scenes x {cfg.bricks} bricks, {cfg.views} views, {cfg.noise_px} px noise)")
    print(f"   mean objective h(Z) = sum w d:       {out['objective_ours']:.4f} / {out['objective_gradient']:.4f}")
    if cfg.json is not None:
        from .io import atomic_write_json

        atomic_write_json(cfg.json, out)
        print(f"wrote {cfg.json}")
    return 0
