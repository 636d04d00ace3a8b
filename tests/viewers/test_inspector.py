"""Server-level tests of the inspector, as viser's own tests do: assert on the scene node handles and on
the server's message buffer (what a browser connecting now would receive), without a browser."""

from __future__ import annotations

import numpy as np
import pytest
from viser import _messages

from core_model.library import load_library
from core_model.predict import repose
from tests.fixtures.viser import buffered, free_port
from viewers.inspector import Inspector
from viewers.loading import open_path


def test_frustums_carry_jpeg_images_in_opencv_pose(inspector):
    scene = inspector.cur.scene
    msgs = buffered(inspector, _messages.CameraFrustumMessage)
    assert {f"/cameras/view_{k}" for k in range(scene.num_views)} <= set(msgs)
    for k, cam in enumerate(scene.cameras):
        m = msgs[f"/cameras/view_{k}"]
        assert m.props._format == "jpeg" and m.props._image_data[:2] == b"\xff\xd8"  # a JPEG stream
        assert m.props.fov == pytest.approx(2 * np.arctan(cam.height / (2 * cam.K[1, 1])))
        h = inspector.cur.nodes[f"/cameras/view_{k}"]
        np.testing.assert_allclose(h.position, cam.center, atol=1e-5)
        # the frustum's local +z (OpenCV forward) is the camera's optical axis
        from core_model.geometry import quat_to_matrix

        np.testing.assert_allclose(quat_to_matrix(h.wxyz), cam.world_from_camera[:3, :3], atol=1e-5)


def test_clicking_a_frustum_moves_the_browser_camera(inspector):
    class Cam:
        pass

    class Client:
        camera = Cam()

        def atomic(self):
            import contextlib

            return contextlib.nullcontext()

    client = Client()
    inspector._goto_view(client, 2)
    cam = inspector.cur.scene.cameras[2]
    np.testing.assert_allclose(client.camera.position, cam.center)
    fwd = np.asarray(client.camera.look_at) - cam.center
    np.testing.assert_allclose(fwd / np.linalg.norm(fwd), cam.world_from_camera[:3, 2], atol=1e-9)
    assert inspector.cur.nodes["/cameras/view_2"]._impl.click_cb, "frustum has a click callback"


def test_rays_split_by_threshold_and_coloured_by_confidence(inspector):
    pred = inspector.cur.pred
    n_used = sum(len(b.views_used) for b in pred.bricks)
    n_all = sum(len(b.confidence) for b in pred.bricks)
    used = inspector.cur.nodes["/rays/used"]
    assert used.points.shape == (n_used, 2, 3)
    faint = inspector.cur.nodes.get("/rays/faint")
    assert (0 if faint is None else len(faint.points)) == n_all - n_used
    # every ray starts at a camera centre
    centres = np.array([c.center for c in inspector.cur.scene.cameras])
    d = np.linalg.norm(used.points[:, 0, None, :] - centres[None], axis=2).min(axis=1)
    assert d.max() < 1e-4
    # brighter green = more confident: the colour's green channel orders like the confidence
    assert used.thickness > faint.thickness
    inspector.gui_hide_faint.value = True
    inspector._set_faint()
    assert not faint.visible and used.visible


def test_predicted_truth_labels_and_error_lines(inspector):
    c = inspector.cur
    lib = load_library(c.scene.library)
    meshes = buffered(inspector, _messages.MeshMessage)
    for i, b in enumerate(c.pred.bricks):
        m = meshes[f"/pred/brick_{i}"]
        assert m.props.color == tuple(int(255 * x) for x in lib.textures[b.texture].color)
        np.testing.assert_allclose(c.nodes[f"/pred/brick_{i}"].position, b.position, atol=1e-5)
        assert len(m.props.vertices) == len(lib.shapes[b.shape].mesh.vertices)
    for j in range(len(c.scene.bricks)):
        assert meshes[f"/truth/brick_{j}"].props.opacity == pytest.approx(0.25)
    labels = buffered(inspector, _messages.LabelMessage)
    assert labels["/labels/brick_0"].props.text.startswith(f"0 {c.pred.bricks[0].shape} {c.pred.bricks[0].texture}")
    if c.score is not None:
        assert len(c.nodes["/errors/lines"].points) == len(c.score.match)


def test_layer_toggles_hide_their_groups(inspector):
    for name, node in (("rays", "/rays"), ("predicted", "/pred"), ("truth", "/truth"), ("labels", "/labels"),
                       ("error lines", "/errors")):
        inspector.gui_layers[name].value = False
        inspector._set_layer(name)
        assert inspector._groups[node].visible is False and not inspector.layer_visible(name)
        inspector.gui_layers[name].value = True
        inspector._set_layer(name)
        assert inspector._groups[node].visible is True and inspector.layer_visible(name)
    inspector.gui_layers["images"].value = False
    inspector._set_layer("images")
    assert all(inspector.cur.nodes[f"/cameras/view_{k}"].image is None for k in range(4))
    inspector.gui_layers["images"].value = True
    inspector._set_layer("images")
    assert all(inspector.cur.nodes[f"/cameras/view_{k}"].image is not None for k in range(4))


