"""Capture import: a folder of photos (+ optional depth) and cameras -> a capture folder.

A capture folder is a scene folder (``core_model.scene`` format: ``scene.json`` with the cameras and no
bricks, ``view_{k}.png``, ``depth_{k}.npy`` in world units) plus ``annotation.json``::

    from annotation.capture import import_capture
    report = import_capture("photos/", "captures/tower", library="lego", cameras="cameras.json",
                            depth_scale=0.125)
    report.views, report.problems        # imported photo names, one line per skipped/dropped file

Source layout: every image file (``.png .jpg .jpeg .bmp .tif .tiff``) is a photo, in name order, except
depth images, found for photo ``NAME.EXT`` as ``NAME_depth.png``/``NAME_depth.npy`` or
``depth/NAME.png``/``depth/NAME.npy`` (raw counts times ``depth_scale`` = world units along the optical
axis; 0 = no reading). A photo that fails to decode, has no camera, or a depth image of the wrong size
is reported in one line naming the file, and the rest of the capture is imported.

Cameras JSON (what ``neural-assembler calibrate`` writes): ``{"cameras": [{"image": NAME, "K": 3x3,
"world_from_camera": 4x4, "dist": [k1, k2, p1, p2, k3] (optional)}], "depth_scale": optional}``.
Photos with a distortion are undistorted on import (the scene format is pinhole only).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core_model.errors import InputError
from core_model.io import read_image
from core_model.scene import Camera, Scene, save_scene

PHOTO_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
MAX_PIXELS = 40_000_000


class CaptureError(InputError):
    """The capture cannot be imported at all (one line naming the file and field)."""


@dataclass
class CaptureReport:
    folder: Path
    views: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    depth_views: int = 0


def _depth_file(src: Path, photo: Path) -> Path | None:
    for cand in (src / f"{photo.stem}_depth.png", src / f"{photo.stem}_depth.npy",
                 src / "depth" / f"{photo.stem}.png", src / "depth" / f"{photo.stem}.npy"):
        if cand.exists():
            return cand
    return None


def find_photos(src: Path) -> list[Path]:
    """Photo files of a source folder, in name order (depth images excluded)."""
    return sorted(p for p in src.iterdir() if p.is_file() and p.suffix.lower() in PHOTO_EXTS
                  and not p.stem.endswith("_depth") and not p.name.startswith("."))


def load_photo(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB; ValueError with the reason when the file does not decode as an image."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            if im.width * im.height > MAX_PIXELS:
                raise ValueError(f"{im.width}x{im.height} is larger than {MAX_PIXELS} pixels")
            im.load()
            arr = np.array(im.convert("RGB"))
    except (OSError, SyntaxError, Image.DecompressionBombError) as e:
        raise ValueError(f"cannot decode image ({type(e).__name__}: {e})") from None
    return arr


def load_depth(path: Path, size: tuple[int, int], scale: float) -> np.ndarray:
    """(H, W) float32 world units (NaN/0 -> 0). ``size`` = (W, H) of the photo; ValueError on mismatch."""
    try:
        raw = np.load(path) if path.suffix == ".npy" else read_image(path)
    except Exception as e:  # noqa: BLE001 - any unreadable depth file is one problem line
        raise ValueError(f"cannot read depth ({type(e).__name__}: {e})") from None
    raw = np.asarray(raw)
    if raw.ndim == 3:
        raw = raw[..., 0]
    if raw.ndim != 2 or (raw.shape[1], raw.shape[0]) != size:
        got = f"{raw.shape[1]}x{raw.shape[0]}" if raw.ndim == 2 else f"shape {list(raw.shape)}"
        raise ValueError(f"depth image is {got}, the photo is {size[0]}x{size[1]}")
    d = raw.astype(np.float32) * np.float32(scale)
    d[~np.isfinite(d)] = 0
    return d


def read_cameras_json(path: Path) -> tuple[dict[str, dict], dict]:
    """{image name: camera entry} and the whole JSON; CaptureError naming the field when malformed."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CaptureError(f"{path}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CaptureError(f"{path}: not valid JSON ({e})") from None
    cams = data.get("cameras") if isinstance(data, dict) else data
    if not isinstance(cams, list):
        raise CaptureError(f"{path}: cameras: expected a list of camera objects")
    out = {}
    for k, c in enumerate(cams):
        f = f"cameras[{k}]"
        if not isinstance(c, dict) or not isinstance(c.get("image"), str):
            raise CaptureError(f"{path}: {f}.image: expected the photo's file name")
        try:
            K = np.asarray(c["K"], np.float64)
            if "camera_from_world" in c and "world_from_camera" not in c:
                T = np.linalg.inv(np.asarray(c["camera_from_world"], np.float64))
            else:
                T = np.asarray(c["world_from_camera"], np.float64)
        except KeyError as e:
            raise CaptureError(f"{path}: {f}: field {e} is missing (K and world_from_camera)") from None
        except (ValueError, TypeError, np.linalg.LinAlgError):
            raise CaptureError(f"{path}: {f}: K / world_from_camera must be 3x3 / 4x4 matrices of numbers") from None
        if K.shape != (3, 3) or T.shape != (4, 4) or not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
            raise CaptureError(f"{path}: {f}: K must be 3x3 and world_from_camera 4x4, finite")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise CaptureError(f"{path}: {f}.world_from_camera: not a rigid transform")
        raw_dist = c.get("dist", data.get("dist", [0] * 5) if isinstance(data, dict) else [0] * 5)
        try:  # OpenCV's distortion models: 4, 5, 8, 12 or 14 coefficients
            dist = np.asarray(raw_dist, np.float64).reshape(-1)
            ok = isinstance(raw_dist, list) and dist.size in (4, 5, 8, 12, 14) and np.all(np.isfinite(dist))
        except (ValueError, TypeError):
            ok = False
        if not ok:
            raise CaptureError(f"{path}: {f}.dist: expected 4, 5, 8, 12 or 14 finite distortion coefficients, "
                               f"got {raw_dist!r:.60}")
        out[Path(c["image"]).name] = {"K": K, "T": T, "dist": dist.reshape(-1), "name": c.get("name")}
    return out, data if isinstance(data, dict) else {}


