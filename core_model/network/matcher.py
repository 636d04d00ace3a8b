"""Hungarian matching of the N queries to the M true bricks of each scene (as DETR's models/matcher.py).

cost[n, m] = c_class * -(p_shape[n, s_m] + p_texture[n, t_m]) / 2
           + c_kp    * mean over views where m's keypoint is visible of |soft_argmax(heat_nk) - kp_mk|_1
           + c_mask  * mean over views of the dice distance between sigmoid(mask_nk) and mask_mk
           + c_exist * -sigmoid(exist_n)
solved with scipy.optimize.linear_sum_assignment.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from .keypoints import soft_argmax


def dice_cost(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """pred (N, K, P) probabilities, target (M, K, P) -> (N, M) mean over views of 1 - dice."""
    inter = torch.einsum("nkp,mkp->nmk", pred, target)
    den = pred.sum(-1)[:, None, :] + target.sum(-1)[None, :, :]
    return (1 - (2 * inter + 1) / (den + 1)).mean(-1)


def match_per_scene(valid: torch.Tensor, cost_of) -> list[tuple[np.ndarray, np.ndarray]]:
    """Hungarian assignment (scipy) scene by scene.

    ``valid`` (B, Mmax) marks the real bricks (the first M of each scene); ``cost_of(b, M)`` gives scene b's
    (N queries, M bricks) cost. Returns per scene (query indices (M,), brick indices (M,)) sorted by brick.
    """
    out = []
    for b in range(valid.shape[0]):
        m = int(valid[b].sum())
        if m == 0:
            out.append((np.zeros(0, np.int64), np.zeros(0, np.int64)))
            continue
        q, t = linear_sum_assignment(cost_of(b, m).cpu().numpy())
        order = np.argsort(t)
        out.append((q[order].astype(np.int64), t[order].astype(np.int64)))
    return out


class HungarianMatcher(nn.Module):
    def __init__(self, cost_class: float = 1.0, cost_keypoint: float = 5.0, cost_mask: float = 1.0,
                 cost_exist: float = 1.0):
        super().__init__()
        self.cost_class, self.cost_keypoint, self.cost_mask, self.cost_exist = cost_class, cost_keypoint, cost_mask, cost_exist

    @torch.no_grad()
    def forward(self, outputs: dict, targets: dict) -> list[tuple[np.ndarray, np.ndarray]]:
        """outputs: the network dict; targets: a collated batch (``valid`` (B, N) marks real bricks).

        Returns per scene (query indices (M,), brick indices (M,)), brick indices sorted.
        """
        def cost_of(b: int, m: int) -> torch.Tensor:
            ps = outputs["shape_logits"][b].softmax(-1)[:, targets["shape"][b, :m]]  # (N, M)
            pt = outputs["texture_logits"][b].softmax(-1)[:, targets["texture"][b, :m]]
            c_cls = -(ps + pt) / 2
            kp = soft_argmax(outputs["heatmap"][b].float())  # (N, K, 2)
            gt = targets["keypoints"][b, :m]  # (M, K, 2)
            w = targets["kp_valid"][b, :m].float()  # (M, K)
            dist = (kp[:, None] - gt[None]).abs().sum(-1)  # (N, M, K)
            c_kp = (dist * w[None]).sum(-1) / w.sum(-1).clamp(min=1)[None]
            pm = outputs["mask"][b].sigmoid().flatten(2).float()  # (N, K, P)
            c_mask = dice_cost(pm, targets["mask"][b, :m].flatten(2))
            c_ex = -outputs["exist"][b].sigmoid()[:, None]
            return self.cost_class * c_cls + self.cost_keypoint * c_kp + self.cost_mask * c_mask + self.cost_exist * c_ex

        return match_per_scene(targets["valid"], cost_of)
