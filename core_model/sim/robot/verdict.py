"""What the robot cell says about one step, and about the replica it built.

Per step a :class:`StepVerdict`: the brick was *found* in the Brick Library, every waypoint *reachable*,
*picked* (it rose with the hand, between both fingers), *carried* (it did not move in the hand on the way),
*placed* within the tolerance of the instruction's pose (position, and yaw modulo the shape's symmetry:
the metrics' :class:`~core_model.metrics.Thresholds`, as the step player judges), and the structure is
*standing* (no earlier brick moved more than the player's ``disturb_pos`` / ``disturb_rot_deg``). The
first of these that fails is the step's :attr:`StepVerdict.cause`:

``no_brick``
    the library holds no such brick (shape or texture unknown, or every one of them already used);
``bad_pose``
    the instruction's pose is not finite or beyond the player's ``max_coordinate``;
``unreachable``
    a waypoint is out of the arm's reach: the step is not attempted (the arm does not move);
``not_picked``
    the brick did not rise with the hand;
``slipped``
    it moved in the hand (or fell out of it) while carried;
``collided``
    the arm pushed on the structure already built (a contact of at least ``collision_force_n``, 0.5 N, the
    weight of two CLEVR cubes; lighter touches are listed in :attr:`StepVerdict.grazed`);
``toppled``
    an earlier brick of the structure moved;
``fell``
    the brick ended lower than its pose (released in the air, or fell off its support);
``off_target``
    it rests, but outside the position or rotation tolerance.

:func:`judge` takes the last four from the physics once the structure has settled.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from core_model.geometry import rotation_angle

from ..player import rotation_error_deg

if TYPE_CHECKING:
    from .cell import Cell

CAUSES = ("no_brick", "bad_pose", "unreachable", "not_picked", "slipped", "collided", "toppled", "fell",
          "off_target")


@dataclass
class StepVerdict:
    """One step of the robot (see the module docstring). Distances in units, angles in degrees."""

    step: int
    source: int
    shape: str
    texture: str
    cause: str = ""
    detail: str = ""
    tray_slot: int | None = None
    grasp_axis: int | None = None
    grasp_width: float | None = None
    let_go_above: float | None = None
    """How far above its pose the brick was when the fingers opened (the place's ``release_gap``, or higher
    where the open hand had to clear a neighbour); it may have been lowered further by the guarded move."""
    picked: bool = False
    carried: bool = False
    placed: bool = False
    standing: bool = False
    slip: float | None = None
    position_error: float | None = None
    rotation_error_deg: float | None = None
    drop: float | None = None
    collided_with: list[int] = field(default_factory=list)
    grazed: list[int] = field(default_factory=list)
    """Steps whose bricks the arm touched at all (a collision or a lighter touch)."""
    disturbed: list[int] = field(default_factory=list)
    connected_to: list[int] = field(default_factory=list)
    physics_steps: int = 0
    sim_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.cause

    def fail(self, cause: str, detail: str) -> None:
        """Record ``cause`` unless an earlier one is already recorded (the first failure is the step's)."""
        assert cause in CAUSES, cause
        if not self.cause:
            self.cause, self.detail = cause, detail

    def message(self) -> str:
        """One line a user can read."""
        head = f"step {self.step} ({self.shape} {self.texture})"
        if self.cause:
            return f"{head}: {self.cause}: {self.detail}"
        return (f"{head}: placed ({self.position_error:.2f} off, {self.rotation_error_deg:.1f}°), structure standing"
                + (f", plugged onto {', '.join('the ground' if s < 0 else f'step {s}' for s in self.connected_to)}"
                   if self.connected_to else ""))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ok"] = self.ok
        d["message"] = self.message()
        return d


LINK_NAMES = {8: "hand", 9: "left finger", 10: "right finger"}
"""Panda links named in a ``collided`` detail."""


def judge(c: "Cell", v: StepVerdict, handle: int, touched: dict, links: list[int], before: dict,
          target_pos: np.ndarray, q_target: np.ndarray, shape) -> None:
    """Judge a carried step of cell ``c`` once the structure settled: brick ``handle`` against the
    instruction's pose (``target_pos`` (3,), cell coordinates, units; wxyz ``q_target``), the arm's contacts
    with the built bricks (``touched``: handle -> {links, phases, force_n}) and the earlier bricks against
    their poses ``before`` (handle -> (position, wxyz)); ``links``: the steps the brick was plugged onto
    (-1: the ground)."""
    p = c.params.playback
    pos, quat = c.brick_pose(handle)
    v.position_error = float(np.linalg.norm(pos - target_pos))
    v.rotation_error_deg = rotation_error_deg(quat, q_target, shape.symmetry)
    v.drop = float(target_pos[2] - pos[2])
    v.connected_to = list(links)
    grazed = {t: d for t, d in touched.items() if t in c.built}
    v.grazed = sorted(c.built_steps[c.built.index(t)] for t in grazed)
    pressed = {t: d for t, d in grazed.items() if d["force_n"] >= c.params.collision_force_n}
    if pressed:
        v.collided_with = sorted(c.built_steps[c.built.index(t)] for t in pressed)
        arm_links = sorted(set().union(*(d["links"] for d in pressed.values())))
        phases = sorted(set().union(*(d["phases"] for d in pressed.values())))
        force = max(d["force_n"] for d in pressed.values())
        names = ", ".join(LINK_NAMES.get(k, f"link {k}") for k in arm_links)
        v.fail("collided", f"the arm ({names}) touched the structure (step "
                           f"{', '.join(map(str, v.collided_with))}) during {', '.join(phases)}, up to {force:.1f} N")
    moves = []
    for hh, (p0, q0) in before.items():
        p1, q1 = c.brick_pose(hh)
        moved, turned = float(np.linalg.norm(p1 - p0)), math.degrees(rotation_angle(q1, q0))
        if moved > p.disturb_pos or turned > p.disturb_rot_deg:
            v.disturbed.append(c.built_steps[c.built.index(hh)])
            moves.append(f"step {v.disturbed[-1]} moved {moved:.2f}, turned {turned:.1f}°")
    v.standing = not v.disturbed
    if v.disturbed:
        v.fail("toppled", "the structure moved: " + "; ".join(moves))
    thr = c.thresholds
    v.placed = bool(v.position_error <= thr.position and v.rotation_error_deg <= thr.rotation_deg)
    if not v.placed:
        if v.drop > thr.position:
            v.fail("fell", f"it ended {v.drop:.2f} below its pose ({v.position_error:.2f} off)")
        else:
            v.fail("off_target", f"it rests {v.position_error:.2f} off, {v.rotation_error_deg:.1f}° turned")
