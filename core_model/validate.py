"""The scene validator: every check of a ``scene.json`` and of the files it names (see docs/format.md).

    from core_model.validate import validate_scene, validate_path
    for problem in validate_path("data/clevr"):      # a scene folder, or a dataset and all its scenes
        print(problem)                               # "<file>: <field>: <why>", one line each

``core_model.scene.load_scene`` uses :func:`parse_scene` and :func:`check_scene_files` and raises on
the first problem; graph rules (cycles, assembly order) are ``core_model.graph``'s.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .dataset import DATASET_FILE, is_dataset_dir, load_dataset, split_problems
from .graph import check_order, find_cycle
from .io import UnreadableFileError, first_nonfinite, image_size, read_image, regular_file
from .io import is_json_int as _is_int
from .io import is_json_number as _is_number
from .scene import (
    FORMAT_VERSION, SCENE_FILE, SCENE_FORMAT, Brick, Camera, Problem, Scene, SceneFormatError, is_scene_dir,
    read_scene_json,
)


class _Checker:
    """Collects the :class:`Problem` lines of one file; ``matrix``/``vector`` parse a field or add its problem."""

    def __init__(self, file: str):
        self.file = file
        self.problems: list[Problem] = []

    def add(self, field_: str, message: str) -> None:
        self.problems.append(Problem(self.file, field_, message))

    def _numbers(self, value: Any, field_: str, what: str) -> np.ndarray | None:
        try:
            return np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            self.add(field_, f"expected {what}")
            return None

    def free_form(self, value: Any, field_: str) -> None:
        """A free-form value (``source``, ``annotation``, extra brick fields) must be writable back as JSON:
        no NaN or infinite number anywhere inside it."""
        bad = first_nonfinite(value, field_)
        if bad:
            self.add(bad, "NaN or infinite number")

    def _finite(self, arr: np.ndarray, field_: str) -> np.ndarray | None:
        if not np.all(np.isfinite(arr)):
            self.add(field_, "contains NaN or infinite values")
            return None
        return arr

    def matrix(self, value: Any, field_: str, shape: tuple[int, int]) -> np.ndarray | None:
        """``value`` as a finite float64 array of ``shape``, or None (and its problem)."""
        arr = self._numbers(value, field_, f"a {shape[0]}x{shape[1]} matrix of numbers")
        if arr is None:
            return None
        if arr.shape != shape:
            self.add(field_, f"expected shape {shape[0]}x{shape[1]}, got {'x'.join(map(str, arr.shape)) or 'a scalar'}")
            return None
        return self._finite(arr, field_)

    def vector(self, value: Any, field_: str, n: int | None = None) -> np.ndarray | None:
        """``value`` as a finite float64 vector (of ``n`` numbers when given), or None (and its problem)."""
        arr = self._numbers(value, field_, "a list of numbers")
        if arr is None:
            return None
        if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
            self.add(field_, f"expected {n if n is not None else 'a list of'} numbers, got shape {list(arr.shape)}")
            return None
        return self._finite(arr, field_)


def _check_K(chk: _Checker, K: np.ndarray, field_: str) -> bool:
    with np.errstate(all="ignore"):  # entries near float64's limit overflow the determinant: no warning
        det = np.linalg.det(K)
    if not abs(det) >= 1e-9 or K[0, 0] <= 0 or K[1, 1] <= 0:
        chk.add(field_, "singular intrinsics (fx and fy must be positive)")
        return False
    if not np.allclose(K[2], [0, 0, 1], atol=1e-6):
        chk.add(field_, "last row must be [0, 0, 1]")
        return False
    return True


def _check_rigid(chk: _Checker, T: np.ndarray, field_: str) -> bool:
    R = T[:3, :3]
    with np.errstate(all="ignore"):
        orthonormal = np.allclose(R @ R.T, np.eye(3), atol=1e-4) and np.linalg.det(R) > 0
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        chk.add(field_, "last row must be [0, 0, 0, 1]")
        return False
    if not orthonormal:
        chk.add(field_, "not a rigid transform (rotation part is not orthonormal with determinant +1)")
        return False
    return True


def parse_scene(data: Any, folder: Path) -> tuple[Scene | None, list[Problem]]:
    """The :class:`Scene` of a parsed ``scene.json`` (None when it is not an object) and all its problems.

    Every field is checked by type first (a bool is no integer; docs/format.md lists them): the format and
    version, the library and the brick names against it, every camera (K, rigid ``world_from_camera``,
    size, file names inside the folder), every brick's fields (keypoints that are the projections of its
    centre, whole non-negative visible pixels, unit quaternion, ``rotation`` = ``yaw`` in degrees), the free-form
    parts (no NaN), the edges (valid indices, no self loop, no cycle: ``core_model.graph.find_cycle``) and
    the order (``core_model.graph.check_order``). Only well-formed cameras and bricks enter the scene.
    """
    chk = _Checker(str(folder / SCENE_FILE))
    scene = _parse(data, folder, chk)
    return scene, chk.problems


def _objects(chk: _Checker, raw: Any, field_: str, *, nonempty: bool = False) -> tuple[list[tuple[int, str, dict]], int]:
    """The ``(index, field name, object)`` of a JSON list of objects and the list's length.

    A value that is not a list (or an empty list, with ``nonempty``) and each item that is not an
    object is one problem; the length counts every item, so indices stay those of the file.
    """
    if not isinstance(raw, list) or (nonempty and not raw):
        chk.add(field_, "expected a non-empty list" if nonempty else "expected a list")
        return [], 0
    items = []
    for k, item in enumerate(raw):
        if not isinstance(item, dict):
            chk.add(f"{field_}[{k}]", "expected an object")
            continue
        items.append((k, f"{field_}[{k}]", item))
    return items, len(raw)


def _parse(data: Any, folder: Path, chk: _Checker) -> Scene | None:
    if not isinstance(data, dict):
        chk.add("", "top level must be a JSON object")
        return None
    if data.get("format") != SCENE_FORMAT:
        chk.add("format", f"expected '{SCENE_FORMAT}', got {data.get('format')!r}")
    version = data.get("version")
    if not _is_int(version) or version < 1 or version > FORMAT_VERSION:
        chk.add("version", f"expected an integer from 1 to {FORMAT_VERSION}, got {version!r}")
    lib_name = data.get("library")
    library = None
    if not isinstance(lib_name, str) or not lib_name:
        chk.add("library", "missing library name")
    else:
        from .library import LibraryError, load_library

        try:
            library = load_library(lib_name if not lib_name.startswith(".") else folder / lib_name)
        except LibraryError as e:
            chk.add("library", str(e))

    cameras, n_views, pixels = _parse_cameras(data.get("cameras"), chk)
    bricks, n = _parse_bricks(data.get("bricks", []), library, cameras if len(cameras) == n_views else None,
                              n_views, pixels, chk)
    edges, order = _parse_graph(data, n, chk)
    source, annotation = data.get("source", {}), data.get("annotation")
    if not isinstance(source, dict):
        chk.add("source", f"expected an object, got {source!r:.60}")
        source = {}
    if annotation is not None and not isinstance(annotation, dict):
        chk.add("annotation", f"expected an object or null, got {annotation!r:.60}")
        annotation = None
    chk.free_form(source, "source")
    chk.free_form(annotation, "annotation")
    return Scene(
        library=str(lib_name), cameras=cameras, bricks=bricks, edges=edges, order=order,
        source=source, path=folder, name=folder.name, annotation=annotation,
    )



def _parse_cameras(raw: Any, chk: _Checker) -> tuple[list[Camera], int, list[float | None]]:
    """The well-formed cameras of ``cameras``, the number of views the file declares, and per declared view
    its width x height in pixels (None where that camera is malformed)."""
    cameras: list[Camera] = []
    items, n_views = _objects(chk, raw, "cameras", nonempty=True)
    pixels: list[float | None] = [None] * n_views
    for k, f, c in items:
        K = chk.matrix(c.get("K"), f"{f}.K", (3, 3))
        T = chk.matrix(c.get("world_from_camera"), f"{f}.world_from_camera", (4, 4))
        ok = K is not None and T is not None
        ok = (_check_K(chk, K, f"{f}.K") if K is not None else False) and ok
        ok = (_check_rigid(chk, T, f"{f}.world_from_camera") if T is not None else False) and ok
        w, h = c.get("width"), c.get("height")
        if not _is_int(w) or not _is_int(h) or w <= 0 or h <= 0:
            chk.add(f"{f}.width", f"width and height must be positive integers, got {w!r:.40} x {h!r:.40}")
            ok = False
        image = c.get("image")
        if not isinstance(image, str) or not image:
            chk.add(f"{f}.image", f"expected an image file name, got {image!r:.60}")
            ok = False
        for key in ("mask", "depth"):
            name = c.get(key)
            if name is not None and (not isinstance(name, str) or not name):
                chk.add(f"{f}.{key}", f"expected a file name or null, got {name!r:.60}")
                ok = False
        for key in ("image", "mask", "depth"):
            name = c.get(key)
            if isinstance(name, str) and (Path(name).is_absolute() or ".." in Path(name).parts):
                chk.add(f"{f}.{key}", f"file name {name!r} must stay inside the scene folder")
                ok = False
        scale = c.get("depth_scale")
        if scale is not None and (not _is_number(scale) or scale <= 0):
            chk.add(f"{f}.depth_scale", f"expected a positive number (world units per stored unit) or null, got {scale!r:.60}")
            ok = False
        if not isinstance(c.get("name", ""), str):
            chk.add(f"{f}.name", f"expected a string, got {c.get('name')!r:.60}")
            ok = False
        if ok:
            pixels[k] = float(w) * float(h)
            cameras.append(
                Camera(
                    K=K, world_from_camera=T, width=w, height=h, image=image,
                    mask=c.get("mask"), depth=c.get("depth"),
                    depth_scale=scale, name=c.get("name", f"view_{k}"),
                )
            )
    return cameras, n_views, pixels


def _parse_bricks(raw: Any, library, cameras: list[Camera] | None, n_views: int, pixels: list[float | None],
                  chk: _Checker) -> tuple[list[Brick], int]:
    """The well-formed bricks of ``bricks`` (names checked against ``library`` when it loaded) and their count.

    ``pixels[k]`` is camera k's width x height (None when malformed): no brick shows more pixels than that.
    With ``cameras`` (every camera well formed), each ``pixel_coords[k]`` must be the projection of
    ``3d_coords`` into camera k: (u, v) within :data:`KEYPOINT_TOL_PX`, depth within 0.1 % (or 0.001 units).
    """
    bricks: list[Brick] = []
    items, n = _objects(chk, raw, "bricks")
    for i, f, b in items:
        shape, texture = b.get("shape"), b.get("texture")
        for key, name, table in (("shape", shape, "shapes"), ("texture", texture, "textures")):
            if not isinstance(name, str):
                chk.add(f"{f}.{key}", f"expected a {key} name (a string), got {name!r:.60}")
            elif library is not None and name not in getattr(library, table):
                chk.add(f"{f}.{key}", f"unknown {key} {name!r:.60} in library '{library.name}'")
        if "index" in b and (not _is_int(b["index"]) or b["index"] != i):
            chk.add(f"{f}.index", f"expected {i} (the brick's place in the list), got {b['index']!r:.60}")
        rotation, yaw = b.get("rotation"), b.get("yaw")
        if "rotation" in b and not _is_number(rotation):
            chk.add(f"{f}.rotation", f"expected a finite number (degrees), got {rotation!r:.60}")
        elif "rotation" in b and _is_number(yaw) and abs((rotation - math.degrees(yaw) + 180) % 360 - 180) > 1e-3:
            chk.add(f"{f}.rotation", f"{rotation:.4f} degrees disagrees with yaw {yaw:.6f} rad (= {math.degrees(yaw):.4f} degrees)")
        grid = b.get("grid")
        if "grid" in b and (not isinstance(grid, list) or len(grid) != 4 or not all(_is_int(x) for x in grid)
                            or not 0 <= grid[3] <= 3):
            chk.add(f"{f}.grid", f"expected [i0, j0, k0, quarter_turns] integers, quarter_turns 0..3, got {grid!r:.60}")
        pos = chk.vector(b.get("3d_coords"), f"{f}.3d_coords", 3)
        quat = chk.vector(b.get("quaternion"), f"{f}.quaternion", 4)
        if quat is not None and abs(np.linalg.norm(quat) - 1.0) > 1e-3:
            chk.add(f"{f}.quaternion", f"must have unit norm, has {np.linalg.norm(quat):.4f}")
        if not _is_number(yaw):
            chk.add(f"{f}.yaw", f"expected a finite number (radians), got {yaw!r:.60}")
        kps_raw = b.get("pixel_coords")
        kps = None
        if not isinstance(kps_raw, list) or len(kps_raw) != n_views:
            got = len(kps_raw) if isinstance(kps_raw, list) else "none"
            chk.add(f"{f}.pixel_coords", f"expected one keypoint per camera ({n_views}), got {got}")
        else:
            arr = chk.matrix(kps_raw, f"{f}.pixel_coords", (n_views, 3))
            kps = arr[:, :2] if arr is not None else None
            if arr is not None and pos is not None and cameras is not None:
                kps = _check_projection(chk, arr, pos, cameras, f"{f}.pixel_coords")
        vis_px = chk.vector(b.get("visible_pixels"), f"{f}.visible_pixels", n_views)
        if vis_px is not None:
            limit = np.array([np.inf if p is None else p for p in pixels], dtype=np.float64)
            if np.any(vis_px < 0) or np.any(vis_px != np.round(vis_px)):
                chk.add(f"{f}.visible_pixels", "expected whole numbers >= 0 (pixels of the brick in each mask)")
                vis_px = None
            elif np.any(vis_px > limit):
                k = int(np.argmax(vis_px > limit))
                chk.add(f"{f}.visible_pixels", f"view {k}: {vis_px[k]:.0f} pixels, more than the image's {limit[k]:.0f}")
                vis_px = None
        vis_fr = chk.vector(b.get("visible_fraction"), f"{f}.visible_fraction", n_views)
        if vis_fr is not None and (np.any(vis_fr < 0) or np.any(vis_fr > 1 + 1e-6)):
            chk.add(f"{f}.visible_fraction", "values must lie in [0, 1]")
        known = {"shape", "texture", "3d_coords", "quaternion", "yaw", "rotation", "pixel_coords",
                 "visible_pixels", "visible_fraction", "index"}
        extra = {k: v for k, v in b.items() if k not in known}
        chk.free_form(extra, f)
        if (all(x is not None for x in (pos, quat, kps, vis_px, vis_fr)) and _is_number(yaw)
                and isinstance(shape, str) and isinstance(texture, str)):
            bricks.append(
                Brick(
                    shape=shape, texture=texture, position=pos, quaternion=quat / np.linalg.norm(quat),
                    yaw=float(yaw), keypoints=kps, visible_pixels=vis_px.astype(np.int64),
                    visible_fraction=vis_fr, extra=extra,
                )
            )
    return bricks, n


KEYPOINT_TOL_PX = 0.5
"""How far (pixels) a stored keypoint may lie from the projection of its brick's ``3d_coords``."""


