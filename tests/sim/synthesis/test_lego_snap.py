"""LEGO connection-constrained inference: a brick predicted more than a stud off its seat, and above it,
is put back on its parent's studs (the seat enumerated from the stud grid, ranked by the photos)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core_model.library import load_library
from core_model.prediction import Prediction
from core_model.scene import load_scene
from core_model.sim.synthesis.search import RefineParams, refine_prediction
from tests.sim.synthesis.test_search import network_brick

SCENE = Path(__file__).resolve().parents[3] / "sample_scenes" / "data" / "lego" / "scene_000002"
MOVED, PARENT = 5, 3  # plate_1x1 on the 2x3 brick
OFFSET = np.array([1.2, -0.3, 0.3])


def test_lego_brick_snaps_to_its_parents_studs():
    scene = load_scene(SCENE)
    lib = load_library(scene.library)
    assert (PARENT, MOVED) in scene.edges
    bricks = [network_brick(scene, lib, t, position=b.position + (OFFSET if t == MOVED else 0.0))
              for t, b in enumerate(scene.bricks)]
    n = len(bricks)
    masks = [scene.mask(k) for k in range(scene.num_views)]
    pred = Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)),
                      edges=[], order=list(range(n)), count=float(n), threshold=0.5, masks=masks)
    refined = refine_prediction(pred, scene, lib)
    assert len(refined.bricks) == n
    for t, b in enumerate(scene.bricks):  # every brick on its true seat, the moved one included
        assert np.allclose(refined.bricks[t].position, b.position, atol=1e-6), (t, refined.bricks[t].position)
    assert (PARENT, MOVED) in refined.edges
    rec = refined.refinement["bricks"][MOVED]
    assert "position" in rec["changed"] and rec["moves_tried"]["position"] > 0
    assert refined.refinement["stands"] is True


def test_a_lego_brick_no_move_changes_is_shaped_once():
    """The second LEGO shape move runs only when a move changed the hypothesis: on an unchanged one it would
    price the first move's trials again (the same cost, nothing found). The network's bricks on their true
    seats: a brick nothing changes is tried at the first move's shapes and seats only (kicks off: an undone
    kick's moves after it try the shapes of the bricks it touched again, and count)."""
    from core_model.sim.synthesis import lego, moves

    scene = load_scene(SCENE)
    lib = load_library(scene.library)
    bricks = [network_brick(scene, lib, t) for t in range(len(scene.bricks))]
    n = len(bricks)
    pred = Prediction(scene=scene.name, library=scene.library, bricks=bricks, edge_probs=np.zeros((n, n)),
                      edges=[], order=list(range(n)), count=float(n), threshold=0.5,
                      masks=[scene.mask(k) for k in range(scene.num_views)])
    for last, times in ((False, 1), (True, 2)):  # the last shape pass (RefineParams.last_pass) adds one
        refined = refine_prediction(pred, scene, lib, params=RefineParams(last_pass=last, physics=False, kicks=0))
        unchanged = [(t, rec) for t, rec in enumerate(refined.refinement["bricks"]) if not rec["changed"]]
        assert unchanged
        for t, rec in unchanged:
            start = moves.start_brick(bricks[t], t, lib)
            tops = moves.top_shapes(bricks[t].shape_probs, lib, 12, 0.0)
            once = len(moves.lego_shape_candidates(start, tops, lib, lego.SHAPE_RADIUS))
            assert rec["moves_tried"]["shape"] == times * once, (last, t, rec["moves_tried"])
