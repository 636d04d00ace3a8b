"""The viser annotation UI: ``neural-assembler annotate CAPTURE [--host 127.0.0.1] [--port 8090]``.

Every button calls the Python API of :class:`annotation.state.Annotation` (the same one the tests
drive), so the UI holds no annotation logic of its own::

    from annotation.ui import AnnotatorUI
    ui = AnnotatorUI("captures/tower", dataset="datasets/real", port=8090)
    ui.serve_forever()

Layout: each tab opens framed on the capture (:func:`initial_view`) under a one-line first step
(``FIRST_HINT``); the views as camera frustums with their photos (click a frustum's photo to record a click for
click-to-place), the bricks as library meshes (click one to select it), a transform gizmo on the
selected brick whose result is projected onto the brick's freedoms; the side panel has tabs
*Bricks* (pickers with thumbnails, pose, nudges, snap, undo/redo, click-to-place, pre-annotation,
depth + ICP), *Photos* (render-and-compare overlay of every brick on every photo, with opacity),
*Graph* (support graph and order, editable) and *Export*.

Keyboard (viser commands): W/S x+/x-, D/A y+/y-, R/F z+/z-, E/Q yaw+/yaw-; with Shift a coarse step;
Ctrl+Z undo, Ctrl+Y redo.

Concurrency: all tabs share one :class:`Annotation` (one lock, changes broadcast to every tab); a
second process on the same capture is refused by the capture lock (docs/annotation.md).

Whatever the browser sends is checked (:mod:`annotation.browser_input`, whose checks are importable from
here too): numbers must be finite (``state.finite_vector``), names are plain file names that cannot leave
the capture folder (:func:`safe_child`), uploads are size-limited and must decode as an image of the
view's size (:func:`replace_photo`). The viser drawing shared with the inspector (frustums from K, library
brick meshes, image sizes, the host warning, the URL) is :mod:`viewers.viser_helpers`.
"""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import numpy as np

from core_model.geometry import quat_from_yaw, triangulate, yaw_from_quat
from viewers.viser_helpers import (add_brick_mesh, add_camera_frustum, resize_to_width, serve_until_interrupted,
                                   server_url, warn_if_exposed)

from .browser_input import (FRUSTUM_SCALE, MAX_UPLOAD_BYTES, decode_upload, pixel_from_frustum_click, replace_photo,
                            safe_child)
from .state import NUDGE_AXES, Annotation, AnnotationError, finite_vector

__all__ = ["FIRST_HINT", "AnnotatorUI", "MAX_UPLOAD_BYTES", "decode_upload", "initial_view", "pixel_from_frustum_click",
           "replace_photo", "safe_child"]

PANEL_WIDTH = 320
FIRST_HINT = ("**Start here:** pick a shape and a texture, press *Add brick*, then move it (gizmo, or W/S A/D R/F "
              "E/Q) until its outline fits every photo (*Photos* tab); or *Pre-annotate with the model*.")


