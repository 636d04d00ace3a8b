"""Ray casting of one convex piece or one triangle soup per box of pixels: the inner loop of :mod:`.raster`.

A convex piece is the intersection of half-spaces ``n . x <= e`` (camera frame). The ray through the pixel
centre ``(u, v)`` is ``t Kinv [u, v, 1]``, t the depth along the optical axis; it enters the piece at the
largest of ``e / (n . r)`` over the planes facing the camera (``n . r < 0``) and leaves at the smallest over
the others, so one array operation over (pieces, planes, rows, columns) gives each pixel's entry depth and the
face it enters through. The planes lie on the second axis so that the reductions over them run elementwise
over contiguous rows (a reduction over a last axis of 6 planes costs about four times more). Float32 from
the plane coefficients on: depths of a few world units, about 1e-6 of relative error.
"""

from __future__ import annotations

import numpy as np

from .. import gl

NEAR = 0.05
"""Nearest depth rendered, world units (as :data:`core_model.sim.render.NEAR`)."""
LIGHT_DIRECTION = np.asarray(gl.LIGHT_DIRECTION) / np.linalg.norm(gl.LIGHT_DIRECTION)
"""Unit direction towards the light, world frame: the brick world's default light."""
AMBIENT, DIFFUSE = gl.LIGHT_AMBIENT, gl.LIGHT_DIFFUSE
"""Shade = min(1, AMBIENT + DIFFUSE * max(0, n . light)), n the outward normal: the brick world's TinyRenderer
lighting (its photos and these colours differ by a median of 1 grey level on the bundled samples)."""


def _shade(normals_world: np.ndarray) -> np.ndarray:
    """Lambert factor of world-frame outward unit normals (..., 3) under :data:`LIGHT_DIRECTION`."""
    return np.minimum(1.0, AMBIENT + DIFFUSE * np.maximum(normals_world @ LIGHT_DIRECTION, 0.0)).astype(np.float32)


