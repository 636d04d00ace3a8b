"""The generators' defaults land near the paper's dataset figures.

On 16 scenes per kind: the brick count is uniform over 5..10 (std 1.7; CLEVR loses some to rejected drops),
so the mean of 16 has a standard error of ~0.5; we allow 1.2 (over two standard errors). Graph depth
varies about as much; same tolerance. Visibility per view is a mean over ~480 (brick, view) pairs,
but correlated within scenes, so we allow 0.1 for LEGO. CLEVR's visibility is higher than the paper's
(our 96% vs 76.5%, see docs/generators.md: the paper's Blender CLEVR renders occlude more): we only
check it is at least the paper's and below 1.
"""

import pytest

from core_model.dataset import load_dataset
from sample_scenes.generate import generate_dataset
from core_model.graph import graph_depth
from sample_scenes.stats import PAPER, dataset_stats


def test_graph_depth_counts_bricks_on_the_longest_chain():
    assert graph_depth(0, []) == 0
    assert graph_depth(3, []) == 1
    assert graph_depth(4, [(0, 1), (1, 2), (0, 3)]) == 3


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["clevr", "lego"])
def test_statistics_near_the_paper(tmp_path, kind):
    generate_dataset(kind, 16, tmp_path, seed=100, workers=2, progress=False)
    s = dataset_stats(load_dataset(tmp_path))
    paper = PAPER[kind]
    assert s.scenes == 16
    assert abs(s.bricks_per_scene - paper["bricks_per_scene"]) < 1.2
    assert abs(s.graph_depth - paper["graph_depth"]) < 1.2
    if kind == "lego":
        assert abs(s.visibility_per_view - paper["visibility_per_view"]) < 0.1
    else:
        assert paper["visibility_per_view"] <= s.visibility_per_view < 1.0
    assert len(s.shapes) >= 5 and sum(s.shapes.values()) == round(s.bricks_per_scene * 16)
