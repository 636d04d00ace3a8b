"""Motion of the robot cell: top grasps from a brick's footprint, Cartesian waypoints, joint paths.

A brick is always grasped from above with the hand pointing straight down. The fingers close across one of
the brick's horizontal axes (:func:`grasp_options`): a box or LEGO brick across x or y, a cylinder across
its diameter, the prism across its flat triangular ends (its ridge runs along x). The grasp width is the
brick's extent along that axis; an axis wider than the hand's opening less two ``margin`` s is not an
option. The pads close on the brick's body (under LEGO studs), as low as its bottom face allows and at most
``GRASP_DEPTH`` below its top, or higher when the structure around the place pose leaves the fingers no
room lower down (:func:`grasp_heights`, :func:`hand_boxes`).

A move is a list of Cartesian waypoints of the grasp frame (position, yaw); :func:`plan_path` interpolates
them every ``resolution`` units and solves the null-space IK at each point, seeded by the previous one, so
the joint path is continuous. The whole path is solved before the arm moves: a step with an unreachable
waypoint is reported and never attempted. The arm then follows the path under position control, one
waypoint per control tick (:class:`Path`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from core_model.geometry import quat_from_yaw, quat_to_matrix
from core_model.library import Shape

from .panda import Panda, down_quaternion

GRASP_DEPTH = 0.5
"""Units: the grasp point lies at most this far below the brick body's top face."""
FINGERTIP_CLEARANCE = 0.3
"""Units: the grasp point lies at least this far above the brick's bottom face (tips 0.05 above it)."""


@dataclass(frozen=True)
class GraspOption:
    """Close the fingers along the brick-frame horizontal ``axis`` (0 = x, 1 = y): ``width`` units across,
    at ``offset`` units from the centre along the other horizontal axis (a long brick may be held off
    centre, away from a neighbour)."""

    axis: int
    width: float
    offset: float = 0.0

    def hand_yaw(self, brick_yaw: float) -> float:
        """Grasp-frame yaw (radians) whose finger axis is this brick axis for a brick at ``brick_yaw``
        (the finger axis of :func:`~core_model.sim.robot.panda.down_quaternion` is its y axis)."""
        return brick_yaw + (math.pi / 2 if self.axis == 0 else 0.0)

    def point(self, grasp_z: float) -> np.ndarray:
        """(3,) grasp point in the brick frame at height ``grasp_z`` above the centre."""
        return np.array([0.0, self.offset, grasp_z]) if self.axis == 0 else np.array([self.offset, 0.0, grasp_z])


def grasp_options(shape: Shape, max_opening: float, margin: float, end_room: float = 0.6) -> list[GraspOption]:
    """The axes a top grasp of ``shape`` can close along, narrowest first, each centred and, on a brick
    long enough, also ``end_room`` units from either end of the other axis (see the module docstring)."""
    sx, sy = float(shape.size[0]), float(shape.size[1])
    axes = [(0, sx, sy)] if shape.kind == "prism" else [(0, sx, sy), (1, sy, sx)]
    out = []
    for a, w, length in sorted(axes, key=lambda t: t[1]):
        if w + 2 * margin > max_opening:
            continue
        out.append(GraspOption(a, w))
        reach = length / 2 - end_room
        if reach > 0.2 and shape.kind in ("box", "lego"):
            out += [GraspOption(a, w, reach), GraspOption(a, w, -reach)]
    return out


def body_height(shape: Shape) -> float:
    """Height of the brick's body (LEGO: without the studs), units."""
    return float(shape.size[2])


def grasp_heights(shape: Shape, step: float = 0.15) -> list[float]:
    """Grasp point heights above the brick centre (brick frame z, units), lowest (firmest) first: from the
    lowest that keeps the fingertips ``FINGERTIP_CLEARANCE`` - 0.25 above the bottom face and at most
    ``GRASP_DEPTH`` below the top, up to 0.25 below the top (0.5 units of pad on the brick)."""
    h = body_height(shape)
    low = max(-h / 2 + FINGERTIP_CLEARANCE, h / 2 - GRASP_DEPTH)
    high = h / 2 - 0.25
    return [low] + [float(z) for z in np.arange(low + step, high + 1e-9, step)]


def hand_boxes(centre: np.ndarray, yaw: float, option: GraspOption, opening: float, grasp_z: float,
               tip_below: float, thickness: float = 0.6, depth: float = 0.75) -> list[tuple[np.ndarray, np.ndarray]]:
    """Axis-aligned (lower (3,), upper (3,)) boxes around what the open hand occupies when it grasps a brick
    centred at ``centre`` (3,) with ``yaw`` at grasp height ``grasp_z`` (world z of the grasp point): the two
    fingers (``thickness`` units beyond the ``opening`` along the finger axis, ``depth`` across, from
    ``tip_below`` under the grasp point up to the hand) and the hand (0.2 m along the finger axis, 0.06 m
    across, from 1.3 units above the grasp point: the URDF's hand mesh)."""
    a = option.axis
    d = np.array([math.cos(yaw), math.sin(yaw)]) if a == 0 else np.array([-math.sin(yaw), math.cos(yaw)])
    n = np.array([-d[1], d[0]])

    def box(c, half_d, half_n, z0, z1):
        corners = np.array([c + sa * d * half_d + sb * n * half_n for sa in (-1, 1) for sb in (-1, 1)])
        return np.r_[corners.min(0), z0], np.r_[corners.max(0), z1]

    out = [box(centre[:2] + side * d * (opening / 2 + thickness / 2), thickness / 2, depth / 2,
               grasp_z - tip_below, grasp_z + 1.3) for side in (-1.0, 1.0)]
    out.append(box(centre[:2], 3.47, 1.05, grasp_z + 1.3, grasp_z + 6.0))
    return out


