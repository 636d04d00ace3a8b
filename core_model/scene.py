"""The scene format: load, validate and save scene folders and datasets (see docs/format.md).

A scene is a folder holding ``scene.json``, ``view_{k}.png`` (RGB), ``mask_{k}.png`` (brick
index + 1 per pixel, 0 = background) and optionally ``depth_{k}.png`` / ``depth_{k}.npy``::

    from core_model.scene import load_scene, save_scene, load_dataset, SceneFormatError
    scene = load_scene(path)
    scene.cameras[k].K, scene.cameras[k].world_from_camera
    scene.bricks[i].position, scene.bricks[i].keypoints
    scene.edges, scene.order

Every problem is reported as a :class:`Problem` naming the file and the field; ``load_scene``
raises :class:`SceneFormatError` with the first one, ``validate_scene`` returns them all.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .errors import InputError
from .io import _UMASK, atomic_write_json, image_size, read_image, write_png

SCENE_FORMAT = "neural-assembler-scene"
DATASET_FORMAT = "neural-assembler-dataset"
FORMAT_VERSION = 1
SCENE_FILE = "scene.json"
DATASET_FILE = "dataset.json"


@dataclass(frozen=True)
class Problem:
    file: str
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: {self.message}" if self.field else f"{self.file}: {self.message}"


class SceneFormatError(InputError):
    """A scene or dataset file is malformed. ``str(err)`` is one line naming the file and the field."""

    def __init__(self, problems: list[Problem] | Problem):
        self.problems = [problems] if isinstance(problems, Problem) else list(problems)
        first = self.problems[0]
        self.file, self.field = first.file, first.field
        more = f" (and {len(self.problems) - 1} more problems)" if len(self.problems) > 1 else ""
        super().__init__(str(first) + more)


# ----------------------------------------------------------------------------- objects


@dataclass
class Camera:
    """A pinhole camera. ``K`` (3x3, pixels), ``world_from_camera`` (4x4, OpenCV: x right, y down, z forward)."""

    K: np.ndarray
    world_from_camera: np.ndarray
    width: int
    height: int
    image: str = ""
    mask: str | None = None
    depth: str | None = None
    depth_scale: float | None = None
    name: str = ""

    @property
    def camera_from_world(self) -> np.ndarray:
        return np.linalg.inv(self.world_from_camera)

    @property
    def center(self) -> np.ndarray:
        return self.world_from_camera[:3, 3].copy()

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) array of (u, v, depth along the optical axis)."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        cam = (self.camera_from_world[:3, :3] @ pts.T + self.camera_from_world[:3, 3:4]).T
        uvw = (self.K @ cam.T).T
        z = cam[:, 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3]
        return np.concatenate([uv, z], axis=1)


@dataclass
class Brick:
    """One brick: library shape and texture, pose, and its per-view observations."""

    shape: str
    texture: str
    position: np.ndarray  # (3,) world, the brick centre
    quaternion: np.ndarray  # (4,) w, x, y, z
    yaw: float  # radians about z
    keypoints: np.ndarray  # (K, 2) pixels: projection of the centre in each view
    visible_pixels: np.ndarray  # (K,) int
    visible_fraction: np.ndarray  # (K,) visible / unoccluded projected pixels
    extra: dict = field(default_factory=dict)

    def visible(self, min_pixels: int = 1) -> np.ndarray:
        return self.visible_pixels >= min_pixels


@dataclass
class Scene:
    library: str
    cameras: list[Camera]
    bricks: list[Brick]
    edges: list[tuple[int, int]]
    order: list[int]
    source: dict = field(default_factory=dict)
    path: Path | None = None
    name: str = ""
    annotation: dict | None = None

    @property
    def num_views(self) -> int:
        return len(self.cameras)

    @property
    def has_ground_truth(self) -> bool:
        return len(self.bricks) > 0

    def _file(self, name: str | None) -> Path:
        if self.path is None or not name:
            raise FileNotFoundError("scene has no folder on disk")
        return self.path / name

    def image(self, k: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of view k."""
        img = read_image(self._file(self.cameras[k].image))
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        return img[..., :3]

    def mask(self, k: int) -> np.ndarray | None:
        """(H, W) int array, brick index + 1 per pixel (0 = background), or None without a mask file."""
        cam = self.cameras[k]
        if not cam.mask or self.path is None or not (self.path / cam.mask).exists():
            return None
        m = read_image(self.path / cam.mask)
        return m.astype(np.int32) if m.ndim == 2 else m[..., 0].astype(np.int32)

    def depth(self, k: int) -> np.ndarray | None:
        """(H, W) float32 depth in world units, or None."""
        cam = self.cameras[k]
        if not cam.depth or self.path is None:
            return None
        p = self.path / cam.depth
        if p.suffix == ".npy":
            d = np.load(p).astype(np.float32)
        else:
            d = read_image(p).astype(np.float32)
        return d * float(cam.depth_scale or 1.0)


