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
from core_model.photometric import background_model, invariant_features
from core_model.scene import Camera, Scene

from ..gl import GROUND_COLOR, GROUND_HALF_EXTENT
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
            confidence 1; scaled by the network's mean confidence in the view). 0.5: on validation
            scenes with the bundled checkpoints' masks, 1 and 2 did worse (docs/synthesis.md).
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
    net_weight: float = 0.5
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
    ground_extent: float | None = GROUND_HALF_EXTENT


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

    @functools.cached_property
    def stacked(self) -> np.ndarray:
        """(h, w, 9) float64: features, brightness, foreground, photo, net, photo_share, net_share."""
        planes = [self.brightness, self.foreground, self.photo, self.net, self.photo_share, self.net_share]
        return np.concatenate([self.features, np.stack(planes, axis=-1)], axis=-1).astype(np.float64)


# ----------------------------------------------------------------------------- evidence


def _resize(img: np.ndarray, w: int, h: int) -> np.ndarray:
    import cv2

    return cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA)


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
    model, bg = background_model(log_rgb, ground if ground.sum() > 0.2 * ground.size else np.ones_like(ground))
    feats = invariant_features(log_rgb - model)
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
def template_features(image_path: str) -> np.ndarray:
    """(3,) mean over a texture template's pixels of the invariant features of its log RGB."""
    from core_model.library import _read_texture

    img = _read_texture(image_path).astype(np.float64) / 255.0
    return invariant_features(np.log(np.maximum(img, _FLOOR))).reshape(-1, 3).mean(axis=0)


