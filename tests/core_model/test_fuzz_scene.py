"""Fuzz of scene.json and dataset.json (issue 15): each field replaced by a value of the wrong type, size or sign.

The base is a one-scene dataset made from the bundled CLEVR sample ``scene_000000`` (split ``test``), with
the ``prediction.json`` that ``predict`` writes. For every field and every value of :data:`BAD`, the field is
replaced in a copy and the commands that read the file run in-process (``app.cli.main``):

* ``validate`` reports the problem (exit 1, "file: field: what" lines on stdout, nothing on stderr), unless
  the pair is in :data:`ACCEPTED`, each with the reason why it is a valid file;
* each other command that reads the file (predict, evaluate, evaluate --predictions, stats, export-rerun,
  playback --sequence truth, train with a tiny budget) ends with exactly one line on stderr naming a file
  of the dataset (the mutated one, or the file a mutated name points to), a non-zero exit code, no traceback and no warning. Running all of them on every pair takes about
  two minutes on two busy cores, so each pair runs :data:`PER_PAIR` of them, chosen round-robin
  (deterministic): every command meets every field.
"""

from __future__ import annotations

import json
import re
import shutil
import warnings
from pathlib import Path

import pytest

from app.cli import main
from tests.fixtures.scenes import SAMPLES

SCENE = "scene_000000"

RAW = {"1e309": "1e309", "huge int": "9" * 400}
"""Values written as raw JSON text: a float beyond float64 (parsed as inf) and an integer of 400 digits."""
BAD = {"None": None, "abc": "abc", "[]": [], "{}": {}, "-1": -1, "1e309": "@@1e309@@", "huge int": "@@huge int@@",
       "nested": [[[[[1]]]]], "NaN": float("nan")}

SCENE_FIELDS = [
    "format", "version", "library", "cameras", "bricks", "edges", "order", "source",
    "cameras[0]", "cameras[0].name", "cameras[0].width", "cameras[0].height", "cameras[0].K", "cameras[0].K[0][0]",
    "cameras[0].world_from_camera", "cameras[0].world_from_camera[0][3]", "cameras[0].image", "cameras[0].mask",
    "bricks[0]", "bricks[0].index", "bricks[0].shape", "bricks[0].texture", "bricks[0].3d_coords",
    "bricks[0].3d_coords[2]", "bricks[0].quaternion", "bricks[0].yaw", "bricks[0].rotation", "bricks[0].pixel_coords",
    "bricks[0].pixel_coords[1][0]", "bricks[0].visible_pixels", "bricks[0].visible_pixels[0]",
    "bricks[0].visible_fraction", "bricks[0].visible_fraction[0]", "edges[0]", "edges[0][1]", "order[0]", "source.seed",
]
DATASET_FIELDS = [
    "format", "version", "library", "splits", "splits.test", "splits.test[0]", "generator", "generator.kind",
    "generator.seed", "generator.count", "generator.shard", "generator.parameters", "generator.split_fractions",
    "generator.short_of_min_bricks", "counts", "counts.scenes",
]

_FREE = "a free-form field: any JSON without NaN or infinity"
ACCEPTED = {
    ("scene.json", "edges", "[]"): "a scene without support edges (support is not cross-checked with the poses)",
    ("scene.json", "source", "{}"): _FREE,
    ("scene.json", "cameras[0].name", "abc"): "any string names a camera",
    ("scene.json", "cameras[0].mask", "None"): "masks are optional (a capture has none)",
    **{("scene.json", "source.seed", v): _FREE for v in ("None", "abc", "[]", "{}", "-1", "nested")},
    ("dataset.json", "generator", "{}"): "the generator's settings are optional (an annotated dataset has none)",
    ("dataset.json", "generator.kind", "abc"): "any string names the generator",
    ("dataset.json", "generator.shard", "abc"): "any string describes the shard",
    ("dataset.json", "generator.parameters", "{}"): _FREE,
    ("dataset.json", "generator.split_fractions", "[]"): "no fractions recorded",
    ("dataset.json", "counts", "{}"): "the counts are a summary, optional",
}


