from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

HELP = "Annotate a capture in the browser (viser), or --export it as a scene into a dataset folder."


@dataclass
class Config:
    capture: tyro.conf.Positional[Path]
    """Capture folder (from 'neural-assembler capture import')."""
    export: Path | None = None
    """Write the annotated scene into this dataset folder and exit (no UI)."""
    dataset: Path | None = None
    """Dataset folder for the UI's Export button (default: CAPTURE/../annotated)."""
    annotator: str | None = None
    """Annotator's name stored in the exported scene (default: the login name)."""
    name: str | None = None
    """Scene folder name in the dataset (default: the capture folder's name)."""
    split: str = "test"
    """Dataset split that the exported scene joins."""
    grabcut: bool = False
    """Refine the rendered masks on the photos with GrabCut before exporting."""
    checkpoint: Path | None = None
    """Model checkpoint for the Pre-annotate button (default: the bundled one)."""
    host: str = "127.0.0.1"
    """Address to bind (the UI has no authentication: keep 127.0.0.1 unless you know why)."""
    port: int = 8090
    """Port of the UI."""
    threads: int | None = None
    """Torch CPU threads (default 1, or $OMP_NUM_THREADS when set; docs/model.md, "Any machine")."""


def run(cfg: Config) -> int:
    from annotation.state import Annotation, AnnotationError
    from app.cli import UserError

    if not (cfg.capture / "scene.json").exists():
        raise UserError(f"{cfg.capture}: not a capture folder (no scene.json); run 'capture import' first")
    try:
        if cfg.export is not None:
            with Annotation.open(cfg.capture) as ann:
                folder = ann.export(cfg.export, annotator=cfg.annotator, name=cfg.name, split=cfg.split,
                                    grabcut=cfg.grabcut)
            print(f"{folder}: exported {len(ann.bricks)} bricks (valid scene), {cfg.export}/dataset.json updated")
            return 0
        from annotation.ui import AnnotatorUI

        ui = AnnotatorUI(cfg.capture, dataset=cfg.dataset, annotator=cfg.annotator,
                         checkpoint=str(cfg.checkpoint) if cfg.checkpoint else None, host=cfg.host, port=cfg.port)
    except AnnotationError as e:
        raise UserError(str(e)) from None
    ui.serve_forever()
    return 0
