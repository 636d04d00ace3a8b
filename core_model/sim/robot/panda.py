"""The Franka Panda of the robot cell: loading, joint control, inverse kinematics with the null space.

The arm is ``franka_panda/panda.urdf`` from ``pybullet_data`` (shipped in the pybullet wheel), loaded with
``globalScaling = 1 / METRES_PER_UNIT`` into a brick world whose length unit is the library unit
(:mod:`core_model.sim.robot.scale`): link lengths, joint offsets and the finger travel are scaled, masses
stay in kilograms and PyBullet scales the link inertias by the square of the scale, so the dynamics are the
real arm's expressed in library units. Joint efforts are given in the same units (torque N m -> kg unit^2
/ s^2, force N -> kg unit / s^2, see :func:`~core_model.sim.robot.scale.newton`).

PyBullet reports 12 joints: 7 revolute arm joints (0..6), 2 fixed (link8, hand), the 2 prismatic fingers
(9, 10: 0..0.04 m each) and the fixed ``panda_grasptarget`` (11), the point midway between the fingertip
pads that the motion plans for. Inverse kinematics therefore works on 9 degrees of freedom; the null-space
form of ``calculateInverseKinematics`` (joint limits, ranges, rest pose) keeps the elbow up and the wrist in
range, and the fingers' entries are pinned to their current opening.

IK is solved in a kinematic twin: a second, DIRECT PyBullet client holding only the arm, where joints can be
set freely and the reached pose read back by forward kinematics, without touching the live world. A pose
is *reachable* when the twin reaches it within ``pos_tol`` units and ``rot_tol`` radians inside the joint
limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb
import pybullet_data

from core_model.geometry import quat_to_matrix, quat_wxyz, quat_xyzw, rotation_angle

from .scale import METRES_PER_UNIT, newton, newton_metre

PANDA_URDF = "franka_panda/panda.urdf"
ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
GRASP_LINK = 11
"""``panda_grasptarget``: midway between the finger pads, 0.105 m beyond the hand flange."""
MAX_OPENING_M = 0.08
"""The Panda hand opens 0.08 m between its pads (0.04 m per finger)."""
FINGERTIP_BELOW_M = 0.0075
"""The fingertips reach this far below the grasp point (measured on the URDF's collision meshes)."""
HOME = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, math.pi / 4)
"""Arm joint angles (rad) of the rest pose: hand pointing down in front of the base, elbow up."""


def down_quaternion(yaw: float) -> np.ndarray:
    """wxyz orientation of the grasp frame pointing straight down (its z = world -z), turned by ``yaw``
    (radians) about the world z axis: its x axis is (cos yaw, sin yaw, 0) and the fingers close along its
    y axis, (sin yaw, -cos yaw, 0). (The yaw rotation after a half turn about x.)"""
    return np.array([0.0, math.cos(yaw / 2), math.sin(yaw / 2), 0.0])


@dataclass
class IKResult:
    """Joint angles (9,: 7 arm + 2 fingers) for a grasp-frame pose, and how far the twin got from it."""

    joints: np.ndarray
    position_error: float
    rotation_error: float
    reachable: bool


