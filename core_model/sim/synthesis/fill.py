"""Fill the gap under a floating brick before gravity rests it: the brick the network missed under it.

The first phase of the search (:mod:`.search`) keeps a brick at the network's height when nothing lies
within reach under it, so a tower whose lower brick is missing (occluded in every view: the paper's main
failure, "occlusion of lower bricks") keeps its upper bricks where the photos show them. Gravity would then
drop the whole tower by the missing brick's height, far from every photo. Before it does, each floating
brick, lowest first, is offered what could fill the gap under it, and each offer is judged by the search's
cost of the whole hypothesis after gravity (the same cost every other move is judged by):

* a brick the search removed earlier whose footprint lies under it (its own network priors);
* a query the network did not keep (``candidates``) whose footprint lies under it;
* a new brick of every shape that fits in the gap (no taller than the gap plus ``tol``; not a prism,
  whose ridge holds nothing) at the floating brick's x, y, at yaws 30 degrees apart (``RefineParams.offer_yaw_deg``) over the shape's
  symmetry period, in each of the library's textures: one render per pose prices every texture. It has no network evidence: uniform shape and texture
  probabilities, existence 0.5, no keypoints (:func:`filler_prediction`).

An offer is kept only when it lowers the cost below the hypothesis in which gravity drops the tower. The
search then refines the added brick like any other (position, yaw, texture; its shape among all that
fit the gap). No ground truth is read.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from core_model.prediction import PredictedBrick

from . import moves
from .hypothesis import HypBrick, gaps, restack, resting_on, supports

if TYPE_CHECKING:
    from .search import _Search

#: A gap (world units) below this is a brick resting, not floating.
GAP_TOL = 0.2
#: The finer yaw step (degrees) at which :func:`polish` tries the other shapes where the brick stands.
POLISH_STEP_DEG = 7.5


def filler_prediction(library, num_views: int, position, yaw: float, shapes: list[str]) -> PredictedBrick:
    """The network's say on a brick it never proposed: nothing (uniform probabilities over the ``shapes``
    that fit the gap and over the textures, existence 0.5, no confident view), posed at ``position`` (3,)
    and ``yaw`` (radians)."""
    nt = len(library.textures)
    sp = np.array([1.0 if name in shapes else 0.0 for name in library.shapes])
    shape, texture = shapes[0], next(iter(library.textures))
    return PredictedBrick(shape=shape, texture=texture, shape_probs=sp / sp.sum(),
                          texture_probs=np.full(nt, 1.0 / nt), keypoints=np.zeros((num_views, 2)),
                          confidence=np.zeros(num_views), view_yaw=np.full(num_views, float(yaw)),
                          position=np.asarray(position, float).copy(), yaw=float(yaw),
                          quaternion=np.array([1.0, 0.0, 0.0, 0.0]), views_used=[], residual=0.0,
                          fallback="synthesis_added", query=-1, exist=0.5)


def _under(s: "_Search", shape: str, xy, yaw: float, texture: str, source: int, bottom: float) -> HypBrick:
    """A brick of ``shape`` at x, y whose top touches ``bottom`` (LEGO: seated on the stud grid)."""
    h = s.library.shapes[shape].height
    b = HypBrick(shape, texture, np.array([float(xy[0]), float(xy[1]), bottom - h / 2]), float(yaw), source)
    return moves.seated(b, s.library)


def offers(s: "_Search", base: list[HypBrick], i: int, gap: float, removed: list[HypBrick],
           tol: float = GAP_TOL) -> list[tuple[HypBrick, list[str] | None]]:
    """What could fill the gap under ``base[i]``: (brick, None) for a removed brick or a candidate, (brick,
    every texture name) for a new brick of each shape that fits."""
    lib, f = s.library, base[i]
    bottom = float(f.position[2] - lib.shapes[f.shape].height / 2)
    fits = fitting(lib, gap, tol)
    used = {b.source for b in base}
    out: list[tuple[HypBrick, list[str] | None]] = []
    for r in removed:
        if r.source not in used and r.shape in fits:
            b = _under(s, r.shape, r.position, r.yaw, r.texture, r.source, bottom)
            if supports(f, b, lib):
                out.append((b, None))
    for c, cand in enumerate(s.cands):
        if -1 - c not in used and cand.shape in fits:
            b = _under(s, cand.shape, cand.position, cand.yaw, cand.texture, -1 - c, bottom)
            if supports(f, b, lib):
                out.append((b, None))
    if fits:
        source = s.add_filler(filler_prediction(lib, len(s.scene.cameras), f.position, f.yaw, fits))
        textures = list(lib.textures)
        for name in fits:
            for yaw in filler_yaws(lib.shapes[name].symmetry, f.yaw, s.lego, s.p.offer_yaw_deg):
                out.append((_under(s, name, f.position, yaw, textures[0], source, bottom), textures))
    return out


def filler_yaws(symmetry: int, yaw: float, lego: bool, step_deg: float) -> list[float]:
    """Yaws (radians) to try for a new brick: ``yaw`` (the brick above's) and steps of ``step_deg`` over the
    shape's symmetry period (none for a cylinder; LEGO: the quarter turns)."""
    if symmetry == 0:
        return [yaw]
    period = 360.0 / symmetry
    step = 90.0 if lego else step_deg
    return [yaw + math.radians(k * step) for k in range(max(1, int(round(period / step))))]


def fill_gaps(s: "_Search", removed: list[HypBrick], tol: float = GAP_TOL, per_brick: int = 2) -> int:
    """Rest the current (first-phase) hypothesis of ``s`` under gravity, filling gaps where that lowers the
    cost (see the module docstring); commits the result and returns how many bricks it added. ``s.snap``
    must already be None (gravity). At most ``per_brick`` offers are kept under one floating brick."""
    base = list(s.cur)
    s.commit(restack(base, s.library, None))
    tried: dict[int, int] = {}
    added = 0
    while True:
        g = gaps(base, s.library, tol)
        todo = [i for i in np.argsort([b.position[2] for b in base], kind="stable")
                if g[i] > tol and tried.get(id(base[i]), 0) < per_brick]
        if not todo:
            return added
        i = int(todo[0])
        tried[id(base[i])] = tried.get(id(base[i]), 0) + 1
        best = best_offer(s, base, offers(s, base, i, float(g[i]), removed, tol))
        if best is None:
            tried[id(base[i])] = per_brick  # nothing fills it: gravity decides
            continue
        s.commit(restack(base + [best], s.library, None))
        b = polish(s, len(base), fitting(s.library, float(g[i]), tol))
        bottom = float(base[i].position[2] - s.library.shapes[base[i].shape].height / 2)
        base = base + [b.moved(position=[*b.position[:2], bottom - s.library.shapes[b.shape].height / 2])]
        added += 1


def best_offer(s: "_Search", base: list[HypBrick], offered) -> HypBrick | None:
    """The offer (brick, textures or None) whose addition to ``base``, rested by gravity, costs least, if
    that is less than the current hypothesis of ``s``: the brick (in its best texture), else None."""
    best = (s.cur_cost, None)
    mapping = list(range(len(base))) + [-1]
    for b, textures in offered:
        trial = restack(base + [b], s.library, None)
        if textures is None:
            cost, pick = s.trial_cost(trial, mapping), b
        else:
            costs = s.trial_cost(trial, mapping, (len(trial) - 1, textures))
            k = int(np.argmin(costs))
            cost, pick = float(costs[k]), b.moved(texture=textures[k])
        if cost < best[0] - 1e-6:
            best = (cost, pick)
    return best[1]


def fitting(library, gap: float, tol: float = GAP_TOL) -> list[str]:
    """The shapes that fit a gap (world units): no taller than ``gap + tol``, not a prism."""
    return [name for name, sh in library.shapes.items() if sh.height <= gap + tol and sh.kind != "prism"]


def polish(s: "_Search", i: int, shapes: list[str], rounds: int = 2) -> HypBrick:
    """Refine the added brick i of the current hypothesis (position, yaw), then try each of ``shapes`` at every
    filler yaw where it now stands (a shape's best pose differs: a cube hidden under a tower loses to a
    cylinder at a wrong yaw); repeat while a shape changes. Returns the brick as it ends."""
    lib = s.library
    for _ in range(rounds):
        s.refine_brick(i, {})
        b = s.cur[i]
        alts = [b.moved(shape=name, yaw=y) for name in shapes
                for y in filler_yaws(lib.shapes[name].symmetry, b.yaw, s.lego, POLISH_STEP_DEG) if name != b.shape]
        if not s.try_replace(i, [moves.seated(a, lib) for a in alts]):
            break
    return s.cur[i]


def fill_sags(s: "_Search", removed: list[HypBrick], tol: float = GAP_TOL) -> int:
    """CLEVR, gravity phase: a brick that rests lower than the network saw it (its height from the views' keypoints,
    by more than ``tol``) may stand on a brick the network missed. Lift it and its tower by that sag and offer
    what could fill the gap under it (:func:`offers`, judged by :func:`best_offer` against the hypothesis as
    it is); commit the best, polish it, and go on up. Returns how many bricks were added."""
    if s.lego:
        return 0
    lib, done, added = s.library, set(), 0
    while True:
        todo = [i for i in s.bottom_up() if s.cur[i].source not in done and s.cur[i].source >= 0
                and s.net(s.cur[i]).position[2] - s.cur[i].position[2] > tol]
        if not todo:
            return added
        i = todo[0]
        b = s.cur[i]
        done.add(b.source)
        sag = float(s.net(b).position[2] - b.position[2])
        lift = np.array([0.0, 0.0, sag])
        tower = {i, *resting_on(s.cur, lib, i)}
        base = [x.moved(position=x.position + lift) if k in tower else x for k, x in enumerate(s.cur)]
        best = best_offer(s, base, offers(s, base, i, sag, removed, tol))
        if best is None:
            continue
        s.commit(restack(base + [best], lib, None))
        polish(s, len(base), fitting(lib, sag, tol))
        added += 1
