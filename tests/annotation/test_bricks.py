"""Annotation geometry on core_model's rules: round footprints, lower bricks first, the LEGO grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annotation.bricks import AnnotatedBrick, build_order, nudge_step, project_pose, support_edges
from annotation.errors import AnnotationError
from annotation.state import Annotation
from core_model.library import load_library
from core_model.studs import snap_pose


def test_a_cylinder_snaps_by_its_disc_not_its_square(capture):
    with Annotation.open(capture) as ann:
        ann.add_brick("cube", "red")
        far = ann.add_brick("cylinder", "red", position=[0.9, 0.9, 3.0])  # disc clear of the cube's corner
        near = ann.add_brick("cylinder", "red", position=[-0.6, -0.6, 3.0])  # disc on the cube's top
        assert ann.bricks[far].position[2] == pytest.approx(0.5)
        assert ann.bricks[near].position[2] == pytest.approx(1.5)
        assert ann.edges == [(0, near)]


def test_the_order_places_lower_bricks_first():
    lib = load_library("clevr")
    bricks = [AnnotatedBrick("cube", "red", np.array([0, 0, 0.5]), 0.0),
              AnnotatedBrick("slab", "red", np.array([0, 0, 1.25]), 0.0),
              AnnotatedBrick("cube", "red", np.array([4, 0, 0.5]), 0.0)]
    edges = support_edges(bricks, lib)
    assert edges == [(0, 1)]
    assert build_order(bricks, lib, edges) == [0, 2, 1]


def test_lego_poses_are_core_models_stud_grid():
    lib = load_library("lego")
    rng = np.random.default_rng(3)
    for shape in lib.shapes.values():
        for _ in range(10):
            p, y = rng.uniform(-4, 4, 3), float(rng.uniform(-4, 4))
            got, want = project_pose(lib, shape, p, y), snap_pose(shape, p, y)
            np.testing.assert_array_equal(got[0], want[0])
            assert got[1] == want[1]
    clevr = load_library("clevr")
    p, y = project_pose(clevr, clevr.shapes["cube"], np.array([0.31, 0.2, 0.77]), 4.0)
    np.testing.assert_array_equal(p, [0.31, 0.2, 0.77])
    assert y == pytest.approx(4.0 - 2 * math.pi)


def test_nudge_steps():
    d, dyaw = nudge_step("lego", "z-", coarse=True)
    np.testing.assert_allclose(d, [0, 0, -1.2])
    assert dyaw == 0.0
    d, dyaw = nudge_step("clevr", "yaw+", coarse=False)
    assert not d.any() and dyaw == pytest.approx(math.radians(1.0))
    with pytest.raises(AnnotationError, match="axis"):
        nudge_step("clevr", "w+", coarse=False)