def _check_projection(chk: _Checker, uvd: np.ndarray, pos: np.ndarray, cameras: list[Camera],
                      field_: str) -> np.ndarray | None:
    """The (K, 2) keypoints of ``uvd`` (K rows [u, v, depth]) when each is the projection of ``pos`` into its
    camera (docs/format.md), else None and the problem naming the first view that disagrees."""
    with np.errstate(all="ignore"):  # absurd but finite poses overflow: they disagree, no warning
        proj = np.concatenate([c.project(pos) for c in cameras])
        off_px = np.linalg.norm(uvd[:, :2] - proj[:, :2], axis=1)
        off_depth = np.abs(uvd[:, 2] - proj[:, 2]) / np.maximum(1.0, np.abs(proj[:, 2]))
    bad = ~(off_px <= KEYPOINT_TOL_PX) | ~(off_depth <= 1e-3)
    if np.any(bad):
        k = int(np.argmax(bad))
        chk.add(f"{field_}[{k}]", f"[{uvd[k, 0]:.2f}, {uvd[k, 1]:.2f}, {uvd[k, 2]:.3f}] is not the projection of "
                f"3d_coords into camera {k} ([{proj[k, 0]:.2f}, {proj[k, 1]:.2f}, {proj[k, 2]:.3f}])")
        return None
    return uvd[:, :2]


