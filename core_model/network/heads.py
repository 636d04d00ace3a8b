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
* :class:`MaskColour` / :class:`PixelCues` - statistics of each query's pixels under its predicted mask
  (ours: colour; with ``pixel_cues`` also pattern, edge orientation and silhouette at full resolution).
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


class PixelCues(nn.Module):
    """Statistics of each query's pixels at full image resolution, for the shape, texture and rotation heads.

    forward(images (B, K, 3, H, W) in [0, 1], mask logits (B, N, K, h, w)) -> (per query (B, N, d),
    per view (B * N * K, d)). The (detached) predicted mask, upsampled to the image, weights per-pixel
    maps: colour and its square, a Laplacian (pattern energy), Sobel gradients with their angle doubled
    and quadrupled (edge orientation modulo 180 and 90 degrees: what a box's yaw looks like in a view) and
    pixel coordinates (the silhouette's second moments: elongation and its axis). One batched product
    gives every sum. The per-view vector goes to the rotation head, its mass-weighted mean over views to
    the shape and texture heads.

    Why (measured on the shipped CPU model, docs/training.md): pooling the image to the 32 x 32 mask grid
    kept the mean colour but lost the patterns that tell 'stripes_gray' from 'gray' (8 of the 16 CLEVR
    textures share a colour with another), and the mask-pooled features gave the rotation head nothing:
    its loss stayed at the chance value 4/pi for seven epochs.
    """

    NUM = 16

    def __init__(self, d: int):
        super().__init__()
        sobel = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]]) / 8.0
        lap = torch.tensor([[0.0, 1.0, 0.0], [1.0, -4.0, 1.0], [0.0, 1.0, 0.0]])
        self.register_buffer("kernels", torch.stack([sobel, sobel.t(), lap])[:, None], persistent=False)
        self.view_proj = mlp(self.NUM, d, d, 2)
        self.query_proj = mlp(self.NUM, d, d, 2)
        for proj in (self.view_proj, self.query_proj):  # start as a no-op: a model trained without the cues
            nn.init.zeros_(proj[-1].weight)          # (``train --init-from``) predicts as before at step 0
            nn.init.zeros_(proj[-1].bias)

    def pixel_maps(self, images: torch.Tensor) -> torch.Tensor:
        """(B, K, 3, H, W) -> (B, K, C, H * W) per-pixel maps whose mask-weighted sums give the cues."""
        b, k, _, hgt, wid = images.shape
        img = images.flatten(0, 1)
        gray = img.mean(dim=1, keepdim=True)
        g = F.conv2d(F.pad(gray, (1, 1, 1, 1), mode="replicate"), self.kernels)
        gx, gy, lap = g[:, 0], g[:, 1], g[:, 2].abs()
        mag = torch.sqrt(gx * gx + gy * gy + 1e-12)
        c2, s2 = (gx * gx - gy * gy) / mag, 2 * gx * gy / mag  # |g| (cos 2t, sin 2t)
        cos2, sin2 = c2 / mag, s2 / mag
        c4, s4 = mag * (cos2 * cos2 - sin2 * sin2), mag * 2 * cos2 * sin2  # |g| (cos 4t, sin 4t)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, hgt, device=img.device, dtype=img.dtype),
                                torch.linspace(-1, 1, wid, device=img.device, dtype=img.dtype), indexing="ij")
        xs, ys = xs.expand_as(mag), ys.expand_as(mag)
        maps = torch.cat([img, img * img, torch.stack([lap, mag, c2, s2, c4, s4, xs, ys, xs * xs, ys * ys, xs * ys,
                                                       torch.ones_like(mag)], dim=1)], dim=1)
        return maps.view(b, k, maps.shape[1], hgt * wid)

    def forward(self, images: torch.Tensor, mask_logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, n, k, h, w = mask_logits.shape
        hgt, wid = images.shape[-2:]
        maps = self.pixel_maps(images)  # (B, K, 18, P)
        wts = torch.sigmoid(F.interpolate(mask_logits.detach().reshape(b * n * k, 1, h, w), size=(hgt, wid),
                                          mode="bilinear", align_corners=False)).view(b, n, k, hgt * wid)
        sums = torch.einsum("bnkp,bkcp->bnkc", wts, maps)  # (B, N, K, 18)
        mass = sums[..., 17:18].clamp(min=1e-3)
        m = sums / mass
        mean, sq = m[..., 0:3], m[..., 3:6]
        std = (sq - mean * mean).clamp(min=0).sqrt()
        lap, mag = m[..., 6:7], m[..., 7:8]
        orient = sums[..., 8:12] / sums[..., 7:8].clamp(min=1e-3)  # mean edge direction, in [-1, 1]
        mx, my = m[..., 12:13], m[..., 13:14]
        cxx, cyy, cxy = m[..., 14:15] - mx * mx, m[..., 15:16] - my * my, m[..., 16:17] - mx * my
        spread = (cxx + cyy).clamp(min=1e-6)
        anis = torch.cat([(cxx - cyy) / spread, 2 * cxy / spread], dim=-1)
        area = mass / (hgt * wid)
        view = torch.cat([mean * 2 - 1, std * 4, lap * 8, mag * 8, orient, anis, spread.sqrt() * 4,
                          (torch.log(area) + 5) / 2], dim=-1)  # (B, N, K, 16)
        vw = mass / mass.sum(dim=2, keepdim=True)
        query = (view * vw).sum(dim=2)
        return self.query_proj(query), self.view_proj(view.reshape(b * n * k, self.NUM))


def mask_pool(x: torch.Tensor, mask_logits: torch.Tensor) -> torch.Tensor:
    """Average of x (M, d, h, w) weighted by sigmoid(mask) resized to (h, w), plus the plain mean: (M, 2d)."""
    w = F.adaptive_avg_pool2d(torch.sigmoid(mask_logits).unsqueeze(1), x.shape[-2:])  # (M, 1, h, w)
    pooled = (x * w).sum(dim=(2, 3)) / w.sum(dim=(2, 3)).clamp(min=1e-4)
    return torch.cat([pooled, x.mean(dim=(2, 3))], dim=1)


class RotationHead(nn.Module):
    """forward(pooled (M, 2d), cues (M, d) or None) -> (M, 2) = (sin(m phi), cos(m phi)), not normalised."""

    def __init__(self, d: int):
        super().__init__()
        self.inp = nn.Linear(2 * d, d)
        self.res = ResidualMLP(d, 2)

    def forward(self, pooled: torch.Tensor, cues: torch.Tensor | None = None) -> torch.Tensor:
        x = self.inp(pooled)
        return self.res(torch.relu(x if cues is None else x + cues))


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
