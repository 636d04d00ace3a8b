"""Per-pixel evidence of a scene's photos and the network's masks, and the cost of a rendered labelling.

The search scores a hypothesis by rendering its instance labels at a low working resolution and summing,
over every pixel of every view, the cost of the label it gives that pixel:

* background (label 0): how little the pixel looks like the ground or the sky behind it, plus the
  network's belief that a brick covers it;
* brick b: how little the pixel looks like b's texture (chromaticity and a brightness interval that
  allows for shading, after dividing by the ground colour the view itself shows, so exposure, gain,
  gamma and white balance cancel), plus the network's belief that no brick covers it. Plain and patterned
  textures of one colour cost about the same here: the score (:mod:`.score`) tells them apart.

Costs are truncated per pixel (outliers, specular highlights and JPEG blocks cannot dominate), in units of
"pixels of full disagreement" at the working resolution. Everything is computed once per scene, so a
move costs one render and one gather. No ground truth is read: only ``scene.image(k)``, the cameras, the
library and the prediction's masks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from core_model.library import BrickLibrary
from core_model.scene import Camera, Scene

from ..world import GROUND_COLOR

#: Per-pixel cost cap (units of one pixel in full disagreement).
CAP = 3.0
#: Chromaticity tolerance (the chromaticity of a pixel is its ground-normalised rgb divided by its sum).
SIGMA_CHROMA = 0.035
#: Brightness tolerance in natural-log units beyond the shading interval.
SIGMA_LOG = 0.3
#: Shading interval of a lit face relative to the ground's lighting: from a side face in shade to a top face.
SHADE = (0.4, 1.15)
#: Weight of the network's masks against the photo.
NET_WEIGHT = 0.6


def scaled_camera(cam: Camera, scale: float) -> Camera:
    """The camera for an image resized by ``scale`` (pixel centres kept: K's focal lengths and principal
    point scale about the image corner, as an area resize does)."""
    K = np.array(cam.K, dtype=np.float64)
    K[:2] *= scale
    w, h = max(1, int(round(cam.width * scale))), max(1, int(round(cam.height * scale)))
    return dataclasses.replace(cam, K=K, width=w, height=h)


def _resize(img: np.ndarray, w: int, h: int) -> np.ndarray:
    import cv2

    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


_STATS: dict[tuple, list[np.ndarray]] = {}


def texture_palettes(library: BrickLibrary) -> list[np.ndarray]:
    """Per texture its palette: (P, 3) rgb in [0, 1], 3 k-means colours of the image, or one for a plain
    colour (cached per library)."""
    import cv2

    key = (library.name, tuple(str(t.image_path) for t in library.textures.values()))
    if key in _STATS:
        return _STATS[key]
    palettes = []
    for t in library.textures.values():
        img = t.image().astype(np.float32) / 255.0
        px = img.reshape(-1, 3)
        if np.ptp(px, axis=0).max() < 0.02:
            palettes.append(px.mean(axis=0, keepdims=True))
        else:
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1e-3)
            cv2.setRNGSeed(0)
            _, _, centres = cv2.kmeans(px, 3, None, crit, 2, cv2.KMEANS_PP_CENTERS)
            palettes.append(np.asarray(centres, np.float64))
    _STATS[key] = palettes
    return palettes


@dataclass
class Evidence:
    """The per-pixel cost tables of one scene at the working resolution.

    ``cameras``: the scaled cameras (render the hypotheses with these). ``costs``: (K, T + 1, h, w)
    float32: [k, 0] the cost of background at each pixel of view k, [k, 1 + t] the cost of a brick of
    texture t. ``texture_names``: the library's textures in index order.
    """

    cameras: list[Camera]
    costs: np.ndarray
    texture_names: list[str]

    def pixel_costs(self, labels: np.ndarray, textures: np.ndarray) -> np.ndarray:
        """(K, h, w) cost of each pixel under ``labels`` (K, h, w) int, brick index + 1, 0 = background,
        with ``textures`` (B,) int the texture index of each brick."""
        lut = np.concatenate([[0], np.asarray(textures, dtype=np.int64) + 1])
        idx = lut[labels]
        return np.take_along_axis(self.costs, idx[:, None], axis=1)[:, 0]

    def cost(self, labels: np.ndarray, textures: np.ndarray) -> float:
        return float(self.pixel_costs(labels, textures).sum())

    def per_brick(self, labels: np.ndarray, textures: np.ndarray, n: int) -> np.ndarray:
        """(n,) per brick: cost of the pixels it covers minus the cost they would have as background
        (negative: the brick explains them)."""
        pc = self.pixel_costs(labels, textures) - self.costs[:, 0]
        return np.bincount(labels.ravel(), weights=pc.ravel(), minlength=n + 1)[1:n + 1]

    def colour_costs(self, labels: np.ndarray, n: int) -> np.ndarray:
        """(n, T) cost of each brick's visible pixels under each texture (the colour tables)."""
        flat = labels.ravel()
        c = self.costs[:, 1:].transpose(1, 0, 2, 3).reshape(self.costs.shape[1] - 1, -1)
        return np.stack([np.bincount(flat, weights=row, minlength=n + 1)[1:n + 1] for row in c], axis=1)


