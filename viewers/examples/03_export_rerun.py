"""Export a scene and its prediction to a Rerun recording, then open it with `rerun out.rrd`.

    .venv/bin/python viewers/examples/03_export_rerun.py && .venv/bin/rerun out.rrd
"""

import tempfile
from pathlib import Path

from core_model.prediction import save_prediction
from viewers.loading import open_path
from viewers.rerun_export import export_rerun
from viewers.testing import make_scene, noisy_prediction

folder = Path(tempfile.mkdtemp()) / "scene_0000"
scene = make_scene(folder, seed=0)
save_prediction(noisy_prediction(scene, wrong=(3,)), folder)
out, _ = export_rerun(open_path(folder, run_model=False), "out.rrd")
print(f"wrote {out}")
