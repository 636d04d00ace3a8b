"""core_model.evaluate and the ``evaluate`` / ``predict`` commands on a tiny dataset written with save_scene."""

import json

import numpy as np
import pytest

from app.cli import main
from core_model.bench import box_masks, raw_from_truth
from core_model.evaluate import PAPER_PER_SCENE, PAPER_PER_STEP, evaluate_dataset, format_tables
from core_model.library import load_library
from core_model.predict import predict_scene
from core_model.prediction import save_prediction
from core_model.dataset import save_dataset_index
from core_model.scene import load_scene, save_scene
from tests.fixtures.scenes import synthetic_scene

CLEVR = load_library("clevr")
KEYS = {"complete_rate", "per_scene_acc", "count_acc", "order_cr", "per_step_acc", "pos_acc", "rot_acc",
        "shape_acc", "texture_acc", "miou", "kps_mse", "edge_f1", "cca", "scenes"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """4 scenes (3 in test); predictions: exact for s0, s1 and s3, one brick with a wrong texture in s2."""
    root = tmp_path_factory.mktemp("eval") / "ds"
    names = [f"s{i}" for i in range(4)]
    for i, n in enumerate(names):
        scene = synthetic_scene(CLEVR, 3, 4, seed=20 + i, width=48, height=48)
        save_scene(scene, root / n, images=[np.zeros((48, 48, 3), np.uint8)] * 4, masks=box_masks(scene))
        scene = load_scene(root / n)
        pred = predict_scene(raw_from_truth(scene, CLEVR, seed=i), scene, CLEVR)
        if n == "s2":
            b = pred.bricks[0]
            b.texture = next(t for t in CLEVR.textures if t != b.texture)
        save_prediction(pred, root / n)
    save_dataset_index(root, library="clevr", splits={"train": ["s3"], "test": names[:3]})
    return root


def test_evaluate_stored_predictions(dataset):
    r = evaluate_dataset(dataset, use_predictions=True)
    assert r["split"] == "test" and r["scenes"] == 3 and r["source"] == "predictions"
    assert KEYS <= set(r)
    assert r["texture_acc"] == pytest.approx(100 * 8 / 9)
    assert r["per_step_acc"] == pytest.approx(100 * 8 / 9)
    assert r["pos_acc"] == r["shape_acc"] == r["count_acc"] == 100.0
    assert r["per_scene_acc"] == pytest.approx(100 * 2 / 3)
    assert r["miou"] == pytest.approx(100.0)  # the box masks are predicted exactly
    assert r["kps_mse"] == pytest.approx(0.0, abs=1e-6)
    assert sum(r["cca"]) == pytest.approx(100.0)
    assert [row["scene"] for row in r["per_scene"]] == ["s0", "s1", "s2"]
    # all scenes; and re-posed at another threshold (same code path as the inspector's slider)
    assert evaluate_dataset(dataset, use_predictions=True, split="all")["scenes"] == 4
    r2 = evaluate_dataset(dataset, use_predictions=True, threshold=0.95)
    assert r2["threshold"] == 0.95 and r2["pos_acc"] == 100.0


class _FakeModel:
    def __init__(self):
        self.library, self.meta = CLEVR, {}

    def run(self, scene):
        return raw_from_truth(scene, CLEVR, noise_px=0.3)


def test_evaluate_with_a_model(dataset):
    r = evaluate_dataset(dataset, model=_FakeModel(), split="train")
    assert r["scenes"] == 1 and r["source"] == "model" and r["threshold"] == 0.66
    assert r["per_scene_acc"] == 100.0


def test_tables_have_the_paper_layout_and_rows():
    r = {"complete_rate": 41.5, "per_scene_acc": 22.5, "count_acc": 95.5, "order_cr": 62.1, "per_step_acc": 69.2,
         "pos_acc": 79.1, "rot_acc": 84.1, "shape_acc": 91.5, "texture_acc": 93.8, "miou": None, "kps_mse": 0.78,
         "edge_f1": 0.84, "cca": [50.0, 50.0], "scenes": 2, "library": "clevr", "split": "test"}
    text = format_tables(r)
    for col in ("Complete Rate", "Per-scene Acc", "Count Acc", "Order CR", "Per-Step Acc", "Pos Acc", "Rot Acc",
                "Shape Acc", "Texture Acc", "mIoU", "Kps Mse", "F1"):
        assert col in text
    assert "CLEVR-Assembly" in text and "LEGO-Assembly" in text
    assert PAPER_PER_SCENE["CLEVR-Assembly"][-1] == ("Ours", 41.5, 22.5, 95.5, 62.1)
    assert PAPER_PER_STEP["LEGO-Assembly"][-1][1:] == (73.5, 80.4, 88.0, 91.5, 98.3, 78.5, 0.88, 0.820)
    ours = [line for line in text.splitlines() if line.startswith("Ours, this run")]
    assert len(ours) == 2
    assert ours[1].split()[-1] == "0.840" and " - " in ours[1]  # mIoU not measured


def test_evaluate_cli_prints_tables_and_writes_json(dataset, tmp_path, capsys):
    out = tmp_path / "m.json"
    code = main(["evaluate", "--data", str(dataset), "--predictions", "--json", str(out), "--no-progress"])
    text = capsys.readouterr().out
    assert code == 0
    assert "Per-scene metrics" in text and "Per-step metrics" in text and "CCA" in text
    d = json.loads(out.read_text())
    assert KEYS <= set(d) and d["scenes"] == 3
    assert d["texture_acc"] == pytest.approx(100 * 8 / 9)


@pytest.mark.parametrize("args,message", [
    (["evaluate", "--data", "{missing}", "--predictions"], "not found"),
    (["evaluate", "--data", "{ds}", "--predictions", "--split", "val"], "no split named 'val'"),
    (["evaluate", "--data", "{ds}", "--predictions", "--threshold", "1.5"], "--threshold"),
    (["evaluate", "--data", "{ds}", "--checkpoint", "{missing}"], "--checkpoint: file not found"),
    (["evaluate", "--data", "{empty}", "--predictions"], "prediction.json: file not found"),
    (["predict", "{missing}", "--checkpoint", "{missing}"], "--checkpoint: file not found"),
])
def test_bad_inputs_give_one_clear_line(dataset, tmp_path, capsys, args, message):
    empty = tmp_path / "empty"
    scene = synthetic_scene(CLEVR, 2, 4, seed=0, width=32, height=32)
    save_scene(scene, empty / "a", images=[np.zeros((32, 32, 3), np.uint8)] * 4)
    fill = {"missing": str(tmp_path / "nope"), "ds": str(dataset), "empty": str(empty)}
    code = main([a.format(**fill) for a in args] + (["--no-progress"]))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and message in err[0], err
