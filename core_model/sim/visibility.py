"""What each camera sees of each brick: unoccluded silhouettes and visible fractions.

The generators store these per brick and view (``visible_pixels``, ``visible_fraction``); the annotation
export measures real captures with the same functions, so the two kinds of test set are comparable.
"""

from __future__ import annotations

import numpy as np

from core_model.scene import Camera

from .world import BrickWorld


def silhouette_pixels(vertices_world: np.ndarray, camera: Camera) -> np.ndarray:
    """(H, W) bool unoccluded silhouette of a convex-ish brick: filled convex hull of its projected vertices.

    Pixel (u, v) is inside when its centre (u + 0.5, v + 0.5) is, as the renderer samples.
    """
    import cv2

    uvz = camera.project(vertices_world)
    img = np.zeros((camera.height, camera.width), np.uint8)
    if np.any(uvz[:, 2] <= 1e-6):
        return img.astype(bool)
    pts = uvz[:, :2] - 0.5
    hull = cv2.convexHull(np.round(pts * 16).astype(np.int32))
    cv2.fillConvexPoly(img, hull, 1, lineType=cv2.LINE_8, shift=4)
    return img.astype(bool)


def silhouette_area(vertices_world: np.ndarray, camera: Camera) -> float:
    """Area (pixels) of the convex hull of the projected vertices, *not* clipped to the image.

    Parts outside the image count as hidden, so a brick cut by the image border has a lower fraction.
    """
    import cv2

    uvz = camera.project(vertices_world)
    if np.any(uvz[:, 2] <= 1e-6):
        return float("inf")
    return float(cv2.contourArea(cv2.convexHull(uvz[:, :2].astype(np.float32))))


def visibility(world: BrickWorld, cameras: list[Camera], masks: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per brick and view: ((N, K) visible pixel counts, (N, K) fraction of the unoccluded silhouette).

    The visible count comes from the rendered instance mask; the unoccluded silhouette area from
    :func:`silhouette_area` (no re-rendering; the part outside the image counts as hidden).
    """
    n, k = len(world), len(cameras)
    pixels = np.zeros((n, k), dtype=np.int64)
    frac = np.zeros((n, k), dtype=np.float64)
    for v, (cam, m) in enumerate(zip(cameras, masks)):
        counts = np.bincount(m.ravel(), minlength=n + 1)
        for i in range(n):
            pixels[i, v] = counts[i + 1]
            if counts[i + 1] == 0:
                continue
            area = silhouette_area(world.world_vertices(i), cam)
            frac[i, v] = min(1.0, counts[i + 1] / max(area, 1.0))
    return pixels, frac

