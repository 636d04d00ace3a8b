"""The inspector's panel contents as pure functions: core_model objects in, markdown (or an image) out.

No server, no state: a test calls them on a scene, its prediction and its :class:`SceneScore`::

    from viewers.inspector.panels import brick_card, brick_table, metrics_markdown, order_markdown
    print(brick_table(pred, score, selected=2))          # the Bricks tab's table
    print(brick_card(2, pred, scene, library, score))    # the selected brick's card

Indices are predicted brick indices (``pred.bricks[i]``); true bricks are named by their index in
``scene.bricks``. Errors are in world units (position) and degrees (rotation), as :mod:`viewers.scoring`
gives them. Every ``score`` may be None (no ground truth): the panels then show what needs no truth.

What synthesis did is read from the refined prediction's ``refinement`` record (docs/format.md): for a
refined prediction from its own ``pred.refinement``, for the network's prediction from the ``refinement``
argument (the refined prediction's record); :func:`refinement_markdown` is the Scene tab's summary.
Record positions are world units, yaws radians (shown in degrees), costs pixels of full disagreement at
the search's working resolution.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from core_model.library import BrickLibrary
from core_model.prediction import Prediction
from core_model.scene import Scene

from ..loading import SceneEntry
from ..overlays import draw_view
from ..scoring import SceneScore
from .state import SYNTHESIS, counterpart

NO_SELECTION = "none"
"""The first option of the brick dropdown."""


def fmt(v) -> str:
    """One table cell: ``-`` for None, yes/no for booleans, 3 decimals for floats."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def top_k(probs: np.ndarray, names: Sequence[str], n: int = 3) -> str:
    """The ``n`` most probable names with their probability, most probable first: ``"cube 0.91, ..."``."""
    p = np.asarray(probs, dtype=np.float64)
    order = np.argsort(-p)[:n]
    return ", ".join(f"{names[i]} {p[i]:.2f}" for i in order if i < len(names))


def empty_prediction() -> Prediction:
    """A prediction with no bricks (what the DAG panel draws when no scene can be shown)."""
    return Prediction(scene="", library="", bricks=[], edge_probs=np.zeros((0, 0)), edges=[], order=[], count=0.0,
                      threshold=0.5)


def brick_label(i: int, pred: Prediction) -> str:
    """``"i: shape texture"``: how brick i is named in the dropdown and the DAG."""
    b = pred.bricks[i]
    return f"{i}: {b.shape} {b.texture}"


def brick_options(pred: Prediction | None) -> list[str]:
    """The brick dropdown: :data:`NO_SELECTION`, then one :func:`brick_label` per predicted brick."""
    return [NO_SELECTION] + ([] if pred is None else [brick_label(i, pred) for i in range(pred.num_bricks)])


def status_line(entry: SceneEntry, index: int, total: int, pred: Prediction | None, extra: str = "") -> str:
    """The header: scene name, its place in the list, and (when shown) views and predicted / true bricks,
    then ``extra`` (the inspector's progress line, e.g. a refinement running)."""
    status = f"**{entry.name}** ({index + 1}/{total})"
    if entry.scene is not None and pred is not None:
        status += f" · {entry.scene.num_views} views · {pred.num_bricks} predicted / {len(entry.scene.bricks)} true bricks"
        status += " · network + synthesis" if pred.refinement is not None else ""
    return status + (f" · {extra}" if extra else "")


def messages(entry: SceneEntry, pred: Prediction | None) -> str:
    """The header's warnings: why the scene cannot be shown, the loader's notes, and each brick with no
    view above ``pred.threshold`` (with the fallback that placed it), one "⚠" paragraph each."""
    msgs = []
    if entry.error:
        msgs.append(f"**Cannot show this scene:** {entry.error}")
    msgs += entry.notes
    if pred is not None and pred.refinement is None:  # a refined brick is placed by the search, not by rays
        for i, b in enumerate(pred.bricks):
            if not any(b.confidence[k] > pred.threshold for k in range(len(b.confidence))):
                msgs.append(f"Brick {i} has no view above the threshold"
                            f"{f' (placed by fallback: {b.fallback})' if b.fallback else ''}.")
    return "\n\n".join(f"⚠ {m}" for m in msgs)


