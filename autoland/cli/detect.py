"""`autoland detect IMAGE...`: check a printed marker and a calibration on still images."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import TYPE_CHECKING

import click

from autoland.cli.output import UserFacingError, read_gray_image
from autoland.config import ConfigError, build_section, section_to_dict

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

# The runtime stack (OpenCV, PyAV, the simulator, the config's sections) is imported by the
# command when it runs, so that the command line starts without it.


_ASPECT_TOLERANCE = 0.01  # relative: a calibration of another aspect ratio would stretch the image
AMBIGUITY_PX = 0.5  # the other planar solution reprojects within this of the chosen one: the corners cannot tell
AMBIGUITY_MIN_TILT_DEG = 2.0  # ...and it is tilted at least this far from it (else both are the same pose)


def _is_dictionary_file(dictionary: str | None) -> bool:
    return dictionary is not None and (
        dictionary.lower().endswith((".yml", ".yaml", ".xml", ".json", ".gz")) or "/" in dictionary
    )


def _marker_params(config: AutolandConfig, marker_size: float | None, dictionary: str | None):
    from autoland.vision.params import MarkerParams

    data = section_to_dict(config.marker)
    flags = {}
    if marker_size is not None:
        data["size_m"], flags["size_m"] = marker_size, "--marker-size"
    if dictionary is not None and not _is_dictionary_file(dictionary):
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


def _camera_for(path: str, image, config: AutolandConfig, camera_file: str | None):
    """The calibration for this image: its size from the file, else from the image; refuse a stretch.

    Returns (camera, warning or None). A calibration of the same aspect ratio at another size is
    scaled (with a warning); of another aspect ratio it is refused: the pose would be wrong.
    """
    from autoland.vision.camera import CalibrationError, CameraModel, load_calibration

    height, width = image.shape[:2]
    try:
        if camera_file is not None:
            calibration = load_calibration(camera_file, image_size=(width, height))
            camera = CameraModel.from_params(config.camera).with_calibration(calibration)
            source = camera_file
        else:
            camera = CameraModel.from_params(config.camera)
            source = config.camera.calibration_file or "the config's camera"
    except CalibrationError as exc:
        raise UserFacingError(str(exc)) from None
    if (camera.width_px, camera.height_px) == (width, height):
        return camera, None
    size = f"{camera.width_px}x{camera.height_px}"
    if abs((width / height) / (camera.width_px / camera.height_px) - 1.0) > _ASPECT_TOLERANCE:
        raise UserFacingError(
            f"{path}: the image is {width}x{height} but {source} is calibrated for {size}, another aspect ratio: "
            "its pose would come from a stretched camera; give this camera's calibration with --camera FILE"
        )
    warning = (
        f"{path}: warning: the image is {width}x{height}, {source} is calibrated for {size}: "
        f"intrinsics scaled by {width / camera.width_px:.4g}"
    )
    return camera.scaled_to(width, height), warning



def detect_markers(image, camera, marker, vision, dictionary=None) -> list[dict]:
    """Every marker of the dictionary in `image`, posed as the flight would (no attitude hint).

    `camera` is scaled to the image's size when it differs (`_camera_for` decides whether it
    may). Each entry says whether its pose is ambiguous (the other planar solution reprojects
    within AMBIGUITY_PX and is tilted away by more than AMBIGUITY_MIN_TILT_DEG) and which ids of
    the dictionary lie within one bit of its id.
    """
    import cv2
    import numpy as np

    from autoland.vision.detector import MarkerDetector, one_bit_neighbours
    from autoland.vision.pose import PoseError, PoseEstimator

    height, width = image.shape[:2]
    camera = camera.scaled_to(width, height)
    detector = MarkerDetector(marker, vision, dictionary)
    neighbours = one_bit_neighbours(detector.dictionary)
    markers = []
    for detection in detector.detect_all(image):
        # Markers of other ids are posed with the same side length (one print sheet, one size).
        estimator = PoseEstimator(camera, dataclasses.replace(marker, id=detection.id), vision)
        entry: dict = {
            "id": detection.id,
            "corners_px": [[round(float(v), 3) for v in c] for c in detection.corners_px],
            "one_bit_neighbours": list(neighbours.get(detection.id, ())),
        }
        try:
            fix = estimator.estimate(detection, 0.0, None)
            candidates = estimator.candidates(detection.corners_px)
        except PoseError:
            entry.update(position_m=None, yaw_deg=None, reprojection_error_px=None, ambiguous=None,
                         alternative_tilt_deg=None, alternative_reprojection_error_px=None)
        else:
            ambiguous, tilt_deg, other_error = False, None, None
            if len(candidates) > 1:
                first, second = (cv2.Rodrigues(c.rvec)[0][:, 2] for c in candidates[:2])
                tilt_deg = math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(first, second))))))
                other_error = candidates[1].reprojection_error_px
                ambiguous = (
                    tilt_deg > AMBIGUITY_MIN_TILT_DEG
                    and other_error - candidates[0].reprojection_error_px < AMBIGUITY_PX
                )
            entry.update(
                position_m=[round(float(v), 4) for v in fix.camera_position_g_m],
                yaw_deg=round(math.degrees(fix.yaw_rad), 2),
                reprojection_error_px=round(float(fix.reprojection_error_px), 4),
                ambiguous=ambiguous,
                alternative_tilt_deg=None if tilt_deg is None else round(tilt_deg, 2),
                alternative_reprojection_error_px=None if other_error is None else round(float(other_error), 4),
            )
        markers.append(entry)
    return markers


@click.command("detect")
@click.argument("images", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--camera", "camera_file", type=click.Path(dir_okay=False),
              help="Calibration: OpenCV FileStorage YAML/XML or ROS camera_info YAML (default: the config's).")
@click.option("--marker-size", type=float, help="Marker side in metres (default: the config's marker.size_m).")
@click.option("--dictionary", help="ArUco dictionary, e.g. DICT_ARUCO_ORIGINAL, or an OpenCV dictionary YAML file "
              "(markersize, maxCorrectionBits, marker_i) (default: the config's).")
@click.option("--json", "as_json", is_flag=True, help="One JSON document: a list with one entry per image.")
def detect_command(images, camera_file, marker_size, dictionary, as_json) -> None:
    """Find ArUco markers in IMAGE... and print each one's pose: the camera in the marker's frame.

    A calibration without image size takes each image's; one of another size is scaled with a
    warning, of another aspect ratio refused. Ambiguous poses and ids one bit from another id of
    the dictionary are flagged.
    """
    from autoland.params import load_config
    from autoland.vision.detector import DictionaryError, load_dictionary

    try:
        config = load_config()
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    marker, has_landing_id = _marker_params(config, marker_size, dictionary)
    custom = None
    if dictionary is not None and _is_dictionary_file(dictionary):
        try:
            custom = load_dictionary(dictionary)
        except DictionaryError as exc:
            raise UserFacingError(str(exc)) from None
        has_landing_id = False
    loaded = []
    for path in images:  # every file readable and its calibration usable before any output
        image = read_gray_image(path)
        camera, warning = _camera_for(path, image, config, camera_file)
        loaded.append((path, image, camera, warning))
    results = []
    for path, image, camera, warning in loaded:
        if warning is not None:
            click.echo(warning, err=True)
        results.append({"image": path, "markers": detect_markers(image, camera, marker, config.vision, custom)})
    if as_json:
        click.echo(json.dumps(results))
        return
    for result in results:
        markers = result["markers"]
        click.echo(f"{result['image']}: {len(markers)} marker{'s' if len(markers) != 1 else ''}")
        for m in markers:
            near = m["one_bit_neighbours"]
            aliased = f"  (within one bit of id {', '.join(map(str, near))}: may be misread)" if near else ""
            if m["position_m"] is None:
                click.echo(f"  id {m['id']}: corners found, no valid pose{aliased}")
                continue
            x, y, z = m["position_m"]
            landing = custom is not None or (has_landing_id and m["id"] == config.marker.id)
            mine = "" if landing else f"  (not the landing marker {config.marker.id})"
            ambiguous = (
                f"  AMBIGUOUS: the other planar solution, {m['alternative_tilt_deg']:.1f} deg away, reprojects "
                f"to {m['alternative_reprojection_error_px']:.2f} px"
                if m["ambiguous"]
                else ""
            )
            click.echo(
                f"  id {m['id']}: camera at x {x:+.3f} y {y:+.3f} z {z:.3f} m, yaw {m['yaw_deg']:+.1f} deg, "
                f"reprojection {m['reprojection_error_px']:.2f} px{mine}{ambiguous}{aliased}"
            )