def _parse_graph(data: dict, n: int, chk: _Checker) -> tuple[list[tuple[int, int]], list[int]]:
    """The valid support edges and the order of a scene of ``n`` bricks (graph rules: ``core_model.graph``)."""
    edges: list[tuple[int, int]] = []
    edges_raw = data.get("edges", [])
    if not isinstance(edges_raw, list):
        chk.add("edges", "expected a list of [i, j] pairs")
        edges_raw = []
    for e, pair in enumerate(edges_raw):
        if (not isinstance(pair, list) or len(pair) != 2 or not all(_is_int(x) for x in pair)):
            chk.add(f"edges[{e}]", f"expected [i, j] with integer brick indices, got {pair!r:.60}")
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
    if not isinstance(order_raw, list) or not all(_is_int(x) for x in order_raw):
        chk.add("order", "expected a list of brick indices")
    else:
        order = list(order_raw)
        if cycle is None:
            why = check_order(n, edges, order)
            if why:
                chk.add("order", why)
    return edges, order


def check_scene_files(scene: Scene, *, decode: bool = True) -> list[Problem]:
    """Problems of the files a scene's cameras name: missing, not a regular file, unreadable, not of the
    camera's size, and (``decode``) masks holding a label beyond the scene's brick count.

    ``decode`` reads every image whole (else only its header, for the size).
    """
    problems: list[Problem] = []
    folder = scene.path
    assert folder is not None
    for k, cam in enumerate(scene.cameras):
        for key in ("image", "mask", "depth"):
            name = getattr(cam, key)
            if not name:
                continue
            p = folder / name
            fld = f"cameras[{k}].{key}"
            try:
                regular_file(p)
                if p.suffix == ".npy":
                    try:
                        hw = np.load(p, mmap_mode="r", allow_pickle=False).shape[:2]
                    except Exception as e:  # noqa: BLE001 - any unreadable file is one problem line
                        raise UnreadableFileError(p, f"cannot read: {type(e).__name__}: {e}") from None
                    size = (hw[1], hw[0]) if len(hw) == 2 else None
                else:
                    size = image_size(p)
                    pixels = read_image(p) if decode else None
            except UnreadableFileError as e:
                problems.append(Problem(e.path, fld, e.reason))
                continue
            if size != (cam.width, cam.height):
                problems.append(
                    Problem(str(p), fld, f"image is {size[0] if size else '?'}x{size[1] if size else '?'}, "
                            f"camera says {cam.width}x{cam.height}")
                )
            elif key == "mask" and pixels is not None:
                labels = pixels if pixels.ndim == 2 else pixels[..., 0]
                top = int(labels.max(initial=0))
                if top > len(scene.bricks):
                    problems.append(Problem(str(p), fld, f"label {top} (brick index + 1) but the scene has "
                                            f"{len(scene.bricks)} bricks"))
    return problems


