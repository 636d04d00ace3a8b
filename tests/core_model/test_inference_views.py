"""A capture with more (or fewer) views than the model was trained with still gets one prediction per view."""

from __future__ import annotations

import pytest

from core_model.checkpoint import load_model, save_checkpoint
from core_model.config import preset
from core_model.network import NeuralAssembler
from core_model.predict import predict_scene
from core_model.scene import load_scene, save_scene
from tests.fixtures.scenes import two_brick_scene as make_scene


@pytest.mark.parametrize("views", [1, 6])
def test_every_view_of_the_scene_is_predicted(tmp_path, views):
    cfg = preset("tiny")
    ckpt = save_checkpoint(tmp_path / "tiny.pt", NeuralAssembler(cfg), cfg, epoch=0, meta={"library": "clevr"})
    scene, images, masks = make_scene(n_views=views, size=32)
    scene = load_scene(save_scene(scene, tmp_path / "s", images=images, masks=masks))
    model = load_model(ckpt)
    raw = model.run(scene)
    assert raw.keypoints.shape[1] == views and raw.masks.shape[1] == views
    pred = predict_scene(raw, scene, model.library)
    assert all(b.keypoints.shape == (views, 2) and b.confidence.shape == (views,) for b in pred.bricks)
