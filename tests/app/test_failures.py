"""Failures are not reported as success, output paths that are folders and bad arguments are one line,
and prediction.json mask names stay inside the scene folder (issue 15, bad input items 4-6)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from core_model.io import write_png
from core_model.prediction import PREDICTION_FILE, PredictionFormatError, load_prediction

DATA = Path(__file__).resolve().parents[2] / "sample_scenes" / "data"


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    for f in dst.glob("pred*"):
        f.unlink()
    return dst


@pytest.fixture(scope="module")
def predicted(tmp_path_factory) -> Path:
    """A bundled CLEVR sample with the prediction.json ``neural-assembler predict`` wrote (read-only here)."""
    folder = _copy(DATA / "clevr" / "scene_000000", tmp_path_factory.mktemp("fail") / "scene")
    assert main(["predict", str(folder), "--no-progress"]) == 0
    return folder


@pytest.fixture
def scene(predicted, tmp_path) -> Path:
    return Path(shutil.copytree(predicted, tmp_path / "scene"))


def _err(capsys, code, expect: int = 2) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and not re.search(r"\d+%\|", line)]  # no bars
    assert code == expect and len(lines) == 1 and "Traceback" not in err, f"exit {code}: {err[-800:]}"
    return lines[0]


def _break(scene: Path) -> None:
    d = json.loads((scene / PREDICTION_FILE).read_text())
    d["threshold"] = float("nan")  # once: infinite recursion in `view`
    (scene / PREDICTION_FILE).write_text(json.dumps(d))


def test_export_rerun_that_skips_every_scene_fails_and_writes_nothing(scene, tmp_path, capsys):
    _break(scene)
    out = tmp_path / "out.rrd"
    line = _err(capsys, main(["export-rerun", str(scene), "-o", str(out)]))
    assert "nothing to export" in line and "threshold" in line
    assert not out.exists() and not list(tmp_path.glob(".out.rrd*"))


def test_playback_of_a_broken_scene_exits_non_zero_and_keeps_the_report(predicted, tmp_path, capsys):
    data = tmp_path / "data"
    good = Path(shutil.copytree(predicted, data / "a"))
    bad = Path(shutil.copytree(predicted, data / "b"))
    _break(bad)
    report = tmp_path / "report.json"
    line = _err(capsys, main(["playback", str(data), "--out", str(report)]))
    assert "1 of 2 scene(s) could not be played" in line and "threshold" in line
    rep = json.loads(report.read_text())
    assert rep["summary"]["errors"] == 1 and [s["scene"] for s in rep["scenes"] if "error" in s] == ["b"]
    assert good.name in [s["scene"] for s in rep["scenes"] if "error" not in s]


def test_view_refuses_a_bad_checkpoint_before_serving(scene, tmp_path, capsys, monkeypatch):
    from viewers.inspector import Inspector

    monkeypatch.setattr(Inspector, "serve_forever", lambda self: pytest.fail("served with a bad checkpoint"))
    ckpt = tmp_path / "bad.pt"
    ckpt.write_text("not a checkpoint")
    assert "not a readable checkpoint" in _err(capsys, main(["view", str(scene), "--checkpoint", str(ckpt)]))


def test_evaluate_refuses_a_lego_prediction_beside_a_clevr_scene(scene, tmp_path, capsys):
    lego = _copy(DATA / "lego" / sorted(p.name for p in (DATA / "lego").iterdir() if p.is_dir())[0], tmp_path / "lego")
    assert main(["predict", str(lego), "--no-progress"]) == 0
    for f in scene.glob("pred*"):
        f.unlink()
    for f in lego.glob("pred*"):
        shutil.copy(f, scene / f.name)
    capsys.readouterr()
    line = _err(capsys, main(["evaluate", "--data", str(scene), "--predictions", "--no-progress"]))
    assert f"{scene / PREDICTION_FILE}: library: 'lego', but the scene beside it uses 'clevr'" in line


def test_prediction_mask_names_stay_inside_the_scene_folder(scene, tmp_path):
    d = json.loads((scene / PREDICTION_FILE).read_text())
    write_png(tmp_path / "outside.png", np.zeros((4, 4), np.uint8))  # a readable image: only the name is wrong
    for name in ("../outside.png", str(tmp_path / "outside.png"), "sub/../../outside.png"):
        d["masks"] = [name] * len(d["masks"])
        (scene / PREDICTION_FILE).write_text(json.dumps(d))
        with pytest.raises(PredictionFormatError, match=r"masks\[0\]: file name .* must stay inside the scene folder"):
            load_prediction(scene)


@pytest.mark.parametrize("command", ["predict", "evaluate", "export-rerun", "playback"])
def test_output_paths_that_are_folders_are_one_line(scene, tmp_path, capsys, command):
    target = tmp_path / "target"
    target.mkdir()
    argv = {
        "predict": ["predict", str(scene), "--no-progress"],
        "evaluate": ["evaluate", "--data", str(scene), "--predictions", "--json", str(target), "--no-progress"],
        "export-rerun": ["export-rerun", str(scene), "-o", str(target)],
        "playback": ["playback", str(scene), "--out", str(target)],
    }[command]
    if command == "predict":  # its output is prediction.json beside the scene
        (scene / PREDICTION_FILE).unlink()
        target = scene / PREDICTION_FILE
        target.mkdir()
    line = _err(capsys, main(argv))
    assert str(target) in line and "folder" in line
    assert target.is_dir() and not any(target.iterdir())


def test_output_folders_that_are_files_are_one_line(scene, tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("keep")
    assert "--gif: is a file" in _err(capsys, main(["playback", str(scene), "--gif", str(f), "--out", str(tmp_path / "r.json")]))
    assert "--out: is a file" in _err(capsys, main(["train", "--data", str(scene), "--out", str(f)]))
    assert f.read_text() == "keep" and not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("args,needle", [
    (["--lr", "nan"], "--lr"), (["--lr", "0"], "--lr"), (["--lr", "inf"], "--lr"), (["--batch-size", "0"], "--batch-size"),
    (["--epochs", "-1"], "--epochs"), (["--lr-decay", "nan"], "--lr-decay"), (["--max-minutes", "nan"], "--max-minutes"),
    (["--num-queries", "0"], "--num-queries"), (["--workers", "-2"], "--workers"), (["--threshold", "2"], "--threshold"),
])
def test_train_arguments_are_checked_before_anything_runs(scene, tmp_path, capsys, args, needle):
    out = tmp_path / "run"
    line = _err(capsys, main(["train", "--data", str(scene), "--out", str(out), *args]))
    assert needle in line and not out.exists()


def test_capture_cameras_dist_is_checked(tmp_path, capsys):
    from annotation.capture import CaptureError, read_cameras_json

    cam = {"image": "a.png", "K": [[500, 0, 32], [0, 500, 24], [0, 0, 1]], "world_from_camera": np.eye(4).tolist()}
    for dist in ("abc", [1, 2, 3], [float("nan")] * 5, {"k1": 0}):
        (tmp_path / "cameras.json").write_text(json.dumps({"cameras": [dict(cam, dist=dist)]}))
        with pytest.raises(CaptureError, match=r"cameras\[0\]\.dist: expected 4, 5, 8, 12 or 14"):
            read_cameras_json(tmp_path / "cameras.json")
    (tmp_path / "cameras.json").write_text(json.dumps({"cameras": [dict(cam, dist=[0.1, 0, 0, 0, 0])]}))
    cams, _ = read_cameras_json(tmp_path / "cameras.json")
    assert cams["a.png"]["dist"].tolist() == [0.1, 0, 0, 0, 0]


def test_annotation_json_with_nan_falls_back_to_the_history(predicted, tmp_path):
    from annotation.state import ANNOTATION_FILE, Annotation
    from tests.fixtures.scenes import capture_from_scene

    capture = capture_from_scene(predicted, tmp_path / "capture")
    with Annotation.open(capture) as ann:
        ann.add_brick("cube", "red")
        good = ann.snapshot()
    d = json.loads((capture / ANNOTATION_FILE).read_text())
    d["bricks"][0]["position"] = [float("nan"), 0.0, 0.0]
    (capture / ANNOTATION_FILE).write_text(json.dumps(d))
    with Annotation.open(capture) as ann:
        assert ann.snapshot() == good  # the newest history copy, not a capture that cannot be saved
        assert any("not a finite number" in m for m in ann.messages)
        ann.save()  # and it can be saved again
