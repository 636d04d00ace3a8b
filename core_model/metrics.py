"""The paper's metrics (section 4): per scene, per step, edge F1 and CCA. Definitions in docs/metrics.md.

    from core_model.metrics import evaluate_predictions, per_scene_metrics
    result = evaluate_predictions(preds, scenes, library)   # dict, percentages like the paper
    one = per_scene_metrics(pred, scene, library)           # what the inspector shows for one scene

Matching (``matching=``, docs/metrics.md "Matching"): predicted bricks are matched one-to-one to true bricks
with the Hungarian algorithm (scipy ``linear_sum_assignment``).

* ``"position"`` (default): on centre distance alone, gated: a pair whose distance exceeds the true brick's
  gate (:func:`match_gates`: the radius of its body's bounding sphere, at least ``tau_pos``) is never matched.
  The fewest gated-out pairs first, then the least total distance. Independent of the predicted classes
  and yaws, as 3D detection benchmarks match.
* ``"best-case"``: an upper bound that looks at the predicted classes: the most correct bricks first, then
  the fewest wrong attributes, then near pairs (:func:`_best_case_cost`). Not gated.

A brick is *correct* when its shape and texture are right, its centre is within ``tau_pos`` of the truth
and its yaw within ``tau_rot`` modulo the true shape's symmetry (:class:`Thresholds`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from .errors import InputError
from .geometry import yaw_error
from .library import BrickLibrary
from .prediction import Prediction
from .scene import Scene


class MetricsInputError(InputError):
    """Predictions and scenes do not fit together (one line naming the scene and the field)."""


@dataclass(frozen=True)
class Thresholds:
    """When a predicted brick counts as correct.

    position: world units. CLEVR 0.5 = half the edge of the smallest cube: a centre further off than
        that puts the brick visibly on another spot (and a brick on top of it off its support).
        LEGO 0.2: snapped centres lie on a lattice of step 0.5 (x, y) and 0.4 (z), so 0.2 accepts
        only the exact grid cell.
    rotation_deg: 15 degrees modulo the shape's symmetry (continuous symmetry: always right). A box
        turned by 15 degrees still rests on the same support; LEGO yaws come in 90-degree steps, so any
        wrong one is off by >= 90.
    """

    position: float = 0.5
    rotation_deg: float = 15.0

    @staticmethod
    def for_library(library: BrickLibrary) -> "Thresholds":
        return Thresholds(position=0.2 if library.kind == "lego" else 0.5, rotation_deg=15.0)


# ----------------------------------------------------------------------------- per scene


def _pair_flags(pred: Prediction, scene: Scene, library: BrickLibrary, thr: Thresholds):
    """(P, T) arrays: position error, yaw error (deg), shape ok, texture ok."""
    P, T = len(pred.bricks), len(scene.bricks)
    pos = np.zeros((P, T))
    rot = np.zeros((P, T))
    shape_ok = np.zeros((P, T), dtype=bool)
    tex_ok = np.zeros((P, T), dtype=bool)
    for t, tb in enumerate(scene.bricks):
        sym = library.shapes[tb.shape].symmetry if tb.shape in library.shapes else 1
        for p, pb in enumerate(pred.bricks):
            pos[p, t] = float(np.linalg.norm(np.asarray(pb.position) - tb.position))
            rot[p, t] = math.degrees(yaw_error(pb.yaw, tb.yaw, sym))
            shape_ok[p, t] = pb.shape == tb.shape
            tex_ok[p, t] = pb.texture == tb.texture
    return pos, rot, shape_ok, tex_ok


#: The matching rules of :func:`match_bricks`.
MATCHING_RULES = ("position", "best-case")


def match_gates(scene: Scene, library: BrickLibrary, thresholds: Thresholds) -> np.ndarray:
    """(T,) world units: how far a predicted centre may lie from each true brick and still be matched to it.

    The radius of the true brick's bounding sphere (half the diagonal of its body ``size``): a centre further
    off lies outside the brick, so it is not a detection of it. Never below ``thresholds.position``, so a
    pair close enough to be correct is never gated out. CLEVR: 0.87 (cube) to 1.44 (plate); LEGO: 0.73
    (plate 1x1) to 2.32 (brick 2x4). A shape unknown to the library gets ``thresholds.position``.
    """
    out = np.full(len(scene.bricks), float(thresholds.position))
    for t, tb in enumerate(scene.bricks):
        if tb.shape in library.shapes:
            out[t] = max(out[t], 0.5 * float(np.linalg.norm(library.shapes[tb.shape].size)))
    return out


def _best_case_cost(pos, rot, s_ok, t_ok, thr: Thresholds) -> np.ndarray:
    """Lexicographic cost: [not correct] outweighs every secondary term, so the number of correct pairs is
    maximal; the secondary term (wrong attributes + clipped distance / tau_pos, at most 13 per pair) then
    prefers pairs with fewer wrong attributes and near ones."""
    wrong = (~s_ok).astype(float) + (~t_ok) + (rot > thr.rotation_deg) + (pos > thr.position)
    secondary = (~s_ok).astype(float) + (~t_ok) + (rot > thr.rotation_deg) + np.minimum(pos / thr.position, 10.0)
    weight = 13.0 * min(pos.shape) + 1.0
    return (wrong > 0) * weight + secondary


def match_bricks(pred: Prediction, scene: Scene, library: BrickLibrary, thresholds: Thresholds | None = None,
                 matching: str = "position") -> list[int]:
    """For each predicted brick, the index of its matched true brick, or -1 (see the module docstring).

    ``matching``: ``"position"`` (gated centre distance, the default) or ``"best-case"``.
    """
    if matching not in MATCHING_RULES:
        raise MetricsInputError(f"matching: expected one of {', '.join(MATCHING_RULES)}, got {matching!r}")
    thr = thresholds or Thresholds.for_library(library)
    P, T = len(pred.bricks), len(scene.bricks)
    match = [-1] * P
    if P == 0 or T == 0:
        return match
    pos, rot, s_ok, t_ok = _pair_flags(pred, scene, library, thr)
    if matching == "position":
        gates = match_gates(scene, library, thr)[None, :]
        outside = pos > gates
        # Each gated-out pair costs more than any set of min(P, T) allowed pairs, so the assignment keeps
        # as many allowed pairs as possible, then the least total distance among them.
        big = float(gates.max()) * (min(P, T) + 1) + 1.0
        cost = np.where(outside, big, pos)
    else:
        outside = np.zeros_like(s_ok)
        cost = _best_case_cost(pos, rot, s_ok, t_ok, thr)
    rows, cols = linear_sum_assignment(cost)
    for r, c in zip(rows, cols):
        if not outside[r, c]:
            match[int(r)] = int(c)
    return match


def _check(pred: Prediction, scene: Scene) -> None:
    n = len(pred.bricks)
    where = f"prediction of scene {scene.name or pred.scene!r}"
    if sorted(int(x) for x in pred.order) != list(range(n)):
        raise MetricsInputError(f"{where}: order: expected a permutation of its {n} bricks, got {list(pred.order)}")
    for e, (i, j) in enumerate(pred.edges):
        if not (0 <= i < n and 0 <= j < n):
            raise MetricsInputError(f"{where}: edges[{e}]: names a missing brick ({i}, {j})")
    for i, b in enumerate(pred.bricks):
        if np.shape(b.keypoints) != (scene.num_views, 2):
            raise MetricsInputError(f"{where}: bricks[{i}].pixel_coords: expected {scene.num_views} keypoints "
                                    f"(one per camera), got {np.shape(b.keypoints)[0]}")


def _mask_ious(pred: Prediction, scene: Scene, match: list[int]) -> list[float] | None:
    """Per visible true brick: mean over the views where it is visible of IoU(predicted mask, true mask)."""
    if pred.masks is None or len(pred.masks) != scene.num_views:
        return None
    true_masks = [scene.mask(k) if scene.path is not None else None for k in range(scene.num_views)]
    if any(m is None for m in true_masks):
        return None
    pred_of_true = {t: p for p, t in enumerate(match) if t >= 0}
    out = []
    for t in range(len(scene.bricks)):
        ious = []
        for k, tm in enumerate(true_masks):
            truth = tm == t + 1
            if not truth.any():
                continue
            if t not in pred_of_true:
                ious.append(0.0)
                continue
            pm = np.asarray(pred.masks[k])
            if pm.shape != tm.shape:
                raise MetricsInputError(f"prediction of scene {scene.name!r}: masks[{k}]: size {pm.shape[::-1]} "
                                        f"differs from the scene's mask {tm.shape[::-1]}")
            mine = pm == pred_of_true[t] + 1
            ious.append(float((mine & truth).sum() / (mine | truth).sum()))
        if ious:
            out.append(float(np.mean(ious)))
    return out


def per_scene_metrics(pred: Prediction, scene: Scene, library: BrickLibrary,
                      thresholds: Thresholds | None = None, matching: str = "position") -> dict:
    """Every metric of one scene, plus what a viewer needs to show why (fractions in [0, 1], not percent).

    Keys: ``num_true``, ``num_pred``, ``count_correct``, ``match`` (true index per predicted brick or -1),
    ``brick`` (per true brick: matched prediction, pos/rot errors, pos/rot/shape/texture/all flags),
    ``step_correct`` (per predicted build step), ``complete_rate``, ``per_scene_correct``, ``order_cr``,
    ``cca`` (consecutive correct steps from scratch), ``cca_rate`` (``cca`` / max(true, predicted count): the
    Complete Rate of a walk that stops at the first wrong step), ``matching``, ``per_step`` (mean flags over true bricks),
    ``miou`` (None without masks), ``mask_ious``, ``kps_sq`` (squared keypoint errors, paper units),
    ``kps_mse``, ``edges_tp``/``edges_pred``/``edges_true``, ``edge_f1``, ``thresholds``.
    """
    thr = thresholds or Thresholds.for_library(library)
    _check(pred, scene)
    P, T = len(pred.bricks), len(scene.bricks)
    match = match_bricks(pred, scene, library, thr, matching)
    pos, rot, s_ok, t_ok = _pair_flags(pred, scene, library, thr) if P and T else (None,) * 4
    pred_of_true = {t: p for p, t in enumerate(match) if t >= 0}

    bricks = []
    for t in range(T):
        p = pred_of_true.get(t, -1)
        if p < 0:
            bricks.append({"pred": -1, "pos_error": None, "rot_error_deg": None, "pos": False, "rot": False,
                           "shape": False, "texture": False, "correct": False})
            continue
        f = {"pos": bool(pos[p, t] <= thr.position), "rot": bool(rot[p, t] <= thr.rotation_deg),
             "shape": bool(s_ok[p, t]), "texture": bool(t_ok[p, t])}
        bricks.append({"pred": p, "pos_error": float(pos[p, t]), "rot_error_deg": float(rot[p, t]), **f,
                       "correct": all(f.values())})

    parents: dict[int, set[int]] = {t: set() for t in range(T)}
    for i, j in scene.edges:
        parents[j].add(i)

    # Complete Rate / CCA: follow the predicted order; a step is right when its brick is correct and
    # every true support of it is already placed.
    placed: set[int] = set()
    step_correct = []
    for p in pred.order:
        t = match[p]
        ok = t >= 0 and bricks[t]["correct"] and parents[t] <= placed
        if ok:
            placed.add(t)
        step_correct.append(bool(ok))
    denom = max(T, P)
    complete_rate = len(placed) / denom if denom else 1.0
    cca = 0
    while cca < len(step_correct) and step_correct[cca]:
        cca += 1

    # Order CR: the sequence of brick types alone. Step s is right when a not yet placed true brick of
    # the predicted (shape, texture) has all its supports placed (prefer the matched one, then the nearest).
    placed_t: set[int] = set()
    type_ok = 0
    for p in pred.order:
        pb = pred.bricks[p]
        cands = [t for t in range(T) if t not in placed_t and scene.bricks[t].shape == pb.shape
                 and scene.bricks[t].texture == pb.texture and parents[t] <= placed_t]
        if not cands:
            continue
        t = match[p] if match[p] in cands else min(cands, key=lambda c: pos[p, c])
        placed_t.add(t)
        type_ok += 1
    order_cr = type_ok / denom if denom else 1.0

    # Keypoints (paper units): normalised image coordinates x 100, squared error averaged over u and v,
    # over matched bricks and the views where the true brick is visible.
    kps_sq = []
    for t, p in pred_of_true.items():
        tb = scene.bricks[t]
        for k, cam in enumerate(scene.cameras):
            if tb.visible_pixels[k] <= 0:
                continue
            du = (pred.bricks[p].keypoints[k, 0] - tb.keypoints[k, 0]) / cam.width * 100
            dv = (pred.bricks[p].keypoints[k, 1] - tb.keypoints[k, 1]) / cam.height * 100
            kps_sq.append(float((du * du + dv * dv) / 2))

    true_edges = {(int(i), int(j)) for i, j in scene.edges}
    mapped = {(match[i], match[j]) for i, j in pred.edges}
    tp = len({e for e in mapped if e in true_edges})
    n_pred_e, n_true_e = len(set((int(i), int(j)) for i, j in pred.edges)), len(true_edges)
    edge_f1 = 2 * tp / (n_pred_e + n_true_e) if (n_pred_e + n_true_e) else 1.0

    ious = _mask_ious(pred, scene, match)
    keys = ("pos", "rot", "shape", "texture", "correct")
    per_step = {k: (float(np.mean([b[k] for b in bricks])) if T else 1.0) for k in keys}
    return {
        "scene": scene.name or pred.scene, "num_true": T, "num_pred": P, "count_correct": P == T, "match": match,
        "brick": bricks, "step_correct": step_correct, "complete_rate": complete_rate,
        "per_scene_correct": P == T and len(placed) == T, "order_cr": order_cr, "cca": cca,
        "cca_rate": cca / denom if denom else 1.0, "matching": matching,
        "per_step": per_step, "miou": (float(np.mean(ious)) if ious else None) if ious is not None else None,
        "mask_ious": ious, "kps_sq": kps_sq, "kps_mse": float(np.mean(kps_sq)) if kps_sq else None,
        "edges_tp": tp, "edges_pred": n_pred_e, "edges_true": n_true_e, "edge_f1": edge_f1,
        "thresholds": asdict(thr),
    }


# ----------------------------------------------------------------------------- dataset


def evaluate_predictions(preds: list[Prediction], scenes: list[Scene], library: BrickLibrary,
                         thresholds: Thresholds | None = None, matching: str = "position") -> dict:
    """The paper's metrics over a set of scenes.

    Per-scene metrics are means over scenes; per-step metrics (Per-step, Pos, Rot, Shape, Texture Acc)
    are pooled over all true bricks; mIoU over all visible true bricks; Kps MSE over all (brick, view)
    pairs of matched visible bricks; edge F1 from the pooled edge counts. All in percent except
    ``kps_mse`` (normalised coordinates x 100, squared) and ``edge_f1`` (0..1), as in the paper.
    ``miou``/``kps_mse``/``edge_f1`` are None when nothing can be measured (e.g. no masks).
    ``cca`` is the distribution: cca[n] = % of scenes whose first n build steps, and not n + 1, are right;
    ``cca_mean`` its mean (build steps) and ``cca_rate`` the mean of cca / max(true, predicted count) in percent
    (Complete Rate stopping at the first wrong step). ``matching`` names the rule of :func:`match_bricks`.
    """
    if len(preds) != len(scenes):
        raise MetricsInputError(f"{len(preds)} predictions for {len(scenes)} scenes")
    thr = thresholds or Thresholds.for_library(library)
    return aggregate_metrics([per_scene_metrics(p, s, library, thr, matching) for p, s in zip(preds, scenes)], thr,
                             matching)


def aggregate_metrics(rows: list[dict], thresholds: Thresholds, matching: str = "position") -> dict:
    """:func:`evaluate_predictions` from the :func:`per_scene_metrics` rows alone (scored with ``thresholds``).

    The rows hold no images or masks (a few hundred bytes per brick), so a caller that scores scenes one at
    a time and keeps only their rows (``core_model.evaluate``) needs memory flat in the number of scenes.
    """
    thr = thresholds
    n = len(rows)
    other = sorted({r["matching"] for r in rows} - {matching})
    if other:
        raise MetricsInputError(f"matching: rows scored with {other[0]!r} pooled as {matching!r}")

    def mean_pct(key):
        return 100.0 * float(np.mean([r[key] for r in rows])) if n else None

    steps = [b for r in rows for b in r["brick"]]

    def step_pct(key):
        return 100.0 * float(np.mean([b[key] for b in steps])) if steps else None

    ious = [x for r in rows if r["mask_ious"] for x in r["mask_ious"]]
    kps = [x for r in rows for x in r["kps_sq"]]
    tp = sum(r["edges_tp"] for r in rows)
    denom = sum(r["edges_pred"] + r["edges_true"] for r in rows)
    longest = max([r["num_true"] for r in rows] + [r["cca"] for r in rows] + [0])
    hist = np.bincount([r["cca"] for r in rows], minlength=longest + 1) if n else np.zeros(1)
    return {
        "complete_rate": mean_pct("complete_rate"),
        "per_scene_acc": mean_pct("per_scene_correct"),
        "count_acc": mean_pct("count_correct"),
        "order_cr": mean_pct("order_cr"),
        "per_step_acc": step_pct("correct"),
        "pos_acc": step_pct("pos"),
        "rot_acc": step_pct("rot"),
        "shape_acc": step_pct("shape"),
        "texture_acc": step_pct("texture"),
        "miou": 100.0 * float(np.mean(ious)) if ious else None,
        "kps_mse": float(np.mean(kps)) if kps else None,
        "edge_f1": 2 * tp / denom if denom else None,
        "cca": [100.0 * float(c) / n for c in hist] if n else [],
        "cca_mean": float(np.mean([r["cca"] for r in rows])) if n else None,
        "cca_rate": mean_pct("cca_rate"),
        "matching": matching,
        "scenes": n,
        "steps": len(steps),
        "thresholds": asdict(thr),
    }
