"""Predict one scene with the bundled model and score it against the scene's ground truth.

Loads the bundled checkpoint of the scene's library (core_model/checkpoints/), runs the network on the
scene's photos, turns its outputs into bricks, poses, a DAG and an assembly order, writes
``OUT/prediction.json`` and prints the per-scene metrics (docs/metrics.md).

    .venv/bin/python examples/01_predict_scene.py
    .venv/bin/python examples/01_predict_scene.py --scene sample_scenes/data/lego/scene_000000 --out /tmp/pred
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def main(scene: Path = SAMPLES / "clevr" / "scene_000000", out: Path = Path("predicted"),
         checkpoint: Path | None = None) -> None:
    """Predict SCENE (a scene folder) into OUT/prediction.json; print what was found and how well.

    Args:
        scene: Scene folder (default: the first bundled CLEVR sample).
        out: Folder that receives prediction.json (the bundled data is never written to).
        checkpoint: Model checkpoint (default: the bundled one of the scene's library).
    """
    from core_model.checkpoint import load_model_for_data
    from core_model.metrics import per_scene_metrics
    from core_model.predict import predict_scene
    from core_model.prediction import save_prediction
    from core_model.scene import load_scene

    model = load_model_for_data(checkpoint, scene)
    sc = load_scene(scene)
    pred = predict_scene(model.run(sc), sc, model.library)
    path = save_prediction(pred, out)
    print(f"{sc.name}: {pred.num_bricks} bricks predicted ({len(sc.bricks)} true), order {pred.order}")
    for b in pred.bricks:
        x, y, z = b.position
        print(f"  {b.shape:12s} {b.texture:8s} at ({x:6.2f}, {y:6.2f}, {z:5.2f}) units, {len(b.views_used)} views used")
    if sc.bricks:
        m = per_scene_metrics(pred, sc, model.library)
        print(f"complete rate {100 * m['complete_rate']:.0f}%, per-step accuracy {100 * m['per_step']['correct']:.0f}%")
    print(f"wrote {path}")


if __name__ == "__main__":
    tyro.cli(main)
