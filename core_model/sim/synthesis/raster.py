"""A light renderer of the library's shapes: instance labels, depth and flat colour, numpy only.

Inference by synthesis renders thousands of hypotheses, most of them one brick away from the last one.
Every library shape is a union of convex parts (a box, a cylinder, a prism;
a LEGO brick is a box plus one cylinder per stud), and a convex part is the intersection of half-spaces
``n . x <= e``. The ray through a pixel enters the part at the largest of its lower bounds ``e / (n . r)``
over the planes facing the camera and leaves at the smallest upper bound, so one (pixels x planes) array
operation inside the part's projected bounding box gives its exact mask and depth at the pixel centres
(what TinyRenderer samples); the parts of all views of all bricks of one shape that a render lacks are cast
in one batch. A part that is not convex (a ``mesh`` shape) falls back to ray/triangle tests over its
triangles. Nothing here imports PyBullet or OpenCV. Its speed against TinyRenderer's is measured by
tests/benchmarks/test_synthesis_bench.py (docs/synthesis.md)::

    from core_model.sim.synthesis.raster import Rasterizer, View
    ras = Rasterizer(library)                         # a BrickLibrary (or "clevr" / "lego")
    views = [View.of(cam, scale=0.5) for cam in scene.cameras]     # working resolution: half
    out = ras.render(views, bricks)                   # bricks: .shape .texture .position .quaternion
    out.masks[k]    # (h, w) int32, brick index + 1, 0 = background (visible, modal)
    out.depth[k]    # (h, w) float32, world units along the optical axis, inf = background
    out.rgb[k]      # (h, w, 3) uint8: the texture's mean colour, flat shaded (colour=False: None)
    out.shade[k]    # (h, w) float32 Lambert factor of the face seen (0 on background)
    ras.render(views, bricks[:3])                     # any subset: labels are positions in the list given

``View.of(cam, scale=s, crop=(x0, y0, x1, y1))`` renders at ``s`` times the camera's resolution, and
optionally only the box ``[x0, x1) x [y0, y1)`` of that scaled image (pixels; the result is then
``(y1 - y0, x1 - x0)``). Pixel ``(i, j)`` (column, row) samples the ray through the continuous
point ``(i + 0.5, j + 0.5)`` of the view: ``K`` maps a world point to continuous pixel coordinates in
which pixel ``(i, j)`` covers ``[i, i + 1) x [j, j + 1)``, the convention under which
:func:`core_model.sim.world.gl_matrices` makes TinyRenderer agree with ``K`` (so masks agree with the
generators' pixel for pixel, except where a face edge passes within float error of a pixel centre).

Re-rendering after a move costs one brick. Each brick's *layer* in a view (its depth and face shade
inside its bounding box, rendered alone) is cached by (view, shape, position, quaternion); the texture is
applied at composition, so a texture move re-renders nothing and a pose move renders one layer. Layers
are composited by minimum depth. ``ground=True`` (default) hides what lies below the ground plane z = 0,
as the ground of the generators' world does. ``RasterRenderer`` wraps all this in the
``render(cameras, bricks)`` interface of :mod:`core_model.sim.render` (full resolution by default).
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from core_model.geometry import quat_to_matrix
from core_model.library import BrickLibrary, load_library
from core_model.scene import Camera

from .cast import AMBIENT, DIFFUSE, LIGHT_DIRECTION, NEAR, _cast_convex, _cast_mesh, _shade
from .parts import _Part, shape_parts

__all__ = ["AMBIENT", "DIFFUSE", "LIGHT_DIRECTION", "NEAR", "Layer", "RasterRenderer", "RasterResult", "Rasterizer", "View",
           "render_layer", "render_layers", "sees_ground"]

# ----------------------------------------------------------------------------- views


@dataclass(frozen=True, eq=False)
class View:
    """A camera at a working resolution: ``K`` (3x3, pixels of this view), ``camera_from_world`` (4x4,
    OpenCV), ``width`` x ``height`` pixels. Build with :meth:`of`; ``key`` identifies it in caches;
    ``Kinv`` and ``world_from_camera`` are the inverses, kept."""

    K: np.ndarray
    camera_from_world: np.ndarray
    width: int
    height: int
    key: bytes
    Kinv: np.ndarray
    world_from_camera: np.ndarray

    @classmethod
    def of(cls, camera: Camera, scale: float = 1.0, crop: tuple[int, int, int, int] | None = None) -> "View":
        """``camera`` rendered at ``scale`` times its resolution, optionally cropped to
        ``crop = (x0, y0, x1, y1)`` (pixels of the scaled image, x1/y1 exclusive)."""
        if not scale > 0:
            raise ValueError(f"scale: expected > 0, got {scale}")
        K = np.asarray(camera.K, dtype=np.float64).copy()
        K[:2] *= scale
        w, h = max(1, int(round(camera.width * scale))), max(1, int(round(camera.height * scale)))
        if crop is not None:
            x0, y0, x1, y1 = (int(c) for c in crop)
            if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
                raise ValueError(f"crop: expected 0 <= x0 < x1 <= {w} and 0 <= y0 < y1 <= {h}, got {crop}")
            K[0, 2] -= x0
            K[1, 2] -= y0
            w, h = x1 - x0, y1 - y0
        wfc = np.asarray(camera.world_from_camera, dtype=np.float64)
        cfw = np.linalg.inv(wfc)
        key = K.tobytes() + cfw.tobytes() + np.array([w, h]).tobytes()
        return cls(K, cfw, w, h, key, np.linalg.inv(K), wfc.copy())

    @functools.cached_property
    def ground_depth(self) -> np.ndarray:
        """(h, w) float64 depth at which the ray through each pixel centre meets the ground z = 0 (inf:
        never), computed once per view."""
        return _ground_depth(self, np.arange(self.width)[None] + 0.5, np.arange(self.height)[:, None] + 0.5)

    @property
    def pixel_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(h, w) continuous coordinates (u, v) of the pixel centres."""
        return np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)


