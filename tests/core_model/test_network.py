"""Output shapes of every network module, keypoint decoding and the RawOutputs contract."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from core_model.checkpoint import LoadedModel
from core_model.config import preset
from core_model.library import load_library
from core_model.network import NeuralAssembler
from core_model.network.backbone import SmallCNN, ViTB16
from core_model.network.consensus import Consensus
from core_model.network.decoder import TemplateDecoder
from core_model.network.heads import (ConfidenceHead, CountHead, DenseHead, ExistHead, LibraryClassifier,
                                      ObjectConditioning, RotationHead, mask_pool)
from core_model.network.keypoints import cells_to_pixels, peak_subpixel, soft_argmax
from core_model.network.relation import LSTMOrderHead, RelationGCN
from core_model.network.templates import PointNet, TemplateEncoder, TextureCNN
from core_model.scene import load_scene

from tests.fixtures.painted import make_dataset

D = 32


def test_backbones_shapes():
    f, v = SmallCNN(D, 8)(torch.rand(3, 3, 64, 48))
    assert f.shape == (3, D, 8, 6) and v.shape == (3, D)
    f, v = SmallCNN(D, 8, global_head=False)(torch.rand(3, 3, 64, 48))
    assert f.shape == (3, D, 8, 6) and v is None  # no consensus: no global head, nothing unused
    vit = ViTB16(D, resolution=32, patch=16, width=16, layers=1, heads=2)
    f, v = vit(torch.rand(2, 3, 32, 32))
    assert f.shape == (2, D, 2, 2) and v.shape == (2, D)


def test_consensus_is_mean_of_normalised_vectors_and_can_be_switched_off():
    v = torch.tensor([[[3.0, 4.0], [0.0, 2.0]]])  # B=1, K=2, C=2
    c = Consensus(True)
    g = c(v)
    assert torch.allclose(g, torch.tensor([[0.3, 0.9]]))
    feats = torch.ones(1, 2, 2, 3, 3)
    out = c.disperse(feats, g, channel_dim=2)
    assert torch.allclose(out[0, 1, :, 0, 0], g[0] * math.sqrt(2))
    assert torch.equal(Consensus(False).disperse(feats, g, channel_dim=2), feats)


def test_templates_shapes():
    assert PointNet(D, 16)(torch.rand(6, 1024, 3)).shape == (6, D)
    assert TextureCNN(D, 8)(torch.rand(5, 3, 32, 32)).shape == (5, D)
    s, t = TemplateEncoder(D, 16, 8, 32)(torch.rand(6, 1024, 3), torch.rand(5, 3, 64, 64))
    assert s.shape == (6, D) and t.shape == (5, D)


def test_decoder_shapes_and_view_sum():
    dec = TemplateDecoder(D, num_queries=7, layers=2, nheads=2, dim_ff=64, dropout=0.0)
    f_view, f_glob = dec(torch.rand(2, 3, D, 4, 5), torch.rand(6, D), torch.rand(16, D))
    assert f_view.shape == (2, 3, 7, D) and f_glob.shape == (2, 7, D)
    assert torch.allclose(f_glob, f_view.sum(1), atol=1e-5)


def test_heads_shapes():
    b, k, n, h, w = 2, 3, 4, 5, 6
    cond = ObjectConditioning(D)(torch.rand(b, k, D, h, w), torch.rand(b, k, n, D))
    assert cond.shape == (b, k, n, D, h, w)
    assert CountHead(D)(cond).shape == (b,)
    assert LibraryClassifier(D)(torch.rand(b, n, D), torch.rand(6, D)).shape == (b, n, 6)
    heat, mask = DenseHead(D, 2)(cond.flatten(0, 2))
    assert heat.shape == mask.shape == (b * k * n, 2 * h, 2 * w)
    pooled = mask_pool(cond.flatten(0, 2), mask)
    assert pooled.shape == (b * k * n, 2 * D)
    assert RotationHead(D)(pooled).shape == (b * k * n, 2)
    conf = ConfidenceHead(D)(pooled, torch.rand(b * k * n, D))
    assert conf.shape == (b * k * n,) and bool(((conf > 0) & (conf < 1)).all())
    assert ExistHead(D)(torch.rand(b, n, D)).shape == (b, n)


@pytest.mark.parametrize("head", [RelationGCN(D, 2), LSTMOrderHead(D)])
def test_relation_heads_shapes(head):
    assert head(torch.rand(2, 5, D)).shape == (2, 5, 5)


def test_gcn_is_permutation_equivariant():
    torch.manual_seed(0)
    gcn = RelationGCN(D, 2)
    f = torch.rand(1, 5, D)
    perm = torch.tensor([3, 0, 4, 1, 2])
    a, b = gcn(f), gcn(f[:, perm])
    assert torch.allclose(a[:, perm][:, :, perm], b, atol=1e-5)


@pytest.mark.parametrize("over", [{}, {"use_consensus": False}, {"order_head": "lstm"}, {"num_views": 2}])
def test_assembler_output_shapes(over):
    cfg = preset("tiny", **over)
    lib = load_library("clevr")
    model = NeuralAssembler(cfg)
    k = cfg.num_views
    out = model(torch.rand(2, k, 3, cfg.image_size, cfg.image_size), points=torch.rand(6, 1024, 3),
                textures=torch.rand(16, 3, 32, 32))
    n, hm = cfg.num_queries, cfg.heatmap_size
    s, t = len(lib.shapes), len(lib.textures)
    expect = {"exist": (2, n), "count": (2,), "shape_logits": (2, n, s), "texture_logits": (2, n, t),
              "heatmap": (2, n, k, hm, hm), "mask": (2, n, k, hm, hm), "rotation": (2, n, k, 2),
              "confidence": (2, n, k), "edge_logits": (2, n, n)}
    assert {kk: tuple(v.shape) for kk, v in out.items()} == expect


@pytest.mark.parametrize("over", [{}, {"use_consensus": False}, {"order_head": "lstm"}, {"num_views": 2},
                                  {"pixel_cues": False}])
def test_every_parameter_gets_a_gradient(tmp_path, over):
    """DistributedDataParallel fails at its second step on a parameter outside the loss (docs/model.md)."""
    from core_model.data import SceneDataset, collate, library_tensors
    from core_model.network.criterion import build_criterion

    cfg = preset("tiny", **over)
    ds = SceneDataset(make_dataset(tmp_path / "ds", n_scenes=2), cfg, split="all")
    cfg = cfg.replace(num_shapes=len(ds.library.shapes), num_textures=len(ds.library.textures))
    model = NeuralAssembler(cfg)
    batch = collate([ds[0], ds[1]], cfg.num_queries)
    pts, tex = library_tensors(ds.library, cfg)
    build_criterion(cfg)(model(batch["images"], points=pts, textures=tex), batch)["loss"].backward()
    assert [n for n, p in model.named_parameters() if p.grad is None] == []
    assert ("backbone.global_proj.weight" in model.state_dict()) == cfg.use_consensus


def test_soft_argmax_and_subpixel_peak():
    ys, xs = torch.meshgrid(torch.arange(16.0), torch.arange(20.0), indexing="ij")
    cx, cy = 7.3, 4.6
    heat = torch.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / 2.0)
    xy, score = peak_subpixel(heat[None])
    assert abs(float(xy[0, 0]) - cx) < 0.15 and abs(float(xy[0, 1]) - cy) < 0.15
    assert 0.8 < float(score[0]) <= 1.0
    sa = soft_argmax(torch.log(heat + 1e-9) * 5)
    assert abs(float(sa[0]) - (cx + 0.5) / 20) < 0.01 and abs(float(sa[1]) - (cy + 0.5) / 16) < 0.01
    # cell -> pixel: cell (x, y) centre is pixel ((x + 0.5) W / Wh - 0.5, ...)
    px = cells_to_pixels(torch.tensor([[0.0, 15.0]]), (16, 20), (80, 64))
    assert torch.allclose(px, torch.tensor([[1.5, 61.5]]))


def test_loaded_model_run_gives_raw_outputs_in_pixels(tmp_path):
    root = make_dataset(tmp_path / "ds", n_scenes=2)
    cfg = preset("tiny")
    torch.manual_seed(0)
    model = NeuralAssembler(cfg).eval()
    lm = LoadedModel(model=model, config=cfg, meta={}, library=load_library("clevr"))
    scenes = [load_scene(root / "scene_0000"), load_scene(root / "scene_0001")]
    raws = lm.run_batch(scenes)
    n, k = cfg.num_queries, cfg.num_views
    w, h = scenes[0].cameras[0].width, scenes[0].cameras[0].height
    r = raws[0]
    assert r.exist.shape == (n,) and isinstance(r.count, float)
    assert r.shape_probs.shape == (n, 6) and np.allclose(r.shape_probs.sum(1), 1, atol=1e-5)
    assert r.texture_probs.shape == (n, 16)
    assert r.keypoints.shape == (n, k, 2) and r.keypoint_score.shape == (n, k)
    assert (r.keypoints[..., 0] >= -0.5).all() and (r.keypoints[..., 0] <= w - 0.5).all()
    assert (r.keypoints[..., 1] >= -0.5).all() and (r.keypoints[..., 1] <= h - 0.5).all()
    assert r.masks.shape == (n, k, h, w) and r.masks.min() >= 0 and r.masks.max() <= 1
    assert r.rotation.shape == (n, k, 2) and np.allclose(np.linalg.norm(r.rotation, axis=-1), 1, atol=1e-4)
    assert r.confidence.shape == (n, k) and r.edge_probs.shape == (n, n) and np.all(np.diag(r.edge_probs) == 0)
    # batch and single runs agree, and the template cache is reused
    single = lm.run(scenes[1])
    assert np.allclose(single.keypoints, raws[1].keypoints, atol=1e-3)
    assert lm._templates is not None
