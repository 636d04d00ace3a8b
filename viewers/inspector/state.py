"""What the inspector has on screen for one scene: :class:`Current`.

The prediction shown is always ``core_model.predict.repose`` of the stored one at the slider's threshold,
and its score is :func:`viewers.scoring.score_scene` of that (what ``evaluate`` would score): the viewer
computes nothing itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core_model.library import BrickLibrary, load_library
from core_model.palette import brick_colors
from core_model.prediction import Prediction
from core_model.scene import Scene

from ..loading import SceneEntry
from ..scoring import SceneScore, score_scene


@dataclass
class Current:
    """One shown entry: its scene and library, the stored prediction (``base``), the prediction at the
    current threshold (``pred``) and its score (None without ground truth), the views' images, one colour
    per predicted brick (:func:`core_model.palette.brick_colors`), and the scene nodes drawn for it
    (``nodes``: node name -> viser handle, removed when another entry is shown)."""

    entry: SceneEntry
    scene: Scene
    library: BrickLibrary
    base: Prediction
    pred: Prediction
    score: SceneScore | None
    images: list[np.ndarray]
    colors: np.ndarray
    nodes: dict = field(default_factory=dict)

    @classmethod
    def open(cls, entry: SceneEntry) -> Current:
        """The entry's scene, library, images and stored prediction (not yet reposed: call :meth:`repose`)."""
        scene, base = entry.scene, entry.prediction
        images = [scene.image(k) for k in range(scene.num_views)]
        return cls(entry, scene, load_library(scene.library), base, base, None, images, brick_colors(base.num_bricks))

    def repose(self, threshold: float) -> None:
        """Re-run triangulation and order at view-confidence ``threshold`` and score the result."""
        from core_model.predict import repose

        self.pred = repose(self.base, self.scene, self.library, threshold)
        self.score = score_scene(self.pred, self.scene, self.library)  # None without ground truth

    # ------------------------------------------------------------------ scene nodes

    def add(self, name: str, handle):
        """Keep ``handle`` as node ``name`` (so it is removed with this entry); returns it."""
        self.nodes[name] = handle
        return handle

    def remove(self, prefix: str) -> None:
        """Remove every node whose name starts with ``prefix``."""
        for name in [n for n in self.nodes if n.startswith(prefix)]:
            self.nodes.pop(name).remove()

    def clear(self) -> None:
        """Remove every node of this entry."""
        for h in self.nodes.values():
            h.remove()
        self.nodes.clear()
