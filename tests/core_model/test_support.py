"""Support from geometry (core_model.graph): footprints, their overlap, round bricks, ordered builds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core_model.graph import (
    CONTACT_TOL, MIN_OVERLAP, footprint, footprints, order_from_edges, overlap_depth, support_graph,
)


def test_overlap_depth_of_rectangles():
    a = footprint([0, 0], [1, 1], 0.0)
    assert overlap_depth(a, footprint([0.8, 0], [1, 1], 0.0)) == pytest.approx(0.2)
    assert overlap_depth(a, footprint([1.0, 0], [1, 1], 0.0)) == pytest.approx(0.0, abs=1e-12)  # touching sides
    assert overlap_depth(a, footprint([3.0, 0], [1, 1], 0.0)) < 0
    # turned by 45 degrees, the square's corner reaches 1/sqrt(2) from its centre
    assert overlap_depth(a, footprint([1.1, 0], [1, 1], math.pi / 4)) == pytest.approx(0.5 + math.sqrt(0.5) - 1.1)


def test_round_footprint_is_the_ellipse():
    poly = footprint([2.0, -1.0], [2.0, 1.0], 0.0, round_=True)
    r = np.hypot((poly[:, 0] - 2.0) / 1.0, (poly[:, 1] + 1.0) / 0.5)
    np.testing.assert_allclose(r, 1.0)
    assert len(poly) >= 16


def test_a_cylinder_on_the_corner_of_a_cube_rests_on_it_only_as_a_square():
    # cube centre (0, 0), cylinder of diameter 1 centred (0.9, 0.9) on its top: the bounding squares
    # overlap by 0.1, the disc stays 0.07 away from the cube's corner
    pos = np.array([[0, 0, 0.5], [0.9, 0.9, 1.5]])
    size = np.ones((2, 3))
    yaw = np.zeros(2)
    assert support_graph(pos, size, yaw) == [(0, 1)]
    assert support_graph(pos, size, yaw, round_=[False, True]) == []
    pos[1, :2] = 0.6  # well onto the top
    assert support_graph(pos, size, yaw, round_=[False, True]) == [(0, 1)]


def test_tolerances_are_world_units():
    pos = np.array([[0, 0, 0.5], [0.96, 0, 1.5 + 0.08]])
    size = np.ones((2, 3))
    assert support_graph(pos, size, np.zeros(2)) == []  # 0.08 above, 0.04 overlap: neither within defaults
    assert support_graph(pos, size, np.zeros(2), z_tol=0.1, min_overlap=0.03) == [(0, 1)]
    assert CONTACT_TOL == 0.05 and MIN_OVERLAP == 0.05
    assert len(footprints(pos, size, np.zeros(2))) == 2


def test_order_from_edges_with_a_priority():
    edges = [(0, 1)]  # brick 1 rests on brick 0; brick 2 stands alone
    assert order_from_edges(3, edges) == [0, 1, 2]  # lowest index among the free bricks
    assert order_from_edges(3, edges, priority=[0.0, 1.0, 0.0]) == [0, 2, 1]  # lower bottoms first
    assert order_from_edges(3, [], priority=[2.0, 1.0, 1.0]) == [1, 2, 0]  # ties: lowest index
