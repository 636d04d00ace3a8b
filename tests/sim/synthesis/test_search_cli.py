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


def test_refine_set_reads_each_setting_as_its_field_s_type():
    from core_model.sim.synthesis.params import RefineParams, with_settings

    p = with_settings(RefineParams(), ["lego_shape_radius=1.5", "join=false", "steps=0.3, 0.1", "max_added=5"])
    assert (p.lego_shape_radius, p.join, p.steps, p.max_added) == (1.5, False, (0.3, 0.1), 5)
    assert with_settings(RefineParams(), []) == RefineParams()
    for bad, field in (("nosuch=1", "NAME=VALUE"), ("lego_radius", "NAME=VALUE"), ("lego_radius=abc", "takes a float"),
                       ("join=maybe", "takes a bool"), ("w_float=nan", "NaN"), ("labels=opengl", "labels: expected one of"),
                       ("scale=0", "scale: expected a fraction above 0")):
        with pytest.raises(ValueError, match=field):
            with_settings(RefineParams(), [bad])


def test_refine_set_on_the_command_line(tmp_path, capsys):
    """A bad setting is refused before anything is written, naming it; --refine-set needs --refine."""
    folder = tmp_path / "scene"
    shutil.copytree(SCENE, folder)
    assert main(["evaluate", "--data", str(folder), "--refine", "--refine-set", "lego_radius=abc", "--no-progress"]) == 2
    assert "lego_radius takes a float" in capsys.readouterr().err
    assert main(["predict", str(folder), "--refine-set", "join=false", "--no-progress"]) == 2
    assert "only with --refine" in capsys.readouterr().err
    assert not (folder / "prediction.json").exists()


def test_a_wider_lego_shape_radius_tries_more_seats():
    from core_model.library import load_library
    from core_model.scene import load_scene
    from core_model.sim.synthesis.params import RefineParams
    from core_model.sim.synthesis.search import refine_prediction
    from tests.sim.synthesis.test_lego_moves import as_prediction
    from tests.sim.synthesis.test_lego_snap import SCENE as LEGO_SCENE, network_brick

    scene = load_scene(LEGO_SCENE)
    lib = load_library(scene.library)
    pred = as_prediction(scene, [network_brick(scene, lib, t) for t in range(len(scene.bricks))])
    tried = {r: [rec["moves_tried"]["shape"] for rec in refine_prediction(
        pred, scene, lib, params=RefineParams(lego_shape_radius=r)).refinement["bricks"]] for r in (1.0, 1.5)}
    assert all(b > a for a, b in zip(tried[1.0], tried[1.5]))
