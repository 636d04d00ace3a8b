"""Headless playback: play every scene under a path and write the report (``neural-assembler playback``).

    from core_model.sim.playback import play_path, report_json
    report = play_path("data/clevr", "truth")      # {"scenes": [...], "summary": {...}}, as report.json holds it

Each scene is played to the end by :class:`core_model.sim.player.Player` (docs/playback.md); with a GIF
folder, the first camera's view of every frame is recorded.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from core_model.dataset import scene_dirs as dataset_scene_dirs
from core_model.errors import InputError
from core_model.library import BrickLibrary, load_library
from core_model.prediction import PREDICTION_FILE, Prediction, PredictionFormatError, load_prediction
from core_model.scene import Scene, SceneFormatError, load_scene

from .player import FrameCallback, Item, PlaybackParams, Player, predicted_sequence, truth_sequence

SEQUENCES = ("predicted", "truth")


class PlaybackInputError(InputError):
    """What the user pointed the playback at cannot be played (one line naming the file and field)."""


def scene_sequence(scene: Scene, sequence: str, prediction: Prediction | None = None) -> tuple[list[Item], list[str]]:
    """Items of ``sequence`` ("predicted" | "truth") for ``scene`` and scene-level problems."""
    if sequence == "truth":
        return truth_sequence(scene), []
    if sequence != "predicted":
        raise PlaybackInputError(f"sequence: expected one of {', '.join(SEQUENCES)}, got {sequence!r}")
    if prediction is None:
        raise PlaybackInputError(f"{scene.path / PREDICTION_FILE if scene.path else PREDICTION_FILE}: file not found "
                                 f"(the predicted sequence needs a prediction; or use --sequence truth)")
    return predicted_sequence(prediction)


def play_scene(scene: Scene, library: BrickLibrary, sequence: str = "truth", prediction: Prediction | None = None,
               params: PlaybackParams | None = None, *, on_frame: FrameCallback | None = None) -> dict:
    """Play one scene to the end: the report.json entry of the scene (see docs/playback.md)."""
    t0 = time.perf_counter()
    items, problems = scene_sequence(scene, sequence, prediction)
    if not items:
        problems.append("the sequence has no bricks: nothing to place")
    player = Player(library, items, params, scene=scene)
    try:
        player.goto(len(items), on_frame)
        end = player.finish()
    finally:
        player.close()
    steps = [v.to_dict() for v in player.verdicts]
    first = next((v.step for v in player.verdicts if not v.ok), None)
    if first is None and not items and scene.bricks:
        first = 0
    return {
        "scene": scene.name, "sequence": sequence, "num_steps": len(items), "num_target": len(scene.bricks),
        "stable": end["stable"], "matching": end["matching"], "complete_rate": end["complete_rate"],
        "first_failure": first, "moved_in_hold": end["moved_in_hold"], "problems": problems, "steps": steps,
        "physics_steps": player.physics_steps, "time_s": time.perf_counter() - t0,
    }


def summarize(reports: list[dict]) -> dict:
    """Dataset-level shares (percent) over scene reports: stable, matching, stable and matching, the mean
    Complete Rate, and the histogram of the first failing step ("none" = no failure)."""
    n = len(reports)

    def share(pred) -> float | None:
        return 100.0 * sum(1 for r in reports if pred(r)) / n if n else None

    crs = [r["complete_rate"] for r in reports if r["complete_rate"] is not None]
    hist = Counter("none" if r["first_failure"] is None else str(r["first_failure"]) for r in reports)
    keys = sorted((k for k in hist if k != "none"), key=int) + (["none"] if "none" in hist else [])
    return {
        "scenes": n,
        "stable_share": share(lambda r: r["stable"]),
        "matching_share": share(lambda r: bool(r["matching"])),
        "stable_and_matching_share": share(lambda r: r["stable"] and bool(r["matching"])),
        "mean_complete_rate": float(np.mean(crs)) if crs else None,
        "first_failure_histogram": {k: hist[k] for k in keys},
        "steps": sum(r["num_steps"] for r in reports),
        "time_s": sum(r["time_s"] for r in reports),
    }


def scene_dirs(path: str | Path) -> list[Path]:
    """Scene folders under ``path`` (``core_model.dataset.scene_dirs``); its errors as :class:`PlaybackInputError`."""
    try:
        return dataset_scene_dirs(path)
    except InputError as e:
        raise PlaybackInputError(str(e)) from None


def play_path(path: str | Path, sequence: str = "predicted", params: PlaybackParams | None = None, *,
              gif_dir: str | Path | None = None, progress: bool = False) -> dict:
    """Play every scene under ``path``: ``{"scenes": [...], "summary": {...}}`` (report.json).

    A scene whose files are broken gets ``{"scene", "error"}`` and counts as not stable; ``summary["errors"]``
    counts them (the CLI then exits non-zero, after writing the report). With ``gif_dir``
    an animated GIF per scene is written there (see :func:`write_gif`).
    """
    if sequence not in SEQUENCES:
        raise PlaybackInputError(f"--sequence: expected one of {', '.join(SEQUENCES)}, got {sequence!r}")
    dirs = scene_dirs(path)
    if not dirs:
        raise PlaybackInputError(f"{path}: no scene folders found")
    if sequence == "predicted":
        missing = [d for d in dirs if not (d / PREDICTION_FILE).exists()]
        if missing:
            more = f" (and {len(missing) - 1} more scenes)" if len(missing) > 1 else ""
            raise PlaybackInputError(f"{missing[0] / PREDICTION_FILE}: file not found{more}: the predicted sequence "
                                     f"needs a prediction beside each scene (or use --sequence truth)")
    it = dirs
    if progress and len(dirs) > 1:
        from tqdm import tqdm

        it = tqdm(dirs, desc="playback", unit="scene")
    libraries: dict[str, BrickLibrary] = {}
    reports = []
    t0 = time.perf_counter()
    for d in it:
        try:
            scene = load_scene(d)
            pred = load_prediction(d, scene) if sequence == "predicted" else None  # checked: library, views
            lib = libraries.get(scene.library) or libraries.setdefault(scene.library, load_library(scene.library))
        except (SceneFormatError, PredictionFormatError, ValueError, OSError) as e:
            reports.append({"scene": d.name, "error": str(e), "stable": False, "matching": False,
                            "complete_rate": None, "first_failure": 0, "num_steps": 0, "steps": [], "time_s": 0.0})
            continue
        frames: list[np.ndarray] = []
        on_frame = _gif_recorder(scene, frames) if gif_dir is not None else None
        rep = play_scene(scene, lib, sequence, pred, params, on_frame=on_frame)
        if gif_dir is not None:
            rep["gif"] = str(write_gif(frames, Path(gif_dir) / f"{scene.name}.gif"))
        reports.append(rep)
    summary = summarize(reports)
    summary["errors"] = sum(1 for r in reports if "error" in r)  # scenes that could not be played at all
    summary["wall_s"] = time.perf_counter() - t0
    summary["sequence"] = sequence
    return {"scenes": reports, "summary": summary}


def _gif_recorder(scene: Scene, frames: list, every: int = 2, width: int = 240) -> FrameCallback:
    """A frame callback rendering the scene's first camera every ``every``-th frame (scaled to ``width``)."""
    from core_model.scene import Camera

    cam = scene.cameras[0]
    s = min(1.0, width / cam.width)
    K = cam.K.copy()
    K[:2] *= s
    small = Camera(K=K, world_from_camera=cam.world_from_camera, width=round(cam.width * s),
                   height=round(cam.height * s))
    count = [0]

    def record(player: Player, physics_step: int) -> None:
        count[0] += 1
        if count[0] % every == 0 or physics_step == 0:
            rgb, _ = player.world.render_view(small)
            frames.append(rgb)

    return record


def write_gif(frames: list[np.ndarray], path: Path, fps: float = 15.0) -> Path:
    """An animated GIF of (H, W, 3) uint8 frames (Pillow), written atomically."""
    import io

    from PIL import Image

    from core_model.io import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    if not frames:
        frames = [np.full((8, 8, 3), 255, np.uint8)]
    imgs = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=round(1000 / fps), loop=0)
    atomic_write_bytes(path, buf.getvalue())
    return path


def report_json(report: dict) -> dict:
    """``report`` with numpy values made JSON-serialisable."""

    def conv(x):
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [conv(v) for v in x]
        if isinstance(x, np.ndarray):
            return x.tolist()
        if isinstance(x, np.generic):
            return x.item()
        if isinstance(x, float) and not math.isfinite(x):
            return None
        return x

    return conv(report)
