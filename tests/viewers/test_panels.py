"""The inspector's panels and dataset browser as pure functions: core_model objects in, markdown out,
no viser server (viewers/inspector/panels.py, browser.py, layers.ray_segments)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.library import load_library
from core_model.palette import brick_colors
from core_model.predict import repose
from tests.fixtures.rendered import make_scene, noisy_prediction
from viewers.inspector import panels
from viewers.inspector.browser import badness, is_failure, order_entries
from viewers.inspector.layers import ray_segments
from viewers.loading import SceneEntry
from viewers.scoring import score_scene


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """(scene, library, prediction at its threshold, score) of a scene with one wrong brick (true 3)."""
    scene = make_scene(tmp_path_factory.mktemp("panels") / "scene_000", seed=1)
    lib = load_library(scene.library)
    pred = repose(noisy_prediction(scene, seed=1, wrong=(3,)), scene, lib, 0.5)
    return scene, lib, pred, score_scene(pred, scene, lib)


def _rows(table: str) -> list[list[str]]:
    """The body rows of a markdown table, as stripped cells."""
    lines = [ln for ln in table.splitlines() if ln.startswith("|")][2:]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]


def test_fmt_and_top_k():
    assert panels.fmt(None) == "-" and panels.fmt(True) == "yes" and panels.fmt(False) == "no"
    assert panels.fmt(0.12345) == "0.123" and panels.fmt(7) == "7" and panels.fmt("3 / 4") == "3 / 4"
    assert panels.top_k(np.array([0.1, 0.7, 0.2]), ["a", "b", "c"]) == "b 0.70, c 0.20, a 0.10"
    assert panels.top_k(np.array([0.1, 0.7, 0.2]), ["a", "b", "c"], n=1) == "b 0.70"
    assert panels.top_k(np.array([0.5, 0.5]), ["only"]) == "only 0.50"  # a probability without a name is dropped


def test_brick_table_marks_selection_views_errors_and_correctness(scored):
    scene, lib, pred, score = scored
    rows = _rows(panels.brick_table(pred, score, selected=2))
    assert len(rows) == pred.num_bricks
    for i, (row, b) in enumerate(zip(rows, pred.bricks)):
        assert row[0] == (f"**{i}**" if i == 2 else str(i))
        assert row[1:3] == [b.shape, b.texture]
        assert row[3] == (",".join(map(str, b.views_used)) or "-")
        assert row[4] == panels.fmt(score.position_error[i]) and row[5] == panels.fmt(score.rotation_error_deg[i])
        assert row[6] == ("✓" if score.correct[i] else "✗")
    assert "✗" in [r[6] for r in rows], "the scene has a wrong brick"
    no_truth = _rows(panels.brick_table(pred, None))
    assert all(r[4] == r[5] == "-" and r[6] == "" for r in no_truth)
    assert panels.brick_table(panels.empty_prediction(), None) == "No bricks predicted."


def test_brick_card_of_a_wrong_and_a_right_brick(scored):
    scene, lib, pred, score = scored
    assert panels.brick_card(None, pred, scene, lib, score) == "Select a brick here or click it in 3D."
    wrong = score.correct.index(False)
    card = panels.brick_card(wrong, pred, scene, lib, score)
    t = score.match[wrong]
    b = pred.bricks[wrong]
    assert card.startswith(f"**Brick {wrong}** ↔ true brick {t}")
    assert f"(true: {scene.bricks[t].texture})" in card
    assert f"**wrong** ({score.why_wrong[wrong]})" in card and score.why_wrong[wrong]
    assert "top: " + panels.top_k(b.shape_probs, list(lib.shapes)) in card
    for k in range(len(b.confidence)):
        assert f"{k}: {b.confidence[k]:.2f}{' ✓' if k in b.views_used else ''}" in card
    assert f"ray residual: {b.residual:.3f}" in card
    right = score.correct.index(True)
    assert "**correct**" in panels.brick_card(right, pred, scene, lib, score)
    bare = panels.brick_card(right, pred, scene, lib, None)
    assert "true brick" not in bare and "position error" not in bare and "unmatched" not in bare


def test_metrics_order_and_status(scored):
    scene, lib, pred, score = scored
    assert panels.metrics_markdown(None) == "**Metrics**: not available (no ground truth)."
    md = panels.metrics_markdown(score)
    for k, v in score.metrics.items():
        assert f"| {k} | {panels.fmt(v)} |" in md
    text = panels.order_markdown(pred, scene, score)
    assert "**Predicted order**: " + " → ".join(map(str, pred.order)) in text
    true_as_pred = " → ".join(str(score.inverse_match.get(t, f"({t})")) for t in scene.order)
    assert f"**True order** (as predicted bricks): {true_as_pred}" in text
    assert (f"step {score.first_wrong_step + 1}**" in text if score.first_wrong_step is not None
            else "right at every step" in text)
    assert "True order" not in panels.order_markdown(pred, scene, None)
    entry = SceneEntry(name="scene_000", path=Path(scene.path), scene=scene, prediction=pred)
    assert panels.status_line(entry, 0, 3, pred) == (f"**scene_000** (1/3) · {scene.num_views} views · "
                                                     f"{pred.num_bricks} predicted / {len(scene.bricks)} true bricks")
    assert panels.status_line(entry, 2, 3, None) == "**scene_000** (3/3)"


def test_brick_options_and_labels(scored):
    _, _, pred, _ = scored
    opts = panels.brick_options(pred)
    assert opts[0] == panels.NO_SELECTION and len(opts) == pred.num_bricks + 1
    assert opts[3] == f"2: {pred.bricks[2].shape} {pred.bricks[2].texture}" == panels.brick_label(2, pred)
    assert panels.brick_options(None) == [panels.NO_SELECTION]


def test_messages_name_the_error_the_notes_and_unplaced_bricks(scored):
    scene, lib, pred, _ = scored
    broken = SceneEntry(name="bad", path=Path("bad"), error="bad/scene.json: cameras: expected a list")
    assert panels.messages(broken, None) == "⚠ **Cannot show this scene:** bad/scene.json: cameras: expected a list"
    low = noisy_prediction(scene, seed=1)
    low.bricks[0].confidence[:] = 0.05
    low = repose(low, scene, lib, 0.5)
    entry = SceneEntry(name="s", path=Path(scene.path), scene=scene, prediction=low, notes=["single view"])
    parts = panels.messages(entry, low).split("\n\n")
    assert parts[0] == "⚠ single view"
    assert parts[1].startswith("⚠ Brick 0 has no view above the threshold")
    assert f"(placed by fallback: {low.bricks[0].fallback})" in parts[1] and low.bricks[0].fallback
    assert len(parts) == 2, "the other bricks have a confident view"


def test_dataset_table_and_order(scored):
    scene, lib, pred, score = scored
    ok = SceneEntry(name="b_ok", path=Path("b"), scene=scene, prediction=pred)
    nogt = SceneEntry(name="c_nogt", path=Path("c"), scene=scene, prediction=pred)
    broken = SceneEntry(name="a_broken", path=Path("a"), error="a/scene.json: cameras: oops")
    entries = [ok, nogt, broken]
    scores = {0: score, 1: None, 2: None}
    rows = _rows(panels.dataset_table([(e, scores[i]) for i, e in enumerate(entries)], current=nogt))
    assert rows == [["b_ok", f"{score.num_correct}/{len(scene.bricks)}", "✓" if score.scene_correct else "✗"],
                    ["**c_nogt**", "no ground truth", "-"], ["a_broken", "broken", "-"]]
    assert panels.dataset_table([]) == "No scenes match the filter."
    assert not score.scene_correct and is_failure(ok, score) and is_failure(broken, None)
    assert not is_failure(nogt, None), "no ground truth is no failure"
    assert badness(broken, None) == -1.0 and badness(nogt, None) == 2.0
    assert badness(ok, score) == pytest.approx(score.fraction_correct)
    assert order_entries(entries, scores.get) == [0, 1, 2]
    assert order_entries(entries, scores.get, sort="worst first") == [2, 0, 1]
    assert order_entries(entries, scores.get, failures_only=True) == [0, 2]
    with pytest.raises(ValueError, match="sort"):
        order_entries(entries, scores.get, sort="best")


def test_view_overlay_draws_masks_and_keypoints(scored):
    scene, lib, pred, _ = scored
    image = scene.image(0)
    colors = brick_colors(pred.num_bricks)
    full = panels.view_overlay(image, 0, pred, scene, colors)
    masks = panels.view_overlay(image, 0, pred, scene, colors, masks_only=True)
    assert full.shape == masks.shape == image.shape and full.dtype == np.uint8
    assert not np.array_equal(masks, image) and not np.array_equal(full, masks)  # keypoints on top of masks
    background = pred.masks[0] == 0
    assert np.array_equal(masks[background], image[background]), "masks only touch the brick pixels"
    sel = panels.view_overlay(image, 0, pred, scene, colors, selected=1, masks_only=True)
    assert not np.array_equal(sel, masks)


def test_ray_segments_start_at_cameras_and_split_by_views_used(scored):
    scene, _, pred, _ = scored
    (up, uc), (fp, fc) = ray_segments(pred, scene)
    assert up.shape == uc.shape == (sum(len(b.views_used) for b in pred.bricks), 2, 3)
    assert len(up) + len(fp) == sum(len(b.confidence) for b in pred.bricks)
    assert up.dtype == np.float32 and uc.dtype == np.uint8
    centres = np.array([c.center for c in scene.cameras])
    for pts in (up, fp):
        assert np.linalg.norm(pts[:, 0, None, :] - centres[None], axis=2).min(axis=1).max() < 1e-4
    assert fc.min() >= int(0.65 * 225) - 1, "faint rays are washed out towards grey"
    (one, _), (one_f, _) = ray_segments(pred, scene, brick=2)
    assert len(one) == len(pred.bricks[2].views_used) and len(one) + len(one_f) == len(pred.bricks[2].confidence)
