"""CLEVR-Assembly (paper appendix): drop random bricks, keep only those that stay put.

Each step picks a random shape and texture, a random (x, y) in [-area, area]^2 and a random yaw, drops the
brick from ``drop_gap`` above whatever lies below its footprint, and simulates until everything settles.
The step is rolled back (:meth:`BrickWorld.restore_state`) when it is *unstable*:

* the world did not settle within ``max_steps``;
* an earlier brick moved by more than ``pos_tol`` or turned by more than ``rot_tol_deg``;
* the new brick ends tilted by more than ``tilt_tol_deg`` (poses are yaw-only), or slid more than
  ``slide_tol`` horizontally from where it was dropped (it fell off an edge);
* the new brick ends up *below* another brick (the placement order must be an assembly order).

The support graph comes from the contacts of the settled world: edge [i, j] (brick j rests on brick i)
when the two touch with a contact normal within ~45 degrees of vertical. Bricks on the ground have no
parent. The order is the placement order.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from core_model.geometry import quat_from_yaw, quat_to_matrix, wrap_angle, yaw_from_quat
from core_model.library import BrickLibrary, load_library

from .common import Rendered, finish_scene, params_dict
from .physics import BrickWorld


@dataclass
class ClevrParams:
    min_bricks: int = 5
    """Fewest bricks in a scene (the target count is uniform in [min_bricks, max_bricks]; rejected drops
    can leave a scene short of it after attempts_per_brick * target tries)."""
    max_bricks: int = 10
    """Most bricks in a scene."""
    area: float = 3.0
    """Drop positions are uniform in [-area, area]^2."""
    stack_prob: float = 0.8
    """Probability that a drop aims at a random earlier brick (uniform within +-stack_offset of its centre)
    instead of uniformly in the area; without it almost nothing stacks and graphs stay shallow."""
    stack_offset: float = 0.35
    """Half-width of the square around an earlier brick's centre that a stacking drop aims at."""
    attempts_per_brick: int = 4
    """A scene gives up after attempts_per_brick * target count drops."""
    views: int = 4
    image_size: int = 224
    fov_deg: float = 40.0
    drop_gap: float = 0.02
    pos_tol: float = 0.05
    rot_tol_deg: float = 3.0
    tilt_tol_deg: float = 3.0
    slide_tol: float = 0.3
    time_step: float = 1 / 120
    max_steps: int = 240
    lin_tol: float = 0.02
    ang_tol: float = 0.05


def _rotation_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle (radians) of the rotation between two wxyz quaternions."""
    d = abs(float(np.dot(q1, q2)))
    return 2.0 * math.acos(min(1.0, d))


def _tilt(q: np.ndarray) -> float:
    """Angle (radians) between the brick's z axis and world z."""
    return math.acos(max(-1.0, min(1.0, quat_to_matrix(q)[2, 2])))


def _drop_height(world: BrickWorld, shape, xy: np.ndarray, yaw: float, gap: float) -> float:
    """z of the brick centre so its bottom is ``gap`` above the highest brick under its footprint."""
    R = quat_to_matrix(quat_from_yaw(yaw))
    corners = shape.mesh.bounds  # (2, 3)
    box = np.array([[x, y, 0] for x in corners[:, 0] for y in corners[:, 1]]) @ R.T
    lo, hi = box[:, :2].min(0) + xy, box[:, :2].max(0) + xy
    top = 0.0
    for i in range(len(world)):
        v = world.world_vertices(i)
        if np.all(v[:, :2].max(0) > lo) and np.all(v[:, :2].min(0) < hi):
            top = max(top, float(v[:, 2].max()))
    return top + gap + shape.size[2] / 2


