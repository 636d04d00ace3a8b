"""The inspector's view of ``core_model.metrics``: one :class:`SceneScore` per (prediction, scene).

Nothing here decides what is correct: matching, per-brick correctness, errors and the first wrong step
are read from ``core_model.metrics.per_scene_metrics``, the function ``evaluate`` scores with, and only
re-arranged for display.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from core_model.library import BrickLibrary
from core_model.prediction import Prediction
from core_model.scene import Scene


@dataclass
class SceneScore:
    """Per-scene metrics plus the per-brick details the panels show (B predicted bricks).

    Attributes:
        metrics: the scalar metrics of this scene, as ``core_model.metrics.per_scene_metrics`` returns them.
        match: predicted brick index -> matched true brick index (unmatched bricks are absent).
        correct: (B,) per predicted brick, correct under the metrics' thresholds.
        why_wrong: (B,) short reason ("" when correct), e.g. "position", "texture", "unmatched".
        position_error: (B,) distance to the matched true centre (world units), None when unmatched.
        rotation_error_deg: (B,) yaw error modulo symmetry (degrees), None when unmatched.
        true_steps: (B,) step of the matched true brick in the true order.
        first_wrong_step: first predicted step (0-based) at which the assembly goes wrong, None if never.
        scene_correct: the whole scene is right (the paper's Per-scene Acc for this scene).
    """

    metrics: dict
    match: dict[int, int]
    correct: list[bool]
    why_wrong: list[str]
    position_error: list[float | None]
    rotation_error_deg: list[float | None]
    true_steps: list[int | None]
    first_wrong_step: int | None
    scene_correct: bool
    inverse_match: dict[int, int] = field(default_factory=dict)
    raw: dict = field(default_factory=dict)  # the per_scene_metrics dict as returned

    @property
    def num_correct(self) -> int:
        return int(sum(bool(c) for c in self.correct))

    @property
    def fraction_correct(self) -> float:
        n = max(len(self.correct), len(self.true_steps), 1)
        return self.num_correct / n


def score_scene(pred: Prediction, scene: Scene, library: BrickLibrary) -> SceneScore | None:
    """Score ``pred`` against ``scene``'s ground truth with ``core_model.metrics`` (None without ground truth)."""
    if not scene.has_ground_truth:
        return None
    from core_model.metrics import per_scene_metrics

    m = per_scene_metrics(pred, scene, library)
    return from_metrics(m, pred, scene)


def from_metrics(m: dict, pred: Prediction, scene: Scene) -> SceneScore:
    """Re-arrange a ``per_scene_metrics`` result (its ``match``, ``brick``, ``step_correct``) for the panels."""
    match = {p: int(t) for p, t in enumerate(m["match"]) if t >= 0}
    correct, why, pos_err, rot_err, steps = [], [], [], [], []
    true_step = {t: s for s, t in enumerate(scene.order)}
    for p in range(len(pred.bricks)):
        t = match.get(p)
        if t is None:
            correct.append(False), why.append("unmatched"), pos_err.append(None), rot_err.append(None)
            steps.append(None)
            continue
        b = m["brick"][t]
        correct.append(bool(b["correct"]))
        why.append(", ".join(k for k in ("pos", "rot", "shape", "texture") if not b[k]).replace("pos", "position")
                   .replace("rot", "rotation"))
        pos_err.append(b["pos_error"])
        rot_err.append(b["rot_error_deg"])
        steps.append(true_step.get(t))
    wrong = [s for s, ok in enumerate(m["step_correct"]) if not ok]
    metrics = {
        "per-scene correct": m["per_scene_correct"], "count correct": m["count_correct"],
        "complete rate": m["complete_rate"], "order CR": m["order_cr"], "CCA (steps)": m["cca"],
        **{f"{k} acc (per step)": v for k, v in m["per_step"].items()},
        "mIoU": m["miou"], "kps MSE": m["kps_mse"], "edge F1": m["edge_f1"],
        "bricks predicted / true": f"{m['num_pred']} / {m['num_true']}",
    }
    return SceneScore(metrics=metrics, match=match, correct=correct, why_wrong=why, position_error=pos_err,
                      rotation_error_deg=rot_err, true_steps=steps, first_wrong_step=wrong[0] if wrong else None,
                      scene_correct=bool(m["per_scene_correct"]), inverse_match={t: p for p, t in match.items()},
                      raw=m)
