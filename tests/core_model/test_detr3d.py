"""The DETR3D baseline (core_model/network/detr3d*.py): shapes, projection and masking, learning, inference.

The model runs at a tiny size on the bundled CLEVR samples (a few seconds on one thread).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from core_model import geometry
from core_model.checkpoint import LoadedModel
from core_model.config import preset
from core_model.dataset import scene_dirs
from core_model.library import load_library
from core_model.network.architectures import architecture_parts, build_network, forward_batch
from core_model.network.detr3d import DETR3D, project_points, sample_views
from core_model.network.detr3d_io import camera_tensors, detr3d_raw_outputs
from core_model.predict import predict_scene
from core_model.scene import load_scene
from tests.fixtures.scenes import SAMPLES, cameras_looking_at

LIB = load_library("clevr")


def tiny_cfg(**kw):
    return preset("detr3d", image_size=64, d_model=32, backbone_width=8, num_queries=12, dec_layers=2, nheads=2,
                  dim_feedforward=64, num_shapes=len(LIB.shapes), num_textures=len(LIB.textures), **kw)


@pytest.fixture(scope="module")
def batch():
    cfg = tiny_cfg()
    ds_cls, coll, _ = architecture_parts(cfg)
    ds = ds_cls(scene_dirs(SAMPLES / "clevr")[:4], cfg, augment=False)
    return coll([ds[i] for i in range(len(ds))], num_queries=cfg.num_queries)


def test_forward_shapes(batch):
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_network(cfg)
    assert isinstance(model, DETR3D)
    out = forward_batch(model, batch, None, None)
    b, n, k, s, t, layers = 4, cfg.num_queries, cfg.num_views, len(LIB.shapes), len(LIB.textures), cfg.dec_layers
    expect = {"exist": (b, n), "shape_logits": (b, n, s), "texture_logits": (b, n, t), "rotation": (b, n, 2),
              "position": (b, n, 3), "reference": (b, n, 3), "view_valid": (b, n, k), "edge_logits": (b, n, n),
              "aux_exist": (layers - 1, b, n), "aux_position": (layers - 1, b, n, 3), "aux_rotation": (layers - 1, b, n, 2)}
    for key, shape in expect.items():
        assert tuple(out[key].shape) == shape, key
    # Every centre lies in the workspace (sigmoid-bounded reference points).
    h, hz = cfg.workspace_half, cfg.workspace_height
    pos = out["position"]
    assert pos[..., :2].abs().max() <= h and pos[..., 2].min() >= 0 and pos[..., 2].max() <= hz
    # The offsets start at zero: the first layer's centre is the learned reference point.
    assert torch.allclose(out["aux_position"][0], out["reference"], atol=1e-5)


def ring_cameras(width=64, height=48):
    return cameras_looking_at([(8.0, 0.0, 4.0), (-8.0, 0.0, 4.0)], (0.0, 0.0, 0.0), width=width, height=height,
                              fov_deg=60.0)


def test_projection_matches_geometry_and_masks_behind_and_outside():
    cams = ring_cameras()
    tens = {k: v[None] for k, v in camera_tensors(cams).items()}
    # inside both views; beyond camera 0 on the +x axis (behind it, in front of camera 1);
    # far off to the side (in front of both cameras, outside both images)
    pts = np.array([[0.3, -0.2, 0.5], [12.0, 0.0, 4.0], [0.0, 30.0, 0.0]])
    grid, valid, depth = project_points(torch.tensor(pts, dtype=torch.float32)[None], tens["intrinsics"],
                                        tens["world_from_camera"], tens["image_wh"])
    for k, cam in enumerate(cams):
        uvz = geometry.project_with_depth(cam.K, cam.world_from_camera, pts)
        np.testing.assert_allclose(depth[0, k].numpy(), uvz[:, 2], rtol=1e-5, atol=1e-5)
        inside = (uvz[:, 2] > 0) & (uvz[:, 0] >= -0.5) & (uvz[:, 0] <= cam.width - 0.5) \
            & (uvz[:, 1] >= -0.5) & (uvz[:, 1] <= cam.height - 0.5)
        assert valid[0, k].tolist() == inside.tolist()
        g = grid[0, k, 0].numpy()  # the inside point: normalised pixel coordinates
        np.testing.assert_allclose(g, 2 * (uvz[0, :2] + 0.5) / [cam.width, cam.height] - 1, atol=1e-5)
    assert valid[0, :, 0].all()  # inside both
    assert depth[0, 0, 1] < 0 and not valid[0, 0, 1]  # behind camera 0 (it stands between the point and the scene)
    assert depth[0, 1, 1] > 0 and valid[0, 1, 1]  # in front of camera 1, in its image
    assert not valid[0, :, 2].any() and (depth[0, :, 2] > 0).all()  # in front of both, outside both images


def test_masked_views_get_no_weight():
    cams = ring_cameras()
    tens = {k: v[None] for k, v in camera_tensors(cams).items()}
    pts = torch.tensor([[[0.3, -0.2, 0.5], [12.0, 0.0, 4.0], [0.0, 30.0, 0.0]]])
    grid, valid, _ = project_points(pts, tens["intrinsics"], tens["world_from_camera"], tens["image_wh"])
    d = 3
    feats = torch.zeros(1, 2, d, 6, 8)
    feats[0, 0] = 1.0  # view 0: constant 1, view 1: constant 5
    feats[0, 1] = 5.0
    out = sample_views(feats, grid, valid)  # (1, 3, d)
    np.testing.assert_allclose(out[0, 0].numpy(), 3.0, atol=1e-5)  # mean of both views
    np.testing.assert_allclose(out[0, 1].numpy(), 5.0, atol=1e-5)  # view 0 masked: behind camera 0
    np.testing.assert_allclose(out[0, 2].numpy(), 0.0, atol=1e-6)  # valid in no view: nothing sampled


def test_one_training_step_lowers_the_loss(batch):
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_network(cfg)
    _, _, build_criterion = architecture_parts(cfg)
    crit = build_criterion(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    before = crit(forward_batch(model, batch, None, None), batch)
    opt.zero_grad()
    before["loss"].backward()
    assert all(p.grad is not None for p in model.parameters())  # no unused parameter (DDP needs that)
    opt.step()
    with torch.no_grad():
        after = crit(forward_batch(model, batch, None, None), batch)
    assert float(after["loss"]) < float(before["loss"].detach())


def test_dataset_cameras_are_the_chosen_views():
    cfg = tiny_cfg(num_views=2)
    ds_cls, _, _ = architecture_parts(cfg)
    ds = ds_cls(scene_dirs(SAMPLES / "clevr")[:3], cfg, augment=True, seed=5)
    for i in range(3):
        item = ds[i]
        scene = load_scene(ds.paths[i])
        for j in range(2):  # the keypoint targets of those views are the projections of the brick centres
            cam_k, cam_w = item["intrinsics"][j].double().numpy(), item["world_from_camera"][j].double().numpy()
            w, h = item["image_wh"][j].tolist()
            uv = geometry.project(cam_k, cam_w, item["position"].double().numpy())
            vis = item["kp_valid"][:, j].numpy()
            np.testing.assert_allclose(((uv + 0.5) / [w, h])[vis], item["keypoints"][:, j].numpy()[vis], atol=2e-3)
        for b, brick in enumerate(scene.bricks):
            sym = LIB.shapes[brick.shape].symmetry
            if sym:
                np.testing.assert_allclose(item["yaw_world"][b].numpy(), [math.sin(sym * brick.yaw), math.cos(sym * brick.yaw)],
                                           atol=1e-6)


def test_raw_outputs_give_back_the_predicted_centres_and_yaws():
    """predict_scene triangulates DETR3D's projected centres: the Prediction holds the network's 3D centres and yaws."""
    scene = load_scene(scene_dirs(SAMPLES / "clevr")[0])
    n, k = 4, scene.num_views
    shapes = list(LIB.shapes)
    box = next(i for i, s in enumerate(shapes) if LIB.shapes[s].symmetry == 4)
    pos = torch.tensor([[0.5, -1.0, 0.5], [-2.0, 1.5, 1.5], [1.0, 2.0, 0.5], [0.0, 0.0, 2.5]])
    yaw = torch.tensor([0.3, -0.6, 0.1, 0.7])
    shape_logits = torch.full((1, n, len(shapes)), -10.0)
    shape_logits[0, :, box] = 10.0
    out = {"position": pos[None], "exist": torch.tensor([[5.0, 5.0, 5.0, -5.0]]), "shape_logits": shape_logits,
           "texture_logits": torch.zeros(1, n, len(LIB.textures)),
           "rotation": torch.stack([torch.sin(4 * yaw), torch.cos(4 * yaw)], -1)[None],
           "view_valid": torch.ones(1, n, k), "edge_logits": torch.full((1, n, n), -5.0)}
    raw = detr3d_raw_outputs(out, [scene], [list(range(k))], LIB)[0]
    assert raw.count == 3 and raw.masks is None
    pred = predict_scene(raw, scene, LIB)
    assert pred.masks is None and len(pred.bricks) == 3
    for b in pred.bricks:
        np.testing.assert_allclose(b.position, pos[b.query].numpy(), atol=1e-3)
        assert geometry.yaw_error(b.yaw, float(yaw[b.query]), 4) < 1e-4


def test_loaded_model_runs_a_sample_scene():
    cfg = tiny_cfg()
    torch.manual_seed(0)
    lm = LoadedModel(model=build_network(cfg).eval(), config=cfg, meta={}, library=LIB)
    scene = load_scene(scene_dirs(SAMPLES / "clevr")[1])
    raw = lm.run(scene)
    assert np.shape(raw.keypoints) == (cfg.num_queries, scene.num_views, 2)
    pred = predict_scene(raw, scene, LIB)
    assert pred.masks is None and np.isfinite([b.position for b in pred.bricks]).all()
