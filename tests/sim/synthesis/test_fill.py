"""Gap filling (core_model.sim.synthesis.fill): a brick the network never proposed, hidden under a tower,
is added where the photos and gravity need it; and the search never returns a hypothesis that costs more
than the network's own bricks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.library import load_library
from core_model.metrics import per_scene_metrics
from core_model.prediction import Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis.fill import filler_yaws
from core_model.sim.synthesis.hypothesis import gaps
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_search import network_brick

SAMPLES = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr"


def without(scene, lib, missing: int) -> Prediction:
    """The scene's truth as a confident network gives it, brick ``missing`` left out (not even a candidate)."""
    keep = [t for t in range(len(scene.bricks)) if t != missing]
    bricks = [network_brick(scene, lib, t) for t in keep]
    masks = []
    for k in range(scene.num_views):
        m, out = scene.mask(k), np.zeros((scene.cameras[k].height, scene.cameras[k].width), np.int32)
        for p, t in enumerate(keep):
            out[m == t + 1] = p + 1
        masks.append(out)
    n = len(bricks)
    ep = np.full((n, n), 0.05)
    np.fill_diagonal(ep, 0.0)
    return Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=ep, edges=[],
                      order=list(range(n)), count=float(n), threshold=0.5, masks=masks)


def added_right(refined, scene, lib, t) -> int:
    """Index of the one brick the refinement added: the count is the scene's, the added brick has the true
    brick ``t``'s shape, texture and place (within 0.2), and every brick of the scene is right."""
    assert len(refined.bricks) == len(scene.bricks)
    (k,) = refined.refinement["added"]
    b = refined.bricks[k]
    assert b.shape == t.shape and b.texture == t.texture and np.linalg.norm(b.position - t.position) < 0.2
    m = per_scene_metrics(refined, scene, lib)
    assert m["per_scene_correct"], [x for x in m["brick"] if not x["correct"]]
    return k


@pytest.mark.parametrize("name, missing", [("scene_000005", 1), ("scene_000000", 0)])
def test_a_brick_missing_under_a_tower_is_added(name, missing):
    """The cube under a tower (scene_000005: cyan cube, 3 bricks on it; scene_000000: a cube seen by under
    half its pixels in every view) is absent from the prediction and from the candidates. Gravity alone
    would drop the tower by the cube's height; the refinement adds the cube instead, of the right shape,
    texture and place, and every brick is right."""
    scene = load_scene(SAMPLES / name)
    lib = load_library(scene.library)
    t = scene.bricks[missing]
    assert any(i == missing for i, _ in scene.edges)  # something rests on it
    pred = without(scene, lib, missing)
    refined = refine_prediction(pred, scene, lib, candidates=[])
    k = added_right(refined, scene, lib, t)
    b = refined.bricks[k]
    assert b.fallback == "synthesis_added" and refined.refinement["bricks"][k]["changed"] == ["added"]
    assert refined.refinement["stands"] is True


def test_never_worse_than_the_network_bricks():
    """Whatever the moves do, the result's cost is at most that of the network's bricks rested by gravity
    (``score_before``), and a prediction that is already right comes back with every brick still right."""
    scene = load_scene(SAMPLES / "scene_000003")
    lib = load_library(scene.library)
    pred = without(scene, lib, -1)
    refined = refine_prediction(pred, scene, lib, params=RefineParams(rounds=1))
    r = refined.refinement
    assert r["score_after"] <= r["score_before"]
    assert per_scene_metrics(refined, scene, lib)["per_scene_correct"]


