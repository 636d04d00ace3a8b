from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

HELP = "Export scenes and their predictions to a Rerun recording (.rrd): cameras, rays, bricks, DAG, steps."


@dataclass
class Config:
    path: tyro.conf.Positional[Path]
    """A scene folder, a dataset folder, or a folder of scenes with prediction.json files."""
    output: Annotated[Path, tyro.conf.arg(aliases=["-o"])] = Path("out.rrd")
    """The .rrd file to write (atomically)."""
    checkpoint: Path | None = None
    """Model checkpoint for scenes without prediction.json (default: the bundled checkpoint)."""


def run(cfg: Config) -> int:
    from app.cli import UserError
    from viewers.loading import InspectorInputError, model_predictor, open_path
    from viewers.rerun_export import export_rerun

    try:
        predictor = model_predictor(cfg.checkpoint, load_now=True)  # a bad --checkpoint: one line, now
        entries = open_path(cfg.path, predictor=predictor, progress=True)
    except InspectorInputError as e:
        raise UserError(str(e)) from None
    for e in entries:
        if not e.ok:
            print(f"skipped {e.name}: {e.error}")
    out, skipped = export_rerun(entries, cfg.output)  # nothing to export: RerunExportError, no file written
    print(f"wrote {out} ({len(entries) - len(skipped)} scene(s)); open it with: rerun {out}")
    return 0
