"""The vision benchmark on real photographs: markers, corners and ChArUco tilt against gold.

The photos (tests/data/photos, README there: origin, commit, licence) were taken by other
projects with real cameras. Each is used clean and degraded the way a descending drone's bottom
camera degrades a frame: Gaussian (defocus) blur, motion blur, low light (less signal, sensor
noise, a gamma), a lower resolution. On each, autoland's detector (the config's `vision:`) is set
beside OpenCV's default `DetectorParameters` with the same dictionary.

Gold:

- **markers**: the ids OpenCV's default detector finds on the clean photo; their corners refined
  with `cv2.cornerSubPix` on the clean photo (window half-size a third of the marker's cell, at
  most 5 px, to convergence). Degradations keep positions (centred kernels) or scale them
  (resolution: x' + 0.5 = s (x + 0.5)).
- **ChArUco tilt**: the board's pose from its chessboard corners (CharucoDetector, then solvePnP
  with the tutorial's calibration: 16-24 corners, 0.14-0.23 px RMS). Each detected marker is posed
  alone (IPPE on its four corners, no attitude hint) and its normal compared with the board's; a
  wrong planar solution is one whose other solution is nearer the board's normal.

Pure measurement; the CLI only formats. Seeded (the low-light noise); only timings vary.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from autoland.vision.camera import CameraModel, load_calibration
from autoland.vision.detector import MarkerDetector, module_size_px
from autoland.vision.params import MarkerParams
from autoland.vision.pose import PoseError, PoseEstimator

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

PHOTO_DIR = Path(__file__).resolve().parents[2] / "tests" / "data" / "photos"
# A detection of a gold id counts as found when its corners are within this of the gold.
MATCH_PX = 4.0
ACCEPT_CORNER_PX = 0.5
# The sub-pixel gold is trusted on markers with cells at least this wide: below ~4 px the window
# reaches the code's bits (on the ChArUco photos sub-pixel corners tilt the pose 3.3 deg, edge-fit
# ones 1.4 deg, against the board's own pose), so there corners are compared but not held to 0.5 px.
GOLD_MIN_CELL_PX = 5.0
ACCEPT_TILT_MEDIAN_DEG = 1.5
ACCEPT_WRONG_SOLUTION = 0.05


@dataclass(frozen=True)
class Photo:
    file: str
    dictionary: str
    charuco: bool = False  # the OpenCV tutorial's 5x7 ChArUco board (40 mm squares, 20 mm markers)
    calibration: str | None = None


PHOTOS: tuple[Photo, ...] = (
    Photo("singlemarkersoriginal.jpg", "DICT_6X6_250"),
    Photo("403.jpg", "DICT_5X5_1000"),
    Photo("tag_245-246_d7_14cm_gray.png", "DICT_5X5_1000"),
    Photo("img_00.jpg", "DICT_6X6_250", True, "tutorial_camera_charuco.yml"),
    Photo("img_01.jpg", "DICT_6X6_250", True, "tutorial_camera_charuco.yml"),
    Photo("img_02.jpg", "DICT_6X6_250", True, "tutorial_camera_charuco.yml"),
    Photo("img_03.jpg", "DICT_6X6_250", True, "tutorial_camera_charuco.yml"),
    Photo("chocclusion_original.jpg", "DICT_6X6_250", True, "tutorial_camera_charuco.yml"),
)
CHARUCO_SQUARES = (5, 7)
CHARUCO_SQUARE_M = 0.04
CHARUCO_MARKER_M = 0.02


@dataclass(frozen=True)
class Degradation:
    name: str
    blur_sigma_px: float = 0.0
    motion_px: int = 0  # horizontal box kernel length
    light_gain: float = 1.0  # scene brightness multiplier before the sensor
    noise_std: float = 0.0  # gray levels, after the gain
    scale: float = 1.0  # resolution


DEGRADATIONS: tuple[Degradation, ...] = (
    Degradation("clean"),
    Degradation("blur 1.5", blur_sigma_px=1.5),
    Degradation("blur 3.5", blur_sigma_px=3.5),
    Degradation("motion 7 px", motion_px=7),
    Degradation("motion 15 px", motion_px=15),
    Degradation("low light", light_gain=0.2, noise_std=2.0),
    Degradation("half size", scale=0.5),
    Degradation("blur 2 + dark + half", blur_sigma_px=2.0, light_gain=0.3, noise_std=2.0, scale=0.5),
)


def degrade(gray: np.ndarray, d: Degradation, rng: np.random.Generator) -> np.ndarray:
    """The photo as a worse camera would have taken it (uint8 in, uint8 out)."""
    image: np.ndarray = gray.astype(np.float32)
    if d.blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), d.blur_sigma_px)
    if d.motion_px > 1:
        kernel = np.full((1, d.motion_px), 1.0 / d.motion_px, np.float32)
        image = cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)
    if d.light_gain != 1.0 or d.noise_std > 0:
        # Linear light scaled, sensor noise added, then the camera's gamma lifts the shadows back.
        linear = (image / 255.0) ** 2.2 * d.light_gain
        linear = linear * 255.0 + rng.standard_normal(image.shape).astype(np.float32) * d.noise_std
        image = 255.0 * (np.clip(linear, 0.0, 255.0) / 255.0) ** (1.0 / 2.2)
    if d.scale != 1.0:
        h, w = image.shape
        image = cv2.resize(image, (round(w * d.scale), round(h * d.scale)), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _scaled(corners: np.ndarray, scale: float) -> np.ndarray:
    return (corners + 0.5) * scale - 0.5


def _dictionary(name: str):
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def gold_markers(gray: np.ndarray, dictionary: str) -> dict[int, np.ndarray]:
    """id -> (4, 2) gold corners: OpenCV's default detector, then cornerSubPix with a careful window."""
    dict_ = _dictionary(dictionary)
    corners, ids, _ = cv2.aruco.ArucoDetector(dict_, cv2.aruco.DetectorParameters()).detectMarkers(gray)
    gold: dict[int, np.ndarray] = {}
    if ids is None:
        return gold
    cells = dict_.markerSize + 2
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-4)
    for c, marker_id in zip(corners, ids.ravel(), strict=True):
        quad = np.asarray(c, np.float32).reshape(4, 2)
        side = float(np.mean(np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1)))
        half = int(max(1, min(5, round(side / cells / 3.0))))
        refined = cv2.cornerSubPix(gray, quad.reshape(-1, 1, 2).copy(), (half, half), (-1, -1), criteria)
        gold[int(marker_id)] = refined.reshape(4, 2).astype(np.float64)
    return gold


