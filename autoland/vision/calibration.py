"""Camera calibration from views of a planar board (ChArUco or chessboard). Pure: arrays in, arrays out.

The board frame K is OpenCV's: origin at the board's top-left corner as printed, x_K to the
right along the top edge, y_K down the left edge, z_K into the board (right-handed), metres. A
view is the board's corners found in one image, paired with their positions in K; Zhang's
method (cv2.calibrateCamera) turns several views into the intrinsics and a pose per view.

Refused, with one line each: fewer than `MIN_VIEWS` views, a view with too few corners or with
its corners on one line, and views that do not turn the board enough against each other (one
planar view fixes no focal length; parallel views fix none either).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from autoland.errors import AutolandError
from autoland.vision.params import aruco_dictionary_names

BoardKind = Literal["charuco", "chessboard"]
BOARD_KINDS: tuple[str, ...] = ("charuco", "chessboard")

MIN_VIEWS = 5  # chosen: 4 intrinsics + 5 distortion terms need several well-spread views
MIN_CORNERS_PER_VIEW = 6  # chosen: a homography needs 4, and a few more keep it from fitting noise
MIN_TILT_SPREAD_DEG = 10.0  # chosen: views whose board normals all lie within this cone fix no focal length
MIN_CORNER_THICKNESS_FRACTION = 0.01  # chosen: corners within 1 % of the image width (RMS) of one line are collinear


class CalibrationRefused(AutolandError, ValueError):
    """Views that cannot calibrate a camera; str() is one line saying why."""


@dataclass(frozen=True)
class BoardSpec:
    """A printed calibration board. `squares` counts squares (columns, rows), as OpenCV's CharucoBoard."""

    kind: BoardKind
    squares: tuple[int, int]
    square_size_m: float
    marker_size_m: float = 0.0  # ChArUco only: the ArUco marker inside each white square
    dictionary: str = "DICT_4X4_50"  # ChArUco only

    def validate(self) -> str | None:
        """None, or one line naming the field that is wrong (as config `sim.board` spells it)."""
        cols, rows = self.squares
        if cols < 3 or rows < 3:
            return f"squares: a board needs at least 3x3 squares, got {cols}x{rows}"
        if not (self.square_size_m > 0 and math.isfinite(self.square_size_m)):
            return f"square_size_m: must be a positive length in metres, got {self.square_size_m!r}"
        if self.kind == "charuco":
            if not (0 < self.marker_size_m < self.square_size_m):
                return (
                    f"marker_size_m: must be positive and smaller than the square ({self.square_size_m} m), "
                    f"got {self.marker_size_m!r}"
                )
            if self.dictionary not in aruco_dictionary_names():
                return f"dictionary: unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)"
            count = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
            needed = cols * rows // 2
            if needed > count:
                return (f"dictionary: {self.dictionary} has {count} markers, "
                        f"a {cols}x{rows} ChArUco board needs {needed}")
        return None

    @property
    def inner_corners(self) -> tuple[int, int]:
        """Corners where four squares meet (columns, rows): what both detectors report."""
        return self.squares[0] - 1, self.squares[1] - 1

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares[0] * self.square_size_m, self.squares[1] * self.square_size_m

    def charuco_board(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_size_m, self.marker_size_m, dictionary)

    def inner_corners_k(self) -> np.ndarray:
        """Every inner corner in K (N, 3), row by row from the top-left: OpenCV's corner ids."""
        if self.kind == "charuco":
            return np.asarray(self.charuco_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
        cols, rows = self.inner_corners
        xs, ys = np.meshgrid(np.arange(1, cols + 1), np.arange(1, rows + 1))
        return np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)]) * self.square_size_m

    def image(self, px_per_square: int, margin_squares: float = 0.5) -> np.ndarray:
        """The board as printed, uint8 (255 white), with a white margin: texel (0, 0)'s corner is K's
        origin shifted by the margin."""
        cols, rows = self.squares
        margin_px = round(margin_squares * px_per_square)
        size = (cols * px_per_square, rows * px_per_square)
        if self.kind == "charuco":
            board = self.charuco_board().generateImage(size, marginSize=0, borderBits=1)
        else:
            ys, xs = np.mgrid[0:rows, 0:cols]
            cells = np.where((xs + ys) % 2 == 0, 0, 255).astype(np.uint8)  # top-left square black
            board = cv2.resize(cells, size, interpolation=cv2.INTER_NEAREST)
        return cv2.copyMakeBorder(board, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)


_SQUARES = re.compile(r"\s*(\d{1,4})\s*[xX×]\s*(\d{1,4})\s*")


def parse_squares(text: str) -> tuple[int, int]:
    """'7x5' -> (7, 5): columns by rows of squares; ValueError with one line otherwise."""
    match = _SQUARES.fullmatch(text)
    if match is None:
        raise ValueError(f"expected COLUMNSxROWS of squares, e.g. 7x5, got {text!r}")
    cols, rows = int(match.group(1)), int(match.group(2))
    if cols < 3 or rows < 3:
        raise ValueError(f"a board needs at least 3x3 squares, got {cols}x{rows}")
    return cols, rows


