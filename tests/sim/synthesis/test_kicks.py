"""Kicks (core_model/sim/synthesis/kicks.py): a LEGO move committed provisionally (a height swap, a column
split again, a brick as its other height), the per-brick moves, the texture fit and the removals after it,
kept only if the end costs less.

The scene is the bundled LEGO scene_000002, whose orange brick_2x3 (z 1.6 to 2.8) carries a blue plate_1x1:
misread as an orange plate_2x3 under an orange brick_1x1, the column's top where it is."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from core_model import studs
from core_model.sim.synthesis import kicks, lego, moves
from core_model.sim.synthesis.scene_moves import prune
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_lego_moves import _ambiguous, as_prediction, has, open_world, search_of
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "lego" / "scene_000002"
UNDER, OVER = 3, 5  # brick_2x3 orange at (-2, 4.5, 2.2); plate_1x1 blue at (-1.5, 4.5, 3.0) on it


@pytest.fixture(scope="module")
def world():
    yield from open_world(SCENE, {UNDER: "brick_2x3", OVER: "plate_1x1"})


def truth(scene, lib):
    return as_prediction(scene, [network_brick(scene, lib, t) for t in range(len(scene.bricks))])


def misread(scene, lib):
    """The truth as a confident network gives it, but the column read the other way up: a plate_2x3 (the
    brick a close second) under a brick_1x1 in the orange of the brick under it (the plate a close second,
    blue third)."""
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    bricks[UNDER] = _ambiguous(bricks[UNDER], lib, "plate_2x3", "brick_2x3", [-2.0, 4.5, 1.8])
    bricks[OVER] = _ambiguous(network_brick(scene, lib, OVER, texture="orange"), lib, "brick_1x1", "plate_1x1",
                              [-1.5, 4.5, 2.6])
    return as_prediction(scene, bricks)


def kicking(s, n: int = 6, margin: float | None = None):
    s.p = dataclasses.replace(s.p, kicks=n, kick_margin=s.p.kick_margin if margin is None else margin)
    return s


def test_a_kick_and_the_moves_after_it_mend_the_column(world):
    """The height swap alone rebuilds the brick but leaves the plate on it orange; the kick's texture fit
    after the swap gives it its blue."""
    scene, lib, labels = world
    alone = search_of(misread(scene, lib), scene, lib, labels)
    assert lego.swap_heights(alone) == 1
    assert has(alone.cur, scene, UNDER) and not has(alone.cur, scene, OVER)
    s = kicking(search_of(misread(scene, lib), scene, lib, labels))
    before = s.cur_cost
    kicks.kick(s, prune, {})
    assert has(s.cur, scene, UNDER) and has(s.cur, scene, OVER) and len(s.cur) == len(scene.bricks)
    assert s.cur_cost < min(before, alone.cur_cost)


def test_a_kick_that_does_not_pay_is_undone(world, monkeypatch):
    """On the truth every swap and column split costs more (more than the default margin, so the margin is
    lifted here): each is committed, the moves after it run, and the truth comes back, brick for brick, at
    its cost."""
    scene, lib, labels = world
    s = kicking(search_of(truth(scene, lib), scene, lib, labels), margin=1e9)
    start, cost, calls = s.cur, s.cur_cost, []
    descend = kicks.descend
    monkeypatch.setattr(kicks, "descend", lambda s, *a: calls.append(s.cur is not start) or descend(s, *a))
    assert kicks.kick(s, prune, {}) == []
    assert calls and all(calls)  # kicks were tried, each from a hypothesis other than the truth
    assert s.cur is start and s.cur_cost == pytest.approx(cost)


def test_a_descent_whose_moves_undo_the_kick_stops_before_the_texture_fit_and_pruning(world):
    """The truth's descents all lead back to it; a descent whose per-brick moves rebuild the hypothesis it
    started from, brick for brick, neither fits textures nor prunes (that would retrace the search before
    the kick); one that ends elsewhere does both."""
    scene, lib, labels = world
    s = kicking(search_of(truth(scene, lib), scene, lib, labels), margin=1e9)
    saved = s.cur
    made = lego.swap_trials(s, {}) + lego.column_trials(s, {}) + lego.height_trials(s, {})
    assert made
    removes, fits = [], []
    fit = s.fit_textures
    s.fit_textures = lambda: fits.append(1) or fit()
    undone = 0
    for bricks, _ in made:
        s.commit(s.restack(bricks))
        got = kicks.descend(s, saved, lambda s: removes.append(1) or [], {})
        if kicks._state(s.cur) == kicks._state(saved):
            undone += 1
            assert got == [] and not removes and not fits
        else:
            assert len(removes) == 1 and len(fits) == 1
        removes.clear(), fits.clear()
        s.commit(saved)
    assert undone >= 1


def test_kicks_are_bounded(world, monkeypatch):
    """At most ``RefineParams.kicks`` are tried; 0 tries none; none costs more than ``kick_margin`` above
    the current cost."""
    scene, lib, labels = world
    calls = []
    descend = kicks.descend
    monkeypatch.setattr(kicks, "descend", lambda *a: calls.append(1) or descend(*a))
    kicks.kick(kicking(search_of(truth(scene, lib), scene, lib, labels), 2, 1e9), prune, {})
    assert len(calls) == 2
    kicks.kick(kicking(search_of(truth(scene, lib), scene, lib, labels), 0, 1e9), prune, {})
    assert len(calls) == 2
    kicks.kick(kicking(search_of(truth(scene, lib), scene, lib, labels), 6, 0.0), prune, {})
    assert len(calls) == 2


def test_the_refinement_kicks_under_gravity_on_lego(world, monkeypatch):
    """The refinement kicks once, in the gravity phase, and mends the column; ``kicks=0`` turns it off (no
    kick is tried)."""
    scene, lib, _ = world
    calls = []
    kick = kicks.kick
    from core_model.sim.synthesis import search

    monkeypatch.setattr(search, "kick", lambda s, *a: calls.append(s.snap) or kick(s, *a))
    descents = []
    descend = kicks.descend
    monkeypatch.setattr(kicks, "descend", lambda *a: descents.append(1) or descend(*a))
    refined = refine_prediction(misread(scene, lib), scene, lib)
    assert calls == [None] and descents
    assert has(refined.bricks, scene, UNDER) and has(refined.bricks, scene, OVER)
    descents.clear()
    refine_prediction(misread(scene, lib), scene, lib, params=RefineParams(kicks=0))
    assert not descents


def test_height_trials_give_each_brick_its_other_height(world):
    """A kick's trials include each brick as the other height of its footprint (brick <-> plate) at its own
    bottom, once per brick and shape."""
    scene, lib, labels = world
    s = search_of(truth(scene, lib), scene, lib, labels)
    seen: dict = {}
    trials = lego.height_trials(s, seen)
    assert len(trials) == len(s.cur)  # every LEGO footprint comes as a brick and a plate
    for bricks, mapping in trials:
        assert mapping == list(range(len(s.cur)))
        (k,) = [k for k, b in enumerate(bricks) if b is not s.cur[k]]
        a, b = s.cur[k], bricks[k]
        sa, sb = lib.shapes[a.shape], lib.shapes[b.shape]
        assert sa.size[:2] == pytest.approx(sb.size[:2]) and sa.height != pytest.approx(sb.height)
        assert b.position[2] - sb.height / 2 == pytest.approx(a.position[2] - sa.height / 2)
        assert b.position[:2] == pytest.approx(a.position[:2]) and b.texture == a.texture
    assert lego.height_trials(s, seen) == []


SHORT = 4  # brick_1x2 red at (-2, 2.5, 2.2), along x: cells x -3..-1, y 2..3


def short_read(scene, lib):
    """The truth as a confident network gives it, but the red brick_1x2 read as a brick_1x1 on its right
    half (the brick_1x2 a close second)."""
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    bricks[SHORT] = _ambiguous(bricks[SHORT], lib, "brick_1x1", "brick_1x2", [-1.5, 2.5, 2.2])
    return as_prediction(scene, bricks)


def cells(b, lib):
    nx, ny = studs.turned_footprint(lib.shapes[b.shape], b.yaw)
    return round(b.position[0] - nx / 2), round(b.position[1] - ny / 2), nx, ny


def test_footprint_trials_give_each_brick_its_next_footprints(world):
    """A kick's trials include each brick as the next library footprint of its height one row longer or
    shorter along one axis, on every seat that holds its cells or lies in them, its bottom and colour kept,
    once per brick, shape and seat; the red brick_1x2 read as a brick_1x1 finds its truth among them."""
    scene, lib, labels = world
    s = search_of(short_read(scene, lib), scene, lib, labels)
    seen: dict = {}
    trials = lego.footprint_trials(s, seen)
    assert trials
    found = False
    for bricks, mapping in trials:
        assert mapping == list(range(len(s.cur)))
        (k,) = [k for k, b in enumerate(bricks) if b is not s.cur[k]]
        a, b = s.cur[k], bricks[k]
        assert lib.shapes[a.shape].height == lib.shapes[b.shape].height and b.position[2] == a.position[2]
        assert b.texture == a.texture
        (i0, j0, nx, ny), (i1, j1, mx, my) = cells(a, lib), cells(b, lib)
        assert (nx == mx) != (ny == my)  # one axis kept, the other one longer or shorter
        grown = mx >= nx and my >= ny
        inner, outer = ((i0, j0, nx, ny), (i1, j1, mx, my)) if grown else ((i1, j1, mx, my), (i0, j0, nx, ny))
        assert outer[0] <= inner[0] and inner[0] + inner[2] <= outer[0] + outer[2]
        assert outer[1] <= inner[1] and inner[1] + inner[3] <= outer[1] + outer[3]
        found |= has(bricks, scene, SHORT)
    assert found
    assert lego.footprint_trials(s, seen) == []


def test_a_kick_grows_a_brick_read_one_stud_short(world, monkeypatch):
    """The brick_1x1 where the brick_1x2 lies is mended by a kick from the footprint trials alone (the other
    kinds of trial turned off here: a brick_1x1 as the plate, then its shape move, mends it too); without
    them no kick is tried and it stays."""
    scene, lib, labels = world
    for other in ("swap_trials", "column_trials", "height_trials"):
        monkeypatch.setattr(lego, other, lambda s, seen, *a: [])
    s = kicking(search_of(short_read(scene, lib), scene, lib, labels))
    before = s.cur_cost
    kicks.kick(s, prune, {})
    assert has(s.cur, scene, SHORT) and len(s.cur) == len(scene.bricks) and s.cur_cost < before
    s = kicking(search_of(short_read(scene, lib), scene, lib, labels))
    s.p = dataclasses.replace(s.p, kick_footprints=False)
    kicks.kick(s, prune, {})
    assert not has(s.cur, scene, SHORT) and s.cur_cost == pytest.approx(before)


def test_lego_shape_candidates_are_kept_by_the_bricks_value(world):
    """``lego.shape_candidates`` (what the shape moves and the absorptions try) gives what
    ``moves.lego_shape_candidates`` gives, the same list for a brick of the same value, another for another
    brick."""
    scene, lib, labels = world
    s = search_of(truth(scene, lib), scene, lib, labels)
    b, shapes = s.cur[UNDER], list(lib.shapes)
    got = lego.shape_candidates(s, b, shapes, 1.0)
    want = moves.lego_shape_candidates(b, shapes, lib, 1.0)
    assert len(got) > 20
    assert [(c.shape, c.yaw, tuple(c.position)) for c in got] == [(c.shape, c.yaw, tuple(c.position)) for c in want]
    assert lego.shape_candidates(s, b.moved(position=b.position), shapes, 1.0) is got
    assert lego.shape_candidates(s, b.moved(texture="blue"), shapes, 1.0) is not got
    assert lego.shape_candidates(s, s.cur[OVER], shapes, 1.0) is not got
