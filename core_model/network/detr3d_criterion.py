"""DETR3D's Hungarian matcher and losses (as DETR's HungarianMatcher and SetCriterion, over 3D centres).

Matching, per scene, of the N queries to the M true bricks (scipy ``linear_sum_assignment``) on

    cost[n, m] = c_class * -(p_shape[n, s_m] + p_texture[n, t_m]) / 2
               + c_pos   * |r_n - r_m|_1        (centres in workspace-normalised coordinates, [0, 1]^3)
               + c_exist * -sigmoid(exist_n)

Losses over the matched queries, for the last layer and (deep supervision) every earlier one:

    L = w_pos L_pos + g1 L_rot + g2 L_shape + g3 L_texture + w_exist L_exist   (per layer, summed)
        + beta L_graph                                                       (last layer)

* L_pos: L1 on the normalised centre, mean over matched bricks and the 3 axes.
* L_rot: L1 on the world-frame (sin(m yaw), cos(m yaw)), m = the true shape's symmetry order, bricks
  without continuous symmetry (the house's rotation rule, in the world frame instead of per view).
* L_shape, L_texture: cross-entropy; L_exist: BCE, target 1 for matched queries, 0 otherwise.
* L_graph: the house's L_E + L_topK (:func:`~core_model.network.criterion.graph_loss`).

Every term keeps its head in the graph (masked sums), which DistributedDataParallel needs.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..config import ModelConfig
from .criterion import matched_graph_loss
from .matcher import match_per_scene


class DETR3DMatcher(nn.Module):
    """forward(outputs, targets) -> per scene (query indices (M,), brick indices (M,)), brick indices sorted.

    ``targets``: a :func:`~core_model.network.detr3d_io.detr3d_collate` batch; positions are compared in
    the workspace's normalised coordinates (``unit``: world (..., 3) -> [0, 1]^3).
    """

    def __init__(self, unit, cost_class: float = 1.0, cost_position: float = 5.0, cost_exist: float = 1.0):
        super().__init__()
        self.unit = unit
        self.cost_class, self.cost_position, self.cost_exist = cost_class, cost_position, cost_exist

    @torch.no_grad()
    def forward(self, outputs: dict, targets: dict) -> list[tuple[np.ndarray, np.ndarray]]:
        def cost_of(b: int, m: int) -> torch.Tensor:
            ps = outputs["shape_logits"][b].float().softmax(-1)[:, targets["shape"][b, :m]]  # (N, M)
            pt = outputs["texture_logits"][b].float().softmax(-1)[:, targets["texture"][b, :m]]
            pos = torch.cdist(self.unit(outputs["position"][b].float()), self.unit(targets["position"][b, :m].float()), p=1)
            c_ex = -outputs["exist"][b].float().sigmoid()[:, None]
            return -self.cost_class * (ps + pt) / 2 + self.cost_position * pos + self.cost_exist * c_ex

        return match_per_scene(targets["valid"], cost_of)


class DETR3DCriterion(nn.Module):
    """forward(outputs, targets) -> dict of scalar losses ('loss' = the weighted total; module docstring).

    Per-layer terms are reported for the last layer (``position``, ``rotation``, ...); ``aux`` is the
    weighted sum of the earlier layers' terms (each matched on its own, as DETR's auxiliary losses).
    """

    def __init__(self, cfg: ModelConfig, matcher: DETR3DMatcher):
        super().__init__()
        self.cfg, self.matcher = cfg, matcher

    def layer_losses(self, out: dict, targets: dict) -> tuple[dict[str, torch.Tensor], list]:
        """The per-layer terms of one layer's outputs (keys exist/shape_logits/texture_logits/rotation/position)."""
        indices = self.matcher(out, targets)
        dev = out["exist"].device
        bidx = torch.cat([torch.full((len(q),), b, dtype=torch.long) for b, (q, _) in enumerate(indices)]).to(dev)
        qidx = torch.cat([torch.as_tensor(q, dtype=torch.long) for q, _ in indices]).to(dev)
        tidx = torch.cat([torch.as_tensor(t, dtype=torch.long) for _, t in indices]).to(dev)
        keep = lambda key: out[key].sum() * 0.0  # noqa: E731 - keeps an unused head in the graph
        losses = {}
        if len(qidx):
            pos = self.matcher.unit(out["position"][bidx, qidx])
            losses["position"] = (pos - self.matcher.unit(targets["position"][bidx, tidx])).abs().mean()
            losses["shape"] = F.cross_entropy(out["shape_logits"][bidx, qidx], targets["shape"][bidx, tidx])
            losses["texture"] = F.cross_entropy(out["texture_logits"][bidx, qidx], targets["texture"][bidx, tidx])
        else:
            losses["position"], losses["shape"], losses["texture"] = keep("position"), keep("shape_logits"), keep("texture_logits")
        rw = targets["rot_valid"][bidx, tidx].float()
        rot_err = (out["rotation"][bidx, qidx] - targets["yaw_world"][bidx, tidx]).abs().sum(-1)
        losses["rotation"] = (rot_err * rw).sum() / rw.sum().clamp(min=1.0) + keep("rotation")
        ex_t = torch.zeros_like(out["exist"])
        ex_t[bidx, qidx] = 1.0
        losses["exist"] = F.binary_cross_entropy_with_logits(out["exist"], ex_t)
        return losses, indices

    def weighted(self, losses: dict[str, torch.Tensor]) -> torch.Tensor:
        cfg = self.cfg
        return (cfg.w_position * losses["position"] + cfg.gamma_rotation * losses["rotation"]
                + cfg.gamma_shape * losses["shape"] + cfg.gamma_texture * losses["texture"]
                + cfg.w_exist * losses["exist"])

    def forward(self, outputs: dict, targets: dict) -> dict[str, torch.Tensor]:
        losses, indices = self.layer_losses(outputs, targets)
        aux = outputs["exist"].sum() * 0.0
        n_aux = outputs["aux_exist"].shape[0] if "aux_exist" in outputs else 0
        for layer in range(n_aux):
            out_l = {key: outputs[f"aux_{key}"][layer] for key in ("exist", "shape_logits", "texture_logits",
                                                                 "rotation", "position")}
            aux = aux + self.weighted(self.layer_losses(out_l, targets)[0])
        losses["aux"] = aux
        losses["graph"] = matched_graph_loss(outputs["edge_logits"], indices, targets)
        losses["loss"] = self.weighted(losses) + aux + self.cfg.beta * losses["graph"]
        return losses


def build_detr3d_criterion(cfg: ModelConfig) -> DETR3DCriterion:
    """The criterion with its matcher, positions normalised by the config's workspace."""
    from .detr3d import Workspace

    ws = Workspace(cfg.workspace_half, cfg.workspace_height)
    return DETR3DCriterion(cfg, DETR3DMatcher(ws.to_unit, cfg.cost_class, cfg.cost_position, cfg.cost_exist))
