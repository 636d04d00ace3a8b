"""What draws the search's hypotheses: instance labels of whole working views, and of crops of them.

The search (:mod:`.search`) prices a move by re-rendering only the boxes the move can change
(``crops``), and the hypothesis it keeps in whole (``full``). Two labellers share that interface:

* :class:`RasterLabels` (the default, ``RefineParams.labels = "raster"``): the numpy renderer of
  :mod:`.raster`. Each brick's layer (its depth alone in one working view) is cached by (view, shape,
  pose), so a crop costs one new layer per moved brick and a composite by minimum depth of the layers
  that meet it (where :class:`TinyLabels` draws a TinyRenderer frame for every crop). Its labels agree with TinyRenderer's
  pixel for pixel but where a face edge passes within float error of a pixel centre (docs/synthesis.md).
* :class:`TinyLabels` (``"tiny"``): any renderer with ``render(cameras, bricks)``, e.g.
  :class:`core_model.sim.render.PyBulletRenderer`, given cameras cropped to the boxes (every brick drawn:
  those outside a crop cost TinyRenderer only their clipped triangles).

``crops_over`` is ``crops`` for a caller that passes the same bricks again and again with a few changed (the
search's trials): :meth:`RasterLabels.crops_over` composites the unchanged ones once over whole views and
keeps that, drawing only the others over it, with the same labels; TinyLabels draws them all.

Labels are brick index + 1 in the list given, 0 the background; textures do not matter. Where two bricks
lie at the same depth the one first in the list shows.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from core_model.library import BrickLibrary
from core_model.scene import Camera

from .identity_cache import ByIdentity
from .params import LABELS
from .raster import _EMPTY, Rasterizer, View, paint

Box = tuple[int, int, int, int, int]
"""(k, x0, y0, x1, y1): columns x0:x1 and rows y0:y1 of working view k."""


def box_proxy(library: BrickLibrary) -> BrickLibrary:
    """``library`` with every LEGO shape's mesh replaced by its body box (no studs), for fast label renders:
    the same labels but for the studs' few pixels."""
    import trimesh

    shapes = {name: dataclasses.replace(sh, mesh=trimesh.creation.box(extents=sh.size)) if sh.kind == "lego" else sh
              for name, sh in library.shapes.items()}
    return dataclasses.replace(library, shapes=shapes)


def labeller(library: BrickLibrary, kind: str):
    """The labeller ``RefineParams.labels`` names, of ``library`` (LEGO: of its :func:`box_proxy`):
    ``"raster"`` or ``"tiny"`` (a PyBulletRenderer of its own; close it)."""
    shapes = box_proxy(library) if library.kind == "lego" else library
    if kind == "raster":
        return RasterLabels(shapes)
    if kind == "tiny":
        from ..render import PyBulletRenderer

        return TinyLabels(PyBulletRenderer(shapes))
    raise ValueError(f"labels: expected one of {', '.join(LABELS)}, got {kind!r}")


def window(image: np.ndarray, H: int, W: int, y0: np.ndarray, x0: np.ndarray, plane: np.ndarray | None = None
           ) -> np.ndarray:
    """(N, H, W) copies of ``image[y0[n]:y0[n] + H, x0[n]:x0[n] + W]`` (windows inside the image), or with
    ``plane`` of ``image[plane[n], ...]`` ((P, h, w) images). (numpy's ``sliding_window_view`` indexed the
    same way, built directly: it costs twice as much as the copy on the search's small windows.)"""
    image = np.ascontiguousarray(image)
    *lead, h, w = image.shape
    *ls, s0, s1 = image.strides
    views = np.ndarray((*lead, h - H + 1, w - W + 1, H, W), image.dtype, image, 0, (*ls, s0, s1, s0, s1))
    return views[y0, x0] if plane is None else views[plane, y0, x0]


def crop_camera(cam: Camera, x0: int, y0: int, x1: int, y1: int) -> Camera:
    """``cam`` seeing only its pixels [x0, x1) x [y0, y1) (the principal point shifted)."""
    K = np.array(cam.K, dtype=np.float64)
    K[0, 2] -= x0
    K[1, 2] -= y0
    return dataclasses.replace(cam, K=K, width=x1 - x0, height=y1 - y0)


