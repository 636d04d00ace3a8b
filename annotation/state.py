"""Annotation state of a capture and the operations that the UI buttons call.

A capture is a scene folder (``scene.json`` with cameras and no bricks, ``view_{k}.png``, optional
``depth_{k}.npy``) plus ``annotation.json``, the annotation state::

    from annotation.state import Annotation
    ann = Annotation.open("captures/tower")      # takes the capture's lock (see docs/annotation.md)
    i = ann.add_brick("cube", "red", position=[0.5, 0.2, 0.0])   # snapped onto the ground
    ann.move(i, [0.1, 0, 0], dyaw=0.2); ann.nudge(i, "x+", coarse=True); ann.snap(i)
    ann.place_by_clicks(i, [(0, 120.5, 88.0), (2, 301.0, 140.2)])   # -> triangulation residual
    ann.undo(); ann.redo()
    ann.export("datasets/real", annotator="ada")                # a valid scene in a dataset folder
    ann.close()

Every operation is checked (finite numbers, known shapes, indices in range), recorded for undo,
and saved at once: ``annotation.json`` is replaced atomically and a copy is kept in
``.annotation_history/`` (the last :data:`HISTORY_KEEP` versions). Reopening restores the last
state exactly, undo/redo stacks included.

Freedoms (the library's ``kind``): CLEVR bricks translate freely and turn about z; LEGO bricks sit
on the stud grid (stud cells between integer x, y, as ``sample_scenes.lego`` places them; bottoms on multiples of a plate, 0.4) with yaws in
multiples of 90 degrees. Poses are projected onto these freedoms by :meth:`Annotation.constrain`.

Concurrency: one ``annotate`` process per capture holds ``.annotation.lock`` (a second process is
refused with the holder's pid); inside that process all browser tabs edit the same state object
under one lock, each change applied on top of the latest state and broadcast to every tab, so no
tab's change is lost. ``annotation.json`` also carries a revision number that a save checks.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import getpass
import json
import math
import os
import socket
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from core_model.errors import InputError
from core_model.geometry import pixel_rays, quat_from_yaw, wrap_angle
from core_model.io import atomic_write_json
from core_model.library import LEGO_PLATE_HEIGHT, BrickLibrary, Shape, load_library
from core_model.scene import Scene, check_order, find_cycle, load_scene

ANNOTATION_FILE = "annotation.json"
ANNOTATION_FORMAT = "neural-assembler-annotation"
HISTORY_DIR = ".annotation_history"
LOCK_FILE = ".annotation.lock"
HISTORY_KEEP = 10
UNDO_KEEP = 100
CONTACT_TOL = 0.1  # world units: a bottom this close to a top counts as resting on it

#: nudge steps (translation in world units, yaw in radians) per library kind: (fine, coarse)
NUDGE = {
    "clevr": {"move": (0.02, 0.25), "yaw": (math.radians(1.0), math.radians(15.0))},
    "lego": {"move": (1.0, 2.0), "yaw": (math.pi / 2, math.pi / 2)},
}
NUDGE_AXES = ("x+", "x-", "y+", "y-", "z+", "z-", "yaw+", "yaw-")


class AnnotationError(InputError):
    """A bad operation or bad input (one line naming the field)."""


class CaptureLockedError(AnnotationError):
    """Another process is annotating the same capture."""


class ConflictError(AnnotationError):
    """``annotation.json`` was changed by someone else since it was loaded."""


# ----------------------------------------------------------------------------- bricks


@dataclass
class AnnotatedBrick:
    """One annotated brick: library shape and texture, body-centre position (3,) and yaw (radians)."""

    shape: str
    texture: str
    position: np.ndarray
    yaw: float

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) w, x, y, z."""
        return quat_from_yaw(self.yaw)

    def to_dict(self) -> dict:
        return {"shape": self.shape, "texture": self.texture,
                "position": [float(x) for x in self.position], "yaw": float(self.yaw)}

    @staticmethod
    def from_dict(d: dict) -> "AnnotatedBrick":
        return AnnotatedBrick(str(d["shape"]), str(d["texture"]), np.asarray(d["position"], float), float(d["yaw"]))


