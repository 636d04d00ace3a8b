"""Prediction timing (issue 3 section 5): T1 forward pass and T2 triangulation + order, per scene.

Run with ``pytest tests/benchmarks/test_predict_bench.py --benchmark-enable`` (or ``neural-assembler bench
predict``). Targets on the CPU: T1 < 150 ms (small config), T2 < 5 ms; the paper: T1 0.24 s, T2 1.79 s
(RTX 3090). T2 is compared with the paper's gradient-descent solver on the same rays. Figures: docs/metrics.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from core_model import geometry
from core_model.bench import Config, raw_from_truth, synthetic_scene, time_t2
from core_model.graph import assembly_order
from core_model.library import load_library
from core_model.predict import brick_rays, predict_scene, repose

LIB = load_library("clevr")


@pytest.fixture(scope="module")
def scene_pred():
    scene = synthetic_scene(LIB, 8, 4, seed=0)
    raw = raw_from_truth(scene, LIB, noise_px=1.0, masks=[np.zeros((8, 8), np.int32)] * 4)
    return scene, predict_scene(raw, scene, LIB)


def test_t2_repose(benchmark, scene_pred):
    """T2 as the inspector and evaluate run it: rays, batched Weiszfeld, yaw fusion, assembly order."""
    scene, pred = scene_pred
    out = benchmark(repose, pred, scene, LIB, 0.66)
    assert out.num_bricks == 8


def test_t2_gradient_solver(benchmark, scene_pred):
    """The paper's solver (gradient descent on the sum of distances) on the same rays, plus the order."""
    scene, pred = scene_pred
    rays = [brick_rays(b, scene) for b in pred.bricks]

    def gradient_t2():
        pts = [geometry.triangulate(o, d, method="gradient")[0] for o, d in rays]
        assembly_order(pred.edge_probs)
        return pts

    pts = benchmark.pedantic(gradient_t2, rounds=3, iterations=1)
    assert len(pts) == 8


def test_t2_equal_accuracy_and_ratio(benchmark):
    """Both solvers on the same rays: equal accuracy (position error vs truth, objective h), ratio recorded."""
    r = benchmark.pedantic(lambda: time_t2(Config(scenes=3, t1=False)), rounds=1, iterations=1)
    assert abs(r["pos_error_ours"] - r["pos_error_gradient"]) < 0.01  # world units; bricks are >= 0.5
    assert r["objective_ours"] <= r["objective_gradient"] * 1.01
    benchmark.extra_info.update({k: r[k] for k in ("t2_ms", "t2_solver_ms", "t2_gradient_ms", "gradient_over_ours")})
    assert r["gradient_over_ours"] > 1.0


def test_t1_forward(benchmark, tmp_path):
    """T1: LoadedModel.run on one 4-view 224x224 scene (bundled checkpoint, else an untrained small model)."""
    pytest.importorskip("core_model.checkpoint")
    from core_model.bench import _t1_model
    from core_model.scene import load_scene, save_scene

    model, what = _t1_model(Config())
    scene = synthetic_scene(model.library, 8, 4, seed=1)
    imgs = [np.zeros((c.height, c.width, 3), np.uint8) for c in scene.cameras]
    scene = load_scene(save_scene(scene, tmp_path / "s", images=imgs))
    model.run(scene)  # warm up
    raw = benchmark.pedantic(model.run, args=(scene,), rounds=5, iterations=1)
    benchmark.extra_info["model"] = what
    assert raw.keypoints.shape[1:] == (4, 2)
