"""The inspector's Robot tab: a Franka Panda builds the selected scene, step by step, in viser (docs/inspector.md).

All simulation, motion and verdicts come from :class:`core_model.sim.robot.cell.Cell` (docs/robot.md); this
module only draws and paces them. The cell runs on one worker thread (a queue of jobs), so the UI never waits.

    tab = RobotTab(server, source)          # source() -> (scene, prediction or None, library) or None
    tab.next(); tab.wait()                  # the arm executes the next instruction (animated), then idles
    tab.goto(0); tab.wait()                 # back to the start (the cell's saved states)

Scene nodes, in cell coordinates (library units, z up, the Panda's base at the origin), under the frame
``/robot`` placed at minus the Detection Area's offset (the target model stands where the inspector draws the
scene): ``arm/link_<k>`` a frame per URDF link (k = 0 the base, k = j + 1 the child of PyBullet joint j) with
its visual meshes (``part_<c>``, one per material colour), moved in place each streamed frame; ``bricks/<handle>``
every brick (the target, the tray, what was built); ``ghosts/step_<s>`` the instructions not yet executed,
translucent, at their poses in the Assembly Area (red: the step failed); ``current`` a yellow wireframe on
the pose of the step in progress; ``areas/*`` the Detection Area, Brick Library and Assembly Area.
"""

from __future__ import annotations

import functools
import importlib.util
import queue
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable

import numpy as np
import viser

from core_model.geometry import matrix_to_quat, pose_matrix

from .playback_tab import FAIL_RGB, GHOST_RGB, HIGHLIGHT_RGB, PlaybackTab, Source
from .viser_helpers import RealTimePacer, add_brick_mesh

SEQUENCES = ("truth", "predicted")
AREAS = {"detection": ("Detection Area", (120, 160, 230)), "tray": ("Brick Library", (230, 180, 90)),
         "assembly": ("Assembly Area", (110, 200, 130))}
WHITE = (240, 240, 240)
MOVED = 1e-4  # a node is sent again when its position (units) or quaternion changed more than this


class _Interrupted(Exception):
    """Raised inside the cell's frame callback to abandon the running step (scene switch, stop)."""


# ----------------------------------------------------------------------------- the Panda's visual meshes

def panda_urdf() -> Path:
    """The URDF the cell loads (``core_model.sim.robot.panda.PANDA_URDF`` in ``pybullet_data``), located
    without importing the package (only ``core_model.sim`` imports the simulator)."""
    from core_model.sim.robot.panda import PANDA_URDF

    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("pybullet_data is not installed: no Panda meshes to draw")
    return Path(list(spec.submodule_search_locations)[0]) / PANDA_URDF


