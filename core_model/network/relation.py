"""Relation graph heads (section 3.3): edge logits [i, j] = "brick j rests on brick i".

* :class:`RelationGCN` - the paper's GCN: e_ij^{t+1} = MLP([p_i^t, p_j^t]); p_i^{t+1} = mean over
  u != i of e_{u,i}^{t+1}; two message-passing layers; P_ij = MLP(e_ij^T).
* :class:`LSTMOrderHead` (``order_head="lstm"``) - a BiLSTM edge head: a bidirectional LSTM read over the
  N query slots in slot order (the slots themselves are unordered), then an MLP per directed pair of
  hidden states, so it still predicts pairwise edges. It is not the paper's LSTM baseline, which predicts
  the assembly order as a sequence.
"""

from __future__ import annotations

import torch
from torch import nn

from .heads import mlp


def _pairs(p: torch.Tensor) -> torch.Tensor:
    """(B, N, d) -> (B, N, N, 2d) with [b, i, j] = [p_i, p_j]."""
    n = p.shape[1]
    return torch.cat([p.unsqueeze(2).expand(-1, -1, n, -1), p.unsqueeze(1).expand(-1, n, -1, -1)], dim=-1)


def _offdiag(n: int, device) -> torch.Tensor:
    return ~torch.eye(n, dtype=torch.bool, device=device)


class RelationGCN(nn.Module):
    """forward(f (B, N, d)) -> edge logits (B, N, N) (diagonal meaningless)."""

    def __init__(self, d: int, layers: int = 2):
        super().__init__()
        self.edge_mlps = nn.ModuleList([mlp(2 * d, d, d, 2) for _ in range(layers)])
        self.out = mlp(d, d, 1, 2)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        p = f
        n = f.shape[1]
        w = _offdiag(n, f.device).to(f.dtype)[None, :, :, None]  # messages from u != i
        e = None
        for layer in self.edge_mlps:
            e = torch.relu(layer(_pairs(p)))  # (B, N, N, d): e[:, u, i]
            p = (e * w).sum(dim=1) / max(n - 1, 1)  # p_i = mean_u e_{u,i}
        return self.out(e).squeeze(-1)


class LSTMOrderHead(nn.Module):
    """BiLSTM edge head over the query slots (not the paper's sequence LSTM). forward(f (B, N, d)) -> edge
    logits (B, N, N)."""

    def __init__(self, d: int):
        super().__init__()
        self.lstm = nn.LSTM(d, d // 2, batch_first=True, bidirectional=True)
        self.out = mlp(2 * d, d, 1, 3)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(f)  # (B, N, d)
        return self.out(_pairs(h)).squeeze(-1)