# ----------------------------------------------------------------------------- layers


@dataclass(frozen=True)
class Layer:
    """One brick rendered alone in one view: inside the box rows ``y0:y1``, columns ``x0:x1``,
    ``depth`` (h, w) float32 (inf = not covered) and ``shade`` (h, w) float32 (None: rendered for the depth
    only). Empty: y0 == y1."""

    y0: int
    y1: int
    x0: int
    x1: int
    depth: np.ndarray
    shade: np.ndarray | None

    @property
    def empty(self) -> bool:
        return self.y1 <= self.y0 or self.x1 <= self.x0


_EMPTY = Layer(0, 0, 0, 0, np.zeros((0, 0), np.float32), np.zeros((0, 0), np.float32))


def _box(uv: np.ndarray, view: View) -> tuple[int, int, int, int]:
    """Pixel box (y0, y1, x0, x1) of pixel centres that can fall inside the projected points ``uv`` (N, 2)."""
    x0 = max(0, int(np.floor(uv[:, 0].min() - 0.5)))
    x1 = min(view.width, int(np.ceil(uv[:, 0].max() + 0.5)))
    y0 = max(0, int(np.floor(uv[:, 1].min() - 0.5)))
    y1 = min(view.height, int(np.ceil(uv[:, 1].max() + 0.5)))
    return y0, y1, x0, x1


def _cast_buckets(n: np.ndarray, e: np.ndarray, Kinv: np.ndarray, shade: np.ndarray | None, boxes: np.ndarray,
                  pairs: np.ndarray | None = None) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
    """:func:`.cast._cast_convex` of pieces whose boxes are of about the same size together (one call pads
    every box to the largest: a batch of a move's candidates in near and far views would cast mostly
    padding). Per piece its depth and shade (None without ``shade``), each at least its box's size."""
    P = len(boxes)
    hw = np.stack([boxes[:, 1] - boxes[:, 0], boxes[:, 3] - boxes[:, 2]], axis=1)
    # sizes within a factor 2 per side: the LEGO samples' search 4 to 9 % faster than within sqrt(2) (fewer
    # calls), 14 % slower within 4 (more padding)
    bucket = np.ceil(np.log2(np.maximum(hw, 1))).astype(int)
    depth: list = [None] * P
    face: list = [None] * P
    keys = bucket[:, 0] * 1000 + bucket[:, 1]
    for key in np.unique(keys):
        idx = np.nonzero(keys == key)[0]
        d, sh = _cast_convex(n[idx], e[idx], Kinv[idx], None if shade is None else shade[idx], boxes[idx], pairs)
        for q, i in enumerate(idx):
            depth[i] = d[q]
            face[i] = None if sh is None else sh[q]
    return depth, face


