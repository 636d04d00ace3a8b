"""CLEVR moves that change two bricks at once: a tall brick read as two stacked ones (a cube as two slabs,
a pillar as a slab and a cube) is one brick again.

:func:`fuse_stacks` replaces a brick and the brick resting on it by one library brick about as tall as both
together, at either brick's centre or between them, at their yaws and a sweep of the new shape's symmetry
period, in either brick's texture, and keeps the cheapest if it lowers the search's one cost; the new brick
is then refined by the per-brick moves and removals run again (:func:`.scene_moves.remove_bricks`). The new
brick keeps the network's brick (of the two) whose shape probability favours it, so its priors are that
brick's. LEGO has its own (:func:`.lego.absorb_bricks`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from . import moves
from .hypothesis import HypBrick, supports

if TYPE_CHECKING:
    from .search import _Search


def _on(s: "_Search", i: int, j: int) -> bool:
    """Brick j rests directly on brick i (j's bottom at i's top, footprints overlapping)."""
    a, b, lib = s.cur[i], s.cur[j], s.library
    top = a.position[2] + lib.shapes[a.shape].height / 2
    return abs(b.position[2] - lib.shapes[b.shape].height / 2 - top) < 0.05 and supports(a, b, lib)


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
    removed: list[HypBrick] = []
    if s.lego or s.p.fuse_tol <= 0:
        return removed
    while True:
        n, best = len(s.cur), (s.cur_cost, None)
        for i in range(n):
            for j in range(n):
                if i == j or not _on(s, i, j):
                    continue
                keep = [k for k in range(n) if k not in (i, j)]
                for c in fused(s, i, j):
                    trial = s.restack([s.cur[k] for k in keep] + [c])
                    cost = s.trial_cost(trial, keep + [-1])
                    if cost < best[0] - 1e-6:
                        best = (cost, trial)
        if best[1] is None:
            return removed
        s.commit(best[1])
        s.refine_brick(len(s.cur) - 1, {})
        removed += remove(s)
