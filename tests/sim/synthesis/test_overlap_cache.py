"""The search's footprint caches (core_model.sim.synthesis.hypothesis) give what core_model.graph computes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core_model.graph import edge_normals, footprint, overlap_depth
from core_model.library import load_library
from core_model.sim.synthesis import hypothesis as hyp
from core_model.sim.synthesis.hypothesis import HypBrick, interpenetration, restack


def _plain_overlap(a: np.ndarray, b: np.ndarray) -> float:
    """overlap_depth written out as it was before the edge normals were kept."""
    axes = []
    for poly in (a, b):
        e = np.roll(poly, -1, axis=0) - poly
        axes.append(np.stack([-e[:, 1], e[:, 0]], 1))
    ax = np.concatenate(axes)
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    pa, pb = a @ ax.T, b @ ax.T
    return float(np.min(np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))))


def test_overlap_depth_with_kept_axes_is_bit_identical():
    rng = np.random.default_rng(3)
    for _ in range(500):
        a = footprint(rng.normal(0, 1, 2), rng.uniform(0.2, 2, 2), rng.uniform(-4, 4), round_=rng.random() < 0.3)
        b = footprint(rng.normal(0, 1, 2), rng.uniform(0.2, 2, 2), rng.uniform(-4, 4), round_=rng.random() < 0.3)
        d = _plain_overlap(a, b)
        assert overlap_depth(a, b) == d
        assert overlap_depth(a, b, np.concatenate([edge_normals(a), edge_normals(b)])) == d
    square = footprint([0, 0], [2, 2], 0.0)
    assert np.allclose(np.linalg.norm(edge_normals(square), axis=1), 1.0)
    assert overlap_depth(square, footprint([1.5, 0], [2, 2], 0.0)) == 0.5


def test_overlaps_are_cached_by_footprint_and_library():
    lib = load_library("lego")
    shape = next(iter(lib.shapes))
    tex = next(iter(lib.textures))
    h = lib.shapes[shape].height
    low = HypBrick(shape, tex, np.array([0.0, 0.0, h / 2]), 0.0, 0)
    high = HypBrick(shape, tex, np.array([0.3, 0.1, 5.0]), 0.4, 1)
    plain = _plain_overlap(footprint(low.position[:2], lib.shapes[shape].size[:2], 0.0),
                           footprint(high.position[:2], lib.shapes[shape].size[:2], 0.4))
    assert hyp._overlap(low, high, lib) == plain
    out = restack([low, high], lib)
    assert out[0] is low and out[1] is not high and np.isclose(out[1].position[2], 1.5 * h)
    assert out[1].footprint_key == high.footprint_key  # restacked: a new brick, the same footprint
    # a library whose shape of the same name is twice as wide must not share the cache
    sh = lib.shapes[shape]
    wide = dataclasses.replace(lib, shapes={**lib.shapes, shape: dataclasses.replace(sh, size=(2 * sh.size[0], 2 * sh.size[1], sh.size[2]))})
    assert hyp._overlap(low, high, wide) == _plain_overlap(
        footprint(low.position[:2], wide.shapes[shape].size[:2], 0.0),
        footprint(high.position[:2], wide.shapes[shape].size[:2], 0.4)) > plain
    side = HypBrick(shape, tex, np.array([0.3, 0.1, h / 2]), 0.4, 1)  # same height range as low
    assert interpenetration([low, side, out[1]], lib) == max(0.0, plain)


def test_near_pairs_of_a_trial_patched_from_the_last_whole_answer_are_the_whole_answer():
    """A move's trial differs from the hypothesis in one footprint: its near pairs come from the last answer
    computed in whole, patched at that brick's row; they must equal the pairs computed in whole."""
    lib = load_library("lego")
    names, tex = list(lib.shapes), next(iter(lib.textures))
    rng = np.random.default_rng(5)
    patched = 0
    for _ in range(200):
        n = int(rng.integers(2, 12))
        bricks = [HypBrick(names[int(rng.integers(len(names)))], tex, np.array([*rng.uniform(-3, 3, 2), 0.5]),
                           float(rng.choice([0.0, np.pi / 2])), k) for k in range(n)]
        hyp._NEAR[:] = None, None
        hyp._NEAR_WHOLE[:] = None, None
        hyp._near_pairs(bricks, lib)
        i = int(rng.integers(n))
        trial = list(bricks)
        trial[i] = bricks[i].moved(position=[*rng.uniform(-3, 3, 2), 0.5], shape=names[int(rng.integers(len(names)))])
        got = hyp._near_pairs(trial, lib)
        patched += hyp._NEAR_WHOLE[0][1] != hyp._NEAR[0][1]  # answered by the patch, not in whole
        hyp._NEAR[:] = None, None
        hyp._NEAR_WHOLE[:] = None, None
        assert got == hyp._near_pairs(trial, lib)
    assert patched == 200


def test_moved_copies_the_fields_and_keeps_the_footprint_key_only_where_it_holds():
    b = HypBrick("brick_1x2", "red", np.array([1.0, 2.0, 0.6]), 0.5, 3)
    key = b.footprint_key
    c = b.moved(texture="blue", source=-1)
    assert (c.shape, c.texture, c.yaw, c.source) == ("brick_1x2", "blue", 0.5, -1) and c.footprint_key == key
    assert np.array_equal(c.position, b.position)
    d = b.moved(position=[4, 5, 6], yaw=7.0)
    assert d.position.dtype == np.float64 and d.position.tolist() == [4.0, 5.0, 6.0]
    assert d.yaw == hyp.wrap_angle(7.0) and d.footprint_key == ("brick_1x2", 4.0, 5.0, d.yaw)
    assert b.moved(shape="plate_1x1").footprint_key[0] == "plate_1x1"
    assert b.position.tolist() == [1.0, 2.0, 0.6] and b.texture == "red"  # the original unchanged
    p = [0.0, 0.0, 0.0]
    e = b.moved(position=p)
    p[0] = 9.0
    assert e.position[0] == 0.0  # copied, not aliased
    with pytest.raises(TypeError, match="colour"):
        b.moved(colour="blue")