def metrics_markdown(score: SceneScore | None) -> str:
    """The Scene tab's metrics table (``score.metrics``), or a line saying there is no ground truth."""
    if score is None:
        return "**Metrics**: not available (no ground truth)."
    rows = [f"| {k} | {fmt(v)} |" for k, v in score.metrics.items()]
    return "**Metrics (this scene)**\n\n| metric | value |\n|---|---|\n" + "\n".join(rows)


def brick_table(pred: Prediction, score: SceneScore | None, selected: int | None = None,
                refinement: dict | None = None) -> str:
    """The Bricks tab's table: shape, texture, views used, position / rotation error, ✓ / ✗ per brick;
    the ``selected`` index in bold. With a refinement (``pred.refinement``, or ``refinement`` for the
    network's prediction) a "synthesis" column: what synthesis changed (:func:`synthesis_cell`)."""
    rec = pred.refinement or refinement
    head = ("| # | shape | texture | views | pos err | rot err | ok |" + (" synthesis |" if rec else "")
            + "\n|---|---|---|---|---|---|---|" + ("---|" if rec else "") + "\n")
    s = score
    rows = []
    for i, b in enumerate(pred.bricks):
        ok = "" if s is None else ("✓" if s.correct[i] else "✗")
        rows.append(f"| {'**' + str(i) + '**' if i == selected else i} | {b.shape} | {b.texture} | "
                    f"{','.join(map(str, b.views_used)) or '-'} | {fmt(s.position_error[i]) if s else '-'} | "
                    f"{fmt(s.rotation_error_deg[i]) if s else '-'} | {ok} |"
                    + (f" {synthesis_cell(i, pred, rec)} |" if rec else ""))
    return head + "\n".join(rows) if rows else "No bricks predicted."


def _record_of(i: int, pred: Prediction, refinement: dict) -> dict | None:
    """The refinement record of brick i: its own (refined ``pred``) or its refined counterpart's (None:
    removed by synthesis)."""
    k = i if pred.refinement is not None else counterpart(refinement, i, SYNTHESIS)
    recs = refinement.get("bricks", [])
    return recs[k] if k is not None and k < len(recs) else None


def synthesis_cell(i: int, pred: Prediction, refinement: dict) -> str:
    """The table's "synthesis" cell of brick i: "added", "removed", the changed fields, or "-"."""
    r = _record_of(i, pred, refinement)
    return "removed" if r is None else (", ".join(r.get("changed", [])) or "-")


def _xyz(p) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in p) + ")"


def change_text(rec: dict) -> str:
    """What synthesis changed in one refined brick (its record), before → after per changed field: shape,
    texture, position (world units, with the distance moved), yaw (degrees); "unchanged" when nothing."""
    before, after = rec.get("before") or {}, rec.get("after") or {}
    parts = []
    for f in rec.get("changed", []):
        if f in ("shape", "texture"):
            parts.append(f"{f} {before.get(f)} → **{after.get(f)}**")
        elif f == "position":
            d = float(np.linalg.norm(np.subtract(after["position"], before["position"])))
            parts.append(f"position {_xyz(before['position'])} → **{_xyz(after['position'])}** (moved {d:.2f})")
        elif f == "yaw":
            parts.append(f"yaw {np.degrees(before['yaw']):.1f}° → **{np.degrees(after['yaw']):.1f}°**")
    return "; ".join(parts) or "unchanged"


def moves_text(tried: dict) -> str:
    """The candidates the search tried for a brick, per kind of move: ``"height 4, position 24"``."""
    return ", ".join(f"{k} {v}" for k, v in sorted(tried.items())) or "none"