def _charuco_pose(photo: Photo, gray: np.ndarray, photo_dir: Path):
    """(board, rvec, tvec, calibration) of the ChArUco board from its chessboard corners, or None."""
    calibration = load_calibration(photo_dir / str(photo.calibration), image_size=(gray.shape[1], gray.shape[0]))
    board = cv2.aruco.CharucoBoard(CHARUCO_SQUARES, CHARUCO_SQUARE_M, CHARUCO_MARKER_M, _dictionary(photo.dictionary))
    charuco_corners, charuco_ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if charuco_ids is None or len(charuco_ids) < 6:
        return None
    obj, img = board.matchImagePoints(list(charuco_corners), np.asarray(charuco_ids))
    ok, rvec, tvec = cv2.solvePnP(obj, img, calibration.camera_matrix, calibration.distortion)
    return (board, rvec, tvec, calibration) if ok else None


def gold_board_markers(photo: Photo, gray: np.ndarray, photo_dir: Path) -> dict[int, np.ndarray]:
    """id -> (4, 2): the board's markers' corners projected through the board's pose (ChArUco photos)."""
    pose = _charuco_pose(photo, gray, photo_dir)
    if pose is None:
        return {}
    board, rvec, tvec, calibration = pose
    seen = gold_markers(gray, photo.dictionary)  # only markers OpenCV's default finds count as gold
    gold = {}
    for marker_id, object_corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints(), strict=True):
        if int(marker_id) not in seen:
            continue
        px, _ = cv2.projectPoints(np.asarray(object_corners, np.float64), rvec, tvec,
                                  calibration.camera_matrix, calibration.distortion)
        gold[int(marker_id)] = px.reshape(4, 2)
    return gold


def _detect(detector: cv2.aruco.ArucoDetector, gray: np.ndarray) -> list[tuple[int, np.ndarray]]:
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return []
    return [(int(i), np.asarray(c, np.float64).reshape(4, 2)) for c, i in zip(corners, ids.ravel(), strict=True)]


