"""Fixtures for the viewers' tests: a small dataset of synthetic scenes with noisy predictions on disk."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from core_model.prediction import save_prediction
from viewers.testing import make_scene, noisy_prediction


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_dataset(root: Path, n: int = 3, broken: bool = False) -> Path:
    """``n`` scenes (8 bricks, 4 views) with prediction.json; scene 1 has a wrong brick (3); optionally a
    broken scene folder (invalid scene.json)."""
    for i in range(n):
        s = make_scene(root / f"scene_{i:03d}", seed=i)
        save_prediction(noisy_prediction(s, seed=i, wrong=(3,) if i == 1 else ()), s.path)
    if broken:
        bad = root / "scene_broken"
        bad.mkdir(parents=True)
        (bad / "scene.json").write_text(json.dumps({"format": "neural-assembler-scene", "version": 1,
                                                    "library": "clevr", "cameras": "oops"}))
    return root


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("viewers") / "ds", n=3, broken=True)


@pytest.fixture
def inspector(dataset):
    from viewers.inspector import Inspector
    from viewers.loading import open_path

    ins = Inspector(open_path(dataset, run_model=False), port=free_port(), verbose=False)
    yield ins
    ins.stop()
