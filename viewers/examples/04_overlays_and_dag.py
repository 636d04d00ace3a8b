"""The 2D overlay and the DAG figure on their own (no server): writes overlay.png and dag.html.

    .venv/bin/python viewers/examples/04_overlays_and_dag.py
"""

import tempfile
from pathlib import Path

import numpy as np

from core_model.io import write_png
from viewers.dag import dag_figure
from viewers.overlays import draw_view
from viewers.testing import make_scene, noisy_prediction

scene = make_scene(Path(tempfile.mkdtemp()) / "scene_0000", seed=0)
pred = noisy_prediction(scene)
k = 0
img = draw_view(scene.image(k), pred_mask=pred.masks[k], pred_keypoints=np.array([b.keypoints[k] for b in pred.bricks]),
                true_keypoints=np.array([b.keypoints[k] for b in scene.bricks]), highlight=2)
write_png("overlay.png", img)
dag_figure(pred, edge_threshold=0.5).write_html("dag.html")
print("wrote overlay.png and dag.html")
