"""Every metric of core_model.metrics on small hand-made cases with known answers."""

import math

import numpy as np
import pytest

from core_model.geometry import quat_from_yaw
from core_model.library import load_library
from core_model.metrics import (
    MetricsInputError, Thresholds, evaluate_predictions, match_bricks, per_scene_metrics,
)
from core_model.prediction import PredictedBrick, Prediction
from core_model.scene import Brick, Scene, save_scene
from tests.fixtures.scenes import synthetic_cameras

CLEVR = load_library("clevr")
LEGO = load_library("lego")


def make_scene(specs, edges, *, library="clevr", width=224, height=224, views=4):
    """specs: list of (shape, texture, (x, y, z), yaw_deg)."""
    cams = synthetic_cameras(views, width=width, height=height)
    bricks = []
    for shape, texture, pos, yaw in specs:
        pos = np.asarray(pos, dtype=float)
        y = math.radians(yaw)
        kps = np.array([c.project(pos)[0, :2] for c in cams])
        bricks.append(Brick(shape, texture, pos, quat_from_yaw(y), y, kps, np.full(views, 50), np.ones(views)))
    return Scene(library=library, cameras=cams, bricks=bricks, edges=list(edges), order=list(range(len(specs))),
                 name="hand")


def make_pred(scene, *, changes=None, order=None, edges=None, drop=(), extra=0, perm=None):
    """A prediction equal to the truth, then ``changes``: {true index: {field: value}}."""
    changes = changes or {}
    bricks = []
    for t, b in enumerate(scene.bricks):
        if t in drop:
            continue
        c = changes.get(t, {})
        bricks.append(PredictedBrick(
            shape=c.get("shape", b.shape), texture=c.get("texture", b.texture), shape_probs=np.zeros(6),
            texture_probs=np.zeros(16), keypoints=np.asarray(c.get("keypoints", b.keypoints), float),
            confidence=np.ones(scene.num_views), view_yaw=np.zeros(scene.num_views),
            position=np.asarray(c.get("position", b.position), float), yaw=math.radians(c.get("yaw", math.degrees(b.yaw))),
            quaternion=quat_from_yaw(b.yaw), views_used=list(range(scene.num_views)), residual=0.0, query=t))
    for e in range(extra):
        bricks.append(PredictedBrick("cube", "red", np.zeros(6), np.zeros(16), np.zeros((scene.num_views, 2)),
                                     np.ones(scene.num_views), np.zeros(scene.num_views), np.array([9.0 + 2 * e, 9, 0.5]),
                                     0.0, quat_from_yaw(0), [0, 1], 0.0))
    n = len(bricks)
    if perm is not None:  # predicted brick k is true brick perm[k]
        bricks = [bricks[t] for t in perm]
    return Prediction(scene="hand", library="clevr", bricks=bricks, edge_probs=np.zeros((n, n)),
                      edges=list(scene.edges if edges is None else edges),
                      order=list(range(n)) if order is None else list(order), count=float(n), threshold=0.66)


# three bricks: 0 on the ground, 1 on 0, 2 on the ground
SPECS = [("cube", "red", (0, 0, 0.5), 10), ("slab", "blue", (0, 0, 1.25), 30), ("cylinder", "green", (2.5, 0, 0.5), 0)]
EDGES = [(0, 1)]


def test_perfect_prediction_scores_100_everywhere():
    s = make_scene(SPECS, EDGES)
    r = evaluate_predictions([make_pred(s)], [s], CLEVR)
    for k in ("complete_rate", "per_scene_acc", "count_acc", "order_cr", "per_step_acc", "pos_acc", "rot_acc",
              "shape_acc", "texture_acc"):
        assert r[k] == pytest.approx(100.0), k
    assert r["edge_f1"] == pytest.approx(1.0)
    assert r["kps_mse"] == pytest.approx(0.0)
    assert r["cca"] == [0.0, 0.0, 0.0, 100.0]
    assert r["scenes"] == 1
    assert r["miou"] is None  # no mask files: not measured


def test_one_wrong_texture():
    s = make_scene(SPECS, EDGES)
    m = per_scene_metrics(make_pred(s, changes={1: {"texture": "yellow"}}), s, CLEVR)
    assert m["per_step"] == pytest.approx({"pos": 1, "rot": 1, "shape": 1, "texture": 2 / 3, "correct": 2 / 3})
    assert m["step_correct"] == [True, False, True]
    assert m["complete_rate"] == pytest.approx(2 / 3)
    assert m["cca"] == 1
    assert m["order_cr"] == pytest.approx(2 / 3)  # there is no yellow slab in the truth
    assert not m["per_scene_correct"] and m["count_correct"]


