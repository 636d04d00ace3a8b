"""The browser inspector: one scene and its prediction in viser, with per-brick, per-view, DAG, metrics
and dataset panels (docs/inspector.md).

    from viewers.inspector import Inspector
    from viewers.loading import open_path
    inspector = Inspector(open_path("sample_scenes/data/clevr"), host="127.0.0.1", port=8080)
    inspector.serve_forever()          # Ctrl+C stops it

Everything the inspector shows that is computed (triangulated positions, assembly order, correctness,
metrics) comes from ``core_model.predict.repose`` and ``core_model.metrics`` through
:mod:`viewers.scoring`: the viewer never re-derives it. Scene nodes (``self.server.scene``):

====================  =======================================================================
``/cameras/view_k``   frustum with the view's image (JPEG); click = move the browser camera there
``/rays/used``        keypoint rays of views above the threshold, coloured by confidence
``/rays/faint``       rays of views below the threshold, pale (hidden by "hide faint rays")
``/rays/selected``    rays of the selected brick, thick and yellow
``/pred/brick_i``     predicted brick i: library mesh, texture colour, predicted pose (click = select)
``/pred/wrong_i``     red wireframe around a predicted brick that is wrong
``/truth/brick_j``    true brick j as a transparent ghost
``/errors/lines``     predicted centre -> matched true centre
``/labels/brick_i``   "i shape texture" (+ "WRONG")
``/selection``        yellow wireframe around the selected brick
====================  =======================================================================
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np
import viser

from core_model.geometry import matrix_to_quat, pixel_rays
from core_model.library import BrickLibrary, load_library
from core_model.prediction import Prediction
from core_model.scene import Scene

from .dag import confidence_figure, dag_figure
from .loading import DEFAULT_THRESHOLD, SceneEntry
from .overlays import brick_colors, confidence_color, draw_view
from .scoring import SceneScore, score_scene

LAYERS = ("images", "rays", "predicted", "truth", "labels", "error lines")
_LAYER_NODE = {"rays": "/rays", "predicted": "/pred", "truth": "/truth", "labels": "/labels",
               "error lines": "/errors"}
FRUSTUM_IMAGE_WIDTH = 320
PANEL_IMAGE_WIDTH = 400
JPEG_QUALITY = 80
GHOST = (150, 150, 150)
WRONG_RGB = (230, 30, 30)
SELECT_RGB = (255, 212, 0)


def _resize(img: np.ndarray, width: int) -> np.ndarray:
    h, w = img.shape[:2]
    if w <= width:
        return img
    return cv2.resize(img, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)


@dataclass
class _Current:
    """What is on screen: the entry, its library, the prediction at the current threshold, its score."""

    entry: SceneEntry
    scene: Scene
    library: BrickLibrary
    base: Prediction
    pred: Prediction
    score: SceneScore | None
    images: list[np.ndarray]
    colors: np.ndarray
    nodes: dict = field(default_factory=dict)


class Inspector:
    """A viser server showing one :class:`SceneEntry` at a time (see the module docstring).

    Args:
        entries: the scenes (from :func:`viewers.loading.open_path`); broken ones are listed with their error.
        host, port: where the server binds. Binding anything but 127.0.0.1/localhost warns: the UI has no
            authentication.
        threshold: initial view-confidence threshold (default: the first prediction's own threshold).
        verbose: let viser print its banner (the URL).
    """

    def __init__(
        self,
        entries: list[SceneEntry],
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        threshold: float | None = None,
        verbose: bool = True,
    ):
        if not entries:
            raise ValueError("no scenes to show")
        if host not in ("127.0.0.1", "localhost", "::1"):
            warnings.warn(f"binding {host}: the inspector UI has no authentication; anyone who can reach "
                          f"this port can see the data", stacklevel=2)
        self.entries = entries
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose, label="Neural Assembler inspector")
        self.server.scene.set_up_direction("+z")
        self._lock = threading.RLock()
        self.index = -1
        self.selected: int | None = None
        self.cur: _Current | None = None
        self._scores: dict[int, SceneScore | None] = {}
        self._threshold0 = threshold
        self._camera_set = False
        self.last_timing: dict = {}
        self.server.scene.add_grid("/grid", width=20, height=20, cell_size=1.0, section_size=5.0,
                                   plane_color=(235, 235, 235), plane_opacity=0.3)
        self._groups = {g: self.server.scene.add_frame(g, show_axes=False) for g in ("/cameras", *_LAYER_NODE.values())}
        self._build_gui()
        first = next((i for i, e in enumerate(entries) if e.ok), 0)
        self.show(first)

    # ------------------------------------------------------------------ public

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'localhost' if host in ('0.0.0.0', '127.0.0.1') else host}:{self.server.get_port()}"

    def serve_forever(self) -> None:
        """Block until Ctrl+C (or SIGTERM), then stop the server."""
        from .serving import serve_until_interrupted

        serve_until_interrupted(self.stop, started=f"Inspector running at {self.url}  (Ctrl+C to stop)",
                                stopping="stopping the inspector")

    def stop(self) -> None:
        self.server.stop()

    def show(self, index: int) -> None:
        """Show entry ``index`` (keeps the camera, the layer settings, the threshold)."""
        with self._lock:
            t0 = time.perf_counter()
            self.index = index
            self.selected = None
            self._clear_scene()
            entry = self.entries[index]
            self.cur = None
            if entry.ok:
                scene, base = entry.scene, entry.prediction
                lib = load_library(scene.library)
                if self._threshold0 is None:
                    self._threshold0 = float(base.threshold)
                    self.gui_threshold.value = round(self._threshold0, 2)
                images = [scene.image(k) for k in range(scene.num_views)]
                self.cur = _Current(entry, scene, lib, base, base, None, images, brick_colors(base.num_bricks))
                self._repose(float(self.gui_threshold.value))
                if not self._camera_set:
                    self._set_initial_camera(scene)
                self._draw_static()
                self._draw_dynamic()
            self._update_panels()
            self.last_timing = {"show_s": time.perf_counter() - t0}

    def set_threshold(self, threshold: float) -> None:
        """Re-run triangulation and order at a new view-confidence threshold (``core_model.predict.repose``)."""
        with self._lock:
            if self.gui_threshold.value != threshold:
                self.gui_threshold.value = threshold  # the on_update callback comes back here
                return
            if self.cur is None:
                return
            self._repose(threshold)
            self._draw_dynamic()
            self._update_panels()

    def select(self, brick: int | None) -> None:
        """Highlight predicted brick ``brick`` everywhere (rays, masks, DAG node, panels); None clears."""
        with self._lock:
            if self.cur is None or (brick is not None and not 0 <= brick < self.cur.pred.num_bricks):
                brick = None
            self.selected = brick
            label = self._brick_options()[0 if brick is None else brick + 1]
            if self.gui_brick.value != label:
                self.gui_brick.value = label
            self._draw_selection()
            self._update_panels()

    def entry_score(self, index: int) -> SceneScore | None:
        """The score of entry ``index`` at its stored threshold (cached; for the dataset browser)."""
        if index not in self._scores:
            e = self.entries[index]
            s = None
            if e.ok and e.scene.has_ground_truth:
                s = score_scene(e.prediction, e.scene, load_library(e.scene.library))
            self._scores[index] = s
        return self._scores[index]

    # ------------------------------------------------------------------ computation (core_model)

    def _repose(self, threshold: float) -> None:
        from core_model.predict import repose

        c = self.cur
        c.pred = repose(c.base, c.scene, c.library, threshold)
        c.score = score_scene(c.pred, c.scene, c.library) if c.scene.has_ground_truth else None

    # ------------------------------------------------------------------ 3D scene

    def _add(self, name: str, handle):
        self.cur.nodes[name] = handle
        return handle

    def _clear_scene(self) -> None:
        if self.cur is not None:
            for h in self.cur.nodes.values():
                h.remove()
            self.cur.nodes.clear()

    def _remove(self, prefix: str) -> None:
        for name in [n for n in self.cur.nodes if n.startswith(prefix)]:
            self.cur.nodes.pop(name).remove()

    def _set_initial_camera(self, scene: Scene) -> None:
        centres = np.array([c.center for c in scene.cameras])
        target = np.zeros(3)
        eye = centres.mean(axis=0) if len(centres) > 1 else centres[0]
        eye = target + (eye - target) * 1.0 + np.array([0.0, 0.0, 3.0])
        if np.linalg.norm(eye[:2]) < 1e-3:
            eye = eye + np.array([8.0, 0.0, 0.0])
        self.server.initial_camera.position = tuple(eye * 1.3)
        self.server.initial_camera.look_at = tuple(target)
        self._camera_set = True

    def _draw_static(self) -> None:
        """Frustums and true bricks: they do not change with the threshold."""
        c, scene = self.cur, self.cur.scene
        span = max(np.ptp(np.array([cam.center for cam in scene.cameras]), axis=0).max(), 4.0)
        for k, cam in enumerate(scene.cameras):
            fy = cam.K[1, 1]
            fov = 2 * math.atan(cam.height / (2 * fy))
            h = self._add(f"/cameras/view_{k}", self.server.scene.add_camera_frustum(
                f"/cameras/view_{k}", fov=fov, aspect=cam.width / cam.height, scale=0.08 * span,
                thickness=0.01 * span * 0.1, color=(40, 40, 40),
                image=_resize(c.images[k], FRUSTUM_IMAGE_WIDTH) if self.gui_layers["images"].value else None,
                format="jpeg", jpeg_quality=JPEG_QUALITY,
                wxyz=matrix_to_quat(cam.world_from_camera[:3, :3]), position=cam.center,
            ))
            h.on_click(lambda ev, k=k: self._goto_view(ev.client, k))
            self._add(f"/cameras/label_{k}", self.server.scene.add_label(
                f"/cameras/label_{k}", f"view {k}", position=cam.center, font_screen_scale=0.8))
        for j, b in enumerate(scene.bricks):
            mesh = c.library.shapes[b.shape].mesh
            self._add(f"/truth/brick_{j}", self.server.scene.add_mesh_simple(
                f"/truth/brick_{j}", np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32),
                color=GHOST, opacity=0.25, wireframe=False, cast_shadow=False, receive_shadow=False,
                wxyz=b.quaternion, position=b.position,
            ))

    def _draw_dynamic(self) -> None:
        """Rays, predicted bricks, marks, labels, error lines: these follow the threshold."""
        c = self.cur
        for prefix in ("/rays/", "/pred/", "/labels/", "/errors/", "/selection"):
            self._remove(prefix)
        pred, scene, score = c.pred, c.scene, c.score
        used, faint = self._ray_segments()
        for name, (pts, cols), thick in (("used", used, 0.025), ("faint", faint, 0.01)):
            if len(pts):
                self._add(f"/rays/{name}", self.server.scene.add_line_segments(
                    f"/rays/{name}", pts, cols, thickness=thick,
                    visible=name == "used" or not self.gui_hide_faint.value))
        for i, b in enumerate(pred.bricks):
            shape = c.library.shapes.get(b.shape)
            if shape is None:
                continue
            v, f = np.asarray(shape.mesh.vertices, np.float32), np.asarray(shape.mesh.faces, np.uint32)
            tex = c.library.textures.get(b.texture)
            rgb = tuple(int(255 * x) for x in tex.color) if tex else (128, 128, 128)
            h = self._add(f"/pred/brick_{i}", self.server.scene.add_mesh_simple(
                f"/pred/brick_{i}", v, f, color=rgb, wxyz=b.quaternion, position=b.position, flat_shading=True))
            h.on_click(lambda ev, i=i: self.select(i))
            wrong = score is not None and score.correct[i] is False
            if wrong:
                self._add(f"/pred/wrong_{i}", self.server.scene.add_mesh_simple(
                    f"/pred/wrong_{i}", v, f, color=WRONG_RGB, wireframe=True, scale=1.12,
                    wxyz=b.quaternion, position=b.position))
            text = f"{i} {b.shape} {b.texture}" + (" WRONG" if wrong else "") + (f" ({b.fallback})" if b.fallback else "")
            self._add(f"/labels/brick_{i}", self.server.scene.add_label(
                f"/labels/brick_{i}", text, position=np.asarray(b.position) + np.array([0, 0, shape.size[2] / 2 + 0.2]),
                font_screen_scale=0.7))
        if score is not None and score.match:
            seg = np.array([[pred.bricks[p].position, scene.bricks[t].position] for p, t in score.match.items()],
                           np.float32)
            self._add("/errors/lines", self.server.scene.add_line_segments(
                "/errors/lines", seg, WRONG_RGB, thickness=0.04))
        self._draw_selection()

    def _ray_segments(self, brick: int | None = None):
        """((N, 2, 3) points, (N, 2, 3) colours) for used rays and for faint rays (optionally one brick)."""
        c = self.cur
        used_p, used_c, faint_p, faint_c = [], [], [], []
        for i, b in enumerate(c.pred.bricks):
            if brick is not None and i != brick:
                continue
            for k, cam in enumerate(c.scene.cameras):
                if not np.all(np.isfinite(b.keypoints[k])):
                    continue
                o, d = pixel_rays(cam.K, cam.world_from_camera, b.keypoints[k][None])
                length = max(float(np.dot(np.asarray(b.position) - o[0], d[0])) * 1.15, 1.0)
                seg = np.stack([o[0], o[0] + length * d[0]])
                conf = float(b.confidence[k])
                if k in b.views_used:
                    used_p.append(seg)
                    used_c.append(np.repeat(confidence_color(conf)[None], 2, axis=0))
                else:
                    faint_p.append(seg)
                    col = 0.35 * confidence_color(conf).astype(np.float32) + 0.65 * 225
                    faint_c.append(np.repeat(col.astype(np.uint8)[None], 2, axis=0))

        def pack(p, cl):
            return (np.array(p, np.float32).reshape(-1, 2, 3), np.array(cl, np.uint8).reshape(-1, 2, 3))

        return pack(used_p, used_c), pack(faint_p, faint_c)

    def _draw_selection(self) -> None:
        c = self.cur
        if c is None:
            return
        self._remove("/selection")
        self._remove("/rays/selected")
        i = self.selected
        images = c.images
        if i is not None:
            b = c.pred.bricks[i]
            shape = c.library.shapes.get(b.shape)
            if shape is not None:
                self._add("/selection", self.server.scene.add_mesh_simple(
                    "/selection", np.asarray(shape.mesh.vertices, np.float32), np.asarray(shape.mesh.faces, np.uint32),
                    color=SELECT_RGB, wireframe=True, scale=1.2, wxyz=b.quaternion, position=b.position))
            (up, _), (fp, _) = self._ray_segments(i)
            pts = np.concatenate([up, fp])
            if len(pts):
                self._add("/rays/selected", self.server.scene.add_line_segments(
                    "/rays/selected", pts, SELECT_RGB, thickness=0.05))
            images = [self._overlay(k, masks_only=True) for k in range(c.scene.num_views)]
        if self.gui_layers["images"].value:
            for k, img in enumerate(images):
                node = c.nodes.get(f"/cameras/view_{k}")
                if node is not None:
                    node.image = _resize(img, FRUSTUM_IMAGE_WIDTH)

    def _goto_view(self, client, k: int) -> None:
        """Move one browser's camera onto view k (OpenCV pose, vertical fov)."""
        cam = self.cur.scene.cameras[k]
        R, t = cam.world_from_camera[:3, :3], cam.center
        with client.atomic():
            client.camera.fov = 2 * math.atan(cam.height / (2 * cam.K[1, 1]))
            client.camera.up_direction = -R[:, 1]
            client.camera.position = t
            client.camera.look_at = t + R[:, 2] * float(np.linalg.norm(t))

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large")
        self.gui_status = gui.add_markdown("")
        self.gui_messages = gui.add_markdown("")
        tabs = gui.add_tab_group()
        with tabs.add_tab("Scene", viser.Icon.CUBE):
            self.gui_threshold = gui.add_slider("View threshold", 0.0, 1.0, 0.01, DEFAULT_THRESHOLD,
                                                hint="views whose confidence exceeds this are used for triangulation")
            self.gui_threshold.on_update(lambda _: self.set_threshold(float(self.gui_threshold.value)))
            self.gui_layers = {name: gui.add_checkbox(name.capitalize(), True) for name in LAYERS}
            for name, cb in self.gui_layers.items():
                cb.on_update(lambda _, name=name: self._set_layer(name))
            self.gui_hide_faint = gui.add_checkbox("Hide faint rays", False,
                                                   hint="hide the rays of views below the threshold")
            self.gui_hide_faint.on_update(lambda _: self._set_faint())
            self.gui_metrics = gui.add_markdown("")
        with tabs.add_tab("Bricks", viser.Icon.LIST):
            self.gui_brick = gui.add_dropdown("Brick", ["none"], initial_value="none")
            self.gui_brick.on_update(lambda _: self._on_brick_dropdown())
            self.gui_brick_detail = gui.add_markdown("")
            self.gui_brick_table = gui.add_markdown("")
        with tabs.add_tab("Views", viser.Icon.CAMERA):
            self.gui_view = gui.add_dropdown("View", ["0"], initial_value="0")
            self.gui_view.on_update(lambda _: self._update_view_panel())
            self.gui_view_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), format="jpeg", jpeg_quality=JPEG_QUALITY)
            self.gui_view_plot = gui.add_plotly(confidence_figure(np.zeros(0), threshold=0.5, view=0), aspect=1.8)
        with tabs.add_tab("DAG", viser.Icon.HIERARCHY):
            self.gui_edge_threshold = gui.add_slider("Edge threshold", 0.0, 1.0, 0.05, 0.5,
                                                     hint="show candidate support edges at least this probable")
            self.gui_edge_threshold.on_update(lambda _: self._update_dag())
            self.gui_dag = gui.add_plotly(dag_figure(_empty_prediction()), aspect=1.3)
            self.gui_order = gui.add_markdown("")
        with tabs.add_tab("Dataset", viser.Icon.DATABASE):
            self.gui_sort = gui.add_dropdown("Sort", ["name", "worst first"], initial_value="name")
            self.gui_failures = gui.add_checkbox("Failures only", False)
            self.gui_scene = gui.add_dropdown("Scene", [e.name for e in self.entries],
                                              initial_value=self.entries[0].name)
            prev_btn = gui.add_button("Previous", icon=viser.Icon.ARROW_LEFT)
            next_btn = gui.add_button("Next", icon=viser.Icon.ARROW_RIGHT)
            self.gui_dataset_table = gui.add_markdown("")
            self.gui_sort.on_update(lambda _: self._update_dataset_panel())
            self.gui_failures.on_update(lambda _: self._update_dataset_panel())
            self.gui_scene.on_update(lambda _: self._on_scene_dropdown())
            prev_btn.on_click(lambda _: self.step(-1))
            next_btn.on_click(lambda _: self.step(+1))
        from .playback_tab import add_playback_tab  # the Playback tab: viewers/playback_tab.py, docs/playback.md

        self.playback = add_playback_tab(self, tabs)

    def listed(self) -> list[int]:
        """Entry indices in the dataset browser's current order and filter."""
        idx = list(range(len(self.entries)))
        if self.gui_failures.value:
            idx = [i for i in idx if self._is_failure(i)]
        if self.gui_sort.value == "worst first":
            idx.sort(key=lambda i: (self._badness(i), self.entries[i].name), reverse=False)
        return idx

    def step(self, delta: int) -> None:
        """Next (+1) / previous (-1) scene in the dataset browser's order."""
        order = self.listed() or list(range(len(self.entries)))
        pos = order.index(self.index) if self.index in order else -1
        self._go(order[(pos + delta) % len(order)])

    def _go(self, index: int) -> None:
        self.gui_scene.value = self.entries[index].name  # triggers _on_scene_dropdown
        if self.index != index:
            self.show(index)

    def _on_scene_dropdown(self) -> None:
        names = [e.name for e in self.entries]
        index = names.index(self.gui_scene.value)
        if index != self.index:
            self.show(index)

    def _is_failure(self, i: int) -> bool:
        e = self.entries[i]
        if not e.ok:
            return True
        s = self.entry_score(i)
        return s is not None and not s.scene_correct

    def _badness(self, i: int) -> float:
        """Sort key for "worst first": broken scenes first, then the lowest fraction of correct bricks."""
        e = self.entries[i]
        if not e.ok:
            return -1.0
        s = self.entry_score(i)
        return 2.0 if s is None else s.fraction_correct

    def _set_layer(self, name: str) -> None:
        with self._lock:
            on = self.gui_layers[name].value
            if name == "images":
                if self.cur is not None:
                    for k in range(self.cur.scene.num_views):
                        node = self.cur.nodes.get(f"/cameras/view_{k}")
                        if node is not None:
                            node.image = _resize(self.cur.images[k], FRUSTUM_IMAGE_WIDTH) if on else None
                    if on:
                        self._draw_selection()
                return
            self._groups[_LAYER_NODE[name]].visible = on

    def _set_faint(self) -> None:
        if self.cur is not None and "/rays/faint" in self.cur.nodes:
            self.cur.nodes["/rays/faint"].visible = not self.gui_hide_faint.value

    def _brick_options(self) -> list[str]:
        if self.cur is None:
            return ["none"]
        return ["none"] + [f"{i}: {b.shape} {b.texture}" for i, b in enumerate(self.cur.pred.bricks)]

    def _on_brick_dropdown(self) -> None:
        opts = self._brick_options()
        v = self.gui_brick.value
        i = opts.index(v) - 1 if v in opts else -1
        i = None if i < 0 else i
        if i != self.selected:
            self.select(i)

    def _overlay(self, k: int, masks_only: bool = False) -> np.ndarray:
        c = self.cur
        pred = c.pred
        kps = np.array([b.keypoints[k] for b in pred.bricks]).reshape(-1, 2)
        conf = np.array([k in b.views_used for b in pred.bricks], bool)
        true_kps = np.array([b.keypoints[k] for b in c.scene.bricks]).reshape(-1, 2) if c.scene.bricks else None
        mask = pred.masks[k] if pred.masks is not None and k < len(pred.masks) else None
        if masks_only:
            return draw_view(c.images[k], pred_mask=mask, colors=c.colors, highlight=self.selected)
        return draw_view(c.images[k], pred_mask=mask, pred_keypoints=kps, true_keypoints=true_kps, colors=c.colors,
                         confident=conf, highlight=self.selected)

    def _update_panels(self) -> None:
        e = self.entries[self.index]
        c = self.cur
        with self.server.atomic():
            status = f"**{e.name}** ({self.index + 1}/{len(self.entries)})"
            if c is not None:
                status += f" · {c.scene.num_views} views · {c.pred.num_bricks} predicted / {len(c.scene.bricks)} true bricks"
            self.gui_status.content = status
            msgs = []
            if e.error:
                msgs.append(f"**Cannot show this scene:** {e.error}")
            msgs += e.notes
            if c is not None:
                for i, b in enumerate(c.pred.bricks):
                    if not any(b.confidence[k] > c.pred.threshold for k in range(len(b.confidence))):
                        msgs.append(f"Brick {i} has no view above the threshold"
                                    f"{f' (placed by fallback: {b.fallback})' if b.fallback else ''}.")
            self.gui_messages.content = "\n\n".join(f"⚠ {m}" for m in msgs)
            opts = self._brick_options()
            self.gui_brick.options = opts
            self.gui_brick.value = opts[0 if self.selected is None else self.selected + 1]
            self._update_metrics_panel()
            self._update_brick_panel()
            if c is not None:
                views = [str(k) for k in range(c.scene.num_views)]
                if list(self.gui_view.options) != views:
                    self.gui_view.options = views
                if self.gui_view.value not in views:
                    self.gui_view.value = views[0]
            self._update_view_panel()
            self._update_dag()
            self._update_dataset_panel()

    def _update_metrics_panel(self) -> None:
        c = self.cur
        if c is None:
            self.gui_metrics.content = ""
        elif c.score is None:
            self.gui_metrics.content = "**Metrics**: not available (no ground truth)."
        else:
            rows = [f"| {k} | {_fmt(v)} |" for k, v in c.score.metrics.items()]
            self.gui_metrics.content = "**Metrics (this scene)**\n\n| metric | value |\n|---|---|\n" + "\n".join(rows)

    def _update_brick_panel(self) -> None:
        c = self.cur
        if c is None:
            self.gui_brick_detail.content = self.gui_brick_table.content = ""
            return
        s = c.score
        head = "| # | shape | texture | views | pos err | rot err | ok |\n|---|---|---|---|---|---|---|\n"
        rows = []
        for i, b in enumerate(c.pred.bricks):
            ok = "" if s is None else ("✓" if s.correct[i] else "✗")
            rows.append(f"| {'**' + str(i) + '**' if i == self.selected else i} | {b.shape} | {b.texture} | "
                        f"{','.join(map(str, b.views_used)) or '-'} | {_fmt(s.position_error[i]) if s else '-'} | "
                        f"{_fmt(s.rotation_error_deg[i]) if s else '-'} | {ok} |")
        self.gui_brick_table.content = head + "\n".join(rows) if rows else "No bricks predicted."
        i = self.selected
        if i is None:
            self.gui_brick_detail.content = "Select a brick here or click it in 3D."
            return
        b = c.pred.bricks[i]
        lib = c.library
        t = s.match.get(i) if s else None
        tb = c.scene.bricks[t] if t is not None else None
        lines = [f"**Brick {i}**" + (f" ↔ true brick {t}" if t is not None else (" (unmatched)" if s else ""))]
        lines.append(f"- shape: **{b.shape}**" + (f" (true: {tb.shape})" if tb else "") + " · top: " +
                     _top(b.shape_probs, list(lib.shapes)))
        lines.append(f"- texture: **{b.texture}**" + (f" (true: {tb.texture})" if tb else "") + " · top: " +
                     _top(b.texture_probs, list(lib.textures)))
        lines.append("- confidence per view: " + ", ".join(
            f"{k}: {b.confidence[k]:.2f}{' ✓' if k in b.views_used else ''}" for k in range(len(b.confidence))))
        if b.fallback:
            lines.append(f"- no confident view pair: placed by fallback **{b.fallback}**")
        lines.append(f"- ray residual: {b.residual:.3f}")
        if s is not None:
            lines.append(f"- position error: {_fmt(s.position_error[i])} · rotation error: "
                         f"{_fmt(s.rotation_error_deg[i])}° · **{'correct' if s.correct[i] else 'wrong'}**"
                         + (f" ({s.why_wrong[i]})" if s.why_wrong[i] else ""))
        self.gui_brick_detail.content = "\n".join(lines)

    def _update_view_panel(self) -> None:
        c = self.cur
        if c is None:
            return
        k = int(self.gui_view.value) if self.gui_view.value.isdigit() else 0
        k = min(k, c.scene.num_views - 1)
        self.gui_view_image.image = _resize(self._overlay(k), PANEL_IMAGE_WIDTH)
        conf = np.array([b.confidence[k] for b in c.pred.bricks])
        self.gui_view_plot.figure = confidence_figure(conf, threshold=c.pred.threshold, view=k,
                                                      highlight=self.selected, colors=c.colors)

    def _update_dag(self) -> None:
        c = self.cur
        if c is None:
            self.gui_dag.figure = dag_figure(_empty_prediction())
            self.gui_order.content = ""
            return
        s = c.score
        labels = [f"{i}: {b.shape} {b.texture}" for i, b in enumerate(c.pred.bricks)]
        self.gui_dag.figure = dag_figure(
            c.pred, correct=s.correct if s else None, true_steps=s.true_steps if s else None,
            first_wrong=s.first_wrong_step if s else None, edge_threshold=float(self.gui_edge_threshold.value),
            highlight=self.selected, labels=labels)
        text = "**Predicted order**: " + " → ".join(map(str, c.pred.order))
        if s is not None:
            text += "\n\n**True order** (as predicted bricks): " + " → ".join(
                str(s.inverse_match.get(t, f"({t})")) for t in c.scene.order)
            text += ("\n\nThe order is right at every step." if s.first_wrong_step is None
                     else f"\n\nThe assembly first goes wrong at **step {s.first_wrong_step + 1}**.")
        self.gui_order.content = text

    def _update_dataset_panel(self) -> None:
        idx = self.listed()
        names = [self.entries[i].name for i in idx] or [self.entries[self.index].name]
        if self.entries[self.index].name not in names:
            names = [self.entries[self.index].name] + names
        if list(self.gui_scene.options) != names:
            self.gui_scene.options = names
        if self.gui_scene.value != self.entries[self.index].name:
            self.gui_scene.value = self.entries[self.index].name
        rows = []
        for i in idx:
            e = self.entries[i]
            s = self.entry_score(i)
            name = f"**{e.name}**" if i == self.index else e.name
            if not e.ok:
                rows.append(f"| {name} | broken | - |")
            elif s is None:
                rows.append(f"| {name} | no ground truth | - |")
            else:
                rows.append(f"| {name} | {s.num_correct}/{len(e.scene.bricks)} | {'✓' if s.scene_correct else '✗'} |")
        self.gui_dataset_table.content = ("| scene | correct bricks | scene ok |\n|---|---|---|\n" + "\n".join(rows)
                                          if rows else "No scenes match the filter.")


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _top(probs: np.ndarray, names: list[str], n: int = 3) -> str:
    p = np.asarray(probs, dtype=np.float64)
    order = np.argsort(-p)[:n]
    return ", ".join(f"{names[i]} {p[i]:.2f}" for i in order if i < len(names))


def _empty_prediction() -> Prediction:
    return Prediction(scene="", library="", bricks=[], edge_probs=np.zeros((0, 0)), edges=[], order=[], count=0.0,
                      threshold=0.5)
