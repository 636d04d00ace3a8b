"""How well a hypothesis (placed bricks) explains a scene's photos and the network's masks: a cost.

The score compares the hypothesis rendered by :mod:`.raster` at a low working resolution with evidence
computed once per scene, never with raw pixel differences alone, so that it survives a real camera::

    from core_model.sim.synthesis.score import SceneScorer
    scorer = SceneScorer.from_scene(scene, library, prediction)   # prediction optional (its masks)
    s = scorer.score(bricks)            # bricks: .shape .texture .position .quaternion
    s.total                             # cost, lower is better; 0 = every pixel explained
    s.per_brick, s.per_view             # (N,), (K,): total == per_brick.sum() + unexplained.sum()
    s.silhouette, s.colour, s.pattern   # (N, K) terms; s.unexplained (K,)
    scorer.texture_costs(bricks)        # (N, T): colour + pattern of each brick's region per texture

Evidence per view (hypothesis-free; no ground truth: only the cameras, ``scene.image(k)``, the library
and the prediction's masks and confidences):

* the **background**, estimated from the photo itself: a log-RGB model affine in (u, v) fitted to the
  pixels nearest the image's median colour (the ground covers most of a view), refitted twice;
* **features** per pixel: log RGB minus the background model (so exposure, gain and white balance
  cancel, the ground being the reference), as two log-chromaticities (log R - log G, log G - log B) and a
  log brightness; a gamma curve scales all three by gamma, which the colour term allows for;
* the observed **foreground** F in [0, 1]: the photo's distance from its background in noise units
  (the noise measured on the background pixels), blended with the network's label masks weighted by
  the network's confidence in that view; where no ground is behind a pixel (beyond the horizon or the
  ground's edge) the photo says nothing and only the masks count.

Terms of a hypothesis, in pixels of the working resolution (so priors in pixels add to them):

* ``unexplained[k]``: sum of F over pixels no brick covers (a missing or misplaced brick);
* ``silhouette[i, k]``: sum of 1 - F over brick i's visible pixels (a brick where nothing is seen),
  the photo's part of it times how unlike brick i's texture the pixel looks (saturating at
  ``config.ambiguity`` tolerances), so that a white brick's side, as bright as the ground, is not blamed
  by the photo for that (the network's masks still are);
* ``colour[i, k]``: brick i's visible pixels times the truncated squared distance between the mean
  features of its interior pixels and those its texture predicts under the rendered shading, minimised
  over a gamma in ``config.gamma``; weight ``config.colour_weight``;
* ``pattern[i, k]``: its pixels times how far, in log ratio, the region's texture energy lies outside
  the interval its texture predicts (plain vs patterned textures); weight ``config.pattern_weight``.
  The energy is the variance of luma (:data:`LUMA`, which JPEG keeps at full resolution) within each
  rendered face over the region's mean squared (so exposure and shading cancel), less the background's
  variance at that brightness (the noise floor), on face interiors (blur and ringing cross edges). A
  texture predicts at most its template's own energy (a renderer that samples the texture once per
  pixel, as TinyRenderer does) times the largest gamma squared, and at least ``config.pattern_low`` of
  the template's energy area-averaged to the brick's on-screen size (a camera).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from core_model.library import BrickLibrary, load_library
from core_model.scene import Camera, Scene

from ..world import GROUND_COLOR
from .raster import AMBIENT, DIFFUSE, LIGHT_DIRECTION, RasterResult, Rasterizer, View, sees_ground

_FLOOR = 1.0 / 255.0  # intensities below one grey level are read as one grey level (log of 0)
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
"""Brightness of the pattern term: JPEG's luma (Rec. 601), which it keeps at full resolution."""


