"""Evaluate on a dataset: predict (or read ``prediction.json`` files), score, print the paper's two tables.

    from core_model.evaluate import evaluate_dataset, format_tables
    result = evaluate_dataset("data/clevr", model=load_model(ckpt), split="test")
    result = evaluate_dataset("data/real", use_predictions=True, threshold=0.7)   # no network
    result = evaluate_dataset("data/clevr", model=lm, num_views=2)             # the first 2 views only
    print(format_tables(result))

The result dict has the keys of :func:`core_model.metrics.evaluate_predictions` plus ``library``,
``split``, ``threshold``, ``source`` ("model" or "predictions"), ``num_views`` and ``views`` (the views
scored, None when scenes differ) and ``per_scene`` (one small dict each).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .dataset import is_dataset_dir, load_dataset, scene_dirs
from .errors import InputError
from .metrics import MATCHING_RULES, Thresholds, aggregate_metrics, per_scene_metrics
from .predict import PredictError, predict_scene, repose, resolve_views, restrict_prediction, scene_views
from .prediction import DEFAULT_THRESHOLD
from .scene import is_scene_dir, load_scene

# The paper's Tables 1 and 2 (per-scene and per-step metrics), copied verbatim; None = "-".
PAPER_PER_SCENE = {
    "LEGO-Assembly": [
        ("LSTM", 27.5, 5.3, 60.3, 35.1),
        ("DETR3D", 25.8, 2.5, 61.5, 63.5),
        ("Ours (w/o consensus)", 43.7, 18.4, 69.0, 64.5),
        ("Ours", 43.9, 22.9, 76.3, 69.4),
    ],
    "CLEVR-Assembly": [
        ("LSTM", 19.7, 8.0, 91.5, 22.6),
        ("DETR3D", 16.8, 4.5, 89.5, 35.3),
        ("Ours (w/o consensus)", 28.6, 6.6, 92.1, 45.5),
        ("Ours (2 views)", 22.0, 4.6, 88.7, 38.6),
        ("Ours (3 views)", 25.7, 9.3, 94.0, 44.5),
        ("Ours", 41.5, 22.5, 95.5, 62.1),
    ],
}
PAPER_PER_STEP = {
    "LEGO-Assembly": [
        ("DETR3D", 41.7, 47.2, 78.2, 87.8, 98.3, None, None, 0.797),
        ("Ours (w/o consensus)", 71.7, 79.0, 87.2, 89.9, 98.3, 76.3, 1.12, 0.829),
        ("Ours", 73.5, 80.4, 88.0, 91.5, 98.3, 78.5, 0.88, 0.820),
    ],
    "CLEVR-Assembly": [
        ("DETR3D", 29.2, 32.4, 75.6, 72.4, 67.0, None, None, 0.734),
        ("Ours (w/o consensus)", 57.2, 67.9, 78.9, 87.1, 88.5, 61.2, 1.2, 0.781),
        ("Ours (2 views)", 56.1, 71.7, 73.0, 80.0, 86.4, 65.4, 2.5, 0.721),
        ("Ours (3 views)", 61.1, 74.6, 77.9, 85.7, 90.7, 67.1, 1.5, 0.772),
        ("Ours", 69.2, 79.1, 84.1, 91.5, 93.8, 71.1, 0.78, 0.840),
    ],
}
PER_SCENE_COLUMNS = [("Complete Rate", "complete_rate"), ("CCA Rate", "cca_rate"), ("Per-scene Acc", "per_scene_acc"),
                     ("Count Acc", "count_acc"), ("Order CR", "order_cr")]
#: Columns this code prints that the paper's tables do not have (its rows show "-" there).
NOT_IN_PAPER = {"cca_rate"}
PER_STEP_COLUMNS = [("Per-Step Acc", "per_step_acc"), ("Pos Acc", "pos_acc"), ("Rot Acc", "rot_acc"),
                    ("Shape Acc", "shape_acc"), ("Texture Acc", "texture_acc"), ("mIoU", "miou"),
                    ("Kps Mse", "kps_mse"), ("F1", "edge_f1")]


class EvaluateError(InputError):
    """The evaluation inputs do not fit together (one line)."""


def _default_split(path: Path, split: str | None) -> str | None:
    if split or is_scene_dir(path) or not is_dataset_dir(path):
        return split
    return "test" if "test" in load_dataset(path).splits else None


def evaluate_dataset(
    data: str | os.PathLike,
    *,
    model=None,
    split: str | None = None,
    threshold: float | None = None,
    use_predictions: bool = False,
    progress: Callable[[Iterable], Iterable] | None = None,
    num_views: int | None = None,
    views: list[int] | None = None,
    matching: str = "position",
    refine=None,
) -> dict:
    """Score a dataset (or one scene folder).

    Args:
        data: dataset folder (``dataset.json``, or a folder of scene folders) or a scene folder.
        model: a loaded model (``core_model.checkpoint.load_model``), unless ``use_predictions``.
        split: which split; default ``test`` when the dataset has one, else every scene.
        threshold: view-confidence threshold. With ``use_predictions`` and a threshold, the stored
            predictions are re-posed at it (``predict.repose``); without one they are scored as stored.
        use_predictions: read each scene's ``prediction.json`` instead of running a model.
        num_views, views: score the first ``num_views`` views, or the views ``views``, of each scene: the
            network sees those alone, poses are triangulated from them and masks and keypoints are scored
            in them only (``predict.scene_views``). Stored predictions are scored on the views they were
            made from (``checkpoint.input_views``, else all) unless a subset of those is given, which
            re-poses them from that subset.
        matching: ``"position"`` or ``"best-case"`` (``metrics.match_bricks``).
        refine: ``RefineParams`` (``core_model.sim.synthesis.search``): score the predictions refined by
            synthesis (the model's outputs give the candidates); the network alone goes under ``network``.
    """
    from .library import load_library
    from .prediction import load_prediction

    path = Path(data)
    split = _default_split(path, split)
    dirs = scene_dirs(path, split)
    if not dirs:
        raise EvaluateError(f"{path}: split {split or 'all'!r} holds no scenes")
    if model is None and not use_predictions:
        raise EvaluateError("give a model (--checkpoint) or evaluate stored predictions (--predictions)")
    if refine is not None and use_predictions:
        raise EvaluateError("--refine refines the network's outputs, so it runs the model: leave out --predictions "
                            "(or score the prediction.json files 'predict --refine' wrote with --predictions alone)")
    if matching not in MATCHING_RULES:
        raise EvaluateError(f"matching: expected one of {', '.join(MATCHING_RULES)}, got {matching!r}")
    library = model.library if model is not None else None
    rows, per_scene, used, net_rows = [], [], [], []
    for d in progress(dirs) if progress else dirs:
        scene = load_scene(d)
        if library is None:
            library = load_library(scene.library)
        if scene.library != library.name:
            raise EvaluateError(f"{d / 'scene.json'}: library: '{scene.library}', expected '{library.name}' "
                                "(one library per evaluation)")
        where = str(d / "scene.json")
        if use_predictions:
            pred, chosen = _stored_prediction(load_prediction(d), scene, num_views, views, d)
            seen = scene_views(scene, chosen)
            pred = restrict_prediction(pred, chosen)
            made_from = pred.checkpoint.get("input_views", list(range(scene.num_views)))
            if threshold is not None or chosen != made_from:
                pred = repose(pred, seen, library, pred.threshold if threshold is None else threshold)
        else:
            chosen = resolve_views(scene.num_views, num_views, views, where=where)
            seen = scene_views(scene, chosen)
            raw = model.run(seen)
            pred = predict_scene(raw, seen, library, DEFAULT_THRESHOLD if threshold is None else threshold)
            if refine is not None:  # lazily: the simulator imports PyBullet
                from .sim.synthesis.refiner import refined

                net_rows.append(per_scene_metrics(pred, seen, library, matching=matching))
                pred = refined(pred, seen, raw, library, refine)
                net_rows[-1]["refine_s"] = pred.timing["refine_s"]
        # Streamed: only the scene's metric row is kept; its images, masks and prediction are dropped here.
        m = per_scene_metrics(pred, seen, library, matching=matching)
        rows.append(m)
        per_scene.append({**_scene_row(m, scene), "views": chosen})
        if chosen not in used:
            used.append(chosen)
        del scene, seen, pred
    result = aggregate_metrics(rows, Thresholds.for_library(library), matching)
    result.update(
        library=library.name, split=split or "all", source="predictions" if use_predictions else "model",
        threshold=threshold if threshold is not None else (None if use_predictions else DEFAULT_THRESHOLD),
        num_views=len(used[0]) if len({len(u) for u in used}) == 1 else None,
        views=used[0] if len(used) == 1 else None, per_scene=per_scene,
        architecture=getattr(getattr(model, "config", None), "architecture", None),  # which network scored
    )
    if refine is not None:  # the same keys for the network alone
        result["network"] = aggregate_metrics(net_rows, Thresholds.for_library(library), matching)
        result["refine_s_median"] = float(np.median([r["refine_s"] for r in net_rows])) if net_rows else None
    return result


def _stored_prediction(pred, scene, num_views, views, folder: Path):
    """(pred, views to score) for a stored prediction: the views it was made from, or a subset of them."""
    made_from = [int(v) for v in pred.checkpoint.get("input_views", range(scene.num_views))]
    where = str(folder / "prediction.json")
    if num_views is None and views is None:
        return pred, made_from
    chosen = resolve_views(scene.num_views, num_views, views, where=str(folder / "scene.json"))
    missing = [v for v in chosen if v not in made_from]
    if missing:
        raise EvaluateError(f"{where}: checkpoint.input_views: made from views {made_from}, so view {missing[0]} "
                            "cannot be scored (predict again with those views)")
    return pred, chosen


def _scene_row(m: dict, scene) -> dict:
    """The small per-scene summary of ``result["per_scene"]`` from a :func:`per_scene_metrics` row (percent)."""
    return {"scene": scene.name, "num_true": m["num_true"], "num_pred": m["num_pred"],
            "complete_rate": 100 * m["complete_rate"], "cca_rate": 100 * m["cca_rate"],
            "per_scene_correct": m["per_scene_correct"],
            "order_cr": 100 * m["order_cr"], "cca": m["cca"], "per_step_acc": 100 * m["per_step"]["correct"]}


# ----------------------------------------------------------------------------- tables


def _fmt(value, key: str) -> str:
    if value is None:
        return "-"
    if key == "edge_f1":
        return f"{value:.3f}"
    if key == "kps_mse":
        return f"{value:.2f}"
    return f"{value:.1f}"


def _table(title: str, columns, ours_label: str, result: dict, paper: dict) -> list[str]:
    names = ["Method"] + [c for c, _ in columns]
    rows = []
    for dataset, entries in paper.items():
        rows.append((f"-- {dataset} (paper) --",))
        for entry in entries:
            values = iter(entry[1:])
            rows.append((entry[0],) + tuple("-" if k in NOT_IN_PAPER else _fmt(next(values), k) for _, k in columns))
    rows.append(("-- this run --",))
    if result.get("network"):  # evaluate --refine: the network alone, then + synthesis
        rows.append((ours_label + ", network alone",) + tuple(_fmt(result["network"].get(k), k) for _, k in columns))
        ours_label += " + synthesis"
    rows.append((ours_label,) + tuple(_fmt(result.get(k), k) for _, k in columns))
    width0 = max(len(names[0]), *(len(r[0]) for r in rows if len(r) > 1))
    widths = [width0] + [max(len(n), 6) for n in names[1:]]
    line = "  ".join(n.rjust(w) if i else n.ljust(w) for i, (n, w) in enumerate(zip(names, widths)))
    out = [title, line, "-" * len(line)]
    for r in rows:
        if len(r) == 1:
            out.append(r[0])
        else:
            out.append("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))))
    return out


def format_tables(result: dict) -> str:
    """The paper's Table 1 (per-scene) and Table 2 (per-step) with this run's row below the paper's rows."""
    views = f", {result['num_views']} views" if result.get("num_views") is not None else ""
    who = "DETR3D" if result.get("architecture") == "detr3d" else "Ours"
    label = f"{who}, this run ({result.get('library', '?')}, {result.get('scenes', 0)} scenes){views}"
    lines = _table("Per-scene metrics (%)", PER_SCENE_COLUMNS, label, result, PAPER_PER_SCENE)
    lines.append("")
    lines += _table("Per-step metrics (%; Kps Mse in (normalised coordinates x 100)^2, F1 in 0..1)",
                    PER_STEP_COLUMNS, label, result, PAPER_PER_STEP)
    cca = result.get("cca") or []
    if cca:
        lines.append("")
        lines.append("CCA (% of scenes with exactly n bricks placed consecutively right from scratch):")
        lines.append("  " + "  ".join(f"{n}:{v:.1f}" for n, v in enumerate(cca)))
    if cca and result.get("cca_mean") is not None:
        lines.append(f"CCA mean {result.get('cca_mean'):.2f} steps; CCA Rate {_fmt(result.get('cca_rate'), 'cca_rate')} % "
                     "= Complete Rate stopping at the first wrong step (Complete Rate keeps walking after it)")
    thr = result.get("thresholds", {})
    if result.get("refine_s_median") is not None:
        lines.append(f"refinement by synthesis: median {result['refine_s_median']:.2f} s per scene")
    lines.append("")
    lines.append(f"thresholds: position {thr.get('position')} units, rotation {thr.get('rotation_deg')} deg; "
                 f"view confidence {result.get('threshold') or 'as stored'}; split {result.get('split')}; "
                 f"source {result.get('source')}; matching {result.get('matching', 'position')}; "
                 f"views {result.get('views') if result.get('views') is not None else 'per scene'}")
    return "\n".join(lines)


__all__ = ["evaluate_dataset", "format_tables", "EvaluateError", "PredictError", "PAPER_PER_SCENE", "PAPER_PER_STEP"]