def synthesis_lines(i: int, pred: Prediction, refinement: dict | None = None) -> list[str]:
    """The card's lines on what synthesis did to brick i (``pred``: refined, or the network's with the
    refined prediction's ``refinement``): before → after per changed field, the score gain and the moves
    tried, "added by synthesis", or (network side) the refined brick it became / "removed by synthesis"."""
    rec = pred.refinement or refinement
    if rec is None:
        return []
    r = _record_of(i, pred, rec)
    if pred.refinement is None:  # the network's brick i, seen from the refined result
        if r is None:
            return ["- synthesis: **removed by synthesis** (removing it lowered the cost: no view supports it)"]
        k = counterpart(rec, i, SYNTHESIS)
        return [f"- synthesis: becomes brick {k} of “{SYNTHESIS}”: {change_text(r)}"]
    if r.get("source", -1) < 0:
        lines = ["- synthesis: **added by synthesis** (a query the network did not keep, where pixels stayed "
                 "unexplained)"]
    else:
        lines = [f"- synthesis (network brick {r['source']}): {change_text(r)}"]
    lines.append(f"- score gain: {float(r.get('gain', 0.0)):.1f} (cost it removes from the pixels it covers; "
                 "> 0: it explains them)")
    lines.append(f"- moves tried: {moves_text(r.get('moves_tried', {}))}")
    return lines


def refinement_markdown(refinement: dict | None, *, pending: bool = False, running: bool = False) -> str:
    """The Scene tab's summary of the refinement by synthesis: cost before → after, time, renders, whether
    the result stands, the bricks changed (per field), added and removed (with their network pose).
    ``pending``/``running``: a refinement asked for and queued / running (no record yet); "" when there is none."""
    if refinement is None:
        if running:
            return "**Synthesis**: ⏳ refining (render-and-compare + physics); the network alone is shown meanwhile."
        return "**Synthesis**: ⏳ queued behind the scene being refined now." if pending else ""
    r = refinement
    before, after = float(r.get("score_before", 0.0)), float(r.get("score_after", 0.0))
    rel = f" ({100 * (after - before) / before:+.1f} %)" if before else ""
    stands = {True: "yes", False: "no", None: "not played"}[r.get("stands")]
    lines = [f"**Synthesis**: cost {before:.0f} → {after:.0f}{rel} · {float(r.get('seconds', 0)):.1f} s · "
             f"{int(r.get('renders', 0))} renders · stands: {stands}"]
    recs = r.get("bricks", [])
    kinds: dict[str, int] = {}
    for rec in recs:
        for f in rec.get("changed", []):
            if f != "added":
                kinds[f] = kinds.get(f, 0) + 1
    kept = [rec for rec in recs if rec.get("source", -1) >= 0]
    n_changed = sum(bool(rec.get("changed")) for rec in kept)
    lines.append(f"- changed: {n_changed} of {len(kept)} network bricks kept"
                 + (f" ({', '.join(f'{k} {v}' for k, v in sorted(kinds.items()))})" if kinds else ""))
    added = [f"{k} ({recs[k]['after']['shape']} {recs[k]['after']['texture']})" for k in r.get("added", [])
             if k < len(recs)]
    lines.append("- added by synthesis: " + (", ".join(f"brick {a}" for a in added) or "none"))
    removed = [f"network brick {m['source']} ({m['before']['shape']} {m['before']['texture']} at "
               f"{_xyz(m['before']['position'])})" for m in r.get("removed", [])]
    lines.append("- removed by synthesis: " + (", ".join(removed) or "none"))
    if r.get("fell"):
        lines.append("- fell at their step: " + ", ".join(f"brick {k}" for k in r["fell"]))
    return "\n".join(lines)


