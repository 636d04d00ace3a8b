"""`neural-assembler assemble SCENE_OR_DATASET`: a simulated Franka Panda builds each scene's model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

HELP = "A simulated Franka Panda builds each scene from its true or predicted instructions; writes report.json."


@dataclass
class Config:
    path: tyro.conf.Positional[Path]
    """A scene folder, a dataset folder, or a folder of scene folders."""
    sequence: Literal["truth", "predicted"] = "truth"
    """truth: the scene's own instructions; predicted: the bundled model on 4 wrist-camera views of the target."""
    out: Path = Path("report.json")
    """Where to write the report (per scene: success, steps_ok, steps, first_failure, replica; summary)."""
    gif: Path | None = None
    """Folder for one animated GIF per scene (an overview camera of the cell)."""
    refine: bool = False
    """predicted: refine the wrist-view prediction by synthesis (docs/synthesis.md), as predict --refine does."""
    order: Literal["planned", "given"] = "planned"
    """planned: an order of the support DAG the hand can execute, the given one where it can; given: as given."""


def run(cfg: Config) -> int:
    from app.cli import UserError, check_report_paths, fail_on_scene_errors
    from core_model.io import atomic_write_json
    from core_model.sim.playback import report_json
    from core_model.sim.robot.assemble import AssembleInputError, assemble_path
    from core_model.sim.robot.cell import CellParams

    check_report_paths(cfg.path, cfg.out, cfg.gif)
    try:
        report = assemble_path(cfg.path, cfg.sequence, CellParams(order=cfg.order), gif_dir=cfg.gif, progress=True,
                               refine=cfg.refine)
    except AssembleInputError as e:
        raise UserError(str(e)) from None
    atomic_write_json(cfg.out, report_json(report))
    s = report["summary"]
    steps = "-" if s["step_success_rate"] is None else f"{s['step_success_rate']:.1f}%"
    causes = ", ".join(f"{k} {v}" for k, v in s["causes"].items()) or "none"
    print(f"{s['scenes']} scenes, {s['steps']} steps in {s['wall_s']:.1f} s: steps ok {steps}, scenes rebuilt "
          f"{s['scene_success_rate']:.0f}%; first failures: {causes}; report: {cfg.out}")
    fail_on_scene_errors(report, cfg.out, "read")
    return 0
