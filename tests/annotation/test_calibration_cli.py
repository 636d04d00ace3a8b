"""Bad calibration input ends in one line and exit code 2, fast, and leaves the previous output alone."""

from __future__ import annotations

import subprocess

import cv2
import pytest

from annotation.calibration import BoardSpec, CalibrationError, calibrate, draw_board
from tests.annotation.test_calibration import CLI

CASES = {  # args after the photos folder -> the field the one line names
    "chessboard zero": (["--intrinsics", "{src}", "--chessboard", "0", "0"], "chessboard:"),
    "chessboard huge": (["--intrinsics", "{src}", "--chessboard", "5", "100000"], "chessboard:"),
    "chessboard alone": (["--chessboard", "6", "9"], "chessboard:"),
    "max error nan": (["--max-error-px", "nan"], "max_error_px:"),
    "max error inf": (["--max-error-px", "inf"], "max_error_px:"),
    "max error negative": (["--max-error-px", "-1"], "max_error_px:"),
    "max error zero": (["--max-error-px", "0"], "max_error_px:"),
    "squares huge": (["--squares-x", "100000"], "board:"),
    "squares too many markers": (["--squares-x", "20", "--squares-y", "20"], "board:"),
    "squares zero": (["--squares-y", "0"], "board:"),
    "square nan": (["--square-mm", "nan"], "board:"),
    "square huge": (["--square-mm", "1e9", "--marker-mm", "1"], "board:"),
    "dictionary not one": (["--dictionary", "CharucoBoard"], "board:"),
    "unit nan": (["--unit-mm", "nan"], "unit_m:"),
}


@pytest.fixture(scope="module")
def src(tmp_path_factory):
    folder = tmp_path_factory.mktemp("photos")
    cv2.imwrite(str(folder / "view_0.png"), draw_board(BoardSpec(), px_per_m=2000))
    return folder


@pytest.mark.parametrize("case", list(CASES))
def test_calibrate_refuses_in_one_line(case, src, tmp_path):
    args, field = CASES[case]
    out = tmp_path / "cameras.json"
    out.write_text("previous calibration")
    r = subprocess.run([CLI, "calibrate", str(src), "--out", str(out), "--library", "lego",
                        *[a.format(src=src) for a in args]], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert out.read_text() == "previous calibration"


@pytest.mark.parametrize("args", [["--squares-x", "100000"], ["--square-mm", "900", "--marker-mm", "800",
                                                              "--dpi", "1200"], ["--dpi", "nan"]])
def test_board_refuses_absurd_sizes_in_one_line(args, tmp_path):
    out = tmp_path / "board.png"
    r = subprocess.run([CLI, "board", "--out", str(out), *args], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


def test_library_refuses_the_same_values():
    """The checks live in annotation.calibration: `capture import --calibrate` and scripts get them too."""
    with pytest.raises(CalibrationError, match="max_error_px"):
        calibrate([("a.png", draw_board(BoardSpec(), px_per_m=2000))], BoardSpec(), 0.008, max_error_px=float("nan"))
    for kw in ({"squares_x": 100000}, {"squares_x": 3.5}, {"square_m": float("inf")}, {"marker_m": -0.01},
               {"dictionary": "DICT_4X4_1000X"}):
        with pytest.raises(CalibrationError, match="board:"):
            BoardSpec(**kw)
    with pytest.raises(CalibrationError, match="board:"):
        draw_board(BoardSpec(squares_x=10, squares_y=6, square_m=0.9, marker_m=0.5), px_per_m=47000)


def test_cameras_json_is_strict_json_when_a_value_is_unknown():
    """Given K (no RMS) or an unconstrained focal length (std inf): null in the JSON, never NaN/Infinity."""
    import json

    import numpy as np

    from annotation.calibration import CalibrationResult, Intrinsics, ViewCalibration
    from core_model.io import dumps_json

    intr = Intrinsics(np.diag([600.0, 600.0, 1.0]), np.zeros(5), float("nan"), ("fx",), {"fx": float("inf")})
    res = CalibrationResult(intr.K, intr.dist, 640, 480, intr.rms_px,
                            [ViewCalibration("a.png", np.eye(4), 0.1, 35, float("inf"))], intrinsics=intr)
    data = json.loads(dumps_json(res.to_json()))
    assert data["intrinsics_error_px"] is None and data["intrinsics_std"] == {"fx": None}
    assert data["cameras"][0]["centre_std"] is None
