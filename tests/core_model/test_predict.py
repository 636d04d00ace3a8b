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


# ----------------------------------------------------------------------------- prediction.json + masks as one unit


def _saved_pair(folder):
    """(prediction.json dict, {mask name: array}) as a reader sees them now."""
    import json

    d = json.loads((folder / "prediction.json").read_text())
    return d, {n: np.asarray(m) for n, m in zip(d["masks"], load_prediction(folder).masks)}


@pytest.mark.parametrize("crash_at", ["second_mask", "json"])
def test_a_predict_killed_between_masks_and_json_leaves_the_old_pair(tmp_path, monkeypatch, crash_at):
    import core_model.prediction as prediction_mod

    folder = tmp_path / "s"
    scene = synthetic_scene(CLEVR, 4, 3, seed=7, width=40, height=40)
    save_scene(scene, folder, images=[np.zeros((40, 40, 3), np.uint8)] * 3, masks=box_masks(scene))
    scene = load_scene(folder)
    old = predict_scene(raw_from_truth(scene, CLEVR, seed=1), scene, CLEVR)
    prediction_mod.save_prediction(old, folder)
    old_json, old_masks = _saved_pair(folder)
    # the new prediction: fewer bricks and different masks, so a mixed pair would show
    raw = raw_from_truth(scene, CLEVR, seed=2)
    raw.count = 2
    new = predict_scene(raw, scene, CLEVR)
    new.masks = [np.where(m > 0, 3 - m.clip(0, 2), 0) for m in new.masks]
    real_png, real_json, writes = prediction_mod.write_png, prediction_mod.atomic_write_json, []

    def png(path, array):
        writes.append(path)
        if crash_at == "second_mask" and len(writes) == 2:
            raise KeyboardInterrupt("killed")
        return real_png(path, array)

    def json_write(path, obj):
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(prediction_mod, "write_png", png)
    if crash_at == "json":
        monkeypatch.setattr(prediction_mod, "atomic_write_json", json_write)
    with pytest.raises(KeyboardInterrupt):
        prediction_mod.save_prediction(new, folder)
    # the reader still sees the old pair, mask for mask
    got_json, got_masks = _saved_pair(folder)
    assert got_json == old_json
    assert got_masks.keys() == old_masks.keys()
    assert all(np.array_equal(got_masks[n], old_masks[n]) for n in old_masks)
    assert load_prediction(folder).num_bricks == 4
    # the next complete write pairs the new masks with the new JSON and removes every other mask file
    monkeypatch.setattr(prediction_mod, "write_png", real_png)
    monkeypatch.setattr(prediction_mod, "atomic_write_json", real_json)
    prediction_mod.save_prediction(new, folder)
    loaded = load_prediction(folder)
    assert loaded.num_bricks == 2
    assert all(np.array_equal(a, b) for a, b in zip(loaded.masks, new.masks))
    on_disk = sorted(p.name for p in folder.glob("pred_mask_*"))
    assert on_disk == sorted(_saved_pair(folder)[0]["masks"]) and len(on_disk) == 3
    assert not set(on_disk) & set(old_masks)


def test_masks_of_the_old_naming_are_replaced_and_foreign_files_kept(tmp_path):
    from core_model.io import write_png
    from core_model.prediction import save_prediction

    scene = synthetic_scene(CLEVR, 3, 2, seed=3, width=32, height=32)
    folder = tmp_path / "s"
    save_scene(scene, folder, images=[np.zeros((32, 32, 3), np.uint8)] * 2, masks=box_masks(scene))
    write_png(folder / "pred_mask_0.png", np.zeros((32, 32), np.uint8))  # written before per-write tokens
    (folder / "pred_mask_notes.png").write_bytes(b"mine")
    save_prediction(predict_scene(raw_from_truth(scene, CLEVR), scene, CLEVR), folder)
    assert not (folder / "pred_mask_0.png").exists()
    assert (folder / "pred_mask_notes.png").read_bytes() == b"mine"
    assert len(list(folder.glob("pred_mask_[0-9]_*.png"))) == 2


# ----------------------------------------------------------------------------- more bricks than queries


def test_a_scene_with_more_bricks_than_queries_is_flagged(tmp_path):
    import dataclasses
    import json

    scene = synthetic_scene(CLEVR, 5, 4, seed=9)
    raw = raw_from_truth(scene, CLEVR, extra_queries=4)  # 9 queries
    assert not predict_scene(raw, scene, CLEVR).truncated_to_queries
    raw.count = 37.2  # the count says 37: only the 9 queries can be kept
    pred = predict_scene(raw, scene, CLEVR)
    assert pred.num_bricks == 9 and pred.truncated_to_queries
    # the scene lists more bricks than the network has queries, whatever the count says
    small = dataclasses.replace(scene, bricks=scene.bricks[:3], edges=[e for e in scene.edges if max(e) < 3])
    raw3 = raw_from_truth(small, CLEVR, extra_queries=0)
    pred3 = predict_scene(raw3, scene, CLEVR)
    assert pred3.num_bricks == 3 and pred3.truncated_to_queries
    # the flag is stored, read back and survives repose
    from core_model.prediction import save_prediction

    save_scene(scene, tmp_path / "s", images=[np.zeros((64, 64, 3), np.uint8)] * 4)
    save_prediction(pred, tmp_path / "s")
    assert json.loads((tmp_path / "s" / "prediction.json").read_text())["truncated_to_queries"] is True
    assert load_prediction(tmp_path / "s").truncated_to_queries
    assert repose(pred, scene, CLEVR, 0.8).truncated_to_queries


class _CrowdedModel(_FakeModel):
    """Its count says 40 bricks; it has len(scene.bricks) + 4 queries."""

    def run(self, scene):
        raw = super().run(scene)
        raw.count = 40.0
        return raw


def test_predict_says_when_bricks_were_cut_to_the_queries(tmp_path, monkeypatch, capsys):
    import app.commands.predict as predict_cmd
    from app.cli import main

    for s in range(2):
        scene = synthetic_scene(CLEVR, 3, 4, seed=s, width=48, height=48)
        save_scene(scene, tmp_path / "ds" / f"s{s}", images=[np.zeros((48, 48, 3), np.uint8)] * 4)
    lines = []
    preds = predict_path(tmp_path / "ds", _CrowdedModel(CLEVR), warn=lines.append)
    assert all(p.truncated_to_queries and p.num_bricks == 7 for p in preds)
    assert len(lines) == 1 and "2 of 2 scene(s)" in lines[0] and "model's 7 queries" in lines[0]
    assert "s0 (count 40.0, kept 7)" in lines[0]
    lines.clear()
    predict_path(tmp_path / "ds", _FakeModel(CLEVR), warn=lines.append)
    assert lines == []
    monkeypatch.setattr(predict_cmd, "_load", lambda *a: _CrowdedModel(CLEVR))
    assert main(["predict", str(tmp_path / "ds"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "wrote 2 prediction.json" in out and "may hold more bricks than the model's 7 queries" in out
