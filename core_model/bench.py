"""Timing of prediction (``neural-assembler bench predict``): T1 forward pass, T2 triangulation + order,
and the refinement by synthesis (``predict --refine``, :func:`time_refine`).

The paper (appendix, RTX 3090) reports T1 = 0.24 s and T2 = 1.79 s per scene. Targets on a CPU here:
T1 < 150 ms (small config), T2 < 5 ms. Both are timed on real scenes: ``--data`` (a scene or dataset
folder), by default the bundled samples of ``--library`` (sample_scenes/data/<library>). T1 runs the
model on the scenes' images, with 1 and with 2 torch threads side by side in one process (``--threads``;
docs/model.md, "Any machine"). T2 needs network outputs without a checkpoint: :func:`raw_from_truth`
makes them from the scenes' ground truth plus keypoint noise; the paper's gradient-descent solver runs
on the same rays in the same run, and the report gives the speed ratio and both solvers' position errors.

    from core_model.bench import Config, measure, run
    figures = measure(Config(scenes=20))   # dict: medians (ms) and position errors
    run(Config(scenes=20))                 # the same, printed (the bench CLI)

:func:`raw_from_truth` (with :func:`box_masks`) is also what the tests use to feed known cases to
``predict_scene``.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import geometry
from .errors import InputError
from .graph import assembly_order
from .library import BrickLibrary, load_library
from .prediction import RawOutputs
from .scene import Scene

# ----------------------------------------------------------------------------- network outputs from the truth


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


SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"
"""The bundled sample datasets, one folder per library (a path: core_model does not import sample_scenes)."""


@dataclass
class Config:
    """``neural-assembler bench predict``: T1 (forward) and T2 (triangulation + order) medians per scene."""

    data: Path | None = None
    """Scene or dataset folder to time on (scenes with ground truth); default: the bundled samples of --library."""
    library: str = "clevr"
    """Library whose bundled samples (sample_scenes/data/LIBRARY) are timed when --data is not given."""
    scenes: int = 20
    """Timed runs (T2 and, with a model, T1), going round the data's scenes as often as needed."""
    noise_px: float = 1.0
    """Keypoint noise (pixels, standard deviation) added to the true keypoints (T2)."""
    checkpoint: Path | None = None
    """Checkpoint for T1; default: the bundled one of the data's library, else an untrained small model."""
    t1: bool = True
    """Time the forward pass (T1)."""
    threads: tuple[int, ...] = (1, 2)
    """Torch thread counts T1 is timed with, side by side in this process (medians and their ratio)."""
    seed: int = 0
    """Seed of the keypoint noise and of the query slots (run s uses seed + s)."""
    json: Path | None = None
    """Also write the figures to this JSON file."""
    refine: int = 4
    """Scenes to time the refinement by synthesis on (``predict --refine``; 0: not timed), on T1's model's outputs."""


def data_path(cfg: Config) -> Path:
    """``cfg.data``, else the bundled samples of ``cfg.library``."""
    return Path(cfg.data) if cfg.data is not None else SAMPLES / cfg.library


def load_scenes(cfg: Config) -> list[Scene]:
    """The scenes of :func:`data_path` that have ground truth (bricks), loaded; InputError when there are none."""
    from .dataset import scene_dirs
    from .scene import load_scene

    path = data_path(cfg)
    scenes = [s for s in (load_scene(d) for d in scene_dirs(path)) if s.bricks]
    if not scenes:
        raise InputError(f"{path}: no scene with ground-truth bricks to time")
    return scenes


def _median_ms(xs: list[float]) -> float:
    return 1000.0 * statistics.median(xs) if xs else float("nan")