class TinyLabels:
    """Labels from a renderer with ``render(cameras, bricks) -> masks`` (TinyRenderer: a frame per crop)."""

    reads_texture = True
    """The renderer loads each brick's texture: give it the bricks in one (the search does)."""

    def __init__(self, renderer):
        self.renderer = renderer

    def full(self, cameras: Sequence[Camera], bricks: Sequence) -> list[np.ndarray]:
        return list(self.renderer.render(cameras, bricks).masks)

    def crops(self, cameras: Sequence[Camera], boxes: Sequence[Box], bricks: Sequence) -> list[np.ndarray]:
        cams = [crop_camera(cameras[k], x0, y0, x1, y1) for k, x0, y0, x1, y1 in boxes]
        if not bricks:
            return [np.zeros((c.height, c.width), np.int32) for c in cams]
        return list(self.renderer.render(cams, bricks).masks)

    def crops_over(self, cameras: Sequence[Camera], boxes: Sequence[Box], bricks: Sequence,
                   fixed: Sequence[int]) -> list[np.ndarray]:
        """:meth:`crops` (TinyRenderer keeps no composite: ``fixed`` is not used)."""
        return self.crops(cameras, boxes, bricks)

    def prepare(self) -> None:
        """Nothing to work out ahead (the interface of :class:`RasterLabels`)."""

    def crops_many(self, cameras: Sequence[Camera], boxes: Sequence[Box], trials: Sequence[Sequence],
                   fixed: Sequence[int]) -> list[np.ndarray]:
        """Per box, the (N, h, w) labels of each of the N ``trials`` (a frame per trial)."""
        per = [self.crops(cameras, boxes, t) for t in trials]
        return [np.stack([p[b] for p in per]) for b in range(len(boxes))]

    def close(self) -> None:
        self.renderer.close()