def initial_view(cameras, fov: float) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at), world units, z up, of the browser camera the UI opens with: framed on the capture.

    It looks at the point the photos look at (nearest to their optical axes), from the first photo's side,
    25 degrees higher than that camera (at most 80), at the nearest distance where every camera centre is
    within 85 % of the vertical field of view ``fov`` (radians): all frustums and their photos in view.
    """
    centres = np.array([c.center for c in cameras], dtype=np.float64)
    target = triangulate(centres, np.array([c.world_from_camera[:3, 2] for c in cameras]), method="lstsq")[0]
    side = centres[0] - target
    elev = min(math.atan2(side[2], math.hypot(side[0], side[1])) + math.radians(25), math.radians(80))
    az = math.atan2(side[1], side[0])
    back = np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)])
    far = np.linalg.norm(centres - target, axis=1).max() / math.sin(0.85 * fov / 2) + FRUSTUM_SCALE
    for d in np.geomspace(FRUSTUM_SCALE, far, 96):  # the last distance always fits (the centres' sphere)
        rel = centres - (target + d * back)
        if np.all(-(rel @ back) >= math.cos(0.85 * fov / 2) * np.linalg.norm(rel, axis=1)):
            break
    return target + d * back, target
HOTKEYS = {"x+": "W", "x-": "S", "y+": "D", "y-": "A", "z+": "R", "z-": "F", "yaw+": "E", "yaw-": "Q"}


class AnnotatorUI:
    """A viser server annotating one capture. See the module docstring.

    Args:
        capture: capture folder (or an open :class:`Annotation`).
        dataset: dataset folder that the Export button writes into (fixed here, not by the browser).
        annotator: name stored in exported scenes (default: the login name).
        checkpoint: model checkpoint for pre-annotation (default: the bundled one).
        host, port: where to bind; anything but 127.0.0.1/localhost warns (no authentication).
    """

    def __init__(self, capture, *, dataset: str | os.PathLike | None = None, annotator: str | None = None,
                 checkpoint: str | None = None, host: str = "127.0.0.1", port: int = 8090, verbose: bool = True):
        import viser

        self.ann = capture if isinstance(capture, Annotation) else Annotation.open(capture)
        warn_if_exposed(host, "annotation UI")
        self.dataset = Path(dataset) if dataset else self.ann.path.parent / "annotated"
        self.annotator = annotator
        self.checkpoint = checkpoint
        self.selected: int | None = None
        self.clicks: dict[int, tuple[float, float]] = {}
        self.cloud: np.ndarray | None = None
        self.status_text = ""
        self._lock = threading.RLock()
        self._photos = [self.ann.scene.image(k) for k in range(self.ann.scene.num_views)]
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose, label="Neural Assembler annotation")
        self.server.scene.set_up_direction("+z")
        self.server.scene.add_grid("/grid", width=40, height=40, cell_size=1.0, plane_opacity=0.2)
        cam = self.server.initial_camera  # every new tab (and "Reset view") opens framed on the capture
        cam.position, cam.look_at = initial_view(self.ann.scene.cameras, float(cam.fov))
        self.brick_nodes: dict[int, object] = {}
        self._brick_keys: dict[int, tuple] = {}
        self._build_scene()
        self._build_gui()
        self.ann.on_change(lambda label: self.refresh())
        for m in self.ann.messages:
            self._status(m)
        self.refresh()

    # ------------------------------------------------------------------ lifetime

    @property
    def url(self) -> str:
        return server_url(self.server)

    def stop(self) -> None:
        self.server.stop()
        self.ann.close()

    def serve_forever(self) -> None:
        serve_until_interrupted(self.stop, started=f"Annotating {self.ann.path} at {self.url}  (Ctrl+C to stop; "
                                "every change is saved)", stopping="stopping the annotation server")

    # ------------------------------------------------------------------ scene

    def _build_scene(self) -> None:
        sc = self.server.scene
        self.frustums = []
        for k, cam in enumerate(self.ann.scene.cameras):
            h = add_camera_frustum(sc, f"/cameras/view_{k}", cam, scale=FRUSTUM_SCALE,
                                   image=resize_to_width(self._photos[k], 256), format="jpeg")
            h.on_click(lambda ev, k=k: self._guard(self.frustum_clicked, k, ev.ray_origin, ev.ray_direction))
            self.frustums.append(h)
        self.gizmo = sc.add_transform_controls("/gizmo", scale=1.5, visible=False, disable_sliders=True)

        @self.gizmo.on_update
        def _(ev) -> None:
            if self.selected is None or getattr(ev, "phase", "end") != "end":
                return
            self._guard(self.gizmo_moved, np.asarray(self.gizmo.position), np.asarray(self.gizmo.wxyz))

    def _brick_mesh(self, i: int, b) -> None:
        key = (b.shape, b.texture, i == self.selected)
        node = self.brick_nodes.get(i)
        if node is None or self._brick_keys.get(i) != key:
            if node is not None:
                node.remove()
            node = add_brick_mesh(self.server.scene, f"/bricks/brick_{i}", self.ann.library, b.shape,
                                  texture=b.texture, opacity=1.0 if i == self.selected else 0.85,
                                  position=b.position, wxyz=b.quaternion)
            node.on_click(lambda ev, i=i: self._guard(self.select, i))
            self.brick_nodes[i] = node
            self._brick_keys[i] = key
        else:
            node.position = b.position
            node.wxyz = b.quaternion

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        lib = self.ann.library
        self.hint = gui.add_markdown(FIRST_HINT)
        self.status = gui.add_markdown("Ready.")
        tabs = gui.add_tab_group()
        with tabs.add_tab("Bricks"):
            self.shape_in = gui.add_dropdown("Shape", options=lib.shape_names)
            self.shape_thumb = gui.add_image(self._shape_thumbnail(lib.shape_names[0]), label="shape")
            self.texture_in = gui.add_dropdown("Texture", options=lib.texture_names)
            self.texture_thumb = gui.add_image(resize_to_width(lib.textures[lib.texture_names[0]].image(), 96), label="texture")
            self.shape_in.on_update(lambda _: self._guard(self._pickers_changed))
            self.texture_in.on_update(lambda _: self._guard(self._pickers_changed))
            gui.add_button("Add brick").on_click(lambda _: self._guard(self.add_clicked))
            self.select_in = gui.add_dropdown("Selected", options=["(none)"])
            self.select_in.on_update(lambda _: self._guard(self._select_from_dropdown))
            self.pos_in = gui.add_vector3("Position", initial_value=(0.0, 0.0, 0.0), step=0.01)
            self.yaw_in = gui.add_number("Yaw (deg)", initial_value=0.0, step=1.0)
            gui.add_button("Set pose").on_click(lambda _: self._guard(self.set_pose_clicked))
            self.coarse_in = gui.add_checkbox("Coarse nudges", initial_value=False)
            self.nudge_in = gui.add_button_group("Nudge", options=list(NUDGE_AXES))
            self.nudge_in.on_click(lambda ev: self._guard(self.nudge_clicked, ev.target.value))
            row = gui.add_button_group("Edit", options=["Snap", "Apply shape/texture", "Remove"])
            row.on_click(lambda ev: self._guard(self.edit_clicked, ev.target.value))
            ur = gui.add_button_group("History", options=["Undo", "Redo"])
            ur.on_click(lambda ev: self._guard(self.undo_clicked if ev.target.value == "Undo" else self.redo_clicked))
            with gui.add_folder("Place by clicking"):
                self.clicks_md = gui.add_markdown("Click the brick centre on two or more photos (on the frustums).")
                gui.add_button("Place selected at clicks").on_click(lambda _: self._guard(self.place_clicked))
                gui.add_button("Clear clicks").on_click(lambda _: self._guard(self.clear_clicks))
            with gui.add_folder("Model and depth", expand_by_default=False):
                gui.add_button("Pre-annotate with the model").on_click(lambda _: self._guard(self.preannotate_clicked))
                gui.add_button("Show fused depth").on_click(lambda _: self._guard(self.depth_clicked))
                gui.add_button("Refine selected by ICP").on_click(lambda _: self._guard(self.icp_clicked))
        with tabs.add_tab("Photos"):
            self.opacity_in = gui.add_slider("Opacity", min=0.0, max=1.0, step=0.05, initial_value=0.45)
            self.mode_in = gui.add_dropdown("Overlay", options=["both", "outline", "fill"])
            self.opacity_in.on_update(lambda _: self._guard(self.refresh_overlays))
            self.mode_in.on_update(lambda _: self._guard(self.refresh_overlays))
            self.photo_imgs = [gui.add_image(resize_to_width(p, PANEL_WIDTH), label=f"view {k}") for k, p in enumerate(self._photos)]
            self.upload_view = gui.add_number("Replace photo of view", initial_value=0, min=0,
                                              max=max(self.ann.scene.num_views - 1, 0), step=1)
            gui.add_upload_button("Upload photo", mime_type="image/*").on_upload(
                lambda ev: self._guard(self.upload, int(self.upload_view.value), ev.target.value.name,
                                       ev.target.value.content))
        with tabs.add_tab("Graph"):
            self.graph_md = gui.add_markdown("")
            self.edges_in = gui.add_text("Edges (i>j: j rests on i)", initial_value="")
            gui.add_button("Set edges").on_click(lambda _: self._guard(self.set_edges_clicked))
            gui.add_button("Derive from geometry").on_click(lambda _: self._guard(self.derive_clicked))
        with tabs.add_tab("Export"):
            gui.add_markdown(f"Dataset folder: `{self.dataset}`")
            self.name_in = gui.add_text("Scene name", initial_value=self.ann.path.name)
            self.annotator_in = gui.add_text("Annotator", initial_value=self.annotator or "")
            self.grabcut_in = gui.add_checkbox("Refine masks with GrabCut", initial_value=False)
            gui.add_button("Export").on_click(lambda _: self._guard(self.export_clicked))
        for axis, key in HOTKEYS.items():
            for coarse in (False, True):
                cmd = gui.add_command(f"Nudge {axis}{' (coarse)' if coarse else ''}", hotkey=key,
                                      modifier="shift" if coarse else None)
                cmd.on_trigger(lambda _ev, a=axis, c=coarse: self._guard(self.nudge_clicked, a, c))
        gui.add_command("Undo", hotkey="Z", modifier="cmd/ctrl").on_trigger(lambda _: self._guard(self.undo_clicked))
        gui.add_command("Redo", hotkey="Y", modifier="cmd/ctrl").on_trigger(lambda _: self._guard(self.redo_clicked))

    def _shape_thumbnail(self, shape: str, size: int = 96) -> np.ndarray:
        from core_model.geometry import intrinsics, look_at
        from core_model.scene import Camera

        from .state import AnnotatedBrick

        s = self.ann.library.shapes[shape]
        r = 1.6 * float(np.linalg.norm(s.size))
        cam = Camera(K=intrinsics(size, size, 40), world_from_camera=look_at([r, -0.8 * r, 0.8 * r], [0, 0, 0]),
                     width=size, height=size)
        tex = self.ann.library.texture_names[0]
        rgb = self.ann.renderer.render([cam], [AnnotatedBrick(shape, tex, np.zeros(3), 0.4)]).rgb[0]
        return rgb

    # ------------------------------------------------------------------ status

    def _status(self, text: str) -> None:
        self.status_text = text
        self.status.content = text

    def _guard(self, fn, *args):
        """Run a UI action; a bad input or refused operation becomes a status line, never a crash."""
        try:
            with self._lock:
                return fn(*args)
        except (AnnotationError, ValueError, KeyError, FileNotFoundError) as e:
            self._status(f"**Refused:** {e}")
            return None

    # ------------------------------------------------------------------ actions (what the widgets call)

    def _pickers_changed(self) -> None:
        lib = self.ann.library
        self.shape_thumb.image = self._shape_thumbnail(self.shape_in.value)
        self.texture_thumb.image = resize_to_width(lib.textures[self.texture_in.value].image(), 96)

    def add_clicked(self) -> int:
        i = self.ann.add_brick(self.shape_in.value, self.texture_in.value, position=self._free_spot())
        self.select(i)
        self._status(f"Added brick {i} ({self.shape_in.value}, {self.texture_in.value}).")
        return i

    def _free_spot(self) -> list[float]:
        """The origin, or a spot beside the bricks so a new one does not land on top of them."""
        if not self.ann.bricks:
            return [0.0, 0.0, 0.0]
        xs = [b.position[0] for b in self.ann.bricks]
        return [max(xs) + 2.0, 0.0, 0.0]

    def select(self, i: int | None) -> None:
        if i is not None:
            i = self.ann._index(i)
        self.selected = i
        self.refresh()

    def _select_from_dropdown(self) -> None:
        v = self.select_in.value
        self.select(None if v == "(none)" else int(v.split(":")[0]))

    def _need_selection(self) -> int:
        if self.selected is None:
            raise AnnotationError("brick: select a brick first (click it, or pick it in 'Selected')")
        return self.selected

    def set_pose_clicked(self) -> None:
        i = self._need_selection()
        pos = finite_vector(self.pos_in.value, 3, "position")
        yaw = math.radians(float(finite_vector([self.yaw_in.value], 1, "yaw")[0]))
        self.ann.set_pose(i, pos, yaw)

    def gizmo_moved(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        """The gizmo was released: its pose, projected onto the brick's freedoms, becomes the brick's."""
        i = self._need_selection()
        pos = finite_vector(position, 3, "position")
        q = finite_vector(wxyz, 4, "wxyz")
        self.ann.set_pose(i, pos, yaw_from_quat(q))
        self.refresh()  # snaps the gizmo back onto the constrained pose even when nothing changed

    def nudge_clicked(self, axis: str, coarse: bool | None = None) -> None:
        self.ann.nudge(self._need_selection(), axis, coarse=bool(self.coarse_in.value if coarse is None else coarse))

    def edit_clicked(self, what: str) -> None:
        i = self._need_selection()
        if what == "Snap":
            z = self.ann.snap(i)
            self._status(f"Brick {i} snapped: centre z = {z:.3f}.")
        elif what == "Remove":
            self.selected = None
            self.ann.remove_brick(i)
        elif what == "Apply shape/texture":
            self.ann.set_shape(i, self.shape_in.value)
            self.ann.set_texture(i, self.texture_in.value)
        else:
            raise AnnotationError(f"edit: unknown action {what!r}")

    def undo_clicked(self) -> None:
        self._status("Undone." if self.ann.undo() else "Nothing to undo.")

    def redo_clicked(self) -> None:
        self._status("Redone." if self.ann.redo() else "Nothing to redo.")

    def frustum_clicked(self, k: int, ray_origin, ray_direction) -> tuple[float, float] | None:
        uv = pixel_from_frustum_click(self.ann.scene.cameras[k], ray_origin, ray_direction)
        if uv is None:
            raise AnnotationError(f"click: missed the photo of view {k}")
        self.clicks[k] = uv
        self._show_clicks()
        return uv

    def _show_clicks(self) -> None:
        lines = [f"- view {k}: ({u:.1f}, {v:.1f})" for k, (u, v) in sorted(self.clicks.items())]
        self.clicks_md.content = "\n".join(lines) or "Click the brick centre on two or more photos (on the frustums)."

    def clear_clicks(self) -> None:
        self.clicks.clear()
        self._show_clicks()

    def place_clicked(self) -> float:
        i = self._need_selection()
        res = self.ann.place_by_clicks(i, [(k, u, v) for k, (u, v) in sorted(self.clicks.items())])
        self._status(f"Brick {i} placed from {len(self.clicks)} clicks: triangulation residual {res:.3f} units.")
        return res

    def preannotate_clicked(self) -> int:
        n = self.ann.pre_annotate(self.checkpoint)
        self.selected = None
        self._status(f"Pre-annotated: {n} bricks from the model (undo to go back).")
        self.refresh()
        return n

    def depth_clicked(self) -> int:
        from .depth import fuse_depth

        pts, cols = fuse_depth(self.ann.scene)
        if not len(pts):
            raise AnnotationError("depth: this capture has no depth images")
        self.cloud = pts
        self.server.scene.add_point_cloud("/depth", points=pts.astype(np.float32), colors=cols.astype(np.float32),
                                          point_size=0.02)
        self._status(f"Fused depth: {len(pts)} points.")
        return len(pts)

    def icp_clicked(self) -> dict:
        i = self._need_selection()
        if self.cloud is None:
            self.depth_clicked()
        res = self.ann.refine_icp(i, self.cloud)
        self._status(f"ICP: fitness {res['fitness']:.2f}, RMSE {res['rmse']:.3f} on {res['points']} points.")
        return res

    def upload(self, view: int, name: str, content: bytes) -> None:
        replace_photo(self.ann, view, name, content)
        self._photos[view] = self.ann.scene.image(view)
        self.frustums[view].image = resize_to_width(self._photos[view], 256)
        self._status(f"Photo of view {view} replaced by {name}.")
        self.refresh_overlays()

    def set_edges_clicked(self) -> None:
        text = self.edges_in.value.strip()
        edges = []
        for part in filter(None, (p.strip() for p in text.replace(";", ",").split(","))):
            try:
                a, b = part.split(">")
                edges.append((int(a), int(b)))
            except ValueError:
                raise AnnotationError(f"edges: {part!r} is not 'i>j'") from None
        self.ann.set_edges(edges)

    def derive_clicked(self) -> None:
        self.ann.derive_graph()

    def export_clicked(self) -> Path:
        name = self.name_in.value.strip() or self.ann.path.name
        safe_child(self.dataset, name)
        folder = self.ann.export(self.dataset, annotator=self.annotator_in.value.strip() or None, name=name,
                                 grabcut=bool(self.grabcut_in.value))
        self._status(f"Exported to `{folder}` (valid scene).")
        return folder

    # ------------------------------------------------------------------ redraw

    def refresh(self) -> None:
        """Redraw bricks, gizmo, pickers, graph and overlays from the annotation (every tab sees it)."""
        with self._lock:
            bricks = list(self.ann.bricks)
            if self.selected is not None and self.selected >= len(bricks):
                self.selected = None
            for i in [i for i in self.brick_nodes if i >= len(bricks)]:
                self.brick_nodes.pop(i).remove()
                self._brick_keys.pop(i, None)
            for i, b in enumerate(bricks):
                self._brick_mesh(i, b)
            opts = ["(none)"] + [f"{i}: {b.shape} {b.texture}" for i, b in enumerate(bricks)]
            self.select_in.options = opts
            self.select_in.value = opts[self.selected + 1] if self.selected is not None else "(none)"
            if self.selected is not None:
                b = bricks[self.selected]
                self.gizmo.position = b.position
                self.gizmo.wxyz = quat_from_yaw(b.yaw)
                self.gizmo.visible = True
                self.pos_in.value = tuple(float(x) for x in b.position)
                self.yaw_in.value = round(math.degrees(b.yaw), 3)
            else:
                self.gizmo.visible = False
            edges = ", ".join(f"{i}>{j}" for i, j in self.ann.edges) or "none"
            self.graph_md.content = (f"**Edges** ({'edited by hand' if self.ann.edges_edited else 'from geometry'}): "
                                     f"{edges}\n\n**Order** (valid): {' '.join(map(str, self.ann.order)) or '-'}\n\n"
                                     f"Revision {self.ann.revision}, saved to `{self.ann.file.name}`.")
            self.refresh_overlays()

    def overlay_images(self) -> list[np.ndarray]:
        """(H, W, 3) uint8 render-and-compare images of every view (full resolution)."""
        from .render import overlay

        opacity = float(finite_vector([self.opacity_in.value], 1, "opacity")[0])
        masks = self.ann.render_masks()
        return [overlay(p, m, opacity=min(max(opacity, 0.0), 1.0), mode=self.mode_in.value, selected=self.selected)
                for p, m in zip(self._photos, masks)]

    def refresh_overlays(self) -> None:
        for h, img in zip(self.photo_imgs, self.overlay_images()):
            h.image = resize_to_width(img, PANEL_WIDTH)