def test_wrong_order_breaks_complete_rate_and_cca_but_not_per_step():
    s = make_scene(SPECS, EDGES)
    m = per_scene_metrics(make_pred(s, order=[1, 0, 2]), s, CLEVR)  # the slab before the cube under it
    assert m["per_step"]["correct"] == 1.0
    assert m["step_correct"] == [False, True, True]
    assert m["complete_rate"] == pytest.approx(2 / 3)
    assert m["cca"] == 0
    assert m["order_cr"] == pytest.approx(2 / 3)
    assert not m["per_scene_correct"]
    # order [2, 0, 1] is another valid order: everything right
    m = per_scene_metrics(make_pred(s, order=[2, 0, 1]), s, CLEVR)
    assert m["complete_rate"] == 1.0 and m["cca"] == 3 and m["per_scene_correct"]


def test_order_cr_only_looks_at_brick_types():
    s = make_scene(SPECS, EDGES)
    # every pose wrong, types and order right: Complete Rate 0, Order CR 100
    far = {t: {"position": np.array(b.position) + [0, 3, 0]} for t, b in enumerate(s.bricks)}
    m = per_scene_metrics(make_pred(s, changes=far), s, CLEVR)
    assert m["complete_rate"] == 0.0 and m["cca"] == 0
    assert m["order_cr"] == 1.0


@pytest.mark.parametrize("dx,ok", [(0.4, True), (0.6, False)])
def test_position_threshold_clevr(dx, ok):
    s = make_scene(SPECS, EDGES)
    m = per_scene_metrics(make_pred(s, changes={2: {"position": (2.5 + dx, 0, 0.5)}}), s, CLEVR)
    assert m["brick"][2]["pos"] is ok
    assert m["brick"][2]["pos_error"] == pytest.approx(dx)


def test_position_threshold_lego_is_one_grid_cell():
    s = make_scene([("brick_2x2", "red", (0, 0, 0.6), 0)], [], library="lego")
    assert Thresholds.for_library(LEGO).position == 0.2
    assert per_scene_metrics(make_pred(s, changes={0: {"position": (0.1, 0, 0.6)}}), s, LEGO)["brick"][0]["pos"]
    assert not per_scene_metrics(make_pred(s, changes={0: {"position": (0.5, 0, 0.6)}}), s, LEGO)["brick"][0]["pos"]
    assert not per_scene_metrics(make_pred(s, changes={0: {"position": (0, 0, 1.0)}}), s, LEGO)["brick"][0]["pos"]


@pytest.mark.parametrize("t,dyaw,ok", [
    (0, 90, True),  # cube: 4-fold
    (0, 14, True), (0, 16, False),
    (1, 90, False), (1, 180, True), (1, -170, True),  # slab: 2-fold
    (2, 123, True),  # cylinder: continuous
])
def test_rotation_modulo_symmetry(t, dyaw, ok):
    s = make_scene(SPECS, EDGES)
    yaw = math.degrees(s.bricks[t].yaw) + dyaw
    m = per_scene_metrics(make_pred(s, changes={t: {"yaw": yaw}}), s, CLEVR)
    assert m["brick"][t]["rot"] is ok


def test_extra_and_missing_bricks():
    s = make_scene(SPECS, EDGES)
    m = per_scene_metrics(make_pred(s, extra=1), s, CLEVR)
    assert not m["count_correct"]
    assert m["per_step"]["correct"] == 1.0  # per step: the true bricks are all right
    assert m["complete_rate"] == pytest.approx(3 / 4)  # 3 right of max(3 true, 4 predicted)
    assert m["match"][3] == -1
    m = per_scene_metrics(make_pred(s, drop=(2,), edges=[(0, 1)]), s, CLEVR)
    assert m["per_step"]["correct"] == pytest.approx(2 / 3)
    assert m["brick"][2]["pred"] == -1
    assert m["complete_rate"] == pytest.approx(2 / 3)
    r = evaluate_predictions([make_pred(s), make_pred(s, extra=1)], [s, s], CLEVR)
    assert r["count_acc"] == 50.0 and r["per_scene_acc"] == 50.0


def test_hungarian_matching_finds_the_permutation():
    s = make_scene(SPECS, EDGES)
    perm = [2, 0, 1]  # predicted brick k is true brick perm[k]
    p = make_pred(s, perm=perm, edges=[(1, 2)], order=[1, 2, 0])
    assert match_bricks(p, s, CLEVR) == perm
    m = per_scene_metrics(p, s, CLEVR)
    assert m["per_scene_correct"] and m["edge_f1"] == 1.0


