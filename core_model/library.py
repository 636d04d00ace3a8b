"""Brick libraries: shapes (mesh, 1024-point template, symmetry, size) and textures (224x224 template).

A library is a folder with ``library.json`` (see docs/format.md) and the files it names.
The two bundled libraries live in ``core_model/libraries/clevr`` and ``core_model/libraries/lego``::

    from core_model.library import load_library
    lib = load_library("clevr")            # or "lego", or a path to a library folder
    lib.shapes["cube"].mesh               # trimesh.Trimesh, centred on the brick centre, z up
    lib.shapes["cube"].points             # (1024, 3) float32 surface samples, the shape template
    lib.textures["red"].image()           # (224, 224, 3) uint8, the texture template

Units: CLEVR, the edge of the smallest cube is 1. LEGO, one stud pitch (8 mm) is 1 and
one plate is 0.4 high (3.2 mm), so a brick is 1.2 high; see ``docs/format.md``.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from .errors import InputError

LIBRARIES_DIR = Path(__file__).resolve().parent / "libraries"
N_POINTS = 1024
TEXTURE_SIZE = 224

# LEGO geometry, in stud pitches.
LEGO_PLATE_HEIGHT = 0.4
LEGO_STUD_RADIUS = 0.3
LEGO_STUD_HEIGHT = 0.2


class LibraryError(InputError):
    """A library folder or its ``library.json`` is malformed; the message names the file and field."""


@dataclass(frozen=True)
class Shape:
    """One brick shape.

    Attributes:
        name: library key.
        index: class index used by the network.
        kind: ``box``, ``cylinder``, ``prism``, ``lego`` or ``mesh``.
        size: (dx, dy, dz) extent of the body along the brick's own axes (world units, studs excluded).
        symmetry: order of the rotational symmetry about z (1 = none, 2 = 180 deg, 4 = 90 deg,
            0 = continuous, e.g. a cylinder).
        params: the raw ``library.json`` entry.
        studs: (S, 2) stud centres in the brick frame (LEGO only; empty otherwise).
    """

    name: str
    index: int
    kind: str
    size: tuple[float, float, float]
    symmetry: int
    params: dict
    studs: np.ndarray
    mesh: trimesh.Trimesh = field(repr=False, compare=False)
    points: np.ndarray = field(repr=False, compare=False)

    @property
    def height(self) -> float:
        return float(self.size[2])

    @property
    def footprint(self) -> tuple[float, float]:
        return float(self.size[0]), float(self.size[1])

    @property
    def symmetry_angle(self) -> float:
        """Smallest yaw (radians) that maps the shape onto itself; 0 for continuous symmetry."""
        return 0.0 if self.symmetry == 0 else 2 * math.pi / self.symmetry


@dataclass(frozen=True)
class Texture:
    """One texture: a template image and its mean colour (RGB in [0, 1])."""

    name: str
    index: int
    image_path: Path
    color: tuple[float, float, float]
    kind: str = "image"

    def image(self) -> np.ndarray:
        return _read_texture(str(self.image_path))


@functools.lru_cache(maxsize=256)
def _read_texture(path: str) -> np.ndarray:
    from .io import read_image

    img = read_image(path)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    return img[..., :3].astype(np.uint8)


@dataclass(frozen=True)
class BrickLibrary:
    """A brick library: the shapes and textures a scene's bricks name, and the network's class indices.

    Conventions every scene of the library follows (docs/format.md):

    * units: world z up, ground plane z = 0; CLEVR (``kind == "clevr"``): 1 = the edge of the smallest
      cube, bricks held by friction with a free yaw; LEGO (``kind == "lego"``): 1 = one stud pitch (8 mm) on
      all three axes, a plate ``LEGO_PLATE_HEIGHT`` = 0.4 high, bricks on the stud grid with 90-degree yaws;
    * a shape's mesh and points are centred on the brick centre, in the brick's own frame (z up); a
      brick's pose is its centre plus a (w, x, y, z) quaternion (yaw about z, radians);
    * cameras are OpenCV (x right, y down, z forward); support edges (i, j) mean brick j rests on brick i,
      and a scene's order lists its bricks in assembly order.

    Attributes:
        name: library name (``"clevr"``, ``"lego"``, or the folder name).
        path: the library folder (``library.json`` and the files it names).
        kind: ``"clevr"`` or ``"lego"``.
        shapes, textures: name -> :class:`Shape` / :class:`Texture`, in class index order.
        unit: the length unit in words, as ``library.json`` states it.
    """

    name: str
    path: Path
    kind: str  # "clevr" (free yaw, friction) or "lego" (stud grid, 90-degree yaws)
    shapes: dict[str, Shape]
    textures: dict[str, Texture]
    unit: str = ""

    @property
    def shape_names(self) -> list[str]:
        return list(self.shapes)

    @property
    def texture_names(self) -> list[str]:
        return list(self.textures)

    @property
    def num_categories(self) -> int:
        return len(self.shapes) * len(self.textures)

    def shape_points(self) -> np.ndarray:
        """(S, 1024, 3) float32 point clouds of all shapes, in index order."""
        return np.stack([s.points for s in self.shapes.values()]).astype(np.float32)

    def texture_images(self) -> np.ndarray:
        """(T, 224, 224, 3) uint8 texture templates, in index order."""
        return np.stack([t.image() for t in self.textures.values()])


# ----------------------------------------------------------------------------- meshes


def _prism_mesh(length: float, base: float, height: float) -> trimesh.Trimesh:
    """Triangular prism: isosceles triangle (base x height) in the y-z plane, extruded along x.

    Centred on the centre of its bounding box.
    """
    hx, hy, hz = length / 2, base / 2, height / 2
    v = np.array(
        [[-hx, -hy, -hz], [-hx, hy, -hz], [-hx, 0, hz], [hx, -hy, -hz], [hx, hy, -hz], [hx, 0, hz]],
        dtype=np.float64,
    )
    f = np.array(
        [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [0, 3, 5], [0, 5, 2]]
    )
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=True)
    mesh.fix_normals()
    return mesh


def lego_stud_centres(nx: int, ny: int) -> np.ndarray:
    xs = np.arange(nx) - (nx - 1) / 2
    ys = np.arange(ny) - (ny - 1) / 2
    return np.array([[x, y] for x in xs for y in ys], dtype=np.float64)


def _lego_mesh(nx: int, ny: int, plates: int) -> tuple[trimesh.Trimesh, np.ndarray]:
    h = round(plates * LEGO_PLATE_HEIGHT, 9)
    body = trimesh.creation.box(extents=(nx, ny, h))
    studs = lego_stud_centres(nx, ny)
    parts = [body]
    for x, y in studs:
        stud = trimesh.creation.cylinder(radius=LEGO_STUD_RADIUS, height=LEGO_STUD_HEIGHT, sections=16)
        stud.apply_translation((x, y, h / 2 + LEGO_STUD_HEIGHT / 2))
        parts.append(stud)
    return trimesh.util.concatenate(parts), studs


def build_shape_mesh(kind: str, params: dict, folder: Path) -> tuple[trimesh.Trimesh, tuple, np.ndarray]:
    """Mesh (centred on the body centre), body size and stud centres of a library.json shape entry."""
    studs = np.zeros((0, 2))
    if kind == "box":
        size = tuple(float(s) for s in params["size"])
        mesh = trimesh.creation.box(extents=size)
    elif kind == "cylinder":
        r, h = float(params["radius"]), float(params["height"])
        mesh = trimesh.creation.cylinder(radius=r, height=h, sections=32)
        size = (2 * r, 2 * r, h)
    elif kind == "prism":
        length, base, h = (float(params[k]) for k in ("length", "base", "height"))
        mesh = _prism_mesh(length, base, h)
        size = (length, base, h)
    elif kind == "lego":
        nx, ny, plates = int(params["studs"][0]), int(params["studs"][1]), int(params["plates"])
        mesh, studs = _lego_mesh(nx, ny, plates)
        size = (float(nx), float(ny), round(plates * LEGO_PLATE_HEIGHT, 9))
    elif kind == "mesh":
        mesh = trimesh.load(folder / params["file"], force="mesh")
        lo, hi = mesh.bounds
        mesh.apply_translation(-(lo + hi) / 2)
        size = tuple(float(s) for s in (hi - lo))
    else:
        raise KeyError(kind)
    return mesh, size, studs


def sample_points(mesh: trimesh.Trimesh, n: int = N_POINTS, seed: int = 0) -> np.ndarray:
    """``n`` area-uniform surface samples, deterministic for a seed."""
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, dtype=np.float32)


# ----------------------------------------------------------------------------- loading


def _resolve(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if (LIBRARIES_DIR / str(name_or_path) / "library.json").exists():
        return LIBRARIES_DIR / str(name_or_path)
    if p.is_dir():
        return p
    if p.name == "library.json" and p.exists():
        return p.parent
    raise LibraryError(f"{name_or_path}: not a bundled library ({', '.join(bundled_libraries())}) nor a library folder")


@functools.lru_cache(maxsize=16)
def _load_library_cached(folder: str) -> BrickLibrary:
    folder_p = Path(folder)
    spec_path = folder_p / "library.json"
    try:
        spec = json.loads(spec_path.read_text())
    except FileNotFoundError:
        raise LibraryError(f"{spec_path}: file not found") from None
    except json.JSONDecodeError as e:
        raise LibraryError(f"{spec_path}: invalid JSON at line {e.lineno}: {e.msg}") from None
    for key in ("name", "kind", "shapes", "textures"):
        if key not in spec:
            raise LibraryError(f"{spec_path}: field '{key}' is missing")
    points_file = folder_p / spec.get("points", "points.npy")
    stored_points = np.load(points_file) if points_file.exists() else None

    shapes: dict[str, Shape] = {}
    for i, entry in enumerate(spec["shapes"]):
        where = f"shapes[{i}]"
        try:
            name = str(entry["name"])
            kind = str(entry["kind"])
            mesh, size, studs = build_shape_mesh(kind, entry, folder_p)
            symmetry = int(entry.get("symmetry", 1))
        except KeyError as e:
            raise LibraryError(f"{spec_path}: {where}: missing or unknown field {e}") from None
        except (TypeError, ValueError) as e:
            raise LibraryError(f"{spec_path}: {where}: {e}") from None
        if name in shapes:
            raise LibraryError(f"{spec_path}: {where}.name: duplicate shape '{name}'")
        if stored_points is not None and i < len(stored_points):
            points = stored_points[i].astype(np.float32)
        else:
            points = sample_points(mesh, seed=i)
        shapes[name] = Shape(name, i, kind, size, symmetry, entry, studs, mesh, points)

    textures: dict[str, Texture] = {}
    for i, entry in enumerate(spec["textures"]):
        where = f"textures[{i}]"
        try:
            name = str(entry["name"])
            color = tuple(float(c) for c in entry["color"])
            image = folder_p / entry["image"]
        except KeyError as e:
            raise LibraryError(f"{spec_path}: {where}: field {e} is missing") from None
        if not image.exists():
            raise LibraryError(f"{spec_path}: {where}.image: file {image} not found")
        if len(color) != 3 or not all(0.0 <= c <= 1.0 for c in color):
            raise LibraryError(f"{spec_path}: {where}.color: expected 3 values in [0, 1]")
        textures[name] = Texture(name, i, image, color, str(entry.get("kind", "image")))
    if spec["kind"] not in ("clevr", "lego"):
        raise LibraryError(f"{spec_path}: kind: expected 'clevr' or 'lego', got {spec['kind']!r}")
    return BrickLibrary(str(spec["name"]), folder_p, spec["kind"], shapes, textures, spec.get("unit", ""))


def load_library(name_or_path: str | Path) -> BrickLibrary:
    """Load a bundled library by name (``"clevr"``, ``"lego"``) or a library folder by path.

    Libraries are cached: loading the same one twice returns the same object.
    Raises :class:`LibraryError` naming the file and field when the folder is malformed.
    """
    return _load_library_cached(str(_resolve(name_or_path).resolve()))


def bundled_libraries() -> list[str]:
    """Names of the libraries shipped under ``core_model/libraries/`` (each a folder with library.json)."""
    return sorted(d.name for d in LIBRARIES_DIR.iterdir() if (d / "library.json").exists())