def test_gaps_and_filler_yaws():
    lib = load_library("clevr")
    from core_model.sim.synthesis.hypothesis import HypBrick

    ground = HypBrick("cube", "red", np.array([0.0, 0.0, 0.5]), 0.0, 0)
    high = HypBrick("cube", "red", np.array([0.1, 0.0, 2.5]), 0.0, 1)  # 1 unit above the first one's top
    aside = HypBrick("cube", "red", np.array([5.0, 0.0, 0.5]), 0.0, 2)
    assert gaps([ground, high, aside], lib).tolist() == pytest.approx([0.0, 1.0, 0.0])
    assert len(filler_yaws(4, 0.0, lego=False, step_deg=15.0)) == 6  # 0..75 degrees by 15
    assert len(filler_yaws(4, 0.0, lego=False, step_deg=RefineParams().offer_yaw_deg)) == 3  # the search's default: 30
    assert len(filler_yaws(2, 0.0, lego=False, step_deg=15.0)) == 12
    assert filler_yaws(0, 0.3, lego=False, step_deg=15.0) == [0.3]
    assert len(filler_yaws(2, 0.0, lego=True, step_deg=15.0)) == 2  # quarter turns within the period, whatever the step


@pytest.mark.parametrize("name, missing", [("scene_000005", 4), ("scene_000003", 6)])
def test_a_free_standing_brick_missing_is_added_where_the_photos_show_it(name, missing):
    """A brick on the ground with nothing on it (scene_000005: a checker_red cube hidden in one view;
    scene_000003: a checker_red pillar), absent from the prediction and the candidates, is added from the
    foreground that no brick explains (core_model.sim.synthesis.unexplained), right in shape, texture and
    place."""
    scene = load_scene(SAMPLES / name)
    lib = load_library(scene.library)
    t = scene.bricks[missing]
    assert not any(missing in e for e in scene.edges)  # free-standing
    refined = refine_prediction(without(scene, lib, missing), scene, lib, candidates=[])
    added_right(refined, scene, lib, t)
    off = refine_prediction(without(scene, lib, missing), scene, lib, candidates=[], params=RefineParams(explain=False))
    assert len(off.bricks) == len(scene.bricks) - 1  # without the proposals nothing adds it


def test_a_brick_missing_under_a_sunk_tower_is_added():
    """CLEVR: without the gap filling before gravity (and without the foreground proposals and the split kicks,
    which also find it), the tower over the missing cube of scene_000005 sinks onto the ground; its bricks now rest a cube's
    height lower than the network saw them, and the sag filling (``fill.fill_sags``) lifts them back onto
    the cube it adds: the shape, texture and place right, every brick right. Without it the cube stays
    missing."""
    scene = load_scene(SAMPLES / "scene_000005")
    lib = load_library(scene.library)
    t = scene.bricks[1]
    pred = without(scene, lib, 1)
    refined = refine_prediction(pred, scene, lib, candidates=[], params=RefineParams(fill=False, explain=False, kick_splits=0))
    added_right(refined, scene, lib, t)
    off = refine_prediction(pred, scene, lib, candidates=[], params=RefineParams(fill=False, explain=False, sags=False, kick_splits=0))
    assert len(off.bricks) < len(scene.bricks)


@pytest.mark.parametrize("name, missing", [("scene_000002", 5), ("scene_000003", 5)])
def test_a_lego_plate_missing_on_top_of_a_brick_is_added(name, missing):
    """LEGO: a plate on a brick with nothing on it (scene_000002: a blue 1x1 plate; scene_000003: a gray 2x2
    plate), seen whole, absent from the prediction and the candidates. Its pixels are no background in the
    hypothesis: it draws the brick under it there, in the wrong colour. With ``explain_colour`` those pixels
    count as unexplained, and the plate is added, every brick right; with background pixels alone it is not."""
    scene = load_scene(SAMPLES.parent / "lego" / name)
    lib = load_library(scene.library)
    t = scene.bricks[missing]
    assert any(j == missing for _, j in scene.edges) and not any(i == missing for i, _ in scene.edges)
    pred = without(scene, lib, missing)
    refined = refine_prediction(pred, scene, lib, candidates=[])
    added_right(refined, scene, lib, t)
    off = refine_prediction(pred, scene, lib, candidates=[], params=RefineParams(explain_colour=0.0))
    assert len(off.bricks) == len(scene.bricks) - 1
