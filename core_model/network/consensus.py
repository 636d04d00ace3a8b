"""Scene consensus (group-based semantic agreement, Xu et al. 2023), as in section 3.2.

g = mean_k L2norm(v^k); dispersed over features by channel-wise multiplication. g has unit-scale
entries of about 1/sqrt(C), so we multiply by sqrt(C) to keep the feature magnitude (docs/model.md).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class Consensus(nn.Module):
    """forward(v (B, K, C)) -> g (B, C); disperse(x (B, K, ..., C, h, w) or (B, ..., C), g) -> same shape.

    Disabled (the no-consensus ablation), disperse returns its input unchanged and g may be None.
    """

    def __init__(self, enabled: bool = True):
        super().__init__()
        self.enabled = enabled

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        return F.normalize(v, dim=-1).mean(dim=1)

    def disperse(self, feats: torch.Tensor, g: torch.Tensor | None, channel_dim: int) -> torch.Tensor:
        """feats with its channel axis at ``channel_dim`` (batch first), g (B, C) -> feats * g * sqrt(C)."""
        if not self.enabled:
            return feats
        shape = [1] * feats.dim()
        shape[0], shape[channel_dim] = g.shape[0], g.shape[1]
        return feats * (g * math.sqrt(g.shape[1])).view(shape)
