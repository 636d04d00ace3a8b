"""Calibration on synthetic views of a ChArUco board that OpenCV draws, warped onto the ground plane.

Tolerances (6 views, 640 x 480, board 280 x 200 mm, cameras 0.38-0.50 m away, 24 corners each):
focal lengths within 2 %, principal point within 10 px, camera centres within 2 % of their distance,
rotations within 1 deg, reprojection error below 0.5 px. Measured with every intrinsic free (before
issue #15): focal -0.9 %/-0.4 %, principal point (0.2, 5.9) px off, centres 0.9-1.3 %, rotations
0.13-0.44 deg; with the model chosen by what the views constrain (f, then the principal point, which
these six views do constrain: it is 7, -5 px off the centre): focal +0.03 %, principal point (0.3, 1.8) px
off, centres 0.05-0.38 %, rotations 0.07-0.25 deg; 0.08-0.29 px (the residual comes from the bilinear warp
of the drawn board, not from the solver). The four-photo sets of the issue: test_calibration_views.py.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

CLI = str(__import__("pathlib").Path(sys.executable).parent / "neural-assembler")

from annotation.calibration import BoardSpec, CalibrationError, calibrate, draw_board, view_pose
from core_model.geometry import intrinsics, look_at

W, H = 640, 480
UNIT_M = 0.01  # one world unit = 1 cm
PX_PER_M, MARGIN = 4000.0, 40


def render_board(spec: BoardSpec, K: np.ndarray, world_from_camera: np.ndarray, *, unit_m: float = UNIT_M,
                 size: tuple[int, int] = (W, H), px_per_m: float = PX_PER_M, supersample: int = 1) -> np.ndarray:
    """(H, W, 3) view of the board lying on the ground (world frame of annotation.calibration, ``unit_m``
    metres per world unit): the board OpenCV draws at ``px_per_m``, warped by the ground homography;
    ``supersample`` > 1 warps at that many times the resolution and averages down (pixel area, as a
    sensor integrates), which keeps the corners free of the bilinear warp's aliasing."""
    board = draw_board(spec, px_per_m=px_per_m, margin_px=MARGIN)
    w, h = spec.size_m
    # board image pixel -> world (units): x right, y up the print, origin at the board centre
    A = np.array([[1 / px_per_m / unit_m, 0, -(MARGIN / px_per_m + w / 2) / unit_m],
                  [0, -1 / px_per_m / unit_m, (MARGIN / px_per_m + h / 2) / unit_m], [0, 0, 1]])
    cfw = np.linalg.inv(world_from_camera)
    s = int(supersample)
    # pixel centres: full-res pixel u covers sub-pixels s*u .. s*u + s - 1, centre s*u + (s - 1) / 2
    S = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1]])
    Hm = S @ K @ np.stack([cfw[:3, 0], cfw[:3, 1], cfw[:3, 3]], 1) @ A
    img = cv2.warpPerspective(board, Hm, (size[0] * s, size[1] * s), flags=cv2.INTER_LINEAR, borderValue=225)
    if s > 1:
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)


@pytest.fixture(scope="module")
def views():
    spec = BoardSpec()
    K = intrinsics(W, H, 50)
    K[0, 2] += 7
    K[1, 2] -= 5
    poses = []
    for k in range(6):  # varied distance, elevation and aim: planar calibration needs them
        az, el = math.radians(15 + 60 * k), math.radians([35, 70, 45, 60, 40, 55][k])
        r = [40, 50, 38, 48, 42, 45][k]
        eye = r * np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
        poses.append(look_at(eye, [[4, -3, 0], [-4, 2, 0], [3, 4, 0], [-3, -4, 0], [0, 5, 0], [5, 0, 0]][k]))
    photos = [(f"view_{k}.png", render_board(spec, K, T)) for k, T in enumerate(poses)]
    return spec, K, poses, photos


def test_recovers_intrinsics_and_poses(views):
    spec, K, poses, photos = views
    res = calibrate(photos, spec, UNIT_M, distortion=False)
    assert res.refused == []
    assert res.intrinsics.free == ("fx", "cx", "cy")  # constrained and 7, -5 px off: freed; aspect ratio held
    assert abs(res.K[0, 0] / K[0, 0] - 1) < 0.02 and abs(res.K[1, 1] / K[1, 1] - 1) < 0.02
    assert np.abs(res.K[:2, 2] - K[:2, 2]).max() < 10
    for v, T in zip(res.views, poses):
        dist = np.linalg.norm(T[:3, 3])
        assert np.linalg.norm(v.world_from_camera[:3, 3] - T[:3, 3]) < 0.02 * dist
        cos = (np.trace(v.world_from_camera[:3, :3].T @ T[:3, :3]) - 1) / 2
        assert math.degrees(math.acos(min(1.0, cos))) < 1.0
        assert v.error_px < 0.5 and v.corners >= 20
        assert v.world_from_camera[2, 3] > 0  # z up: cameras above the ground


def test_view_without_board_is_refused_clearly(views):
    spec, K, _, photos = views
    blank = ("empty.png", np.full((H, W, 3), 200, np.uint8))
    res = calibrate(photos + [blank], spec, UNIT_M, distortion=False)
    assert len(res.views) == len(photos)
    assert res.refused == ["empty.png: no ChArUco board found (0 corners, need 6)"]


def test_view_with_large_error_is_refused(views):
    spec, K, _, photos = views
    from annotation.calibration import detect_board

    obj, pix = detect_board(photos[0][1], spec)
    with pytest.raises(CalibrationError, match="reprojection error"):
        view_pose("bad.png", obj, pix + np.random.default_rng(0).normal(0, 6, pix.shape), K, np.zeros(5), spec, UNIT_M)


def test_board_and_calibrate_commands(views, tmp_path):
    spec, K, poses, photos = views
    r = subprocess.run([CLI, "board", "--out", str(tmp_path / "b.png")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "7 x 5 squares" in r.stdout and (tmp_path / "b.png").exists()
    src = tmp_path / "photos"
    src.mkdir()
    for name, img in photos:
        cv2.imwrite(str(src / name), img[..., ::-1])
    (src / "broken.png").write_bytes(b"not a png")
    out = tmp_path / "cameras.json"
    r = subprocess.run([CLI, "calibrate", str(src), "--out", str(out),
                        "--unit-mm", "10", "--no-distortion", "--library", "clevr"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr  # one file refused
    assert "broken.png" in r.stdout and "reprojection error" in r.stdout
    data = json.loads(out.read_text())
    assert len(data["cameras"]) == 6
    np.testing.assert_allclose(data["cameras"][0]["world_from_camera"], poses[0], atol=1.0)
