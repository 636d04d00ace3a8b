"""Calibration from a capture's own four photos: the intrinsics model is what the photos constrain.

The setting of issue #15: the default-style ChArUco board (8 x 6 squares of 40 mm, 30 mm markers,
DICT_5X5_100) on the ground, one world unit = 40 mm (``--library clevr --unit-mm 40``), 640 x 480 photos
with fx = fy = 600 and the principal point at the image centre, cameras about 13 units away at 40-60
degrees of elevation. The boards are rendered here: OpenCV's board image warped by the ground homography
at 4x resolution and averaged down (pixel area), which leaves 0.04-0.08 px RMS, like real sharp photos.

Goal (tested on every set): camera centres within 0.05 units, focal length within 1 %. Measured on these
sets, before (every intrinsic free, as calibrate did) -> after (f alone; nothing else was constrained):
spread 0.06-0.08 -> 0.002-0.006 units, half 0.50-0.60 -> 0.002-0.006, narrow 1.67-1.90 -> 0.008-0.017,
same_el 3.10-3.11 -> 0.030-0.034 (focal 13 % -> 0.26 % off), front 0.36-0.47 -> 0.005-0.007.
"""

from __future__ import annotations

import json
import math
import subprocess

import cv2
import numpy as np
import pytest

from annotation.calibration import BoardSpec, Intrinsics, calibrate, centre_std, detect_board, view_pose
from core_model.geometry import look_at
from tests.annotation.test_calibration import CLI, render_board

UNIT_M = 0.04
SPEC = BoardSpec(8, 6, 0.04, 0.03)
K_TRUE = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def pose(az_deg: float, el_deg: float, r: float = 13.0, target=(0.0, 0.0, 0.0)) -> np.ndarray:
    """world_from_camera of a camera ``r`` units from ``target`` at azimuth / elevation (degrees)."""
    az, el, t = math.radians(az_deg), math.radians(el_deg), np.asarray(target, float)
    return look_at(t + r * np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)]), t)


#: four views each, from all sides, from half the circle, within 45 degrees of azimuth, at one elevation,
#: all from the front: with every intrinsic free the cameras come out 0.06-3.1 units off
VIEW_SETS = {
    "spread": [pose(10, 45), pose(100, 55), pose(190, 40), pose(280, 60)],
    "half": [pose(-30, 50, 12.5, (1, 0, 0)), pose(20, 42, 13.5, (0, 1, 0)), pose(70, 58, 13, (-1, 0, 0)),
             pose(120, 47, 12.8)],
    "narrow": [pose(0, 45), pose(15, 50), pose(30, 55), pose(45, 48)],
    "same_el": [pose(0, 50), pose(90, 50), pose(180, 50), pose(270, 50)],
    "front": [pose(-10, 40, 13.2), pose(-3, 60, 12.7), pose(4, 45, 13.4), pose(12, 55, 12.9)],
}
_CACHE: dict = {}


def photos(name: str, poses=None, supersample: int = 4) -> list:
    key = (name, supersample)
    if key not in _CACHE:
        _CACHE[key] = [(f"view_{k}.png", render_board(SPEC, K_TRUE, T, unit_m=UNIT_M, size=(640, 480),
                                                      px_per_m=8000, supersample=supersample))
                       for k, T in enumerate(VIEW_SETS[name] if poses is None else poses)]
    return _CACHE[key]


def centre_errors(res, poses) -> np.ndarray:
    return np.array([np.linalg.norm(v.world_from_camera[:3, 3] - T[:3, 3]) for v, T in zip(res.views, poses)])


@pytest.mark.parametrize("name", list(VIEW_SETS))
def test_four_photos_meet_the_goal(name):
    res = calibrate(photos(name), SPEC, UNIT_M)  # the command's defaults: distortion allowed
    assert res.refused == [] and len(res.views) == 4
    err = centre_errors(res, VIEW_SETS[name])
    assert err.max() < 0.05, (name, err, res.intrinsics.describe())
    assert abs(res.K[0, 0] / 600 - 1) < 0.01 and abs(res.K[1, 1] / 600 - 1) < 0.01
    assert res.intrinsics.free == ("fx",)  # four views of one board constrain nothing else here
    assert "principal point" in res.intrinsics.held and res.warnings == []
    for v in res.views:
        assert 0 < v.centre_std < 0.025 and v.error_px < 0.3


@pytest.mark.parametrize("name", ["half", "narrow", "same_el", "front"])
def test_the_sets_are_ill_conditioned_for_a_free_model(name):
    """Guard on the test itself: freeing every intrinsic (calibrate before issue #15) misses by 6x or more."""
    dets = [detect_board(img, SPEC) for _, img in photos(name)]
    _, K, dist, _, _ = cv2.calibrateCamera([o.astype(np.float32) for o, _ in dets],
                                           [p.astype(np.float32) for _, p in dets], (640, 480), None, None,
                                           flags=cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3)
    res = calibrate(photos(name), SPEC, UNIT_M, K=K, dist=dist)
    assert centre_errors(res, VIEW_SETS[name]).min() > 0.3


