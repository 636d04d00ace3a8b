"""Physics of a hypothesis: its support graph and order, and whether it stands (the step player's verdict).

Nothing here simulates on its own: standing is :class:`core_model.sim.player.Player`'s notion (the one
that playback, the generators and the robot use), support comes from :func:`core_model.graph.support_graph`
on the hypothesis' geometry, combined with the network's edge probabilities, and the order from
:func:`core_model.graph.assembly_order`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core_model.graph import assembly_order, edge_probs_from_edges, support_graph
from core_model.library import BrickLibrary

from .hypothesis import HypBrick

#: Weight of the geometric support graph against the network's edge probabilities: an edge the geometry
#: shows is kept (0.75 >= graph.EDGE_THRESHOLD), one only the network believes in is not.
GEOMETRY_WEIGHT = 0.75


def support_and_order(bricks: list[HypBrick], library: BrickLibrary, net_edge_probs: np.ndarray | None = None
                      ) -> tuple[np.ndarray, list[tuple[int, int]], list[int]]:
    """(edge probabilities (B, B), support edges, build order) of a hypothesis.

    ``net_edge_probs`` (B, B): the network's [i, j] = P(j rests on i) for these bricks (0 where a brick was
    not the network's), or None. The result mixes it with the geometric support graph
    (:data:`GEOMETRY_WEIGHT`) and orders by :func:`core_model.graph.assembly_order`.
    """
    n = len(bricks)
    if n == 0:
        return np.zeros((0, 0)), [], []
    shapes = [library.shapes[b.shape] for b in bricks]
    geo = support_graph(np.array([b.position for b in bricks]), np.array([s.size for s in shapes]),
                        np.array([b.yaw for b in bricks]), round_=[s.kind == "cylinder" for s in shapes])
    p = GEOMETRY_WEIGHT * edge_probs_from_edges(n, geo)
    if net_edge_probs is not None:
        p += (1.0 - GEOMETRY_WEIGHT) * np.asarray(net_edge_probs, dtype=np.float64)
    np.fill_diagonal(p, 0.0)
    edges, order = assembly_order(p)
    return p, edges, order


@dataclass
class Settled:
    """What the step player made of a hypothesis played in ``order``: ``stands`` (the final hold moved
    nothing), per brick (hypothesis index) whether it ``fell`` at its step, and its settled ``positions``
    (B, 3) and wxyz ``quaternions`` (B, 4)."""

    stands: bool
    fell: list[bool]
    positions: np.ndarray
    quaternions: np.ndarray
    messages: list[str] = field(default_factory=list)


def settle(bricks: list[HypBrick], order: list[int], library: BrickLibrary) -> Settled:
    """Play the hypothesis brick by brick in ``order`` with the step player and hold it (docs/playback.md)."""
    from ..player import Item, Player

    n = len(bricks)
    if n == 0:
        return Settled(True, [], np.zeros((0, 3)), np.zeros((0, 4)))
    items = [Item(i, bricks[i].shape, bricks[i].texture, np.asarray(bricks[i].position, float),
                  np.asarray(bricks[i].quaternion, float)) for i in order]
    player = Player(library, items)
    try:
        end = player.finish()
        fell = [False] * n
        msgs = []
        for v in player.verdicts:
            if v.fell or v.spawn_collision:
                fell[v.source] = bool(v.fell)
                msgs.append(f"brick {v.source}: {v.message()}")
        pos, quat = np.zeros((n, 3)), np.zeros((n, 4))
        for s, i in enumerate(order):
            pos[i], quat[i] = end["final_positions"][s], end["final_quaternions"][s]
        return Settled(bool(end["stable"]), fell, pos, quat, msgs)
    finally:
        player.close()

