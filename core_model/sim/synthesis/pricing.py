"""How the search prices a hypothesis' trials (:class:`Pricing`, a base of :class:`.search._Search`): each trial's
cost is the current hypothesis' plus the change over the pixel boxes its changed bricks can touch, drawn by
the labeller (:mod:`.labels`) over the bricks it keeps, plus its priors and geometry (``_rest``, the
search's). A move's trials that replace the same bricks are drawn together (:meth:`Pricing.trial_costs`),
each composited over the others in its own window (:meth:`Pricing._change_over_base`).
"""

from __future__ import annotations

import numpy as np

from .hypothesis import HypBrick
from .identity_cache import ByIdentity
from .labels import window


class Pricing:
    """The pricing half of the search's state: the per-brick pixel boxes and label copies, the current
    hypothesis' per-pixel costs. Reads the search's ``cur``, ``cur_pix``, ``cur_labels``, ``ev``,
    ``labeller``, ``library``, ``P``, ``tex_index``, ``label_texture``, ``renders``, ``_textures`` and
    ``_rest``."""

    def _pricing_state(self) -> None:
        """The caches (call once, from the search's constructor)."""
        self._by_id: dict[int, tuple[HypBrick, list, HypBrick]] = {}  # id -> (brick, boxes, label-texture copy)
        self._by_pose: dict[tuple, list] = {}  # (shape, position bytes, yaw) -> boxes
        self._current: tuple | None = None  # :meth:`_now`
        self._at: dict[tuple, np.ndarray] = {}  # pixel box -> its flat pixel indices in a view's cost table
        self._alone = ByIdentity(16)  # :meth:`_change_over_base`: per labels of the others, their cost per pixel
        self._mapped = ByIdentity(8)  # :meth:`mapped_costs`: per current hypothesis, the trials priced over it

    def _boxes(self, b: HypBrick) -> list[tuple[int, int, int, int] | None]:
        """Per working view k, the pixel box [x0, x1) x [y0, y1) of brick ``b``'s bounding box (None: outside
        the view; the whole view when a corner lies behind the camera)."""
        return self._entry(b)[1]

    def _plain(self, b: HypBrick) -> HypBrick:
        """``b`` in the label texture, as the labeller draws it (labels do not depend on the texture; ``b``
        itself for a labeller that does not read it)."""
        return self._entry(b)[2]

    def _entry(self, b: HypBrick) -> tuple[HypBrick, list, HypBrick]:
        """(b, its boxes, its label-texture copy), cached per brick object; the boxes also per shape and pose."""
        hit = self._by_id.get(id(b))
        if hit is not None and hit[0] is b:
            return hit
        pose = (b.shape, np.asarray(b.position, np.float64).tobytes(), b.yaw)
        out = self._by_pose.get(pose)
        if out is None:
            out = self._by_pose[pose] = self._pose_boxes([b])[0]
        plain = b if b.texture == self.label_texture or not getattr(self.labeller, "reads_texture", True) \
            else b.moved(texture=self.label_texture)
        hit = self._by_id[id(b)] = (b, out, plain)
        return hit

    def _know_boxes(self, bricks: list[HypBrick]) -> None:
        """Work out together the boxes of those of ``bricks`` whose pose has none yet (a move's candidates)."""
        todo = {}
        for b in bricks:
            hit = self._by_id.get(id(b))
            if hit is None or hit[0] is not b:
                pose = (b.shape, np.asarray(b.position, np.float64).tobytes(), b.yaw)
                if pose not in self._by_pose:
                    todo[pose] = b
        if todo:
            self._by_pose.update(zip(todo, self._pose_boxes(list(todo.values()))))

    def _pose_boxes(self, bricks: list[HypBrick]) -> list[list]:
        """Per brick, per working view k, the pixel box (x0, y0, x1, y1) of its bounding box's projection (a
        pixel's margin; None: outside the view; the whole view when a corner lies behind the camera)."""
        bounds = np.array([self.library.shapes[b.shape].mesh.bounds for b in bricks])  # (N, 2, 3)
        pick = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)])  # corner -> lo/hi per axis
        corners = bounds[:, pick, [0, 1, 2]]  # (N, 8, 3)
        yaw = np.array([b.yaw for b in bricks])
        c, s_ = np.cos(yaw), np.sin(yaw)
        x, y = corners[..., 0], corners[..., 1]
        pos = np.array([b.position for b in bricks], np.float64)
        corners = np.stack([x * c[:, None] - y * s_[:, None], x * s_[:, None] + y * c[:, None], corners[..., 2]], -1) \
            + pos[:, None]
        uvw = np.einsum("kij,nmj->knmi", self.P[:, :, :3], corners) + self.P[:, None, None, :, 3]  # (K, N, 8, 3)
        behind = (uvw[..., 2] <= 0.05).any(axis=2)  # (K, N)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.where(behind[..., None, None], 0.0, uvw[..., :2] / uvw[..., 2:])
        size = np.array([[cam.width, cam.height] for cam in self.ev.cameras])[:, None]  # (K, 1, 2)
        lo = np.maximum(np.floor(uv.min(axis=2)).astype(int) - 1, 0)  # (K, N, 2)
        hi = np.minimum(np.ceil(uv.max(axis=2)).astype(int) + 2, size)
        whole = [(0, 0, int(w), int(h)) for w, h in size[:, 0]]
        out = []
        for n in range(len(bricks)):
            row = []
            for k in range(len(whole)):
                (a, c0), (d, e) = lo[k, n], hi[k, n]
                row.append(whole[k] if behind[k, n] else (int(a), int(c0), int(d), int(e)) if d > a and e > c0 else None)
            out.append(row)
        return out

    def _union_boxes(self, per_brick: list[list]) -> list[tuple[int, int, int, int, int]]:
        """(k, x0, y0, x1, y1) per working view that any of the bricks' boxes (:meth:`_boxes` of each) meets:
        the box around them all."""
        out = []
        for k in range(len(self.ev.cameras)):
            bs = [bx[k] for bx in per_brick if bx[k] is not None]
            if bs:
                out.append((k, min(b[0] for b in bs), min(b[1] for b in bs), max(b[2] for b in bs), max(b[3] for b in bs)))
        return out

    def trial_cost(self, trial: list[HypBrick], mapping: list[int], vary: tuple[int, list[str]] | None = None):
        """Cost of ``trial``, rendering only the pixels its changes can touch.

        ``mapping[j]``: the index in the current hypothesis of trial brick j (-1: new). Pixels outside the
        boxes of the changed bricks (old and new poses) keep the current labels, so their cost is known.
        ``vary = (j, textures)``: the (len(textures),) costs of ``trial`` with brick j in each texture (one
        render: labels do not depend on the texture).
        """
        cur = self.cur
        changed = [b for j, b in enumerate(trial) if mapping[j] < 0 or b is not cur[mapping[j]]]
        changed += [cur[mapping[j]] for j, b in enumerate(trial) if mapping[j] >= 0 and b is not cur[mapping[j]]]
        kept = set(m for m in mapping if m >= 0)
        changed += [b for i, b in enumerate(cur) if i not in kept]
        boxes = self._union_boxes([self._boxes(b) for b in changed])
        lut = np.concatenate([[0], self._textures(trial) + 1])
        pix = np.full(1 if vary is None else len(vary[1]), self.cur_pix)
        if boxes:
            self.renders += 1
            # the bricks the trial keeps unchanged may come from the labeller's kept composite of them
            fixed = [j for j, m in enumerate(mapping) if m >= 0 and trial[j] is cur[m]]
            crops = self.labeller.crops_over(self.ev.cameras, boxes, [self._plain(b) for b in trial], fixed)
            now = self._now()
            # gathers from each view's (T + 1, h, w) cost table as one flat index: label * h * w + pixel
            h, w = self.ev.costs.shape[2:]
            lut = lut * (h * w)
            if vary is not None:  # brick j's pixels in each texture: (V, 1) offsets of their cost planes
                j = vary[0] + 1
                planes = np.array([self.tex_index[t] + 1 for t in vary[1]], np.int64)[:, None] * (h * w)
            for box, crop in zip(boxes, crops):
                k, x0, y0, x1, y1 = box
                table = self.ev.costs[k]
                at = self._pixel_index(x0, y0, x1, y1)
                old = now[3].get(box)
                if old is None:
                    old = now[3][box] = np.ascontiguousarray(now[2][k, y0:y1, x0:x1]).sum()
                crop = np.asarray(crop, np.int64)
                flat = lut[crop] + at
                pix += float(np.take(table, flat).sum() - old)
                if vary is not None:  # brick j's pixels again, in each of the textures instead of its own
                    mine = at[crop == j]
                    if mine.size:
                        pix += np.take(table, planes + mine).sum(axis=1) - float(np.take(table, lut[j] + mine).sum())
        if vary is None:
            return float(pix[0] + self._rest(trial))
        j = vary[0]  # the texture changes brick j's prior only
        others = sum(self.prior(b) for i, b in enumerate(trial) if i != j) + self._geometry(trial)
        return np.array([pix[v] + others + self.prior(trial[j].moved(texture=t)) for v, t in enumerate(vary[1])])

    def trial_costs(self, trials: list[list[HypBrick]]) -> list[float]:
        """:meth:`trial_cost` of each of ``trials``: the current hypothesis with some of its bricks replaced
        (brick j of a trial in place of current brick j). The trials that replace the same bricks are drawn
        together (:meth:`.labels.RasterLabels.crops_many`)."""
        cur, out = self.cur, [0.0] * len(trials)
        groups: dict[tuple[int, ...], list[int]] = {}
        for n, t in enumerate(trials):
            groups.setdefault(tuple(j for j, b in enumerate(t) if b is not cur[j]), []).append(n)
        for changed, members in groups.items():
            pix = self._pixels_many([trials[n] for n in members], changed)
            for n, c in zip(members, pix):
                out[n] = float(c + self._rest(trials[n]))
        return out

    def mapped_costs(self, items: list[tuple[list[HypBrick], list[int]]]) -> list[float]:
        """:meth:`trial_cost` of each ``(trial, mapping)`` (bricks removed, replaced, added), those that change
        the same current bricks and add as many drawn together (:meth:`_change_over_base`). A trial whose
        bricks do not keep the current ones' order, the added after them, is priced alone (:meth:`trial_cost`:
        brick order decides ties), as is every trial of a labeller that cannot draw over the others. A trial
        priced before over the same current hypothesis (the same objects, in the same phase) is not priced again
        (the tidying moves and the kicks meet the same trials again after a move that changed nothing they see)."""
        cur, n = self.cur, len(self.cur)
        out: list = [None] * len(items)
        known = self._mapped.get(tuple(cur), dict, tag=self.snap)
        keys = [(tuple(b.value_key for b in trial), tuple(mapping)) for trial, mapping in items]
        groups: dict[tuple, list[int]] = {}
        news = []
        for t, (trial, mapping) in enumerate(items):
            if keys[t] in known:
                out[t] = known[keys[t]]
                news.append(None)
                continue
            slots, added, last = list(cur), [], -1
            ordered = True
            for b, m in zip(trial, mapping):
                if m < 0:
                    added.append(b)
                elif m > last and not added:
                    slots[m], last = b, m
                else:
                    ordered = False
            kept = set(m for m in mapping if m >= 0)
            if not ordered or not hasattr(self.labeller, "over_base"):
                out[t] = self.trial_cost(trial, mapping)
                news.append(None)
                continue
            changed = tuple(j for j in range(n) if j not in kept or slots[j] is not cur[j])
            groups.setdefault((changed, len(added)), []).append(t)
            news.append([slots[j] if j in kept else None for j in changed] + added)
        for (changed, a), members in groups.items():
            idx = changed + tuple(range(n, n + a))
            pix = self._pixels_news([news[t] for t in members], idx)
            for t, c in zip(members, pix):
                out[t] = float(c + self._rest(items[t][0]))
        for t, key in enumerate(keys):
            known[key] = out[t]
        return out

    def _pixels_news(self, news: list[list[HypBrick | None]], changed: tuple[int, ...]) -> np.ndarray:
        """(N,) the pixel costs of the current hypothesis with ``news[n][q]`` in place of brick ``changed[q]``
        (:meth:`_change_over_base`)."""
        pix = np.full(len(news), self.cur_pix)
        if not changed:
            return pix
        self._know_boxes([b for t in news for b in t if b is not None])
        boxes = self._union_boxes([self._boxes(self.cur[j]) for j in changed if j < len(self.cur)]
                                  + [self._boxes(b) for t in news for b in t if b is not None])
        if not boxes:
            return pix
        self.renders += len(news)
        return pix + self._change_over_base(news, changed, boxes)

    def _pixels_many(self, trials: list[list[HypBrick]], changed: tuple[int, ...]) -> np.ndarray:
        """(N,) the pixel costs of ``trials``, which differ from the current hypothesis at the indices
        ``changed`` only: the current one's, plus the change over the union of the changed bricks' boxes
        (old and new poses) per view; where the labeller can, over each trial's own window instead
        (:meth:`_change_over_base`: the same costs, less to composite; TinyLabels draws the boxes)."""
        if hasattr(self.labeller, "over_base"):
            return self._pixels_news([[t[j] for j in changed] for t in trials], changed)
        n, pix = len(trials), np.full(len(trials), self.cur_pix)
        if not changed:
            return pix
        self._know_boxes([t[j] for t in trials for j in changed])
        boxes = self._union_boxes([self._boxes(self.cur[j]) for j in changed]
                                  + [self._boxes(t[j]) for t in trials for j in changed])
        if not boxes:
            return pix
        self.renders += n
        fixed = [j for j in range(len(self.cur)) if j not in set(changed)]
        plain = [self._plain(b) for b in self.cur]
        drawn = []
        for t in trials:
            d = list(plain)
            for j in changed:
                d[j] = self._plain(t[j])
            drawn.append(d)
        crops = self.labeller.crops_many(self.ev.cameras, boxes, drawn, fixed)
        h, w = self.ev.costs.shape[2:]
        lut = np.tile(np.concatenate([[0], self._textures(self.cur) + 1]), (n, 1))  # (N, B + 1) cost planes
        for j in changed:
            lut[:, j + 1] = [self.tex_index[t[j].texture] + 1 for t in trials]
        lut = lut.ravel() * (h * w)
        rows = (np.arange(n) * (len(self.cur) + 1))[:, None, None]  # trial t's row of the flat lut
        now = self.pixel_costs()
        for (k, x0, y0, x1, y1), crop in zip(boxes, crops):
            flat = np.take(lut, crop + rows) + self._pixel_index(x0, y0, x1, y1)
            # the change per pixel: zero where the labels and textures stay
            pix += np.subtract(np.take(self.ev.costs[k], flat), now[k, y0:y1, x0:x1], dtype=np.float64).reshape(n, -1).sum(axis=1)
        return pix

    def _change_over_base(self, news: list[list[HypBrick | None]], changed: tuple[int, ...], boxes: list) -> np.ndarray:
        """(N,) the change of the pixel cost from the current hypothesis to each trial: ``news[n][q]`` in place
        of current brick ``changed[q]`` (None: gone; an index past the current bricks: a brick added after
        them); ``boxes``: :meth:`_union_boxes`, the views they touch. The changed bricks' pixels given to the
        bricks behind them (the same for all), plus, over each trial's own window, what its bricks take back
        from those (:meth:`.labels.RasterLabels.over_base`; the change per pixel summed in float64)."""
        ks = [b[0] for b in boxes]
        behind, drawn = self.labeller.over_base(self.ev.cameras, ks, [self._plain(b) for b in self.cur], changed,
                                                [[None if b is None else self._plain(b) for b in t] for t in news])
        planes = np.concatenate([[0], self._textures(self.cur) + 1])
        theirs = [np.array([0 if t[q] is None else self.tex_index[t[q].texture] + 1 for t in news])
                  for q in range(len(changed))]
        now, out = self.pixel_costs(), np.zeros(len(news))
        # where the changed bricks lie now
        gone = self._union_boxes([self._boxes(self.cur[j]) for j in changed if j < len(self.cur)])
        # the cost of each pixel with the changed bricks gone (the others' labels: the same array, the same cost)
        alone = {k: self._alone.get((behind[k],), lambda: np.take_along_axis(
            self.ev.costs[k], planes[behind[k]][None], axis=0)[0], tag=k) for k in behind}
        for k, x0, y0, x1, y1 in gone:  # their pixels, elsewhere nothing changes
            out += np.subtract(alone[k][y0:y1, x0:x1], now[k, y0:y1, x0:x1], dtype=np.float64).sum()
        for k, (wy, wx, shows) in drawn.items():
            table = self.ev.costs[k]
            n, H, W = shows[0].shape
            alone_w = window(alone[k], H, W, wy, wx)
            if len(shows) == 1:  # the change where the one brick shows, else zero
                gain = np.subtract(window(table, H, W, wy, wx, theirs[0]), alone_w, dtype=np.float64)
                out += np.where(shows[0], gain, 0.0).reshape(n, -1).sum(axis=1)
                continue
            new = alone_w.copy()
            for mask, tex in zip(shows, theirs):
                np.copyto(new, window(table, H, W, wy, wx, tex), where=mask)
            out += np.subtract(new, alone_w, dtype=np.float64).reshape(n, -1).sum(axis=1)
        return out

    def _pixel_index(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """(y1 - y0, x1 - x0) the flat indices of a box's pixels in a working view (cached)."""
        at = self._at.get((x0, y0, x1, y1))
        if at is None:
            if len(self._at) > 4096:
                self._at.clear()
            at = self._at[(x0, y0, x1, y1)] = np.arange(y0, y1)[:, None] * self.ev.costs.shape[3] + np.arange(x0, x1)
        return at

    def _now(self) -> tuple:
        """The current hypothesis' (labels, bricks, (K, h, w) per-pixel costs, {box: their sum}), kept until
        the next commit."""
        now = self._current
        if now is None or now[0] is not self.cur_labels or now[1] is not self.cur:
            now = self._current = (self.cur_labels, self.cur, self.ev.pixel_costs(self.cur_labels, self._textures(self.cur)), {})
        return now

    def pixel_costs(self) -> np.ndarray:
        """(K, h, w) the cost of each working pixel under the current hypothesis."""
        return self._now()[2]

    # ------------------------------------------------------------------ moves
