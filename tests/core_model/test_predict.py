"""core_model.predict: RawOutputs built from the ground truth -> the true poses and order; fallbacks; repose."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from core_model import geometry
from core_model.bench import box_masks, raw_from_truth
from core_model.graph import is_valid_order
from core_model.library import load_library
from core_model.predict import PredictError, check_raw, label_masks, predict_path, predict_scene, repose
from core_model.prediction import load_prediction
from core_model.dataset import save_dataset_index
from core_model.scene import Brick, Scene, load_scene, save_scene
from tests.fixtures.scenes import synthetic_cameras, synthetic_scene

CLEVR = load_library("clevr")
LEGO = load_library("lego")


def _truth_of(pred, slots):
    t_of_q = {int(q): i for i, q in enumerate(slots)}
    return [t_of_q[b.query] for b in pred.bricks]


@pytest.mark.parametrize("lib", [CLEVR, LEGO], ids=["clevr", "lego"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ground_truth_outputs_give_the_true_scene(lib, seed):
    scene = synthetic_scene(lib, 8, 4, seed=seed, width=96, height=96)
    raw, slots = raw_from_truth(scene, lib, seed=seed, return_slots=True)
    pred = predict_scene(raw, scene, lib)
    assert pred.num_bricks == 8
    truth = _truth_of(pred, slots)
    assert sorted(truth) == list(range(8))
    for b, t in zip(pred.bricks, truth):
        tb = scene.bricks[t]
        assert (b.shape, b.texture) == (tb.shape, tb.texture)
        assert np.linalg.norm(b.position - tb.position) < 1e-4
        assert geometry.yaw_error(b.yaw, tb.yaw, lib.shapes[tb.shape].symmetry) < 1e-6
        assert b.views_used == [0, 1, 2, 3] and b.fallback == ""
        assert b.residual < 1e-4
    # the edges are the true edges; the order is valid for them
    assert sorted((truth[i], truth[j]) for i, j in pred.edges) == sorted(scene.edges)
    assert is_valid_order(8, scene.edges, [truth[i] for i in pred.order])


def test_noisy_keypoints_stay_close_and_lego_snaps_to_the_exact_grid_cell():
    scene = synthetic_scene(CLEVR, 8, 4, seed=5)
    raw, slots = raw_from_truth(scene, CLEVR, noise_px=1.0, seed=5, return_slots=True)
    pred = predict_scene(raw, scene, CLEVR)
    errs = [np.linalg.norm(b.position - scene.bricks[t].position) for b, t in zip(pred.bricks, _truth_of(pred, slots))]
    assert max(errs) < 0.2
    lego = synthetic_scene(LEGO, 8, 4, seed=5)
    raw, slots = raw_from_truth(lego, LEGO, noise_px=1.5, seed=5, return_slots=True)
    pred = predict_scene(raw, lego, LEGO)
    for b, t in zip(pred.bricks, _truth_of(pred, slots)):
        assert np.allclose(b.position, lego.bricks[t].position, atol=1e-9)
        assert geometry.yaw_error(b.yaw, lego.bricks[t].yaw, LEGO.shapes[b.shape].symmetry) < 1e-9
        q = round(b.yaw / (math.pi / 2))
        assert b.yaw == pytest.approx(q * math.pi / 2)  # 90-degree steps


def test_lego_yaw_vote_outvotes_one_wrong_view():
    scene = synthetic_scene(LEGO, 3, 4, seed=7)
    raw, slots = raw_from_truth(scene, LEGO, return_slots=True, confidence=np.array([[0.9, 0.9, 0.9, 0.7]] * 3))
    cam_yaws = [geometry.camera_yaw(c.world_from_camera) for c in scene.cameras]
    for i, b in enumerate(scene.bricks):
        if LEGO.shapes[b.shape].symmetry == 2:
            raw.rotation[slots[i], 3] = geometry.yaw_sincos(b.yaw + math.pi / 2, cam_yaws[3], 2)
    pred = predict_scene(raw, scene, LEGO, threshold=0.5)
    for b, t in zip(pred.bricks, _truth_of(pred, slots)):
        assert geometry.yaw_error(b.yaw, scene.bricks[t].yaw, LEGO.shapes[b.shape].symmetry) < 1e-9


def test_repose_changes_views_used_with_the_threshold():
    scene = synthetic_scene(CLEVR, 2, 4, seed=3)
    conf = np.array([[0.9, 0.7, 0.5, 0.95], [0.9, 0.7, 0.5, 0.95]])
    raw = raw_from_truth(scene, CLEVR, confidence=conf)
    pred = predict_scene(raw, scene, CLEVR, threshold=0.66)
    assert [b.views_used for b in pred.bricks] == [[0, 1, 3]] * 2
    cases = {0.4: ([0, 1, 2, 3], ""), 0.8: ([0, 3], ""), 0.92: ([0, 3], "two_most_confident"),
             0.99: ([0, 3], "two_most_confident")}
    for thr, (views, fallback) in cases.items():
        p2 = repose(pred, scene, CLEVR, thr)
        assert p2.threshold == thr
        assert all(b.views_used == views and b.fallback == fallback for b in p2.bricks), thr
        for a, b in zip(pred.bricks, p2.bricks):
            assert np.linalg.norm(a.position - b.position) < 1e-4  # exact keypoints: same point
    assert [b.views_used for b in pred.bricks] == [[0, 1, 3]] * 2  # the input is unchanged


def test_repose_from_a_saved_prediction_reproduces_predict(tmp_path):
    scene = synthetic_scene(CLEVR, 6, 4, seed=11, width=64, height=64)
    save_scene(scene, tmp_path / "s", images=[np.zeros((64, 64, 3), np.uint8)] * 4, masks=box_masks(scene))
    scene = load_scene(tmp_path / "s")
    raw = raw_from_truth(scene, CLEVR, noise_px=0.7, seed=1)
    pred = predict_scene(raw, scene, CLEVR)
    from core_model.prediction import save_prediction

    save_prediction(pred, scene.path)
    again = repose(load_prediction(scene.path), scene, CLEVR, 0.66)
    for a, b in zip(pred.bricks, again.bricks):
        assert np.allclose(a.position, b.position, atol=1e-4)
        assert a.views_used == b.views_used
        assert geometry.yaw_error(a.yaw, b.yaw, 1) < 1e-4
    assert again.order == pred.order and again.edges == pred.edges


def _single_camera_tower():
    cams = synthetic_cameras(1, width=128, height=128)
    specs = [("cube", (0.3, 0.2, 0.5)), ("slab", (0.4, 0.1, 1.25)), ("cube", (2.0, -1.0, 0.5))]
    bricks = []
    for shape, pos in specs:
        pos = np.array(pos)
        bricks.append(Brick(shape, "red", pos, geometry.quat_from_yaw(0.2), 0.2, cams[0].project(pos)[:, :2],
                            np.array([30]), np.ones(1)))
    return Scene(library="clevr", cameras=cams, bricks=bricks, edges=[(0, 1)], order=[0, 1, 2], name="one_cam")


def test_single_camera_falls_back_to_ground_and_support_planes():
    scene = _single_camera_tower()
    raw, slots = raw_from_truth(scene, CLEVR, return_slots=True)
    pred = predict_scene(raw, scene, CLEVR)
    truth = _truth_of(pred, slots)
    for b, t in zip(pred.bricks, truth):
        assert np.allclose(b.position, scene.bricks[t].position, atol=1e-6)
        assert b.views_used == [0]
        assert b.fallback == ("support_plane" if t == 1 else "ground_plane")
        assert geometry.yaw_error(b.yaw, 0.2, 4 if b.shape == "cube" else 2) < 1e-6


def test_near_parallel_rays_fall_back_to_the_ground_plane():
    # two cameras at almost the same place: their rays to a brick are near-parallel
    scene = synthetic_scene(CLEVR, 1, 2, seed=0)
    T = scene.cameras[0].world_from_camera.copy()
    T2 = geometry.look_at(T[:3, 3] + [0.05, 0, 0], (0.5, 0.5, 0.0))
    scene.cameras[1].world_from_camera = T2
    b = scene.bricks[0]
    b.keypoints = np.array([c.project(b.position)[0, :2] for c in scene.cameras])
    pred = predict_scene(raw_from_truth(scene, CLEVR), scene, CLEVR)
    pb = pred.bricks[0]
    assert pb.fallback in ("ground_plane", "support_plane")
    assert len(pb.views_used) == 1
    assert np.allclose(pb.position, b.position, atol=1e-6)  # the brick is on the ground: exact


def test_label_masks_and_predicted_masks_follow_brick_indices():
    m = np.zeros((2, 1, 4, 4), np.float32)
    m[0, 0, :2] = 0.9
    m[1, 0, 1:3] = 0.95  # overlaps row 1 and wins it
    m[1, 0, 3] = 0.4  # below 0.5: background
    lab = label_masks(m)[0]
    assert lab[:, 0].tolist() == [1, 2, 2, 0]
    assert label_masks(np.zeros((0, 2, 3, 3)))[1].shape == (3, 3)
    scene = synthetic_scene(CLEVR, 4, 2, seed=2, width=64, height=64)
    raw, slots = raw_from_truth(scene, CLEVR, return_slots=True)
    pred = predict_scene(raw, scene, CLEVR)
    truth = _truth_of(pred, slots)
    gt = box_masks(scene)
    for k in range(2):
        mapped = np.zeros_like(gt[k])
        for p, t in enumerate(truth):
            mapped[pred.masks[k] == p + 1] = t + 1
        assert np.array_equal(mapped, gt[k])


def test_count_selects_the_most_existent_queries():
    scene = synthetic_scene(CLEVR, 5, 4, seed=4)
    raw = raw_from_truth(scene, CLEVR)
    raw.count = 3.4
    pred = predict_scene(raw, scene, CLEVR)
    assert pred.num_bricks == 3 and pred.count == pytest.approx(3.4)
    assert all(b.exist == pytest.approx(0.95) for b in pred.bricks)
    raw.count = 99
    assert predict_scene(raw, scene, CLEVR).num_bricks == len(raw.exist)
    raw.count = -2
    p0 = predict_scene(raw, scene, CLEVR)
    assert p0.num_bricks == 0 and p0.order == [] and p0.edges == []


def test_bad_raw_outputs_give_one_clear_error():
    scene = synthetic_scene(CLEVR, 2, 4, seed=0)
    raw = raw_from_truth(scene, CLEVR)
    raw.keypoints = raw.keypoints[:, :3]
    with pytest.raises(PredictError, match=r"RawOutputs.keypoints: expected shape \[6, 4, 2\]"):
        check_raw(raw, scene, CLEVR)
    raw = raw_from_truth(scene, CLEVR)
    with pytest.raises(PredictError, match="RawOutputs.shape_probs"):
        predict_scene(raw, scene, LEGO)


class _FakeModel:
    """Stands in for core_model.checkpoint.LoadedModel: outputs from each scene's ground truth."""

    def __init__(self, library):
        self.library = library
        self.meta = {"name": "fake"}

    def run(self, scene):
        return raw_from_truth(scene, self.library, noise_px=0.5)


