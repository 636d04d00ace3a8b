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

The capture folder ``out`` is never emptied: import never deletes or replaces a file it did not write.
It may be missing, empty, or an un-annotated capture (a scene with no bricks, and no bricks, undo or redo
in ``annotation.json`` or its history), whose files are replaced (other files in it are kept). Any other
non-empty folder is refused unless ``force`` (then the capture's files are added beside its files; a
file of the same name as one the capture writes is still refused). A capture that holds an annotation,
that an ``annotate`` process holds (``.annotation.lock``), or the photo folder itself, is refused even
with ``force``. The import holds the capture lock while it writes, so no ``annotate`` starts meanwhile.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core_model.errors import InputError
from core_model.io import read_image
from core_model.scene import SCENE_FILE, Camera, Scene, SceneFormatError, load_scene, save_scene

from .lock import LOCK_FILE, CaptureLock
from .store import ANNOTATION_FILE, HISTORY_DIR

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


def _holds_annotation(out: Path) -> str | None:
    """Why ``out`` holds an annotation (a version with bricks, undo or redo, or one unreadable), or None."""
    for f in [out / ANNOTATION_FILE, *sorted((out / HISTORY_DIR).glob("annotation.*.json"))]:
        if not (f.exists() or f.is_symlink()):
            continue
        if not f.is_file():
            return f"{f} is not a regular file, so it may hold an annotation"
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            return f"{f} cannot be read ({type(e).__name__}), so it may hold an annotation"
        if not isinstance(data, dict) or not isinstance(data.get("bricks", []), list):
            return f"{f} is not an annotation file, so it may hold one"
        if data.get("bricks") or data.get("undo") or data.get("redo"):
            return f"{f} holds an annotation (revision {data.get('revision')}, {len(data.get('bricks') or [])} bricks)"
    return None


def _capture_files(out: Path) -> set[str] | None:
    """The files of an un-annotated capture in ``out`` (relative names), or None when ``out`` is not one."""
    try:
        scene = load_scene(out, check_files=False)
    except (SceneFormatError, OSError, ValueError):
        return None
    if scene.bricks or not ((out / ANNOTATION_FILE).is_file() or "capture" in (scene.source or {})):
        return None
    own = {SCENE_FILE, ANNOTATION_FILE, LOCK_FILE}
    own |= {f"{HISTORY_DIR}/{f.name}" for f in (out / HISTORY_DIR).glob("annotation.*.json")}
    for c in scene.cameras:
        own |= {n for n in (c.image, c.mask, c.depth) if n and "/" not in n and "\\" not in n and not n.startswith(".")}
    return {n for n in own if (out / n).is_file() and not (out / n).is_symlink()}


def _probe_lock(out: Path, lock: CaptureLock | None = None) -> None:
    """Take the capture lock of ``out`` (and release it unless ``lock`` is given); CaptureError when held."""
    from .errors import CaptureLockedError

    probe = lock or CaptureLock(out)
    try:
        probe.acquire()
    except CaptureLockedError as e:
        raise CaptureError(f"{e}; capture import never writes into a capture being annotated, even with --force") from None
    if lock is None:
        probe.release()


def check_out(src: str | os.PathLike, out: str | os.PathLike, *, force: bool = False,
              _locked: bool = False) -> set[str] | None:
    """Whether ``out`` may receive a capture imported from ``src`` (see the module docstring).

    Returns None when ``out`` does not exist, else the names of the files import may replace or remove
    there (an un-annotated capture's own files; none for an empty or, with ``force``, a foreign folder).
    Raises :class:`CaptureError` (one line naming the folder, what is there and what to do) otherwise.
    ``_locked``: this process holds the capture lock of ``out`` (the import, while it writes).
    """
    src, out = Path(src), Path(out)
    if not (out.exists() or out.is_symlink()):
        return None
    if not out.is_dir():
        raise CaptureError(f"{out}: --out is a file, not a folder; choose a capture folder")
    if src.is_dir() and out.resolve() == src.resolve():
        raise CaptureError(f"{out}: --out is the photo folder itself; choose another folder for the capture")
    why = _holds_annotation(out)
    if why is not None:
        raise CaptureError(f"{out}: {why}; capture import never replaces an annotated capture, even with "
                           "--force: import into a new folder")
    if (out / LOCK_FILE).exists() and not _locked:
        _probe_lock(out)
    own = _capture_files(out)
    if own is not None:
        return own
    if any(p.name != LOCK_FILE for p in out.iterdir()) and not force:
        raise CaptureError(f"{out}: not empty and not a capture; capture import writes only into a new or empty "
                           "folder or an un-annotated capture (--force adds the capture beside these files)")
    return set()