def render_layers(parts: Sequence[_Part], poses: Sequence[tuple[np.ndarray, np.ndarray, View]],
                  ground: bool = True, shade: bool = True, piece: np.ndarray | None = None) -> list[Layer]:
    """Layers of bricks of one shape (its ``parts``), each alone: ``poses[m] = (position (3,), quaternion
    (4,) wxyz, view)``. All pieces of all poses that share a plane count are cast in one array operation.
    ``shade=False``: depth only (the layers' ``shade`` None). ``piece`` (M,): bricks of several one-piece
    shapes at once, ``parts`` one convex part of their pieces (:meth:`Rasterizer.layers`), pose m the brick
    of piece ``piece[m]``."""
    M = len(poses)
    qs = [np.asarray(q, dtype=np.float64) for _, q, _ in poses]
    turns = {key: quat_to_matrix(q) for key, q in {q.tobytes(): q for q in qs}.items()}  # views of one brick
    R_wb = np.stack([turns[q.tobytes()] for q in qs])  # (M, 3, 3)
    cfw = np.stack([v.camera_from_world for _, _, v in poses])
    R = cfw[:, :3, :3] @ R_wb  # camera_from_brick
    t = np.einsum("mij,mj->mi", cfw[:, :3, :3], np.array([np.asarray(p, dtype=np.float64) for p, _, _ in poses])) \
        + cfw[:, :3, 3]
    K = np.stack([v.K for _, _, v in poses])
    size = np.array([[v.width, v.height] for _, _, v in poses])  # (M, 2)
    todo = []  # (part, item index per piece, piece index, boxes)
    for part in parts:
        if piece is None:
            cam = np.einsum("mij,svj->msvi", R, part.vertices) + t[:, None, None]  # (M, S, V, 3)
        else:  # (M, 1, V, 3): each pose its own piece
            cam = np.einsum("mij,msvj->msvi", R, part.vertices[piece][:, None]) + t[:, None, None]
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.einsum("mij,msvj->msvi", K[:, :2, :2], cam[..., :2] / z[..., None]) + K[:, None, None, :2, 2]
        lo, hi = np.floor(uv.min(axis=2) - 0.5), np.ceil(uv.max(axis=2) + 0.5)  # (M, S, 2)
        crossing = z.min(axis=2) <= NEAR  # the projection of a piece through the near plane is unbounded
        lo = np.where(crossing[..., None], 0, lo)
        hi = np.where(crossing[..., None], size[:, None], hi)
        lo, hi = np.clip(lo, 0, size[:, None]), np.clip(hi, 0, size[:, None])
        boxes = np.stack([lo[..., 1], hi[..., 1], lo[..., 0], hi[..., 0]], axis=-1).astype(int)  # (M, S, 4)
        keep = (z.max(axis=2) > NEAR) & (boxes[..., 1] > boxes[..., 0]) & (boxes[..., 3] > boxes[..., 2])
        m, sidx = np.nonzero(keep)
        if len(m):
            todo.append((part, m, sidx if piece is None else piece[m], boxes[m, sidx]))
    if not todo:
        return [_EMPTY] * M
    cast = []  # (item index per piece, boxes, depth, shade) per part
    for part, m, sidx, boxes in todo:
        if part.triangles is None:
            n = np.einsum("pij,pfj->pfi", R[m], part.normals[sidx])  # (P, F, 3) camera frame
            e = part.offsets[sidx] + np.einsum("pfi,pi->pf", n, t[m])
            face_shade = _shade(np.einsum("pij,pfj->pfi", R_wb[m], part.normals[sidx])) if shade else None
            d, sh = _cast_buckets(n, e, np.stack([poses[i][2].Kinv for i in m]), face_shade, boxes, part.pairs)
        else:  # a triangle soup is one piece (S = 1): P = its poses, cast one by one
            d, sh = zip(*[_cast_mesh(part.triangles @ R[j].T + t[j], part.triangles @ R_wb[j].T, poses[j][2].Kinv, b)
                          for j, b in zip(m, boxes)])
            d, sh = [x[0] for x in d], [x[0] for x in sh]
        cast.append((m, boxes, d, sh))
    layers: list[Layer] = [_EMPTY] * M
    if len(todo) == 1 and (len(todo[0][0].vertices) == 1 or piece is not None):  # one piece a pose: it is the layer
        for i, (by0, by1, bx0, bx1), ds, ss in zip(*cast[0]):
            depth = ds[:by1 - by0, :bx1 - bx0].copy()
            layers[i] = Layer(int(by0), int(by1), int(bx0), int(bx1), depth,
                              np.where(depth < np.inf, ss[:by1 - by0, :bx1 - bx0], np.float32(0)) if shade else None)
    else:  # the pieces' union: per pixel the nearest
        allm = np.concatenate([m for _, m, _, _ in todo])
        allb = np.concatenate([b for _, _, _, b in todo])
        for i in range(M):
            bi = allb[allm == i]
            if len(bi):
                y0, y1, x0, x1 = int(bi[:, 0].min()), int(bi[:, 1].max()), int(bi[:, 2].min()), int(bi[:, 3].max())
                layers[i] = Layer(y0, y1, x0, x1, np.full((y1 - y0, x1 - x0), np.inf, np.float32),
                                  np.zeros((y1 - y0, x1 - x0), np.float32) if shade else None)
        for m, boxes, d, sh in cast:
            for i, (by0, by1, bx0, bx1), ds, ss in zip(m, boxes, d, sh):
                lay = layers[i]
                h, w = by1 - by0, bx1 - bx0
                rows, cols = slice(by0 - lay.y0, by1 - lay.y0), slice(bx0 - lay.x0, bx1 - lay.x0)
                closer = ds[:h, :w] < lay.depth[rows, cols]
                np.copyto(lay.depth[rows, cols], ds[:h, :w], where=closer)
                if shade:
                    np.copyto(lay.shade[rows, cols], ss[:h, :w], where=closer)
    if ground:
        for (_, _, view), lay in zip(poses, layers):
            if lay.empty:
                continue
            under = view.ground_depth[lay.y0:lay.y1, lay.x0:lay.x1] < lay.depth
            np.copyto(lay.depth, np.inf, where=under)
            if shade:
                np.copyto(lay.shade, 0.0, where=under)
    return layers