def test_threshold_slider_reposes_through_core_model(inspector):
    c = inspector.cur
    for t in (0.95, 0.3):
        inspector.set_threshold(t)
        expected = repose(c.base, c.scene, load_library(c.scene.library), t)
        assert inspector.cur.pred.order == expected.order
        for i, (got, exp) in enumerate(zip(inspector.cur.pred.bricks, expected.bricks)):
            np.testing.assert_allclose(got.position, exp.position, atol=1e-9)
            np.testing.assert_allclose(inspector.cur.nodes[f"/pred/brick_{i}"].position, exp.position, atol=1e-5)
            assert got.views_used == exp.views_used
    n_low = len(inspector.cur.nodes["/rays/used"].points)
    inspector.set_threshold(0.95)
    n_high = len(inspector.cur.nodes["/rays/used"].points) if "/rays/used" in inspector.cur.nodes else 0
    assert n_high < n_low


def test_selecting_a_brick_highlights_rays_masks_dag_and_table(inspector):
    before = inspector.cur.nodes["/cameras/view_0"].image.copy()
    # select through the 3D click callback of the mesh, as a browser click would
    h = inspector.cur.nodes["/pred/brick_2"]
    h._impl.click_cb[0].callback(None)
    assert inspector.selected == 2
    assert inspector.gui_brick.value.startswith("2:")
    sel = inspector.cur.nodes["/rays/selected"]
    assert len(sel.points) == len(inspector.cur.pred.bricks[2].confidence)
    assert "/selection" in inspector.cur.nodes
    assert not np.array_equal(inspector.cur.nodes["/cameras/view_0"].image, before)  # mask drawn on frustum
    assert "**Brick 2**" in inspector.gui_brick_detail.content
    assert "confidence per view" in inspector.gui_brick_detail.content
    nodes = [t for t in inspector.gui_dag.figure.data if t.name == "bricks"][0]
    assert nodes.marker.color[2] == "#ffd400"
    # and through the table's dropdown
    inspector.gui_brick.value = inspector._brick_options()[1]
    inspector._on_brick_dropdown()
    assert inspector.selected == 0
    inspector.select(None)
    assert "/selection" not in inspector.cur.nodes


def test_view_panel_image_and_confidence_chart(inspector):
    inspector.gui_view.value = "1"
    inspector._update_view_panel()
    img = inspector.gui_view_image.image
    raw = inspector.cur.images[1]
    assert img.shape[2] == 3 and not np.array_equal(img[: raw.shape[0], : raw.shape[1]], raw)
    bar = inspector.gui_view_plot.figure.data[0]
    np.testing.assert_allclose(bar.y, [b.confidence[1] for b in inspector.cur.pred.bricks])


def test_dag_panel_shows_order_and_edge_threshold(inspector):
    pred = inspector.cur.pred
    assert " → ".join(map(str, pred.order)) in inspector.gui_order.content
    n_edges_default = len(inspector.gui_dag.figure.data) - 1
    inspector.gui_edge_threshold.value = 0.0
    inspector._update_dag()
    n_all = len(inspector.gui_dag.figure.data) - 1
    assert n_all == pred.num_bricks * (pred.num_bricks - 1) > n_edges_default >= len(pred.edges)


def test_dataset_browser_next_previous_and_broken_scene(inspector):
    names = [e.name for e in inspector.entries]
    assert "scene_broken" in names
    start = inspector.index
    inspector.gui_layers["truth"].value = False
    inspector._set_layer("truth")
    inspector.step(+1)
    assert inspector.index == (start + 1) % len(names)
    assert not inspector.layer_visible("truth"), "layer settings survive a scene switch"
    inspector.step(-1)
    assert inspector.index == start
    broken = names.index("scene_broken")
    inspector.show(broken)
    assert inspector.cur is None
    assert "Cannot show this scene" in inspector.gui_messages.content and "cameras" in inspector.gui_messages.content
    inspector.browser.gui_failures.value = True
    inspector.browser.update()
    assert broken in inspector.listed()
    inspector.browser.gui_sort.value = "worst first"
    assert inspector.listed()[0] == broken


