"""Photometric perturbations: how a real camera's photo differs from the renderer's, seeded.

A :class:`Perturbation` changes an RGB uint8 photo, in this order (all in [0, 1] intensities):

1. ``gain`` (exposure) and ``white_balance`` (per channel, R G B): ``x * gain * wb[c]``;
2. ``gamma``: ``x ** gamma`` (a tone curve; > 1 darkens the mid-tones);
3. ``blur``: a Gaussian of standard deviation ``blur`` pixels (``scipy.ndimage.gaussian_filter``);
4. ``noise``: additive Gaussian noise of standard deviation ``noise`` (intensity units, 0.01 = 2.55 of 255);
5. clip to [0, 1], round to uint8, then ``jpeg``: a JPEG round trip at that quality (Pillow; None = none).

:func:`sample_perturbation` draws one from ranges scaled by ``strength`` (1.0: a plausible phone or
webcam; 0: none), :func:`perturb_image` applies it, and :func:`perturb_folder` writes a perturbed copy of
a scene or dataset folder (``neural-assembler perturb SRC --out DST --seed S``)::

    from core_model.photometric import perturb_folder, perturb_image, sample_perturbation
    rng = np.random.default_rng(0)
    p = sample_perturbation(rng)            # Perturbation(gamma=..., gain=..., ...)
    photo2 = perturb_image(photo, p, rng)   # (H, W, 3) uint8
    perturb_folder("data/clevr3k", "data/clevr3k_photo", seed=1)

Only the photos change (the files that a ``scene.json``'s ``cameras[k].image`` names; written back as
the same files, JPEG artefacts included); ``scene.json``, masks, depth, ``dataset.json`` and every other
file are copied byte for byte, and ``perturbation.json`` at the top of DST lists what each photo got.
The copy is built in a temporary folder beside DST and renamed into place, so an interrupted run
leaves no half-perturbed dataset. The same seed gives the same bytes.

What survives these changes (the render-and-compare score, :mod:`core_model.sim.synthesis.score`, compares
photos in these terms): :func:`invariant_features` of log RGB relative to the background, in which gain and
white balance cancel and gamma is a common factor, and :func:`background_model`, that background
estimated from the photo itself.
"""

from __future__ import annotations

import io
import math
import os
import shutil
import tempfile
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.ndimage import gaussian_filter

from .errors import InputError
from .io import atomic_write_bytes, atomic_write_json, encode_png, read_image

PERTURBATION_FILE = "perturbation.json"


class PerturbError(InputError):
    """A bad source, destination or setting of a perturbation run; one line naming the path or option."""


@dataclass(frozen=True)
class Perturbation:
    """One photo's perturbation (see the module docstring for the order).

    Attributes:
        gamma: exponent of the tone curve ``x ** gamma`` (1 = none).
        gain: exposure multiplier (1 = none).
        white_balance: (R, G, B) channel multipliers (1, 1, 1 = none).
        noise: standard deviation of additive Gaussian noise, intensity units in [0, 1].
        blur: standard deviation of the Gaussian blur, pixels (0 = none).
        jpeg: JPEG quality 1..100 of a final round trip, or None.
    """

    gamma: float = 1.0
    gain: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise: float = 0.0
    blur: float = 0.0
    jpeg: int | None = None


def _log_uniform(rng: np.random.Generator, half_width: float) -> float:
    """exp(U(-half_width, half_width)): a factor around 1, symmetric in ratio."""
    return float(math.exp(rng.uniform(-half_width, half_width)))


