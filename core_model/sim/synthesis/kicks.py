"""Kicks: a LEGO move that does not pay alone, followed by the moves it makes worth it.

The search is greedy: every move is committed only if it lowers the cost at once. A tower read wrong in
two or three bricks together (a brick under a plate read as a plate under a brick of another shape, and
the plate's colour hidden) is a local minimum: the height swap alone costs more, and so does each other
single move (on 53 wrong LEGO val scenes the truth cost less than the result in 42). A kick commits such a
move provisionally (:func:`.lego.swap_trials`, :func:`.lego.column_trials`, :func:`.lego.height_trials`: a
brick read as a plate, or a plate as a brick, and the tower on it; :func:`.lego.footprint_trials`: a brick as
the next footprint of its height, one row longer or shorter: the cheapest of them, at most
``RefineParams.kick_margin`` above the current cost), refines the bricks it changed and those on and under
them (shape, seat, yaw), fits the textures and prunes; the result is kept only if it costs less than
before the kick, else the hypothesis before it is restored (iterated local search). A descent whose moves
rebuild the hypothesis it started from stops before the texture fit and the pruning.

CLEVR kicks split a brick into two stacked ones (:func:`.stacks.split_trials`: a pillar where two cubes
lie, the one brick cheaper until each has its own yaw and colour), at most ``RefineParams.kick_splits``;
their descent first turns the new bricks and fits the textures, and goes on to the per-brick moves and the
pruning only if that already pays (most splits do not: the screen keeps the time near what it was).
No ground truth is read.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import math

from . import brick_moves, lego, stacks
from .hypothesis import HypBrick, on_top

if TYPE_CHECKING:
    from .search import _Search


def kick(s: "_Search", remove, tried: dict) -> list[HypBrick]:
    """Kicks while one pays, at most ``RefineParams.kicks`` tried (CLEVR: ``kick_splits``; see the module
    docstring); ``remove(s)`` prunes after each; ``tried``: the search's record of moves per source. Returns
    the bricks removed."""
    left = s.p.kicks if s.lego else s.p.kick_splits
    if left <= 0:
        return []
    removed: list[HypBrick] = []
    swaps, columns, heights, prints, splits = {}, {}, {}, {}, {}
    while left > 0:
        if not s.lego:
            made = stacks.split_trials(s, splits)
        else:
            made = lego.swap_trials(s, swaps) + lego.column_trials(s, columns) + lego.height_trials(s, heights)
            if s.p.kick_footprints:
                made += lego.footprint_trials(s, prints)
        trials = [(s.restack(b), m) for b, m in made]
        if not trials:
            break
        costs = s.mapped_costs(trials)
        order, states = [], set()
        for c, t in sorted((c, t) for t, c in enumerate(costs) if c < s.cur_cost + s.p.kick_margin):
            state = _state(trials[t][0])  # a column split again as it is: a swap
            if state not in states:
                states.add(state)
                order.append((c, t))
        paid = False
        for _, t in order[:left]:
            left -= 1
            before, saved = s.cur_cost, s.cur
            s.commit(trials[t][0])
            gone = descend(s, saved, remove, tried, before)
            if s.cur_cost < before - 1e-6:
                removed += gone
                paid = True
                break
            s.commit(saved)
        if not paid:
            break
    return removed


def descend(s: "_Search", saved: list[HypBrick], remove, tried: dict, before: float = math.inf) -> list[HypBrick]:
    """After a kick from ``saved`` (which cost ``before``): the per-brick moves of the bricks it changed and of
    those on and under them (bottom-up), the texture fit and ``remove(s)``; returns what that removed. Stops
    early where the per-brick moves rebuild ``saved``; CLEVR: first turns the new bricks and fits the
    textures, and stops unless that costs less than ``before``."""
    lib, old = s.library, {id(b) for b in saved}
    changed = {k for k, b in enumerate(s.cur) if id(b) not in old}
    near = set(changed)
    for k in range(len(s.cur)):
        above = on_top(s.cur, lib, k)
        if k in changed:
            near.update(above)
        elif changed & set(above):
            near.add(k)
    if not s.lego:  # CLEVR: the new bricks turned and coloured first; gone on unless that pays already
        for k in [k for k in s.bottom_up() if k in changed]:
            b = s.cur[k]
            brick_moves.turn(s, k, s.net(b), brick_moves.counter(tried, b.source))
        s.fit_textures()
        if s.cur_cost >= before - 1e-6:
            return []
    sources, start = {s.cur[k].source for k in near}, _state(saved)
    for k in s.bottom_up():
        if s.cur[k].source in sources:
            s.refine_brick(k, tried.setdefault(s.cur[k].source, {}))
    if _state(s.cur) == start:  # the kick undone: the texture fit and the pruning would retrace the search
        return []
    s.fit_textures()
    return remove(s)


def _state(bricks: list[HypBrick]) -> frozenset:
    return frozenset(_key(b) for b in bricks)


def _key(b: HypBrick) -> tuple:
    return b.shape, b.texture, b.source, round(float(b.yaw), 6), tuple(round(float(x), 6) for x in b.position)
