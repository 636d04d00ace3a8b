"""``neural-assembler train``: thin wrapper over core_model.train (see docs/model.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

HELP = "Train the Neural Assembler on a dataset folder (AdamW, checkpoints each epoch, --resume, torchrun for DDP)."


@dataclass
class Config:
    data: Path
    """Dataset folder (dataset.json + scene folders) or a folder of scene folders."""
    config: str = "small"
    """Model preset: small (CPU, default) | paper (ViT-B/16, 224 px) | tiny (tests)."""
    epochs: int = 10
    batch_size: int = 8
    lr: float = 5e-4
    weight_decay: float = 1e-3
    lr_decay: float = 0.8
    """Learning rate factor applied after each epoch."""
    out: Path = Path("runs/train")
    """Run folder: last.pt (each epoch) and log.json."""
    resume: Path | None = None
    """Checkpoint to continue from; its config is used and its epoch count continues."""
    max_scenes: int | None = None
    max_minutes: float | None = None
    """Stop after this many minutes (the cut epoch is checkpointed and marked partial)."""
    train_split: str = "train"
    val_split: str = "val"
    seed: int = 0
    augment: bool = True
    workers: int = 0
    backbone_weights: Path | None = None
    """Local OpenAI-CLIP ViT-B/16 weight file (for --config paper); nothing is downloaded."""
    num_views: int | None = None
    """Ablation: views per scene (2, 3 or 4)."""
    no_consensus: bool = False
    """Ablation: without the scene consensus."""
    order_head: str | None = None
    """Ablation: gcn | lstm."""
    keep_every_epoch: bool = False
    half: bool = False
    """Store weights as float16."""
    device: str = "auto"
    progress: bool = True


def run(cfg: Config) -> int:
    from app.cli import UserError
    from core_model.checkpoint import CheckpointError
    from core_model.network import BackboneWeightsError
    from core_model.train import TrainConfig, TrainError, train

    if cfg.backbone_weights is not None and not cfg.backbone_weights.is_file():
        raise UserError(f"{cfg.backbone_weights}: --backbone-weights: file not found")
    try:
        log = train(TrainConfig(**vars(cfg)))
    except (CheckpointError, BackboneWeightsError, TrainError) as e:
        raise UserError(str(e)) from None
    last = log["epochs"][-1] if log["epochs"] else {}
    print(f"{log['status']}: {len(log['epochs'])} epoch(s), last train loss "
          f"{last.get('train', {}).get('loss', float('nan')):.4f}; checkpoint {cfg.out / 'last.pt'}")
    return 0
