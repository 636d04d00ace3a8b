"""Masks, depth and observations of placed bricks: the render half of render-and-compare.

The renderer is a small interface, ``render(cameras, bricks) -> RenderResult``, so that the brick world
of :mod:`core_model.sim.world` and the light mesh renderer below are interchangeable::

    from core_model.sim.render import default_renderer, observations
    res = default_renderer("clevr").render(scene.cameras, bricks)   # bricks: .shape .texture .position .quaternion
    res.masks[k]        # (H, W) int32, brick index + 1, 0 = background (visible, modal)
    obs = observations(scene.cameras, bricks, library, renderer)   # keypoints, visible pixels / fraction

Keypoints, visible pixels and visible fractions are measured by the generators' own function
(:func:`core_model.sim.visibility.visibility`), so a real test set and a synthetic one are comparable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np
import pybullet as pb

from core_model.geometry import quat_to_matrix, quat_xyzw
from core_model.library import BrickLibrary, load_library
from core_model.scene import Camera

from .visibility import silhouette_area, visibility
from .world import BrickWorld, gl_matrices

NEAR, FAR = 0.05, 500.0


class PlacedBrick(Protocol):
    shape: str
    texture: str
    position: np.ndarray  # (3,) world, body centre
    quaternion: np.ndarray  # (4,) w, x, y, z


@dataclass
class RenderResult:
    """Per view k: ``masks[k]`` (H, W) int32 brick index + 1; ``depth[k]`` (H, W) float32 world units
    along the optical axis (inf = background); ``rgb[k]`` (H, W, 3) uint8 flat-shaded colours."""

    masks: list[np.ndarray]
    depth: list[np.ndarray]
    rgb: list[np.ndarray]


class Renderer(Protocol):
    def render(self, cameras: Sequence[Camera], bricks: Sequence[PlacedBrick]) -> RenderResult: ...


#: Where an unused body waits: beyond the far plane (x, y, z, qx, qy, qz, qw).
_PARKED = (1e7, 1e7, 1e7, 0.0, 0.0, 0.0, 1.0)


class PyBulletRenderer:
    """Renders library meshes with PyBullet's TinyRenderer in its own DIRECT client.

    Uses the camera conversion of :func:`core_model.sim.world.gl_matrices`, so its masks agree pixel for
    pixel with the generators' (``BrickWorld.render``); unlike ``BrickWorld`` it also returns depth.

    Bodies are cached per (shape, texture) and moved between calls, so repeated renders of a scene
    being annotated only pay for ``getCameraImage``.
    """

    def __init__(self, library: BrickLibrary | str):
        from pybullet_utils.bullet_client import BulletClient

        self.library = load_library(library) if isinstance(library, str) else library
        self._pb = pb
        self._client = BulletClient(connection_mode=pb.DIRECT)
        self._visuals: dict[tuple[str, str], int] = {}
        self._pool: dict[tuple[str, str], list[int]] = {}
        self._poses: dict[int, tuple[float, ...]] = {}  # body -> the pose last set (x, y, z, qx, qy, qz, qw)

    def _visual(self, shape: str, texture: str) -> int:
        key = (shape, texture)
        if key not in self._visuals:
            mesh = self.library.shapes[shape].mesh
            rgba = [*self.library.textures[texture].color, 1.0]
            self._visuals[key] = self._client.createVisualShape(
                self._pb.GEOM_MESH, vertices=np.asarray(mesh.vertices).tolist(),
                indices=np.asarray(mesh.faces).reshape(-1).tolist(), rgbaColor=rgba)
        return self._visuals[key]

    def _bodies(self, bricks: Sequence[PlacedBrick]) -> list[int]:
        used: dict[tuple[str, str], int] = {}
        ids = []
        for b in bricks:
            key = (b.shape, b.texture)
            pool = self._pool.setdefault(key, [])
            n = used.get(key, 0)
            if n >= len(pool):
                pool.append(self._client.createMultiBody(baseMass=0, baseVisualShapeIndex=self._visual(*key)))
            used[key] = n + 1
            body = pool[n]
            pose = (*np.asarray(b.position, float).tolist(), *quat_xyzw(np.asarray(b.quaternion, float)))
            if self._poses.get(body) != pose:  # a body already where it must be is not moved
                self._client.resetBasePositionAndOrientation(body, list(pose[:3]), list(pose[3:]))
                self._poses[body] = pose
            ids.append(body)
        for key, pool in self._pool.items():  # park unused bodies beyond the far plane
            for body in pool[used.get(key, 0):]:
                if self._poses.get(body) != _PARKED:
                    self._client.resetBasePositionAndOrientation(body, list(_PARKED[:3]), list(_PARKED[3:]))
                    self._poses[body] = _PARKED
        return ids

    def render(self, cameras: Sequence[Camera], bricks: Sequence[PlacedBrick]) -> RenderResult:
        ids = self._bodies(bricks)
        lookup = np.zeros(max(ids, default=0) + 2, np.int32)  # body id -> brick index + 1
        lookup[ids] = np.arange(1, len(ids) + 1, dtype=np.int32)
        masks, depths, rgbs = [], [], []
        for cam in cameras:
            view, proj = gl_matrices(cam.K, cam.world_from_camera, cam.width, cam.height, NEAR, FAR)
            w, h, rgba, zbuf, seg = self._client.getCameraImage(
                cam.width, cam.height, viewMatrix=view, projectionMatrix=proj,
                renderer=self._pb.ER_TINY_RENDERER, lightDirection=[0.3, 0.4, 1.0], shadow=0)
            seg = np.asarray(seg, dtype=np.int64).reshape(h, w)
            body = seg & ((1 << 24) - 1)
            mask = np.where((seg >= 0) & (body < len(lookup)), lookup[np.minimum(body, len(lookup) - 1)], 0).astype(np.int32)
            z = np.asarray(zbuf, dtype=np.float64).reshape(h, w)
            depth = (FAR * NEAR / (FAR - (FAR - NEAR) * z)).astype(np.float32)
            depth[mask == 0] = np.inf
            masks.append(mask)
            depths.append(depth)
            rgbs.append(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy())
        return RenderResult(masks, depths, rgbs)

    def close(self) -> None:
        try:
            self._client.disconnect()
        except Exception:  # noqa: BLE001 - already gone
            pass


class BrickWorldRenderer:
    """The generators' own renderer (:class:`core_model.sim.world.BrickWorld`, ground included), so exported
    masks are made exactly as synthetic ones; depth comes from a :class:`PyBulletRenderer`."""

    def __init__(self, library: BrickLibrary | str):
        self.library = load_library(library) if isinstance(library, str) else library
        self.world = BrickWorld(self.library)
        self._depth: PyBulletRenderer | None = None

    def render(self, cameras: Sequence[Camera], bricks: Sequence[PlacedBrick]) -> RenderResult:
        w = self.world
        for h in list(w.handles):
            w.remove(h)
        for b in bricks:
            w.add_brick(self.library.shapes[b.shape], self.library.textures[b.texture],
                        np.asarray(b.position, float), np.asarray(b.quaternion, float), fixed=True)
        rgb, masks = w.render(list(cameras))
        if self._depth is None:
            self._depth = PyBulletRenderer(self.library)
        depth = self._depth.render(cameras, bricks).depth
        return RenderResult([m.astype(np.int32) for m in masks], depth, rgb)

    def close(self) -> None:
        self.world.close()
        if self._depth is not None:
            self._depth.close()


def default_renderer(library: BrickLibrary | str) -> Renderer:
    """The renderer used by the annotation tool: the generators' ``BrickWorld``."""
    return BrickWorldRenderer(library)


