"""The estimator's horizontal disturbance state (estimation/kalman.py, `DisturbanceState`): learnt
from the tilt model vs the optical flow, it converges to a constant wind; disabled it does not run."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from autoland.config import ConfigError
from autoland.control.autopilot import Autopilot
from autoland.estimation.kalman import LandingEstimator, thrust_direction_g
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime
from autoland.types import NavSample

CONFIG = load_config()
NAVDATA_HZ = 15.0  # the demo mode's rate (config: server.navdata_demo_hz)


STEADY_WIND_TIME_CONSTANT_S = 60.0  # a disturbance that holds: the random walk barely pulled back


def _estimator(enabled: bool = True, time_constant_s: float = STEADY_WIND_TIME_CONSTANT_S) -> LandingEstimator:
    params = CONFIG.estimator
    disturbance = dataclasses.replace(params.disturbance, enabled=enabled, time_constant_s=time_constant_s)
    return LandingEstimator(dataclasses.replace(params, disturbance=disturbance), (0.0, 0.0))


def _fly_in_wind(estimator: LandingEstimator, wind_g: Any, duration_s: float, seed: int,
                 flow_noise_m_s: float = 0.03, yaw_rad: float = 0.7) -> list[tuple[float, Any, np.ndarray]]:
    """A drone of the nominal model (v' = (K f + w - v) / tau_v, the simulator's) tilting in a slow
    pattern in a wind (constant, or a function of time), navdata at 15 Hz with seeded flow noise;
    (t, disturbance, wind) per sample."""
    nominal = CONFIG.estimator.identification.nominal
    gain, tau_v = nominal.velocity_gain_m_s, nominal.velocity_time_constant_s
    rng = np.random.default_rng(seed)
    velocity = np.zeros(2)
    dt = 1.0 / NAVDATA_HZ
    out = []
    previous_force = None
    for k in range(int(duration_s * NAVDATA_HZ)):
        t = k * dt
        wind = np.asarray(wind_g(t) if callable(wind_g) else wind_g)
        roll, pitch = 0.03 * math.sin(2 * math.pi * t / 3.0), 0.03 * math.cos(2 * math.pi * t / 4.0)
        force = np.array(thrust_direction_g(roll, pitch, yaw_rad))
        a = math.exp(-dt / tau_v)
        mean_force = force if previous_force is None else 0.5 * (force + previous_force)
        velocity = a * velocity + (1 - a) * (gain * mean_force + wind)
        previous_force = force
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        body = (c * velocity[0] + s * velocity[1], -s * velocity[0] + c * velocity[1])  # level: body = yawed G
        flow = (body[0] + flow_noise_m_s * rng.standard_normal(), body[1] + flow_noise_m_s * rng.standard_normal())
        estimator.add_navdata(NavSample(t, 1, 3, 80.0, roll, pitch, yaw_rad, 1.0, (flow[0], flow[1], 0.0)))
        estimate = estimator.estimate(t)
        out.append((t, estimate.disturbance_g_m_s, wind))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_disturbance_converges_to_a_constant_wind_within_3_cm_s_in_8_s(seed):
    wind = (0.15, -0.10)
    samples = _fly_in_wind(_estimator(), wind, duration_s=12.0, seed=seed)
    errors = [float(np.hypot(*(d - w))) for t, d, w in samples if t >= 8.0]
    # Flow noise of 3 cm/s per report: on average within 3 cm/s (measured ~2), every report within 6.
    assert float(np.mean(errors)) < 0.03, f"disturbance error after 8 s: mean {np.mean(errors):.3f} m/s"
    assert max(errors) < 0.06, f"disturbance error after 8 s: max {max(errors):.3f} m/s"
    # It is a learning, not a start: the first second is far off.
    assert float(np.hypot(*(samples[5][1] - samples[5][2]))) > 0.05


def _gust(seed: int, std_m_s: float, time_constant_s: float, duration_s: float):
    """An Ornstein-Uhlenbeck gust per axis (the simulator's, autoland/sim/world.py), sampled at 15 Hz."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / NAVDATA_HZ
    a = dt / time_constant_s
    gust = np.zeros((int(duration_s * NAVDATA_HZ) + 1, 2))
    for k in range(1, len(gust)):
        gust[k] = gust[k - 1] - a * gust[k - 1] + std_m_s * math.sqrt(2 * a) * rng.standard_normal(2)
    return lambda t: gust[min(len(gust) - 1, int(round(t * NAVDATA_HZ)))]


@pytest.mark.parametrize("seed", [1, 2])
def test_with_the_configured_time_constant_gusts_are_tracked(seed):
    """The configured model (the harsh profile's gusts, 2 s): an Ornstein-Uhlenbeck gust of
    0.15 m/s is followed, its error well below the gust itself (what a zero estimate would leave)."""
    configured = CONFIG.estimator.disturbance.time_constant_s
    samples = _fly_in_wind(_estimator(time_constant_s=configured), _gust(seed, 0.15, 2.0, 40.0), 40.0, seed)
    late = [(d, w) for t, d, w in samples if t >= 5.0]
    error_rms = math.sqrt(np.mean([float(np.sum((d - w) ** 2)) for d, w in late]))
    gust_rms = math.sqrt(np.mean([float(np.sum(w**2)) for _, w in late]))
    assert error_rms < 0.8 * gust_rms, f"error rms {error_rms:.3f} vs gust rms {gust_rms:.3f} m/s"


def test_no_wind_no_disturbance_learnt():
    samples = _fly_in_wind(_estimator(), (0.0, 0.0), duration_s=12.0, seed=5)
    assert max(float(np.hypot(*d)) for t, d, _ in samples if t >= 8.0) < 0.06  # as the wind's accuracy


def test_disabled_the_estimate_carries_no_disturbance_and_the_filter_is_unchanged():
    on, off = _estimator(True), _estimator(False)
    _fly_in_wind(on, (0.2, 0.1), duration_s=3.0, seed=6)
    samples = _fly_in_wind(off, (0.2, 0.1), duration_s=3.0, seed=6)
    assert all(d is None for _, d, _ in samples)
    a, b = on.estimate(3.0), off.estimate(3.0)
    # The disturbance runs beside the filter: position, velocity and covariance are the same.
    np.testing.assert_array_equal(a.position_g_m, b.position_g_m)
    np.testing.assert_array_equal(a.velocity_g_m_s, b.velocity_g_m_s)
    np.testing.assert_array_equal(a.covariance, b.covariance)


def test_on_the_floor_nothing_is_learnt():
    estimator = _estimator()
    for k in range(60):  # landed: the floor holds the drone whatever the tilt
        estimator.add_navdata(NavSample(k / NAVDATA_HZ, 0, 2, 80.0, 0.02, 0.02, 0.0, 0.0, (0.0, 0.0, 0.0)))
    assert estimator.estimate(4.0).disturbance_g_m_s is None


def test_a_lockstep_flight_in_a_steady_wind_learns_it():
    """A short lock-step flight (takeoff, climb, approach, centring) in a harsh-like steady wind
    of 0.2 m/s with the harsh profile's doubled delays: the disturbance found is the world's wind."""
    config = load_config(overrides={
        "estimator": {"disturbance": {"enabled": True, "feed_forward": True,
                                      "time_constant_s": STEADY_WIND_TIME_CONSTANT_S}},
        "station": {"lockstep_frame_stride": 2},
    })
    scenario = dataclasses.replace(
        config.sim.scenario, wind_mean_g_m_s=(0.14, -0.14), gust_std_m_s=0.0, command_delay_s=0.2,
        navdata_delay_s=0.08, video_delay_s=0.2,
    )
    world = SimWorld(config, 7, scenario)
    pilot = Autopilot(config, "predictive")
    wind = np.asarray(scenario.wind_mean_g_m_s)
    errors = []  # the disturbance's error at each control step from 17 s (centring, descending)
    step = pilot.step

    def step_and_look(now_s: float):
        out = step(now_s)
        estimate = pilot.estimate
        if now_s >= 17.0 and estimate is not None and estimate.disturbance_g_m_s is not None:
            assert estimate.vision_locked
            errors.append(float(np.hypot(*(estimate.disturbance_g_m_s - wind))))
        return out

    pilot.step = step_and_look
    LockstepRuntime(config, world, pilot).run(max_time_s=21.0)  # the marker in view from ~15 s
    assert len(errors) > 30
    # In G once vision fixed it (before, the drone's heading frame, 90 deg off); the flow's bias,
    # the trim and the nominal drone model leave a few cm/s while the drone manoeuvres (measured:
    # median 6.2, worst 10.5 cm/s; a single instant, as this test once took, lands anywhere in that).
    assert float(np.median(errors)) < 0.07, f"disturbance errors {np.round(errors, 3)}"
    assert max(errors) < 0.12, f"disturbance errors {np.round(errors, 3)}"


@pytest.mark.parametrize("key, value", [("time_constant_s", 0.0), ("process_std_m_s", -0.1),
                                        ("feed_forward_gain", 1.5)])
def test_bad_disturbance_values_are_rejected_at_load(key, value):
    with pytest.raises(ConfigError, match=key):
        load_config(overrides={"estimator": {"disturbance": {key: value}}})
