"""Fewer views, for real: --num-views / --views on predict and evaluate, LoadedModel.run(num_views=K),
training validation on the views it trains with, and --device."""

import json

import numpy as np
import pytest
import torch

from app.cli import main
from core_model import train as train_mod
from core_model.bench import box_masks, raw_from_truth
from core_model.checkpoint import CheckpointError, LoadedModel, inference_device, load_model
from core_model.config import preset
from core_model.dataset import save_dataset_index
from core_model.evaluate import EvaluateError, evaluate_dataset
from core_model.library import load_library
from core_model.metrics import per_scene_metrics
from core_model.network import NeuralAssembler
from core_model.predict import (
    PredictError, expand_prediction, parse_views, predict_path, predict_scene, resolve_views, restrict_prediction,
    scene_views,
)
from core_model.prediction import load_prediction, save_prediction
from core_model.scene import load_scene, save_scene
from tests.fixtures.painted import make_dataset
from tests.fixtures.scenes import synthetic_scene

CLEVR = load_library("clevr")
SAMPLE = "sample_scenes/data/clevr/scene_000001"


def _saved(tmp_path, name="a", seed=5):
    scene = synthetic_scene(CLEVR, 3, 4, seed=seed, width=48, height=48)
    images = [np.full((48, 48, 3), 40 * k, np.uint8) for k in range(4)]  # view k is told apart by its colour
    save_scene(scene, tmp_path / name, images=images, masks=box_masks(scene))
    return load_scene(tmp_path / name)


def _bad_views_raw(scene, bad=(2, 3)):
    """Exact outputs, except the keypoints of the views ``bad`` are 3 px off (confidence 0.9 everywhere)."""
    raw = raw_from_truth(scene, CLEVR)
    raw.keypoints[:, list(bad)] += 3.0
    return raw


class _ViewModel:
    """A model whose outputs are exact except in views 2 and 3 of the scene it is given (keypoints 3 px off)."""

    def __init__(self):
        self.library, self.meta, self.seen = CLEVR, {"name": "fake"}, []

    def run(self, scene):
        self.seen.append([c.image for c in scene.cameras])
        raw = raw_from_truth(scene, CLEVR)
        for k, cam in enumerate(scene.cameras):
            if cam.image in ("view_2.png", "view_3.png"):
                raw.keypoints[:, k] += 3.0
        return raw


@pytest.mark.parametrize("num_views,views,expect", [(None, None, [0, 1, 2, 3]), (2, None, [0, 1]),
                                                    (4, None, [0, 1, 2, 3]), (None, [2, 0], [2, 0])])
def test_resolve_views(num_views, views, expect):
    assert resolve_views(4, num_views, views) == expect


@pytest.mark.parametrize("num_views,views,message", [
    (0, None, "num_views: expected at least 1"), (5, None, "5 views asked, the scene has 4"),
    (None, [0, 0], "view 0 is named twice"), (None, [4], "view 4 does not exist"), (None, [-1], "start at 0"),
    (None, [], "at least one view"), (2, [0, 1], "give one of them"),
])
def test_resolve_views_refuses_bad_choices(num_views, views, message):
    with pytest.raises(PredictError, match=message):
        resolve_views(4, num_views, views, where="x/scene.json")


def test_parse_views():
    assert parse_views("0,2") == [0, 2] and parse_views(" 3 ") == [3]
    for bad in ("", "a", "0;2", "1.5"):
        with pytest.raises(PredictError, match="comma-separated"):
            parse_views(bad)


def test_scene_views_keeps_the_chosen_cameras_and_their_observations(tmp_path):
    scene = _saved(tmp_path)
    sub = scene_views(scene, [2, 0])
    assert sub.num_views == 2 and [c.image for c in sub.cameras] == ["view_2.png", "view_0.png"]
    assert int(sub.image(0)[0, 0, 0]) == 80 and int(sub.image(1)[0, 0, 0]) == 0  # the files of views 2 and 0
    assert np.array_equal(sub.mask(0), scene.mask(2))
    for b, bs in zip(scene.bricks, sub.bricks):
        assert np.array_equal(bs.keypoints, b.keypoints[[2, 0]]) and bs.visible_pixels.shape == (2,)
    assert scene.num_views == 4 and scene.bricks[0].keypoints.shape == (4, 2)  # the scene is unchanged
    assert scene_views(scene, [0, 1, 2, 3]) is scene


