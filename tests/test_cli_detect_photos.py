"""`autoland detect` on real photos with OpenCV's calibrations, custom dictionaries and the pose flags."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autoland.cli import main
from autoland.params import load_config
from autoland.vision.detector import DictionaryError, load_dictionary

PHOTOS = Path(__file__).parent / "data" / "photos"
CONFIG = load_config()


def _run(*args):
    return CliRunner().invoke(main, ["detect", *map(str, args)])


def test_opencv_sample_calibration_without_image_size_takes_the_photo_size():
    result = _run(PHOTOS / "singlemarkersoriginal.jpg", "--camera", PHOTOS / "tutorial_camera_params.yml",
                  "--dictionary", "DICT_6X6_250", "--marker-size", "0.05", "--json")
    assert result.exit_code == 0, result.output
    assert result.stderr == ""  # no size in the file: nothing scaled, nothing to warn about
    (entry,) = json.loads(result.stdout)
    assert sorted(m["id"] for m in entry["markers"]) == [23, 40, 62, 98, 124, 203]
    heights = [m["position_m"][2] for m in entry["markers"]]
    assert max(heights) / min(heights) < 1.1  # six markers printed on one flat sheet
    assert all(m["reprojection_error_px"] < 0.5 for m in entry["markers"])


def test_a_calibration_of_another_aspect_ratio_is_refused():
    result = _run(PHOTOS / "img_00.jpg")  # 640x480 against the drone's 640x360
    assert result.exit_code != 0
    assert "another aspect ratio" in result.output and "--camera FILE" in result.output


def test_a_calibration_of_another_size_is_scaled_with_a_warning(tmp_path):
    full = cv2.imread(str(PHOTOS / "img_00.jpg"), cv2.IMREAD_GRAYSCALE)
    half = tmp_path / "half.png"
    cv2.imwrite(str(half), cv2.resize(full, (320, 240), interpolation=cv2.INTER_AREA))
    args = ("--camera", PHOTOS / "tutorial_camera_charuco.yml", "--dictionary", "DICT_6X6_250", "--marker-size", "0.02")
    at_size = _run(PHOTOS / "img_00.jpg", *args, "--json")
    scaled = _run(half, *args, "--json")
    assert at_size.exit_code == 0 and at_size.stderr == ""
    assert scaled.exit_code == 0 and "warning: the image is 320x240" in scaled.stderr and "0.5" in scaled.stderr
    depth = {
        name: np.median([m["position_m"][2] for m in json.loads(r.stdout)[0]["markers"]])
        for name, r in (("full", at_size), ("half", scaled))
    }
    assert depth["half"] == pytest.approx(depth["full"], rel=0.05)


def test_custom_dictionary_files_in_both_of_opencvs_spellings(tmp_path):
    tutorial = load_dictionary(str(PHOTOS / "tutorial_dict.yml"))
    assert tutorial.markerSize == 6 and tutorial.bytesList.shape[0] == 35 and tutorial.maxCorrectionBits == 0
    reference = cv2.aruco.Dictionary()
    assert reference.readDictionary(cv2.FileStorage(str(PHOTOS / "tutorial_dict.yml"), cv2.FILE_STORAGE_READ).root())
    assert np.array_equal(tutorial.bytesList, reference.bytesList)
    written = tmp_path / "dict_4x4.yml"
    storage = cv2.FileStorage(str(written), cv2.FILE_STORAGE_WRITE)
    cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50).writeDictionary(storage)
    storage.release()
    for path, dictionary, marker_id in ((PHOTOS / "tutorial_dict.yml", tutorial, 5),
                                        (written, load_dictionary(str(written)), 7)):
        printed = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(dictionary, marker_id, 120), 20, 20, 20, 20,
                                     cv2.BORDER_CONSTANT, value=255)
        image = np.full((360, 640), 120, np.uint8)
        image[100 : 100 + printed.shape[0], 240 : 240 + printed.shape[1]] = printed
        frame = tmp_path / f"{path.stem}.png"
        cv2.imwrite(str(frame), image)
        result = _run(frame, "--dictionary", path, "--json")
        assert result.exit_code == 0, result.output
        assert [m["id"] for m in json.loads(result.stdout)[0]["markers"]] == [marker_id]


def test_a_bad_dictionary_file_is_one_line_naming_the_field(tmp_path):
    bad = tmp_path / "bad.yml"
    bad.write_text('%YAML:1.0\nnmarkers: 2\nmarkersize: 3\nmarker_0: "101010101"\n')
    result = _run(PHOTOS / "singlemarkersoriginal.jpg", "--dictionary", bad)
    assert result.exit_code != 0
    assert result.stderr.strip() == f"autoland: error: {bad}: missing field 'marker_1' (nmarkers is 2)"
    bad.write_text('%YAML:1.0\nnmarkers: 1\nmarkersize: 3\nmarker_0: "10101"\n')
    with pytest.raises(DictionaryError, match="marker_0: expected 9 characters"):
        load_dictionary(str(bad))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.one_of(
        st.binary(max_size=200),
        st.builds(
            lambda n, size, bits: f'%YAML:1.0\nnmarkers: {n}\nmarkersize: {size}\nmarker_0: "{bits}"\n'.encode(),
            st.integers(-2, 3), st.integers(-1, 20), st.text(alphabet="01x", max_size=30),
        ),
    )
)
def test_the_dictionary_parser_returns_a_dictionary_or_one_error(content):
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "dict.yml"
        path.write_bytes(content)
        try:
            dictionary = load_dictionary(str(path))
        except DictionaryError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
        else:
            assert dictionary.bytesList.shape[0] >= 1 and 2 <= dictionary.markerSize <= 16


def _posed_marker(tmp_path, tilt_deg: float, distance_m: float = 0.5, name: str = "posed.png") -> Path:
    """The landing marker `distance_m` in front of the config's camera, tilted about its x axis (no distortion)."""
    c = CONFIG.camera
    k = np.array([[c.fx_px, 0, c.cx_px], [0, c.fy_px, c.cy_px], [0, 0, 1]])
    aruco = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    side_px = 400
    border = side_px // 4
    printed = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(aruco, CONFIG.marker.id, side_px), border, border,
                                 border, border, cv2.BORDER_CONSTANT, value=255)
    metres_per_px = CONFIG.marker.size_m / side_px
    centre = border + side_px / 2
    to_plane = np.array([[metres_per_px, 0, -centre * metres_per_px], [0, -metres_per_px, centre * metres_per_px],
                         [0, 0, 1]])
    rotation, _ = cv2.Rodrigues(np.array([math.radians(tilt_deg), 0.0, 0.0]))
    rotation = rotation @ np.diag([1.0, -1.0, -1.0])  # the marker faces the camera
    homography = k @ np.column_stack([rotation[:, 0], rotation[:, 1], [0.0, 0.0, distance_m]]) @ to_plane
    image = cv2.warpPerspective(printed, homography, (c.width_px, c.height_px), flags=cv2.INTER_AREA,
                                borderValue=120)
    path = tmp_path / name
    cv2.imwrite(str(path), image)
    return path


