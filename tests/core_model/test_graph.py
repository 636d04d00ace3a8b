"""assembly_order and graph helpers (core_model.graph)."""

import numpy as np
import pytest

from core_model.graph import (
    assembly_order, check_order, edge_probs_from_edges, find_cycle, graph_depth, greedy_acyclic_edges, has_cycle,
    is_valid_order, order_from_edges, support_graph,
)


@pytest.mark.parametrize("seed", range(30))
def test_random_probabilities_never_give_a_cycle(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    p = rng.random((n, n))
    kept = greedy_acyclic_edges(p)
    edges, order = assembly_order(p)
    assert not has_cycle(n, kept)
    assert set(edges) <= set(kept)
    assert all(p[i, j] >= 0.5 for i, j in edges)
    assert is_valid_order(n, kept, order)
    # the stopping rule: one vertex reaches all others (for n >= 2)
    if n >= 2:
        import networkx as nx

        g = nx.DiGraph(kept)
        g.add_nodes_from(range(n))
        assert any(len(nx.descendants(g, v)) == n - 1 for v in range(n))


def test_greedy_skips_the_edge_that_closes_a_loop():
    p = np.zeros((3, 3))
    p[0, 1], p[1, 2], p[2, 0] = 0.9, 0.8, 0.7  # 2 -> 0 would close 0 -> 1 -> 2 -> 0
    kept = greedy_acyclic_edges(p)
    assert kept == [(0, 1), (1, 2)]  # then 0 reaches all: stop
    edges, order = assembly_order(p)
    assert order == [0, 1, 2]


def test_true_edges_reproduce_the_true_order():
    # a chain 3 -> 0 -> 2 -> 1: a unique order
    true_edges = [(3, 0), (0, 2), (2, 1)]
    edges, order = assembly_order(edge_probs_from_edges(4, true_edges, 0.97, 0.02))
    assert sorted(edges) == sorted(true_edges)
    assert order == [3, 0, 2, 1]


@pytest.mark.parametrize("seed", range(10))
def test_true_edges_of_random_dags_give_valid_orders_and_the_same_support_graph(seed):
    rng = np.random.default_rng(100 + seed)
    n = 9
    true_order = list(rng.permutation(n))
    true_edges = []
    for k in range(1, n):  # each brick rests on 0-2 earlier ones
        for i in rng.choice(k, size=min(k, int(rng.integers(0, 3))), replace=False):
            true_edges.append((int(true_order[i]), int(true_order[k])))
    p = edge_probs_from_edges(n, true_edges, 0.9, 0.1) + rng.uniform(-0.05, 0.05, (n, n))
    edges, order = assembly_order(p)
    assert sorted(edges) == sorted(set(true_edges))
    assert is_valid_order(n, true_edges, order)


def test_grounded_bricks_go_first_among_free_ones():
    # 0 and 1 on the ground, 2 on 1; brick 1 has incoming mass 0, brick 0 a little: 1 first
    p = np.array([[0, 0.05, 0.1], [0.1, 0, 0.9], [0.0, 0.0, 0]])
    _, order = assembly_order(p)
    assert is_valid_order(3, [(1, 2)], order)


def test_degenerate_sizes_and_bad_input():
    assert assembly_order(np.zeros((0, 0))) == ([], [])
    assert assembly_order(np.zeros((1, 1))) == ([], [0])
    with pytest.raises(ValueError, match="square"):
        assembly_order(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        assembly_order(np.full((2, 2), np.nan))


def test_depth_validity_and_topological_helpers():
    edges = [(0, 1), (1, 2), (0, 3)]
    assert graph_depth(4, edges) == 3
    assert graph_depth(0, []) == 0
    assert graph_depth(3, []) == 1
    assert is_valid_order(4, edges, [0, 3, 1, 2])
    assert not is_valid_order(4, edges, [1, 0, 2, 3])
    assert not is_valid_order(4, edges, [0, 1, 2])
    assert order_from_edges(4, edges) == [0, 1, 2, 3]
    assert has_cycle(2, [(0, 1), (1, 0)])
    with pytest.raises(ValueError, match="cycle"):
        graph_depth(2, [(0, 1), (1, 0)])


def test_cycle_and_order_checks_name_what_is_wrong():
    """The one home of the graph rules: the scene validator and the annotation tool call these."""
    assert find_cycle(3, [(0, 1), (1, 2)]) is None and not has_cycle(3, [(0, 1), (1, 2)])
    cyc = find_cycle(4, [(0, 1), (1, 2), (2, 0), (0, 3)])
    assert sorted(cyc) == [0, 1, 2] and has_cycle(4, [(0, 1), (1, 2), (2, 0)])
    assert all(isinstance(v, int) for v in cyc)
    assert find_cycle(2, [(1, 1)]) == [1]  # a self loop is a cycle
    edges = [(0, 1), (1, 2)]
    assert check_order(3, edges, [0, 1, 2]) is None
    assert check_order(3, edges, np.array([0, 1, 2])) is None  # numpy orders, as predictions hold
    assert check_order(3, edges, [0, 2, 1]) == "brick 2 is placed before brick 1 that supports it (edge [1, 2])"
    assert check_order(3, edges, [0, 1]) == "must be a permutation of the 3 brick indices"
    assert check_order(3, edges, [0, 1, 1]) == "must be a permutation of the 3 brick indices"
    assert check_order(0, [], []) is None
    for order in ([0, 1, 2], [0, 2, 1], [0, 1]):
        assert is_valid_order(3, edges, order) == (check_order(3, edges, order) is None)


def test_the_validator_reports_graph_rules_through_graph(tmp_path):
    import json

    from core_model.scene import save_scene
    from core_model.validate import validate_scene
    from tests.fixtures.scenes import two_brick_scene

    s, imgs, masks = two_brick_scene()
    folder = save_scene(s, tmp_path / "s", images=imgs, masks=masks)
    data = json.loads((folder / "scene.json").read_text())
    data["order"] = [1, 0]
    (folder / "scene.json").write_text(json.dumps(data))
    assert [str(p).split(": ", 1)[1] for p in validate_scene(folder)] == [
        "order: " + check_order(2, [(0, 1)], [1, 0])]
    data["edges"] = [[0, 1], [1, 0]]
    (folder / "scene.json").write_text(json.dumps(data))
    assert [str(p).split(": ", 1)[1] for p in validate_scene(folder)] == [
        "edges: support graph has a cycle: 0 -> 1 -> 0"]


def test_support_graph_from_geometry():
    # two cubes on the ground, a slab across both on top, a cube far away on the ground
    pos = np.array([[0, 0, 0.5], [1.0, 0, 0.5], [0.5, 0, 1.25], [5, 5, 0.5]])
    size = np.array([[1, 1, 1], [1, 1, 1], [2, 1, 0.5], [1, 1, 1]], dtype=float)
    yaw = np.array([0.0, 0.3, 0.0, 0.0])
    assert sorted(support_graph(pos, size, yaw)) == [(0, 2), (1, 2)]
    # turned by 90 degrees and moved to x = -0.2 the slab spans x in [-0.7, 0.3]: only cube 0 holds it
    yaw[2] = np.pi / 2
    pos[2, 0] = -0.2
    assert support_graph(pos, size, yaw) == [(0, 2)]
