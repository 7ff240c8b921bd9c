"""MarkerDetector and VisionPipeline on printed-marker images (flat prints pasted on a gray floor)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from autoland.config import ConfigError
from autoland.params import load_config
from autoland.vision.detector import MarkerDetector
from autoland.vision.pipeline import VisionPipeline

CONFIG = load_config()


def _print(dictionary: str, marker_id: int, side_px: int, border_px: int) -> np.ndarray:
    """A marker as printed: black square with its bits, white paper around it."""
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    marker = cv2.aruco.generateImageMarker(aruco, marker_id, side_px)
    return cv2.copyMakeBorder(marker, border_px, border_px, border_px, border_px, cv2.BORDER_CONSTANT, value=255)


def _floor(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(120, 6, (360, 640)), 0, 255).astype(np.uint8)


def _paste(image, patch, top, left):
    image[top : top + patch.shape[0], left : left + patch.shape[1]] = patch
    return image


def test_only_the_configured_id_is_reported_with_corners_in_aruco_order():
    image = _paste(_floor(), _print("DICT_ARUCO_ORIGINAL", 586, 140, 20), 40, 60)
    image = _paste(image, _print("DICT_ARUCO_ORIGINAL", 100, 140, 20), 40, 400)
    detector = MarkerDetector(CONFIG.marker, CONFIG.vision)
    found = detector.detect(image)
    assert [d.id for d in found] == [586]
    corners = found[0].corners_px
    # Top-left, top-right, bottom-right, bottom-left of the printed square (60 + 20 = 80, 40 + 20 = 60).
    np.testing.assert_allclose(corners, [[80, 60], [219, 60], [219, 199], [80, 199]], atol=1.0)
    assert detector.other_ids_ignored == 1 and detector.detections == 1 and detector.frames == 1
    assert sorted(d.id for d in detector.detect_all(image)) == [100, 586]


def test_the_dictionary_is_configurable():
    image = _paste(_floor(1), _print("DICT_4X4_50", 7, 120, 20), 60, 200)
    original = MarkerDetector(CONFIG.marker, CONFIG.vision)
    small = MarkerDetector(dataclasses.replace(CONFIG.marker, dictionary="DICT_4X4_50", id=7), CONFIG.vision)
    assert [d.id for d in small.detect(image)] == [7]
    assert original.detect(image) == []


@pytest.mark.parametrize("refinement", ["none", "subpix", "contour", "apriltag"])
def test_every_corner_refinement_finds_the_marker(refinement):
    image = _paste(_floor(2), _print("DICT_ARUCO_ORIGINAL", 586, 100, 16), 100, 250)
    vision = dataclasses.replace(CONFIG.vision, corner_refinement=refinement)
    found = MarkerDetector(CONFIG.marker, vision).detect(image)
    assert len(found) == 1
    np.testing.assert_allclose(found[0].corners_px[0], (266, 116), atol=1.5)


def test_floor_without_a_marker_gives_nothing():
    detector = MarkerDetector(CONFIG.marker, CONFIG.vision)
    assert all(detector.detect(_floor(seed)) == [] for seed in range(5))


def test_pipeline_returns_a_fix_and_counts():
    pipeline = VisionPipeline(CONFIG)
    image = _paste(_floor(3), _print("DICT_ARUCO_ORIGINAL", 586, 120, 20), 100, 240)
    fix = pipeline.process(image, 3.25, (0.0, 0.0))
    assert fix is not None and fix.t_capture_s == 3.25
    # A fronto-parallel print 120 px wide of a 0.13 m marker: height ~ fx * 0.13 / 120 (the print
    # spans 119 px between corner centres).
    assert fix.camera_position_g_m[2] == pytest.approx(CONFIG.camera.fx_px * 0.13 / 119.0, rel=0.05)
    assert fix.reprojection_error_px < 1.0
    assert pipeline.process(_floor(4), 3.3) is None
    c = pipeline.counters
    assert (c.frames, c.detections, c.fixes) == (2, 1, 1)


def test_pipeline_scales_the_camera_for_other_frame_sizes():
    pipeline = VisionPipeline(CONFIG)
    image = _paste(_floor(3), _print("DICT_ARUCO_ORIGINAL", 586, 120, 20), 100, 240)
    full = pipeline.process(image, 0.0)
    half = pipeline.process(cv2.resize(image, (320, 180), interpolation=cv2.INTER_AREA), 0.0)
    assert full is not None and half is not None
    np.testing.assert_allclose(half.camera_position_g_m, full.camera_position_g_m, atol=0.02)
    assert pipeline.counters.rescaled_frames == 1


@pytest.mark.parametrize(
    "text, expected",
    [
        ("marker:\n  size_m: 0\n", "marker.size_m: must be > 0, got 0"),
        ("marker:\n  size_m: -0.13\n", "marker.size_m: must be > 0, got -0.13"),
        ("marker:\n  dictionary: DICT_MAGIC\n", "marker.dictionary: unknown ArUco dictionary 'DICT_MAGIC'"),
        ("marker:\n  id: 1024\n", "marker.id: DICT_ARUCO_ORIGINAL has ids 0..1023, got 1024"),
        ("vision:\n  corner_refinement: best\n", "vision.corner_refinement: expected one of"),
        ("vision:\n  adaptive_thresh_win_size_max: 2\n", "vision.adaptive_thresh_win_size_max: must be >= 3"),
    ],
)
def test_bad_marker_and_vision_config_is_refused(tmp_path, text, expected):
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert expected in str(info.value)
