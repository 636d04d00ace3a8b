"""The one home of "which network": ``ModelConfig.architecture`` -> its network, data, criterion and call.

    from core_model.network.architectures import build_network, architecture_parts, forward_batch
    model = build_network(cfg)                                    # NeuralAssembler or DETR3D, fresh weights
    dataset_cls, collate_fn, build_criterion = architecture_parts(cfg)
    outputs = forward_batch(model, batch, points, textures)       # on a collate_fn batch

'assembler' is the Neural Assembler (assembler.py); 'detr3d' the paper's DETR3D baseline (detr3d.py), whose
batches also carry the cameras of their views (detr3d_io.py) and which reads no library templates.
"""

from __future__ import annotations

import os

import torch

from ..config import ModelConfig


def build_network(cfg: ModelConfig, backbone_weights: str | os.PathLike | None = None) -> torch.nn.Module:
    """The network ``cfg.architecture`` names, freshly initialised."""
    if cfg.architecture == "detr3d":
        from .detr3d import DETR3D

        return DETR3D(cfg, backbone_weights)
    from .assembler import NeuralAssembler

    return NeuralAssembler(cfg, backbone_weights)


def architecture_parts(cfg: ModelConfig) -> tuple[type, object, object]:
    """(dataset class, collate function, criterion builder ``cfg -> criterion``) of ``cfg.architecture``."""
    if cfg.architecture == "detr3d":
        from .detr3d_criterion import build_detr3d_criterion
        from .detr3d_io import DETR3DSceneDataset, detr3d_collate

        return DETR3DSceneDataset, detr3d_collate, build_detr3d_criterion
    from ..data import SceneDataset, collate
    from .criterion import build_criterion

    return SceneDataset, collate, build_criterion


def forward_batch(net: torch.nn.Module, batch: dict, points: torch.Tensor, textures: torch.Tensor) -> dict:
    """The network (or its DDP wrapper) on a collated batch: DETR3D reads the batch's cameras, the Neural
    Assembler the library's templates (``points`` (S, P, 3), ``textures`` (T, 3, R, R))."""
    if (net.module if hasattr(net, "module") else net).cfg.architecture == "detr3d":
        from .detr3d_io import forward_batch as detr3d_forward

        return detr3d_forward(net, batch)
    return net(batch["images"], points=points, textures=textures)
