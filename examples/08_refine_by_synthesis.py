"""Refine the bundled model's prediction of one scene by synthesis, and show what the search changed.

Runs the bundled checkpoint on a scene's photos (as 01 does), then inference by synthesis
(core_model.sim.synthesis, docs/synthesis.md: render-and-compare plus physics around the network's
hypothesis, what ``neural-assembler predict --refine`` runs). Prints, per brick, what the refinement record
(docs/format.md, "The refinement") says changed, before -> after, and how much pixel cost the brick
removes; the search's cost before and after (lower is better); the scene metrics of both predictions when
the scene has ground truth. Writes ``OUT/prediction_network.json`` (the network's) and
``OUT/prediction.json`` (the refined one), never into the scene folder.

    .venv/bin/python examples/08_refine_by_synthesis.py
    .venv/bin/python examples/08_refine_by_synthesis.py --scene sample_scenes/data/lego/scene_000002 --out /tmp/refined
"""

from __future__ import annotations

from pathlib import Path

import tyro

SAMPLES = Path(__file__).resolve().parents[1] / "sample_scenes" / "data"


def pose_text(pose: dict | None) -> str:
    """A pose of the refinement record in one phrase (position in world units, yaw in degrees)."""
    if pose is None:
        return "(none)"
    import math

    x, y, z = pose["position"]
    return f"{pose['shape']} {pose['texture']} at ({x:.2f}, {y:.2f}, {z:.2f}) yaw {math.degrees(pose['yaw']):.0f} deg"


def main(scene: Path = SAMPLES / "clevr" / "scene_000000", out: Path = Path("refined"),
         checkpoint: Path | None = None) -> None:
    """Predict SCENE with the network, refine it by synthesis, write both predictions into OUT.

    Args:
        scene: Scene folder (default: the first bundled CLEVR sample).
        out: Folder that receives prediction_network.json and prediction.json (the bundled data is never
            written to).
        checkpoint: Model checkpoint (default: the bundled one of the scene's library).
    """
    from core_model.checkpoint import load_model_for_data
    from core_model.metrics import per_scene_metrics
    from core_model.predict import predict_scene
    from core_model.prediction import PREDICTION_NETWORK_FILE, save_prediction
    from core_model.scene import load_scene
    from core_model.sim.synthesis.refiner import refined
    from core_model.sim.synthesis.search import RefineParams

    model = load_model_for_data(checkpoint, scene)
    sc = load_scene(scene)
    raw = model.run(sc)
    net = predict_scene(raw, sc, model.library)
    ref = refined(net, sc, raw, model.library, RefineParams())  # what predict --refine runs, its defaults
    out.mkdir(parents=True, exist_ok=True)
    save_prediction(net, out, PREDICTION_NETWORK_FILE)  # first: a network's prediction.json would drop it
    path = save_prediction(ref, out)

    rec = ref.refinement
    print(f"{sc.name}: the network found {net.num_bricks} bricks ({len(sc.bricks)} true); after the search "
          f"{ref.num_bricks} ({rec['seconds']:.1f} s, {rec['renders']} renders)")
    for k, b in enumerate(rec["bricks"]):
        what = ", ".join(b["changed"]) or "unchanged"
        src = "added" if b["source"] < 0 else f"network brick {b['source']}"
        line = f"  brick {k} ({src}): {what}; gain {b['gain']:.1f}"
        if b["changed"]:
            line += f"\n      {pose_text(b['before'])}\n   -> {pose_text(b['after'])}"
        print(line)
    for r in rec["removed"]:
        print(f"  network brick {r['source']} removed: {pose_text(r['before'])}")
    print(f"cost {rec['score_before']:.1f} -> {rec['score_after']:.1f} (lower is better); the refined assembly "
          f"{'stands' if rec['stands'] else 'does not stand' if rec['stands'] is False else 'was not played'}"
          + (f" (fell: bricks {rec['fell']})" if rec["fell"] else ""))
    if sc.bricks:
        for name, p in (("network", net), ("refined", ref)):
            m = per_scene_metrics(p, sc, model.library)
            print(f"{name:8s} complete rate {100 * m['complete_rate']:.0f}%, per-step accuracy "
                  f"{100 * m['per_step']['correct']:.0f}%, scene {'correct' if m['per_scene_correct'] else 'wrong'}")
    print(f"wrote {out / PREDICTION_NETWORK_FILE} and {path}")


if __name__ == "__main__":
    tyro.cli(main)