def _detectors(config: AutolandConfig, dictionary: str) -> dict[str, Callable[[np.ndarray], list]]:
    """name -> gray -> [(id, corners)]: OpenCV's defaults, and autoland's MarkerDetector."""
    opencv = cv2.aruco.ArucoDetector(_dictionary(dictionary), cv2.aruco.DetectorParameters())
    ours = MarkerDetector(MarkerParams(dictionary=dictionary, id=0, size_m=1.0), config.vision)
    return {
        "opencv": lambda gray: _detect(opencv, gray),
        "autoland": lambda gray: [(d.id, d.corners_px) for d in ours.detect_all(gray)],
    }


def _board_normal_and_camera(photo: Photo, gray: np.ndarray, photo_dir: Path):
    pose = _charuco_pose(photo, gray, photo_dir)
    if pose is None:
        return None, None
    _board, rvec, _tvec, calibration = pose
    r_cb, _ = cv2.Rodrigues(rvec)
    # The board's object frame has z into the board; a marker's (IPPE) z points out of it.
    return -r_cb[:, 2], calibration


def _tilt_errors(
    config: AutolandConfig, photo: Photo, gray: np.ndarray, detections, photo_dir: Path
) -> list[tuple[float, bool]]:
    """(tilt error rad of the solver's choice, wrong planar solution) per detected marker."""
    normal, calibration = _board_normal_and_camera(photo, gray, photo_dir)
    if normal is None or calibration is None:
        return []
    camera = CameraModel.from_params(config.camera).with_calibration(calibration)
    marker = MarkerParams(dictionary=photo.dictionary, id=0, size_m=CHARUCO_MARKER_M)
    estimator = PoseEstimator(camera, marker, config.vision)
    out = []
    for _marker_id, corners in detections:
        try:
            candidates = estimator.candidates(corners)
        except PoseError:
            continue
        tilts = []
        for candidate in candidates:
            r_cg, _ = cv2.Rodrigues(candidate.rvec)
            tilts.append(math.acos(max(-1.0, min(1.0, float(r_cg[:, 2] @ normal)))))
        out.append((tilts[0], len(tilts) > 1 and tilts[1] < tilts[0]))
    return out


def run_photo_bench(config: AutolandConfig, photo_dir: Path = PHOTO_DIR, seed: int = 0,
                    photos: tuple[Photo, ...] = PHOTOS,
                    degradations: tuple[Degradation, ...] = DEGRADATIONS) -> dict:
    """Per degradation and detector: markers found, false ones, corner error; ChArUco tilt."""
    rng = np.random.default_rng(seed)
    rows: dict[tuple[str, str], dict] = {}
    tilt: dict[str, list[tuple[float, bool]]] = {"opencv": [], "autoland": []}
    for photo in photos:
        clean = cv2.imread(str(photo_dir / photo.file), cv2.IMREAD_GRAYSCALE)
        if clean is None:
            raise FileNotFoundError(photo_dir / photo.file)
        gold = gold_markers(clean, photo.dictionary)
        detectors = _detectors(config, photo.dictionary)
        for degradation in degradations:
            image = degrade(clean, degradation, rng)
            for name, detector in detectors.items():
                row = rows.setdefault(
                    (degradation.name, name),
                    {"gold": 0, "found": 0, "false": 0, "corner_errors_px": [], "large_errors_px": [], "ms": []},
                )
                t0 = time.perf_counter()
                found = detector(image)
                row["ms"].append((time.perf_counter() - t0) * 1000.0)
                row["gold"] += len(gold)
                matched = set()
                for marker_id, corners in found:
                    reference = gold.get(marker_id)
                    if reference is None or marker_id in matched:
                        row["false"] += 1
                        continue
                    errors = np.linalg.norm(corners - _scaled(reference, degradation.scale), axis=1)
                    if float(errors.max()) > MATCH_PX * max(1.0, degradation.scale):
                        row["false"] += 1
                        continue
                    matched.add(marker_id)
                    row["found"] += 1
                    row["corner_errors_px"].extend((errors / degradation.scale).tolist())
                    if module_size_px(reference, _dictionary(photo.dictionary).markerSize) >= GOLD_MIN_CELL_PX:
                        row["large_errors_px"].extend((errors / degradation.scale).tolist())
                if photo.charuco and degradation.name == "clean":
                    tilt[name].extend(_tilt_errors(config, photo, image, found, photo_dir))
    table = []
    for (degradation_name, detector_name), row in rows.items():
        errors = np.asarray(row["corner_errors_px"])
        large = np.asarray(row["large_errors_px"])
        table.append({
            "degradation": degradation_name,
            "detector": detector_name,
            "gold": row["gold"],
            "found": row["found"],
            "false": row["false"],
            "corner_median_px": float(np.median(errors)) if errors.size else None,
            "corner_p95_px": float(np.percentile(errors, 95)) if errors.size else None,
            "large_corners": int(large.size),
            "large_corner_p95_px": float(np.percentile(large, 95)) if large.size else None,
            "detect_ms": float(np.median(row["ms"])),
        })
    charuco = {}
    for name, values in tilt.items():
        errors_deg = [math.degrees(e) for e, _ in values]
        charuco[name] = {
            "markers": len(values),
            "tilt_median_deg": float(np.median(errors_deg)) if values else None,
            "wrong_solutions": sum(1 for _, wrong in values if wrong),
        }
    return {"rows": table, "charuco": charuco, "photos": [p.file for p in photos]}


