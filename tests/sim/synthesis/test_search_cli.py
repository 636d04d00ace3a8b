"""``predict --refine`` and ``evaluate --refine`` on a bundled scene with the bundled checkpoint."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from app.cli import main
from core_model.prediction import PREDICTION_NETWORK_FILE, load_prediction

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000003"


@pytest.fixture(scope="module")
def refined_scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("refine") / "scene"
    shutil.copytree(SCENE, folder)
    assert main(["predict", str(folder), "--refine", "--no-progress"]) == 0
    return folder


def test_predict_refine_writes_both_predictions(refined_scene, capsys):
    ref, net = load_prediction(refined_scene), load_prediction(refined_scene / PREDICTION_NETWORK_FILE)
    r = ref.refinement
    assert r is not None and net.refinement is None
    assert len(r["bricks"]) == len(ref.bricks)
    assert len(net.bricks) - len(r["removed"]) + len(r["added"]) == len(ref.bricks)
    assert {rec["source"] for rec in r["bricks"] if rec["source"] >= 0} <= set(range(len(net.bricks)))
    assert ref.timing["refine_s"] == pytest.approx(r["seconds"]) and ref.timing["forward_s"] == net.timing["forward_s"]
    assert ref.checkpoint == net.checkpoint
    assert len(list(refined_scene.glob("pred_network_mask_*.png"))) == len(net.masks)


def test_predict_without_refine_removes_the_stale_network_copy(refined_scene, tmp_path):
    folder = tmp_path / "scene"
    shutil.copytree(refined_scene, folder)
    assert main(["predict", str(folder), "--no-progress"]) == 0
    assert not (folder / PREDICTION_NETWORK_FILE).exists() and not list(folder.glob("pred_network_mask_*"))
    assert load_prediction(folder).refinement is None


def test_evaluate_refine_prints_both_rows(tmp_path, capsys):
    folder = tmp_path / "scene"
    shutil.copytree(SCENE, folder)
    out = tmp_path / "m.json"
    assert main(["evaluate", "--data", str(folder), "--refine", "--no-progress", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.count("network alone") == 2 and text.count("+ synthesis") == 2  # both tables
    d = json.loads(out.read_text())
    assert set(d["network"]) >= {"per_scene_acc", "per_step_acc", "count_acc", "complete_rate"}
    assert d["per_step_acc"] is not None and d["refine_s_median"] > 0
    assert "refinement by synthesis: median" in text


def test_evaluate_refine_with_stored_predictions_is_one_line(tmp_path, capsys):
    assert main(["evaluate", "--data", str(SCENE), "--refine", "--predictions", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--refine" in err[0] and "--predictions" in err[0]
