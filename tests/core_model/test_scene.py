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
