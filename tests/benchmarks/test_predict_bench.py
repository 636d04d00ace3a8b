"""Prediction timing (issue 3 section 5): T1 forward pass and T2 triangulation + order, per scene.

Run with ``pytest tests/benchmarks/test_predict_bench.py --benchmark-enable`` (or ``neural-assembler bench
predict``). Targets on the CPU: T1 < 150 ms (small config), T2 < 5 ms; the paper: T1 0.24 s, T2 1.79 s
(RTX 3090). T2 is compared with the paper's gradient-descent solver on the same rays. Figures: docs/metrics.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from core_model import geometry
from core_model.bench import SAMPLES, Config, load_scenes, raw_from_truth, run, time_t2
from core_model.graph import assembly_order
from core_model.library import load_library
from core_model.predict import brick_rays, predict_scene, repose
from tests.fixtures.scenes import synthetic_scene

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
    """T1: LoadedModel.run on one bundled 4-view sample scene (bundled checkpoint, else an untrained small model)."""
    pytest.importorskip("core_model.checkpoint")
    from core_model.bench import _t1_model

    model, what = _t1_model(Config())
    scene = load_scenes(Config())[1]
    model.run(scene)  # warm up
    raw = benchmark.pedantic(model.run, args=(scene,), rounds=5, iterations=1)
    benchmark.extra_info["model"] = what
    assert raw.keypoints.shape[1:] == (4, 2)


def test_bench_times_the_bundled_samples_or_a_given_scene(tmp_path, capsys):
    """Without --data the bench times the bundled samples of --library; --data takes a scene folder; the
    JSON carries what was timed. A folder without ground truth is a clear error, not a crash."""
    from core_model.errors import InputError
    from core_model.scene import load_scene, save_scene

    out = time_t2(Config(scenes=3, library="lego"))
    assert out["data"] == str(SAMPLES / "lego") and out["library"] == "lego" and out["distinct_scenes"] == 3
    one = SAMPLES / "clevr" / "scene_000002"
    assert run(Config(data=one, scenes=2, t1=False, json=tmp_path / "t.json")) == 0
    figures = __import__("json").loads((tmp_path / "t.json").read_text())
    assert figures["distinct_scenes"] == 1 and figures["bricks"] == len(load_scene(one).bricks)
    assert figures["pos_error_ours"] < 0.1 and "2 runs on 1 scenes" in capsys.readouterr().out
    bare = load_scene(one)
    bare.bricks, bare.edges, bare.order = [], [], []
    save_scene(bare, tmp_path / "capture", images=[load_scene(one).image(k) for k in range(bare.num_views)])
    with pytest.raises(InputError, match="no scene with ground-truth bricks"):
        time_t2(Config(data=tmp_path / "capture", scenes=1))


def test_t1_with_1_and_2_threads_side_by_side(capsys):
    """T1 is timed with 1 and 2 torch threads in one process (medians, ratio); torch's count is restored;
    the printed table shows both; a bad count is one InputError line."""
    import torch

    from core_model.bench import time_t1
    from core_model.errors import InputError

    before = torch.get_num_threads()
    out = time_t1(Config(scenes=2))
    assert torch.get_num_threads() == before
    assert out["t1_threads"] == [1, 2] and set(out["t1_ms_by_threads"]) == {"1", "2"}
    one, two = out["t1_ms_by_threads"]["1"], out["t1_ms_by_threads"]["2"]
    assert one > 0 and two > 0 and out["t1_ms"] == one and abs(out["t1_ratio"] - two / one) < 1e-9
    assert "OMP_WAIT_POLICY=" in out["t1_note"]
    assert run(Config(data=SAMPLES / "clevr" / "scene_000002", scenes=1, threads=(1, 2))) == 0
    printed = capsys.readouterr().out
    assert "1 thread: " in printed and "2 threads: " in printed and "2 over 1 threads: " in printed
    for bad in ((), (0,)):
        with pytest.raises(InputError, match="--threads"):
            time_t1(Config(scenes=1, threads=bad))


def test_refinement_time_beside_t1_and_t2(benchmark, capsys):
    """The refinement by synthesis (predict --refine) per scene, on the bundled model's outputs for bundled
    samples: a median in seconds (budget: 2 s added per scene of 8 bricks and 4 views), printed by the bench."""
    from core_model.bench import time_refine

    cfg = Config(refine=2)
    out = benchmark.pedantic(lambda: time_refine(cfg, load_scenes(cfg)), rounds=1, iterations=1)
    assert out["refine_scenes"] == 2 and out["refine_s"] > 0 and out["refine_renders"] > 0
    benchmark.extra_info.update(out)
    assert run(Config(data=SAMPLES / "clevr" / "scene_000002", scenes=1, threads=(1,), refine=1)) == 0
    assert "refine by synthesis / scene (median):" in capsys.readouterr().out