def finite_vector(value, n: int, field_: str) -> np.ndarray:
    """``value`` as (n,) float64, or :class:`AnnotationError` naming ``field_`` when not n finite numbers."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise AnnotationError(f"{field_}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise AnnotationError(f"{field_}: expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise AnnotationError(f"{field_}: numbers must be finite, got {arr.tolist()}")
    return arr


def finite_number(value, field_: str) -> float:
    return float(finite_vector([value], 1, field_)[0])


def _footprint_samples(shape: Shape, position: np.ndarray, yaw: float, n: int = 9, shrink: float = 0.9) -> np.ndarray:
    """(M, 2) world xy points covering the shape's footprint (shrunk so touching sides do not overlap)."""
    sx, sy = shape.footprint
    g = (np.arange(n) + 0.5) / n - 0.5
    local = np.stack(np.meshgrid(g * sx * shrink, g * sy * shrink), -1).reshape(-1, 2)
    if shape.kind == "cylinder":
        local = local[np.hypot(local[:, 0] / (sx / 2), local[:, 1] / (sy / 2)) <= shrink]
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + position[:2]


def _inside_footprint(shape: Shape, position: np.ndarray, yaw: float, xy: np.ndarray) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = (xy - position[:2]) @ np.array([[c, -s], [s, c]])
    sx, sy = shape.footprint
    if shape.kind == "cylinder":
        return np.hypot(local[:, 0] / (sx / 2), local[:, 1] / (sy / 2)) <= 1.0
    return (np.abs(local[:, 0]) <= sx / 2) & (np.abs(local[:, 1]) <= sy / 2)


def footprints_overlap(a: AnnotatedBrick, sa: Shape, b: AnnotatedBrick, sb: Shape) -> bool:
    """Whether the ground footprints of two bricks overlap (more than touching)."""
    return bool(np.any(_inside_footprint(sb, b.position, b.yaw, _footprint_samples(sa, a.position, a.yaw))))


def support_graph(bricks: Sequence[AnnotatedBrick], library: BrickLibrary, tol: float = CONTACT_TOL) -> list[tuple[int, int]]:
    """Edges (i, j): brick j rests on brick i (j's bottom within ``tol`` of i's top, footprints overlap)."""
    edges = []
    for i, bi in enumerate(bricks):
        si = library.shapes[bi.shape]
        top = bi.position[2] + si.height / 2
        for j, bj in enumerate(bricks):
            if i == j:
                continue
            sj = library.shapes[bj.shape]
            if abs(bj.position[2] - sj.height / 2 - top) <= tol and footprints_overlap(bj, sj, bi, si):
                edges.append((i, j))
    return edges