@dataclass(frozen=True)
class ScoreConfig:
    """Settings of :class:`SceneScorer` (defaults tuned on the bundled samples; checked on validation scenes).

    Attributes:
        scale: working resolution, a fraction of each camera's.
        net_weight: weight of the network's masks against the photo's foreground (1 = equal, at
            confidence 1; scaled by the network's mean confidence in the view).
        colour_weight, pattern_weight: pixels of cost a brick region pays at the truncation point.
        sigma_chroma, sigma_lum: tolerance of the mean log-chromaticity / log-brightness of a region.
        colour_cap: truncation of the colour distance, in tolerances.
        gamma: range of tone-curve exponents the colour term allows.
        pattern_tolerance, pattern_scale: log ratios of texture energies taken as a match (blur, noise,
            JPEG) and at which the pattern term saturates beyond it.
        pattern_floor: energy added to both sides of that ratio (what a plain face shows at worst).
        pattern_low: the least fraction of a pattern's area-averaged energy a photo shows (blur, JPEG).
        ambiguity: colour distance (tolerances) from which a brick pixel that looks like background is
            blamed in full.
        fg_low, fg_high: photo foreground ramps from 0 to 1 between these distances (noise units).
        ground_colour: the rendered colour (RGB in [0, 1]) of what the photos' background is: the
            generators' ground.
        ground_extent: half-width (world units) of the ground square about the origin, beyond which
            the photo shows no ground and gives no foreground evidence (the generators' world: 40;
            None: an unbounded ground).
    """

    scale: float = 0.5
    net_weight: float = 1.0
    colour_weight: float = 0.7
    pattern_weight: float = 0.3
    sigma_chroma: float = 0.1
    sigma_lum: float = 0.3
    colour_cap: float = 3.0
    gamma: tuple[float, float] = (0.6, 1.7)
    pattern_tolerance: float = math.log(1.5)
    pattern_scale: float = math.log(4.0)
    pattern_floor: float = 2e-3
    pattern_low: float = 0.5
    ambiguity: float = 2.0
    fg_low: float = 3.0
    fg_high: float = 6.0
    ground_colour: tuple[float, float, float] = tuple(GROUND_COLOR[:3])
    ground_extent: float | None = 40.0


@dataclass
class Score:
    """The cost of a hypothesis of N bricks in K views (pixels of the working resolution; lower is better).

    ``total == per_view.sum() == per_brick.sum() + unexplained.sum()``; ``per_brick[i]`` sums brick i's
    silhouette, colour and pattern terms over the views; ``visible`` (N, K) its visible pixels.
    """

    total: float
    per_view: np.ndarray
    per_brick: np.ndarray
    unexplained: np.ndarray
    silhouette: np.ndarray
    colour: np.ndarray
    pattern: np.ndarray
    visible: np.ndarray
    render: RasterResult | None = field(default=None, repr=False)


@dataclass
class ViewEvidence:
    """What one view shows, at the working resolution (h, w): ``features`` (h, w, 3) float32 (log
    chromaticities and log brightness relative to the background), ``brightness`` (h, w) float32 linear
    brightness over the background's, ``photo`` (h, w) float32 the photo's foreground and ``net`` the
    network's mask coverage (zeros without masks), ``photo_share`` and ``net_share`` (h, w) their weights
    per pixel (summing to 1, or both 0 where neither says anything: no masks, and no ground behind),
    ``foreground`` F = photo_share * photo + net_share * net, ``noise_energy`` the variance of
    ``brightness`` over the background (the noise floor of the pattern term)."""

    view: View
    features: np.ndarray
    brightness: np.ndarray
    photo: np.ndarray
    net: np.ndarray
    photo_share: np.ndarray
    net_share: np.ndarray
    foreground: np.ndarray
    noise_energy: float

    @functools.cached_property
    def foreground_total(self) -> float:
        return float(self.foreground.sum(dtype=np.float64))


# ----------------------------------------------------------------------------- evidence


def _resize(img: np.ndarray, w: int, h: int) -> np.ndarray:
    import cv2

    return cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA)


def _features(log_rgb: np.ndarray) -> np.ndarray:
    """(..., 3) log RGB -> (..., 3) (log R - log G, log G - log B, mean log)."""
    return np.stack([log_rgb[..., 0] - log_rgb[..., 1], log_rgb[..., 1] - log_rgb[..., 2],
                     log_rgb.mean(axis=-1)], axis=-1)


