"""PoseEstimator.estimate (the pipeline's fast path) against estimate_generic (candidates -> choose
-> final_pose, what the vision benchmark scores): the same solution chosen, the same numbers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autoland.bench.vision import BANDS_M, BenchSettings, sample_poses
from autoland.frames import ground_from_body
from autoland.params import load_config
from autoland.sim.render import FloorRenderer
from autoland.vision.camera import CameraModel
from autoland.vision.detector import Detection, MarkerDetector
from autoland.vision.pose import PoseError, PoseEstimator, marker_object_points

CONFIG = load_config()
# Was 1e-9. The fast path's one solvePnPGeneric undistorts the distorted corners straight to
# normalized coordinates and reports OpenCV's reprojection RMS; the generic path goes through ideal
# pixels and its own projectPoints. IPPE amplifies that rounding: measured at most 6.9e-10 (m, rad,
# px) on these frames with the first renderer; with its defocus at most
# 5.2e-8, as on the pipeline bench's 20-50 px markers (6.1e-8 m / rad and 1.1e-7 px), so 2e-7.
TOLERANCE = 2e-7
TOLERANCE_M = TOLERANCE


def _same_fix(fast, generic) -> None:
    assert fast.flip_avoided == generic.flip_avoided
    np.testing.assert_allclose(fast.position_g_m, generic.position_g_m, rtol=0, atol=TOLERANCE_M)
    np.testing.assert_allclose(fast.camera_position_g_m, generic.camera_position_g_m, rtol=0, atol=TOLERANCE_M)
    for name in ("roll_rad", "pitch_rad", "yaw_rad"):
        assert getattr(fast, name) == pytest.approx(getattr(generic, name), abs=TOLERANCE), name
    assert fast.reprojection_error_px == pytest.approx(generic.reprojection_error_px, abs=TOLERANCE)
    np.testing.assert_allclose(fast.center_px, generic.center_px, rtol=0, atol=TOLERANCE)
    np.testing.assert_array_equal(fast.corners_px, generic.corners_px)
    assert fast.t_capture_s == generic.t_capture_s


def _estimators(camera, **vision_changes):
    vision = dataclasses.replace(CONFIG.vision, **vision_changes)
    return PoseEstimator(camera, CONFIG.marker, vision), PoseEstimator(camera, CONFIG.marker, vision)


@pytest.fixture(scope="module")
def bench_frames():
    """The vision benchmark's poses (its sampler, renderer and detector), a few per height band."""
    camera = CameraModel.from_params(CONFIG.camera)
    renderer = FloorRenderer(camera, CONFIG.marker, CONFIG.sim.render)
    detector = MarkerDetector(CONFIG.marker, CONFIG.vision)
    rng, noise_rng, hint_rng = (np.random.default_rng(s) for s in (0, 1, 2))
    out = []
    for band in BANDS_M:
        for pose in sample_poses(renderer, band, 12, BenchSettings(), rng):
            found = detector.detect(renderer.render(pose.ground_from_body, pose.position_g_m, noise_rng))
            hint = (
                pose.roll_rad + hint_rng.normal(0.0, math.radians(0.5)),
                pose.pitch_rad + hint_rng.normal(0.0, math.radians(0.5)),
            )
            if found:
                out.append((found[0], hint))
    assert len(out) >= 40
    return camera, out


@pytest.mark.parametrize("position_tilt", ["imu", "pnp"])
@pytest.mark.parametrize("solver", ["ippe_square", "epnp"])
@pytest.mark.parametrize("use_hint", [True, False])
def test_fast_path_equals_the_generic_one_on_the_vision_bench_frames(bench_frames, position_tilt, solver, use_hint):
    camera, frames = bench_frames
    fast, generic = _estimators(camera, position_tilt=position_tilt, pose_solver=solver)
    for i, (detection, hint) in enumerate(frames):
        hint = hint if use_hint else None
        _same_fix(fast.estimate(detection, i / 30.0, hint), generic.estimate_generic(detection, i / 30.0, hint))
    assert (fast.solved, fast.flips_avoided, fast.without_hint) == (
        generic.solved,
        generic.flips_avoided,
        generic.without_hint,
    )


def _corners(camera, roll, pitch, yaw, x, y, z):
    r_gb = ground_from_body(roll, pitch, yaw)
    r_cg = (r_gb @ camera.body_from_camera).T
    t = -r_cg @ (np.array([x, y, z]) + r_gb @ camera.camera_offset_body_m)
    return camera.project((r_cg @ marker_object_points(CONFIG.marker.size_m).T).T + t)


@pytest.mark.parametrize("seed", range(4))
def test_fast_path_equals_the_generic_one_on_noisy_tilted_views_and_flips(seed):
    """Noisy corners of tilted views (the planar ambiguity at its worst), hints that are right,
    wrong or within the margin, an offset and tilted camera mounting."""
    params = dataclasses.replace(CONFIG.camera, mount_offset_body_m=(0.06, -0.03, -0.025),
                                 mount_correction_rpy_rad=(0.02, -0.01, 0.05))
    camera = CameraModel.from_params(params)
    fast, generic = _estimators(camera)
    rng = np.random.default_rng(seed)
    for k in range(60):
        roll, pitch = rng.normal(0.0, 0.1, 2)
        corners = _corners(camera, roll, pitch, rng.uniform(-math.pi, math.pi), *rng.uniform(-0.2, 0.2, 2),
                           rng.uniform(0.4, 2.5)) + rng.normal(0.0, rng.choice([0.05, 0.5, 2.0]), (4, 2))
        hint = (roll + rng.normal(0.0, 0.01), pitch + rng.normal(0.0, 0.01)) if k % 4 else (-roll, -pitch)
        detection = Detection(CONFIG.marker.id, corners)
        try:
            expected = generic.estimate_generic(detection, 0.0, hint)
        except PoseError:
            with pytest.raises(PoseError):
                fast.estimate(detection, 0.0, hint)
            continue
        _same_fix(fast.estimate(detection, 0.0, hint), expected)
    assert fast.flips_avoided == generic.flips_avoided > 0


@pytest.mark.parametrize("corners", [np.full((4, 2), np.nan), np.array([[10.0, 10.0]] * 4),
                                     np.array([[0.0, 0.0], [1e-9, 0.0], [2e-9, 0.0], [3e-9, 0.0]])])
def test_degenerate_corners_fail_alike(corners):
    fast, generic = _estimators(CameraModel.from_params(CONFIG.camera))
    detection = Detection(CONFIG.marker.id, corners)
    outcomes = []
    for call in (fast.estimate, generic.estimate_generic):
        try:
            outcomes.append(call(detection, 0.0, (0.0, 0.0)).position_g_m)
        except PoseError:
            outcomes.append("PoseError")
    if isinstance(outcomes[0], str) or isinstance(outcomes[1], str):
        assert outcomes[0] == outcomes[1] == "PoseError"
    else:
        np.testing.assert_allclose(outcomes[0], outcomes[1], atol=TOLERANCE_M)
