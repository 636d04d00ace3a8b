"""viewers.loading: scene / dataset / prediction folders, running the model when needed, and caching."""

from __future__ import annotations

import pytest

from core_model.prediction import PREDICTION_FILE, load_prediction
from viewers.loading import InspectorInputError, find_scene_dirs, open_path
from tests.fixtures.rendered import make_scene, noisy_prediction


def test_scene_dataset_and_folder_of_scenes(dataset):
    assert find_scene_dirs(dataset / "scene_000") == [dataset / "scene_000"]
    assert [p.name for p in find_scene_dirs(dataset)] == ["scene_000", "scene_001", "scene_002", "scene_broken"]
    entries = open_path(dataset, run_model=False)
    broken = [e for e in entries if e.name == "scene_broken"][0]
    assert not broken.ok and "scene.json: cameras: expected a non-empty list" in broken.error
    assert all(e.ok for e in entries if e.name != "scene_broken")


def test_missing_path_is_one_clear_error(tmp_path):
    with pytest.raises(InspectorInputError, match="not found"):
        find_scene_dirs(tmp_path / "nope")
    with pytest.raises(InspectorInputError, match="no scene.json"):
        find_scene_dirs(tmp_path)


def test_without_prediction_runs_the_predictor_and_caches(tmp_path):
    s = make_scene(tmp_path / "s", seed=1)
    calls = []

    def predictor(scene):
        calls.append(scene.name)
        return noisy_prediction(scene, seed=1)

    [e] = open_path(s.path, predictor=predictor)
    assert e.ok and calls == ["s"] and (s.path / PREDICTION_FILE).exists()
    assert any("cached" in n for n in e.notes)
    assert len(load_prediction(s.path).bricks) == len(e.prediction.bricks)
    [e2] = open_path(s.path, predictor=predictor)  # second open reads the cache
    assert calls == ["s"] and e2.ok


def test_model_failure_is_a_message_not_a_crash(tmp_path):
    s = make_scene(tmp_path / "s", seed=2)
    [e] = open_path(s.path, checkpoint=tmp_path / "missing.pt")
    assert not e.ok and "the model could not run" in e.error and "missing.pt" in e.error
    [e] = open_path(s.path, run_model=False)
    assert not e.ok and "prediction.json: file not found" in e.error
