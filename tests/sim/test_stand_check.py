"""The CLEVR generator's stand check is the step player: a player can borrow the generator's world and then
plays exactly as a fresh one (what ``neural-assembler playback`` does); a scene the player finds not
standing is generated again."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import sample_scenes.clevr as clevr
from core_model.library import load_library
from core_model.sim.playback import play_scene
from core_model.sim.player import PlaybackParams, Player, truth_sequence
from core_model.sim.world import BrickWorld
from sample_scenes.clevr import ClevrParams, generate_clevr_scene

SMALL = dict(min_bricks=4, max_bricks=6, views=1, image_size=32)


@pytest.fixture(scope="module")
def lib():
    return load_library("clevr")


@pytest.fixture(scope="module")
def scene(lib):
    return generate_clevr_scene(np.random.default_rng(21), ClevrParams(**SMALL), library=lib).scene


def test_a_player_in_a_borrowed_world_plays_as_in_a_fresh_one(lib, scene):
    fresh = Player(lib, truth_sequence(scene), scene=scene)
    fresh.goto(len(fresh))
    end_fresh = fresh.finish()
    fresh.close()
    world = BrickWorld(lib, time_step=1 / 60)  # another time step, and bricks left from earlier work
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (0.3, 0.2, 0.5))
    world.step(30)
    borrowed = Player(lib, truth_sequence(scene), scene=scene, world=world)
    assert borrowed.world is world and len(world) == 0 and world.time_step == PlaybackParams().time_step
    borrowed.goto(len(borrowed))
    end = borrowed.finish()
    assert all(a.same_as(b) for a, b in zip(fresh.snapshots, borrowed.snapshots))
    assert [v.to_dict() for v in fresh.verdicts] == [v.to_dict() for v in borrowed.verdicts]
    np.testing.assert_array_equal(end["final_positions"], end_fresh["final_positions"])
    assert end["stable"] and end["matching"]
    borrowed.close()  # the borrowed world stays open
    world.add_brick(lib.shapes["cube"], lib.textures["red"], (0, 0, 0.5))
    assert len(world) == len(scene.bricks) + 1
    world.close()


def test_the_stand_check_says_what_playback_says(lib, scene):
    with BrickWorld(lib) as world:
        assert clevr._plays_back_standing(scene, lib, world, PlaybackParams())
        rep = play_scene(scene, lib, "truth")
        assert rep["stable"] and rep["matching"]
        lifted = dataclasses.replace(scene, bricks=[dataclasses.replace(b) for b in scene.bricks])
        top = int(np.argmax([b.position[2] for b in lifted.bricks]))
        lifted.bricks[top].position = lifted.bricks[top].position + np.array([0.0, 0.0, 1.5])  # floats: it falls
        assert not clevr._plays_back_standing(lifted, lib, world, PlaybackParams())
        rep = play_scene(lifted, lib, "truth")
        assert not (rep["stable"] and rep["matching"])


def test_a_scene_the_player_rejects_is_generated_again(lib, monkeypatch):
    verdicts = iter([False, True])
    monkeypatch.setattr(clevr, "_plays_back_standing", lambda *a: next(verdicts))
    out = generate_clevr_scene(np.random.default_rng(5), ClevrParams(**SMALL), library=lib)
    assert out.scene.source["scene_attempts"] == 2
    monkeypatch.setattr(clevr, "_plays_back_standing", lambda *a: False)
    out = generate_clevr_scene(np.random.default_rng(5), ClevrParams(**SMALL, scene_attempts=3), library=lib)
    assert out.scene.source["scene_attempts"] == 3  # the last attempt is kept


def test_the_generator_keeps_no_copy_of_the_players_settings():
    own = {f.name for f in dataclasses.fields(ClevrParams)}
    shared = {f.name for f in dataclasses.fields(PlaybackParams)}
    assert not own & shared, own & shared
    assert isinstance(ClevrParams().playback, PlaybackParams)
