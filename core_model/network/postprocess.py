"""Network outputs (a batch of tensors) -> one :class:`~core_model.prediction.RawOutputs` per scene.

Keypoints: the heatmap peak with a parabolic sub-cell refinement, converted to pixels of each view's own
image (cell (x, y) -> ((x + 0.5) W / Wh - 0.5, (y + 0.5) H / Hh - 0.5)). Masks: logits bilinearly
upsampled to the image size, then the sigmoid. Rotation: normalised to a unit (sin, cos) vector.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..prediction import RawOutputs
from .keypoints import cells_to_pixels, peak_subpixel


@torch.no_grad()
def to_raw_outputs(out: dict[str, torch.Tensor], view_sizes: list[list[tuple[int, int]]]) -> list[RawOutputs]:
    """``out``: the NeuralAssembler dict for B scenes; ``view_sizes[b][k]`` = (W, H) of scene b's view k."""
    results = []
    b_count = out["exist"].shape[0]
    for b in range(b_count):
        sizes = view_sizes[b]
        if len(set(sizes)) != 1:
            raise ValueError(f"all views of a scene must have the same image size, got {sorted(set(sizes))}")
        w, h = sizes[0]
        heat = torch.sigmoid(out["heatmap"][b].float())  # (N, K, Hh, Wh)
        cells, score = peak_subpixel(heat)
        kps = cells_to_pixels(cells, heat.shape[-2:], (w, h))
        n, k, hh, wh = heat.shape
        masks = torch.sigmoid(F.interpolate(out["mask"][b].float().reshape(n * k, 1, hh, wh), size=(h, w),
                                            mode="bilinear", align_corners=False)).view(n, k, h, w)
        rot = F.normalize(out["rotation"][b].float(), dim=-1)
        edge = torch.sigmoid(out["edge_logits"][b].float())
        edge.fill_diagonal_(0.0)
        results.append(RawOutputs(
            exist=torch.sigmoid(out["exist"][b]).numpy().astype(np.float32),
            count=float(out["count"][b]),
            shape_probs=out["shape_logits"][b].softmax(-1).numpy().astype(np.float32),
            texture_probs=out["texture_logits"][b].softmax(-1).numpy().astype(np.float32),
            keypoints=kps.numpy().astype(np.float64),
            keypoint_score=score.numpy().astype(np.float32),
            masks=masks.numpy().astype(np.float32),
            rotation=rot.numpy().astype(np.float32),
            confidence=out["confidence"][b].float().numpy().astype(np.float32),
            edge_probs=edge.numpy().astype(np.float32),
        ))
    return results
