"""LEGO stud-grid rules: where a LEGO brick may sit. The one home of this rule; prediction, the
annotation tool and the synthetic bench scenes all snap through it (the physical seating of bricks in
the simulator is :mod:`core_model.sim.connections`).

Units (the LEGO library's): horizontally one stud pitch, vertically plate heights of
:data:`core_model.library.LEGO_PLATE_HEIGHT` (0.4). The grid is the one ``sample_scenes/lego.py``
builds on: stud cells are the unit squares [i, i + 1) between integer x, y, so stud centres lie at
half-integer coordinates. A brick whose footprint (after its yaw) is n studs long along an axis has its
centre

* on a stud centre (a half-integer coordinate) when n is odd, and
* on a cell corner (an integer coordinate) when n is even.

Yaws (radians, about z) are whole quarter turns; an odd number of quarter turns swaps the footprint's
x and y lengths. Bottoms lie on whole plate layers, never below the ground (z = 0). Ties round to the
even neighbour (Python's ``round``), which is what every snapping call site has always done.

    from core_model.studs import snap_pose
    position, yaw = snap_pose(library.shapes["brick_2x4"], [0.3, 0.2, 5.0], 0.3)
    # -> (array([0., 0., 5.]), 0.0): centre on a cell corner, bottom on plate layer 11 (z = 4.4)
    position, yaw = snap_pose(library.shapes["brick_2x3"], [0.3, 0.2, 5.3], 1.4)
    # -> (array([0.5, 0., 5.4]), pi / 2): turned, 3 studs along x (odd: on a stud centre)
"""

from __future__ import annotations

import math

import numpy as np

from .geometry import wrap_angle
from .library import LEGO_PLATE_HEIGHT, Shape

QUARTER_TURN = math.pi / 2  # radians


def quarter_turns(yaw: float) -> int:
    """The whole number of quarter turns (90 degrees) nearest to ``yaw`` (radians); not wrapped."""
    return int(round(float(yaw) / QUARTER_TURN))


def snap_yaw(yaw: float) -> float:
    """``yaw`` (radians) to the nearest multiple of 90 degrees, wrapped to [-pi, pi)."""
    return float(wrap_angle(quarter_turns(yaw) * QUARTER_TURN))


def turned_footprint(shape: Shape, yaw: float) -> tuple[int, int]:
    """(nx, ny): the studs along world x and y of ``shape`` turned by ``yaw`` (radians, snapped to quarter turns)."""
    nx, ny = (int(round(e)) for e in shape.footprint)
    return (ny, nx) if quarter_turns(yaw) % 2 else (nx, ny)


def snap_z(z: float, height: float) -> float:
    """Centre z (world units) of a brick ``height`` tall whose centre was at ``z``: its bottom on the
    nearest plate layer (a multiple of ``LEGO_PLATE_HEIGHT``), never below the ground."""
    layer = max(0, round((float(z) - height / 2) / LEGO_PLATE_HEIGHT))
    return layer * LEGO_PLATE_HEIGHT + height / 2


def snap_position(shape: Shape, position, yaw: float) -> np.ndarray:
    """(3,) float64 copy of the centre ``position`` on the stud grid for ``shape`` turned by ``yaw`` (radians):
    x, y on stud centres (odd footprint length) or cell corners (even), z by :func:`snap_z`."""
    out = np.array(position, dtype=np.float64).reshape(3)
    for axis, n_studs in enumerate(turned_footprint(shape, yaw)):
        off = 0.5 if n_studs % 2 else 0.0
        out[axis] = round(out[axis] - off) + off
    out[2] = snap_z(out[2], shape.height)
    return out


def snap_pose(shape: Shape, position, yaw: float) -> tuple[np.ndarray, float]:
    """A free pose projected onto the grid: ((3,) centre, yaw in radians wrapped to [-pi, pi))."""
    yaw = snap_yaw(yaw)
    return snap_position(shape, position, yaw), yaw
