"""Geometry: rotations, cameras, projection and rays. Plain functions over numpy arrays.

Conventions (docs/format.md): world z up, ground z = 0; cameras in the OpenCV convention
(x right, y down, z forward); quaternions (w, x, y, z); pixel (u, v) with origin top-left.
"""

from __future__ import annotations

import math

import numpy as np

# ----------------------------------------------------------------------------- rotations


def quat_from_yaw(yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw`` radians about +z."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) unit quaternion of a 3x3 rotation matrix, with w >= 0."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def quat_xyzw(q_wxyz: np.ndarray) -> list[float]:
    """(w, x, y, z) -> [x, y, z, w] (PyBullet's and scipy's order)."""
    w, x, y, z = q_wxyz
    return [float(x), float(y), float(z), float(w)]


def quat_wxyz(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array([w, x, y, z], dtype=np.float64)


def yaw_from_quat(q: np.ndarray) -> float:
    """Yaw (radians, about z) of a rotation: the heading of its x axis on the ground plane."""
    R = quat_to_matrix(q)
    return float(math.atan2(R[1, 0], R[0, 0]))


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def yaw_error(pred: float, true: float, symmetry: int) -> float:
    """Smallest absolute yaw difference (radians) modulo the shape's z-symmetry order.

    ``symmetry`` 0 means continuous symmetry (error 0); 1 means none (period 2 pi); m means 2 pi / m.
    """
    if symmetry == 0:
        return 0.0
    period = 2 * math.pi / max(symmetry, 1)
    d = (pred - true) % period
    return float(min(d, period - d))


def pose_matrix(position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    """4x4 world_from_object of a position and a (w, x, y, z) quaternion."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(quaternion)
    T[:3, 3] = position
    return T


# ----------------------------------------------------------------------------- cameras


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 world_from_camera (OpenCV convention) for a camera at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    f /= np.linalg.norm(f)
    up = np.asarray(up, dtype=np.float64)
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:
        r = np.cross(f, np.array([0.0, 1.0, 0.0]))
    r /= np.linalg.norm(r)
    d = np.cross(f, r)  # camera y points down in the image
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, d, f, eye
    return T


def intrinsics(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """3x3 K of a pinhole camera with square pixels, principal point at the image centre."""
    fy = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2)
    return np.array([[fy, 0.0, width / 2], [0.0, fy, height / 2], [0.0, 0.0, 1.0]])


def camera_yaw(world_from_camera: np.ndarray) -> float:
    """Heading (radians about world z) of the camera's optical axis projected on the ground."""
    f = np.asarray(world_from_camera)[:3, 2]
    return float(math.atan2(f[1], f[0]))


def project(K: np.ndarray, world_from_camera: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixels (u, v). Points behind the camera give NaN."""
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    cfw = np.linalg.inv(world_from_camera)
    cam = pts @ cfw[:3, :3].T + cfw[:3, 3]
    uvw = cam @ np.asarray(K, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    uv[cam[:, 2] <= 1e-9] = np.nan
    return uv


def pixel_rays(K: np.ndarray, world_from_camera: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rays through pixels: ((N, 3) origins = the camera centre, (N, 3) unit directions), world frame."""
    uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
    homog = np.concatenate([uv, np.ones((len(uv), 1))], axis=1)
    d_cam = homog @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T
    d = d_cam @ np.asarray(world_from_camera)[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.repeat(np.asarray(world_from_camera)[None, :3, 3], len(uv), axis=0)
    return o, d


def point_ray_distance(point: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(L,) perpendicular distances from a 3D point to L lines (unit directions)."""
    v = np.asarray(point)[None, :] - origins
    t = np.sum(v * directions, axis=1, keepdims=True)
    return np.linalg.norm(v - t * directions, axis=1)
