"""Config sections of the vision layer: the camera, the marker, the detector and pose solver."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2

from autoland.config import FRACTION, NON_NEGATIVE, POSITIVE

PoseSolver = Literal["epnp", "ippe_square"]
CornerRefinement = Literal["none", "subpix", "contour", "apriltag", "contour_subpix"]

@dataclass(frozen=True)
class CameraParams:
    """The bottom camera: pinhole intrinsics of the 640x360 stream, distortion and mounting."""

    width_px: int = field(metadata={"min": 1})
    height_px: int = field(metadata={"min": 1})
    fx_px: float = field(metadata={**POSITIVE, "max": 100000})
    fy_px: float = field(metadata={**POSITIVE, "max": 100000})
    cx_px: float = field(metadata={"min": -10000, "max": 10000})
    cy_px: float = field(metadata={"min": -10000, "max": 10000})
    # OpenCV order (k1, k2, p1, p2, k3).
    distortion: tuple[float, float, float, float, float] = field(metadata={"min": -1000, "max": 1000})
    # Optional OpenCV FileStorage or ROS camera_info file; when set it replaces the numbers above.
    calibration_file: str | None
    # Camera optical centre in the body frame (FLU), metres.
    mount_offset_body_m: tuple[float, float, float] = field(metadata={"min": -1, "max": 1})
    # Small correction (roll, pitch, yaw in rad about body axes) on top of the nominal
    # down-looking mounting with image-up towards the nose.
    mount_correction_rpy_rad: tuple[float, float, float] = field(metadata={"min": -3.1416, "max": 3.1416})


def aruco_dictionary_names() -> tuple[str, ...]:
    """The predefined dictionaries this OpenCV build knows (DICT_4X4_50 ... DICT_ARUCO_ORIGINAL)."""
    return tuple(sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int)))


@dataclass(frozen=True)
class MarkerParams:
    """The landing marker; its centre is the origin of the ground frame."""

    dictionary: str
    id: int = field(metadata=NON_NEGATIVE)
    size_m: float = field(metadata={**POSITIVE, "max": 100})

    def validate(self) -> str | None:
        if self.dictionary not in aruco_dictionary_names():
            return f"dictionary: unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_ARUCO_ORIGINAL, DICT_4X4_50)"
        count = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if self.id >= count:
            return f"id: {self.dictionary} has ids 0..{count - 1}, got {self.id}"
        return None


@dataclass(frozen=True)
class VisionParams:
    """Detector and pose solver choices (see docs/vision.md for the measurements behind them)."""

    pose_solver: PoseSolver
    corner_refinement: CornerRefinement
    min_marker_distance_rate: float = field(metadata={**NON_NEGATIVE, "max": 1})
    # cv2.aruco.DetectorParameters, same names in snake case (docs/vision.md: how each was chosen).
    adaptive_thresh_win_size_min: int = field(metadata={"min": 3})
    adaptive_thresh_win_size_max: int = field(metadata={"min": 3})
    adaptive_thresh_win_size_step: int = field(metadata={"min": 1})
    adaptive_thresh_constant: float = field(metadata={"min": -255, "max": 255})
    min_marker_perimeter_rate: float = field(metadata={**POSITIVE, "max": 4})
    polygonal_approx_accuracy_rate: float = field(metadata={**POSITIVE, "max": 1})
    error_correction_rate: float = field(metadata=FRACTION)
    corner_refinement_win_size: int = field(metadata={"min": 1})
    corner_refinement_max_iterations: int = field(metadata={"min": 1})
    corner_refinement_min_accuracy: float = field(metadata={**POSITIVE, "max": 100})
    # contour_subpix: cornerSubPix only on markers whose cells are at least this wide (pixels).
    subpix_min_cell_px: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    # Pick the planar pose solution whose tilt agrees with navdata roll/pitch.
    use_attitude_hint: bool
    # ...but only when the other solution agrees better by this much (below it both are the same pose).
    attitude_hint_margin_rad: float = field(metadata={**NON_NEGATIVE, "max": 3.1416})
    # Where the rotation behind the position comes from: "pnp" the solver's (the paper's eqs.
    # 13-16), "imu" navdata roll/pitch with the solver's yaw (when a hint is given).
    position_tilt: Literal["pnp", "imu"]
    # A fix whose corners reproject worse than this is discarded (a bad detection, not a pose).
    max_reprojection_error_px: float = field(metadata={**POSITIVE, "max": 1000})

    def validate(self) -> str | None:
        if self.adaptive_thresh_win_size_max < self.adaptive_thresh_win_size_min:
            return (
                "adaptive_thresh_win_size_max: must be >= adaptive_thresh_win_size_min "
                f"({self.adaptive_thresh_win_size_min}), got {self.adaptive_thresh_win_size_max}"
            )
        return None