def _cast_convex(n: np.ndarray, e: np.ndarray, Kinv: np.ndarray, shade: np.ndarray | None, boxes: np.ndarray,
                 pairs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Entry depth (P, H, W) (inf = miss) and face shade (P, H, W) of the rays through the pixels of each
    piece's box ``boxes[p] = (y0, y1, x0, x1)`` (padded to the largest, H x W); piece p is the half-spaces
    ``n[p] . x <= e[p]`` ((P, F, 3), (P, F), camera frame) seen through ``Kinv[p]`` (P, 3, 3), its faces
    shaded ``shade[p]`` (P, F). ``shade=None``: the depth only (None for the shade), by slabs where the
    pieces' planes pair up so (``pairs``, :func:`slab_pairs`: about half the work, the same depths)."""
    if shade is None and pairs is not None:
        return _cast_slabs(n, e, Kinv, boxes, pairs), None
    coef = (n @ Kinv).astype(np.float32)  # n . (Kinv [u, v, 1]) = coef . [u, v, 1]
    P = len(coef)
    H, W = int((boxes[:, 1] - boxes[:, 0]).max()), int((boxes[:, 3] - boxes[:, 2]).max())
    u = (boxes[:, 2:3] + np.arange(W) + 0.5).astype(np.float32)  # (P, W)
    v = (boxes[:, 0:1] + np.arange(H) + 0.5).astype(np.float32)  # (P, H)
    den = u[:, None, None, :] * coef[:, :, 0, None, None] + v[:, None, :, None] * coef[:, :, 1, None, None]
    den += coef[:, :, 2, None, None]  # (P, F, H, W)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = e.astype(np.float32)[:, :, None, None] / den
    # den < 0: the ray enters the half-space there; den > 0: leaves it; den == 0 (parallel; +0.0, a sum of
    # products that cancel): the camera's side decides, e / 0 = -inf (outside: never inside) or +inf (inside:
    # no bound); NaN: no bound
    lower = np.where(den < 0, bound, -np.inf)
    np.copyto(bound, np.inf, where=~(den >= 0))  # bound now holds the upper bounds
    t_in = np.maximum(lower.max(axis=1), NEAR)
    depth = np.where(t_in <= bound.min(axis=1), t_in, np.inf)
    if shade is None:
        return depth, None
    face = lower.argmax(axis=1)  # (P, H, W): the first plane of the largest lower bound
    return depth, np.take_along_axis(shade, face.reshape(P, -1), 1).reshape(face.shape)


def slab_pairs(normals: np.ndarray, offsets: np.ndarray) -> np.ndarray | None:
    """(F/2, 2) plane indices (a, b) that pair every plane of every piece ``normals`` (S, F, 3),
    ``offsets`` (S, F) with the one whose normal is exactly its negation, the two bounding a slab of positive
    thickness (``e_a + e_b > 0``): a box's six planes, an even prism's; None where the planes do not pair up so.
    """
    S, F = offsets.shape
    if F % 2:
        return None
    pairs, used = [], set()
    for a in range(F):
        if a in used:
            continue
        b = next((b for b in range(a + 1, F) if b not in used and np.array_equal(normals[:, b], -normals[:, a])), None)
        if b is None or not np.all(offsets[:, a] + offsets[:, b] > 1e-9):
            return None
        pairs.append((a, b))
        used.update((a, b))
    return np.array(pairs, dtype=np.intp)


def _cast_slabs(n: np.ndarray, e: np.ndarray, Kinv: np.ndarray, boxes: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """:func:`_cast_convex`'s depth (``shade=None``) for pieces whose planes pair into slabs (:func:`slab_pairs`),
    with the same values: plane b's denominator is exactly minus plane a's (``n_b = -n_a``), so each pair needs
    one and, where it is not zero, the entry and exit bounds are the smaller and the larger of ``e_a / den``
    and ``-e_b / den`` (the slab has positive thickness; rounding keeps the order). Where ``den`` is zero (a ray
    along the slab) the two are infinities: -inf and +inf inside the slab (no bound), both -inf or both +inf
    outside (no hit), NaN on a plane (no hit), as :func:`_cast_convex` has it."""
    ia, ib = pairs[:, 0], pairs[:, 1]
    coef = (n[:, ia] @ Kinv).astype(np.float32)  # (P, F/2, 3)
    P = len(coef)
    H, W = int((boxes[:, 1] - boxes[:, 0]).max()), int((boxes[:, 3] - boxes[:, 2]).max())
    u = (boxes[:, 2:3] + np.arange(W) + 0.5).astype(np.float32)
    v = (boxes[:, 0:1] + np.arange(H) + 0.5).astype(np.float32)
    den = u[:, None, None, :] * coef[:, :, 0, None, None] + v[:, None, :, None] * coef[:, :, 1, None, None]
    den += coef[:, :, 2, None, None]  # (P, F/2, H, W)
    e = e.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = e[:, ia, None, None] / den
        b = e[:, ib, None, None] / -den
    lower, upper = np.minimum(a, b), np.maximum(a, b)
    t_in = np.maximum(lower.max(axis=1), NEAR)
    return np.where(t_in <= upper.min(axis=1), t_in, np.inf)


def _cast_mesh(tri: np.ndarray, tri_world: np.ndarray, Kinv: np.ndarray, box: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_cast_convex` for one triangle soup, ``tri`` (T, 3, 3) in the camera frame (``tri_world``
    in the world frame, for the shading), in one box: nearest ray/triangle hit (Moller-Trumbore).
    Returns (1, h, w) arrays."""
    y0, y1, x0, x1 = (int(b) for b in box)
    vv, uu = np.mgrid[y0:y1, x0:x1]
    rays = np.stack([uu.ravel() + 0.5, vv.ravel() + 0.5, np.ones(uu.size)], axis=1) @ Kinv.T
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(rays[:, None, :], e2[None])  # (P, T, 3)
    det = np.einsum("ptk,tk->pt", p, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        bu = np.einsum("ptk,tk->pt", p, -a) * inv
        q = np.cross(-a, e1)  # (T, 3)
        bv = np.einsum("pk,tk->pt", rays, q) * inv
        tt = np.einsum("tk,tk->t", e2, q)[None] * inv
    hit = (np.abs(det) > 1e-12) & (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (tt >= NEAR)
    tt = np.where(hit, tt, np.inf)
    face = tt.argmin(axis=1)
    normals = np.cross(tri_world[:, 1] - tri_world[:, 0], tri_world[:, 2] - tri_world[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    shape = (1, y1 - y0, x1 - x0)
    return tt[np.arange(len(rays)), face].reshape(shape), _shade(normals)[face].reshape(shape)
