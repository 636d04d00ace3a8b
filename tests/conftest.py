"""Fixtures for every test: a tiny valid scene folder (builders live in tests/fixtures/).

The tests run the model with the CLI's default threading (:mod:`core_model.threads`: a passive OpenMP
wait policy set before torch loads, one torch thread), so they never pay the spin-waiting that made two
threads 15x slower on one machine.
"""

from __future__ import annotations

from core_model import threads as _threads

_threads.prepare_environment()  # before anything imports torch

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from core_model.scene import save_scene  # noqa: E402
from tests.fixtures.scenes import two_brick_scene


@pytest.fixture
def tiny_scene_dir(tmp_path: Path) -> Path:
    """``tmp_path/scene_0000``: :func:`tests.fixtures.scenes.two_brick_scene` with its images and masks."""
    scene, images, masks = two_brick_scene()
    return save_scene(scene, tmp_path / "scene_0000", images=images, masks=masks)


_threads.use_threads(None)
