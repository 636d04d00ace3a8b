"""Library templates as visual prompts (section 3.2): shape point clouds and texture images -> d_model.

* :class:`PointNet` - shared per-point MLP + max pooling (Qi et al. 2017), (S, 1024, 3) -> (S, d).
* :class:`TextureCNN` - ResNet-18 layout (4 stages x 2 basic blocks) of a configurable base width
  (64 = ResNet-18), (T, 3, R, R) -> (T, d).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class PointNet(nn.Module):
    """forward(points (S, P, 3)) -> (S, d). Points are centred and scaled per library, not per shape,
    so that size differences between shapes stay visible to the network."""

    def __init__(self, d_model: int, width: int = 64):
        super().__init__()
        w = width
        self.mlp = nn.Sequential(nn.Conv1d(3, w, 1), nn.ReLU(inplace=True), nn.Conv1d(w, 2 * w, 1), nn.ReLU(inplace=True),
                                 nn.Conv1d(2 * w, 4 * w, 1))
        self.head = nn.Sequential(nn.Linear(4 * w, 2 * w), nn.ReLU(inplace=True), nn.Linear(2 * w, d_model))
        # The bricks differ mostly in their extents; give the bounding box and spread of the cloud a direct
        # path (at initialisation the max-pooled features of the six CLEVR shapes have cosine 0.999).
        self.extent = nn.Sequential(nn.Linear(6, d_model), nn.ReLU(inplace=True), nn.Linear(d_model, d_model))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        x = self.mlp(points.transpose(1, 2))  # (S, 4w, P)
        stats = torch.cat([points.amax(dim=1) - points.amin(dim=1), points.std(dim=1)], dim=1) * 2.0
        return self.head(x.max(dim=2).values) + self.extent(stats)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.GroupNorm(min(8, cout), cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.GroupNorm(min(8, cout), cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.GroupNorm(min(8, cout), cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idt = x if self.down is None else self.down(x)
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(idt + self.bn2(self.conv2(y)))


class TextureCNN(nn.Module):
    """ResNet-18-style CNN. forward(images (T, 3, R, R) in [0, 1]) -> (T, d)."""

    def __init__(self, d_model: int, width: int = 64):
        super().__init__()
        w = width
        self.stem = nn.Sequential(nn.Conv2d(3, w, 7, 2, 3, bias=False), nn.GroupNorm(min(8, w), w), nn.ReLU(inplace=True),
                                  nn.MaxPool2d(3, 2, 1))
        layers, cin = [], w
        for i, c in enumerate((w, 2 * w, 4 * w, 8 * w)):
            layers += [BasicBlock(cin, c, 1 if i == 0 else 2), BasicBlock(c, c, 1)]
            cin = c
        self.layers = nn.Sequential(*layers)
        self.fc = nn.Linear(8 * w, d_model)
        # Colour is a texture's defining trait, and GroupNorm removes much of it from the CNN path: the
        # per-channel mean and spread of the image get their own MLP, added to the pooled features.
        # (Without it the 16 CLEVR texture templates collapsed to one feature, cosine 0.9998, and the
        # texture classifier stayed at chance.)
        self.color = nn.Sequential(nn.Linear(6, d_model), nn.ReLU(inplace=True), nn.Linear(d_model, d_model))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.layers(self.stem((images - 0.5) * 2.0))
        stats = torch.cat([images.mean(dim=(2, 3)) * 2.0 - 1.0, images.std(dim=(2, 3)) * 4.0], dim=1)
        return self.fc(x.mean(dim=(2, 3))) + self.color(stats)


class TemplateEncoder(nn.Module):
    """forward(points (S, P, 3), textures (T, 3, R0, R0) uint8-range or [0, 1]) -> (S_feat (S, d), T_feat (T, d))."""

    def __init__(self, d_model: int, pointnet_width: int, texture_width: int, texture_size: int):
        super().__init__()
        self.pointnet = PointNet(d_model, pointnet_width)
        self.cnn = TextureCNN(d_model, texture_width)
        self.texture_size = texture_size

    def forward(self, points: torch.Tensor, textures: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if textures.shape[-1] != self.texture_size:
            textures = F.interpolate(textures, size=(self.texture_size, self.texture_size), mode="area")
        return self.pointnet(points), self.cnn(textures)
