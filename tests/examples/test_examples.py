"""Every numbered example in examples/ runs: servers answer HTTP and stop cleanly on SIGTERM; the others
write what they say, with small arguments, into tmp_path (the bundled data is never written to)."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from tests.fixtures.scenes import REPO, SAMPLES
from tests.fixtures.viser import free_port, wait_http, wait_until

EXAMPLES = REPO / "examples"
SERVERS = {  # example -> extra arguments (tmp_path is the working directory)
    "02_inspect": [],
    "03_dataset_browser": [],
    "06_annotate_capture": ["--work", "work"],
    "10_robot_tab": ["--speed", "8"],  # the Robot tab building while the server answers and while SIGTERM stops it
}


@pytest.fixture(autouse=True)
def bundled_data_untouched():
    """No example writes into the bundled samples (a cached prediction.json there would change what the
    other tests and the demo read)."""
    before = sorted(p.relative_to(SAMPLES) for p in SAMPLES.rglob("*"))
    yield
    assert sorted(p.relative_to(SAMPLES) for p in SAMPLES.rglob("*")) == before


def load(name: str):
    """The example module ``examples/NAME.py`` (its main() not run)."""
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_examples_are_numbered_and_documented():
    files = sorted(EXAMPLES.glob("*.py"))
    assert [f.name[:3] for f in files] == [f"{i:02d}_" for i in range(1, len(files) + 1)] and len(files) >= 7
    for f in files:
        text = f.read_text()
        assert text.startswith('"""') and "def main(" in text and "tyro.cli(main)" in text, f.name
        assert f.stem in SERVERS or "--port" not in text, f"{f.name}: a server example must be listed in SERVERS"
    assert {f"{n}.py" for n in SERVERS} <= {f.name for f in files}


@pytest.mark.parametrize("name", sorted(SERVERS))
def test_server_example_answers_and_stops_cleanly(name, tmp_path):
    """Started on a free port: it says it serves ("Ctrl+C to stop", printed once SIGTERM is handled), answers
    HTTP on 127.0.0.1, and a SIGTERM ends it with exit 0 and no traceback."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(EXAMPLES / f"{name}.py"), "--port", str(port), *SERVERS[name]],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        wait_until(lambda: any("Ctrl+C" in ln for ln in lines) or proc.poll() is not None, timeout_s=180,
                   what=f"{name} serving")
        assert proc.poll() is None, "".join(lines)
        assert wait_http(f"http://127.0.0.1:{port}", timeout_s=30, alive=lambda: proc.poll() is None) == 200
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=10)
    out = "".join(lines)
    assert proc.returncode == 0, out
    assert "Traceback" not in out and "stopping" in out and f"127.0.0.1:{port}" in out, out


def test_01_predict_writes_a_prediction(tmp_path, capsys):
    from core_model.prediction import load_prediction

    load("01_predict_scene").main(scene=SAMPLES / "clevr" / "scene_000001", out=tmp_path / "pred")
    pred = load_prediction(tmp_path / "pred" / "prediction.json")
    assert pred.num_bricks > 0 and sorted(pred.order) == list(range(pred.num_bricks))
    out = capsys.readouterr().out
    assert "per-step accuracy" in out and "wrote" in out


def test_04_rerun_export_writes_a_recording(tmp_path):
    out = tmp_path / "scene.rrd"
    load("04_rerun_export").main(path=SAMPLES / "clevr" / "scene_000000", out=out)
    assert out.stat().st_size > 10_000  # photos, masks, meshes of one scene


def test_05_headless_playback_reports_the_true_sequence_standing(tmp_path):
    out = tmp_path / "playback.json"
    load("05_headless_playback").main(path=SAMPLES / "clevr" / "scene_000000", out=out)
    report = json.loads(out.read_text())
    assert [s["scene"] for s in report["scenes"]] == ["scene_000000"]
    assert report["scenes"][0]["stable"] and report["summary"]["sequence"] == "truth"


def test_06_builds_the_capture_with_the_capture_import(tmp_path):
    """The part of 06 before the server: photos + cameras.json -> import_capture -> an unlabelled capture."""
    from annotation.capture import import_capture
    from core_model.scene import load_scene

    scene = SAMPLES / "lego" / "scene_000000"
    photos = load("06_annotate_capture").photos_and_cameras(scene, tmp_path)
    report = import_capture(photos, tmp_path / "capture", library="lego", cameras=tmp_path / "cameras.json")
    cap, src = load_scene(tmp_path / "capture"), load_scene(scene)
    assert report.problems == [] and cap.num_views == src.num_views and not cap.bricks
    for a, b in zip(cap.cameras, src.cameras):
        assert (a.K == b.K).all() and abs(a.world_from_camera - b.world_from_camera).max() < 1e-9
    assert (cap.image(0) == src.image(0)).all()


def test_07_generate_writes_a_valid_dataset(tmp_path, capsys):
    from core_model.validate import validate_path

    load("07_generate_scene").main(library="clevr", count=1, out=tmp_path / "gen", seed=3)
    assert validate_path(tmp_path / "gen") == []
    assert (tmp_path / "gen" / "dataset.json").exists() and "valid" in capsys.readouterr().out


def test_08_refine_writes_both_predictions_and_reports_the_changes(tmp_path, capsys):
    """The network's prediction and the refined one (with its refinement record) land in OUT, and what is
    printed is that record: every brick's change list and the costs before -> after."""
    from core_model.prediction import PREDICTION_NETWORK_FILE, load_prediction

    load("08_refine_by_synthesis").main(scene=SAMPLES / "clevr" / "scene_000000", out=tmp_path / "pred")
    net = load_prediction(tmp_path / "pred" / PREDICTION_NETWORK_FILE)
    ref = load_prediction(tmp_path / "pred" / "prediction.json")
    rec = ref.refinement
    assert net.refinement is None and rec is not None and len(rec["bricks"]) == ref.num_bricks > 0
    assert sorted(ref.order) == list(range(ref.num_bricks))
    assert {b["source"] for b in rec["bricks"] if b["source"] >= 0} <= set(range(net.num_bricks))
    out = capsys.readouterr().out
    assert f"cost {rec['score_before']:.1f} -> {rec['score_after']:.1f}" in out
    for k, b in enumerate(rec["bricks"]):
        assert f"brick {k} " in out and (", ".join(b["changed"]) or "unchanged") in out
    assert "network  complete rate" in out and "refined  complete rate" in out and "wrote" in out


