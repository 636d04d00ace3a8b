"""Hungarian matcher on a known case; every loss is zero (or minimal) at the truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core_model.config import preset
from core_model.data import SceneDataset, collate
from core_model.network.criterion import SetCriterion, build_criterion, graph_loss, heatmap_focal_loss
from core_model.network.matcher import HungarianMatcher

from tests.fixtures.painted import make_dataset

BIG = 30.0


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = make_dataset(tmp_path_factory.mktemp("loss") / "ds", n_scenes=2)
    cfg = preset("tiny")
    ds = SceneDataset(root, cfg, split="all")
    return cfg, collate([ds[0], ds[1]], cfg.num_queries)


def perfect_outputs(cfg, t, perm):
    """Outputs whose query perm[b][m] predicts true brick m of scene b exactly."""
    b, n = t["valid"].shape
    k, hm = cfg.num_views, cfg.heatmap_size
    out = {"exist": torch.full((b, n), -BIG), "count": t["count"].clone(),
           "shape_logits": torch.zeros(b, n, 6), "texture_logits": torch.zeros(b, n, 16),
           "heatmap": torch.full((b, n, k, hm, hm), -BIG), "mask": torch.full((b, n, k, hm, hm), -BIG),
           "rotation": torch.zeros(b, n, k, 2), "confidence": torch.zeros(b, n, k),
           "edge_logits": torch.full((b, n, n), -BIG)}
    for bi in range(b):
        m = int(t["valid"][bi].sum())
        q = perm[bi][:m]
        out["exist"][bi, q] = BIG
        out["shape_logits"][bi, q, t["shape"][bi, :m]] = BIG
        out["texture_logits"][bi, q, t["texture"][bi, :m]] = BIG
        gh = t["heatmap"][bi, :m].clamp(1e-6, 1 - 1e-6)
        out["heatmap"][bi, q] = torch.log(gh / (1 - gh))
        out["mask"][bi, q] = torch.where(t["mask"][bi, :m] > 0.5, BIG, -BIG)
        out["rotation"][bi, q] = t["rotation"][bi, :m]
        out["confidence"][bi, q] = (t["mask"][bi, :m] > 0.5).flatten(-2).any(-1).float()  # IoU 1 where visible
        out["edge_logits"][bi][np.ix_(q, q)] = torch.where(t["adjacency"][bi, :m, :m] > 0, BIG, -BIG)
    return out


def test_matcher_recovers_a_known_permutation(batch):
    cfg, t = batch
    perm = [np.array([4, 1, 3, 0, 2, 5]), np.array([2, 5, 0, 1, 3, 4])]
    out = perfect_outputs(cfg, t, perm)
    got = HungarianMatcher()(out, t)
    for b, (q, tg) in enumerate(got):
        m = int(t["valid"][b].sum())
        assert list(tg) == list(range(m))
        assert list(q) == list(perm[b][:m])


def test_matcher_prefers_the_closer_keypoint():
    # two queries, one brick: identical class scores, query 1's heatmap peaks at the true keypoint
    hm = 8
    heat = torch.full((1, 2, 1, hm, hm), -10.0)
    heat[0, 0, 0, 1, 1] = 10.0
    heat[0, 1, 0, 6, 5] = 10.0
    out = {"shape_logits": torch.zeros(1, 2, 3), "texture_logits": torch.zeros(1, 2, 3), "heatmap": heat,
           "mask": torch.zeros(1, 2, 1, hm, hm), "exist": torch.zeros(1, 2)}
    t = {"valid": torch.tensor([[True, False]]), "shape": torch.zeros(1, 2, dtype=torch.long),
         "texture": torch.zeros(1, 2, dtype=torch.long),
         "keypoints": torch.tensor([[[[5.5 / hm, 6.5 / hm]], [[0, 0]]]]), "kp_valid": torch.ones(1, 2, 1, dtype=torch.bool),
         "mask": torch.zeros(1, 2, 1, hm, hm)}
    (q, tg), = HungarianMatcher()(out, t)
    assert list(q) == [1] and list(tg) == [0]


def test_every_loss_is_zero_or_minimal_at_the_truth(batch):
    cfg, t = batch
    perm = [np.arange(cfg.num_queries)[::-1].copy(), np.arange(cfg.num_queries)]
    out = perfect_outputs(cfg, t, perm)
    crit = build_criterion(cfg)
    losses = crit(out, t)
    for name in ("mask", "rotation", "shape", "texture", "confidence", "count", "exist", "graph"):
        assert float(losses[name]) < 1e-3, (name, float(losses[name]))
    # CenterNet's penalty-reduced focal loss is 0 for a hard peak at the true cell, small at the soft
    # Gaussian target itself, and large when the peak is off
    hard = {**out, "heatmap": out["heatmap"].clone()}
    for bi, q in enumerate(perm):
        m = int(t["valid"][bi].sum())
        hard["heatmap"][bi, q[:m]] = torch.where(t["heatmap"][bi, :m] >= 1, BIG, -BIG)
    assert float(crit(hard, t)["keypoint"]) < 1e-3
    base = float(losses["keypoint"])
    shifted = {**out, "heatmap": torch.roll(out["heatmap"], shifts=2, dims=-1)}
    assert base < 0.05 * float(crit(shifted, t)["keypoint"])
    # each non-zero perturbation raises its own term
    worse = {**out, "rotation": out["rotation"] + 0.5, "count": out["count"] + 1}
    lw = crit(worse, t)
    assert float(lw["rotation"]) > 0.4 and abs(float(lw["count"]) - 1.0) < 1e-5


def test_heatmap_focal_loss_ignores_invisible_views():
    target = torch.zeros(1, 2, 4, 4)
    target[0, 0, 1, 1] = 1.0
    logits = torch.zeros(1, 2, 4, 4)
    w_all = heatmap_focal_loss(logits, target, torch.tensor([[1.0, 1.0]]))
    w_first = heatmap_focal_loss(logits, target, torch.tensor([[1.0, 0.0]]))
    assert float(w_all) > float(w_first) > 0


def test_graph_loss_topk_counts_the_most_confident_wrong_edges():
    adj = torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    good = torch.where(adj > 0, BIG, -BIG)
    bad = good.clone()
    bad[2, 0] = BIG  # one confident wrong edge: it enters the top-k sets
    assert float(graph_loss(good, adj, 3)) < 1e-6
    l_e_only = float(torch.nn.functional.binary_cross_entropy_with_logits(bad[~torch.eye(3, dtype=bool)],
                                                                          adj[~torch.eye(3, dtype=bool)]))
    # L_E averages the wrong edge over 6 pairs; L_topK also charges it in every top-k set (k = 1..4)
    assert float(graph_loss(bad, adj, 3)) > l_e_only + 0.25 * BIG


def test_criterion_total_uses_the_paper_weights(batch):
    cfg, t = batch
    out = perfect_outputs(cfg, t, [np.arange(cfg.num_queries)] * 2)
    out["count"] = out["count"] + 2.0  # L_count = 2
    losses = SetCriterion(cfg, HungarianMatcher())(out, t)
    rest = losses["loss"] - cfg.alpha * losses["count"]
    out["count"] = out["count"] - 2.0
    assert torch.allclose(rest, SetCriterion(cfg, HungarianMatcher())(out, t)["loss"], atol=1e-4)
    assert abs(float(losses["count"]) - 2.0) < 1e-5 and cfg.alpha == 0.2 and cfg.beta == 0.5
