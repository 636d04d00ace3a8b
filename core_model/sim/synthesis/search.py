"""Inference by synthesis: search the network's hypotheses for the assembly that the photos show and that stands.

    from core_model.sim.synthesis import refine_prediction
    refined = refine_prediction(pred, scene, library)          # a new Prediction; pred is unchanged
    refined.refinement["score_before"], refined.refinement["score_after"]

The search (docs/synthesis.md) starts from the network's bricks, rests them on what lies under them
(:func:`.hypothesis.restack`) and lowers the cost of the hypothesis by greedy moves, each one rendered at a
low working resolution and scored against every view at once (:mod:`.evidence`):

1. per brick, bottom-up (:mod:`.brick_moves`; LEGO's own in :mod:`.lego`): another shape among its top-k
   (at its own yaws; LEGO: every shape at both quarter turns on the seats within a stud), another yaw (the
   views' readings, a sweep of the symmetry period, finer turns), x, y steps that halve (CLEVR) or
   stud-grid seats within a radius (LEGO: every brick sits on studs of the bricks below or on the ground
   grid), then the shapes again where it now lies;
2. textures: for every brick, the texture whose colour and pattern explain its visible pixels best with the
   network's texture probability as a prior (no render needed);
3. per scene (:mod:`.scene_moves`): remove a brick no view supports, one brick of two (LEGO: two side by
   side merged, a brick in place of a stack of plates of its colour, two stacked ones trading heights;
   CLEVR: a brick and the one on it fused, two side by side joined); add a candidate (a query the network
   did not keep); before gravity, fill the gap under a floating brick (:mod:`.fill`); under gravity, add
   bricks where foreground no brick explains agrees across views (:mod:`.unexplained`); at the very end
   (LEGO) kicks, a move that does not pay alone followed by the moves it makes worth it (:mod:`.kicks`),
   then two bricks of two colours side by side cut again across their rectangle, and a brick split into
   two of its colour in a row (:func:`.lego.recut_pairs`, :func:`.lego.split_bricks`);
4. the result is kept only if it costs less than the network's bricks rested by gravity; the support graph
   (geometry plus edge probabilities) gives the order; the step player plays it.

The cost is the evidence's pixel cost plus priors in the same units (pixels of full disagreement at the
working resolution): the network's shape and texture probabilities, its keypoints in confident views, a
cost per brick, interpenetration. No ground truth is read: cameras, photos, library and prediction only.
"""

from __future__ import annotations

import math
import time

import numpy as np

from core_model.library import BrickLibrary
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import Scene

from . import brick_moves, lego, moves
from .evidence import Evidence, build_evidence
from .fill import fill_gaps, fill_sags
from .kicks import kick
from .scene_moves import prune, scene_moves
from .unexplained import explain
from .identity_cache import ByIdentity
from .labels import labeller as make_labeller
from .params import RefineParams
from .pricing import Pricing
from .hypothesis import HypBrick, floating, interpenetration, restack
from .physics import settle
from .score import SceneScorer
from .report import brick_record, hypothesis_prediction, refinement_record


