from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

HELP = "Statistics of a dataset (bricks per scene, visibility, graph depth, histograms) beside the paper's."


@dataclass
class Config:
    dataset: tyro.conf.Positional[Path]
    """A dataset folder (dataset.json + scene folders)."""
    split: str = "all"
    """Which split to count (all, train, val, test)."""
    min_fraction: float = 0.1
    """A brick counts as visible in a view when at least this fraction of its silhouette shows."""


def run(cfg: Config) -> int:
    from sample_scenes.stats import dataset_stats

    print(dataset_stats(cfg.dataset, cfg.split, cfg.min_fraction).table())
    return 0
