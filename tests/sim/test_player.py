"""The step player and headless playback (core_model.sim.player, core_model.sim.playback): determinism, saved-state stepping, verdicts, robustness,
LEGO stud connections, the headless report and command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.library import load_library
from core_model.prediction import load_prediction, save_prediction
from core_model.sim.playback import PlaybackInputError, play_path, play_scene
from core_model.sim.player import Item, PlaybackParams, Player, truth_sequence

BUNDLED = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr"


@pytest.fixture(scope="module")
def clevr():
    return load_library("clevr")


@pytest.fixture(scope="module")
def generated(clevr):
    """Freshly generated CLEVR-Assembly scenes (in memory), by seed."""
    from sample_scenes.clevr import generate_clevr_scene

    out = {}
    for seed in range(6):
        sc = generate_clevr_scene(np.random.default_rng(seed), library=clevr).scene
        sc.name = f"gen_{seed}"
        out[seed] = sc
    return out


def test_replay_is_deterministic(generated, clevr):
    scene = generated[0]
    a, b = (Player(clevr, truth_sequence(scene), scene=scene) for _ in range(2))
    a.goto(len(a))
    b.goto(len(b))
    assert len(a.snapshots) == len(scene.bricks) + 1
    assert all(x.same_as(y) for x, y in zip(a.snapshots, b.snapshots))
    assert [v.to_dict() for v in a.verdicts] == [v.to_dict() for v in b.verdicts]


def test_back_and_forth_equals_a_fresh_replay(generated, clevr):
    scene = generated[2]
    n = len(scene.bricks)
    fresh = Player(clevr, truth_sequence(scene), scene=scene)
    fresh.goto(n)
    p = Player(clevr, truth_sequence(scene), scene=scene)
    p.goto(5)
    p.goto(2)  # back: the saved state of step 2, not reversed physics
    assert p.state().same_as(fresh.snapshots[2])
    pos, quat = p.world.poses()  # the live world was restored too
    np.testing.assert_array_equal(pos, fresh.snapshots[2].positions)
    np.testing.assert_array_equal(quat, fresh.snapshots[2].quaternions)
    p.goto(4)
    p.back()
    p.goto(n)
    assert all(x.same_as(y) for x, y in zip(p.snapshots, fresh.snapshots))
    assert [v.to_dict() for v in p.verdicts] == [v.to_dict() for v in fresh.verdicts]
    assert p.finish()["stable"] == fresh.finish()["stable"]


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_true_sequence_of_a_generated_scene_stands_and_matches(generated, clevr, seed):
    rep = play_scene(generated[seed], clevr, "truth")
    assert rep["stable"], [s["message"] for s in rep["steps"] if not s["ok"]]
    assert rep["matching"] and rep["complete_rate"] == pytest.approx(100.0)


def test_true_sequences_of_the_bundled_scenes(clevr):
    if not (BUNDLED.exists() and any(BUNDLED.iterdir())):
        pytest.skip("no bundled CLEVR samples in sample_scenes/data/clevr yet")
    report = play_path(BUNDLED, "truth")
    bad = [r for r in report["scenes"] if not (r["stable"] and r["matching"])]
    assert not bad, bad
    assert all(r["complete_rate"] == pytest.approx(100.0) for r in report["scenes"])


def test_true_sequences_of_the_bundled_lego_scenes():
    """LEGO models stand on the ground's stud grid: before it (friction only, 20 solver iterations) 3 of
    the 4 bundled LEGO scenes' true sequences toppled or ended off target."""
    report = play_path(BUNDLED.parent / "lego", "truth")
    assert len(report["scenes"]) == 4
    bad = [(r["scene"], [s["message"] for s in r["steps"] if not s["ok"]])
           for r in report["scenes"] if not (r["stable"] and r["matching"])]
    assert not bad, bad


def _two_brick_scene(tmp_path):
    """Cube on the ground, slab on top of it (edge 0 -> 1)."""
    from core_model.scene import load_scene, save_scene
    from tests.fixtures.scenes import two_brick_scene as make_scene

    scene, images, masks = make_scene()
    return load_scene(save_scene(scene, tmp_path / "two", images=images, masks=masks))


def test_a_brick_placed_before_its_support_is_reported_at_that_step(tmp_path, clevr):
    scene = _two_brick_scene(tmp_path)
    scene.order = [1, 0]  # the slab first: nothing under it yet
    rep = play_scene(scene, clevr, "truth")
    first, second = rep["steps"]
    assert rep["first_failure"] == 0
    assert first["fell"] and not first["in_place"] and first["drop"] == pytest.approx(1.0, abs=0.05)
    assert "fell off its support" in first["message"]
    assert second["spawn_collision"] and second["collided_with"] == [0]  # the slab now lies where the cube goes
    assert not rep["matching"] and rep["complete_rate"] < 100.0
    scene.order = [0, 1]
    ok = play_scene(scene, clevr, "truth")
    assert ok["first_failure"] is None and ok["stable"] and ok["complete_rate"] == pytest.approx(100.0)


def _prediction_of(scene, tmp_path):
    from tests.fixtures.rendered import noisy_prediction

    pred = noisy_prediction(scene, seed=0, position_noise=0.0, keypoint_noise=0.0)
    save_prediction(pred, scene.path)
    return load_prediction(scene.path)


