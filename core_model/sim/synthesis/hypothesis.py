"""A hypothesis of the search: a list of placed bricks, and the geometric rule that stacks them.

A :class:`HypBrick` is a library brick standing upright at a yaw (radians about z); its centre is
``position`` (3,), world units. It satisfies :class:`core_model.sim.render.PlacedBrick`, so any renderer
of the package draws it. ``source`` says where it came from: ``i >= 0`` the network's brick i of the
prediction, ``-1 - c`` the c-th extra candidate (a query the network did not keep, or unexplained
foreground).

:func:`restack` puts every brick's bottom on what lies under it (the top of the highest brick whose
footprint overlaps its own, by :func:`core_model.graph.overlap_depth`, else the ground): hypotheses are
generated resting, and whether they *stand* is decided later by the step player (:mod:`.physics`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np

from core_model.geometry import quat_from_yaw, wrap_angle
from core_model.graph import MIN_OVERLAP, edge_normals, footprint, overlap_depth
from core_model.library import BrickLibrary


@dataclass(frozen=True)
class HypBrick:
    """One brick of a hypothesis (immutable: a move makes a new one)."""

    shape: str
    texture: str
    position: np.ndarray  # (3,) world units, body centre
    yaw: float  # radians about z
    source: int  # >= 0: prediction brick index; < 0: extra candidate -1 - c

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) w, x, y, z of the upright brick turned by ``yaw``."""
        return quat_from_yaw(self.yaw)

    @functools.cached_property
    def footprint_key(self) -> tuple[str, float, float, float]:
        """(shape, x, y, yaw): what the brick's footprint depends on (a key of the overlap caches)."""
        return self.shape, float(self.position[0]), float(self.position[1]), self.yaw

    @property
    def value_key(self) -> tuple:
        """(shape, texture, source, yaw, position bytes): the brick by value, for the search's caches that
        meet the same brick again as a new object (its trials, its shape candidates)."""
        return self.shape, self.texture, self.source, self.yaw, self.position.tobytes()

    def moved(self, **kw) -> "HypBrick":
        """A copy with some fields replaced (``position`` copied to a float64 array, ``yaw`` wrapped). Built
        without the dataclass' ``__init__`` (the search makes hundreds of thousands): the fields copied, and
        the cached :attr:`footprint_key` too where the shape, position and yaw stay."""
        if not kw.keys() <= _FIELDS:
            raise TypeError(f"HypBrick has no field {sorted(kw.keys() - _FIELDS)[0]!r}")
        if "position" in kw:
            kw["position"] = np.array(kw["position"], dtype=np.float64).reshape(3)
        if "yaw" in kw:
            kw["yaw"] = float(wrap_angle(kw["yaw"]))
        state = dict(self.__dict__)
        if "shape" in kw or "position" in kw or "yaw" in kw:
            state.pop("footprint_key", None)
        state.update(kw)
        out = object.__new__(HypBrick)
        out.__dict__.update(state)
        return out


_FIELDS = frozenset(f.name for f in fields(HypBrick))


#: Footprints (with their edge normals) and pairwise overlaps, keyed by value: (id of the library,
#: :attr:`HypBrick.footprint_key`); a search asks for the same pairs thousands of times (a move changes one
#: brick; restacking changes only heights). The libraries are kept alongside so that an id is never reused.
_POLYGONS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_OVERLAPS: dict[tuple, float] = {}
_RADII: dict[tuple[int, str], float] = {}
_LIBRARIES: dict[int, BrickLibrary] = {}
_NEAR: list = [None, None]  # the last (key, answer) of _near_pairs
_NEAR_WHOLE: list = [None, None]  # the last one it computed in whole
_CACHE_LIMIT = 200_000


def _known(library: BrickLibrary) -> None:
    """Keep ``library`` while the caches hold entries keyed by its id."""
    if _LIBRARIES.get(id(library)) is not library:
        if len(_LIBRARIES) >= 16:  # libraries come and go (tests): forget them all, and what came of them
            for cache in (_LIBRARIES, _POLYGONS, _OVERLAPS, _RADII):
                cache.clear()
            _NEAR[:] = None, None
            _NEAR_WHOLE[:] = None, None
        _LIBRARIES[id(library)] = library


def _radius(shape: str, library: BrickLibrary) -> float:
    """Radius (world units) of the circle circumscribing the shape's footprint."""
    key = (id(library), shape)
    r = _RADII.get(key)
    if r is None:
        _known(library)
        r = _RADII[key] = 0.5 * math.hypot(*library.shapes[shape].size[:2])
    return r


def _polygon(b: HypBrick, library: BrickLibrary) -> tuple[np.ndarray, np.ndarray]:
    """(footprint polygon (M, 2), its :func:`core_model.graph.edge_normals`) of ``b``."""
    key = (id(library), b.footprint_key)
    hit = _POLYGONS.get(key)
    if hit is not None:
        return hit
    _known(library)
    s = library.shapes[b.shape]
    poly = footprint(b.position[:2], s.size[:2], b.yaw, round_=s.kind == "cylinder")
    if len(_POLYGONS) > _CACHE_LIMIT:
        _POLYGONS.clear()
    hit = _POLYGONS[key] = (poly, edge_normals(poly))
    return hit


