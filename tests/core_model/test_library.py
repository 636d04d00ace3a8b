"""Brick libraries: the paper's categories, geometry, templates and bad library folders."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from core_model.library import LIBRARIES_DIR, LibraryError, load_library


def test_clevr_library_matches_the_paper() -> None:
    lib = load_library("clevr")
    assert len(lib.shapes) == 6 and len(lib.textures) == 16 and lib.num_categories == 96
    sizes = {n: tuple(round(x, 4) for x in s.size) for n, s in lib.shapes.items()}
    assert sizes["cube"] == (1, 1, 1) and sizes["pillar"] == (1, 1, 2)
    assert sizes["slab"] == (2, 1, 0.5) and sizes["plate"] == (2, 2, 0.5)
    assert sizes["cylinder"] == (1, 1, 1)
    assert sizes["prism"] == (round(math.sqrt(2), 4), round(math.sqrt(2), 4), round(math.sqrt(2) / 2, 4))
    # 8 texture images and their 8 mean colours
    kinds = [t.kind for t in lib.textures.values()]
    assert kinds.count("image") == 8 and kinds.count("color") == 8
    for t in lib.textures.values():
        if t.kind == "image":
            img = t.image()
            flat = lib.textures[t.name.split("_", 1)[1]].image()
            np.testing.assert_allclose(img.reshape(-1, 3).mean(0), flat[0, 0], atol=1.0)


def test_lego_library_has_studs_and_grid_units() -> None:
    lib = load_library("lego")
    assert len(lib.shapes) == 12 and len(lib.textures) == 8 and lib.num_categories == 96
    b = lib.shapes["brick_2x4"]
    assert b.size == pytest.approx((2, 4, 1.2)) and len(b.studs) == 8 and b.symmetry == 2
    assert lib.shapes["plate_1x1"].size == pytest.approx((1, 1, 0.4))
    assert b.mesh.bounds[1, 2] > 0.6  # studs stick out above the body


@pytest.mark.parametrize("name", ["clevr", "lego"])
def test_templates(name: str) -> None:
    lib = load_library(name)
    pts = lib.shape_points()
    assert pts.shape == (len(lib.shapes), 1024, 3) and pts.dtype == np.float32
    for s, p in zip(lib.shapes.values(), pts):
        lo, hi = s.mesh.bounds
        assert np.all(p >= lo - 1e-5) and np.all(p <= hi + 1e-5)
    imgs = lib.texture_images()
    assert imgs.shape == (len(lib.textures), 224, 224, 3) and imgs.dtype == np.uint8
    assert load_library(name) is lib  # cached


def test_symmetry_orders() -> None:
    lib = load_library("clevr")
    assert {n: s.symmetry for n, s in lib.shapes.items()} == {
        "cube": 4, "pillar": 4, "slab": 2, "plate": 4, "cylinder": 0, "prism": 2}


def test_bad_library_folder(tmp_path: Path) -> None:
    with pytest.raises(LibraryError, match="not a bundled library"):
        load_library("nonexistent")
    shutil.copytree(LIBRARIES_DIR / "clevr", tmp_path / "mine")
    spec = json.loads((tmp_path / "mine" / "library.json").read_text())
    del spec["shapes"][0]["size"]
    (tmp_path / "mine" / "library.json").write_text(json.dumps(spec))
    with pytest.raises(LibraryError, match=r"library.json: shapes\[0\]"):
        load_library(tmp_path / "mine")
    (tmp_path / "mine" / "library.json").write_text("{")
    with pytest.raises(LibraryError, match="invalid JSON"):
        load_library(tmp_path / "mine")