def test_robustness_bad_poses_missing_shape_empty(tmp_path, clevr):
    from tests.fixtures.rendered import make_scene

    scene = make_scene(tmp_path / "s", n_bricks=6, seed=1)
    pred = _prediction_of(scene, tmp_path)
    order = list(pred.order)
    b = [pred.bricks[i] for i in order]
    b[0].position = np.array([np.nan, 0.0, 0.5])
    b[1].position = np.array([1e9, 0.0, 0.5])
    b[2].shape = "dodecahedron"
    b[3].position = b[4].position.copy()  # interpenetrates the brick of step 4 once that spawns
    b[5].position = b[5].position + np.array([0.0, 0.0, 3.0])  # floating: it falls
    rep = play_scene(scene, clevr, "predicted", pred)
    steps = rep["steps"]
    assert len(steps) == 6 and rep["first_failure"] == 0
    assert "not finite" in steps[0]["problem"] and steps[0]["position_error"] is None
    assert "beyond" in steps[1]["problem"]
    assert "'dodecahedron' is not in the clevr library" in steps[2]["problem"]
    assert not steps[3]["problem"] and steps[4]["spawn_collision"] and 3 in steps[4]["collided_with"]
    assert steps[5]["drop"] > 2.0
    json.dumps(rep, allow_nan=False, default=float)  # the report stays valid JSON
    pred.bricks, pred.order, pred.edges = [], [], []
    pred.edge_probs = np.zeros((0, 0))
    empty = play_scene(scene, clevr, "predicted", pred)
    assert empty["steps"] == [] and empty["complete_rate"] == 0.0 and empty["first_failure"] == 0
    assert "no bricks" in empty["problems"][0]


def test_lego_overhang_holds_by_its_studs():
    lib = load_library("lego")
    items = [Item(0, "brick_2x4", "red", np.array([0.0, 0.0, 0.6]), quat_from_yaw(0.0)),
             Item(1, "brick_1x2", "blue", np.array([0.5, 1.0, 1.8]), quat_from_yaw(0.0)),
             # held by one end stud, 3 studs out over the edge: its centre of mass is far off its support
             Item(2, "brick_1x4", "green", np.array([2.0, 1.5, 3.0]), quat_from_yaw(math.pi / 2))]
    held = Player(lib, items)
    held.goto(3)
    assert [v.connected_to for v in held.verdicts] == [[-1], [0], [1]]  # the base on the ground's studs
    assert "plugged onto the ground" in held.verdicts[0].message()
    assert all(v.ok for v in held.verdicts), [v.message() for v in held.verdicts]
    end = held.finish()
    assert end["stable"]
    np.testing.assert_allclose(end["final_positions"][2], items[2].position, atol=0.05)
    friction_only = Player(lib, items, PlaybackParams(connections=False))
    friction_only.goto(3)
    assert friction_only.verdicts[2].fell  # without the stud model the overhang tips over


def test_lego_model_overhanging_its_base_stands_on_the_ground_studs():
    """A 1x2 base carrying a 2x4 that reaches 3 studs past it: on a smooth table the model tips over its
    base; on the ground's stud grid (the scene format's LEGO grid continues on the ground) it stands."""
    lib = load_library("lego")
    items = [Item(0, "brick_1x2", "red", np.array([0.5, 1.0, 0.6]), quat_from_yaw(0.0)),
             Item(1, "brick_2x4", "blue", np.array([1.0, 3.0, 1.8]), quat_from_yaw(0.0))]
    on_studs = Player(lib, items)
    end = on_studs.finish()
    assert [v.connected_to for v in on_studs.verdicts] == [[-1], [0]]
    assert all(v.ok for v in on_studs.verdicts), [v.message() for v in on_studs.verdicts]
    assert end["stable"]
    # the same base half a stud off the grid is not plugged in: it rests by friction and the model tips
    off_grid = [Item(0, "brick_1x2", "red", np.array([0.9, 1.0, 0.6]), quat_from_yaw(0.0)),
                Item(1, "brick_2x4", "blue", np.array([1.4, 3.0, 1.8]), quat_from_yaw(0.0))]
    loose = Player(lib, off_grid)
    loose.finish()
    assert loose.verdicts[0].connected_to == []
    assert not all(v.ok for v in loose.verdicts)


def test_headless_report_and_command(tmp_path):
    from app.cli import main
    from tests.fixtures.rendered import make_dataset

    ds = make_dataset(tmp_path / "ds", n=2)
    out = tmp_path / "report.json"
    assert main(["playback", str(ds), "--out", str(out), "--gif", str(tmp_path / "gif")]) == 0
    report = json.loads(out.read_text())
    assert [s["scene"] for s in report["scenes"]] == ["scene_000", "scene_001"]
    for s in report["scenes"]:
        assert {"scene", "stable", "complete_rate", "first_failure", "steps"} <= set(s)
        assert len(s["steps"]) == 8 and isinstance(s["stable"], bool)
    # scene_001's brick 3 was moved 1.5 units by noisy_prediction(wrong=(3,)): it lands in another brick
    assert report["scenes"][1]["first_failure"] is not None and report["scenes"][1]["complete_rate"] < 100
    summ = report["summary"]
    assert summ["scenes"] == 2 and 0 <= summ["stable_and_matching_share"] <= 100
    assert sum(summ["first_failure_histogram"].values()) == 2
    from PIL import Image

    gif = Image.open(tmp_path / "gif" / "scene_000.gif")
    assert gif.n_frames > 5
    (ds / "scene_001" / "prediction.json").unlink()
    with pytest.raises(PlaybackInputError, match=r"scene_001/prediction.json: file not found"):
        play_path(ds, "predicted")
    assert main(["playback", str(ds), "--out", str(out)]) == 2
    assert main(["playback", str(ds), "--sequence", "truth", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["summary"]["stable_and_matching_share"] == 100.0