def _overlap(a: HypBrick, b: HypBrick, library: BrickLibrary) -> float:
    """:func:`core_model.graph.overlap_depth` of the two bricks' footprints (cached per pair of footprints)."""
    key = (id(library), a.footprint_key, b.footprint_key)
    d = _OVERLAPS.get(key)
    if d is not None:
        return d
    (pa, na), (pb, nb) = _polygon(a, library), _polygon(b, library)
    d = overlap_depth(pa, pb, np.concatenate([na, nb]))
    if len(_OVERLAPS) > _CACHE_LIMIT:
        _OVERLAPS.clear()
    _OVERLAPS[key] = d
    return d


def supports(a: HypBrick, b: HypBrick, library: BrickLibrary) -> bool:
    """Whether the footprints of ``a`` and ``b`` overlap enough for one to rest on the other
    (:data:`core_model.graph.MIN_OVERLAP`, the rule :func:`restack` applies)."""
    return _overlap(a, b, library) >= MIN_OVERLAP


def _near_pairs(bricks: list[HypBrick], library: BrickLibrary) -> list[list[int]]:
    """Per brick the indices (ascending) of the others near it: their footprints' circumscribed circles overlap
    (a cheap test before overlap_depth). The last answer is kept: a trial, restacked (the same footprints),
    asks again; and the last one computed in whole, from which a list of bricks that differs in one
    footprint (a move's trial) is answered by that brick's row alone."""
    keys = tuple(b.footprint_key for b in bricks)
    if _NEAR[0] == (id(library), keys):
        return _NEAR[1]
    _known(library)
    r = [_radius(b.shape, library) for b in bricks]
    whole = _NEAR_WHOLE
    if whole[0] is not None and whole[0][0] == id(library) and len(whole[0][1]) == len(keys):
        diff = [i for i, (a, b) in enumerate(zip(whole[0][1], keys)) if a != b]
        if len(diff) == 1:
            _NEAR[:] = (id(library), keys), _near_patched(whole[1], keys, r, diff[0])
            return _NEAR[1]
    x, y = np.array([k[1] for k in keys]), np.array([k[2] for k in keys])
    rr = np.array(r)
    dx, dy = x[:, None] - x[None], y[:, None] - y[None]
    near = np.sqrt(dx * dx + dy * dy) < rr[:, None] + rr[None]
    _NEAR[:] = (id(library), keys), [[j for j, x in enumerate(row) if x and j != i] for i, row in enumerate(near.tolist())]
    _NEAR_WHOLE[:] = _NEAR
    return _NEAR[1]


def _near_patched(rows: list[list[int]], keys: tuple, r: list[float], i: int) -> list[list[int]]:
    """:func:`_near_pairs`' answer ``rows`` with brick i's footprint now ``keys[i]`` (the same test)."""
    xi, yi = keys[i][1], keys[i][2]
    mine = [j for j, k in enumerate(keys) if j != i
            and math.sqrt((xi - k[1]) * (xi - k[1]) + (yi - k[2]) * (yi - k[2])) < r[i] + r[j]]
    near = set(mine)
    out = []
    for j, row in enumerate(rows):
        if j == i:
            out.append(mine)
        elif (i in row) != (j in near):
            out.append(sorted([*row, i]) if j in near else [q for q in row if q != i])
        else:
            out.append(row)
    return out


def restack(bricks: list[HypBrick], library: BrickLibrary, snap: float | None = None,
            min_overlap: float = MIN_OVERLAP) -> list[HypBrick]:
    """The same bricks with their centre z set by what lies under them.

    Bricks are placed bottom-up by their current bottom height (ties: list order). With ``snap=None``
    (gravity) each one's bottom goes onto the highest top among the already placed bricks whose footprint
    overlaps its own by at least ``min_overlap`` (world units), else onto the ground (z = 0). With a
    ``snap`` distance (world units) a brick only moves onto such a top, or the ground, within ``snap`` of its
    bottom (the nearest one) and otherwise stays where it is (it floats: see :func:`floating`). x, y and yaw
    are kept. Returns a new list in the input order (unmoved bricks are the same objects).
    """
    n = len(bricks)
    if n == 0:
        return []
    shapes = library.shapes
    heights = [shapes[b.shape].height for b in bricks]  # plain floats: the same values as numpy's, sooner
    bottoms = [float(b.position[2]) - h / 2 for b, h in zip(bricks, heights)]
    nbrs = _near_pairs(bricks, library)
    order = sorted(range(n), key=lambda i: (round(bottoms[i], 6), i))
    rank = {i: r for r, i in enumerate(order)}
    tops: dict[int, float] = {}
    out = list(bricks)
    for i in order:
        placed = [j for j in nbrs[i] if j in tops]
        if len(placed) > 1:
            placed.sort(key=rank.__getitem__)  # as placed: the nearest of two tops equally close is the first
        under = [0.0] + [tops[j] for j in placed if _overlap(bricks[i], bricks[j], library) >= min_overlap]
        if snap is None:
            z0 = max(under)
        else:
            close = [t for t in under if abs(t - bottoms[i]) <= snap]
            z0 = min(close, key=lambda t: abs(t - bottoms[i])) if close else float(max(bottoms[i], 0.0))
        tops[i] = z0 + heights[i]
        if not math.isclose(bricks[i].position[2], z0 + heights[i] / 2, abs_tol=1e-9):
            out[i] = lifted(bricks[i], z0 + heights[i] / 2)
    return out