def _origin(el) -> np.ndarray:
    """4x4 transform of a URDF ``<origin xyz rpy>`` element (None: identity); rpy = fixed-axis x, y, z."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    if el is not None:
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in el.get("rpy", "0 0 0").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    return T


@functools.lru_cache(maxsize=4)
def panda_parts(urdf: str, scale: float) -> tuple[list[str], list[list[tuple]], np.ndarray]:
    """The visual meshes of ``urdf`` as the cell draws the arm, at ``scale`` metres per unit.

    Returns the link names in the order of :attr:`CellFrame.link_positions` (the root link, then the child
    link of each joint in file order: PyBullet's link order for this chain); per link, one (vertices (V, 3)
    float32 in the link frame, units; faces (F, 3) uint32; rgb) per material colour; and the root link's
    frame in its inertial frame (4x4, units), since PyBullet reports a base's pose at its centre of mass.
    Loaded with trimesh once per process (a few seconds)."""
    import trimesh

    root = ET.parse(urdf).getroot()
    links = {el.get("name"): el for el in root.findall("link")}
    children = [j.find("child").get("link") for j in root.findall("joint")]
    names = [next(n for n in links if n not in children)] + children
    colors = {m.get("name"): m.find("color").get("rgba") for m in root.iter("material") if m.find("color") is not None}
    parts = []
    for name in names:
        groups: dict[tuple, list] = {}
        for vis in links[name].findall("visual"):
            mesh_el, mat = vis.find("geometry/mesh"), vis.find("material")
            if mesh_el is None:
                continue
            T = _origin(vis.find("origin"))
            T[:3, :3] *= np.array([float(v) for v in mesh_el.get("scale", "1 1 1").split()])
            rgba = colors.get(mat.get("name")) if mat is not None else None
            rgb = WHITE if rgba is None else tuple(int(255 * float(c)) for c in rgba.split()[:3])
            loaded = trimesh.load(Path(urdf).parent / mesh_el.get("filename").replace("package://", ""))
            for g in (loaded.geometry.values() if isinstance(loaded, trimesh.Scene) else [loaded]):
                m = getattr(g.visual, "material", None)
                c = tuple(int(x) for x in m.main_color[:3]) if hasattr(m, "main_color") else rgb
                groups.setdefault(c, []).append(trimesh.Trimesh(g.vertices, g.faces, process=False).apply_transform(T))
        parts.append([(np.asarray(m.vertices / scale, np.float32), np.asarray(m.faces, np.uint32), c)
                      for c, m in ((c, trimesh.util.concatenate(ms)) for c, ms in groups.items())])
    base_in_com = np.linalg.inv(_origin(links[names[0]].find("inertial/origin")))
    base_in_com[:3, 3] /= scale
    return names, parts, base_in_com


# ----------------------------------------------------------------------------- the tab

class RobotTab:
    """The Robot controls (built in the current GUI container) and the 3D nodes they drive.

    Args:
        server, source: the viser server; what to build (scene, its prediction or None, its library) or None.
        params: the cell's settings (:class:`core_model.sim.robot.cell.CellParams`; None: the defaults).
        set_other_layers: optional callback(visible) to hide the host's own 3D layers while the tab is used.
        max_fps: the frame rate streamed (the cell ticks 60 times per simulated second: a frame is sent at the
            first tick 0.85 / max_fps s or more after the last one; the simulation in between still runs).
    """

    def __init__(self, server: viser.ViserServer, source: Source, params=None, *,
                 set_other_layers: Callable[[bool], None] | None = None, max_fps: float = 30.0):
        self.server, self.source, self.params, self.max_fps = server, source, params, max_fps
        self._set_other_layers = set_other_layers
        self._lock, self._jobs, self._worker = threading.RLock(), queue.Queue(), None
        self._playing = self._interrupt = self._stopping = self._used = self._syncing = False
        self._key = self.cell = self._end = None
        self.nodes: dict[str, object] = {}  # scene nodes of this cell (the arm's are in arm_nodes, kept)
        self._sent: dict[int, np.ndarray] = {}  # brick handle -> last pose sent (7,)
        self._kinds: dict[int, tuple[str, str]] = {}  # brick handle -> (shape, texture)
        self._ghost_state: dict[int, str] = {}  # step -> "todo", "fail" or "" (no ghost)
        self.arm_nodes, self.frame_times = [], []  # the arm's link frames (kept across cells); streamed frames' times
        self.error = self.phase = ""
        gui = server.gui
        self.gui_sequence = gui.add_dropdown("Sequence", SEQUENCES, initial_value="truth",
                                             hint="the scene's true instructions, or the inspector's prediction")
        self.gui_step = gui.add_slider("Step", 0, 1, 1, 0, hint="instructions executed")
        self.gui_buttons = gui.add_button_group("Controls", ["Previous", "Next", "Play", "Pause"])
        self.gui_speed = gui.add_slider("Speed", 0.25, 8.0, 0.25, 1.0, hint="1 = real time")
        self.gui_view = gui.add_button("Look at the cell", hint="move your camera over the whole cell")
        self.gui_verdict = gui.add_markdown("")
        self.gui_summary = gui.add_markdown("")
        self.root = server.scene.add_frame("/robot", show_axes=False)  # at -detection: the target on the scene
        self.gui_sequence.on_update(lambda _: (self.pause(), setattr(self, "_interrupt", True), self._submit(self.load)))
        self.gui_step.on_update(lambda _: self._on_slider())
        self.gui_buttons.on_click(lambda ev: self._on_button(ev.target.value))
        self.gui_view.on_click(lambda ev: ev.client is not None and self.look_at_cell(ev.client))

    # shared with the Playback tab (one home): the controls (next, prev, goto: executed without streaming; play;
    # pause: after the instruction in progress), the instructions, node bookkeeping, the slider, the frame rate
    next, prev, goto, play, pause, fps = (PlaybackTab.next, PlaybackTab.prev, PlaybackTab.goto, PlaybackTab.play,
                                          PlaybackTab.pause, PlaybackTab.fps)
    _items, _add, _remove, _sync_slider, _on_slider, _on_button = (
        PlaybackTab._items, PlaybackTab._add, PlaybackTab._remove, PlaybackTab._sync_slider, PlaybackTab._on_slider,
        PlaybackTab._on_button)
    _source_key = staticmethod(PlaybackTab._source_key)

    # ------------------------------------------------------------------ public (also what the buttons do)

    def load(self) -> None:
        """(Re)build the cell for what ``source`` returns now and draw its start (worker thread)."""
        from core_model.sim.robot.cell import Cell

        with self._lock:
            self._used = True
            self._close_cell()
            self._clear()
            self.error, self.phase, self._end = "", "", None
            src = self.source()
            self._key = self._source_key(src)
            items = None if src is None else self._items(self.gui_sequence.value, src[0], src[1])
            if items is None:
                self.error = self.error or "Nothing to build."
                return self._update_panels()
            scene, pred, lib = src
            self.library = lib
            self.cell = c = Cell(lib, items, self.params, scene=scene if scene.bricks else None)
            self._kinds = {h: (scene.bricks[k].shape, scene.bricks[k].texture) for k, h in enumerate(c.target_handles)}
            self._kinds.update({h: (s, t) for s, t, h in c.tray})
            if self._set_other_layers is not None:
                self._set_other_layers(False)
            self.root.position = -c.detection
            self._draw_arm()
            self._draw_areas()
            self._draw()

    def wait(self, timeout: float = 300.0) -> None:
        """Block until every submitted job is done (for scripts and tests)."""
        done = threading.Event()
        self._submit(done.set, reload=False)
        done.wait(timeout)

    def source_changed(self) -> None:
        """The host switched scene: stop the running instruction at its next frame and rebuild for the new
        scene (only once the tab has been used; never blocks the caller)."""
        if self._used and self._source_key(self.source()) != self._key:
            self._playing = False
            self._interrupt = True
            self._submit(lambda: None)  # the worker rebuilds before it runs a job for another source

    def look_at_cell(self, client) -> None:
        """Move one browser client's camera above the cell, looking at the Panda's base."""
        o = np.asarray(self.root.position)
        with client.atomic():
            client.camera.position, client.camera.look_at = o + (2.0, -34.0, 26.0), o + (0.0, 0.0, 2.0)

    @property
    def step(self) -> int:
        return 0 if self.cell is None else self.cell.current

    @property
    def length(self) -> int:
        return 0 if self.cell is None else len(self.cell)

    def end(self) -> dict:
        """:func:`core_model.sim.robot.assemble.replica` of the finished cell (cached until it changes)."""
        from core_model.sim.robot.assemble import replica

        key = (id(self.cell), self.cell.current, len(self.cell.verdicts), id(self.cell.verdicts[-1]))
        if self._end is None or self._end[0] != key:
            self._end = (key, replica(self.cell))
        return self._end[1]

    def stop(self) -> None:
        """Abandon the running instruction and the queued ones, stop the worker and close the cell."""
        self._playing, self._interrupt, self._stopping = False, True, True
        if self._worker is not None and self._worker.is_alive():
            self._jobs.put((None, False))
            self._worker.join(60.0)
        with self._lock:
            self._close_cell()

    # ------------------------------------------------------------------ the worker

    def _submit(self, fn, *, reload: bool = True) -> None:
        """Queue ``fn`` for the worker thread; with ``reload`` the cell is rebuilt first when the source changed."""
        self._jobs.put((fn, reload))
        if self._worker is None or not self._worker.is_alive():
            self._worker = threading.Thread(target=self._work, daemon=True, name="robot-tab")
            self._worker.start()

    _spawn = _submit  # what the Playback tab's controls call

    def _work(self) -> None:
        while True:
            fn, reload = self._jobs.get()
            if fn is None:
                return
            if self._stopping and reload:  # stopping: only the waiters' markers still run
                continue
            with self._lock:
                try:
                    self._interrupt = False
                    if reload and fn != self.load and self._key != self._source_key(self.source()):
                        self.load()
                    fn()
                except _Interrupted:
                    self._close_cell()  # abandoned mid-step: this cell is not reused
                    self._key = "interrupted"  # so the next job rebuilds for the current source
                    self._update_panels()
                except Exception as e:  # noqa: BLE001 - a robot failure must never take the server down
                    self.error = f"Robot failed: {type(e).__name__}: {e}"
                    self._update_panels()

    def _close_cell(self) -> None:
        if self.cell is not None:
            self.cell.close()
            self.cell = None

    def _goto(self, step: int, *, animate: bool) -> None:
        if self.cell is not None:
            step = max(0, min(step, self.length))
            self._animate() if animate and step == self.step + 1 else self.cell.goto(step)
            self._draw()

    def _animate(self) -> None:
        """Execute the next instruction, streaming frames paced to the chosen speed."""
        cell = self.cell
        frame_dt = cell.params.control_every * cell.params.time_step
        self.frame_times.clear()
        self._remove("/robot/current")
        self._at_target("/robot/current", cell.next_step, color=HIGHLIGHT_RGB, wireframe=True, scale=1.06)
        pacer = RealTimePacer()
        last_sent = [-np.inf]

        def on_frame(c, phase: str) -> None:
            if self._interrupt or self._key != self._source_key(self.source()):
                raise _Interrupted
            now = time.perf_counter()
            if now - last_sent[0] >= 0.85 / self.max_fps:  # ticks come every 1/60 s: 2 of them at 30 fps
                self._stream(c.frame())
                last_sent[0] = now
                self.frame_times.append(time.perf_counter())
            if phase != self.phase:
                self.phase = phase
                self._update_panels()
            pacer.wait(frame_dt, self.gui_speed.value)

        cell.forward(on_frame)
        self.phase = ""

    # ------------------------------------------------------------------ drawing

    def _clear(self) -> None:
        for name in list(self.nodes):
            self._remove(name)
        self._sent, self._ghost_state = {}, {}

    def _draw_arm(self) -> None:
        """Add the Panda's link frames and meshes once (they are only moved afterwards)."""
        scale = self.cell.params.scale
        if self.arm_nodes and self._arm_scale == scale:
            return
        for h in self.arm_nodes:
            h.remove()
        names, parts, self._base_in_com = panda_parts(str(panda_urdf()), scale)
        self.arm_nodes, self._arm_scale = [], scale
        for k, link_parts in enumerate(parts):
            frame = self.server.scene.add_frame(f"/robot/arm/link_{k}", show_axes=False)
            for c, (v, f, rgb) in enumerate(link_parts):
                self.server.scene.add_mesh_simple(f"/robot/arm/link_{k}/part_{c}", vertices=v, faces=f, color=rgb)
            self.arm_nodes.append(frame)

    def _draw_areas(self) -> None:
        """The Detection Area (around the target), the Brick Library (around the tray), the Assembly Area
        (around the instructions' poses), as flat boxes on the ground with a label."""
        c, frame = self.cell, self.cell.frame()
        handles = c.world.handles
        xy = {"detection": [frame.positions[i, :2] for i, h in enumerate(handles) if h in c.target_handles],
              "tray": [frame.positions[handles.index(h), :2] for _, _, h in c.tray],
              "assembly": [np.asarray(it.position, float)[:2] + c.assembly[:2] for it in c.items
                           if np.isfinite(np.asarray(it.position, float)).all()]}
        for name, pts in ((n, pts) for n, pts in xy.items() if pts):
            lo, hi = np.min(pts, axis=0) - 1.5, np.max(pts, axis=0) + 1.5
            centre = (*(lo + hi) / 2, 0.01)
            key, (label, rgb) = f"/robot/areas/{name}", AREAS[name]
            self._add(key, self.server.scene.add_box(key, rgb, (*(hi - lo), 0.02), opacity=0.35, position=centre,
                                                     cast_shadow=False))
            self._add(key + "_label", self.server.scene.add_label(key + "_label", label, position=(*lo, 0.05)))

    def _stream(self, frame) -> None:
        """Move the arm's link frames and the bricks that moved to ``frame`` (one atomic batch)."""
        lp, lq = frame.link_positions.copy(), frame.link_quaternions.copy()
        base = pose_matrix(lp[0], lq[0]) @ self._base_in_com  # the base's URDF frame, not its centre of mass
        lp[0], lq[0] = base[:3, 3], matrix_to_quat(base[:3, :3])
        with self.server.atomic():
            for node, p, q in zip(self.arm_nodes, lp, lq):
                node.position, node.wxyz = p, q
            for i, h in enumerate(self.cell.world.handles):
                pose, prev, key = np.r_[frame.positions[i], frame.quaternions[i]], self._sent.get(h), f"/robot/bricks/{h}"
                if h not in self._kinds or (prev is not None and np.abs(pose - prev).max() <= MOVED):
                    continue
                if key not in self.nodes:  # the target model is a little translucent: it is looked at, not built
                    self._add(key, add_brick_mesh(self.server.scene, key, self.library, self._kinds[h][0], texture=
                              self._kinds[h][1], flat_shading=True, opacity=0.7 if frame.roles[i] == "target" else 1))
                self.nodes[key].position, self.nodes[key].wxyz = frame.positions[i], frame.quaternions[i]
                self._sent[h] = pose
        self.server.flush()

    def _at_target(self, key: str, s: int, **kwargs) -> None:
        """Mesh ``key``: instruction ``s``'s shape at its pose in the Assembly Area (none for an unknown shape or
        a pose that is not finite); ``kwargs`` go to :func:`add_brick_mesh`."""
        it = self.cell.items[s]
        if it.shape in self.library.shapes and np.isfinite(np.r_[it.position, it.quaternion]).all():
            self._add(key, add_brick_mesh(self.server.scene, key, self.library, it.shape,
                                          position=np.asarray(it.position, float) + self.cell.assembly,
                                          wxyz=it.quaternion, **kwargs))

    def _draw(self) -> None:
        """The cell's current state: arm, bricks, ghosts of the instructions not yet (or not well) executed."""
        c = self.cell
        self._remove("/robot/current")
        self._stream(c.frame())
        with self.server.atomic():
            for s in range(len(c)):
                v = c.verdict_of(s)  # the cell may build the steps in another order (Cell.order)
                state = "todo" if v is None else ("" if v.ok else "fail")
                key = f"/robot/ghosts/step_{s}"
                if self._ghost_state.get(s) == state:
                    continue
                self._remove(key)
                self._ghost_state[s] = state
                if state:
                    self._at_target(key, s, color=GHOST_RGB if state == "todo" else FAIL_RGB, cast_shadow=False,
                                    opacity=0.25 if state == "todo" else 0.5, receive_shadow=False, flat_shading=True)
        self._sync_slider()
        self._update_panels()

    def _update_panels(self) -> None:
        c = self.cell
        lines = [f"⚠ {self.error}"] if self.error else []
        if c is not None:
            s = c.current
            head = f"**{self.gui_sequence.value}**: step {s}/{len(c)}"
            if self.phase:
                lines.append(f"{head} · executing step {c.next_step}: {self.phase}")
            elif s == 0:
                lines.append(f"{head} · nothing built yet")
            else:
                v = c.verdicts[s - 1]
                lines.append(f"{head} · {'✓' if v.ok else '✗'} {v.message()}")
            first = next((v for v in c.verdicts[:s] if not v.ok), None)
            if first is not None:
                lines.append(f"first failure: step {first.step}, {first.cause}: {first.detail}")
        self.gui_verdict.content = "\n\n".join(lines)
        summary = []
        if c is not None and c.done and not self.phase and len(c):
            end = self.end()
            ok = sum(v.ok for v in c.verdicts)
            rebuilt = {True: "the target is rebuilt", False: "the replica does NOT match the target"}.get(
                end["matching"], "no target to compare")
            cr = "" if end["complete_rate"] is None else f" · Complete Rate {end['complete_rate']:.1f}%"
            summary.append(f"**at the end**: {ok}/{len(c)} steps ok · the structure "
                           f"{'stands' if end['standing'] else 'does NOT stand'} · {rebuilt}{cr}")
        if self.frame_times:
            summary.append(f"streamed {self.fps():.0f} frames/s")
        self.gui_summary.content = "\n\n".join(summary)


def add_robot_tab(inspector, tabs) -> RobotTab:
    """Add the Robot tab to the inspector's tab group (``tabs``); it builds ``inspector.cur``'s scene. The
    inspector calls :meth:`RobotTab.source_changed` from ``show``: a scene switch stops the running step."""

    def source():
        cur = inspector.cur
        return None if cur is None else (cur.scene, cur.base, cur.library)

    with tabs.add_tab("Robot", viser.Icon.ROBOT):
        return RobotTab(inspector.server, source, set_other_layers=inspector.set_layers_visible)
