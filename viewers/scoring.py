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
    try:
        from core_model.metrics import per_scene_metrics
    except ImportError:  # core_model.metrics not installed yet: the panels say "not available"
        return None

    m = per_scene_metrics(pred, scene, library)
    return from_metrics(m, pred, scene)


def from_metrics(m: dict, pred: Prediction, scene: Scene) -> SceneScore:
    """Re-arrange a ``per_scene_metrics`` result for the panels."""
    raise NotImplementedError
