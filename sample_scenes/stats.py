"""Dataset statistics, side by side with the paper's figures.

* bricks per scene;
* visibility per view: the share of (brick, view) pairs where the brick is *visible*, i.e. at least
  ``min_fraction`` of its unoccluded silhouette shows (visible_fraction >= min_fraction);
* graph depth: the number of bricks on the longest support chain (a scene of ground bricks only has 1);
* shape and texture histograms.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from core_model.dataset import Dataset, load_dataset
from core_model.graph import graph_depth
from core_model.scene import Scene

PAPER = {  # Section "Dataset preparation"
    "clevr": {"bricks_per_scene": 7.51, "visibility_per_view": 0.765, "graph_depth": 4.01},
    "lego": {"bricks_per_scene": 7.39, "visibility_per_view": 0.826, "graph_depth": 4.49},
}
MIN_FRACTION = 0.1


@dataclass
class DatasetStats:
    library: str
    scenes: int
    bricks_per_scene: float
    visibility_per_view: float
    graph_depth: float
    visibility_by_view: list[float] = field(default_factory=list)
    shapes: dict[str, int] = field(default_factory=dict)
    textures: dict[str, int] = field(default_factory=dict)
    min_fraction: float = MIN_FRACTION

    def table(self) -> str:
        """A plain-text report with the paper's figures beside ours."""
        paper = PAPER.get(self.library, {})
        rows = [("bricks per scene", self.bricks_per_scene, paper.get("bricks_per_scene"), "{:.2f}"),
                ("visibility per view", self.visibility_per_view, paper.get("visibility_per_view"), "{:.1%}"),
                ("graph depth", self.graph_depth, paper.get("graph_depth"), "{:.2f}")]
        out = [f"{self.scenes} scenes, library {self.library!r} (visible = visible_fraction >= {self.min_fraction})",
               f"{'':22}{'this dataset':>14}{'paper':>10}"]
        for name, ours, theirs, fmt in rows:
            out.append(f"{name:22}{fmt.format(ours):>14}{(fmt.format(theirs) if theirs is not None else '-'):>10}")
        out.append("visibility by view:   " + "  ".join(f"{v:.1%}" for v in self.visibility_by_view))
        for title, hist in (("shapes", self.shapes), ("textures", self.textures)):
            total = max(sum(hist.values()), 1)
            out.append(f"{title}:")
            width = max((len(k) for k in hist), default=0)
            for k, v in sorted(hist.items(), key=lambda kv: -kv[1]):
                out.append(f"  {k:{width}} {v:6d} {'#' * int(round(40 * v / total))}")
        return "\n".join(out)


def scene_stats(scenes: list[Scene], library: str = "", min_fraction: float = MIN_FRACTION) -> DatasetStats:
    """Statistics of a list of scenes (see the module docstring)."""
    counts, depths, vis = [], [], []
    by_view: dict[int, list[bool]] = {}
    shapes: Counter = Counter()
    textures: Counter = Counter()
    for s in scenes:
        counts.append(len(s.bricks))
        depths.append(graph_depth(len(s.bricks), s.edges))
        for b in s.bricks:
            v = np.asarray(b.visible_fraction) >= min_fraction
            vis.extend(v.tolist())
            for k, x in enumerate(v):
                by_view.setdefault(k, []).append(bool(x))
            shapes[b.shape] += 1
            textures[b.texture] += 1
    mean = lambda xs: float(np.mean(xs)) if len(xs) else 0.0  # noqa: E731
    return DatasetStats(library or (scenes[0].library if scenes else ""), len(scenes), mean(counts), mean(vis),
                        mean(depths), [mean(by_view[k]) for k in sorted(by_view)], dict(shapes), dict(textures),
                        min_fraction)


def dataset_stats(dataset: str | Dataset, split: str = "all", min_fraction: float = MIN_FRACTION) -> DatasetStats:
    ds = dataset if isinstance(dataset, Dataset) else load_dataset(dataset)
    return scene_stats([ds.load(n) for n in ds.split(split)], ds.library, min_fraction)