def placed_hand_boxes(target_pos: np.ndarray, brick_yaw: float, option: GraspOption, grasp_z: float, margin: float,
                      tip_below: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`hand_boxes` of the hand, open ``margin`` units beyond the brick on each side, that holds a brick
    with ``option`` at grasp height ``grasp_z`` above its centre when the brick sits at ``target_pos`` (3,)
    with ``brick_yaw`` (the place pose: what the hand occupies as it sets the brick down and lets go)."""
    centre = np.asarray(target_pos, dtype=np.float64) + quat_to_matrix(quat_from_yaw(brick_yaw)) @ option.point(0.0)
    return hand_boxes(centre, brick_yaw, option, option.width + 2 * margin, float(target_pos[2]) + grasp_z, tip_below)


def boxes_overlap(boxes: list[tuple[np.ndarray, np.ndarray]], others: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Total overlap volume between two lists of axis-aligned boxes (cubic units)."""
    total = 0.0
    for lo, hi in boxes:
        for olo, ohi in others:
            ext = np.minimum(hi, ohi) - np.maximum(lo, olo)
            if (ext > 0).all():
                total += float(np.prod(ext))
    return total


@dataclass
class Waypoint:
    """Grasp frame at ``position`` (3,) units, pointing down with ``yaw`` radians; ``speed`` units/s to get
    there from the previous waypoint; the finger ``opening`` (units) commanded on the way."""

    position: np.ndarray
    yaw: float
    speed: float
    opening: float


@dataclass
class Path:
    """A solved joint path: ``joints`` (T, 9) per control tick, the tick's finger ``opening`` (T,), and where
    it failed (``unreachable`` = the first waypoint the IK did not reach, its position)."""

    joints: np.ndarray
    openings: np.ndarray
    unreachable: np.ndarray | None = None
    worst_error: float = 0.0
    collisions: list[tuple[int, int]] = field(default_factory=list)
    """(arm link, obstacle index) pairs the twin found too close along the path (``check`` in :func:`plan_path`)."""

    @property
    def ok(self) -> bool:
        return self.unreachable is None

    def __len__(self) -> int:
        return len(self.joints)


def plan_path(arm: Panda, start: np.ndarray, start_pose: tuple[np.ndarray, float], waypoints: list[Waypoint],
              tick_s: float, resolution: float = 0.8, check: bool = False) -> Path:
    """Joint path through ``waypoints`` from joints ``start`` (9,) at grasp pose ``start_pose`` (position,
    yaw): straight lines in Cartesian space (eased in and out), one joint target per control tick of
    ``tick_s`` seconds. The IK is solved at points at most ``resolution`` units apart along each line (and at
    its end), the ticks between them interpolated in joint space. With ``check``, the twin's obstacles
    (:meth:`~core_model.sim.robot.panda.Panda.set_obstacles`) are checked at every IK point."""
    hits: set[tuple[int, int]] = set()
    q = np.asarray(start, dtype=np.float64).copy()
    p0, yaw0 = np.asarray(start_pose[0], dtype=np.float64), float(start_pose[1])
    joints, openings = [], []
    worst = 0.0
    for wp in waypoints:
        p1 = np.asarray(wp.position, dtype=np.float64)
        dyaw = math.remainder(wp.yaw - yaw0, 2 * math.pi)
        dist = max(float(np.linalg.norm(p1 - p0)), abs(dyaw) * 2.0)  # turning 1 rad counts as 2 units
        n = max(1, math.ceil(dist / (wp.speed * tick_s)))
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n + 1) / n)  # eased path parameter per tick
        keys = [k for k in range(n) if k == n - 1 or
                math.floor(s[k] * dist / resolution) != math.floor(s[k + 1] * dist / resolution)]
        last_k, last_q = -1, q.copy()
        for k in keys:
            seed = last_q.copy()
            seed[7:] = wp.opening / 2
            r = arm.solve(p0 + (p1 - p0) * s[k], down_quaternion(yaw0 + dyaw * s[k]), seed,
                          iterations=2 if k < n - 1 else 6)
            worst = max(worst, r.position_error)
            if not r.reachable:
                return Path(np.array(joints).reshape(-1, 9), np.array(openings), unreachable=p0 + (p1 - p0) * s[k],
                            worst_error=r.position_error)
            if check:
                hits.update(arm.collisions(r.joints))
            s_prev = s[last_k] if last_k >= 0 else 0.0
            for j in range(last_k + 1, k + 1):  # joint-space interpolation between IK points
                t = 1.0 if k == last_k else (s[j] - s_prev) / max(s[k] - s_prev, 1e-12)
                joints.append(last_q + (r.joints - last_q) * t)
                openings.append(wp.opening)
            last_k, last_q = k, r.joints.copy()
        q = last_q
        p0, yaw0 = p1, yaw0 + dyaw
    return Path(np.array(joints).reshape(-1, 9), np.array(openings), worst_error=worst, collisions=sorted(hits))
