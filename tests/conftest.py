"""Fixtures for every test: a tiny valid scene folder (builders live in tests/fixtures/)."""

from __future__ import annotations

from pathlib import Path

import pytest

from core_model.scene import save_scene
from tests.fixtures.scenes import two_brick_scene


@pytest.fixture
def tiny_scene_dir(tmp_path: Path) -> Path:
    """``tmp_path/scene_0000``: :func:`tests.fixtures.scenes.two_brick_scene` with its images and masks."""
    scene, images, masks = two_brick_scene()
    return save_scene(scene, tmp_path / "scene_0000", images=images, masks=masks)
