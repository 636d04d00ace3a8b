"""Checks on everything the browser sends to the annotation UI (:mod:`annotation.ui`).

Names must be plain file names that cannot leave their folder (:func:`safe_child`); uploads are
size-limited and must decode as an image of the view's size (:func:`decode_upload`, :func:`replace_photo`);
a click ray on a frustum's photo becomes a pixel (u, v) of that view, origin top-left
(:func:`pixel_from_frustum_click`). Each refuses bad input with one :class:`AnnotationError` line.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .state import Annotation, AnnotationError, finite_vector

MAX_UPLOAD_BYTES = 20 * 1024 * 1024
FRUSTUM_SCALE = 0.6
"""Depth (world units) of the annotation UI's frustums: viser draws each photo on the plane z = scale."""


def safe_child(folder: Path, name: str) -> Path:
    """``folder / name`` for a plain file name; AnnotationError if it could leave ``folder``."""
    if not isinstance(name, str) or not name or len(name) > 200 or "\x00" in name:
        raise AnnotationError(f"name: {name!r} is not a file name")
    p = Path(name)
    if p.is_absolute() or len(p.parts) != 1 or name in (".", "..") or "\\" in name or name.startswith("."):
        raise AnnotationError(f"name: {name!r} must be a plain file name inside {folder}")
    full = (folder / p).resolve()
    if full.parent != folder.resolve():
        raise AnnotationError(f"name: {name!r} leaves {folder}")
    return full


def decode_upload(name: str, content: bytes, *, max_bytes: int = MAX_UPLOAD_BYTES) -> np.ndarray:
    """(H, W, 3) uint8 of an uploaded image; AnnotationError when too large or not an image."""
    from PIL import Image

    if not isinstance(content, (bytes, bytearray)):
        raise AnnotationError(f"{name}: upload carries no bytes")
    if len(content) > max_bytes:
        raise AnnotationError(f"{name}: upload is {len(content)} bytes, the limit is {max_bytes}")
    try:
        with Image.open(io.BytesIO(content)) as im:
            if im.width * im.height > 40_000_000:
                raise AnnotationError(f"{name}: image is {im.width}x{im.height}, too large")
            im.load()
            return np.array(im.convert("RGB"))
    except (OSError, SyntaxError, Image.DecompressionBombError) as e:
        raise AnnotationError(f"{name}: not a decodable image ({type(e).__name__})") from None


def replace_photo(ann: Annotation, view: int, name: str, content: bytes) -> Path:
    """Replace view ``view``'s photo by an upload (same size as its camera). Returns the file written."""
    from core_model.io import write_png

    safe_child(ann.path, name)  # the browser's name is checked but the file keeps the view's own name
    if not isinstance(view, int) or not 0 <= view < ann.scene.num_views:
        raise AnnotationError(f"view: no view {view!r}")
    img = decode_upload(name, content)
    cam = ann.scene.cameras[view]
    if (img.shape[1], img.shape[0]) != (cam.width, cam.height):
        raise AnnotationError(f"{name}: image is {img.shape[1]}x{img.shape[0]}, view {view} is {cam.width}x{cam.height}")
    return write_png(safe_child(ann.path, cam.image), img)


def pixel_from_frustum_click(cam, ray_origin, ray_direction, scale: float = FRUSTUM_SCALE) -> tuple[float, float] | None:
    """Pixel (u, v) of view ``cam`` hit by a browser click ray on its frustum's photo, or None.

    viser draws the frustum's photo on the camera-frame plane z = ``scale``; the hit point on that
    plane projects through ``K`` to the pixel.
    """
    o = finite_vector(ray_origin, 3, "ray_origin")
    d = finite_vector(ray_direction, 3, "ray_direction")
    cfw = cam.camera_from_world
    oc, dc = cfw[:3, :3] @ o + cfw[:3, 3], cfw[:3, :3] @ d
    if abs(dc[2]) < 1e-12:
        return None
    t = (scale - oc[2]) / dc[2]
    if t <= 0:
        return None
    p = oc + t * dc
    uvw = cam.K @ p
    u, v = float(uvw[0] / uvw[2]), float(uvw[1] / uvw[2])
    if not (0 <= u <= cam.width and 0 <= v <= cam.height):
        return None
    return u, v
