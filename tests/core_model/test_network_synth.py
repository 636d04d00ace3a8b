"""The painted scenes of tests.fixtures.painted are valid scenes the network can train on."""

from __future__ import annotations

from pathlib import Path

from core_model.scene import load_scene
from tests.fixtures.painted import make_dataset


def test_synthetic_scenes_are_valid(tmp_path: Path):
    root = make_dataset(tmp_path / "ds", n_scenes=2)
    for name in ("scene_0000", "scene_0001"):
        sc = load_scene(root / name)
        assert sc.num_views == 4 and len(sc.bricks) >= 2
        assert sc.mask(0).max() >= 1