def sample_perturbation(rng: np.random.Generator, strength: float = 1.0) -> Perturbation:
    """A random perturbation. At ``strength`` 1: gamma and gain within a factor 1.25 of 1 (log uniform),
    white balance within 1.08 per channel, noise 0 to 0.02, blur 0 to 1 pixel, JPEG quality 50 to 90.
    ``strength`` scales the log ranges, noise and blur, and lowers the JPEG quality range (0: the
    identity). At strength 1 the generators' ground (0.78 grey) stays below saturation but in the
    brightest corner of the ranges, as an auto-exposing camera keeps it."""
    if not (math.isfinite(strength) and strength >= 0):
        raise PerturbError(f"strength: expected a finite number >= 0, got {strength}")
    if strength == 0:
        return Perturbation()
    gamma = _log_uniform(rng, math.log(1.25) * strength)
    gain = _log_uniform(rng, math.log(1.25) * strength)
    wb = tuple(_log_uniform(rng, math.log(1.08) * strength) for _ in range(3))
    noise = float(rng.uniform(0.0, 0.02 * strength))
    blur = float(rng.uniform(0.0, 1.0 * strength))
    top = max(10, round(100 - 10 * strength))
    jpeg = int(rng.integers(max(5, min(top, round(100 - 50 * strength))), top + 1))
    return Perturbation(gamma, gain, wb, noise, blur, jpeg)


def perturb_image(image: np.ndarray, p: Perturbation, rng: np.random.Generator) -> np.ndarray:
    """``image`` (H, W, 3) uint8 RGB perturbed by ``p``; ``rng`` draws the noise. Returns (H, W, 3) uint8."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
    x = img.astype(np.float64) / 255.0
    x = np.clip(x * p.gain * np.asarray(p.white_balance, dtype=np.float64), 0.0, 1.0)
    if p.gamma != 1.0:
        x = x ** p.gamma
    if p.blur > 0:
        x = gaussian_filter(x, sigma=(p.blur, p.blur, 0.0), mode="nearest")
    if p.noise > 0:
        x = x + rng.normal(0.0, p.noise, size=x.shape)
    out = np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)
    if p.jpeg is not None:
        buf = io.BytesIO()
        Image.fromarray(out).save(buf, format="JPEG", quality=int(p.jpeg))
        buf.seek(0)
        with Image.open(buf) as decoded:
            out = np.asarray(decoded.convert("RGB"), dtype=np.uint8).copy()
    return out


def _photo_names(scene_json: Path) -> list[str]:
    """The photo file names a scene.json's cameras name (``cameras[k].image``)."""
    from .io import read_json_file

    data = read_json_file(scene_json)
    cams = data.get("cameras") if isinstance(data, dict) else None
    if not isinstance(cams, list):
        raise PerturbError(f"{scene_json}: cameras: expected a list")
    names = []
    for k, cam in enumerate(cams):
        name = cam.get("image") if isinstance(cam, dict) else None
        if not isinstance(name, str) or not name or Path(name).name != name:
            raise PerturbError(f"{scene_json}: cameras[{k}].image: expected a file name in the scene folder")
        names.append(name)
    return names


def _rng_for(seed: int, rel: str) -> np.random.Generator:
    """The generator of one photo: the run's seed and the photo's path relative to SRC (order-free)."""
    return np.random.default_rng([int(seed), zlib.crc32(rel.encode("utf-8"))])