# ---------------------------------------------------------------------------------------------
# Finding the board in an image


@dataclass(frozen=True)
class BoardView:
    """The board's corners found in one image."""

    image_points_px: np.ndarray  # (N, 2) float32, distorted pixels
    object_points_k: np.ndarray  # (N, 3) float32, the same corners in K
    corner_ids: np.ndarray  # (N,) int: index into BoardSpec.inner_corners_k()
    source: str = ""  # which file or frame


class BoardDetector:
    """Finds a board's inner corners in gray images (ChArUco: the markers, then the corners between them)."""

    def __init__(self, spec: BoardSpec):
        problem = spec.validate()
        if problem is not None:
            raise ValueError(problem)
        self.spec = spec
        self._corners_k = spec.inner_corners_k().astype(np.float32)
        if spec.kind == "charuco":
            self._charuco = cv2.aruco.CharucoDetector(spec.charuco_board())

    def detect(self, gray: np.ndarray, source: str = "") -> BoardView | None:
        """The corners of the board in `gray`, or None when too few of them are found."""
        if self.spec.kind == "charuco":
            corners, ids, _marker_corners, _marker_ids = self._charuco.detectBoard(gray)
            if ids is None or len(ids) < MIN_CORNERS_PER_VIEW:
                return None
            ids = ids.ravel().astype(int)
            image_points = corners.reshape(-1, 2).astype(np.float32)
        else:
            found, corners = cv2.findChessboardCornersSB(gray, self.spec.inner_corners, flags=cv2.CALIB_CB_ACCURACY)
            if not found:
                return None
            image_points = corners.reshape(-1, 2).astype(np.float32)
            ids = np.arange(len(image_points))
        return BoardView(image_points, self._corners_k[ids], ids, source)


# ---------------------------------------------------------------------------------------------
# Calibration


@dataclass(frozen=True)
class CalibrationResult:
    width_px: int
    height_px: int
    camera_matrix: np.ndarray  # 3x3 K
    distortion: np.ndarray  # (k1, k2, p1, p2, k3)
    rms_px: float  # over every corner of every view
    per_view_rms_px: tuple[float, ...]
    rotations_c_from_k: tuple[np.ndarray, ...]  # per view, Rodrigues vectors
    translations_c_m: tuple[np.ndarray, ...]  # per view, K's origin in C
    sources: tuple[str, ...] = field(default=())

    def tilt_spread_deg(self) -> float:
        return _normal_spread_deg(self.rotations_c_from_k)


def _normal_spread_deg(rvecs) -> float:
    """Largest angle between two views' board normals (z_K seen in C)."""
    normals = np.array([cv2.Rodrigues(np.asarray(r, dtype=np.float64))[0][:, 2] for r in rvecs])
    cosines = np.clip(normals @ normals.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cosines.min())))


def _check_view(view: BoardView, width_px: int) -> str | None:
    points = view.image_points_px.astype(np.float64)
    name = view.source or "a view"
    if len(points) < MIN_CORNERS_PER_VIEW:
        return f"{name}: {len(points)} board corners, need at least {MIN_CORNERS_PER_VIEW}"
    centred = points - points.mean(axis=0)
    # The smaller singular value over sqrt(N): the corners' RMS distance from their best-fit line.
    off_line_rms_px = np.linalg.svd(centred, compute_uv=False)[-1] / math.sqrt(len(points))
    if off_line_rms_px < MIN_CORNER_THICKNESS_FRACTION * width_px:
        return f"{name}: the board corners found lie on one line (degenerate view)"
    return None


