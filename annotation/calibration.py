"""Camera calibration with OpenCV: intrinsics from board images, view poses from a ChArUco board on the ground.

The ChArUco board lying on the ground plane fixes the world frame: origin at the board centre, x along the
board's columns, y along its rows (towards the printed top edge), z up out of the board, ground at z = 0;
lengths in library units (``unit_m`` metres per world unit, e.g. LEGO: one stud pitch = 0.008 m)::

    from annotation.calibration import BoardSpec, calibrate
    spec = BoardSpec()                                   # 7 x 5 squares of 40 mm, markers 30 mm, DICT_5X5_100
    res = calibrate(photos, spec, unit_m=0.008)          # photos: list of (name, (H, W, 3) uint8)
    res.K, res.intrinsics.describe(), res.views[k].world_from_camera, res.views[k].centre_std, res.warnings

The intrinsics model is what the photos constrain (:func:`calibrate_intrinsics`). OpenCV 4.7+/5.x API
(``cv2.aruco.CharucoDetector``, ``cv2.calibrateCameraExtended``, ``cv2.solvePnP``, ``cv2.projectPoints``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from core_model.errors import InputError

MIN_CORNERS = 6
MAX_ERROR_PX = 2.0
#: squares per board side, and the largest square (metres), accepted by :class:`BoardSpec`
BOARD_SQUARES = (3, 100)
MAX_SQUARE_M = 1.0
MAX_BOARD_PX = 20_000  #: the longest side (px) :func:`draw_board` will draw
CHESSBOARD_RANGE = (3, 100)  #: inner corners per row / column of a plain chessboard (OpenCV needs 3+)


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
        lo, hi = BOARD_SQUARES
        if not all(isinstance(n, int) and lo <= n <= hi for n in (self.squares_x, self.squares_y)):
            raise CalibrationError(f"board: squares must be {lo} to {hi} per side, got {self.squares_x} x {self.squares_y}")
        if not (0 < self.marker_m < self.square_m <= MAX_SQUARE_M):
            raise CalibrationError(f"board: marker size must be positive and smaller than the square, the square "
                                   f"at most {MAX_SQUARE_M:g} m ({self.marker_m} vs {self.square_m} m)")
        import cv2

        if not (self.dictionary.startswith("DICT_") and hasattr(cv2.aruco, self.dictionary)):
            raise CalibrationError(f"board: unknown ArUco dictionary {self.dictionary!r}")
        have = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        need = self.squares_x * self.squares_y // 2  # one marker in every white square
        if need > have:
            raise CalibrationError(f"board: {self.squares_x} x {self.squares_y} squares need {need} markers, "
                                   f"dictionary {self.dictionary} has {have}")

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
    if not (math.isfinite(px_per_m) and px_per_m > 0 and max(w_m, h_m) * px_per_m + 2 * margin_px <= MAX_BOARD_PX):
        raise CalibrationError(f"board: a {w_m * 1000:g} x {h_m * 1000:g} mm board at {px_per_m:g} px/m is more than "
                               f"{MAX_BOARD_PX} px long; lower the resolution or the square size")
    size = (int(round(w_m * px_per_m)), int(round(h_m * px_per_m)))
    img = spec.board().generateImage(size, marginSize=0, borderBits=1)
    return np.pad(img, margin_px, constant_values=255)


def board_points_to_world(obj: np.ndarray, spec: BoardSpec, unit_m: float) -> np.ndarray:
    """(N, 3) board-frame points (metres, OpenCV board frame: y down the print, z into it) -> world units
    (origin at the board centre, z up, ground z = 0)."""
    w, h = spec.size_m
    obj = np.asarray(obj, np.float64).reshape(-1, 3)
    return np.stack([(obj[:, 0] - w / 2), -(obj[:, 1] - h / 2), -obj[:, 2]], axis=1) / unit_m


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2
    return image if image.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)


def detect_board(image: np.ndarray, spec: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners of one image: (N, 3) board points (metres) and (N, 2) pixels; N = 0 when absent."""
    import cv2

    gray, board = _gray(image), spec.board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < 4:
        return np.zeros((0, 3)), np.zeros((0, 2))
    obj, img = board.matchImagePoints(corners, ids)
    return np.asarray(obj, np.float64).reshape(-1, 3), np.asarray(img, np.float64).reshape(-1, 2)


