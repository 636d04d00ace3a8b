"""Per-brick moves of the search: shape, yaw and position, bottom-up (LEGO's own in :mod:`.lego`).

Every move builds candidates (:mod:`.moves`), prices each as the whole hypothesis with the brick replaced
(:meth:`.search._Search.best_of`) and commits the best only if it lowers the search's one cost.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from core_model.prediction import PredictedBrick

from . import lego, moves
from .hypothesis import HypBrick, resting_on, support_levels

if TYPE_CHECKING:
    from .search import _Search


def shape_move(s: "_Search", i: int, k: int, count) -> None:
    """CLEVR: brick i as each other shape of the network's top k, each at its best yaw (its yaw candidates,
    then the first two yaw steps walked) before it is judged: a cube 15 degrees off loses to a cylinder."""
    b, lib, best = s.cur[i], s.library, (s.cur_cost, None)
    net = s.net(b)
    for name in moves.top_shapes(net.shape_probs, lib, k, s.p.shape_min_prob):
        if name == b.shape:
            continue
        a = b.moved(shape=name)
        alts = [a] + ([a.moved(yaw=y) for y in moves.yaw_candidates(a, net, lib, False, s.p.yaw_sweep)]
                      if s.p.shape_yaws else [])
        count("shape", len(alts))
        cost, trial = s.best_of(i, alts)
        for step in (s.p.yaw_steps[:2] if s.p.shape_yaws and lib.shapes[name].symmetry else ()):
            for _ in range(2):
                c = trial[i]
                count("shape", 2)
                turned = s.best_of(i, [c.moved(yaw=c.yaw + d) for d in (math.radians(step), -math.radians(step))])
                if turned[0] >= cost - 1e-6:
                    break
                cost, trial = turned
        if cost < best[0] - 1e-6:
            best = (cost, trial)
    if best[1] is not None:
        s.commit(best[1])


def refine_brick(s: "_Search", i: int, tried: dict) -> None:
    """Shape, yaw and position moves of brick i of the current hypothesis (each kind: the best, if any)."""
    lib, b = s.library, s.cur[i]
    net = s.net(b)

    def count(kind: str, n: int) -> None:
        tried[kind] = tried.get(kind, 0) + n

    start = s.cur  # the hypothesis before any move of brick i (a commit makes a new list)
    k = _shapes_to_try(s, b)
    if s.lego:
        lego.shape_move(s, i, k, count)
    else:
        shape_move(s, i, k, count)
    turn(s, i, net, count)
    at = s.cur[i].position
    tower = resting_on(s.cur, lib, i)
    if s.snap is not None and s.p.ray_pairs:  # the points each pair of the network's views agree on
        alts = moves.ray_pair_positions(s.cur[i], net, s.scene.cameras)
        alts = [moves.seated(a, lib) for a in alts]
        count("position", len(alts))
        s.try_replace(i, alts)
    if s.snap is not None:  # heights are free in the first phase: each support level under it, or a step
        b = s.cur[i]
        alts = [b.moved(position=b.position + [0.0, 0.0, dz]) for dz in (-0.25, 0.25)]
        alts += [b.moved(position=[*b.position[:2], z]) for z in support_levels(s.cur, lib, i, b, tower)
                 if abs(z - b.position[2]) > 1e-6]
        count("height", len(alts))
        s.try_replace(i, alts)
    if s.lego:
        lego.seat_move(s, i, count)
        # the shapes again on the seat it now has (judged early, a wrong seat favours others); if no move has
        # changed the hypothesis, it would price the trials of the first shape move again and find nothing
        if s.p.reshape and s.cur is not start:
            lego.shape_move(s, i, k, count)
        return
    if s.p.joint > 0:
        joint_move(s, i, count)
    for step in s.p.steps:
        for _ in range(2):  # walk while it helps: the brick alone, and with the tower on it
            tower = resting_on(s.cur, lib, i)
            count("position", 4 * (2 if tower else 1))
            moved = s.try_replace(i, moves.position_steps(s.cur[i], step))
            if tower:
                moved |= s.try_replace(i, moves.position_steps(s.cur[i], step), tower)
            if not moved:
                break
    if np.linalg.norm(s.cur[i].position - at) > s.p.steps[0]:  # turned where it was: turn again
        turn(s, i, net, count)
    else:
        yaw_walk(s, i, count, s.p.yaw_steps[:1])
    if s.p.reshape and np.linalg.norm(s.cur[i].position - at) > s.p.reshape_after:  # the shapes again where it
        shape = s.cur[i].shape  # now lies (judged early, a wrong position favours other shapes)
        shape_move(s, i, k, count)
        if s.cur[i].shape != shape:
            turn(s, i, net, count)


def joint_move(s: "_Search", i: int, count) -> None:
    """CLEVR: brick i on a grid of x, y offsets (within ``joint`` world units, ``joint_step`` apart) at each
    yaw of its symmetry period ``joint_yaw`` degrees apart, judged together (the brick with the tower on it
    moved along): a brick turned and shifted both is a local minimum of the one-coordinate moves."""
    b, lib = s.cur[i], s.library
    sym = lib.shapes[b.shape].symmetry
    offs = np.arange(-s.p.joint, s.p.joint + 1e-9, s.p.joint_step)
    if sym == 0:
        yaws = [b.yaw]
    else:
        period = 360.0 / sym
        yaws = moves.distinct_yaws([b.yaw + math.radians(d) for d in np.arange(0.0, period - 1e-6, s.p.joint_yaw)], sym, 1.0)
    alts = [b.moved(position=b.position + [dx, dy, 0.0], yaw=y) for y in yaws for dx in offs for dy in offs
            if dx or dy or y != yaws[0]]
    count("position", len(alts))
    s.try_replace(i, alts, resting_on(s.cur, lib, i))


def polish(s: "_Search", steps: tuple[float, ...], tried: dict) -> None:
    """CLEVR, at the end: every brick, bottom-up, walked by the finer ``steps`` (world units) in x and y (with
    the tower on it) and by the finest yaw step, while that helps (``tried``: per source, moves tried by kind)."""
    if s.lego:
        return
    for i in s.bottom_up():
        count = counter(tried, s.cur[i].source)
        for step in steps:
            for _ in range(3):
                count("position", 4)
                if not s.try_replace(i, moves.position_steps(s.cur[i], step), resting_on(s.cur, s.library, i)):
                    break
        yaw_walk(s, i, count, s.p.yaw_steps[-1:])


def last_pass(s: "_Search", tried: dict) -> None:
    """Every brick, bottom-up, its moves once more on the final hypothesis: LEGO its shape move
    (:func:`.lego.shape_move`; its turns and seats again found nothing more on validation scenes), CLEVR all
    of :func:`refine_brick` (a slab a quarter turn off and a little aside mends only by a turn and a walk
    together); ``tried``: per source, moves tried by kind."""
    for i in s.bottom_up():
        b = s.cur[i]
        if s.lego:
            lego.shape_move(s, i, _shapes_to_try(s, b), counter(tried, b.source))
        else:
            refine_brick(s, i, tried.setdefault(b.source, {}))


def _shapes_to_try(s: "_Search", b: HypBrick) -> int:
    """How many of its top shapes brick ``b``'s shape moves try: ``shape_topk``, every shape for a filler
    (:mod:`.fill`: the network never read it, any shape that fits may be it)."""
    return s.p.shape_topk if b.source >= -len(s.cands) else len(s.library.shapes)


def counter(tried: dict, source: int):
    """A ``count(kind, n)`` that adds n to ``tried[source][kind]``."""
    record = tried.setdefault(source, {})

    def count(kind: str, n: int) -> None:
        record[kind] = record.get(kind, 0) + n

    return count


def turn(s: "_Search", i: int, net: PredictedBrick, count) -> None:
    """The yaw moves of brick i: the best of its yaw candidates, then the walk."""
    b = s.cur[i]
    yaws = moves.yaw_candidates(b, net, s.library, s.lego, s.p.yaw_sweep)
    alts = [moves.seated(b.moved(yaw=y), s.library) for y in yaws]
    count("yaw", len(alts))
    s.try_replace(i, alts)
    yaw_walk(s, i, count, s.p.yaw_steps)


def yaw_walk(s: "_Search", i: int, count, steps: tuple[float, ...]) -> None:
    """Turn brick i by +-each step (degrees, coarse to fine) while a turn lowers the cost (CLEVR; at most
    twice per step): the sweep's grid leaves up to half its step."""
    if s.lego or not s.library.shapes[s.cur[i].shape].symmetry:
        return
    for step in steps:
        for _ in range(2):
            c = s.cur[i]
            count("yaw", 2)
            if not s.try_replace(i, [c.moved(yaw=c.yaw + d) for d in (math.radians(step), -math.radians(step))]):
                break
