"""Inference by synthesis: constructed cases with a known right answer, on a bundled CLEVR scene.

The prediction is the scene's truth as a confident network would give it, with five mistakes put in at
once: a wrong texture, a wrong yaw, a brick that is not there, a missing occluded brick (offered as a
candidate query, as ``predict --refine`` does), and a brick floating above its support. One refinement
of that prediction must fix every one of them; stripping the scene of its ground truth must not change
the result.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw, yaw_error
from core_model.library import load_library
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis.search import RefineParams, refine_prediction

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "clevr" / "scene_000001"
WRONG_TEXTURE, WRONG_YAW, MISSING, FLOATING = 2, 4, 0, 3  # true brick indices (see the scene's bricks)
EXTRA_AT = np.array([-1.0, -3.5, 0.5])


def network_brick(scene, lib, t: int, *, texture=None, yaw=None, position=None, exist=0.95) -> PredictedBrick:
    """True brick ``t`` as a confident network would predict it (optionally with a mistake)."""
    b = scene.bricks[t]
    sp = np.full(len(lib.shapes), 0.02)
    sp[lib.shapes[b.shape].index] = 0.9
    tp = np.full(len(lib.textures), 0.01)
    tp[lib.textures[b.texture].index] = 0.8
    if texture is not None:  # the network prefers a wrong texture, the right one second
        tp[lib.textures[texture].index], tp[lib.textures[b.texture].index] = 0.55, 0.35
    yaw = b.yaw if yaw is None else yaw
    pos = np.asarray(b.position if position is None else position, float)
    kps = np.stack([c.project(pos)[0, :2] for c in scene.cameras])
    return PredictedBrick(
        shape=b.shape, texture=texture or b.texture, shape_probs=sp / sp.sum(), texture_probs=tp / tp.sum(),
        keypoints=kps, confidence=np.clip(b.visible_fraction, 0.05, 0.95), view_yaw=np.full(len(kps), yaw),
        position=pos, yaw=yaw, quaternion=quat_from_yaw(yaw), views_used=list(range(len(kps))), residual=0.0,
        exist=exist)


def constructed(scene, lib) -> tuple[Prediction, list[PredictedBrick], list[int]]:
    """(prediction with the five mistakes, candidate queries, true index of each predicted brick or -1)."""
    bricks, truth = [], []
    for t, b in enumerate(scene.bricks):
        if t == MISSING:
            continue
        kw = {}
        if t == WRONG_TEXTURE:
            kw["texture"] = "red"
        if t == WRONG_YAW:
            kw["yaw"] = b.yaw + math.radians(40)
        if t == FLOATING:
            kw["position"] = b.position + [0.0, 0.0, 0.5]
        bricks.append(network_brick(scene, lib, t, **kw))
        truth.append(t)
    extra = dataclasses.replace(network_brick(scene, lib, 5, position=EXTRA_AT, exist=0.6))
    bricks.append(extra)
    truth.append(-1)
    n = len(bricks)
    masks = []
    for k in range(scene.num_views):  # the network's masks: the true ones of the bricks it found
        m, out = scene.mask(k), np.zeros((scene.cameras[k].height, scene.cameras[k].width), np.int32)
        for p, t in enumerate(truth):
            if t >= 0:
                out[m == t + 1] = p + 1
        masks.append(out)
    ep = np.full((n, n), 0.05)
    np.fill_diagonal(ep, 0.0)
    pred = Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=ep, edges=[],
                      order=list(range(n)), count=float(n), threshold=0.5, masks=masks)
    rng = np.random.default_rng(0)
    missing = network_brick(scene, lib, MISSING, exist=0.4,
                            position=scene.bricks[MISSING].position + np.r_[rng.normal(0, 0.1, 2), 0.2])
    return pred, [missing], truth


@pytest.fixture(scope="module")
def case():
    scene = load_scene(SCENE)
    lib = load_library(scene.library)
    pred, cands, truth = constructed(scene, lib)
    refined = refine_prediction(pred, scene, lib, candidates=cands)
    return scene, lib, pred, cands, truth, refined


def nearest(refined: Prediction, position) -> PredictedBrick:
    return min(refined.bricks, key=lambda b: np.linalg.norm(b.position - position))


def test_wrong_texture_corrected(case):
    scene, _, pred, _, truth, refined = case
    b = nearest(refined, scene.bricks[WRONG_TEXTURE].position)
    assert pred.bricks[truth.index(WRONG_TEXTURE)].texture == "red"
    assert b.texture == scene.bricks[WRONG_TEXTURE].texture


def test_wrong_yaw_fixed(case):
    scene, lib, pred, _, truth, refined = case
    t = scene.bricks[WRONG_YAW]
    sym = lib.shapes[t.shape].symmetry
    assert math.degrees(yaw_error(pred.bricks[truth.index(WRONG_YAW)].yaw, t.yaw, sym)) > 30
    assert math.degrees(yaw_error(nearest(refined, t.position).yaw, t.yaw, sym)) < 15


def test_extra_brick_removed(case):
    _, _, pred, _, truth, refined = case
    assert min(np.linalg.norm(b.position - EXTRA_AT) for b in refined.bricks) > 1.0
    assert {r["source"] for r in refined.refinement["removed"]} == {truth.index(-1)}


def test_missing_occluded_brick_added(case):
    scene, _, _, _, _, refined = case
    t = scene.bricks[MISSING]
    assert t.visible_fraction.min() < 0.1  # occluded in a view
    b = nearest(refined, t.position)
    assert np.linalg.norm(b.position - t.position) < 0.3 and b.shape == t.shape and b.texture == t.texture
    assert refined.refinement["added"] == [next(k for k, x in enumerate(refined.bricks) if x is b)]


def test_floating_brick_settles_onto_its_support(case):
    scene, _, pred, _, truth, refined = case
    t = scene.bricks[FLOATING]
    assert pred.bricks[truth.index(FLOATING)].position[2] - t.position[2] == pytest.approx(0.5)
    assert abs(nearest(refined, t.position).position[2] - t.position[2]) < 0.05


def test_every_brick_right_and_the_result_stands(case):
    scene, lib, _, _, _, refined = case
    from core_model.metrics import per_scene_metrics

    m = per_scene_metrics(refined, scene, lib)
    assert m["per_scene_correct"], [b for b in m["brick"] if not b["correct"]]
    assert refined.refinement["stands"] is True
    assert refined.refinement["score_after"] < refined.refinement["score_before"]


def test_no_ground_truth_is_read(case):
    scene, lib, pred, cands, _, refined = case
    bare = load_scene(SCENE)
    bare.bricks, bare.edges, bare.order = [], [], []
    for c in bare.cameras:
        c.mask = None
    again = refine_prediction(pred, bare, lib, candidates=cands)
    assert [(b.shape, b.texture) for b in again.bricks] == [(b.shape, b.texture) for b in refined.bricks]
    assert np.array_equal(np.stack([b.position for b in again.bricks]), np.stack([b.position for b in refined.bricks]))
    assert again.order == refined.order and again.edges == refined.edges
    assert all(np.array_equal(a, b) for a, b in zip(again.masks, refined.masks))


def test_refinement_record_format(case):
    """The record the viewers' toggle and brick card read (docs/format.md, "refinement")."""
    _, _, pred, _, _, refined = case
    r = refined.refinement
    assert set(r) == {"version", "score_before", "score_after", "seconds", "renders", "added", "removed", "bricks",
                      "stands", "fell"}
    assert len(r["bricks"]) == len(refined.bricks) and r["seconds"] > 0 and r["renders"] > 0
    for rec, b in zip(r["bricks"], refined.bricks):
        assert set(rec) == {"source", "changed", "before", "after", "gain", "moves_tried"}
        assert rec["after"] == {"shape": b.shape, "texture": b.texture, "position": [round(float(x), 6) for x in b.position],
                                "yaw": round(float(b.yaw), 6)}
        if rec["source"] >= 0:
            src = pred.bricks[rec["source"]]
            assert rec["before"]["shape"] == src.shape and rec["before"]["texture"] == src.texture
            assert ("texture" in rec["changed"]) == (src.texture != b.texture)
        else:
            assert rec["before"] is None and rec["changed"] == ["added"]
    tex = [rec for rec in r["bricks"] if "texture" in rec["changed"]]
    assert [(x["before"]["texture"], x["after"]["texture"]) for x in tex] == [("red", "purple")]


