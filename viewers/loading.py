"""Open what the user points the inspector at: a scene folder, a dataset folder, or a folder of scene
folders with ``prediction.json`` files beside them.

Every scene becomes a :class:`SceneEntry`; a scene that cannot be read keeps its one-line error in
``entry.error`` instead of stopping the others. Scenes without a ``prediction.json`` are run through
the model (``core_model.checkpoint.load_model``, the bundled checkpoint by default) and the result is
cached beside the scene with ``core_model.prediction.save_prediction``::

    from viewers.loading import open_path
    entries = open_path("sample_scenes/data/clevr")           # list[SceneEntry]
    entries[0].scene, entries[0].prediction, entries[0].notes
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from core_model.errors import InputError
from core_model.dataset import SceneFolderError, scene_dirs
from core_model.prediction import (
    DEFAULT_THRESHOLD, PREDICTION_FILE, Prediction, PredictionFormatError, load_prediction, save_prediction,
)
from core_model.scene import Scene, SceneFormatError, load_scene

Predictor = Callable[[Scene], Prediction]


@dataclass
class SceneEntry:
    """One scene as the inspector shows it.

    Attributes:
        name: scene folder name.
        path: scene folder.
        scene: the loaded scene, or None when it could not be read (see ``error``).
        prediction: the prediction as loaded or computed, or None.
        error: one line naming the file and field when the scene cannot be shown ("" otherwise).
        notes: messages shown in the UI (no ground truth, one view, cached prediction, ...).
    """

    name: str
    path: Path
    scene: Scene | None = None
    prediction: Prediction | None = None
    error: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.scene is not None and self.prediction is not None and not self.error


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


def model_predictor(checkpoint: str | os.PathLike | None = None, threshold: float = DEFAULT_THRESHOLD, *,
                    load_now: bool = False) -> Predictor:
    """A function scene -> Prediction that runs the network and ``core_model.predict.predict_scene``.

    Each checkpoint is loaded once, when first needed (a failure is then the scene's error line); with
    ``load_now`` a given ``checkpoint`` is loaded here, so a bad one raises ``CheckpointError`` (one
    line) before anything is shown or served (``view``, ``export-rerun``). Without ``checkpoint`` the
    bundled one of the scene's library (``core_model.checkpoint.bundled_checkpoint_path``) is used.
    """
    state: dict = {}
    if checkpoint is not None and load_now:
        from core_model.checkpoint import load_model

        state[checkpoint] = load_model(checkpoint)

    def predict(scene: Scene) -> Prediction:
        from core_model.checkpoint import bundled_checkpoint_path, load_model
        from core_model.predict import predict_scene

        path = checkpoint if checkpoint is not None else bundled_checkpoint_path(scene.library)
        if path not in state:
            state[path] = load_model(path)
        model = state[path]
        return predict_scene(model.run(scene), scene, model.library, threshold)

    return predict


def load_entry(folder: Path, predictor: Predictor | None = None, *, cache: bool = True) -> SceneEntry:
    """Load one scene folder and its prediction (running ``predictor`` when there is none on disk)."""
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
        except PredictionFormatError as e:
            entry.error = str(e)
            return entry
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
    return entry


def open_path(
    path: str | os.PathLike,
    *,
    checkpoint: str | os.PathLike | None = None,
    predictor: Predictor | None = None,
    run_model: bool = True,
    cache: bool = True,
    progress: bool = False,
) -> list[SceneEntry]:
    """All scenes under PATH as :class:`SceneEntry` objects (broken ones carry their error line).

    ``predictor`` overrides the model (tests pass one built from ground truth); with ``run_model=False``
    scenes without ``prediction.json`` get an error entry instead.
    """
    folders = find_scene_dirs(path)
    if predictor is None and run_model:
        predictor = model_predictor(checkpoint)
    it = folders
    if progress and len(folders) > 1:
        from tqdm import tqdm

        it = tqdm(folders, desc="loading scenes", unit="scene")
    return [load_entry(f, predictor if run_model or predictor else None, cache=cache) for f in it]


#: The demo's scenes: the bundled CLEVR-Assembly samples.
DEMO_DATA = Path(__file__).resolve().parent.parent / "sample_scenes" / "data" / "clevr"
