from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

HELP = "Write a copy of a scene or dataset folder whose photos differ as a real camera's do (gamma, gain, noise, blur, JPEG)."


@dataclass
class Config:
    src: tyro.conf.Positional[Path]
    """A scene folder, a dataset folder or a folder of scene folders."""
    out: Path
    """Destination folder: must not exist or be empty (perturb never overwrites)."""
    seed: int = 0
    """Seed; each photo's perturbation depends only on (seed, its path inside the source folder)."""
    strength: float = 1.0
    """Scale of the perturbation ranges (1: a plausible phone or webcam, 0: an exact copy); docs/synthesis.md."""


def run(cfg: Config) -> int:
    from core_model.photometric import perturb_folder

    record = perturb_folder(cfg.src, cfg.out, seed=cfg.seed, strength=cfg.strength)
    print(f"{cfg.out}: {len(record['photos'])} photos perturbed (seed {cfg.seed}, strength {cfg.strength}), "
          f"other files copied unchanged; what each photo got: {cfg.out}/perturbation.json")
    return 0