def calibrate_camera(views: list[BoardView], image_size_px: tuple[int, int], fix_k3: bool = True) -> CalibrationResult:
    """Intrinsics (K, five distortion terms) from `views` of one board in images of `image_size_px` (w, h).

    `fix_k3` keeps the sixth-order radial term at 0: OpenCV's advice for lenses that are not
    fish-eyes, since views that do not reach the image corners fit it to noise (measured: 12
    renders of the default camera, k3 = 0, fit k3 = -9.9 and k2 = 0.89 where k2 is 0.052)."""
    width, height = image_size_px
    if len(views) < MIN_VIEWS:
        raise CalibrationRefused(f"too few views: {len(views)} distinct views of the board, need at least {MIN_VIEWS}")
    for view in views:
        problem = _check_view(view, width)
        if problem is not None:
            raise CalibrationRefused(problem)
    object_points = [v.object_points_k.reshape(-1, 1, 3).astype(np.float32) for v in views]
    image_points = [v.image_points_px.reshape(-1, 1, 2).astype(np.float32) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    # Before the fit: parallel views give no focal length, and calibrateCamera would fit anything to
    # them. Each view's pose through a guessed camera (focal length the image's larger side) already
    # shows the board's turn; the guess bends it, hence half the threshold, checked again after the fit.
    focal_guess = float(max(width, height))
    guess = np.array([[focal_guess, 0.0, (width - 1) / 2], [0.0, focal_guess, (height - 1) / 2], [0.0, 0.0, 1.0]])
    rvecs_guess = []
    for obj, img in zip(object_points, image_points, strict=True):
        solved, rvec, _tvec = cv2.solvePnP(obj, img, guess, None, flags=cv2.SOLVEPNP_IPPE)
        if solved:
            rvecs_guess.append(rvec)
    spread_guess = _normal_spread_deg(rvecs_guess) if len(rvecs_guess) >= 2 else math.inf
    if spread_guess < MIN_TILT_SPREAD_DEG / 2:
        raise CalibrationRefused(
            f"degenerate views: the board turns by only {spread_guess:.1f} deg across {len(views)} views "
            f"(need at least {MIN_TILT_SPREAD_DEG:.0f} deg): tilt it differently in each view"
        )
    try:
        rms, k, dist, rvecs, tvecs, _std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
            object_points, image_points, (width, height), np.eye(3), np.zeros(5),
            flags=cv2.CALIB_FIX_K3 if fix_k3 else 0, criteria=criteria
        )
    except cv2.error as exc:
        detail = " ".join(str(exc).strip().splitlines()[-1].split())
        raise CalibrationRefused(f"calibration failed: {detail}") from None
    result = CalibrationResult(
        width_px=width,
        height_px=height,
        camera_matrix=np.asarray(k, dtype=np.float64),
        distortion=np.asarray(dist, dtype=np.float64).ravel()[:5],
        rms_px=float(rms),
        per_view_rms_px=tuple(float(e) for e in np.asarray(per_view).ravel()),
        rotations_c_from_k=tuple(np.asarray(r, dtype=np.float64).ravel() for r in rvecs),
        translations_c_m=tuple(np.asarray(t, dtype=np.float64).ravel() for t in tvecs),
        sources=tuple(v.source for v in views),
    )
    spread = result.tilt_spread_deg()
    if spread < MIN_TILT_SPREAD_DEG:
        raise CalibrationRefused(
            f"degenerate views: the board turns by only {spread:.1f} deg across {len(views)} views "
            f"(need at least {MIN_TILT_SPREAD_DEG:.0f} deg): tilt it differently in each view"
        )
    if not (np.all(np.isfinite(result.camera_matrix)) and k[0, 0] > 0 and k[1, 1] > 0):
        raise CalibrationRefused("calibration failed: the fit gave no usable camera matrix")
    return result


def select_views(views: list[BoardView], max_views: int, min_shift_px: float) -> list[BoardView]:
    """Views that differ: each kept one's corners move by at least `min_shift_px` (mean) from every
    kept view's common corners. Video gives many near-identical frames; this keeps a spread."""
    kept: list[BoardView] = []
    for view in views:
        if len(kept) >= max_views:
            break
        if all(_mean_shift_px(view, other) >= min_shift_px for other in kept):
            kept.append(view)
    return kept


def _mean_shift_px(a: BoardView, b: BoardView) -> float:
    common, ia, ib = np.intersect1d(a.corner_ids, b.corner_ids, return_indices=True)
    if common.size == 0:
        return math.inf
    return float(np.linalg.norm(a.image_points_px[ia] - b.image_points_px[ib], axis=1).mean())


# ---------------------------------------------------------------------------------------------
# Files: what autoland.vision.camera.load_calibration reads (camera.calibration_file, --camera)


def write_opencv_calibration(path: str | Path, result: CalibrationResult, board: BoardSpec) -> None:
    """OpenCV FileStorage YAML, as OpenCV's calibration sample writes it."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise OSError(f"{path}: cannot open for writing")
    try:
        fs.write("image_width", result.width_px)
        fs.write("image_height", result.height_px)
        fs.write("camera_matrix", result.camera_matrix)
        fs.write("distortion_coefficients", result.distortion.reshape(1, -1))
        fs.write("avg_reprojection_error", result.rms_px)
        fs.write("per_view_reprojection_errors", np.asarray(result.per_view_rms_px, dtype=np.float64).reshape(-1, 1))
        fs.write("nr_of_frames", len(result.per_view_rms_px))
        fs.write("board", board.kind)
        fs.write("board_squares", f"{board.squares[0]}x{board.squares[1]}")
        fs.write("square_size_m", board.square_size_m)
        if board.kind == "charuco":
            fs.write("marker_size_m", board.marker_size_m)
            fs.write("dictionary", board.dictionary)
    finally:
        fs.release()


def ros_camera_info_yaml(result: CalibrationResult, camera_name: str = "ardrone_bottom") -> str:
    """ROS camera_info YAML (camera_calibration_parsers' layout), plumb_bob model."""

    def row(values) -> str:
        return "[" + ", ".join(f"{float(v):.10g}" for v in values) + "]"

    k = result.camera_matrix
    projection = np.hstack([k, np.zeros((3, 1))])
    return (
        f"image_width: {result.width_px}\n"
        f"image_height: {result.height_px}\n"
        f"camera_name: {camera_name}\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {row(k.ravel())}\n"
        "distortion_model: plumb_bob\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: {row(result.distortion)}\n"
        f"rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {row(np.eye(3).ravel())}\n"
        f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {row(projection.ravel())}\n"
    )
