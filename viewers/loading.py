"""Open what the user points the inspector at: a scene folder, a dataset folder, or a folder of scene
folders with ``prediction.json`` files beside them.

Every scene becomes a :class:`SceneEntry`; a scene that cannot be read keeps its one-line error in
``entry.error`` instead of stopping the others. Scenes without a ``prediction.json`` are run through
the model (``core_model.checkpoint.load_model``, the bundled checkpoint by default) and the result is
cached beside the scene with ``core_model.prediction.save_prediction``::

    from viewers.loading import open_path
    entries = open_path("sample_scenes/data/clevr")           # list[SceneEntry]
    entries[0].scene, entries[0].prediction, entries[0].notes

Refinement by synthesis (docs/format.md, "The refinement"): a folder written by ``predict --refine`` holds
the refined ``prediction.json`` and the network's ``prediction_network.json``; the entry's ``prediction``
is the refined one and ``network`` the network's. ``open_path(..., refine=...)`` (``demo``) gives each
network prediction a pending refinement instead, run when the inspector first shows the scene
(:meth:`SceneEntry.refine_now`)::

    predictor = model_predictor(refine=RefineParams())   # core_model.sim.synthesis.search.RefineParams
    entries = open_path("sample_scenes/data/clevr", predictor=predictor, refine=predictor.refine, cache=False)
    entries[0].refine_now(); entries[0].network, entries[0].prediction.refinement
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable

from core_model.errors import InputError
from core_model.dataset import SceneFolderError, scene_dirs
from core_model.prediction import (
    DEFAULT_THRESHOLD, PREDICTION_FILE, PREDICTION_NETWORK_FILE, Prediction, PredictionFormatError, load_prediction,
    save_prediction,
)
from core_model.scene import Scene, SceneFormatError, load_scene

Predictor = Callable[[Scene], Prediction]
Refine = Callable[[Scene, Prediction], Prediction]
"""(scene, the network's prediction) -> the prediction refined by synthesis (a new one, with ``refinement``)."""


@dataclass
class SceneEntry:
    """One scene as the inspector shows it.

    Attributes:
        name: scene folder name.
        path: scene folder.
        scene: the loaded scene, or None when it could not be read (see ``error``).
        prediction: the prediction as loaded or computed (the refined one when there is one), or None.
        error: one line naming the file and field when the scene cannot be shown ("" otherwise).
        notes: messages shown in the UI (no ground truth, one view, cached prediction, ...).
        network: the network's own prediction when ``prediction`` is its refinement by synthesis
            (``prediction_network.json``, or the network's prediction that :meth:`refine_now` refined), else None.
        pending: the refinement not yet run (``open_path(..., refine=)``), None when there is none to run.
        refine_seconds: wall time of :meth:`refine_now` (None until it ran).
    """

    name: str
    path: Path
    scene: Scene | None = None
    prediction: Prediction | None = None
    error: str = ""
    notes: list[str] = field(default_factory=list)
    network: Prediction | None = None
    pending: Callable[[], Prediction] | None = None
    refine_seconds: float | None = None

    @property
    def ok(self) -> bool:
        return self.scene is not None and self.prediction is not None and not self.error

    def refine_now(self) -> bool:
        """Run the pending refinement (if any): ``network`` becomes the network's prediction and ``prediction``
        the refined one. A refinement that fails leaves the network's prediction and a note with the reason.
        Returns whether a refinement ran and succeeded. Not cached on disk (``predict --refine`` writes files)."""
        job, self.pending = self.pending, None
        if job is None:
            return False
        t0 = time.perf_counter()
        try:
            refined = job()
        except (ValueError, RuntimeError, ImportError, OSError) as e:
            self.notes.append(f"The refinement by synthesis failed ({type(e).__name__}: {e}): the network alone is shown.")
            return False
        finally:
            self.refine_seconds = time.perf_counter() - t0
        self.network, self.prediction = self.prediction, refined
        return True


class InspectorInputError(InputError):
    """PATH holds nothing the inspector can open; the message names it."""


def find_scene_dirs(path: str | os.PathLike) -> list[Path]:
    """Scene folders under PATH (``core_model.dataset.scene_dirs``): PATH itself, every scene its
    ``dataset.json`` lists (missing ones included: each shows its error), or its sub-folders that hold
    ``scene.json`` or ``prediction.json`` (sorted by name). Nothing to show: :class:`InspectorInputError`."""
    try:
        return scene_dirs(path, predictions=True, missing_ok=True)
    except SceneFolderError as e:
        raise InspectorInputError(str(e)) from None


class ModelPredictor:
    """scene -> Prediction (a :data:`Predictor`): the network and ``core_model.predict.predict_scene``.

    Each checkpoint is loaded once, when first needed (a failure is then the scene's error line); with
    ``load_now`` a given ``checkpoint`` is loaded here, so a bad one raises ``CheckpointError`` (one
    line) before anything is shown or served (``view``, ``export-rerun``). Without ``checkpoint`` the
    bundled one of the scene's library (``core_model.checkpoint.bundled_checkpoint_path``) is used.

    With ``refine`` (``core_model.sim.synthesis.search.RefineParams``) it keeps each prediction's network
    outputs until :meth:`refine` refines it by synthesis the way ``predict --refine`` does
    (``core_model.sim.synthesis.refiner.refined``: the outputs give the candidates to add).
    """

    def __init__(self, checkpoint: str | os.PathLike | None = None, threshold: float = DEFAULT_THRESHOLD, *,
                 load_now: bool = False, refine=None):
        self.checkpoint, self.threshold, self.params = checkpoint, threshold, refine
        self._models: dict = {}
        self._raw: dict[int, tuple] = {}  # id(prediction) -> (prediction, RawOutputs, the model's BrickLibrary)
        self._lock = threading.Lock()  # the inspector refines on a worker thread
        if checkpoint is not None and load_now:
            self._model(checkpoint)

    def _model(self, path):
        from core_model.checkpoint import load_model

        with self._lock:
            if path not in self._models:
                self._models[path] = load_model(path)
            return self._models[path]

    def __call__(self, scene: Scene) -> Prediction:
        from core_model.checkpoint import bundled_checkpoint_path
        from core_model.predict import predict_scene

        model = self._model(self.checkpoint if self.checkpoint is not None else bundled_checkpoint_path(scene.library))
        raw = model.run(scene)
        pred = predict_scene(raw, scene, model.library, self.threshold)
        if self.params is not None:
            with self._lock:
                self._raw[id(pred)] = (pred, raw, model.library)
        return pred

    def refine(self, scene: Scene, pred: Prediction) -> Prediction:
        """``pred`` refined by synthesis (a :data:`Refine`); its network outputs (kept by :meth:`__call__`,
        dropped here) give the candidates, a prediction from elsewhere is refined without any."""
        from core_model.library import load_library
        from core_model.sim.synthesis.refiner import refined  # lazily: the simulator imports PyBullet
        from core_model.sim.synthesis.search import RefineParams

        with self._lock:
            _, raw, library = self._raw.pop(id(pred), (None, None, None))
        return refined(pred, scene, raw, library or load_library(scene.library), self.params or RefineParams())


def model_predictor(checkpoint: str | os.PathLike | None = None, threshold: float = DEFAULT_THRESHOLD, *,
                    load_now: bool = False, refine=None) -> ModelPredictor:
    """:class:`ModelPredictor` (``refine``: RefineParams, to refine its predictions by synthesis)."""
    return ModelPredictor(checkpoint, threshold, load_now=load_now, refine=refine)


def load_entry(folder: Path, predictor: Predictor | None = None, *, cache: bool = True,
               refine: Refine | None = None) -> SceneEntry:
    """Load one scene folder and its prediction (running ``predictor`` when there is none on disk).

    A ``prediction_network.json`` beside ``prediction.json`` becomes ``entry.network``. With ``refine``, a
    network prediction (one without a refinement record) gets a pending refinement (``entry.pending``)."""
    entry = SceneEntry(name=folder.name, path=folder)
    try:
        entry.scene = load_scene(folder)
    except SceneFormatError as e:
        entry.error = str(e)
        return entry
    scene = entry.scene
    if not scene.has_ground_truth:
        entry.notes.append("This scene has no ground truth: metrics, true bricks and error lines are not shown.")
    if scene.num_views == 1:
        entry.notes.append("This scene has a single view: positions come from one ray and the ground plane.")
    if (folder / PREDICTION_FILE).exists():
        try:
            entry.prediction = load_prediction(folder, scene)  # checked against the scene: library, views
            if (folder / PREDICTION_NETWORK_FILE).exists():
                entry.network = load_prediction(folder / PREDICTION_NETWORK_FILE, scene)
        except PredictionFormatError as e:
            entry.error = str(e)
            return entry
        if entry.network is not None and entry.prediction.refinement is None:
            entry.notes.append(f"{folder / PREDICTION_NETWORK_FILE} is ignored: {PREDICTION_FILE} has no refinement "
                               "record (docs/format.md).")
            entry.network = None
        elif entry.network is None and entry.prediction.refinement is not None:
            entry.notes.append(f"{PREDICTION_FILE} is refined by synthesis but {PREDICTION_NETWORK_FILE} is missing: "
                               "the network alone cannot be shown.")
    elif predictor is not None:
        try:
            entry.prediction = predictor(scene)
        except (FileNotFoundError, ValueError, RuntimeError, ImportError) as e:
            entry.error = f"{folder}: the model could not run: {e}"
            return entry
        if cache:
            try:
                save_prediction(entry.prediction, folder)
                entry.notes.append(f"Prediction computed by the model and cached in {folder / PREDICTION_FILE}.")
            except OSError as e:
                entry.notes.append(f"Prediction computed by the model (not cached: {e.strerror}).")
    else:
        entry.error = f"{folder / PREDICTION_FILE}: file not found (and no model given to compute it)"
        return entry
    if refine is not None and entry.network is None and entry.prediction.refinement is None:
        entry.pending = partial(refine, scene, entry.prediction)
    return entry


def open_path(
    path: str | os.PathLike,
    *,
    checkpoint: str | os.PathLike | None = None,
    predictor: Predictor | None = None,
    run_model: bool = True,
    cache: bool = True,
    progress: bool = False,
    refine: Refine | None = None,
) -> list[SceneEntry]:
    """All scenes under PATH as :class:`SceneEntry` objects (broken ones carry their error line).

    ``predictor`` overrides the model (tests pass one built from ground truth); with ``run_model=False``
    scenes without ``prediction.json`` get an error entry instead. ``refine`` gives every network
    prediction a pending refinement by synthesis (:meth:`SceneEntry.refine_now`, run by the inspector).
    """
    folders = find_scene_dirs(path)
    if predictor is None and run_model:
        predictor = model_predictor(checkpoint)
    it = folders
    if progress and len(folders) > 1:
        from tqdm import tqdm

        it = tqdm(folders, desc="loading scenes", unit="scene")
    return [load_entry(f, predictor if run_model or predictor else None, cache=cache, refine=refine) for f in it]


#: The demo's scenes: the bundled CLEVR-Assembly samples.
DEMO_DATA = Path(__file__).resolve().parent.parent / "sample_scenes" / "data" / "clevr"
