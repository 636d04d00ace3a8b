"""Support graphs and assembly orders (paper section 3.4). Plain functions over numpy arrays / edge lists.

Convention (as in ``scene.edges``): a directed edge (i, j) means brick j rests on brick i, so i must be
placed before j. ``edge_probs[i, j]`` is the predicted probability of that edge.

    from core_model.graph import assembly_order
    edges, order = assembly_order(edge_probs)     # (N, N) -> kept support edges, a valid build order
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np

#: An edge kept by the greedy search is reported as a support edge when its probability reaches this.
EDGE_THRESHOLD = 0.5


def _digraph(n: int, edges) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(range(n))
    g.add_edges_from((int(i), int(j)) for i, j in edges)
    return g


def greedy_acyclic_edges(edge_probs: np.ndarray, threshold: float = EDGE_THRESHOLD) -> list[tuple[int, int]]:
    """The paper's greedy graph: edges in descending probability, skipping any that closes a loop.

    Stops when one vertex reaches all others (it is then the root of the build), but never before
    every edge with probability >= ``threshold`` has been tried: the paper stops at the first such
    state, which can drop a confident support edge (and then the order may place a brick before the
    brick under it). Ties are broken by (i, j) index order, so the result is deterministic. Returns
    the kept edges in insertion order. A graph of 0 or 1 vertex has no edges.
    """
    p = np.asarray(edge_probs, dtype=np.float64)
    n = p.shape[0] if p.ndim == 2 else 0
    if p.ndim != 2 or p.shape != (n, n):
        raise ValueError(f"edge_probs must be a square (N, N) array, got shape {list(p.shape)}")
    if n < 2:
        return []
    if not np.all(np.isfinite(p)):
        raise ValueError("edge_probs contains NaN or infinite values")
    ii, jj = np.nonzero(~np.eye(n, dtype=bool))
    idx = np.lexsort((jj, ii, -p[ii, jj]))  # descending probability, then i, then j
    # reach[a] = set of vertices reachable from a (including a): n is small (< 100), sets are fastest.
    reach = [{a} for a in range(n)]
    kept: list[tuple[int, int]] = []
    rooted = False
    for e in idx:
        i, j = int(ii[e]), int(jj[e])
        low = p[i, j] < threshold
        if low and rooted:
            break
        if i in reach[j]:  # j already reaches i: the edge would close a loop
            continue
        if j in reach[i]:  # already implied: kept when it is a confident support edge
            if not low:
                kept.append((i, j))
            continue
        kept.append((i, j))
        new = reach[j]
        for a in range(n):
            if i in reach[a]:
                reach[a] = reach[a] | new
        rooted = any(len(r) == n for r in reach)
    return kept


def assembly_order(edge_probs: np.ndarray, threshold: float = EDGE_THRESHOLD) -> tuple[list[tuple[int, int]], list[int]]:
    """Support edges and a build order from predicted edge probabilities.

    Args:
        edge_probs: (N, N), [i, j] = probability that brick j rests on brick i (diagonal ignored).
        threshold: kept edges with probability >= threshold are returned as support edges.

    Returns:
        (edges, order): ``edges`` the support edges (i, j) kept by :func:`greedy_acyclic_edges` whose
        probability reaches ``threshold`` (an acyclic subset: what the viewers draw and edge F1 scores);
        ``order`` a topological order (list of the N indices) of *all* kept edges, i.e. the paper's
        order, which respects ``edges``. Among bricks that are free to go next, the one with the smallest
        total incoming probability (the most surely grounded) goes first, then the lowest index.
        Never contains a cycle.
    """
    p = np.asarray(edge_probs, dtype=np.float64)
    kept = greedy_acyclic_edges(p, threshold)
    n = p.shape[0]
    g = _digraph(n, kept)
    incoming = (p.sum(axis=0) - np.diag(p)) if n else np.zeros(0)
    order = list(nx.lexicographical_topological_sort(g, key=lambda v: (round(float(incoming[v]), 9), v)))
    edges = [(i, j) for i, j in kept if p[i, j] >= threshold]
    return edges, order


def is_valid_order(n: int, edges, order) -> bool:
    """True when ``order`` is a permutation of range(n) placing every i before j for each edge (i, j)."""
    if sorted(int(x) for x in order) != list(range(n)):
        return False
    pos = {int(b): k for k, b in enumerate(order)}
    return all(pos[int(i)] < pos[int(j)] for i, j in edges)


def has_cycle(n: int, edges) -> bool:
    return not nx.is_directed_acyclic_graph(_digraph(n, edges))


def graph_depth(n: int, edges) -> int:
    """Number of vertices on the longest directed path (0 for an empty graph, 1 without edges)."""
    if n == 0:
        return 0
    g = _digraph(n, edges)
    if not nx.is_directed_acyclic_graph(g):
        raise ValueError("graph_depth: the graph has a cycle")
    return int(nx.dag_longest_path_length(g)) + 1


def order_from_edges(n: int, edges) -> list[int]:
    """A topological order of a support graph (lowest index first among free bricks)."""
    return list(nx.lexicographical_topological_sort(_digraph(n, edges)))


def edge_probs_from_edges(n: int, edges, high: float = 1.0, low: float = 0.0) -> np.ndarray:
    """(N, N) matrix with ``high`` on the given edges and ``low`` elsewhere (diagonal 0)."""
    p = np.full((n, n), float(low))
    for i, j in edges:
        p[int(i), int(j)] = high
    np.fill_diagonal(p, 0.0)
    return p


# ----------------------------------------------------------------------------- support from geometry


def _footprint_corners(center_xy: np.ndarray, size_xy: tuple[float, float], yaw: float) -> np.ndarray:
    """(4, 2) corners of a brick's oriented footprint rectangle."""
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = size_xy[0] / 2, size_xy[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center_xy)[None]


def _overlap_area_sat(a: np.ndarray, b: np.ndarray) -> float:
    """Penetration depth (smallest overlap along the separating-axis candidates) of two convex 2D polygons; <= 0 when apart."""
    depth = math.inf
    for poly in (a, b):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            axis /= np.linalg.norm(axis)
            pa, pb = a @ axis, b @ axis
            depth = min(depth, min(pa.max(), pb.max()) - max(pa.min(), pb.min()))
    return float(depth)


def support_graph(
    positions: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, *, z_tol: float = 0.05, min_overlap: float = 0.05,
) -> list[tuple[int, int]]:
    """Support edges from geometry: (i, j) when brick j's bottom lies on brick i's top and their footprints overlap.

    Args:
        positions: (N, 3) brick centres (world units).
        sizes: (N, 3) body extents along each brick's own axes (``Shape.size``).
        yaws: (N,) radians.
        z_tol: |bottom_j - top_i| tolerance (world units).
        min_overlap: footprints must interpenetrate by at least this (world units) along every axis.

    Footprints are the oriented bounding rectangles (a cylinder counts as its square). Bricks on the
    ground have no incoming edge.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(sizes, dtype=np.float64).reshape(-1, 3)
    yaw = np.asarray(yaws, dtype=np.float64).reshape(-1)
    n = len(pos)
    top = pos[:, 2] + size[:, 2] / 2
    bottom = pos[:, 2] - size[:, 2] / 2
    corners = [_footprint_corners(pos[k, :2], size[k, :2], yaw[k]) for k in range(n)]
    edges = []
    for i in range(n):
        for j in range(n):
            if i != j and abs(bottom[j] - top[i]) <= z_tol and _overlap_area_sat(corners[i], corners[j]) >= min_overlap:
                edges.append((i, j))
    return edges
