from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from annotation.calibration import BoardSpec

HELP = "Write the ChArUco calibration board to print (PNG), and print its parameters."


@dataclass(kw_only=True)
class BoardArgs:
    """The board's arguments, shared by ``board`` and ``calibrate`` (defaults: :class:`BoardSpec`'s)."""

    squares_x: int = BoardSpec.squares_x
    """Chessboard squares along the board's width (3 to 100)."""
    squares_y: int = BoardSpec.squares_y
    """Chessboard squares along the board's height (3 to 100)."""
    square_mm: float = BoardSpec.square_m * 1000
    """Side of one square once printed (millimetres): measure the print and pass what you measured to calibrate."""
    marker_mm: float = BoardSpec.marker_m * 1000
    """Side of one ArUco marker (millimetres)."""
    dictionary: str = BoardSpec.dictionary
    """OpenCV ArUco dictionary."""

    def spec(self) -> BoardSpec:
        """The :class:`BoardSpec` (metres); :class:`CalibrationError` naming what is out of bounds."""
        return BoardSpec(self.squares_x, self.squares_y, self.square_mm / 1000, self.marker_mm / 1000, self.dictionary)


@dataclass(kw_only=True)
class Config(BoardArgs):
    out: Path = Path("board.png")
    """PNG file to write."""
    dpi: float = 300.0
    """Print resolution of the PNG."""


def run(cfg: Config) -> int:
    from annotation.calibration import CalibrationError, draw_board
    from app.cli import UserError
    from core_model.io import write_png

    if not 30 <= cfg.dpi <= 1200:
        raise UserError(f"dpi: expected 30 to 1200, got {cfg.dpi}")
    try:
        spec = cfg.spec()
        img = draw_board(spec, px_per_m=cfg.dpi / 0.0254, margin_px=int(cfg.dpi / 4))
    except CalibrationError as e:
        raise UserError(str(e)) from None
    write_png(cfg.out, img)
    print(f"{cfg.out}: {spec.describe()}, {img.shape[1]}x{img.shape[0]} px at {cfg.dpi:g} dpi")
    print("Print at 100 % scale, glue it flat, measure one square and pass --square-mm to calibrate.")
    return 0
