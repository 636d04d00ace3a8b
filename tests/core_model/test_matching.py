"""metrics.match_bricks: the default gated position matching, the best-case rule, and the CCA rate."""

import json
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from app.cli import main
from core_model.metrics import (
    MATCHING_RULES, MetricsInputError, Thresholds, _pair_flags, evaluate_predictions, match_bricks, match_gates,
    per_scene_metrics,
)
from tests.core_model.test_metrics import CLEVR, EDGES, SPECS, make_pred, make_scene

CUBE_GATE = math.sqrt(3) / 2  # half the diagonal of the 1 x 1 x 1 cube


def _two_cubes():
    """The counter-example to the old claim: two true red cubes 0.45 apart, yaws 0 and 20 degrees.

    Prediction 0 sits on true brick 1 with yaw -5 (25 degrees off it, 5 off brick 0); prediction 1 sits on
    true brick 0 with yaw 10 (within 15 of both). Both straight pairs are correct (0.45 < 0.5, yaw errors
    5 and 10); of the crossed pairs only one is.
    """
    s = make_scene([("cube", "red", (0, 0, 0.5), 0), ("cube", "red", (0.45, 0, 0.5), 20)], [])
    p = make_pred(s, changes={0: {"position": (0.45, 0, 0.5), "yaw": -5}, 1: {"position": (0, 0, 0.5), "yaw": 10}})
    return s, p


def _correct_count(match, s, p):
    thr = Thresholds.for_library(CLEVR)
    pos, rot, s_ok, t_ok = _pair_flags(p, s, CLEVR, thr)
    return sum(bool(pos[i, t] <= thr.position and rot[i, t] <= thr.rotation_deg and s_ok[i, t] and t_ok[i, t])
               for i, t in enumerate(match) if t >= 0)


def test_the_old_cost_did_not_maximise_correct_bricks_and_best_case_now_does():
    s, p = _two_cubes()
    thr = Thresholds.for_library(CLEVR)
    pos, rot, s_ok, t_ok = _pair_flags(p, s, CLEVR, thr)
    old = np.minimum(pos / thr.position, 10.0) + (~s_ok) + (~t_ok) + (rot > thr.rotation_deg)
    rows, cols = linear_sum_assignment(old)
    old_match = [int(c) for _, c in sorted(zip(rows, cols))]
    assert old_match == [1, 0] and _correct_count(old_match, s, p) == 1  # the old rule: 1 correct brick
    best = match_bricks(p, s, CLEVR, matching="best-case")
    assert best == [0, 1] and _correct_count(best, s, p) == 2
    assert per_scene_metrics(p, s, CLEVR, matching="best-case")["per_step"]["correct"] == 1.0
    # position alone takes the two zero-distance pairs, whatever the classes say
    assert match_bricks(p, s, CLEVR) == [1, 0]
    assert per_scene_metrics(p, s, CLEVR)["per_step"]["correct"] == 0.5


def test_best_case_follows_the_classes_position_follows_the_places():
    # a red and a blue cube 0.3 apart; each prediction sits on the other colour's cube
    s = make_scene([("cube", "red", (0, 0, 0.5), 0), ("cube", "blue", (0.3, 0, 0.5), 0)], [])
    p = make_pred(s, changes={0: {"position": (0.3, 0, 0.5)}, 1: {"position": (0, 0, 0.5)}})
    assert match_bricks(p, s, CLEVR, matching="best-case") == [0, 1]
    assert per_scene_metrics(p, s, CLEVR, matching="best-case")["per_step"]["texture"] == 1.0
    assert match_bricks(p, s, CLEVR) == [1, 0]
    assert per_scene_metrics(p, s, CLEVR)["per_step"]["texture"] == 0.0


@pytest.mark.parametrize("seed", range(5))
def test_position_matching_ignores_the_predicted_classes_and_yaws(seed):
    rng = np.random.default_rng(seed)
    specs = [(str(rng.choice(list(CLEVR.shapes))), str(rng.choice(list(CLEVR.textures))),
              (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)), 0.5), float(rng.uniform(0, 90))) for _ in range(6)]
    s = make_scene(specs, [])
    moved = {t: {"position": np.asarray(specs[t][2]) + rng.normal(0, 0.4, 3)} for t in range(6)}
    p = make_pred(s, changes=moved, perm=list(rng.permutation(6)), extra=1)
    before = match_bricks(p, s, CLEVR)
    for b in p.bricks:  # new classes and yaws for every predicted brick, poses kept
        b.shape, b.texture = str(rng.choice(list(CLEVR.shapes))), str(rng.choice(list(CLEVR.textures)))
        b.yaw = float(rng.uniform(-math.pi, math.pi))
    assert match_bricks(p, s, CLEVR) == before


