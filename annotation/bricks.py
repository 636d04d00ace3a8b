"""Annotated bricks and their geometry: the freedoms of a pose, nudges, rays through clicks, the
support graph, the build order.

The rules live in core_model (:mod:`core_model.studs` for the LEGO grid, :mod:`core_model.graph` for
support and order); this module only feeds them the annotation's bricks, so what the annotator sees is
what the generators and ``evaluate`` use. Units: world units (LEGO: studs horizontally, plates of 0.4
vertically), yaws in radians about z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from core_model.geometry import pixel_rays, quat_from_yaw, wrap_angle
from core_model.graph import MIN_OVERLAP, footprints, order_from_edges, overlap_depth, support_graph
from core_model.library import LEGO_PLATE_HEIGHT, BrickLibrary, Shape
from core_model.scene import Camera
from core_model.studs import snap_pose

from .errors import AnnotationError, finite_vector

#: |bottom_j - top_i| (world units) within which the annotation derives "j rests on i": twice
#: ``core_model.graph.CONTACT_TOL``, for bricks placed by hand and not snapped.
CONTACT_TOL = 0.1

#: nudge steps (translation in world units, yaw in radians) per library kind: (fine, coarse)
NUDGE = {
    "clevr": {"move": (0.02, 0.25), "yaw": (math.radians(1.0), math.radians(15.0))},
    "lego": {"move": (1.0, 2.0), "yaw": (math.pi / 2, math.pi / 2)},
}
NUDGE_AXES = ("x+", "x-", "y+", "y-", "z+", "z-", "yaw+", "yaw-")


@dataclass
class AnnotatedBrick:
    """One annotated brick: library shape and texture, body-centre position (3,) and yaw (radians)."""

    shape: str
    texture: str
    position: np.ndarray
    yaw: float

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) w, x, y, z."""
        return quat_from_yaw(self.yaw)

    def to_dict(self) -> dict:
        return {"shape": self.shape, "texture": self.texture,
                "position": [float(x) for x in self.position], "yaw": float(self.yaw)}

    @staticmethod
    def from_dict(d: dict) -> "AnnotatedBrick":
        return AnnotatedBrick(str(d["shape"]), str(d["texture"]), np.asarray(d["position"], float), float(d["yaw"]))


def project_pose(library: BrickLibrary, shape: Shape, position: np.ndarray, yaw: float) -> tuple[np.ndarray, float]:
    """A pose on the brick's freedoms: ((3,) centre, yaw wrapped to [-pi, pi)).

    CLEVR bricks translate freely and turn about z; LEGO bricks sit on the stud grid
    (:func:`core_model.studs.snap_pose`: centre on the grid, bottom on a plate layer, quarter-turn yaw).
    """
    if library.kind == "lego":
        return snap_pose(shape, position, yaw)
    return np.array(position, dtype=np.float64), float(wrap_angle(yaw))


def nudge_step(kind: str, axis: str, coarse: bool) -> tuple[np.ndarray, float]:
    """(delta (3,) world units, dyaw radians) of a keyboard nudge along ``axis`` (one of :data:`NUDGE_AXES`).

    Steps are :data:`NUDGE` of the library ``kind``; LEGO z moves by 1 or 3 plates (``LEGO_PLATE_HEIGHT``).
    """
    if axis not in NUDGE_AXES:
        raise AnnotationError(f"axis: expected one of {', '.join(NUDGE_AXES)}, got {axis!r}")
    steps = NUDGE[kind]
    sign = 1.0 if axis.endswith("+") else -1.0
    d = np.zeros(3)
    if axis.startswith("yaw"):
        return d, sign * steps["yaw"][int(coarse)]
    step = steps["move"][int(coarse)]
    if axis[0] == "z" and kind == "lego":
        step = LEGO_PLATE_HEIGHT * (3 if coarse else 1)
    d["xyz".index(axis[0])] = sign * step
    return d, 0.0


def click_rays(cameras: Sequence[Camera], clicks) -> tuple[np.ndarray, np.ndarray]:
    """World rays (origins (M, 3), unit directions (M, 3)) through clicked pixels (view index, u, v).

    Pixels (u, v) are OpenCV's, origin top-left, inside the photo; at least two different views.
    A bad click is an :class:`AnnotationError` naming ``clicks[n]`` and its field.
    """
    views, origins, dirs = set(), [], []
    for n, click in enumerate(clicks):
        if not isinstance(click, (tuple, list)) or len(click) != 3:
            raise AnnotationError(f"clicks[{n}]: expected (view, u, v), got {click!r}")
        k = click[0]
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < len(cameras):
            raise AnnotationError(f"clicks[{n}].view: no view {k!r} (the capture has {len(cameras)})")
        cam = cameras[k]
        uv = finite_vector(click[1:], 2, f"clicks[{n}].uv")
        if not (0 <= uv[0] <= cam.width and 0 <= uv[1] <= cam.height):
            raise AnnotationError(f"clicks[{n}].uv: pixel {uv.tolist()} outside the {cam.width}x{cam.height} photo")
        o, d = pixel_rays(cam.K, cam.world_from_camera, uv[None])
        origins.append(o[0])
        dirs.append(d[0])
        views.add(int(k))
    if len(views) < 2:
        raise AnnotationError("clicks: click the brick centre in at least two different photos")
    return np.array(origins), np.array(dirs)


def _arrays(bricks: Sequence[AnnotatedBrick], library: BrickLibrary):
    shapes = [library.shapes[b.shape] for b in bricks]
    pos = np.array([b.position for b in bricks], dtype=np.float64).reshape(-1, 3)
    size = np.array([s.size for s in shapes], dtype=np.float64).reshape(-1, 3)
    yaw = np.array([b.yaw for b in bricks], dtype=np.float64)
    return pos, size, yaw, [s.kind == "cylinder" for s in shapes]


def support_edges(bricks: Sequence[AnnotatedBrick], library: BrickLibrary) -> list[tuple[int, int]]:
    """Edges (i, j): brick j rests on brick i (:func:`core_model.graph.support_graph`, z tolerance :data:`CONTACT_TOL`)."""
    pos, size, yaw, rnd = _arrays(bricks, library)
    return support_graph(pos, size, yaw, round_=rnd, z_tol=CONTACT_TOL)


def support_height(bricks: Sequence[AnnotatedBrick], library: BrickLibrary, i: int) -> float:
    """z (world units) of the surface brick i would rest on: the highest top at or below its centre whose
    footprint overlaps its own (by ``core_model.graph.MIN_OVERLAP``), else the ground (0)."""
    pos, size, yaw, rnd = _arrays(bricks, library)
    polys = footprints(pos, size, yaw, rnd)
    best = 0.0
    for j in range(len(bricks)):
        top = pos[j, 2] + size[j, 2] / 2
        if j != i and best < top <= pos[i, 2] + 1e-6 and overlap_depth(polys[i], polys[j]) >= MIN_OVERLAP:
            best = float(top)
    return best


def build_order(bricks: Sequence[AnnotatedBrick], library: BrickLibrary, edges: Sequence[tuple[int, int]]) -> list[int]:
    """A valid order for ``edges``: topological, lower bottoms first (to 1e-4 units), then index."""
    bottoms = [round(float(b.position[2] - library.shapes[b.shape].height / 2), 4) for b in bricks]
    return order_from_edges(len(bricks), edges, bottoms)
