from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from app.commands.board import BoardArgs

HELP = ("Calibrate cameras from a ChArUco board on the ground: intrinsics (only what the photos constrain) and "
        "each view's pose, with their uncertainty and reprojection errors.")


@dataclass(kw_only=True)
class Config(BoardArgs):
    photos: tyro.conf.Positional[Path]
    """Folder of the capture's photos (the board lies on the ground in each)."""
    out: Path = Path("cameras.json")
    """Cameras JSON to write (what 'capture import --cameras' reads)."""
    library: str = "lego"
    """Brick library: fixes the world unit (lego: 8 mm stud pitch)."""
    unit_mm: float | None = None
    """Millimetres per world unit (required for clevr: the real edge of its smallest cube)."""
    intrinsics: Path | None = None
    """Folder of extra board photos for the intrinsics (default: the capture photos themselves)."""
    chessboard: tuple[int, int] | None = None
    """Use a plain chessboard for the intrinsics photos: inner corners per row and per column."""
    max_error_px: float = 2.0
    """Refuse a view whose RMS reprojection error exceeds this (pixels, positive)."""
    no_distortion: bool = False
    """Assume an undistorted (pinhole) camera; otherwise k1, k2 are fitted when the photos constrain them."""


def run(cfg: Config) -> int:
    from annotation.calibration import CalibrationError, calibrate_folder
    from app.cli import UserError
    from core_model.io import atomic_write_json

    try:
        res = calibrate_folder(cfg.photos, cfg.spec(), library=cfg.library, unit_mm=cfg.unit_mm,
                               intrinsics=cfg.intrinsics, chessboard=cfg.chessboard,
                               distortion=not cfg.no_distortion, max_error_px=cfg.max_error_px)
    except CalibrationError as e:
        raise UserError(str(e)) from None
    print(f"intrinsics: {res.intrinsics.describe()}")
    for v in res.views:
        print(f"  {v.name}: reprojection error {v.error_px:.3f} px ({v.corners} corners), "
              f"camera centre ± {v.centre_std:.3f} units")
    for line in res.refused:
        print(f"  refused: {line}")
    for line in res.warnings:
        print(f"warning: {line}")
    if not res.views:
        raise UserError(f"{cfg.photos}: no view could be calibrated")
    atomic_write_json(cfg.out, res.to_json())
    print(f"{cfg.out}: {len(res.views)} cameras" + (f", {len(res.refused)} views refused" if res.refused else ""))
    return 1 if res.refused else 0