class _Search(Pricing):
    """The state of one scene's search: evidence, renderer, priors, counters."""

    def __init__(self, pred: Prediction, scene: Scene, library: BrickLibrary, params: RefineParams,
                 candidates: list[PredictedBrick], labeller):
        self.pred, self.scene, self.library, self.p = pred, scene, library, params
        self.lego = library.kind == "lego"
        self.cands = candidates
        self.fillers: list[PredictedBrick] = []  # bricks the network never proposed (:mod:`.fill`)
        self.labeller = labeller  # :mod:`.labels`: draws the hypotheses
        self.ev: Evidence = build_evidence(scene, library, pred.masks, params.scale)
        self.scorer = SceneScorer.from_scene(scene, library, pred)
        self.tex_index = {t: i for i, t in enumerate(library.textures)}
        self.renders = 0
        self.label_texture = next(iter(library.textures))
        self._priors: dict[int, tuple[HypBrick, float]] = {}  # per brick object, and per what a prior reads:
        self._prior_values: dict[tuple, float] = {}  # (source, shape, texture, position bytes)
        self._pricing_state()  # :class:`.pricing.Pricing`'s caches
        self._priced = ByIdentity(16)  # :meth:`costs_of`: the last few contexts' trials
        self.same_footprint: dict[str, dict[float, str]] = {}  # :func:`.lego._of_footprint`, per shape
        self.shape_candidates: dict[tuple, list[HypBrick]] = {}  # :func:`.lego.shape_candidates`, by value
        self.snap: float | None = params.snap  # the phase: a snap distance, then None (gravity)
        # (K, 3, 4) projection matrices K [R | t] of the working views and of the photos
        self.P = np.stack([_projection(c) for c in self.ev.cameras])
        self.P_full = np.stack([_projection(c) for c in scene.cameras])
        self.cur: list[HypBrick] = []
        self.cur_labels = self.labels([])
        self.cur_pix = self.cur_cost = 0.0

    def net(self, b: HypBrick) -> PredictedBrick:
        """The network's brick behind ``b``: a kept one, a candidate (-1 - c), or a filler (after them)."""
        if b.source >= 0:
            return self.pred.bricks[b.source]
        c = -1 - b.source
        return self.cands[c] if c < len(self.cands) else self.fillers[c - len(self.cands)]

    def add_filler(self, brick: PredictedBrick) -> int:
        """Register a brick the network never proposed; returns the source of hypothesis bricks made from it."""
        self.fillers.append(brick)
        return -len(self.cands) - len(self.fillers)

    # ------------------------------------------------------------------ cost

    def labels(self, bricks: list[HypBrick]) -> np.ndarray:
        """(K, h, w) int64 labels of ``bricks`` in the working views."""
        cams = self.ev.cameras
        self.renders += 1
        if not bricks:
            return np.zeros((len(cams), cams[0].height, cams[0].width), np.int64)
        return np.stack(self.labeller.full(cams, [self._plain(b) for b in bricks])).astype(np.int64)

    def prior(self, b: HypBrick) -> float:
        """The network's say on one brick, in cost units (cached per brick object)."""
        hit = self._priors.get(id(b))
        if hit is not None and hit[0] is b:
            return hit[1]
        key = (b.source, b.shape, b.texture, np.asarray(b.position, np.float64).tobytes())  # what it depends on
        c = self._prior_values.get(key)
        if c is None:
            c = self._prior_values[key] = self._prior(b)
        self._priors[id(b)] = (b, c)
        return c

    def _prior(self, b: HypBrick) -> float:
        p, net = self.p, self.net(b)
        e = min(max(float(net.exist), 0.02), 0.98)
        c = p.brick_cost + p.w_exist * math.log((1.0 - e) / e)  # presence: what the network believes of it
        sp, tp = np.asarray(net.shape_probs, float), np.asarray(net.texture_probs, float)
        c -= p.w_shape * math.log(max(float(sp[self.library.shapes[b.shape].index]), 1e-4) / max(sp.max(), 1e-4))
        c -= p.w_texture * math.log(max(float(tp[self.tex_index[b.texture]]), 1e-4) / max(tp.max(), 1e-4))
        conf = np.asarray(net.confidence, float)
        use = conf > self.pred.threshold
        if np.any(use):
            uvw = self.P_full[use] @ np.append(b.position, 1.0)  # (U, 3)
            uv = uvw[:, :2] / np.maximum(uvw[:, 2:], 1e-9)
            d2 = (np.linalg.norm(uv - np.asarray(net.keypoints, float)[use], axis=1) / p.keypoint_sigma) ** 2
            c += p.w_keypoint * float(np.sum(conf[use] * np.minimum(d2, 9.0)))
        return c

    def _textures(self, bricks: list[HypBrick]) -> np.ndarray:
        return np.array([self.tex_index[b.texture] for b in bricks], dtype=np.int64)

    def _rest(self, bricks: list[HypBrick]) -> float:
        return sum(self.prior(b) for b in bricks) + self._geometry(bricks)

    def _geometry(self, bricks: list[HypBrick]) -> float:
        """The cost of how ``bricks`` lie together: interpenetration, and floating in the first phase."""
        c = self.p.w_penetration * interpenetration(bricks, self.library)
        return c + (self.p.w_float * floating(bricks, self.library) if self.snap is not None else 0.0)

    def restack(self, bricks: list[HypBrick]) -> list[HypBrick]:
        return restack(bricks, self.library, self.snap)

    def commit(self, bricks: list[HypBrick]) -> float:
        """Make ``bricks`` the current hypothesis (one full render); returns its cost."""
        self.cur = bricks
        self.cur_labels = self.labels(bricks)
        self.cur_pix = self.ev.cost(self.cur_labels, self._textures(bricks))
        self.cur_cost = float(self.cur_pix + self._rest(bricks))
        return self.cur_cost

    def costs_of(self, i: int, cands: list[HypBrick], carry: list[int] = ()) -> tuple[list[list[HypBrick]], list[float]]:
        """(trials, their costs): the hypothesis with brick i replaced by each candidate (the bricks ``carry``
        moved along by the same x, y shift: the tower on brick i), restacked.

        A trial is what the other bricks and the candidate make, whatever brick i is now: those priced
        before around the same other bricks (the same objects, in the same places of the list, in the same
        phase) are not priced again: a brick's shape moves again after its seat moved, its turns after its
        shape move found nothing (the same costs but for float rounding: a cost is the current one plus the
        change)."""
        bricks = self.cur
        # what a trial is made of besides the candidate: the other bricks (and brick i itself when the tower
        # on it moves along: by how much depends on where it is)
        others = tuple(b for j, b in enumerate(bricks) if j != i or carry)
        known = self._priced.get(others, dict, tag=(i, self.snap, tuple(carry)))
        out: list = [None] * len(cands)
        todo, keys = [], []
        for n, c in enumerate(cands):
            key = c.value_key
            keys.append(key)
            if key in known:
                out[n] = known[key]
                continue
            trial = bricks[:i] + [c] + bricks[i + 1:]
            shift = [*(c.position[:2] - bricks[i].position[:2]), 0.0]
            for j in carry:
                trial[j] = trial[j].moved(position=trial[j].position + shift)
            todo.append((n, self.restack(trial)))
        for (n, trial), cost in zip(todo, self.trial_costs([t for _, t in todo])):
            out[n] = known[keys[n]] = (trial, cost)
        return [t for t, _ in out], [c for _, c in out]

    def best_of(self, i: int, cands: list[HypBrick], carry: list[int] = ()) -> tuple[float, list[HypBrick] | None]:
        """(cost, bricks) of the cheapest of :meth:`costs_of` (inf, None) without candidates."""
        best = (math.inf, None)
        for trial, cost in zip(*self.costs_of(i, cands, carry)):
            if cost < best[0] - 1e-6:
                best = (cost, trial)
        return best

    def try_replace(self, i: int, cands: list[HypBrick], carry: list[int] = ()) -> bool:
        """:meth:`best_of`, committed if it lowers the cost; whether it did."""
        cost, trial = self.best_of(i, cands, carry)
        if trial is None or cost >= self.cur_cost - 1e-6:
            return False
        self.commit(trial)
        return True

    def bottom_up(self) -> list[int]:
        """Indices of the current hypothesis by centre height, then index: the order of the per-brick passes."""
        return sorted(range(len(self.cur)), key=lambda i: (self.cur[i].position[2], i))

    def commit_best(self, trials: list[tuple[list[HypBrick], list[int]]]) -> bool:
        """Commit the cheapest of ``trials`` ((bricks, mapping) pairs, see :meth:`trial_cost`; restacked here)
        if it lowers the cost; whether one did."""
        best = (self.cur_cost, None)
        stacked = [(self.restack(bricks), mapping) for bricks, mapping in trials]
        for (bricks, _), c in zip(stacked, self.mapped_costs(stacked)):
            if c < best[0] - 1e-6:
                best = (c, bricks)
        if best[1] is None:
            return False
        self.commit(best[1])
        return True

    def refine_brick(self, i: int, tried: dict) -> None:
        """Shape, yaw and position moves of brick i (:func:`.brick_moves.refine_brick`)."""
        brick_moves.refine_brick(self, i, tried)

    def fit_textures(self) -> None:
        """Every brick's texture: its visible pixels' cost under each texture plus the network's prior."""
        if not self.cur:
            return
        # (B, T): the score's colour and pattern terms plus the per-pixel evidence's colour
        table = self.scorer.texture_costs(self.cur) + self.ev.colour_costs(self.cur_labels, len(self.cur))
        names = list(self.library.textures)
        if self.p.pattern_bias:  # a patterned texture must show its pattern: plain faces show some energy too
            vis = np.bincount(self.cur_labels.ravel(), minlength=len(self.cur) + 1)[1:]
            image = np.array([t.kind == "image" for t in self.library.textures.values()], float)
            table = table + self.p.pattern_bias * vis[:, None] * image[None, :]
        out = []
        for b, row in zip(self.cur, table):
            prior = -self.p.w_texture * np.log(np.maximum(np.asarray(self.net(b).texture_probs, float), 1e-4))
            t = names[int(np.argmin(row + prior))]
            out.append(b if t == b.texture else b.moved(texture=t))
        if any(x is not y for x, y in zip(out, self.cur)):
            self.commit(out)


