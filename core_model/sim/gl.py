"""The brick world's renderer without PyBullet: OpenCV cameras as OpenGL view and projection matrices, and
the lighting and ground that TinyRenderer draws the photos with (one home for the world and for the
light renderer of inference by synthesis, ``core_model.sim.synthesis.raster``)."""

from __future__ import annotations

import numpy as np

LIGHT_DIRECTION = (-0.4, -0.6, 1.0)
"""Direction towards the light, world frame (not normalised; TinyRenderer normalises it)."""
LIGHT_AMBIENT, LIGHT_DIFFUSE, LIGHT_SPECULAR = 0.55, 0.55, 0.05
"""TinyRenderer's light coefficients: shade = min(1, ambient + diffuse * max(0, n . light)) (+ specular)."""
GROUND_COLOR = (0.78, 0.78, 0.76, 1.0)
"""RGBA of the ground as drawn (before lighting)."""
GROUND_HALF_EXTENT = 40.0
"""Half-width (world units) of the square ground about the origin; beyond it the photos show the sky."""

# TinyRenderer samples pixel columns at integer u and rows at integer v + 1 (measured); OpenCV pixel
# (u, v) has its centre at (u + 0.5, v + 0.5). These offsets on the principal point make them agree.
_CX_OFFSET, _CY_OFFSET = -0.5, 0.5


def gl_matrices(K: np.ndarray, world_from_camera: np.ndarray, width: int, height: int,
                near: float = 0.05, far: float = 100.0) -> tuple[list[float], list[float]]:
    """PyBullet (view, projection) matrices, 16 floats each, column-major, of an OpenCV camera.

    ``K`` is 3x3 (pixels), ``world_from_camera`` 4x4 (OpenCV: x right, y down, z forward).
    OpenGL's camera looks down -z with y up, hence ``view = diag(1, -1, -1, 1) @ camera_from_world``.
    """
    view = np.diag([1.0, -1.0, -1.0, 1.0]) @ np.linalg.inv(np.asarray(world_from_camera, dtype=np.float64))
    fx, fy = float(K[0, 0]), float(K[1, 1])
    cx, cy = float(K[0, 2]) + _CX_OFFSET, float(K[1, 2]) + _CY_OFFSET
    skew = float(K[0, 1])
    w, h = float(width), float(height)
    proj = np.array([
        [2 * fx / w, -2 * skew / w, 1 - 2 * cx / w, 0.0],
        [0.0, 2 * fy / h, 2 * cy / h - 1, 0.0],
        [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
        [0.0, 0.0, -1.0, 0.0],
    ])
    return view.T.flatten().tolist(), proj.T.flatten().tolist()