def test_stds_are_opencvs_where_the_views_constrain_and_honest_where_not():
    spread = calibrate(photos("spread"), SPEC, UNIT_M).intrinsics
    assert spread.std["fx"] == pytest.approx(spread.std_opencv["fx"], rel=0.05)
    # one elevation: OpenCV's pseudo-inverse reports cy within a fraction of a pixel; it is not constrained
    held = calibrate(photos("same_el"), SPEC, UNIT_M).intrinsics.held["principal point"]
    assert held["cy"] > 50 and held["cx"] < 1


def test_off_centre_principal_point_is_freed_when_constrained():
    """Six varied views of a camera whose principal point is (7, -5) px off the centre: it is freed."""
    K = K_TRUE.copy()
    K[0, 2] += 7
    K[1, 2] -= 5
    poses = [pose(15 + 60 * k, [35, 70, 45, 60, 40, 55][k], [10, 12.5, 9.5, 12, 10.5, 11.2][k],
                  [(1, -0.75, 0), (-1, 0.5, 0), (0.75, 1, 0), (-0.75, -1, 0), (0, 1.25, 0), (1.25, 0, 0)][k])
             for k in range(6)]
    imgs = [(f"v{k}.png", render_board(SPEC, K, T, unit_m=UNIT_M, size=(640, 480), px_per_m=8000, supersample=4))
            for k, T in enumerate(poses)]
    res = calibrate(imgs, SPEC, UNIT_M, distortion=False)
    assert {"cx", "cy"} <= set(res.intrinsics.free)
    assert np.abs(res.K[:2, 2] - K[:2, 2]).max() < 1  # measured 0.27 px
    assert centre_errors(res, poses).max() < 0.05


def test_uncertain_photos_warn_with_the_remedy():
    """Three far views and four near top-down views: focal length and centres uncertain, and wrong."""
    far = [pose(0, 45, 30), pose(120, 55, 32), pose(240, 50, 31)]
    top = [pose(0, 80), pose(90, 82), pose(180, 78), pose(270, 81)]
    for name, poses in (("far", far), ("top", top)):
        res = calibrate(photos(name, poses), SPEC, UNIT_M)
        assert res.warnings and all("--intrinsics" in w for w in res.warnings), res.warnings
        assert any("camera centre uncertain" in w for w in res.warnings)
        assert centre_errors(res, poses).max() > 0.05  # the warning was deserved


def test_centre_std_matches_monte_carlo_and_intrinsic_propagation():
    """Pose part: 0.3 px corner noise, 300 trials; intrinsic part: the centre's shift when f moves by its std."""
    from annotation.calibration import board_points_to_world

    obj, pix = detect_board(photos("spread")[0][1], SPEC)
    world = board_points_to_world(obj, SPEC, UNIT_M)
    exact = Intrinsics.of(K_TRUE)
    rng = np.random.default_rng(0)
    centres, predicted = [], []
    for _ in range(300):
        noisy = pix + rng.normal(0, 0.3, pix.shape)
        v = view_pose("v", obj, noisy, exact, None, SPEC, UNIT_M)
        centres.append(v.world_from_camera[:3, 3])
        predicted.append(v.centre_std)
    measured = math.sqrt(np.trace(np.cov(np.array(centres).T)))
    assert np.median(predicted) == pytest.approx(measured, rel=0.25)
    _, rvec, tvec = cv2.solvePnP(world, pix, K_TRUE, np.zeros(5))
    s = 3.0  # px of focal length
    uncertain = Intrinsics(K_TRUE, np.zeros(5), 0.05, ("fx",), {"fx": s})
    K2 = K_TRUE.copy()
    K2[0, 0] += s
    K2[1, 1] += s
    shift = np.linalg.norm(view_pose("v", obj, pix, K2, None, SPEC, UNIT_M).world_from_camera[:3, 3]
                           - view_pose("v", obj, pix, K_TRUE, None, SPEC, UNIT_M).world_from_camera[:3, 3])
    total = centre_std(world, pix, rvec, tvec, uncertain)
    own = centre_std(world, pix, rvec, tvec, exact)
    assert math.sqrt(total ** 2 - own ** 2) == pytest.approx(shift, rel=0.1)


def test_calibrate_command_on_four_photos(tmp_path):
    """The issue's command line, nothing else, on an ill-conditioned set: centres within 0.05 units."""
    src = tmp_path / "photos"
    src.mkdir()
    for name, img in photos("narrow"):
        cv2.imwrite(str(src / name), img[..., ::-1])
    out = tmp_path / "cameras.json"
    r = subprocess.run([CLI, "calibrate", str(src), "--out", str(out), "--library", "clevr", "--unit-mm", "40",
                        "--squares-x", "8", "--squares-y", "6", "--square-mm", "40", "--marker-mm", "30"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "f 600." in r.stdout and "principal point held" in r.stdout and "camera centre ± 0.0" in r.stdout
    data = json.loads(out.read_text())
    assert data["intrinsics_free"] == ["fx"] and data["warnings"] == []
    for cam, T in zip(data["cameras"], VIEW_SETS["narrow"]):
        assert np.linalg.norm(np.array(cam["world_from_camera"])[:3, 3] - T[:3, 3]) < 0.05
        assert 0 < cam["centre_std"] < 0.025