class Panda:
    """A Panda in the PyBullet client ``client`` (its base at ``base``, units), with its kinematic twin.

    Args:
        client: the live world's PyBullet client id.
        base: (3,) base position, units.
        scale: metres per unit.
        pos_tol, rot_tol: a pose is reachable within these (units, radians).
    """

    def __init__(self, client: int, base=(0.0, 0.0, 0.0), *, scale: float = METRES_PER_UNIT,
                 pos_tol: float = 0.05, rot_tol: float = math.radians(3.0)):
        self.client = client
        self.scale = scale
        self.pos_tol, self.rot_tol = pos_tol, rot_tol
        self.clearance = 0.08  # units a planned path keeps the arm from the twin's obstacles
        self.base = np.asarray(base, dtype=np.float64)
        self.body = self._load(client)
        self.twin_client = pb.connect(pb.DIRECT)
        self.twin = self._load(self.twin_client)
        info = [pb.getJointInfo(self.body, j, physicsClientId=client) for j in ARM_JOINTS + FINGER_JOINTS]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        self.effort = np.array([i[10] for i in info])  # URDF: N m (arm), N (fingers)
        self.max_force = np.array([newton_metre(e, scale) for e in self.effort[:7]] +
                                  [newton(e, scale) for e in self.effort[7:]])
        self.finger_travel = float(self.upper[7])  # units, per finger
        self.rest = np.array(list(HOME) + [self.finger_travel] * 2)
        # the real hand's fingers are driven together by one motor: a gear constraint (ratio -1) couples
        # them, else two force-limited fingers squeezing a brick let the pair drift sideways under any load
        gear = pb.createConstraint(self.body, FINGER_JOINTS[0], self.body, FINGER_JOINTS[1], pb.JOINT_GEAR,
                                   [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=client)
        pb.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=newton(100.0, scale), physicsClientId=client)
        self.reset(self.rest)
        for link in FINGER_JOINTS:  # rubber pads: the URDF's <contact> friction, torsional friction over a
            # 1 cm patch (PyBullet's spinning friction is a length), no bounce
            pb.changeDynamics(self.body, link, lateralFriction=1.0, spinningFriction=0.01 / scale, rollingFriction=0.0,
                              restitution=0.0, physicsClientId=client)

    def _load(self, client: int) -> int:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        return pb.loadURDF(PANDA_URDF, [float(x) for x in self.base], useFixedBase=True,
                           globalScaling=1.0 / self.scale, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=client)

    def close(self) -> None:
        if self.twin_client is not None and self.twin_client >= 0:
            try:
                pb.disconnect(physicsClientId=self.twin_client)
            except pb.error:
                pass
            self.twin_client = -1

    # ------------------------------------------------------------------ state

    @property
    def max_opening(self) -> float:
        """Largest distance between the pads, units."""
        return 2.0 * self.finger_travel

    def reset(self, joints) -> None:
        """Teleport the live arm to ``joints`` (9,) and hold it there (motor targets set)."""
        for j, q in zip(ARM_JOINTS + FINGER_JOINTS, joints):
            pb.resetJointState(self.body, j, float(q), 0.0, physicsClientId=self.client)
        self.command(np.asarray(joints, dtype=np.float64))

    def joints(self) -> np.ndarray:
        """(9,) current joint positions (rad for the arm, units for the fingers)."""
        return np.array([s[0] for s in pb.getJointStates(self.body, ARM_JOINTS + FINGER_JOINTS,
                                                         physicsClientId=self.client)])

    def opening(self) -> float:
        """Current distance between the finger pads, units."""
        q = self.joints()
        return float(q[7] + q[8])

    def command(self, joints: np.ndarray, finger_force_n: float | None = None) -> None:
        """Position-control targets for the 7 arm joints and the 2 fingers (``joints`` (9,)).

        The fingers push with at most ``finger_force_n`` newtons each (default: the URDF's 20 N), so a
        target inside a brick squeezes it with that force: the grasp holds by friction alone."""
        forces = self.max_force.copy()
        if finger_force_n is not None:
            forces[7:] = newton(finger_force_n, self.scale)
        pb.setJointMotorControlArray(self.body, ARM_JOINTS + FINGER_JOINTS, pb.POSITION_CONTROL,
                                     targetPositions=[float(x) for x in joints], forces=forces.tolist(),
                                     positionGains=[0.3] * 7 + [0.2] * 2, physicsClientId=self.client)

    def grasp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Live grasp frame: ((3,) position, units; (4,) wxyz quaternion)."""
        s = pb.getLinkState(self.body, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(s[4]), quat_wxyz(s[5])

    def link_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Live poses of the base and the 12 links: ((13, 3) positions, units; (13, 4) wxyz) (URDF frames)."""
        pos, quat = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        out_p, out_q = [pos], [quat_wxyz(quat)]
        for s in pb.getLinkStates(self.body, list(range(12)), computeForwardKinematics=True,
                                  physicsClientId=self.client):
            out_p.append(s[4])
            out_q.append(quat_wxyz(s[5]))
        return np.array(out_p, dtype=np.float64), np.array(out_q, dtype=np.float64)

    # ------------------------------------------------------------------ kinematics (in the twin)

    def _twin_set(self, joints: np.ndarray) -> None:
        for j, q in zip(ARM_JOINTS + FINGER_JOINTS, joints):
            pb.resetJointState(self.twin, j, float(q), physicsClientId=self.twin_client)

    def forward(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grasp-frame pose ((3,), (4,) wxyz) of ``joints`` (9,), by the twin's forward kinematics."""
        self._twin_set(joints)
        s = pb.getLinkState(self.twin, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.twin_client)
        return np.array(s[4]), quat_wxyz(s[5])

    def solve(self, position, quaternion, seed: np.ndarray | None = None, *, iterations: int = 6) -> IKResult:
        """Joint angles putting the grasp frame at ``position`` (units) with ``quaternion`` (wxyz).

        Null-space IK from ``seed`` (default the rest pose), refined ``iterations`` times in the twin (each
        round restarts from the previous answer); the fingers keep the seed's opening."""
        seed = self.rest.copy() if seed is None else np.asarray(seed, dtype=np.float64).copy()
        target_p = [float(x) for x in position]
        target_q = quat_xyzw(np.asarray(quaternion, dtype=np.float64))
        q = seed.copy()
        ranges = (self.upper - self.lower).tolist()
        rest = self.rest.copy()
        rest[7:] = seed[7:]
        best = None
        for _ in range(iterations):
            self._twin_set(q)
            sol = pb.calculateInverseKinematics(
                self.twin, GRASP_LINK, target_p, target_q, lowerLimits=self.lower.tolist(),
                upperLimits=self.upper.tolist(), jointRanges=ranges, restPoses=rest.tolist(),
                maxNumIterations=40, residualThreshold=1e-4, physicsClientId=self.twin_client)
            q = np.clip(np.array(sol[:9], dtype=np.float64), self.lower, self.upper)
            q[7:] = seed[7:]
            p, r = self.forward(q)
            perr = float(np.linalg.norm(p - np.asarray(position, dtype=np.float64)))
            rerr = float(rotation_angle(r, np.asarray(quaternion, dtype=np.float64)))
            if best is None or perr + rerr < best.position_error + best.rotation_error:
                best = IKResult(q.copy(), perr, rerr, perr <= self.pos_tol and rerr <= self.rot_tol)
            if best.reachable and perr < 0.2 * self.pos_tol:
                break
        return best

    def set_obstacles(self, boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
        """Put the obstacles the twin checks paths against: (size (3,), centre (3,), wxyz (4,)) boxes, units
        (the structure built so far; the previous obstacles are removed)."""
        c = self.twin_client
        for body in getattr(self, "_obstacles", []):
            pb.removeBody(body, physicsClientId=c)
        self._obstacles = []
        for size, centre, quat in boxes:
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[float(x) / 2 for x in size], physicsClientId=c)
            self._obstacles.append(pb.createMultiBody(0, col, -1, [float(x) for x in centre],
                                                      quat_xyzw(np.asarray(quat, dtype=np.float64)),
                                                      physicsClientId=c))

    def collisions(self, joints: np.ndarray, distance: float | None = None) -> list[tuple[int, int]]:
        """(link, obstacle index) pairs closer than ``distance`` units (default :attr:`clearance`) with the
        twin at ``joints`` (9,)."""
        distance = self.clearance if distance is None else distance
        self._twin_set(joints)
        out = []
        for k, body in enumerate(getattr(self, "_obstacles", [])):
            for cp in pb.getClosestPoints(self.twin, body, distance, physicsClientId=self.twin_client):
                out.append((int(cp[3]), k))
        return sorted(set(out))

    def finger_axis(self, quaternion) -> np.ndarray:
        """(3,) world direction along which the fingers close for a grasp-frame orientation (its y axis)."""
        return quat_to_matrix(np.asarray(quaternion, dtype=np.float64))[:, 1]
