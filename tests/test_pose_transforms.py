"""Eqs. 13-17 with the camera mounting, exact on synthetic poses; the planar ambiguity and its hint."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from autoland.frames import ground_from_body, wrap_angle
from autoland.params import load_config
from autoland.vision.camera import CameraModel
from autoland.vision.detector import Detection
from autoland.vision.pose import PoseError, PoseEstimator, _mirrored, ground_pose, marker_object_points

CONFIG = load_config()
SIZE = CONFIG.marker.size_m

# (roll, pitch, yaw, x, y, z): level, tilted, yawed, both, and a corner of the view.
POSES = [
    (0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    (0.12, 0.0, 0.0, 0.01, 0.1, 1.0),
    (0.0, -0.15, 0.0, -0.1, 0.01, 1.4),
    (0.0, 0.0, 2.4, 0.07, 0.1, 1.1),
    (-0.08, 0.11, -1.9, 0.15, -0.12, 1.8),
    (0.05, 0.09, math.pi - 0.01, -0.1, 0.04, 0.9),
]


def _camera(offset=(0.0, 0.0, 0.0), correction=(0.0, 0.0, 0.0)):
    params = dataclasses.replace(CONFIG.camera, mount_offset_body_m=offset, mount_correction_rpy_rad=correction)
    return CameraModel.from_params(params)


def _truth(camera, roll, pitch, yaw, x, y, z):
    """R_CG, t and the exact corners for a body pose in G."""
    r_gb = ground_from_body(roll, pitch, yaw)
    r_gc = r_gb @ camera.body_from_camera
    c_g = np.array([x, y, z]) + r_gb @ camera.camera_offset_body_m
    r_cg = r_gc.T
    t = -r_cg @ c_g
    corners_c = (r_cg @ marker_object_points(SIZE).T).T + t
    return r_cg, t, c_g, camera.project(corners_c)


CAMERAS = {
    "nominal": _camera(),
    "offset": _camera(offset=(0.06, -0.03, -0.025)),
    "offset_and_tilted_mount": _camera(offset=(0.06, -0.03, -0.025), correction=(0.02, -0.01, 0.05)),
}


@pytest.mark.parametrize("camera_name", list(CAMERAS))
@pytest.mark.parametrize("pose", POSES)
def test_eqs_13_to_17_are_exact(camera_name, pose):
    camera = CAMERAS[camera_name]
    roll, pitch, yaw, x, y, z = pose
    r_cg, t, c_g, _ = _truth(camera, *pose)
    result = ground_pose(r_cg, t, camera)
    np.testing.assert_allclose(result.camera_position_g_m, c_g, atol=1e-12)
    np.testing.assert_allclose(result.position_g_m, (x, y, z), atol=1e-12)
    np.testing.assert_allclose(result.ground_from_body, ground_from_body(roll, pitch, yaw), atol=1e-12)
    assert result.roll_rad == pytest.approx(roll, abs=1e-12)
    assert result.pitch_rad == pytest.approx(pitch, abs=1e-12)
    assert wrap_angle(result.yaw_rad - yaw) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("camera_name", list(CAMERAS))
@pytest.mark.parametrize("pose", POSES)
def test_ippe_on_exact_corners_recovers_the_pose(camera_name, pose):
    camera = CAMERAS[camera_name]
    roll, pitch, yaw, x, y, z = pose
    _, t, c_g, corners = _truth(camera, *pose)
    assert np.all((corners >= 0) & (corners < (camera.width_px, camera.height_px)))  # a pose the camera sees
    estimator = PoseEstimator(camera, CONFIG.marker, dataclasses.replace(CONFIG.vision, pose_solver="ippe_square"))
    fix = estimator.estimate(Detection(CONFIG.marker.id, corners), 12.5, (roll, pitch))
    assert fix.t_capture_s == 12.5
    np.testing.assert_allclose(fix.position_g_m, (x, y, z), atol=2e-6)
    np.testing.assert_allclose(fix.camera_position_g_m, c_g, atol=2e-6)
    assert (fix.roll_rad, fix.pitch_rad) == pytest.approx((roll, pitch), abs=5e-6)
    assert wrap_angle(fix.yaw_rad - yaw) == pytest.approx(0.0, abs=5e-6)
    assert fix.reprojection_error_px < 1e-4
    np.testing.assert_allclose(fix.center_px, camera.project(t.reshape(1, 3))[0], atol=1e-6)
    np.testing.assert_array_equal(fix.corners_px, corners)


PNP_TILT = dataclasses.replace(CONFIG.vision, position_tilt="pnp")


def test_the_hint_picks_the_solution_whose_tilt_agrees():
    camera = CAMERAS["offset"]
    estimator = PoseEstimator(camera, CONFIG.marker, PNP_TILT)
    _, _, _, corners = _truth(camera, 0.1, -0.06, 0.7, 0.12, 0.05, 1.6)
    rng = np.random.default_rng(3)
    noisy = corners + rng.normal(0.0, 0.3, corners.shape)
    first, second = estimator.candidates(noisy)
    for wanted, hint in ((first, (first.pose.roll_rad, first.pose.pitch_rad)),
                         (second, (second.pose.roll_rad, second.pose.pitch_rad))):
        fix = estimator.estimate(Detection(586, noisy), 0.0, hint)
        np.testing.assert_allclose(fix.position_g_m, wanted.pose.position_g_m)
        assert fix.flip_avoided == (wanted is second)
    assert estimator.flips_avoided == 1
    unhinted = estimator.estimate(Detection(586, noisy), 0.0, None)
    np.testing.assert_allclose(unhinted.position_g_m, first.pose.position_g_m)
    assert first.reprojection_error_px <= second.reprojection_error_px


def test_the_hint_is_ignored_when_disabled():
    camera = CAMERAS["nominal"]
    vision = dataclasses.replace(PNP_TILT, use_attitude_hint=False)
    estimator = PoseEstimator(camera, CONFIG.marker, vision)
    _, _, _, corners = _truth(camera, 0.1, -0.06, 0.7, 0.12, 0.05, 1.6)
    noisy = corners + np.random.default_rng(4).normal(0.0, 0.3, corners.shape)
    first, second = estimator.candidates(noisy)
    fix = estimator.estimate(Detection(586, noisy), 0.0, (second.pose.roll_rad, second.pose.pitch_rad))
    assert not fix.flip_avoided
    np.testing.assert_allclose(fix.position_g_m, first.pose.position_g_m)


def test_epnp_offers_its_solution_and_the_mirrored_one():
    camera = CAMERAS["nominal"]
    estimator = PoseEstimator(camera, CONFIG.marker, dataclasses.replace(CONFIG.vision, pose_solver="epnp"))
    _, _, _, corners = _truth(camera, 0.05, 0.08, 0.3, 0.1, -0.05, 1.2)
    candidates = estimator.candidates(corners)
    assert len(candidates) == 2
    tilts = [c.pose.ground_from_body[2] for c in candidates]
    assert math.degrees(math.acos(np.clip(tilts[0] @ tilts[1], -1, 1))) > 1.0  # really the other tilt
    # Both keep the marker in front and put the camera above the floor.
    assert all(c.pose.camera_position_g_m[2] > 0 for c in candidates)


def test_the_mirror_of_one_ippe_solution_is_the_other():
    camera = CAMERAS["nominal"]
    estimator = PoseEstimator(camera, CONFIG.marker, CONFIG.vision)
    _, _, _, corners = _truth(camera, 0.1, 0.0, 0.0, 0.3, 0.0, 1.5)
    first, second = estimator.candidates(corners)
    mirrored, _ = cv2.Rodrigues(_mirrored(first.rvec, first.tvec))
    other, _ = cv2.Rodrigues(second.rvec)
    angle = math.degrees(math.acos(np.clip((np.trace(mirrored.T @ other) - 1) / 2, -1, 1)))
    separation = math.degrees(
        math.acos(np.clip(first.pose.ground_from_body[2] @ second.pose.ground_from_body[2], -1, 1))
    )
    assert separation > 5.0 and angle < 0.1 * separation  # first-order exact


@pytest.mark.parametrize("corners", [np.zeros((4, 2)), np.full((4, 2), np.nan)])
def test_degenerate_corners_raise_pose_error(corners):
    estimator = PoseEstimator(CAMERAS["nominal"], CONFIG.marker, CONFIG.vision)
    with pytest.raises(PoseError):
        estimator.estimate(Detection(586, corners), 0.0, None)


@pytest.mark.parametrize("pose", [(0.1001, 0.0, 0.0, 0.1, 0.0, 1.5), (0.2, 0.0, 0.0, 0.1, 0.0, 1.5)])
def test_exactly_symmetric_views_still_solve(pose):
    # OpenCV 5.1's IPPE returns NaN for these (pitch and yaw exactly zero); the estimator retries
    # with the camera turned about its optical axis.
    camera = CAMERAS["nominal"]
    _, _, _, corners = _truth(camera, *pose)
    fix = PoseEstimator(camera, CONFIG.marker, CONFIG.vision).estimate(Detection(586, corners), 0.0, pose[:2])
    np.testing.assert_allclose(fix.position_g_m, pose[3:], atol=2e-6)
    assert (fix.roll_rad, fix.pitch_rad, fix.yaw_rad) == pytest.approx(pose[:3], abs=5e-6)


def test_imu_tilt_keeps_the_solvers_yaw_and_range_and_cuts_the_lateral_error():
    camera = CAMERAS["offset"]
    pnp = PoseEstimator(camera, CONFIG.marker, PNP_TILT)
    imu = PoseEstimator(camera, CONFIG.marker, dataclasses.replace(CONFIG.vision, position_tilt="imu"))
    rng = np.random.default_rng(11)
    lateral = {"pnp": [], "imu": []}
    for _ in range(40):
        roll, pitch, yaw = rng.normal(0, 0.05, 2).tolist() + [rng.uniform(-3, 3)]
        pose = (roll, pitch, yaw, *rng.uniform(-0.1, 0.1, 2), rng.uniform(1.2, 1.8))
        _, t, _, corners = _truth(camera, *pose)
        noisy = Detection(586, corners + rng.normal(0, 0.25, corners.shape))
        for name, estimator in (("pnp", pnp), ("imu", imu)):
            fix = estimator.estimate(noisy, 0.0, (roll, pitch))
            lateral[name].append(np.hypot(*(fix.position_g_m[:2] - pose[3:5])))
            if name == "imu":
                assert (fix.roll_rad, fix.pitch_rad) == pytest.approx((roll, pitch), abs=1e-12)
                assert abs(wrap_angle(fix.yaw_rad - yaw)) < 0.05
    assert np.median(lateral["imu"]) < 0.5 * np.median(lateral["pnp"])
    # Without a hint there is no IMU tilt to use: the solver's pose stands.
    _, _, _, corners = _truth(camera, *POSES[4])
    a = imu.estimate(Detection(586, corners), 0.0, None)
    b = pnp.estimate(Detection(586, corners), 0.0, None)
    np.testing.assert_allclose(a.position_g_m, b.position_g_m)