def _background(log_rgb: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The background model of a view: (h, w, 3) log RGB, affine in (u, v) per channel, fitted to the
    pixels nearest the current model (at first the median), and the pixels that fit it (``valid`` among)."""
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


def _net_foreground(masks: np.ndarray, conf: np.ndarray | None, w: int, h: int) -> tuple[np.ndarray, float]:
    """The network's label mask (H, W) as a (h, w) coverage, and its weight: the mean confidence of the
    bricks it shows (1 without confidences)."""
    m = np.asarray(masks)
    cov = _resize((m > 0).astype(np.float32), w, h)
    labels = np.unique(m[m > 0]).astype(int) - 1
    if conf is None or not len(labels):
        return cov, 1.0 if len(labels) else 0.0
    c = np.asarray(conf, dtype=np.float64)
    labels = labels[labels < len(c)]
    return cov, float(np.clip(c[labels], 0.0, 1.0).mean()) if len(labels) else 0.0


def view_evidence(camera: Camera, image: np.ndarray, config: ScoreConfig, net_mask: np.ndarray | None = None,
                  net_confidence: np.ndarray | None = None) -> ViewEvidence:
    """The evidence of one view: its photo ``image`` (H, W, 3) uint8 and optionally the network's label
    mask (H, W) (brick index + 1) with ``net_confidence`` (B,) the confidence of each labelled brick here."""
    view = View.of(camera, config.scale)
    rgb = np.asarray(image)[..., :3].astype(np.float32) / 255.0
    small = _resize(rgb, view.width, view.height)
    log_rgb = np.log(np.maximum(small, _FLOOR)).astype(np.float64)
    u, v = np.meshgrid(np.arange(view.width) + 0.5, np.arange(view.height) + 0.5)
    ground = sees_ground(view, u, v, config.ground_extent)  # elsewhere: sky, walls (no photo evidence)
    model, bg = _background(log_rgb, ground if ground.sum() > 0.2 * ground.size else np.ones_like(ground))
    feats = _features(log_rgb - model)
    resid = feats[bg]
    sigma = np.maximum(1.4826 * np.median(np.abs(resid - np.median(resid, axis=0)), axis=0), [0.02, 0.02, 0.03])
    z = np.sqrt(((feats / sigma) ** 2).sum(axis=2))
    photo = np.clip((z - config.fg_low) / (config.fg_high - config.fg_low), 0.0, 1.0) * ground
    cov, wn = np.zeros_like(photo), 0.0
    if net_mask is not None:
        cov, weight = _net_foreground(net_mask, net_confidence, view.width, view.height)
        wn = config.net_weight * weight
    total = ground + wn
    photo_share = np.divide(ground.astype(np.float64), total, out=np.zeros(total.shape), where=total > 0)
    net_share = np.divide(wn, total, out=np.zeros(total.shape), where=total > 0)
    fg = photo_share * photo + net_share * cov
    bright = (small @ LUMA) / (np.exp(model) @ LUMA)  # 1 on the background
    noise = float(np.var(bright[bg])) if bg.any() else 0.0
    f32 = np.float32
    return ViewEvidence(view, feats.astype(f32), bright.astype(f32), photo.astype(f32), cov.astype(f32),
                        photo_share.astype(f32), net_share.astype(f32), fg.astype(f32), noise)


# ----------------------------------------------------------------------------- textures


@functools.lru_cache(maxsize=256)
def _template_features(image_path: str) -> np.ndarray:
    """(3,) mean over a texture template's pixels of :func:`_features` of its log RGB."""
    from core_model.library import _read_texture

    img = _read_texture(image_path).astype(np.float64) / 255.0
    return _features(np.log(np.maximum(img, _FLOOR))).reshape(-1, 3).mean(axis=0)


@functools.lru_cache(maxsize=4096)
def _template_energy(image_path: str, size: int) -> float:
    """Squared coefficient of variation (variance over squared mean) of the brightness (:data:`LUMA`) of
    a texture template drawn ``size`` pixels wide by area averaging (one template spans 2 units of length
    on a face: :func:`core_model.sim.world._face_normals_uvs`); ``size`` 0: at full resolution."""
    from core_model.library import _read_texture

    img = (_read_texture(image_path).astype(np.float32) / 255.0) @ LUMA
    if size:
        img = _resize(img, size, size)
    return float(img.var() / max(img.mean(), 1e-3) ** 2)


_SIZES = np.rint(2.0 ** (np.arange(41) / 4)).astype(int)  # on-screen template sizes, quarter octaves 1..1024 px
_SHADES = 64  # shade levels that tell faces apart (faces of one brick within 1/63 of shade merge: alike)
_MARGIN = 3  # pixels around the rendered bricks kept for the erosions


def _box(labels: np.ndarray) -> tuple[slice, slice] | None:
    """The rows and columns of ``labels`` (h, w) that hold a brick, plus :data:`_MARGIN`; None if none."""
    rows, cols = np.flatnonzero(labels.any(axis=1)), np.flatnonzero(labels.any(axis=0))
    if not len(rows):
        return None
    h, w = labels.shape
    return (slice(max(rows[0] - _MARGIN, 0), min(rows[-1] + 1 + _MARGIN, h)),
            slice(max(cols[0] - _MARGIN, 0), min(cols[-1] + 1 + _MARGIN, w)))


def _erode(ids: np.ndarray, r: int) -> np.ndarray:
    """``ids`` (h, w) int with 0 wherever a pixel within ``r`` steps along a row or column has another id."""
    out = ids.copy()
    for d in range(1, r + 1):
        out[d:] *= ids[d:] == ids[:-d]
        out[:-d] *= ids[:-d] == ids[d:]
        out[:, d:] *= ids[:, d:] == ids[:, :-d]
        out[:, :-d] *= ids[:, :-d] == ids[:, d:]
    return out


class SceneScorer:
    """Scores hypotheses of one scene: evidence once per scene, one cached render per hypothesis.

    Args:
        cameras: the scene's cameras; ``images`` their photos (H, W, 3) uint8.
        library: the brick library (or its name).
        net_masks: the prediction's per-view label masks (``Prediction.masks``) or None.
        net_confidence: (B, K) the predicted bricks' confidences per view, or None.
        config: :class:`ScoreConfig`.
        rasterizer: a :class:`Rasterizer` to share (its layer cache), or None for a new one.
    """

    def __init__(self, cameras: Sequence[Camera], images: Sequence[np.ndarray], library: BrickLibrary | str, *,
                 net_masks: Sequence[np.ndarray] | None = None, net_confidence: np.ndarray | None = None,
                 config: ScoreConfig = ScoreConfig(), rasterizer: Rasterizer | None = None):
        self.library = load_library(library) if isinstance(library, str) else library
        self.config = config
        self.rasterizer = rasterizer or Rasterizer(self.library)
        conf = None if net_confidence is None else np.asarray(net_confidence, dtype=np.float64)
        self.evidence = [
            view_evidence(cam, img, config, None if net_masks is None else net_masks[k],
                          None if conf is None or not conf.size else conf[:, k])
            for k, (cam, img) in enumerate(zip(cameras, images))]
        self.views = [e.view for e in self.evidence]
        self.texture_names = list(self.library.textures)
        self._tex_index = {n: i for i, n in enumerate(self.texture_names)}
        paths = [str(t.image_path) for t in self.library.textures.values()]
        # (T, 3): features of each template relative to the rendered ground (lit from above), before shading
        ground = np.asarray(config.ground_colour) * min(1.0, AMBIENT + DIFFUSE * float(LIGHT_DIRECTION[2]))
        self._tex_features = np.stack([_template_features(p) for p in paths]) - _features(np.log(ground))
        self._sigma = np.array([config.sigma_chroma, config.sigma_chroma, config.sigma_lum])
        self._energy_full = np.array([_template_energy(p, 0) for p in paths])  # (T,)
        self._paths = paths
        self._energy_camera = np.full((len(paths), len(_SIZES)), np.nan)  # (T, S), filled as sizes are met

    @classmethod
    def from_scene(cls, scene: Scene, library: BrickLibrary | str, prediction=None, *,
                   config: ScoreConfig = ScoreConfig(), rasterizer: Rasterizer | None = None) -> "SceneScorer":
        """A scorer of ``scene``'s photos (and ``prediction``'s masks and confidences when given)."""
        images = [scene.image(k) for k in range(scene.num_views)]
        masks = conf = None
        if prediction is not None and prediction.masks is not None:
            masks = prediction.masks
            conf = (np.stack([np.asarray(b.confidence, dtype=np.float64) for b in prediction.bricks])
                    if prediction.bricks else None)
        return cls(scene.cameras, images, library, net_masks=masks, net_confidence=conf, config=config,
                   rasterizer=rasterizer)

    def render(self, bricks: Sequence) -> RasterResult:
        return self.rasterizer.render(self.views, bricks, colour=False)

    def _regions(self, k: int, lab: np.ndarray, shade: np.ndarray, n: int, box=(slice(None), slice(None))):
        """Per brick in view k (arrays over bricks 0..n-1): visible pixels; mean features and mean log
        shade of its interior (pixels whose 4 neighbours show the same brick; all its pixels when fewer
        than 4); its texture energy and the noise floor of that energy (see the module docstring), over
        the pixels 2 away from any edge of their rendered face (blur and JPEG ringing spill across edges).
        ``lab`` and ``shade`` are the render inside ``box`` (a pair of slices) of the view."""
        ev = self.evidence[k]
        visible = np.bincount(lab.ravel(), minlength=n + 1)
        inner = _erode(lab, 1)
        n_in = np.bincount(inner.ravel(), minlength=n + 1)
        use = np.where((n_in >= 4)[lab] & (lab > 0), inner, lab).ravel()  # small: all pixels
        cnt = np.maximum(np.bincount(use, minlength=n + 1), 1)
        f = ev.features[box].reshape(-1, 3).astype(np.float64)
        mean = np.stack([np.bincount(use, weights=f[:, c], minlength=n + 1) for c in range(3)], axis=1) / cnt[:, None]
        mshade = np.bincount(use, weights=np.log(np.maximum(shade.ravel(), 1e-3)), minlength=n + 1) / cnt
        # texture energy: variance of the relative brightness within each rendered face, face interiors
        face = np.where(lab > 0, lab.astype(np.int64) * _SHADES + np.rint(shade * (_SHADES - 1)).astype(np.int64), 0)
        core = _erode(face, 2).ravel()
        n_core = np.bincount(core // _SHADES, minlength=n + 1)
        core = np.where((n_core >= 6)[use], core, np.where(use > 0, face.ravel(), 0))
        owner = core // _SHADES
        ccnt = np.maximum(np.bincount(owner, minlength=n + 1), 1)
        y = ev.brightness[box].ravel().astype(np.float64)
        nf = (n + 1) * _SHADES
        fmean = np.bincount(core, weights=y, minlength=nf) / np.maximum(np.bincount(core, minlength=nf), 1)
        ybar = np.maximum(np.bincount(owner, weights=y, minlength=n + 1) / ccnt, 1e-3)
        energy = np.bincount(owner, weights=(y - fmean[core]) ** 2, minlength=n + 1) / ccnt / ybar ** 2
        floor = ev.noise_energy / ybar ** 2  # the background's variance, relative to this region's brightness
        return visible[1:], mean[1:], mshade[1:], energy[1:], floor[1:]

    def _texture_terms(self, k: int, bricks: Sequence, visible, mean, mshade, energy, floor, textures: np.ndarray):
        """(N, T') colour costs, pattern costs and fitted gammas of the regions in view k under the texture
        indices ``textures`` (N, T') (row i: the candidates of brick i)."""
        cfg = self.config
        exp = self._tex_features[textures].copy()  # (N, T', 3)
        exp[..., 2] += mshade[:, None]
        obs = mean[:, None, :] / self._sigma
        exp = exp / self._sigma
        g = np.clip((obs * exp).sum(-1) / np.maximum((exp * exp).sum(-1), 1e-9), *cfg.gamma)
        d2 = ((obs - g[..., None] * exp) ** 2).sum(-1)
        colour = cfg.colour_weight * visible[:, None] * np.minimum(d2, cfg.colour_cap ** 2) / cfg.colour_cap ** 2
        view = self.views[k]
        pos = np.array([np.asarray(b.position, dtype=np.float64) for b in bricks]).reshape(-1, 3)
        depth = pos @ view.camera_from_world[2, :3] + view.camera_from_world[2, 3]
        size = 2.0 * view.K[0, 0] / np.maximum(depth, 1e-3)  # pixels spanned by 2 units at its depth
        bucket = np.clip(np.rint(np.log2(np.maximum(size, 1.0)) * 4), 0, len(_SIZES) - 1).astype(int)
        for b in np.unique(bucket[np.isnan(self._energy_camera[0, bucket])]):
            self._energy_camera[:, b] = [_template_energy(p, int(_SIZES[b])) for p in self._paths]
        hi = self._energy_full[textures] * cfg.gamma[1] ** 2
        lo = self._energy_camera[textures, bucket[:, None]] * cfg.pattern_low
        excess = np.maximum(energy - floor, 0.0)[:, None]
        eps = (cfg.pattern_floor + 2.0 * floor)[:, None]
        ratio = np.maximum(np.maximum(np.log((excess + eps) / (hi + eps)), np.log((lo + eps) / (excess + eps))), 0.0)
        pattern = cfg.pattern_weight * visible[:, None] * np.clip((ratio - cfg.pattern_tolerance) / cfg.pattern_scale,
                                                                   0.0, 1.0)
        return colour, pattern, g

    def _silhouette(self, k: int, lab: np.ndarray, shade: np.ndarray, tex: np.ndarray, gamma: np.ndarray, n: int,
                    box=(slice(None), slice(None))) -> np.ndarray:
        """(N,) per brick: sum over its visible pixels of 1 - F, the photo's part of it times how unlike
        its texture (under the rendered shade and the region's gamma) the pixel looks, in [0, 1] (a brick
        coloured like the background is not blamed by the photo for looking like it; the network's
        masks still count in full)."""
        sel = np.flatnonzero(lab.ravel())
        ids = lab.ravel()[sel] - 1
        exp = self._tex_features[tex[ids]].copy()
        exp[:, 2] += np.log(np.maximum(shade.ravel()[sel], 1e-3))
        ev = self.evidence[k]
        f = ev.features[box].reshape(-1, 3)[sel]
        d2 = (((f - gamma[ids, None] * exp) / self._sigma) ** 2).sum(axis=1)
        unlike = np.minimum(d2 / self.config.ambiguity ** 2, 1.0)
        w = (ev.photo_share[box].ravel()[sel] * (1.0 - ev.photo[box].ravel()[sel]) * unlike
             + ev.net_share[box].ravel()[sel] * (1.0 - ev.net[box].ravel()[sel]))
        return np.bincount(ids, weights=w, minlength=n)

    def score(self, bricks: Sequence, *, keep_render: bool = False) -> Score:
        """The :class:`Score` of ``bricks`` (``.shape .texture .position .quaternion``) against every view."""
        n, kv = len(bricks), len(self.views)
        res = self.render(bricks)
        sil, col, pat = np.zeros((n, kv)), np.zeros((n, kv)), np.zeros((n, kv))
        vis = np.zeros((n, kv), np.int64)
        unexplained = np.zeros(kv)
        tex = np.array([self._tex_index[b.texture] for b in bricks], dtype=np.int64)
        for k in range(kv):
            ev = self.evidence[k]
            box = _box(res.masks[k])
            if box is None:
                unexplained[k] = ev.foreground_total
                continue
            lab, shade = res.masks[k][box], res.shade[k][box]
            unexplained[k] = ev.foreground_total - float(ev.foreground[box][lab > 0].sum())
            visible, mean, mshade, energy, floor = self._regions(k, lab, shade, n, box)
            vis[:, k] = visible
            c, p, g = self._texture_terms(k, bricks, visible, mean, mshade, energy, floor, tex[:, None])
            col[:, k], pat[:, k] = c[:, 0], p[:, 0]
            sil[:, k] = self._silhouette(k, lab, shade, tex, g[:, 0], n, box)
        per_brick = (sil + col + pat).sum(axis=1)
        per_view = unexplained + (sil + col + pat).sum(axis=0)
        return Score(float(per_view.sum()), per_view, per_brick, unexplained, sil, col, pat, vis,
                     res if keep_render else None)

    def texture_costs(self, bricks: Sequence) -> np.ndarray:
        """(N, T) colour + pattern cost, summed over the views, of each brick's visible region (the
        hypothesis as rendered) under each of the library's textures: a texture move needs no render."""
        n = len(bricks)
        res = self.render(bricks)
        out = np.zeros((n, len(self.texture_names)))
        allt = np.arange(len(self.texture_names))
        for k in range(len(self.views)):
            if not n:
                break
            box = _box(res.masks[k])
            if box is None:
                continue
            visible, mean, mshade, energy, floor = self._regions(k, res.masks[k][box], res.shade[k][box], n, box)
            c, p, _ = self._texture_terms(k, bricks, visible, mean, mshade, energy, floor,
                                          np.broadcast_to(allt, (n, len(allt))))
            out += c + p
        return out