def detect_chessboard(image: np.ndarray, inner: tuple[int, int], square_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Inner corners of a plain chessboard (``inner`` = corners per row, per column): (N, 3) metres, (N, 2) px."""
    import cv2

    gray = _gray(image)
    found, corners = cv2.findChessboardCorners(gray, inner)
    if not found:
        return np.zeros((0, 3)), np.zeros((0, 2))
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3))
    gx, gy = np.meshgrid(np.arange(inner[0]), np.arange(inner[1]))
    obj = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1) * square_m
    return obj, corners.reshape(-1, 2).astype(np.float64)


def _finite(x: float) -> float | None:
    """``x``, or None (JSON null) when NaN or infinite: unknown, or not constrained at all."""
    return float(x) if math.isfinite(x) else None


@dataclass
class ViewCalibration:
    """One view: ``world_from_camera`` (4x4), RMS error (px), corners used, ``centre_std`` (:func:`centre_std`)."""

    name: str
    world_from_camera: np.ndarray
    error_px: float
    corners: int
    centre_std: float = 0.0


@dataclass
class CalibrationResult:
    """``K`` (3x3), ``dist`` (5,) OpenCV distortion, image size, accepted views, refused views (one line each),
    the :class:`Intrinsics` with their uncertainty, and warnings (too uncertain, one line each with the remedy)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    intrinsics_error_px: float
    views: list[ViewCalibration]
    refused: list[str] = field(default_factory=list)
    board: BoardSpec | None = None
    unit_m: float = 1.0
    intrinsics: Intrinsics | None = None
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """The cameras JSON that ``capture import --cameras`` reads."""
        return {
            "format": "neural-assembler-cameras", "unit_m": self.unit_m,
            "board": asdict(self.board) if self.board else None,
            "intrinsics_error_px": _finite(self.intrinsics_error_px), "dist": self.dist.tolist(),
            "intrinsics_free": list(getattr(self.intrinsics, "free", ())),
            "intrinsics_std": {k: _finite(v) for k, v in getattr(self.intrinsics, "std", {}).items()},
            "cameras": [{"image": v.name, "width": self.width, "height": self.height, "K": self.K.tolist(),
                         "dist": self.dist.tolist(), "world_from_camera": v.world_from_camera.tolist(),
                         "reprojection_error_px": v.error_px, "corners": v.corners,
                         "centre_std": _finite(v.centre_std)} for v in self.views],
            "refused": self.refused, "warnings": self.warnings,
        }


PARAMS = ("fx", "fy", "cx", "cy", "k1", "k2")  #: intrinsics, in OpenCV's ``stdDeviationsIntrinsics`` order
#: a group is freed only when every free std moves the image corner less than FREE_STD_PX (_corner_shift_px)
#: and a new parameter is more than SIGNIFICANT_STD stds from its held value (the centre, fx = fy, 0)
FREE_STD_PX, SIGNIFICANT_STD = 2.0, 3.0
#: warn when the focal length's standard deviation exceeds this fraction of it, or a centre's these units
WARN_FOCAL_STD, WARN_CENTRE_STD = 0.005, 0.025
REMEDY = ("calibrate the intrinsics from more, varied photos of the board with --intrinsics DIR "
          "(10 or more, tilted 20-60 degrees from several sides and distances, the board filling the frame)")


@dataclass
class Intrinsics:
    """``K`` (3x3, px), ``dist`` (5,) k1 k2 p1 p2 k3, RMS error (px), the free parameters (``free``, of
    :data:`PARAMS`; fx = fy when "fy" is absent), their 1-sigma ``std`` (px; k1, k2 unitless), and ``held``:
    each group held fixed with the stds it would have had if freed; ``std_opencv``: OpenCV's own stds."""

    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    free: tuple[str, ...] = ()
    std: dict = field(default_factory=dict)
    held: dict = field(default_factory=dict)
    std_opencv: dict = field(default_factory=dict)

    @staticmethod
    def of(K, dist=None) -> Intrinsics:
        """``K`` itself when an :class:`Intrinsics`, else the 3x3 ``K`` and ``dist`` (up to 5) taken as exact."""
        d = np.zeros(5) if dist is None else np.asarray(dist, np.float64).reshape(-1)[:5]
        return K if isinstance(K, Intrinsics) else Intrinsics(np.asarray(K, np.float64), np.pad(d, (0, 5 - d.size)), math.nan)

    def describe(self) -> str:
        """One line: each intrinsic with its standard deviation or "fixed" (px; k1, k2 unitless), the RMS, and
        each group held fixed with the deviations it would have had (why it is held)."""
        K, d, tied = self.K, self.dist, "fy" not in self.free
        value = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "k1": d[0], "k2": d[1]}
        parts = []
        for k in PARAMS[1:] if tied else PARAMS:  # tied: f = fx = fy, reported once
            v, fmt = value["fx" if k == "fy" else k], ".4f" if k[0] == "k" else ".1f"
            sd = self.std.get("fx" if k == "fy" else k)
            parts.append(f"{'f' if tied and k == 'fy' else k} {v:{fmt}}" + (f" ± {sd:{fmt}}" if sd is not None else " fixed"))
        line = ", ".join(parts) + (f"; RMS {self.rms_px:.3f} px" if math.isfinite(self.rms_px) else "")
        return line + "".join(f"; {g} held (freed: ± {', '.join(f'{k} {v:.3g}' for k, v in sd.items())})"
                              for g, sd in self.held.items())


