"""Add the bricks that observed foreground asks for: pixels that look like a brick and that no brick covers.

The network's count is a guess too (issue #12): a brick it never proposed and that nothing rests on (one under a
tower leaves a gap: :mod:`.fill` handles those) leaves foreground that the hypothesis labels background, in every view
that sees it. :func:`proposals` finds where on the ground that foreground agrees across views: each seat of
a grid (x, y every ``GRID`` units) on the ground and over the top of every brick, raised by the half-height
of each of the library's shapes, projected into every working view scores the share of unexplained pixels around its projection; the best points, at least
``SEPARATION`` apart, that at least two views support are proposed. :func:`explain` offers at each a new
brick of every shape, at yaws 30 degrees apart, in every texture (one render prices every texture), keeps
the one that lowers the cost most (the search's one cost, gravity included) and polishes it
(:func:`.fill.polish`, every shape). Nothing of the scene's ground truth is read.

"Unexplained" at a pixel: the hypothesis labels it background, and the per-pixel evidence says a brick of
some texture explains it better than the background by more than ``MARGIN`` (cost units per pixel); LEGO:
also a pixel a brick covers whose colour another texture explains better than the brick's own by more than
``RefineParams.explain_colour`` (a plate missed on top of a brick: the hypothesis draws the brick's top
there). At most ``RefineParams.explain_tries`` proposals are tried.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import moves
from .fill import best_offer, filler_prediction, filler_yaws, polish
from .hypothesis import HypBrick, restack

if TYPE_CHECKING:
    from .search import _Search

#: Grid step (world units) and the least distance in x, y between two proposals at one height.
GRID, SEPARATION = 0.25, 1.0
#: A pixel is unexplained where the background costs this much more than the best brick texture.
MARGIN = 0.5
#: Gaussian radius (working pixels) of the neighbourhood whose unexplained share scores a projected point.
SIGMA = 3.0
#: Least share for a view to support a point, and the views needed.
MIN_SHARE, MIN_VIEWS = 0.4, 2


def unexplained(s: "_Search") -> np.ndarray:
    """(K, h, w) bool: the current hypothesis' unexplained pixels (see the module docstring)."""
    best = s.ev.costs[:, 1:].min(axis=1)
    out = (s.cur_labels == 0) & (s.ev.costs[:, 0] - best > MARGIN)
    if s.lego and s.p.explain_colour > 0:  # a brick's pixels whose colour another texture explains much better
        out |= (s.cur_labels > 0) & (s.pixel_costs() - best > s.p.explain_colour)
    return out


def _share(mask: np.ndarray) -> np.ndarray:
    """(K, h, w) the share of unexplained pixels around each pixel, Gaussian-weighted (``SIGMA`` working
    pixels: about a unit brick's half width at the working resolution), so that a speckled silhouette (a
    patterned texture fits its palette pixel by pixel) still scores, highest near its middle."""
    import cv2

    return np.stack([cv2.GaussianBlur(m.astype(np.float32), (0, 0), SIGMA) for m in mask])


def _seats(s: "_Search") -> tuple[np.ndarray, np.ndarray]:
    """Candidate seats of a missing brick: (P, 2) x, y and (P,) the height its bottom would rest at: the
    ground grid around the hypothesis, and a grid over each brick's footprint (1 unit beyond it) at its top."""
    lib = s.library
    xy = np.array([b.position[:2] for b in s.cur]) if s.cur else np.zeros((1, 2))
    lo, hi = np.clip(xy.min(axis=0) - 3.0, -10, 10), np.clip(xy.max(axis=0) + 3.0, -10, 10)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + 1e-9, GRID), np.arange(lo[1], hi[1] + 1e-9, GRID))
    pts, base = [np.stack([gx.ravel(), gy.ravel()], axis=1)], [np.zeros(gx.size)]
    for b in s.cur:
        sh = lib.shapes[b.shape]
        r = 0.5 * float(np.hypot(*sh.size[:2])) + 0.5
        g = np.arange(-r, r + 1e-9, GRID)
        bx, by = np.meshgrid(b.position[0] + g, b.position[1] + g)
        pts.append(np.stack([bx.ravel(), by.ravel()], axis=1))
        base.append(np.full(bx.size, b.position[2] + sh.height / 2))
    return np.concatenate(pts), np.concatenate(base)


def proposals(s: "_Search", limit: int = 3) -> list[np.ndarray]:
    """Up to ``limit`` seats (x, y, bottom height) where unexplained foreground agrees across views, best
    first: on the ground or on the top of a brick of the hypothesis."""
    share = _share(unexplained(s))
    if not share.any():
        return []
    pts2, base = _seats(s)
    best = np.zeros(len(pts2))
    for hh in sorted({round(sh.height / 2, 6) for sh in s.library.shapes.values()}):
        pts = np.concatenate([pts2, (base + hh)[:, None], np.ones((len(pts2), 1))], axis=1)
        score = np.zeros(len(pts2))
        views = np.zeros(len(pts2), int)
        for k, cam in enumerate(s.ev.cameras):
            uvw = pts @ s.P[k].T
            ok = uvw[:, 2] > 0.05
            u = np.floor(uvw[:, 0] / np.maximum(uvw[:, 2], 1e-9)).astype(int)
            v = np.floor(uvw[:, 1] / np.maximum(uvw[:, 2], 1e-9)).astype(int)
            ok &= (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
            val = np.zeros(len(pts2))
            val[ok] = share[k, v[ok], u[ok]]
            score += val
            views += val >= MIN_SHARE
        best = np.maximum(best, np.where(views >= MIN_VIEWS, score, 0.0))
    seats = np.concatenate([pts2, base[:, None]], axis=1)
    out: list[np.ndarray] = []
    for i in np.argsort(-best, kind="stable"):
        if best[i] <= 0 or len(out) >= limit:
            break
        if all(np.linalg.norm(seats[i, :2] - p[:2]) >= SEPARATION or abs(seats[i, 2] - p[2]) > 0.1 for p in out):
            out.append(seats[i])
    return out


def explain(s: "_Search", max_added: int = 3) -> int:
    """Add, one at a time, the brick at a proposal that lowers the cost most (see the module docstring);
    commits each; returns how many were added. ``s.snap`` must be None (gravity)."""
    lib = s.library
    shapes, textures = list(lib.shapes), list(lib.textures)
    added = 0
    tried: list[np.ndarray] = []
    while added < max_added and len(tried) < s.p.explain_tries:
        props = [p for p in proposals(s, 3 + len(tried)) if all(np.linalg.norm(p - q) >= GRID / 2 for q in tried)]
        if not props:
            return added
        p = props[0]
        tried.append(p)
        source = s.add_filler(filler_prediction(lib, len(s.scene.cameras), p, 0.0, shapes))
        offered = []
        for name in shapes:
            h = lib.shapes[name].height
            for yaw in filler_yaws(lib.shapes[name].symmetry, 0.0, s.lego, s.p.offer_yaw_deg):
                b = HypBrick(name, textures[0], np.array([p[0], p[1], p[2] + h / 2]), float(yaw), source)
                offered.append((moves.seated(b, lib), textures))
        base = list(s.cur)
        pick = best_offer(s, base, offered)
        if pick is None:
            continue
        s.commit(restack(base + [pick], lib, None))
        polish(s, len(base), shapes)
        added += 1
    return added
