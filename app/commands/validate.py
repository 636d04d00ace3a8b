from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

HELP = "Check a scene or dataset folder; one line per problem (file, field, what is wrong), exit 1 if any."


@dataclass
class Config:
    path: tyro.conf.Positional[Path]
    """A scene folder (with scene.json) or a dataset folder (with dataset.json)."""


def run(cfg: Config) -> int:
    from core_model.validate import validate_path

    problems = validate_path(cfg.path)
    for p in problems:
        print(p)
    if problems:
        print(f"{len(problems)} problem(s) in {cfg.path}")
        return 1
    print(f"{cfg.path}: valid")
    return 0
