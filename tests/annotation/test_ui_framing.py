"""The annotation UI's first minute (issue 15), without a browser: every new tab opens framed on the capture
(all camera centres in view, from the first photo's side) and the panel says in one line what to do first."""

from __future__ import annotations

import math

import numpy as np
import pytest
from viser import _messages

from annotation.ui import FIRST_HINT, AnnotatorUI, initial_view
from core_model.geometry import intrinsics, look_at
from core_model.scene import Camera, load_scene
from tests.fixtures.viser import buffered
from tests.fixtures.viser import free_port as _port


def _in_view(eye, target, points, fov) -> np.ndarray:
    """Angle (radians) of each point off the view axis eye -> target, over half the vertical fov."""
    axis = (target - eye) / np.linalg.norm(target - eye)
    rel = points - eye
    return np.arccos(np.clip(rel @ axis / np.linalg.norm(rel, axis=1), -1, 1)) / (fov / 2)


def _ring(n, radius=7.0, height=10.0, target=(0.5, -0.3, 0.0)):
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n + 0.3
        centre = np.asarray(target) + [radius * math.cos(a), radius * math.sin(a), height]
        cams.append(Camera(K=intrinsics(640, 480, 43.6), world_from_camera=look_at(centre, target), width=640,
                           height=480))
    return cams


@pytest.mark.parametrize("n", [1, 2, 4, 6])
@pytest.mark.parametrize("fov_deg", [50.0, 75.0])
def test_initial_view_frames_every_camera_from_the_first_photos_side(n, fov_deg):
    fov = math.radians(fov_deg)
    cams = _ring(n)
    eye, target = initial_view(cams, fov)
    centres = np.array([c.center for c in cams])
    if n > 1:  # the point the photos look at
        np.testing.assert_allclose(target, [0.5, -0.3, 0.0], atol=1e-6)
    off = _in_view(eye, target, centres, fov)
    assert off.max() <= 0.85 + 1e-9  # every camera (and its frustum) inside the view
    assert off.max() > 0.6 or n == 1  # ... and as near as that allows, not a far-away dot
    side, mine = cams[0].center - target, eye - target
    assert side[:2] @ mine[:2] > 0.9 * np.linalg.norm(side[:2]) * np.linalg.norm(mine[:2])  # the first photo's side
    elevation = lambda v: math.atan2(v[2], math.hypot(v[0], v[1]))  # noqa: E731
    assert elevation(mine) == pytest.approx(min(elevation(side) + math.radians(25), math.radians(80)), abs=1e-9)
    assert np.isfinite(eye).all() and np.linalg.norm(eye - target) > 0


def test_every_tab_opens_framed_with_a_first_step_hint(capture, tmp_path):
    ui = AnnotatorUI(capture, dataset=tmp_path / "ds", port=_port(), verbose=False)
    try:
        cams = load_scene(capture).cameras
        eye, target = initial_view(cams, float(ui.server.initial_camera.fov))
        np.testing.assert_allclose(ui.server.initial_camera.position, eye)
        np.testing.assert_allclose(ui.server.initial_camera.look_at, target)
        # what a browser connecting now receives: the initial (URL-overridable) camera, not viser's default
        pos = [m for m in buffered(ui, _messages.SetCameraPositionMessage).values() if m.initial]
        look = [m for m in buffered(ui, _messages.SetCameraLookAtMessage).values() if m.initial]
        np.testing.assert_allclose(pos[-1].position, eye)
        np.testing.assert_allclose(look[-1].look_at, target)
        assert np.linalg.norm(np.array([3.0, 3.0, 3.0]) - eye) > 1.0  # not viser's default camera
        assert ui.hint.content == FIRST_HINT and "\n" not in FIRST_HINT and "Add brick" in FIRST_HINT
        assert _in_view(eye, target, np.array([c.center for c in cams]), ui.server.initial_camera.fov).max() <= 0.85
    finally:
        ui.stop()
