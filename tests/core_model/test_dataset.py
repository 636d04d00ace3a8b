"""core_model.dataset.scene_dirs: the one listing of "the scenes of PATH", and its callers agreeing on it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from core_model.dataset import SceneFolderError, load_dataset, save_dataset_index, scene_dirs
from core_model.errors import InputError
from core_model.prediction import PREDICTION_FILE
from core_model.scene import SceneFormatError, save_scene
from core_model.validate import validate_path
from tests.fixtures.scenes import two_brick_scene


def _scenes(root: Path, names) -> list[Path]:
    out = []
    for name in names:
        s, imgs, masks = two_brick_scene()
        out.append(save_scene(s, root / name, images=imgs, masks=masks))
    return out


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    """A dataset ``b`` (train) and ``a``, ``c`` (test), listed in that order."""
    root = tmp_path / "ds"
    _scenes(root, ["a", "b", "c"])
    save_dataset_index(root, library="clevr", splits={"train": ["b"], "test": ["a", "c"]})
    return root


def test_a_scene_folder_is_itself(ds: Path) -> None:
    assert scene_dirs(ds / "a") == [ds / "a"]
    assert scene_dirs(ds / "a", "all") == scene_dirs(ds / "a", "") == [ds / "a"]
    # a file names the folder holding it
    assert scene_dirs(ds / "a" / "scene.json") == [ds / "a"]
    assert validate_path(ds / "a" / "scene.json") == validate_path(ds / "a") == []


def test_a_single_scene_has_no_split(ds: Path) -> None:
    with pytest.raises(SceneFolderError, match=r"a: is a single scene, it has no split 'test'"):
        scene_dirs(ds / "a", "test")


def test_a_dataset_lists_its_index_in_order_and_by_split(ds: Path) -> None:
    assert [p.name for p in scene_dirs(ds)] == ["b", "a", "c"]  # index order, not name order
    assert [p.name for p in scene_dirs(ds, "test")] == ["a", "c"]
    assert [p.name for p in scene_dirs(ds, "train")] == ["b"]
    assert scene_dirs(ds, "all") == scene_dirs(ds, None) == scene_dirs(ds / "dataset.json")
    with pytest.raises(SceneFormatError, match=r"dataset.json: splits: no split named 'val' \(has train, test\)"):
        scene_dirs(ds, "val")


def test_a_folder_of_scenes_lists_sorted_subfolders(tmp_path: Path) -> None:
    _scenes(tmp_path, ["s2", "s10", "s1"])
    (tmp_path / "notes").mkdir()  # a folder without a scene is no scene
    (tmp_path / "readme.txt").write_text("x")
    assert [p.name for p in scene_dirs(tmp_path)] == ["s1", "s10", "s2"]
    ds = load_dataset(tmp_path)  # the same rule: split "all"
    assert ds.splits == {"all": ["s1", "s10", "s2"]} and ds.library == "clevr"
    with pytest.raises(SceneFormatError, match=r"no split named 'test' \(has all\)"):
        scene_dirs(tmp_path, "test")


def test_prediction_only_folders_count_for_the_inspector(tmp_path: Path) -> None:
    _scenes(tmp_path, ["with_scene"])
    only = tmp_path / "only_prediction"
    only.mkdir()
    (only / PREDICTION_FILE).write_text("{}")
    assert [p.name for p in scene_dirs(tmp_path)] == ["with_scene"]
    assert [p.name for p in scene_dirs(tmp_path, predictions=True)] == ["only_prediction", "with_scene"]
    assert scene_dirs(only, predictions=True) == [only]
    with pytest.raises(SceneFolderError, match="no scene.json, dataset.json or scene folders found"):
        scene_dirs(only)


def test_missing_path_and_empty_folder_are_one_clear_line(tmp_path: Path) -> None:
    with pytest.raises(SceneFolderError) as e:
        scene_dirs(tmp_path / "nope")
    assert str(e.value) == f"{tmp_path / 'nope'}: not found"
    assert isinstance(e.value, InputError) and isinstance(e.value, SceneFormatError)
    with pytest.raises(SceneFolderError) as e:
        scene_dirs(tmp_path)
    assert str(e.value) == f"{tmp_path}: no scene.json, dataset.json or scene folders found"
    # load_dataset and validate_path say the same
    with pytest.raises(SceneFolderError, match="no scene.json, dataset.json or scene folders found"):
        load_dataset(tmp_path)
    with pytest.raises(SceneFolderError, match="nope: not found"):
        load_dataset(tmp_path / "nope")
    assert [str(p) for p in validate_path(tmp_path)] == [f"{tmp_path}: no scene.json, dataset.json or scene folders found"]


def test_a_listed_folder_that_is_missing(ds: Path) -> None:
    index = json.loads((ds / "dataset.json").read_text())
    index["splits"]["test"].append("gone")
    (ds / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(SceneFormatError, match=r"dataset.json: splits: scene folder 'gone' not found"):
        scene_dirs(ds)
    assert [p.name for p in scene_dirs(ds, "train")] == ["b"]  # only the asked split must be whole
    assert [p.name for p in scene_dirs(ds, missing_ok=True)] == ["b", "a", "c", "gone"]
    assert load_dataset(ds).missing() == ["gone"]
    assert [str(p) for p in validate_path(ds)] == [f"{ds / 'dataset.json'}: splits: scene folder 'gone' not found"]


def test_every_command_lists_the_same_scenes(ds: Path) -> None:
    """predict/evaluate/train/playback and the inspector all go through scene_dirs."""
    from core_model.data import SceneDataset
    from core_model.config import ModelConfig
    from core_model.sim.playback import PlaybackInputError
    from core_model.sim.playback import scene_dirs as playback_dirs
    from viewers.loading import InspectorInputError, find_scene_dirs

    assert playback_dirs(ds) == scene_dirs(ds)
    assert find_scene_dirs(ds) == scene_dirs(ds)
    cfg = ModelConfig(num_views=2)
    assert SceneDataset(ds, cfg, split="test").paths == scene_dirs(ds, "test")
    with pytest.raises(PlaybackInputError, match="nope: not found"):
        playback_dirs(ds / "nope")
    with pytest.raises(InspectorInputError, match="nope: not found"):
        find_scene_dirs(ds / "nope")
