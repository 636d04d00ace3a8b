"""Model configuration: one dataclass, stored inside every checkpoint (see docs/model.md).

Presets::

    from core_model.config import ModelConfig, preset
    cfg = preset("small")      # compact CNN, 128 px, trains on a laptop CPU (the default)
    cfg = preset("paper")      # ViT-B/16 at 224 px, d_model 256, N = 16 queries (the paper's appendix)
    cfg = preset("tiny")       # for unit tests only
    cfg = preset("detr3d")     # the paper's DETR3D baseline (core_model/network/detr3d.py), small CNN

Loss weights follow the paper's appendix: L = alpha L_count + beta L_graph + L_pose,
L_pose = L_kp + L_mask + g1 L_rot + g2 L_shape + g3 L_tex + g4 L_conf (+ w_exist L_exist, ours).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from .io import is_json_int, is_json_number


@dataclass(frozen=True)
class ModelConfig:
    name: str = "small"
    """Preset the config was built from (informational)."""
    architecture: str = "assembler"
    """'assembler' (the Neural Assembler) or 'detr3d' (the paper's DETR3D baseline, docs/model.md)."""
    backbone: str = "small"
    """Image encoder: 'small' (compact CNN trained from scratch) or 'vit-b16' (CLIP ViT-B/16)."""
    image_size: int = 128
    """Square network input (pixels); views are resized (anisotropically) to image_size x image_size."""
    d_model: int = 64
    """Feature width of every token (the paper: 256)."""
    backbone_width: int = 32
    """Base channel count of the small CNN backbone."""
    num_queries: int = 12
    """N, learned object queries (upper bound on bricks per scene)."""
    dec_layers: int = 2
    nheads: int = 4
    dim_feedforward: int = 128
    dropout: float = 0.0
    texture_size: int = 64
    """Texture templates are resized to this before the texture CNN (the paper: 224)."""
    texture_width: int = 16
    """Base width of the ResNet-18-style texture CNN (64 = the real ResNet-18)."""
    pointnet_width: int = 64
    heatmap_upsample: int = 2
    """Deconvolution factor of the keypoint/mask heads over the feature map (feature stride / this)."""
    heatmap_sigma: float = 1.0
    """Std of the Gaussian keypoint target, in heatmap cells."""
    use_consensus: bool = True
    """Ablation: disperse the scene consensus g over the image features (off = skip both products)."""
    num_views: int = 4
    """K views per scene when training (2, 3 or 4; a random K-subset) and validating (the first K);
    inference (``LoadedModel.run``) uses every view of the scene."""
    num_shapes: int = 0
    """Learned shape-class weights beside the template similarity: the library's shape count (training
    sets it from the data's library; 0 = template similarity only)."""
    num_textures: int = 0
    """The same for textures."""
    pixel_cues: bool = False
    """Ours: colour, pattern, edge-orientation and silhouette statistics of each query's pixels at full
    image resolution, fed to the shape, texture and rotation heads (docs/model.md). False in checkpoints
    from before it existed; on in every preset."""
    order_head: str = "gcn"
    """'gcn' (the paper's relation GCN) or 'lstm' (a BiLSTM edge head over the query slots, still pairwise
    edges: not the paper's sequence LSTM baseline; docs/model.md)."""
    gcn_layers: int = 2
    # loss weights (paper appendix) and ours
    alpha: float = 0.2
    beta: float = 0.5
    gamma_rotation: float = 0.1
    gamma_shape: float = 0.1
    gamma_texture: float = 0.1
    gamma_confidence: float = 0.1
    w_exist: float = 1.0
    """Weight of the objectness BCE (not in the paper, see docs/model.md)."""
    focal_alpha: float = 0.25
    # matcher cost weights
    cost_class: float = 1.0
    cost_keypoint: float = 5.0
    cost_mask: float = 1.0
    cost_exist: float = 1.0
    # DETR3D only (architecture 'detr3d')
    workspace_half: float = 4.0
    """DETR3D: reference points span x, y in [-workspace_half, workspace_half] (world units)."""
    workspace_height: float = 8.0
    """DETR3D: reference points span z in [0, workspace_height] (world units)."""
    w_position: float = 5.0
    """DETR3D: weight of the L1 loss on the centre in workspace-normalised coordinates (DETR's box L1: 5)."""
    cost_position: float = 5.0
    """DETR3D: matcher weight of that L1 distance."""

    @property
    def feature_stride(self) -> int:
        return 16 if self.backbone == "vit-b16" else 8

    @property
    def feature_size(self) -> int:
        """Side of the feature map F^k (cells)."""
        return self.image_size // self.feature_stride

    @property
    def heatmap_size(self) -> int:
        """Side of the predicted keypoint heatmap and mask (cells)."""
        return self.feature_size * self.heatmap_upsample

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """Build from a dict; unknown keys raise ValueError (an incompatible checkpoint)."""
        if not isinstance(d, dict):
            raise ValueError(f"expected a dict of fields, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        extra = sorted(str(k) for k in set(d) - known)
        if extra:
            raise ValueError(f"unknown config fields {extra}")
        cfg = cls(**d)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Check every field's type and bounds (ValueError "field: what is wrong"): a checkpoint's config
        is user input, and an absurd value (``image_size: 10**6``) would otherwise allocate terabytes."""
        for f in fields(self):
            _check_field(f.name, getattr(self, f.name))
        if self.backbone not in ("small", "vit-b16"):
            raise ValueError(f"backbone: expected 'small' or 'vit-b16', got {self.backbone!r}")
        if self.architecture not in ("assembler", "detr3d"):
            raise ValueError(f"architecture: expected 'assembler' or 'detr3d', got {self.architecture!r}")
        if self.order_head not in ("gcn", "lstm"):
            raise ValueError(f"order_head: expected 'gcn' or 'lstm', got {self.order_head!r}")
        if self.num_views < 1:
            raise ValueError(f"num_views: must be >= 1, got {self.num_views}")
        if self.backbone == "vit-b16" and self.image_size != 224:
            raise ValueError(f"image_size: vit-b16 needs 224, got {self.image_size}")
        if self.image_size % self.feature_stride:
            raise ValueError(f"image_size: must be a multiple of {self.feature_stride}, got {self.image_size}")
        if self.d_model % self.nheads:
            raise ValueError(f"d_model ({self.d_model}) must be divisible by nheads ({self.nheads})")

    def replace(self, **kw) -> "ModelConfig":
        cfg = replace(self, **kw)
        cfg.validate()
        return cfg


#: Inclusive bounds of every numeric field: generous for real models (the paper preset is well inside),
#: small enough that no config can ask for more memory than a workstation has.
FIELD_BOUNDS: dict[str, tuple[float, float]] = {
    "image_size": (16, 1024), "d_model": (1, 2048), "backbone_width": (1, 512), "num_queries": (1, 256),
    "dec_layers": (1, 24), "nheads": (1, 64), "dim_feedforward": (1, 16384), "dropout": (0.0, 0.99),
    "texture_size": (8, 512), "texture_width": (1, 256), "pointnet_width": (1, 1024), "heatmap_upsample": (1, 16),
    "heatmap_sigma": (1e-3, 100.0), "num_views": (1, 64), "num_shapes": (0, 10000), "num_textures": (0, 10000),
    "gcn_layers": (1, 24), "focal_alpha": (0.0, 1.0), "workspace_half": (1e-3, 1e4), "workspace_height": (1e-3, 1e4),
}
_WEIGHT_BOUNDS = (0.0, 1e6)  # loss and matcher weights: alpha, beta, gamma_*, w_exist, cost_*
_FIELD_TYPES = {f.name: f.type for f in fields(ModelConfig)}  # "int" | "float" | "bool" | "str"


def _check_field(name: str, value) -> None:
    """ValueError "name: expected ..., got ..." when ``value`` has the wrong type or leaves the bounds."""
    kind = _FIELD_TYPES[name]
    if kind == "str":
        if not isinstance(value, str) or len(value) > 64:
            raise ValueError(f"{name}: expected a string (at most 64 characters), got {value!r:.80}")
        return
    if kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected true or false, got {value!r:.80}")
        return
    lo, hi = FIELD_BOUNDS.get(name, _WEIGHT_BOUNDS)
    if kind == "int":
        if not (is_json_int(value) and lo <= value <= hi):
            raise ValueError(f"{name}: expected an integer in [{lo}, {hi}], got {value!r:.80}")
        return
    if not (is_json_number(value) and lo <= value <= hi):
        raise ValueError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {value!r:.80}")


PRESETS: dict[str, ModelConfig] = {
    "small": ModelConfig(pixel_cues=True),
    "paper": ModelConfig(
        name="paper", backbone="vit-b16", image_size=224, d_model=256, num_queries=16, dec_layers=3,
        nheads=8, dim_feedforward=1024, dropout=0.1, texture_size=224, texture_width=64, pointnet_width=128,
        heatmap_upsample=4, pixel_cues=True,
    ),
    "tiny": ModelConfig(
        name="tiny", image_size=64, d_model=32, backbone_width=16, num_queries=6, dec_layers=1, nheads=2,
        dim_feedforward=64, texture_size=32, texture_width=8, pointnet_width=32,
        pixel_cues=True,
    ),
    # The paper's DETR3D baseline on the small preset's backbone and width: 3 decoder layers of reference-point
    # feature sampling, no templates, masks, keypoints or consensus; class and rotation heads weighted as DETR's
    # classification (1), the centre L1 as DETR's box L1 (5).
    "detr3d": ModelConfig(
        name="detr3d", architecture="detr3d", dec_layers=3, gamma_rotation=1.0, gamma_shape=1.0,
        gamma_texture=1.0, use_consensus=False,
    ),
}


def preset(name: str, **overrides) -> ModelConfig:
    """A preset ('small', 'paper', 'tiny', 'detr3d') with optional field overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown config preset {name!r} (choose from {', '.join(PRESETS)})")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