def time_t2(cfg: Config, scenes: list[Scene] | None = None) -> dict:
    """T2 per scene: ``repose`` (rays, Weiszfeld triangulation, yaw, order); and both solvers on the same rays.

    ``scenes``: default :func:`load_scenes`. Run s times scene s modulo their number, with network outputs
    from its truth (:func:`raw_from_truth`, ``cfg.noise_px`` pixels of keypoint noise, seed ``cfg.seed + s``).
    """
    from .predict import brick_rays, predict_scene, repose

    scenes = load_scenes(cfg) if scenes is None else scenes
    libs = {name: load_library(name) for name in {sc.library for sc in scenes}}
    t_repose, t_ours, t_grad = [], [], []
    err_ours, err_grad, obj_ours, obj_grad = [], [], [], []
    for s in range(cfg.scenes):
        scene = scenes[s % len(scenes)]
        lib = libs[scene.library]
        raw, slots = raw_from_truth(scene, lib, noise_px=cfg.noise_px, seed=cfg.seed + s, return_slots=True,
                                    masks=[np.zeros((8, 8), np.int32)] * scene.num_views)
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
    timed = [scenes[s % len(scenes)] for s in range(cfg.scenes)]
    return {
        "t2_ms": _median_ms(t_repose),
        "t2_solver_ms": _median_ms(t_ours),
        "t2_gradient_ms": _median_ms(t_grad),
        "gradient_over_ours": statistics.median(t_grad) / statistics.median(t_ours),
        "pos_error_ours": float(np.mean(err_ours)),
        "pos_error_gradient": float(np.mean(err_grad)),
        "objective_ours": float(np.mean(obj_ours)),
        "objective_gradient": float(np.mean(obj_grad)),
        "scenes": cfg.scenes, "distinct_scenes": min(len(scenes), cfg.scenes),
        "bricks": float(np.mean([len(sc.bricks) for sc in timed])),
        "views": float(np.mean([sc.num_views for sc in timed])),
        "library": ",".join(sorted(libs)), "data": str(data_path(cfg)),
    }


def _t1_model(cfg: Config):
    """(loaded model, description) for T1: --checkpoint, else the bundled one of the data's library, else an
    untrained small model."""
    from .checkpoint import CheckpointError, LoadedModel, load_model, load_model_for_data

    if cfg.checkpoint is not None:
        return load_model(cfg.checkpoint), f"checkpoint {cfg.checkpoint}"
    try:
        return load_model_for_data(None, data_path(cfg)), "bundled checkpoint"
    except CheckpointError:
        from .config import preset
        from .network import NeuralAssembler

        conf = preset("small")
        model = NeuralAssembler(conf).eval()
        return (LoadedModel(model=model, config=conf, meta={"config": "small"}, library=load_library(cfg.library)),
                "untrained 'small' config (no checkpoint; random weights time the same)")


def _thread_counts(cfg: Config) -> list[int]:
    """``cfg.threads`` as a list, each checked by core_model.threads (InputError "--threads: ..." otherwise)."""
    from .threads import resolve_threads

    if not cfg.threads:
        raise InputError("--threads: expected at least one torch thread count")
    return [resolve_threads(n) for n in cfg.threads]


def time_t1(cfg: Config, scenes: list[Scene] | None = None) -> dict:
    """T1: median forward pass per scene (``LoadedModel.run``: image loading, resize, network, to RawOutputs)
    on the data's scenes and their images, with each torch thread count of ``cfg.threads``, in this process.

    The counts alternate run by run (scene s with 1 thread, then with 2, ...), so a change of the machine's
    load hits both alike; one extra first run per count warms up and is not counted; torch's thread count
    is restored after. ``t1_ms`` is the figure at the first count (1: the CLI's default, core_model.threads),
    ``t1_ms_by_threads`` {count: median ms}, ``t1_ratio`` the last count's median over the first's.
    """
    import torch

    counts = _thread_counts(cfg)
    try:
        model, what = _t1_model(cfg)
        scenes = load_scenes(cfg) if scenes is None else scenes
    except Exception as e:  # noqa: BLE001 - reported; the bench goes on with T2
        return {"t1_ms": None, "t1_note": f"no model: {e}"}
    before = torch.get_num_threads()
    times: dict[int, list[float]] = {n: [] for n in counts}
    try:
        for s in range(cfg.scenes + 1):
            scene = scenes[s % len(scenes)]
            for n in counts:
                torch.set_num_threads(n)
                t0 = time.perf_counter()
                model.run(scene)
                if s > 0:  # the first call of each count warms up
                    times[n].append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(before)
    by = {n: _median_ms(times[n]) for n in counts}
    policy = os.environ.get("OMP_WAIT_POLICY", "unset")
    return {"t1_ms": by[counts[0]], "t1_ms_by_threads": {str(n): v for n, v in by.items()},
            "t1_ratio": by[counts[-1]] / by[counts[0]], "t1_threads": counts, "omp_wait_policy": policy,
            "t1_note": f"{what}; OMP_WAIT_POLICY={policy}; {os.cpu_count()} CPUs"}