def render_layer(parts: Sequence[_Part], position: np.ndarray, quaternion: np.ndarray, view: View,
                 ground: bool = True) -> Layer:
    """One brick (its shape's parts at ``position`` (3,), ``quaternion`` (4,) wxyz) alone in ``view``."""
    return render_layers(parts, [(position, quaternion, view)], ground)[0]


def _ground_depth(view: View, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Depth along the optical axis at which the rays through (u, v) meet the ground z = 0 (inf: never)."""
    wfc = view.world_from_camera
    coef = wfc[2, :3] @ view.Kinv  # world z of the ray point at depth 1, minus the centre's
    z_rate = coef[0] * u + coef[1] * v + coef[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = -wfc[2, 3] / z_rate
    return np.where(d > NEAR, d, np.inf)


def sees_ground(view: View, u: np.ndarray, v: np.ndarray, extent: float | None) -> np.ndarray:
    """(h, w) bool: the ray through (u, v) meets the ground z = 0 (within ``extent`` of the origin in x and
    y when given)."""
    depth = _ground_depth(view, u, v)
    ok = np.isfinite(depth)
    if extent is None:
        return ok
    wfc = view.world_from_camera
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ view.Kinv.T  # z = 1
    with np.errstate(invalid="ignore"):
        pts = (rays * np.where(ok, depth, 0.0)[..., None]) @ wfc[:3, :3].T + wfc[:3, 3]
    return ok & (np.abs(pts[..., 0]) <= extent) & (np.abs(pts[..., 1]) <= extent)


# ----------------------------------------------------------------------------- the rasterizer


@dataclass
class RasterResult:
    """Per view k: ``masks[k]`` (h, w) int32 brick index + 1 (0 = background); ``depth[k]`` (h, w) float32
    world units along the optical axis (inf = background); ``rgb[k]`` (h, w, 3) uint8 mean texture colour
    times ``shade[k]`` (h, w) float32 (None when rendered with ``colour=False``). Same first three fields
    as :class:`core_model.sim.render.RenderResult`."""

    masks: list[np.ndarray]
    depth: list[np.ndarray]
    rgb: list[np.ndarray | None]
    shade: list[np.ndarray]


def paint(depth: np.ndarray, owner: np.ndarray, lay: Layer, x0: int, y0: int, j: int,
          shade: np.ndarray | None = None) -> None:
    """Draw ``lay`` (the layer of brick j) into the buffers ``depth`` (h, w), ``owner`` (h, w; brick index, -1
    none) and ``shade`` if given, whose pixel (0, 0) is pixel (x0, y0) of the view: a pixel goes to brick j
    where it is nearer, or as near and j is earlier in the list than its owner (the background only where
    nearer), so the order in which bricks are drawn does not matter (drawn in list order, it is "nearer")."""
    h, w = depth.shape
    a0, a1, b0, b1 = max(lay.y0, y0), min(lay.y1, y0 + h), max(lay.x0, x0), min(lay.x1, x0 + w)
    if a0 >= a1 or b0 >= b1:
        return
    inner = (slice(a0 - lay.y0, a1 - lay.y0), slice(b0 - lay.x0, b1 - lay.x0))
    d = lay.depth[inner]
    sl = (slice(a0 - y0, a1 - y0), slice(b0 - x0, b1 - x0))
    near = depth[sl]
    wins = np.where(owner[sl] > j, d <= near, d < near)
    np.copyto(depth[sl], d, where=wins)
    np.copyto(owner[sl], j, where=wins)
    if shade is not None:
        np.copyto(shade[sl], lay.shade[inner], where=wins)


class Rasterizer:
    """Renders placed bricks of one library into :class:`View` s, caching one :class:`Layer` per
    (view, shape, pose) so that re-rendering a hypothesis after a move renders only the moved brick.

    Args:
        library: a :class:`BrickLibrary` or a bundled library name.
        ground: hide what lies below the ground plane z = 0.
        cache_size: layers kept (least recently used dropped first).
        shade: keep the layers' face shade; False: their depth only (about a third less work a layer; what
            :mod:`.labels` needs), and :meth:`render` refuses.
    """

    def __init__(self, library: BrickLibrary | str, *, ground: bool = True, cache_size: int = 4096,
                 shade: bool = True):
        self.library = load_library(library) if isinstance(library, str) else library
        self.ground = ground
        self.shade = shade
        self.cache_size = cache_size
        self._parts: dict[str, list[_Part]] = {}
        self._kins: dict | None = None  # :meth:`_kin`: shape -> (family, piece index)
        self._families: dict[tuple, _Part] = {}  # family -> the part of its pieces
        self._cache: OrderedDict[tuple[bytes, str, bytes], Layer] = OrderedDict()
        self._colours = {name: np.asarray(t.color, dtype=np.float32) * 255.0
                         for name, t in self.library.textures.items()}
        self.layers_rendered = 0
        """How many layers were rendered (not found in the cache) since construction."""

    def parts(self, shape: str) -> list[_Part]:
        if shape not in self._parts:
            self._parts[shape] = shape_parts(self.library.shapes[shape])
        return self._parts[shape]

    def prepare(self) -> None:
        """Every shape's parts and the families now (the first layers of each would otherwise)."""
        for name in self.library.shapes:
            self._kin(name)

    def _kin(self, shape: str) -> tuple[str, int] | None:
        """(family, piece index) of a shape whose mesh is one convex piece, its family the shapes whose pieces
        have as many vertices and planes, paired alike (:func:`.cast.slab_pairs`), and so are rendered in one
        batch (:meth:`layers`, the family's part of their pieces); None for the others."""
        if self._kins is None:
            groups: dict[tuple, list[str]] = {}
            for name in self.library.shapes:
                parts = self.parts(name)
                if len(parts) == 1 and parts[0].triangles is None and len(parts[0].vertices) == 1:
                    p = parts[0]
                    pairs = None if p.pairs is None else p.pairs.tobytes()
                    groups.setdefault((p.vertices.shape[1], p.offsets.shape[1], pairs), []).append(name)
            self._kins, self._families = {}, {}
            for key, names in groups.items():
                parts = [self.parts(n)[0] for n in names]
                self._families[key] = _Part(np.concatenate([p.vertices for p in parts]),
                                            np.concatenate([p.normals for p in parts]),
                                            np.concatenate([p.offsets for p in parts]), None, parts[0].pairs)
                self._kins.update({n: (key, i) for i, n in enumerate(names)})
        return self._kins.get(shape)

    def layers(self, views: Sequence[View], bricks: Sequence) -> list[list[Layer]]:
        """``[k][i]``: the layer of ``bricks[i]`` (.shape, .position, .quaternion) in ``views[k]``; those not
        in the cache are rendered together, one batch per shape, or per family of one-piece shapes
        (:meth:`_kin`: a LEGO box proxy's, CLEVR's boxes)."""
        poses = [(np.asarray(b.position, dtype=np.float64), np.asarray(b.quaternion, dtype=np.float64)) for b in bricks]
        pose_keys = [p.tobytes() + q.tobytes() for p, q in poses]
        keys = [[(v.key, b.shape, pk) for b, pk in zip(bricks, pose_keys)] for v in views]
        found: dict[tuple, Layer] = {}
        missing: dict[str, dict[tuple, tuple]] = {}
        for view, row in zip(views, keys):
            for key, b, (p, q) in zip(row, bricks, poses):
                hit = self._cache.get(key)
                if hit is not None:
                    self._cache.move_to_end(key)
                    found[key] = hit
                elif key not in found:
                    missing.setdefault(b.shape, {})[key] = (p, q, view)
        batches: dict = {}  # family or shape -> (keys, poses, piece indices)
        for shape, todo in missing.items():
            kin = self._kin(shape)
            keys_, poses_, pieces = batches.setdefault(shape if kin is None else kin[0], ([], [], []))
            keys_ += todo
            poses_ += todo.values()
            pieces += [0 if kin is None else kin[1]] * len(todo)
        for group, (keys_, poses_, pieces) in batches.items():
            if isinstance(group, str):
                out = render_layers(self.parts(group), poses_, self.ground, self.shade)
            else:
                out = render_layers([self._families[group]], poses_, self.ground, self.shade, np.array(pieces))
            for key, lay in zip(keys_, out):
                found[key] = self._cache[key] = lay
                self.layers_rendered += 1
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return [[found[key] for key in row] for row in keys]

    def layer(self, view: View, brick) -> Layer:
        """The layer of ``brick`` in ``view`` (:meth:`layers` of one)."""
        return self.layers([view], [brick])[0][0]

    def render(self, views: Sequence[View], bricks: Sequence, *, colour: bool = True) -> RasterResult:
        """Labels, depth, shade (and colour) of ``bricks`` in every view; label i + 1 = ``bricks[i]``."""
        if not self.shade:
            raise ValueError("render: this Rasterizer keeps depth only (shade=False); use layers()")
        masks, depths, rgbs, shades = [], [], [], []
        for view, row in zip(views, self.layers(views, bricks)):
            depth = np.full((view.height, view.width), np.inf, np.float32)
            owner = np.full((view.height, view.width), -1, np.int32)
            shade = np.zeros((view.height, view.width), np.float32)
            for i, lay in enumerate(row):
                paint(depth, owner, lay, 0, 0, i, shade)
            mask = owner + 1
            masks.append(mask)
            depths.append(depth)
            shades.append(shade)
            if colour:
                lut = np.zeros((len(bricks) + 1, 3), np.float32)
                for i, brick in enumerate(bricks):
                    lut[i + 1] = self._colours[brick.texture]
                rgbs.append(np.clip(lut[mask] * shade[..., None] + 0.5, 0, 255).astype(np.uint8))
            else:
                rgbs.append(None)
        return RasterResult(masks, depths, rgbs, shades)


class RasterRenderer:
    """The ``render(cameras, bricks)`` interface of :mod:`core_model.sim.render` on a :class:`Rasterizer`,
    at ``scale`` times each camera's resolution."""

    def __init__(self, library: BrickLibrary | str, *, scale: float = 1.0, ground: bool = True):
        self.rasterizer = Rasterizer(library, ground=ground)
        self.library = self.rasterizer.library
        self.scale = scale

    def render(self, cameras: Sequence[Camera], bricks: Sequence) -> RasterResult:
        return self.rasterizer.render([View.of(c, self.scale) for c in cameras], bricks)

    def close(self) -> None:
        """Nothing to release (the interface of the PyBullet renderers)."""
