"""The LEGO split (core_model/sim/synthesis/lego.py): one brick read where two of its colour lie in a row,
over the cells of one and part of the other (a 2x4 where a 2x2 and a 2x3 lie: no library brick covers
both, so neither the shape move nor an addition beside the brick, which would pass through it, mends it).

And the recut: two bricks of two colours side by side, the boundary between them misread.

The truth is a bundled LEGO scene restaged: its red brick_1x2 made a brick_2x2 (orange, or red) beside the
orange brick_2x3, the photos rendered again in the simulator."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.library import load_library
from core_model.scene import load_scene, save_scene
from core_model.sim.synthesis import lego
from core_model.sim.synthesis.labels import labeller
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from core_model.sim.visibility import visibility
from core_model.sim.world import BrickWorld
from tests.sim.synthesis.test_lego_moves import _ambiguous, as_prediction, has, search_of
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "lego" / "scene_000002"
LONG, SHORT = 3, 4  # orange brick_2x3 (cells x -3..-1, y 3..6) and, restaged, orange brick_2x2 (y 1..3)
READ = ("brick_2x4", [-2.0, 4.0, 2.2])  # the network's one brick: cells y 2..6, half of the 2x2 left out


def restaged(folder, texture: str):
    """(scene, library, labeller): scene_000002 with its brick 4 (red brick_1x2, cells y 2..3) a brick_2x2 of
    ``texture`` on cells y 1..3, beside brick 3 in a row of five studs (it rests on brick 1 below)."""
    orig = load_scene(SCENE)
    lib = load_library(orig.library)
    assert (orig.bricks[LONG].shape, orig.bricks[LONG].texture) == ("brick_2x3", "orange")
    assert np.allclose(orig.bricks[LONG].position, [-2.0, 4.5, 2.2])
    bricks = list(orig.bricks)
    bricks[SHORT] = dataclasses.replace(bricks[SHORT], shape="brick_2x2", texture=texture,
                                        position=np.array([-2.0, 2.0, 2.2]), yaw=0.0, quaternion=quat_from_yaw(0.0))
    with BrickWorld(lib) as w:
        for b in bricks:
            w.add_brick(lib.shapes[b.shape], lib.textures[b.texture], b.position, b.quaternion)
        images, masks = w.render(orig.cameras)
        pixels, frac = visibility(w, orig.cameras, masks)
    bricks = [dataclasses.replace(b, keypoints=np.stack([c.project(b.position)[0, :2] for c in orig.cameras]),
                                  visible_pixels=pixels[t], visible_fraction=frac[t]) for t, b in enumerate(bricks)]
    path = save_scene(dataclasses.replace(orig, bricks=bricks), folder / "scene", images=images,
                      masks=[m.astype(np.uint8) for m in masks])
    return load_scene(path), lib


def _opened(tmp_path_factory, texture: str):
    """A module fixture's (scene, library, labeller) of :func:`restaged`; closes the labeller."""
    scene, lib = restaged(tmp_path_factory.mktemp(texture), texture)
    labels = labeller(lib, RefineParams().labels)
    yield scene, lib, labels
    labels.close()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The orange 2x2 beside the orange 2x3."""
    yield from _opened(tmp_path_factory, "orange")


@pytest.fixture(scope="module")
def two_colours(tmp_path_factory):
    """A red 2x2 beside the orange 2x3."""
    yield from _opened(tmp_path_factory, "red")


def misread(scene, lib):
    """The truth as a confident network gives it, the two orange bricks read as one brick_2x4 over the 2x3's
    cells and half the 2x2's (the 2x3 a close second)."""
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks)) if t != SHORT]
    k = LONG if LONG < SHORT else LONG - 1
    bricks[k] = _ambiguous(bricks[k], lib, READ[0], "brick_2x3", READ[1])
    return as_prediction(scene, bricks)


