"""The detector on real photos (tests/data/photos): against OpenCV's default, the gold and the ChArUco board."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from autoland.bench.vision_photos import (
    DEGRADATIONS,
    PHOTO_DIR,
    PHOTOS,
    Degradation,
    degrade,
    gold_markers,
    photo_acceptance,
    run_photo_bench,
)
from autoland.params import load_config
from autoland.vision.detector import MarkerDetector, one_bit_neighbours
from autoland.vision.params import MarkerParams

CONFIG = load_config()
BY_FILE = {p.file: p for p in PHOTOS}


def test_autoland_keeps_at_least_opencv_markers_under_every_degradation_and_corners_match_the_gold():
    photos = tuple(BY_FILE[f] for f in ("singlemarkersoriginal.jpg", "403.jpg", "img_00.jpg"))
    result = run_photo_bench(CONFIG, photos=photos)
    rows = {(r["degradation"], r["detector"]): r for r in result["rows"]}
    for degradation in DEGRADATIONS:
        ours, opencv = rows[(degradation.name, "autoland")], rows[(degradation.name, "opencv")]
        assert ours["found"] >= opencv["found"], degradation.name
        assert ours["false"] == 0, degradation.name
    clean = rows[("clean", "autoland")]
    assert clean["found"] == clean["gold"] == 6 + 1 + 17
    assert clean["large_corners"] >= 2 * 4 and clean["large_corner_p95_px"] <= 0.5
    # Blur and motion blur lose markers for OpenCV's defaults that autoland keeps (the 23-px window).
    assert rows[("blur 1.5", "autoland")]["found"] > rows[("blur 1.5", "opencv")]["found"]


def test_the_old_15_px_threshold_window_loses_blurred_markers():
    photos = (BY_FILE["singlemarkersoriginal.jpg"], BY_FILE["img_00.jpg"])
    blurred = (Degradation("blur 3.5", blur_sigma_px=3.5), Degradation("half size", scale=0.5))
    narrow = dataclasses.replace(CONFIG, vision=dataclasses.replace(CONFIG.vision, adaptive_thresh_win_size_max=15))
    found = {
        name: sum(r["found"] for r in run_photo_bench(config, photos=photos, degradations=blurred)["rows"]
                  if r["detector"] == "autoland")
        for name, config in (("23", CONFIG), ("15", narrow))
    }
    assert found["23"] > found["15"]


@pytest.mark.slow
def test_the_whole_photo_benchmark_meets_its_targets():
    assert photo_acceptance(run_photo_bench(CONFIG))["passed"]


def test_charuco_tilt_and_planar_solutions_without_an_attitude_hint():
    photos = tuple(p for p in PHOTOS if p.charuco)
    result = run_photo_bench(CONFIG, photos=photos, degradations=(Degradation("clean"),))
    ours, opencv = result["charuco"]["autoland"], result["charuco"]["opencv"]
    assert ours["markers"] == opencv["markers"] == 81
    assert ours["tilt_median_deg"] <= 1.5
    assert ours["wrong_solutions"] <= 0.05 * ours["markers"]
    assert ours["tilt_median_deg"] < opencv["tilt_median_deg"]
    # subpix on every marker (the old default) tilts these small markers' poses.
    subpix = dataclasses.replace(CONFIG, vision=dataclasses.replace(CONFIG.vision, corner_refinement="subpix"))
    old = run_photo_bench(subpix, photos=photos, degradations=(Degradation("clean"),))["charuco"]["autoland"]
    assert old["tilt_median_deg"] > 2.0 and old["wrong_solutions"] > ours["wrong_solutions"]


def test_degradations_keep_the_gold_positions():
    image = cv2.imread(str(PHOTO_DIR / "403.jpg"), cv2.IMREAD_GRAYSCALE)
    gold = gold_markers(image, "DICT_5X5_1000")[403]
    rng = np.random.default_rng(0)
    kinds = (Degradation("m", motion_px=9), Degradation("b", blur_sigma_px=2.0), Degradation("h", scale=0.5))
    for degradation in kinds:
        degraded = degrade(image, degradation, rng)
        assert degraded.dtype == np.uint8
        again = gold_markers(degraded, "DICT_5X5_1000")[403]
        expected = (gold + 0.5) * degradation.scale - 0.5
        assert np.abs(again - expected).max() < 1.0, degradation
    dark = degrade(image, Degradation("d", light_gain=0.2, noise_std=2.0), rng)
    assert dark.mean() < 0.8 * image.mean()


def _marker_frame(dictionary, marker_id: int, quarter_turns: int) -> np.ndarray:
    printed = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(dictionary, marker_id, 140), 20, 20, 20, 20,
                                 cv2.BORDER_CONSTANT, value=255)
    image = np.full((360, 640), 120, np.uint8)
    turned = np.ascontiguousarray(np.rot90(printed, quarter_turns))
    image[100 : 100 + turned.shape[0], 240 : 240 + turned.shape[1]] = turned
    return image


def test_ids_one_bit_from_another_are_read_exactly():
    original = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    neighbours = one_bit_neighbours(original)
    assert sorted(neighbours) == [255, 767, 831, 959, 975, 1007, 1011, 1019, 1020, 1022]
    assert neighbours[1007] == (975,) and 586 not in neighbours
    exact_params = cv2.aruco.DetectorParameters()
    exact_params.errorCorrectionRate = 0.0  # no correction: the exact id and its corner order, as reference
    exact = cv2.aruco.ArucoDetector(original, exact_params)
    detector = MarkerDetector(MarkerParams("DICT_ARUCO_ORIGINAL", 586, 0.13), CONFIG.vision)
    for marker_id in (1007, 1011, 975, 586):
        for turns in range(4):
            frame = _marker_frame(original, marker_id, turns)
            (found,) = detector.detect_all(frame)
            corners, ids, _ = exact.detectMarkers(frame)
            assert found.id == marker_id == int(ids.ravel()[0])
            assert np.abs(found.corners_px - corners[0].reshape(4, 2)).max() < 1.5
    assert detector.ids_reread > 0