# ----------------------------------------------------------------------------- validation helpers


class _Checker:
    def __init__(self, file: str):
        self.file = file
        self.problems: list[Problem] = []

    def add(self, field_: str, message: str) -> None:
        self.problems.append(Problem(self.file, field_, message))

    def matrix(self, value: Any, field_: str, shape: tuple[int, int]) -> np.ndarray | None:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            self.add(field_, f"expected a {shape[0]}x{shape[1]} matrix of numbers")
            return None
        if arr.shape != shape:
            self.add(field_, f"expected shape {shape[0]}x{shape[1]}, got {'x'.join(map(str, arr.shape)) or 'a scalar'}")
            return None
        if not np.all(np.isfinite(arr)):
            self.add(field_, "contains NaN or infinite values")
            return None
        return arr

    def vector(self, value: Any, field_: str, n: int | None = None) -> np.ndarray | None:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            self.add(field_, "expected a list of numbers")
            return None
        if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
            self.add(field_, f"expected {n if n is not None else 'a list of'} numbers, got shape {list(arr.shape)}")
            return None
        if not np.all(np.isfinite(arr)):
            self.add(field_, "contains NaN or infinite values")
            return None
        return arr


def _check_K(chk: _Checker, K: np.ndarray, field_: str) -> bool:
    if abs(np.linalg.det(K)) < 1e-9 or K[0, 0] <= 0 or K[1, 1] <= 0:
        chk.add(field_, "singular intrinsics (fx and fy must be positive)")
        return False
    if not np.allclose(K[2], [0, 0, 1], atol=1e-6):
        chk.add(field_, "last row must be [0, 0, 1]")
        return False
    return True


def _check_rigid(chk: _Checker, T: np.ndarray, field_: str) -> bool:
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        chk.add(field_, "last row must be [0, 0, 0, 1]")
        return False
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        chk.add(field_, "not a rigid transform (rotation part is not orthonormal with determinant +1)")
        return False
    return True


