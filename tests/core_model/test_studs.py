"""The LEGO stud-grid rule (core_model.studs): odd and even footprints, quarter turns, plate layers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from core_model.library import LEGO_PLATE_HEIGHT, load_library
from core_model.studs import quarter_turns, snap_pose, snap_position, snap_yaw, snap_z, turned_footprint

LEGO_SAMPLES = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "lego"


@pytest.fixture(scope="module")
def lego():
    return load_library("lego")


def test_even_footprint_centres_on_cell_corners(lego):
    p = snap_position(lego.shapes["brick_2x4"], [0.3, -1.7, 0.6], 0.0)
    np.testing.assert_array_equal(p, [0.0, -2.0, 0.6])


def test_odd_footprint_centres_on_stud_centres(lego):
    p = snap_position(lego.shapes["plate_1x1"], [0.3, -1.7, 0.2], 0.0)
    np.testing.assert_array_equal(p, [0.5, -1.5, 0.2])
    # 2 x 3: even along x, odd along y
    p = snap_position(lego.shapes["brick_2x3"], [2.4, 2.4, 0.6], 0.0)
    np.testing.assert_array_equal(p, [2.0, 2.5, 0.6])


@pytest.mark.parametrize("yaw", [math.pi / 2, -math.pi / 2, 3 * math.pi / 2, math.pi / 2 + 0.3])
def test_a_quarter_turn_swaps_the_footprint(lego, yaw):
    shape = lego.shapes["brick_2x3"]
    assert turned_footprint(shape, yaw) == (3, 2)
    p = snap_position(shape, [2.4, 2.4, 0.6], yaw)
    np.testing.assert_array_equal(p, [2.5, 2.0, 0.6])  # now 3 studs along x (odd), 2 along y (even)


@pytest.mark.parametrize("yaw", [0.0, math.pi, -math.pi, 2 * math.pi, 0.7])
def test_half_and_whole_turns_keep_the_footprint(lego, yaw):
    assert turned_footprint(lego.shapes["brick_2x3"], yaw) == (2, 3)


def test_yaw_snaps_to_the_nearest_quarter_turn_wrapped():
    assert snap_yaw(0.3) == 0.0
    assert snap_yaw(1.2) == pytest.approx(math.pi / 2)
    assert snap_yaw(-1.2) == pytest.approx(-math.pi / 2)
    assert snap_yaw(math.pi) == pytest.approx(-math.pi)  # wrapped to [-pi, pi)
    assert snap_yaw(5 * math.pi / 2 + 0.1) == pytest.approx(math.pi / 2)
    assert quarter_turns(3 * math.pi / 2) == 3 and quarter_turns(-0.2) == 0


def test_z_snaps_bottoms_to_plate_layers_never_below_ground():
    h = 1.2  # a brick: three plates
    assert snap_z(0.6, h) == pytest.approx(0.6)
    assert snap_z(0.6 + 0.15, h) == pytest.approx(0.6)  # bottom 0.15: layer 0
    assert snap_z(0.6 + 0.25, h) == pytest.approx(0.6 + LEGO_PLATE_HEIGHT)  # bottom 0.25: layer 1
    assert snap_z(0.6 + 5 * LEGO_PLATE_HEIGHT + 0.1, h) == pytest.approx(0.6 + 5 * LEGO_PLATE_HEIGHT)
    assert snap_z(-3.0, h) == pytest.approx(0.6)  # never under the ground
    assert snap_z(0.2, 0.4) == pytest.approx(0.2)  # a plate on the ground


def test_snap_pose_is_a_projection(lego):
    rng = np.random.default_rng(0)
    for name, shape in lego.shapes.items():
        for _ in range(20):
            p, y = snap_pose(shape, rng.uniform(-5, 5, 3), rng.uniform(-7, 7))
            assert -math.pi <= y < math.pi and math.isclose(y / (math.pi / 2), round(y / (math.pi / 2)), abs_tol=1e-12)
            p2, y2 = snap_pose(shape, p, y)
            np.testing.assert_array_equal(p2, p)
            assert y2 == y, name
            bottom = p[2] - shape.height / 2
            assert bottom >= 0 and math.isclose(bottom / LEGO_PLATE_HEIGHT, round(bottom / LEGO_PLATE_HEIGHT), abs_tol=1e-9)


def test_input_is_not_modified(lego):
    pos = np.array([0.3, 0.2, 5.0])
    out, _ = snap_pose(lego.shapes["brick_2x4"], pos, 0.3)
    np.testing.assert_array_equal(pos, [0.3, 0.2, 5.0])
    np.testing.assert_array_equal(out, [0.0, 0.0, 5.0])


def test_the_generator_places_bricks_on_this_grid(lego):
    from core_model.scene import load_scene

    n = 0
    for folder in sorted(f for f in LEGO_SAMPLES.iterdir() if (f / "scene.json").exists()):
        scene = load_scene(folder)
        for b in scene.bricks:
            p, y = snap_pose(lego.shapes[b.shape], b.position, b.yaw)
            np.testing.assert_allclose(p, b.position, atol=1e-9)
            assert abs(math.remainder(y - b.yaw, 2 * math.pi)) < 1e-9
            n += 1
    assert n > 10
