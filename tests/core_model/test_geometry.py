"""Triangulation, ray helpers and rotation-from-views (core_model.geometry)."""

import math

import numpy as np
import pytest

from core_model import geometry as g


def _rays_to(point, n, rng, noise=0.0, dist=12.0):
    o = rng.normal(size=(n, 3))
    o = o / np.linalg.norm(o, axis=1, keepdims=True) * dist
    d = point[None] - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d += rng.normal(size=d.shape) * noise
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_triangulate_exact_rays_recovers_the_point():
    rng = np.random.default_rng(0)
    p = np.array([0.7, -1.2, 0.5])
    o, d = _rays_to(p, 4, rng)
    for method in ("weiszfeld", "lstsq", "gradient"):
        q, res = g.triangulate(o, d, method=method)
        assert np.linalg.norm(q - p) < (1e-3 if method == "gradient" else 1e-6), method
        assert res < 1e-3


def test_triangulate_noisy_rays_close_and_minimises_sum_of_distances():
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(20):
        p = rng.uniform(-3, 3, 3)
        o, d = _rays_to(p, 4, rng, noise=0.003)  # ~0.04 units at 12 units distance
        q, res = g.triangulate(o, d)
        errs.append(np.linalg.norm(q - p))
        ls, _ = g.triangulate(o, d, method="lstsq")
        # Weiszfeld improves the paper's objective over the least-squares start, to near the optimum
        h_q, h_ls = g.ray_distance_objective(q, o, d), g.ray_distance_objective(ls, o, d)
        assert h_q <= h_ls + 1e-9
        gd = g.triangulate_gradient(o, d)
        assert h_q <= g.ray_distance_objective(gd, o, d) * 1.01 + 1e-6
        assert res == pytest.approx(g.point_ray_distance(q, o, d).mean())
    assert np.mean(errs) < 0.1


def test_weights_pull_towards_the_trusted_rays():
    rng = np.random.default_rng(2)
    p = np.array([0.0, 0.0, 1.0])
    o, d = _rays_to(p, 3, rng)
    bad = g.look_at(o[2], p + np.array([0, 0.8, 0]))[:3, 2]  # third ray misses by ~0.8
    d2 = d.copy()
    d2[2] = bad
    q_equal, _ = g.triangulate(o, d2, method="lstsq")
    q_weighted, _ = g.triangulate(o, d2, np.array([1.0, 1.0, 0.01]), method="lstsq")
    assert np.linalg.norm(q_weighted - p) < np.linalg.norm(q_equal - p)
    assert np.linalg.norm(q_weighted - p) < 0.05


def test_single_ray_gives_foot_of_perpendicular_from_prior():
    o = np.array([[0.0, -10.0, 2.0]])
    d = np.array([[0.0, 1.0, 0.0]])
    q, res = g.triangulate(o, d)  # prior = world origin
    assert np.allclose(q, [0.0, 0.0, 2.0], atol=1e-4)
    assert res < 1e-4
    q2, _ = g.triangulate(o, d, prior=np.array([0.0, 3.0, 0.0]))
    assert np.allclose(q2, [0.0, 3.0, 2.0], atol=1e-4)
    assert g.ray_conditioning(d) == pytest.approx(0.0, abs=1e-12)


def test_parallel_rays_are_finite_and_flagged():
    o = np.array([[0.0, -10.0, 1.0], [0.0, -10.0, 1.2]])
    d = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    q, res = g.triangulate(o, d)
    assert np.all(np.isfinite(q))
    assert q[1] == pytest.approx(0.0, abs=1e-3)  # fixed by the prior along the common direction
    assert 1.0 - 1e-6 <= q[2] <= 1.2 + 1e-6
    assert res == pytest.approx(0.1, abs=1e-3)
    assert g.ray_conditioning(d) < g.PARALLEL_RAYS_CONDITION
    # two rays 1 degree apart are near-parallel, two perpendicular rays are well conditioned
    a = math.radians(1.0)
    assert g.ray_conditioning(np.array([[0, 1, 0], [math.sin(a), math.cos(a), 0]])) < g.PARALLEL_RAYS_CONDITION
    assert g.ray_conditioning(np.array([[0, 1.0, 0], [1.0, 0, 0]])) == pytest.approx(0.5)