def test_edge_f1():
    s = make_scene(SPECS, EDGES)
    m = per_scene_metrics(make_pred(s, edges=[(0, 1), (2, 1)]), s, CLEVR)
    assert (m["edges_tp"], m["edges_pred"], m["edges_true"]) == (1, 2, 1)
    assert m["edge_f1"] == pytest.approx(2 / 3)
    m = per_scene_metrics(make_pred(s, edges=[]), s, CLEVR)
    assert m["edge_f1"] == 0.0
    r = evaluate_predictions([make_pred(s, edges=[(0, 1), (2, 1)]), make_pred(s)], [s, s], CLEVR)
    assert r["edge_f1"] == pytest.approx(2 * 2 / (3 + 2))  # pooled: tp 2, predicted 3, true 2


def test_kps_mse_in_normalised_percent_units():
    s = make_scene(SPECS[:1], [])
    kp = s.bricks[0].keypoints.copy()
    kp[0, 0] += 2.24  # 1 % of the 224 px width in view 0, u only
    m = per_scene_metrics(make_pred(s, changes={0: {"keypoints": kp}}), s, CLEVR)
    assert m["kps_mse"] == pytest.approx(0.5 / 4)  # (1^2 + 0^2) / 2 in one of 4 views
    s.bricks[0].visible_pixels[3] = 0  # invisible views are not scored
    m = per_scene_metrics(make_pred(s, changes={0: {"keypoints": kp}}), s, CLEVR)
    assert m["kps_mse"] == pytest.approx(0.5 / 3)


def test_miou_from_label_masks(tmp_path):
    s = make_scene(SPECS[:2], [(0, 1)], width=16, height=16, views=2)
    true_masks = [np.zeros((16, 16), np.uint8) for _ in range(2)]
    true_masks[0][0:4, 0:4] = 1  # brick 0: 16 px in view 0 only
    true_masks[0][8:12, 8:12] = 2  # brick 1: 16 px in both views
    true_masks[1][8:12, 8:12] = 2
    save_scene(s, tmp_path / "s", images=[np.zeros((16, 16, 3), np.uint8)] * 2, masks=true_masks)
    pred = make_pred(s)
    pm = [m.astype(np.int32).copy() for m in true_masks]
    pm[0][0:4, 2:4] = 0  # brick 0 predicted on half its pixels: IoU 0.5
    pm[1][8:12, 8:12] = 0
    pm[1][8:12, 10:14] = 2  # brick 1 in view 1 shifted by 2 px: IoU 8 / 24
    pred.masks = pm
    m = per_scene_metrics(pred, s, CLEVR)
    assert m["mask_ious"] == pytest.approx([0.5, (1.0 + 8 / 24) / 2])
    assert m["miou"] == pytest.approx((0.5 + (1 + 8 / 24) / 2) / 2)
    r = evaluate_predictions([pred], [s], CLEVR)
    assert r["miou"] == pytest.approx(100 * m["miou"])


def test_cca_distribution_over_scenes():
    s = make_scene(SPECS, EDGES)
    preds = [make_pred(s), make_pred(s, changes={1: {"shape": "cube"}}), make_pred(s, order=[1, 0, 2]),
             make_pred(s)]
    r = evaluate_predictions(preds, [s] * 4, CLEVR)
    assert r["cca"] == [25.0, 25.0, 0.0, 50.0]
    assert sum(r["cca"]) == pytest.approx(100.0)


def test_bad_inputs_raise_one_clear_error():
    s = make_scene(SPECS, EDGES)
    with pytest.raises(MetricsInputError, match="2 predictions for 1 scenes"):
        evaluate_predictions([make_pred(s)] * 2, [s], CLEVR)
    with pytest.raises(MetricsInputError, match="order: expected a permutation"):
        per_scene_metrics(make_pred(s, order=[0, 0, 1]), s, CLEVR)
    with pytest.raises(MetricsInputError, match="edges"):
        per_scene_metrics(make_pred(s, edges=[(0, 7)]), s, CLEVR)


def test_empty_scene_and_prediction():
    s = make_scene([], [])
    m = per_scene_metrics(make_pred(s), s, CLEVR)
    assert m["complete_rate"] == 1.0 and m["per_scene_correct"] and m["cca"] == 0
    r = evaluate_predictions([make_pred(s)], [s], CLEVR)
    assert r["per_step_acc"] is None and r["cca"] == [100.0]
