"""Display colours: one colour per brick index, and the flat colour that stands for a texture.

Every view of a scene (the inspector's 3D scene, masks and DAG, the rerun export, the annotation tool's
render-and-compare overlay) colours brick i with ``brick_colors(n)[i]``, so brick i looks the same
everywhere. Colours are uint8 RGB, 0..255::

    from core_model.palette import brick_colors, texture_rgb
    colors = brick_colors(len(pred.bricks))      # (B, 3) uint8
    rgb = texture_rgb(library, "red")            # (r, g, b) ints, the texture's mean colour
"""

from __future__ import annotations

import colorsys
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from core_model.library import BrickLibrary

UNKNOWN_TEXTURE_RGB = (128, 128, 128)
"""The grey drawn for a texture name the library does not have."""

_HUE0 = 0.1
_GOLDEN = 0.618034
_SATURATION = 0.75
_VALUE = 0.95


def brick_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 well-separated colours, row i for brick index i.

    Hue ``(0.1 + 0.618034 i) mod 1`` (golden-ratio steps, so neighbours differ and the first colours
    stay apart for any n), saturation 0.75, value 0.95. Row i does not depend on n.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rows = [colorsys.hsv_to_rgb((_HUE0 + i * _GOLDEN) % 1.0, _SATURATION, _VALUE) for i in range(n)]
    return np.array([[int(255 * c) for c in rgb] for rgb in rows], dtype=np.uint8).reshape(n, 3)


def texture_rgb(library: BrickLibrary, texture: str) -> tuple[int, int, int]:
    """The texture's flat colour (its ``color``, floats in [0, 1]) as uint8 RGB ints.

    A name the library does not hold gives :data:`UNKNOWN_TEXTURE_RGB` (a prediction may name one).
    """
    tex = library.textures.get(texture)
    if tex is None:
        return UNKNOWN_TEXTURE_RGB
    return tuple(int(255 * c) for c in tex.color)
