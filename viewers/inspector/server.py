"""The :class:`Inspector`: the viser server, what it has on screen, and the wiring of the widgets to the 3D
layers (:mod:`.layers`), the panels (:mod:`.panels`) and the dataset browser (:mod:`.browser`).

Every change goes through one of :meth:`Inspector.show`, :meth:`Inspector.set_threshold`,
:meth:`Inspector.set_variant` and :meth:`Inspector.select` (what the widgets call, and what a test or
script calls), under one lock. A pending refinement by synthesis (``SceneEntry.pending``, ``demo``) runs on
a worker thread when its scene is shown; the scene then switches to it (:meth:`Inspector.wait_refinement`).
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import viser

from core_model.prediction import DEFAULT_THRESHOLD

from ..dag import confidence_figure, dag_figure
from ..loading import SceneEntry
from ..viser_helpers import look_through, resize_to_width, serve_until_interrupted, server_url, warn_if_exposed
from . import layers, panels
from .browser import DatasetBrowser
from .state import SYNTHESIS, VARIANTS, Current, counterpart, variant_prediction, variants

PANEL_IMAGE_WIDTH = 400


class Inspector:
    """A viser server showing one :class:`SceneEntry` at a time (docs/inspector.md, :mod:`viewers.inspector`).

    Args:
        entries: the scenes (from :func:`viewers.loading.open_path`); broken ones are listed with their error.
        host, port: where the server binds. Binding anything but 127.0.0.1/localhost warns: the UI has no
            authentication.
        threshold: initial view-confidence threshold (default: the first prediction's own threshold).
        variant: the prediction shown where a scene has two (:data:`~.state.VARIANTS`, default "+ synthesis").
        verbose: let viser print its banner (the URL).

    Attributes:
        entries, index: the entries and the index of the one on screen.
        cur: what is on screen (:class:`viewers.inspector.state.Current`), None for a broken entry.
        selected: the selected predicted brick, or None.
        variant: the variant asked for (the "Prediction" toggle); a scene without it shows the one it has.
        refining: the name of the scene whose refinement runs now, or None.
        browser: the Dataset tab (:class:`viewers.inspector.browser.DatasetBrowser`).
        playback: the Playback tab (:class:`viewers.playback_tab.PlaybackTab`).
        robot: the Robot tab (:class:`viewers.robot_tab.RobotTab`).
        last_timing: ``{"show_s": seconds}`` of the last :meth:`show`.
    """

    def __init__(
        self,
        entries: list[SceneEntry],
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        threshold: float | None = None,
        variant: str = SYNTHESIS,
        verbose: bool = True,
    ):
        if not entries:
            raise ValueError("no scenes to show")
        warn_if_exposed(host, "inspector UI")
        self.entries = entries
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose, label="Neural Assembler inspector")
        self.server.scene.set_up_direction("+z")
        self._lock = threading.RLock()
        self.index = -1
        self.selected: int | None = None
        self.cur: Current | None = None
        self._threshold0 = threshold
        self._camera_set = False
        self.last_timing: dict = {}
        self.variant = variant
        self.refining: str | None = None
        self._refine_lock = threading.Lock()
        self._refine_wanted: int | None = None
        self._refine_thread: threading.Thread | None = None
        self._refine_busy = False
        self._syncing = False  # a dropdown is being set to what is on screen (its callback ignores it)
        self.server.scene.add_grid("/grid", width=20, height=20, cell_size=1.0, section_size=5.0,
                                   plane_color=(235, 235, 235), plane_opacity=0.3)
        self._groups = layers.add_layer_groups(self.server.scene)
        self._build_gui()
        if threshold is not None:
            self.gui_threshold.value = threshold
        first = next((i for i, e in enumerate(entries) if e.ok), 0)
        self.show(first)

    # ------------------------------------------------------------------ public

    @property
    def url(self) -> str:
        return server_url(self.server)

    def serve_forever(self) -> None:
        """Block until Ctrl+C (or SIGTERM), then stop the server."""
        serve_until_interrupted(self.stop, started=f"Inspector running at {self.url}  (Ctrl+C to stop)",
                                stopping="stopping the inspector")

    def stop(self) -> None:
        self.robot.stop()  # abandons the robot's running step and closes its cell (PyBullet clients)
        self.server.stop()

    def show(self, index: int) -> None:
        """Show entry ``index`` (keeps the camera, the layer settings, the threshold)."""
        with self._lock:
            t0 = time.perf_counter()
            self.index = index
            self.selected = None
            if self.cur is not None:
                self.cur.clear()
            entry = self.entries[index]
            self.cur = None
            if entry.ok:
                if self._threshold0 is None:
                    self._threshold0 = float(entry.prediction.threshold)
                    self.gui_threshold.value = round(self._threshold0, 2)
                self.cur = Current.open(entry, self.variant)
                self.cur.repose(float(self.gui_threshold.value))
                if not self._camera_set:
                    position, look_at = layers.initial_camera(self.cur.scene)
                    self.server.initial_camera.position = tuple(position)
                    self.server.initial_camera.look_at = tuple(look_at)
                    self._camera_set = True
                layers.draw_static(self.server.scene, self.cur, show_images=self.gui_layers["images"].value,
                                   on_frustum_click=self._goto_view)
                self._draw_dynamic()
            self._update_panels()
            self.robot.source_changed()  # stops the robot's running step; it rebuilds for this scene
            self.last_timing = {"show_s": time.perf_counter() - t0}
            if entry.ok and entry.pending is not None:
                self._request_refinement(index)

    def set_threshold(self, threshold: float) -> None:
        """Re-run triangulation and order at a new view-confidence threshold (``core_model.predict.repose``)."""
        with self._lock:
            if self.gui_threshold.value != threshold:
                self.gui_threshold.value = threshold  # the on_update callback comes back here
                return
            if self.cur is None:
                return
            self.cur.repose(threshold)
            self._draw_dynamic()
            self._update_panels()

    def set_variant(self, variant: str) -> None:
        """Show the network alone or + synthesis (:data:`~.state.VARIANTS`): every layer and panel switches to
        that prediction (as stored, with its own score: nothing is recomputed but ``repose`` of the
        network's at the threshold); the selected brick follows to its counterpart. A scene without that
        variant keeps the one it has; the choice holds for the next scenes."""
        if variant not in VARIANTS:
            raise ValueError(f"variant: expected one of {VARIANTS}, got {variant!r}")
        with self._lock:
            self.variant = variant
            c = self.cur
            if c is not None and c.variant != variant and variant in variants(c.entry):
                selected = counterpart(c.entry.prediction.refinement, self.selected, variant)
                c.use(variant)
                c.repose(float(self.gui_threshold.value))
                self.selected = selected
                self._draw_dynamic()
                self.robot.source_changed()  # the Robot and Playback tabs build the prediction shown
            self._update_panels()  # also puts the toggle on the variant shown

    def wait_refinement(self, timeout: float = 600.0) -> None:
        """Block until the pending refinements asked for so far have run (for scripts and tests)."""
        t = self._refine_thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)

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

    def set_layers_visible(self, visible: bool) -> None:
        """Show or hide all the inspector's own 3D layers but the cameras (the Playback tab hides them
        while it plays); the layer toggles' own settings apply again at the next toggle."""
        for name, group in self._groups.items():
            if name != layers.CAMERAS:
                group.visible = visible

    def layer_visible(self, layer: str) -> bool:
        """Whether the group of a :data:`layers.LAYERS` toggle (not "images") is visible now."""
        return bool(self._groups[layers.LAYER_NODE[layer]].visible)

    # the dataset browser (Dataset tab)

    def entry_score(self, index: int):
        """The score of entry ``index`` at its stored threshold (cached; see :class:`DatasetBrowser`)."""
        return self.browser.entry_score(index)

    def listed(self) -> list[int]:
        """Entry indices in the dataset browser's current order and filter."""
        return self.browser.listed()

    def step(self, delta: int) -> None:
        """Next (+1) / previous (-1) scene in the dataset browser's order."""
        self.browser.step(delta)

    # ------------------------------------------------------------------ refinement (worker thread)

    def _request_refinement(self, index: int) -> None:
        """Refine entry ``index`` on the worker thread (after the one running, if any; the last asked wins)."""
        with self._refine_lock:
            self._refine_wanted = index
            if self._refine_busy:
                return  # the running loop takes it next
            self._refine_busy = True
            self._refine_thread = threading.Thread(target=self._refine_loop, daemon=True, name="refine")
            self._refine_thread.start()

    def _refine_loop(self) -> None:
        while True:
            with self._refine_lock:
                index, self._refine_wanted = self._refine_wanted, None
                if index is None:
                    self._refine_busy = False
                    return
            entry = self.entries[index]
            if entry.pending is None:
                continue
            self.refining = entry.name
            with self._lock:
                if self.index == index:
                    self._update_panels()  # the progress line
            ok = entry.refine_now()  # outside the lock: the UI stays live while the search runs
            self.refining = None
            if ok:
                r = entry.prediction.refinement or {}
                print(f"synthesis: {entry.name} refined in {entry.refine_seconds:.1f} s (cost "
                      f"{r.get('score_before', 0):.0f} -> {r.get('score_after', 0):.0f})", file=sys.stderr, flush=True)
            with self._lock:
                c = self.cur
                if self.index == index and c is not None and c.entry is entry:
                    self.set_variant(self.variant)  # to the refined prediction when "+ synthesis" is asked for

    # ------------------------------------------------------------------ drawing

    def _draw_dynamic(self) -> None:
        layers.draw_dynamic(self.server.scene, self.cur, hide_faint=self.gui_hide_faint.value,
                            on_brick_click=self.select)
        self._draw_selection()

    def _draw_selection(self) -> None:
        if self.cur is not None:
            layers.draw_selection(self.server.scene, self.cur, self.selected,
                                  show_images=self.gui_layers["images"].value)

    def _goto_view(self, client, k: int) -> None:
        """Move one browser's camera onto view k (OpenCV pose, vertical fov)."""
        look_through(client, self.cur.scene.cameras[k])

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large")
        self.gui_status = gui.add_markdown("")
        self.gui_messages = gui.add_markdown("")
        tabs = gui.add_tab_group()
        with tabs.add_tab("Scene", viser.Icon.CUBE):
            self.gui_variant = gui.add_dropdown("Prediction", list(VARIANTS), initial_value=self.variant,
                                                hint="the network alone, or refined by synthesis (render-and-compare "
                                                     "+ physics)")
            self.gui_variant.on_update(lambda _: None if self._syncing else self.set_variant(str(self.gui_variant.value)))
            self.gui_synthesis = gui.add_markdown("")
            self.gui_threshold = gui.add_slider("View threshold", 0.0, 1.0, 0.01, DEFAULT_THRESHOLD,
                                                hint="views whose confidence exceeds this are used for triangulation")
            self.gui_threshold.on_update(lambda _: self.set_threshold(float(self.gui_threshold.value)))
            self.gui_layers = {name: gui.add_checkbox(name.capitalize(), True) for name in layers.LAYERS}
            for name, cb in self.gui_layers.items():
                cb.on_update(lambda _, name=name: self._set_layer(name))
            self.gui_hide_faint = gui.add_checkbox("Hide faint rays", False,
                                                   hint="hide the rays of views below the threshold")
            self.gui_hide_faint.on_update(lambda _: self._set_faint())
            self.gui_metrics = gui.add_markdown("")
        with tabs.add_tab("Bricks", viser.Icon.LIST):
            self.gui_brick = gui.add_dropdown("Brick", [panels.NO_SELECTION], initial_value=panels.NO_SELECTION)
            self.gui_brick.on_update(lambda _: self._on_brick_dropdown())
            self.gui_brick_detail = gui.add_markdown("")
            self.gui_brick_table = gui.add_markdown("")
        with tabs.add_tab("Views", viser.Icon.CAMERA):
            self.gui_view = gui.add_dropdown("View", ["0"], initial_value="0")
            self.gui_view.on_update(lambda _: self._update_view_panel())
            self.gui_view_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), format="jpeg",
                                                jpeg_quality=layers.JPEG_QUALITY)
            self.gui_view_plot = gui.add_plotly(confidence_figure(np.zeros(0), threshold=0.5, view=0), aspect=1.8)
        with tabs.add_tab("DAG", viser.Icon.HIERARCHY):
            self.gui_edge_threshold = gui.add_slider("Edge threshold", 0.0, 1.0, 0.05, 0.5,
                                                     hint="show candidate support edges at least this probable")
            self.gui_edge_threshold.on_update(lambda _: self._update_dag())
            self.gui_dag = gui.add_plotly(dag_figure(panels.empty_prediction()), aspect=1.3)
            self.gui_order = gui.add_markdown("")
        with tabs.add_tab("Dataset", viser.Icon.DATABASE):
            self.browser = DatasetBrowser(gui, self.entries, show=self.show, current=lambda: self.index,
                                          prediction=lambda e: variant_prediction(e, self.variant))
        from ..playback_tab import add_playback_tab  # the Playback tab: viewers/playback_tab.py, docs/playback.md

        self.playback = add_playback_tab(self, tabs)
        from ..robot_tab import add_robot_tab  # the Robot tab: viewers/robot_tab.py, docs/inspector.md

        self.robot = add_robot_tab(self, tabs)

    def _set_layer(self, name: str) -> None:
        with self._lock:
            on = self.gui_layers[name].value
            if name == "images":
                if self.cur is not None:
                    layers.set_frustum_images(self.cur, self.cur.images if on else None)
                    if on:
                        self._draw_selection()
                return
            self._groups[layers.LAYER_NODE[name]].visible = on

    def _set_faint(self) -> None:
        if self.cur is not None and "/rays/faint" in self.cur.nodes:
            self.cur.nodes["/rays/faint"].visible = not self.gui_hide_faint.value

    def _brick_options(self) -> list[str]:
        return panels.brick_options(None if self.cur is None else self.cur.pred)

    def _on_brick_dropdown(self) -> None:
        if self._syncing:
            return
        opts = self._brick_options()
        v = self.gui_brick.value
        i = opts.index(v) - 1 if v in opts else -1
        i = None if i < 0 else i
        if i != self.selected:
            self.select(i)

    # ------------------------------------------------------------------ panels

    def _update_panels(self) -> None:
        e, c = self.entries[self.index], self.cur
        pred = None if c is None else c.pred
        running = self.refining is not None and self.refining == e.name
        with self.server.atomic():
            progress = ("⏳ refining by synthesis… (the network alone is shown meanwhile)" if running else
                        f"⏳ refining {self.refining} by synthesis; this scene next"
                        if self.refining is not None and e.pending is not None else "")
            self.gui_status.content = panels.status_line(e, self.index, len(self.entries), pred, progress)
            self.gui_messages.content = panels.messages(e, pred)
            opts = self._brick_options()
            self._syncing = True  # new options may reset the dropdown: not a user's choice
            try:
                self.gui_brick.options = opts
                self.gui_brick.value = opts[0 if self.selected is None else self.selected + 1]
            finally:
                self._syncing = False
            self._update_variant_widget()
            if c is None:
                self.gui_metrics.content = self.gui_brick_detail.content = self.gui_brick_table.content = ""
                self.gui_synthesis.content = ""
            else:
                rec = e.prediction.refinement  # the refined record, for the network's side too
                self.gui_synthesis.content = panels.refinement_markdown(rec, pending=e.pending is not None,
                                                                        running=running)
                self.gui_threshold.disabled = c.base.refinement is not None  # a refined prediction is shown as stored
                self.gui_metrics.content = panels.metrics_markdown(c.score)
                self.gui_brick_table.content = panels.brick_table(c.pred, c.score, self.selected, rec)
                self.gui_brick_detail.content = panels.brick_card(self.selected, c.pred, c.scene, c.library, c.score,
                                                                  rec)
                views = [str(k) for k in range(c.scene.num_views)]
                if list(self.gui_view.options) != views:
                    self.gui_view.options = views
                if self.gui_view.value not in views:
                    self.gui_view.value = views[0]
            self._update_view_panel()
            self._update_dag()
            self.browser.update()

    def _update_variant_widget(self) -> None:
        """The toggle offers the variants the entry on screen has (disabled with one) and shows the one on screen."""
        e = self.entries[self.index]
        self.gui_variant.disabled = not e.ok or len(variants(e)) < 2
        shown = self.cur.variant if self.cur is not None else self.variant
        if self.gui_variant.value != shown:
            self._syncing = True
            try:
                self.gui_variant.value = shown
            finally:
                self._syncing = False

    def _update_view_panel(self) -> None:
        c = self.cur
        if c is None:
            return
        k = int(self.gui_view.value) if self.gui_view.value.isdigit() else 0
        k = min(k, c.scene.num_views - 1)
        img = panels.view_overlay(c.images[k], k, c.pred, c.scene, c.colors, self.selected)
        self.gui_view_image.image = resize_to_width(img, PANEL_IMAGE_WIDTH)
        conf = np.array([b.confidence[k] for b in c.pred.bricks])
        self.gui_view_plot.figure = confidence_figure(conf, threshold=c.pred.threshold, view=k,
                                                      highlight=self.selected, colors=c.colors)

    def _update_dag(self) -> None:
        c = self.cur
        if c is None:
            self.gui_dag.figure = dag_figure(panels.empty_prediction())
            self.gui_order.content = ""
            return
        s = c.score
        labels = [panels.brick_label(i, c.pred) for i in range(c.pred.num_bricks)]
        self.gui_dag.figure = dag_figure(
            c.pred, correct=s.correct if s else None, true_steps=s.true_steps if s else None,
            first_wrong=s.first_wrong_step if s else None, edge_threshold=float(self.gui_edge_threshold.value),
            highlight=self.selected, labels=labels)
        self.gui_order.content = panels.order_markdown(c.pred, c.scene, c.score)
