"""Camera rigs of the paper's appendix: cameras around the model, jittered, looking at it.

Camera k of n (default n = 4: right-back, left-back, left-front, right-front, the front being the -y side)
sits at azimuth
``45 + 360 k / n`` degrees (+-30 for four cameras, scaled down for more), elevation ``45 +- 15`` degrees,
distance 12 from the origin, its translation then jittered uniformly inside a sphere of radius 1.5,
and looks at ``target`` (the model centre). Pinhole, square pixels, principal point at the image centre.
"""

from __future__ import annotations

import math

import numpy as np

from core_model.geometry import intrinsics, look_at
from core_model.scene import Camera

DISTANCE = 12.0
JITTER_RADIUS = 1.5
ELEVATION_DEG = (45.0, 15.0)  # mean, +- half range
AZIMUTH_JITTER_DEG = 30.0
NAMES4 = ("right_back", "left_back", "left_front", "right_front")  # azimuth 45, 135, 225, 315


def sample_cameras(rng: np.random.Generator, *, views: int = 4, image_size: int = 224, fov_deg: float = 34.0,
                   target=(0.0, 0.0, 0.0), distance: float = DISTANCE, jitter: float = JITTER_RADIUS) -> list[Camera]:
    """``views`` (1..8) cameras as in the paper's appendix.

    Args:
        rng: the scene's random generator.
        image_size: width = height in pixels.
        fov_deg: vertical (= horizontal) field of view, degrees.
        target: (3,) world point every camera looks at.
        distance: distance of the unjittered camera from the origin.
        jitter: radius of the sphere inside which the translation is jittered.
    Returns a list of :class:`Camera`; names are ``right_back`` etc. for four views, ``view_k`` otherwise.
    """
    if not 1 <= views <= 8:
        raise ValueError(f"views must be 1..8, got {views}")
    az_jit = AZIMUTH_JITTER_DEG * min(1.0, 4.0 / views)
    K = intrinsics(image_size, image_size, fov_deg)
    cams = []
    for k in range(views):
        az = math.radians(45.0 + 360.0 * k / views + rng.uniform(-az_jit, az_jit))
        el = math.radians(ELEVATION_DEG[0] + rng.uniform(-ELEVATION_DEG[1], ELEVATION_DEG[1]))
        eye = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        d = rng.normal(size=3)
        eye = eye + d / np.linalg.norm(d) * jitter * rng.uniform() ** (1 / 3)  # uniform in the ball
        name = NAMES4[k] if views == 4 else f"view_{k}"
        cams.append(Camera(K=K.copy(), world_from_camera=look_at(eye, np.asarray(target, float)),
                           width=image_size, height=image_size, image=f"view_{k}.png", mask=f"mask_{k}.png",
                           name=name))
    return cams
