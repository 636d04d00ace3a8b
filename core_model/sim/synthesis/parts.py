"""The shapes of a library cut into what :mod:`.raster` casts: convex pieces as their planes (grouped so that a
LEGO brick's studs are cast in one array operation), and the pieces that are not convex as triangle soups.
Kept for the process per shape (:func:`shape_parts`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core_model.library import Shape

from .cast import slab_pairs

_PLANE_DECIMALS = 7


@dataclass(frozen=True)
class _Part:
    """Convex pieces of a shape with the same numbers of planes and vertices, brick frame, stacked:
    ``vertices`` (S, V, 3), ``normals`` (S, F, 3) and ``offsets`` (S, F) of the half-spaces
    ``n . x <= e``; ``triangles`` None. A piece that is not convex: S = 1, ``triangles`` (T, 3, 3).
    ``pairs``: the planes' :func:`.cast.slab_pairs` (None: they do not pair up, or not convex)."""

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    triangles: np.ndarray | None
    pairs: np.ndarray | None = None


_PARTS: dict[int, tuple[Shape, list[_Part]]] = {}  # id(shape) -> (the shape, kept: its id is not reused; parts)


def shape_parts(shape: Shape) -> list[_Part]:
    """:func:`_parts` of ``shape``, kept for the process (splitting a LEGO mesh into its studs takes tens of
    milliseconds; every search's scorer has a rasterizer of its own)."""
    hit = _PARTS.get(id(shape))
    if hit is None or hit[0] is not shape:
        if len(_PARTS) > 512:
            _PARTS.clear()
        hit = _PARTS[id(shape)] = (shape, _parts(shape))
    return hit[1]


def _parts(shape: Shape) -> list[_Part]:
    """The shape's mesh split into connected pieces; convex ones as their planes (coplanar faces merged),
    grouped so that a LEGO brick's studs are cast in one array operation."""
    groups: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray]]] = {}
    parts = []
    for piece in shape.mesh.split(only_watertight=False):
        verts = np.asarray(piece.vertices, dtype=np.float64)
        normals = np.asarray(piece.face_normals, dtype=np.float64)
        offsets = np.einsum("ij,ij->i", normals, verts[piece.faces[:, 0]])
        planes = np.unique(np.round(np.column_stack([normals, offsets]), _PLANE_DECIMALS), axis=0)
        if (verts @ planes[:, :3].T - planes[:, 3]).max() <= 1e-6:  # every vertex inside every face plane
            groups.setdefault((len(verts), len(planes)), []).append((verts, planes))
        else:
            parts.append(_Part(verts[None], normals[None], offsets[None], verts[piece.faces]))
    for members in groups.values():
        planes = np.stack([m[1] for m in members])
        normals, offsets = planes[..., :3], planes[..., 3]
        parts.append(_Part(np.stack([m[0] for m in members]), normals, offsets, None, slab_pairs(normals, offsets)))
    return parts