def _entries(out: Path) -> set[str]:
    """What is in ``out``: its entries' names, the history folder's entries as ``HISTORY_DIR/NAME``."""
    names = set()
    for p in out.iterdir():
        if p.name == HISTORY_DIR and p.is_dir() and not p.is_symlink():
            names |= {f"{HISTORY_DIR}/{q.name}" for q in p.iterdir()}
        else:
            names.add(p.name)
    return names


def _write_capture(built: Path, out: Path, own: set[str] | None, staging: Path) -> None:
    """Put the capture folder ``built`` at ``out``, deleting only ``own`` files there (see :func:`check_out`)."""
    if own is None:
        try:
            os.rename(built, out)
        except OSError as e:
            raise CaptureError(f"{out}: appeared while importing ({e.strerror}); nothing was written") from None
        return
    new = sorted(str(p.relative_to(built)) for p in built.rglob("*") if p.is_file())
    there = _entries(out) - {LOCK_FILE}
    hist = out / HISTORY_DIR
    bad_hist = hist.is_symlink() or (hist.exists() and not hist.is_dir())
    clash = sorted(n for n in new if n not in own and (n in there or (bad_hist and n.startswith(f"{HISTORY_DIR}/"))))
    if clash:
        raise CaptureError(f"{out / clash[0]}: exists and was not written by capture import; nothing was "
                           "written (move it away, or import into another folder)")
    if own and there <= own:  # an un-annotated capture and nothing else: swap the folders in one step
        old = staging / "old"
        os.rename(out, old)
        os.rename(built, out)
        for n in sorted(_entries(old) - own - {LOCK_FILE}):  # put back what appeared since the check
            (out / n).parent.mkdir(exist_ok=True)
            if not (out / n).exists():
                os.rename(old / n, out / n)
        return
    last = [n for n in (ANNOTATION_FILE, SCENE_FILE) if n in new]
    for n in [n for n in new if n not in last] + last:  # scene.json last: a capture only once it is whole
        (out / n).parent.mkdir(exist_ok=True)
        os.replace(built / n, out / n)
    for n in sorted(own - set(new) - {LOCK_FILE}):
        (out / n).unlink(missing_ok=True)


def import_capture(src: str | os.PathLike, out: str | os.PathLike, *, library: str, cameras: str | os.PathLike | None = None,
                   calibration=None, depth_scale: float | None = None, force: bool = False) -> CaptureReport:
    """Import a capture (see the module docstring).

    Args:
        src: folder of photos (and depth images).
        out: the capture folder to write: new, empty, or an un-annotated capture (see the module docstring).
        library: brick library of the capture ("clevr", "lego" or a library folder).
        cameras: cameras JSON; or ``calibration``: a :class:`annotation.calibration.CalibrationResult`.
        depth_scale: world units per raw depth count (required when depth images are present, unless the
            cameras JSON gives ``depth_scale``).
        force: also write into a non-empty folder that is not a capture (its files are kept).
    """
    from core_model.library import load_library

    from .state import Annotation

    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise CaptureError(f"{src}: not a folder of photos")
    check_out(src, out, force=force)  # refuse early, before reading every photo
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
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.import.", dir=out.parent))
    except OSError as e:
        raise CaptureError(f"{out.parent}: cannot write the capture here ({e.strerror or e})") from None
    lock = CaptureLock(out) if out.is_dir() else None
    try:
        if lock is not None:
            _probe_lock(out, lock)  # refuses a capture that annotate holds; keeps annotate off while we write
        own = check_out(src, out, force=force, _locked=lock is not None)  # again, now that no annotate can start
        built = staging / "capture"
        save_scene(scene, built, images=images, depths=depths)
        with Annotation.open(built, lock=False) as ann:
            ann.save()
        _write_capture(built, out, own, staging)
    finally:
        if lock is not None:
            lock.release()
        shutil.rmtree(staging, ignore_errors=True)
    return report