def _ground_colour(rgb: np.ndarray) -> np.ndarray:
    """(3,) the ground's colour in a view: the median of the pixels near the image's overall median,
    iterated twice (the ground covers most of a view)."""
    px = rgb.reshape(-1, 3)
    g = np.median(px, axis=0)
    for _ in range(2):
        d = np.linalg.norm(px - g, axis=1)
        near = px[d <= np.quantile(d, 0.5)]
        g = np.median(near, axis=0)
    return np.maximum(g, 1e-3)


def build_evidence(scene: Scene, library: BrickLibrary, masks: list[np.ndarray] | None, scale: float,
                   net_weight: float = NET_WEIGHT) -> Evidence:
    """The cost tables of ``scene`` (its photos; ``masks``: the prediction's per-view label masks or None)."""
    cams = [scaled_camera(c, scale) for c in scene.cameras]
    tex = list(library.textures.values())
    ground = np.asarray(GROUND_COLOR[:3])
    palettes = texture_palettes(library)
    pal_chroma = [(p / ground) / (p / ground).sum(axis=1, keepdims=True) for p in palettes]  # relative to the ground
    pal_log = [np.log((p / ground).mean(axis=1)) for p in palettes]
    out = np.zeros((len(cams), len(tex) + 1, cams[0].height, cams[0].width), np.float32)
    for k, cam in enumerate(cams):
        rgb = scene.image(k).astype(np.float32) / 255.0
        rel = (rgb + 0.01) / (_ground_colour(rgb) + 0.01)
        rel = _resize(rel, cam.width, cam.height)
        s = rel.sum(axis=2, keepdims=True)
        chroma = rel / s
        lum = np.log(s[..., 0] / 3.0)
        # chromaticity is unreliable in the dark: its tolerance grows as the pixel darkens
        sigma_c = SIGMA_CHROMA / np.clip(np.exp(lum), 0.15, 1.0)
        neutral = np.linalg.norm(chroma - 1.0 / 3.0, axis=2) / sigma_c
        bg = np.minimum(neutral + np.abs(lum) / 0.12,  # the ground
                        neutral + np.maximum(0.0, 0.15 - lum) / 0.12)  # the sky: brighter than the ground, neutral
        w_net = net_weight * CAP if masks is not None else 0.0
        net = (_resize((np.asarray(masks[k]) > 0).astype(np.float32), cam.width, cam.height) if masks is not None
               else np.zeros((cam.height, cam.width), np.float32))
        out[k, 0] = np.minimum(bg, CAP) + w_net * net
        for t in range(len(tex)):
            dc = np.min(np.linalg.norm(chroma[..., None, :] - pal_chroma[t], axis=-1), axis=-1) / sigma_c
            lo, hi = pal_log[t].min() + np.log(SHADE[0]), pal_log[t].max() + np.log(SHADE[1])
            dl = np.maximum(0.0, np.maximum(lo - lum, lum - hi)) / SIGMA_LOG
            out[k, 1 + t] = np.minimum(dc + dl, CAP) + w_net * (1.0 - net)
    return Evidence(cams, out, [t.name for t in tex])
