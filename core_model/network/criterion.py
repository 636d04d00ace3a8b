"""SetCriterion: the losses of section 3.6 over Hungarian-matched queries (as DETR's SetCriterion).

L = alpha L_count + beta L_graph + L_pose + w_exist L_exist
L_pose = L_keypoint + L_mask + g1 L_rotation + g2 L_shape + g3 L_texture + g4 L_confidence

* L_keypoint: CenterNet's penalty-reduced focal loss on the heatmap, over matched (brick, view) pairs
  whose keypoint is visible, normalised by their number.
* L_mask: sigmoid focal loss (mean over cells) + dice loss, over all matched (brick, view) pairs.
* L_rotation: L1 on (sin m phi, cos m phi), matched bricks without continuous symmetry, visible views.
* L_shape, L_texture: cross-entropy over matched queries.
* L_confidence: L1 between the predicted confidence and the IoU of the thresholded predicted mask with
  the true mask (detached; 0 where the brick is not visible).
* L_count: L1 between the predicted and the true count.
* L_graph = L_E + L_topK over the matched queries: L_E the mean edge BCE over all ordered pairs;
  L_topK = (1/K_E) sum_{k=1..K_E} L_{E_top_k}, L_{E_top_k} the mean BCE of the k most probable edges,
  K_E = count + 1.
* L_exist: BCE of the objectness logit, target 1 for matched queries, 0 otherwise (ours).

Every loss is built so that each head stays in the graph (masked sums, not skipped terms), which
DistributedDataParallel needs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import ModelConfig


def heatmap_focal_loss(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """logits, target (P, K, Hh, Wh); weight (P, K) in {0, 1} -> scalar (per positive)."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = (target >= 1.0).float()
    pos_l = -torch.log(p) * (1 - p) ** 2 * pos
    neg_l = -torch.log(1 - p) * p**2 * (1 - target) ** 4 * (1 - pos)
    per = (pos_l + neg_l).sum(dim=(-2, -1)) * weight
    return per.sum() / (pos.sum(dim=(-2, -1)) * weight).sum().clamp(min=1.0)


def sigmoid_focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    """Elementwise focal loss (RetinaNet), same shape as the inputs."""
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = alpha * target + (1 - alpha) * (1 - target)
    return a_t * ce * (1 - p_t) ** gamma


