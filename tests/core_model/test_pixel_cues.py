"""PixelCues: the pattern, orientation and silhouette statistics tell apart what they claim to, and
``train --init-from`` grows a checkpoint trained without them into a model that has them."""

from __future__ import annotations

import math

import pytest
import torch

from core_model.config import ModelConfig, preset
from core_model.network import NeuralAssembler
from core_model.network.heads import PixelCues
from core_model.train import TrainConfig, TrainError, init_from_weights, train

from tests.fixtures.painted import make_dataset

H = 64


def _cue_vectors(images: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """Raw per-view cue vectors (B, N, K, 16) before the projections (captured with an identity proj)."""
    cues = PixelCues(8)
    seen = {}
    cues.view_proj = torch.nn.Identity()
    cues.query_proj = torch.nn.Identity()
    q, v = cues(images, masks)
    b, n, k = masks.shape[:3]
    return v.view(b, n, k, PixelCues.NUM)


def _square_mask(x0, y0, x1, y1, size=16):
    m = torch.full((size, size), -12.0)
    m[y0:y1, x0:x1] = 12.0
    return m


def test_pattern_energy_and_colour_separate_striped_from_plain():
    img = torch.full((1, 1, 3, H, H), 0.4)
    img[..., 32:] = 0.4 + 0.3 * (torch.arange(32) % 4 < 2).float()  # right half: vertical stripes
    masks = torch.stack([_square_mask(1, 1, 7, 15), _square_mask(9, 1, 15, 15)])[None, :, None]  # (1, 2, 1, 16, 16)
    v = _cue_vectors(img, masks)[0, :, 0]
    plain, striped = v[0], v[1]
    assert striped[3:6].mean() > plain[3:6].mean() + 0.3  # colour spread
    assert striped[6] > plain[6] + 0.5  # Laplacian energy
    assert plain[0:3].tolist() == pytest.approx([0.4 * 2 - 1] * 3, abs=1e-3)


def test_edge_orientation_flips_between_horizontal_and_vertical_stripes():
    y, x = torch.meshgrid(torch.arange(H), torch.arange(H), indexing="ij")
    vert = (x % 8 < 4).float().expand(1, 1, 3, H, H)  # edges along y: gradient along x
    horiz = (y % 8 < 4).float().expand(1, 1, 3, H, H)
    mask = _square_mask(2, 2, 14, 14)[None, None, None]
    cv = _cue_vectors(vert, mask)[0, 0, 0]
    ch = _cue_vectors(horiz, mask)[0, 0, 0]
    # orient = |g|-weighted (cos 2t, sin 2t, cos 4t, sin 4t) of the gradient angle t
    assert cv[8] > 0.9 and ch[8] < -0.9
    assert cv[10] > 0.9 and ch[10] > 0.9  # 4t cannot tell 0 from 90 degrees (a cube's symmetry)
    diag = ((x + y) % 8 < 4).float().expand(1, 1, 3, H, H)
    cd = _cue_vectors(diag, mask)[0, 0, 0]
    assert abs(cd[8]) < 0.2 and abs(cd[9]) > 0.7 and cd[10] < -0.7


def test_silhouette_moments_give_elongation_and_axis():
    img = torch.rand(1, 1, 3, H, H)
    wide = _square_mask(2, 6, 14, 9)[None, None, None]
    tall = _square_mask(6, 2, 9, 14)[None, None, None]
    vw, vt = _cue_vectors(img, wide)[0, 0, 0], _cue_vectors(img, tall)[0, 0, 0]
    assert vw[12] > 0.8 and vt[12] < -0.8  # (cxx - cyy) / (cxx + cyy)
    assert abs(vw[13]) < 0.1
    assert float(vw[15]) == pytest.approx(float(vt[15]), abs=0.05)  # same area


def test_fresh_cues_are_a_no_op_and_init_from_copies_the_rest():
    torch.manual_seed(0)
    old_cfg = preset("tiny").replace(pixel_cues=False, num_shapes=6, num_textures=16)
    old = NeuralAssembler(old_cfg).eval()
    new = NeuralAssembler(old_cfg.replace(pixel_cues=True)).eval()
    fresh = init_from_weights(new, old.state_dict())
    assert fresh and all(k.startswith("cues.") for k in fresh)
    imgs = torch.rand(1, 4, 3, 64, 64)
    pts, tex = torch.rand(6, 64, 3), torch.rand(16, 3, 32, 32)
    with torch.no_grad():
        a, b = old(imgs, points=pts, textures=tex), new(imgs, points=pts, textures=tex)
    for key in ("shape_logits", "texture_logits", "rotation", "mask"):
        assert torch.allclose(a[key], b[key], atol=1e-5), key


def test_old_configs_without_the_field_load_without_cues():
    d = preset("tiny").to_dict()
    del d["pixel_cues"]
    assert ModelConfig.from_dict(d).pixel_cues is False
    assert NeuralAssembler(ModelConfig.from_dict(d)).cues is None
    assert all(preset(name).pixel_cues for name in ("small", "tiny", "paper"))


def test_train_init_from_and_head_weight(tmp_path):
    data = make_dataset(tmp_path / "ds", n_scenes=2)
    first = tmp_path / "old"
    old = train(TrainConfig(data=data, config="tiny", epochs=1, batch_size=2, out=first, progress=False,
                            max_val_scenes=1, no_pixel_cues=True))
    assert old["model_config"]["pixel_cues"] is False
    log = train(TrainConfig(data=data, config="tiny", epochs=1, batch_size=2, out=tmp_path / "new", progress=False,
                            init_from=first / "model.pt", head_weight=0.3, lr=1e-4, max_val_scenes=1))
    info = log["meta"]["init_from"]
    assert info["epoch"] == 1 and len(info["history"]) == 1
    assert info["fresh_tensors"] and all(k.startswith("cues.") for k in info["fresh_tensors"])
    assert log["model_config"]["pixel_cues"] is True
    assert log["model_config"]["gamma_texture"] == 0.3 and log["model_config"]["gamma_rotation"] == 0.3
    assert [e["epoch"] for e in log["epochs"]] == [1] and log["epochs"][0]["lr"] == pytest.approx(1e-4)
    with pytest.raises(TrainError, match="not both"):
        train(TrainConfig(data=data, config="tiny", out=tmp_path / "x", resume=first / "last.pt",
                          init_from=first / "model.pt", progress=False))
    with pytest.raises(TrainError, match="head-weight"):
        train(TrainConfig(data=data, config="tiny", out=tmp_path / "y", head_weight=math.nan, progress=False))
