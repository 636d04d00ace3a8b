"""Camera calibration with OpenCV: intrinsics from board images, view poses from a ChArUco board on the ground.

The ChArUco board lying on the ground plane fixes the world frame: origin at the board centre,
x along the board's columns, y along its rows (towards the printed top edge), z up out of the
board, ground at z = 0; lengths in library units (``unit_m`` metres per world unit, e.g. LEGO:
one stud pitch = 0.008 m)::

    from annotation.calibration import BoardSpec, calibrate
    spec = BoardSpec()                                   # 7 x 5 squares of 40 mm, markers 30 mm, DICT_5X5_100
    res = calibrate(photos, spec, unit_m=0.008)          # photos: list of (name, (H, W, 3) uint8)
    res.K, res.dist, res.views[k].world_from_camera, res.views[k].error_px, res.refused

OpenCV 4.7+/5.x API (``cv2.aruco.CharucoBoard``, ``CharucoDetector.detectBoard``,
``Board.matchImagePoints``, ``cv2.calibrateCamera``, ``cv2.solvePnP``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from core_model.errors import InputError

MIN_CORNERS = 6
MAX_ERROR_PX = 2.0


class CalibrationError(InputError):
    """A view or a set of views cannot be calibrated; the message names the image."""


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares_x`` x ``squares_y`` chessboard squares of ``square_m`` metres, ArUco
    markers of ``marker_m`` metres in the white squares, from the OpenCV dictionary ``dictionary``."""

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self):
        if self.squares_x < 3 or self.squares_y < 3:
            raise CalibrationError(f"board: needs at least 3 x 3 squares, got {self.squares_x} x {self.squares_y}")
        if not (0 < self.marker_m < self.square_m) or not math.isfinite(self.square_m):
            raise CalibrationError(f"board: marker size must be positive and smaller than the square "
                                   f"({self.marker_m} vs {self.square_m} m)")
        import cv2

        if not hasattr(cv2.aruco, self.dictionary):
            raise CalibrationError(f"board: unknown ArUco dictionary {self.dictionary!r}")

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def board(self):
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)

    def describe(self) -> str:
        w, h = self.size_m
        return (f"ChArUco board {self.squares_x} x {self.squares_y} squares, square {self.square_m * 1000:g} mm, "
                f"marker {self.marker_m * 1000:g} mm, dictionary {self.dictionary}, board {w * 1000:g} x {h * 1000:g} mm")


def draw_board(spec: BoardSpec, *, px_per_m: float = 5000.0, margin_px: int = 40) -> np.ndarray:
    """(H, W) uint8 printable image of the board (default about 127 dpi), with a white margin."""
    w_m, h_m = spec.size_m
    size = (int(round(w_m * px_per_m)), int(round(h_m * px_per_m)))
    img = spec.board().generateImage(size, marginSize=0, borderBits=1)
    return np.pad(img, margin_px, constant_values=255)


def board_points_to_world(obj: np.ndarray, spec: BoardSpec, unit_m: float) -> np.ndarray:
    """(N, 3) board-frame points (metres, OpenCV board frame: y down the print, z into it) -> world units
    (origin at the board centre, z up, ground z = 0)."""
    w, h = spec.size_m
    obj = np.asarray(obj, np.float64).reshape(-1, 3)
    return np.stack([(obj[:, 0] - w / 2), -(obj[:, 1] - h / 2), -obj[:, 2]], axis=1) / unit_m


def detect_board(image: np.ndarray, spec: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners of one image: (N, 3) board points (metres) and (N, 2) pixels; N = 0 when absent."""
    import cv2

    gray = image if image.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
    board = spec.board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < 4:
        return np.zeros((0, 3)), np.zeros((0, 2))
    obj, img = board.matchImagePoints(corners, ids)
    return np.asarray(obj, np.float64).reshape(-1, 3), np.asarray(img, np.float64).reshape(-1, 2)


def detect_chessboard(image: np.ndarray, inner: tuple[int, int], square_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Inner corners of a plain chessboard (``inner`` = corners per row, per column): (N, 3) metres, (N, 2) px."""
    import cv2

    gray = image if image.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
    found, corners = cv2.findChessboardCorners(gray, inner)
    if not found:
        return np.zeros((0, 3)), np.zeros((0, 2))
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3))
    gx, gy = np.meshgrid(np.arange(inner[0]), np.arange(inner[1]))
    obj = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1) * square_m
    return obj, corners.reshape(-1, 2).astype(np.float64)


