"""A PyBullet brick world: spawn library bricks, simulate, read contacts, render RGB + instance masks.

The one simulated world of the project: the synthetic generators (``sample_scenes.clevr``,
``sample_scenes.lego``), the step player (:mod:`core_model.sim.player`) and the annotation renderer
(:mod:`core_model.sim.render`) all stand on it. Always PyBullet DIRECT mode with its own client id (never the GUI), so several worlds can live
in one process::

    from core_model.library import load_library
    from core_model.sim.world import BrickWorld
    lib = load_library("clevr")
    with BrickWorld(lib) as world:
        h = world.add_brick(lib.shapes["cube"], lib.textures["red"], (0, 0, 0.6), (1, 0, 0, 0))
        world.step_until_settled()
        positions, quats = world.poses()          # (N, 3), (N, 4) wxyz
        rgb, masks = world.render(cameras)        # lists of (H, W, 3) uint8 and (H, W) int32

Rendering uses the TinyRenderer (CPU). The OpenCV camera (``K``, ``world_from_camera``) is converted
exactly to PyBullet's OpenGL view/projection matrices (see :func:`gl_matrices`): the projection of a
world point through ``K`` lands on the pixel whose centre the renderer samples there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pybullet as pb

from core_model.geometry import quat_rotate, quat_to_matrix, quat_wxyz, quat_xyzw, rotation_angle
from core_model.library import BrickLibrary, Shape, Texture
from core_model.scene import Camera

from .gl import GROUND_COLOR, GROUND_HALF_EXTENT, LIGHT_AMBIENT, LIGHT_DIFFUSE, LIGHT_DIRECTION, LIGHT_SPECULAR
from .gl import gl_matrices  # noqa: F401 - the camera conversion (render.py imports it from here)

DEFAULT_SOLVER_ITERATIONS = 20
"""Constraint solver iterations per step of a brick world (PyBullet's own default is 50)."""


@dataclass
class Contact:
    """One contact point between brick ``a`` and brick ``b`` (brick indices; ``b = -1`` is the ground).

    ``normal`` (3,) is the unit contact normal on ``b`` pointing towards ``a``; ``point_a``/``point_b`` (3,)
    are world points on each body; ``distance`` is the signed gap (negative = penetration), ``force`` N.
    """

    a: int
    b: int
    point_a: np.ndarray
    point_b: np.ndarray
    normal: np.ndarray
    distance: float
    force: float


class Settling(NamedTuple):
    """What :meth:`BrickWorld.step_until_settled` did: physics ``steps`` taken and whether it ``settled``."""

    steps: int
    settled: bool


@dataclass
class WorldState:
    """A snapshot made by :meth:`BrickWorld.save_state` (PyBullet state id + the brick list at that time)."""

    state_id: int
    handles: tuple[int, ...]


@dataclass
class _Brick:
    body: int
    shape: Shape
    texture: Texture
    vertices: np.ndarray = field(repr=False)  # (V, 3) mesh vertices in the brick frame
    com: np.ndarray = field(repr=False)  # (3,) centre of mass in the brick frame


def _face_normals_uvs(shape: Shape) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unshared-vertex mesh of a shape for flat shading: (V,3) vertices, (F*3,) indices, (V,2) uvs, (V,3) normals.

    UVs are a box projection: each face takes the two coordinates orthogonal to its dominant normal axis,
    scaled so one texture tile spans one unit of length.
    """
    mesh = shape.mesh
    tris = mesh.vertices[mesh.faces].reshape(-1, 3)  # (F*3, 3)
    normals = np.repeat(mesh.face_normals, 3, axis=0)
    axis = np.abs(normals).argmax(axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # coordinates orthogonal to the dominant axis
    uvs = np.take_along_axis(tris, keep, axis=1) * 0.5 + 0.5
    return tris, np.arange(len(tris)), uvs, normals


class BrickWorld:
    """A PyBullet world (DIRECT mode) holding bricks of one library on a ground plane at z = 0.

    Bricks are addressed by handles (PyBullet body ids) returned by :meth:`add_brick`; the *brick index*
    used by :meth:`poses`, :meth:`contacts` and the instance masks is the position in :attr:`handles`
    (insertion order, removed bricks dropped).

    Args:
        library: the brick library (shapes and textures).
        gravity: m/s^2 along -z.
        time_step: simulation step, seconds.
        friction: lateral friction of bricks and ground.
        density: mass per unit volume of a brick.
        light_direction: (3,) direction towards the light for rendering.
        solver_iterations: constraint solver iterations per step (PyBullet's default is 50).
        shadow: TinyRenderer shadows (about 1.6x render time, and acne on the ground: off by default).
        lego_play: LEGO collision boxes are this much narrower on each side in x and y (the robot cell's
            brick play, see :mod:`core_model.sim.robot.cell`); 0 = the library's exact size.
    """

    def __init__(self, library: BrickLibrary, *, gravity: float = 9.81, time_step: float = 1 / 240,
                 friction: float = 0.8, density: float = 1.0, light_direction=LIGHT_DIRECTION,
                 shadow: bool = False, ground: bool = True, solver_iterations: int = DEFAULT_SOLVER_ITERATIONS,
                 lego_play: float = 0.0):
        self.library, self.lego_play = library, lego_play
        self.time_step = time_step
        self.solver_iterations = solver_iterations
        self.friction = friction
        self.density = density
        self.light_direction = [float(x) for x in light_direction]
        self.shadow = shadow
        self.client = pb.connect(pb.DIRECT)
        self._bricks: dict[int, _Brick] = {}
        self.handles: list[int] = []
        self._visual: dict[str, int] = {}
        self._collision: dict[str, int] = {}
        self._textures: dict[str, int] = {}
        self._untextured: dict[int, Texture] = {}  # bodies whose texture image is loaded at the next render
        self._ground = ground
        self._gravity = gravity
        self.reset()

    # ------------------------------------------------------------------ lifetime

    def reset(self) -> None:
        """Remove every brick and every cached shape (a fresh world, same client)."""
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -self._gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.time_step, deterministicOverlappingPairs=1, numSolverIterations=self.solver_iterations,
                                     physicsClientId=c)
        self._bricks.clear()
        self.handles = []
        self._visual.clear()
        self._collision.clear()
        self._textures.clear()
        self._untextured.clear()
        self.ground = -1
        if self._ground:
            e = GROUND_HALF_EXTENT  # a box under z = 0 (a GEOM_PLANE would be drawn as a checkerboard), a flat quad on top
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[e, e, 0.5], collisionFramePosition=[0, 0, -0.5],
                                          physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_MESH, vertices=[[-e, -e, 0], [e, -e, 0], [e, e, 0], [-e, e, 0]],
                                       indices=[0, 1, 2, 0, 2, 3], uvs=[[0, 0]] * 4, normals=[[0, 0, 1]] * 4,
                                       rgbaColor=GROUND_COLOR, physicsClientId=c)
            self.ground = pb.createMultiBody(0, col, vis, physicsClientId=c)
            pb.changeDynamics(self.ground, -1, lateralFriction=self.friction, restitution=0.0, physicsClientId=c)

    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                pb.disconnect(physicsClientId=self.client)
            except pb.error:
                pass
            self.client = -1

    def __enter__(self) -> "BrickWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def __len__(self) -> int:
        return len(self.handles)

    # ------------------------------------------------------------------ shapes

    def _shape_ids(self, shape: Shape) -> tuple[int, int]:
        c = self.client
        if shape.name not in self._visual:
            verts, idx, uvs, normals = _face_normals_uvs(shape)
            self._visual[shape.name] = pb.createVisualShape(
                pb.GEOM_MESH, vertices=verts.tolist(), indices=idx.tolist(), uvs=uvs.tolist(),
                normals=normals.tolist(), physicsClientId=c)
            sx, sy, sz = shape.size
            if shape.kind in ("box", "lego"):  # LEGO: the studs are visual only
                inset = self.lego_play if shape.kind == "lego" else 0.0
                col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[sx / 2 - inset, sy / 2 - inset, sz / 2],
                                              physicsClientId=c)
            elif shape.kind == "cylinder":
                col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=c)
            else:  # prism and custom meshes: their convex hull
                hull = shape.mesh.convex_hull.vertices
                col = pb.createCollisionShape(pb.GEOM_MESH, vertices=hull.tolist(), physicsClientId=c)
            self._collision[shape.name] = col
        return self._visual[shape.name], self._collision[shape.name]

    def _texture_id(self, texture: Texture) -> int:
        if texture.name not in self._textures:
            self._textures[texture.name] = pb.loadTexture(str(texture.image_path), physicsClientId=self.client)
        return self._textures[texture.name]

    # ------------------------------------------------------------------ bricks

    def add_brick(self, shape: Shape, texture: Texture, position, quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), *,
                  fixed: bool = False) -> int:
        """Spawn a brick with its centre at ``position`` (3,) and orientation ``quaternion_wxyz`` (4,).

        Returns its handle. ``fixed`` bricks have zero mass (they never move). The centre of mass is the
        mesh's (e.g. one third of the height for the prism), the frame origin the brick centre.
        """
        c = self.client
        vis, col = self._shape_ids(shape)
        mesh = shape.mesh
        mass = 0.0 if fixed else self.density * float(abs(mesh.volume) if mesh.is_volume else np.prod(shape.size))
        com = mesh.center_mass if mesh.is_volume else np.zeros(3)
        body = pb.createMultiBody(
            mass, col, vis, basePosition=[float(x) for x in position],
            baseOrientation=quat_xyzw(np.asarray(quaternion_wxyz, dtype=np.float64)),
            baseInertialFramePosition=[float(x) for x in com], physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=self.friction, restitution=0.0, rollingFriction=0.001,
                          spinningFriction=0.001, physicsClientId=c)
        if texture.kind == "image" and not _is_plain(texture):  # loading the image costs ~2 ms: at the first render
            self._untextured[body] = texture
        else:
            pb.changeVisualShape(body, -1, rgbaColor=[*texture.color, 1.0], physicsClientId=c)
        self._bricks[body] = _Brick(body, shape, texture, np.asarray(mesh.vertices, dtype=np.float64),
                                    np.asarray(com, dtype=np.float64))
        self.handles.append(body)
        return body

    def remove(self, handle: int) -> None:
        """Remove a brick (by handle); later bricks' indices shift down by one."""
        pb.removeBody(handle, physicsClientId=self.client)
        del self._bricks[handle]
        self._untextured.pop(handle, None)
        self.handles.remove(handle)

    def index(self, handle: int) -> int:
        return self.handles.index(handle)

    def shape_of(self, i: int) -> Shape:
        return self._bricks[self.handles[i]].shape

    def texture_of(self, i: int) -> Texture:
        return self._bricks[self.handles[i]].texture

    def set_pose(self, handle: int, position, quaternion_wxyz) -> None:
        """Teleport a brick (its centre to ``position``) and stop it."""
        R = quat_to_matrix(np.asarray(quaternion_wxyz, dtype=np.float64))
        com = np.asarray(position, dtype=np.float64) + R @ self._bricks[handle].com
        pb.resetBasePositionAndOrientation(handle, [float(x) for x in com],
                                           quat_xyzw(np.asarray(quaternion_wxyz, dtype=np.float64)),
                                           physicsClientId=self.client)
        pb.resetBaseVelocity(handle, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    # ------------------------------------------------------------------ simulation

    def detect_collisions(self) -> None:
        """Refresh PyBullet's contact points without stepping (e.g. to inspect a spawn)."""
        pb.performCollisionDetection(physicsClientId=self.client)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)

    def velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """((N, 3) linear m/s, (N, 3) angular rad/s) of all bricks."""
        v = np.array([pb.getBaseVelocity(h, physicsClientId=self.client) for h in self.handles],
                     dtype=np.float64).reshape(-1, 2, 3)
        return v[:, 0], v[:, 1]

    def step_until_settled(self, max_steps: int = 480, lin_tol: float = 0.02, ang_tol: float = 0.05, *,
                           check_every: int = 4, calm_checks: int = 3, abort=None, on_check=None) -> Settling:
        """Step until every brick moves slower than ``lin_tol`` (units/s) and ``ang_tol`` (rad/s).

        Velocities are checked every ``check_every`` steps; the world counts as settled after
        ``calm_checks`` calm checks in a row. At each check, before the velocities are read,
        ``on_check(steps_taken)`` (optional) is called (the player seats LEGO studs and streams a frame
        there), then ``abort()`` (optional): when it returns True the loop stops at once (e.g. a brick
        already moved too far) and counts as not settled.
        Returns :class:`Settling` (steps taken, settled or not).
        """
        calm = 0
        steps = 0
        while steps < max_steps:
            n = min(check_every, max_steps - steps)
            for _ in range(n):
                pb.stepSimulation(physicsClientId=self.client)
            steps += n
            if on_check is not None:
                on_check(steps)
            if abort is not None and abort():
                return Settling(steps, False)
            lin, ang = self.velocities()
            still = len(lin) == 0 or (np.abs(lin).max() < lin_tol and np.abs(ang).max() < ang_tol)
            calm = calm + 1 if still else 0
            if calm >= calm_checks:
                return Settling(steps, True)
        return Settling(steps, False)

    def spawn_contacts(self, handle: int, min_depth: float) -> dict[int, float]:
        """Bodies that brick ``handle`` penetrates deeper than ``min_depth`` right now (collision detection
        refreshed, no step): {other body handle (the ground's is :attr:`ground`): deepest penetration}."""
        pb.performCollisionDetection(physicsClientId=self.client)
        out: dict[int, float] = {}
        for cp in pb.getContactPoints(bodyA=handle, physicsClientId=self.client):
            depth = -float(cp[8])
            if depth > min_depth:
                out[cp[2]] = max(out.get(cp[2], 0.0), depth)
        return out

    def remove_constraint(self, constraint: int) -> None:
        pb.removeConstraint(constraint, physicsClientId=self.client)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """((N, 3) positions of the brick centres, (N, 4) wxyz quaternions with w >= 0).

        PyBullet reports the centre of mass; the brick centre is the mesh's bounding-box centre.
        """
        raw = [p + q for p, q in (pb.getBasePositionAndOrientation(h, physicsClientId=self.client)
                                  for h in self.handles)]  # x y z qx qy qz qw
        if not raw:
            return np.zeros((0, 3)), np.zeros((0, 4))
        a = np.array(raw, dtype=np.float64)
        q = a[:, [6, 3, 4, 5]]
        q[q[:, 0] < 0] *= -1.0
        offsets = np.array([self._bricks[h].com for h in self.handles])  # brick-frame centre of mass
        if not offsets.any():
            return a[:, :3], q
        return a[:, :3] - quat_rotate(q / np.linalg.norm(q, axis=1, keepdims=True), offsets), q

    def hold(self, steps: int, pos_tol: float = math.inf, rot_tol: float = math.inf, *,
             check_every: int = 0) -> tuple[float, float]:
        """Simulate ``steps`` more physics steps; (largest displacement of a brick centre, units; largest
        rotation of a brick, radians) from the poses at the start. Poses are compared at the end, and every
        ``check_every`` steps when > 0: the hold then stops as soon as a brick moved more than ``pos_tol``
        or turned more than ``rot_tol`` (it is already known not to stand still)."""
        pos0, q0 = self.poses()
        moved = turned = 0.0
        done = 0
        while done < steps and len(pos0):
            n = min(check_every if check_every > 0 else steps, steps - done)
            self.step(n)
            done += n
            pos, q = self.poses()
            moved = float(np.linalg.norm(pos - pos0, axis=1).max())
            turned = float(rotation_angle(q, q0).max())
            if moved > pos_tol or turned > rot_tol:
                break
        return moved, turned

    def contacts(self) -> list[Contact]:
        """Contact points of the last step between bricks, and between bricks and the ground (``b = -1``)."""
        index = {h: i for i, h in enumerate(self.handles)}
        index[self.ground] = -1
        out = []
        for cp in pb.getContactPoints(physicsClientId=self.client):
            _, ba, bb, _, _, pa, pbp, n, dist, force = cp[:10]
            if ba not in index or bb not in index:
                continue
            a, b = index[ba], index[bb]
            if a == -1:  # keep the ground as b; the normal on b points towards a, so flip it
                a, b, pa, pbp, n = b, a, pbp, pa, tuple(-x for x in n)
            out.append(Contact(a, b, np.array(pa), np.array(pbp), np.array(n), float(dist), float(force)))
        return out

    def save_state(self) -> WorldState:
        """Snapshot of positions and velocities (PyBullet ``saveState``) and the current brick list."""
        return WorldState(pb.saveState(physicsClientId=self.client), tuple(self.handles))

    def restore_state(self, state: WorldState) -> None:
        """Go back to ``state``: bricks added since are removed, then ``restoreState``."""
        for h in list(self.handles):
            if h not in state.handles:
                self.remove(h)
        pb.restoreState(stateId=state.state_id, physicsClientId=self.client)

    def discard_state(self, state: WorldState) -> None:
        pb.removeState(state.state_id, physicsClientId=self.client)

    # ------------------------------------------------------------------ rendering

    def render_view(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """Render one camera: ((H, W, 3) uint8 RGB, (H, W) int32 instance mask, brick index + 1, 0 = none)."""
        for body, texture in self._untextured.items():
            pb.changeVisualShape(body, -1, textureUniqueId=self._texture_id(texture), rgbaColor=[1, 1, 1, 1],
                                 physicsClientId=self.client)
        self._untextured.clear()
        w, h = int(camera.width), int(camera.height)
        view, proj = gl_matrices(camera.K, camera.world_from_camera, w, h)
        _, _, rgba, _, seg = pb.getCameraImage(
            w, h, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER,
            shadow=int(self.shadow), lightDirection=self.light_direction, lightColor=[1, 1, 1],
            lightDistance=30.0, lightAmbientCoeff=LIGHT_AMBIENT, lightDiffuseCoeff=LIGHT_DIFFUSE,
            lightSpecularCoeff=LIGHT_SPECULAR,
            physicsClientId=self.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy()
        seg = np.asarray(seg, dtype=np.int64).reshape(h, w)
        lut = np.zeros(max(max(self.handles, default=0), self.ground, 0) + 2, dtype=np.int32)
        for i, hd in enumerate(self.handles):
            lut[hd + 1] = i + 1
        mask = lut[np.clip(seg, -1, len(lut) - 2) + 1]
        return rgb, mask

    def render(self, cameras: list[Camera]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Render every camera: (list of (H, W, 3) uint8 RGB, list of (H, W) int32 instance masks)."""
        out = [self.render_view(c) for c in cameras]
        return [o[0] for o in out], [o[1] for o in out]

    def world_vertices(self, i: int) -> np.ndarray:
        """(V, 3) mesh vertices of brick ``i`` in world coordinates."""
        from core_model.geometry import pose_matrix

        b = self._bricks[self.handles[i]]
        pos, quat = pb.getBasePositionAndOrientation(b.body, physicsClientId=self.client)
        q = quat_wxyz(quat)
        T = pose_matrix(np.array(pos) - quat_to_matrix(q) @ b.com, q)
        return b.vertices @ T[:3, :3].T + T[:3, 3]


_PLAIN: dict[str, bool] = {}  # texture image path -> one colour (read once per process)


def _is_plain(texture: Texture) -> bool:
    """True for a flat colour texture (its image is one colour): drawn with rgbaColor, no texture lookup."""
    key = str(texture.image_path)
    if key not in _PLAIN:
        _PLAIN[key] = bool(np.ptp(texture.image().reshape(-1, 3), axis=0).max() <= 2)
    return _PLAIN[key]
