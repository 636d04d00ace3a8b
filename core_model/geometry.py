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


def project_with_depth(K: np.ndarray, world_from_camera: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pinhole projection: (N, 3) world points -> (N, 3) rows (u, v, z).

    ``K`` (3x3, pixels) and ``world_from_camera`` (4x4, OpenCV: x right, y down, z forward); (u, v) are
    pixels (origin top-left), z the depth along the optical axis in world units. Points behind the
    camera (z < 0) keep their (mirrored) pixel coordinates, a point at z = 0 gives inf/NaN: callers that
    need "in front" test z (``Camera.project`` is this function; :func:`project` masks z <= 0).
    """
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    cfw = np.linalg.inv(world_from_camera)
    cam = (cfw[:3, :3] @ pts.T + cfw[:3, 3:4]).T
    uvw = (np.asarray(K, dtype=np.float64) @ cam.T).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    return np.concatenate([uv, cam[:, 2:3]], axis=1)


def project(K: np.ndarray, world_from_camera: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixels (u, v) (:func:`project_with_depth`); points behind the camera give NaN."""
    uvz = project_with_depth(K, world_from_camera, points)
    uv = uvz[:, :2].copy()
    uv[uvz[:, 2] <= 1e-9] = np.nan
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


# ----------------------------------------------------------------------------- triangulation

#: Rays whose normal matrix has a smallest/largest eigenvalue ratio below this are "near-parallel":
#: the point along their common direction is then fixed by the regulariser, not by the rays
#: (about 2.6 degrees between two rays). See :func:`ray_conditioning`.
PARALLEL_RAYS_CONDITION = 1e-3


def _normal_matrices(directions: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(B, 3, 3) A_b = sum_l w_bl (I - d_bl d_bl^T) for unit directions (B, L, 3), weights (B, L)."""
    s = w.sum(axis=1)
    return s[:, None, None] * np.eye(3)[None] - np.matmul((directions * w[..., None]).transpose(0, 2, 1), directions)


def ray_conditioning(directions: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray | float:
    """How well rays fix a point: smallest / largest eigenvalue of sum_i w_i (I - d_i d_i^T).

    ``directions`` (L, 3) -> a float; (B, L, 3) with ``weights`` (B, L) -> (B,) array.
    0 for a single ray or parallel rays; 0.5 for two perpendicular rays. Below
    :data:`PARALLEL_RAYS_CONDITION` the rays are treated as near-parallel.
    """
    d = np.asarray(directions, dtype=np.float64)
    single = d.ndim == 2
    d = d[None] if single else d
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    w = np.ones(d.shape[:2]) if weights is None else np.asarray(weights, dtype=np.float64).reshape(d.shape[:2])
    ev = np.linalg.eigvalsh(_normal_matrices(d, w))
    c = np.where(ev[:, -1] > 0, ev[:, 0] / np.where(ev[:, -1] > 0, ev[:, -1], 1.0), 0.0)
    return float(c[0]) if single else c


def triangulate(
    origins: np.ndarray,
    directions: np.ndarray,
    weights: np.ndarray | None = None,
    method: str = "weiszfeld",
    *,
    prior: np.ndarray | None = None,
    iterations: int = 10,
    smoothing: float = 1e-3,
) -> tuple[np.ndarray, float]:
    """The 3D point nearest to L rays, and its residual.

    Args:
        origins: (L, 3) ray origins (world units).
        directions: (L, 3) ray directions (normalised here).
        weights: (L,) non-negative weights (e.g. view confidences); default all 1.
        method: ``"weiszfeld"`` (default): the weighted least-squares point in closed form (minimises
            sum w_i d_i^2), then ``iterations`` Weiszfeld steps (iteratively re-weighted least squares
            with weights w_i / sqrt(d_i^2 + smoothing^2)) towards the minimiser of sum w_i d_i, the
            paper's objective h(Z) (eq. 9). The smoothing keeps the steps from sticking to one ray (the
            classic Weiszfeld stall); it changes h at the optimum by less than L * smoothing.
            ``"lstsq"``: the closed-form point only. ``"gradient"``: the paper's solver, plain gradient
            descent on h(Z), kept for comparison (:func:`triangulate_gradient`, ~600x slower (docs/metrics.md)).
        prior: (3,) point that fixes what the rays leave free (default: the world origin, the centre
            of a scene). A tiny Tikhonov term 1e-9 * trace(A) * |Z - prior|^2 is added to the normal
            equations, so the result is always finite.
        iterations: Weiszfeld steps (10 bring h within ~0.2 % of its minimum for 2-4 rays).
        smoothing: world units (see ``method``).

    Returns:
        (point (3,), residual) where residual is the plain mean distance (world units) of the rays
        to the point (the weights are not applied to it).

    Degenerate input (documented behaviour):
        * one ray, or exactly parallel rays: the point is the foot of the perpendicular from ``prior``
          on the (mean) ray; the residual is then 0 (one ray) or the spread of the rays. Use
          :func:`ray_conditioning` to detect this; ``core_model.predict`` then intersects the ray with
          the supporting plane instead.
        * near-parallel rays (:func:`ray_conditioning` < :data:`PARALLEL_RAYS_CONDITION`): solved as
          usual, but the depth along the rays is poorly determined (large error from small noise).
        * no rays, mismatched shapes, negative or all-zero weights: ``ValueError``.

    :func:`triangulate_batch` does the same for many bricks at once (what ``core_model.predict`` uses).
    """
    o = np.atleast_2d(np.asarray(origins, dtype=np.float64))
    d = np.atleast_2d(np.asarray(directions, dtype=np.float64))
    if o.shape != d.shape or o.ndim != 2 or o.shape[1] != 3:
        raise ValueError(f"triangulate: origins and directions must both be (L, 3), got {o.shape} and {d.shape}")
    if len(o) == 0:
        raise ValueError("triangulate: no rays")
    w = np.ones(len(o)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(w) != len(o) or np.any(w < 0) or not np.any(w > 0):
        raise ValueError("triangulate: weights must be (L,), non-negative and not all zero")
    if method == "gradient":
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        p = triangulate_gradient(o, d, w)
        return p, float(point_ray_distance(p, o, d).mean())
    if method not in ("weiszfeld", "lstsq"):
        raise ValueError(f"triangulate: unknown method {method!r} (weiszfeld, lstsq, gradient)")
    p, r = triangulate_batch(o[None], d[None], w[None], prior=prior, method=method, iterations=iterations,
                             smoothing=smoothing)
    return p[0], float(point_ray_distance(p[0], o, d / np.linalg.norm(d, axis=1, keepdims=True)).mean())


def triangulate_batch(
    origins: np.ndarray,
    directions: np.ndarray,
    weights: np.ndarray,
    *,
    prior: np.ndarray | None = None,
    method: str = "weiszfeld",
    iterations: int = 10,
    smoothing: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`triangulate` for B points at once, L ray slots each (a ray with weight 0 is ignored).

    Args:
        origins, directions: (B, L, 3); weights: (B, L) >= 0 with at least one positive per row.
        prior: (3,) or (B, 3), default the world origin.
    Returns:
        ((B, 3) points, (B,) mean distance of each point's weighted (w > 0) rays).
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    w = np.asarray(weights, dtype=np.float64)
    B = o.shape[0]
    prior = np.zeros((B, 3)) if prior is None else np.broadcast_to(np.asarray(prior, dtype=np.float64), (B, 3))
    eye = np.eye(3)[None]
    do = (d * o).sum(axis=-1)  # (B, L) d . o

    def solve(wi: np.ndarray) -> np.ndarray:
        A = _normal_matrices(d, wi)
        rhs = np.matmul(wi[:, None, :], o - do[..., None] * d)[:, 0]
        lam = 1e-9 * np.trace(A, axis1=1, axis2=2)[:, None]
        return np.linalg.solve(A + lam[:, :, None] * eye, (rhs + lam * prior)[..., None])[..., 0]

    def distances(p: np.ndarray) -> np.ndarray:
        v = p[:, None, :] - o
        perp = v - (v * d).sum(axis=-1, keepdims=True) * d
        return np.sqrt((perp * perp).sum(axis=-1))

    p = solve(w)
    if method == "weiszfeld":
        eps2 = smoothing * smoothing
        for _ in range(iterations):
            dist = distances(p)
            p = solve(w / np.sqrt(dist * dist + eps2))
    used = w > 0
    residual = (distances(p) * used).sum(axis=1) / np.maximum(used.sum(axis=1), 1)
    return p, residual


def ray_distance_objective(point: np.ndarray, origins: np.ndarray, directions: np.ndarray,
                           weights: np.ndarray | None = None) -> float:
    """h(Z) = sum_i w_i d(Z, R_i), the paper's triangulation objective (world units)."""
    dist = point_ray_distance(point, origins, directions)
    return float(np.sum(dist if weights is None else np.asarray(weights) * dist))


def triangulate_gradient(
    origins: np.ndarray, directions: np.ndarray, weights: np.ndarray | None = None,
    *, steps: int = 3000, lr: float = 0.05, decay: float = 0.998,
) -> np.ndarray:
    """The paper's solver: gradient descent on h(Z) = sum_i w_i d(Z, R_i) (section 3.5).

    Starts at the centroid of the ray origins and takes ``steps`` steps of size lr * decay^t
    along -grad h / sum(w) (grad d_i = (I - d d^T)(Z - O_i) / d_i). Returns the point (3,).
    Kept to compare against :func:`triangulate` (``core_model.bench``); it is ~600x slower (docs/metrics.md).
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    w = np.ones(len(o)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    p = o.mean(axis=0)
    step = lr
    for _ in range(steps):
        v = p - o
        perp = v - np.sum(v * d, axis=1, keepdims=True) * d  # (L, 3)
        dist = np.linalg.norm(perp, axis=1, keepdims=True)
        grad = np.sum(w[:, None] * perp / np.maximum(dist, 1e-9), axis=0)
        p = p - step * grad
        step *= decay
    return p


def ray_plane_intersection(origin: np.ndarray, direction: np.ndarray, z: float) -> np.ndarray | None:
    """Point (3,) where the ray O + t D (t > 0) meets the horizontal plane at height ``z``; None if it does not."""
    o = np.asarray(origin, dtype=np.float64)
    dvec = np.asarray(direction, dtype=np.float64)
    if abs(dvec[2]) < 1e-9:
        return None
    t = (z - o[2]) / dvec[2]
    if t <= 0:
        return None
    return o + t * dvec


# ----------------------------------------------------------------------------- rotation from views


def view_yaws(rotation: np.ndarray, camera_yaws: np.ndarray, symmetry: int) -> np.ndarray:
    """World yaw (radians) of one brick as read from each view.

    Args:
        rotation: (K, 2) network output (sin(m phi), cos(m phi)), phi = yaw - camera_yaw(view k).
        camera_yaws: (K,) :func:`camera_yaw` of each view.
        symmetry: z-symmetry order m of the shape (0 = continuous, 1 = none).

    Returns:
        (K,) yaw in [-pi/m, pi/m) (the canonical representative modulo the symmetry); zeros when
        the shape is continuously symmetric.
    """
    r = np.asarray(rotation, dtype=np.float64).reshape(-1, 2)
    cy = np.asarray(camera_yaws, dtype=np.float64).reshape(-1)
    if symmetry == 0:
        return np.zeros(len(r))
    m = max(int(symmetry), 1)
    m_phi = np.arctan2(r[:, 0], r[:, 1])
    return wrap_angle(m_phi + m * cy) / m


def fuse_yaws(yaws: np.ndarray, symmetry: int, weights: np.ndarray | None = None) -> float:
    """Circular mean of per-view yaws modulo the symmetry: atan2(sum w sin(m y), sum w cos(m y)) / m.

    Returns the yaw in [-pi/m, pi/m); 0 for a continuously symmetric shape (or an undefined mean).
    """
    if symmetry == 0 or len(yaws) == 0:
        return 0.0
    m = max(int(symmetry), 1)
    y = np.asarray(yaws, dtype=np.float64)
    w = np.ones(len(y)) if weights is None else np.asarray(weights, dtype=np.float64)
    s, c = float(np.sum(w * np.sin(m * y))), float(np.sum(w * np.cos(m * y)))
    if abs(s) < 1e-12 and abs(c) < 1e-12:
        return 0.0
    return float(wrap_angle(math.atan2(s, c)) / m)


def yaw_sincos(yaw: float, camera_yaw_: float, symmetry: int) -> np.ndarray:
    """(2,) the rotation target (sin(m phi), cos(m phi)) of a brick of world ``yaw`` in a view (inverse of :func:`view_yaws`)."""
    m = max(int(symmetry), 1)
    phi = yaw - camera_yaw_
    return np.array([math.sin(m * phi), math.cos(m * phi)])


def rotation_angle(q1, q2):
    """Angle (radians, in [0, pi]) of the rotation between two (w, x, y, z) quaternions.

    ``q`` and ``-q`` are the same rotation (the angle is taken on ``|q1 . q2|``); the quaternions are
    normalised first. Arrays of shape (..., 4) broadcast and give an array of angles; two (4,) give a float.
    """
    q1, q2 = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
    norms = np.linalg.norm(q1, axis=-1) * np.linalg.norm(q2, axis=-1)
    d = np.abs((q1 * q2).sum(-1)) / np.maximum(norms, 1e-12)
    out = 2.0 * np.arccos(np.minimum(1.0, d))
    return float(out) if out.ndim == 0 else out


def tilt_angle(q):
    """Angle (radians, in [0, pi]) between the z axis of a brick rotated by the (w, x, y, z) quaternion ``q``
    and world z: 0 for an upright brick (any yaw), pi upside down. Normalised first; (..., 4) arrays give
    an array of angles, a (4,) a float."""
    q = np.asarray(q, dtype=np.float64)
    x, y = q[..., 1], q[..., 2]
    zz = 1.0 - 2.0 * (x * x + y * y) / np.maximum((q * q).sum(-1), 1e-24)  # R[2, 2] of quat_to_matrix
    out = np.arccos(np.clip(zz, -1.0, 1.0))
    return float(out) if out.ndim == 0 else out


def quat_rotate(q, v):
    """Vectors ``v`` (..., 3) rotated by unit (w, x, y, z) quaternions ``q`` (..., 4), broadcast row by row:
    ``v + 2 w (u x v) + 2 u x (u x v)`` with u = (x, y, z) (for many rows, cheaper than a matrix per row)."""
    q, v = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    w, u = q[..., :1], q[..., 1:]

    def cross(a, b):  # np.cross costs ~10x more on a few rows
        return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                         a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)

    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)
