"""Pre-annotation: the bundled model's bricks become the starting annotation, projected onto the freedoms."""

from __future__ import annotations

from pathlib import Path

from annotation.state import Annotation
from tests.fixtures.scenes import capture_from_scene

SAMPLE = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr" / "scene_000000"


def test_pre_annotation_from_the_bundled_model_is_undoable(tmp_path):
    cap = capture_from_scene(SAMPLE, tmp_path / "capture")
    with Annotation.open(cap) as ann:
        n = ann.pre_annotate()
        assert n > 0 and len(ann.bricks) == n
        for b in ann.bricks:
            assert b.shape in ann.library.shapes and b.texture in ann.library.textures
            assert b.position[2] > 0  # above the ground
        ann.undo()
        assert ann.bricks == []
