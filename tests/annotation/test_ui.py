"""Server-level tests of the annotation UI: call what the widgets call, assert on the annotation and on
the server's message buffer (what a browser connecting now would receive), without a browser."""

from __future__ import annotations

import io

import numpy as np
import pytest
from viser import _messages

from annotation.state import AnnotationError
from annotation.ui import AnnotatorUI, decode_upload, pixel_from_frustum_click, safe_child
from core_model.scene import load_scene
from core_model.validate import validate_scene
from tests.fixtures.viser import buffered
from tests.fixtures.viser import free_port as _port


@pytest.fixture
def ui(capture, tmp_path):
    u = AnnotatorUI(capture, dataset=tmp_path / "ds", annotator="tester", port=_port(), verbose=False)
    yield u
    u.stop()


def test_frustums_and_photo_panel(ui):
    msgs = buffered(ui, _messages.CameraFrustumMessage)
    assert {f"/cameras/view_{k}" for k in range(ui.ann.scene.num_views)} <= set(msgs)
    assert len(ui.photo_imgs) == ui.ann.scene.num_views


def test_add_move_nudge_snap_undo_export(ui, tmp_path):
    ui.shape_in.value, ui.texture_in.value = "cube", "red"
    i = ui.add_clicked()
    assert ui.selected == i and ui.gizmo.visible
    assert "/bricks/brick_0" in buffered(ui, _messages.MeshMessage)
    np.testing.assert_allclose(ui.brick_nodes[0].position, [0, 0, 0.5])
    # the gizmo's result is projected on the freedoms: a tilt is dropped, yaw kept
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_euler("xyz", [0.3, 0.2, 0.7]).as_quat()
    ui.gizmo_moved(np.array([1.0, 0.5, 0.8]), np.array([w, x, y, z]))
    b = ui.ann.bricks[0]
    np.testing.assert_allclose(b.position, [1.0, 0.5, 0.8])
    assert abs(b.yaw) > 0.3
    np.testing.assert_allclose(ui.gizmo.wxyz, b.quaternion, atol=1e-9)  # gizmo snapped back upright
    ui.nudge_clicked("x+", True)
    assert ui.ann.bricks[0].position[0] == pytest.approx(1.25)
    ui.edit_clicked("Snap")
    assert ui.ann.bricks[0].position[2] == pytest.approx(0.5)
    np.testing.assert_allclose(ui.brick_nodes[0].position, ui.ann.bricks[0].position)
    ui.undo_clicked()
    assert ui.ann.bricks[0].position[2] == pytest.approx(0.8)
    ui.redo_clicked()
    # the overlay shows the brick on the photos
    imgs = ui.overlay_images()
    assert any(np.any(img != p) for img, p in zip(imgs, ui._photos))
    folder = ui.export_clicked()
    assert validate_scene(folder) == [] and load_scene(folder).annotation["annotator"] == "tester"


def test_bad_browser_input_is_refused_with_a_status_line(ui):
    ui.pos_in.value = (float("nan"), 0.0, 0.0)
    ui._guard(ui.set_pose_clicked)
    assert "Refused" in ui.status_text and "select a brick" in ui.status_text
    ui._guard(ui.add_clicked)
    ui.pos_in.value = (float("nan"), 0.0, 0.0)
    ui._guard(ui.set_pose_clicked)
    assert "finite" in ui.status_text
    ui.edges_in.value = "0>zero"
    ui._guard(ui.set_edges_clicked)
    assert "i>j" in ui.status_text
    ui.name_in.value = "../../escape"
    ui._guard(ui.export_clicked)
    assert "Refused" in ui.status_text and not (ui.dataset.parent / "escape").exists()


def test_path_traversal_and_uploads(ui):
    for bad in ("../x.png", "/etc/passwd", "a/b.png", "..", ".hidden", "x\x00.png", ""):
        with pytest.raises(AnnotationError):
            safe_child(ui.ann.path, bad)
    assert safe_child(ui.ann.path, "ok.png") == (ui.ann.path / "ok.png").resolve()
    with pytest.raises(AnnotationError, match="limit"):
        decode_upload("big.png", b"0" * 100, max_bytes=10)
    with pytest.raises(AnnotationError, match="not a decodable image"):
        decode_upload("x.png", b"GIF89a garbage")
    from PIL import Image

    cam = ui.ann.scene.cameras[0]
    buf = io.BytesIO()
    Image.new("RGB", (cam.width + 1, cam.height)).save(buf, "PNG")
    ui._guard(ui.upload, 0, "photo.png", buf.getvalue())
    assert "Refused" in ui.status_text and "is" in ui.status_text
    buf = io.BytesIO()
    Image.new("RGB", (cam.width, cam.height), (10, 200, 30)).save(buf, "PNG")
    ui._guard(ui.upload, 0, "../../photo.png", buf.getvalue())
    assert "Refused" in ui.status_text
    ui.upload(0, "photo.png", buf.getvalue())
    assert tuple(ui.ann.scene.image(0)[0, 0]) == (10, 200, 30)


def test_click_to_place_from_frustum_clicks(ui):
    ui._guard(ui.add_clicked)
    target = np.array([0.4, -0.3, 0.5])
    for k, cam in enumerate(ui.ann.scene.cameras[:2]):
        u, v = cam.project(target)[0, :2]
        # a browser ray through the point of the frustum's photo plane (z = scale) that shows pixel (u, v)
        p_cam = np.linalg.inv(cam.K) @ [u, v, 1.0] * 0.6
        p = cam.world_from_camera[:3, :3] @ p_cam + cam.center
        origin = p + np.array([0.3, 0.2, 2.0])
        got = ui.frustum_clicked(k, origin, p - origin)
        np.testing.assert_allclose(got, (u, v), atol=1e-6)
    res = ui.place_clicked()
    assert res < 1e-3
    np.testing.assert_allclose(ui.ann.bricks[0].position, target, atol=1e-4)
    assert pixel_from_frustum_click(ui.ann.scene.cameras[0], [0, 0, 50], [0, 0, 1]) is None


def test_two_tabs_share_one_state(ui):
    """Both tabs' widgets are the server's: a change from one is applied on the latest state and shown to all."""
    ui._guard(ui.add_clicked)
    ui._guard(ui.add_clicked)  # "the other tab" adds a second brick
    assert len(ui.ann.bricks) == 2
    assert ui.select_in.options[1:] == ("0: " + ui.ann.bricks[0].shape + " " + ui.ann.bricks[0].texture,
                                        "1: " + ui.ann.bricks[1].shape + " " + ui.ann.bricks[1].texture)
