"""The step player: place the bricks of an instruction sequence one by one in the brick world and judge
every step (docs/playback.md). This is what "stands" means everywhere: the inspector's Playback tab
(:mod:`viewers.playback_tab`), the headless ``neural-assembler playback`` (:mod:`core_model.sim.playback`)
and the CLEVR generator's stand check all drive this player.

    from core_model.sim.player import Player, truth_sequence
    from core_model.sim.playback import play_scene
    player = Player(library, truth_sequence(scene), scene=scene)
    verdict = player.forward()            # place the next brick, simulate until it settles
    player.goto(0)                        # back to the empty world (a saved snapshot, not reversed physics)
    report = play_scene(scene, library, "truth")   # every step + the final check, as report.json holds it

Step s spawns brick s of the sequence ``drop_gap`` above its pose and simulates until everything settles,
in one live PyBullet world (as the CLEVR generator builds its scenes). After every step the world state is
saved (PyBullet ``saveState``: poses, velocities, contact caches); going back restores that state (bricks
and stud constraints added since are removed first), never a reversed simulation, and a step simulated
again after going back is bit-identical to the same step of a fresh replay (tested). LEGO bricks that seat
on studs are locked by fixed constraints (:mod:`core_model.sim.connections`).

Per step a :class:`Verdict`: problems (missing shape, non-finite or huge pose: the brick is skipped), spawn
collision (penetration into earlier bricks or the ground), settled or not, position / rotation error to
the intended pose after settling, fall (ended lower than intended: no support), earlier bricks disturbed.
At the end the structure is held for ``hold_steps`` more: it *stands* when nothing moves; the Complete Rate
of the settled result is ``core_model.metrics.per_scene_metrics`` on the settled poses.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from core_model.geometry import rotation_angle, tilt_angle, wrap_angle, yaw_from_quat
from core_model.library import BrickLibrary
from core_model.metrics import Thresholds, per_scene_metrics
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import Scene

from .connections import GROUND, seat_and_connect
from .stepping import Stepped
from .world import DEFAULT_SOLVER_ITERATIONS, BrickWorld


@dataclass
class Item:
    """One instruction: brick ``source`` of the prediction (or of the scene) at ``position`` (3,), wxyz
    ``quaternion`` (4,). Values are kept as given (NaN included): the player judges them."""

    source: int
    shape: str
    texture: str
    position: np.ndarray
    quaternion: np.ndarray

    @property
    def label(self) -> str:
        return f"{self.shape} {self.texture}"


LEGO_SOLVER_ITERATIONS = 150
"""Solver iterations of a world with stud connections (see :attr:`PlaybackParams.solver_iterations`)."""


@dataclass
class PlaybackParams:
    """Simulation and verdict settings (world units, seconds, degrees)."""

    drop_gap: float = 0.02
    """A brick spawns this far above its pose (the CLEVR generator drops from the same gap)."""
    time_step: float = 1 / 120
    """Physics step, seconds (the CLEVR generator's)."""
    max_steps: int = 360
    """Physics steps per placement before it counts as not settled (3 s)."""
    frame_every: int = 4
    """Physics steps per streamed frame: 120 Hz / 4 = 30 frames per simulated second."""
    lin_tol: float = 0.02
    ang_tol: float = 0.05
    calm_checks: int = 3
    disturb_pos: float = 0.05
    """An earlier brick moved more than this: disturbed (the CLEVR generator's rollback tolerance)."""
    disturb_rot_deg: float = 3.0
    spawn_penetration: float = 0.01
    """A spawned brick penetrating an earlier brick or the ground deeper than this collided at spawn."""
    max_coordinate: float = 100.0
    """A pose coordinate beyond this is refused (reported, brick skipped)."""
    hold_steps: int = 240
    """After the last step the structure is simulated this long (2 s): it stands when nothing moves
    more than ``disturb_pos`` / ``disturb_rot_deg`` (a creeping tower has moved well past that by then)."""
    solver_iterations: int | None = None
    """Constraint solver iterations per physics step; None = :data:`~core_model.sim.world.DEFAULT_SOLVER_ITERATIONS` (20), or 150 when stud
    connections are on: a chain of fixed stud constraints sags under a cantilever with fewer (at 20, 2 of
    the 4 bundled LEGO scenes' true sequences ended off target; at 150 none, in the same time)."""
    connections: bool | None = None
    """Lock LEGO bricks seated on studs with fixed constraints; None = on for LEGO libraries."""


@dataclass
class Snapshot:
    """The world after a step: per brick in the world (B of them, in placement order) the step that placed
    it, (B, 3) positions, (B, 4) wxyz quaternions, (B, 3) linear and (B, 3) angular velocities, and the
    stud connections as (parent, child) brick indices."""

    steps: list[int]
    positions: np.ndarray
    quaternions: np.ndarray
    linear: np.ndarray
    angular: np.ndarray
    connections: list[tuple[int, int]] = field(default_factory=list)

    @staticmethod
    def empty() -> "Snapshot":
        z = np.zeros((0, 3))
        return Snapshot([], z, np.zeros((0, 4)), z, z)

    def same_as(self, other: "Snapshot") -> bool:
        """Bit-identical poses, velocities and connections."""
        return (self.steps == other.steps and self.connections == other.connections
                and all(np.array_equal(a, b) for a, b in zip(
                    (self.positions, self.quaternions, self.linear, self.angular),
                    (other.positions, other.quaternions, other.linear, other.angular))))


@dataclass
class Disturbance:
    step: int
    moved: float
    turned_deg: float


@dataclass
class Verdict:
    """What happened at one step (see the module docstring). Errors are None when the brick was skipped."""

    step: int
    source: int
    shape: str
    texture: str
    problem: str = ""
    spawn_collision: bool = False
    spawn_penetration: float = 0.0
    collided_with: list[int] = field(default_factory=list)
    settled: bool = True
    physics_steps: int = 0
    position_error: float | None = None
    rotation_error_deg: float | None = None
    tilt_deg: float | None = None
    drop: float | None = None
    in_place: bool = False
    fell: bool = False
    connected_to: list[int] = field(default_factory=list)
    disturbed: list[Disturbance] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return (not self.problem and not self.spawn_collision and self.settled and self.in_place and not self.fell
                and not self.disturbed)

    def message(self) -> str:
        """One line a user can read."""
        head = f"step {self.step} ({self.shape} {self.texture})"
        if self.problem:
            return f"{head}: {self.problem}"
        parts = []
        if self.spawn_collision:
            who = ", ".join("ground" if s < 0 else f"step {s}" for s in self.collided_with)
            parts.append(f"collided at spawn with {who} ({self.spawn_penetration:.2f} deep)")
        if self.fell:
            parts.append(f"fell off its support ({self.drop:.2f} below its pose, tilted {self.tilt_deg:.0f}°)")
        parts.append(("settled where intended" if self.in_place else "settled off target") +
                     f" ({self.position_error:.2f} off, {self.rotation_error_deg:.1f}°)")
        if not self.settled:
            parts.append("did not come to rest")
        if self.disturbed:
            parts.append("disturbed " + ", ".join(f"step {d.step} (moved {d.moved:.2f}, turned {d.turned_deg:.0f}°)"
                                                  for d in self.disturbed))
        if self.connected_to:
            parts.append("plugged onto " + ", ".join("the ground" if s < 0 else f"step {s}" for s in self.connected_to))
        return f"{head}: " + "; ".join(parts)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ok"] = self.ok
        d["message"] = self.message()
        return d


# ----------------------------------------------------------------------------- sequences


def truth_sequence(scene: Scene) -> list[Item]:
    """The scene's true bricks in its assembly order (``scene.order``)."""
    order = [i for i in scene.order if 0 <= i < len(scene.bricks)] or list(range(len(scene.bricks)))
    return [Item(i, scene.bricks[i].shape, scene.bricks[i].texture, np.asarray(scene.bricks[i].position, float),
                 np.asarray(scene.bricks[i].quaternion, float)) for i in order]


def predicted_sequence(pred: Prediction) -> tuple[list[Item], list[str]]:
    """The predicted bricks in the predicted order, and problems of the order (an order that is not a
    permutation is repaired: its valid first occurrences, then the bricks it left out)."""
    n = len(pred.bricks)
    problems = []
    order: list[int] = []
    for x in pred.order:
        if isinstance(x, (int, np.integer)) and 0 <= x < n and x not in order:
            order.append(int(x))
    if sorted(order) != list(range(n)) or len(order) != len(pred.order):
        problems.append(f"prediction order {list(pred.order)} is not a permutation of its {n} bricks: "
                        f"played as {order + [i for i in range(n) if i not in order]}")
        order += [i for i in range(n) if i not in order]
    items = [Item(i, pred.bricks[i].shape, pred.bricks[i].texture, np.asarray(pred.bricks[i].position, float),
                  np.asarray(pred.bricks[i].quaternion, float)) for i in order]
    return items, problems


# ----------------------------------------------------------------------------- the player


FrameCallback = Callable[["Player", int], None]


class Player(Stepped):
    """Plays ``items`` in a PyBullet world of ``library``, one step at a time (see the module docstring).

    ``snapshots[s]`` is the world after ``s`` steps (``snapshots[0]`` empty); ``verdicts[s]`` judges step s.
    ``current`` is the step count shown. ``scene`` (optional) is the target for :meth:`finish`'s Complete Rate.
    ``world`` (optional) is a :class:`BrickWorld` of ``library`` made with the defaults but the time step (the
    CLEVR generator's): it is reset and reused (a reset world plays exactly as a fresh one) and stays open
    on :meth:`close`; without it the player opens its own.
    """

    def __init__(self, library: BrickLibrary, items: list[Item], params: PlaybackParams | None = None, *,
                 scene: Scene | None = None, world: BrickWorld | None = None):
        self.library = library
        self.items = list(items)
        self.params = params or PlaybackParams()
        self.scene = scene
        self.connections = self.params.connections if self.params.connections is not None else library.kind == "lego"
        self.thresholds = Thresholds.for_library(library)
        self._own_world = world is None
        if world is None:
            world = BrickWorld(library, time_step=self.params.time_step)
        world.time_step = self.params.time_step
        world.solver_iterations = self.params.solver_iterations or (
            LEGO_SOLVER_ITERATIONS if self.connections else DEFAULT_SOLVER_ITERATIONS)
        world.reset()
        self.world = world
        self.snapshots: list[Snapshot] = [Snapshot.empty()]
        self.verdicts: list[Verdict] = []
        self._states = [self.world.save_state()]  # PyBullet states after s steps
        self._constraints: list[list[int]] = []  # per step, the stud constraints it created
        self.current = 0
        self.physics_steps = 0  # total simulated, for the benchmark
        self.live_steps: list[int] = []  # during forward(): the step of each brick in the world, in world order

    def close(self) -> None:
        if self._own_world:
            self.world.close()

    def __len__(self) -> int:
        return len(self.items)

    @property
    def done(self) -> bool:
        return self.current >= len(self.items)

    # -------------------------------------------------------------- saved states

    def _snapshot(self, steps: list[int], connections: list[tuple[int, int]]) -> Snapshot:
        pos, quat = self.world.poses()
        lin, ang = self.world.velocities()
        return Snapshot(list(steps), pos, quat, lin, ang, list(connections))

    def _restore(self, step: int) -> None:
        """Put the live world back to the saved state after ``step`` steps (PyBullet ``restoreState``:
        bricks and stud constraints added since are removed first)."""
        for ids in self._constraints[step:]:
            for cid in ids:
                self.world.remove_constraint(cid)
        del self._constraints[step:]
        self.world.restore_state(self._states[step])
        for st in self._states[step + 1:]:
            self.world.discard_state(st)
        del self._states[step + 1:]
        del self.snapshots[step + 1:]
        del self.verdicts[step:]

    # -------------------------------------------------------------- stepping

    def pose_problem(self, item: Item) -> str:
        """Why ``item`` cannot be spawned ("" when it can)."""
        if item.shape not in self.library.shapes:
            return f"shape {item.shape!r} is not in the {self.library.name} library: skipped"
        if item.texture not in self.library.textures:
            return f"texture {item.texture!r} is not in the {self.library.name} library: skipped"
        bad = invalid_pose(item, self.params.max_coordinate)
        return f"{bad}: skipped" if bad else ""

    def forward(self, on_frame: FrameCallback | None = None) -> Verdict | None:
        """Place the next brick (step ``current``) and simulate until it settles; None at the end.

        ``on_frame(player, physics_step)`` is called every ``frame_every`` physics steps (and once at spawn)
        while ``player.world`` holds the moving bricks (world order: placed steps, then the new one).
        """
        s = self.current
        if s >= len(self.items):
            return None
        if len(self._states) > s + 1:
            self._restore(s)
        prev = self.snapshots[s]
        item = self.items[s]
        v = Verdict(step=s, source=item.source, shape=item.shape, texture=item.texture)
        v.problem = self.pose_problem(item)
        created: list[int] = []
        if v.problem:
            v.settled = True
            self.snapshots.append(prev)
        else:
            self.snapshots.append(self._simulate(prev, s, item, v, on_frame, created))
        self._constraints.append(created)
        self._states.append(self.world.save_state())
        self.verdicts.append(v)
        self.current = s + 1
        return v

    def _simulate(self, prev: Snapshot, s: int, item: Item, v: Verdict, on_frame, created: list[int]) -> Snapshot:
        p = self.params
        w = self.world
        q = np.asarray(item.quaternion, float) / np.linalg.norm(item.quaternion)
        spawn = np.asarray(item.position, float) + np.array([0.0, 0.0, p.drop_gap])
        h = w.add_brick(self.library.shapes[item.shape], self.library.textures[item.texture], spawn, q)
        new = w.index(h)
        steps = prev.steps + [s]
        self.live_steps = steps
        body_step = {hd: steps[i] for i, hd in enumerate(w.handles)}
        body_step[w.ground] = -1
        hits = {body_step[b]: d for b, d in w.spawn_contacts(h, p.spawn_penetration).items() if b in body_step}
        v.spawn_collision, v.spawn_penetration, v.collided_with = bool(hits), max(hits.values(), default=0.0), sorted(hits)
        connections = list(prev.connections)
        seated = [not self.connections or self.library.shapes[item.shape].kind != "lego"]
        if on_frame is not None:
            on_frame(self, 0)

        def between_steps(taken: int) -> None:  # seat LEGO studs as soon as they touch, then stream a frame
            if not seated[0]:
                links = seat_and_connect(w, new)
                if links:
                    seated[0] = True
                    connections.extend((c.parent, c.child) for c in links)
                    created.extend(c.constraint for c in links)
                    v.connected_to = [-1 if c.parent == GROUND else steps[c.parent] for c in links]
            if on_frame is not None:
                on_frame(self, taken)

        taken, v.settled = w.step_until_settled(p.max_steps, p.lin_tol, p.ang_tol, check_every=p.frame_every,
                                                calm_checks=p.calm_checks, on_check=between_steps)
        self.physics_steps += taken
        v.physics_steps = taken
        pos, quat = w.poses()
        v.position_error = float(np.linalg.norm(pos[new] - item.position))
        sym = self.library.shapes[item.shape].symmetry
        v.tilt_deg = math.degrees(tilt_angle(quat[new]))
        intended_tilt = math.degrees(tilt_angle(q))
        v.rotation_error_deg = rotation_error_deg(quat[new], q, sym)
        v.drop = float(item.position[2] - pos[new, 2])
        v.fell = bool(v.drop > self.thresholds.position or (v.tilt_deg > 45.0 and intended_tilt < 45.0))
        v.in_place = bool(v.position_error <= self.thresholds.position
                          and v.rotation_error_deg <= self.thresholds.rotation_deg)
        for i in range(len(prev.steps)):
            moved = float(np.linalg.norm(pos[i] - prev.positions[i]))
            turned = math.degrees(rotation_angle(quat[i], prev.quaternions[i]))
            if moved > p.disturb_pos or turned > p.disturb_rot_deg:
                v.disturbed.append(Disturbance(prev.steps[i], moved, turned))
        return self._snapshot(steps, connections)

    def state(self, step: int | None = None) -> Snapshot:
        """The snapshot after ``step`` steps (default: the current one)."""
        return self.snapshots[self.current if step is None else step]

    # -------------------------------------------------------------- the end

    def finish(self) -> dict:
        """Play to the end, hold the structure ``hold_steps`` and judge it: ``stable``, ``complete_rate``
        (percent, None without a target), ``matching`` (the metrics' per-scene correctness), final poses."""
        self.goto(len(self.items))
        last = self.snapshots[-1]
        held = self.world.save_state()
        moved, turned = self.world.hold(self.params.hold_steps)  # from the poses after the last step
        self.physics_steps += self.params.hold_steps
        pos, quat = self.world.poses()
        self.world.restore_state(held)
        self.world.discard_state(held)
        stable = bool(moved <= self.params.disturb_pos and math.degrees(turned) <= self.params.disturb_rot_deg)
        out = {"stable": stable, "moved_in_hold": moved,
               "complete_rate": None, "matching": None, "final_positions": pos, "final_quaternions": quat}
        if self.scene is not None and self.scene.bricks:
            settled = settled_prediction(self.scene, [self.items[s] for s in last.steps], pos, quat,
                                         self.library, self.thresholds)
            m = per_scene_metrics(settled, self.scene, self.library, self.thresholds)
            out["complete_rate"] = 100.0 * m["complete_rate"]
            out["matching"] = bool(m["per_scene_correct"])
        return out


def invalid_pose(item: Item, max_coordinate: float = math.inf) -> str:
    """Why ``item``'s pose cannot be built ("" when it can): not a finite (3,) position and (4,) quaternion,
    a coordinate beyond ``max_coordinate`` (units), or a zero quaternion. The player, the robot cell and its
    build order all judge poses by it."""
    p, q = np.asarray(item.position, float), np.asarray(item.quaternion, float)
    if p.shape != (3,) or q.shape != (4,) or not (np.isfinite(p).all() and np.isfinite(q).all()):
        return "position or rotation is not finite (NaN/inf)"
    if np.abs(p).max() > max_coordinate:
        return f"position {np.round(p, 2).tolist()} is beyond ±{max_coordinate:g}"
    if np.linalg.norm(q) < 1e-6:
        return "rotation quaternion is zero"
    return ""


def rotation_error_deg(q_settled: np.ndarray, q_intended: np.ndarray, symmetry: int) -> float:
    """Degrees between a settled and an intended wxyz rotation: for an upright intended pose the yaw error
    modulo the shape's ``symmetry`` or the tilt, whichever is larger; else the full rotation angle."""
    from core_model.geometry import yaw_error

    if math.degrees(tilt_angle(q_intended)) < 1.0:
        yaw = math.degrees(yaw_error(yaw_from_quat(q_settled), yaw_from_quat(q_intended), symmetry))
        return max(yaw, math.degrees(tilt_angle(q_settled)))
    return math.degrees(rotation_angle(q_settled, q_intended))


def settled_prediction(scene: Scene, items: list[Item], positions: np.ndarray, quaternions: np.ndarray,
                       library: BrickLibrary, thresholds: Thresholds) -> Prediction:
    """The settled bricks as a :class:`Prediction` (order = placement order) for ``core_model.metrics``.

    A brick tilted beyond the rotation threshold is not the upright library brick the target holds: its
    shape is given as ``"<shape> (tilted)"`` so the metrics count it wrong.
    """
    bricks = []
    k = scene.num_views
    for it, p, q in zip(items, positions, quaternions):
        shape = it.shape if math.degrees(tilt_angle(q)) <= thresholds.rotation_deg else f"{it.shape} (tilted)"
        yaw = float(wrap_angle(yaw_from_quat(q)))
        kps = np.stack([c.project(p)[0, :2] for c in scene.cameras]) if k else np.zeros((0, 2))
        bricks.append(PredictedBrick(
            shape=shape, texture=it.texture, shape_probs=np.zeros(len(library.shapes)),
            texture_probs=np.zeros(len(library.textures)), keypoints=kps, confidence=np.ones(k),
            view_yaw=np.full(k, yaw), position=np.asarray(p, float), yaw=yaw, quaternion=np.asarray(q, float),
            views_used=list(range(k)), residual=0.0))
    n = len(bricks)
    return Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)),
                      edges=[], order=list(range(n)), count=float(n), threshold=0.5)