def test_09_robot_builds_the_true_sequence_and_reports_each_step(tmp_path, capsys):
    """The Panda builds a bundled scene from its true instructions: one verdict line per step, the replica's
    verdict, and the report (as ``assemble`` writes it) in OUT."""
    out = tmp_path / "robot.json"
    load("09_robot_cell").main(scene=SAMPLES / "clevr" / "scene_000007", out=out)
    report = json.loads(out.read_text())
    (r,) = report["scenes"]
    assert r["scene"] == "scene_000007" and report["summary"]["sequence"] == "truth"
    assert r["num_steps"] == r["num_target"] == len(r["steps"]) > 0 and r["replica"]["built"] > 0
    printed = capsys.readouterr().out
    for s in r["steps"]:
        assert s["message"] in printed
    assert "replica:" in printed and f"wrote {out}" in printed


def test_10_robot_tab_builds_the_scene_step_by_step():
    """10's inspector, as served: its Robot tab builds the scene's true instructions at the chosen speed with
    no click, shows the verdict of the step it executed, and stop() (what SIGTERM runs) closes its cell."""
    from core_model.scene import load_scene
    from core_model.sim.player import truth_sequence

    scene = SAMPLES / "clevr" / "scene_000007"
    inspector = load("10_robot_tab").start(scene, free_port(), speed=8.0)
    robot = inspector.robot
    try:
        assert robot.gui_speed.value == 8.0 and robot.gui_sequence.value == "truth"
        wait_until(lambda: robot.cell is not None and len(robot.cell.verdicts) >= 1 or bool(robot.error),
                   timeout_s=120, what="the Robot tab's first step")
        robot.pause()
        robot.wait()
        assert not robot.error
        truth = truth_sequence(load_scene(scene))
        assert [(it.shape, it.texture) for it in robot.cell.items] == [(it.shape, it.texture) for it in truth]
        done = robot.cell.verdicts
        assert 1 <= robot.step == len(done) <= len(truth) and done[-1].message() in robot.gui_verdict.content
    finally:
        inspector.stop()
    assert robot.cell is None