def perturb_folder(src: str | os.PathLike, dst: str | os.PathLike, seed: int = 0, strength: float = 1.0) -> dict:
    """Write a copy of the scene or dataset folder ``src`` to ``dst`` with every photo perturbed.

    Each photo gets its own :class:`Perturbation` drawn by :func:`sample_perturbation` from a generator
    seeded by ``seed`` and the photo's path relative to ``src`` (so a scene's photos do not depend on
    which other scenes the folder holds). Returns the record written to ``dst/perturbation.json``:
    ``{"seed", "strength", "photos": {relative path: Perturbation fields}}``.

    Raises:
        PerturbError: ``src`` missing or holding no scene.json; ``dst`` a file, a non-empty folder, or
            inside ``src``; a bad ``strength``; a malformed ``cameras`` list. UnreadableFileError: a photo
            that cannot be decoded.
    """
    src, dst = Path(src), Path(dst)
    sample_perturbation(np.random.default_rng(0), strength)  # checks strength before anything is read
    if not src.is_dir():
        raise PerturbError(f"{src}: {'not a folder' if src.exists() else 'not found'}")
    if dst.exists() and (not dst.is_dir() or any(dst.iterdir())):
        raise PerturbError(f"{dst}: {'is a file' if not dst.is_dir() else 'not empty'} (perturb never overwrites)")
    if dst.resolve() == src.resolve() or src.resolve() in dst.resolve().parents:
        raise PerturbError(f"{dst}: inside the source folder {src}")
    scenes = sorted(p.parent for p in src.rglob("scene.json")
                    if not any(s.startswith(".") for s in p.relative_to(src).parts))
    if not scenes:
        raise PerturbError(f"{src}: holds no scene (no scene.json in it or below it)")
    photos = {d / name for d in scenes for name in _photo_names(d / "scene.json")}
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent))
    record: dict = {"seed": int(seed), "strength": float(strength), "photos": {}}
    try:
        for path in sorted(src.rglob("*")):
            rel = path.relative_to(src)
            out = tmp / rel
            if path.is_dir():
                out.mkdir(parents=True, exist_ok=True)
            elif path in photos:
                rng = _rng_for(seed, rel.as_posix())
                p = sample_perturbation(rng, strength)
                img = read_image(path)
                rgb = img if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)
                atomic_write_bytes(out, _encode_like(path, perturb_image(rgb[..., :3].astype(np.uint8), p, rng)))
                record["photos"][rel.as_posix()] = {**asdict(p), "white_balance": list(p.white_balance)}
            elif path.is_file():
                shutil.copy2(path, out)
        atomic_write_json(tmp / PERTURBATION_FILE, record)
        if dst.exists():
            dst.rmdir()  # empty, checked above
        os.replace(tmp, dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return record


def _encode_like(path: Path, rgb: np.ndarray) -> bytes:
    """The bytes of ``rgb`` in the format of ``path``'s suffix (PNG unless it is .jpg/.jpeg: quality 95)."""
    if path.suffix.lower() in (".jpg", ".jpeg"):
        buf = io.BytesIO()
        Image.fromarray(rgb).save(buf, format="JPEG", quality=95)
        return buf.getvalue()
    return encode_png(rgb)


# ----------------------------------------------------------------------------- invariants


def invariant_features(log_rgb: np.ndarray) -> np.ndarray:
    """(..., 3) log RGB -> (..., 3) (log R - log G, log G - log B, mean log). Of a photo's log RGB minus
    its background's, gain and white balance cancel (:class:`Perturbation` steps 1) and a gamma multiplies
    all three (step 2)."""
    return np.stack([log_rgb[..., 0] - log_rgb[..., 1], log_rgb[..., 1] - log_rgb[..., 2],
                     log_rgb.mean(axis=-1)], axis=-1)


def background_model(log_rgb: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The background of a photo, (h, w, 3) log RGB affine in (u, v) per channel, and the (h, w) bool pixels
    that fit it. Fitted among the ``valid`` pixels to the half nearest their median colour (the ground
    covers most of a view), then twice to those within 3 robust deviations (plus 0.02) of the fit."""
    h, w, _ = log_rgb.shape
    vv, uu = np.mgrid[0:h, 0:w]
    design = np.stack([np.ones(h * w), (uu.ravel() + 0.5) / w - 0.5, (vv.ravel() + 0.5) / h - 0.5], axis=1)
    px = log_rgb.reshape(-1, 3)
    ok = valid.ravel()
    model = np.median(px[ok], axis=0)[None]
    d = np.linalg.norm(px - model, axis=1)
    near = ok & (d <= np.quantile(d[ok], 0.5))
    for _ in range(2):
        if near.sum() < 3:
            break
        model = design @ np.linalg.lstsq(design[near], px[near], rcond=None)[0]
        d = np.linalg.norm(px - model, axis=1)
        near = ok & (d <= 3.0 * 1.4826 * np.median(d[near]) + 0.02)
    return np.broadcast_to(model, px.shape).reshape(h, w, 3), near.reshape(h, w)
