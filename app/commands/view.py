from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

HELP = "Inspect predictions in the browser: cameras, keypoint rays, triangulated bricks, the assembly DAG."


@dataclass
class Config:
    path: tyro.conf.Positional[Path]
    """A scene folder, a dataset folder, or a folder of scenes with prediction.json files (refined: see docs/inspector.md)."""
    checkpoint: Path | None = None
    """Model checkpoint for scenes without prediction.json (default: the bundled checkpoint)."""
    host: str = "127.0.0.1"
    """Address to bind; anything but 127.0.0.1 exposes the UI (it has no authentication)."""
    port: int = 8080
    """Port to serve on."""
    threads: int | None = None
    """Torch CPU threads (default 1, or $OMP_NUM_THREADS when set; docs/model.md, "Any machine")."""


def run(cfg: Config) -> int:
    from app.cli import UserError
    from viewers.inspector import Inspector
    from viewers.loading import InspectorInputError, model_predictor, open_path

    if cfg.checkpoint is not None and not cfg.checkpoint.exists():
        raise UserError(f"{cfg.checkpoint}: checkpoint file not found")
    try:
        predictor = model_predictor(cfg.checkpoint, load_now=True)  # a bad --checkpoint: one line, now
        entries = open_path(cfg.path, predictor=predictor, progress=True)
    except InspectorInputError as e:
        raise UserError(str(e)) from None
    Inspector(entries, host=cfg.host, port=cfg.port).serve_forever()
    return 0