def test_triangulation_and_metrics_use_only_the_chosen_views(tmp_path):
    scene = _saved(tmp_path)
    full = predict_scene(_bad_views_raw(scene), scene, CLEVR)
    m_full = per_scene_metrics(full, scene, CLEVR)
    assert m_full["kps_mse"] > 10
    sub = scene_views(scene, [0, 1])
    raw2 = raw_from_truth(sub, CLEVR)
    pred = predict_scene(raw2, scene, CLEVR)  # 2-view outputs: the first two views, by default
    assert len(pred.bricks[0].confidence) == 2 and pred.masks is not None and len(pred.masks) == 2
    m = per_scene_metrics(pred, sub, CLEVR)
    assert m["kps_mse"] == pytest.approx(0.0, abs=1e-9) and m["per_step"]["pos"] == 1.0
    errs = [min(np.linalg.norm(b.position - t.position) for b in pred.bricks) for t in scene.bricks]
    assert max(errs) < 1e-3 and set(v for b in pred.bricks for v in b.views_used) <= {0, 1}
    # views 1 and 3, named
    raw13 = raw_from_truth(scene_views(scene, [1, 3]), CLEVR)
    pred13 = predict_scene(raw13, scene, CLEVR, views=[1, 3])
    assert per_scene_metrics(pred13, scene_views(scene, [1, 3]), CLEVR)["per_step"]["correct"] == 1.0
    with pytest.raises(PredictError, match="expected shape"):
        predict_scene(raw13, scene, CLEVR, views=[0, 1, 2])


def test_expand_and_restrict_are_inverse_and_expanded_files_load(tmp_path):
    scene = _saved(tmp_path)
    pred = predict_scene(raw_from_truth(scene_views(scene, [0, 2]), CLEVR), scene, CLEVR, views=[0, 2])
    wide = expand_prediction(pred, scene, [0, 2])
    b = wide.bricks[0]
    assert b.confidence.shape == (4,) and b.confidence[1] == 0 and b.confidence[3] == 0 and b.confidence[2] > 0
    assert set(b.views_used) <= {0, 2} and wide.checkpoint["input_views"] == [0, 2]
    assert not wide.masks[1].any() and np.array_equal(wide.masks[2], pred.masks[1])
    # the unseen views' keypoints are the projection of the predicted centre
    assert np.allclose(b.keypoints[3], scene.cameras[3].project(b.position[None])[0, :2])
    save_prediction(wide, scene.path)
    back = restrict_prediction(load_prediction(scene.path), [0, 2])
    assert np.allclose(back.bricks[0].keypoints, pred.bricks[0].keypoints, atol=1e-5)
    assert back.bricks[0].views_used == pred.bricks[0].views_used


def test_loaded_model_runs_on_a_view_subset():
    model = load_model(None, library="clevr")
    scene = load_scene(SAMPLE)
    raw = model.run(scene, num_views=2)
    assert raw.confidence.shape[1] == 2 and raw.masks.shape[1] == 2
    pred = predict_scene(raw, scene, model.library)  # check_raw used to refuse this
    assert all(len(b.confidence) == 2 and set(b.views_used) <= {0, 1} for b in pred.bricks)
    m = per_scene_metrics(pred, scene_views(scene, [0, 1]), model.library)
    assert m["num_true"] == len(scene.bricks)
    raw20 = model.run(scene, views=[2, 0])
    # the network saw views 2 and 0: the same outputs as running the 2-view scene itself
    same = model.run(scene_views(scene, [2, 0]))
    assert np.allclose(raw20.confidence, same.confidence) and np.allclose(raw20.keypoints, same.keypoints)
    with pytest.raises(PredictError, match="5 views asked"):
        model.run(scene, num_views=5)


def test_evaluate_scores_the_chosen_views_only(tmp_path):
    for i in range(2):
        _saved(tmp_path / "ds", f"s{i}", seed=10 + i)
    save_dataset_index(tmp_path / "ds", library="clevr", splits={"test": ["s0", "s1"]})
    model = _ViewModel()
    full = evaluate_dataset(tmp_path / "ds", model=model)
    assert full["num_views"] == 4 and full["views"] == [0, 1, 2, 3] and full["kps_mse"] > 10
    assert model.seen[-1] == [f"view_{k}.png" for k in range(4)]
    two = evaluate_dataset(tmp_path / "ds", model=model, num_views=2)
    assert model.seen[-1] == ["view_0.png", "view_1.png"]  # the network was fed those views only
    assert two["num_views"] == 2 and two["views"] == [0, 1] and two["kps_mse"] == pytest.approx(0, abs=1e-9)
    assert two["per_step_acc"] == 100.0 and two["per_scene"][0]["views"] == [0, 1]
    picked = evaluate_dataset(tmp_path / "ds", model=model, views=[1, 3])
    assert model.seen[-1] == ["view_1.png", "view_3.png"] and picked["views"] == [1, 3]
    with pytest.raises(PredictError, match="5 views asked"):
        evaluate_dataset(tmp_path / "ds", model=model, num_views=5)


