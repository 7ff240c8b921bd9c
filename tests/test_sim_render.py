"""The bottom-camera renderer: geometry against CameraModel.project, a marker-free floor, determinism."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from autoland.frames import ground_from_body
from autoland.params import load_config
from autoland.sim.render import FloorRenderer, marker_corners_g
from autoland.vision.camera import CameraModel


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def camera(config):
    return CameraModel.from_params(config.camera)


def renderer_for(config, camera, **changes):
    return FloorRenderer(camera, config.marker, dataclasses.replace(config.sim.render, **changes))


def aruco_detector(refinement, **overrides):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = refinement
    for name, value in overrides.items():
        setattr(params, name, value)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    return cv2.aruco.ArucoDetector(dictionary, params)


def true_pixels(camera, points_g, r_gb, body_position_g_m):
    """Stream pixels of G points, straight from the frames' definitions (not the renderer's code)."""
    points_body = (np.asarray(points_g) - body_position_g_m) @ r_gb  # R_BG (p - p_body), row-wise
    points_camera = (points_body - camera.camera_offset_body_m) @ camera.body_from_camera  # R_CB (...)
    return camera.project(points_camera)


def random_poses(seed, count, heights, tilt=0.12, spread=(0.4, 0.3), offset=(0.0, 0.0)):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        r_gb = ground_from_body(rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-math.pi, math.pi))
        position = np.array(
            [
                offset[0] + rng.uniform(-spread[0], spread[0]),
                offset[1] + rng.uniform(-spread[1], spread[1]),
                rng.uniform(*heights),
            ]
        )
        yield r_gb, position


@pytest.mark.parametrize(
    "detail, refinement, max_error_px",
    [
        # 320-wide sensor detail upscaled: corners are as good as the sensor allows.
        ("sensor", cv2.aruco.CORNER_REFINE_CONTOUR, 1.5),
        ("stream", cv2.aruco.CORNER_REFINE_SUBPIX, 0.6),
    ],
)
def test_marker_is_detected_where_camera_model_projects_it(config, camera, detail, refinement, max_error_px):
    renderer = renderer_for(config, camera, detail=detail)
    # A paper margin close around the marker needs OpenCV 5's nested-candidate filter relaxed
    # (the project's vision config does the same).
    detector = aruco_detector(refinement, minMarkerDistanceRate=config.vision.min_marker_distance_rate)
    rng = np.random.default_rng(1)
    errors, offsets, used = [], [], 0
    for r_gb, position in random_poses(5, 70, heights=(0.9, 2.0)):
        truth = true_pixels(camera, marker_corners_g(config.marker), r_gb, position)
        assert np.allclose(truth, renderer.project_g(marker_corners_g(config.marker), r_gb, position))
        if not (np.all(truth > 15) and np.all(truth < [camera.width_px - 15, camera.height_px - 15])):
            continue
        used += 1
        corners, ids, _ = detector.detectMarkers(renderer.render(r_gb, position, rng))
        assert ids is not None and ids.ravel().tolist() == [config.marker.id], f"not detected from {position}"
        difference = corners[0].reshape(4, 2) - truth  # same corner order: orientation is right too
        errors.append(np.linalg.norm(difference, axis=1).max())
        offsets.append(difference.mean(axis=0))
    assert used >= 25
    assert max(errors) < max_error_px
    assert np.median(errors) < 0.8 * max_error_px
    assert np.all(np.abs(np.mean(offsets, axis=0)) < 0.15)  # no systematic shift of the geometry


def test_camera_mounting_offset_and_correction_are_honoured(config):
    params = dataclasses.replace(
        config.camera, mount_offset_body_m=(0.06, -0.03, -0.04), mount_correction_rpy_rad=(0.03, -0.02, 0.05)
    )
    camera = CameraModel.from_params(params)
    renderer = renderer_for(config, camera, detail="stream")
    detector = aruco_detector(
        cv2.aruco.CORNER_REFINE_SUBPIX, minMarkerDistanceRate=config.vision.min_marker_distance_rate
    )
    used = 0
    for r_gb, position in random_poses(3, 8, heights=(1.0, 1.4), spread=(0.1, 0.1)):
        truth = true_pixels(camera, marker_corners_g(config.marker), r_gb, position)
        if not (np.all(truth > 15) and np.all(truth < [camera.width_px - 15, camera.height_px - 15])):
            continue
        used += 1
        corners, ids, _ = detector.detectMarkers(renderer.render(r_gb, position, None))
        assert ids is not None and len(ids) == 1
        assert np.abs(corners[0].reshape(4, 2) - truth).max() < 0.6
        nominal = true_pixels(CameraModel.from_params(config.camera), marker_corners_g(config.marker), r_gb, position)
        assert np.abs(nominal - truth).max() > 10  # the mounting matters, so this test can fail
    assert used >= 5


def test_marker_free_floor_never_yields_a_detection(config, camera):
    renderer = renderer_for(config, camera)
    detectors = [
        aruco_detector(cv2.aruco.CORNER_REFINE_NONE),
        aruco_detector(cv2.aruco.CORNER_REFINE_NONE, adaptiveThreshWinSizeMax=53, minMarkerDistanceRate=0.05),
    ]
    rng = np.random.default_rng(2)
    used = 0
    for r_gb, position in random_poses(9, 40, heights=(0.25, 3.0), tilt=0.25, spread=(2.0, 2.0), offset=(4.0, -3.0)):
        sheet = renderer.project_g(renderer._sheet_corners_g, r_gb, position)
        size = np.array([camera.width_px, camera.height_px])
        if not (np.any(np.all(sheet < -5, axis=0)) or np.any(np.all(sheet > size + 5, axis=0))):
            continue  # the sheet may be in view
        used += 1
        frame = renderer.render(r_gb, position, rng)
        assert frame.std() > 2.0  # there is a texture to be fooled by
        for detector in detectors:
            _, ids, _ = detector.detectMarkers(frame)
            assert ids is None or len(ids) == 0, f"false marker {ids.ravel()} from {position}"
    assert used >= 30


def test_frames_are_deterministic_for_a_seed_and_noisy_otherwise(config, camera):
    renderer = renderer_for(config, camera)
    pose = (ground_from_body(0.05, -0.04, 1.0), np.array([0.1, 0.05, 1.2]))
    a = renderer.render(*pose, np.random.default_rng(3))
    b = renderer.render(*pose, np.random.default_rng(3))
    c = renderer.render(*pose, np.random.default_rng(4))
    clean = renderer.render(*pose, None)
    assert a.shape == (camera.height_px, camera.width_px) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.array_equal(clean, renderer.render(*pose, None))
    noise = a.astype(float) - clean
    assert 0.5 * config.sim.render.noise_std < noise.std() < 2.0 * config.sim.render.noise_std
    # Another renderer of the same config draws the same floor.
    assert np.array_equal(clean, renderer_for(config, camera).render(*pose, None))


def test_sensor_detail_is_softer_than_the_stream(config, camera):
    pose = (ground_from_body(0.0, 0.0, 0.3), np.array([0.0, 0.0, 0.8]))
    sensor = renderer_for(config, camera, detail="sensor", blur_sigma_px=0.0).render(*pose, None)
    stream = renderer_for(config, camera, detail="stream", blur_sigma_px=0.0).render(*pose, None)
    def sharpness(image):
        return float(np.abs(cv2.Laplacian(image.astype(np.float32), cv2.CV_32F)).mean())
    assert sharpness(sensor) < 0.7 * sharpness(stream)


def test_tilt_and_yaw_move_the_marker_in_the_image(config, camera):
    renderer = renderer_for(config, camera)
    detector = aruco_detector(
        cv2.aruco.CORNER_REFINE_CONTOUR, minMarkerDistanceRate=config.vision.min_marker_distance_rate
    )
    above = np.array([0.0, 0.0, 1.2])

    def centre(r_gb):
        corners, ids, _ = detector.detectMarkers(renderer.render(r_gb, above, None))
        assert ids is not None and len(ids) == 1
        return corners[0].reshape(4, 2).mean(axis=0)

    level = centre(ground_from_body(0.0, 0.0, 0.0))
    nose_down = centre(ground_from_body(0.0, 0.1, 0.0))
    right_down = centre(ground_from_body(0.1, 0.0, 0.0))
    # Image up is the nose. Nose down tilts the down-looking camera backwards: the marker below
    # slides towards the nose, up the image, by about f * angle.
    fx, fy = camera.camera_matrix[0, 0], camera.camera_matrix[1, 1]
    assert level[1] - nose_down[1] == pytest.approx(fy * 0.1, rel=0.15) and abs(nose_down[0] - level[0]) < 5
    # Right side down points the belly, and the camera, to the left: the marker slides right.
    assert right_down[0] - level[0] == pytest.approx(fx * 0.1, rel=0.15) and abs(right_down[1] - level[1]) < 5


def test_extreme_tilt_still_renders(config, camera):
    renderer = renderer_for(config, camera)
    for roll in (1.2, 1.45, 1.6):  # towards and past the horizon
        frame = renderer.render(ground_from_body(roll, 0.0, 0.0), np.array([0.0, 0.0, 1.0]), np.random.default_rng(0))
        assert frame.shape == (camera.height_px, camera.width_px) and frame.dtype == np.uint8
    landed = renderer.render(np.eye(3), np.array([0.0, 0.0, 0.0]), None)
    assert landed.shape == (camera.height_px, camera.width_px)


def test_render_with_marker_is_render_or_none_for_the_floor_alone_with_the_same_draws(config, camera):
    """None exactly where the frame shows no texel of the sheet: there it equals the frame of another
    marker (whose code would differ where the sheet is in view); elsewhere it is `render`'s frame.
    Every call makes the same random draws as `render`, so later frames are the same either way."""
    params = dict(light_level=0.5)  # low light: the shot noise's draw too
    renderer = renderer_for(config, camera, **params)
    other_marker = FloorRenderer(
        camera, dataclasses.replace(config.marker, id=config.marker.id + 1),
        dataclasses.replace(config.sim.render, **params),
    )
    motion = (np.array([0.4, -0.2, -0.1]), np.array([0.1, -0.2, 0.3]))
    rng_full, rng_maybe, rng_other = (np.random.default_rng(5) for _ in range(3))
    counts = {"none": 0, "frame": 0}
    poses = random_poses(21, 60, heights=(0.3, 2.0), tilt=0.3, spread=(1.2, 1.2))
    for r_gb, position in poses:
        full = renderer.render(r_gb, position, rng_full, *motion)
        maybe = renderer.render_with_marker(r_gb, position, rng_maybe, *motion)
        other = other_marker.render(r_gb, position, rng_other, *motion)
        assert rng_maybe.bit_generator.state == rng_full.bit_generator.state
        if maybe is None:
            counts["none"] += 1
            assert np.array_equal(full, other)  # the floor alone
        else:
            counts["frame"] += 1
            assert np.array_equal(maybe, full)
    assert counts["none"] >= 10 and counts["frame"] >= 10
