"""LEGO-Assembly: a base brick, then random bricks at random feasible stud-grid poses.

Validity (after MEPNet's ``add_brick`` checks: on the grid, connected, collision-free), in an occupancy grid
of cells one stud wide and one plate (0.4) high; cell (i, j, k) spans x in [i, i+1), y in [j, j+1),
z in [0.4 k, 0.4 (k+1)):

* grid: the brick's footprint covers whole cells and its bottom lies on a plate level k0 >= 0;
* yaw in {0, 90, 180, 270} degrees (a 90 degree turn swaps the footprint's sides);
* connection: at least one cell of its bottom layer lies right above a cell of an earlier brick (a stud
  of that brick plugs into it); bricks are only ever added on top, so the placement order is an assembly
  order;
* no overlap: none of its cells is occupied;
* it stays inside [-extent, extent]^2 horizontally and below ``max_level`` plates.

Edge [i, j] (brick j rests on brick i) when a bottom cell of j lies right above a cell of i.
No physics is needed; the bricks are rendered through :class:`BrickWorld` as fixed bodies.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from core_model.geometry import quat_from_yaw
from core_model.library import LEGO_PLATE_HEIGHT, BrickLibrary, load_library

from .common import Rendered, finish_scene, params_dict
from core_model.sim.world import BrickWorld


@dataclass
class LegoParams:
    min_bricks: int = 5
    """Fewest bricks in a scene (the target count is uniform in [min_bricks, max_bricks]; a scene whose area
    (``extent``, ``max_level``) has no room left stops short of it; ``generate`` counts such scenes)."""
    max_bricks: int = 10
    """Most bricks in a scene."""
    extent: int = 8
    """Bricks stay inside [-extent, extent]^2 studs."""
    max_level: int = 40
    """Bricks stay below this many plates."""
    height_bias: float = -0.5
    """Feasible poses are drawn with weight exp(height_bias * level / 3): > 0 favours tall models."""
    views: int = 4
    image_size: int = 224
    fov_deg: float = 50.0


@dataclass(frozen=True)
class Placement:
    """A brick on the grid: footprint (a, b) studs after yaw, lowest cell (i0, j0), level k0, plates h."""

    i0: int
    j0: int
    k0: int
    a: int
    b: int
    h: int
    quarter_turns: int

    def cells(self) -> list[tuple[int, int, int]]:
        return [(i, j, k) for i in range(self.i0, self.i0 + self.a) for j in range(self.j0, self.j0 + self.b)
                for k in range(self.k0, self.k0 + self.h)]

    def bottom(self) -> list[tuple[int, int]]:
        return [(i, j) for i in range(self.i0, self.i0 + self.a) for j in range(self.j0, self.j0 + self.b)]

    @property
    def centre(self) -> np.ndarray:
        return np.array([self.i0 + self.a / 2, self.j0 + self.b / 2, (self.k0 + self.h / 2) * LEGO_PLATE_HEIGHT])

    @property
    def yaw(self) -> float:
        return float((self.quarter_turns * math.pi / 2 + math.pi) % (2 * math.pi) - math.pi)


def placement(shape, i0: int, j0: int, k0: int, quarter_turns: int) -> Placement:
    nx, ny = (int(s) for s in shape.params["studs"])
    a, b = (nx, ny) if quarter_turns % 2 == 0 else (ny, nx)
    return Placement(i0, j0, k0, a, b, int(shape.params["plates"]), quarter_turns % 4)


class Grid:
    """Occupancy grid: cell (i, j, k) -> brick index."""

    def __init__(self):
        self.cells: dict[tuple[int, int, int], int] = {}

    def free(self, pl: Placement) -> bool:
        return not any(c in self.cells for c in pl.cells())

    def add(self, pl: Placement, index: int) -> None:
        for c in pl.cells():
            self.cells[c] = index

    def supports(self, pl: Placement) -> list[int]:
        """Indices of the bricks right under ``pl``'s bottom layer (those it is plugged onto)."""
        if pl.k0 == 0:
            return []
        return sorted({self.cells[(i, j, pl.k0 - 1)] for i, j in pl.bottom() if (i, j, pl.k0 - 1) in self.cells})

    def feasible(self, shape, extent: int, max_level: int) -> list[Placement]:
        """Every valid placement of ``shape`` on top of the model (all yaws, all stud offsets)."""
        tops = [(i, j, k) for (i, j, k) in self.cells if (i, j, k + 1) not in self.cells]
        out = set()
        for turns in range(4):
            ref = placement(shape, 0, 0, 0, turns)
            for i, j, k in tops:
                for di in range(ref.a):
                    for dj in range(ref.b):
                        pl = placement(shape, i - di, j - dj, k + 1, turns)
                        if (pl.i0 < -extent or pl.i0 + pl.a > extent or pl.j0 < -extent or pl.j0 + pl.b > extent
                                or pl.k0 + pl.h > max_level):
                            continue
                        out.add(pl)
        return sorted((pl for pl in out if self.free(pl)),
                      key=lambda p: (p.k0, p.i0, p.j0, p.quarter_turns))


def generate_lego_scene(rng: np.random.Generator, params: LegoParams | None = None, *, world: BrickWorld | None = None,
                        library: BrickLibrary | None = None, source: dict | None = None) -> Rendered:
    """One LEGO-Assembly scene from ``rng``. A given ``world`` is reset first and reused."""
    p = params or LegoParams()
    lib = library or load_library("lego")
    shapes, textures = list(lib.shapes.values()), list(lib.textures.values())
    t0 = time.perf_counter()
    target = int(rng.integers(p.min_bricks, p.max_bricks + 1))
    grid = Grid()
    bricks: list[tuple] = []  # (shape, texture, placement)
    edges: list[tuple[int, int]] = []
    base = shapes[rng.integers(len(shapes))]
    turns = int(rng.integers(4))
    ref = placement(base, 0, 0, 0, turns)
    pl = placement(base, -(ref.a // 2), -(ref.b // 2), 0, turns)
    grid.add(pl, 0)
    bricks.append((base, textures[rng.integers(len(textures))], pl))
    failures = 0
    while len(bricks) < target and failures < 20:
        shape = shapes[rng.integers(len(shapes))]
        texture = textures[rng.integers(len(textures))]
        options = grid.feasible(shape, p.extent, p.max_level)
        if not options:
            failures += 1
            continue
        w = np.exp(p.height_bias * np.array([o.k0 for o in options]) / 3.0)
        pl = options[rng.choice(len(options), p=w / w.sum())]
        idx = len(bricks)
        edges += [(s, idx) for s in grid.supports(pl)]
        grid.add(pl, idx)
        bricks.append((shape, texture, pl))
    t_layout = time.perf_counter() - t0

    own = world is None
    if world is None:
        world = BrickWorld(lib)
    world.reset()
    try:
        for shape, texture, pl in bricks:
            world.add_brick(shape, texture, pl.centre, quat_from_yaw(pl.yaw), fixed=True)
        src = {"generator": "lego-assembly", **(source or {}), "parameters": params_dict(p)}
        out = finish_scene(world, rng, yaws=[pl.yaw for _, _, pl in bricks], edges=edges,
                           order=list(range(len(bricks))), library="lego", views=p.views, image_size=p.image_size,
                           fov_deg=p.fov_deg, source=src)
        for b, (_, _, pl) in zip(out.scene.bricks, bricks):
            b.extra["grid"] = [pl.i0, pl.j0, pl.k0, pl.quarter_turns]
        out.timings["physics"] = t_layout
        return out
    finally:
        if own:
            world.close()
