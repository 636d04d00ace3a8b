"""Image encoders: one view -> feature map F^k (B, C, h, w) and global vector v^k (B, C).

Two backbones behind one interface (:func:`build_backbone`):

* :class:`SmallCNN` - compact residual CNN (stride 8, GroupNorm) trained from scratch; trains on a CPU.
* :class:`ViTB16` - the paper's CLIP ViT-B/16 at 224x224: 768 x (196 + 1) tokens projected to d_model
  by one linear layer; the CLS token gives v^k. Weights come from a local OpenAI-CLIP-format file
  (``visual.*`` keys, a plain state dict or the TorchScript archive); nothing is downloaded.

Every parameter a backbone creates takes part in the loss (DistributedDataParallel needs that): CLIP's
joint-embedding projection ``visual.proj`` is not created (the file's tensor is ignored), and the small
CNN's global head exists only when the scene consensus uses v^k.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from pathlib import Path

import torch
from torch import nn

from ..errors import InputError

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


class BackboneWeightsError(InputError):
    """The backbone weight file is missing or does not fit; one line naming the file."""


def _gn(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(8, c), c)


class ResBlock(nn.Module):
    """Two 3x3 convs with a residual connection. (B, C, h, w) -> (B, C, h, w)."""

    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(c, c, 3, padding=1, bias=False), _gn(c), nn.ReLU(inplace=True),
                                  nn.Conv2d(c, c, 3, padding=1, bias=False), _gn(c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x + self.body(x))


class SmallCNN(nn.Module):
    """Compact CNN, stride 8.

    forward(images (B, 3, H, W) in [0, 1]) -> (F (B, d, H/8, W/8), v (B, d)); v is None when built with
    ``global_head=False`` (the no-consensus ablation, where nothing reads v).
    """

    stride = 8

    def __init__(self, d_model: int, width: int = 32, global_head: bool = True):
        super().__init__()
        w = width

        def down(cin: int, cout: int) -> nn.Sequential:
            return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False), _gn(cout), nn.ReLU(inplace=True))

        self.body = nn.Sequential(down(3, w), ResBlock(w), down(w, 2 * w), ResBlock(2 * w), down(2 * w, 4 * w),
                                  ResBlock(4 * w), ResBlock(4 * w))
        self.proj = nn.Conv2d(4 * w, d_model, 1)
        self.global_proj = nn.Linear(4 * w, d_model) if global_head else None
        self.register_buffer("mean", torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        x = self.body((images - self.mean) * 2.0)
        return self.proj(x), (self.global_proj(x.mean(dim=(2, 3))) if self.global_proj is not None else None)


# ----------------------------------------------------------------------------- ViT-B/16 (CLIP layout)


class QuickGELU(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(1.702 * x)


class ResidualAttentionBlock(nn.Module):
    """CLIP's transformer block (pre-norm). (L, B, D) -> (L, B, D)."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        self.attn = nn.MultiheadAttention(width, heads)
        self.ln_1 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(OrderedDict([("c_fc", nn.Linear(width, 4 * width)), ("gelu", QuickGELU()),
                                              ("c_proj", nn.Linear(4 * width, width))]))
        self.ln_2 = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.ln_1(x)
        x = x + self.attn(h, h, h, need_weights=False)[0]
        return x + self.mlp(self.ln_2(x))


