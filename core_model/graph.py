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
    incoming = (p.sum(axis=0) - np.diag(p)) if n else np.zeros(0)
    order = order_from_edges(n, kept, [round(float(x), 9) for x in incoming])
    edges = [(i, j) for i, j in kept if p[i, j] >= threshold]
    return edges, order


def find_cycle(n: int, edges) -> list[int] | None:
    """A directed cycle of the graph on ``range(n)`` with ``edges`` (its vertices in path order), or None.

    The scene validator names this cycle in its error line (``0 -> 1 -> 0``).
    """
    try:
        cyc = nx.find_cycle(_digraph(n, edges))
    except nx.NetworkXNoCycle:
        return None
    return [int(u) for u, _ in cyc]


def has_cycle(n: int, edges) -> bool:
    """True when the directed graph on ``range(n)`` with ``edges`` has a cycle."""
    return find_cycle(n, edges) is not None


def check_order(n: int, edges, order) -> str | None:
    """Why ``order`` is not a valid assembly order for the support ``edges`` (None when it is).

    Valid: a permutation of ``range(n)`` that places brick i before brick j for every edge (i, j)
    (j rests on i). The reason is one phrase, as the scene validator reports it for the ``order`` field.
    """
    order = [int(x) for x in order]
    if sorted(order) != list(range(n)):
        return f"must be a permutation of the {n} brick indices"
    pos = {b: k for k, b in enumerate(order)}
    for i, j in edges:
        i, j = int(i), int(j)
        if pos[i] > pos[j]:
            return f"brick {j} is placed before brick {i} that supports it (edge [{i}, {j}])"
    return None


def is_valid_order(n: int, edges, order) -> bool:
    """True when ``order`` is a permutation of range(n) placing every i before j for each edge (i, j)."""
    return check_order(n, edges, order) is None


def graph_depth(n: int, edges) -> int:
    """Number of vertices on the longest directed path (0 for an empty graph, 1 without edges)."""
    if n == 0:
        return 0
    g = _digraph(n, edges)
    if not nx.is_directed_acyclic_graph(g):
        raise ValueError("graph_depth: the graph has a cycle")
    return int(nx.dag_longest_path_length(g)) + 1


def order_from_edges(n: int, edges, priority=None) -> list[int]:
    """A topological order of a support graph on ``range(n)``, deterministic.

    Among the bricks free to go next, the one with the smallest ``priority[v]`` goes first (e.g. the
    bottom height, so lower bricks are placed first), then the lowest index; without ``priority``, the
    lowest index. Raises ``networkx.NetworkXUnfeasible`` when ``edges`` have a cycle.
    """
    key = (lambda v: v) if priority is None else (lambda v: (priority[v], v))
    return list(nx.lexicographical_topological_sort(_digraph(n, edges), key=key))


def edge_probs_from_edges(n: int, edges, high: float = 1.0, low: float = 0.0) -> np.ndarray:
    """(N, N) matrix with ``high`` on the given edges and ``low`` elsewhere (diagonal 0)."""
    p = np.full((n, n), float(low))
    for i, j in edges:
        p[int(i), int(j)] = high
    np.fill_diagonal(p, 0.0)
    return p


# ----------------------------------------------------------------------------- support from geometry

#: |bottom_j - top_i| (world units) within which brick j counts as resting on brick i.
CONTACT_TOL = 0.05
#: footprints overlap when they interpenetrate by at least this (world units); touching sides do not.
MIN_OVERLAP = 0.05
#: sides of the polygon standing for a round footprint (inscribed: its sides lie within 0.5 % of the ellipse).
ROUND_SIDES = 32


def footprint(center_xy, size_xy, yaw: float, *, round_: bool = False) -> np.ndarray:
    """(M, 2) convex outline, counter-clockwise, of a brick's footprint on the ground (world xy).

    ``size_xy``: the body's extents along its own x and y (world units); ``yaw`` in radians about z.
    The oriented rectangle (M = 4), or for a round brick (``round_``, a cylinder) the inscribed
    ellipse as a :data:`ROUND_SIDES`-gon.
    """
    hx, hy = float(size_xy[0]) / 2, float(size_xy[1]) / 2
    if round_:
        t = 2 * math.pi * np.arange(ROUND_SIDES) / ROUND_SIDES
        local = np.stack([hx * np.cos(t), hy * np.sin(t)], 1)
    else:
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center_xy, dtype=np.float64)[None, :2]


def edge_normals(poly: np.ndarray) -> np.ndarray:
    """(M, 2) unit normals of a convex polygon's (M, 2) edges, edge m from vertex m to m + 1: the polygon's
    separating-axis candidates for :func:`overlap_depth`."""
    e = np.roll(poly, -1, axis=0) - poly
    ax = np.stack([-e[:, 1], e[:, 0]], 1)
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    return ax


def overlap_depth(a: np.ndarray, b: np.ndarray, axes: np.ndarray | None = None) -> float:
    """Penetration depth (world units) of two convex polygons (M, 2): the smallest overlap of their
    projections over the separating-axis candidates (every edge normal of both); <= 0 when they are
    apart or only touch. ``axes``: those candidates, ``concatenate([edge_normals(a), edge_normals(b)])``,
    when the caller keeps them (the same result)."""
    ax = np.concatenate([edge_normals(a), edge_normals(b)]) if axes is None else axes
    pa, pb = a @ ax.T, b @ ax.T
    return float(np.min(np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))))


def footprints(positions: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, round_=None) -> list[np.ndarray]:
    """:func:`footprint` of every brick: (N, 3) centres, (N, 3) ``Shape.size``, (N,) yaws, (N,) bools or None."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(sizes, dtype=np.float64).reshape(-1, 3)
    yaw = np.asarray(yaws, dtype=np.float64).reshape(-1)
    rnd = np.zeros(len(pos), bool) if round_ is None else np.asarray(round_, bool).reshape(-1)
    return [footprint(pos[k, :2], size[k, :2], float(yaw[k]), round_=bool(rnd[k])) for k in range(len(pos))]


def support_graph(
    positions: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, *, round_=None, z_tol: float = CONTACT_TOL,
    min_overlap: float = MIN_OVERLAP,
) -> list[tuple[int, int]]:
    """Support edges from geometry: (i, j) when brick j's bottom lies on brick i's top and their footprints overlap.

    The one rule behind both the geometry checks and the annotation tool's derived graph.

    Args:
        positions: (N, 3) brick centres (world units).
        sizes: (N, 3) body extents along each brick's own axes (``Shape.size``).
        yaws: (N,) radians.
        round_: (N,) True for round bricks (cylinders: elliptic footprint), or None (all rectangles).
        z_tol: |bottom_j - top_i| tolerance (world units).
        min_overlap: footprints must interpenetrate by at least this (world units, :func:`overlap_depth`).

    Bricks on the ground have no incoming edge. Edges come in (i, j) index order.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(sizes, dtype=np.float64).reshape(-1, 3)
    n = len(pos)
    top = pos[:, 2] + size[:, 2] / 2
    bottom = pos[:, 2] - size[:, 2] / 2
    polys = footprints(pos, size, yaws, round_)
    edges = []
    for i in range(n):
        for j in range(n):
            if i != j and abs(bottom[j] - top[i]) <= z_tol and overlap_depth(polys[i], polys[j]) >= min_overlap:
                edges.append((i, j))
    return edges
