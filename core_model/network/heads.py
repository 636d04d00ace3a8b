"""Prediction heads (sections 3.2-3.5).

* :class:`ObjectConditioning` - object-conditioned image features F_i^k = LI(F^k, f_i^k), then the
  consensus again. LI is a linear interpolation, with a learned per-channel weight lambda, between the
  image feature and its CLIPSeg-style FiLM conditioning on the node feature (docs/model.md).
* :class:`CountHead` - two-layer residual conv over the features averaged over queries and views.
* :class:`LibraryClassifier` - 3-layer MLP, logits = scaled cosine similarity to the template features,
  so the classifier follows the library it is given.
* :class:`DenseHead` - deconvolution to the keypoint heatmap and the mask logits.
* :class:`RotationHead` - two-layer residual MLP on mask-pooled conditioned features -> (sin, cos).
* :class:`ConfidenceHead` - 3-layer MLP -> predicted IoU of the mask, per view.
* :class:`ExistHead` - objectness logit per query (ours: which queries are bricks).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .backbone import ResBlock


def mlp(d_in: int, d_hidden: int, d_out: int, layers: int = 3) -> nn.Sequential:
    mods: list[nn.Module] = []
    d = d_in
    for _ in range(layers - 1):
        mods += [nn.Linear(d, d_hidden), nn.ReLU(inplace=True)]
        d = d_hidden
    mods.append(nn.Linear(d, d_out))
    return nn.Sequential(*mods)


class ObjectConditioning(nn.Module):
    """forward(feats (B, K, d, h, w), f_view (B, K, N, d)) -> (B, K, N, d, h, w)."""

    def __init__(self, d: int):
        super().__init__()
        self.film_mul = nn.Linear(d, d)
        self.film_add = nn.Linear(d, d)
        self.lam = nn.Parameter(torch.zeros(d))  # sigmoid(0) = 0.5: halfway between image and conditioned

    def forward(self, feats: torch.Tensor, f_view: torch.Tensor) -> torch.Tensor:
        x = feats.unsqueeze(2)  # (B, K, 1, d, h, w)
        mul = self.film_mul(f_view)[..., None, None]
        add = self.film_add(f_view)[..., None, None]
        lam = torch.sigmoid(self.lam).view(1, 1, 1, -1, 1, 1)
        return (1 - lam) * x + lam * (x * (1 + mul) + add)


class CountHead(nn.Module):
    """forward(cond (B, K, N, d, h, w)) -> count (B,) >= 0."""

    def __init__(self, d: int):
        super().__init__()
        self.block = ResBlock(d)
        self.out = nn.Linear(d, 1)

    def forward(self, cond: torch.Tensor) -> torch.Tensor:
        scene = cond.mean(dim=2).mean(dim=1)  # (B, d, h, w): mean over queries, then over views
        return F.softplus(self.out(self.block(scene).mean(dim=(2, 3)))).squeeze(-1)


class LibraryClassifier(nn.Module):
    """forward(f (B, N, d), templates (C, d)) -> logits (B, N, C)."""

    def __init__(self, d: int, num_classes: int = 0):
        super().__init__()
        self.mlp = mlp(d, d, d, 3)
        self.tmpl = nn.Linear(d, d)
        self.logit_scale = nn.Parameter(torch.tensor(math.log(10.0)))
        # Learned class weights beside the template similarity (num_classes = the library's size; 0 = none).
        # Template similarity alone sits on a saddle: when the object features carry no colour yet, the
        # cross-entropy pulls every texture template towards the same mean feature, the templates
        # collapse, and then the gradient to the object features vanishes (measured: texture accuracy at
        # chance after three CPU epochs, templates at cosine 0.9998).
        self.classes = nn.Linear(d, num_classes) if num_classes > 0 else None

    def forward(self, f: torch.Tensor, templates: torch.Tensor) -> torch.Tensor:
        h = self.mlp(f)
        q = F.normalize(h, dim=-1)
        t = F.normalize(self.tmpl(templates), dim=-1)
        logits = self.logit_scale.exp().clamp(max=100) * q @ t.t()
        if self.classes is not None and self.classes.out_features == logits.shape[-1]:
            logits = logits + self.classes(h)
        return logits


class DenseHead(nn.Module):
    """forward(x (M, d, h, w)) -> (heatmap logits (M, u*h, u*w), mask logits (M, u*h, u*w)), u = upsample."""

    def __init__(self, d: int, upsample: int):
        super().__init__()
        mods: list[nn.Module] = [nn.Conv2d(d, d, 3, padding=1), nn.ReLU(inplace=True)]
        c = d
        for _ in range(int(round(math.log2(upsample)))):
            mods += [nn.ConvTranspose2d(c, max(c // 2, 16), 4, stride=2, padding=1), nn.ReLU(inplace=True)]
            c = max(c // 2, 16)
        self.body = nn.Sequential(*mods)
        self.out = nn.Conv2d(c, 2, 3, padding=1)
        nn.init.constant_(self.out.bias, -2.19)  # prior 0.1 (CenterNet / focal-loss init)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y = self.out(self.body(x))
        return y[:, 0], y[:, 1]


class ResidualMLP(nn.Module):
    """Two residual layers then a linear output. (M, d) -> (M, d_out)."""

    def __init__(self, d: int, d_out: int):
        super().__init__()
        self.l1 = nn.Sequential(nn.Linear(d, d), nn.ReLU(inplace=True), nn.Linear(d, d))
        self.l2 = nn.Sequential(nn.Linear(d, d), nn.ReLU(inplace=True), nn.Linear(d, d))
        self.out = nn.Linear(d, d_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.relu(x + self.l1(x))
        x = torch.relu(x + self.l2(x))
        return self.out(x)


class MaskColour(nn.Module):
    """forward(images (B, K, 3, H, W) in [0, 1], mask logits (B, N, K, h, w)) -> (B, N, d).

    The mean and spread of each query's pixels under its (detached) predicted masks over all views, as a
    feature for the texture classifier. Measured: without it the decoder's object features carried no
    usable colour on the CPU budget (texture loss stayed at ln 16 for an epoch even with learned class
    weights), although colour is what tells most textures apart.
    """

    def __init__(self, d: int):
        super().__init__()
        self.proj = nn.Sequential(nn.Linear(6, d), nn.ReLU(inplace=True), nn.Linear(d, d))

    def forward(self, images: torch.Tensor, mask_logits: torch.Tensor) -> torch.Tensor:
        b, n, k, h, w = mask_logits.shape
        img = F.adaptive_avg_pool2d(images.flatten(0, 1), (h, w)).view(b, 1, k, 3, h, w)
        wts = torch.sigmoid(mask_logits.detach()).unsqueeze(3)  # (B, N, K, 1, h, w)
        mass = wts.sum(dim=(2, 4, 5)).clamp(min=1e-4)  # (B, N, 1)
        mean = (img * wts).sum(dim=(2, 4, 5)) / mass  # (B, N, 3)
        var = ((img - mean[:, :, None, :, None, None]) ** 2 * wts).sum(dim=(2, 4, 5)) / mass
        return self.proj(torch.cat([mean * 2.0 - 1.0, var.clamp(min=0).sqrt() * 4.0], dim=-1))


def mask_pool(x: torch.Tensor, mask_logits: torch.Tensor) -> torch.Tensor:
    """Average of x (M, d, h, w) weighted by sigmoid(mask) resized to (h, w), plus the plain mean: (M, 2d)."""
    w = F.adaptive_avg_pool2d(torch.sigmoid(mask_logits).unsqueeze(1), x.shape[-2:])  # (M, 1, h, w)
    pooled = (x * w).sum(dim=(2, 3)) / w.sum(dim=(2, 3)).clamp(min=1e-4)
    return torch.cat([pooled, x.mean(dim=(2, 3))], dim=1)


class RotationHead(nn.Module):
    """forward(pooled (M, 2d)) -> (M, 2) = (sin(m phi), cos(m phi)), not normalised."""

    def __init__(self, d: int):
        super().__init__()
        self.inp = nn.Linear(2 * d, d)
        self.res = ResidualMLP(d, 2)

    def forward(self, pooled: torch.Tensor) -> torch.Tensor:
        return self.res(torch.relu(self.inp(pooled)))


class ConfidenceHead(nn.Module):
    """forward(pooled (M, 2d), f_view (M, d)) -> (M,) in (0, 1)."""

    def __init__(self, d: int):
        super().__init__()
        self.mlp = mlp(3 * d, d, 1, 3)

    def forward(self, pooled: torch.Tensor, f_view: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.mlp(torch.cat([pooled, f_view], dim=1))).squeeze(-1)


class ExistHead(nn.Module):
    """forward(f (B, N, d)) -> objectness logits (B, N)."""

    def __init__(self, d: int):
        super().__init__()
        self.mlp = mlp(d, d, 1, 2)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.mlp(f).squeeze(-1)
