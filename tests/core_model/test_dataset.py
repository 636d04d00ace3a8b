"""core_model.dataset.scene_dirs: the one listing of "the scenes of PATH", and its callers agreeing on it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from core_model.dataset import SceneFolderError, load_dataset, save_dataset_index, scene_dirs
from core_model.errors import InputError
from core_model.prediction import PREDICTION_FILE
from core_model.scene import SceneFormatError, save_scene
from core_model.validate import validate_path
from tests.fixtures.scenes import SAMPLES, two_brick_scene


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


# ----------------------------------------------------------------------------- typed input, gaps (issue 15)


def _index(ds: Path, fn) -> None:
    index = json.loads((ds / "dataset.json").read_text())
    fn(index)
    (ds / "dataset.json").write_text(json.dumps(index))


def test_dot_folders_are_no_scenes(tmp_path: Path) -> None:
    """A generate killed inside a scene write leaves save_scene's hidden temporary folder (scene.json inside)."""
    _scenes(tmp_path, ["scene_000000"])
    half = save_scene(two_brick_scene()[0], tmp_path / "half", images=two_brick_scene()[1], masks=two_brick_scene()[2])
    half.rename(tmp_path / ".scene_000001.k2j3h4")
    assert [p.name for p in scene_dirs(tmp_path)] == ["scene_000000"]
    assert load_dataset(tmp_path).scene_names == ["scene_000000"]
    assert validate_path(tmp_path) == []
    (tmp_path / "scene_000000").rename(tmp_path / ".scene_000000.x")  # only temporary folders: no scenes
    with pytest.raises(SceneFolderError, match="no scene.json, dataset.json or scene folders found"):
        scene_dirs(tmp_path)


def test_a_dataset_may_not_list_a_hidden_folder(ds: Path) -> None:
    (ds / "a").rename(ds / ".a")
    _index(ds, lambda d: d["splits"]["test"].__setitem__(0, ".a"))
    with pytest.raises(SceneFormatError, match=r"dataset.json: splits.test\[0\]: '.a' is not a scene folder name"):
        load_dataset(ds)


def test_load_dataset_of_a_scene_folder_says_so(ds: Path) -> None:
    with pytest.raises(SceneFolderError, match="a: is a single scene folder"):
        load_dataset(ds / "a")


DATASET_CASES = {
    "not an object": (lambda d: d.clear() or d.update({"x": 1}), "format", "expected"),
    "version a string": (lambda d: d.__setitem__("version", "1"), "version", "integer from 1"),
    "library not a string": (lambda d: d.__setitem__("library", ["clevr"]), "library", "library name"),
    "library not its scenes'": (lambda d: d.__setitem__("library", "lego"), "library",
                                "is 'lego', but its scene 'b' uses 'clevr'"),
    "splits a list": (lambda d: d.__setitem__("splits", ["a"]), "splits", "object of lists"),
    "a name not a string": (lambda d: d["splits"]["test"].__setitem__(1, 5), "splits.test[1]", "not a scene folder"),
    "a name leaving the dataset": (lambda d: d["splits"]["test"].__setitem__(0, "../a"), "splits.test[0]", "inside"),
    "no scene at all": (lambda d: d.__setitem__("splits", {"train": [], "test": []}), "splits", "lists no scene"),
    "generator a list": (lambda d: d.__setitem__("generator", [1]), "generator", "expected an object"),
    "generator seed negative": (lambda d: d.__setitem__("generator", {"seed": -1}), "generator.seed", "non-negative"),
    "generator parameters a string": (lambda d: d.__setitem__("generator", {"parameters": "abc"}),
                                      "generator.parameters", "an object"),
    "NaN in generator": (lambda d: d.__setitem__("generator", {"parameters": {"area": float("nan")}}),
                         "generator.parameters.area", "NaN"),
    "counts negative": (lambda d: d.__setitem__("counts", {"scenes": -1}), "counts.scenes", "non-negative"),
    "counts a number": (lambda d: d.__setitem__("counts", 3), "counts", "expected an object"),
}


@pytest.mark.parametrize("case", sorted(DATASET_CASES))
def test_each_dataset_field_is_checked_by_type(ds: Path, case: str) -> None:
    edit, field, words = DATASET_CASES[case]
    _index(ds, edit)
    with pytest.raises(SceneFormatError) as err:
        scene_dirs(ds)
    assert "\n" not in str(err.value) and str(ds / "dataset.json") in str(err.value)
    assert any(p.field == field and words in p.message for p in err.value.problems), err.value.problems
    assert any(p.field == field for p in validate_path(ds))


def test_a_dataset_json_that_is_not_utf8_or_not_a_file(ds: Path) -> None:
    f = ds / "dataset.json"
    f.write_bytes(b'{"format": "neural-assembler-dataset", "library": "cl\xe9vr"}')
    with pytest.raises(SceneFormatError, match=r"dataset.json: not UTF-8 text \(byte 53\)"):
        scene_dirs(ds)
    assert [p.message for p in validate_path(ds)] == ["not UTF-8 text (byte 53)"]
    f.unlink()
    f.mkdir()
    with pytest.raises(SceneFormatError, match="dataset.json: is a folder, not a regular file"):
        load_dataset(ds)
    f.rmdir()
    f.symlink_to("/dev/zero")
    with pytest.raises(SceneFormatError, match="dataset.json: is a device, not a regular file"):
        load_dataset(ds)
    f.unlink()
    f.write_text("[" * 100_000)
    with pytest.raises(SceneFormatError, match="dataset.json: invalid JSON: nested too deeply"):
        load_dataset(ds)


def test_validate_reports_a_scene_in_two_splits(ds: Path) -> None:
    _index(ds, lambda d: d["splits"]["train"].append("a"))
    assert scene_dirs(ds, "train") == [ds / "b", ds / "a"]  # loading lets it through; validate says it
    assert [str(p) for p in validate_path(ds)] == [
        f"{ds / 'dataset.json'}: splits.test: scene 'a' is also in split 'train'"]
    _index(ds, lambda d: d["splits"].__setitem__("train", ["b", "b"]))
    assert [str(p) for p in validate_path(ds)] == [f"{ds / 'dataset.json'}: splits.train: scene 'b' is listed twice"]


def test_validate_reports_a_dataset_of_mixed_libraries(ds: Path, tmp_path: Path) -> None:
    lego = load_dataset(SAMPLES / "lego")
    shutil.copytree(SAMPLES / "lego" / lego.scene_names[0], ds / "l")
    _index(ds, lambda d: d["splits"]["test"].append("l"))
    assert [str(p) for p in validate_path(ds)] == [
        f"{ds / 'l' / 'scene.json'}: library: 'lego', but dataset.json uses 'clevr': a dataset holds one library"]
    # a folder of scenes without an index: against the first scene's library
    (ds / "dataset.json").unlink()
    assert [str(p) for p in validate_path(ds)] == [
        f"{ds / 'l' / 'scene.json'}: library: 'lego', but scene 'a' uses 'clevr': a dataset holds one library"]
