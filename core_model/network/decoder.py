"""FS-DETR-style transformer decoder (section 3.2): library templates as visual prompts.

The query is O' = [S, T, O]: the S shape template features and the T texture template features (each
tagged with a learned type embedding, FS-DETR's pseudo-class embeddings) followed by N learned object
queries. Each view k decodes O' against its fused image features F^k (with 2D sine positions);
the object part gives the per-view object features f_i^k, and f_i = sum_k f_i^k.
"""

from __future__ import annotations

import torch
from torch import nn

from .position import sine_position_encoding


class DecoderLayer(nn.Module):
    """DETR's post-norm decoder layer. forward(tgt (B, Q, d), memory (B, L, d), query_pos, pos) -> (B, Q, d)."""

    def __init__(self, d: int, nheads: int, dim_ff: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, nheads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, nheads, dropout=dropout, batch_first=True)
        self.ffn = nn.Sequential(nn.Linear(d, dim_ff), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(dim_ff, d))
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop = nn.Dropout(dropout)

    def forward(self, tgt, memory, query_pos, pos):
        q = tgt + query_pos
        tgt = self.norm1(tgt + self.drop(self.self_attn(q, q, tgt, need_weights=False)[0]))
        tgt = self.norm2(tgt + self.drop(self.cross_attn(tgt + query_pos, memory + pos, memory, need_weights=False)[0]))
        return self.norm3(tgt + self.drop(self.ffn(tgt)))


class TemplateDecoder(nn.Module):
    """forward(feats (B, K, d, h, w), shape_t (S, d), texture_t (T, d))
    -> (f_view (B, K, N, d) per-view object features, f_global (B, N, d) = sum over views)."""

    def __init__(self, d: int, num_queries: int, layers: int, nheads: int, dim_ff: int, dropout: float):
        super().__init__()
        self.num_queries = num_queries
        self.query_content = nn.Embedding(num_queries, d)
        self.query_pos = nn.Embedding(num_queries, d)
        self.type_embed = nn.Embedding(2, d)  # 0 = shape template, 1 = texture template
        self.layers = nn.ModuleList([DecoderLayer(d, nheads, dim_ff, dropout) for _ in range(layers)])

    def forward(self, feats: torch.Tensor, shape_t: torch.Tensor, texture_t: torch.Tensor):
        b, k, d, h, w = feats.shape
        bk = b * k
        memory = feats.flatten(3).permute(0, 1, 3, 2).reshape(bk, h * w, d)
        pos = sine_position_encoding(h, w, d, feats.device).unsqueeze(0)
        s, t, n = shape_t.shape[0], texture_t.shape[0], self.num_queries
        tgt = torch.cat([shape_t, texture_t, self.query_content.weight], dim=0)
        qpos = torch.cat([self.type_embed.weight[0].expand(s, d), self.type_embed.weight[1].expand(t, d),
                          self.query_pos.weight], dim=0)
        tgt = tgt.unsqueeze(0).expand(bk, -1, -1)
        qpos = qpos.unsqueeze(0).expand(bk, -1, -1)
        for layer in self.layers:
            tgt = layer(tgt, memory, qpos, pos)
        f_view = tgt[:, s + t:].reshape(b, k, n, d)
        return f_view, f_view.sum(dim=1)
