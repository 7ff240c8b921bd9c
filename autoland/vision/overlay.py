"""What vision saw in a frame, drawn on it: every marker's outline, the landing marker's corners,
id and the axes of the ground frame G from its fix. Pure: arrays in, a BGR image out."""

from __future__ import annotations

import cv2
import numpy as np

from autoland.frames import ground_from_body
from autoland.types import MarkerFix
from autoland.vision.camera import CameraModel
from autoland.vision.detector import Detection

# BGR
_OTHER = (160, 160, 160)
_LANDING = (0, 200, 255)
_CORNER = (0, 0, 255)
_AXES = ((0, 0, 255), (0, 200, 0), (255, 80, 0))  # x_G red, y_G green, z_G blue
_TEXT = (255, 255, 255)


def ground_axes_px(fix: MarkerFix, camera: CameraModel, length_m: float) -> np.ndarray | None:
    """Pixels (4, 2) of G's origin and of its x, y, z axis ends `length_m` long, seen from the fix's
    camera pose (R_GC = R_GB R_BC, camera centre in G); None when one lies behind the camera."""
    r_gc = ground_from_body(fix.roll_rad, fix.pitch_rad, fix.yaw_rad) @ camera.body_from_camera
    points_g = np.array([[0.0, 0.0, 0.0], [length_m, 0.0, 0.0], [0.0, length_m, 0.0], [0.0, 0.0, length_m]])
    points_c = (points_g - np.asarray(fix.camera_position_g_m, dtype=np.float64)) @ r_gc  # R_CG (p - c), row-wise
    if np.any(points_c[:, 2] <= 1e-3):
        return None
    return camera.project(points_c)


def draw_vision_overlay(gray: np.ndarray, camera: CameraModel, marker_size_m: float, landing_id: int,
                        detections: list[Detection], fix: MarkerFix | None, caption: str = "") -> np.ndarray:
    """`gray` as BGR with the detections, the landing marker's fix (axes, height) and a caption.
    `camera` must be scaled to the frame's size."""
    image = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    for detection in detections:
        corners = np.round(detection.corners_px).astype(np.int32)
        mine = detection.id == landing_id
        cv2.polylines(image, [corners.reshape(-1, 1, 2)], True, _LANDING if mine else _OTHER, 1, cv2.LINE_AA)
        if mine:
            for corner in corners:
                cv2.circle(image, (int(corner[0]), int(corner[1])), 3, _CORNER, 1, cv2.LINE_AA)
        below = (int(corners[:, 0].min()), int(corners[:, 1].max()) + 14)  # under the marker's outline
        cv2.putText(image, f"id {detection.id}", below, cv2.FONT_HERSHEY_SIMPLEX, 0.45, _LANDING if mine else _OTHER,
                    1, cv2.LINE_AA)
    lines = [caption] if caption else []
    if fix is not None:
        axes = ground_axes_px(fix, camera, marker_size_m / 2.0)
        if axes is not None and np.all(np.isfinite(axes)) and np.all(np.abs(axes) < 1e5):
            origin = tuple(int(v) for v in np.round(axes[0]))
            for end, colour in zip(axes[1:], _AXES, strict=True):
                cv2.line(image, origin, tuple(int(v) for v in np.round(end)), colour, 2, cv2.LINE_AA)
        x, y, z = (float(v) for v in fix.camera_position_g_m)
        lines.append(f"camera x {x:+.3f} y {y:+.3f} z {z:.3f} m  yaw {np.degrees(fix.yaw_rad):+.1f} deg  "
                     f"reproj {fix.reprojection_error_px:.2f} px")
    for row, text in enumerate(lines):
        cv2.putText(image, text, (6, 16 + 16 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, text, (6, 16 + 16 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _TEXT, 1, cv2.LINE_AA)
    return image
