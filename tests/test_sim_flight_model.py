"""The flight model fitted to the real AR.Drone 2.0: tilt relation, dead time, release hold, hover
braking, optical-flow scale, ultrasound lag and outliers, yaw drift; the world against the pure model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autoland.params import load_config
from autoland.sim.flight_model import FlightModel, FlightState, simulate_pcmd
from autoland.sim.world import Mode, SimWorld
from autoland.types import FlightAction, PilotCommand

DT = 0.005


@pytest.fixture(scope="module")
def config():
    return load_config()


def with_sensors(config, **changes):
    sensors = dataclasses.replace(config.sim.sensors, **changes)
    return dataclasses.replace(config, sim=dataclasses.replace(config.sim, sensors=sensors))


def make_world(config, seed=0, **scenario_changes):
    scenario = dataclasses.replace(config.sim.scenario, **scenario_changes)
    return SimWorld(config, seed=seed, scenario=scenario)


def run(world, seconds):
    end = world.t_s + seconds
    while world.t_s < end - 1e-9:
        world.step(min(DT, end - world.t_s))


def airborne(config, seed=0, **scenario_changes):
    scenario_changes.setdefault("start_position_g_m", (0.0, 0.0, 0.0))
    scenario_changes.setdefault("start_yaw_rad", 0.0)
    world = make_world(config, seed, **scenario_changes)
    world.command(FlightAction.TAKEOFF)
    run(world, 8.0)
    assert world.truth.mode is Mode.HOVERING
    return world


# -- the tilt relation ------------------------------------------------------------------------


def test_small_commands_tilt_by_the_gain_and_large_ones_by_the_limit(config):
    model = FlightModel.from_sim_params(config.sim)
    gain, limit = config.sim.dynamics.tilt_gain_rad_per_unit, config.sim.euler_angle_max_rad
    assert gain > limit  # the real drone: more tilt per unit than euler_angle_max for small commands
    assert model.tilt_target_rad(0.1) == pytest.approx(0.1 * gain)
    assert model.tilt_target_rad(-0.1) == pytest.approx(-0.1 * gain)
    assert model.tilt_target_rad(1.0) == pytest.approx(limit)
    assert model.tilt_target_rad(-5.0) == pytest.approx(-limit)
    assert model.attitude_targets(0.1, -0.1) == pytest.approx((0.1 * gain, 0.1 * gain))  # pitch < 0: nose down


@pytest.mark.parametrize("command", [0.1, 1.0])
def test_the_world_flies_the_tilt_relation(config, command):
    world = airborne(config, noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False, roll=command))
    run(world, 2.0)
    expected = min(config.sim.dynamics.tilt_gain_rad_per_unit * command, config.sim.euler_angle_max_rad)
    assert world.truth.roll_rad == pytest.approx(expected, rel=1e-3)


def test_euler_angle_max_sent_by_at_config_scales_the_gain_and_sets_the_limit(config):
    world = airborne(config, noise_scale=0.0)
    assert world.set_config("control:euler_angle_max", "0.1")
    model = world.flight_model
    ratio = 0.1 / config.sim.euler_angle_max_rad
    assert model.tilt_limit_rad == pytest.approx(0.1)
    assert model.tilt_gain_rad_per_unit == pytest.approx(config.sim.dynamics.tilt_gain_rad_per_unit * ratio)
    world.pcmd(PilotCommand(hover=False, pitch=-1.0))
    run(world, 2.0)
    assert world.truth.pitch_rad == pytest.approx(0.1, rel=1e-3)  # the limit is the new maximum
    world.pcmd(PilotCommand(hover=False, pitch=-0.05))
    run(world, 2.0)
    assert world.truth.pitch_rad == pytest.approx(0.05 * model.tilt_gain_rad_per_unit, rel=1e-3)
    # control_vz_max and control_yaw likewise.
    assert world.set_config("control:control_vz_max", "350")
    assert world.flight_model.climb_rate_per_gaz_m_s == pytest.approx(
        config.sim.dynamics.climb_rate_per_gaz_m_s * 0.35 / config.sim.control_vz_max_m_s)
    assert world.set_config("control:control_yaw", "1.0")
    world.pcmd(PilotCommand(hover=False, yaw=-1.0))
    run(world, 1.5)
    assert world.truth.yaw_rate_rad_s == pytest.approx(1.0, rel=1e-3)


# -- dead time --------------------------------------------------------------------------------


def test_a_pcmd_acts_after_the_link_delay_and_the_firmware_dead_time(config):
    world = airborne(config, noise_scale=0.0)
    t0 = world.t_s
    world.pcmd(PilotCommand(hover=False, roll=0.2))
    dead_s = world.scenario.command_delay_s + config.sim.dynamics.command_dead_time_s
    assert config.sim.dynamics.command_dead_time_s > 0.0
    times, rolls = [], []
    while world.t_s < t0 + dead_s + 0.3:
        world.step(DT)
        times.append(world.t_s - t0)
        rolls.append(world.truth.roll_rad)
    times, rolls = np.array(times), np.array(rolls)
    residual = abs(rolls[0]) + 1e-9  # what is left of the takeoff's hover
    assert np.all(np.abs(rolls[times <= dead_s - 1e-9]) <= residual)
    assert np.all(rolls[times >= dead_s + DT] > 1e-4)
    # An action (takeoff, land) has only the link's delay.
    world.command(FlightAction.LAND)
    run(world, world.scenario.command_delay_s + DT)
    assert world.truth.mode is Mode.LANDING


def test_simulate_pcmd_honours_the_dead_time(config):
    model = FlightModel.from_sim_params(config.sim)
    t = np.arange(0.0, 1.0, 0.01)
    u = np.zeros((len(t), 4))
    u[t >= 0.2, 0] = 0.2
    out = simulate_pcmd(model, t, u, FlightState(z=1.0))
    roll = out[:, FlightState.FIELDS.index("roll")]
    moving = t[np.argmax(np.abs(roll) > 0)]
    assert moving == pytest.approx(0.2 + model.command_dead_time_s, abs=0.011)


# -- the vertical loop ------------------------------------------------------------------------


def test_gaz_released_overshoots_then_comes_back_towards_the_release_altitude(config):
    world = airborne(config, noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False, gaz=0.5))
    run(world, 2.0)
    speed = world.truth.velocity_g_m_s[2]
    assert speed == pytest.approx(0.5 * config.sim.dynamics.climb_rate_per_gaz_m_s, rel=0.02)
    released_at = world.truth.height_m
    world.pcmd(PilotCommand(hover=False))  # gaz 0, flag 1
    heights, times = [], []
    t0 = world.t_s
    while world.t_s < t0 + 6.0:
        world.step(DT)
        heights.append(world.truth.height_m)
        times.append(world.t_s - t0)
    heights, times = np.array(heights), np.array(times)
    peak = int(np.argmax(heights))
    overshoot = heights[peak] - released_at
    # Real (UFV, flag 1): overshoot ~0.45 s x the release speed with its 0.30 s dead time; ours has 0.2 s.
    assert 0.25 * speed < overshoot < 0.5 * speed
    back = heights[peak] - heights[np.searchsorted(times, times[peak] + 1.8)]
    assert 0.25 * overshoot < back < 0.7 * overshoot  # "about half of it comes back within 1.8 s"
    assert abs(heights[-1] - heights[-200]) < 0.002  # then it holds
    assert heights[-1] > released_at  # the dead time's climb is kept: the firmware holds where it heard gaz 0
    assert world.truth.mode is Mode.FLYING


# -- the own hover ----------------------------------------------------------------------------


def test_flag_0_brakes_with_the_configured_time_constant(config):
    world = airborne(config, noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False, pitch=-0.3))
    run(world, 4.0)
    world.pcmd(PilotCommand.hovering())
    # From the moment the hover acts plus the tilt lag's settling, the speed decays exponentially.
    run(world, world.scenario.command_delay_s + config.sim.dynamics.command_dead_time_s + 0.4)
    speeds = []
    for _ in range(int(1.0 / DT)):
        world.step(DT)
        speeds.append(float(np.hypot(*world.truth.velocity_g_m_s[:2])))
    slope = np.polyfit(np.arange(len(speeds)) * DT, np.log(speeds), 1)[0]
    assert -1.0 / slope == pytest.approx(config.sim.dynamics.hover_brake_time_constant_s, rel=0.15)
    model = world.flight_model
    # The slower pole of the linearised loop sits at the configured time constant.
    g = model.hover_brake_gain * model.flow_scale
    poles = np.roots([model.velocity_time_constant_s * model.tilt_time_constant_s,
                      model.velocity_time_constant_s + model.tilt_time_constant_s, 1.0 + g])
    assert -1.0 / max(poles.real) == pytest.approx(model.hover_brake_time_constant_s, rel=1e-6)


# -- sensors ----------------------------------------------------------------------------------


def test_the_optical_flow_reads_the_velocity_times_its_scale(config):
    world = airborne(config, noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False, pitch=-0.1))
    run(world, 8.0)
    report = world.navdata_report()
    truth = world.pose_at(report.t_capture_s)  # settled: the velocity barely changes over the delay
    assert truth is not None
    v_true = world.truth.velocity_g_m_s[0]
    assert report.vx_m_s == pytest.approx(config.sim.sensors.flow_scale * v_true, rel=0.01)


def test_the_flow_scale_spreads_per_flight_around_its_mean(config):
    s = config.sim.sensors
    scales = np.array([SimWorld(config, seed=seed)._flow_scale for seed in range(200)]).ravel()
    assert np.mean(scales) == pytest.approx(s.flow_scale, rel=0.02)
    assert np.std(scales) / s.flow_scale == pytest.approx(s.flow_scale_error, rel=0.2)


def test_the_ultrasound_lags_and_has_outliers(config):
    world = airborne(config, seed=3)
    s = config.sim.sensors
    world.pcmd(PilotCommand(hover=False, gaz=0.4))  # a steady climb shows the lag as an offset
    run(world, 1.0)
    offsets = []
    for _ in range(200):
        world.step(DT)
        report = world.navdata_report()
        _, position = world.pose_at(report.t_capture_s)
        offsets.append(position[2] - report.altitude_m)
    climb = 0.4 * config.sim.dynamics.climb_rate_per_gaz_m_s
    assert np.median(offsets) / climb == pytest.approx(s.height_lag_s, rel=0.25)
    # Hovering for a minute: the fraction of readings far beyond the noise.
    world.pcmd(PilotCommand.hovering())
    run(world, 2.0)
    residuals = []
    outliers_before = world.height_outliers
    for _ in range(int(60.0 / DT)):
        world.step(DT)
        report = world.navdata_report()
        _, position = world.pose_at(report.t_capture_s)
        residuals.append(report.altitude_m - position[2])
    residuals = np.array(residuals)
    noise = np.median(np.abs(residuals)) / 0.6745
    assert noise == pytest.approx(s.height_noise_m, rel=0.3)
    far = np.mean(np.abs(residuals) > 5 * s.height_noise_m)
    assert 0.3 * s.height_outlier_fraction < far < 2.0 * s.height_outlier_fraction
    assert world.height_outliers - outliers_before > 20
    quiet = SimWorld(with_sensors(config, height_outlier_fraction=0.0), seed=3)
    assert quiet.height_outliers == 0


def test_a_known_yaw_drift_is_flown_exactly(config):
    drift = math.radians(0.2)
    world = airborne(with_sensors(config, yaw_drift_offset_rad_s=drift), noise_scale=0.0)
    first = world.navdata_report()
    run(world, 10.0)
    last = world.navdata_report()
    # psi is the drone's own (clockwise) heading: the drift shows with the frame D sign.
    assert -(last.psi_rad - first.psi_rad) == pytest.approx(drift * 10.0, rel=1e-3)


# -- the world is the pure model --------------------------------------------------------------


def test_the_world_flies_what_simulate_pcmd_predicts(config):
    world = airborne(config, noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False))  # flag 1, level, gaz released: it holds this altitude
    run(world, 3.0)
    truth = world.truth
    start = FlightState(*truth.position_g_m, *truth.velocity_g_m_s, truth.roll_rad, truth.pitch_rad,
                        truth.yaw_rad, truth.yaw_rate_rad_s)
    rng = np.random.default_rng(5)
    period, delay = 0.03, world.scenario.command_delay_s
    received, samples, states = {}, [], []
    for i in range(150):
        command = tuple(float(v) for v in rng.uniform(-0.4, 0.4, 4).round(3))
        if 60 <= i < 80:
            command = (command[0], command[1], 0.0, command[3])  # gaz released for a while
        samples.append(world.t_s)
        states.append((*world.truth.position_g_m, *world.truth.velocity_g_m_s))
        world.pcmd(PilotCommand(hover=False, roll=command[0], pitch=command[1], gaz=command[2], yaw=command[3]))
        received[world.t_s + delay] = command  # when the firmware receives it
        run(world, period)
    # One time grid: the samples and the receipts; at each instant the command last received.
    grid = sorted(set(samples) | set(received))
    commands, current = [], (0.0, 0.0, 0.0, 0.0)
    for t in grid:
        current = received.get(t, current)
        commands.append(current)
    predicted = simulate_pcmd(world.flight_model, [samples[0]] + grid, [(0.0, 0.0, 0.0, 0.0)] + commands, start)
    rows = {t: predicted[i + 1, :6] for i, t in enumerate(grid)}
    ours = np.array([rows[t] for t in samples])
    ours[0] = predicted[0, :6]
    flown = np.array(states)
    assert np.max(np.abs(ours[:, :3] - flown[:, :3])) < 1e-3
    assert np.max(np.abs(ours[:, 3:] - flown[:, 3:])) < 1e-3
