"""``neural-assembler train``: the CLI is generated from core_model.train.TrainConfig, plus --threads (docs/model.md)."""

from __future__ import annotations

from dataclasses import dataclass

from core_model.train import TrainConfig

HELP = "Train the Neural Assembler on a dataset folder (AdamW, checkpoints each epoch, --resume, torchrun for DDP)."

__all__ = ["Config", "HELP", "run"]


@dataclass
class Config(TrainConfig):
    threads: int | None = None
    """Torch CPU threads (default 1, or $OMP_NUM_THREADS when set; docs/model.md, "Any machine")."""


def run(cfg: Config) -> int:
    from app.cli import UserError
    from core_model.train import train

    if cfg.backbone_weights is not None and not cfg.backbone_weights.is_file():
        raise UserError(f"{cfg.backbone_weights}: --backbone-weights: file not found")
    log = train(cfg)
    last = log["epochs"][-1] if log["epochs"] else {}
    print(f"{log['status']}: {len(log['epochs'])} epoch(s), last train loss "
          f"{last.get('train', {}).get('loss', float('nan')):.4f}; checkpoint {cfg.out / 'last.pt'}")
    return 0