def test_the_split_rebuilds_the_two_bricks(world):
    scene, lib, labels = world
    s = search_of(misread(scene, lib), scene, lib, labels)
    assert len(s.cur) == len(scene.bricks) - 1 and not has(s.cur, scene, LONG) and not has(s.cur, scene, SHORT)
    before = s.cur_cost
    assert lego.split_bricks(s) == 1
    assert len(s.cur) == len(scene.bricks) and has(s.cur, scene, LONG) and has(s.cur, scene, SHORT)
    assert s.cur_cost < before
    new = next(b for b in s.cur if b.source < 0)  # the other brick: one the network never proposed
    assert s.net(new).fallback == "synthesis_added"


def test_the_split_keeps_a_brick_whose_cells_are_all_there(world):
    """The true 2x3 alone: splitting it, or it grown into cells the 2x2 holds, only costs."""
    scene, lib, labels = world
    s = search_of(as_prediction(scene, [network_brick(scene, lib, t) for t in range(len(scene.bricks))]),
                  scene, lib, labels)
    assert lego.split_bricks(s) == 0 and len(s.cur) == len(scene.bricks)


def test_the_refinement_mends_the_pair_with_the_split(world):
    """At the end of the search. The additions of unexplained foreground off: they mend this pair another way
    that looks the same (a 1x2 on the 2x2's row the 2x4 leaves out: the same cells, the same colour; the
    network's 2x4 decides), where on validation scenes they did not."""
    scene, lib, _ = world
    pred, params = misread(scene, lib), RefineParams(explain=False)
    refined = refine_prediction(pred, scene, lib, params=params)
    assert has(refined.bricks, scene, LONG) and has(refined.bricks, scene, SHORT)
    assert len(refined.bricks) == len(scene.bricks)
    without = refine_prediction(pred, scene, lib, params=dataclasses.replace(params, split=False))
    assert not (has(without.bricks, scene, LONG) and has(without.bricks, scene, SHORT))


def misplaced_boundary(scene, lib):
    """The truth as a confident network gives it, the orange 2x3 read as a 2x4 over half the 2x2's cells
    and the 2x2 as the 1x2 (turned) on the row left (each with the true shape a close second)."""
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    bricks[LONG] = _ambiguous(bricks[LONG], lib, READ[0], "brick_2x3", READ[1])
    short = dataclasses.replace(bricks[SHORT], yaw=float(np.pi / 2), view_yaw=np.full(len(scene.cameras), np.pi / 2))
    bricks[SHORT] = _ambiguous(short, lib, "brick_1x2", "brick_2x2", [-2.0, 1.5, 2.2])
    return as_prediction(scene, bricks)


def test_the_recut_moves_the_boundary_between_two_colours(two_colours):
    scene, lib, labels = two_colours
    s = search_of(misplaced_boundary(scene, lib), scene, lib, labels)
    assert len(s.cur) == len(scene.bricks) and not has(s.cur, scene, LONG) and not has(s.cur, scene, SHORT)
    before = s.cur_cost
    assert lego.recut_pairs(s) == 1
    assert len(s.cur) == len(scene.bricks) and has(s.cur, scene, LONG) and has(s.cur, scene, SHORT)
    assert s.cur_cost < before
    assert {b.source for b in s.cur} == set(range(len(scene.bricks)))  # each keeps its network say


def test_the_recut_leaves_a_pair_of_one_colour(world):
    """Of one colour the photos cannot tell where the cut lies: the network's shapes stay."""
    scene, lib, labels = world
    s = search_of(misplaced_boundary(scene, lib), scene, lib, labels)
    assert lego.recut_pairs(s) == 0


def test_the_refinement_recuts_at_the_end_under_gravity(two_colours, monkeypatch):
    """The recut runs once, in the gravity phase, where the refinement ends (this pair the per-brick moves mend
    too, so the spy checks the call); ``recut=False`` turns it off."""
    scene, lib, _ = two_colours
    pred, calls = misplaced_boundary(scene, lib), []
    recut = lego.recut_pairs
    monkeypatch.setattr(lego, "recut_pairs", lambda s: calls.append(s.snap) or recut(s))
    refined = refine_prediction(pred, scene, lib)
    assert calls == [None]
    assert has(refined.bricks, scene, LONG) and has(refined.bricks, scene, SHORT)
    refine_prediction(pred, scene, lib, params=RefineParams(recut=False))
    assert calls == [None]
