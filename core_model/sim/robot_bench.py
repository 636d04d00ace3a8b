"""`neural-assembler bench assemble`: how fast the robot cell builds scenes, headless (docs/robot.md).

Every scene of ``--data`` (a scene or dataset folder; default: the bundled samples of ``--library``) is built
from its true instructions by :func:`core_model.sim.robot.assemble.assemble_scene`, what ``assemble`` runs,
and timed from the cell's creation to its replica check. Figures:

* seconds per scene (median over scenes) and per brick (median over scenes of time / bricks), and the median
  seconds per brick times 8 (the issue's goal: at most 10 s per 8-brick scene on this CPU);
* physics steps per second while building: the cell's simulated 240 Hz steps over the wall time of the
  scene (planning, inverse kinematics in the twin, verdicts and stud seating included);
* the baseline, in the same process and interleaved with the builds (before each scene, so a busy machine
  weighs on both alike): the scene's cell (the Panda, the tray, the target model) stepped at rest, physics
  alone, its median over the scenes, and the ratio building / baseline (``physics_share``: at most the share of the building
  time spent in physics, since contacts while grasping make a step dearer than at rest);
* step and scene success rates (the report's summary), so a fast run that builds nothing shows.

    from core_model.sim.robot_bench import Config, measure
    figures = measure(Config(library="lego", scenes=2))
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Config:
    """``neural-assembler bench assemble``: seconds per scene and physics steps per second of the robot cell."""

    data: Path | None = None
    """Scene or dataset folder (scenes with ground truth); default: the bundled samples of --library."""
    library: str = "clevr"
    """Library whose bundled samples (sample_scenes/data/LIBRARY) are built when --data is not given."""
    split: str | None = None
    """Only this split of a dataset (e.g. test); default: every scene."""
    scenes: int = 0
    """Build at most this many scenes, in folder order (0: all of them)."""
    baseline_steps: int = 480
    """Physics steps of each scene's cell at rest timed as the baseline (2 simulated seconds)."""
    json: Path | None = None
    """Also write the figures (and every scene's timing) to this JSON file."""


def baseline_steps_per_s(scene, library, steps: int = 480) -> float:
    """Physics steps per second of the cell for ``scene`` standing still: the Panda holding its rest pose,
    the tray and the target model, no planning and no frame callback."""
    from .robot.cell import Cell

    with Cell(library, [], scene=scene) as cell:
        t0 = time.perf_counter()
        cell.world.step(steps)
        return steps / (time.perf_counter() - t0)


def load_scenes(cfg: Config) -> list:
    """The first ``cfg.scenes`` scenes with ground truth of ``cfg.split`` of the data (InputError: none)."""
    from core_model.bench import data_path
    from core_model.dataset import scene_dirs
    from core_model.errors import InputError
    from core_model.scene import load_scene

    scenes = []
    for d in scene_dirs(data_path(cfg), cfg.split):
        if cfg.scenes > 0 and len(scenes) >= cfg.scenes:
            break
        scene = load_scene(d)
        if scene.bricks:
            scenes.append(scene)
    if not scenes:
        raise InputError(f"{data_path(cfg)}: no scene with ground-truth bricks to build")
    return scenes


def measure(cfg: Config) -> dict:
    """Build the scenes of ``cfg`` (true sequences) and return the figures of the module docstring."""
    from core_model.bench import data_path
    from core_model.library import load_library

    from .robot.assemble import assemble_scene, summarize

    scenes = load_scenes(cfg)
    libraries = {name: load_library(name) for name in {s.library for s in scenes}}
    rest, reports = [], []
    for s in scenes:
        rest.append(baseline_steps_per_s(s, libraries[s.library], cfg.baseline_steps))
        reports.append(assemble_scene(s, libraries[s.library], "truth"))
    baseline = statistics.median(rest)
    per_scene = [{"scene": r["scene"], "bricks": r["num_steps"], "time_s": r["time_s"],
                  "physics_steps": r["physics_steps"], "success": r["success"]} for r in reports]
    wall = sum(r["time_s"] for r in reports)
    steps = sum(r["physics_steps"] for r in reports)
    per_brick = statistics.median(r["time_s"] / max(r["num_steps"], 1) for r in reports)
    building = steps / wall if wall else None
    summary = summarize(reports)
    return {"data": str(data_path(cfg)), "scenes": len(scenes), "bricks": sum(r["num_steps"] for r in reports),
            "seconds_per_scene": statistics.median(r["time_s"] for r in reports), "seconds_per_brick": per_brick,
            "seconds_per_8_bricks": 8 * per_brick, "physics_steps_per_s": building,
            "baseline_physics_steps_per_s": baseline, "physics_share": building / baseline if building else None,
            "simulated_s_per_scene": statistics.median(r["sim_time_s"] for r in reports),
            "step_success_rate": summary["step_success_rate"], "scene_success_rate": summary["scene_success_rate"],
            "causes": summary["causes"], "per_scene": per_scene}


def run(cfg: Config) -> int:
    f = measure(cfg)
    print(f"assemble (truth): {f['scenes']} scenes, {f['bricks']} bricks from {f['data']}")
    print(f"  {f['seconds_per_scene']:.2f} s per scene (median), {f['seconds_per_brick']:.2f} s per brick "
          f"(median; x8 = {f['seconds_per_8_bricks']:.1f} s), {f['simulated_s_per_scene']:.1f} simulated s per scene")
    print(f"  {f['physics_steps_per_s']:.0f} physics steps/s while building, {f['baseline_physics_steps_per_s']:.0f} "
          f"at rest (baseline, same cell): building runs at {f['physics_share']:.2f} x the resting rate")
    print(f"  steps ok {f['step_success_rate']:.1f}%, scenes rebuilt {f['scene_success_rate']:.1f}%"
          + (f", failures: {f['causes']}" if f["causes"] else ""))
    if cfg.json is not None:
        from core_model.io import atomic_write_json

        atomic_write_json(cfg.json, json.loads(json.dumps(f, default=float)))
    return 0