def lifted(b: HypBrick, z: float) -> HypBrick:
    """``b`` with its centre at height ``z``: the same footprint (its key carried over, not computed again)."""
    out = b.moved(position=[*b.position[:2], z])
    out.__dict__["footprint_key"] = b.footprint_key
    return out


def support_levels(bricks: list[HypBrick], library: BrickLibrary, i: int, candidate: HypBrick,
                   exclude=()) -> list[float]:
    """Centre heights at which ``candidate`` (a new pose of brick i) can rest: on the ground, or on the top
    of each other brick (not i, not in ``exclude``) whose footprint overlaps the candidate's; ascending."""
    h = library.shapes[candidate.shape].height
    r = 0.5 * math.hypot(*library.shapes[candidate.shape].size[:2])
    tops = {0.0}
    for j, b in enumerate(bricks):
        if j == i or j in exclude:
            continue
        s = library.shapes[b.shape]
        if np.linalg.norm(b.position[:2] - candidate.position[:2]) < r + 0.5 * math.hypot(*s.size[:2]) \
                and _overlap(candidate, b, library) >= MIN_OVERLAP:
            tops.add(round(float(b.position[2] + s.height / 2), 9))
    return sorted(t + h / 2 for t in tops)


def gaps(bricks: list[HypBrick], library: BrickLibrary, tol: float = 0.02) -> np.ndarray:
    """(N,) per brick the gap (world units) between its bottom and the highest top (or the ground) under it,
    0 where the gap is at most ``tol``: all zeros for a hypothesis in which every brick rests."""
    out = np.zeros(len(bricks))
    if not bricks:
        return out
    heights = np.array([library.shapes[b.shape].height for b in bricks])
    bottoms = np.array([b.position[2] for b in bricks]) - heights / 2
    tops = bottoms + heights
    nbrs = _near_pairs(bricks, library)
    tops, bottoms = tops.tolist(), bottoms.tolist()
    for i in range(len(bricks)):
        under = [0.0] + [tops[j] for j in nbrs[i] if tops[j] <= bottoms[i] + tol
                         and _overlap(bricks[i], bricks[j], library) >= MIN_OVERLAP]
        gap = bottoms[i] - max(under)
        out[i] = gap if gap > tol else 0.0
    return out


def floating(bricks: list[HypBrick], library: BrickLibrary, tol: float = 0.02) -> float:
    """Sum of :func:`gaps`: 0 for a hypothesis in which every brick rests."""
    return float(gaps(bricks, library, tol).sum())


def on_top(bricks: list[HypBrick], library: BrickLibrary, i: int) -> list[int]:
    """Indices (ascending) of the bricks resting straight on brick ``i``: their bottom within 0.05 of its top,
    their footprints overlapping it by at least :data:`core_model.graph.MIN_OVERLAP`."""
    h = [library.shapes[b.shape].height for b in bricks]
    top = bricks[i].position[2] + h[i] / 2
    return [k for k in _near_pairs(bricks, library)[i] if abs(bricks[k].position[2] - h[k] / 2 - top) < 0.05
            and _overlap(bricks[i], bricks[k], library) >= MIN_OVERLAP]


def resting_on(bricks: list[HypBrick], library: BrickLibrary, i: int) -> list[int]:
    """Indices of the bricks that rest, directly or through others, on brick ``i`` (its tower above it):
    :func:`on_top` of it, of those, and so on."""
    above, todo = set(), [i]
    while todo:
        for k in on_top(bricks, library, todo.pop()):
            if k != i and k not in above:
                above.add(k)
                todo.append(k)
    return sorted(above)


def interpenetration(bricks: list[HypBrick], library: BrickLibrary) -> float:
    """Sum over pairs of bricks that share a height range of their footprints' overlap depth (world units):
    0 for a hypothesis whose bricks only touch. The search adds it as a penalty."""
    n = len(bricks)
    if n < 2:
        return 0.0
    half = [library.shapes[b.shape].height / 2 for b in bricks]
    z = [float(b.position[2]) for b in bricks]
    top, bottom = [a + h for a, h in zip(z, half)], [a - h for a, h in zip(z, half)]
    nbrs = _near_pairs(bricks, library)
    total = 0.0
    for i in range(n):  # pairs i < j, row by row, whose footprints may meet and that share a height range
        ti, bi = top[i], bottom[i]
        for j in nbrs[i]:
            if j > i and min(ti, top[j]) - max(bi, bottom[j]) > 1e-3:
                total += max(0.0, _overlap(bricks[i], bricks[j], library))
    return total
