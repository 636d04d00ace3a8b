from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

HELP = "Generate a synthetic CLEVR-Assembly or LEGO-Assembly dataset (parallel, resumable, shardable)."


@dataclass
class Config:
    out: Path
    """Output dataset folder (scene folders + dataset.json); complete scenes already there are skipped."""
    kind: Literal["clevr", "lego"] = "clevr"
    """Which generator."""
    count: int = 10
    """Number of scenes in the whole dataset (all shards together)."""
    seed: int = 0
    """Dataset seed; scene i depends only on (seed, i)."""
    workers: int = 1
    """Worker processes (0 = all cores); the output does not depend on it."""
    shard: str = "0/1"
    """I/N: generate only the scenes whose index is I modulo N."""
    splits: str = "all"
    """Generate only these splits of the COUNT-scene dataset, e.g. "val,test" (the same scenes a full run
    writes): rebuilds a held-out split without its training scenes."""
    image_size: int = 224
    """Image width and height, pixels."""
    views: int = 4
    """Cameras per scene (1..8)."""
    min_bricks: int | None = None
    """Fewest bricks per scene (default 5)."""
    max_bricks: int | None = None
    """Most bricks per scene (default 10)."""


def run(cfg: Config) -> int:
    import os

    from app.cli import UserError
    from sample_scenes.generate import generate_dataset
    from sample_scenes.stats import dataset_stats

    workers = cfg.workers or os.cpu_count() or 1
    try:
        res = generate_dataset(cfg.kind, cfg.count, cfg.out, seed=cfg.seed, workers=workers, shard=cfg.shard,
                               splits=cfg.splits,
                               image_size=cfg.image_size, views=cfg.views, min_bricks=cfg.min_bricks,
                               max_bricks=cfg.max_bricks)
    except ValueError as e:
        raise UserError(str(e)) from None
    print(f"{cfg.out}: {len(res.generated)} scene(s) generated, {len(res.skipped)} already complete")
    if res.short:
        print(res.short_warning())
    print(dataset_stats(cfg.out).table())
    return 0
