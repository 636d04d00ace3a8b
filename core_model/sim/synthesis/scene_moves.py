"""Scene moves of the search: remove the bricks no view supports, add the network's next queries, merge two
LEGO bricks that together are one library brick.

Each move is judged by the search's cost of the whole hypothesis (:class:`.search._Search`), like every
other move; :mod:`.fill` and :mod:`.unexplained` add the bricks the network never proposed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from core_model import studs

from . import moves
from .fill import GAP_TOL
from .hypothesis import HypBrick, floating

if TYPE_CHECKING:
    from .search import _Search


def scene_moves(s: "_Search") -> list[HypBrick]:
    """Removals while one lowers the cost, then additions of candidates (the network's next queries, each then
    refined); commits each; returns the removed bricks (:func:`remove_bricks`)."""
    removed = remove_bricks(s)
    merge_bricks(s)
    used = {b.source for b in s.cur}
    for _ in range(s.p.max_added):
        best = (s.cur_cost, None)
        base = s.cur
        for c, cand in enumerate(s.cands):
            if -1 - c in used:
                continue
            trial = s.restack(base + [moves.start_brick(cand, -1 - c, s.library)])
            s.cur = base  # the current hypothesis is the one without a candidate
            cost = s.trial_cost(trial, list(range(len(base))) + [-1])
            if cost < best[0] - 1e-6:
                best = (cost, trial)
        if best[1] is None:
            break
        s.commit(best[1])
        s.refine_brick(len(s.cur) - 1, {})
        used.add(s.cur[-1].source)
    return removed


def remove_bricks(s: "_Search") -> list[HypBrick]:
    """Remove, one at a time, the brick whose removal lowers the cost most, while one does; returns them. In the
    first phase a brick that alone holds others up stays (their fall is seen only under gravity)."""
    removed = []
    while s.cur:
        best = (s.cur_cost, None)
        n = len(s.cur)
        afloat = floating(s.cur, s.library) if s.snap is not None else 0.0
        for i in range(n):
            trial = s.restack(s.cur[:i] + s.cur[i + 1:])
            if s.snap is not None and floating(trial, s.library) > afloat + GAP_TOL:
                continue  # the only support of others goes only under gravity, where the cost sees them fall
            c = s.trial_cost(trial, [j if j < i else j + 1 for j in range(n - 1)])
            if c < best[0] - 1e-6:
                best = (c, i)
        if best[1] is None:
            break
        i = best[1]
        removed.append(s.cur[i])
        s.commit(s.restack(s.cur[:i] + s.cur[i + 1:]))
    return removed


def _cells(b: HypBrick, s: "_Search") -> tuple[int, int, int, int]:
    """(i0, j0, nx, ny): the stud cells [i0, i0 + nx) x [j0, j0 + ny) a LEGO brick covers."""
    nx, ny = studs.turned_footprint(s.library.shapes[b.shape], b.yaw)
    return round(b.position[0] - nx / 2), round(b.position[1] - ny / 2), nx, ny


def _merged(a: HypBrick, b: HypBrick, s: "_Search") -> list[HypBrick]:
    """The library bricks that cover exactly the cells of ``a`` and ``b`` (side by side, same bottom, same
    height), in either brick's texture and source; [] when there is none."""
    lib = s.library
    ha, hb = lib.shapes[a.shape].height, lib.shapes[b.shape].height
    if abs(ha - hb) > 1e-6 or abs(a.position[2] - b.position[2]) > 1e-3:
        return []
    (i0, j0, na, ma), (i1, j1, nb, mb) = _cells(a, s), _cells(b, s)
    lo_i, lo_j = min(i0, i1), min(j0, j1)
    nx, ny = max(i0 + na, i1 + nb) - lo_i, max(j0 + ma, j1 + mb) - lo_j
    if nx * ny != na * ma + nb * mb or max(i0, i1) < min(i0 + na, i1 + nb) and max(j0, j1) < min(j0 + ma, j1 + mb):
        return []  # not a rectangle, or the two overlap
    centre = np.array([lo_i + nx / 2, lo_j + ny / 2, a.position[2]])
    out = []
    for name, shape in lib.shapes.items():
        if abs(shape.height - ha) > 1e-6:
            continue
        for turn in (0.0, studs.QUARTER_TURN):
            if studs.turned_footprint(shape, turn) == (nx, ny):
                out += [x.moved(shape=name, yaw=turn, position=centre) for x in (a, b)]
                break
    return out


def merge_bricks(s: "_Search") -> int:
    """LEGO: replace two bricks side by side by the one library brick that covers both (two 1x1 plates read
    where a 1x2 lies) while that lowers the cost; commits each; returns how many merges were made."""
    if not s.lego:
        return 0
    done = 0
    while True:
        best, n = (s.cur_cost, None), len(s.cur)
        for i in range(n):
            for j in range(i + 1, n):
                rest = [k for k in range(n) if k not in (i, j)]
                for m in _merged(s.cur[i], s.cur[j], s):
                    trial = s.restack([s.cur[k] for k in rest] + [m])
                    c = s.trial_cost(trial, rest + [-1])
                    if c < best[0] - 1e-6:
                        best = (c, trial)
        if best[1] is None:
            return done
        s.commit(best[1])
        done += 1
