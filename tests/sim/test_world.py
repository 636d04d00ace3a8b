import numpy as np
import pytest

from core_model.geometry import intrinsics, look_at, quat_from_yaw
from core_model.library import load_library
from core_model.scene import Camera
from core_model.sim.visibility import silhouette_pixels
from core_model.sim.world import BrickWorld


@pytest.fixture()
def world():
    w = BrickWorld(load_library("clevr"))
    yield w
    w.close()


def _camera(width=200, height=150):
    K = intrinsics(width, height, 40.0)
    K[0, 0] *= 1.1  # fx != fy and an off-centre principal point: catches any mix-up of the conversion
    K[0, 2] += 7.3
    K[1, 2] -= 5.2
    return Camera(K=K, world_from_camera=look_at([7.0, -5.0, 6.0], [0.5, 0.3, 0.5]), width=width, height=height)


def test_renderer_draws_where_K_projects(world):
    lib = world.library
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (1.3, -0.7, 0.5), quat_from_yaw(0.4))
    world.add_brick(lib.shapes["slab"], lib.textures["blue"], (-1.5, 1.2, 0.25), quat_from_yaw(-1.0))
    cam = _camera()
    rgb, mask = world.render_view(cam)
    assert rgb.shape == (150, 200, 3) and rgb.dtype == np.uint8 and mask.shape == (150, 200)
    assert set(np.unique(mask)) == {0, 1, 2}
    for i in range(2):
        expect = silhouette_pixels(world.world_vertices(i), cam)
        got = mask == i + 1
        iou = (expect & got).sum() / (expect | got).sum()
        assert iou > 0.9
        # a half-pixel shift of the whole image would move the centroid by 0.5 px
        c_exp = np.argwhere(expect).mean(0)
        c_got = np.argwhere(got).mean(0)
        assert np.abs(c_exp - c_got).max() < 0.2
        # the brick centre's projection lands on the brick
        u, v = cam.project(world.poses()[0][i])[0, :2]
        assert mask[int(v), int(u)] == i + 1


def test_save_restore_removes_later_bricks_and_resets_poses(world):
    lib = world.library
    a = world.add_brick(lib.shapes["cube"], lib.textures["red"], (0, 0, 0.5))
    world.step_until_settled()
    pos0, q0 = world.poses()
    state = world.save_state()
    world.add_brick(lib.shapes["pillar"], lib.textures["red"], (0.3, 0, 2.2), quat_from_yaw(0.3))
    world.step(120)
    assert len(world) == 2
    world.restore_state(state)
    assert world.handles == [a]
    pos1, q1 = world.poses()
    np.testing.assert_allclose(pos1, pos0, atol=1e-9)
    np.testing.assert_allclose(q1, q0, atol=1e-9)


def test_contacts_report_support_normal(world):
    lib = world.library
    world.add_brick(lib.shapes["plate"], lib.textures["gray"], (0, 0, 0.25))
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (0.2, 0.1, 1.02))
    steps, settled = world.step_until_settled()
    assert settled and steps < 480
    pairs = {(c.a, c.b) for c in world.contacts()}
    assert (0, -1) in pairs  # the plate on the ground
    between = [c for c in world.contacts() if {c.a, c.b} == {0, 1}]
    assert between
    for c in between:  # normal on b points towards a: up when a is the cube
        upper = c.a if c.normal[2] > 0 else c.b
        assert upper == 1 and abs(c.normal[2]) > 0.9
    pos, _ = world.poses()
    assert abs(pos[1, 2] - 1.0) < 0.02  # 0.5 plate + half a unit cube


def test_hold_measures_motion_and_stops_early(world):
    lib = world.library
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (0, 0, 0.5))
    world.step_until_settled()
    moved, turned = world.hold(60)
    assert moved < 1e-3 and turned < 1e-3  # a cube at rest on the ground stands still
    world.add_brick(lib.shapes["cube"], lib.textures["blue"], (3.0, 0, 4.0))  # in the air: it falls
    full, _ = world.hold(40)  # 1/6 s of free fall at the default 1/240 s step: g t^2 / 2 = 0.14 units
    assert full > 0.1
    world.reset()
    world.add_brick(lib.shapes["cube"], lib.textures["blue"], (3.0, 0, 4.0))
    early, _ = world.hold(40, pos_tol=0.01, check_every=4)  # stops at the first check past 0.01
    assert 0.01 < early < full / 4
    assert world.hold(0) == (0.0, 0.0)


def test_image_textures_load_at_the_first_render_only(world):
    lib = world.library
    world.add_brick(lib.shapes["cube"], lib.textures["checker_red"], (0, 0, 0.5))
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (1.5, 0, 0.5))
    world.step(10)
    assert world._textures == {}  # simulating needs no texture image
    rgb, mask = world.render_view(_camera())
    assert set(world._textures) == {"checker_red"}
    checker = rgb[mask == 1].astype(int)
    plain = rgb[mask == 2].astype(int)
    assert np.ptp(checker, axis=0).max() > 60  # the checker pattern is drawn
    assert np.ptp(plain.mean(1)) < np.ptp(checker.mean(1))


def test_poses_report_brick_centres_not_centres_of_mass(world):
    """The prism's centre of mass lies below its centre: poses() subtracts it, rotated with the brick."""
    from core_model.geometry import quat_to_matrix

    lib = world.library
    prism = lib.shapes["prism"]
    q = np.array([0.9, 0.3, -0.2, 0.25])
    q /= np.linalg.norm(q)
    world.add_brick(prism, lib.textures["red"], (0.4, -0.3, 2.0), q)
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (2.0, 0, 0.5))
    pos, quat = world.poses()
    np.testing.assert_allclose(pos[0], (0.4, -0.3, 2.0), atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(quat[0]), quat_to_matrix(q), atol=1e-9)
    assert (quat[:, 0] >= 0).all()
    lin, ang = world.velocities()
    assert lin.shape == ang.shape == (2, 3)
    world.reset()
    assert world.poses()[0].shape == (0, 3) and world.velocities()[0].shape == (0, 3)
