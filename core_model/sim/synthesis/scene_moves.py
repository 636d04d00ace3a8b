"""Scene moves of the search: remove the bricks no view supports, then the moves of two bricks at once where
they lower the cost (:func:`pair_moves`: one brick of two, two stacked ones trading shapes), add the
network's next queries.

Each move is judged by the search's cost of the whole hypothesis (:class:`.search._Search`), like every
other move; :mod:`.fill` and :mod:`.unexplained` add the bricks the network never proposed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import moves
from .fill import GAP_TOL
from .hypothesis import HypBrick, floating
from .lego import tidy
from .stacks import fuse_stacks, join_sides, trade_shapes

if TYPE_CHECKING:
    from .search import _Search


def scene_moves(s: "_Search") -> list[HypBrick]:
    """Removals while one lowers the cost, then additions of candidates (the network's next queries, each then
    refined); commits each; returns the removed bricks (:func:`remove_bricks`)."""
    removed = prune(s)
    used = {b.source for b in s.cur}
    for _ in range(s.p.max_added):
        best = (s.cur_cost, None)
        base = s.cur
        trials = [s.restack(base + [moves.start_brick(cand, -1 - c, s.library)])
                  for c, cand in enumerate(s.cands) if -1 - c not in used]
        for trial, cost in zip(trials, s.mapped_costs([(t, list(range(len(base))) + [-1]) for t in trials])):
            if cost < best[0] - 1e-6:
                best = (cost, trial)
        if best[1] is None:
            break
        s.commit(best[1])
        s.refine_brick(len(s.cur) - 1, {})
        used.add(s.cur[-1].source)
    return removed


def prune(s: "_Search") -> list[HypBrick]:
    """The removals, then the moves of two bricks at once (:func:`pair_moves`): what a change of the hypothesis
    may have made redundant, or two where one lies; returns the removed bricks."""
    removed = remove_bricks(s)
    return removed + pair_moves(s)


def pair_moves(s: "_Search") -> list[HypBrick]:
    """The moves of two bricks at once: those that make one brick of two (LEGO: :func:`.lego.tidy`, with its
    height swaps; CLEVR: :func:`.stacks.fuse_stacks`, :func:`.stacks.join_sides`), each followed by the
    removals it may make worth it, and CLEVR's :func:`.stacks.trade_shapes` first; returns the removed."""
    trade_shapes(s)
    removed = tidy(s, remove_bricks)
    removed += fuse_stacks(s, remove_bricks)
    return removed + join_sides(s, remove_bricks)


def remove_bricks(s: "_Search") -> list[HypBrick]:
    """Remove, one at a time, the brick whose removal lowers the cost most, while one does; returns them. In the
    first phase a brick that alone holds others up stays (their fall is seen only under gravity)."""
    removed = []
    while s.cur:
        best = (s.cur_cost, None)
        n = len(s.cur)
        afloat = floating(s.cur, s.library) if s.snap is not None else 0.0
        trials = []
        for i in range(n):
            trial = s.restack(s.cur[:i] + s.cur[i + 1:])
            if s.snap is not None and floating(trial, s.library) > afloat + GAP_TOL:
                continue  # the only support of others goes only under gravity, where the cost sees them fall
            trials.append((i, trial))
        costs = s.mapped_costs([(t, [j if j < i else j + 1 for j in range(n - 1)]) for i, t in trials])
        for (i, _), c in zip(trials, costs):
            if c < best[0] - 1e-6:
                best = (c, i)
        if best[1] is None:
            break
        i = best[1]
        removed.append(s.cur[i])
        s.commit(s.restack(s.cur[:i] + s.cur[i + 1:]))
    return removed
