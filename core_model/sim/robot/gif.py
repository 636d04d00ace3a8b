"""An overview GIF of the robot cell: a fixed camera looking at the whole cell, every few control ticks."""

from __future__ import annotations

import numpy as np

from core_model.geometry import intrinsics, look_at
from core_model.scene import Camera


def overview_camera(width: int = 320, height: int = 240) -> Camera:
    """A camera above and behind-left of the Panda's base looking at the cell (units, OpenCV convention)."""
    return Camera(K=intrinsics(width, height, 60.0), world_from_camera=look_at(np.array([-14.0, -26.0, 30.0]),
                                                                                 np.array([10.0, -1.0, 0.0])),
                  width=width, height=height)


def overview_recorder(frames: list, every: int = 6, camera: Camera | None = None):
    """A cell frame callback appending an (H, W, 3) uint8 overview render to ``frames`` every ``every``-th
    control tick (60 ticks per simulated second: 10 frames per second by default)."""
    cam = camera or overview_camera()
    count = [0]

    def record(cell, phase: str) -> None:
        count[0] += 1
        if count[0] % every == 0:
            rgb, _ = cell.world.render_view(cam)
            frames.append(rgb)

    return record
