"""Calibration files: OpenCV FileStorage YAML/XML and ROS camera_info, and their mistakes."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.params import load_config
from autoland.vision.camera import CalibrationError, CameraModel, load_calibration

K = np.array([[412.5, 0.0, 161.2], [0.0, 410.75, 118.9], [0.0, 0.0, 1.0]])
DIST = np.array([-0.021, 0.043, 0.0011, -0.0007, 0.002])

ROS_YAML = """\
image_width: 320
image_height: 240
camera_name: ardrone_bottom
camera_matrix:
  rows: 3
  cols: 3
  data: [412.5, 0, 161.2, 0, 410.75, 118.9, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.021, 0.043, 0.0011, -0.0007, 0.002]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [412.5, 0, 161.2, 0, 0, 410.75, 118.9, 0, 0, 0, 1, 0]
"""


def _write_filestorage(path, fields):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, value in fields.items():
        fs.write(name, value)
    fs.release()
    return path


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_opencv_filestorage_round_trip(tmp_path, suffix):
    path = _write_filestorage(
        tmp_path / f"cam{suffix}",
        {"image_width": 320, "image_height": 240, "camera_matrix": K, "distortion_coefficients": DIST.reshape(1, 5)},
    )
    calibration = load_calibration(path)
    assert (calibration.width_px, calibration.height_px) == (320, 240)
    np.testing.assert_allclose(calibration.camera_matrix, K)
    np.testing.assert_allclose(calibration.distortion, DIST)


def test_ros_camera_info_yaml(tmp_path):
    path = tmp_path / "bottom.yaml"
    path.write_text(ROS_YAML)
    calibration = load_calibration(path)
    assert (calibration.width_px, calibration.height_px) == (320, 240)
    np.testing.assert_allclose(calibration.camera_matrix, K)
    np.testing.assert_allclose(calibration.distortion, DIST)


def test_config_calibration_file_replaces_the_numbers_and_keeps_the_mounting(tmp_path):
    path = tmp_path / "bottom.yaml"
    path.write_text(ROS_YAML)
    params = dataclasses.replace(
        load_config().camera, calibration_file=str(path), mount_offset_body_m=(0.1, 0.0, -0.02)
    )
    camera = CameraModel.from_params(params)
    np.testing.assert_allclose(camera.camera_matrix, K)
    assert (camera.width_px, camera.height_px) == (320, 240)
    np.testing.assert_allclose(camera.camera_offset_body_m, (0.1, 0.0, -0.02))


def test_scaled_camera_projects_to_scaled_pixels():
    camera = CameraModel.from_params(load_config().camera)
    half = camera.scaled_to(camera.width_px // 2, camera.height_px // 2)
    points = np.array([[0.1, -0.05, 1.0], [-0.2, 0.1, 1.5]])
    full_px, half_px = camera.project(points), half.project(points)
    np.testing.assert_allclose((half_px + 0.5) * 2.0 - 0.5, full_px, atol=1e-9)


@pytest.mark.parametrize(
    "drop, field",
    [
        ("camera_matrix", "camera_matrix"),
        ("distortion_coefficients", "distortion_coefficients"),
        ("image_width", "image_width"),
        ("image_height", "image_height"),
    ],
)
def test_ros_file_missing_a_field_names_it(tmp_path, drop, field):
    lines, skipping = [], False
    for line in ROS_YAML.splitlines():
        if line.startswith(drop + ":"):
            skipping = True
            continue
        if skipping and line.startswith("  "):
            continue
        skipping = False
        lines.append(line)
    path = tmp_path / "bottom.yaml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CalibrationError) as info:
        load_calibration(path)
    message = str(info.value)
    assert f"missing field '{field}'" in message and str(path) in message and "\n" not in message


def test_filestorage_missing_distortion_names_it(tmp_path):
    path = _write_filestorage(tmp_path / "cam.xml", {"image_width": 320, "image_height": 240, "camera_matrix": K})
    with pytest.raises(CalibrationError, match=r"cam\.xml: missing field 'distortion_coefficients'"):
        load_calibration(path)


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            ROS_YAML.replace("data: [412.5, 0, 161.2, 0, 410.75, 118.9, 0, 0, 1]", "data: [412.5, 0, 161.2]"),
            "camera_matrix: rows x cols (3 x 3) does not match 3",
        ),
        (
            ROS_YAML.replace(
                "data: [412.5, 0, 161.2, 0, 410.75, 118.9, 0, 0, 1]", "data: [-1, 0, 161.2, 0, 410.75, 118.9, 0, 0, 1]"
            ),
            "not a camera matrix",
        ),
        (ROS_YAML.replace("plumb_bob", "equidistant"), "distortion_model: 'equidistant' is not supported"),
        (ROS_YAML.replace("image_width: 320", "image_width: wide"), "image_width: expected a number"),
        (
            ROS_YAML.replace(
                "  cols: 5\n  data: [-0.021, 0.043, 0.0011, -0.0007, 0.002]", "  cols: 3\n  data: [0.1, 0.2, 0.3]"
            ),
            "expected 4, 5, 8, 12 or 14",
        ),
        ("camera_matrix: [\n", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("%YAML:1.0\n---\ncamera_matrix: [1, 2\n", "not a readable OpenCV FileStorage file"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError) as info:
        load_calibration(path)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_unreadable_file_is_an_error(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "absent.yaml")


@settings(max_examples=150, deadline=None)
@given(st.one_of(st.binary(max_size=400), st.text(max_size=400).map(lambda s: s.encode("utf-8"))))
def test_any_bytes_give_a_calibration_or_a_calibration_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "cal.yaml"
    path.write_bytes(data)
    try:
        calibration = load_calibration(path)
    except CalibrationError as exc:
        assert "\n" not in str(exc)
    else:
        assert calibration.camera_matrix.shape == (3, 3)


@settings(max_examples=60, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(
            ["image_width", "image_height", "camera_matrix", "distortion_coefficients", "distortion_model"]
        ),
        st.one_of(
            st.integers(-5, 1000),
            st.floats(allow_nan=True),
            st.text(max_size=8),
            st.lists(st.floats(-1e3, 1e3), max_size=10),
            st.fixed_dictionaries(
                {
                    "rows": st.integers(0, 4),
                    "cols": st.integers(0, 4),
                    "data": st.lists(st.floats(-1e3, 1e3), max_size=12),
                }
            ),
        ),
    )
)
def test_structured_yaml_never_escapes_as_another_error(tmp_path_factory, fields):
    path = tmp_path_factory.mktemp("fuzz") / "cal.yaml"
    path.write_text(yaml.safe_dump(fields))
    try:
        load_calibration(path)
    except CalibrationError as exc:
        assert "\n" not in str(exc)
