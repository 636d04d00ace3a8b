"""Fuzz of prediction.json: each field of a real prediction (``neural-assembler predict`` on a bundled
sample) replaced with values of the wrong type, size or sign; every command that reads the file ends
with one line and a non-zero exit code, and ``view``'s loading function reports the same line.

Mutations are written as JSON text, so NaN and 1e999 (read as infinity) reach the reader as a user's
editor would leave them.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest

from app.cli import main
from core_model.prediction import PREDICTION_FILE, load_prediction
from viewers.loading import load_entry

SAMPLE = Path(__file__).resolve().parents[2] / "sample_scenes" / "data" / "clevr" / "scene_000000"
NAN, INF = float("nan"), float("inf")

#: Wrong values for every field kind: (kind, values). Each is invalid for every field of its kind.
NUMBER = ["abc", [1.0], {"x": 1}, True, NAN, INF, None]
PROB = NUMBER + [-0.5, 1.5]
ARRAY = ["abc", 5, {"x": 1}, [], [["abc"]], None]
TEXT = [5, [], {"x": 1}, None]
TOP = {
    "format": ["abc", 5, None],
    "library": TEXT + ["lego", "no_such_library"],  # a LEGO prediction beside a CLEVR scene is refused
    "count": NUMBER + [-1],
    "threshold": PROB,
    "bricks": [5, "abc", {"x": 1}, None, [5], [[]]],
    "edge_probs": ARRAY + [[[NAN]], [[2.0]]],
    "edges": [5, "abc", [[0]], [[0, 0]], [[0, 99]], [["a", "b"]], [[-1, 0]], None, [[0, 1], [1, 2], [2, 0]]],
    "order": [5, "abc", [0], [0, 0, 0, 0, 0, 0], [99], [-1], ["a"], None],
    "masks": [5, "abc", [5], ["../../../../etc/passwd"], ["/etc/passwd"], ["missing.png"], ["scene.json"]],
    "checkpoint": [5, "abc", [1], {"x": NAN}],
    "timing": [5, "abc", [1], {"t": INF}],
}
BRICK = {
    "shape": TEXT + ["no_such_shape"],
    "texture": TEXT + ["no_such_texture"],
    "shape_probs": ARRAY + [[-1.0], [NAN], [0.5]],
    "texture_probs": ARRAY + [[2.0], [0.5]],
    "pixel_coords": ARRAY + [[[NAN, 0.0]] * 4, [[1e300, 0.0]] * 4, [[0.0, 0.0]] * 3, [[0.0, 0.0, 0.0]] * 4],
    "confidence": ARRAY + [[NAN] * 4, [-0.1] * 4, [1.5] * 4, [0.5] * 3],
    "view_yaw": ARRAY + [[NAN] * 4, [0.0] * 5],
    "3d_coords": ARRAY + [[NAN, 0.0, 0.0], [INF, 0.0, 0.0], [1e300, 0.0, 0.0], [0.0, 0.0]],
    "yaw": NUMBER + [1e300],
    "quaternion": ARRAY + [[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [NAN, 0, 0, 1], [1e300, 0, 0, 1]],
    "views_used": [5, "abc", [99], [-1], ["a"], [0.5], None],
    "residual": NUMBER + [-1.0],
    "fallback": [5, [], {"x": 1}],
    "query": ["abc", -5, 1.5, NAN, [0]],
    "exist": PROB,
}


def _cases() -> list[tuple[str, object]]:
    cases = [(k, v) for k, vals in TOP.items() for v in vals]
    cases += [(f"bricks[0].{k}", v) for k, vals in BRICK.items() for v in vals]
    cases += [("bricks[0]", v) for v in (5, "abc", None, [])]
    cases += [(f"bricks[0].-{k}", None) for k in ("shape", "pixel_coords", "3d_coords", "views_used")]  # missing
    return cases


CASES = _cases()


@pytest.fixture(scope="module")
def predicted(tmp_path_factory) -> tuple[Path, dict]:
    """A bundled CLEVR sample copied to tmp with the prediction.json ``neural-assembler predict`` wrote."""
    folder = tmp_path_factory.mktemp("fuzz") / "scene"
    shutil.copytree(SAMPLE, folder)
    for f in folder.glob("pred*"):
        f.unlink()
    assert main(["predict", str(folder), "--no-progress"]) == 0
    d = json.loads((folder / PREDICTION_FILE).read_text())
    assert len(d["bricks"]) >= 2 and d["edges"], "the fuzz needs bricks and edges to mutate"
    return folder, d


def _mutated(d: dict, where: str, value) -> dict:
    d = copy.deepcopy(d)
    if where.startswith("bricks[0]"):
        if where == "bricks[0]":
            d["bricks"][0] = value
        elif where.startswith("bricks[0].-"):
            del d["bricks"][0][where[len("bricks[0].-"):]]
        else:
            d["bricks"][0][where[len("bricks[0]."):]] = value
    else:
        d[where] = value
    return d


def _write(folder: Path, d: dict) -> None:
    text = json.dumps(d, allow_nan=True).replace("Infinity", "1e999")  # JSON has no Infinity: an overflow
    (folder / PREDICTION_FILE).write_text(text)


def _one_line_error(capsys, code: int, what: str) -> str:
    out = capsys.readouterr()
    assert code not in (0, None), f"{what}: exit {code}"
    lines = [line for line in out.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in out.err, f"{what}: {out.err[-800:]}"
    return lines[0]


def test_the_unmutated_prediction_is_read_by_every_command(predicted, tmp_path, capsys):
    folder, d = predicted
    _write(folder, d)
    assert load_entry(folder).ok
    assert main(["evaluate", "--data", str(folder), "--predictions", "--no-progress"]) == 0
    assert main(["export-rerun", str(folder), "-o", str(tmp_path / "a.rrd")]) == 0
    assert main(["playback", str(folder), "--out", str(tmp_path / "r.json")]) == 0


@pytest.mark.parametrize("where,value", CASES, ids=[f"{w}={v!r:.30}" for w, v in CASES])
def test_each_wrong_field_is_one_line_in_every_reader(predicted, tmp_path, capsys, where, value):
    folder, d = predicted
    _write(folder, _mutated(d, where, value))
    try:
        field = where.split(".-")[0].split(".")[-1]
        with pytest.raises(ValueError) as e:
            load_prediction(folder)
        assert str(e.value).startswith(f"{folder / PREDICTION_FILE}: "), str(e.value)
        assert field.split("[")[0] in str(e.value) or where.split("[")[0] in str(e.value), str(e.value)
        entry = load_entry(folder)  # what `view` opens: the scene is shown with this line, not served broken
        assert not entry.ok and entry.error.count("\n") == 0 and entry.error == str(e.value)
        for argv in (["evaluate", "--data", str(folder), "--predictions", "--no-progress"],
                     ["export-rerun", str(folder), "-o", str(tmp_path / "a.rrd")],
                     ["playback", str(folder), "--out", str(tmp_path / "r.json")]):
            line = _one_line_error(capsys, main(argv), f"{argv[0]} with {where}={value!r}")
            assert str(e.value) in line, line
        assert not (tmp_path / "a.rrd").exists()  # nothing to export: no empty recording
    finally:
        _write(folder, d)


def test_an_order_that_places_a_brick_before_its_support_is_refused(predicted, tmp_path, capsys):
    folder, d = predicted
    i, j = d["edges"][0]  # j rests on i
    bad = dict(d, order=[j] + [b for b in d["order"] if b != j])
    _write(folder, bad)
    try:
        with pytest.raises(ValueError, match=rf"order: brick {j} is placed before brick {i}"):
            load_prediction(folder)
        line = _one_line_error(capsys, main(["export-rerun", str(folder), "-o", str(tmp_path / "a.rrd")]), "order")
        assert "order: brick" in line and not (tmp_path / "a.rrd").exists()
    finally:
        _write(folder, d)
