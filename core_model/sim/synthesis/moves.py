"""Candidate moves of one brick: other shapes among its top-k, other yaws, position steps, LEGO stud seats.

Every function returns new :class:`~.hypothesis.HypBrick` values (the search renders and scores them).
Yaws respect the shape's z-symmetry: two yaws that differ by a multiple of ``2 pi / symmetry`` are one
candidate, and a shape with continuous symmetry (a cylinder) has no yaw moves. LEGO candidates stay on the
stud grid (:mod:`core_model.studs`): x, y on its lattice, yaw in quarter turns.
"""

from __future__ import annotations

import math

import numpy as np

from core_model import studs
from core_model.geometry import wrap_angle
from core_model.library import BrickLibrary
from core_model.prediction import PredictedBrick

from .hypothesis import HypBrick


def top_shapes(probs: np.ndarray, library: BrickLibrary, k: int, min_prob: float) -> list[str]:
    """Up to ``k`` shape names by falling probability, those with probability >= ``min_prob``."""
    names = list(library.shapes)
    order = np.argsort(-np.asarray(probs), kind="stable")[:k]
    return [names[i] for i in order if probs[i] >= min_prob]


def distinct_yaws(yaws, symmetry: int, tol_deg: float = 5.0) -> list[float]:
    """``yaws`` (radians) with duplicates modulo the symmetry angle removed (first kept), wrapped."""
    if symmetry == 0:
        return [float(wrap_angle(yaws[0]))] if len(yaws) else []
    period = 2 * math.pi / max(symmetry, 1)
    out: list[float] = []
    for y in yaws:
        y = float(wrap_angle(y))
        if all(abs(wrap_angle((y - o) * 2 * math.pi / period)) > math.radians(tol_deg) * 2 * math.pi / period
               for o in out):
            out.append(y)
    return out


def yaw_candidates(b: HypBrick, net: PredictedBrick | None, library: BrickLibrary, lego: bool,
                   sweep_deg: float = 15.0) -> list[float]:
    """Yaws worth trying for ``b`` (its own excluded): each view's reading of the network (``view_yaw``), a
    quarter turn, and a sweep from its own yaw in steps of ``sweep_deg`` over the shape's symmetry period
    (LEGO: the quarter turns), distinct modulo the symmetry."""
    shape = library.shapes[b.shape]
    if shape.symmetry == 0:
        return []
    if lego:
        return distinct_yaws([b.yaw + k * studs.QUARTER_TURN for k in range(4)], shape.symmetry)[1:]
    c = [b.yaw]
    if net is not None:
        c += [float(y) for y in net.view_yaw]
    period = 360.0 / shape.symmetry
    c += [b.yaw + math.radians(d) for d in (90.0, *np.arange(sweep_deg, period - 1e-6, sweep_deg))]
    return distinct_yaws(c, shape.symmetry, tol_deg=4.0)[1:]


def ray_pair_positions(b: HypBrick, net: PredictedBrick | None, cameras, min_separation: float = 0.3) -> list[HypBrick]:
    """``b`` moved to the point each pair of the network's keypoints triangulates (every pair of views
    with some confidence), for a brick whose keypoint in one view is wrong: the pairs without that view
    agree. Points closer than ``min_separation`` (world units) to ``b`` or to one another are dropped."""
    from core_model.geometry import pixel_rays, triangulate

    if net is None:
        return []
    conf = np.asarray(net.confidence, float)
    views = [k for k in range(len(cameras)) if conf[k] > 0.05]
    pts: list[np.ndarray] = []
    for a in range(len(views)):
        for c in range(a + 1, len(views)):
            rays = [pixel_rays(cameras[k].K, cameras[k].world_from_camera, net.keypoints[k]) for k in (views[a], views[c])]
            p, _ = triangulate(np.concatenate([r[0] for r in rays]), np.concatenate([r[1] for r in rays]), method="lstsq")
            if np.linalg.norm(p - b.position) > min_separation and all(np.linalg.norm(p - q) > min_separation for q in pts):
                pts.append(p)
    return [b.moved(position=p) for p in pts]


def position_steps(b: HypBrick, step: float) -> list[HypBrick]:
    """The four moves of ``step`` (world units) along x and y."""
    return [b.moved(position=b.position + np.array([dx, dy, 0.0]))
            for dx, dy in ((step, 0), (-step, 0), (0, step), (0, -step))]


def lego_seat(b: HypBrick, library: BrickLibrary) -> HypBrick:
    """``b`` on the stud grid: yaw in quarter turns, x, y on the lattice of its turned footprint (z is left to
    :func:`~.hypothesis.restack`, whose tops are whole plate layers)."""
    pos, yaw = studs.snap_pose(library.shapes[b.shape], b.position, b.yaw)
    return b.moved(position=[pos[0], pos[1], b.position[2]], yaw=yaw)


def lego_position_candidates(b: HypBrick, library: BrickLibrary, radius: float) -> list[HypBrick]:
    """Every stud-grid seat of ``b`` (same shape and yaw) whose centre lies within ``radius`` (world units)
    of its current x, y: the lattice steps are whole studs (1), the grid of the turned footprint."""
    base = lego_seat(b, library)
    r = int(math.floor(radius))
    out = []
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            if (dx or dy) and dx * dx + dy * dy <= radius * radius + 1e-9:
                out.append(base.moved(position=base.position + np.array([dx, dy, 0.0])))
    return out


def lego_shape_candidates(b: HypBrick, shapes: list[str], library: BrickLibrary, radius: float) -> list[HypBrick]:
    """``b`` as each of ``shapes`` (its own included) at each distinct quarter turn, on every stud-grid seat
    whose centre lies within ``radius`` studs of ``b``'s: a brick the network read as a 2x3 may be the 1x4
    beside it. ``b`` itself is left out."""
    out = []
    for name in shapes:
        for yaw in distinct_yaws([b.yaw, b.yaw + studs.QUARTER_TURN], library.shapes[name].symmetry):
            base = lego_seat(b.moved(shape=name, yaw=yaw), library)
            for c in (base, *lego_position_candidates(base, library, radius)):
                if np.linalg.norm(c.position[:2] - b.position[:2]) <= radius + 1e-9 and not (
                        name == b.shape and abs(wrap_angle(c.yaw - b.yaw)) < 1e-6 and np.allclose(c.position, b.position)):
                    out.append(c)
    return out


def seated(b: HypBrick, library: BrickLibrary) -> HypBrick:
    """``b`` on the stud grid for a LEGO library (:func:`lego_seat`), unchanged otherwise."""
    return lego_seat(b, library) if library.kind == "lego" else b


def start_brick(b: PredictedBrick, source: int, library: BrickLibrary) -> HypBrick:
    """The hypothesis brick the search starts from for the network's brick ``b``."""
    return seated(HypBrick(b.shape, b.texture, np.asarray(b.position, np.float64).copy(), float(b.yaw), source),
                  library)