#: groups tried in turn on top of f alone (centre, square pixels, no distortion): name, parameters, flag cleared
_GROUPS = (("principal point", ("cx", "cy"), "CALIB_FIX_PRINCIPAL_POINT"), ("aspect ratio", ("fy",),
           "CALIB_FIX_ASPECT_RATIO"), ("k1", ("k1",), "CALIB_FIX_K1"), ("k2", ("k2",), "CALIB_FIX_K2"))


def _corner_shift_px(name: str, std: float, K: np.ndarray, size: tuple[int, int]) -> float:
    """How far (px) a change of ``std`` in parameter ``name`` moves the image corner."""
    f, r = K[0, 0], math.hypot(size[0] / 2, size[1] / 2) / K[0, 0]  # r: normalised corner radius
    return {"fx": std * r, "fy": std * r, "cx": std, "cy": std, "k1": std * r ** 3 * f, "k2": std * r ** 5 * f}[name]


def calibrate_intrinsics(detections: Sequence[tuple[np.ndarray, np.ndarray]], size: tuple[int, int], *,
                         distortion: bool = True) -> Intrinsics:
    """Intrinsics from per-image (board points, pixels), ``size`` = (W, H), with the model the views constrain.

    Starts from one focal length, the principal point at the image centre (W/2, H/2, the convention of
    ``core_model.geometry.intrinsics``), square pixels and no distortion; then frees, in turn, the principal
    point, the aspect ratio, k1 and k2 (the last two only with ``distortion``), keeping each only when the
    standard deviations of every free parameter move the image corner by less than :data:`FREE_STD_PX`
    and the new parameters differ from their held values by more than :data:`SIGNIFICANT_STD` deviations.
    Four views of one board rarely constrain the principal point (freed anyway: docs/annotation.md).
    """
    import cv2

    use = [(o.astype(np.float32), p.astype(np.float32)) for o, p in detections if len(o) >= MIN_CORNERS]
    if len(use) < 3:
        raise CalibrationError(f"intrinsics: need the board in at least 3 images, found it in {len(use)}")
    objs, pix = [o for o, _ in use], [p for _, p in use]
    try:  # a starting focal length from the board's homographies
        f0 = float(cv2.initCameraMatrix2D(objs, pix, size)[0, 0])
    except cv2.error:
        f0 = math.nan
    f0 = f0 if math.isfinite(f0) and f0 > 0 else float(max(size))
    start = Intrinsics(np.array([[f0, 0, size[0] / 2], [0, f0, size[1] / 2], [0, 0, 1]]), np.zeros(5), math.nan)

    def solve(free: tuple[str, ...], start: Intrinsics) -> Intrinsics:
        flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
        for _, params, flag in _GROUPS:
            flags |= 0 if set(params) <= set(free) else getattr(cv2, flag)
        rms, K, dist, rv, tv, cv_std, _, _ = cv2.calibrateCameraExtended(
            objs, pix, size, start.K.copy(), start.dist.copy(), flags=flags,
            criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12))
        K, dist, cv_std = np.asarray(K, np.float64), np.asarray(dist, np.float64).reshape(-1)[:5], cv_std.reshape(-1)
        cv = {k: float(cv_std[1 if k == "fx" and "fy" not in free else i]) for i, k in enumerate(PARAMS) if k in free}
        return Intrinsics(K, dist, float(rms), free, _joint_std(objs, pix, K, dist, rv, tv, free), std_opencv=cv)

    best, held = solve(("fx",), start), {}
    for group, params, _ in _GROUPS:
        if (params[0].startswith("k") and not distortion) or (group == "k2" and "k1" not in best.free):
            continue
        trial = solve(best.free + params, best)  # warm start: the model so far
        K, d, sd = trial.K, trial.dist, trial.std  # departures from the held values:
        value = {"cx": K[0, 2] - size[0] / 2, "cy": K[1, 2] - size[1] / 2, "fy": K[1, 1] - K[0, 0], "k1": d[0], "k2": d[1]}
        if (all(_corner_shift_px(k, v, K, size) < FREE_STD_PX for k, v in sd.items())
                and any(abs(value[k]) > SIGNIFICANT_STD * sd[k] for k in params)):
            best = trial
        else:
            held[group] = {k: sd[k] for k in params}
    best.held = held
    return best


