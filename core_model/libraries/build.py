"""Rebuild the bundled libraries' files: ``library.json``, procedural texture PNGs and ``points.npy``.

Run ``python -m core_model.libraries.build``. The output is deterministic and is committed, so
nothing is generated at run time. Shape geometry follows the paper's appendix (CLEVR) and common
LEGO bricks and plates (LEGO).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core_model.io import atomic_write_json, write_png
from core_model.library import TEXTURE_SIZE, build_shape_mesh, sample_points

HERE = Path(__file__).resolve().parent
S2 = math.sqrt(2.0)

CLEVR_SHAPES = [
    {"name": "cube", "kind": "box", "size": [1.0, 1.0, 1.0], "symmetry": 4},
    {"name": "pillar", "kind": "box", "size": [1.0, 1.0, 2.0], "symmetry": 4},
    {"name": "slab", "kind": "box", "size": [2.0, 1.0, 0.5], "symmetry": 2},
    {"name": "plate", "kind": "box", "size": [2.0, 2.0, 0.5], "symmetry": 4},
    {"name": "cylinder", "kind": "cylinder", "radius": 0.5, "height": 1.0, "symmetry": 0},
    {"name": "prism", "kind": "prism", "length": S2, "base": S2, "height": S2 / 2, "symmetry": 2},
]

CLEVR_COLOURS = {
    "gray": (0.50, 0.50, 0.50),
    "red": (0.68, 0.16, 0.14),
    "blue": (0.16, 0.29, 0.84),
    "green": (0.11, 0.41, 0.08),
    "brown": (0.51, 0.29, 0.10),
    "purple": (0.50, 0.15, 0.75),
    "cyan": (0.16, 0.81, 0.82),
    "yellow": (1.00, 0.93, 0.20),
}
PATTERNS = ["stripes", "checker", "dots", "grid", "waves", "noise", "marble", "bricks"]

LEGO_SHAPES = [
    ("brick_1x1", 1, 1, 3), ("brick_1x2", 1, 2, 3), ("brick_1x4", 1, 4, 3),
    ("brick_2x2", 2, 2, 3), ("brick_2x3", 2, 3, 3), ("brick_2x4", 2, 4, 3),
    ("plate_1x1", 1, 1, 1), ("plate_1x2", 1, 2, 1), ("plate_1x4", 1, 4, 1),
    ("plate_2x2", 2, 2, 1), ("plate_2x3", 2, 3, 1), ("plate_2x4", 2, 4, 1),
]
LEGO_COLOURS = {
    "red": (0.79, 0.10, 0.04), "blue": (0.05, 0.34, 0.66), "yellow": (0.98, 0.78, 0.04),
    "green": (0.14, 0.48, 0.24), "white": (0.95, 0.95, 0.93), "black": (0.11, 0.12, 0.13),
    "orange": (0.85, 0.42, 0.05), "gray": (0.63, 0.65, 0.64),
}


def pattern_image(pattern: str, colour: tuple[float, float, float], seed: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A procedural (size, size, 3) uint8 texture: ``pattern`` modulating ``colour``."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    if pattern == "stripes":
        t = (np.sin(2 * np.pi * 8 * (x + y) / 2) > 0).astype(float)
    elif pattern == "checker":
        t = ((np.floor(x * 8) + np.floor(y * 8)) % 2).astype(float)
    elif pattern == "dots":
        t = ((((x * 7) % 1 - 0.5) ** 2 + ((y * 7) % 1 - 0.5) ** 2) < 0.08).astype(float)
    elif pattern == "grid":
        t = (((x * 10) % 1 < 0.15) | ((y * 10) % 1 < 0.15)).astype(float)
    elif pattern == "waves":
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (6 * y + 0.8 * np.sin(2 * np.pi * 3 * x)))
    elif pattern == "noise":
        coarse = rng.random((14, 14))
        t = np.kron(coarse, np.ones((size // 14, size // 14)))
    elif pattern == "marble":
        n = np.kron(rng.random((8, 8)), np.ones((size // 8, size // 8)))
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (4 * x + 2.5 * n))
    elif pattern == "bricks":
        row = np.floor(y * 8)
        xs = x * 4 + 0.5 * (row % 2)
        t = 1.0 - (((y * 8) % 1 < 0.12) | ((xs % 1) < 0.06)).astype(float)
    else:
        raise KeyError(pattern)
    base = np.array(colour)[None, None, :]
    img = base * (0.45 + 0.55 * t[..., None])
    img = img + 0.04 * rng.standard_normal(img.shape)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def flat_image(colour, size: int = TEXTURE_SIZE) -> np.ndarray:
    return np.tile((np.array(colour) * 255).round().astype(np.uint8), (size, size, 1))


def _write_points(folder: Path, shapes: list[dict]) -> None:
    pts = [sample_points(build_shape_mesh(s["kind"], s, folder)[0], seed=i) for i, s in enumerate(shapes)]
    tmp = folder / "points.npy.tmp.npy"
    np.save(tmp, np.stack(pts).astype(np.float32))
    tmp.replace(folder / "points.npy")


def build_clevr(folder: Path = HERE / "clevr") -> None:
    (folder / "textures").mkdir(parents=True, exist_ok=True)
    textures = []
    flats = []
    for i, (pattern, (cname, colour)) in enumerate(zip(PATTERNS, CLEVR_COLOURS.items())):
        img = pattern_image(pattern, colour, seed=100 + i)
        name = f"{pattern}_{cname}"
        write_png(folder / "textures" / f"{name}.png", img)
        mean = tuple(round(float(c) / 255, 4) for c in img.reshape(-1, 3).mean(0))
        textures.append({"name": name, "kind": "image", "image": f"textures/{name}.png", "color": mean})
        write_png(folder / "textures" / f"{cname}.png", flat_image(mean))
        flats.append({"name": cname, "kind": "color", "image": f"textures/{cname}.png", "color": mean})
    spec = {
        "name": "clevr",
        "kind": "clevr",
        "unit": "edge of the smallest cube = 1",
        "points": "points.npy",
        "shapes": CLEVR_SHAPES,
        "textures": textures + flats,
    }
    atomic_write_json(folder / "library.json", spec)
    _write_points(folder, CLEVR_SHAPES)


def build_lego(folder: Path = HERE / "lego") -> None:
    (folder / "textures").mkdir(parents=True, exist_ok=True)
    shapes = []
    for name, nx, ny, plates in LEGO_SHAPES:
        sym = 4 if nx == ny else 2
        shapes.append({"name": name, "kind": "lego", "studs": [nx, ny], "plates": plates, "symmetry": sym})
    textures = []
    for cname, colour in LEGO_COLOURS.items():
        write_png(folder / "textures" / f"{cname}.png", flat_image(colour))
        textures.append({"name": cname, "kind": "color", "image": f"textures/{cname}.png", "color": list(colour)})
    spec = {
        "name": "lego",
        "kind": "lego",
        "unit": "stud pitch (8 mm) = 1 horizontally and vertically; a plate is 0.4 high, a brick 1.2",
        "points": "points.npy",
        "shapes": shapes,
        "textures": textures,
    }
    atomic_write_json(folder / "library.json", spec)
    _write_points(folder, shapes)


if __name__ == "__main__":
    build_clevr()
    build_lego()
    print("libraries written to", HERE)
