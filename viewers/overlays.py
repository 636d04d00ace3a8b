"""2D overlays drawn over a view's image with OpenCV: predicted masks, predicted and true keypoints.

All functions take and return (H, W, 3) uint8 RGB arrays and never modify their input::

    from core_model.palette import brick_colors
    from viewers.overlays import draw_view
    img = draw_view(scene.image(k), pred_mask=pred.masks[k], pred_keypoints=kps, true_keypoints=true_kps,
                    colors=brick_colors(len(pred.bricks)), highlight=2)
"""

from __future__ import annotations

import cv2
import numpy as np

from core_model.palette import brick_colors

TRUE_COLOR = (255, 255, 255)
HIGHLIGHT_COLOR = (255, 230, 0)


def confidence_color(c: float | np.ndarray) -> np.ndarray:
    """Confidence in [0, 1] -> uint8 RGB, red (0) through yellow (0.5) to green (1). Shape (..., 3)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    r = np.where(c < 0.5, 1.0, 2.0 * (1.0 - c))
    g = np.where(c < 0.5, 2.0 * c, 1.0)
    return (np.stack([r, g, np.full_like(c, 0.15)], axis=-1) * 255).astype(np.uint8)


def _valid(p: np.ndarray, w: int, h: int) -> bool:
    return bool(np.all(np.isfinite(p)) and -w < p[0] < 2 * w and -h < p[1] < 2 * h)


def draw_view(
    image: np.ndarray,
    *,
    pred_mask: np.ndarray | None = None,
    pred_keypoints: np.ndarray | None = None,
    true_keypoints: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    confident: np.ndarray | None = None,
    highlight: int | None = None,
    alpha: float = 0.45,
) -> np.ndarray:
    """The image of one view with the prediction drawn over it.

    Args:
        image: (H, W, 3) uint8 RGB.
        pred_mask: (H, W) int, predicted brick index + 1 per pixel (0 = none); blended in ``colors``.
        pred_keypoints: (B, 2) predicted keypoints (pixels) of the B predicted bricks: filled dots with
            the brick index; bricks not ``confident`` in this view get a hollow dot.
        true_keypoints: (T, 2) true keypoints (pixels): white crosses.
        colors: (B, 3) uint8 colour per predicted brick (default :func:`core_model.palette.brick_colors`).
        confident: (B,) bool, the view's confidence passed the threshold for brick b.
        highlight: a predicted brick index: its mask is outlined and the others are dimmed.
        alpha: opacity of the mask colours.
    Returns:
        (H, W, 3) uint8 RGB.
    """
    out = np.ascontiguousarray(np.asarray(image, dtype=np.uint8)[..., :3]).copy()
    h, w = out.shape[:2]
    n = 0
    if pred_keypoints is not None:
        n = len(pred_keypoints)
    if pred_mask is not None and pred_mask.size:
        n = max(n, int(pred_mask.max()))
    colors = brick_colors(n) if colors is None else np.asarray(colors, dtype=np.uint8)
    if pred_mask is not None and pred_mask.shape[:2] == (h, w) and n:
        m = np.asarray(pred_mask).astype(np.int64)
        lut = np.zeros((n + 1, 3), np.float32)
        lut[1:] = colors[:n]
        a = np.where(m > 0, alpha, 0.0)[..., None].astype(np.float32)
        if highlight is not None:
            a = np.where((m == highlight + 1)[..., None], 0.7, a * 0.35)
        out = (out * (1 - a) + lut[np.clip(m, 0, n)] * a).astype(np.uint8)
        if highlight is not None:
            sel = (m == highlight + 1).astype(np.uint8)
            contours, _ = cv2.findContours(sel, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(out, contours, -1, HIGHLIGHT_COLOR, 2)
    r = max(3, round(min(h, w) / 80))
    if true_keypoints is not None:
        for p in np.asarray(true_keypoints, dtype=np.float64).reshape(-1, 2):
            if _valid(p, w, h):
                cv2.drawMarker(out, (int(round(p[0])), int(round(p[1]))), (0, 0, 0), cv2.MARKER_CROSS, 3 * r, 3)
                cv2.drawMarker(out, (int(round(p[0])), int(round(p[1]))), TRUE_COLOR, cv2.MARKER_CROSS, 3 * r, 1)
    if pred_keypoints is not None:
        for b, p in enumerate(np.asarray(pred_keypoints, dtype=np.float64).reshape(-1, 2)):
            if not _valid(p, w, h):
                continue
            c = tuple(int(x) for x in (HIGHLIGHT_COLOR if b == highlight else colors[b]))
            centre = (int(round(p[0])), int(round(p[1])))
            filled = confident is None or bool(confident[b])
            cv2.circle(out, centre, r + 1, (0, 0, 0), -1 if filled else 2, cv2.LINE_AA)
            cv2.circle(out, centre, r, c, -1 if filled else 1, cv2.LINE_AA)
            cv2.putText(out, str(b), (centre[0] + r + 1, centre[1] - r), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(out, str(b), (centre[0] + r + 1, centre[1] - r), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        c, 1, cv2.LINE_AA)
    return out
