"""The refined prediction in the inspector (issue #12): the "Prediction" toggle (network alone / + synthesis)
switches every layer and panel, the brick card says what synthesis changed and tried, ``view`` pairs
prediction.json with prediction_network.json, a pending refinement (``demo``) runs when its scene is shown,
and ``demo --no-refine`` plumbing. No browser: panels are pure functions, the server's handles are read.

The refined prediction is made once by the real search (``core_model.sim.synthesis.refine_prediction``) on a
rendered scene whose network prediction lacks one brick (offered as a candidate) and has a wrong one.
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest

from core_model.library import load_library
from core_model.palette import brick_colors
from core_model.predict import repose
from core_model.prediction import PREDICTION_NETWORK_FILE, load_prediction, save_prediction
from tests.fixtures.rendered import make_scene, noisy_prediction
from tests.fixtures.viser import free_port
from viewers.dag import dag_figure
from viewers.inspector import Inspector, panels
from viewers.inspector.layers import ray_segments
from viewers.inspector.state import NETWORK, SYNTHESIS, counterpart, prediction_colors, variants
from viewers.loading import open_path
from viewers.scoring import score_scene


def _drop_brick(pred, scene, library, j: int):
    """``pred`` without brick ``j`` (masks relabelled, edges and order re-derived by ``repose``)."""
    keep = [i for i in range(pred.num_bricks) if i != j]
    masks = None
    if pred.masks is not None:
        masks = []
        for m in pred.masks:
            m = np.asarray(m).astype(np.int32)
            masks.append(np.where(m == j + 1, 0, np.where(m > j + 1, m - 1, m)).astype(np.int32))
    out = dataclasses.replace(pred, bricks=[pred.bricks[i] for i in keep], edge_probs=pred.edge_probs[np.ix_(keep, keep)],
                              edges=[], order=list(range(len(keep))), masks=masks)
    return repose(out, scene, library, pred.threshold)


@pytest.fixture(scope="module")
def refined_data(tmp_path_factory):
    """A folder of two scenes: ``scene_000`` written as ``predict --refine`` writes it (prediction.json
    refined by the real search, prediction_network.json the network's), ``scene_001`` with the network's
    prediction alone. Returns (root, scene, library, network prediction, refined prediction)."""
    from core_model.sim.synthesis.search import RefineParams, refine_prediction

    root = tmp_path_factory.mktemp("refine")
    scene = make_scene(root / "scene_000", seed=1)
    lib = load_library(scene.library)
    noisy = repose(noisy_prediction(scene, seed=1, wrong=(3,)), scene, lib, 0.5)
    net = _drop_brick(noisy, scene, lib, 0)
    refined = refine_prediction(net, scene, lib, params=RefineParams(rounds=1, physics=False),
                                candidates=[noisy.bricks[0]])
    save_prediction(net, scene.path, PREDICTION_NETWORK_FILE)
    save_prediction(refined, scene.path)
    other = make_scene(root / "scene_001", seed=2)
    save_prediction(noisy_prediction(other, seed=2), other.path)
    return root, scene, lib, load_prediction(scene.path / PREDICTION_NETWORK_FILE, scene), load_prediction(scene.path, scene)


@pytest.fixture
def ins(refined_data):
    root = refined_data[0]
    inspector = Inspector(open_path(root, run_model=False), port=free_port(), verbose=False)
    yield inspector
    inspector.stop()


def _layers(ins) -> dict:
    """What the dynamic 3D layers and the panels hold now, to compare between the two variants."""
    c = ins.cur
    n = c.pred.num_bricks
    return {
        "bricks": [tuple(np.round(ins.cur.nodes[f"/pred/brick_{i}"].position, 5)) for i in range(n)],
        "labels": [ins.cur.nodes[f"/labels/brick_{i}"].text for i in range(n)],
        "rays": np.asarray(c.nodes["/rays/used"].points).round(5).tobytes() if "/rays/used" in c.nodes else b"",
        "metrics": ins.gui_metrics.content, "table": ins.gui_brick_table.content, "order": ins.gui_order.content,
        "dag": len(ins.gui_dag.figure.data), "view": ins.gui_view_image.image.tobytes(),
    }


def test_view_on_a_refined_folder_shows_synthesis_and_the_toggle_switches_every_layer(ins, refined_data):
    _, scene, lib, net, refined = refined_data
    e = ins.entries[0]
    assert e.network is not None and e.prediction.refinement is not None
    assert variants(e) == (NETWORK, SYNTHESIS) and not ins.gui_variant.disabled
    c = ins.cur
    assert c.variant == SYNTHESIS and ins.gui_variant.value == SYNTHESIS
    assert c.pred is e.prediction  # a refined prediction is shown as stored, not re-posed
    assert ins.gui_threshold.disabled
    for i, b in enumerate(refined.bricks):
        np.testing.assert_allclose(c.nodes[f"/pred/brick_{i}"].position, b.position, atol=1e-5)
    assert len([n for n in c.nodes if n.startswith("/pred/brick_")]) == refined.num_bricks
    assert ins.gui_metrics.content == panels.metrics_markdown(score_scene(refined, scene, lib))
    assert ins.gui_order.content == panels.order_markdown(refined, scene, score_scene(refined, scene, lib))
    assert "| synthesis |" in ins.gui_brick_table.content and "added" in ins.gui_brick_table.content
    assert ins.gui_synthesis.content.startswith("**Synthesis**: cost")
    assert "network + synthesis" in ins.gui_status.content
    refined_view = _layers(ins)

    ins.set_variant(NETWORK)
    c = ins.cur
    assert c.variant == NETWORK and ins.gui_variant.value == NETWORK and not ins.gui_threshold.disabled
    shown = repose(net, scene, lib, float(ins.gui_threshold.value))  # the network's, re-posed as before
    assert c.pred.num_bricks == net.num_bricks
    for i, b in enumerate(shown.bricks):
        np.testing.assert_allclose(c.nodes[f"/pred/brick_{i}"].position, b.position, atol=1e-5)
    (used, _), _ = ray_segments(shown, scene)
    np.testing.assert_allclose(c.nodes["/rays/used"].points, used, atol=1e-5)
    assert [np.array_equal(a, b) for a, b in zip(c.pred.masks, net.masks)] == [True] * scene.num_views
    s = score_scene(shown, scene, lib)
    assert ins.gui_metrics.content == panels.metrics_markdown(s)
    assert ins.gui_brick_table.content == panels.brick_table(shown, s, None, refined.refinement)
    network_view = _layers(ins)
    for key in ("bricks", "labels", "rays", "table", "view"):  # every layer changed with the toggle
        assert network_view[key] != refined_view[key], key
    assert ins.gui_synthesis.content == panels.refinement_markdown(refined.refinement)  # what synthesis would do
    # the Playback and Robot tabs build what is on screen; the Dataset tab scores it (stored, not re-posed)
    assert ins.playback.source()[1] is e.network and ins.robot.source()[1] is e.network
    assert ins.entry_score(0).metrics == score_scene(e.network, scene, lib).metrics
    with pytest.raises(ValueError, match="variant"):
        ins.set_variant("both")

    ins.set_variant(SYNTHESIS)  # and back: the same content as before
    assert _layers(ins) == refined_view
    assert ins.playback.source()[1] is e.prediction and ins.robot.source()[1] is e.prediction
    assert ins.entry_score(0).metrics == score_scene(refined, scene, lib).metrics
    fig = dag_figure(refined)
    assert len(ins.gui_dag.figure.data) == len(fig.data)


def test_the_selection_and_colours_follow_a_brick_across_the_toggle(ins, refined_data):
    refined = refined_data[4]
    recs = refined.refinement["bricks"]
    k = next(k for k, r in enumerate(recs) if r["source"] >= 0)
    src = recs[k]["source"]
    ins.set_variant(NETWORK)
    net_colors = ins.cur.colors.copy()
    ins.select(src)
    ins.set_variant(SYNTHESIS)
    assert ins.selected == k and ins.gui_brick.value == panels.brick_label(k, refined)
    assert "network brick" in ins.gui_brick_detail.content and f"(network brick {src})" in ins.gui_brick_detail.content
    assert tuple(ins.cur.colors[k]) == tuple(net_colors[src])
    added = refined.refinement["added"]
    assert added, "the search added the brick offered as a candidate"
    ins.select(added[0])
    assert "added by synthesis" in ins.gui_brick_detail.content
    ins.set_variant(NETWORK)
    assert ins.selected is None  # an added brick has no network counterpart


def test_the_choice_holds_across_scenes_and_a_single_prediction_disables_the_toggle(ins):
    ins.set_variant(NETWORK)
    ins.show(1)  # the network's prediction alone
    assert variants(ins.entries[1]) == (NETWORK,) and ins.gui_variant.disabled
    assert ins.cur.variant == NETWORK and ins.gui_synthesis.content == ""
    assert "| synthesis |" not in ins.gui_brick_table.content
    ins.set_variant(SYNTHESIS)  # not available here: the network stays on screen, the wish is kept
    assert ins.cur.variant == NETWORK and ins.gui_variant.value == NETWORK and ins.variant == SYNTHESIS
    ins.show(0)
    assert ins.cur.variant == SYNTHESIS


def test_view_on_a_folder_with_one_file(refined_data, tmp_path):
    _, scene, lib, net, refined = refined_data
    import shutil

    only = tmp_path / "scene_000"
    shutil.copytree(scene.path, only)
    (only / PREDICTION_NETWORK_FILE).unlink()
    [e] = open_path(only, run_model=False)
    assert e.ok and e.network is None and variants(e) == (SYNTHESIS,)
    assert any("prediction_network.json is missing" in n for n in e.notes)
    ins = Inspector([e], port=free_port(), verbose=False)
    try:
        assert ins.cur.pred is e.prediction and ins.gui_variant.disabled and ins.gui_variant.value == SYNTHESIS
        ins.select(0)
        assert "synthesis" in ins.gui_brick_detail.content  # the record alone still tells what changed
    finally:
        ins.stop()
    # a stale prediction_network.json beside a network prediction is ignored (and said so)
    stale = tmp_path / "stale"
    shutil.copytree(scene.path, stale)
    save_prediction(net, stale)  # the network's own as prediction.json: removes the network file
    assert not (stale / PREDICTION_NETWORK_FILE).exists()
    save_prediction(net, stale, PREDICTION_NETWORK_FILE)
    [e] = open_path(stale, run_model=False)
    assert e.network is None and variants(e) == (NETWORK,) and any("is ignored" in n for n in e.notes)


# ---------------------------------------------------------------------- the card, constructed records


def _constructed(scene, lib, net):
    """A refined prediction with a hand-written record (docs/format.md): refined brick 0 = network brick 1
    with texture and position and yaw changed, brick 1 = network brick 2 unchanged, brick 2 added; network
    brick 0 removed."""
    tex = list(lib.textures)
    b0, b1 = net.bricks[1], net.bricks[2]
    new_tex = next(t for t in tex if t != b0.texture)
    moved = np.asarray(b0.position) + np.array([0.3, 0.4, 0.0])
    bricks = [dataclasses.replace(b0, texture=new_tex, position=moved, yaw=b0.yaw + np.pi / 2), b1,
              dataclasses.replace(net.bricks[3], fallback="synthesis_added")]

    def pose(b, position=None, texture=None, yaw=None):
        return {"shape": b.shape, "texture": texture or b.texture,
                "position": [float(v) for v in (b.position if position is None else position)],
                "yaw": float(b.yaw if yaw is None else yaw)}

    rec = {"version": 1, "score_before": 48149.6, "score_after": 25255.1, "seconds": 1.8, "renders": 640,
           "added": [2], "removed": [{"source": 0, "before": pose(net.bricks[0])}],
           "bricks": [
               {"source": 1, "changed": ["texture", "position", "yaw"], "before": pose(b0),
                "after": pose(b0, moved, new_tex, b0.yaw + np.pi / 2), "gain": 512.4,
                "moves_tried": {"height": 4, "position": 24, "shape": 2, "yaw": 6}},
               {"source": 2, "changed": [], "before": pose(b1), "after": pose(b1), "gain": 88.0, "moves_tried": {}},
               {"source": -1, "changed": ["added"], "before": None, "after": pose(bricks[2]), "gain": 130.5,
                "moves_tried": {"position": 8}}],
           "stands": False, "fell": [2]}
    n = len(bricks)
    return dataclasses.replace(net, bricks=bricks, edge_probs=np.zeros((n, n)), edges=[], order=list(range(n)),
                               masks=None, refinement=rec), b0, new_tex


def test_card_of_a_changed_an_unchanged_and_an_added_brick(refined_data):
    _, scene, lib, net, _ = refined_data
    ref, b0, new_tex = _constructed(scene, lib, net)
    changed = panels.brick_card(0, ref, scene, lib, None)
    assert f"- synthesis (network brick 1): texture {b0.texture} → **{new_tex}**" in changed
    assert "(moved 0.50)" in changed
    yaw0 = np.degrees(b0.yaw)
    assert f"yaw {yaw0:.1f}° → **{yaw0 + 90:.1f}°**" in changed
    assert "- score gain: 512.4" in changed and "- moves tried: height 4, position 24, shape 2, yaw 6" in changed
    unchanged = panels.brick_card(1, ref, scene, lib, None)
    assert "- synthesis (network brick 2): unchanged" in unchanged and "- moves tried: none" in unchanged
    added = panels.brick_card(2, ref, scene, lib, None)
    assert "**added by synthesis**" in added and "score gain: 130.5" in added and "moves tried: position 8" in added
    # the network's side: what became of each network brick
    assert "**removed by synthesis**" in panels.brick_card(0, net, scene, lib, None, ref.refinement)
    assert f"becomes brick 0 of “{SYNTHESIS}”: texture" in panels.brick_card(1, net, scene, lib, None, ref.refinement)
    assert f"becomes brick 1 of “{SYNTHESIS}”: unchanged" in panels.brick_card(2, net, scene, lib, None, ref.refinement)
    assert "synthesis" not in panels.brick_card(0, net, scene, lib, None)  # no refinement: no such line
    cells = [panels.synthesis_cell(i, ref, ref.refinement) for i in range(3)]
    assert cells == ["texture, position, yaw", "-", "added"]
    assert panels.synthesis_cell(0, net, ref.refinement) == "removed"
    assert counterpart(ref.refinement, 0, SYNTHESIS) is None and counterpart(ref.refinement, 2, NETWORK) is None
    assert counterpart(ref.refinement, 0, NETWORK) == 1 and counterpart(ref.refinement, 2, SYNTHESIS) == 1


def test_scene_summary_lists_added_and_removed_bricks_and_the_verdict(refined_data):
    _, scene, lib, net, _ = refined_data
    ref, b0, new_tex = _constructed(scene, lib, net)
    text = panels.refinement_markdown(ref.refinement)
    assert text.splitlines()[0] == "**Synthesis**: cost 48150 → 25255 (-47.5 %) · 1.8 s · 640 renders · stands: no"
    assert "- changed: 1 of 2 network bricks kept (position 1, texture 1, yaw 1)" in text
    a = ref.bricks[2]
    assert f"- added by synthesis: brick 2 ({a.shape} {a.texture})" in text
    r = net.bricks[0]
    assert f"- removed by synthesis: network brick 0 ({r.shape} {r.texture} at (" in text
    assert "- fell at their step: brick 2" in text
    assert "refining" in panels.refinement_markdown(None, pending=True, running=True)
    assert panels.refinement_markdown(None) == ""
    # colours: a refined brick keeps its network brick's colour, the added one takes the next free colour
    # (the record names network bricks 0..2: kept 1 and 2, removed 0)
    np.testing.assert_array_equal(prediction_colors(ref), brick_colors(4)[[1, 2, 3]])


# ---------------------------------------------------------------------- pending refinements (demo)


def test_a_pending_refinement_runs_when_its_scene_is_shown(refined_data, tmp_path):
    _, scene, lib, net, refined = refined_data
    import shutil

    folder = tmp_path / "scene_000"
    shutil.copytree(scene.path, folder)
    save_prediction(net, folder)  # the network's alone, as the demo has it before refining
    release = threading.Event()
    calls = []

    def refine(sc, pred):
        calls.append((sc.path, pred.num_bricks))
        assert release.wait(30)
        return refined

    [e] = open_path(folder, run_model=False, refine=refine)
    assert e.pending is not None and variants(e) == (NETWORK,)
    ins = Inspector([e], port=free_port(), verbose=False)
    try:
        assert ins.cur.variant == NETWORK and ins.gui_variant.disabled
        from tests.fixtures.viser import wait_until

        wait_until(lambda: "refining by synthesis" in ins.gui_status.content, 30, "the progress line")
        assert "refining" in ins.gui_synthesis.content
        release.set()
        ins.wait_refinement(60)
        assert calls == [(folder, net.num_bricks)] and e.pending is None
        assert e.network is not None and e.prediction is refined
        assert ins.cur.variant == SYNTHESIS and ins.gui_variant.value == SYNTHESIS and not ins.gui_variant.disabled
        assert "refining" not in ins.gui_status.content and ins.gui_synthesis.content.startswith("**Synthesis**: cost")
    finally:
        release.set()
        ins.stop()


def test_a_failing_refinement_leaves_the_network_and_says_why(refined_data, tmp_path):
    _, scene, lib, net, _ = refined_data
    import shutil

    folder = tmp_path / "scene_000"
    shutil.copytree(scene.path, folder)
    save_prediction(net, folder)

    def refine(sc, pred):
        raise RuntimeError("renderer unavailable")

    [e] = open_path(folder, run_model=False, refine=refine)
    ins = Inspector([e], port=free_port(), verbose=False)
    try:
        ins.wait_refinement(60)
        assert e.network is None and e.pending is None and ins.cur.variant == NETWORK
        assert "refinement by synthesis failed (RuntimeError: renderer unavailable)" in ins.gui_messages.content
    finally:
        ins.stop()


def test_demo_refines_by_default_and_no_refine_skips(monkeypatch):
    import viewers.inspector
    import viewers.loading
    from app.cli import main

    seen = {}

    class FakeInspector:
        def __init__(self, entries, **kw):
            seen["entries"] = entries

        def serve_forever(self):
            pass

    def fake_open(path, **kw):
        seen.update(path=path, **kw)
        return []

    monkeypatch.setattr(viewers.inspector, "Inspector", FakeInspector)
    monkeypatch.setattr(viewers.loading, "open_path", fake_open)
    assert main(["demo", "--port", "0"]) == 0
    from core_model.sim.synthesis.search import RefineParams

    assert seen["path"] == viewers.loading.DEMO_DATA and seen["cache"] is False
    predictor = seen["predictor"]
    assert seen["refine"] == predictor.refine and predictor.params == RefineParams()
    seen.clear()
    assert main(["demo", "--no-refine", "--port", "0"]) == 0
    assert seen["refine"] is None and seen["predictor"].params is None


def test_model_predictor_keeps_the_network_outputs_for_its_refinement(monkeypatch):
    """The demo's predictor hands the network's outputs (the candidates' source) to the refiner once."""
    import core_model.sim.synthesis.refiner as refiner_mod
    from viewers.loading import model_predictor

    scene_dir = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr" / "scene_000000"
    from core_model.scene import load_scene
    from core_model.sim.synthesis.search import RefineParams

    scene = load_scene(scene_dir)
    predictor = model_predictor(refine=RefineParams(rounds=1))
    pred = predictor(scene)
    got = []
    monkeypatch.setattr(refiner_mod, "refined", lambda p, s, raw, lib, params: got.append((p, raw, params)) or p)
    assert predictor.refine(scene, pred) is pred
    (p, raw, params), = got
    assert p is pred and raw is not None and np.asarray(raw.exist).size >= pred.num_bricks
    assert params == RefineParams(rounds=1)
    predictor.refine(scene, pred)  # a second time: the outputs were handed over and dropped
    assert got[1][1] is None


def test_a_scene_shown_while_another_is_refined_is_queued_next(refined_data, tmp_path):
    _, scene, lib, net, refined = refined_data
    import shutil

    for name in ("scene_a", "scene_b"):
        shutil.copytree(scene.path, tmp_path / name)
        save_prediction(net, tmp_path / name)
    release = threading.Event()
    order = []

    def refine(sc, pred):
        order.append(sc.path.name)
        assert release.wait(30)
        return dataclasses.replace(refined)

    entries = open_path(tmp_path, run_model=False, refine=refine)
    ins = Inspector(entries, port=free_port(), verbose=False)
    try:
        from tests.fixtures.viser import wait_until

        wait_until(lambda: ins.refining == "scene_a", 30, "scene_a's refinement to start")
        ins.show(1)
        assert "⏳ refining scene_a by synthesis; this scene next" in ins.gui_status.content
        assert "queued" in ins.gui_synthesis.content and ins.cur.variant == NETWORK
        release.set()
        ins.wait_refinement(60)
        assert order == ["scene_a", "scene_b"] and all(e.network is not None for e in entries)
        assert ins.index == 1 and ins.cur.variant == SYNTHESIS and "refining" not in ins.gui_status.content
    finally:
        release.set()
        ins.stop()
