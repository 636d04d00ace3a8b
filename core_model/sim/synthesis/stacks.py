"""CLEVR moves that change two bricks at once: a tall brick read as two stacked ones (a cube as two slabs,
a pillar as a slab and a cube) is one brick again, and so is a wide brick read as two side by side (a plate
as two slabs); two stacked bricks read with each other's shapes trade them (:func:`trade_shapes`).

:func:`fuse_stacks` replaces a brick and the brick resting on it by one library brick about as tall as both
together, at either brick's centre or between them, at their yaws and a sweep of the new shape's symmetry
period, in either brick's texture, and keeps the cheapest if it lowers the search's one cost; the new brick
is then refined by the per-brick moves and removals run again (:func:`.scene_moves.remove_bricks`). The new
brick keeps the network's brick (of the two) whose shape probability favours it, so its priors are that
brick's. :func:`join_sides` does the same for two bricks of one height side by side, with the library
bricks of that height whose footprint is as large as theirs together. LEGO has its own
(:func:`.lego.absorb_bricks`, :func:`.lego.merge_bricks`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from . import moves
from .fill import filler_prediction
from .hypothesis import HypBrick, interpenetration, on_top

if TYPE_CHECKING:
    from .search import _Search


def fused(s: "_Search", i: int, j: int) -> list[HypBrick]:
    """Single bricks that could be bricks i (below) and j (on it) read as two: every shape whose height is
    within ``fuse_tol`` of theirs together, standing at brick i's bottom."""
    a, b, lib = s.cur[i], s.cur[j], s.library
    height = lib.shapes[a.shape].height + lib.shapes[b.shape].height
    bottom = a.position[2] - lib.shapes[a.shape].height / 2
    out = []
    for name, shape in lib.shapes.items():
        if abs(shape.height - height) > s.p.fuse_tol:
            continue
        src = max((a, b), key=lambda x: float(np.asarray(s.net(x).shape_probs)[shape.index])).source
        base = [*((a.position[:2] + b.position[:2]) / 2), bottom + shape.height / 2]
        period = 360.0 / shape.symmetry if shape.symmetry else 360.0
        yaws = [a.yaw, b.yaw] + [a.yaw + math.radians(d) for d in np.arange(s.p.yaw_sweep, period - 1e-6, s.p.yaw_sweep)]
        yaws = moves.distinct_yaws(yaws, shape.symmetry) if shape.symmetry else [a.yaw]
        for xy in (a.position[:2], b.position[:2], np.asarray(base[:2])):
            for yaw in yaws:
                for tex in dict.fromkeys((a.texture, b.texture)):
                    out.append(HypBrick(name, tex, np.array([*xy, base[2]], float), float(yaw), src))
    return out


def fuse_stacks(s: "_Search", remove) -> list[HypBrick]:
    """CLEVR: while it lowers the cost, replace a brick and the one resting on it by one brick
    (:func:`fused`), refine it, then ``remove(s)``; returns the bricks removed."""
    if s.lego or s.p.fuse_tol <= 0:
        return []
    return _one_for_two(s, remove, lambda n: [(i, j) for i in range(n) for j in on_top(s.cur, s.library, i)], fused)


def _one_for_two(s: "_Search", remove, pairs, make) -> list[HypBrick]:
    """While it lowers the cost, replace the two bricks of a pair of ``pairs(n)`` ((i, j) indices of the
    current hypothesis of n bricks) by the cheapest of ``make(s, i, j)``, refine it, then ``remove(s)``;
    returns the bricks removed."""
    removed: list[HypBrick] = []
    while True:
        n, best = len(s.cur), (s.cur_cost, None)
        trials = []
        for i, j in pairs(n):
            keep = [k for k in range(n) if k not in (i, j)]
            trials += [(s.restack([s.cur[k] for k in keep] + [c]), keep + [-1]) for c in make(s, i, j)]
        for (trial, _), cost in zip(trials, s.mapped_costs(trials)):
            if cost < best[0] - 1e-6:
                best = (cost, trial)
        if best[1] is None:
            return removed
        s.commit(best[1])
        s.refine_brick(len(s.cur) - 1, {})
        removed += remove(s)


#: World units: two bricks side by side are joined only if their centres are at most this far apart.
JOIN_REACH = 1.6
#: The joined brick is tried at the midpoint and this many world units off it in x and y, ...
JOIN_STEP = 0.15
#: ... at either brick's yaw and this many degrees either side.
JOIN_TURN = 10.0