def dice_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(..., Hh, Wh) -> (...) 1 - soft dice."""
    p = torch.sigmoid(logits).flatten(-2)
    t = target.flatten(-2)
    return 1 - (2 * (p * t).sum(-1) + 1) / (p.sum(-1) + t.sum(-1) + 1)


def mask_iou(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """IoU of (sigmoid > 0.5) with (target > 0.5), (..., Hh, Wh) -> (...); 0 when the union is empty."""
    p, t = logits > 0, target > 0.5
    inter = (p & t).flatten(-2).sum(-1).float()
    union = (p | t).flatten(-2).sum(-1).float()
    return torch.where(union > 0, inter / union.clamp(min=1), torch.zeros_like(union))


def graph_loss(logits: torch.Tensor, adj: torch.Tensor, count: float) -> torch.Tensor:
    """logits, adj (M, M) over matched bricks in brick order -> L_E + L_topK (scalar)."""
    m = logits.shape[0]
    off = ~torch.eye(m, dtype=torch.bool, device=logits.device)
    lg, tg = logits[off], adj[off]
    bce = F.binary_cross_entropy_with_logits(lg, tg, reduction="none")
    l_e = bce.mean()
    ke = min(int(round(count)) + 1, bce.numel())
    order = torch.argsort(lg.detach(), descending=True)[:ke]
    csum = torch.cumsum(bce[order], dim=0)
    ks = torch.arange(1, ke + 1, device=logits.device, dtype=bce.dtype)
    return l_e + (csum / ks).mean()


class SetCriterion(nn.Module):
    """forward(outputs, targets) -> dict of scalar losses ('loss' = the weighted total).

    ``matcher`` is injected (a :class:`~core_model.network.matcher.HungarianMatcher`).
    """

    def __init__(self, cfg: ModelConfig, matcher: nn.Module):
        super().__init__()
        self.cfg, self.matcher = cfg, matcher

    def forward(self, outputs: dict, targets: dict, indices=None) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        if indices is None:
            indices = self.matcher(outputs, targets)
        dev = outputs["exist"].device
        bidx = torch.cat([torch.full((len(q),), b, dtype=torch.long) for b, (q, _) in enumerate(indices)]).to(dev)
        qidx = torch.cat([torch.as_tensor(q, dtype=torch.long) for q, _ in indices]).to(dev)
        tidx = torch.cat([torch.as_tensor(t, dtype=torch.long) for _, t in indices]).to(dev)
        zero = outputs["exist"].sum() * 0.0
        n_match = max(len(qidx), 1)

        heat = outputs["heatmap"][bidx, qidx]  # (P, K, Hh, Wh)
        mask = outputs["mask"][bidx, qidx]
        t_heat = targets["heatmap"][bidx, tidx]
        t_mask = targets["mask"][bidx, tidx]
        kp_valid = targets["kp_valid"][bidx, tidx].float()  # (P, K)
        visible = targets["visible"][bidx, tidx].float()
        losses = {}
        losses["keypoint"] = heatmap_focal_loss(heat, t_heat, kp_valid) + zero
        if len(qidx):
            focal = sigmoid_focal_loss(mask, t_mask, cfg.focal_alpha).mean(dim=(-2, -1))
            losses["mask"] = (focal + dice_loss(mask, t_mask)).mean()
        else:
            losses["mask"] = zero + outputs["mask"].sum() * 0.0

        rw = targets["rot_valid"][bidx, tidx].float()[:, None] * visible  # (P, K)
        rot_err = (outputs["rotation"][bidx, qidx] - targets["rotation"][bidx, tidx]).abs().sum(-1)
        losses["rotation"] = (rot_err * rw).sum() / rw.sum().clamp(min=1.0) + outputs["rotation"].sum() * 0.0

        if len(qidx):
            losses["shape"] = F.cross_entropy(outputs["shape_logits"][bidx, qidx], targets["shape"][bidx, tidx])
            losses["texture"] = F.cross_entropy(outputs["texture_logits"][bidx, qidx], targets["texture"][bidx, tidx])
        else:
            losses["shape"] = outputs["shape_logits"].sum() * 0.0
            losses["texture"] = outputs["texture_logits"].sum() * 0.0

        iou = mask_iou(mask.detach(), t_mask)  # (P, K)
        conf = outputs["confidence"][bidx, qidx]
        losses["confidence"] = (conf - iou).abs().sum() / (n_match * conf.shape[-1]) + outputs["confidence"].sum() * 0.0

        losses["count"] = (outputs["count"] - targets["count"]).abs().mean()

        ex_t = torch.zeros_like(outputs["exist"])
        ex_t[bidx, qidx] = 1.0
        losses["exist"] = F.binary_cross_entropy_with_logits(outputs["exist"], ex_t)

        losses["graph"] = matched_graph_loss(outputs["edge_logits"], indices, targets)

        losses["loss"] = (losses["keypoint"] + losses["mask"] + cfg.gamma_rotation * losses["rotation"]
                          + cfg.gamma_shape * losses["shape"] + cfg.gamma_texture * losses["texture"]
                          + cfg.gamma_confidence * losses["confidence"] + cfg.alpha * losses["count"]
                          + cfg.beta * losses["graph"] + cfg.w_exist * losses["exist"])
        return losses


def matched_graph_loss(edge_logits: torch.Tensor, indices: list, targets: dict) -> torch.Tensor:
    """Mean :func:`graph_loss` over the scenes of a batch with at least two matched bricks.

    ``edge_logits`` (B, N, N) over queries; ``indices`` per scene (query indices (M,), brick indices (M,)) with
    the bricks sorted, as the matchers return them; ``targets["adjacency"]`` (B, Mmax, Mmax) and
    ``targets["count"]`` (B,). A zero that still touches every logit when no scene qualifies (so DDP sees a
    gradient for every parameter).
    """
    dev = edge_logits.device
    terms = []
    for b, (q, _) in enumerate(indices):
        m = len(q)
        if m < 2:
            continue
        qq = torch.as_tensor(q, dtype=torch.long, device=dev)
        terms.append(graph_loss(edge_logits[b][qq][:, qq], targets["adjacency"][b, :m, :m].to(dev), float(targets["count"][b])))
    zero = edge_logits.sum() * 0.0
    return (torch.stack(terms).mean() if terms else zero) + zero


def build_criterion(cfg: ModelConfig) -> SetCriterion:
    from .matcher import HungarianMatcher

    return SetCriterion(cfg, HungarianMatcher(cfg.cost_class, cfg.cost_keypoint, cfg.cost_mask, cfg.cost_exist))