def photo_acceptance(result: dict) -> dict:
    """The targets: >= OpenCV's markers under every degradation, corners, ChArUco tilt and flips."""
    by = {(r["degradation"], r["detector"]): r for r in result["rows"]}
    markers_ok = all(
        by[(d, "autoland")]["found"] >= by[(d, "opencv")]["found"] for d, det in by if det == "opencv"
    )
    clean = by.get(("clean", "autoland"))
    corners_ok = bool(
        clean and clean["large_corner_p95_px"] is not None and clean["large_corner_p95_px"] <= ACCEPT_CORNER_PX
    )
    ours = result["charuco"]["autoland"]
    tilt_ok = ours["markers"] > 0 and ours["tilt_median_deg"] <= ACCEPT_TILT_MEDIAN_DEG
    wrong_ok = ours["markers"] > 0 and ours["wrong_solutions"] <= ACCEPT_WRONG_SOLUTION * ours["markers"]
    return {"markers_vs_opencv": markers_ok, "corners_within_0_5_px": corners_ok,
            "charuco_tilt": tilt_ok, "charuco_wrong_solutions": wrong_ok,
            "passed": markers_ok and corners_ok and tilt_ok and wrong_ok}


def photo_markdown(result: dict) -> str:
    lines = [
        f"Real photos ({len(result['photos'])}: {', '.join(result['photos'])}); markers found of the gold / "
        "false / corner error vs gold (median, p95 px, at the photo's resolution; in brackets the p95 on markers "
        f"with cells >= {GOLD_MIN_CELL_PX:g} px) / detect ms.",
        "",
        "| degradation | OpenCV default | autoland |",
        "|---|---|---|",
    ]
    by = {(r["degradation"], r["detector"]): r for r in result["rows"]}

    def cell(r: dict) -> str:
        med = "–" if r["corner_median_px"] is None else f"{r['corner_median_px']:.2f}"
        p95 = "–" if r["corner_p95_px"] is None else f"{r['corner_p95_px']:.2f}"
        large = "–" if r["large_corner_p95_px"] is None else f"{r['large_corner_p95_px']:.2f}"
        return f"{r['found']}/{r['gold']} / {r['false']} / {med}, {p95} ({large}) / {r['detect_ms']:.1f}"

    for degradation in dict.fromkeys(r["degradation"] for r in result["rows"]):
        lines.append(f"| {degradation} | {cell(by[(degradation, 'opencv')])} | {cell(by[(degradation, 'autoland')])} |")
    lines += ["", "| ChArUco photos (no attitude hint) | markers | tilt error median deg | wrong planar solution |",
              "|---|---|---|---|"]
    for name, c in result["charuco"].items():
        med = "–" if c["tilt_median_deg"] is None else f"{c['tilt_median_deg']:.2f}"
        label = "OpenCV default" if name == "opencv" else "autoland"
        lines.append(f"| {label} | {c['markers']} | {med} | {c['wrong_solutions']} |")
    accept = photo_acceptance(result)
    lines += ["", "Targets: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in accept.items())]
    return "\n".join(lines) + "\n"


def with_vision(config: AutolandConfig, **changes) -> AutolandConfig:
    """The config with some `vision:` keys changed (sweeps)."""
    return dataclasses.replace(config, vision=dataclasses.replace(config.vision, **changes))
