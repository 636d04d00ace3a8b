"""``neural-assembler capture import SRC --out CAPTURE``: photos (+ depth) and cameras -> a capture folder."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

HELP = "Capture tools: 'capture import SRC --out CAPTURE' turns photos (+ depth) and cameras into a capture."


@dataclass
class Import:
    """Import a folder of photos (and optional depth images) as a capture folder to annotate."""

    src: tyro.conf.Positional[Path]
    """Folder of photos; depth images as NAME_depth.png/.npy or depth/NAME.png/.npy."""
    out: Path
    """Capture folder to write: new, empty, or an un-annotated capture (an annotated one is never replaced)."""
    library: str = "lego"
    """Brick library of the model photographed (clevr, lego or a library folder)."""
    cameras: Path | None = None
    """Cameras JSON (intrinsics + extrinsics per photo), e.g. written by 'neural-assembler calibrate'."""
    calibrate: bool = False
    """Instead of --cameras: calibrate from the ChArUco board lying on the ground in the photos (defaults of 'board')."""
    square_mm: float = 40.0
    """With --calibrate: measured side of one printed board square (millimetres)."""
    unit_mm: float | None = None
    """With --calibrate: millimetres per world unit (lego: 8 by default)."""
    depth_scale: float | None = None
    """World units per raw depth count (e.g. RealSense 1 mm counts, LEGO units of 8 mm: 0.125)."""
    force: bool = False
    """Also write into a non-empty folder that is not a capture; its files are kept, never replaced."""


def main(argv: list[str], prog: str) -> int:
    from app.cli import UserError

    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: {prog} import SRC --out CAPTURE [--cameras JSON | --calibrate] [--force] [...]\n\n{HELP}\n"
              f"Run '{prog} import --help' for the arguments.")
        return 0 if argv else 2
    if argv[0] != "import":
        raise UserError(f"unknown sub-command {argv[0]!r} (expected 'import')")
    cfg = tyro.cli(Import, args=argv[1:], prog=f"{prog} import", description=Import.__doc__)
    return run(cfg)


def run(cfg: Import) -> int:
    from annotation.calibration import BoardSpec, CalibrationError, calibrate_folder
    from annotation.capture import CaptureError, check_out, import_capture
    from app.cli import UserError

    if cfg.calibrate == (cfg.cameras is not None):
        raise UserError("give exactly one of --cameras JSON or --calibrate")
    calibration = None
    try:
        check_out(cfg.src, cfg.out, force=cfg.force)  # before a calibration that takes a while
        if cfg.calibrate:
            spec = BoardSpec(square_m=cfg.square_mm / 1000, marker_m=cfg.square_mm * 0.75 / 1000)
            calibration = calibrate_folder(cfg.src, spec, library=cfg.library, unit_mm=cfg.unit_mm)
            for v in calibration.views:
                print(f"  {v.name}: reprojection error {v.error_px:.3f} px")
        report = import_capture(cfg.src, cfg.out, library=cfg.library, cameras=cfg.cameras,
                                calibration=calibration, depth_scale=cfg.depth_scale, force=cfg.force)
    except (CaptureError, CalibrationError) as e:
        raise UserError(str(e)) from None
    for line in report.problems:
        print(f"warning: {line}", file=sys.stderr)
    print(f"{report.folder}: {len(report.views)} views" + (f", {report.depth_views} with depth" if report.depth_views else "")
          + (f", {len(report.problems)} problem(s) above" if report.problems else ""))
    return 0
