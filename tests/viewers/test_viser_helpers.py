"""The one home of what the three viser UIs share (viewers/viser_helpers.py) and of the brick palette
(core_model/palette.py): brick i has the same colour in the inspector, the rerun export and the
annotation overlay."""

from __future__ import annotations

import colorsys
import contextlib
import math
import warnings

import numpy as np
import pytest

from core_model.geometry import intrinsics, look_at, matrix_to_quat
from core_model.library import load_library
from core_model.palette import UNKNOWN_TEXTURE_RGB, brick_colors, texture_rgb
from core_model.scene import Camera
from viewers import viser_helpers as vh


@pytest.fixture(scope="module")
def cam() -> Camera:
    return Camera(K=intrinsics(320, 240, 50.0), world_from_camera=look_at([6.0, -4.0, 5.0], [0, 0, 0]),
                  width=320, height=240)


class Recorder:
    """Stands in for ``server.scene``: records each add_* call's name and keywords."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, method):
        def add(name, **kwargs):
            self.calls.append((method, name, kwargs))
            return kwargs
        return add


# ----------------------------------------------------------------------------- palette


def test_brick_colors_are_the_viewers_golden_ratio_hues():
    c = brick_colors(12)
    assert c.shape == (12, 3) and c.dtype == np.uint8
    for i in (0, 1, 7):
        expected = [int(255 * x) for x in colorsys.hsv_to_rgb((0.1 + i * 0.618034) % 1.0, 0.75, 0.95)]
        assert c[i].tolist() == expected
    assert np.array_equal(brick_colors(3), c[:3]), "row i does not depend on n"
    assert len({tuple(row) for row in c}) == 12
    assert brick_colors(0).shape == (0, 3)
    with pytest.raises(ValueError):
        brick_colors(-1)


def test_the_inspector_overlay_and_the_annotation_overlay_colour_brick_i_alike():
    from annotation.render import overlay
    from viewers.overlays import draw_view

    mask = np.zeros((8, 12), np.int32)
    for i in range(3):
        mask[:, 4 * i:4 * i + 4] = i + 1
    photo = np.zeros((8, 12, 3), np.uint8)
    ann = overlay(photo, mask, opacity=1.0, mode="fill")
    ins = draw_view(photo, pred_mask=mask, alpha=1.0)
    for i in range(3):
        px = (4, 4 * i + 1)
        assert ann[px].tolist() == ins[px].tolist() == brick_colors(3)[i].tolist()


def test_texture_rgb_is_the_library_colour_in_bytes():
    lib = load_library("clevr")
    name = next(iter(lib.textures))
    assert texture_rgb(lib, name) == tuple(int(255 * c) for c in lib.textures[name].color)
    assert texture_rgb(lib, "no_such_texture") == UNKNOWN_TEXTURE_RGB


# ----------------------------------------------------------------------------- serving


def test_host_warning_only_off_loopback_and_attributed_to_the_caller():
    def open_ui(host):  # stands for a UI constructor
        vh.warn_if_exposed(host, "test UI")

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for host in vh.LOOPBACK_HOSTS:
            open_ui(host)
    with pytest.warns(UserWarning, match="binding 0.0.0.0: the test UI has no authentication") as rec:
        open_ui("0.0.0.0")
    assert rec[0].filename == __file__


def test_server_url():
    class Server:
        def __init__(self, host):
            self.host = host

        def get_host(self):
            return self.host

        def get_port(self):
            return 8123

    assert vh.server_url(Server("127.0.0.1")) == vh.server_url(Server("0.0.0.0")) == "http://localhost:8123"
    assert vh.server_url(Server("10.1.2.3")) == "http://10.1.2.3:8123"
    assert vh.server_url(Server("::1")) == "http://[::1]:8123"


# ----------------------------------------------------------------------------- images and cameras


def test_resize_to_width_only_shrinks_and_keeps_the_aspect():
    img = np.zeros((240, 320, 3), np.uint8)
    assert vh.resize_to_width(img, 400) is img
    small = vh.resize_to_width(img, 160)
    assert small.shape == (120, 160, 3) and small.dtype == np.uint8
    assert vh.resize_to_width(np.zeros((1, 1000, 3), np.uint8), 10).shape == (1, 10, 3)


def test_frustum_from_k_at_the_camera_pose(cam):
    assert vh.vertical_fov(cam) == pytest.approx(math.radians(50.0))
    scene = Recorder()
    img = np.zeros((4, 4, 3), np.uint8)
    vh.add_camera_frustum(scene, "/cameras/view_0", cam, scale=0.6, image=img, format="jpeg")
    method, name, kw = scene.calls[0]
    assert (method, name) == ("add_camera_frustum", "/cameras/view_0")
    assert kw["fov"] == pytest.approx(2 * math.atan(240 / (2 * cam.K[1, 1])))
    assert kw["aspect"] == pytest.approx(320 / 240) and kw["scale"] == 0.6 and kw["image"] is img
    np.testing.assert_allclose(kw["wxyz"], matrix_to_quat(cam.world_from_camera[:3, :3]))
    np.testing.assert_allclose(kw["position"], cam.center)
    assert kw["format"] == "jpeg"


def test_look_through_puts_the_browser_camera_on_the_view(cam):
    class Client:
        class camera:
            pass

        def atomic(self):
            return contextlib.nullcontext()

    c = Client()
    vh.look_through(c, cam)
    np.testing.assert_allclose(c.camera.position, cam.center)
    fwd = np.asarray(c.camera.look_at) - cam.center
    np.testing.assert_allclose(fwd / np.linalg.norm(fwd), cam.world_from_camera[:3, 2], atol=1e-9)
    np.testing.assert_allclose(c.camera.up_direction, -cam.world_from_camera[:3, 1])
    assert c.camera.fov == pytest.approx(math.radians(50.0))


# ----------------------------------------------------------------------------- bricks


def test_brick_mesh_from_the_library_in_its_texture_colour():
    lib = load_library("clevr")
    shape, texture = next(iter(lib.shapes)), next(iter(lib.textures))
    scene = Recorder()
    vh.add_brick_mesh(scene, "/pred/brick_0", lib, shape, texture=texture, position=(1, 2, 3), opacity=0.5)
    vh.add_brick_mesh(scene, "/truth/brick_0", lib, shape, color=(150, 150, 150), wireframe=True)
    vh.add_brick_mesh(scene, "/x", lib, shape, texture="no_such_texture")
    (m0, n0, k0), (_, _, k1), (_, _, k2) = scene.calls
    assert (m0, n0) == ("add_mesh_simple", "/pred/brick_0")
    mesh = lib.shapes[shape].mesh
    assert k0["vertices"].dtype == np.float32 and k0["faces"].dtype == np.uint32
    np.testing.assert_allclose(k0["vertices"], mesh.vertices, atol=1e-6)
    assert np.array_equal(k0["faces"], mesh.faces)
    assert k0["color"] == texture_rgb(lib, texture) and k0["position"] == (1, 2, 3) and k0["opacity"] == 0.5
    assert k1["color"] == (150, 150, 150) and k1["wireframe"] is True
    assert k2["color"] == UNKNOWN_TEXTURE_RGB
    with pytest.raises(KeyError):
        vh.add_brick_mesh(scene, "/y", lib, "no_such_shape")


def test_real_time_pacer_sleeps_until_each_frame_is_due_and_restarts_when_behind():
    from viewers.viser_helpers import RealTimePacer

    t = [100.0]
    slept = []
    pacer = RealTimePacer()
    pacer._now = lambda: t[0]
    pacer._sleep = lambda s: (slept.append(s), t.__setitem__(0, t[0] + s))
    pacer.due = t[0]
    pacer.wait(0.1, 2.0)  # half a frame at double speed
    assert slept == [pytest.approx(0.05)]
    t[0] += 1.0  # a slow frame: behind by far
    pacer.wait(0.1, 1.0)
    assert len(slept) == 1 and pacer.due == t[0]  # no sleep, and the clock starts again from now
    pacer.wait(0.1, 0.0)  # speed 0 is clamped, not a division by zero
    assert slept[-1] > 1.0
