"""Inference by synthesis over a dataset: one renderer for many scenes, candidates from the network's outputs.

    from core_model.sim.synthesis.refiner import Refiner
    with Refiner(library) as refiner:                    # RefineParams() unless given
        refined = refiner.refine(pred, scene, raw)       # raw: the scene's RawOutputs (candidates), or None

``core_model.predict.predict_path`` (``predict --refine``) and ``core_model.evaluate`` (``evaluate
--refine``) call it; :func:`~.search.refine_prediction` is the search itself.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from core_model.library import BrickLibrary
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import Scene

from .labels import labeller
from .search import RefineParams, refine_prediction


def candidate_bricks(raw, scene: Scene, library: BrickLibrary, pred: Prediction, k: int) -> list[PredictedBrick]:
    """The network's next ``k`` queries by existence that ``pred`` did not keep, posed the way
    :func:`core_model.predict.predict_scene` poses every brick (``raw``: the scene's RawOutputs)."""
    from core_model.predict import predict_scene

    n = int(np.asarray(raw.exist).reshape(-1).shape[0])
    extra = min(k, n - len(pred.bricks))
    if extra <= 0:
        return []
    # their masks are not needed (the search reads the prediction's): label maps of them all are not made
    more = predict_scene(dataclasses.replace(raw, count=float(len(pred.bricks) + extra), masks=None), scene, library,
                         pred.threshold)
    kept = {b.query for b in pred.bricks}
    return [b for b in more.bricks if b.query not in kept][:extra]


def prepare(library: BrickLibrary, labels) -> None:
    """What every search of ``library`` reads and the process keeps, worked out once ahead of the first scene
    (about 0.2 s on LEGO, which that scene would otherwise pay): the shapes' parts (the scorer's rasterizer,
    ``labels``' families), the texture palettes (:mod:`.evidence`) and template statistics (:mod:`.score`)."""
    from .evidence import texture_palettes
    from .parts import shape_parts
    from .score import template_energy, template_features

    for shape in library.shapes.values():
        shape_parts(shape)
    labels.prepare()
    texture_palettes(library)
    for t in library.textures.values():  # kept for the process by their lru caches
        template_features(str(t.image_path))
        template_energy(str(t.image_path), 0)


class Refiner:
    """Refines predictions of one library with one renderer of the results (PyBullet's, in its own DIRECT
    client) and one labeller of the hypotheses (:mod:`.labels`, its layer cache shared by the scenes)."""

    def __init__(self, library: BrickLibrary, params: RefineParams | None = None):
        from ..render import PyBulletRenderer

        self.library = library
        self.params = params or RefineParams()
        self.renderer = PyBulletRenderer(library)
        self.labeller = labeller(library, self.params.labels)  # one layer cache for every scene
        prepare(library, self.labeller)

    def refine(self, pred: Prediction, scene: Scene, raw=None) -> Prediction:
        """The refined prediction (``raw``, the network's outputs for ``scene``, gives the candidates)."""
        cands = candidate_bricks(raw, scene, self.library, pred, self.params.candidates) if raw is not None else []
        return refine_prediction(pred, scene, self.library, params=self.params, candidates=cands,
                                 renderer=self.renderer, labeller=self.labeller)

    def close(self) -> None:
        self.renderer.close()
        self.labeller.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def __enter__(self) -> "Refiner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()



_REFINERS: dict[tuple, Refiner] = {}


def refined(pred: Prediction, scene: Scene, raw, library: BrickLibrary, params: RefineParams) -> Prediction:
    """``Refiner(library, params).refine(pred, scene, raw)`` with one refiner kept per library and params
    for the process (``predict_path`` calls it scene after scene)."""
    key = (library.name, id(library), params)
    if key not in _REFINERS:
        _REFINERS.clear()
        _REFINERS[key] = Refiner(library, params)
    return _REFINERS[key].refine(pred, scene, raw)
