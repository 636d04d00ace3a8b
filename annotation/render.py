"""Render-and-compare overlays and mask refinement for annotation.

The rendering itself (masks, depth, keypoints and visible fractions of placed bricks) is the simulator's:
:mod:`core_model.sim.render`. Here: GrabCut refinement of a rendered mask on the photo, and the overlay
image a user compares with the photo::

    from annotation.render import overlay, refine_masks_grabcut
"""

from __future__ import annotations

import numpy as np

from core_model.palette import brick_colors


def refine_masks_grabcut(photo: np.ndarray, mask: np.ndarray, *, band: int = 4, iterations: int = 3) -> np.ndarray:
    """Refine a rendered instance mask (H, W, index + 1) on the photo (H, W, 3 uint8) with GrabCut.

    For each brick, pixels deeper than ``band`` px inside its rendered silhouette are sure
    foreground, a ``band`` px ring either side of the outline is left to GrabCut, the rest is
    background. Returns the refined (H, W) int32 mask; where bricks compete, the rendered label wins.
    """
    import cv2

    out = np.zeros_like(mask, dtype=np.int32)
    bgr = cv2.cvtColor(np.ascontiguousarray(photo[..., :3]), cv2.COLOR_RGB2BGR)
    kernel = np.ones((2 * band + 1, 2 * band + 1), np.uint8)
    for idx in np.unique(mask):
        if idx == 0:
            continue
        m = (mask == idx).astype(np.uint8)
        inner, outer = cv2.erode(m, kernel), cv2.dilate(m, kernel)
        gc = np.full(m.shape, cv2.GC_BGD, np.uint8)
        gc[outer > 0] = cv2.GC_PR_BGD
        gc[m > 0] = cv2.GC_PR_FGD
        gc[inner > 0] = cv2.GC_FGD
        if not np.any(gc == cv2.GC_FGD) or not np.any(gc == cv2.GC_BGD):
            out[(m > 0) & (out == 0)] = idx
            continue
        bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
        cv2.grabCut(bgr, gc, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
        fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        out[fg & ((out == 0) | (mask == idx))] = idx
    return out


def overlay(photo: np.ndarray, mask: np.ndarray, *, opacity: float = 0.5, mode: str = "both",
            selected: int | None = None, thickness: int = 2) -> np.ndarray:
    """Render-and-compare image: each brick's rendered mask over the photo.

    Args:
        photo: (H, W, 3) uint8.
        mask: (H, W) int, brick index + 1.
        opacity: 0..1, weight of the translucent fill.
        mode: "fill", "outline" or "both".
        selected: brick index drawn with a white outline.
    Returns (H, W, 3) uint8.
    """
    import cv2

    if not 0.0 <= opacity <= 1.0 or not np.isfinite(opacity):
        raise ValueError(f"opacity must lie in [0, 1], got {opacity}")
    img = photo[..., :3].astype(np.float32).copy()
    n = int(mask.max(initial=0))
    colors = brick_colors(max(n, 1)).astype(np.float32)
    if mode in ("fill", "both") and n:
        fg = mask > 0
        img[fg] = (1 - opacity) * img[fg] + opacity * colors[mask[fg] - 1]
    out = np.clip(img, 0, 255).astype(np.uint8)
    if mode in ("outline", "both"):
        for idx in range(1, n + 1):
            m = (mask == idx).astype(np.uint8)
            if not m.any():
                continue
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            col = (255, 255, 255) if selected == idx - 1 else tuple(int(c) for c in colors[idx - 1])
            cv2.drawContours(out, contours, -1, col, thickness + (1 if selected == idx - 1 else 0))
    return out