def test_gate_is_the_true_bricks_bounding_sphere_and_never_below_tau():
    s = make_scene(SPECS, EDGES)
    thr = Thresholds.for_library(CLEVR)
    gates = match_gates(s, CLEVR, thr)
    assert gates[0] == pytest.approx(CUBE_GATE)
    assert gates[1] == pytest.approx(0.5 * math.sqrt(2 ** 2 + 1 + 0.25))  # slab 2 x 1 x 0.5
    assert np.all(gates >= thr.position)
    tight = match_gates(s, CLEVR, Thresholds(position=3.0))
    assert np.all(tight == 3.0)


@pytest.mark.parametrize("dx,matched", [(CUBE_GATE - 1e-3, True), (CUBE_GATE + 1e-3, False)])
def test_a_pair_beyond_the_gate_is_unmatched(dx, matched):
    s = make_scene([("cube", "red", (0, 0, 0.5), 0)], [])
    p = make_pred(s, changes={0: {"position": (dx, 0, 0.5)}})
    assert match_bricks(p, s, CLEVR) == ([0] if matched else [-1])
    m = per_scene_metrics(p, s, CLEVR)
    assert m["brick"][0]["pred"] == (0 if matched else -1)
    assert m["per_step"]["shape"] == (1.0 if matched else 0.0)  # an unmatched true brick is wrong in all four


def test_the_assignment_keeps_as_many_gated_pairs_as_it_can():
    # nearest-first would give p0 to t0 (0.3) and leave p1 (0.7 from t0, 1.0 from t1 > gate) alone
    s = make_scene([("cube", "red", (0, 0, 0.5), 0), ("cube", "red", (0.7, 0, 0.5), 0)], [])
    p = make_pred(s, changes={0: {"position": (0.4, 0, 0.5)}, 1: {"position": (-0.7, 0, 0.5)}})
    assert match_bricks(p, s, CLEVR) == [1, 0]


def test_edge_cases():
    s = make_scene(SPECS, EDGES)
    empty = make_pred(s, drop=(0, 1, 2))
    assert match_bricks(empty, s, CLEVR) == []
    none = make_scene([], [])
    assert match_bricks(make_pred(s), none, CLEVR) == [-1, -1, -1]
    # all predictions far away: nothing matched, everything wrong, counts still right
    far = make_pred(s, changes={t: {"position": (20 + 3 * t, 20, 0.5)} for t in range(3)})
    m = per_scene_metrics(far, s, CLEVR)
    assert m["match"] == [-1, -1, -1] and m["per_step"]["correct"] == 0.0 and m["count_correct"]
    # two predictions on the same spot: one gets the brick, the other is an extra
    twin = make_pred(s, drop=(2,))
    twin.bricks.append(twin.bricks[0])
    twin.order, twin.edge_probs = [0, 1, 2], np.zeros((3, 3))
    assert sorted(match_bricks(twin, s, CLEVR)) == [-1, 0, 1]
    with pytest.raises(MetricsInputError, match="matching"):
        match_bricks(make_pred(s), s, CLEVR, matching="classes")


def test_cca_rate_is_complete_rate_stopping_at_the_first_wrong_step():
    s = make_scene(SPECS, EDGES)
    p = make_pred(s, changes={0: {"texture": "blue"}}, order=[0, 2, 1])  # step 1 wrong, step 2 right
    m = per_scene_metrics(p, s, CLEVR)
    assert m["step_correct"] == [False, True, False] and m["cca"] == 0 and m["cca_rate"] == 0.0
    assert m["complete_rate"] == pytest.approx(1 / 3)
    good = make_pred(s, order=[2, 0, 1])
    r = evaluate_predictions([p, good], [s, s], CLEVR)
    assert r["cca_rate"] == pytest.approx(50.0) and r["cca_mean"] == pytest.approx(1.5)
    assert r["complete_rate"] == pytest.approx(100 * (1 / 3 + 1) / 2) and r["matching"] == "position"
    assert evaluate_predictions([p], [s], CLEVR, matching="best-case")["matching"] == "best-case"


def test_evaluate_json_names_the_matching(tmp_path):
    data = tmp_path / "ds"
    from core_model.bench import box_masks, raw_from_truth
    from core_model.predict import predict_scene
    from core_model.prediction import save_prediction
    from core_model.scene import load_scene, save_scene
    from tests.fixtures.scenes import synthetic_scene

    scene = synthetic_scene(CLEVR, 3, 4, seed=3, width=48, height=48)
    save_scene(scene, data / "a", images=[np.zeros((48, 48, 3), np.uint8)] * 4, masks=box_masks(scene))
    scene = load_scene(data / "a")
    save_prediction(predict_scene(raw_from_truth(scene, CLEVR), scene, CLEVR), data / "a")
    for rule in MATCHING_RULES:
        out = tmp_path / f"{rule}.json"
        assert main(["evaluate", "--data", str(data), "--predictions", "--matching", rule, "--json", str(out),
                     "--no-progress"]) == 0
        d = json.loads(out.read_text())
        assert d["matching"] == rule and d["num_views"] == 4 and d["views"] == [0, 1, 2, 3]
        assert d["per_step_acc"] == 100.0 and d["cca_rate"] == 100.0