def _undistort(img: np.ndarray, K: np.ndarray, dist: np.ndarray, nearest: bool = False) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    m1, m2 = cv2.initUndistortRectifyMap(K, dist, None, K, (w, h), cv2.CV_32FC1)
    return cv2.remap(img, m1, m2, cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR)


def import_capture(src: str | os.PathLike, out: str | os.PathLike, *, library: str, cameras: str | os.PathLike | None = None,
                   calibration=None, depth_scale: float | None = None) -> CaptureReport:
    """Import a capture (see the module docstring).

    Args:
        src: folder of photos (and depth images).
        out: the capture folder to write (replaced whole if it exists).
        library: brick library of the capture ("clevr", "lego" or a library folder).
        cameras: cameras JSON; or ``calibration``: a :class:`annotation.calibration.CalibrationResult`.
        depth_scale: world units per raw depth count (required when depth images are present, unless the
            cameras JSON gives ``depth_scale``).
    """
    from core_model.library import load_library

    from .state import Annotation

    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise CaptureError(f"{src}: not a folder of photos")
    load_library(library)
    report = CaptureReport(out)
    if cameras is not None:
        cams, meta = read_cameras_json(Path(cameras))
        if depth_scale is None and meta.get("depth_scale") is not None:
            depth_scale = float(meta["depth_scale"])
    elif calibration is not None:
        cams = {v.name: {"K": calibration.K, "T": v.world_from_camera, "dist": calibration.dist, "name": None}
                for v in calibration.views}
        report.problems += list(calibration.refused)
    else:
        raise CaptureError("cameras: give a cameras JSON (--cameras) or calibrate from the board (--calibrate)")
    if depth_scale is not None and not (math.isfinite(depth_scale) and depth_scale > 0):
        raise CaptureError(f"depth_scale: must be a positive number of world units per count, got {depth_scale}")

    images, depths, scene_cams = [], [], []
    for photo in find_photos(src):
        try:
            img = load_photo(photo)
        except ValueError as e:
            report.problems.append(f"{photo}: {e}; skipped")
            continue
        cam = cams.get(photo.name)
        if cam is None:
            if calibration is None:
                report.problems.append(f"{photo}: no camera for this photo in {cameras}; skipped")
            continue
        h, w = img.shape[:2]
        distorted = np.any(np.abs(cam["dist"]) > 0)
        if distorted:
            img = _undistort(img, cam["K"], cam["dist"])
        depth = None
        dfile = _depth_file(src, photo)
        if dfile is not None:
            if depth_scale is None:
                raise CaptureError(f"{dfile}: depth images found; give --depth-scale (world units per depth count)")
            try:
                depth = load_depth(dfile, (w, h), depth_scale)
                if distorted:
                    depth = _undistort(depth, cam["K"], cam["dist"], nearest=True)
                report.depth_views += 1
            except ValueError as e:
                report.problems.append(f"{dfile}: {e}; the photo is kept without depth")
        k = len(images)
        scene_cams.append(Camera(K=cam["K"], world_from_camera=cam["T"], width=w, height=h, image=f"view_{k}.png",
                                 name=cam["name"] or photo.stem))
        images.append(img)
        depths.append(depth)
        report.views.append(photo.name)
    if not images:
        raise CaptureError(f"{src}: no usable photo (" + ("; ".join(report.problems) or "no image files") + ")")
    scene = Scene(library=library, cameras=scene_cams, bricks=[], edges=[], order=[],
                  source={"capture": str(src.resolve()), "photos": report.views})
    for c, d in zip(scene_cams, depths):
        c.depth_scale = 1.0 if d is not None else None
    save_scene(scene, out, images=images)
    for k, (c, d) in enumerate(zip(scene_cams, depths)):  # depth only for the views that have one
        if d is not None:
            np.save(out / f"depth_{k}.npy", d)
            c.depth, c.depth_scale = f"depth_{k}.npy", 1.0
    from core_model.io import atomic_write_json
    from core_model.scene import scene_to_dict

    atomic_write_json(out / "scene.json", scene_to_dict(scene))
    with Annotation.open(out, lock=False) as ann:
        ann.save()
    return report
