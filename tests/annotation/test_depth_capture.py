"""Capture import (bad files reported, the rest usable) and RGB-D: depth fusion and ICP refinement."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

CLI = str(__import__("pathlib").Path(sys.executable).parent / "neural-assembler")

from annotation.capture import CaptureError, import_capture
from annotation.depth import fuse_depth, refine_pose_icp
from core_model.sim.render import PyBulletRenderer
from annotation.state import Annotation
from core_model.geometry import yaw_error
from core_model.io import write_png
from core_model.library import load_library
from core_model.scene import load_scene
from core_model.validate import validate_scene

from tests.fixtures.scenes import capture_from_scene


def _depth_capture(clevr_scene, tmp_path):
    """The generated scene with depth rendered from its true bricks."""
    truth = load_scene(clevr_scene)
    lib = load_library("clevr")
    r = PyBulletRenderer(lib)
    depths = [np.where(np.isfinite(d), d, 0).astype(np.float32) for d in r.render(truth.cameras, truth.bricks).depth]
    r.close()
    return truth, capture_from_scene(clevr_scene, tmp_path / "rgbd", depths=depths)


def test_icp_recovers_a_perturbed_pose(clevr_scene, tmp_path):
    truth, cap = _depth_capture(clevr_scene, tmp_path)
    with Annotation.open(cap) as ann:
        pts, cols = fuse_depth(ann.scene, voxel=0.02)
        assert len(pts) > 500 and cols.shape == pts.shape
        b = truth.bricks[0]
        i = ann.add_brick(b.shape, b.texture, position=b.position + [0.15, -0.12, 0.0], yaw=b.yaw + 0.2, snap=False)
        res = ann.refine_icp(i, pts)
        got = ann.bricks[i]
        assert np.linalg.norm(got.position - b.position) < 0.03, res
        assert yaw_error(got.yaw, b.yaw, ann.library.shapes[b.shape].symmetry) < math.radians(3)
        assert res["rmse"] < 0.03 and res["points"] > 100


def test_icp_needs_points_near_the_brick():
    lib = load_library("clevr")
    with pytest.raises(ValueError, match="depth points"):
        refine_pose_icp(np.zeros((5, 3)), lib.shapes["cube"], [0, 0, 0.5], 0.0)


def write_photos(scene_dir, folder):
    """``folder``: the scene's photos as ``shot_{k}.png`` and their cameras as ``cameras.json``; the scene."""
    scene = load_scene(scene_dir)
    folder.mkdir()
    cams = []
    for k, c in enumerate(scene.cameras):
        write_png(folder / f"shot_{k}.png", scene.image(k))
        cams.append({"image": f"shot_{k}.png", "K": c.K.tolist(), "world_from_camera": c.world_from_camera.tolist()})
    (folder / "cameras.json").write_text(json.dumps({"cameras": cams}))
    return scene


def test_import_reports_bad_files_and_keeps_the_rest(clevr_scene, tmp_path):
    src = tmp_path / "src"
    scene = write_photos(clevr_scene, src)
    (src / "shot_9.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")  # fails to decode
    np.save(src / "shot_0_depth.npy", np.full((scene.cameras[0].height, scene.cameras[0].width), 500, np.uint16))
    np.save(src / "shot_1_depth.npy", np.zeros((7, 9)))  # wrong size
    rep = import_capture(src, tmp_path / "cap", library="clevr", cameras=src / "cameras.json", depth_scale=0.01)
    assert rep.views == [f"shot_{k}.png" for k in range(scene.num_views)]
    assert len(rep.problems) == 2
    assert any("shot_9.png" in p and "cannot decode" in p for p in rep.problems)
    assert any("shot_1_depth.npy" in p and "7 rows" not in p and "9x7" in p for p in rep.problems)
    assert validate_scene(tmp_path / "cap") == []
    cap = load_scene(tmp_path / "cap")
    assert cap.bricks == [] and cap.cameras[0].depth and cap.cameras[1].depth is None
    np.testing.assert_allclose(cap.depth(0), 5.0)
    with Annotation.open(tmp_path / "cap") as ann:
        assert ann.bricks == [] and ann.revision >= 1


def test_import_command_one_line_errors(clevr_scene, tmp_path):
    src = tmp_path / "src"
    write_photos(clevr_scene, src)
    run = lambda *a: subprocess.run([CLI, "capture", "import", *map(str, a)],  # noqa: E731
                                    capture_output=True, text=True, timeout=120)
    r = run(src, "--out", tmp_path / "cap", "--library", "clevr", "--cameras", src / "cameras.json")
    assert r.returncode == 0 and "3 views" in r.stdout, r.stderr
    (src / "bad.json").write_text('{"cameras": [{"image": "shot_0.png", "K": [[1, 0], [0, 1]]}]}')
    r = run(src, "--out", tmp_path / "cap2", "--library", "clevr", "--cameras", src / "bad.json")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "bad.json" in r.stderr and "cameras[0]" in r.stderr
    with pytest.raises(CaptureError, match="cameras"):
        import_capture(src, tmp_path / "cap3", library="clevr")


def test_annotate_export_command(clevr_scene, tmp_path):
    truth = load_scene(clevr_scene)
    cap = capture_from_scene(clevr_scene, tmp_path / "cap")
    with Annotation.open(cap) as ann:
        ann.add_brick(truth.bricks[0].shape, truth.bricks[0].texture, truth.bricks[0].position)
    r = subprocess.run([CLI, "annotate", str(cap), "--export", str(tmp_path / "ds"),
                        "--annotator", "ada"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = load_scene(tmp_path / "ds" / "cap")
    assert out.annotation["annotator"] == "ada" and len(out.bricks) == 1