@functools.lru_cache(maxsize=4096)
def template_energy(image_path: str, size: int) -> float:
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
        self._tex_features = np.stack([template_features(p) for p in paths]) - invariant_features(np.log(ground))
        self._sigma = np.array([config.sigma_chroma, config.sigma_chroma, config.sigma_lum])
        self._energy_full = np.array([template_energy(p, 0) for p in paths])  # (T,)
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

    def _pixels(self, res: RasterResult, n: int) -> dict | None:
        """The render and the evidence on the bricks of every view, flattened over the views: per pixel
        its view ``k``, brick ``lab`` (index + 1, 0 = none), slot ``gid = k * (n + 1) + lab`` and the slots
        of its brick interior (``use``: pixels whose 4 neighbours show the same brick, all of the brick's
        pixels when fewer than 4) and face interior (``core``: 2 pixels from any edge of its rendered face,
        where blur and JPEG ringing do not reach; the brick's interior when fewer than 6). None: no brick
        in any view."""
        cols = {key: [] for key in ("k", "lab", "inner", "face", "core", "shade", "ev")}
        for k, ev in enumerate(self.evidence):
            box = _box(res.masks[k])
            if box is None:
                continue
            lab, shade = res.masks[k][box], res.shade[k][box]
            level = np.rint(shade * (_SHADES - 1)).astype(np.int64)
            face = np.where(lab > 0, lab.astype(np.int64) * _SHADES + level, 0)
            sel = np.flatnonzero(lab.ravel())  # the erosions saw the neighbours; only brick pixels count
            for key, a in (("lab", lab), ("inner", _erode(lab, 1)), ("face", face), ("core", _erode(face, 2)),
                           ("shade", shade)):
                cols[key].append(a.ravel()[sel])
            cols["ev"].append(ev.stacked[box].reshape(-1, 9)[sel])
            cols["k"].append(np.full(len(sel), k, np.int64))
        if not cols["k"]:
            return None
        px = {key: np.concatenate(v) for key, v in cols.items()}
        ev = px.pop("ev")
        px["feat"] = ev[:, :3]
        for c, key in enumerate(("y", "fg", "photo", "net", "ps", "ns"), start=3):
            px[key] = ev[:, c]
        off = px["k"] * (n + 1)
        slots = len(self.views) * (n + 1)
        px["gid"] = off + px["lab"]
        n_in = np.bincount(off + px["inner"], minlength=slots)
        use = np.where((n_in[px["gid"]] >= 4) & (px["lab"] > 0), px["inner"], px["lab"])
        n_core = np.bincount(off + px["core"] // _SHADES, minlength=slots)
        core = np.where(n_core[off + use] >= 6, px["core"], np.where(use > 0, px["face"], 0))
        px["use"], px["core"] = off + use, off * _SHADES + core
        return px

    def _regions(self, px: dict, n: int):
        """Per brick and view, (n, K) arrays: visible pixels; mean features (n, K, 3) and mean log shade of
        its interior; its texture energy and that energy's noise floor (see the module docstring)."""
        kv = len(self.views)
        slots = kv * (n + 1)

        def per(ids, w=None, m=slots):
            return np.bincount(ids, weights=w, minlength=m)

        def brick_view(a):  # (K * (n + 1), ...) slots -> (n, K, ...) without the background slots
            return np.swapaxes(a.reshape(kv, n + 1, *a.shape[1:])[:, 1:], 0, 1)

        use, core = px["use"], px["core"]
        cnt = np.maximum(per(use), 1)
        f = px["feat"]
        mean = np.stack([per(use, f[:, c]) for c in range(3)], axis=1) / cnt[:, None]
        mshade = per(use, np.log(np.maximum(px["shade"], 1e-3))) / cnt
        owner = core // _SHADES
        ccnt = np.maximum(per(owner), 1)
        y = px["y"]
        fmean = per(core, y, slots * _SHADES) / np.maximum(per(core, None, slots * _SHADES), 1)
        ybar = np.maximum(per(owner, y) / ccnt, 1e-3)
        energy = per(owner, (y - fmean[core]) ** 2) / ccnt / ybar ** 2
        noise = np.repeat([e.noise_energy for e in self.evidence], n + 1)
        return (brick_view(per(px["gid"])), brick_view(mean), brick_view(mshade), brick_view(energy),
                brick_view(noise / ybar ** 2))

    def _texture_terms(self, bricks: Sequence, visible, mean, mshade, energy, floor, textures: np.ndarray):
        """(n, K, T') colour costs, pattern costs and fitted gammas of the regions (the (n, K) statistics
        of :meth:`_regions`) under the texture indices ``textures`` (n, T') (row i: brick i's candidates)."""
        cfg = self.config
        exp = self._tex_features[textures][:, None].repeat(len(self.views), 1)  # (n, K, T', 3)
        exp[..., 2] += mshade[..., None]
        obs = mean[:, :, None, :] / self._sigma
        exp = exp / self._sigma
        g = np.clip((obs * exp).sum(-1) / np.maximum((exp * exp).sum(-1), 1e-9), *cfg.gamma)
        d2 = ((obs - g[..., None] * exp) ** 2).sum(-1)
        vis = visible[..., None]
        colour = cfg.colour_weight * vis * np.minimum(d2, cfg.colour_cap ** 2) / cfg.colour_cap ** 2
        pos = np.array([np.asarray(b.position, dtype=np.float64) for b in bricks]).reshape(-1, 3)
        cfw = np.stack([v.camera_from_world[2] for v in self.views])  # (K, 4) depth rows
        depth = pos @ cfw[:, :3].T + cfw[:, 3]  # (n, K)
        fx = np.array([v.K[0, 0] for v in self.views])
        size = 2.0 * fx / np.maximum(depth, 1e-3)  # pixels spanned by 2 units at its depth
        bucket = np.clip(np.rint(np.log2(np.maximum(size, 1.0)) * 4), 0, len(_SIZES) - 1).astype(int)
        for b in np.unique(bucket[np.isnan(self._energy_camera[0, bucket])]):
            self._energy_camera[:, b] = [template_energy(p, int(_SIZES[b])) for p in self._paths]
        hi = self._energy_full[textures][:, None] * cfg.gamma[1] ** 2  # (n, 1, T')
        lo = self._energy_camera[textures[:, None, :], bucket[..., None]] * cfg.pattern_low  # (n, K, T')
        excess = np.maximum(energy - floor, 0.0)[..., None]
        eps = (cfg.pattern_floor + 2.0 * floor)[..., None]
        ratio = np.maximum(np.maximum(np.log((excess + eps) / (hi + eps)), np.log((lo + eps) / (excess + eps))), 0.0)
        pattern = cfg.pattern_weight * vis * np.clip((ratio - cfg.pattern_tolerance) / cfg.pattern_scale, 0.0, 1.0)
        return colour, pattern, g

    def _silhouette(self, px: dict, tex: np.ndarray, gamma: np.ndarray, n: int) -> np.ndarray:
        """(n, K) per brick and view: sum over its visible pixels of 1 - F, the photo's part of it times how
        unlike its texture (under the rendered shade and the region's gamma (n, K)) the pixel looks, in
        [0, 1] (a brick coloured like the background is not blamed by the photo for looking like it; the
        network's masks still count in full)."""
        covered = px["lab"] > 0
        ids, k = px["lab"][covered] - 1, px["k"][covered]
        w = px["ns"][covered] * (1.0 - px["net"][covered])
        blame = px["ps"][covered] * (1.0 - px["photo"][covered])  # the photo's "nothing here"
        sel = np.flatnonzero(blame > 1e-4)  # how unlike the texture: only where the photo blames at all
        if len(sel):
            i, kk = ids[sel], k[sel]
            exp = self._tex_features[tex[i]]
            exp[:, 2] += np.log(np.maximum(px["shade"][covered][sel], 1e-3))
            d2 = (((px["feat"][covered][sel] - gamma[i, kk][:, None] * exp) / self._sigma) ** 2).sum(axis=1)
            w[sel] += blame[sel] * np.minimum(d2 / self.config.ambiguity ** 2, 1.0)
        kv = len(self.views)
        return np.bincount(ids * kv + k, weights=w, minlength=n * kv).reshape(n, kv)

    def score(self, bricks: Sequence, *, keep_render: bool = False) -> Score:
        """The :class:`Score` of ``bricks`` (``.shape .texture .position .quaternion``) against every view."""
        n, kv = len(bricks), len(self.views)
        res = self.render(bricks)
        sil, col, pat = np.zeros((n, kv)), np.zeros((n, kv)), np.zeros((n, kv))
        vis = np.zeros((n, kv), np.int64)
        unexplained = np.array([e.foreground_total for e in self.evidence])
        px = self._pixels(res, n) if n else None
        if px is not None:
            covered = px["lab"] > 0
            unexplained -= np.bincount(px["k"][covered], weights=px["fg"][covered], minlength=kv)
            tex = np.array([self._tex_index[b.texture] for b in bricks], dtype=np.int64)
            vis, mean, mshade, energy, floor = self._regions(px, n)
            c, p, g = self._texture_terms(bricks, vis, mean, mshade, energy, floor, tex[:, None])
            col, pat = c[..., 0], p[..., 0]
            sil = self._silhouette(px, tex, g[..., 0], n)
        per_brick = (sil + col + pat).sum(axis=1)
        per_view = unexplained + (sil + col + pat).sum(axis=0)
        return Score(float(per_view.sum()), per_view, per_brick, unexplained, sil, col, pat, vis,
                     res if keep_render else None)

    def texture_costs(self, bricks: Sequence) -> np.ndarray:
        """(N, T) colour + pattern cost, summed over the views, of each brick's visible region (the
        hypothesis as rendered) under each of the library's textures: a texture move needs no render."""
        n, nt = len(bricks), len(self.texture_names)
        px = self._pixels(self.render(bricks), n) if n else None
        if px is None:
            return np.zeros((n, nt))
        c, p, _ = self._texture_terms(bricks, *self._regions(px, n), np.broadcast_to(np.arange(nt), (n, nt)))
        return (c + p).sum(axis=1)