def _commands(root: Path, out: Path) -> dict[str, list[str]]:
    d = str(root)
    return {
        "predict": ["predict", d, "--no-progress"],
        "evaluate": ["evaluate", "--data", d, "--no-progress"],
        "evaluate --predictions": ["evaluate", "--data", d, "--predictions", "--no-progress"],
        "stats": ["stats", d],
        "export-rerun": ["export-rerun", d, "-o", str(out / "out.rrd")],
        "playback": ["playback", d, "--sequence", "truth", "--out", str(out / "report.json")],
        "train": ["train", "--data", d, "--config", "tiny", "--epochs", "1", "--batch-size", "1", "--max-val-scenes",
                  "1", "--device", "cpu", "--no-progress", "--out", str(out / "run")],
    }


COMMANDS = list(_commands(Path("."), Path(".")))
PER_PAIR = 3
NAMES_ANOTHER_FILE = {("scene.json", "library", "predict"), ("scene.json", "library", "evaluate")}
"""Runs whose one line rightly names another file: with an unknown library in scene.json, predict and evaluate
first look for the bundled checkpoint of that library and name the ``<library>_small.pt`` they lack."""


def _setpath(data, path: str, value) -> None:
    keys = re.findall(r"[^.\[\]]+", path)
    for k in keys[:-1]:
        data = data[int(k)] if isinstance(data, list) else data[k]
    if isinstance(data, list):
        data[int(keys[-1])] = value
    else:
        data[keys[-1]] = value


def _dump(data) -> str:
    text = json.dumps(data)
    for name, raw in RAW.items():
        text = text.replace(f'"@@{name}@@"', raw)
    return text


def _run(argv: list[str], capsys) -> tuple[int, str, str, list[str]]:
    """(exit code, stdout, stderr, warnings) of one in-process run of the CLI."""
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err, [f"{w.category.__name__}: {w.message}" for w in caught]


@pytest.fixture(scope="module", autouse=True)
def model_loaded_once():
    """The bundled checkpoint loads once for the module (0.1-0.2 s a time otherwise, most of the fuzz's time):
    what this fuzz feeds is scene.json and dataset.json; broken checkpoints are test_bad_checkpoint's."""
    import functools

    import core_model.checkpoint as checkpoint

    original = checkpoint.load_model
    checkpoint.load_model = functools.lru_cache(maxsize=4)(original)
    yield
    checkpoint.load_model = original


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A one-scene dataset (split ``test``) with the scene's prediction.json."""
    root = tmp_path_factory.mktemp("fuzz_base") / "ds"
    root.mkdir()
    shutil.copytree(SAMPLES / "clevr" / SCENE, root / SCENE)
    index = json.loads((SAMPLES / "clevr" / "dataset.json").read_text())
    index["splits"], index["counts"] = {"test": [SCENE]}, {"scenes": 1, "test": 1}
    (root / "dataset.json").write_text(json.dumps(index))
    assert main(["predict", str(root), "--no-progress"]) == 0
    return root


def _fuzz(base: Path, tmp_path: Path, capsys, file: str, field: str, first: int) -> None:
    root = tmp_path / "ds"
    shutil.copytree(base, root)
    target = root / SCENE / "scene.json" if file == "scene.json" else root / "dataset.json"
    original = target.read_text()
    commands = _commands(root, tmp_path)
    for i, (name, value) in enumerate(BAD.items()):
        data = json.loads(original)
        _setpath(data, field, value)
        target.write_text(_dump(data))
        what = f"{file} {field} = {name}"
        code, out, err, caught = _run(["validate", str(root)], capsys)
        assert "Traceback" not in out + err and not err and not caught, (what, err, caught)
        if (file, field, name) in ACCEPTED:
            assert code == 0, (what, out)
            continue
        assert code == 1, (what, out)
        assert out.startswith(f"{root}/") and ": " in out.splitlines()[0], (what, out)  # "file: field: what"
        picked = [COMMANDS[(first + i * PER_PAIR + j) % len(COMMANDS)] for j in range(PER_PAIR)]
        for cmd in picked:
            code, out, err, caught = _run(commands[cmd], capsys)
            lines = [ln for ln in err.splitlines() if ln.strip() and "%|" not in ln]  # tqdm bars aside
            assert code != 0, (what, cmd, out[-300:])
            assert "Traceback" not in err and len(lines) == 1, (what, cmd, lines)
            assert lines[0].startswith(f"neural-assembler {commands[cmd][0]}: error: "), (what, cmd, lines)
            assert f"{root}/" in lines[0] or (file, field, cmd) in NAMES_ANOTHER_FILE, (what, cmd, lines)
            assert not caught, (what, cmd, caught)
        target.write_text(original)


