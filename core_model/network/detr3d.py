"""DETR3D (Wang et al., CoRL 2021), the paper's pose baseline, in this house's DETR style.

Object queries carry learned 3D reference points in the scene workspace. In every decoder layer each
query's reference point is projected into every calibrated view (K and world_from_camera, OpenCV
convention), the view's feature map is sampled there with ``grid_sample``, views where the point lies
behind the camera or outside the image get no weight, the valid views are averaged, and the query is
updated (self-attention, the sampled feature, FFN). A per-layer offset branch then moves the reference
point (in inverse-sigmoid space, as DETR3D's box refinement), and the moved point is both that layer's
predicted centre and the next layer's reference point (detached). No library templates, masks, keypoint
heatmaps or scene consensus: the heads read the query features only.

Workspace normalisation: a reference point r in [0, 1]^3 is the world point
x = (2 r_x - 1) h, y = (2 r_y - 1) h, z = r_z H with h = cfg.workspace_half and H = cfg.workspace_height.

Input: images (B, K, 3, H, W) in [0, 1], intrinsics (B, K, 3, 3) in pixels of each view's own image,
world_from_camera (B, K, 4, 4), image_wh (B, K, 2) = (W, H) of each view's own image (the network input is
resized to R x R, but normalised image coordinates are the same, so K need not be rescaled).
Output: a dict of tensors (N queries, L decoder layers, S shapes, T textures):

    exist          (B, N)           objectness logits
    shape_logits   (B, N, S)
    texture_logits (B, N, T)
    rotation       (B, N, 2)        (sin(m yaw), cos(m yaw)) in the world frame, m = the shape's symmetry
    position       (B, N, 3)        predicted centre, world units (the last layer's refined reference point)
    reference      (B, N, 3)        the learned initial reference points, world units
    view_valid     (B, N, K)        1 where the predicted centre projects inside view k, in front of it
    edge_logits    (B, N, N)        [i, j] = logit of "j rests on i" (the house's relation GCN)
    aux_*          (L - 1, B, N, .) exist / shape_logits / texture_logits / rotation / position of the
                                    earlier layers (deep supervision, as DETR and DETR3D)
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from ..config import ModelConfig
from .backbone import build_backbone
from .heads import mlp
from .relation import LSTMOrderHead, RelationGCN

#: Depth (world units along the optical axis) below which a point counts as behind the camera.
MIN_DEPTH = 1e-3


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """logit(x) for x in [0, 1], clamped to [eps, 1 - eps] first."""
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


def project_points(points: torch.Tensor, intrinsics: torch.Tensor, world_from_camera: torch.Tensor,
                   image_wh: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project world points into every view (the torch, batched twin of ``geometry.project_with_depth``).

    Args:
        points: (B, N, 3) world points.
        intrinsics: (B, K, 3, 3) pixels; world_from_camera: (B, K, 4, 4), OpenCV (x right, y down, z forward).
        image_wh: (B, K, 2) image (W, H) of each view, pixels.
    Returns:
        grid (B, K, N, 2): normalised image coordinates for ``grid_sample(align_corners=False)``,
            ((u + 0.5) / W * 2 - 1, (v + 0.5) / H * 2 - 1) (pixel centres at integer (u, v), the image
            spans [-1, 1]); clamped to [-2, 2] so that far-off points stay finite.
        valid (B, K, N) bool: depth > MIN_DEPTH and the point inside the image (|grid| <= 1).
        depth (B, K, N): depth along each camera's optical axis, world units.
    """
    rot = world_from_camera[..., :3, :3]
    t = world_from_camera[..., :3, 3]
    # camera_from_world of a rigid transform: R^T (p - t)
    cam = torch.einsum("bkji,bknj->bkni", rot, points[:, None] - t[:, :, None])
    depth = cam[..., 2]
    uvw = torch.einsum("bkij,bknj->bkni", intrinsics, cam)
    uv = uvw[..., :2] / depth.clamp(min=MIN_DEPTH)[..., None]
    grid = 2 * (uv + 0.5) / image_wh[:, :, None, :] - 1
    valid = (depth > MIN_DEPTH) & (grid.abs() <= 1).all(dim=-1)
    return grid.clamp(-2, 2), valid, depth


