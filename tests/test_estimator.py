"""LandingEstimator: the paper's model (eqs. 1-10, 23), delay-aware fusion, gating, yaw, snapping."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.bench.flight_script import dead_reckoning_flight, fly, landing_flight
from autoland.estimation.kalman import LandingEstimator
from autoland.frames import ground_from_body, wrap_angle
from autoland.params import load_config
from autoland.types import MarkerFix, NavSample

CONFIG = load_config()


def _estimator(**changes) -> LandingEstimator:
    control = CONFIG.control
    if "marker_guess_m" in changes:
        control = dataclasses.replace(control, marker_guess_m=changes.pop("marker_guess_m"))
    return LandingEstimator(dataclasses.replace(CONFIG.estimator, **changes), control.marker_guess_m)


def _nav(t, velocity_b=(0.0, 0.0, 0.0), height=1.0, roll=0.0, pitch=0.0, yaw=0.0) -> NavSample:
    return NavSample(t, 1, 3, 80.0, roll, pitch, yaw, height, tuple(velocity_b))


def _fix(t, position, yaw=0.0) -> MarkerFix:
    position = np.asarray(position, dtype=float)
    return MarkerFix(t, position, position, 0.0, 0.0, yaw, np.zeros((4, 2)), 0.1, (320.0, 180.0))


def test_dead_reckoning_starts_at_the_takeoff_point_from_the_marker_guess():
    estimator = _estimator(marker_guess_m=(1.0, -0.5))
    estimate = estimator.estimate(0.0)
    np.testing.assert_allclose(estimate.position_g_m[:2], (-1.0, 0.5))
    assert not estimate.vision_locked and not estimate.marker_visible


def test_navdata_velocity_is_rotated_body_to_ground_by_eq_9_and_integrated():
    estimator = _estimator(marker_guess_m=(0.0, 0.0))
    roll, pitch, yaw = 0.05, -0.08, 1.2
    v_b = np.array([0.4, -0.1, 0.02])
    for k in range(200):  # 200 samples at 15 Hz, noise-free
        estimator.add_navdata(_nav(k / 15.0, v_b, roll=roll, pitch=pitch, yaw=yaw))
    estimate = estimator.estimate(199 / 15.0)
    v_g = ground_from_body(roll, pitch, yaw) @ v_b
    np.testing.assert_allclose(estimate.velocity_g_m_s, v_g, atol=1e-4)
    # Position = integral of the (constant) ground velocity, z held by the ultrasound.
    np.testing.assert_allclose(estimate.position_g_m[:2], v_g[:2] * 199 / 15.0, atol=0.02)
    assert estimate.position_g_m[2] == pytest.approx(1.0, abs=0.05)


def test_estimate_extrapolates_without_changing_the_filter():
    estimator = _estimator(marker_guess_m=(0.0, 0.0))
    for k in range(50):
        estimator.add_navdata(_nav(k * 0.05, (0.5, 0.0, 0.0)))
    now = estimator.estimate(2.45)
    ahead = estimator.predict(2.45 + 0.1)
    assert ahead.position_g_m[0] - now.position_g_m[0] == pytest.approx(0.05, abs=1e-6)
    np.testing.assert_allclose(estimator.estimate(2.45).position_g_m, now.position_g_m)
    assert estimator.estimate_for_command(2.45).t_s == pytest.approx(2.45 + CONFIG.estimator.command_delay_s)


def _hover_with_vision(mode: str, ultrasound: float, vision_z: float) -> float:
    estimator = _estimator(height_mode=mode, marker_guess_m=(0.0, 0.0))
    t = 0.0
    for k in range(300):
        t = k / 30.0
        if k % 2 == 0:
            estimator.add_navdata(_nav(t, height=ultrasound))
        estimator.add_marker_fix(_fix(t, (0.0, 0.0, vision_z)))
    return estimator.estimate(t).position_g_m[2]


def test_paper_height_is_eq_23():
    assert _hover_with_vision("paper_eq23", 1.0, 1.2) == pytest.approx(0.7 * 1.0 + 0.3 * 1.2, abs=2e-3)


def test_fused_height_weighs_by_variance():
    z = _hover_with_vision("fused", 1.0, 1.02)
    # Vision (std 0.8 % of height ~ 8 mm) is far tighter than eq. 7's ultrasound R (0.1 m^2).
    assert 1.01 < z < 1.02


def test_first_fix_snaps_position_and_turns_velocity_without_a_jolt():
    estimator = _estimator(marker_guess_m=(1.0, 0.0))
    for k in range(30):
        estimator.add_navdata(_nav(k / 15.0, (0.3, 0.0, 0.0), yaw=0.0))
    before = estimator.estimate(29 / 15.0)
    # Vision says the drone is at (0.1, -0.4) and heading +90 deg in G (its own yaw reads 0).
    estimator.add_marker_fix(_fix(29 / 15.0, (0.1, -0.4, 1.0), yaw=math.pi / 2))
    after = estimator.estimate(29 / 15.0)
    np.testing.assert_allclose(after.position_g_m[:2], (0.1, -0.4), atol=1e-9)
    assert np.linalg.norm(after.velocity_g_m_s[:2]) == pytest.approx(
        np.linalg.norm(before.velocity_g_m_s[:2]), rel=1e-9
    )
    np.testing.assert_allclose(after.velocity_g_m_s[:2], (0.0, np.linalg.norm(before.velocity_g_m_s[:2])), atol=1e-9)
    assert after.yaw_rad == pytest.approx(math.pi / 2)
    assert after.vision_locked and after.frame_resets == 1 and estimator.counters.snaps == 1
    # The next navdata turns its body velocity into the new G: no step in speed or direction.
    estimator.add_navdata(_nav(30 / 15.0, (0.3, 0.0, 0.0), yaw=0.0))
    np.testing.assert_allclose(estimator.estimate(30 / 15.0).velocity_g_m_s[:2], (0.0, 0.3), atol=0.01)


def test_yaw_follows_navdata_between_fixes_and_vision_corrects_its_drift():
    estimator = _estimator(marker_guess_m=(0.0, 0.0))
    drift = 0.01  # rad/s of gyro drift: navdata yaw = true yaw + drift t
    t = 0.0
    for k in range(600):  # 20 s
        t = k / 30.0
        true_yaw = 0.3 + 0.02 * t
        if k % 2 == 0:
            estimator.add_navdata(_nav(t, yaw=true_yaw + drift * t))
        if k % 3 == 0:
            estimator.add_marker_fix(_fix(t, (0.0, 0.0, 1.0), yaw=true_yaw))
    assert wrap_angle(estimator.estimate(t).yaw_rad - (0.3 + 0.02 * t)) == pytest.approx(0.0, abs=0.01)
    # Without fixes for 2 s, yaw moves with navdata.
    for k in range(1, 31):
        estimator.add_navdata(_nav(t + k / 15.0, yaw=0.3 + 0.02 * t + drift * t + 0.1 * k / 15.0))
    est = estimator.estimate(t + 2.0)
    assert wrap_angle(est.yaw_rad - (0.3 + 0.02 * t + 0.2)) == pytest.approx(0.0, abs=0.02)


def test_outlying_fixes_are_gated_then_a_persistent_disagreement_resnaps():
    estimator = _estimator(marker_guess_m=(0.0, 0.0))
    t = 0.0
    for k in range(60):
        t = k / 30.0
        estimator.add_navdata(_nav(t))
        estimator.add_marker_fix(_fix(t, (0.0, 0.0, 1.0)))
    limit = CONFIG.estimator.resnap_after_rejections
    for _ in range(limit):
        t += 1 / 30.0
        estimator.add_navdata(_nav(t))
        estimator.add_marker_fix(_fix(t, (4.0, 0.0, 1.0)))  # eq. 7's Q is wide: 4 sigma ~ 1.1 m
        assert abs(estimator.estimate(t).position_g_m[0]) < 0.05
    assert estimator.counters.rejected_fixes == limit
    t += 1 / 30.0
    estimator.add_marker_fix(_fix(t, (4.0, 0.0, 1.0)))
    assert estimator.estimate(t).position_g_m[0] == pytest.approx(4.0)
    assert estimator.counters.snaps == 2


def test_wild_navdata_velocity_is_gated():
    estimator = _estimator(marker_guess_m=(0.0, 0.0))
    for k in range(30):
        estimator.add_navdata(_nav(k / 15.0, (0.1, 0.0, 0.0)))
    estimator.add_navdata(_nav(2.0, (25.0, 0.0, 0.0)))
    assert estimator.counters.rejected_navdata == 1
    assert estimator.estimate(2.0).velocity_g_m_s[0] == pytest.approx(0.1, abs=0.01)


def _feed(estimator, measurements):
    for kind, item in measurements:
        (estimator.add_navdata if kind == "nav" else estimator.add_marker_fix)(item)


def _measurements(seed: int, n: int = 60):
    rng = np.random.default_rng(seed)
    out: list[tuple[str, NavSample | MarkerFix]] = []
    for k in range(n):
        t = k / 30.0
        if k % 2 == 0:
            out.append(("nav", _nav(t, rng.normal(0, 0.2, 3), height=1.0 + rng.normal(0, 0.01), yaw=0.01 * k)))
        if k % 3 == 1:
            out.append(("fix", _fix(t, (rng.normal(0, 0.05), rng.normal(0, 0.05), 1.0 + rng.normal(0, 0.01)), yaw=0.2)))
    return out


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**16), st.integers(1, 9))
def test_late_measurements_give_the_same_state_as_in_order(seed, lateness_slots):
    """Delivered up to `lateness_slots` places late (inside the history), the result is the same."""
    measurements = _measurements(seed)
    in_order = _estimator()
    _feed(in_order, measurements)
    rng = np.random.default_rng(seed + 1)
    keys = [i + rng.integers(0, lateness_slots + 1) for i in range(len(measurements))]
    shuffled = [m for _, m in sorted(zip(keys, measurements, strict=True), key=lambda pair: pair[0])]
    late = _estimator()
    _feed(late, shuffled)
    t = measurements[-1][1].t_capture_s
    a, b = in_order.estimate(t), late.estimate(t)
    np.testing.assert_allclose(b.position_g_m, a.position_g_m, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-9)
    assert b.yaw_rad == pytest.approx(a.yaw_rad, abs=1e-9)
    assert late.counters.fixes_fused == in_order.counters.fixes_fused
    assert late.counters.rejected_navdata == in_order.counters.rejected_navdata


def test_too_late_is_dropped_and_counted_and_the_history_is_bounded():
    estimator = _estimator(history_s=0.5, history_max_entries=16)
    for k in range(100):
        estimator.add_navdata(_nav(k / 30.0))
    assert len(estimator._entries) <= 16
    estimator.add_marker_fix(_fix(0.5, (0.0, 0.0, 1.0)))
    assert estimator.counters.too_late == 1 and not estimator.vision_locked


def test_non_finite_measurements_are_ignored():
    estimator = _estimator()
    estimator.add_navdata(_nav(0.0, (math.nan, 0.0, 0.0)))
    estimator.add_marker_fix(_fix(0.0, (math.inf, 0.0, 1.0)))
    assert estimator.counters.navdata == 0 and estimator.counters.fixes == 0


def _synthetic_fixes(seed: int):
    rng = np.random.default_rng(seed)

    def source(truth, nav):
        z = truth.position_g_m[2]
        if z < 0.3 or np.hypot(*truth.position_g_m[:2]) > 0.35 * z:
            return None  # not in view
        position = truth.position_g_m + rng.normal(0.0, [0.005 * z, 0.005 * z, 0.008 * z])
        return _fix(truth.t_s, position, yaw=wrap_angle(truth.yaw_rad + rng.normal(0.0, 0.01)))

    return source


def test_scripted_flight_delay_aware_beats_fusing_on_arrival():
    aware = fly(_estimator(), landing_flight(), _synthetic_fixes(1), seed=1)
    naive = fly(_estimator(delay_compensation=False), landing_flight(), _synthetic_fixes(1), seed=1)
    assert aware.marker_seen.sum() > 300
    assert aware.rmse_m() <= 0.03
    assert aware.rmse_m() < 0.75 * naive.rmse_m()


def test_dead_reckoning_drift_over_10_s_is_bounded():
    # Exact guess, so the error at the end is the drift of integrated optical flow alone.
    record = fly(_estimator(marker_guess_m=(2.0, 2.0)), dead_reckoning_flight(10.0), lambda truth, nav: None, seed=2)
    drift = np.linalg.norm(record.estimate_position_g_m[-1, :2] - record.truth_position_g_m[-1, :2])
    assert 0.0 < drift < 0.3