@pytest.mark.parametrize("field", SCENE_FIELDS)
def test_fuzz_scene_json(base: Path, tmp_path: Path, capsys, field: str) -> None:
    _fuzz(base, tmp_path, capsys, "scene.json", field, SCENE_FIELDS.index(field))


@pytest.mark.parametrize("field", DATASET_FIELDS)
def test_fuzz_dataset_json(base: Path, tmp_path: Path, capsys, field: str) -> None:
    _fuzz(base, tmp_path, capsys, "dataset.json", field, DATASET_FIELDS.index(field))


def test_every_command_meets_every_field() -> None:
    """The round-robin sample covers each command for each field (so no command is left out of a field)."""
    for fields in (SCENE_FIELDS, DATASET_FIELDS):
        for first in range(len(fields)):
            met = {COMMANDS[(first + i * PER_PAIR + j) % len(COMMANDS)] for i in range(len(BAD)) for j in range(PER_PAIR)}
            assert met == set(COMMANDS)


@pytest.mark.parametrize("name", ["view_0.png", "mask_1.png"])
def test_a_truncated_png_is_one_line_in_every_command_that_reads_it(base: Path, tmp_path: Path, capsys,
                                                                    name: str) -> None:
    """validate rejects it; predict, evaluate, export-rerun and train, which decode it, say the same in one line."""
    root = tmp_path / "ds"
    shutil.copytree(base, root)
    for p in (root / SCENE).glob("prediction.json"):
        p.unlink()  # export-rerun then runs the model, so it reads the views
    f = root / SCENE / name
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])
    code, out, _, _ = _run(["validate", str(root)], capsys)
    assert code == 1 and f"{f}: cameras[" in out and "cannot decode image" in out
    commands = _commands(root, tmp_path)
    readers = ["predict", "evaluate", "export-rerun", "train"] if name.startswith("view") else ["evaluate", "train"]
    runs = [commands[cmd] for cmd in readers]
    if name.startswith("view"):  # a DataLoader worker re-raises the error as type(err)(text): still one line
        runs.append(commands["train"] + ["--workers", "1"])
    for cmd in runs:
        code, out, err, _ = _run(cmd, capsys)
        lines = [ln for ln in err.splitlines() if ln.strip() and "%|" not in ln]
        assert code == 2 and len(lines) == 1 and "Traceback" not in err, (cmd, lines)
        assert f"{f}: cameras[" in lines[0] and "cannot decode image" in lines[0], (cmd, lines)


def test_a_killed_generate_leaves_no_scene_behind(base: Path, tmp_path: Path, capsys) -> None:
    """save_scene's temporary folder (scene.json written, images not yet) is no scene to any command."""
    root = tmp_path / "scenes"  # a folder of scenes: generate writes dataset.json only at its end
    shutil.copytree(base / SCENE, root / SCENE)
    half = root / ".scene_000001.k3j2h1"
    half.mkdir()
    shutil.copy(base / SCENE / "scene.json", half / "scene.json")
    code, out, _, _ = _run(["validate", str(root)], capsys)
    assert code == 0 and out.strip() == f"{root}: valid"
    code, out, _, _ = _run(["stats", str(root)], capsys)
    assert code == 0 and out.startswith("1 scenes")
    code, out, _, _ = _run(["playback", str(root), "--sequence", "truth", "--out", str(tmp_path / "r.json")], capsys)
    assert code == 0 and json.loads((tmp_path / "r.json").read_text())["summary"]["scenes"] == 1