def _jacobian_columns(J: np.ndarray, free: Sequence[str]) -> np.ndarray:
    """The columns of a ``cv2.projectPoints`` Jacobian for the free intrinsics (fx + fy when tied)."""
    cols = {"fx": J[:, 6] if "fy" in free else J[:, 6] + J[:, 7], "fy": J[:, 7], "cx": J[:, 8], "cy": J[:, 9],
            "k1": J[:, 10], "k2": J[:, 11]}
    return np.stack([cols[k] for k in free], 1)


def _joint_std(objs, pix, K, dist, rvecs, tvecs, free) -> dict:
    """Standard deviations of the free intrinsics: sigma^2 (J^T J)^-1 over every view's pose and the
    intrinsics, sigma^2 = residual^2 sum / (rows - parameters), OpenCV's formula; but inverted outright
    (columns scaled), where OpenCV's SVD pseudo-inverse drops the directions four views leave flat
    (measured: it reports cy ± 0.19 px where the curvature gives ± 442 px). inf where singular."""
    import cv2

    n, blocks, res = len(objs), [], []
    for i, (o, p) in enumerate(zip(objs, pix)):
        proj, J = cv2.projectPoints(o.astype(np.float64), rvecs[i], tvecs[i], K, dist)
        B = np.zeros((J.shape[0], 6 * n + len(free)))
        B[:, 6 * i:6 * i + 6], B[:, 6 * n:] = J[:, :6], _jacobian_columns(J, free)
        blocks.append(B)
        res.append(proj.reshape(-1) - p.reshape(-1).astype(np.float64))
    A, r = np.vstack(blocks), np.concatenate(res)
    scale = np.sqrt((A * A).sum(0)) + 1e-300
    M = (A / scale).T @ (A / scale)
    if not np.linalg.cond(M) < 1e15:  # singular: some parameter is not constrained at all
        return {k: math.inf for k in free}
    cov = np.linalg.inv(M) / np.outer(scale, scale)
    var = np.diag(cov)[6 * n:] * float(r @ r) / max(1, r.size - A.shape[1])
    return {k: float(math.sqrt(v)) if v >= 0 else math.inf for k, v in zip(free, var)}


