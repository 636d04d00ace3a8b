"""ViT-B/16 backbone: CLIP-format weights load from a local file; missing or ill-fitting files fail clearly."""

from __future__ import annotations

import pytest
import torch

from core_model.config import preset
from core_model.network import BackboneWeightsError, NeuralAssembler
from core_model.network.backbone import VisionTransformer, ViTB16, load_clip_visual

TINY = dict(resolution=32, patch=16, width=16, layers=1, heads=2)


def _clip_file(tmp_path, vit, drop=None, reshape=None):
    """An OpenAI-CLIP-layout file: the visual tower (with its joint-embedding ``proj``) and a text tensor."""
    state = {f"visual.{k}": v.clone() for k, v in vit.state_dict().items()}
    state["visual.proj"] = torch.randn(vit.ln_post.normalized_shape[0], 8)  # CLIP's projection, ignored
    state["token_embedding.weight"] = torch.zeros(3, 4)  # a text-tower tensor, ignored
    if drop:
        del state[f"visual.{drop}"]
    if reshape:
        state[f"visual.{reshape}"] = torch.zeros(2, 2)
    p = tmp_path / "clip.pt"
    torch.save(state, p)
    return p


def test_clip_visual_weights_load(tmp_path):
    src = VisionTransformer(**TINY)
    p = _clip_file(tmp_path, src)
    dst = ViTB16(8, weights=p, **TINY)
    for k, v in src.state_dict().items():
        assert torch.equal(dst.vit.state_dict()[k], v), k
    assert dst.vit.state_dict().keys() == src.state_dict().keys() and "proj" not in dst.vit.state_dict()


def test_every_vit_parameter_gets_a_gradient():
    """DistributedDataParallel needs every parameter in the loss: CLIP's ``proj`` is not created."""
    vit = ViTB16(8, **TINY)
    f, v = vit(torch.rand(2, 3, 32, 32))
    (f.sum() + v.sum()).backward()
    assert [n for n, p in vit.named_parameters() if p.grad is None] == []


def test_missing_file(tmp_path):
    with pytest.raises(BackboneWeightsError, match="nope.pt: backbone weight file not found"):
        ViTB16(8, weights=tmp_path / "nope.pt", **TINY)


def test_missing_key_is_named(tmp_path):
    p = _clip_file(tmp_path, VisionTransformer(**TINY), drop="ln_post.weight")
    with pytest.raises(BackboneWeightsError, match=r"clip.pt: .*missing ln_post.weight"):
        load_clip_visual(VisionTransformer(**TINY), p)


def test_wrong_shape_is_named(tmp_path):
    p = _clip_file(tmp_path, VisionTransformer(**TINY), reshape="conv1.weight")
    with pytest.raises(BackboneWeightsError, match=r"clip.pt: tensor conv1.weight has shape \[2, 2\]"):
        load_clip_visual(VisionTransformer(**TINY), p)


def test_garbage_file(tmp_path):
    p = tmp_path / "junk.pt"
    p.write_bytes(b"not a model")
    with pytest.raises(BackboneWeightsError, match="junk.pt: not a torch state dict"):
        load_clip_visual(VisionTransformer(**TINY), p)


def test_paper_preset_rejects_a_small_clip_file(tmp_path):
    p = _clip_file(tmp_path, VisionTransformer(**TINY))
    cfg = preset("paper")
    assert cfg.backbone == "vit-b16" and cfg.image_size == 224 and cfg.d_model == 256 and cfg.num_queries == 16
    with pytest.raises(BackboneWeightsError, match=r"clip.pt: .*ViT-B/16"):
        NeuralAssembler(cfg, backbone_weights=p)


def test_small_backbone_refuses_weights(tmp_path):
    with pytest.raises(BackboneWeightsError, match="vit-b16 backbone only"):
        NeuralAssembler(preset("tiny"), backbone_weights=tmp_path / "x.pt")
