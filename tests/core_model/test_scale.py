"""Scale: ``evaluate`` streams its scenes, so memory stays flat in the number of scenes (issue 15, item 8)."""

import gc
import tracemalloc

import numpy as np
import pytest

from core_model.bench import box_masks, raw_from_truth
from core_model.dataset import save_dataset_index
from core_model.evaluate import evaluate_dataset
from core_model.library import load_library
from core_model.metrics import evaluate_predictions
from core_model.predict import predict_scene
from core_model.prediction import Prediction, load_prediction, save_prediction
from core_model.scene import Scene, load_scene, save_scene
from tests.fixtures.scenes import synthetic_scene

CLEVR = load_library("clevr")
SIZE = 160  # pixels: a stored prediction's masks are 4 x 160 x 160 int32 = 400 KB in memory


def _dataset(root, n):
    """``n`` scenes (4 views, SIZE x SIZE) with stored noisy predictions, some of them wrong."""
    names = [f"s{i:02d}" for i in range(n)]
    for i, name in enumerate(names):
        scene = synthetic_scene(CLEVR, 3 + i % 3, 4, seed=100 + i, width=SIZE, height=SIZE)
        save_scene(scene, root / name, images=[np.zeros((SIZE, SIZE, 3), np.uint8)] * 4, masks=box_masks(scene))
        scene = load_scene(root / name)
        raw = raw_from_truth(scene, CLEVR, noise_px=2.0 + i % 4, seed=i)
        if i % 5 == 0:
            raw.count -= 1
        save_prediction(predict_scene(raw, scene, CLEVR), root / name)
    save_dataset_index(root, library="clevr", splits={"test": names})
    return root


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    base = tmp_path_factory.mktemp("scale")
    return {n: _dataset(base / f"n{n}", n) for n in (4, 16)}


def _live(cls) -> int:
    return sum(type(o) is cls for o in gc.get_objects())


def _measure(root) -> tuple[dict, int, int]:
    """(result, most Scene + Prediction objects alive at any step, tracemalloc peak in bytes)."""
    most = [0]

    def watch(it):
        for d in it:
            gc.collect()
            most[0] = max(most[0], _live(Scene) + _live(Prediction))
            yield d

    evaluate_dataset(root, use_predictions=True)  # warm caches (library, imports) outside the measurement
    gc.collect()
    tracemalloc.start()
    try:
        result = evaluate_dataset(root, use_predictions=True, progress=watch)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return result, most[0], peak


def test_evaluate_memory_is_flat_in_the_number_of_scenes(datasets):
    gc.collect()
    before = _live(Scene) + _live(Prediction)
    r4, live4, peak4 = _measure(datasets[4])
    r16, live16, peak16 = _measure(datasets[16])
    assert r4["scenes"] == 4 and r16["scenes"] == 16
    # at most the scene being scored (and its prediction) is alive, whatever the scene count
    assert live4 - before <= 2 and live16 - before <= 2
    # 12 more scenes would add >= 12 x 400 KB of masks if they were kept; streamed, the peak barely moves
    per_scene_masks = 4 * SIZE * SIZE * 4
    assert peak16 - peak4 < 2 * per_scene_masks, (peak4, peak16)


def test_streamed_figures_equal_the_all_in_memory_ones(datasets):
    root = datasets[16]
    dirs = sorted(p for p in root.iterdir() if p.is_dir())
    scenes = [load_scene(d) for d in dirs]
    preds = [load_prediction(d) for d in dirs]
    expected = evaluate_predictions(preds, scenes, CLEVR)
    got = evaluate_dataset(root, use_predictions=True)
    assert 0 < got["per_step_acc"] < 100  # the noisy predictions make the figures non-trivial
    for key, value in expected.items():
        assert got[key] == pytest.approx(value), key
    assert [row["scene"] for row in got["per_scene"]] == [d.name for d in dirs]
