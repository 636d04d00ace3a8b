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
``.annotation_history/`` (the last :data:`annotation.store.HISTORY_KEEP` versions). Reopening
restores the last state exactly, undo/redo stacks included.

Freedoms (the library's ``kind``): CLEVR bricks translate freely and turn about z; LEGO bricks sit
on the stud grid of :mod:`core_model.studs` (the grid ``sample_scenes.lego`` places them on; bottoms on
multiples of a plate, 0.4) with yaws in multiples of 90 degrees. Poses are projected onto these
freedoms by :meth:`Annotation.constrain`.

Concurrency: one ``annotate`` process per capture holds ``.annotation.lock`` (:mod:`annotation.lock`;
a second process is refused with the holder's pid); inside that process all browser tabs edit the
same state object under one lock, each change applied on top of the latest state and broadcast to
every tab, so no tab's change is lost. ``annotation.json`` also carries a revision number that a save
checks.

Beside this module: :mod:`annotation.bricks` (brick poses, nudges, clicks, support graph and order,
on ``core_model.graph``), :mod:`annotation.store` (the file and its history), :mod:`annotation.export`
(the scene written into a dataset), :mod:`annotation.errors` (errors and number checks).
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import os
import threading
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from core_model.geometry import triangulate
from core_model.graph import check_order, find_cycle
from core_model.library import BrickLibrary, Shape, load_library
from core_model.scene import Scene, load_scene

from .bricks import (
    NUDGE, NUDGE_AXES, AnnotatedBrick, build_order, click_rays, nudge_step, project_pose, support_edges, support_height,
)
from .errors import AnnotationError, CaptureLockedError, ConflictError, finite_number, finite_vector
from .lock import LOCK_FILE, CaptureLock
from .store import ANNOTATION_FILE, ANNOTATION_FORMAT, HISTORY_DIR, UNDO_KEEP, disk_revision, restore, write_annotation

__all__ = ["ANNOTATION_FILE", "HISTORY_DIR", "LOCK_FILE", "NUDGE", "NUDGE_AXES", "AnnotatedBrick", "Annotation",
           "AnnotationError", "CaptureLockedError", "ConflictError", "finite_number", "finite_vector"]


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

    def _restore(self) -> None:
        data, messages = restore(self.path, self.library, self._apply_snapshot)
        self.messages += messages
        if data is not None:
            self.revision = int(data.get("revision", 0))
            self.undo_stack = list(data.get("undo", []))
            self.redo_stack = list(data.get("redo", []))

    def save(self) -> Path:
        """Write ``annotation.json`` atomically (revision + 1) and keep a copy in the history folder."""
        with self.lock:
            disk = disk_revision(self.path)
            if disk is not None and disk != self.revision:
                raise ConflictError(f"{self.file}: changed by another process (revision {disk}, this session has "
                                    f"{self.revision}); reopen the capture")
            self.revision += 1
            return write_annotation(self.path, self.to_dict())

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
            self.edges = support_edges(self.bricks, self.library)
        self.edges = [(i, j) for i, j in self.edges if i < n and j < n]
        if find_cycle(n, self.edges) is not None:
            raise AnnotationError("edges: the support graph would have a cycle")
        if check_order(n, self.edges, self.order) is not None:
            self.order = build_order(self.bricks, self.library, self.edges)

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
        return project_pose(self.library, s, finite_vector(position, 3, "position"), finite_number(yaw, "yaw"))

    def support_height(self, i: int) -> float:
        """z of the surface that brick i would rest on (:func:`annotation.bricks.support_height`)."""
        return support_height(self.bricks, self.library, i)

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
        delta, dyaw = nudge_step(self.kind, axis, coarse)
        self.move(i, delta, dyaw)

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
        i = self._index(i)
        origins, dirs = click_rays(self.scene.cameras, clicks)
        point, residual = triangulate(origins, dirs)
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
        """The annotated scene and its masks (:func:`annotation.export.annotated_scene`)."""
        from .export import annotated_scene

        return annotated_scene(self, grabcut=grabcut, annotator=annotator)

    def export(self, dataset: str | os.PathLike, *, annotator: str | None = None, name: str | None = None,
               split: str = "test", grabcut: bool = False) -> Path:
        """Write the annotated scene into dataset folder ``dataset`` (:func:`annotation.export.export_annotation`)."""
        from .export import export_annotation

        return export_annotation(self, dataset, annotator=annotator, name=name, split=split, grabcut=grabcut)