@dataclass
class ViewCalibration:
    """One view: ``world_from_camera`` (4x4), RMS reprojection error (px), number of board corners used."""

    name: str
    world_from_camera: np.ndarray
    error_px: float
    corners: int


@dataclass
class CalibrationResult:
    """``K`` (3x3), ``dist`` (5,) OpenCV distortion, image size, accepted views, refused views (one line each)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    intrinsics_error_px: float
    views: list[ViewCalibration]
    refused: list[str] = field(default_factory=list)
    board: BoardSpec | None = None
    unit_m: float = 1.0

    def to_json(self) -> dict:
        """The cameras JSON that ``capture import --cameras`` reads."""
        return {
            "format": "neural-assembler-cameras", "unit_m": self.unit_m,
            "board": asdict(self.board) if self.board else None,
            "intrinsics_error_px": self.intrinsics_error_px, "dist": self.dist.tolist(),
            "cameras": [{"image": v.name, "width": self.width, "height": self.height, "K": self.K.tolist(),
                         "dist": self.dist.tolist(), "world_from_camera": v.world_from_camera.tolist(),
                         "reprojection_error_px": v.error_px, "corners": v.corners} for v in self.views],
            "refused": self.refused,
        }


def calibrate_intrinsics(detections: Sequence[tuple[np.ndarray, np.ndarray]], size: tuple[int, int], *,
                         distortion: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """K (3x3), dist (5,) and RMS error (px) from per-image (board points, pixels). ``size`` = (W, H)."""
    import cv2

    use = [(o, p) for o, p in detections if len(o) >= MIN_CORNERS]
    if len(use) < 3:
        raise CalibrationError(f"intrinsics: need the board in at least 3 images, found it in {len(use)}")
    flags = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
    if not distortion:
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2
    rms, K, dist, _, _ = cv2.calibrateCamera(
        [o.astype(np.float32) for o, _ in use], [p.astype(np.float32) for _, p in use], size, None, None, flags=flags)
    return np.asarray(K, np.float64), np.asarray(dist, np.float64).reshape(-1)[:5], float(rms)


def view_pose(name: str, obj_m: np.ndarray, pix: np.ndarray, K: np.ndarray, dist: np.ndarray, spec: BoardSpec,
              unit_m: float, *, max_error_px: float = MAX_ERROR_PX) -> ViewCalibration:
    """Pose of one view from its ChArUco corners; :class:`CalibrationError` when the board is missing
    or the reprojection error exceeds ``max_error_px``."""
    import cv2

    if len(obj_m) < MIN_CORNERS:
        raise CalibrationError(f"{name}: no ChArUco board found ({len(obj_m)} corners, need {MIN_CORNERS})")
    world = board_points_to_world(obj_m, spec, unit_m)
    ok, rvec, tvec = cv2.solvePnP(world, pix, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError(f"{name}: solvePnP failed on {len(world)} corners")
    rvec, tvec = cv2.solvePnPRefineLM(world, pix, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(world, rvec, tvec, K, dist)
    err = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pix) ** 2, axis=1))))
    if err > max_error_px:
        raise CalibrationError(f"{name}: reprojection error {err:.2f} px exceeds {max_error_px:g} px; "
                               "retake the photo with the whole board sharp and flat")
    R, _ = cv2.Rodrigues(rvec)
    cfw = np.eye(4)
    cfw[:3, :3], cfw[:3, 3] = R, tvec.reshape(3)
    wfc = np.linalg.inv(cfw)
    if wfc[2, 3] <= 0:
        raise CalibrationError(f"{name}: camera found below the board; is the board upside down?")
    return ViewCalibration(name, wfc, err, int(len(world)))


def calibrate(photos: Sequence[tuple[str, np.ndarray]], spec: BoardSpec, unit_m: float, *,
              intrinsics_photos: Sequence[tuple[str, np.ndarray]] | None = None, K: np.ndarray | None = None,
              dist: np.ndarray | None = None, distortion: bool = True,
              max_error_px: float = MAX_ERROR_PX) -> CalibrationResult:
    """Calibrate a capture: intrinsics (given ``K``, or from ``intrinsics_photos``, else from ``photos``),
    then each photo's pose from the board on the ground. Views that fail are listed in ``refused``."""
    if not (unit_m > 0 and math.isfinite(unit_m)):
        raise CalibrationError(f"unit_m: must be a positive number of metres per world unit, got {unit_m}")
    if not photos:
        raise CalibrationError("photos: no photos to calibrate")
    sizes = {(img.shape[1], img.shape[0]) for _, img in photos}
    if len(sizes) != 1:
        raise CalibrationError(f"photos: all photos must have one size (one camera), got {sorted(sizes)}")
    size = sizes.pop()
    dets = {name: detect_board(img, spec) for name, img in photos}
    rms = float("nan")
    if K is None:
        src = [detect_board(img, spec) for _, img in intrinsics_photos] if intrinsics_photos else list(dets.values())
        K, dist, rms = calibrate_intrinsics(src, size, distortion=distortion)
    dist = np.zeros(5) if dist is None else np.asarray(dist, np.float64).reshape(-1)
    views, refused = [], []
    for name, _ in photos:
        try:
            views.append(view_pose(name, *dets[name], K, dist, spec, unit_m, max_error_px=max_error_px))
        except CalibrationError as e:
            refused.append(str(e))
    return CalibrationResult(np.asarray(K, float), dist, size[0], size[1], rms, views, refused, spec, unit_m)


