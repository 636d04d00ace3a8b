"""The shipped CPU checkpoints (CLEVR and LEGO): they load, say what they are, and predict the bundled samples well enough.

The minimum figures are set below what the checkpoint measured on the 8 bundled CLEVR sample scenes
(which are not in its training data: samples seed 0, training data seed 2026); see docs/training.md.
A broken checkpoint, loader, preprocessing or inference step falls below them.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from core_model.checkpoint import bundled_checkpoint_path, load_model
from core_model.evaluate import evaluate_dataset

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_scenes" / "data" / "clevr"

# measured on the 8 samples (50 bricks): count 87.5, shape 88, texture 76, position 74, rotation 68,
# per-step 54 (%); chance is ~17 % for shape, ~6 % for texture and ~35 % for rotation. The minimums leave
# room for other CPUs' arithmetic (one brick is 2 %, one scene 12.5 %).
MINIMUM = {"count_acc": 60.0, "shape_acc": 65.0, "texture_acc": 55.0, "pos_acc": 55.0, "rot_acc": 45.0,
           "per_step_acc": 30.0}


@pytest.fixture(scope="module")
def model():
    return load_model(None)


def test_the_shipped_file_is_small_and_self_describing(model):
    path = bundled_checkpoint_path("clevr")
    assert path.stat().st_size < 20 * 2**20
    meta = model.meta
    assert meta["library"] == "clevr" and model.library.name == "clevr"
    assert meta["data_seed"] == 2026
    assert len(meta["git_commit"]) == 40
    assert model.config.name == "small" and model.config.num_textures == 16 and model.config.pixel_cues
    assert meta["init_from"]["epoch"] == 7 and len(meta["history"]) >= 10  # the two stages of docs/training.md


@pytest.fixture(scope="module")
def result(model):
    return evaluate_dataset(SAMPLES, model=model, split="all")


@pytest.mark.parametrize("key", sorted(MINIMUM))
def test_predictions_on_the_bundled_samples_reach_the_stated_minimums(result, key):
    assert result["scenes"] == 8
    assert result[key] >= MINIMUM[key], f"{key} = {result[key]:.1f} % < {MINIMUM[key]} %"


def test_evaluate_without_checkpoint_uses_the_shipped_one(tmp_path):
    out = tmp_path / "m.json"
    run = subprocess.run([sys.executable, "-m", "app.cli", "evaluate", "--data", str(SAMPLES), "--split", "all",
                          "--json", str(out), "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    assert "Ours, this run (clevr, 8 scenes)" in run.stdout and "CLEVR-Assembly (paper)" in run.stdout
    assert out.exists()


# LEGO: measured on the 4 LEGO samples (29 bricks): shape 52, texture 59, position 31, rotation 86 (%);
# chance is ~8 % for shape and 12.5 % for texture. One brick is 3.4 %. Count is not checked: 1 of the 4
# scenes is counted right (25 %), and one scene either way is 25 points.
LEGO_SAMPLES = REPO / "sample_scenes" / "data" / "lego"
LEGO_MINIMUM = {"shape_acc": 30.0, "texture_acc": 35.0, "pos_acc": 18.0, "rot_acc": 60.0}


@pytest.fixture(scope="module")
def lego_result():
    model = load_model(None, library="lego")
    meta = model.meta
    assert bundled_checkpoint_path("lego").stat().st_size < 20 * 2**20
    assert meta["library"] == "lego" and model.library.name == "lego" and meta["data_seed"] == 2027
    assert model.config.num_shapes == 12 and model.config.num_textures == 8 and model.config.pixel_cues
    # started from the CLEVR model: only the library-sized class layers were fresh
    assert sorted(meta["init_from"]["fresh_tensors"]) == ["shape_head.classes.bias", "shape_head.classes.weight",
                                                          "texture_head.classes.bias", "texture_head.classes.weight"]
    return evaluate_dataset(LEGO_SAMPLES, model=model, split="all")


@pytest.mark.parametrize("key", sorted(LEGO_MINIMUM))
def test_the_lego_checkpoint_reaches_its_minimums_on_the_lego_samples(lego_result, key):
    assert lego_result["scenes"] == 4 and lego_result["library"] == "lego"
    assert lego_result[key] >= LEGO_MINIMUM[key], f"{key} = {lego_result[key]:.1f} % < {LEGO_MINIMUM[key]} %"