def centre_std(world: np.ndarray, pix: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, intr: Intrinsics) -> float:
    """1-sigma uncertainty (world units) of the camera centre of a pose solved with ``intr`` fixed.

    Pose covariance = corner noise sigma^2 (Jp^T Jp)^-1 (sigma^2 = residual^2 sum / (2N - 6)) plus, for each
    free intrinsic with standard deviation s, s^2 a a^T, where a = -(Jp^T Jp)^-1 Jp^T Jk is how the pose
    follows that intrinsic (correlations between intrinsics ignored); mapped to the centre -R^T t.
    """
    import cv2

    proj, J = cv2.projectPoints(world, rvec, tvec, intr.K, intr.dist)
    res = proj.reshape(-1) - pix.reshape(-1)
    Jp = J[:, :6]
    N = np.linalg.inv(Jp.T @ Jp)
    cov = N * float(res @ res) / max(1, res.size - 6)
    if intr.free:
        a = -N @ (Jp.T @ _jacobian_columns(J, intr.free))  # (6, free): pose change per unit intrinsic
        cov += (a * np.array([intr.std[k] for k in intr.free]) ** 2) @ a.T
    x0, centre = np.concatenate([rvec.reshape(3), tvec.reshape(3)]), lambda x: -cv2.Rodrigues(x[:3])[0].T @ x[3:]
    G = np.stack([centre(x0 + d) - centre(x0 - d) for d in np.eye(6) * 1e-6], 1) / 2e-6  # central differences
    return float(math.sqrt(max(0.0, np.trace(G @ cov @ G.T))))


