"""The rotation-angle and tilt helpers of core_model.geometry (radians), which the step player and the CLEVR
generator both use, and the batched quaternion rotation of BrickWorld.poses."""

import math

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw, quat_rotate, quat_to_matrix, rotation_angle, tilt_angle


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def test_rotation_angle_is_the_angle_between_two_rotations():
    assert rotation_angle(quat_from_yaw(0.3), quat_from_yaw(0.3)) == pytest.approx(0.0, abs=1e-7)
    assert rotation_angle(quat_from_yaw(0.0), quat_from_yaw(math.radians(30))) == pytest.approx(math.radians(30))
    q = _axis_angle([1, 2, 3], 0.7)
    assert rotation_angle(q, -q) == pytest.approx(0.0, abs=1e-7)  # q and -q: the same rotation
    assert rotation_angle(q, 3.0 * q) == pytest.approx(0.0, abs=1e-7)  # normalised first
    assert rotation_angle([1, 0, 0, 0], q) == pytest.approx(0.7)
    assert rotation_angle([1, 0, 0, 0], _axis_angle([0, 1, 0], math.pi)) == pytest.approx(math.pi)
    a = np.stack([quat_from_yaw(y) for y in (0.0, 0.1, -0.5)])
    out = rotation_angle(a, quat_from_yaw(0.0))  # (3, 4) against (4,): broadcast
    assert out.shape == (3,) and np.allclose(out, [0.0, 0.1, 0.5], atol=1e-7)
    assert isinstance(rotation_angle(a[0], a[1]), float)


def test_tilt_angle_ignores_yaw_and_measures_the_lean():
    for yaw in (0.0, 1.0, -2.5):
        assert tilt_angle(quat_from_yaw(yaw)) == pytest.approx(0.0, abs=1e-7)
    assert tilt_angle(_axis_angle([1, 0, 0], math.radians(10))) == pytest.approx(math.radians(10))
    assert tilt_angle(_axis_angle([1, 1, 0], math.pi)) == pytest.approx(math.pi)  # upside down
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))  # not unit: normalised first
    ref = np.arccos(np.clip([quat_to_matrix(x)[2, 2] for x in q], -1, 1))
    np.testing.assert_allclose(tilt_angle(q), ref, atol=1e-9)
    assert isinstance(tilt_angle(q[0]), float)


def test_quat_rotate_matches_the_rotation_matrix():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(7, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(7, 3))
    ref = np.stack([quat_to_matrix(a) @ b for a, b in zip(q, v)])
    np.testing.assert_allclose(quat_rotate(q, v), ref, atol=1e-12)
    np.testing.assert_allclose(quat_rotate(q[0], v[0]), ref[0], atol=1e-12)