def find_cycle(n: int, edges: list[tuple[int, int]]) -> list[int] | None:
    """A cycle in the directed graph (as a node list), or None when it is acyclic."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    try:
        cyc = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        return None
    return [u for u, _ in cyc]


def check_order(n: int, edges: list[tuple[int, int]], order: list[int]) -> str | None:
    """Why ``order`` is not a valid assembly order for ``edges`` (None when it is)."""
    if sorted(order) != list(range(n)):
        return f"must be a permutation of the {n} brick indices"
    pos = {b: k for k, b in enumerate(order)}
    for i, j in edges:
        if pos[i] > pos[j]:
            return f"brick {j} is placed before brick {i} that supports it (edge [{i}, {j}])"
    return None


# ----------------------------------------------------------------------------- parsing


def _parse_scene(data: Any, folder: Path, library_check: bool, chk: _Checker) -> Scene | None:
    if not isinstance(data, dict):
        chk.add("", "top level must be a JSON object")
        return None
    if data.get("format") != SCENE_FORMAT:
        chk.add("format", f"expected '{SCENE_FORMAT}', got {data.get('format')!r}")
    version = data.get("version")
    if not isinstance(version, int) or version < 1 or version > FORMAT_VERSION:
        chk.add("version", f"expected an integer from 1 to {FORMAT_VERSION}, got {version!r}")
    lib_name = data.get("library")
    library = None
    if not isinstance(lib_name, str) or not lib_name:
        chk.add("library", "missing library name")
    elif library_check:
        from .library import LibraryError, load_library

        try:
            library = load_library(lib_name if not lib_name.startswith(".") else folder / lib_name)
        except LibraryError as e:
            chk.add("library", str(e))

    cams_raw = data.get("cameras")
    cameras: list[Camera] = []
    if not isinstance(cams_raw, list) or not cams_raw:
        chk.add("cameras", "expected a non-empty list")
        cams_raw = []
    for k, c in enumerate(cams_raw):
        f = f"cameras[{k}]"
        if not isinstance(c, dict):
            chk.add(f, "expected an object")
            continue
        K = chk.matrix(c.get("K"), f"{f}.K", (3, 3))
        T = chk.matrix(c.get("world_from_camera"), f"{f}.world_from_camera", (4, 4))
        ok = K is not None and T is not None
        ok = (_check_K(chk, K, f"{f}.K") if K is not None else False) and ok
        ok = (_check_rigid(chk, T, f"{f}.world_from_camera") if T is not None else False) and ok
        w, h = c.get("width"), c.get("height")
        if not isinstance(w, int) or not isinstance(h, int) or w <= 0 or h <= 0:
            chk.add(f"{f}.width", f"width and height must be positive integers, got {w!r} x {h!r}")
            ok = False
        image = c.get("image")
        if not isinstance(image, str) or not image:
            chk.add(f"{f}.image", "missing image file name")
            ok = False
        for key in ("image", "mask", "depth"):
            name = c.get(key)
            if isinstance(name, str) and (Path(name).is_absolute() or ".." in Path(name).parts):
                chk.add(f"{f}.{key}", f"file name {name!r} must stay inside the scene folder")
                ok = False
        if ok:
            cameras.append(
                Camera(
                    K=K, world_from_camera=T, width=w, height=h, image=image,
                    mask=c.get("mask"), depth=c.get("depth"),
                    depth_scale=c.get("depth_scale"), name=str(c.get("name", f"view_{k}")),
                )
            )
    n_views = len(cams_raw)

    bricks_raw = data.get("bricks", [])
    bricks: list[Brick] = []
    if not isinstance(bricks_raw, list):
        chk.add("bricks", "expected a list")
        bricks_raw = []
    for i, b in enumerate(bricks_raw):
        f = f"bricks[{i}]"
        if not isinstance(b, dict):
            chk.add(f, "expected an object")
            continue
        shape, texture = b.get("shape"), b.get("texture")
        if library is not None:
            if shape not in library.shapes:
                chk.add(f"{f}.shape", f"unknown shape {shape!r} in library '{library.name}'")
            if texture not in library.textures:
                chk.add(f"{f}.texture", f"unknown texture {texture!r} in library '{library.name}'")
        pos = chk.vector(b.get("3d_coords"), f"{f}.3d_coords", 3)
        quat = chk.vector(b.get("quaternion"), f"{f}.quaternion", 4)
        if quat is not None and abs(np.linalg.norm(quat) - 1.0) > 1e-3:
            chk.add(f"{f}.quaternion", f"must have unit norm, has {np.linalg.norm(quat):.4f}")
        yaw = b.get("yaw")
        if not isinstance(yaw, (int, float)) or not math.isfinite(yaw):
            chk.add(f"{f}.yaw", f"expected a finite number (radians), got {yaw!r}")
        kps_raw = b.get("pixel_coords")
        kps = None
        if not isinstance(kps_raw, list) or len(kps_raw) != n_views:
            got = len(kps_raw) if isinstance(kps_raw, list) else "none"
            chk.add(f"{f}.pixel_coords", f"expected one keypoint per camera ({n_views}), got {got}")
        else:
            arr = chk.matrix(kps_raw, f"{f}.pixel_coords", (n_views, 3))
            kps = arr[:, :2] if arr is not None else None
        vis_px = chk.vector(b.get("visible_pixels"), f"{f}.visible_pixels", n_views)
        vis_fr = chk.vector(b.get("visible_fraction"), f"{f}.visible_fraction", n_views)
        if vis_fr is not None and (np.any(vis_fr < 0) or np.any(vis_fr > 1 + 1e-6)):
            chk.add(f"{f}.visible_fraction", "values must lie in [0, 1]")
        if all(x is not None for x in (pos, quat, kps, vis_px, vis_fr)) and isinstance(yaw, (int, float)):
            known = {"shape", "texture", "3d_coords", "quaternion", "yaw", "rotation", "pixel_coords",
                     "visible_pixels", "visible_fraction", "index"}
            bricks.append(
                Brick(
                    shape=str(shape), texture=str(texture), position=pos, quaternion=quat / np.linalg.norm(quat),
                    yaw=float(yaw), keypoints=kps, visible_pixels=vis_px.astype(np.int64),
                    visible_fraction=vis_fr, extra={k: v for k, v in b.items() if k not in known},
                )
            )
    n = len(bricks_raw)

    edges: list[tuple[int, int]] = []
    edges_raw = data.get("edges", [])
    if not isinstance(edges_raw, list):
        chk.add("edges", "expected a list of [i, j] pairs")
        edges_raw = []
    for e, pair in enumerate(edges_raw):
        if (not isinstance(pair, list) or len(pair) != 2 or not all(isinstance(x, int) for x in pair)):
            chk.add(f"edges[{e}]", f"expected [i, j] with integer brick indices, got {pair!r}")
            continue
        i, j = pair
        if not (0 <= i < n and 0 <= j < n):
            chk.add(f"edges[{e}]", f"edge [{i}, {j}] names a missing brick (scene has {n})")
            continue
        if i == j:
            chk.add(f"edges[{e}]", f"self loop on brick {i}")
            continue
        edges.append((i, j))
    cycle = find_cycle(n, edges)
    if cycle is not None:
        chk.add("edges", f"support graph has a cycle: {' -> '.join(map(str, cycle + cycle[:1]))}")

    order_raw = data.get("order", list(range(n)) if n == 0 else None)
    order: list[int] = []
    if not isinstance(order_raw, list) or not all(isinstance(x, int) for x in order_raw):
        chk.add("order", "expected a list of brick indices")
    else:
        order = list(order_raw)
        if cycle is None:
            why = check_order(n, edges, order)
            if why:
                chk.add("order", why)

    return Scene(
        library=str(lib_name), cameras=cameras, bricks=bricks, edges=edges, order=order,
        source=data.get("source", {}) if isinstance(data.get("source", {}), dict) else {},
        path=folder, name=folder.name, annotation=data.get("annotation"),
    )


def _check_files(scene: Scene, chk: _Checker, decode: bool) -> None:
    folder = scene.path
    assert folder is not None
    for k, cam in enumerate(scene.cameras):
        for key in ("image", "mask", "depth"):
            name = getattr(cam, key)
            if not name:
                continue
            p = folder / name
            fld = f"cameras[{k}].{key}"
            if not p.exists():
                chk.problems.append(Problem(str(p), fld, "file not found"))
                continue
            if p.suffix == ".npy":
                try:
                    arr = np.load(p, mmap_mode="r")
                    hw = arr.shape[:2]
                except Exception as e:  # noqa: BLE001 - any unreadable file is one problem line
                    chk.problems.append(Problem(str(p), fld, f"cannot read: {e}"))
                    continue
                size = (hw[1], hw[0]) if len(hw) == 2 else None
            else:
                try:
                    size = image_size(p)
                    if decode:
                        read_image(p)
                except Exception as e:  # noqa: BLE001
                    chk.problems.append(Problem(str(p), fld, f"cannot decode image: {type(e).__name__}: {e}"))
                    continue
            if size != (cam.width, cam.height):
                chk.problems.append(
                    Problem(str(p), fld, f"image is {size[0] if size else '?'}x{size[1] if size else '?'}, "
                            f"camera says {cam.width}x{cam.height}")
                )


def read_scene_json(path: str | os.PathLike) -> tuple[Any, list[Problem]]:
    p = Path(path)
    f = p / SCENE_FILE if p.is_dir() else p
    if not f.exists():
        return None, [Problem(str(f), "", "file not found")]
    try:
        return json.loads(f.read_text(encoding="utf-8")), []
    except json.JSONDecodeError as e:
        return None, [Problem(str(f), "", f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}")]
    except UnicodeDecodeError:
        return None, [Problem(str(f), "", "not UTF-8 text")]


def validate_scene(path: str | os.PathLike, *, decode_images: bool = True) -> list[Problem]:
    """All problems of a scene folder (empty list when it is valid)."""
    folder = Path(path)
    data, problems = read_scene_json(folder)
    if problems:
        return problems
    chk = _Checker(str(folder / SCENE_FILE))
    scene = _parse_scene(data, folder, True, chk)
    if scene is not None:
        _check_files(scene, chk, decode_images)
    return chk.problems


def load_scene(path: str | os.PathLike, *, check_files: bool = True) -> Scene:
    """Load a scene folder (or its ``scene.json``). Raises :class:`SceneFormatError` on any problem."""
    p = Path(path)
    folder = p.parent if p.name == SCENE_FILE else p
    data, problems = read_scene_json(folder)
    if problems:
        raise SceneFormatError(problems)
    chk = _Checker(str(folder / SCENE_FILE))
    scene = _parse_scene(data, folder, True, chk)
    if scene is not None and check_files and not chk.problems:
        _check_files(scene, chk, decode=False)
    if chk.problems:
        raise SceneFormatError(chk.problems)
    assert scene is not None
    return scene


# ----------------------------------------------------------------------------- saving


def scene_to_dict(scene: Scene) -> dict:
    """The ``scene.json`` content of a scene (see docs/format.md)."""
    cams = []
    for k, c in enumerate(scene.cameras):
        d = {
            "name": c.name or f"view_{k}", "width": int(c.width), "height": int(c.height),
            "K": np.asarray(c.K).tolist(), "world_from_camera": np.asarray(c.world_from_camera).tolist(),
            "image": c.image or f"view_{k}.png", "mask": c.mask,
        }
        if c.depth:
            d["depth"] = c.depth
            d["depth_scale"] = c.depth_scale
        cams.append(d)
    bricks = []
    for i, b in enumerate(scene.bricks):
        depths = [float(c.project(b.position)[0, 2]) for c in scene.cameras]
        bricks.append(
            {
                "index": i, "shape": b.shape, "texture": b.texture,
                "3d_coords": [float(x) for x in b.position],
                "quaternion": [float(x) for x in b.quaternion],
                "yaw": float(b.yaw),
                "rotation": float(math.degrees(b.yaw)),
                "pixel_coords": [[float(u), float(v), d] for (u, v), d in zip(b.keypoints, depths)],
                "visible_pixels": [int(x) for x in b.visible_pixels],
                "visible_fraction": [round(float(x), 6) for x in b.visible_fraction],
                **b.extra,
            }
        )
    out = {
        "format": SCENE_FORMAT, "version": FORMAT_VERSION, "library": scene.library,
        "cameras": cams, "bricks": bricks,
        "edges": [[int(i), int(j)] for i, j in scene.edges], "order": [int(x) for x in scene.order],
        "source": scene.source,
    }
    if scene.annotation is not None:
        out["annotation"] = scene.annotation
    return out


def save_scene(
    scene: Scene,
    folder: str | os.PathLike,
    *,
    images: list[np.ndarray] | None = None,
    masks: list[np.ndarray] | None = None,
    depths: list[np.ndarray] | None = None,
) -> Path:
    """Write ``scene`` to ``folder`` atomically: files go to a temporary sibling folder, then it is renamed.

    ``images``/``masks``/``depths`` are written as ``view_{k}.png``/``mask_{k}.png``/``depth_{k}.npy``;
    when omitted, the files of ``scene.path`` are copied. An existing ``folder`` is replaced whole.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    os.chmod(tmp, 0o777 & ~_UMASK)  # mkdtemp makes 0700; give the folder the permissions mkdir would
    try:
        for k, cam in enumerate(scene.cameras):
            cam.image = cam.image or f"view_{k}.png"
            if images is not None:
                cam.image = f"view_{k}.png"
                write_png(tmp / cam.image, images[k])
            elif scene.path is not None and (scene.path / cam.image).exists():
                shutil.copy2(scene.path / cam.image, tmp / cam.image)
            if masks is not None:
                cam.mask = f"mask_{k}.png"
                m = np.asarray(masks[k])
                write_png(tmp / cam.mask, m.astype(np.uint16 if m.max(initial=0) > 255 else np.uint8))
            elif cam.mask and scene.path is not None and (scene.path / cam.mask).exists():
                shutil.copy2(scene.path / cam.mask, tmp / cam.mask)
            if depths is not None and depths[k] is not None:
                cam.depth = f"depth_{k}.npy"
                cam.depth_scale = cam.depth_scale or 1.0
                np.save(tmp / cam.depth, np.asarray(depths[k], dtype=np.float32))
            elif cam.depth and scene.path is not None and (scene.path / cam.depth).exists():
                shutil.copy2(scene.path / cam.depth, tmp / cam.depth)
        atomic_write_json(tmp / SCENE_FILE, scene_to_dict(scene))
        if folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.old.", dir=folder.parent))
            os.replace(folder, old / "x")
            os.replace(tmp, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    scene.path = folder
    scene.name = folder.name
    return folder


# ----------------------------------------------------------------------------- datasets


@dataclass
class Dataset:
    path: Path
    library: str
    splits: dict[str, list[str]]
    generator: dict
    counts: dict
    scene_names: list[str]

    def scene_path(self, name: str) -> Path:
        return self.path / name

    def load(self, name: str) -> Scene:
        return load_scene(self.path / name)

    def split(self, name: str) -> list[str]:
        if name in ("all", ""):
            return list(self.scene_names)
        if name not in self.splits:
            raise SceneFormatError(Problem(str(self.path / DATASET_FILE), "splits", f"no split named {name!r} "
                                           f"(has {', '.join(self.splits) or 'none'})"))
        return list(self.splits[name])

    def __iter__(self) -> Iterator[Scene]:
        for n in self.scene_names:
            yield self.load(n)

    def __len__(self) -> int:
        return len(self.scene_names)


def is_scene_dir(path: str | os.PathLike) -> bool:
    return (Path(path) / SCENE_FILE).exists()


def is_dataset_dir(path: str | os.PathLike) -> bool:
    return (Path(path) / DATASET_FILE).exists()


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Load a dataset folder (``dataset.json`` + scene folders).

    A folder of scene folders without ``dataset.json`` is accepted too: every scene is then in split ``all``.
    """
    folder = Path(path)
    f = folder / DATASET_FILE
    if not folder.is_dir():
        raise SceneFormatError(Problem(str(folder), "", "folder not found"))
    if not f.exists():
        names = sorted(d.name for d in folder.iterdir() if is_scene_dir(d))
        if not names:
            raise SceneFormatError(Problem(str(f), "", "file not found and the folder holds no scene folders"))
        lib = ""
        data, _ = read_scene_json(folder / names[0])
        if isinstance(data, dict):
            lib = str(data.get("library", ""))
        return Dataset(folder, lib, {"all": names}, {}, {"scenes": len(names)}, names)
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise SceneFormatError(Problem(str(f), "", f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}")) from None
    chk = _Checker(str(f))
    if not isinstance(data, dict):
        raise SceneFormatError(Problem(str(f), "", "top level must be a JSON object"))
    if data.get("format") != DATASET_FORMAT:
        chk.add("format", f"expected '{DATASET_FORMAT}', got {data.get('format')!r}")
    splits = data.get("splits", {})
    if not isinstance(splits, dict) or not all(isinstance(v, list) for v in splits.values()):
        chk.add("splits", "expected an object of lists of scene folder names")
        splits = {}
    for s, names in splits.items():
        for n in names:
            if not isinstance(n, str) or Path(n).is_absolute() or ".." in Path(n).parts or "/" in n:
                chk.add(f"splits.{s}", f"{n!r} is not a scene folder name inside the dataset")
    if chk.problems:
        raise SceneFormatError(chk.problems)
    listed = [n for names in splits.values() for n in names]
    names = list(dict.fromkeys(listed))
    return Dataset(folder, str(data.get("library", "")), {k: list(v) for k, v in splits.items()},
                   data.get("generator", {}), data.get("counts", {}), names)


def save_dataset_index(
    folder: str | os.PathLike, *, library: str, splits: dict[str, list[str]],
    generator: dict | None = None, counts: dict | None = None,
) -> Path:
    """Write ``dataset.json`` atomically."""
    folder = Path(folder)
    return atomic_write_json(
        folder / DATASET_FILE,
        {"format": DATASET_FORMAT, "version": FORMAT_VERSION, "library": library, "splits": splits,
         "generator": generator or {}, "counts": counts or {}},
    )


def validate_path(path: str | os.PathLike) -> list[Problem]:
    """Problems of a scene folder or of a dataset folder and all its scenes."""
    p = Path(path)
    if not p.exists():
        return [Problem(str(p), "", "not found")]
    if is_scene_dir(p):
        return validate_scene(p)
    try:
        ds = load_dataset(p)
    except SceneFormatError as e:
        return e.problems
    problems: list[Problem] = []
    for n in ds.scene_names:
        if not is_scene_dir(p / n):
            problems.append(Problem(str(p / DATASET_FILE), "splits", f"scene folder {n!r} not found"))
            continue
        problems.extend(validate_scene(p / n))
    return problems