class RasterLabels:
    """Labels from the cached layers of a :class:`.raster.Rasterizer` (one per library, shared by scenes:
    its cache is keyed by view)."""

    reads_texture = False
    """Layers depend on the shape and the pose only."""

    def __init__(self, library: BrickLibrary, cache_size: int = 20000):
        self.rasterizer = Rasterizer(library, cache_size=cache_size, shade=False)  # labels need depth only
        self._views: dict[int, tuple[Camera, View]] = {}
        # crops_over, crops_many: per cameras and fixed bricks, {k: (depth, owner)} of whole views
        self._bases = ByIdentity(4)

    def prepare(self) -> None:
        """The library's shapes cut into the parts the rasterizer casts, now (:meth:`.raster.Rasterizer.prepare`)."""
        self.rasterizer.prepare()

    def _view(self, cam: Camera) -> View:
        hit = self._views.get(id(cam))
        if hit is None or hit[0] is not cam:
            if len(self._views) > 256:
                self._views.clear()
            hit = self._views[id(cam)] = (cam, View.of(cam))
        return hit[1]

    def full(self, cameras: Sequence[Camera], bricks: Sequence) -> list[np.ndarray]:
        return self.crops(cameras, [(k, 0, 0, c.width, c.height) for k, c in enumerate(cameras)], bricks)

    def crops(self, cameras: Sequence[Camera], boxes: Sequence[Box], bricks: Sequence) -> list[np.ndarray]:
        ks = sorted({box[0] for box in boxes})
        rows = dict(zip(ks, self.rasterizer.layers([self._view(cameras[k]) for k in ks], bricks)))
        out = []
        for k, x0, y0, x1, y1 in boxes:
            depth = np.full((y1 - y0, x1 - x0), np.inf, np.float32)
            owner = np.full(depth.shape, -1, np.int32)
            for i, lay in enumerate(rows[k]):
                paint(depth, owner, lay, x0, y0, i)
            out.append(owner + 1)
        return out

    def _base(self, cameras: Sequence[Camera], bricks: Sequence, fixed: list[int], ks: list[int]) -> dict:
        """{k: (depth, owner)} of whole views ``ks``: the composite of ``bricks`` at the indices ``fixed``
        (owner: position in ``fixed``, -1 none), kept for the next calls with the same objects in the same
        order (the last few kept)."""
        base = self._bases.get((*cameras, *(bricks[i] for i in fixed)), dict, tag=len(cameras))
        todo = [k for k in ks if k not in base]
        if todo:
            rows = self.rasterizer.layers([self._view(cameras[k]) for k in todo], [bricks[i] for i in fixed])
            for k, row in zip(todo, rows):
                depth = np.full((cameras[k].height, cameras[k].width), np.inf, np.float32)
                owner = np.full(depth.shape, -1, np.int32)
                for p, lay in enumerate(row):
                    paint(depth, owner, lay, 0, 0, p)
                base[k] = (depth, owner)
        return base

    def crops_over(self, cameras: Sequence[Camera], boxes: Sequence[Box], bricks: Sequence,
                   fixed: Sequence[int]) -> list[np.ndarray]:
        """:meth:`crops` of ``bricks``, those at the ascending indices ``fixed`` taken from a composite of them
        over whole views that is kept for the next calls with the same objects in the same order (the last
        few kept); the others are drawn over it, a pixel going to the nearer brick, on a tie to the one
        first in ``bricks``."""
        fixed = list(fixed)
        ks = sorted({box[0] for box in boxes})
        base = self._base(cameras, bricks, fixed, ks)
        kept = set(fixed)
        moved = [j for j in range(len(bricks)) if j not in kept]
        rows = dict(zip(ks, self.rasterizer.layers([self._view(cameras[k]) for k in ks], [bricks[j] for j in moved])))
        index = np.array([*fixed, -1], np.int32)  # position in fixed -> index in bricks (-1 -> -1)
        out = []
        for k, x0, y0, x1, y1 in boxes:
            depth = base[k][0][y0:y1, x0:x1].copy()
            owner = index[base[k][1][y0:y1, x0:x1]]
            for j, lay in zip(moved, rows[k]):
                paint(depth, owner, lay, x0, y0, j)
            out.append(owner + 1)
        return out

    def crops_many(self, cameras: Sequence[Camera], boxes: Sequence[Box], trials: Sequence[Sequence],
                   fixed: Sequence[int]) -> list[np.ndarray]:
        """Per box, the (N, h, w) labels of each of the N ``trials`` (brick lists of one length that hold the
        same objects at the ascending indices ``fixed``): :meth:`crops_over` of each, the N drawn together
        (their layers in one batch, one array operation per changed index instead of one paint per trial)."""
        fixed = list(fixed)
        ks = sorted({box[0] for box in boxes})
        base = self._base(cameras, trials[0], fixed, ks)
        kept = set(fixed)
        moved = [j for j in range(len(trials[0])) if j not in kept]
        n, m = len(trials), len(moved)
        rows = dict(zip(ks, self.rasterizer.layers([self._view(cameras[k]) for k in ks],
                                                   [t[j] for t in trials for j in moved])))  # trial-major
        index = np.array([*fixed, -1], np.int32)  # position in fixed -> index in bricks
        out = []
        for k, x0, y0, x1, y1 in boxes:
            h, w = y1 - y0, x1 - x0
            depth = np.broadcast_to(base[k][0][y0:y1, x0:x1], (n, h, w)).copy()
            owner = np.broadcast_to(index[base[k][1][y0:y1, x0:x1]], (n, h, w)).copy()
            for q, j in enumerate(moved):
                d = np.full((n, h, w), np.inf, np.float32)
                for t in range(n):
                    lay = rows[k][t * m + q]
                    a0, a1, b0, b1 = max(lay.y0, y0), min(lay.y1, y1), max(lay.x0, x0), min(lay.x1, x1)
                    if a0 < a1 and b0 < b1:
                        d[t, a0 - y0:a1 - y0, b0 - x0:b1 - x0] = lay.depth[a0 - lay.y0:a1 - lay.y0, b0 - lay.x0:b1 - lay.x0]
                wins = np.where(owner > j, d <= depth, d < depth)  # :func:`.raster.paint`'s rule
                np.copyto(depth, d, where=wins)
                np.copyto(owner, j, where=wins)
            out.append(owner + 1)
        return out

    def over_base(self, cameras: Sequence[Camera], ks: Sequence[int], bricks: Sequence, changed: Sequence[int],
                  trials: Sequence[Sequence]) -> tuple[dict[int, np.ndarray], dict[int, tuple]]:
        """What each trial draws in views ``ks``: ``bricks`` with those at the ascending indices ``changed``
        replaced by the trial's (``trials[n][q]`` in place of ``bricks[changed[q]]``; None: gone; an index
        past ``bricks``: a brick added after them), the others kept.

        Returns ({k: (h, w) the labels of the others alone, their index in ``bricks`` + 1, 0 none: the same
        array for the same others at the same indices while their composite is kept}, {k: (y0,
        x0, shows)}): per trial a window of the view around its changed bricks' layers (rows ``y0[n]`` and
        columns ``x0[n]`` on, all windows of one size, inside the view) and ``shows[q]`` (N, H, W) where it
        shows its brick ``q`` (in place of ``bricks[changed[q]]``); elsewhere in the window, and outside
        it, a trial shows what the others alone show. The same labels as :meth:`crops_many` of the trials (:func:`.raster.paint`'s
        rule), over each trial's own window instead of the box around them all; the others' composite is
        kept as that one's is."""
        changed = list(changed)
        out = set(changed)
        fixed = [i for i in range(len(bricks)) if i not in out]
        base = self._base(cameras, bricks, fixed, list(ks))
        m = len(changed)
        drawn_at = [p for p, c in enumerate(c for t in trials for c in t) if c is not None]
        some = self.rasterizer.layers([self._view(cameras[k]) for k in ks],
                                      [c for t in trials for c in t if c is not None])
        rows = []
        for row in some:  # None (a brick gone) draws nothing
            full = [_EMPTY] * (len(trials) * m)
            for p, lay in zip(drawn_at, row):
                full[p] = lay
            rows.append(full)
        index = np.array([*fixed, -1], np.int32)  # position in fixed -> index in bricks
        behind, drawn = {}, {}
        for k, lays in zip(ks, rows):
            depth, owner = base[k]
            key = ("index", k, tuple(fixed))  # kept with the composite: the same arrays for the same bricks
            if key not in base:
                base[key] = index[owner], index[owner] + 1
            owner, behind[k] = base[key]
            h, w = depth.shape
            n = len(trials)
            # per trial the rows and columns its layers cover (an empty layer covers none)
            rect = np.array([(lay.y0, lay.y1, lay.x0, lay.x1) for lay in lays]).reshape(n, m, 4)
            empty = ((rect[..., 1] <= rect[..., 0]) | (rect[..., 3] <= rect[..., 2]))[..., None]
            lo = np.where(empty, [h, h, w, w], rect).min(axis=1)
            hi = np.where(empty, 0, rect).max(axis=1)
            if not (hi[:, 1] > lo[:, 0]).any():
                continue
            H, W = int((hi[:, 1] - lo[:, 0]).max()), int((hi[:, 3] - lo[:, 2]).max())
            y0 = np.clip(lo[:, 0], 0, h - H)
            x0 = np.clip(lo[:, 2], 0, w - W)
            near = window(depth, H, W, y0, x0)
            # who shows where: the index of the brick (one brick changed: only whether a later one than it)
            who = window(owner, H, W, y0, x0) if m > 1 else window(owner > changed[0], H, W, y0, x0)
            at = (rect[..., 0] - y0[:, None]).tolist(), (rect[..., 2] - x0[:, None]).tolist()  # (n, m) offsets
            for q, j in enumerate(changed):
                d = np.full((n, H, W), np.inf, np.float32)
                for t in range(n):
                    lay = lays[t * m + q]
                    if lay.y1 > lay.y0 and lay.x1 > lay.x0:
                        a, b = at[0][t][q], at[1][t][q]
                        d[t, a:a + lay.y1 - lay.y0, b:b + lay.x1 - lay.x0] = lay.depth
                wins = np.where(who > j if m > 1 else who, d <= near, d < near)  # :func:`.raster.paint`'s rule
                if m == 1:
                    drawn[k] = (y0, x0, [wins])
                    break
                if q < m - 1:  # the depth matters only to the bricks still to draw
                    np.copyto(near, d, where=wins)
                np.copyto(who, j, where=wins)
            else:
                drawn[k] = (y0, x0, [who == j for j in changed])
        return behind, drawn

    def close(self) -> None:
        """Nothing to release (the interface of the PyBullet renderers)."""
