"""CLEVR-Assembly (paper appendix): drop random bricks, keep only those that stay put.

Each step picks a random shape and texture, a random (x, y) in [-area, area]^2 and a random yaw, drops the
brick from ``playback.drop_gap`` above whatever lies below its footprint, and simulates until everything
settles. The step is rolled back (the brick removed, the earlier ones put back at rest where they were: a
PyBullet ``saveState`` would cost as much as ~6 physics steps per drop) when it is *unstable*:

* the world did not settle within ``drop_max_steps``;
* an earlier brick moved by more than ``playback.disturb_pos`` or turned by more than
  ``playback.disturb_rot_deg`` (the player's "disturbed");
* the new brick ends tilted by more than ``tilt_tol_deg`` (poses are yaw-only), or slid more than
  ``slide_tol`` horizontally from where it was dropped (it fell off an edge);
* the new brick ends up *below* another brick (the placement order must be an assembly order);
* the new brick's centre lies less than ``support_margin`` inside the convex hull of its contact
  points with what carries it (a slab balanced on a prism's ridge, a corner on an edge: stable in one
  simulation, toppled by the smallest difference in the next);
* with ``drop_hold_steps`` > 0: anything creeps during a hold of that many steps after settling (off by
  default: the stand check's hold of ``playback.hold_steps`` catches the slow creep of tall towers).

The scene stores the built world's poses (positions as simulated, yaw-only quaternions) and renders that
world. Its true sequence is then played by the step player (:class:`core_model.sim.player.Player`, in the
same PyBullet world, reset: it plays exactly as ``neural-assembler playback`` does in a fresh one). Unless
the player finds the structure standing (``stable``) and matching its poses, the whole scene is generated
again from the same random stream (deterministic), at most ``scene_attempts`` times. So a generated
scene's true sequence plays back to a standing structure that matches it: the stand check *is* playback.

The support graph comes from the contacts of the settled world: edge [i, j] (brick j rests on brick i)
when the two touch with a contact normal within ~45 degrees of vertical. Bricks on the ground have no
parent. The order is the placement order.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from core_model.geometry import quat_from_yaw, quat_to_matrix, rotation_angle, tilt_angle, wrap_angle, yaw_from_quat
from core_model.library import BrickLibrary, load_library
from core_model.sim.player import PlaybackParams, Player, truth_sequence
from core_model.sim.world import BrickWorld

from .common import Rendered, finish_scene, params_dict


@dataclass
class ClevrParams:
    """Settings of the CLEVR-Assembly generator: world units (the smallest cube's edge), degrees, physics steps
    of ``playback.time_step``. What it shares with the step player lives in ``playback``, nowhere else."""

    min_bricks: int = 5
    """Fewest bricks in a scene (the target count is uniform in [min_bricks, max_bricks]; rejected drops
    can leave a scene short of it after attempts_per_brick * target tries)."""
    max_bricks: int = 10
    """Most bricks in a scene."""
    area: float = 3.0
    """Drop positions are uniform in [-area, area]^2."""
    stack_prob: float = 0.7
    """Probability that a drop aims at a random earlier brick (uniform within +-stack_offset of its centre)
    instead of uniformly in the area; without it almost nothing stacks and graphs stay shallow."""
    stack_offset: float = 0.35
    """Half-width of the square around an earlier brick's centre that a stacking drop aims at."""
    attempts_per_brick: int = 4
    """A scene gives up after attempts_per_brick * target count drops."""
    views: int = 4
    """Cameras per scene."""
    image_size: int = 224
    """Image width and height, pixels."""
    fov_deg: float = 40.0
    """Vertical field of view of the cameras, degrees."""
    tilt_tol_deg: float = 3.0
    """A dropped brick tilted more than this (degrees) is rolled back (the stored poses are yaw-only)."""
    slide_tol: float = 0.3
    """A dropped brick that ends more than this (units) from its drop point horizontally slid off: rolled back."""
    drop_max_steps: int = 240
    """Physics steps a drop may take to settle (2 s) before it is rolled back."""
    support_margin: float = 0.1
    """The new brick's centre must lie this far inside the xy convex hull of its support contacts."""
    drop_hold_steps: int = 0
    """After a drop settles, simulate this much longer and reject the drop if anything moves (0 = off: the
    stand check's hold of ``playback.hold_steps`` catches creep, and a 120-step hold here rejected no drop
    in 30 scenes while costing 60 % of the physics)."""
    scene_attempts: int = 6
    """How many times a scene is redone when the player finds it not standing (the last attempt is kept)."""
    playback: PlaybackParams = field(default_factory=PlaybackParams)
    """What the generator shares with the step player: drop gap, time step, settling tolerances, the
    disturbance tolerances a drop is rolled back by, and the stand check itself."""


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


def support_depth(points_xy: np.ndarray, centre_xy: np.ndarray) -> float:
    """How far (units) ``centre_xy`` lies inside the convex hull of the support contact points.

    Negative outside; 0 when the contacts are fewer than three or collinear (a line or point support).
    """
    from scipy.spatial import ConvexHull, QhullError

    if len(points_xy) < 3:
        return 0.0
    try:
        hull = ConvexHull(points_xy)
    except QhullError:  # collinear contacts: a ridge or an edge
        return 0.0
    # hull.equations rows: (nx, ny, d) with n . x + d <= 0 inside, |n| = 1
    return float(-(hull.equations[:, :2] @ centre_xy + hull.equations[:, 2]).max())


def place_brick(world: BrickWorld, shape, texture, xy, yaw: float, p: ClevrParams) -> tuple[bool, str, list]:
    """Drop one brick and keep it only if the world stays stable; returns (kept, reason, new edges)."""
    pp = p.playback
    max_turn, max_tilt = math.radians(pp.disturb_rot_deg), math.radians(p.tilt_tol_deg)
    before_pos, before_q = world.poses()
    z = _drop_height(world, shape, np.asarray(xy), yaw, pp.drop_gap)
    h = world.add_brick(shape, texture, (xy[0], xy[1], z), quat_from_yaw(yaw))
    new = world.index(h)

    def moved() -> bool:  # stop simulating as soon as the drop is clearly unstable
        pos, q = world.poses()
        return bool((new and np.linalg.norm(pos[:new] - before_pos, axis=1).max() > pp.disturb_pos)
                    or tilt_angle(q[new]) > 2 * max_tilt)

    settled = world.step_until_settled(p.drop_max_steps, pp.lin_tol, pp.ang_tol, abort=moved).settled
    pos, q = world.poses()
    reason = ""
    if new and np.linalg.norm(pos[:new] - before_pos, axis=1).max() > pp.disturb_pos:
        reason = "an earlier brick moved"
    elif new and rotation_angle(q[:new], before_q).max() > max_turn:
        reason = "an earlier brick turned"
    elif tilt_angle(q[new]) > max_tilt:
        reason = "the new brick tilted"
    elif np.linalg.norm(pos[new, :2] - np.asarray(xy)) > p.slide_tol:
        reason = "the new brick slid off"
    elif not settled:
        reason = "did not settle"
    edges: list[tuple[int, int]] = []
    if not reason:
        support: list[np.ndarray] = []
        for c in world.contacts():
            if new not in (c.a, c.b) or abs(c.normal[2]) < 0.7:
                continue
            support.append(c.point_a[:2] if c.a == new else c.point_b[:2])
            if c.b == -1:
                continue
            upper, lower = (c.a, c.b) if c.normal[2] > 0 else (c.b, c.a)
            if upper != new:
                reason = "the new brick ended below an earlier one"
                break
            if (lower, new) not in edges:
                edges.append((lower, new))
        if not reason and support_depth(np.array(support), pos[new, :2]) < p.support_margin:
            reason = "balanced on an edge (centre too close to the edge of its support)"
    if not reason and p.drop_hold_steps:  # last: the costliest check
        moved_by, turned_by = world.hold(p.drop_hold_steps, pp.disturb_pos, max_turn, check_every=24)
        if moved_by > pp.disturb_pos or turned_by > max_turn:
            reason = "the structure crept after settling"
    if reason:
        world.remove(h)
        for handle, pos_i, q_i in zip(world.handles, before_pos, before_q):
            world.set_pose(handle, pos_i, q_i)
    return not reason, reason, sorted(edges)


def generate_clevr_scene(rng: np.random.Generator, params: ClevrParams | None = None, *, world: BrickWorld | None = None,
                         library: BrickLibrary | None = None, source: dict | None = None) -> Rendered:
    """One CLEVR-Assembly scene from ``rng``. A given ``world`` is reset first and reused (saves a connect).

    ``timings``: seconds of ``physics`` (building and the stand check, all attempts), ``stand_check`` (the
    player's part of it), ``render`` and ``visibility`` (of the kept attempt).
    """
    p = params or ClevrParams()
    lib = library or load_library("clevr")
    own = world is None
    if world is None:
        world = BrickWorld(lib, time_step=p.playback.time_step)
    world.time_step = p.playback.time_step
    try:
        shapes, textures = list(lib.shapes.values()), list(lib.textures.values())
        t_physics = t_check = 0.0
        for attempt in range(p.scene_attempts):
            t0 = time.perf_counter()
            world.reset()
            yaws, edges, rejected = _build_structure(world, rng, shapes, textures, p)
            t_physics += time.perf_counter() - t0
            src = {"generator": "clevr-assembly", **(source or {}), "parameters": params_dict(p),
                   "rejected_drops": rejected, "scene_attempts": attempt + 1}
            out = finish_scene(world, rng, yaws=yaws, edges=edges, order=list(range(len(yaws))), library="clevr",
                               views=p.views, image_size=p.image_size, fov_deg=p.fov_deg, source=src)
            t0 = time.perf_counter()
            stands = _plays_back_standing(out.scene, lib, world, p.playback)
            t_check += time.perf_counter() - t0
            if stands:
                break
        out.timings.update(physics=t_physics + t_check, stand_check=t_check)
        return out
    finally:
        if own:
            world.close()


def _plays_back_standing(scene, library: BrickLibrary, world: BrickWorld, params: PlaybackParams) -> bool:
    """The stand check: the step player plays the scene's true sequence in ``world`` (reset; it plays as a
    fresh world would) and finds it standing and matching, as ``neural-assembler playback`` will."""
    end = Player(library, truth_sequence(scene), params, scene=scene, world=world).finish()
    return bool(end["stable"] and end["matching"])


def _build_structure(world: BrickWorld, rng: np.random.Generator, shapes, textures, p: ClevrParams):
    """Drop bricks until the target count (or the attempt budget) is reached: (yaws, edges, rejected)."""
    target = int(rng.integers(p.min_bricks, p.max_bricks + 1))
    yaws: list[float] = []
    edges: list[tuple[int, int]] = []
    rejected = 0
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
    return yaws, edges, rejected
