"""2D sine positional encoding of a feature map (as in DETR's models/position_encoding.py)."""

from __future__ import annotations

import math

import torch


def sine_position_encoding(h: int, w: int, d: int, device=None, temperature: float = 10000.0) -> torch.Tensor:
    """(h*w, d) encoding: d/2 channels for y, d/2 for x, each half sin/cos of normalised coordinates."""
    npf = d // 2
    y = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) / h * 2 * math.pi
    x = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) / w * 2 * math.pi
    dim_t = temperature ** (2 * (torch.arange(npf, device=device) // 2) / npf)
    py = y[:, None] / dim_t  # (h, npf)
    px = x[:, None] / dim_t
    py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=2).flatten(1)
    px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=2).flatten(1)
    pos = torch.cat([py[:, None, :].expand(h, w, npf), px[None, :, :].expand(h, w, npf)], dim=2)
    return pos.reshape(h * w, 2 * npf)
