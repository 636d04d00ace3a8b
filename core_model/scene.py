"""The scene objects and their folder on disk: load and save scene folders (see docs/format.md).

A scene is a folder holding ``scene.json``, ``view_{k}.png`` (RGB), ``mask_{k}.png`` (brick
index + 1 per pixel, 0 = background) and optionally ``depth_{k}.png`` / ``depth_{k}.npy``::

    from core_model.scene import load_scene, save_scene, SceneFormatError
    scene = load_scene(path)
    scene.cameras[k].K, scene.cameras[k].world_from_camera
    scene.bricks[i].position, scene.bricks[i].keypoints
    scene.edges, scene.order

Beside this module: ``core_model.validate`` (the checks of a ``scene.json``, ``validate_scene``,
``validate_path``) and ``core_model.dataset`` (dataset folders, ``load_dataset``, and ``scene_dirs``,
the one listing of the scene folders under a path). Every problem is reported as a :class:`Problem`
naming the file and the field; ``load_scene`` raises :class:`SceneFormatError` with the first one,
``validate_scene`` returns them all.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .geometry import project_with_depth
from .io import _UMASK, UnreadableFileError, atomic_write_json, read_image, read_json_file, regular_file, write_png

SCENE_FORMAT = "neural-assembler-scene"
FORMAT_VERSION = 1
SCENE_FILE = "scene.json"


@dataclass(frozen=True)
class Problem:
    """One problem of an input file: the file, the field (JSON path, "" for the whole file) and why."""

    file: str
    field: str
    message: str

    def __str__(self) -> str:
        if not self.message:
            return self.file
        return f"{self.file}: {self.field}: {self.message}" if self.field else f"{self.file}: {self.message}"


class SceneFormatError(InputError):
    """A scene or dataset file is malformed. ``str(err)`` is one line naming the file and the field.

    Built from a message string, it keeps the message's last line as its problem: torch's DataLoader
    re-raises a worker's exception as ``type(err)(text)``, the text ending with the original traceback
    whose last line is ``core_model.scene.SceneFormatError: <file>: <field>: <what>``; so ``train
    --workers N`` still ends in the one line.
    """

    def __init__(self, problems: list[Problem] | Problem | str):
        if isinstance(problems, str):
            line = (problems.strip().splitlines() or [""])[-1]
            line = line.split("Error: ", 1)[1] if line.startswith(f"{__name__}.") and "Error: " in line else line
            parts = line.split(": ", 2)
            problems = Problem(parts[0], parts[1] if len(parts) == 3 else "", parts[-1] if len(parts) > 1 else "")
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
        """(N, 3) world points -> (N, 3) rows (u, v, depth along the optical axis), pixels and world units.

        :func:`core_model.geometry.project_with_depth` with this camera; points behind it keep finite
        (mirrored) pixels, so test the depth column where that matters.
        """
        return project_with_depth(self.K, self.world_from_camera, points)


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
    """One scene: the cameras that saw it and, with ground truth, its bricks, support graph and order.

    Conventions (docs/format.md):

    * units: world z up, ground plane z = 0; the length unit is the library's: CLEVR, the edge of the
      smallest cube; LEGO, one stud pitch (a plate is 0.4 high);
    * cameras: OpenCV (x right, y down, z forward), ``K`` in pixels, ``world_from_camera`` 4x4, pixel
      (u, v) with the origin top-left; rotations are quaternions (w, x, y, z);
    * ``edges``: support edges (i, j) = brick j rests on brick i (indices into ``bricks``), acyclic;
    * ``order``: a permutation of the brick indices listing the bricks in assembly order, every i
      placed before j for each edge (i, j) (checked by :func:`core_model.graph.check_order`).

    A scene without ground truth (a capture, an unlabelled scene) has no bricks, edges or order.
    ``path`` is its folder on disk (None before it is saved); ``name`` the folder name.
    """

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

    def _read(self, k: int, key: str) -> np.ndarray:
        """The decoded ``image``/``mask``/``depth`` file of view k; :class:`SceneFormatError` naming the file
        and the field (``cameras[k].mask``) when it is missing, not a regular file or does not decode."""
        p = self._file(getattr(self.cameras[k], key))
        try:
            if p.suffix == ".npy":
                regular_file(p)
                try:
                    return np.load(p, allow_pickle=False)
                except MemoryError:
                    raise
                except Exception as e:  # noqa: BLE001 - a corrupt .npy raises ValueError, EOFError, OSError, ...
                    raise UnreadableFileError(p, f"cannot read: {type(e).__name__}: {e}") from None
            return read_image(p)
        except UnreadableFileError as e:
            raise SceneFormatError(Problem(e.path, f"cameras[{k}].{key}", e.reason)) from None

    def image(self, k: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of view k. Raises :class:`SceneFormatError` (file, field) if it does not decode."""
        img = self._read(k, "image")
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        return img[..., :3]

    def mask(self, k: int) -> np.ndarray | None:
        """(H, W) int array, brick index + 1 per pixel (0 = background), or None without a mask file.

        Raises :class:`SceneFormatError` (file, field) when the named file does not decode.
        """
        cam = self.cameras[k]
        if not cam.mask or self.path is None or not (self.path / cam.mask).exists():
            return None
        m = self._read(k, "mask")
        return m.astype(np.int32) if m.ndim == 2 else m[..., 0].astype(np.int32)

    def depth(self, k: int) -> np.ndarray | None:
        """(H, W) float32 depth in world units (file value x ``depth_scale``), or None without a depth file.

        Raises :class:`SceneFormatError` (file, field) when the named file does not decode.
        """
        cam = self.cameras[k]
        if not cam.depth or self.path is None:
            return None
        d = self._read(k, "depth")
        if d.ndim == 3:
            d = d[..., 0]
        return d.astype(np.float32) * float(cam.depth_scale or 1.0)


# ----------------------------------------------------------------------------- loading


def is_scene_dir(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder holding a ``scene.json``."""
    return (Path(path) / SCENE_FILE).exists()


def read_scene_json(path: str | os.PathLike) -> tuple[Any, list[Problem]]:
    """The parsed ``scene.json`` of a scene folder (or the file itself), or None and the one problem.

    Read by :func:`core_model.io.read_json_file`: only a regular file of at most 64 MiB, UTF-8, nesting
    bounded, integers beyond float64 read as inf (which the field checks name).
    """
    p = Path(path)
    f = p if p.name == SCENE_FILE or not p.is_dir() else p / SCENE_FILE
    try:
        return read_json_file(f), []
    except UnreadableFileError as e:
        return None, [Problem(e.path, "", e.reason)]


def load_scene(path: str | os.PathLike, *, check_files: bool = True) -> Scene:
    """Load a scene folder (or its ``scene.json``). Raises :class:`SceneFormatError` on any problem.

    The checks are ``core_model.validate``'s; the image files are checked (present, of the camera's
    size) only when the JSON has no problem and ``check_files``, and they are not decoded.
    """
    from .validate import check_scene_files, parse_scene  # the validator builds on these objects

    p = Path(path)
    folder = p.parent if p.name == SCENE_FILE else p
    data, problems = read_scene_json(folder)
    if problems:
        raise SceneFormatError(problems)
    scene, problems = parse_scene(data, folder)
    if scene is not None and check_files and not problems:
        problems = check_scene_files(scene, decode=False)
    if problems:
        raise SceneFormatError(problems)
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