def time_refine(cfg: Config, scenes: list[Scene]) -> dict:
    """The refinement by synthesis (``predict --refine``): median seconds per scene over the first
    ``cfg.refine`` scenes, on the T1 model's outputs, and the T1 + T2 + refinement total beside it."""
    from .predict import predict_scene
    from .sim.synthesis.refiner import Refiner

    model, what = _t1_model(cfg)
    times, renders = [], []
    with Refiner(model.library) as refiner:
        for scene in scenes[:cfg.refine]:
            raw = model.run(scene)
            pred = predict_scene(raw, scene, model.library)
            t0 = time.perf_counter()
            out = refiner.refine(pred, scene, raw)
            times.append(time.perf_counter() - t0)
            renders.append(out.refinement["renders"])
    return {"refine_s": statistics.median(times) if times else None, "refine_scenes": len(times),
            "refine_renders": statistics.median(renders) if renders else None, "refine_note": what}


def measure(cfg: Config) -> dict:
    """T1 (when a model is available) and T2 figures (milliseconds, medians per scene), and the refinement."""
    if cfg.t1:
        _thread_counts(cfg)  # a bad --threads is refused before anything is timed
    scenes = load_scenes(cfg)
    out = time_t2(cfg, scenes)
    if cfg.t1:
        out.update(time_t1(cfg, scenes))
    if cfg.t1 and cfg.refine > 0:
        out.update(time_refine(cfg, scenes))
    return out


def run(cfg: Config) -> int:
    """``neural-assembler bench predict``: measure, print a short table (and --json), return 0."""
    out = measure(cfg)
    t1 = out.get("t1_ms")
    out.setdefault("t1_note", "not timed (t1=False)")
    if t1 is None:
        print(f"T1 forward / scene (median):            n/a ({out.get('t1_note')})")
    else:
        by = "  ".join(f"{n} thread{'s' if int(n) > 1 else ''}: {v:.1f} ms" for n, v in out["t1_ms_by_threads"].items())
        print(f"T1 forward / scene (median):            {by}   target < 150 ms, paper 240 ms (RTX 3090)")
        first, last = out["t1_threads"][0], out["t1_threads"][-1]
        print(f"   {last} over {first} threads: {out['t1_ratio']:.2f}x   ({out['t1_note']})")
    print(f"T2 triangulation + order / scene:       {out['t2_ms']:.2f} ms   target < 5 ms, paper 1790 ms")
    print(f"   solver + order, ours / gradient:     {out['t2_solver_ms']:.2f} ms / {out['t2_gradient_ms']:.1f} ms"
          f"   (gradient is {out['gradient_over_ours']:.0f}x slower)")
    print(f"   mean position error vs truth:        {out['pos_error_ours']:.4f} / {out['pos_error_gradient']:.4f} units"
          f"   ({cfg.scenes} runs on {out['distinct_scenes']} scenes of {out['data']}, {out['bricks']:.1f} bricks,"
          f" {out['views']:.0f} views, {cfg.noise_px} px noise)")
    print(f"   mean objective h(Z) = sum w d:       {out['objective_ours']:.4f} / {out['objective_gradient']:.4f}")
    if out.get("refine_s") is not None:
        print(f"refine by synthesis / scene (median):   {out['refine_s']:.2f} s   budget 2 s added ({out['refine_scenes']} "
              f"scenes, {out['refine_renders']:.0f} renders each, {out['refine_note']})")
    if cfg.json is not None:
        from .io import atomic_write_json

        atomic_write_json(cfg.json, out)
        print(f"wrote {cfg.json}")
    return 0
