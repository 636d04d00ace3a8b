"""RGB-D: fuse the views' depth into one point cloud, and refine a brick's pose by ICP (open3d).

::

    from annotation.depth import fuse_depth, refine_pose_icp
    points, colors = fuse_depth(scene)                 # (N, 3) world units, (N, 3) float RGB in [0, 1]
    res = refine_pose_icp(points, lib.shapes["cube"], position, yaw)
    res["position"], res["yaw"], res["fitness"], res["rmse"]

The ICP aligns the observed points inside the brick's box at the current pose (source) to the library's shape template at the
current pose (target) with open3d's point-to-point ICP; after every round the rigid update is
projected onto the brick's freedoms (translation + yaw about z), so the brick never tilts.
"""

from __future__ import annotations

import math

import numpy as np

from core_model.geometry import quat_from_yaw, quat_to_matrix
from core_model.library import Shape
from core_model.scene import Scene


def backproject(depth: np.ndarray, K: np.ndarray, world_from_camera: np.ndarray, stride: int = 1) -> np.ndarray:
    """(H, W) depth along the optical axis (world units, 0/inf/NaN = none) -> (N, 3) world points.

    Pixel (u, v) is taken at its centre (u + 0.5, v + 0.5), as ``core_model.sim.world`` renders.
    """
    h, w = depth.shape
    vs, us = np.mgrid[0:h:stride, 0:w:stride]
    d = depth[vs, us].astype(np.float64)
    ok = np.isfinite(d) & (d > 0)
    uv1 = np.stack([us[ok] + 0.5, vs[ok] + 0.5, np.ones(ok.sum())], axis=1)
    cam = (uv1 @ np.linalg.inv(K).T) * d[ok][:, None]
    return cam @ world_from_camera[:3, :3].T + world_from_camera[:3, 3]


def fuse_depth(scene: Scene, *, voxel: float = 0.02, stride: int = 1, min_z: float | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Fuse every view with depth into one cloud: ((N, 3) world points, (N, 3) colours in [0, 1]).

    Points are voxel-downsampled (``voxel`` world units) with open3d; ``min_z`` drops points below it
    (e.g. 0.01 to remove the ground).
    """
    import open3d as o3d

    pts, cols = [], []
    for k, cam in enumerate(scene.cameras):
        d = scene.depth(k)
        if d is None:
            continue
        p = backproject(d, cam.K, cam.world_from_camera, stride)
        h, w = d.shape
        vs, us = np.mgrid[0:h:stride, 0:w:stride]
        ok = np.isfinite(d[vs, us]) & (d[vs, us] > 0)
        try:
            rgb = scene.image(k)[vs[ok], us[ok]] / 255.0
        except (OSError, FileNotFoundError):
            rgb = np.full((len(p), 3), 0.7)
        pts.append(p)
        cols.append(rgb)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(pts)))
    pc.colors = o3d.utility.Vector3dVector(np.concatenate(cols))
    if voxel > 0:
        pc = pc.voxel_down_sample(voxel)
    p, c = np.asarray(pc.points), np.asarray(pc.colors)
    if min_z is not None:
        keep = p[:, 2] >= min_z
        p, c = p[keep], c[keep]
    return p, c


def refine_pose_icp(points: np.ndarray, shape: Shape, position, yaw: float, *, radius: float | None = None,
                    max_distance: float | None = None, rounds: int = 15, ground_z: float = 0.02,
                    margin: float | None = None, keep_z: bool = True) -> dict:
    """ICP of the observed ``points`` (N, 3) near a brick against its library template.

    Args:
        points: fused cloud, world units.
        shape: the brick's library shape (its ``points`` template, (1024, 3), brick frame).
        position, yaw: the starting pose (body centre, radians).
        radius: points within this distance of the start centre are used (default: 0.75 x the
            shape's diagonal + 0.1).
        max_distance: ICP correspondence distance (default: 0.3 x the diagonal).
        rounds: ICP rounds, each followed by projection onto translation + yaw.
        ground_z: points at or below this height are ignored (the ground plane).
        keep_z: keep the centre height (a snapped brick rests on its support; points of the brick above
            it would otherwise lift it). False lets ICP move it vertically too.
        margin: each round uses the points inside the brick's box at the current pose grown by this
            (default a quarter of its smallest side), so touching neighbours do not pull it.
    Returns ``{"position": (3,), "yaw": float, "fitness": float, "rmse": float, "points": int}``.
    Raises ValueError when fewer than 20 points lie near the brick.
    """
    import open3d as o3d

    pos = np.asarray(position, np.float64).copy()
    diag = float(np.linalg.norm(shape.size))
    radius = radius or 0.75 * diag + 0.1
    max_distance = max_distance or 0.3 * diag
    margin = 0.25 * float(min(shape.size)) if margin is None else margin
    pts = np.asarray(points, np.float64)
    pts = pts[(np.linalg.norm(pts - pos, axis=1) <= radius) & (pts[:, 2] > ground_z)]
    template = np.asarray(shape.points, np.float64)
    fitness = rmse = 0.0
    n_used = 0
    for r in range(rounds):
        shrink = 0.75 ** r  # coarse to fine: the crop and the correspondence distance tighten each round
        half = np.asarray(shape.size, np.float64) / 2 + max(margin * shrink, 0.02)
        R = quat_to_matrix(quat_from_yaw(yaw))
        local = (pts - pos) @ R  # crop to the brick's box at the current pose (+ margin): neighbours stay out
        near = pts[np.all(np.abs(local) <= half, axis=1)]
        n_used = len(near)
        if n_used < 20:
            raise ValueError(f"only {n_used} depth points near the brick (need 20); is there depth in the views?")
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(near))
        tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(template @ R.T + pos))
        res = o3d.pipelines.registration.registration_icp(
            src, tgt, max(max_distance * shrink, 0.03), np.eye(4), o3d.pipelines.registration.TransformationEstimationPointToPoint(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=10))
        fitness, rmse = float(res.fitness), float(res.inlier_rmse)
        T = np.linalg.inv(np.asarray(res.transformation))  # template update: scene <- template
        dyaw = math.atan2(T[1, 0], T[0, 0])
        new_pos = T[:3, :3] @ pos + T[:3, 3]  # the centre goes where the update sends it; only yaw is kept
        if keep_z:
            new_pos[2] = pos[2]
        step = np.linalg.norm(new_pos - pos) + abs(dyaw)
        pos, yaw = new_pos, yaw + dyaw
        if step < 1e-5 and shrink < 0.1:
            break
    return {"position": pos, "yaw": float(math.atan2(math.sin(yaw), math.cos(yaw))), "fitness": fitness,
            "rmse": rmse, "points": int(n_used)}
