"""The order the robot cell builds in: a linear extension of the instructions' precedence DAG that the hand
can execute (``CellParams.order = "planned"``, docs/robot.md "Build order").

The instructions are a set of brick poses and a support DAG; any order that places every brick after the
bricks under it builds the same model. A real cell chooses among those orders the one its hand can carry
out. Here, for instruction items (their poses in scene coordinates, units):

* :func:`precedence_edges`: brick b must come after brick a when b lies above a and their footprints overlap
  (``core_model.graph`` footprints, :data:`~core_model.graph.MIN_OVERLAP`): the support edges, and also
  a brick under an overhang before the overhang (it is lowered from above, through the space the overhang
  would take). Given edges (the scene's support graph) are added; the relation follows the bricks' heights,
  so it is acyclic.
* :func:`grasp_blockers`: for every top grasp the cell may use on a brick at its pose (every axis, offset,
  height and yaw equivalent under the shape's symmetry, as :meth:`~.execute.StepRunner._choices` ranks
  them), which other bricks the open hand's boxes at the place pose (:func:`~.motion.placed_hand_boxes`)
  would overlap, once plainly and once with the boxes grown by ``clearance`` sideways.
* :func:`planned_order`: a beam search over the down-sets of the DAG for the order with, lexicographically,
  the fewest steps whose every grasp is blocked by bricks already built, then the fewest steps that only
  have grasps within ``clearance`` of the structure, then the lowest bricks first (the structure rises
  layer by layer, so the arm reaches down past short neighbours), then the fewest inversions against the
  given order (Kendall distance). So a brick goes before its flush or taller neighbours on both finger
  axes, and an under-overhang brick before its overhang.

Items whose shape is unknown or whose pose is not finite constrain nothing and block nothing: the cell
reports them when their turn comes.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from core_model.geometry import quat_to_matrix, yaw_from_quat
from core_model.graph import MIN_OVERLAP, footprints, overlap_depth
from core_model.library import BrickLibrary

from ..player import Item, invalid_pose
from .motion import grasp_heights, grasp_options, placed_hand_boxes

OVERLAP_EPS = 1e-3
"""Units of interpenetration below which a hand box and a brick count as apart (touching, rounding)."""


def _valid(item: Item, library: BrickLibrary) -> bool:
    return item.shape in library.shapes and not invalid_pose(item)


class Solid:
    """An item's collision body at its pose (a box of ``Shape.size`` for boxes and LEGO bricks, whose studs
    are visual only in the brick world; the mesh's convex hull otherwise), for exact tests against boxes by
    separating axes: ``vertices`` (V, 3), the candidate ``axes`` (A, 3) unit vectors (the world axes, the
    hull's face normals, the cross products of the world axes with its edge directions), and its
    axis-aligned ``box`` (lower (3,), upper (3,))."""

    def __init__(self, item: Item, library: BrickLibrary):
        shape = library.shapes[item.shape]
        hull = trimesh.creation.box(extents=shape.size) if shape.kind in ("box", "lego") else shape.mesh.convex_hull
        q = np.asarray(item.quaternion, float) / np.linalg.norm(item.quaternion)
        R = quat_to_matrix(q)
        self.vertices = np.asarray(hull.vertices, float) @ R.T + np.asarray(item.position, float)
        self.box = (self.vertices.min(axis=0), self.vertices.max(axis=0))
        normals = np.asarray(hull.face_normals, float) @ R.T
        edges = self.vertices[hull.edges_unique[:, 1]] - self.vertices[hull.edges_unique[:, 0]]
        edges /= np.linalg.norm(edges, axis=1, keepdims=True)
        crosses = np.cross(np.eye(3)[:, None, :], edges[None, :, :]).reshape(-1, 3)
        axes = np.concatenate([np.eye(3), normals, crosses])
        axes = axes[np.linalg.norm(axes, axis=1) > 1e-6]
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        axes *= np.sign(axes[np.arange(len(axes)), np.abs(axes).argmax(axis=1)])[:, None]  # a and -a: one axis
        _, keep = np.unique(np.round(axes, 6), axis=0, return_index=True)
        self.axes = axes[np.sort(keep)]
        self.proj = self.vertices @ self.axes.T  # (V, A)

    def hits(self, lo: np.ndarray, hi: np.ndarray, eps: float = OVERLAP_EPS) -> bool:
        """Whether the box [lo, hi] and the hull interpenetrate by more than ``eps`` units on every axis."""
        if ((np.minimum(hi, self.box[1]) - np.maximum(lo, self.box[0])) <= eps).any():
            return False
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cp = corners @ self.axes.T  # (8, A)
        overlap = np.minimum(cp.max(0), self.proj.max(0)) - np.maximum(cp.min(0), self.proj.min(0))
        return bool((overlap > eps).all())


def precedence_edges(items: list[Item], library: BrickLibrary, given=()) -> list[tuple[int, int]]:
    """(a, b) item-index pairs, a to be built before b (see the module docstring); ``given`` pairs are added."""
    ok = [k for k, it in enumerate(items) if _valid(it, library)]
    edges = {(int(a), int(b)) for a, b in given if a in ok and b in ok and a != b}
    if ok:
        shapes = [library.shapes[items[k].shape] for k in ok]
        pos = np.array([np.asarray(items[k].position, float) for k in ok])
        polys = footprints(pos, np.array([s.size for s in shapes], float),
                           np.array([yaw_from_quat(np.asarray(items[k].quaternion, float)) for k in ok]),
                           [s.kind == "cylinder" for s in shapes])
        for x, a in enumerate(ok):
            for y, b in enumerate(ok):
                if pos[y, 2] > pos[x, 2] and overlap_depth(polys[x], polys[y]) >= MIN_OVERLAP:
                    edges.add((a, b))
    return sorted(edges)


def grasp_blockers(items: list[Item], library: BrickLibrary, max_opening: float, margin: float, tip_below: float,
                   clearance: float) -> list[tuple[list[int], list[int]]]:
    """Per item, (plain, near) lists of bitmasks over the items, one per grasp candidate: bit j set when the
    open hand's boxes of that grasp at the item's pose (:func:`~.motion.placed_hand_boxes`) overlap item
    j's body (:class:`Solid`; ``near``: the boxes grown by ``clearance`` units sideways: the fingertips
    may pass just above the brick a new one sits on). Only the minimal masks are kept (a candidate blocked
    by a superset of another's bricks adds nothing). An item without a grasp gets one mask with every other
    item set."""
    n = len(items)
    solids = [Solid(it, library) if _valid(it, library) else None for it in items]
    out = []
    for k, it in enumerate(items):
        if solids[k] is None:
            out.append(([0], [0]))
            continue
        shape = library.shapes[it.shape]
        options = grasp_options(shape, max_opening, margin)
        yaw = yaw_from_quat(np.asarray(it.quaternion, float) / np.linalg.norm(it.quaternion))
        sym = shape.symmetry
        # the brick's yaws at the place (a cylinder keeps its tray yaw, 0, turned by quarter turns)
        yaws = [k_ * math.pi / 2 for k_ in range(2)] if sym == 0 else [yaw + 2 * math.pi * k_ / sym for k_ in range(sym)]
        plain, near = set(), set()
        pos = np.asarray(it.position, float)
        grow = np.array([clearance, clearance, 0.0])
        for y in yaws:
            for opt in options:
                for gz in grasp_heights(shape):
                    hand = placed_hand_boxes(pos, y, opt, gz, margin, tip_below)
                    m0 = m1 = 0
                    for j, b in enumerate(solids):
                        if j == k or b is None:
                            continue
                        if any(b.hits(lo - grow, hi + grow) for lo, hi in hand):
                            m1 |= 1 << j
                            if any(b.hits(lo, hi) for lo, hi in hand):
                                m0 |= 1 << j
                    plain.add(m0)
                    near.add(m1)
        if not plain:
            everyone = ((1 << n) - 1) & ~(1 << k)
            plain, near = {everyone}, {everyone}
        out.append((_minimal(plain), _minimal(near)))
    return out


def _minimal(masks: set[int]) -> list[int]:
    return sorted(m for m in masks if not any(o != m and o & m == o for o in masks))


def grasp_level(i: int, built: int, blockers: list[tuple[list[int], list[int]]]) -> int:
    """How blocked item i's grasps are once the items of bitmask ``built`` stand (``blockers``:
    :func:`grasp_blockers`): 0: a grasp keeps ``clearance`` from every built brick; 1: a grasp touches
    none; 2: none does."""
    plain, near = blockers[i]
    if any(m & built == 0 for m in near):
        return 0
    return 1 if any(m & built == 0 for m in plain) else 2


def planned_order(items: list[Item], library: BrickLibrary, *, max_opening: float, margin: float, tip_below: float,
                  clearance: float = 0.1, given_edges=(), beam: int = 256, low_first: bool = True,
                  blockers: list[tuple[list[int], list[int]]] | None = None) -> list[int]:
    """The build order of ``items`` (a permutation of their indices, see the module docstring): a linear
    extension of :func:`precedence_edges` that, lexicographically, minimises the steps with every grasp
    blocked, the steps with a grasp only within ``clearance`` of the structure, with ``low_first`` how
    high the bricks built early sit (the sum over steps of the bottom height, in 0.05 units, times the
    steps still to go: lower bricks first, so the structure rises layer by layer and the arm reaches down
    past short neighbours), and the inversions against the given order. Exact up to ``beam`` partial
    orders per length (a beam search beyond). ``blockers``: :func:`grasp_blockers` of these items with these
    hand settings, if already computed."""
    n = len(items)
    if n <= 1:
        return list(range(n))
    preds = [0] * n
    for a, b in precedence_edges(items, library, given_edges):
        preds[b] |= 1 << a
    if blockers is None:
        blockers = grasp_blockers(items, library, max_opening, margin, tip_below, clearance)
    bottom = [round((float(it.position[2]) - library.shapes[it.shape].height / 2) / 0.05) if low_first and
              _valid(it, library) else 0 for it in items]
    layer: dict[int, tuple[tuple[int, ...], list[int]]] = {0: ((0, 0, 0, 0), [])}
    for k in range(n):
        nxt: dict[int, tuple[tuple[int, ...], list[int]]] = {}
        for built, (cost, order) in layer.items():
            for i in range(n):
                if built >> i & 1 or preds[i] & ~built:
                    continue
                lv = grasp_level(i, built, blockers)
                skipped = sum(1 for j in range(i) if not built >> j & 1)
                c = (cost[0] + (lv == 2), cost[1] + (lv == 1), cost[2] + (n - k) * bottom[i], cost[3] + skipped)
                key = built | 1 << i
                if key not in nxt or c < nxt[key][0]:
                    nxt[key] = (c, order + [i])
        if not nxt:  # a cycle among given edges: the rest in the given order
            _, order = min(layer.values())
            return order + [i for i in range(n) if i not in order]
        layer = dict(sorted(nxt.items(), key=lambda kv: kv[1][0])[:beam])
    return min(layer.values())[1]