def joined(s: "_Search", i: int, j: int) -> list[HypBrick]:
    """Single bricks that could be bricks i and j, side by side at one height, read as two: every shape of
    their height whose footprint area is within a quarter of theirs together, at the midpoint and
    :data:`JOIN_STEP` off it, at either brick's yaw and :data:`JOIN_TURN` either side, in either brick's texture (none if the two stand apart, at other heights, or overlap)."""
    a, b, lib = s.cur[i], s.cur[j], s.library
    sa, sb = lib.shapes[a.shape], lib.shapes[b.shape]
    if abs(sa.height - sb.height) > 1e-6 or abs(a.position[2] - b.position[2]) > 0.05 \
            or np.linalg.norm(a.position[:2] - b.position[:2]) > JOIN_REACH or interpenetration([a, b], lib) > 0.1:
        return []
    area = sa.size[0] * sa.size[1] + sb.size[0] * sb.size[1]
    mid = (a.position + b.position) / 2
    out = []
    for name, shape in lib.shapes.items():
        if abs(shape.height - sa.height) > 1e-6 or abs(shape.size[0] * shape.size[1] - area) > 0.25 * area:
            continue
        src = max((a, b), key=lambda x: float(np.asarray(s.net(x).shape_probs)[shape.index])).source
        turn = math.radians(JOIN_TURN)
        yaws = [y + d for y in (a.yaw, b.yaw) for d in (-turn, 0.0, turn)]
        yaws = moves.distinct_yaws(yaws, shape.symmetry, 1.0) if shape.symmetry else [a.yaw]
        for dx in (-JOIN_STEP, 0.0, JOIN_STEP):  # two bricks read apart or askew: their midpoint is rough
            for dy in (-JOIN_STEP, 0.0, JOIN_STEP):
                for yaw in yaws:
                    for tex in dict.fromkeys((a.texture, b.texture)):
                        out.append(HypBrick(name, tex, mid + [dx, dy, 0.0], float(yaw), src))
    return out


def join_sides(s: "_Search", remove) -> list[HypBrick]:
    """CLEVR: while it lowers the cost, replace two bricks side by side by one brick (:func:`joined`), refine
    it, then ``remove(s)``; returns the bricks removed."""
    if s.lego or not s.p.join:
        return []
    return _one_for_two(s, remove, lambda n: [(i, j) for i in range(n) for j in range(i + 1, n)], joined)


def trade_shapes(s: "_Search") -> int:
    """CLEVR: a brick and the brick resting on it trade shapes, each keeping its x, y, yaw and texture (a slab
    under a cube read as a cube under a slab: the pair's height is right, and mending one brick alone first
    makes it wrong, which costs where others rest on the pair); the best while that lowers the cost; commits
    each; returns how many. The textures are fitted again after the scene moves."""
    if s.lego or not s.p.trade:
        return 0
    done, seen = 0, set()
    while True:
        n, trials = len(s.cur), []
        for i, a in enumerate(s.cur):
            for j in on_top(s.cur, s.library, i):
                b = s.cur[j]
                if a.shape == b.shape or (id(a), id(b)) in seen:
                    continue
                seen.add((id(a), id(b)))
                trials.append(([a.moved(shape=b.shape) if k == i else b.moved(shape=a.shape) if k == j else x
                                for k, x in enumerate(s.cur)], list(range(n))))
        if not s.commit_best(trials):
            return done
        done += 1


def split_trials(s: "_Search", seen: dict) -> list[tuple[list[HypBrick], list[int]]]:
    """CLEVR kicks (:mod:`.kicks`): each brick as two stacked ones whose heights together are within ``fuse_tol``
    of its own (a pillar where two cubes lie: the one brick is cheaper until each has its own yaw and colour),
    the lower one at its bottom keeping its network say, the upper one a brick the network never proposed,
    both at its x, y, yaw and texture; (bricks, mapping) pairs; ``seen`` records the bricks tried, by id."""
    lib, n, out = s.library, len(s.cur), []
    for i, b in enumerate(s.cur):
        if id(b) in seen:
            continue
        seen[id(b)] = b
        height = lib.shapes[b.shape].height
        bottom = b.position[2] - height / 2
        filler = None
        for lo, a in lib.shapes.items():
            for up, c in lib.shapes.items():
                if abs(a.height + c.height - height) > s.p.fuse_tol:
                    continue
                if filler is None:
                    filler = s.add_filler(filler_prediction(lib, len(s.scene.cameras), b.position, b.yaw, list(lib.shapes)))
                lower = b.moved(shape=lo, position=[*b.position[:2], bottom + a.height / 2])
                upper = b.moved(shape=up, position=[*b.position[:2], bottom + a.height + c.height / 2], source=filler)
                out.append(([lower if k == i else s.cur[k] for k in range(n)] + [upper], list(range(n)) + [-1]))
    return out
