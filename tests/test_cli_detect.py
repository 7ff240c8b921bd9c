"""`autoland detect IMAGE... [--camera FILE] [--marker-size M] [--dictionary D] [--json]`."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from autoland.cli import main
from autoland.params import load_config

CONFIG = load_config()
ROS_CALIBRATION = """\
image_width: 640
image_height: 360
camera_matrix: {rows: 3, cols: 3, data: [1400.98, 0, 319.51, 0, 1403.3, 218.74, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}
"""


def _image(tmp_path, name="marker.png", dictionary="DICT_ARUCO_ORIGINAL", marker_id=586, side=120):
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    printed = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(aruco, marker_id, side), 20, 20, 20, 20,
                                 cv2.BORDER_CONSTANT, value=255)
    image = np.full((360, 640), 120, np.uint8)
    image[100 : 100 + printed.shape[0], 240 : 240 + printed.shape[1]] = printed
    path = tmp_path / name
    cv2.imwrite(str(path), image)
    return path


def _run(*args):
    return CliRunner().invoke(main, ["detect", *map(str, args)])


def test_json_lists_each_marker_with_its_pose(tmp_path):
    path = _image(tmp_path)
    result = _run(path, "--json")
    assert result.exit_code == 0, result.output
    (entry,) = json.loads(result.output)
    assert entry["image"] == str(path)
    (marker,) = entry["markers"]
    assert set(marker) == {
        "id", "corners_px", "position_m", "yaw_deg", "reprojection_error_px", "ambiguous", "alternative_tilt_deg",
        "alternative_reprojection_error_px", "one_bit_neighbours",
    }
    assert marker["one_bit_neighbours"] == [] and isinstance(marker["ambiguous"], bool)
    assert marker["id"] == 586 and len(marker["corners_px"]) == 4
    # 120 px print of 0.13 m seen by fx 700: ~0.76 m away, straight below, nose towards +y_G.
    assert marker["position_m"][2] == pytest.approx(CONFIG.camera.fx_px * 0.13 / 119.0, rel=0.03)
    assert marker["yaw_deg"] == pytest.approx(90.0, abs=1.0)
    assert marker["reprojection_error_px"] < 0.5


def test_marker_size_and_calibration_scale_the_position(tmp_path):
    path = _image(tmp_path)
    base = json.loads(_run(path, "--json").output)[0]["markers"][0]["position_m"][2]
    bigger = json.loads(_run(path, "--json", "--marker-size", "0.26").output)[0]["markers"][0]["position_m"][2]
    calibration = tmp_path / "cam.yaml"
    calibration.write_text(ROS_CALIBRATION)
    longer = json.loads(_run(path, "--json", "--camera", calibration).output)[0]["markers"][0]["position_m"][2]
    assert bigger == pytest.approx(2 * base, rel=1e-3)
    assert longer == pytest.approx(2 * base, rel=0.02)  # twice the focal length


def test_text_output_and_no_marker_is_an_empty_list(tmp_path):
    marked = _image(tmp_path)
    empty = tmp_path / "floor.png"
    cv2.imwrite(str(empty), np.full((180, 320), 128, np.uint8))  # the calibration's aspect ratio, half size
    text = _run(marked, empty)
    assert text.exit_code == 0
    assert f"{marked}: 1 marker" in text.output and "id 586" in text.output and f"{empty}: 0 markers" in text.output
    scaled = _run(empty, "--json")
    assert "warning: the image is 320x180" in scaled.stderr and "scaled by 0.5" in scaled.stderr
    as_json = json.loads(scaled.stdout)
    assert as_json == [{"image": str(empty), "markers": []}]


def test_other_dictionaries_and_ids_are_reported(tmp_path):
    path = _image(tmp_path, dictionary="DICT_4X4_50", marker_id=7)
    assert json.loads(_run(path, "--json").output)[0]["markers"] == []
    result = _run(path, "--dictionary", "DICT_4X4_50")
    assert result.exit_code == 0 and "id 7" in result.output and "not the landing marker" in result.output


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--marker-size", "0"], "--marker-size: must be > 0, got 0.0"),
        (["--marker-size", "-0.13"], "--marker-size: must be > 0, got -0.13"),
        (["--dictionary", "DICT_NOPE"], "--dictionary: unknown ArUco dictionary 'DICT_NOPE'"),
    ],
)
def test_bad_options_are_refused(tmp_path, args, expected):
    result = _run(_image(tmp_path), *args)
    assert result.exit_code != 0
    assert expected in result.output


def test_bad_calibration_names_the_missing_field(tmp_path):
    calibration = tmp_path / "cam.yaml"
    calibration.write_text(ROS_CALIBRATION.replace("camera_matrix:", "camera_matrx:"))
    result = _run(_image(tmp_path), "--camera", calibration)
    assert result.exit_code != 0 and f"{calibration}: missing field 'camera_matrix'" in result.output


def test_unreadable_image_is_a_one_line_error_without_traceback(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    result = subprocess.run(
        [sys.executable, "-m", "autoland", "detect", str(_image(tmp_path)), str(bad), str(tmp_path / "absent.png")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode != 0 and result.stdout == ""  # nothing printed before the error
    assert result.stderr.strip() == f"autoland: error: {bad}: not a readable image"
