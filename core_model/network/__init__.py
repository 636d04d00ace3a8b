"""The Neural Assembler network (one concept per file, as in DETR).

    backbone.py   image encoder per view: SmallCNN | ViTB16 (CLIP weights from a local file)
    consensus.py  scene consensus g and its channel-wise dispersion
    templates.py  PointNet (shapes) and ResNet-18-style CNN (textures) -> template features
    position.py   2D sine positional encoding
    decoder.py    FS-DETR-style decoder over [S, T, O] queries
    heads.py      object conditioning, count, shape/texture, heatmap/mask, rotation, confidence, exist
    relation.py   relation GCN (or the BiLSTM edge head over query slots) -> edge logits
    assembler.py  NeuralAssembler
    matcher.py    Hungarian matching of queries to true bricks
    criterion.py  SetCriterion: the losses of section 3.6
"""

from .assembler import NeuralAssembler
from .backbone import BackboneWeightsError

__all__ = ["NeuralAssembler", "BackboneWeightsError"]
