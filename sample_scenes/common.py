"""What both generators share: per-scene random generators, and turning a brick world into a Scene."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from core_model.geometry import quat_from_yaw
from core_model.scene import Brick, Camera, Scene

from .cameras import sample_cameras
from core_model.sim.visibility import visibility
from core_model.sim.world import BrickWorld


def scene_rng(dataset_seed: int, index: int) -> np.random.Generator:
    """The random generator of scene ``index``: depends only on (dataset seed, scene index)."""
    return np.random.default_rng(np.random.SeedSequence([int(dataset_seed), int(index), 0x5CE7E]))


@dataclass
class Rendered:
    """A generated scene before it is written: the Scene plus its (H, W, 3) images and (H, W) masks."""

    scene: Scene
    images: list[np.ndarray]
    masks: list[np.ndarray]
    timings: dict


def model_target(world: BrickWorld) -> np.ndarray:
    """(3,) centre of the bounding box of all bricks (what the cameras look at)."""
    verts = np.concatenate([world.world_vertices(i) for i in range(len(world))]) if len(world) else np.zeros((1, 3))
    lo, hi = verts.min(0), verts.max(0)
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (0.0 + hi[2]) / 2])


def finish_scene(world: BrickWorld, rng: np.random.Generator, *, yaws: list[float], edges: list[tuple[int, int]],
                 order: list[int], library: str, views: int, image_size: int, fov_deg: float,
                 source: dict) -> Rendered:
    """Sample the cameras, render, measure visibility and build the :class:`Scene` of ``world``'s bricks.

    ``yaws`` (N,) radians: each brick's stored pose is its simulated position with the yaw-only quaternion.
    """
    import time

    cams: list[Camera] = sample_cameras(rng, views=views, image_size=image_size, fov_deg=fov_deg,
                                        target=model_target(world))
    t0 = time.perf_counter()
    images, masks = world.render(cams)
    t1 = time.perf_counter()
    pixels, frac = visibility(world, cams, masks)
    positions, _ = world.poses()
    bricks = []
    for i in range(len(world)):
        kp = np.stack([c.project(positions[i])[0, :2] for c in cams])
        bricks.append(Brick(shape=world.shape_of(i).name, texture=world.texture_of(i).name,
                            position=positions[i].copy(), quaternion=quat_from_yaw(yaws[i]), yaw=float(yaws[i]),
                            keypoints=kp, visible_pixels=pixels[i], visible_fraction=frac[i]))
    scene = Scene(library=library, cameras=cams, bricks=bricks, edges=[(int(i), int(j)) for i, j in edges],
                  order=list(order), source=source)
    return Rendered(scene, images, [m.astype(np.uint8) for m in masks],
                    {"render": t1 - t0, "visibility": time.perf_counter() - t1})


def params_dict(params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(params).items()}
