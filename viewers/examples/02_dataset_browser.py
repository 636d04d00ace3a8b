"""Browse a dataset worst first: several scenes, a broken one, "Failures only" in the Dataset tab.

    .venv/bin/python viewers/examples/02_dataset_browser.py
"""

import json
import tempfile
from pathlib import Path

from core_model.prediction import save_prediction
from viewers.inspector import Inspector
from viewers.loading import open_path
from viewers.testing import make_scene, noisy_prediction

root = Path(tempfile.mkdtemp())
for i in range(5):
    s = make_scene(root / f"scene_{i:04d}", seed=i)
    save_prediction(noisy_prediction(s, seed=i, wrong=tuple(range(i % 3))), s.path)
(root / "scene_broken").mkdir()
(root / "scene_broken" / "scene.json").write_text(json.dumps({"format": "neural-assembler-scene"}))
inspector = Inspector(open_path(root, run_model=False), port=8080)
inspector.browser.gui_sort.value = "worst first"
inspector.serve_forever()