def test_predict_with_views_writes_every_camera_and_evaluate_reads_the_subset(tmp_path):
    _saved(tmp_path / "ds", "s0")
    model = _ViewModel()
    preds = predict_path(tmp_path / "ds", model, views=[0, 1])
    assert model.seen[-1] == ["view_0.png", "view_1.png"]
    stored = load_prediction(tmp_path / "ds" / "s0")
    assert stored.checkpoint["input_views"] == [0, 1] and len(stored.bricks[0].confidence) == 4
    assert preds[0].checkpoint["name"] == "fake"
    r = evaluate_dataset(tmp_path / "ds", use_predictions=True)
    assert r["views"] == [0, 1] and r["per_step_acc"] == 100.0 and r["kps_mse"] == pytest.approx(0, abs=1e-9)
    one = evaluate_dataset(tmp_path / "ds", use_predictions=True, views=[1])  # a subset: re-posed from view 1
    assert one["views"] == [1] and one["scenes"] == 1
    with pytest.raises(EvaluateError, match="input_views: made from views \\[0, 1\\], so view 2"):
        evaluate_dataset(tmp_path / "ds", use_predictions=True, views=[0, 2])


def test_training_validation_metrics_use_the_views_it_trains_with(tmp_path, monkeypatch):
    root = make_dataset(tmp_path / "ds", n_scenes=2)
    cfg = preset("tiny")
    cfg = type(cfg).from_dict({**cfg.to_dict(), "num_views": 2})
    torch.manual_seed(0)
    model = NeuralAssembler(cfg).eval()
    seen = []
    real = LoadedModel.run_batch

    def spy(self, scenes, num_views=None, views=None):
        seen.extend(s.num_views for s in scenes)
        return real(self, scenes, num_views, views)

    monkeypatch.setattr(LoadedModel, "run_batch", spy)
    paths = [root / "scene_0000", root / "scene_0001"]
    assert load_scene(paths[0]).num_views > 2
    metrics, note = train_mod.validation_metrics(model, cfg, CLEVR, paths, 0.66, "cpu")
    assert note == "" and metrics is not None and seen == [2, 2]


@pytest.mark.parametrize("args,message", [
    (["evaluate", "--data", "{ds}", "--predictions", "--num-views", "0"], "command line: --num-views: expected at least 1"),
    (["evaluate", "--data", "{ds}", "--predictions", "--num-views", "5"], "scene.json: num_views: 5 views asked"),
    (["evaluate", "--data", "{ds}", "--predictions", "--views", "1,1"], "--views: view 1 is named twice"),
    (["evaluate", "--data", "{ds}", "--predictions", "--views", "0,7"], "views: view 7 does not exist"),
    (["evaluate", "--data", "{ds}", "--predictions", "--views", "x"], "--views: expected comma-separated"),
    (["evaluate", "--data", "{ds}", "--num-views", "2", "--views", "0"], "give one of them"),
    (["predict", "{ds}", "--num-views", "0"], "--num-views: expected at least 1"),
    (["predict", "{ds}", "--views", "0,9"], "view 9 does not exist"),
    (["predict", "{ds}", "--device", "nonsense"], "device: 'nonsense' is not a torch device"),
    (["evaluate", "--data", "{ds}", "--device", "cuda:7"], "device: cuda:7"),
])
def test_bad_view_and_device_options_give_one_line(tmp_path, capsys, args, message):
    scene = _saved(tmp_path / "ds", "s0")
    save_prediction(predict_scene(raw_from_truth(scene, CLEVR), scene, CLEVR), scene.path)
    code = main([a.format(ds=tmp_path / "ds") for a in args] + ["--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and message in err[0], err


def test_inference_device():
    assert inference_device("cpu") == "cpu"
    assert inference_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(CheckpointError, match="no CUDA GPU is available"):
            inference_device("cuda")


def test_evaluate_cli_writes_num_views(tmp_path):
    scene = _saved(tmp_path / "ds", "s0")
    save_prediction(predict_scene(raw_from_truth(scene, CLEVR), scene, CLEVR), scene.path)
    out = tmp_path / "m.json"
    assert main(["evaluate", "--data", str(tmp_path / "ds"), "--predictions", "--views", "0,2", "--json", str(out),
                 "--no-progress"]) == 0
    d = json.loads(out.read_text())
    assert d["num_views"] == 2 and d["views"] == [0, 2] and d["matching"] == "position"
