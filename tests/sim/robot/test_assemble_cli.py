"""`neural-assembler assemble`: bad input is one line and exit 2; the report has the issue's keys."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from app.cli import main

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data"


def _err(capsys, code: int) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and not re.search(r"\d+%\|", line)]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, f"exit {code}: {err[-800:]}"
    return lines[0]


def test_bad_input_is_one_line(tmp_path, capsys):
    assert "not found" in _err(capsys, main(["assemble", str(tmp_path / "nope")]))
    (tmp_path / "empty").mkdir()
    assert "scene folders found" in _err(capsys, main(["assemble", str(tmp_path / "empty"), "--out",
                                                      str(tmp_path / "r.json")]))
    assert "--out: is a folder" in _err(capsys, main(["assemble", str(SAMPLES / "clevr"), "--out", str(tmp_path)]))
    f = tmp_path / "file"
    f.write_text("x")
    assert "--gif: is a file" in _err(capsys, main(["assemble", str(SAMPLES / "clevr"), "--gif", str(f)]))


def test_report_of_one_scene(tmp_path, capsys):
    scene = Path(shutil.copytree(SAMPLES / "clevr" / "scene_000007", tmp_path / "data" / "scene_000007"))
    out = tmp_path / "report.json"
    assert main(["assemble", str(scene.parent), "--sequence", "truth", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    entry = report["scenes"][0]
    assert {"scene", "success", "steps_ok", "steps", "first_failure", "replica"} <= set(entry)
    assert {"scenes", "step_success_rate", "scene_success_rate", "causes"} <= set(report["summary"])
    assert entry["scene"] == "scene_000007" and report["summary"]["scenes"] == 1
    assert entry["steps_ok"] == len(entry["steps"]) == 5 and entry["success"]
    assert "scenes rebuilt 100%" in capsys.readouterr().out


def test_refine_needs_the_predicted_sequence(capsys):
    line = _err(capsys, main(["assemble", str(SAMPLES / "clevr"), "--refine"]))
    assert "--refine" in line and "--sequence predicted" in line


def test_predicted_from_the_wrist_views(tmp_path, capsys):
    scene = Path(shutil.copytree(SAMPLES / "clevr" / "scene_000007", tmp_path / "data" / "scene_000007"))
    out = tmp_path / "report.json"
    assert main(["assemble", str(scene.parent), "--sequence", "predicted", "--refine", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    seen = report["scenes"][0]["perception"]
    assert seen["views_taken"] == 4 and all(v["reached"] for v in seen["views"])
    assert seen["refined"] and "network" in seen and seen["predicted"]
    assert report["scenes"][0]["num_steps"] == len(seen["predicted"])
    assert report["summary"]["prediction_per_scene_acc"] in (0.0, 100.0)
