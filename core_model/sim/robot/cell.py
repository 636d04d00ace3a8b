"""The robot cell: a Franka Panda that builds, brick by brick, the model of an instruction sequence.

    from core_model.sim.robot.cell import Cell
    from core_model.sim.player import truth_sequence
    cell = Cell(library, truth_sequence(scene), scene=scene)
    verdict = cell.forward(on_frame=lambda cell, phase: print(cell.frame().arm_joints))  # one instruction
    cell.goto(0)                           # back to the start (saved PyBullet states, as the step player)
    end = cell.finish()                    # every step, then the replica against the target

One PyBullet :class:`~core_model.sim.world.BrickWorld` in library units at the physical scale of
:mod:`.scale` (0.03 m per unit: gravity 327 units/s^2, ABS density), 240 Hz, holding (cell coordinates,
units, z up, the Panda's base at the origin facing +x):

* the **Detection Area** around :attr:`CellLayout.detection`: the target model (the scene's true bricks at
  their poses, shifted there; fixed bodies: it is looked at, never touched);
* the **Brick Library**, a tray of the bricks the target is made of, on the ground from
  :attr:`CellLayout.tray`, sorted by shape then texture, long side along x, 2 units apart (room for a
  finger on each side) or further where the open hand of a grasp of one brick would meet another
  (:func:`tray_layout`);
* the **Assembly Area** around :attr:`CellLayout.assembly`, an integer offset (so LEGO bricks keep the
  ground's stud grid): an instruction's pose p is built at p + assembly.

:meth:`Cell.forward` executes the next step of :attr:`Cell.order`: by default an order of the instructions'
precedence DAG the hand can execute (:mod:`.order`), the given one wherever it can. Step s takes a brick
of item s's shape and texture from the tray (none left: the step fails, ``no_brick``), plans the whole
pick and place as Cartesian waypoints (:mod:`.motion`) and solves
them before moving (``unreachable``: not attempted), then runs it under physics: approach from above, close
the fingers with 20 N (friction only, no weld), lift, carry at a safe height, lower the brick to its pose,
open, retreat, and let the world settle. LEGO clutch is the step player's: once the released brick is seated
on studs, :func:`~core_model.sim.connections.seat_and_connect` locks it with fixed constraints (never while
it is held). The verdict (:mod:`.verdict`) is taken from the physics. After every step the world is saved
(PyBullet ``saveState``), so :meth:`Cell.goto` goes back exactly, as the step player does.

Frames: the arm is driven one control tick (``control_every`` physics steps, 60 Hz) at a time; after each
tick ``on_frame(cell, phase)`` is called, and :meth:`Cell.frame` gives the arm's joints and link poses and
every brick's pose (what a viewer streams).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pybullet as pb

from core_model.geometry import quat_from_yaw, yaw_from_quat
from core_model.library import BrickLibrary
from core_model.metrics import Thresholds
from core_model.scene import Scene

from ..connections import GROUND, connect, seat_and_connect
from ..player import LEGO_SOLVER_ITERATIONS, Item
from ..stepping import Stepped
from ..world import BrickWorld
from . import scale as units
from .execute import StepRunner
from .motion import boxes_overlap, grasp_heights, grasp_options, placed_hand_boxes
from .panda import FINGERTIP_BELOW_M, Panda
from .params import CLEVR_SOLVER_ITERATIONS, CellLayout, CellParams
from .verdict import StepVerdict

FrameCallback = Callable[["Cell", str], None]


@dataclass
class CellFrame:
    """The cell at one instant: ``arm_joints`` (9,) rad / units, ``link_positions`` (13, 3) and
    ``link_quaternions`` (13, 4) wxyz (the Panda's base and its 12 links), every brick's ``positions``
    (N, 3) and ``quaternions`` (N, 4) with its ``roles`` ("target", "tray" or "built")."""

    step: int
    phase: str
    sim_time_s: float
    arm_joints: np.ndarray
    link_positions: np.ndarray
    link_quaternions: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    roles: list[str]


def tray_layout(library: BrickLibrary, bricks: list[tuple[str, str]], layout: CellLayout, *,
                max_opening: float | None = None, margin: float = 0.25, tip_below: float = 0.25,
                clearance: float = 0.1) -> list[tuple[str, str, np.ndarray, float]]:
    """Tray slots (shape, texture, centre (3,), yaw) for ``bricks``, sorted by shape then texture, long side
    along x, at least ``tray_gap`` apart, in rows of at most ``tray_length`` (see the module docstring).

    With ``max_opening`` (units, the hand's), a slot is also moved on (in 0.25-unit steps along the row, then
    to a new row) until the open hand of every top grasp the cell may use on either of two bricks
    (:func:`~.motion.placed_hand_boxes` of every :func:`~.motion.grasp_options` axis and offset and every
    :func:`~.motion.grasp_heights` height), grown by ``clearance`` sideways, keeps off the other's box: a
    slab's end grasp, whose hand spans 3.5 units each way along the row, would otherwise knock over a
    pillar beside it in the tray."""
    order = sorted(bricks, key=lambda b: (list(library.shapes).index(b[0]), b[1]))
    x0, y0 = layout.tray
    out, placed = [], []  # placed: (body (lower, upper), hand boxes) of the slots so far
    grow = np.array([clearance, clearance, 0.0])
    x, y, row_depth = x0, y0, 0.0
    for shape_name, texture in order:
        shape = library.shapes[shape_name]
        sx, sy, sz = (float(v) for v in shape.size)
        yaw = math.pi / 2 if sy > sx and shape.kind != "prism" else 0.0
        ex, ey = (sy, sx) if yaw else (sx, sy)
        options = grasp_options(shape, max_opening, margin) if max_opening is not None else []
        while True:
            if x > x0 and x + ex > x0 + layout.tray_length:
                x, y, row_depth = x0, y + row_depth + layout.tray_gap, 0.0
            centre = np.array([x + ex / 2, y + ey / 2, sz / 2])
            body = (np.array([x, y, 0.0]), np.array([x + ex, y + ey, sz]))
            hand = [(lo - grow, hi + grow) for opt in options for gz in grasp_heights(shape)
                    for lo, hi in placed_hand_boxes(centre, yaw, opt, gz, margin, tip_below)]
            if not any(boxes_overlap(hand, [other]) or boxes_overlap(other_hand, [body]) for other, other_hand in placed):
                break
            x += 0.25
        out.append((shape_name, texture, centre, yaw))
        placed.append((body, hand))
        x += ex + layout.tray_gap
        row_depth = max(row_depth, ey)
    return out


class Cell(Stepped):
    """The robot cell for ``items`` (instructions) of ``library``; ``scene`` (optional) is the target model
    (Detection Area, tray contents, replica check); without it the tray holds the items' own bricks."""

    def __init__(self, library: BrickLibrary, items: list[Item], params: CellParams | None = None, *,
                 scene: Scene | None = None, edges=()):
        self.library = library
        self.items = list(items)
        self.edges = list(edges)
        self.params = p = params or CellParams()
        self.scene = scene
        self.connections = p.playback.connections if p.playback.connections is not None else library.kind == "lego"
        self.thresholds = Thresholds.for_library(library)
        iters = p.solver_iterations or (LEGO_SOLVER_ITERATIONS if self.connections else CLEVR_SOLVER_ITERATIONS)
        self.world = BrickWorld(library, gravity=units.gravity(p.scale), density=units.density(p.scale),
                                time_step=p.time_step, solver_iterations=iters, lego_play=p.lego_play)
        substeps = p.substeps or (1 if self.connections else 2)
        if substeps > 1:
            pb.setPhysicsEngineParameter(numSubSteps=substeps, physicsClientId=self.world.client)
        self.arm = Panda(self.world.client, scale=p.scale)
        self.arm.clearance = p.clearance_twin
        self.target_joints = self.arm.rest.copy()  # (9,) the joints last commanded
        self.assembly = np.array([*p.layout.assembly, 0.0], dtype=np.float64)
        self.detection = np.array([*p.layout.detection, 0.0], dtype=np.float64)
        self.roles: dict[int, str] = {}
        self.target_handles: list[int] = []
        if scene is not None:
            for b in scene.bricks:
                h = self.world.add_brick(library.shapes[b.shape], library.textures[b.texture],
                                         np.asarray(b.position, float) + self.detection, b.quaternion, fixed=True)
                self.target_handles.append(h)
                self.roles[h] = "target"
            needed = [(b.shape, b.texture) for b in scene.bricks]
        else:
            needed = [(it.shape, it.texture) for it in self.items
                      if it.shape in library.shapes and it.texture in library.textures]
        self.tray: list[tuple[str, str, int]] = []  # (shape, texture, handle); the handle of a used slot stays
        for shape, texture, centre, yaw in tray_layout(library, needed, p.layout, max_opening=self.arm.max_opening,
                                                       margin=p.margin, tip_below=FINGERTIP_BELOW_M / p.scale,
                                                       clearance=p.order_clearance):
            h = self.world.add_brick(library.shapes[shape], library.textures[texture], centre, quat_from_yaw(yaw))
            # friction anchors: without them a resting stack creeps ~1 degree/s at this gravity (measured)
            pb.changeDynamics(h, -1, frictionAnchor=1, physicsClientId=self.world.client)
            self.tray.append((shape, texture, h))
            self.roles[h] = "tray"
        self.world.step(2)
        self.used: list[int] = []  # tray slots taken, in step order (None for a skipped step)
        self.built: list[int] = []  # handles of the bricks placed in the Assembly Area, in step order
        self.built_steps: list[int] = []
        self.grounded: set[int] = set()  # LEGO bricks locked to the ground (see :meth:`seat`)
        self.verdicts: list[StepVerdict] = []
        self.current = 0
        self.physics_steps = 0
        self.sim_time_s = 0.0
        self.phase = "idle"
        self._constraints: list[list[int]] = []
        self._states = [self._save()]

    # -------------------------------------------------------------- lifetime

    def close(self) -> None:
        self.arm.close()
        self.world.close()

    def __enter__(self) -> "Cell":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self.items)

    @property
    def done(self) -> bool:
        return self.current >= len(self.items)

    @property
    def items(self) -> list[Item]:
        """The instructions; step s is ``items[s]`` whatever the order they are built in (:attr:`order`)."""
        return self._items

    @items.setter
    def items(self, items: list[Item]) -> None:
        self._items, self._order = list(items), None

    @property
    def order(self) -> list[int]:
        """The instruction steps in the order they are (to be) executed: ``order[k]`` is built k-th
        (``CellParams.order``; :mod:`.order`). ``edges`` given to the cell, (a, b) step pairs (the scene's
        support graph), are kept as well as the geometric ones."""
        if self._order is None:
            if self.params.order == "given":
                self._order = list(range(len(self._items)))
            elif self.params.order == "planned":
                from .order import grasp_blockers, planned_order, precedence_edges

                hand = dict(max_opening=self.arm.max_opening, margin=self.params.margin,
                            tip_below=FINGERTIP_BELOW_M / self.params.scale, clearance=self.params.order_clearance)
                self._blockers = grasp_blockers(self._items, self.library, **hand)
                self._order = planned_order(self._items, self.library, **hand, given_edges=self.edges,
                                            low_first=self.params.low_first, blockers=self._blockers)
                self._preds = {k: set() for k in range(len(self._items))}
                for a, b in precedence_edges(self._items, self.library, self.edges):
                    self._preds[b].add(a)
            else:
                raise ValueError(f"CellParams.order: expected planned or given, got {self.params.order!r}")
        return self._order

    @property
    def next_step(self) -> int | None:
        """The instruction step :meth:`forward` executes next (None at the end)."""
        return self.order[self.current] if self.current < len(self._items) else None

    def verdict_of(self, step: int) -> StepVerdict | None:
        """The verdict of instruction ``step`` if it has been executed, else None."""
        return next((v for v in self.verdicts if v.step == step), None)

    # -------------------------------------------------------------- frames and stepping

    def tick(self, joints: np.ndarray | None, opening: float | None, phase: str, on_frame: FrameCallback | None,
             squeeze: bool = False) -> None:
        """One control tick: command ``joints`` (9,) (None: hold) with the finger ``opening``, simulate
        ``control_every`` physics steps, then call ``on_frame``."""
        p = self.params
        if joints is not None:
            q = np.asarray(joints, dtype=np.float64).copy()
            if opening is not None:
                q[7:] = opening / 2
            self.arm.command(q, p.finger_force_n if squeeze else None)
            self.target_joints = q
        self.world.step(p.control_every)
        self.physics_steps += p.control_every
        self.sim_time_s += p.control_every * p.time_step
        self.phase = phase
        if on_frame is not None:
            on_frame(self, phase)

    def frame(self) -> CellFrame:
        """The cell now (see :class:`CellFrame`); brick order and roles follow ``world.handles``."""
        lp, lq = self.arm.link_poses()
        pos, quat = self.world.poses()
        return CellFrame(self.current, self.phase, self.sim_time_s, self.arm.joints(), lp, lq, pos, quat,
                         [self.roles.get(h, "built") for h in self.world.handles])

    def brick_pose(self, handle: int) -> tuple[np.ndarray, np.ndarray]:
        """((3,) centre, (4,) wxyz) of one brick, cell coordinates."""
        pos, quat = self.world.poses()
        i = self.world.index(handle)
        return pos[i], quat[i]

    def take_slot(self, shape: str, texture: str) -> int | None:
        """The first unused tray slot holding ``shape`` / ``texture``, or None."""
        for k, (s, t, _) in enumerate(self.tray):
            if s == shape and t == texture and k not in self.used:
                return k
        return None

    def seat(self, handle: int) -> list:
        """LEGO: seat a released brick on studs and lock it (the step player's stud connections).

        The clutch is rigid: a brick seated on the ground's grid or on a brick locked to it is also locked
        to the ground directly. At this scale (327 units/s^2) a chain of fixed constraints is too soft for
        PyBullet's iterative solver: a 4-brick staircase sagged 0.2 units at 240 Hz and at 480 Hz, which the
        step player's tolerance (0.05) calls a moving structure."""
        if not self.connections or self.library.shapes[self.tray_shape(handle)].kind != "lego":
            return []
        links = seat_and_connect(self.world, self.world.index(handle))
        if links and any(l.parent == GROUND or self.world.handles[l.parent] in self.grounded for l in links):
            self.grounded.add(handle)
            if all(l.parent != GROUND for l in links):
                links += connect(self.world, self.world.index(handle), [GROUND])
        return links

    def tray_shape(self, handle: int) -> str:
        return next(s for s, _, h in self.tray if h == handle)

    def forward(self, on_frame: FrameCallback | None = None) -> StepVerdict | None:
        """Execute the next instruction (:attr:`next_step`, the ``current``-th of :attr:`order`) and judge it;
        None at the end. :attr:`verdicts` are in the order executed.

        With the planned order, a step whose every planned path brings some link of the arm within the
        twin's clearance of the structure is put off: the next of the following ``defer`` steps whose bricks
        below are all built, whose brick leaves the put-off step's grasps as free as they are
        (:func:`~.order.grasp_level`: a brick its open hand would overlap must not go first) and whose path
        is clear goes first (:attr:`order` is updated; none: the step goes as planned)."""
        s = self.current
        if s >= len(self.items):
            return None
        if len(self._states) > s + 1:
            self._restore(s)
        runner = self._choose(s, on_frame)
        v = runner.run()
        self._constraints.append(runner.constraints)
        self.verdicts.append(v)
        self.current = s + 1
        self.phase = "idle"
        self._states.append(self._save())
        return v


    def _choose(self, s: int, on_frame: FrameCallback | None) -> StepRunner:
        order = self.order
        first = StepRunner(self, order[s], self.items[order[s]], on_frame)
        if self.params.order != "planned" or self.params.defer < 1 or first.prepare() or first._prepared is None:
            return first
        from .order import grasp_level

        done = set(order[:s])
        built = sum(1 << k for k in done)
        level = grasp_level(order[s], built, self._blockers)
        for step in order[s + 1:s + 1 + self.params.defer]:
            if self._preds[step] <= done and grasp_level(order[s], built | 1 << step, self._blockers) <= level:
                runner = StepRunner(self, step, self.items[step], on_frame)
                if runner.prepare():
                    order.remove(step)
                    order.insert(s, step)
                    return runner
        return first

    # -------------------------------------------------------------- saved states

    def _save(self) -> dict:
        return {"world": self.world.save_state(), "used": list(self.used), "built": list(self.built),
                "built_steps": list(self.built_steps), "grounded": set(self.grounded), "physics_steps": self.physics_steps,
                "sim_time_s": self.sim_time_s, "roles": dict(self.roles), "joints": self.arm.joints()}

    def _restore(self, step: int) -> None:
        for ids in self._constraints[step:]:
            for cid in ids:
                self.world.remove_constraint(cid)
        del self._constraints[step:]
        st = self._states[step]
        self.world.restore_state(st["world"])
        for later in self._states[step + 1:]:
            self.world.discard_state(later["world"])
        del self._states[step + 1:]
        del self.verdicts[step:]
        self.used, self.built, self.built_steps = list(st["used"]), list(st["built"]), list(st["built_steps"])
        self.grounded = set(st["grounded"])
        self.physics_steps, self.sim_time_s, self.roles = st["physics_steps"], st["sim_time_s"], dict(st["roles"])
        self.arm.command(st["joints"])
        self.target_joints = np.array(st["joints"])

    # -------------------------------------------------------------- the end

    def finish(self) -> dict:
        """Execute every remaining step, hold the structure ``playback.hold_steps`` and compare the replica
        with the target (see :func:`.assemble.replica`)."""
        from .assemble import replica

        self.goto(len(self.items))
        return replica(self)

    def built_pose_in_scene(self) -> tuple[np.ndarray, np.ndarray]:
        """((B, 3), (B, 4)) poses of the built bricks in scene coordinates (the Assembly Area offset removed)."""
        if not self.built:
            return np.zeros((0, 3)), np.zeros((0, 4))
        pos, quat = self.world.poses()
        idx = [self.world.index(h) for h in self.built]
        return pos[idx] - self.assembly, quat[idx]

    def scene_yaw(self, handle: int) -> float:
        return yaw_from_quat(self.brick_pose(handle)[1])

    def arm_contacts(self, handles: set[int]) -> list[tuple[int, int, float]]:
        """(brick handle, arm link, normal force in newtons) of each contact of the arm with ``handles``
        after the last step."""
        unit_n = units.newton(1.0, self.params.scale)
        return [(cp[2], cp[3], float(cp[9]) / unit_n)
                for cp in pb.getContactPoints(bodyA=self.arm.body, physicsClientId=self.world.client)
                if cp[2] in handles]

    def touches_world(self, handle: int) -> bool:
        """Whether brick ``handle`` rests on something (the ground, a brick: a contact other than the arm
        whose normal points up into it) after the last step; grazing a neighbour's side does not count."""
        return any(cp[2] != self.arm.body and cp[8] < 0.005 and cp[7][2] > 0.7
                   for cp in pb.getContactPoints(bodyA=handle, physicsClientId=self.world.client))

    def finger_contacts(self, handle: int) -> set[int]:
        """Finger links (9, 10) touching brick ``handle`` after the last step."""
        return {cp[3] for cp in pb.getContactPoints(bodyA=self.arm.body, bodyB=handle,
                                                    physicsClientId=self.world.client) if cp[3] in (9, 10)}