def test_an_ambiguous_pose_is_flagged_and_a_clear_one_is_not(tmp_path):
    clear = json.loads(_run(_posed_marker(tmp_path, 45.0), "--json").stdout)[0]["markers"][0]
    assert clear["ambiguous"] is False and clear["alternative_reprojection_error_px"] > 2.0
    # Far and face-on: the two planar solutions reproject alike.
    far = _posed_marker(tmp_path, 0.0, distance_m=3.0, name="far.png")
    result = _run(far)
    flagged = json.loads(_run(far, "--json").stdout)[0]["markers"][0]
    assert flagged["ambiguous"] is True and flagged["alternative_tilt_deg"] > 2.0
    assert "AMBIGUOUS: the other planar solution" in result.stdout


def test_an_id_one_bit_from_another_is_flagged(tmp_path):
    aruco = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    printed = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(aruco, 1007, 140), 20, 20, 20, 20,
                                 cv2.BORDER_CONSTANT, value=255)
    image = np.full((360, 640), 120, np.uint8)
    image[100 : 100 + printed.shape[0], 240 : 240 + printed.shape[1]] = printed
    path = tmp_path / "m1007.png"
    cv2.imwrite(str(path), image)
    (marker,) = json.loads(_run(path, "--json").stdout)[0]["markers"]
    assert marker["id"] == 1007 and marker["one_bit_neighbours"] == [975]
    assert "within one bit of id 975" in _run(path).stdout
