"""The shipped DETR3D baseline, core_model/checkpoints/detr3d_clevr_small.pt: it loads, says what it is,
predicts a bundled sample through ``predict --checkpoint`` and is scored by ``evaluate --checkpoint``.

Minimums sit below what the file measured on the 8 bundled CLEVR samples (not in its training data:
samples seed 0, training data seed 2026); see docs/training.md, "The DETR3D baseline".
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from core_model.checkpoint import CHECKPOINTS_DIR, load_model
from core_model.evaluate import evaluate_dataset

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_scenes" / "data" / "clevr"
CHECKPOINT = CHECKPOINTS_DIR / "detr3d_clevr_small.pt"

# Measured on the 8 samples (50 bricks): count 25 (2 scenes), shape 18, texture 8, position 6, rotation 14 (%),
# Kps Mse 37.0, every scene's count within 2 of the truth. The model is weak (one epoch of the ablation
# budget, docs/training.md), so the checks are what it has learned and an untrained DETR3D (same config,
# seed 0) lacks: that one keeps all 12 queries (count off by 5-7 in every scene, Count 0, Shape 2 %) and
# its projected centres are further off (Kps Mse 49.2). One brick is 2 %, one scene 12.5 %.
MINIMUM = {"count_acc": 12.5, "shape_acc": 10.0}
MAX_COUNT_ERROR = 3
MAX_KPS_MSE = 44.0


@pytest.fixture(scope="module")
def model():
    return load_model(CHECKPOINT)


def test_the_file_is_small_weights_only_and_self_describing(model):
    assert CHECKPOINT.stat().st_size < 5 * 2**20
    assert model.config.architecture == "detr3d" and model.config.name == "detr3d"
    assert model.config.num_shapes == len(model.library.shapes) and model.config.num_textures == 16
    meta = model.meta
    assert meta["library"] == "clevr" and meta["data_seed"] == 2026 and meta["train_scenes"] == 2400
    assert len(meta["git_commit"]) == 40 and meta["epoch"] == 1
    raw = torch_load(CHECKPOINT)
    assert "optimizer" not in raw and "scheduler" not in raw


def torch_load(path: Path) -> dict:
    import torch

    return torch.load(path, map_location="cpu", weights_only=True)


def test_predict_checkpoint_on_a_bundled_sample(tmp_path):
    scene = tmp_path / "scene"
    shutil.copytree(SAMPLES / "scene_000000", scene)
    run = subprocess.run([sys.executable, "-m", "app.cli", "predict", str(scene), "--checkpoint", str(CHECKPOINT),
                          "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    pred = json.loads((scene / "prediction.json").read_text())
    assert pred["bricks"] and pred["masks"] is None  # DETR3D predicts no masks
    assert not list(scene.glob("pred_mask_*.png"))
    assert sorted(pred["order"]) == list(range(len(pred["bricks"])))
    for b in pred["bricks"]:
        assert len(b["3d_coords"]) == 3 and len(b["pixel_coords"]) == 4


@pytest.fixture(scope="module")
def result(model):
    return evaluate_dataset(SAMPLES, model=model, split="all")


def test_evaluate_scores_it_without_masks(result):
    assert result["scenes"] == 8 and result["miou"] is None


def test_it_counts_every_sample_nearly_right_and_its_centres_project_near_the_keypoints(result):
    errors = [abs(row["num_pred"] - row["num_true"]) for row in result["per_scene"]]
    assert max(errors) <= MAX_COUNT_ERROR, errors
    assert result["kps_mse"] < MAX_KPS_MSE


@pytest.mark.parametrize("key", sorted(MINIMUM))
def test_it_reaches_the_stated_minimums_on_the_bundled_samples(result, key):
    assert result[key] >= MINIMUM[key], f"{key} = {result[key]:.1f} % < {MINIMUM[key]} %"


def test_its_tables_name_it_detr3d_not_ours(result):
    from core_model.evaluate import format_tables

    assert result["architecture"] == "detr3d"
    text = format_tables(result)
    assert "DETR3D, this run (clevr, 8 scenes)" in text and "Ours, this run" not in text
