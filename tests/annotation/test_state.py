"""The annotation state through the Python API that the UI buttons call."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from annotation.state import ANNOTATION_FILE, HISTORY_DIR, Annotation, AnnotationError
from core_model.geometry import yaw_error
from core_model.dataset import load_dataset
from core_model.graph import check_order
from core_model.scene import load_scene
from core_model.validate import validate_scene

from tests.fixtures.scenes import capture_from_scene, generated_scene


def annotate_like(ann: Annotation, truth) -> None:
    """What an annotator does: drop each brick roughly, move it into place, turn it, snap it."""
    rng = np.random.default_rng(1)
    for b in truth.bricks:
        rough = b.position + np.array([*rng.uniform(-0.3, 0.3, 2), 0.4])
        i = ann.add_brick(b.shape, b.texture, position=rough, snap=False)
        ann.move(i, b.position - rough + [0, 0, 0.4], dyaw=b.yaw)  # still floating above its support
        ann.snap(i)
    ann.derive_graph()


def test_round_trip_reproduces_the_generated_scene(clevr_scene, tmp_path):
    truth = load_scene(clevr_scene)
    cap = capture_from_scene(clevr_scene, tmp_path / "capture")
    with Annotation.open(cap) as ann:
        annotate_like(ann, truth)
        folder = ann.export(tmp_path / "dataset", annotator="tester")
    assert validate_scene(folder) == []
    out = load_scene(folder)
    assert out.annotation["annotator"] == "tester" and "time" in out.annotation
    assert [(b.shape, b.texture) for b in out.bricks] == [(b.shape, b.texture) for b in truth.bricks]
    lib = ann.library
    for got, want in zip(out.bricks, truth.bricks):
        np.testing.assert_allclose(got.position[:2], want.position[:2], atol=1e-6)
        assert abs(got.position[2] - want.position[2]) < 0.02  # snapped onto the support (physics rests within 0.01)
        assert yaw_error(got.yaw, want.yaw, lib.shapes[want.shape].symmetry) < 1e-6
        np.testing.assert_allclose(got.keypoints, want.keypoints, atol=0.5)
        np.testing.assert_allclose(got.visible_fraction, want.visible_fraction, atol=0.08)
        np.testing.assert_allclose(got.visible_pixels, want.visible_pixels, rtol=0.1, atol=8)
    assert sorted(out.edges) == sorted(truth.edges)
    assert check_order(len(out.bricks), out.edges, out.order) is None
    for k in range(out.num_views):  # rendered masks agree with the generator's
        a, b = out.mask(k), truth.mask(k)
        inter = np.sum((a == b) & (a > 0))
        assert inter / max(np.sum((a > 0) | (b > 0)), 1) > 0.9
    ds = load_dataset(tmp_path / "dataset")
    assert ds.split("test") == ["capture"]


def test_exported_dataset_can_be_evaluated(clevr_scene, tmp_path):
    evaluate = pytest.importorskip("core_model.evaluate")
    truth = load_scene(clevr_scene)
    cap = capture_from_scene(clevr_scene, tmp_path / "capture")
    with Annotation.open(cap) as ann:
        annotate_like(ann, truth)
        ann.export(tmp_path / "dataset", annotator="tester")
    from core_model.checkpoint import CheckpointError, load_model

    try:
        model = load_model(None)
    except (CheckpointError, FileNotFoundError) as e:
        pytest.skip(f"no bundled checkpoint yet: {e}")
    result = evaluate.evaluate_dataset(tmp_path / "dataset", model=model)
    assert result["scenes"] == 1 and result["split"] == "test"
    assert all(0.0 <= result[k] <= 100.0 for k in ("count_acc", "pos_acc", "shape_acc", "texture_acc"))


def test_lego_freedoms_and_round_trip(tmp_path):
    scene_dir = generated_scene(tmp_path, "lego", seed=5)
    truth = load_scene(scene_dir)
    cap = capture_from_scene(scene_dir, tmp_path / "capture")
    with Annotation.open(cap) as ann:
        i = ann.add_brick("brick_2x4", "red", position=[0.3, 0.2, 5.0], yaw=0.3, snap=False)
        b = ann.bricks[i]
        assert b.yaw == 0.0 and b.position[0] % 1 == 0 and b.position[1] % 1 == 0  # 2x4: stud cells on the grid
        assert math.isclose((b.position[2] - 0.6) / 0.4, round((b.position[2] - 0.6) / 0.4), abs_tol=1e-9)
        ann.nudge(i, "yaw+")
        assert math.isclose(ann.bricks[i].yaw, math.pi / 2)
        assert ann.bricks[i].position[0] % 1 == 0.0  # a turned 2x4 still sits on studs
        ann.nudge(i, "x+")
        ann.remove_brick(i)
        annotate_like(ann, truth)
        out = load_scene(ann.export(tmp_path / "ds"))
    for got, want in zip(out.bricks, truth.bricks):
        np.testing.assert_allclose(got.position, want.position, atol=1e-6)
    assert sorted(out.edges) == sorted(truth.edges)


def test_undo_redo_sequences_and_reopen(capture):
    with Annotation.open(capture) as ann:
        a = ann.add_brick("cube", "red")
        ann.move(a, [1.0, 0, 0])
        b = ann.add_brick("slab", "blue", position=[1.0, 0, 3.0])
        assert ann.bricks[b].position[2] == pytest.approx(1.25)  # snapped onto the cube
        assert ann.edges == [(0, 1)] and ann.order == [0, 1]
        states = [ann.snapshot()]
        ann.nudge(b, "x+", coarse=True)
        states.append(ann.snapshot())
        ann.nudge(b, "yaw-")
        states.append(ann.snapshot())
        assert ann.undo() and ann.snapshot() == states[1]
        assert ann.undo() and ann.snapshot() == states[0]
        assert ann.redo() and ann.snapshot() == states[1]
        ann.set_texture(b, "green")  # a new change clears the redo stack
        assert not ann.redo()
        last = ann.snapshot()
        rev = ann.revision
    with Annotation.open(capture) as again:  # reopening restores the last state exactly, undo included
        assert again.snapshot() == last and again.revision == rev
        assert again.undo() and again.snapshot() == states[1]


def test_bad_operations_are_refused_and_change_nothing(capture):
    with Annotation.open(capture) as ann:
        i = ann.add_brick("cube", "red")
        before, rev = ann.snapshot(), ann.revision
        for call in (lambda: ann.set_pose(i, [np.nan, 0, 0]), lambda: ann.move(i, [0, np.inf, 0]),
                     lambda: ann.set_pose(i, yaw=float("nan")), lambda: ann.add_brick("dodecahedron", "red"),
                     lambda: ann.add_brick("cube", "plaid"), lambda: ann.set_pose(7, [0, 0, 0]),
                     lambda: ann.nudge(i, "w+"), lambda: ann.set_edges([(0, 0)])):
            with pytest.raises(AnnotationError):
                call()
        assert ann.snapshot() == before and ann.revision == rev


def test_graph_edits_refuse_cycles_and_keep_order_valid(capture):
    with Annotation.open(capture) as ann:
        a = ann.add_brick("cube", "red")
        b = ann.add_brick("cube", "blue", position=[3, 0, 0])
        c = ann.add_brick("cube", "green", position=[3, 0, 2])
        assert ann.edges == [(b, c)]
        ann.add_edge(a, b)  # by hand: b rests on a
        assert ann.edges_edited and (a, b) in ann.edges
        assert check_order(3, ann.edges, ann.order) is None
        with pytest.raises(AnnotationError, match="cycle"):
            ann.add_edge(c, a)
        with pytest.raises(AnnotationError, match="order"):
            ann.set_order([c, b, a])
        ann.set_order([a, b, c])
        ann.move(a, [0.5, 0, 0])  # hand-edited edges survive geometry changes
        assert (a, b) in ann.edges
        assert ann.derive_graph() == [(b, c)]


def test_place_by_clicks_triangulates_the_centre(capture):
    with Annotation.open(capture) as ann:
        i = ann.add_brick("cube", "red")
        target = np.array([0.7, -0.4, 0.5])
        clicks = [(k, *ann.scene.cameras[k].project(target)[0, :2]) for k in range(ann.scene.num_views)]
        residual = ann.place_by_clicks(i, clicks)
        np.testing.assert_allclose(ann.bricks[i].position, target, atol=1e-4)
        assert residual < 1e-3
        with pytest.raises(AnnotationError, match="two"):
            ann.place_by_clicks(i, clicks[:1])
        with pytest.raises(AnnotationError, match="outside"):
            ann.place_by_clicks(i, [(0, -50.0, 10.0), (1, 10.0, 10.0)])


def test_a_second_process_is_refused_by_the_lock(capture):
    with Annotation.open(capture):
        code = f"from annotation.state import Annotation; Annotation.open({str(capture)!r})"
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert r.returncode != 0 and "already being annotated" in r.stderr
    with Annotation.open(capture):  # released on close
        pass


def test_stale_lock_is_taken_over(capture):
    import socket

    (capture / ".annotation.lock").write_text(json.dumps({"pid": 2 ** 22 + 12345, "host": socket.gethostname()}))
    with Annotation.open(capture) as ann:
        assert ann.add_brick("cube", "red") == 0


def test_interrupted_save_leaves_the_previous_version_readable(capture):
    with Annotation.open(capture) as ann:
        ann.add_brick("cube", "red")
        good = ann.snapshot()
    # a child process starts a save and is killed while the new file is half written
    script = textwrap.dedent(f"""
        import os, sys, time
        import core_model.io as cio
        from annotation.state import Annotation
        ann = Annotation.open({str(capture)!r})
        real_fsync = os.fsync
        def slow_fsync(fd):
            os.write(fd, b'{{"half": ')   # garbage after a partial write
            print("IN-SAVE", flush=True)
            time.sleep(60)
        cio.os.fsync = slow_fsync
        ann.add_brick("slab", "blue", position=[3, 0, 0])
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "IN-SAVE"
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
    data = json.loads((capture / ANNOTATION_FILE).read_text())
    assert data["bricks"] == good["bricks"]
    with Annotation.open(capture) as ann:  # the killed process's lock is stale and taken over
        assert ann.snapshot() == good
        assert not ann.messages


def test_corrupt_file_falls_back_to_the_history(capture):
    with Annotation.open(capture) as ann:
        ann.add_brick("cube", "red")
        ann.add_brick("cube", "blue", position=[3, 0, 0])
        good = ann.snapshot()
    (capture / ANNOTATION_FILE).write_text("{ not json")
    with Annotation.open(capture) as ann:
        assert ann.snapshot() == good
        assert any("cannot read" in m for m in ann.messages)
    assert len(list((capture / HISTORY_DIR).glob("annotation.*.json"))) <= 10
