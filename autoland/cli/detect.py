"""`autoland detect IMAGE...`: check a printed marker and a calibration on still images."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import TYPE_CHECKING

import click

from autoland.cli.output import UserFacingError
from autoland.config import ConfigError, build_section, section_to_dict

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

# The runtime stack (OpenCV, PyAV, the simulator, the config's sections) is imported by the
# command when it runs, so that the command line starts without it.


def _marker_params(config: AutolandConfig, marker_size: float | None, dictionary: str | None):
    from autoland.vision.params import MarkerParams

    data = section_to_dict(config.marker)
    flags = {}
    if marker_size is not None:
        data["size_m"], flags["size_m"] = marker_size, "--marker-size"
    if dictionary is not None:
        data["dictionary"], flags["dictionary"] = dictionary, "--dictionary"
        data["id"] = 0  # every id is reported; the landing id is checked below
    try:
        marker = build_section(MarkerParams, data, "marker")
        landing = dataclasses.replace(marker, id=config.marker.id)
        return landing if landing.validate() is None else marker, landing.validate() is None
    except ConfigError as exc:
        message = str(exc)
        for key, flag in flags.items():
            message = message.replace(f"marker.{key}", flag)
        raise UserFacingError(message) from None


def _read_gray(path: str):
    import cv2
    import numpy as np

    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise UserFacingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if image is None:
        raise UserFacingError(f"{path}: not a readable image")
    return image


def detect_markers(image, camera, marker, vision) -> list[dict]:
    """Every marker of the dictionary in `image`, posed as the flight would (no attitude hint)."""
    from autoland.vision.detector import MarkerDetector
    from autoland.vision.pose import PoseError, PoseEstimator

    height, width = image.shape[:2]
    camera = camera.scaled_to(width, height)
    detector = MarkerDetector(marker, vision)
    markers = []
    for detection in detector.detect_all(image):
        # Markers of other ids are posed with the same side length (one print sheet, one size).
        estimator = PoseEstimator(camera, dataclasses.replace(marker, id=detection.id), vision)
        entry = {"id": detection.id, "corners_px": [[round(float(v), 3) for v in c] for c in detection.corners_px]}
        try:
            fix = estimator.estimate(detection, 0.0, None)
        except PoseError:
            entry.update(position_m=None, yaw_deg=None, reprojection_error_px=None)
        else:
            entry.update(
                position_m=[round(float(v), 4) for v in fix.camera_position_g_m],
                yaw_deg=round(math.degrees(fix.yaw_rad), 2),
                reprojection_error_px=round(float(fix.reprojection_error_px), 4),
            )
        markers.append(entry)
    return markers


@click.command("detect")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--camera", "camera_file", type=click.Path(dir_okay=False),
              help="Calibration: OpenCV FileStorage YAML/XML or ROS camera_info YAML (default: the config's).")
@click.option("--marker-size", type=float, help="Marker side in metres (default: the config's marker.size_m).")
@click.option("--dictionary", help="ArUco dictionary, e.g. DICT_ARUCO_ORIGINAL (default: the config's).")
@click.option("--json", "as_json", is_flag=True, help="One JSON document: a list with one entry per image.")
def detect_command(images, camera_file, marker_size, dictionary, as_json) -> None:
    """Find ArUco markers in IMAGE... and print each one's pose: the camera in the marker's frame."""
    from autoland.params import load_config
    from autoland.vision.camera import CalibrationError, CameraModel

    try:
        config = load_config()
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    marker, has_landing_id = _marker_params(config, marker_size, dictionary)
    try:
        if camera_file is not None:
            camera = CameraModel.from_calibration_file(camera_file, config.camera)
        else:
            camera = CameraModel.from_params(config.camera)
    except CalibrationError as exc:
        raise UserFacingError(str(exc)) from None
    loaded = [(path, _read_gray(path)) for path in images]  # every file readable before any output
    results = [
        {"image": path, "markers": detect_markers(image, camera, marker, config.vision)} for path, image in loaded
    ]
    if as_json:
        click.echo(json.dumps(results))
        return
    for result in results:
        markers = result["markers"]
        click.echo(f"{result['image']}: {len(markers)} marker{'s' if len(markers) != 1 else ''}")
        for m in markers:
            if m["position_m"] is None:
                click.echo(f"  id {m['id']}: corners found, no valid pose")
                continue
            x, y, z = m["position_m"]
            mine = (
                ""
                if has_landing_id and m["id"] == config.marker.id
                else f"  (not the landing marker {config.marker.id})"
            )
            click.echo(
                f"  id {m['id']}: camera at x {x:+.3f} y {y:+.3f} z {z:.3f} m, yaw {m['yaw_deg']:+.1f} deg, "
                f"reprojection {m['reprojection_error_px']:.2f} px{mine}"
            )
