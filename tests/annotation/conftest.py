"""Fixtures: a generated scene and the same scene as an unlabelled capture (labels dropped)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from core_model.scene import load_scene, save_scene


def generated_scene(root: Path, library: str = "clevr", seed: int = 3, views: int = 3, size: int = 96) -> Path:
    """A scene from the project's own generator, written to ``root/orig``."""
    if library == "clevr":
        from sample_scenes.clevr import ClevrParams, generate_clevr_scene

        r = generate_clevr_scene(np.random.default_rng(seed), ClevrParams(min_bricks=3, max_bricks=4, views=views,
                                                                          image_size=size, area=1.5))
    else:
        from sample_scenes.lego import LegoParams, generate_lego_scene

        r = generate_lego_scene(np.random.default_rng(seed), LegoParams(min_bricks=3, max_bricks=4, views=views,
                                                                        image_size=size))
    return save_scene(r.scene, root / "orig", images=r.images, masks=r.masks)


def capture_from_scene(scene_dir: Path, out: Path, depths: list | None = None) -> Path:
    """The scene's photos and cameras with the labels dropped: a capture folder to annotate."""
    from annotation.state import Annotation

    scene = load_scene(scene_dir)
    cap = copy.deepcopy(scene)
    cap.bricks, cap.edges, cap.order = [], [], []
    for c in cap.cameras:
        c.mask = None
    save_scene(cap, out, images=[scene.image(k) for k in range(scene.num_views)], depths=depths)
    with Annotation.open(out, lock=False) as ann:
        ann.save()
    return out


@pytest.fixture(scope="session")
def clevr_scene(tmp_path_factory) -> Path:
    return generated_scene(tmp_path_factory.mktemp("gen"), "clevr")


@pytest.fixture
def capture(clevr_scene, tmp_path) -> Path:
    return capture_from_scene(clevr_scene, tmp_path / "capture")
