"""``neural-assembler evaluate``: thin wrapper over core_model.evaluate (metrics in docs/metrics.md)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from core_model.prediction import DEFAULT_THRESHOLD

HELP = "Score a model (or stored prediction.json files) on a dataset; prints the paper's two tables, --json writes them."


@dataclass
class Config:
    data: Path
    """Dataset folder (dataset.json + scene folders, or a folder of scene folders) or one scene folder."""
    checkpoint: Path | None = None
    """Model checkpoint (.pt); default: the bundled one of the data's library. Not used with --predictions."""
    split: str | None = None
    """Split to score; default: test when the dataset has one, else every scene."""
    json: Path | None = None
    """Also write the metrics (keys as in docs/metrics.md, percentages) to this JSON file."""
    threshold: Annotated[float | None, tyro.conf.arg(help=(
        f"View-confidence threshold (default {DEFAULT_THRESHOLD}; with --predictions: as stored, or re-posed "
        "at this value)."))] = None
    predictions: bool = False
    """Score each scene's existing prediction.json instead of running a model."""
    matching: Literal["position", "best-case"] = "position"
    """Predicted-to-true brick matching (docs/metrics.md): gated centre distance, or the best case for the classes."""
    num_views: int | None = None
    """Score the first K views of each scene only: the network sees them alone, masks and keypoints are scored in them."""
    views: str | None = None
    """Score only these views, comma-separated (e.g. 0,2); like --num-views for a chosen subset."""
    refine: bool = False
    """Refine every prediction by synthesis (docs/synthesis.md); print a row for the network alone (JSON key "network") and one for + synthesis."""
    refine_set: list[str] = dataclasses.field(default_factory=list)
    """With --refine: settings of the search as NAME=VALUE (the fields of RefineParams, docs/synthesis.md), e.g. lego_shape_radius=1.5."""
    device: str = "cpu"
    """Torch device: cpu, cuda, cuda:N, mps, or auto (cuda when available), as train."""
    progress: bool = True
    threads: int | None = None
    """Torch CPU threads (default 1, or $OMP_NUM_THREADS when set; docs/model.md, "Any machine")."""


def run(cfg: Config) -> int:
    from app.cli import UserError
    from core_model.evaluate import EvaluateError, evaluate_dataset, format_tables
    from core_model.io import atomic_write_json
    from core_model.metrics import MetricsInputError
    from core_model.predict import PredictError
    from core_model.prediction import PredictionFormatError

    if cfg.threshold is not None and not 0.0 <= cfg.threshold <= 1.0:
        raise UserError(f"--threshold: expected a value in [0, 1], got {cfg.threshold}")
    if cfg.json is not None and cfg.json.is_dir():
        raise UserError(f"{cfg.json}: --json: is a folder; give the JSON file to write")
    from app.commands.predict import _load, _refine_params, view_choice

    views = view_choice(cfg.num_views, cfg.views)
    model = None
    if not cfg.predictions:
        model = _load(cfg.checkpoint, cfg.data, cfg.split, cfg.device)
    progress = None
    if cfg.progress:
        from tqdm import tqdm

        progress = lambda it: tqdm(it, desc="evaluate", unit="scene")  # noqa: E731
    try:
        result = evaluate_dataset(cfg.data, model=model, split=cfg.split, threshold=cfg.threshold,
                                  use_predictions=cfg.predictions, progress=progress, num_views=cfg.num_views,
                                  views=views, matching=cfg.matching, refine=_refine_params(cfg.refine, cfg.refine_set))
    except (EvaluateError, PredictError, PredictionFormatError, MetricsInputError) as e:
        raise UserError(str(e)) from None
    print(format_tables(result))
    if cfg.json is not None:
        atomic_write_json(cfg.json, result)
        print(f"wrote {cfg.json}")
    return 0
