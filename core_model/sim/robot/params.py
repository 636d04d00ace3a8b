"""Settings of the robot cell (:class:`~core_model.sim.robot.cell.Cell`): where its areas lie
(:class:`CellLayout`) and how it simulates, moves and judges (:class:`CellParams`). Units: library units
(0.03 m, :mod:`.scale`), seconds, newtons."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..player import PlaybackParams
from . import scale as units

CLEVR_SOLVER_ITERATIONS = 60
"""Solver iterations of a cell without stud connections: with 2 substeps, 30 let two towers of unseen CLEVR
scenes fall when their bricks were merely dropped into place (5.9 and 3.6 units); 60 held them (0.009 and
0.011 units, as the step player), and the grasps behave as before (4 substeps instead: 3 bricks ended
off target, turned, in 24 scenes of the tuning set that 2 substeps built)."""


@dataclass
class CellLayout:
    """Where the areas lie (cell coordinates, units; the Panda's base at the origin)."""

    detection: tuple[float, float] = (-10.0, 0.0)
    """Behind the base: of the 48 cameras of the 12 bundled scenes, 47 are within reach there, 43 at their
    own distance (in front at (12, 0): 45 and 40; at (-16, 0): 34 and 23)."""
    tray: tuple[float, float] = (8.0, 6.0)
    """The tray's corner nearest the base; bricks are laid out towards +x (rows of ``tray_length``) and +y."""
    tray_length: float = 14.0
    tray_gap: float = 2.0
    """Units between neighbouring tray bricks at least (more where a grasp's open hand needs it)."""
    assembly: tuple[int, int] = (15, -9)


@dataclass
class CellParams:
    """Simulation, motion and verdict settings (units, seconds, newtons)."""

    scale: float = units.METRES_PER_UNIT
    time_step: float = 1 / 240
    control_every: int = 4
    """Physics steps per control tick (and per frame): 240 Hz / 4 = 60 frames per simulated second."""
    solver_iterations: int | None = None
    """None: :data:`CLEVR_SOLVER_ITERATIONS` (60), or the step player's 150 with LEGO stud connections."""
    substeps: int | None = None
    """PyBullet substeps per physics step (``numSubSteps``); None: 2 (the solver at 480 Hz), or 1 with LEGO
    stud connections (the clutch locks the bricks). At 327 units/s^2 one 240 Hz step moves a free brick
    0.006 units under gravity, 8 times the step player's (9.81 units/s^2 at 120 Hz): towers of unseen CLEVR
    scenes that stand in the step player fell at 240 Hz when their bricks were merely dropped into place,
    and stand with 2 substeps and :data:`CLEVR_SOLVER_ITERATIONS` (docs/robot.md)."""
    max_drop: float = 0.6
    """Units: a grasp whose open hand would overlap a built brick at the place pose lets go of the brick at
    most this high above its pose, its fingers above that brick (:meth:`~.execute.StepRunner._drop`) ..."""
    drop_clearance: float = 0.05
    """... by this much (units)."""
    clearance: float = 2.5
    """Carry height above everything on the way (units)."""
    transit_speed: float = 25.0
    """Units/s of the carry at the safe height (0.75 m/s)."""
    approach_speed: float = 12.0
    final_speed: float = 4.0
    final_approach: float = 0.8
    """The last ``final_approach`` units of a descent go at ``final_speed``."""
    release_gap: float = 0.02
    """The planned place puts the brick this far above its pose (the step player's drop gap) ..."""
    guard_speed: float = 2.0
    """Units/s of the guarded move (6 cm/s; at 3 cm/s a marginal tower of three pillars fell more often)."""
    guard_depth: float = 0.3
    """... and the descent goes on, slower, up to this far below it until the brick touches something
    (a guarded move: the structure may have settled lower than its instructions)."""
    margin: float = 0.25
    """Units the open fingers keep from the brick on each side."""
    squeeze: float = 0.4
    """The closing fingers aim this far inside the brick; their force limit then sets the grip."""
    finger_force_n: float = 20.0
    """Newtons per finger while grasping (the URDF's effort; at 40 N the pads sink into the brick and the
    prism squirts out)."""
    hover_ticks: int = 8
    """Control ticks the arm holds the brick ``release_gap`` above its pose before the guarded move."""
    grip_ticks: int = 15
    release_ticks: int = 10
    pick_rise: float = 1.0
    """A picked brick rose at least this much with the hand (units)."""
    slip_tol: float = 0.3
    """A brick that moved more than this in the hand while carried slipped (units)."""
    lego_play: float = 0.0125
    """Units each LEGO body is narrower than its studs' pitch on every side: a real brick is 0.2 mm
    narrower than 8 mm per stud (0.1 mm a side, 1/80 of the pitch), so bricks placed face to face slide past
    each other instead of catching on an edge."""
    clearance_twin: float = 0.08
    """Units a planned path must keep every link from the built structure in the kinematic twin."""
    collision_force_n: float = 0.5
    """An arm contact with the structure pressing at least this hard (newtons) is a collision."""
    wrist_margin: float = 0.15
    """Radians: a planned path whose wrist's last joint comes this close to its limit (+-2.97) is planned
    again with the hand turned half a turn (the same grasp, fingers swapped), and the one further from the
    limit is taken: corrected for where the brick sits in the hand, a place planned at the limit was out of
    reach (:meth:`~.execute.StepRunner._plan`)."""
    max_plans: int = 8
    """Grasp candidates (axis, height, turn) planned per step before the first reachable one is taken
    even though the twin finds the arm too close to the structure on the way."""
    settle_steps: int = 360
    order: str = "planned"
    """``planned``: build in the order :func:`~.order.planned_order` finds (a linear extension of the
    instructions' precedence DAG the hand can execute, the given order wherever it can); ``given``: in
    the instructions' own order."""
    order_clearance: float = 0.1
    """Units: the planned order prefers grasps whose open hand keeps this far from the built bricks."""
    low_first: bool = True
    """Planned order: lower bricks first where the hand allows (:func:`~.order.planned_order`)."""
    defer: int = 4
    """Planned order: how many of the following steps may go before a step whose planned path the twin
    finds too close to the structure (0: never reorder while building; see :meth:`~.cell.Cell.forward`)."""
    playback: PlaybackParams = field(default_factory=PlaybackParams)
    """The step player's tolerances (disturbance, settling, ``max_coordinate``, final hold)."""
    layout: CellLayout = field(default_factory=CellLayout)
