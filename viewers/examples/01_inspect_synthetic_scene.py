"""Inspect one scene in the browser without the network.

A synthetic scene (8 bricks, 4 views) and a prediction made from its ground truth plus noise, with one
brick made wrong on purpose. Open the printed URL; move "View threshold" and watch bricks move.

    .venv/bin/python viewers/examples/01_inspect_synthetic_scene.py
"""

import tempfile
from pathlib import Path

from core_model.prediction import save_prediction
from viewers.inspector import Inspector
from viewers.loading import open_path
from viewers.testing import make_scene, noisy_prediction

folder = Path(tempfile.mkdtemp()) / "scene_0000"
scene = make_scene(folder, n_bricks=8, n_views=4, seed=0)
save_prediction(noisy_prediction(scene, wrong=(3,)), folder)
Inspector(open_path(folder, run_model=False), port=8080).serve_forever()
