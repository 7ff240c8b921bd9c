"""ArUco marker detection on the bottom camera's gray frames (paper, section 3.2.1).

OpenCV's ArucoDetector does the paper's chain: adaptive threshold, contours, quadrilaterals,
perspective removal, Otsu bits, dictionary look-up with error correction, corner refinement.
Only the configured id is reported; every other marker of the dictionary is ignored.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np

from autoland.vision.params import MarkerParams, VisionParams

CORNER_REFINEMENT = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


@dataclass(frozen=True)
class Detection:
    id: int
    # Distorted image corners, ArUco order: the marker's top-left, top-right, bottom-right,
    # bottom-left (i.e. (-x,+y), (+x,+y), (+x,-y), (-x,-y) in the ground frame G).
    corners_px: np.ndarray  # (4, 2) float64

    @property
    def area_px2(self) -> float:
        x, y = self.corners_px[:, 0], self.corners_px[:, 1]
        return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def detector_parameters(vision: VisionParams) -> cv2.aruco.DetectorParameters:
    params = cv2.aruco.DetectorParameters()
    params.minMarkerDistanceRate = vision.min_marker_distance_rate
    params.adaptiveThreshWinSizeMin = vision.adaptive_thresh_win_size_min
    params.adaptiveThreshWinSizeMax = vision.adaptive_thresh_win_size_max
    params.adaptiveThreshWinSizeStep = vision.adaptive_thresh_win_size_step
    params.adaptiveThreshConstant = vision.adaptive_thresh_constant
    params.minMarkerPerimeterRate = vision.min_marker_perimeter_rate
    params.polygonalApproxAccuracyRate = vision.polygonal_approx_accuracy_rate
    params.errorCorrectionRate = vision.error_correction_rate
    params.cornerRefinementMethod = CORNER_REFINEMENT[vision.corner_refinement]
    params.cornerRefinementWinSize = vision.corner_refinement_win_size
    params.cornerRefinementMaxIterations = vision.corner_refinement_max_iterations
    params.cornerRefinementMinAccuracy = vision.corner_refinement_min_accuracy
    return params


class MarkerDetector:
    """Finds the landing marker (`marker.id` of `marker.dictionary`) in gray frames."""

    def __init__(self, marker: MarkerParams, vision: VisionParams):
        self.marker = marker
        self.vision = vision
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
        self._detector = cv2.aruco.ArucoDetector(dictionary, detector_parameters(vision))
        self.frames = 0
        self.detections = 0
        self.other_ids_ignored = 0
        self.other_ids_seen: Counter[int] = Counter()  # frames each other id of the dictionary was in

    def detect_all(self, gray: np.ndarray) -> list[Detection]:
        """Every marker of the dictionary (for `autoland detect`); no counters."""
        gray = _as_gray(gray)
        corners, ids, _rejected = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        return [
            Detection(int(marker_id), np.asarray(c, dtype=np.float64).reshape(4, 2))
            for c, marker_id in zip(corners, ids.ravel(), strict=True)
        ]

    def detect(self, gray: np.ndarray) -> list[Detection]:
        """The configured marker's detections, largest first (usually zero or one)."""
        found = self.detect_all(gray)
        mine = [d for d in found if d.id == self.marker.id]
        self.frames += 1
        self.detections += len(mine)
        self.other_ids_ignored += len(found) - len(mine)
        self.other_ids_seen.update({d.id for d in found if d.id != self.marker.id})
        return sorted(mine, key=lambda d: d.area_px2, reverse=True)


def _as_gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    return np.ascontiguousarray(image)