def _validate(folder: Path, *, decode_images: bool = True) -> tuple[Scene | None, list[Problem]]:
    data, problems = read_scene_json(folder)
    if problems:
        return None, problems
    scene, problems = parse_scene(data, folder)
    if scene is not None:
        problems += check_scene_files(scene, decode=decode_images)
    return scene, problems


def validate_scene(path: str | os.PathLike, *, decode_images: bool = True) -> list[Problem]:
    """All problems of a scene folder (empty list when it is valid)."""
    return _validate(Path(path), decode_images=decode_images)[1]


def validate_path(path: str | os.PathLike) -> list[Problem]:
    """Problems of a scene folder, or of a dataset folder (or folder of scenes) and all its scenes.

    Beyond each scene's own problems, a dataset's: a listed folder that is missing, a scene listed twice
    or in two splits (``core_model.dataset.split_problems``), and scenes of another library than the index
    names (or, without an index, than the first scene's). A file names the folder holding it
    (``scene/scene.json`` is the scene), as in ``core_model.dataset.scene_dirs``.
    """
    p = Path(path)
    if not p.exists():
        return [Problem(str(p), "", "not found")]
    if p.is_file():
        p = p.parent
    if is_scene_dir(p):
        return validate_scene(p)
    try:
        ds = load_dataset(p)
    except SceneFormatError as e:
        return e.problems
    problems: list[Problem] = split_problems(ds)
    missing = set(ds.missing())
    library = ds.library
    first = DATASET_FILE if is_dataset_dir(p) else f"scene {ds.scene_names[0]!r}"
    for n in ds.scene_names:
        if n in missing:
            problems.append(Problem(str(p / DATASET_FILE), "splits", f"scene folder {n!r} not found"))
            continue
        scene, found = _validate(p / n)
        problems.extend(found)
        if scene is None or any(q.field == "library" for q in found):
            continue
        if not library:  # a folder of scenes whose first scene names no library
            library, first = scene.library, f"scene {n!r}"
        elif scene.library != library:
            problems.append(Problem(str(p / n / SCENE_FILE), "library",
                                    f"{scene.library!r:.60}, but {first} uses {library!r:.60}: a dataset holds one library"))
    return problems
