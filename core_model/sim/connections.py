"""LEGO stud connections in a :class:`~core_model.sim.world.BrickWorld`: a brick that seats on studs is
locked to the bricks under it by PyBullet fixed constraints.

Real LEGO bricks hold by the clutch of their studs, not by friction: a 1x4 brick held by one end stud
overhangs without tipping. Friction-only boxes cannot do that, so the playback models the clutch:

* **seated**: brick ``i``'s bottom face lies within ``z_tol`` of the top face of an earlier brick ``j``,
  their yaws differ by a multiple of 90 degrees (within ``yaw_tol_deg``), and ``i``'s stud lattice lies
  within ``xy_tol`` of ``j``'s (stud pitch 1), with at least one stud of ``j`` under ``i``'s footprint;
* **snap**: the brick is then moved onto the exact seat (lattice offset and yaw rounded, bottom on the
  top face), its velocity zeroed, and one ``JOINT_FIXED`` constraint per brick it sits on is created
  (:func:`connect`), and collisions between the two are switched off (their touching faces would otherwise
  fight the constraint). From then on the two move as one rigid body (until the constraint is removed).

The ground is a baseplate: the LEGO stud grid of the scene format (docs/format.md: cell (i, j) spans
[i, i + 1) x [j, j + 1), studs at half-integer x, y, yaw a multiple of 90 degrees) continues on the ground,
so a base brick whose bottom is within ``z_tol`` of z = 0 and whose studs lie within ``xy_tol`` of that
grid is snapped onto it and locked to the ground (parent index :data:`GROUND`). Without it an overhanging
model, which LEGO-Assembly generates on one base brick, would tip over its base; with it the true
sequences of generated LEGO scenes play back standing. Geometry from the library: ``shape.size`` (body
without studs), ``shape.studs`` (S, 2) stud centres in the brick frame, units of one stud pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from core_model.geometry import quat_from_yaw, quat_to_matrix, tilt_angle, wrap_angle, yaw_from_quat
from core_model.studs import snap_position, snap_yaw

from .world import BrickWorld


GROUND = -1
"""The parent index of a brick plugged onto the ground's stud grid."""


@dataclass(frozen=True)
class Connection:
    """Brick ``child`` is plugged onto brick ``parent`` (brick indices, :data:`GROUND` for the ground's
    stud grid); ``constraint`` is the PyBullet id."""

    parent: int
    child: int
    constraint: int


def _top_bottom(world: BrickWorld, i: int, pos: np.ndarray) -> tuple[float, float]:
    h = world.shape_of(i).size[2]
    return float(pos[2] + h / 2), float(pos[2] - h / 2)


def _upright(q: np.ndarray, tol_deg: float) -> bool:
    return math.degrees(tilt_angle(q)) <= tol_deg


def find_seat(world: BrickWorld, i: int, *, z_tol: float = 0.08, xy_tol: float = 0.25,
              yaw_tol_deg: float = 10.0) -> tuple[np.ndarray, np.ndarray, list[int]] | None:
    """Where brick ``i`` seats on studs now: (snapped position (3,), snapped wxyz quaternion (4,), parent
    brick indices), or None when it is not seated on any earlier-or-later brick (see the module docstring)."""
    shape = world.shape_of(i)
    if shape.kind != "lego" or not len(shape.studs):
        return None
    pos, quat = world.poses()
    if not _upright(quat[i], yaw_tol_deg):
        return None
    _, bottom = _top_bottom(world, i, pos[i])
    yaw_i = yaw_from_quat(quat[i])
    best = None
    for j in range(len(world)):
        sj = world.shape_of(j)
        if j == i or sj.kind != "lego" or not len(sj.studs) or not _upright(quat[j], yaw_tol_deg):
            continue
        top, _ = _top_bottom(world, j, pos[j])
        if abs(bottom - top) > z_tol:
            continue
        yaw_j = yaw_from_quat(quat[j])
        turns = round((yaw_i - yaw_j) / (math.pi / 2))
        if abs(math.degrees(yaw_i - yaw_j - turns * math.pi / 2)) > yaw_tol_deg:
            continue
        Rj = quat_to_matrix(quat_from_yaw(yaw_j))[:2, :2]
        rel_yaw = turns * math.pi / 2
        Rrel = quat_to_matrix(quat_from_yaw(rel_yaw))[:2, :2]
        centre = Rj.T @ (pos[i, :2] - pos[j, :2])  # i's centre in j's frame
        studs_i = centre + shape.studs @ Rrel.T  # (S_i, 2) i's stud centres in j's frame
        offset = studs_i[0] - sj.studs[0]
        shift = offset - np.round(offset)
        if np.abs(shift).max() > xy_tol:
            continue
        snapped = studs_i - shift
        shared = (np.abs(snapped[:, None, :] - sj.studs[None, :, :]).max(axis=2) < 1e-6).any()
        if not shared:
            continue
        xy = pos[j, :2] + Rj @ (centre - shift)
        p = np.array([xy[0], xy[1], top + shape.size[2] / 2])
        cand = (p, quat_from_yaw(yaw_j + rel_yaw), j, float(np.abs(shift).max()))
        if best is None or cand[3] < best[3]:
            best = cand
    ground = _ground_seat(shape, pos[i], yaw_i, bottom, z_tol, xy_tol, yaw_tol_deg)
    if ground is not None and (best is None or ground[3] < best[3]):
        best = ground
    if best is None:
        return None
    p, q, _, _ = best
    parents = _parents_at(world, i, p, q)
    return p, q, parents


