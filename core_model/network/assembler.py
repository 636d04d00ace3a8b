"""NeuralAssembler: ties the backbone, consensus, templates, decoder, heads and relation head together.

Input: images (B, K, 3, H, W) in [0, 1] and the library templates (shape points, texture images).
Output: a dict of tensors (N queries, K views, S shapes, T textures, (Hh, Wh) heatmap size):

    exist          (B, N)            objectness logits
    count          (B,)              predicted number of bricks (>= 0)
    shape_logits   (B, N, S)
    texture_logits (B, N, T)
    heatmap        (B, N, K, Hh, Wh) keypoint heatmap logits
    mask           (B, N, K, Hh, Wh) mask logits
    rotation       (B, N, K, 2)      (sin(m phi), cos(m phi)), phi relative to the view's yaw
    confidence     (B, N, K)         predicted mask IoU in (0, 1)
    edge_logits    (B, N, N)         [i, j] = logit of "j rests on i"
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from ..config import ModelConfig
from .backbone import build_backbone
from .consensus import Consensus
from .decoder import TemplateDecoder
from .heads import (
    ConfidenceHead,
    CountHead,
    DenseHead,
    ExistHead,
    LibraryClassifier,
    MaskColour,
    PixelCues,
    ObjectConditioning,
    RotationHead,
    mask_pool,
)
from .relation import LSTMOrderHead, RelationGCN
from .templates import TemplateEncoder


class NeuralAssembler(nn.Module):
    def __init__(self, cfg: ModelConfig, backbone_weights: str | Path | None = None):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        d = cfg.d_model
        self.backbone = build_backbone(cfg, backbone_weights)
        self.consensus = Consensus(cfg.use_consensus)
        self.templates = TemplateEncoder(d, cfg.pointnet_width, cfg.texture_width, cfg.texture_size)
        self.decoder = TemplateDecoder(d, cfg.num_queries, cfg.dec_layers, cfg.nheads, cfg.dim_feedforward, cfg.dropout)
        self.condition = ObjectConditioning(d)
        self.count_head = CountHead(d)
        self.shape_head = LibraryClassifier(d, cfg.num_shapes)
        self.texture_head = LibraryClassifier(d, cfg.num_textures)
        self.colour = MaskColour(d)
        self.cues = PixelCues(d) if cfg.pixel_cues else None
        self.dense_head = DenseHead(d, cfg.heatmap_upsample)
        self.rotation_head = RotationHead(d)
        self.confidence_head = ConfidenceHead(d)
        self.exist_head = ExistHead(d)
        self.relation = RelationGCN(d, cfg.gcn_layers) if cfg.order_head == "gcn" else LSTMOrderHead(d)

    def encode_templates(self, points: torch.Tensor, textures: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """points (S, P, 3), textures (T, 3, R, R) in [0, 1] -> ((S, d), (T, d)). Cache these at inference."""
        return self.templates(points, textures)

    def forward(self, images: torch.Tensor, templates: tuple[torch.Tensor, torch.Tensor] | None = None, *,
                points: torch.Tensor | None = None, textures: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """images (B, K, 3, H, W) in [0, 1] -> dict (module docstring).

        Give either cached ``templates`` = encode_templates(...) (inference) or the library's ``points``
        (S, P, 3) and ``textures`` (T, 3, R, R) (training: the template encoders then learn too).
        """
        b, k = images.shape[:2]
        if templates is None:
            if points is None or textures is None:
                raise ValueError("NeuralAssembler.forward needs templates or points and textures")
            templates = self.encode_templates(points, textures)
        shape_t, texture_t = templates
        fmap, v = self.backbone(images.flatten(0, 1))  # (BK, d, h, w), (BK, d) or None without consensus
        d, h, w = fmap.shape[1:]
        fmap = fmap.view(b, k, d, h, w)
        g = self.consensus(v.view(b, k, d)) if self.consensus.enabled else None  # (B, d)
        fused = self.consensus.disperse(fmap, g, channel_dim=2)  # F^k . g
        f_view, f_global = self.decoder(fused, shape_t, texture_t)  # (B, K, N, d), (B, N, d)
        n = f_view.shape[2]
        cond = self.consensus.disperse(self.condition(fused, f_view), g, channel_dim=3)  # (B, K, N, d, h, w)

        flat = cond.permute(0, 2, 1, 3, 4, 5).reshape(b * n * k, d, h, w)  # order (b, n, k)
        heat, mask = self.dense_head(flat)
        pooled = mask_pool(flat, mask)
        fv = f_view.permute(0, 2, 1, 3).reshape(b * n * k, d)
        hh, wh = heat.shape[-2:]
        mask5 = mask.view(b, n, k, hh, wh)
        f_colour = self.colour(images, mask5)
        if self.cues is not None:
            f_cues, view_cues = self.cues(images, mask5)
            f_shape, f_texture = f_global + f_cues, f_global + f_colour + f_cues
        else:
            view_cues, f_shape, f_texture = None, f_global, f_global + f_colour
        return {
            "exist": self.exist_head(f_global),
            "count": self.count_head(cond),
            "shape_logits": self.shape_head(f_shape, shape_t),
            "texture_logits": self.texture_head(f_texture, texture_t),
            "heatmap": heat.view(b, n, k, hh, wh),
            "mask": mask.view(b, n, k, hh, wh),
            "rotation": self.rotation_head(pooled, view_cues).view(b, n, k, 2),
            "confidence": self.confidence_head(pooled, fv).view(b, n, k),
            "edge_logits": self.relation(f_global),
        }