def assembly_order(bricks: Sequence[AnnotatedBrick], library: BrickLibrary, edges: Sequence[tuple[int, int]]) -> list[int]:
    """A valid order for ``edges``: topological, lower bottoms first, then index."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(range(len(bricks)))
    g.add_edges_from(edges)
    bottoms = [b.position[2] - library.shapes[b.shape].height / 2 for b in bricks]
    return list(nx.lexicographical_topological_sort(g, key=lambda n: (round(bottoms[n], 4), n)))


# ----------------------------------------------------------------------------- lock


class CaptureLock:
    """``CAPTURE/.annotation.lock`` holding the pid of the annotating process (stale locks are taken over)."""

    def __init__(self, folder: Path):
        self.path = folder / LOCK_FILE
        self.held = False

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder and holder.get("host") == socket.gethostname() and not _pid_alive(holder.get("pid")):
                    self.path.unlink(missing_ok=True)  # stale: its process is gone
                    continue
                who = f"process {holder.get('pid')} on {holder.get('host')}" if holder else "another process"
                raise CaptureLockedError(
                    f"{self.path.parent}: already being annotated by {who} (lock file {self.path}); "
                    "close that one, or delete the lock file if it is stale") from None
            with os.fdopen(fd, "w") as f:
                json.dump({"pid": os.getpid(), "host": socket.gethostname(),
                           "since": _dt.datetime.now().isoformat(timespec="seconds")}, f)
            self.held = True
            return

    def _holder(self) -> dict | None:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None

    def release(self) -> None:
        if self.held:
            holder = self._holder()
            if holder and holder.get("pid") == os.getpid():
                self.path.unlink(missing_ok=True)
            self.held = False


def _pid_alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ----------------------------------------------------------------------------- the annotation


class Annotation:
    """The annotation of one capture folder: bricks, support graph, order, undo/redo, autosave."""

    def __init__(self, capture: Path, scene: Scene, library: BrickLibrary):
        self.path = capture
        self.scene = scene
        self.library = library
        self.bricks: list[AnnotatedBrick] = []
        self.edges: list[tuple[int, int]] = []
        self.edges_edited = False
        self.order: list[int] = []
        self.revision = 0
        self.undo_stack: list[dict] = []
        self.redo_stack: list[dict] = []
        self.lock = threading.RLock()
        self.last_residual: float | None = None
        self.messages: list[str] = []  # problems met while opening (shown by the UI)
        self._listeners: list[Callable[[str], None]] = []
        self._file_lock: CaptureLock | None = None
        self._renderer = None

    # ------------------------------------------------------------------ open / save

    @classmethod
    def open(cls, capture: str | os.PathLike, *, lock: bool = True) -> "Annotation":
        """Open a capture folder; restores ``annotation.json`` (or starts empty). Takes the lock."""
        folder = Path(capture)
        scene = load_scene(folder, check_files=False)
        ann = cls(folder, scene, load_library(scene.library))
        if lock:
            ann._file_lock = CaptureLock(folder)
            ann._file_lock.acquire()
        try:
            ann._restore()
        except BaseException:
            ann.close()
            raise
        return ann

    def close(self) -> None:
        if self._file_lock is not None:
            self._file_lock.release()
            self._file_lock = None
        if self._renderer is not None and hasattr(self._renderer, "close"):
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> "Annotation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def kind(self) -> str:
        return self.library.kind

    @property
    def file(self) -> Path:
        return self.path / ANNOTATION_FILE

    def snapshot(self) -> dict:
        """The undoable part of the state as plain JSON data."""
        return {"bricks": [b.to_dict() for b in self.bricks], "edges": [list(e) for e in self.edges],
                "edges_edited": self.edges_edited, "order": list(self.order)}

    def _apply_snapshot(self, snap: dict) -> None:
        self.bricks = [AnnotatedBrick.from_dict(b) for b in snap["bricks"]]
        self.edges = [tuple(e) for e in snap["edges"]]
        self.edges_edited = bool(snap["edges_edited"])
        self.order = list(snap["order"])

    def to_dict(self) -> dict:
        return {"format": ANNOTATION_FORMAT, "version": 1, "revision": self.revision,
                "library": self.scene.library, "saved": _dt.datetime.now().isoformat(timespec="seconds"),
                **self.snapshot(), "undo": self.undo_stack[-UNDO_KEEP:], "redo": self.redo_stack[-UNDO_KEEP:]}

    def _read(self, f: Path) -> dict:
        data = json.loads(f.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or data.get("format") != ANNOTATION_FORMAT:
            raise ValueError(f"format is not {ANNOTATION_FORMAT!r}")
        for b in data["bricks"]:
            if b["shape"] not in self.library.shapes or b["texture"] not in self.library.textures:
                raise ValueError(f"unknown shape or texture {b['shape']!r}/{b['texture']!r}")
        return data

    def _restore(self) -> None:
        candidates = [self.file] + sorted((self.path / HISTORY_DIR).glob("annotation.*.json"), reverse=True)
        for f in candidates:
            if not f.exists():
                continue
            try:
                data = self._read(f)
                self._apply_snapshot(data)
            except (OSError, ValueError, KeyError, TypeError) as e:
                self.messages.append(f"{f}: cannot read ({e}); trying an earlier version")
                continue
            self.revision = int(data.get("revision", 0))
            self.undo_stack = list(data.get("undo", []))
            self.redo_stack = list(data.get("redo", []))
            if f != self.file:
                self.messages.append(f"{self.file}: restored revision {self.revision} from {f}")
            return

    def _disk_revision(self) -> int | None:
        try:
            return int(json.loads(self.file.read_text(encoding="utf-8")).get("revision", 0))
        except (OSError, ValueError, AttributeError):
            return None

    def save(self) -> Path:
        """Write ``annotation.json`` atomically (revision + 1) and keep a copy in the history folder."""
        with self.lock:
            disk = self._disk_revision()
            if disk is not None and disk != self.revision:
                raise ConflictError(f"{self.file}: changed by another process (revision {disk}, this session has "
                                    f"{self.revision}); reopen the capture")
            self.revision += 1
            data = self.to_dict()
            hist = self.path / HISTORY_DIR
            atomic_write_json(hist / f"annotation.{self.revision:06d}.json", data)
            atomic_write_json(self.file, data)
            for old in sorted(hist.glob("annotation.*.json"))[:-HISTORY_KEEP]:
                old.unlink(missing_ok=True)
            return self.file

    def on_change(self, fn: Callable[[str], None]) -> None:
        """Call ``fn(label)`` after every change (the UI redraws every tab from it)."""
        self._listeners.append(fn)

    @contextlib.contextmanager
    def _change(self, label: str) -> Iterator[None]:
        with self.lock:
            before = self.snapshot()
            try:
                yield
                self._normalise()
            except BaseException:
                self._apply_snapshot(before)
                raise
            if self.snapshot() == before:
                return
            self.undo_stack.append(before)
            del self.undo_stack[:-UNDO_KEEP]
            self.redo_stack.clear()
            self.save()
        for fn in list(self._listeners):
            fn(label)

    def _normalise(self) -> None:
        """Re-derive what follows from the geometry: edges (unless edited by hand) and the order."""
        n = len(self.bricks)
        if not self.edges_edited:
            self.edges = support_graph(self.bricks, self.library)
        self.edges = [(i, j) for i, j in self.edges if i < n and j < n]
        if find_cycle(n, self.edges) is not None:
            raise AnnotationError("edges: the support graph would have a cycle")
        if check_order(n, self.edges, self.order) is not None:
            self.order = assembly_order(self.bricks, self.library, self.edges)

    # ------------------------------------------------------------------ undo / redo

    def undo(self) -> bool:
        """Go back one change; False when there is none."""
        return self._step(self.undo_stack, self.redo_stack, "undo")

    def redo(self) -> bool:
        return self._step(self.redo_stack, self.undo_stack, "redo")

    def _step(self, source: list, target: list, label: str) -> bool:
        with self.lock:
            if not source:
                return False
            target.append(self.snapshot())
            self._apply_snapshot(source.pop())
            self.save()
        for fn in list(self._listeners):
            fn(label)
        return True

    # ------------------------------------------------------------------ freedoms

    def _index(self, i) -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= int(i) < len(self.bricks):
            raise AnnotationError(f"brick: no brick {i!r} (the capture has {len(self.bricks)})")
        return int(i)

    def _shape(self, name: str) -> Shape:
        if name not in self.library.shapes:
            raise AnnotationError(f"shape: unknown shape {name!r} (library {self.library.name}: "
                                  f"{', '.join(self.library.shapes)})")
        return self.library.shapes[name]

    def constrain(self, shape: str, position, yaw: float) -> tuple[np.ndarray, float]:
        """Project a pose onto the brick's freedoms: (3,) position, yaw (radians, wrapped to [-pi, pi))."""
        s = self._shape(shape)
        p = finite_vector(position, 3, "position").copy()
        yaw = finite_number(yaw, "yaw")
        if self.kind == "lego":
            q = int(round(yaw / (math.pi / 2)))
            yaw = float(wrap_angle(q * math.pi / 2))
            nx, ny = (s.footprint if q % 2 == 0 else s.footprint[::-1])
            for axis, n_studs in ((0, nx), (1, ny)):
                off = (n_studs / 2) % 1.0
                p[axis] = round(p[axis] - off) + off
            bottom = max(0.0, round((p[2] - s.height / 2) / LEGO_PLATE_HEIGHT) * LEGO_PLATE_HEIGHT)
            p[2] = bottom + s.height / 2
        else:
            yaw = float(wrap_angle(yaw))
        return p, yaw

    def support_height(self, i: int) -> float:
        """z of the surface that brick i would rest on: the highest top below its centre whose
        footprint overlaps it, else the ground (0)."""
        b = self.bricks[i]
        s = self.library.shapes[b.shape]
        best = 0.0
        for j, o in enumerate(self.bricks):
            if j == i:
                continue
            so = self.library.shapes[o.shape]
            top = o.position[2] + so.height / 2
            if top <= b.position[2] + 1e-6 and top > best and footprints_overlap(b, s, o, so):
                best = top
        return float(best)

    # ------------------------------------------------------------------ operations (UI buttons)

    def add_brick(self, shape: str, texture: str, position=None, yaw: float = 0.0, *, snap: bool = True) -> int:
        """Add a brick; without ``position`` it goes at the origin. Snapped onto what lies below. Returns its index."""
        s = self._shape(shape)
        if texture not in self.library.textures:
            raise AnnotationError(f"texture: unknown texture {texture!r} (library {self.library.name}: "
                                  f"{', '.join(self.library.textures)})")
        pos = np.array([0.0, 0.0, s.height / 2]) if position is None else finite_vector(position, 3, "position")
        with self._change("add"):
            p, y = self.constrain(shape, pos, yaw)
            self.bricks.append(AnnotatedBrick(shape, texture, p, y))
            i = len(self.bricks) - 1
            if snap:
                self._snap(i)
        return i

    def remove_brick(self, i: int) -> None:
        i = self._index(i)
        with self._change("remove"):
            del self.bricks[i]
            re = lambda k: k - 1 if k > i else k  # noqa: E731
            self.edges = [(re(a), re(b)) for a, b in self.edges if i not in (a, b)]
            self.order = [re(k) for k in self.order if k != i]

    def set_shape(self, i: int, shape: str) -> None:
        i = self._index(i)
        self._shape(shape)
        with self._change("shape"):
            b = self.bricks[i]
            b.shape = shape
            b.position, b.yaw = self.constrain(shape, b.position, b.yaw)

    def set_texture(self, i: int, texture: str) -> None:
        i = self._index(i)
        if texture not in self.library.textures:
            raise AnnotationError(f"texture: unknown texture {texture!r}")
        with self._change("texture"):
            self.bricks[i].texture = texture

    def set_pose(self, i: int, position=None, yaw: float | None = None) -> None:
        """Set a brick's pose (projected onto its freedoms; a rotation other than yaw cannot be set)."""
        i = self._index(i)
        b = self.bricks[i]
        pos = b.position if position is None else finite_vector(position, 3, "position")
        y = b.yaw if yaw is None else finite_number(yaw, "yaw")
        with self._change("move"):
            b.position, b.yaw = self.constrain(b.shape, pos, y)

    def move(self, i: int, delta=(0.0, 0.0, 0.0), dyaw: float = 0.0) -> None:
        i = self._index(i)
        b = self.bricks[i]
        self.set_pose(i, b.position + finite_vector(delta, 3, "delta"), b.yaw + finite_number(dyaw, "dyaw"))

    def nudge(self, i: int, axis: str, *, coarse: bool = False) -> None:
        """Keyboard-style nudge: ``axis`` in ``NUDGE_AXES``, fine or coarse step (see ``NUDGE``)."""
        if axis not in NUDGE_AXES:
            raise AnnotationError(f"axis: expected one of {', '.join(NUDGE_AXES)}, got {axis!r}")
        steps = NUDGE[self.kind]
        sign = 1.0 if axis.endswith("+") else -1.0
        if axis.startswith("yaw"):
            self.move(i, dyaw=sign * steps["yaw"][int(coarse)])
            return
        d = np.zeros(3)
        step = steps["move"][int(coarse)]
        if axis[0] == "z" and self.kind == "lego":
            step = LEGO_PLATE_HEIGHT * (3 if coarse else 1)
        d["xyz".index(axis[0])] = sign * step
        self.move(i, d)

    def _snap(self, i: int) -> float:
        b = self.bricks[i]
        b.position = b.position.copy()
        b.position[2] = self.support_height(i) + self.library.shapes[b.shape].height / 2
        return float(b.position[2])

    def snap(self, i: int) -> float:
        """Drop brick i onto the ground or onto the top of the brick below it. Returns its new centre z."""
        i = self._index(i)
        with self._change("snap"):
            z = self._snap(i)
        return z

    def place_by_clicks(self, i: int, clicks: Sequence[tuple[int, float, float]]) -> float:
        """Put brick i's centre where the rays through clicked pixels meet.

        ``clicks``: (view index, u, v) pixels of the brick centre in two or more views. The point is
        ``core_model.geometry.triangulate`` of the rays, then projected onto the brick's freedoms.
        Returns the triangulation residual (world units), also kept in ``last_residual``.
        """
        from core_model.geometry import triangulate

        i = self._index(i)
        views = set()
        origins, dirs = [], []
        for n, click in enumerate(clicks):
            if not isinstance(click, (tuple, list)) or len(click) != 3:
                raise AnnotationError(f"clicks[{n}]: expected (view, u, v), got {click!r}")
            k = click[0]
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.scene.num_views:
                raise AnnotationError(f"clicks[{n}].view: no view {k!r} (the capture has {self.scene.num_views})")
            cam = self.scene.cameras[k]
            uv = finite_vector(click[1:], 2, f"clicks[{n}].uv")
            if not (0 <= uv[0] <= cam.width and 0 <= uv[1] <= cam.height):
                raise AnnotationError(f"clicks[{n}].uv: pixel {uv.tolist()} outside the {cam.width}x{cam.height} photo")
            o, d = pixel_rays(cam.K, cam.world_from_camera, uv[None])
            origins.append(o[0])
            dirs.append(d[0])
            views.add(int(k))
        if len(views) < 2:
            raise AnnotationError("clicks: click the brick centre in at least two different photos")
        point, residual = triangulate(np.array(origins), np.array(dirs))
        self.set_pose(i, np.asarray(point, float), self.bricks[i].yaw)
        self.last_residual = float(residual)
        return self.last_residual

    # ------------------------------------------------------------------ support graph

    def derive_graph(self) -> list[tuple[int, int]]:
        """Re-derive the support graph from the geometry (drops hand edits). Returns the edges."""
        with self._change("derive graph"):
            self.edges_edited = False
        return list(self.edges)

    def set_edges(self, edges: Sequence[Sequence[int]]) -> None:
        """Replace the support graph by hand (kept until :meth:`derive_graph`). Cycles are refused."""
        n = len(self.bricks)
        clean = []
        for e, pair in enumerate(edges):
            if (len(pair) != 2 or not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in pair)
                    or not all(0 <= x < n for x in pair) or pair[0] == pair[1]):
                raise AnnotationError(f"edges[{e}]: expected [i, j] with two different brick indices below {n}, got {pair!r}")
            clean.append((int(pair[0]), int(pair[1])))
        with self._change("edit graph"):
            self.edges = list(dict.fromkeys(clean))
            self.edges_edited = True

    def add_edge(self, i: int, j: int) -> None:
        self.set_edges([*self.edges, (i, j)])

    def remove_edge(self, i: int, j: int) -> None:
        if (i, j) not in self.edges:
            raise AnnotationError(f"edges: no edge [{i}, {j}]")
        self.set_edges([e for e in self.edges if e != (i, j)])

    def set_order(self, order: Sequence[int]) -> None:
        """Set the assembly order by hand; refused unless it is valid for the support graph."""
        order = [int(x) for x in order]
        why = check_order(len(self.bricks), self.edges, order)
        if why:
            raise AnnotationError(f"order: {why}")
        with self._change("order"):
            self.order = order

    # ------------------------------------------------------------------ model, depth

    def pre_annotate(self, checkpoint: str | os.PathLike | None = None, *, replace: bool = True) -> int:
        """Run the model on the capture and start from its bricks (projected onto the freedoms).

        Returns the number of bricks added. Undoable like any change.
        """
        from core_model.checkpoint import bundled_checkpoint_path, load_model
        from core_model.predict import predict_scene

        if checkpoint is None and self.scene.library in ("clevr", "lego"):
            checkpoint = bundled_checkpoint_path(self.scene.library)
        raw = load_model(checkpoint).run(self.scene)
        pred = predict_scene(raw, self.scene, self.library)
        with self._change("pre-annotate"):
            if replace:
                self.bricks, self.edges, self.order, self.edges_edited = [], [], [], False
            for pb in pred.bricks:
                if pb.shape not in self.library.shapes or pb.texture not in self.library.textures:
                    continue
                p, y = self.constrain(pb.shape, np.asarray(pb.position, float), float(pb.yaw))
                self.bricks.append(AnnotatedBrick(pb.shape, pb.texture, p, y))
        return len(pred.bricks)

    def refine_icp(self, i: int, points: np.ndarray, **kwargs) -> dict:
        """Refine brick i's pose by ICP against the fused depth ``points`` (N, 3) (see annotation.depth)."""
        from .depth import refine_pose_icp

        i = self._index(i)
        b = self.bricks[i]
        res = refine_pose_icp(points, self.library.shapes[b.shape], b.position, b.yaw, **kwargs)
        self.set_pose(i, res["position"], res["yaw"])
        return res

    # ------------------------------------------------------------------ rendering, export

    @property
    def renderer(self):
        if self._renderer is None:
            from core_model.sim.render import default_renderer

            self._renderer = default_renderer(self.library)
        return self._renderer

    def render_masks(self) -> list[np.ndarray]:
        """(H, W) int32 masks (brick index + 1) of the current bricks in every view."""
        with self.lock:
            bricks = copy.deepcopy(self.bricks)
        if not bricks:
            return [np.zeros((c.height, c.width), np.int32) for c in self.scene.cameras]
        return self.renderer.render(self.scene.cameras, bricks).masks

    def to_scene(self, *, grabcut: bool = False, annotator: str | None = None) -> tuple[Scene, list[np.ndarray]]:
        """The annotated scene (cameras of the capture, bricks with rendered keypoints and visibility) and its masks."""
        from core_model.scene import Brick

        from core_model.sim.render import observations

        from .render import refine_masks_grabcut

        with self.lock:
            bricks = copy.deepcopy(self.bricks)
            edges, order, revision = list(self.edges), list(self.order), self.revision
        masks = None
        if grabcut and bricks:
            rendered = self.renderer.render(self.scene.cameras, bricks).masks
            masks = [refine_masks_grabcut(self.scene.image(k), m) for k, m in enumerate(rendered)]
        obs = observations(self.scene.cameras, bricks, self.library, self.renderer, masks=masks)
        out = [Brick(b.shape, b.texture, b.position.copy(), b.quaternion, b.yaw, obs.keypoints[i],
                     obs.visible_pixels[i], obs.visible_fraction[i]) for i, b in enumerate(bricks)]
        cams = copy.deepcopy(self.scene.cameras)
        for k, c in enumerate(cams):
            c.mask = f"mask_{k}.png"
        scene = Scene(self.scene.library, cams, out, edges, order,
                      source={**self.scene.source, "capture": str(self.path.resolve())}, path=self.scene.path,
                      name=self.path.name,
                      annotation={"annotator": annotator or _default_annotator(),
                                  "time": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
                                  "tool": "neural-assembler annotate", "revision": revision,
                                  "masks": "grabcut" if grabcut else "rendered"})
        return scene, obs.masks

    def export(self, dataset: str | os.PathLike, *, annotator: str | None = None, name: str | None = None,
               split: str = "test", grabcut: bool = False) -> Path:
        """Write the annotated scene into dataset folder ``dataset`` (``dataset.json`` updated).

        The scene is checked by ``core_model.scene.validate_scene``; returns the scene folder.
        """
        from core_model.scene import (
            DATASET_FILE,
            SceneFormatError,
            is_dataset_dir,
            load_dataset,
            save_dataset_index,
            validate_scene,
        )

        name = name or self.path.name
        if not name or "/" in name or "\\" in name or name in (".", "..") or name.startswith("."):
            raise AnnotationError(f"name: {name!r} is not a scene folder name")
        if not self.bricks:
            raise AnnotationError(f"{self.path}: nothing to export, the capture has no bricks yet")
        ds = Path(dataset)
        scene, masks = self.to_scene(grabcut=grabcut, annotator=annotator)
        splits: dict[str, list[str]] = {}
        generator: dict = {}
        if is_dataset_dir(ds):
            old = load_dataset(ds)
            if old.library and old.library != scene.library:
                raise AnnotationError(f"{ds / DATASET_FILE}: library: dataset is {old.library!r}, capture is {scene.library!r}")
            splits, generator = old.splits, old.generator
        import shutil

        from core_model.scene import save_scene

        # Write and validate beside the target first, so a refused export leaves the dataset as it was.
        staging = ds / f".{name}.export"
        shutil.rmtree(staging, ignore_errors=True)
        save_scene(scene, staging, masks=masks)
        problems = validate_scene(staging)
        if problems:
            shutil.rmtree(staging, ignore_errors=True)
            raise SceneFormatError(problems)
        folder = save_scene(load_scene(staging), ds / name)
        shutil.rmtree(staging, ignore_errors=True)
        splits.setdefault(split, [])
        if name not in splits[split]:
            splits[split].append(name)
        generator = {**generator, "tool": "neural-assembler annotate"}
        all_names = {n for v in splits.values() for n in v}
        save_dataset_index(ds, library=scene.library, splits=splits, generator=generator,
                           counts={"scenes": len(all_names)})
        return folder


def _default_annotator() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no user database entry
        return "unknown"