def test_refined_and_network_predictions_saved_side_by_side(case, tmp_path):
    import shutil

    from core_model.prediction import (PREDICTION_NETWORK_FILE, load_prediction, remove_network_prediction,
                                       save_prediction)

    scene, _, pred, _, _, refined = case
    folder = tmp_path / "scene"
    shutil.copytree(SCENE, folder)
    save_prediction(pred, folder, PREDICTION_NETWORK_FILE)
    save_prediction(refined, folder)
    save_prediction(refined, folder)  # a second write keeps the network file's masks
    net, ref = load_prediction(folder / PREDICTION_NETWORK_FILE), load_prediction(folder)
    assert net.refinement is None and ref.refinement == refined.refinement
    assert [b.texture for b in net.bricks] == [b.texture for b in pred.bricks]
    assert all(np.array_equal(a, b) for a, b in zip(net.masks, pred.masks))
    assert all(np.array_equal(a, b) for a, b in zip(ref.masks, refined.masks))
    assert len(list(folder.glob("pred_mask_*.png"))) == len(list(folder.glob("pred_network_mask_*.png"))) == 4
    remove_network_prediction(folder)
    assert not (folder / PREDICTION_NETWORK_FILE).exists() and not list(folder.glob("pred_network_mask_*"))
    assert load_prediction(folder).refinement == refined.refinement


def test_a_malformed_refinement_is_one_line(case, tmp_path):
    import json
    import shutil

    from core_model.prediction import PredictionFormatError, load_prediction, save_prediction

    _, _, _, _, _, refined = case
    folder = tmp_path / "scene"
    shutil.copytree(SCENE, folder)
    save_prediction(refined, folder)
    d = json.loads((folder / "prediction.json").read_text())
    d["refinement"] = [1, 2]
    (folder / "prediction.json").write_text(json.dumps(d))
    with pytest.raises(PredictionFormatError, match=r"prediction.json: refinement: expected an object or null"):
        load_prediction(folder)


def test_the_same_mistakes_are_fixed_on_a_perturbed_photo(tmp_path):
    """Photometric robustness: the constructed case on a copy of the scene whose photos went through a
    camera (gamma, gain, white balance, blur, noise, JPEG; core_model.photometric, seeded)."""
    from core_model.metrics import per_scene_metrics
    from core_model.photometric import perturb_folder

    perturb_folder(SCENE, tmp_path / "photo", seed=3)
    scene = load_scene(tmp_path / "photo")
    assert not np.array_equal(scene.image(0), load_scene(SCENE).image(0))
    lib = load_library(scene.library)
    pred, cands, _ = constructed(scene, lib)
    refined = refine_prediction(pred, scene, lib, candidates=cands)
    m = per_scene_metrics(refined, scene, lib)
    assert m["per_scene_correct"], [b for b in m["brick"] if not b["correct"]]
