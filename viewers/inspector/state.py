"""What the inspector has on screen for one scene: :class:`Current`, and which of its predictions.

A scene may have two predictions (:data:`VARIANTS`): the network alone and the network + synthesis (its
refinement by render-and-compare and physics, ``core_model.sim.synthesis``). The network's prediction
shown is ``core_model.predict.repose`` of the stored one at the slider's threshold; a refined one is
shown as stored (repose would re-triangulate it from the network's confidences and undo the search), as
``evaluate --predictions`` scores it. Either way its score is :func:`viewers.scoring.score_scene` of what
is shown (what ``evaluate`` would score): the viewer computes nothing itself.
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

NETWORK = "network alone"
SYNTHESIS = "+ synthesis"
VARIANTS = (NETWORK, SYNTHESIS)
"""The Scene tab's "Prediction" toggle: the network's own prediction, or its refinement by synthesis."""


def variant_of(pred: Prediction) -> str:
    """:data:`SYNTHESIS` for a prediction with a refinement record, else :data:`NETWORK`."""
    return SYNTHESIS if pred.refinement is not None else NETWORK


def variants(entry: SceneEntry) -> tuple[str, ...]:
    """The variants entry can show: both when it holds the network's prediction beside the refined one
    (or a refinement is pending, shown as the network alone until it has run), else the one it has."""
    if entry.network is not None:
        return VARIANTS
    if entry.pending is not None:
        return (NETWORK,)
    return (variant_of(entry.prediction),)


def variant_prediction(entry: SceneEntry, wanted: str) -> Prediction:
    """The entry's prediction of variant ``wanted``, or the one it has when it lacks that variant."""
    return entry.network if wanted == NETWORK and entry.network is not None else entry.prediction


def counterpart(refinement: dict | None, index: int | None, to: str) -> int | None:
    """Brick ``index`` of one variant as a brick of variant ``to`` (through ``refinement["bricks"][k]["source"]``):
    network brick i -> the refined brick whose source is i (None when synthesis removed it); refined brick k
    -> its source (None for a brick synthesis added). Without a record the index is kept."""
    if index is None or refinement is None:
        return index
    recs = refinement.get("bricks", [])
    if to == SYNTHESIS:
        return next((k for k, r in enumerate(recs) if r.get("source") == index), None)
    src = recs[index].get("source", -1) if index < len(recs) else -1
    return src if src >= 0 else None


def prediction_colors(pred: Prediction) -> np.ndarray:
    """(B, 3) uint8 colour per brick of ``pred`` (:func:`core_model.palette.brick_colors`). A refined brick
    takes the colour of its network brick (``source``), so a brick keeps its colour across the toggle; an
    added one the next colour after the network's bricks (added and removed counted)."""
    rec = pred.refinement
    if rec is None or len(rec.get("bricks", [])) != pred.num_bricks:
        return brick_colors(pred.num_bricks)
    sources = [int(r.get("source", -1)) for r in rec["bricks"]]
    n_net = 1 + max(sources + [int(r.get("source", -1)) for r in rec.get("removed", [])], default=-1)
    palette = brick_colors(n_net + sources.count(-1))
    added = iter(range(n_net, len(palette)))
    return palette[[s if s >= 0 else next(added) for s in sources]].reshape(-1, 3)


@dataclass
class Current:
    """One shown entry: its scene and library, the stored prediction of the variant shown (``base``,
    :func:`variant_prediction`), the prediction shown (``pred``: reposed at the threshold, or as stored when
    refined) and its score (None without ground truth), the views' images, one colour per predicted brick
    (:func:`prediction_colors`), and the scene nodes drawn for it (``nodes``: node name -> viser handle,
    removed when another entry is shown)."""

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
    def open(cls, entry: SceneEntry, variant: str = SYNTHESIS) -> Current:
        """The entry's scene, library, images and its prediction of ``variant`` (or the one it has; not yet
        reposed: call :meth:`repose`)."""
        scene, base = entry.scene, variant_prediction(entry, variant)
        images = [scene.image(k) for k in range(scene.num_views)]
        return cls(entry, scene, load_library(scene.library), base, base, None, images, prediction_colors(base))

    @property
    def variant(self) -> str:
        """The variant on screen (:func:`variant_of` the stored prediction shown)."""
        return variant_of(self.base)

    def use(self, variant: str) -> None:
        """Switch to the entry's prediction of ``variant`` (call :meth:`repose` next)."""
        self.base = self.pred = variant_prediction(self.entry, variant)
        self.colors = prediction_colors(self.base)

    def repose(self, threshold: float) -> None:
        """Re-run triangulation and order at view-confidence ``threshold`` (a refined prediction is kept as
        stored) and score the result."""
        from core_model.predict import repose

        refined = self.base.refinement is not None
        self.pred = self.base if refined else repose(self.base, self.scene, self.library, threshold)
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