def test_predict_path_writes_prediction_json_for_a_dataset(tmp_path):
    names = []
    for s in range(2):
        scene = synthetic_scene(CLEVR, 3, 4, seed=s, width=48, height=48)
        save_scene(scene, tmp_path / "ds" / f"s{s}", images=[np.zeros((48, 48, 3), np.uint8)] * 4,
                   masks=box_masks(scene))
        names.append(f"s{s}")
    save_dataset_index(tmp_path / "ds", library="clevr", splits={"test": names})
    preds = predict_path(tmp_path / "ds", _FakeModel(CLEVR), 0.66)
    assert len(preds) == 2
    for n, p in zip(names, preds):
        loaded = load_prediction(tmp_path / "ds" / n)
        assert loaded.num_bricks == 3 and loaded.checkpoint == {"name": "fake"}
        assert "forward_s" in loaded.timing
        assert loaded.masks is not None and len(loaded.masks) == 4
        assert np.allclose(loaded.bricks[0].position, p.bricks[0].position, atol=1e-5)
    # a single scene folder works too; a library mismatch is one clear line
    assert len(predict_path(tmp_path / "ds" / "s0", _FakeModel(CLEVR))) == 1
    with pytest.raises(PredictError, match="library: scene uses 'clevr'"):
        predict_path(tmp_path / "ds", SimpleNamespace(library=LEGO, meta={}, run=None))
