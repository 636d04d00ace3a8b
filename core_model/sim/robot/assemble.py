"""Headless assembly by the robot: build every scene under a path, judge it, write the report
(``neural-assembler assemble``).

    from core_model.sim.robot.assemble import assemble_path, assemble_scene
    entry = assemble_scene(scene, library, "truth")          # one scene, as report.json holds it
    report = assemble_path("data/clevr", "truth")           # {"scenes": [...], "summary": {...}}

Per scene: ``scene``, ``success`` (every step ok and the replica is the target), ``steps_ok``, ``steps`` (the
:class:`~core_model.sim.robot.verdict.StepVerdict` s), ``first_failure`` ({step, cause, detail} or None),
``replica`` (:func:`replica`), and the perception (views taken, where the arm could not reach). The summary
counts ``scenes``, ``step_success_rate`` and ``scene_success_rate`` (percent) and the failure ``causes``; for
``predicted``, also ``prediction_per_scene_acc``: the share of scenes whose wrist-view prediction is
per-scene correct (``core_model.metrics``), the most the robot can rebuild.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from core_model.errors import InputError
from core_model.library import BrickLibrary, load_library
from core_model.metrics import per_scene_metrics
from core_model.scene import Scene, SceneFormatError, load_scene

from ..player import settled_prediction, truth_sequence
from .cell import Cell, CellParams, FrameCallback

SEQUENCES = ("truth", "predicted")


class AssembleInputError(InputError):
    """What the user pointed ``assemble`` at cannot be assembled (one line naming the file and field)."""


def replica(cell: Cell) -> dict:
    """Hold the built structure ``playback.hold_steps`` physics steps and compare it with the target.

    ``standing`` (no built brick moved more than the player's ``disturb_pos`` / ``disturb_rot_deg``),
    ``matching`` (``core_model.metrics`` per-scene correctness of the built bricks, in scene coordinates,
    against the scene: every target brick rebuilt within the position and rotation thresholds, nothing
    extra), ``complete_rate`` (percent), ``bricks`` (per built brick: the step, the target brick it matches
    best and the position / yaw agreement). None for the comparisons without a target scene."""
    p = cell.params.playback
    pos0, quat0 = cell.built_pose_in_scene()
    held = cell.world.save_state()
    cell.world.step(p.hold_steps)
    cell.physics_steps += p.hold_steps
    pos, quat = cell.built_pose_in_scene()
    cell.world.restore_state(held)
    cell.world.discard_state(held)
    from core_model.geometry import rotation_angle

    moved = float(np.linalg.norm(pos - pos0, axis=1).max()) if len(pos) else 0.0
    turned = float(np.degrees(rotation_angle(quat, quat0)).max()) if len(pos) else 0.0
    out = {"standing": bool(moved <= p.disturb_pos and turned <= p.disturb_rot_deg), "moved_in_hold": moved,
           "built": len(pos), "matching": None, "complete_rate": None, "bricks": []}
    scene = cell.scene
    if scene is None or not scene.bricks:
        return out
    items = [cell.items[s] for s in cell.built_steps]
    pred = settled_prediction(scene, items, pos, quat, cell.library, cell.thresholds)
    m = per_scene_metrics(pred, scene, cell.library, cell.thresholds)
    out["matching"] = bool(m["per_scene_correct"])
    out["complete_rate"] = 100.0 * m["complete_rate"]
    from core_model.geometry import yaw_error, yaw_from_quat

    for s, it, p_, q_ in zip(cell.built_steps, items, pos, quat):
        cands = [(float(np.linalg.norm(np.asarray(b.position) - p_)), t) for t, b in enumerate(scene.bricks)
                 if b.shape == it.shape and b.texture == it.texture]
        d, t = min(cands) if cands else (math.inf, None)
        yaw = None if t is None else math.degrees(yaw_error(yaw_from_quat(q_), yaw_from_quat(scene.bricks[t].quaternion),
                                                            cell.library.shapes[it.shape].symmetry))
        out["bricks"].append({"step": s, "target": t, "position_error": d, "yaw_error_deg": yaw})
    return out


def assemble_scene(scene: Scene, library: BrickLibrary, sequence: str = "truth", params: CellParams | None = None,
                   *, on_frame: FrameCallback | None = None, model=None, refine: bool = False) -> dict:
    """Build one scene with the robot: its report.json entry (see the module docstring).

    ``sequence`` "truth" uses the scene's true instructions; "predicted" takes the 4 wrist-camera views of
    the target and runs ``model`` (default: the bundled checkpoint of the scene's library) on them
    (:mod:`.perception`), refined by synthesis with ``refine``."""
    t0 = time.perf_counter()
    if sequence not in SEQUENCES:
        raise AssembleInputError(f"--sequence: expected one of {', '.join(SEQUENCES)}, got {sequence!r}")
    cell = Cell(library, [], params, scene=scene)
    try:
        perception = None
        if sequence == "truth":
            items = truth_sequence(scene)
            at = {it.source: k for k, it in enumerate(items)}  # the scene's support graph, in steps
            cell.edges = [(at[a], at[b]) for a, b in scene.edges if a in at and b in at]
        else:
            from .perception import perceive

            items, perception = perceive(cell, scene, model=model, on_frame=on_frame, refine=refine)
        cell.items = list(items)
        cell.goto(len(cell.items), on_frame)
        end = replica(cell)
    finally:
        cell.close()
    steps = [v.to_dict() for v in sorted(cell.verdicts, key=lambda v: v.step)]
    first = next(({"step": v.step, "cause": v.cause, "detail": v.detail} for v in cell.verdicts if not v.ok), None)
    if first is None and not cell.items and scene.bricks:
        first = {"step": 0, "cause": "no_brick", "detail": "the sequence has no bricks"}
    steps_ok = sum(1 for v in cell.verdicts if v.ok)
    success = bool(first is None and end["standing"] and end["matching"] is not False)
    return {"scene": scene.name, "sequence": sequence, "success": success, "steps_ok": steps_ok,
            "num_steps": len(cell.items), "num_target": len(scene.bricks), "first_failure": first,
            "order": cell.params.order, "executed_order": [v.step for v in cell.verdicts],
            "replica": end, "perception": perception, "steps": steps, "physics_steps": cell.physics_steps,
            "sim_time_s": cell.sim_time_s, "time_s": time.perf_counter() - t0}


def summarize(reports: list[dict]) -> dict:
    """``scenes``, ``step_success_rate`` and ``scene_success_rate`` (percent), failure ``causes`` (first
    failures per scene) and ``step_causes`` (every failed step), steps, seconds."""
    ok = [r for r in reports if "error" not in r]
    steps = sum(r["num_steps"] for r in ok)
    steps_ok = sum(r["steps_ok"] for r in ok)
    causes = Counter(r["first_failure"]["cause"] if r["first_failure"] else "replica" for r in ok if not r["success"])
    step_causes = Counter(s["cause"] for r in ok for s in r["steps"] if s["cause"])
    n = len(reports)
    judged = [r for r in ok if (r.get("perception") or {}).get("prediction_correct") is not None]
    extra = {}
    if judged:  # predicted: the Per-scene Acc of the wrist-view predictions beside the scenes rebuilt
        extra["prediction_per_scene_acc"] = 100.0 * sum(r["perception"]["prediction_correct"] for r in judged) / len(judged)
        extra["views_taken_mean"] = float(np.mean([r["perception"]["views_taken"] for r in judged]))
    return {**extra, "scenes": n, "step_success_rate": 100.0 * steps_ok / steps if steps else None,
            "scene_success_rate": 100.0 * sum(1 for r in ok if r["success"]) / n if n else None,
            "causes": dict(causes.most_common()), "step_causes": dict(step_causes.most_common()),
            "steps": steps, "errors": n - len(ok), "time_s": sum(r["time_s"] for r in ok),
            "seconds_per_scene": float(np.median([r["time_s"] for r in ok])) if ok else None}


def assemble_path(path: str | Path, sequence: str = "truth", params: CellParams | None = None, *,
                  gif_dir: str | Path | None = None, progress: bool = False, refine: bool = False) -> dict:
    """Build every scene under ``path``: ``{"scenes": [...], "summary": {...}}`` (report.json). A scene whose
    files are broken gets ``{"scene", "error"}``; with ``gif_dir`` one GIF per scene (an overview camera)."""
    from core_model.dataset import scene_dirs

    if sequence not in SEQUENCES:
        raise AssembleInputError(f"--sequence: expected one of {', '.join(SEQUENCES)}, got {sequence!r}")
    if refine and sequence != "predicted":
        raise AssembleInputError("--refine: refines predictions: use it with --sequence predicted")
    try:
        dirs = scene_dirs(path)
    except InputError as e:
        raise AssembleInputError(str(e)) from None
    if not dirs:
        raise AssembleInputError(f"{path}: no scene folders found")
    it = dirs
    if progress:
        from tqdm import tqdm

        it = tqdm(dirs, desc="assemble", unit="scene")
    libraries: dict[str, BrickLibrary] = {}
    models: dict[str, object] = {}
    reports = []
    t0 = time.perf_counter()
    for d in it:
        try:
            scene = load_scene(d)
            lib = libraries.get(scene.library) or libraries.setdefault(scene.library, load_library(scene.library))
        except (SceneFormatError, ValueError, OSError) as e:
            reports.append({"scene": d.name, "error": str(e), "success": False})
            continue
        model = None
        if sequence == "predicted":
            from .perception import bundled_model

            model = models.get(scene.library) or models.setdefault(scene.library, bundled_model(scene, lib))
        frames: list[np.ndarray] = []
        on_frame = None
        if gif_dir is not None:
            from .gif import overview_recorder

            on_frame = overview_recorder(frames)
        rep = assemble_scene(scene, lib, sequence, params, on_frame=on_frame, model=model, refine=refine)
        if gif_dir is not None:
            from ..playback import write_gif

            rep["gif"] = str(write_gif(frames, Path(gif_dir) / f"{scene.name}.gif"))
        reports.append(rep)
    summary = summarize(reports)
    summary["wall_s"] = time.perf_counter() - t0
    summary["sequence"] = sequence
    return {"scenes": reports, "summary": summary}