def place_brick(world: BrickWorld, shape, texture, xy, yaw: float, p: ClevrParams) -> tuple[bool, str, list]:
    """Drop one brick and keep it only if the world stays stable; returns (kept, reason, new edges)."""
    state = world.save_state()
    before_pos, before_q = world.poses()
    z = _drop_height(world, shape, np.asarray(xy), yaw, p.drop_gap)
    h = world.add_brick(shape, texture, (xy[0], xy[1], z), quat_from_yaw(yaw))
    new = world.index(h)

    def moved() -> bool:  # stop simulating as soon as the drop is clearly unstable
        pos, q = world.poses()
        return bool((new and np.linalg.norm(pos[:new] - before_pos, axis=1).max() > p.pos_tol)
                    or _tilt(q[new]) > 2 * math.radians(p.tilt_tol_deg))

    steps = world.step_until_settled(p.max_steps, p.lin_tol, p.ang_tol, abort=moved)
    pos, q = world.poses()
    reason = ""
    if len(before_pos) and np.linalg.norm(pos[:new] - before_pos, axis=1).max() > p.pos_tol:
        reason = "an earlier brick moved"
    elif len(before_pos) and max(_rotation_angle(a, b) for a, b in zip(q[:new], before_q)) > math.radians(p.rot_tol_deg):
        reason = "an earlier brick turned"
    elif _tilt(q[new]) > math.radians(p.tilt_tol_deg):
        reason = "the new brick tilted"
    elif np.linalg.norm(pos[new, :2] - np.asarray(xy)) > p.slide_tol:
        reason = "the new brick slid off"
    elif steps >= p.max_steps:
        reason = "did not settle"
    edges: list[tuple[int, int]] = []
    if not reason:
        for c in world.contacts():
            if new not in (c.a, c.b) or c.b == -1 or abs(c.normal[2]) < 0.7:
                continue
            upper, lower = (c.a, c.b) if c.normal[2] > 0 else (c.b, c.a)
            if upper != new:
                reason = "the new brick ended below an earlier one"
                break
            if (lower, new) not in edges:
                edges.append((lower, new))
    if reason:
        world.restore_state(state)
    world.discard_state(state)
    return not reason, reason, sorted(edges)


def generate_clevr_scene(rng: np.random.Generator, params: ClevrParams | None = None, *, world: BrickWorld | None = None,
                         library: BrickLibrary | None = None, source: dict | None = None) -> Rendered:
    """One CLEVR-Assembly scene from ``rng``. A given ``world`` is reset first and reused (saves a connect)."""
    p = params or ClevrParams()
    lib = library or load_library("clevr")
    own = world is None
    if world is None:
        world = BrickWorld(lib, time_step=p.time_step)
    world.time_step = p.time_step
    world.reset()
    try:
        shapes, textures = list(lib.shapes.values()), list(lib.textures.values())
        target = int(rng.integers(p.min_bricks, p.max_bricks + 1))
        yaws: list[float] = []
        edges: list[tuple[int, int]] = []
        rejected = 0
        t0 = time.perf_counter()
        for _ in range(p.attempts_per_brick * target):
            if len(yaws) >= target:
                break
            shape = shapes[rng.integers(len(shapes))]
            texture = textures[rng.integers(len(textures))]
            if yaws and rng.uniform() < p.stack_prob:
                centre, _ = world.poses()
                xy = centre[rng.integers(len(yaws)), :2] + rng.uniform(-p.stack_offset, p.stack_offset, size=2)
                xy = np.clip(xy, -p.area, p.area)
            else:
                xy = rng.uniform(-p.area, p.area, size=2)
            yaw = float(wrap_angle(rng.uniform(-math.pi, math.pi)))
            kept, _, new_edges = place_brick(world, shape, texture, xy, yaw, p)
            if kept:
                _, q = world.poses()
                yaws.append(float(wrap_angle(yaw_from_quat(q[-1]))))
                edges += new_edges
            else:
                rejected += 1
        t_physics = time.perf_counter() - t0
        src = {"generator": "clevr-assembly", **(source or {}), "parameters": params_dict(p),
               "rejected_drops": rejected}
        out = finish_scene(world, rng, yaws=yaws, edges=edges, order=list(range(len(yaws))), library="clevr",
                           views=p.views, image_size=p.image_size, fov_deg=p.fov_deg, source=src)
        out.timings["physics"] = t_physics
        return out
    finally:
        if own:
            world.close()