#: millimetres per world unit of the bundled libraries with a real size (LEGO: stud pitch)
UNIT_MM = {"lego": 8.0}


def calibrate_folder(photos_dir, spec: BoardSpec, *, library: str = "lego", unit_mm: float | None = None,
                     intrinsics=None, chessboard: tuple[int, int] | None = None, distortion: bool = True,
                     max_error_px: float = MAX_ERROR_PX) -> CalibrationResult:
    """:func:`calibrate` on the photos of a folder (undecodable files are refused, one line each).

    ``unit_mm`` defaults to the library's real unit (:data:`UNIT_MM`); ``intrinsics`` is an optional
    folder of board photos, of a plain chessboard with ``chessboard`` inner corners when given.
    """
    from pathlib import Path

    from .capture import find_photos, load_photo

    unit_mm = unit_mm if unit_mm is not None else UNIT_MM.get(library)
    if unit_mm is None:
        raise CalibrationError(f"unit_mm: library {library!r} has no real size; give --unit-mm "
                               "(millimetres per world unit, e.g. the edge of the smallest cube)")

    def load(folder) -> tuple[list, list]:
        folder = Path(folder)
        if not folder.is_dir():
            raise CalibrationError(f"{folder}: not a folder of photos")
        good, bad = [], []
        for p in find_photos(folder):
            try:
                good.append((p.name, load_photo(p)))
            except ValueError as e:
                bad.append(f"{p}: {e}")
        return good, bad

    photos, refused = load(photos_dir)
    K = dist = None
    if intrinsics is not None:
        extra, bad = load(intrinsics)
        refused += bad
        if chessboard is not None:
            dets = [detect_chessboard(img, chessboard, spec.square_m) for _, img in extra]
        else:
            dets = [detect_board(img, spec) for _, img in extra]
        sizes = {(img.shape[1], img.shape[0]) for _, img in extra}
        if len(sizes) != 1:
            raise CalibrationError(f"{intrinsics}: intrinsics photos must all have one size, got {sorted(sizes)}")
        K, dist, _ = calibrate_intrinsics(dets, sizes.pop(), distortion=distortion)
    res = calibrate(photos, spec, unit_mm / 1000.0, K=K, dist=dist, distortion=distortion, max_error_px=max_error_px)
    res.refused = refused + res.refused
    return res
