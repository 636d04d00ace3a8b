"""`neural-assembler playback SCENE_OR_DATASET`: play assembly instructions under physics, headless."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

HELP = "Play the predicted (or true) assembly sequence in PyBullet, judge every step; writes report.json."


@dataclass
class Config:
    path: tyro.conf.Positional[Path]
    """A scene folder, a dataset folder, or a folder of scene folders."""
    out: Path = Path("report.json")
    """Where to write the report (per scene: stable, complete_rate, first_failure, steps; summary)."""
    sequence: Literal["predicted", "truth"] = "predicted"
    """predicted: prediction.json beside each scene (shapes, textures, poses, order); truth: the scene's own."""
    gif: Path | None = None
    """Folder for one animated GIF per scene (the scene's first camera)."""


def run(cfg: Config) -> int:
    from app.cli import UserError, check_report_paths, fail_on_scene_errors
    from core_model.io import atomic_write_json
    from core_model.sim.playback import PlaybackInputError, play_path, report_json

    check_report_paths(cfg.path, cfg.out, cfg.gif)
    try:
        report = play_path(cfg.path, cfg.sequence, gif_dir=cfg.gif, progress=True)
    except PlaybackInputError as e:
        raise UserError(str(e)) from None
    atomic_write_json(cfg.out, report_json(report))
    s = report["summary"]
    cr = "-" if s["mean_complete_rate"] is None else f"{s['mean_complete_rate']:.1f}%"
    print(f"{s['scenes']} scenes, {s['steps']} steps in {s['wall_s']:.1f} s: stable {s['stable_share']:.0f}%, "
          f"stable and matching {s['stable_and_matching_share']:.0f}%, mean Complete Rate {cr}; report: {cfg.out}")
    fail_on_scene_errors(report, cfg.out, "played")
    return 0