def _projection(cam) -> np.ndarray:
    """(3, 4) K [R | t]: world point (homogeneous) -> (u w, v w, w), w the depth along the optical axis."""
    return np.asarray(cam.K, float) @ np.linalg.inv(np.asarray(cam.world_from_camera, float))[:3]


def refine_prediction(pred: Prediction, scene: Scene, library: BrickLibrary, *, params: RefineParams | None = None,
                      candidates: list[PredictedBrick] | None = None, renderer=None,
                      labeller=None) -> Prediction:
    """The refined prediction of ``scene`` (see the module docstring); ``pred`` is left unchanged.

    Args:
        pred: the network's prediction (``core_model.predict.predict_scene``).
        scene: its scene: cameras and photos are used, never its bricks, edges or masks.
        library: the brick library.
        candidates: bricks the network did not keep (its next queries by existence), offered to add.
        renderer: anything with ``render(cameras, bricks) -> RenderResult`` (default: a
            :class:`core_model.sim.render.PyBulletRenderer` of the library, closed at the end): the
            result's masks.
        labeller: what draws the hypotheses during the search (:mod:`.labels`; default: as
            ``params.labels`` says, :func:`.labels.labeller`, closed at the end).
    Returns a new :class:`Prediction` whose ``refinement`` holds the record (docs/format.md).
    """
    t0 = time.perf_counter()
    p = params or RefineParams()
    own, own_labeller = renderer is None, labeller is None
    if own:
        from ..render import PyBulletRenderer

        renderer = PyBulletRenderer(library)
    if own_labeller:
        labeller = make_labeller(library, p.labels)
    try:
        s = _Search(pred, scene, library, p, list(candidates or [])[: p.candidates], labeller)
        start = [moves.start_brick(b, i, library) for i, b in enumerate(pred.bricks)]
        s.commit(s.restack(start))
        s.fit_textures()
        tried: dict[int, dict] = {}  # per source: moves tried, by kind
        removed: list[HypBrick] = []
        for phase in (p.snap, None):
            todo = None  # every brick
            if phase is None:  # gravity, gaps filled first: only the bricks it moves or adds are refined again
                s.snap = None
                was = {b.source: b for b in s.cur}
                if p.fill:
                    fill_gaps(s, removed)
                else:
                    s.commit(s.restack(s.cur))
                todo = {b.source for b in s.cur if was.get(b.source) is not b}
            for _ in range(p.rounds):
                last = s.cur_cost
                for i in s.bottom_up():
                    if todo is None or s.cur[i].source in todo:
                        s.refine_brick(i, tried.setdefault(s.cur[i].source, {}))
                s.fit_textures()
                if s.cur_cost >= last - 1e-6:
                    break
            removed += scene_moves(s)
            if phase is None and p.sags and fill_sags(s, removed):  # a brick under one that sagged
                removed += prune(s)
            if phase is None and p.explain and explain(s, p.max_added):  # free-standing bricks the network missed
                removed += prune(s)  # ... may leave others redundant, or two where one lies
            if phase is None and p.polish:
                brick_moves.polish(s, p.polish, tried)
            if phase is None and p.last_pass:
                was = s.cur
                brick_moves.last_pass(s, tried)
                if s.cur is not was:  # a brick of a new shape may leave another redundant, or two where one lies
                    removed += prune(s)
            was = s.cur
            s.fit_textures()
            if phase is None and s.cur is not was:  # ... and so may a new texture: a brick judged beside a
                removed += prune(s)  # neighbour in a wrong colour may not pay once it has its own
                s.fit_textures()
            if phase is None:  # LEGO: a tower read wrong in two or three bricks together; CLEVR: one for two
                removed += kick(s, prune, tried)
            if phase is None and p.recut and lego.recut_pairs(s):  # LEGO: the boundary of two colours misread
                removed += prune(s)
                s.fit_textures()
            if phase is None and p.split and lego.split_bricks(s):  # LEGO: a brick where two of its colour lie
                removed += prune(s)
                s.fit_textures()
        final, after = s.cur, s.cur_cost  # keep the best under the one cost: never worse than the network's bricks
        before = s.commit(restack(start, library))  # rested by gravity, the network's textures
        if before >= after - 1e-6:
            s.commit(final)
        bricks = s.cur
        kept = {b.source for b in bricks}
        removed = list({b.source: b for b in reversed(removed) if b.source not in kept}.values())[::-1]
        # a network brick made one with another (fused, joined, merged, absorbed, a column split again) is gone too
        listed = {b.source for b in removed}
        removed += [b for i, b in enumerate(start) if i not in kept and i not in listed]
        out = hypothesis_prediction(pred, scene, s.library, bricks, s.net, renderer)
        settled = settle(bricks, out.order, library) if p.physics else None
        per_brick = s.ev.per_brick(s.cur_labels, s._textures(bricks), len(bricks))
        seconds = time.perf_counter() - t0
        records = [brick_record(b, pred.bricks[b.source] if b.source >= 0 else None, float(per_brick[k]),
                                tried.get(b.source, {})) for k, b in enumerate(bricks)]
        out.refinement = refinement_record(before, s.cur_cost, seconds, s.renders, records, removed, pred, settled)
        out.timing = {**pred.timing, "refine_s": seconds}
        return out
    finally:
        if own:
            renderer.close()
        if own_labeller:
            labeller.close()