def view_pose(name: str, obj_m: np.ndarray, pix: np.ndarray, K, dist: np.ndarray | None, spec: BoardSpec,
              unit_m: float, *, max_error_px: float = MAX_ERROR_PX) -> ViewCalibration:
    """Pose of one view from its ChArUco corners (``K``: :class:`Intrinsics`, or 3x3 taken as exact with ``dist``);
    :class:`CalibrationError` when the board is missing or the reprojection error exceeds ``max_error_px``."""
    import cv2

    K, dist = (intr := Intrinsics.of(K, dist)).K, intr.dist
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
    cfw = np.eye(4)
    cfw[:3, :3], cfw[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.reshape(3)
    wfc = np.linalg.inv(cfw)
    if wfc[2, 3] <= 0:
        raise CalibrationError(f"{name}: camera found below the board; is the board upside down?")
    return ViewCalibration(name, wfc, err, int(len(world)), centre_std(world, pix, rvec, tvec, intr))


def check_options(max_error_px: float, chessboard: tuple[int, int] | None = None) -> None:
    """:class:`CalibrationError` unless ``max_error_px`` is a positive, finite number of pixels and
    ``chessboard`` (when given) two integers within :data:`CHESSBOARD_RANGE`."""
    if not (isinstance(max_error_px, (int, float)) and math.isfinite(max_error_px) and max_error_px > 0):
        raise CalibrationError(f"max_error_px: must be a positive number of pixels, got {max_error_px}")
    lo, hi = CHESSBOARD_RANGE
    if chessboard is not None and not (len(chessboard) == 2 and all(isinstance(n, int) and lo <= n <= hi
                                                                    for n in chessboard)):
        raise CalibrationError(f"chessboard: inner corners per row and per column must be {lo} to {hi}, "
                               f"got {' '.join(map(str, chessboard))}")


def calibrate(photos: Sequence[tuple[str, np.ndarray]], spec: BoardSpec, unit_m: float, *, K=None,
              dist: np.ndarray | None = None, distortion: bool = True,
              max_error_px: float = MAX_ERROR_PX) -> CalibrationResult:
    """Calibrate a capture: intrinsics (given ``K``: an :class:`Intrinsics`, or a 3x3 taken as exact with
    ``dist``; else from ``photos`` by :func:`calibrate_intrinsics`), then each photo's pose from the board
    on the ground. Views that fail are in ``refused``; too uncertain intrinsics or centres in ``warnings``."""
    check_options(max_error_px)
    if not (unit_m > 0 and math.isfinite(unit_m)):
        raise CalibrationError(f"unit_m: must be a positive number of metres per world unit, got {unit_m}")
    if not photos:
        raise CalibrationError("photos: no photos to calibrate")
    sizes = {(img.shape[1], img.shape[0]) for _, img in photos}
    if len(sizes) != 1:
        raise CalibrationError(f"photos: all photos must have one size (one camera), got {sorted(sizes)}")
    size = sizes.pop()
    dets = {name: detect_board(img, spec) for name, img in photos}
    intr = calibrate_intrinsics(list(dets.values()), size, distortion=distortion) if K is None else Intrinsics.of(K, dist)
    views, refused = [], []
    for name, _ in photos:
        try:
            views.append(view_pose(name, *dets[name], intr, None, spec, unit_m, max_error_px=max_error_px))
        except CalibrationError as e:
            refused.append(str(e))
    rel = intr.std.get("fx", 0.0) / intr.K[0, 0]
    warnings = [f"intrinsics: focal length uncertain (± {100 * rel:.2f} %); {REMEDY}"] if rel > WARN_FOCAL_STD else []
    worst = max(views, key=lambda v: v.centre_std, default=None)
    if worst is not None and worst.centre_std > WARN_CENTRE_STD:
        warnings.append(f"{worst.name}: camera centre uncertain (± {worst.centre_std:.3f} units); {REMEDY}")
    return CalibrationResult(intr.K, intr.dist, size[0], size[1], intr.rms_px, views, refused, spec, unit_m,
                             intrinsics=intr, warnings=warnings)


#: millimetres per world unit of the bundled libraries with a real size (LEGO: stud pitch)
UNIT_MM = {"lego": 8.0}


def calibrate_folder(photos_dir, spec: BoardSpec, *, library: str = "lego", unit_mm: float | None = None,
                     intrinsics=None, chessboard: tuple[int, int] | None = None, distortion: bool = True,
                     max_error_px: float = MAX_ERROR_PX) -> CalibrationResult:
    """:func:`calibrate` on the photos of a folder (undecodable files are refused, one line each). ``unit_mm``
    defaults to the library's real unit (:data:`UNIT_MM`); ``intrinsics``: an optional folder of board photos
    (of a plain chessboard with ``chessboard`` inner corners when given) for :func:`calibrate_intrinsics`."""
    from pathlib import Path

    from .capture import find_photos, load_photo

    check_options(max_error_px, chessboard)
    if chessboard is not None and intrinsics is None:
        raise CalibrationError("chessboard: a plain chessboard is for the intrinsics photos; give --intrinsics DIR")
    unit_mm = unit_mm if unit_mm is not None else UNIT_MM.get(library)
    if unit_mm is None:
        raise CalibrationError(f"unit_mm: library {library!r} has no real size; give --unit-mm "
                               "(millimetres per world unit, e.g. the edge of the smallest cube)")

    def load(folder) -> tuple[list, list]:
        if not Path(folder).is_dir():
            raise CalibrationError(f"{folder}: not a folder of photos")
        good, bad = [], []
        for p in find_photos(Path(folder)):
            try:
                good.append((p.name, load_photo(p)))
            except ValueError as e:
                bad.append(f"{p}: {e}")
        return good, bad

    photos, refused = load(photos_dir)
    K = None
    if intrinsics is not None:
        extra, bad = load(intrinsics)
        refused += bad
        dets = [detect_board(img, spec) if chessboard is None else detect_chessboard(img, chessboard, spec.square_m)
                for _, img in extra]
        sizes = {(img.shape[1], img.shape[0]) for _, img in extra}
        if len(sizes) != 1:
            raise CalibrationError(f"{intrinsics}: intrinsics photos must all have one size, got {sorted(sizes)}")
        K = calibrate_intrinsics(dets, sizes.pop(), distortion=distortion)
    res = calibrate(photos, spec, unit_mm / 1000.0, K=K, distortion=distortion, max_error_px=max_error_px)
    res.refused = refused + res.refused
    return res
