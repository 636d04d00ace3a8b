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
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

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