class Transformer(nn.Module):
    def __init__(self, width: int, layers: int, heads: int):
        super().__init__()
        self.resblocks = nn.Sequential(*[ResidualAttentionBlock(width, heads) for _ in range(layers)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.resblocks(x)


class VisionTransformer(nn.Module):
    """CLIP's visual transformer with the same parameter names (``conv1``, ``class_embedding``, ...),
    without CLIP's output projection ``proj`` (width -> 512 joint embedding): we use the tokens only.

    forward(images (B, 3, R, R) normalised) -> tokens (B, 1 + (R/p)^2, width) after ``ln_post``.
    """

    def __init__(self, resolution: int = 224, patch: int = 16, width: int = 768, layers: int = 12, heads: int = 12):
        super().__init__()
        self.conv1 = nn.Conv2d(3, width, patch, stride=patch, bias=False)
        scale = width ** -0.5
        self.class_embedding = nn.Parameter(scale * torch.randn(width))
        self.positional_embedding = nn.Parameter(scale * torch.randn((resolution // patch) ** 2 + 1, width))
        self.ln_pre = nn.LayerNorm(width)
        self.transformer = Transformer(width, layers, heads)
        self.ln_post = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv1(x).flatten(2).transpose(1, 2)  # (B, L, width)
        cls = self.class_embedding.to(x.dtype).expand(x.shape[0], 1, -1)
        x = torch.cat([cls, x], dim=1) + self.positional_embedding.to(x.dtype)
        x = self.transformer(self.ln_pre(x).transpose(0, 1)).transpose(0, 1)
        return self.ln_post(x)


def read_clip_visual_state(path: str | Path) -> dict[str, torch.Tensor]:
    """The ``visual.*`` tensors of an OpenAI-CLIP file (state dict or TorchScript), prefix stripped
    (``proj``, the joint-embedding projection, is among them; :func:`load_clip_visual` ignores it)."""
    p = Path(path)
    if not p.is_file():
        raise BackboneWeightsError(f"{p}: backbone weight file not found")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - OpenAI's released files are TorchScript archives
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                obj = torch.jit.load(str(p), map_location="cpu").state_dict()
        except Exception as e:  # noqa: BLE001
            raise BackboneWeightsError(f"{p}: not a torch state dict or TorchScript file ({type(e).__name__})") from None
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise BackboneWeightsError(f"{p}: expected a state dict, got {type(obj).__name__}")
    if any(k.startswith("visual.") for k in obj):
        obj = {k[len("visual."):]: v for k, v in obj.items() if k.startswith("visual.")}
    return {k: v for k, v in obj.items() if isinstance(v, torch.Tensor)}


def load_clip_visual(vit: VisionTransformer, path: str | Path) -> None:
    """Copy CLIP visual weights from ``path`` into ``vit`` (the tensors ``vit`` has; others such as ``proj``
    are ignored); raise BackboneWeightsError if they do not fit."""
    state = read_clip_visual_state(path)
    own = vit.state_dict()
    missing = [k for k in own if k not in state]
    if missing:
        more = f" (and {len(missing) - 3} more)" if len(missing) > 3 else ""
        raise BackboneWeightsError(f"{path}: not a CLIP ViT-B/16 visual state dict: missing {', '.join(missing[:3])}{more}")
    for k, v in own.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise BackboneWeightsError(f"{path}: tensor {k} has shape {list(state[k].shape)}, "
                                       f"ViT-B/16 expects {list(v.shape)}")
    vit.load_state_dict({k: state[k].float() for k in own}, strict=True)


class ViTB16(nn.Module):
    """The paper's encoder: CLIP ViT-B/16 + one linear layer 768 -> d_model over all 197 tokens.

    forward(images (B, 3, 224, 224) in [0, 1]) -> (F (B, d, 14, 14), v (B, d)).
    """

    stride = 16

    def __init__(self, d_model: int, weights: str | Path | None = None, **vit_kwargs):
        super().__init__()
        self.vit = VisionTransformer(**vit_kwargs)
        if weights is not None:
            load_clip_visual(self.vit, weights)
        self.proj = nn.Linear(self.vit.ln_post.normalized_shape[0], d_model)
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        tok = self.proj(self.vit((images - self.mean) / self.std))  # (B, 1 + h*w, d)
        b, n, d = tok.shape
        s = int(round((n - 1) ** 0.5))
        fmap = tok[:, 1:].transpose(1, 2).reshape(b, d, s, s)
        return fmap, tok[:, 0]


#: Architecture of the ``vit-b16`` backbone (CLIP ViT-B/16: 224 px, 16 px patches, width 768, 12 layers of
#: 12 heads): the shapes a CLIP weight file must have. Tests swap in a narrow variant to stay cheap.
VIT_B16 = {"resolution": 224, "patch": 16, "width": 768, "layers": 12, "heads": 12}


def build_backbone(cfg, weights: str | Path | None = None) -> nn.Module:
    """The encoder named by ``cfg.backbone``; ``weights`` (CLIP file) only for vit-b16.

    The small CNN gets its global head (v^k) only when ``cfg.use_consensus`` (nothing else reads v^k).
    """
    if cfg.backbone == "small":
        if weights is not None:
            raise BackboneWeightsError(f"{weights}: --backbone-weights applies to the vit-b16 backbone only")
        return SmallCNN(cfg.d_model, cfg.backbone_width, global_head=cfg.use_consensus)
    return ViTB16(cfg.d_model, weights, **VIT_B16)
