"""One gray frame in, at most one MarkerFix out: detector + pose, with counters. Pure (no clock)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autoland.types import MarkerFix
from autoland.vision.camera import CameraModel
from autoland.vision.detector import MarkerDetector
from autoland.vision.pose import PoseError, PoseEstimator

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


@dataclass
class VisionCounters:
    frames: int = 0
    detections: int = 0  # frames in which the configured marker was found
    fixes: int = 0
    rejected_reprojection: int = 0  # found, but the corners fit no pose (a false quad)
    pose_failures: int = 0
    flips_avoided: int = 0
    other_ids_ignored: int = 0
    rescaled_frames: int = 0  # frames whose size differs from the calibration's


class VisionPipeline:
    """Marker detection and pose for the bottom camera, configured by `config` (AutolandConfig)."""

    def __init__(self, config: AutolandConfig, camera: CameraModel | None = None):
        self.camera = camera if camera is not None else CameraModel.from_params(config.camera)
        self.marker = config.marker
        self.vision = config.vision
        self.detector = MarkerDetector(config.marker, config.vision)
        self._pose_by_size: dict[tuple[int, int], PoseEstimator] = {}
        self.counters = VisionCounters()
        self.last_reprojection_error_px: float | None = None

    def pose_estimator(self, width_px: int, height_px: int) -> PoseEstimator:
        """The pose solver for frames of this size (intrinsics scaled if the calibration's differs)."""
        key = (width_px, height_px)
        if key not in self._pose_by_size:
            if len(self._pose_by_size) > 8:  # bounded: a stream changes size rarely
                self._pose_by_size.clear()
            self._pose_by_size[key] = PoseEstimator(self.camera.scaled_to(*key), self.marker, self.vision)
        return self._pose_by_size[key]

    def _count_frame(self, width_px: int, height_px: int) -> None:
        self.counters.frames += 1
        if (width_px, height_px) != (self.camera.width_px, self.camera.height_px):
            self.counters.rescaled_frames += 1

    def skip_marker_free(self, width_px: int, height_px: int) -> None:
        """A frame its maker knows holds no marker (the simulator's floor alone): counted as `process`
        counts a frame without detections, its pixels never made nor looked at."""
        self._count_frame(width_px, height_px)
        self.detector.frames += 1

    def process(
        self, gray: np.ndarray, t_capture_s: float, attitude_hint: tuple[float, float] | None = None
    ) -> MarkerFix | None:
        """The marker's fix in this frame, or None when it is not (reliably) seen."""
        c = self.counters
        height, width = gray.shape[:2]
        self._count_frame(width, height)
        ignored_before = self.detector.other_ids_ignored
        detections = self.detector.detect(gray)
        c.other_ids_ignored += self.detector.other_ids_ignored - ignored_before
        if not detections:
            return None
        c.detections += 1
        estimator = self.pose_estimator(width, height)
        for detection in detections:  # largest first; a smaller one only if the larger fits no pose
            try:
                fix = estimator.estimate(detection, t_capture_s, attitude_hint)
            except PoseError:
                c.pose_failures += 1
                continue
            self.last_reprojection_error_px = fix.reprojection_error_px
            if fix.reprojection_error_px > self.vision.max_reprojection_error_px:
                c.rejected_reprojection += 1
                continue
            c.fixes += 1
            c.flips_avoided += int(fix.flip_avoided)
            return fix
        return None
