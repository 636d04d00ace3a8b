"""Keypoint heatmap decoding.

Heatmap cell (x, y) of an (Hh, Wh) map covers image pixel ((x + 0.5) W / Wh - 0.5, (y + 0.5) H / Hh - 0.5)
of a W x H image; normalised coordinates are ((x + 0.5) / Wh, (y + 0.5) / Hh).
"""

from __future__ import annotations

import torch


def soft_argmax(logits: torch.Tensor) -> torch.Tensor:
    """(..., Hh, Wh) logits -> (..., 2) expected (x, y) in normalised coordinates (softmax over cells)."""
    hh, wh = logits.shape[-2:]
    p = torch.softmax(logits.flatten(-2), dim=-1).view(logits.shape)
    xs = (torch.arange(wh, dtype=p.dtype, device=p.device) + 0.5) / wh
    ys = (torch.arange(hh, dtype=p.dtype, device=p.device) + 0.5) / hh
    return torch.stack([(p.sum(-2) * xs).sum(-1), (p.sum(-1) * ys).sum(-1)], dim=-1)


def peak_subpixel(heat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., Hh, Wh) probabilities -> ((..., 2) peak (x, y) in cells with sub-cell refinement, (...,) peak value).

    The refinement fits a parabola through the peak and its two neighbours along each axis
    (offset clipped to +-0.5 cell); at the border the integer peak is kept.
    """
    hh, wh = heat.shape[-2:]
    flat = heat.flatten(-2)
    score, idx = flat.max(dim=-1)
    y, x = (idx // wh), (idx % wh)

    def offset(c, n, get):
        left, mid, right = get(c.clamp(min=1) - 1), get(c), get(c.clamp(max=n - 2) + 1)
        den = left - 2 * mid + right
        off = torch.where(den.abs() > 1e-9, 0.5 * (left - right) / den, torch.zeros_like(den))
        ok = (c > 0) & (c < n - 1)
        return torch.where(ok, off.clamp(-0.5, 0.5), torch.zeros_like(off))

    def at(yy, xx):
        return flat.gather(-1, (yy * wh + xx).unsqueeze(-1)).squeeze(-1)

    dx = offset(x, wh, lambda c: at(y, c))
    dy = offset(y, hh, lambda c: at(c, x))
    return torch.stack([x.to(heat.dtype) + dx, y.to(heat.dtype) + dy], dim=-1), score


def cells_to_pixels(xy: torch.Tensor, heat_size: tuple[int, int], image_size: tuple[int, int]) -> torch.Tensor:
    """(..., 2) cell coordinates -> pixels (u, v) of a (W, H) = image_size image; heat_size = (Hh, Wh)."""
    hh, wh = heat_size
    w, h = image_size
    return torch.stack([(xy[..., 0] + 0.5) * w / wh - 0.5, (xy[..., 1] + 0.5) * h / hh - 0.5], dim=-1)