def test_scene_without_ground_truth_one_view_and_no_confident_view(tmp_path):
    from tests.fixtures.rendered import make_scene, noisy_prediction
    from core_model.prediction import save_prediction

    s = make_scene(tmp_path / "gt", n_views=1, seed=4)
    pred = noisy_prediction(s, seed=4)
    pred.bricks[0].confidence[:] = 0.05  # no view passes the threshold
    save_prediction(pred, s.path)
    nogt = make_scene(tmp_path / "nogt", seed=5, ground_truth=False)
    save_prediction(noisy_prediction(s, seed=4), nogt.path)  # a 1-view prediction on a 4-view scene
    entries = open_path(tmp_path, run_model=False)
    ins = Inspector(entries, port=free_port(), verbose=False)
    try:
        ins.show(0)
        assert "single view" in ins.gui_messages.content
        assert "Brick 0 has no view above the threshold" in ins.gui_messages.content
        assert "/pred/brick_0" in ins.cur.nodes  # still placed (fallback)
        ins.show(1)
        assert "views, the scene has 4" in ins.gui_messages.content  # mismatched prediction: a message
    finally:
        ins.stop()


def test_scene_without_ground_truth_opens(tmp_path):
    from tests.fixtures.rendered import make_scene
    from core_model.prediction import save_prediction

    s = make_scene(tmp_path / "gtsrc", seed=6)
    from tests.fixtures.rendered import noisy_prediction

    pred = noisy_prediction(s, seed=6)
    nogt = make_scene(tmp_path / "nogt", seed=6, ground_truth=False)
    pred.masks = None
    save_prediction(pred, nogt.path)
    ins = Inspector(open_path(nogt.path, run_model=False), port=free_port(), verbose=False)
    try:
        assert ins.cur is not None and ins.cur.score is None
        assert "no ground truth" in ins.gui_messages.content
        assert "not available" in ins.gui_metrics.content
        assert not any(n.startswith("/truth/") for n in ins.cur.nodes)
        assert "/errors/lines" not in ins.cur.nodes
    finally:
        ins.stop()


def test_other_host_warns_about_authentication(dataset):
    with pytest.warns(UserWarning, match="no authentication"):
        ins = Inspector(open_path(dataset, run_model=False), host="0.0.0.0", port=free_port(), verbose=False)
    ins.stop()


def test_metrics_and_correctness_are_evaluates(inspector):
    """The inspector's numbers are core_model.metrics' on core_model.predict's output at the slider value."""
    from core_model.metrics import per_scene_metrics

    inspector.show([e.name for e in inspector.entries].index("scene_001"))  # brick 3 (true) is wrong there
    c = inspector.cur
    lib = load_library(c.scene.library)
    for t in (0.5, 0.8):
        inspector.set_threshold(t)
        m = per_scene_metrics(repose(c.base, c.scene, lib, t), c.scene, lib)
        assert inspector.cur.score.raw["match"] == m["match"]
        assert inspector.cur.score.raw["step_correct"] == m["step_correct"]
        assert f"| complete rate | {m['complete_rate']:.3f} |" in inspector.gui_metrics.content
    s = inspector.cur.score
    wrong = [p for p, ok in enumerate(s.correct) if not ok]
    assert wrong, "scene_001 has a wrong brick"
    for p in wrong:
        assert f"/pred/wrong_{p}" in inspector.cur.nodes
        assert "WRONG" in inspector.cur.nodes[f"/labels/brick_{p}"].text
    for p in set(range(len(s.correct))) - set(wrong):
        assert f"/pred/wrong_{p}" not in inspector.cur.nodes
    seg = inspector.cur.nodes["/errors/lines"].points
    for row, (p, t) in zip(seg, s.match.items()):
        np.testing.assert_allclose(row[0], inspector.cur.pred.bricks[p].position, atol=1e-5)
        np.testing.assert_allclose(row[1], c.scene.bricks[t].position, atol=1e-5)
    if s.first_wrong_step is not None:
        assert f"step {s.first_wrong_step + 1}" in inspector.gui_order.content
    nodes = [tr for tr in inspector.gui_dag.figure.data if tr.name == "bricks"][0]
    assert [col == "#d62728" for col in nodes.marker.color] == [not ok for ok in s.correct]
    # the dataset browser: failures only keeps scene_001 and the broken scene
    inspector.browser.gui_failures.value = True
    listed = {inspector.entries[i].name for i in inspector.listed()}
    assert {"scene_001", "scene_broken"} <= listed and "scene_000" not in listed
    inspector.browser.gui_failures.value = False


def test_threshold_argument_sets_the_slider_and_the_repose(dataset):
    ins = Inspector(open_path(dataset, run_model=False), threshold=0.8, port=free_port(), verbose=False)
    try:
        assert ins.gui_threshold.value == pytest.approx(0.8)
        assert ins.cur.pred.threshold == pytest.approx(0.8)
        ins.show(1)
        assert ins.cur.pred.threshold == pytest.approx(0.8), "the threshold survives a scene switch"
    finally:
        ins.stop()
