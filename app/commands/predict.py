"""``neural-assembler predict``: thin wrapper over core_model.predict.predict_path (see docs/format.md)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import tyro

from core_model.prediction import DEFAULT_THRESHOLD

HELP = "Predict bricks, poses and assembly order for a scene or dataset; writes prediction.json beside each scene."


@dataclass
class Config:
    path: tyro.conf.Positional[Path]
    """A scene folder (with scene.json) or a dataset folder (with dataset.json, or holding scene folders)."""
    checkpoint: Path | None = None
    """Model checkpoint (.pt); default: the bundled one of the scenes' library."""
    threshold: float = DEFAULT_THRESHOLD
    """A view is used for a brick's pose when its confidence (predicted mask IoU) exceeds this (paper: 0.66)."""
    split: str | None = None
    """Only this split of a dataset (default: every scene)."""
    num_views: int | None = None
    """Feed the network only the first K views of each scene (poses from those alone; default: every view)."""
    views: str | None = None
    """Feed only these views, comma-separated (e.g. 0,2); the others get confidence 0 in prediction.json."""
    refine: bool = False
    """Refine each prediction by synthesis (docs/synthesis.md): prediction.json is the refined one, prediction_network.json the network's alone (docs/format.md)."""
    refine_set: list[str] = dataclasses.field(default_factory=list)
    """With --refine: settings of the search as NAME=VALUE (the fields of RefineParams, docs/synthesis.md), e.g. lego_shape_radius=1.5."""
    device: str = "cpu"
    """Torch device: cpu, cuda, cuda:N, mps, or auto (cuda when available), as train."""
    progress: bool = True
    threads: int | None = None
    """Torch CPU threads (default 1, or $OMP_NUM_THREADS when set; docs/model.md, "Any machine")."""


def run(cfg: Config) -> int:
    from app.cli import UserError
    from core_model.predict import PredictError, predict_path

    if not 0.0 <= cfg.threshold <= 1.0:
        raise UserError(f"--threshold: expected a value in [0, 1], got {cfg.threshold}")
    views = view_choice(cfg.num_views, cfg.views)
    model = _load(cfg.checkpoint, cfg.path, cfg.split, cfg.device)
    progress = None
    if cfg.progress:
        from tqdm import tqdm

        progress = lambda it: tqdm(it, desc="predict", unit="scene")  # noqa: E731
    try:
        warnings: list[str] = []
        preds = predict_path(cfg.path, model, cfg.threshold, split=cfg.split, progress=progress,
                             warn=warnings.append, num_views=cfg.num_views, views=views,
                             refine=_refine_params(cfg.refine, cfg.refine_set))
    except PredictError as e:
        raise UserError(str(e)) from None
    bricks = sum(p.num_bricks for p in preds)
    print(f"wrote {len(preds)} prediction.json file(s) under {cfg.path} ({bricks} bricks)")
    if cfg.refine:
        print(f"refined by synthesis: median {_median_s(preds):.2f} s per scene; the network's own predictions are in "
              "prediction_network.json")
    for line in warnings:
        print(line)
    return 0


def _refine_params(refine: bool, settings: list[str] = ()):
    """The search's settings for --refine (its defaults, with --refine-set's), or None."""
    from app.cli import UserError
    from core_model.sim.synthesis.params import RefineParams, with_settings

    if not refine:
        if settings:
            raise UserError("--refine-set: only with --refine")
        return None
    try:
        return with_settings(RefineParams(), list(settings))
    except ValueError as e:
        raise UserError(str(e)) from None


def _median_s(preds) -> float:
    import statistics

    return statistics.median(p.timing.get("refine_s", 0.0) for p in preds) if preds else 0.0


def view_choice(num_views: int | None, views: str | None) -> list[int] | None:
    """--views parsed and both options checked before any scene is read (a UserError with one line)."""
    from app.cli import UserError
    from core_model.predict import PredictError, check_view_choice, parse_views

    try:
        chosen = parse_views(views, "--views") if views is not None else None
        check_view_choice(num_views, chosen, "command line")
    except PredictError as e:
        raise UserError(str(e).replace("num_views", "--num-views").replace(" views:", " --views:")) from None
    return chosen


def _load(checkpoint: Path | None, data: Path, split: str | None = None, device: str = "cpu"):
    """The loaded model (default: the bundled one for the data's library), or a UserError with one line."""
    from app.cli import UserError

    if checkpoint is not None and not checkpoint.is_file():
        raise UserError(f"{checkpoint}: --checkpoint: file not found")
    try:
        from core_model.checkpoint import CheckpointError, load_model_for_data
    except ImportError as e:
        raise UserError(f"no model code available ({e})") from None
    try:
        return load_model_for_data(checkpoint, data, split, device)
    except CheckpointError as e:
        raise UserError(str(e)) from None