def brick_card(i: int | None, pred: Prediction, scene: Scene, library: BrickLibrary,
               score: SceneScore | None, refinement: dict | None = None) -> str:
    """The selected brick's card: predicted vs true shape and texture with the top-3 alternatives, the
    confidence per view (✓ = used), the fallback, the ray residual, the errors and why it is wrong, and
    what synthesis did to it (:func:`synthesis_lines`; ``refinement``: the refined record, for the
    network's prediction)."""
    if i is None:
        return "Select a brick here or click it in 3D."
    s = score
    b = pred.bricks[i]
    t = s.match.get(i) if s else None
    tb = scene.bricks[t] if t is not None else None
    lines = [f"**Brick {i}**" + (f" ↔ true brick {t}" if t is not None else (" (unmatched)" if s else ""))]
    lines.append(f"- shape: **{b.shape}**" + (f" (true: {tb.shape})" if tb else "") + " · top: " +
                 top_k(b.shape_probs, list(library.shapes)))
    lines.append(f"- texture: **{b.texture}**" + (f" (true: {tb.texture})" if tb else "") + " · top: " +
                 top_k(b.texture_probs, list(library.textures)))
    lines.append("- confidence per view: " + ", ".join(
        f"{k}: {b.confidence[k]:.2f}{' ✓' if k in b.views_used else ''}" for k in range(len(b.confidence))))
    if b.fallback:
        lines.append(f"- no confident view pair: placed by fallback **{b.fallback}**")
    lines.append(f"- ray residual: {b.residual:.3f}")
    if s is not None:
        lines.append(f"- position error: {fmt(s.position_error[i])} · rotation error: "
                     f"{fmt(s.rotation_error_deg[i])}° · **{'correct' if s.correct[i] else 'wrong'}**"
                     + (f" ({s.why_wrong[i]})" if s.why_wrong[i] else ""))
    return "\n".join(lines + synthesis_lines(i, pred, refinement))


def order_markdown(pred: Prediction, scene: Scene, score: SceneScore | None) -> str:
    """Under the DAG: the predicted order, the true order written with the matched predicted indices
    (``(t)`` for an unmatched true brick t), and the 1-based step where the assembly first goes wrong."""
    text = "**Predicted order**: " + " → ".join(map(str, pred.order))
    if score is not None:
        text += "\n\n**True order** (as predicted bricks): " + " → ".join(
            str(score.inverse_match.get(t, f"({t})")) for t in scene.order)
        text += ("\n\nThe order is right at every step." if score.first_wrong_step is None
                 else f"\n\nThe assembly first goes wrong at **step {score.first_wrong_step + 1}**.")
    return text


def dataset_table(rows: Sequence[tuple[SceneEntry, SceneScore | None]], current: SceneEntry | None = None) -> str:
    """The Dataset tab's table: per (entry, its score) the correct bricks and ✓ / ✗ for the whole scene;
    the ``current`` entry (the one on screen) in bold."""
    lines = []
    for e, s in rows:
        name = f"**{e.name}**" if e is current else e.name
        if not e.ok:
            lines.append(f"| {name} | broken | - |")
        elif s is None:
            lines.append(f"| {name} | no ground truth | - |")
        else:
            lines.append(f"| {name} | {s.num_correct}/{len(e.scene.bricks)} | {'✓' if s.scene_correct else '✗'} |")
    return ("| scene | correct bricks | scene ok |\n|---|---|---|\n" + "\n".join(lines)
            if lines else "No scenes match the filter.")


def view_overlay(image: np.ndarray, k: int, pred: Prediction, scene: Scene, colors: np.ndarray,
                 selected: int | None = None, *, masks_only: bool = False) -> np.ndarray:
    """View ``k``'s (H, W, 3) uint8 image with the predicted masks in ``colors`` (B, 3), the predicted
    keypoints (filled = view used) and the true ones; ``masks_only`` draws the masks alone (frustums)."""
    mask = pred.masks[k] if pred.masks is not None and k < len(pred.masks) else None
    if masks_only:
        return draw_view(image, pred_mask=mask, colors=colors, highlight=selected)
    kps = np.array([b.keypoints[k] for b in pred.bricks]).reshape(-1, 2)
    conf = np.array([k in b.views_used for b in pred.bricks], bool)
    true_kps = np.array([b.keypoints[k] for b in scene.bricks]).reshape(-1, 2) if scene.bricks else None
    return draw_view(image, pred_mask=mask, pred_keypoints=kps, true_keypoints=true_kps, colors=colors,
                     confident=conf, highlight=selected)