def _ground_seat(shape, pos: np.ndarray, yaw: float, bottom: float, z_tol: float, xy_tol: float,
                 yaw_tol_deg: float) -> tuple[np.ndarray, np.ndarray, int, float] | None:
    """(snapped position, snapped quaternion, GROUND, lattice shift) when a brick at ``pos``/``yaw`` seats on
    the ground's stud grid (:mod:`core_model.studs`, the grid of the scene format), else None."""
    if abs(bottom) > z_tol:
        return None
    yaw_snapped = snap_yaw(yaw)
    if abs(math.degrees(wrap_angle(yaw - yaw_snapped))) > yaw_tol_deg:
        return None
    xy = snap_position(shape, pos, yaw_snapped)[:2]
    shift = float(np.abs(pos[:2] - xy).max())
    if shift > xy_tol:
        return None
    return np.array([xy[0], xy[1], shape.size[2] / 2]), quat_from_yaw(yaw_snapped), GROUND, shift


def _parents_at(world: BrickWorld, i: int, p: np.ndarray, q: np.ndarray) -> list[int]:
    """Bricks whose top face is at brick ``i``'s bottom (posed at p, q) and share a stud with it, and
    :data:`GROUND` first when that bottom is on the ground."""
    pos, quat = world.poses()
    shape = world.shape_of(i)
    bottom = p[2] - shape.size[2] / 2
    R = quat_to_matrix(q)[:2, :2]
    studs_w = p[:2] + shape.studs @ R.T
    out = [GROUND] if abs(bottom) < 0.02 else []
    for j in range(len(world)):
        sj = world.shape_of(j)
        if j == i or sj.kind != "lego" or not len(sj.studs):
            continue
        if abs(pos[j, 2] + sj.size[2] / 2 - bottom) > 0.02:
            continue
        Rj = quat_to_matrix(quat[j])[:2, :2]
        studs_j = pos[j, :2] + sj.studs @ Rj.T
        if (np.linalg.norm(studs_w[:, None] - studs_j[None], axis=2) < 0.05).any():
            out.append(j)
    return out


def connect(world: BrickWorld, child: int, parents: list[int]) -> list[Connection]:
    """Lock brick ``child`` to each of ``parents`` with a fixed constraint at their current relative pose."""
    c = world.client
    hc = world.handles[child]
    pc, qc = pb.getBasePositionAndOrientation(hc, physicsClientId=c)
    out = []
    for j in parents:
        hp = world.ground if j == GROUND else world.handles[j]
        pp, qp = pb.getBasePositionAndOrientation(hp, physicsClientId=c)
        inv_p, inv_q = pb.invertTransform(pp, qp)
        rel_p, rel_q = pb.multiplyTransforms(inv_p, inv_q, pc, qc)
        # frames relative to each body's frame origin (PyBullet applies the inertial offsets itself)
        cid = pb.createConstraint(hp, -1, hc, -1, pb.JOINT_FIXED, [0, 0, 0], parentFramePosition=list(rel_p),
                                  childFramePosition=[0, 0, 0], parentFrameOrientation=rel_q,
                                  childFrameOrientation=[0, 0, 0, 1], physicsClientId=c)
        pb.changeConstraint(cid, maxForce=1e6, erp=0.9, physicsClientId=c)
        # the two now act as one body: their touching faces must not push them apart against the constraint
        pb.setCollisionFilterPair(hp, hc, -1, -1, 0, physicsClientId=c)
        out.append(Connection(j, child, cid))
    return out


def seat_and_connect(world: BrickWorld, i: int, **tols) -> list[Connection]:
    """If brick ``i`` is seated on studs (:func:`find_seat`), snap it onto the seat and lock it there."""
    seat = find_seat(world, i, **tols)
    if seat is None or not seat[2]:
        return []
    p, q, parents = seat
    world.set_pose(world.handles[i], p, q)  # (also zeroes its velocity; PyBullet reports a pose reset
    # without a velocity reset at the centre of mass instead of the frame origin)
    return connect(world, i, parents)
