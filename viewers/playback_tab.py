"""The inspector's Playback tab: step through the assembly under physics in viser (docs/playback.md).

All simulation and verdicts come from :mod:`core_model.sim.player`; this module only draws and paces them.

    tab = PlaybackTab(server, source)      # source() -> (scene, prediction or None, library) or None
    tab.next(); tab.wait()                 # place the next brick (animated), block until it settled
    tab.goto(0)                            # back to the empty world (restored saved state)

Scene nodes: ``/playback/<sequence>/brick_<s>`` the brick placed at step s (solid, moving while it falls),
``/playback/<sequence>/ghost_<s>`` the not yet placed target bricks (translucent), ``/playback/<sequence>/
current`` a yellow wireframe on the brick being placed. ``<sequence>`` is ``predicted`` or ``truth``; in
side-by-side mode the truth is drawn shifted along +x, in overlay mode on top of the prediction, translucent.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np
import viser

from core_model.library import BrickLibrary
from core_model.prediction import Prediction
from core_model.scene import Scene

from core_model.sim.player import Item, PlaybackParams, Player, predicted_sequence, truth_sequence

from .viser_helpers import RealTimePacer, add_brick_mesh

MODES = ("predicted", "truth", "side by side", "overlay")
GHOST_RGB = (160, 160, 160)
HIGHLIGHT_RGB = (255, 212, 0)
FAIL_RGB = (230, 30, 30)

Source = Callable[[], "tuple[Scene, Prediction | None, BrickLibrary] | None"]


class PlaybackTab:
    """The Playback controls (built in the current GUI container) and the 3D nodes they drive.

    Args:
        server: the viser server.
        source: returns what to play (scene, its prediction or None, its library), or None.
        params: simulation settings.
        set_other_layers: optional callback(visible) to hide the host's own 3D layers while playing.
    """

    def __init__(self, server: viser.ViserServer, source: Source, params: PlaybackParams | None = None, *,
                 set_other_layers: Callable[[bool], None] | None = None):
        self.server = server
        self.source = source
        self.params = params or PlaybackParams()
        self._set_other_layers = set_other_layers
        self._lock = threading.RLock()
        self._worker: threading.Thread | None = None
        self._playing = False
        self._key = None
        self.players: dict[str, Player] = {}
        self.offsets: dict[str, np.ndarray] = {}
        self.nodes: dict[str, object] = {}
        self.frame_times: list[float] = []
        self._highlighted: dict[str, int] = {}
        self._ends: dict[str, tuple[int, dict]] = {}
        self.error = ""
        gui = server.gui
        self.gui_mode = gui.add_dropdown("Sequence", MODES, initial_value="predicted",
                                         hint="predicted instructions, the true ones, or both")
        self.gui_step = gui.add_slider("Step", 0, 1, 1, 0, hint="number of bricks placed")
        self.gui_buttons = gui.add_button_group("Controls", ["Previous", "Next", "Play", "Pause"])
        self.gui_speed = gui.add_slider("Speed", 0.25, 16.0, 0.25, 1.0, hint="1 = real time")
        self.gui_verdict = gui.add_markdown("")
        self.gui_summary = gui.add_markdown("")
        self.gui_mode.on_update(lambda _: self._spawn(self._reload))
        self.gui_step.on_update(lambda _: self._on_slider())
        self.gui_buttons.on_click(lambda ev: self._on_button(ev.target.value))
        self._syncing = False

    # ------------------------------------------------------------------ public (also what the buttons do)

    def load(self) -> None:
        """(Re)build the players for what ``source`` returns now and draw step 0."""
        with self._lock:
            self._clear()
            for p in self.players.values():
                p.close()
            self.players.clear()
            self._ends.clear()
            self._highlighted.clear()
            self.error = ""
            src = self.source()
            self._key = self._source_key(src)
            if src is None:
                self.error = "Nothing to play."
                self._update_panels()
                return
            scene, pred, lib = src
            mode = self.gui_mode.value
            names = {"predicted": ["predicted"], "truth": ["truth"]}.get(mode, ["predicted", "truth"])
            for name in names:
                items = self._items(name, scene, pred)
                if items is None:
                    continue
                self.players[name] = Player(lib, items, self.params, scene=scene if scene.bricks else None)
            self.offsets = {n: np.zeros(3) for n in self.players}
            if mode == "side by side" and "truth" in self.offsets:
                xs = [b.position[0] for b in scene.bricks] or [0.0]
                self.offsets["truth"] = np.array([max(xs) - min(xs) + 4.0, 0.0, 0.0])
            self.library = lib
            if self._set_other_layers is not None:
                self._set_other_layers(False)
            self._sync_slider()
            self._draw()

    def next(self) -> None:
        self._spawn(lambda: self._goto(self.step + 1, animate=True))

    def prev(self) -> None:
        self._spawn(lambda: self._goto(self.step - 1, animate=False))

    def goto(self, step: int) -> None:
        self._spawn(lambda: self._goto(step, animate=False))

    def play(self) -> None:
        """Animate step after step to the end (or until :meth:`pause`)."""
        self._playing = True

        def run():
            while self._playing and self.step < self.length:
                self._goto(self.step + 1, animate=True)
            self._playing = False

        self._spawn(run)

    def pause(self) -> None:
        """Stop playing after the step in progress."""
        self._playing = False

    def wait(self, timeout: float = 120.0) -> None:
        """Block until the running step or play finishes (for scripts and tests)."""
        w = self._worker
        if w is not None:
            w.join(timeout)

    @property
    def step(self) -> int:
        return max((p.current for p in self.players.values()), default=0)

    @property
    def length(self) -> int:
        return max((len(p) for p in self.players.values()), default=0)

    def fps(self, last: int = 60) -> float:
        """Frames streamed per second over the last ``last`` frames of an animation."""
        t = self.frame_times[-last:]
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 and t[-1] > t[0] else 0.0

    def end(self, name: str) -> dict:
        """:meth:`Player.finish` of player ``name`` (cached for its current last saved state)."""
        player = self.players[name]
        key = id(player.snapshots[-1])
        if name not in self._ends or self._ends[name][0] != key:
            self._ends[name] = (key, player.finish())
        return self._ends[name][1]

    def stop(self) -> None:
        self.pause()
        self.wait()
        for p in self.players.values():
            p.close()

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _source_key(src):
        return None if src is None else (id(src[0]), id(src[1]))

    def _items(self, name: str, scene: Scene, pred: Prediction | None) -> list[Item] | None:
        if name == "truth":
            if not scene.bricks:
                self.error += "This scene has no ground truth: no true sequence. "
                return None
            return truth_sequence(scene)
        if pred is None:
            self.error += "No prediction: no predicted sequence. "
            return None
        items, problems = predicted_sequence(pred)
        self.error += " ".join(problems)
        return items

    def _spawn(self, fn) -> None:
        """Run ``fn`` on the worker thread (one at a time; a click while busy waits for the running one)."""
        def run():
            with self._lock:
                if self._key != self._source_key(self.source()):
                    self.load()
                try:
                    fn()
                except Exception as e:  # noqa: BLE001 - a playback failure must never take the server down
                    self.error = f"Playback failed: {type(e).__name__}: {e}"
                    self._update_panels()
        prev = self._worker
        if prev is not None and prev.is_alive():
            prev.join()
        self._worker = threading.Thread(target=run, daemon=True, name="playback")
        self._worker.start()

    def _reload(self) -> None:
        self.load()

    def _on_button(self, value: str) -> None:
        {"Previous": self.prev, "Next": self.next, "Play": self.play, "Pause": self.pause}[value]()

    def _on_slider(self) -> None:
        if self._syncing:
            return
        target = int(self.gui_step.value)
        if target != self.step:
            self.goto(target)

    def _sync_slider(self) -> None:
        self._syncing = True
        try:
            self.gui_step.max = max(self.length, 1)
            self.gui_step.value = self.step
        finally:
            self._syncing = False

    def _goto(self, step: int, *, animate: bool) -> None:
        step = max(0, min(step, self.length))
        for name, player in self.players.items():
            if step > player.current and animate:
                self._animate(name, player)
            else:
                player.goto(step)
            self._draw_player(name)
        self._sync_slider()
        self._update_panels()

    def _animate(self, name: str, player: Player) -> None:
        """Place the player's next brick, streaming every physics frame at the chosen speed."""
        if player.done:
            return
        frame_dt = self.params.frame_every * self.params.time_step
        s = player.current
        pacer = RealTimePacer()
        off = self.offsets[name]

        def on_frame(pl: Player, _physics_step: int) -> None:
            if _physics_step == 0:
                self._remove(f"/playback/{name}/ghost_{s}")
            pos, quat = pl.world.poses()
            with self.server.atomic():
                for i, st in enumerate(pl.live_steps):
                    node = self._brick_node(name, st, pl)
                    node.position = pos[i] + off
                    node.wxyz = quat[i]
                hl = self._highlight(name, s, pl)
                hl.position, hl.wxyz = pos[-1] + off, quat[-1]
            self.server.flush()
            self.frame_times.append(time.perf_counter())
            pacer.wait(frame_dt, self.gui_speed.value)

        player.forward(on_frame)

    # ------------------------------------------------------------------ drawing

    def _add(self, name: str, handle):
        self.nodes[name] = handle
        return handle

    def _remove(self, name: str) -> None:
        h = self.nodes.pop(name, None)
        if h is not None:
            h.remove()

    def _clear(self) -> None:
        for name in list(self.nodes):
            self._remove(name)

    def _brick_node(self, name: str, step: int, player: Player):
        key = f"/playback/{name}/brick_{step}"
        if key not in self.nodes:
            it = player.items[step]
            overlay_truth = name == "truth" and self.gui_mode.value == "overlay"
            self._add(key, add_brick_mesh(self.server.scene, key, self.library, it.shape, texture=it.texture,
                                          flat_shading=True, opacity=0.45 if overlay_truth else 1.0))
        return self.nodes[key]

    def _highlight(self, name: str, step: int, player: Player):
        key = f"/playback/{name}/current"
        it = player.items[step]
        h = self.nodes.get(key)
        if h is None or self._highlighted.get(name) != step:
            self._remove(key)
            h = self._add(key, add_brick_mesh(self.server.scene, key, self.library, it.shape, color=HIGHLIGHT_RGB,
                                              wireframe=True, scale=1.06))
            self._highlighted[name] = step
        return h

    def _draw(self) -> None:
        for name in self.players:
            self._draw_player(name)
        self._update_panels()

    def _draw_player(self, name: str) -> None:
        """Nodes of ``name`` for its current step: placed bricks at their saved poses, ghosts for the rest."""
        player = self.players[name]
        off = self.offsets[name]
        snap = player.state()
        placed = set(snap.steps)
        with self.server.atomic():
            for key in [k for k in self.nodes if k.startswith(f"/playback/{name}/")]:
                kind, _, idx = key.rsplit("/", 1)[1].partition("_")
                if kind == "current" or (kind == "brick" and int(idx) not in placed) or \
                        (kind == "ghost" and int(idx) in placed):
                    self._remove(key)
            for i, st in enumerate(snap.steps):
                node = self._brick_node(name, st, player)
                node.position, node.wxyz = snap.positions[i] + off, snap.quaternions[i]
            if player.current > 0 and player.current - 1 in placed:
                s = player.current - 1
                i = snap.steps.index(s)
                hl = self._highlight(name, s, player)
                hl.position, hl.wxyz = snap.positions[i] + off, snap.quaternions[i]
            if name == "truth" and self.gui_mode.value == "overlay":
                return
            for s in range(player.current, len(player)):
                key = f"/playback/{name}/ghost_{s}"
                it = player.items[s]
                if key in self.nodes or player.pose_problem(it):
                    continue
                self._add(key, add_brick_mesh(
                    self.server.scene, key, self.library, it.shape, color=GHOST_RGB, opacity=0.2, flat_shading=True,
                    cast_shadow=False, receive_shadow=False, position=np.asarray(it.position) + off,
                    wxyz=it.quaternion))

    def _update_panels(self) -> None:
        lines = []
        if self.error:
            lines.append(f"⚠ {self.error}")
        for name, player in self.players.items():
            s = player.current
            head = f"**{name}**: step {s}/{len(player)}"
            if s == 0:
                lines.append(f"{head} · nothing placed yet")
                continue
            v = player.verdicts[s - 1]
            lines.append(f"{head} · {'✓' if v.ok else '✗'} {v.message()}")
        self.gui_verdict.content = "\n\n".join(lines)
        summary = []
        for name, player in self.players.items():
            if not player.done:
                continue
            end = self.end(name)
            fails = [v.step for v in player.verdicts if not v.ok]
            cr = "-" if end["complete_rate"] is None else f"{end['complete_rate']:.1f}%"
            summary.append(f"**{name} at the end**: the structure {'stands' if end['stable'] else 'does NOT stand'} · "
                           f"Complete Rate of the settled result {cr} · "
                           + (f"first failure at step {fails[0]}" if fails else "every step as intended"))
        if self.frame_times:
            summary.append(f"streamed {self.fps():.0f} frames/s")
        self.gui_summary.content = "\n\n".join(summary)


def add_playback_tab(inspector, tabs) -> PlaybackTab:
    """Add the Playback tab to the inspector's tab group (``tabs``); it plays ``inspector.cur``'s scene.

    The tab notices a scene switch at its next action and reloads. The one line in the inspector's
    ``_build_gui`` is ``self.playback = add_playback_tab(self, tabs)``.
    """

    def source():
        cur = inspector.cur
        return None if cur is None else (cur.scene, cur.base, cur.library)

    with tabs.add_tab("Playback", viser.Icon.PLAYER_PLAY):
        return PlaybackTab(inspector.server, source, set_other_layers=inspector.set_layers_visible)
