"""``neural-assembler bench generate``: scenes per second, one worker and all cores, and where time goes.

Prints scenes/s with 1 worker and with ``os.cpu_count()`` workers (a fresh temporary dataset each time,
PNG writing included), and the share of generation time spent in physics (CLEVR drops and settling, and the
stand check, the step player's replay of the true sequence, also shown on its own; LEGO grid search) vs
rendering (TinyRenderer) vs the rest (visibility, scene assembly, writing).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from typing import Literal


@dataclass
class Config:
    kind: Literal["clevr", "lego", "both"] = "both"
    """Which generator to measure."""
    scenes: int = 24
    """Scenes per measurement."""
    workers: int = 0
    """Workers of the parallel measurement (0 = all cores)."""
    image_size: int = 224
    """Image width and height, pixels."""
    views: int = 4
    """Cameras per scene."""
    seed: int = 0


def measure(kind: str, scenes: int, workers: int, image_size: int = 224, views: int = 4, seed: int = 0) -> dict:
    """One timed ``generate_dataset`` run: {scenes_per_s, physics, check (the stand check, part of physics),
    render, other (shares of worker time)}."""
    from .generate import generate_dataset

    with tempfile.TemporaryDirectory(prefix="nasm-bench-") as d:
        t0 = time.perf_counter()
        res = generate_dataset(kind, scenes, d, seed=seed, workers=workers, progress=False,
                               image_size=image_size, views=views)
        wall = time.perf_counter() - t0
    busy = wall * workers
    phys, rend, check = (res.timings.get(k, 0.0) for k in ("physics", "render", "stand_check"))
    return {"kind": kind, "workers": workers, "scenes": scenes, "seconds": wall, "scenes_per_s": scenes / wall,
            "physics": phys / busy, "check": check / busy, "render": rend / busy, "other": max(0.0, 1 - (phys + rend) / busy)}


def run(cfg: Config) -> int:
    cores = cfg.workers or os.cpu_count() or 1
    kinds = ["clevr", "lego"] if cfg.kind == "both" else [cfg.kind]
    print(f"generate benchmark: {cfg.scenes} scenes, {cfg.image_size}x{cfg.image_size}, {cfg.views} views, "
          f"{os.cpu_count()} cores")
    print(f"{'kind':6} {'workers':>7} {'scenes/s':>9} {'per core':>9} {'physics':>8} {'(check)':>8} {'render':>7} "
          f"{'other':>6}")
    for kind in kinds:
        for w in sorted({1, cores}):
            m = measure(kind, cfg.scenes, w, cfg.image_size, cfg.views, cfg.seed)
            print(f"{kind:6} {w:7d} {m['scenes_per_s']:9.2f} {m['scenes_per_s'] / w:9.2f} {m['physics']:8.0%} "
                  f"{m['check']:8.0%} {m['render']:7.0%} {m['other']:6.0%}")
    return 0