# ----------------------------------------------------------------------------- observations


def world_vertices(brick: PlacedBrick, library: BrickLibrary) -> np.ndarray:
    """(V, 3) library mesh vertices of a placed brick, world frame."""
    R = quat_to_matrix(np.asarray(brick.quaternion, float))
    return np.asarray(library.shapes[brick.shape].mesh.vertices) @ R.T + np.asarray(brick.position, float)


@dataclass
class Observations:
    """Per brick i and view k: ``keypoints`` (N, K, 2) pixels, ``visible_pixels`` (N, K),
    ``visible_fraction`` (N, K) in [0, 1]; ``masks`` per view (H, W) int32 index + 1."""

    keypoints: np.ndarray
    visible_pixels: np.ndarray
    visible_fraction: np.ndarray
    masks: list[np.ndarray]


def observations(cameras: Sequence[Camera], bricks: Sequence[PlacedBrick], library: BrickLibrary,
                 renderer: Renderer, masks: list[np.ndarray] | None = None) -> Observations:
    """Keypoints (projected centres), modal masks and visible fractions of ``bricks`` in every view.

    ``masks`` (e.g. refined by GrabCut) replaces the rendered ones when given.
    """
    n, k = len(bricks), len(cameras)
    if masks is None:
        masks = renderer.render(cameras, bricks).masks if n else [np.zeros((c.height, c.width), np.int32) for c in cameras]
    kps = np.array([[cam.project(np.asarray(b.position, float))[0, :2] for cam in cameras] for b in bricks]
                   ).reshape(n, k, 2)
    if isinstance(renderer, BrickWorldRenderer) and n:
        renderer.render(cameras[:0], bricks)  # the world holds exactly these bricks
        vis, frac = visibility(renderer.world, list(cameras), masks)
        return Observations(kps, vis, frac, list(masks))
    vis = np.zeros((n, k), np.int64)
    frac = np.zeros((n, k))
    for i, b in enumerate(bricks):
        verts = world_vertices(b, library)
        for j, cam in enumerate(cameras):
            vis[i, j] = int(np.count_nonzero(masks[j] == i + 1))
            if vis[i, j]:
                frac[i, j] = min(1.0, vis[i, j] / max(silhouette_area(verts, cam), 1.0))
    return Observations(kps, vis, frac, list(masks))
