"""The ablation rows' shipped checkpoints (docs/training.md, "Ablations") are what their names say, were
trained with the one shared budget on the same data, and load and run like any checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from core_model.checkpoint import load_model

REPO = Path(__file__).resolve().parents[2]
ROWS = {  # row -> (consensus, views, order head)
    "control": (True, 4, "gcn"),
    "no_consensus": (False, 4, "gcn"),
    "views2": (True, 2, "gcn"),
    "views3": (True, 3, "gcn"),
    "lstm": (True, 4, "lstm"),
}


@pytest.mark.parametrize("row", sorted(ROWS))
def test_each_row_is_its_ablation_trained_with_the_shared_budget(row):
    f = REPO / "core_model" / "checkpoints" / "ablations" / f"{row}.pt"
    assert f.stat().st_size < 5_000_000
    m = load_model(f)
    c = m.config
    assert (c.use_consensus, c.num_views, c.order_head) == ROWS[row]
    assert c.architecture == "assembler" and c.name == "small"
    control = load_model(REPO / "core_model" / "checkpoints" / "ablations" / "control.pt").meta
    for key in ("data", "data_seed", "train_seed", "train_scenes"):
        assert m.meta[key] == control[key], key
    scored = json.loads((REPO / "docs" / "results" / "ablations" / f"{row}_test.json").read_text())
    assert scored["num_views"] == c.num_views and scored["scenes"] == 480 and scored["matching"] == "position"


def test_a_fewer_view_row_runs_on_its_views():
    from core_model.scene import load_scene

    m = load_model(REPO / "core_model" / "checkpoints" / "ablations" / "views2.pt")
    scene = load_scene(REPO / "sample_scenes" / "data" / "clevr" / "scene_000000")
    raw = m.run(scene, num_views=2)
    assert raw.keypoints.shape[1] == 2
