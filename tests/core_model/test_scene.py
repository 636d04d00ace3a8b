"""The scene format: round trip and every kind of bad input named by file and field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from core_model.dataset import load_dataset, save_dataset_index
from core_model.scene import SceneFormatError, load_scene, save_scene
from core_model.validate import validate_path, validate_scene
from tests.fixtures.scenes import two_brick_scene as make_scene


def _edit(scene_dir: Path, fn) -> None:
    f = scene_dir / "scene.json"
    data = json.loads(f.read_text())
    fn(data)
    f.write_text(json.dumps(data))


def test_round_trip_preserves_every_field(tiny_scene_dir: Path, tmp_path: Path) -> None:
    scene = load_scene(tiny_scene_dir)
    assert scene.num_views == 2 and len(scene.bricks) == 2
    assert scene.edges == [(0, 1)] and scene.order == [0, 1]
    again = save_scene(scene, tmp_path / "copy")
    other = load_scene(again)
    for a, b in zip(scene.cameras, other.cameras):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera)
        assert (a.width, a.height, a.image, a.mask) == (b.width, b.height, b.image, b.mask)
    for a, b in zip(scene.bricks, other.bricks):
        assert (a.shape, a.texture) == (b.shape, b.texture)
        np.testing.assert_allclose(a.position, b.position)
        np.testing.assert_allclose(a.quaternion, b.quaternion)
        np.testing.assert_allclose(a.keypoints, b.keypoints)
        np.testing.assert_array_equal(a.visible_pixels, b.visible_pixels)
        assert a.yaw == pytest.approx(b.yaw)
    np.testing.assert_array_equal(scene.image(1), other.image(1))
    np.testing.assert_array_equal(scene.mask(0), other.mask(0))
    assert other.source == {"generator": "test"}


def test_clevr_field_meanings(tiny_scene_dir: Path) -> None:
    data = json.loads((tiny_scene_dir / "scene.json").read_text())
    b = data["bricks"][1]
    assert b["3d_coords"] == pytest.approx([0.2, 0.0, 1.25])
    assert b["rotation"] == pytest.approx(np.degrees(1.0))  # CLEVR: degrees
    assert len(b["pixel_coords"]) == 2 and len(b["pixel_coords"][0]) == 3  # per view [u, v, depth]
    assert b["pixel_coords"][0][2] > 0


def test_keypoints_are_projections(tiny_scene_dir: Path) -> None:
    scene = load_scene(tiny_scene_dir)
    for b in scene.bricks:
        for k, cam in enumerate(scene.cameras):
            np.testing.assert_allclose(cam.project(b.position)[0, :2], b.keypoints[k], atol=1e-6)


def test_save_is_atomic_and_replaces_whole(tiny_scene_dir: Path, tmp_path: Path) -> None:
    scene = load_scene(tiny_scene_dir)
    target = save_scene(scene, tmp_path / "out")
    (target / "stale.txt").write_text("old")
    save_scene(load_scene(target), target)
    assert not (target / "stale.txt").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary folders left behind"


BAD_CASES = {
    "truncated json": (lambda d: None, "invalid JSON", ""),
    "nan K": (lambda d: d["cameras"][0].__setitem__("K", [[float("nan"), 0, 16], [0, 30, 16], [0, 0, 1]]),
              "NaN", "cameras[0].K"),
    "singular K": (lambda d: d["cameras"][1].__setitem__("K", [[0, 0, 16], [0, 0, 16], [0, 0, 1]]),
                   "singular", "cameras[1].K"),
    "non-rigid extrinsics": (lambda d: d["cameras"][0]["world_from_camera"][0].__setitem__(0, 2.0),
                             "rigid", "cameras[0].world_from_camera"),
    "keypoint count": (lambda d: d["bricks"][0]["pixel_coords"].pop(), "one keypoint per camera",
                       "bricks[0].pixel_coords"),
    "edge to missing brick": (lambda d: d["edges"].append([0, 7]), "missing brick", "edges[1]"),
    "cyclic graph": (lambda d: d["edges"].append([1, 0]), "cycle", "edges"),
    "order violates edge": (lambda d: d.__setitem__("order", [1, 0]), "before brick 0", "order"),
    "unknown shape": (lambda d: d["bricks"][0].__setitem__("shape", "dodecahedron"), "unknown shape",
                      "bricks[0].shape"),
    "unknown texture": (lambda d: d["bricks"][1].__setitem__("texture", "plaid"), "unknown texture",
                        "bricks[1].texture"),
    "non-unit quaternion": (lambda d: d["bricks"][0].__setitem__("quaternion", [2, 0, 0, 0]), "unit norm",
                            "bricks[0].quaternion"),
    "bad version": (lambda d: d.__setitem__("version", "one"), "integer", "version"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_each_bad_input_is_named(tiny_scene_dir: Path, case: str) -> None:
    edit, words, field = BAD_CASES[case]
    if case == "truncated json":
        text = (tiny_scene_dir / "scene.json").read_text()
        (tiny_scene_dir / "scene.json").write_text(text[: len(text) // 2])
    else:
        _edit(tiny_scene_dir, edit)
    with pytest.raises(SceneFormatError) as err:
        load_scene(tiny_scene_dir)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(tiny_scene_dir / "scene.json") in msg
    assert words in msg
    assert err.value.field == field
    problems = validate_scene(tiny_scene_dir)
    assert problems and any(words in str(p) for p in problems)


def test_missing_image_and_wrong_size(tiny_scene_dir: Path) -> None:
    (tiny_scene_dir / "view_1.png").unlink()
    Image.new("RGB", (40, 32)).save(tiny_scene_dir / "mask_0.png")
    problems = [str(p) for p in validate_scene(tiny_scene_dir)]
    assert any("view_1.png" in p and "cameras[1].image" in p and "not found" in p for p in problems)
    assert any("mask_0.png" in p and "40x32" in p and "32x32" in p for p in problems)
    with pytest.raises(SceneFormatError):
        load_scene(tiny_scene_dir)


def test_corrupt_image_is_reported_not_raised(tiny_scene_dir: Path) -> None:
    (tiny_scene_dir / "view_0.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    problems = [str(p) for p in validate_scene(tiny_scene_dir)]
    assert any("view_0.png" in p and "cannot decode" in p for p in problems)


def test_file_names_cannot_escape_the_scene(tiny_scene_dir: Path) -> None:
    _edit(tiny_scene_dir, lambda d: d["cameras"][0].__setitem__("image", "../../etc/passwd"))
    with pytest.raises(SceneFormatError, match="inside the scene folder"):
        load_scene(tiny_scene_dir)


def test_missing_scene_json(tmp_path: Path) -> None:
    with pytest.raises(SceneFormatError, match="scene.json: file not found"):
        load_scene(tmp_path)


def test_dataset_index_and_validation(tmp_path: Path) -> None:
    for name in ("a", "b"):
        s, imgs, masks = make_scene()
        save_scene(s, tmp_path / "ds" / name, images=imgs, masks=masks)
    save_dataset_index(tmp_path / "ds", library="clevr", splits={"train": ["a"], "test": ["b"]},
                       generator={"kind": "test"}, counts={"scenes": 2})
    ds = load_dataset(tmp_path / "ds")
    assert ds.split("train") == ["a"] and len(ds) == 2 and ds.library == "clevr"
    assert [s.name for s in ds] == ["a", "b"]
    assert validate_path(tmp_path / "ds") == []
    _edit(tmp_path / "ds" / "b", lambda d: d["edges"].append([1, 0]))
    problems = validate_path(tmp_path / "ds")
    assert len(problems) == 1 and "b/scene.json" in str(problems[0])
    with pytest.raises(SceneFormatError, match="no split named 'val'"):
        ds.split("val")


def test_malformed_dataset_json(tmp_path: Path) -> None:
    (tmp_path / "dataset.json").write_text("{ not json")
    with pytest.raises(SceneFormatError, match="dataset.json: invalid JSON"):
        load_dataset(tmp_path)


def test_validate_cli(tiny_scene_dir: Path) -> None:
    cli = [sys.executable, "-m", "app.cli", "validate"]
    ok = subprocess.run(cli + [str(tiny_scene_dir)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    _edit(tiny_scene_dir, lambda d: d["bricks"][0].__setitem__("shape", "blob"))
    (tiny_scene_dir / "view_0.png").unlink()
    bad = subprocess.run(cli + [str(tiny_scene_dir)], capture_output=True, text=True)
    assert bad.returncode == 1
    assert "Traceback" not in bad.stdout + bad.stderr
    lines = [ln for ln in bad.stdout.splitlines() if "scene.json" in ln or ".png" in ln]
    assert any("bricks[0].shape" in ln for ln in lines)


# ----------------------------------------------------------------------------- typed input (issue 15)

TYPE_CASES = {
    "shape not a string": (lambda d: d["bricks"][0].__setitem__("shape", ["cube"]), "bricks[0].shape",
                           "expected a shape name"),
    "texture not a string": (lambda d: d["bricks"][1].__setitem__("texture", {"a": 1}), "bricks[1].texture",
                             "expected a texture name"),
    "mask not a name": (lambda d: d["cameras"][0].__setitem__("mask", 5), "cameras[0].mask", "expected a file name"),
    "depth not a name": (lambda d: d["cameras"][1].__setitem__("depth", []), "cameras[1].depth", "expected a file name"),
    "depth scale negative": (lambda d: d["cameras"][0].__setitem__("depth_scale", -1), "cameras[0].depth_scale",
                             "positive number"),
    "width a bool": (lambda d: d["cameras"][0].__setitem__("width", True), "cameras[0].width", "positive integers"),
    "yaw a bool": (lambda d: d["bricks"][0].__setitem__("yaw", False), "bricks[0].yaw", "finite number"),
    "edge of bools": (lambda d: d.__setitem__("edges", [[False, True]]), "edges[0]", "integer brick indices"),
    "negative visible pixels": (lambda d: d["bricks"][0].__setitem__("visible_pixels", [-3, 20]),
                                "bricks[0].visible_pixels", "whole numbers >= 0"),
    "fractional visible pixels": (lambda d: d["bricks"][0].__setitem__("visible_pixels", [2.5, 20]),
                                  "bricks[0].visible_pixels", "whole numbers"),
    "more visible pixels than the image": (lambda d: d["bricks"][1].__setitem__("visible_pixels", [20, 5000]),
                                           "bricks[1].visible_pixels", "view 1: 5000 pixels, more than the image's 1024"),
    "rotation disagrees with yaw": (lambda d: d["bricks"][0].__setitem__("rotation", 90.0), "bricks[0].rotation",
                                    "disagrees with yaw"),
    "index out of place": (lambda d: d["bricks"][1].__setitem__("index", 0), "bricks[1].index", "expected 1"),
    "source not an object": (lambda d: d.__setitem__("source", "abc"), "source", "expected an object"),
    "NaN inside source": (lambda d: d["source"].__setitem__("p", [1, float("nan")]), "source.p[1]", "NaN"),
    "annotation not an object": (lambda d: d.__setitem__("annotation", 5), "annotation", "expected an object"),
    "camera name not a string": (lambda d: d["cameras"][0].__setitem__("name", 3), "cameras[0].name", "string"),
    "bad LEGO grid": (lambda d: d["bricks"][0].__setitem__("grid", [0, 0, 0, 7]), "bricks[0].grid", "quarter_turns"),
}


@pytest.mark.parametrize("case", sorted(TYPE_CASES))
def test_each_field_is_checked_by_type(tiny_scene_dir: Path, case: str) -> None:
    edit, field, words = TYPE_CASES[case]
    _edit(tiny_scene_dir, edit)
    with pytest.raises(SceneFormatError) as err:
        load_scene(tiny_scene_dir)
    assert "\n" not in str(err.value)
    assert any(p.field == field and words in p.message for p in err.value.problems), err.value.problems
    assert any(p.field == field for p in validate_scene(tiny_scene_dir))


def _write(scene_dir: Path, text: str) -> None:
    (scene_dir / "scene.json").write_text(text)


def test_an_integer_too_large_for_a_float_is_named(tiny_scene_dir: Path) -> None:
    text = (tiny_scene_dir / "scene.json").read_text()
    data = json.loads(text)
    yaw = data["bricks"][0]["yaw"]
    for digits in (400, 5000):  # beyond float64; beyond Python's 4300-digit int parsing limit
        _write(tiny_scene_dir, text.replace(f'"yaw": {json.dumps(yaw)}', f'"yaw": {"9" * digits}', 1))
        with pytest.raises(SceneFormatError) as err:
            load_scene(tiny_scene_dir)
        assert err.value.field == "bricks[0].yaw" and "finite number" in str(err.value)
    _write(tiny_scene_dir, text.replace('"width": 32', '"width": -' + "1" * 400, 1))
    assert any(p.field == "cameras[0].width" for p in validate_scene(tiny_scene_dir))


def test_deeply_nested_json_is_one_line(tiny_scene_dir: Path) -> None:
    _write(tiny_scene_dir, "[" * 200_000 + "]" * 200_000)
    with pytest.raises(SceneFormatError, match="scene.json: invalid JSON: nested too deeply"):
        load_scene(tiny_scene_dir)
    # nesting the parser accepts, where an object is expected: the field is named
    _write(tiny_scene_dir, '{"format": "neural-assembler-scene", "version": 1, "library": "clevr", '
           '"cameras": ' + "[" * 500 + "]" * 500 + ', "bricks": []}')
    assert [p.field for p in validate_scene(tiny_scene_dir)] == ["cameras[0]"]


def test_scene_json_must_be_a_regular_file(tiny_scene_dir: Path) -> None:
    f = tiny_scene_dir / "scene.json"
    f.unlink()
    f.mkdir()
    with pytest.raises(SceneFormatError, match="scene.json: is a folder, not a regular file"):
        load_scene(tiny_scene_dir)
    f.rmdir()
    f.symlink_to("/dev/zero")  # read whole, this would fill the memory
    with pytest.raises(SceneFormatError, match="scene.json: is a device, not a regular file"):
        load_scene(tiny_scene_dir)
    assert [p.message for p in validate_scene(tiny_scene_dir)] == ["is a device, not a regular file"]


def test_scene_json_is_read_with_a_size_limit(tiny_scene_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import core_model.io

    monkeypatch.setattr(core_model.io, "MAX_JSON_BYTES", 2**20)
    (tiny_scene_dir / "scene.json").write_text(" " * (2**20 + 1) + "{}")
    with pytest.raises(SceneFormatError, match="scene.json: is 1,048,579 bytes, more than the limit of 1,048,576 bytes"):
        load_scene(tiny_scene_dir)


def test_a_scene_json_that_is_not_utf8(tiny_scene_dir: Path) -> None:
    (tiny_scene_dir / "scene.json").write_bytes(b'{"format": "\xff\xfe"}')
    with pytest.raises(SceneFormatError, match=r"scene.json: not UTF-8 text \(byte 12\)"):
        load_scene(tiny_scene_dir)


@pytest.mark.parametrize("name,field", [("view_1.png", "cameras[1].image"), ("mask_0.png", "cameras[0].mask")])
def test_a_truncated_png_raises_scene_format_error_when_read(tiny_scene_dir: Path, name: str, field: str) -> None:
    """load_scene checks only headers; reading the pixels later names the file and the field, one line."""
    f = tiny_scene_dir / name
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) * 2 // 3])
    scene = load_scene(tiny_scene_dir)  # the header is intact
    with pytest.raises(SceneFormatError) as err:
        scene.image(1) if "view" in name else scene.mask(0)
    assert err.value.field == field and err.value.file == str(f)
    assert "cannot decode image" in str(err.value) and "\n" not in str(err.value)
    assert [p.field for p in validate_scene(tiny_scene_dir)] == [field]


def test_a_corrupt_depth_file_raises_scene_format_error(tiny_scene_dir: Path) -> None:
    scene = load_scene(tiny_scene_dir)
    np.save(tiny_scene_dir / "depth_0.npy", np.ones((32, 32), np.float32))
    scene.cameras[0].depth, scene.cameras[0].depth_scale = "depth_0.npy", 2.0
    assert scene.depth(0).max() == 2.0
    (tiny_scene_dir / "depth_0.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(SceneFormatError, match=r"depth_0.npy: cameras\[0\].depth: cannot read"):
        scene.depth(0)


def test_an_image_that_is_a_device_is_refused(tiny_scene_dir: Path) -> None:
    (tiny_scene_dir / "view_0.png").unlink()
    (tiny_scene_dir / "view_0.png").symlink_to("/dev/zero")
    assert [str(p) for p in validate_scene(tiny_scene_dir)] == [
        f"{tiny_scene_dir / 'view_0.png'}: cameras[0].image: is a device, not a regular file"]


def test_mask_labels_beyond_the_brick_count(tiny_scene_dir: Path) -> None:
    m = np.array(Image.open(tiny_scene_dir / "mask_1.png"))
    m[0, 0] = 3  # brick index 2 of a two-brick scene
    Image.fromarray(m).save(tiny_scene_dir / "mask_1.png")
    assert [str(p) for p in validate_scene(tiny_scene_dir)] == [
        f"{tiny_scene_dir / 'mask_1.png'}: cameras[1].mask: label 3 (brick index + 1) but the scene has 2 bricks"]


def test_scene_format_error_rebuilt_from_a_worker_traceback_is_one_line() -> None:
    """torch's DataLoader re-raises a worker's exception as ``type(err)(message + traceback text)``."""
    text = ("Caught SceneFormatError in DataLoader worker process 0.\nOriginal Traceback (most recent call last):\n"
            '  File "x.py", line 1, in f\ncore_model.scene.SceneFormatError: /d/s/view_0.png: cameras[0].image: '
            "cannot decode image: OSError: image file is truncated\n")
    err = SceneFormatError(text)
    assert str(err) == "/d/s/view_0.png: cameras[0].image: cannot decode image: OSError: image file is truncated"
    assert (err.file, err.field) == ("/d/s/view_0.png", "cameras[0].image")
    assert str(SceneFormatError("just words")) == "just words"