def test_triangulate_bad_input_raises_value_error():
    with pytest.raises(ValueError, match="no rays"):
        g.triangulate(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="must both be"):
        g.triangulate(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="weights"):
        g.triangulate(np.zeros((2, 3)), np.eye(3)[:2], np.zeros(2))
    with pytest.raises(ValueError, match="unknown method"):
        g.triangulate(np.zeros((2, 3)), np.eye(3)[:2], method="magic")


def test_triangulate_batch_matches_single_and_ignores_zero_weight_slots():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2, 2, (5, 3))
    O, D, W = np.zeros((5, 4, 3)), np.zeros((5, 4, 3)), np.zeros((5, 4))
    singles = []
    for b, p in enumerate(pts):
        n = 2 + b % 3
        o, d = _rays_to(p, n, rng, noise=0.002)
        O[b, :n], D[b, :n], W[b, :n] = o, d, 1.0
        D[b, n:] = [0, 0, 1]
        O[b, n:] = 100.0  # garbage in unused slots
        singles.append(g.triangulate(o, d))
    P, R = g.triangulate_batch(O, D, W)
    for b, (q, r) in enumerate(singles):
        assert np.allclose(P[b], q, atol=1e-9)
        assert R[b] == pytest.approx(r)


def test_ray_plane_intersection():
    hit = g.ray_plane_intersection(np.array([0.0, 0, 10]), np.array([0.0, 0.6, -0.8]), 2.0)
    assert np.allclose(hit, [0, 6.0, 2.0])
    assert g.ray_plane_intersection(np.array([0.0, 0, 10]), np.array([0.0, 1, 0]), 2.0) is None
    assert g.ray_plane_intersection(np.array([0.0, 0, 10]), np.array([0.0, 0, 1.0]), 2.0) is None


@pytest.mark.parametrize("symmetry", [1, 2, 4])
def test_view_yaws_invert_the_rotation_target(symmetry):
    rng = np.random.default_rng(symmetry)
    yaw = 2.3
    cams = rng.uniform(-math.pi, math.pi, 4)
    rot = np.array([g.yaw_sincos(yaw, c, symmetry) for c in cams])
    vy = g.view_yaws(rot, cams, symmetry)
    for y in vy:
        assert g.yaw_error(y, yaw, symmetry) < 1e-9
        assert -math.pi / symmetry - 1e-9 <= y < math.pi / symmetry + 1e-9
    assert g.yaw_error(g.fuse_yaws(vy, symmetry), yaw, symmetry) < 1e-9


def test_fuse_yaws_respects_symmetry_and_weights():
    # a 2-fold shape seen at +89 and -89 degrees is at ~90 degrees (not 0, the naive mean)
    y = np.radians([89.0, -89.0])
    assert g.yaw_error(g.fuse_yaws(y, 2), math.radians(90), 2) < 1e-9
    # weights: the trusted view wins
    y = np.radians([10.0, 50.0])
    assert math.degrees(g.fuse_yaws(y, 1, np.array([1.0, 0.0]))) == pytest.approx(10.0)
    assert g.fuse_yaws(y, 0) == 0.0  # continuous symmetry
    assert np.all(g.view_yaws(np.ones((3, 2)), np.zeros(3), 0) == 0)


def test_project_is_one_implementation_for_cameras_and_arrays():
    """``Camera.project`` is ``geometry.project_with_depth``; ``geometry.project`` masks points behind."""
    from core_model.scene import Camera

    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [0.5, -0.2, -4.0]  # camera 4 units behind the origin, looking along +z (OpenCV)
    cam = Camera(K=K, world_from_camera=T, width=64, height=48)
    pts = np.array([[0.5, -0.2, 0.0], [1.5, 0.8, 1.0], [0.5, -0.2, -6.0]])
    uvz = cam.project(pts)
    np.testing.assert_array_equal(uvz, g.project_with_depth(K, T, pts))
    # the optical axis hits the principal point; depth along +z in world units
    np.testing.assert_allclose(uvz[0], [32, 24, 4.0])
    np.testing.assert_allclose(uvz[1], [32 + 100 * 1 / 5, 24 + 100 * 1 / 5, 5.0])
    assert uvz[2, 2] == pytest.approx(-2.0) and np.all(np.isfinite(uvz[2]))  # behind: finite, negative depth
    uv = g.project(K, T, pts)
    np.testing.assert_array_equal(uv[:2], uvz[:2, :2])
    assert np.all(np.isnan(uv[2]))
    assert cam.project(pts[1]).shape == (1, 3) and g.project(K, T, pts[1]).shape == (1, 2)