def sample_views(feats: torch.Tensor, grid: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over the valid views of the features at the projected points (bilinear).

    feats (B, K, d, h, w), grid (B, K, N, 2) from :func:`project_points`, valid (B, K, N) -> (B, N, d);
    a query valid in no view gets zeros. Border padding: a valid point within half a feature cell of the
    image edge reads the edge cells (zero padding would fade it out); invalid views are masked anyway.
    """
    b, k, d, h, w = feats.shape
    n = grid.shape[2]
    s = F.grid_sample(feats.flatten(0, 1), grid.flatten(0, 1).unsqueeze(2), mode="bilinear",
                      padding_mode="border", align_corners=False)  # (BK, d, N, 1)
    s = s.view(b, k, d, n).permute(0, 1, 3, 2)  # (B, K, N, d)
    wts = valid.to(s.dtype)
    return (s * wts[..., None]).sum(dim=1) / wts.sum(dim=1).clamp(min=1.0)[..., None]


class Workspace(nn.Module):
    """Normalised reference points r in [0, 1]^3 <-> world points (module docstring)."""

    def __init__(self, half: float, height: float):
        super().__init__()
        self.register_buffer("scale", torch.tensor([2 * half, 2 * half, height]), persistent=False)
        self.register_buffer("offset", torch.tensor([-half, -half, 0.0]), persistent=False)

    def to_world(self, r: torch.Tensor) -> torch.Tensor:
        """(..., 3) in [0, 1] -> (..., 3) world units (on r's device and dtype)."""
        return r * self.scale.to(r) + self.offset.to(r)

    def to_unit(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 3) world units -> (..., 3) normalised (in [0, 1] inside the workspace)."""
        return (x - self.offset.to(x)) / self.scale.to(x)


class DETR3DLayer(nn.Module):
    """One decoder layer: self-attention, reference-point feature sampling, FFN (post-norm, as DETR).

    forward(tgt (B, N, d), query_pos (B, N, d), ref (B, N, 3) in [0, 1], feats (B, K, d, h, w), cameras)
    -> (B, N, d). ``cameras`` = (intrinsics, world_from_camera, image_wh) as in :func:`project_points`.
    """

    def __init__(self, d: int, nheads: int, dim_ff: int, dropout: float, workspace: Workspace):
        super().__init__()
        self.workspace = workspace
        self.self_attn = nn.MultiheadAttention(d, nheads, dropout=dropout, batch_first=True)
        self.out_proj = nn.Linear(d, d)
        self.ref_encoder = mlp(3, d, d, 2)  # DETR3D's position encoder of the reference point
        self.ffn = nn.Sequential(nn.Linear(d, dim_ff), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(dim_ff, d))
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop = nn.Dropout(dropout)

    def forward(self, tgt, query_pos, ref, feats, cameras):
        q = tgt + query_pos
        tgt = self.norm1(tgt + self.drop(self.self_attn(q, q, tgt, need_weights=False)[0]))
        grid, valid, _ = project_points(self.workspace.to_world(ref), *cameras)
        sampled = self.out_proj(sample_views(feats, grid, valid)) + self.ref_encoder(inverse_sigmoid(ref))
        tgt = self.norm2(tgt + self.drop(sampled))
        return self.norm3(tgt + self.drop(self.ffn(tgt)))


class DETR3D(nn.Module):
    """The DETR3D baseline (module docstring). ``cfg.num_shapes`` and ``cfg.num_textures`` must be > 0."""

    HEADS = ("exist", "shape_logits", "texture_logits", "rotation", "position")

    def __init__(self, cfg: ModelConfig, backbone_weights: str | Path | None = None):
        super().__init__()
        cfg.validate()
        if cfg.num_shapes < 1 or cfg.num_textures < 1:
            raise ValueError("DETR3D needs num_shapes and num_textures (the library's sizes) > 0")
        self.cfg = cfg
        d, n = cfg.d_model, cfg.num_queries
        self.backbone = build_backbone(cfg, backbone_weights)
        self.workspace = Workspace(cfg.workspace_half, cfg.workspace_height)
        self.query_content = nn.Embedding(n, d)
        self.query_pos = nn.Embedding(n, d)
        self.reference = nn.Embedding(n, 3)  # logits of the initial reference points
        with torch.no_grad():  # spread over the floor area, in the lower half of the workspace's height
            init = torch.rand(n, 3, generator=torch.Generator().manual_seed(0))
            init = init * torch.tensor([0.8, 0.8, 0.4]) + torch.tensor([0.1, 0.1, 0.05])
            self.reference.weight.copy_(inverse_sigmoid(init))
        self.layers = nn.ModuleList([DETR3DLayer(d, cfg.nheads, cfg.dim_feedforward, cfg.dropout, self.workspace)
                                     for _ in range(cfg.dec_layers)])
        self.offsets = nn.ModuleList([mlp(d, d, 3, 3) for _ in range(cfg.dec_layers)])
        for off in self.offsets:  # start at the reference point: the first steps refine, not jump
            nn.init.zeros_(off[-1].weight)
            nn.init.zeros_(off[-1].bias)
        self.exist_head = mlp(d, d, 1, 2)
        self.shape_head = mlp(d, d, cfg.num_shapes, 2)
        self.texture_head = mlp(d, d, cfg.num_textures, 2)
        self.rotation_head = mlp(d, d, 2, 3)
        self.relation = RelationGCN(d, cfg.gcn_layers) if cfg.order_head == "gcn" else LSTMOrderHead(d)

    def _heads(self, f: torch.Tensor, position: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"exist": self.exist_head(f).squeeze(-1), "shape_logits": self.shape_head(f),
                "texture_logits": self.texture_head(f), "rotation": self.rotation_head(f), "position": position}

    def forward(self, images: torch.Tensor, intrinsics: torch.Tensor, world_from_camera: torch.Tensor,
                image_wh: torch.Tensor) -> dict[str, torch.Tensor]:
        """images (B, K, 3, H, W) in [0, 1] and the cameras of those views -> dict (module docstring)."""
        b, k = images.shape[:2]
        fmap, _ = self.backbone(images.flatten(0, 1))
        feats = fmap.view(b, k, *fmap.shape[1:])
        cameras = (intrinsics.to(feats.dtype), world_from_camera.to(feats.dtype), image_wh.to(feats.dtype))
        tgt = self.query_content.weight.unsqueeze(0).expand(b, -1, -1)
        qpos = self.query_pos.weight.unsqueeze(0).expand(b, -1, -1)
        ref = torch.sigmoid(self.reference.weight).unsqueeze(0).expand(b, -1, -1)
        reference = self.workspace.to_world(ref)
        per_layer = []
        for layer, offset in zip(self.layers, self.offsets):
            tgt = layer(tgt, qpos, ref, feats, cameras)
            moved = torch.sigmoid(inverse_sigmoid(ref) + offset(tgt))
            per_layer.append(self._heads(tgt, self.workspace.to_world(moved)))
            ref = moved.detach()
        out = dict(per_layer[-1])
        _, valid, _ = project_points(out["position"].detach(), *cameras)
        out["view_valid"] = valid.permute(0, 2, 1).to(feats.dtype)
        out["reference"] = reference
        out["edge_logits"] = self.relation(tgt)
        if len(per_layer) > 1:
            for key in self.HEADS:
                out[f"aux_{key}"] = torch.stack([p[key] for p in per_layer[:-1]])
        return out
