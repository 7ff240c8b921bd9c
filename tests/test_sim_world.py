"""The simulated world against its configured parameters: flight model, firmware, sensors, delays."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone.states import CtrlState, DroneState
from autoland.frames import body_from_drone_attitude, body_from_drone_vector, wrap_angle
from autoland.params import load_config
from autoland.sim import world as world_module
from autoland.sim.world import Mode, SimWorld
from autoland.types import FlightAction, PilotCommand

DT = 0.005


@pytest.fixture(scope="module")
def config():
    return load_config()


def make_world(config, seed=0, **scenario_changes):
    scenario = dataclasses.replace(config.sim.scenario, **scenario_changes)
    return SimWorld(config, seed=seed, scenario=scenario)


def run(world, seconds, dt=DT):
    end = world.t_s + seconds
    while world.t_s < end - 1e-9:
        world.step(min(dt, end - world.t_s))


def airborne_world(config, seed=0, **scenario_changes):
    world = make_world(config, seed, **scenario_changes)
    world.command(FlightAction.TAKEOFF)
    run(world, 6.0)
    assert world.truth.mode is Mode.HOVERING
    return world


def horizontal_speed(world):
    return float(np.hypot(*world.truth.velocity_g_m_s[:2]))


# -- flight model -----------------------------------------------------------------------------


def test_pitch_step_gives_the_configured_time_constant_and_speed(config):
    dyn, sim = config.sim.dynamics, config.sim
    world = airborne_world(config, noise_scale=0.0, start_yaw_rad=0.0, start_position_g_m=(0.0, 0.0, 0.0))
    run(world, 2.0)  # settle the takeoff
    assert horizontal_speed(world) < 0.01
    fraction = 0.2  # a small command: below the tilt limit
    assert dyn.tilt_gain_rad_per_unit * fraction < sim.euler_angle_max_rad
    expected_speed = dyn.velocity_per_sin_tilt_m_s * math.sin(fraction * dyn.tilt_gain_rad_per_unit)
    t0 = world.t_s
    world.pcmd(PilotCommand(hover=False, pitch=-fraction))  # nose down: forward
    times, speeds = [], []
    while world.t_s < t0 + 12.0:
        world.step(DT)
        times.append(world.t_s - t0)
        speeds.append(world.truth.velocity_g_m_s[0])  # yaw 0: forward is +x_G
    times, speeds = np.array(times), np.array(speeds)
    final = speeds[-1]
    assert final == pytest.approx(expected_speed, rel=0.10)
    # Response of delays + tilt lag + velocity lag: the 63 % point sits at delays + tau_tilt + tau_v.
    dead_s = world.scenario.command_delay_s + dyn.command_dead_time_s
    t63 = times[np.argmax(speeds >= (1 - math.exp(-1)) * final)]
    measured_tau = t63 - dead_s - dyn.tilt_time_constant_s
    assert measured_tau == pytest.approx(dyn.velocity_time_constant_s, rel=0.10)
    # Nothing happens before the link's delay and the firmware's dead time have passed ...
    assert np.all(np.abs(speeds[times < dead_s - DT]) < 1e-6)
    # ... and it has started one substep later.
    assert np.all(np.abs(speeds[times > dead_s + 2 * DT]) > 0.0)


@pytest.mark.parametrize(
    "command, direction_g",
    [
        (PilotCommand(hover=False, pitch=-0.3), (0.0, 1.0)),  # forward = nose direction = +y_G at yaw 90 deg
        (PilotCommand(hover=False, roll=0.3), (1.0, 0.0)),  # right of a nose along +y_G is +x_G
    ],
)
def test_pcmd_signs_move_the_drone_the_drones_way(config, command, direction_g):
    world = airborne_world(config, noise_scale=0.0, start_yaw_rad=math.pi / 2)
    start = world.truth.position_g_m[:2].copy()
    world.pcmd(command)
    run(world, 3.0)
    moved = world.truth.position_g_m[:2] - start
    assert float(np.dot(moved, direction_g)) > 0.5
    assert abs(float(moved[0] * direction_g[1] - moved[1] * direction_g[0])) < 0.05


def test_yaw_and_gaz_follow_their_maxima(config):
    world = airborne_world(config, noise_scale=0.0)
    yaw0, z0 = world.truth.yaw_rad, world.truth.height_m
    world.pcmd(PilotCommand(hover=False, yaw=0.5, gaz=0.5))  # clockwise, climbing
    run(world, 1.5)
    assert wrap_angle(world.truth.yaw_rad - yaw0) < -1.0  # clockwise from above is negative in G
    run(world, 2.5)
    truth = world.truth
    assert truth.yaw_rate_rad_s == pytest.approx(-0.5 * config.sim.control_yaw_rad_s, rel=0.02)
    assert truth.velocity_g_m_s[2] == pytest.approx(0.5 * config.sim.dynamics.climb_rate_per_gaz_m_s, rel=0.02)
    assert truth.height_m > z0 + 0.8


def test_flag_0_brings_the_drone_to_rest_with_small_drift(config):
    world = airborne_world(config, seed=4)
    world.pcmd(PilotCommand(hover=False, pitch=-0.6, roll=0.3))
    run(world, 4.0)
    assert horizontal_speed(world) > 1.5
    world.pcmd(PilotCommand.hovering())
    run(world, 3.5)
    assert world.truth.mode is Mode.HOVERING
    assert horizontal_speed(world) < 0.08
    held = world.truth.position_g_m.copy()
    speeds = []
    for _ in range(50):
        run(world, 0.1)
        speeds.append(horizontal_speed(world))
    drift = world.truth.position_g_m - held
    assert max(speeds) < 0.1
    assert 0.0 < float(np.hypot(*drift[:2])) < 0.3  # it drifts, a little (the optical-flow bias)
    assert abs(drift[2]) < 0.05  # and holds its height


def _naive_pid_flight(config, feedback, seed, seconds=30.0):
    """The paper's eq. 18-21 PID, continuous, position error (G) -> tilt fraction, every 30 ms."""
    gains = config.control.approach
    world = make_world(config, seed, start_position_g_m=(-1.0, 0.0, 0.0), start_yaw_rad=0.0)
    world.command(FlightAction.TAKEOFF)
    run(world, 6.0)
    period = 0.03
    target = np.zeros(2)
    estimate = np.array([-1.0, 0.0])  # dead reckoning from the known takeoff point
    integral = np.zeros(2)
    xs = []
    t_start = world.t_s
    while world.t_s < t_start + seconds:
        report = world.navdata_report()  # delayed, noisy, biased
        _, _, yaw = body_from_drone_attitude(report.theta_rad, report.phi_rad, report.psi_rad)
        v_body = body_from_drone_vector(report.vx_m_s, report.vy_m_s, report.vz_m_s)
        c, s = math.cos(yaw), math.sin(yaw)
        v_g = np.array([c * v_body[0] - s * v_body[1], s * v_body[0] + c * v_body[1]])
        estimate = estimate + v_g * period
        if feedback == "true":
            position = world.pose_at(report.t_capture_s)[1][:2]  # truth, as delayed as navdata
        else:
            position = estimate
        error = target - position
        integral += error * period
        u_g = gains.kp * error + gains.ki * integral - gains.kd * v_g
        u_body = np.array([c * u_g[0] + s * u_g[1], -s * u_g[0] + c * u_g[1]])
        pitch, roll = float(np.clip(-u_body[0], -1, 1)), float(np.clip(-u_body[1], -1, 1))
        world.pcmd(PilotCommand(hover=False, pitch=pitch, roll=roll))
        world.step(period)
        xs.append(world.truth.position_g_m[0])
    return np.array(xs)


@pytest.mark.parametrize("feedback, seed", [("navdata", 3), ("true", 11)])
def test_naive_pid_overshoots_and_oscillates_like_figure_12(config, feedback, seed):
    xs = _naive_pid_flight(config, feedback, seed)
    signs = np.sign(xs[np.abs(xs) > 0.02])
    crossings = int(np.count_nonzero(np.diff(signs)))
    first_peak = xs.max()
    after_first_peak = xs[int(np.argmax(xs)) :]
    assert first_peak > 0.3  # overshoots the marker by more than 30 % of the 1 m move
    assert after_first_peak.min() < -0.1  # swings back past it
    assert crossings >= 3  # and around it again and again


# -- firmware states --------------------------------------------------------------------------


def _majors(world, seconds):
    seen = []
    end = world.t_s + seconds
    while world.t_s < end:
        world.step(DT)
        major = world.navdata_report().ctrl_state_major
        if not seen or seen[-1] != major:
            seen.append(major)
    return seen


def test_takeoff_fly_land_state_sequence(config):
    world = make_world(config)
    report = world.navdata_report()
    assert report.ctrl_state_major == CtrlState.LANDED and not report.state_word & DroneState.FLYING
    world.command(FlightAction.TAKEOFF)
    assert _majors(world, 6.0) == [CtrlState.LANDED, CtrlState.TAKING_OFF, CtrlState.HOVERING]
    assert world.truth.height_m == pytest.approx(config.sim.flight.takeoff_height_m, abs=0.1)
    assert world.navdata_report().state_word & DroneState.FLYING
    world.pcmd(PilotCommand(hover=False, pitch=-0.1))
    assert _majors(world, 1.0) == [CtrlState.HOVERING, CtrlState.FLYING]
    world.command(FlightAction.LAND)
    assert _majors(world, 6.0) == [CtrlState.FLYING, CtrlState.LANDING, CtrlState.LANDED]
    touchdown = world.touchdown
    assert touchdown is not None and touchdown.cause == "land"
    assert 0.05 < touchdown.descent_speed_m_s < config.sim.flight.land_descent_speed_m_s
    assert not world.navdata_report().state_word & DroneState.FLYING
    assert not world.truth.motors_on and world.truth.height_m == 0.0


def test_emergency_cuts_the_motors_and_the_drone_falls(config):
    world = airborne_world(config, noise_scale=0.0)
    height = world.truth.height_m
    where = world.truth.position_g_m.copy()
    world.command(FlightAction.EMERGENCY)
    run(world, 1.5)
    touchdown = world.touchdown
    assert touchdown.cause == "emergency"
    g = config.sim.flight.gravity_m_s2
    assert touchdown.descent_speed_m_s == pytest.approx(math.sqrt(2 * g * height), rel=0.05)
    fall_time = math.sqrt(2 * height / g)
    assert touchdown.t_s == pytest.approx(6.0 + world.scenario.command_delay_s + fall_time, abs=0.02)
    assert np.hypot(*(touchdown.position_g_m - where)[:2]) < 0.05
    report = world.navdata_report()
    assert report.state_word & DroneState.EMERGENCY and report.ctrl_state_major == CtrlState.DEFAULT
    world.command(FlightAction.TAKEOFF)  # refused while in emergency
    run(world, 1.0)
    assert world.truth.height_m == 0.0 and world.truth.mode is Mode.EMERGENCY
    world.command(FlightAction.RESET_EMERGENCY)
    run(world, 0.5)
    report = world.navdata_report()
    assert not report.state_word & DroneState.EMERGENCY and report.ctrl_state_major == CtrlState.LANDED
    world.command(FlightAction.TAKEOFF)
    run(world, 6.0)
    assert world.truth.mode is Mode.HOVERING


def test_touchdown_is_scored_where_it_touches(config):
    world = airborne_world(config, start_position_g_m=(0.3, -0.2, 0.0), start_yaw_rad=0.4 + 2 * math.pi)
    world.command(FlightAction.LAND)
    last_airborne = world.truth
    while world.touchdown is None:
        last_airborne = world.truth
        world.step(DT)
        assert world.t_s < 20.0
    touchdown = world.touchdown
    assert last_airborne.height_m < 0.01
    assert np.hypot(*(touchdown.position_g_m - last_airborne.position_g_m)[:2]) < 0.005
    assert touchdown.distance_to_marker_m == pytest.approx(float(np.hypot(*touchdown.position_g_m[:2])))
    assert touchdown.yaw_error_rad == pytest.approx(wrap_angle(last_airborne.yaw_rad), abs=1e-3)
    assert abs(touchdown.yaw_error_rad - 0.4) < 0.05  # no yaw command: it kept its heading (wrapped)
    assert last_airborne.t_s <= touchdown.t_s <= world.t_s


def test_ground_effect_cushions_descents_below_its_height(config):
    world = airborne_world(config, noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False, gaz=-0.5))
    descent = {}
    while world.truth.height_m > config.sim.flight.altitude_min_m + 0.02:
        world.step(DT)
        height = world.truth.height_m
        for mark in (0.5, 0.1):
            if mark not in descent and height < mark:
                descent[mark] = -world.truth.velocity_g_m_s[2]
        assert world.t_s < 20.0
    assert descent[0.1] < 0.8 * descent[0.5]
    run(world, 3.0)
    assert world.truth.height_m == pytest.approx(config.sim.flight.altitude_min_m, abs=0.01)
    assert world.touchdown is None  # gaz alone never lands it


# -- sensors, delays, config ------------------------------------------------------------------


def perfect_sensors(config):
    """The config with the sensors' systematic errors off too (noise_scale 0 removes the random ones)."""
    sensors = dataclasses.replace(config.sim.sensors, flow_scale=1.0, height_lag_s=0.0)
    return dataclasses.replace(config, sim=dataclasses.replace(config.sim, sensors=sensors))


def test_navdata_reports_the_state_of_the_navdata_delay_ago_in_frame_d(config):
    config = perfect_sensors(config)
    world = airborne_world(config, noise_scale=0.0, start_yaw_rad=0.7, reported_yaw_at_start_rad=0.2)
    world.pcmd(PilotCommand(hover=False, pitch=-0.4, roll=0.2, gaz=0.3, yaw=0.2))
    past = {}
    for _ in range(400):
        world.step(DT)
        past[round(world.t_s, 6)] = world.truth
    report = world.navdata_report()
    assert report.t_capture_s == pytest.approx(world.t_s - world.scenario.navdata_delay_s, abs=1e-9)
    then = past[round(report.t_capture_s, 6)]
    roll, pitch, yaw = body_from_drone_attitude(report.theta_rad, report.phi_rad, report.psi_rad)
    assert (roll, pitch) == pytest.approx((then.roll_rad, then.pitch_rad), abs=1e-9)
    assert wrap_angle(yaw - (then.yaw_rad - 0.7 + 0.2)) == pytest.approx(0.0, abs=1e-9)
    v_body = then.ground_from_body.T @ then.velocity_g_m_s
    assert body_from_drone_vector(report.vx_m_s, report.vy_m_s, report.vz_m_s) == pytest.approx(tuple(v_body), abs=1e-9)
    assert report.altitude_m == pytest.approx(then.height_m, abs=1e-9)
    assert report.ctrl_state == (CtrlState.FLYING << 16)
    with pytest.raises(ValueError):
        world.navdata_report(world.t_s + 1.0)


def test_sensor_noise_and_bias_are_there_and_scaled(config):
    world = airborne_world(config, seed=2)
    samples = []
    for _ in range(300):
        world.step(0.02)
        report = world.navdata_report()
        samples.append((report.vx_m_s, report.altitude_m))
    vx, height = np.array(samples).T
    s = config.sim.sensors
    assert 0.5 * s.flow_noise_m_s < np.std(np.diff(vx)) / math.sqrt(2) < 2 * s.flow_noise_m_s
    assert 0.5 * s.height_noise_m < np.std(np.diff(height)) / math.sqrt(2) < 2 * s.height_noise_m
    quiet = airborne_world(config, seed=2, noise_scale=0.0)
    run(quiet, 2.0)
    assert quiet.navdata_report().vx_m_s == pytest.approx(quiet.navdata_report().vx_m_s)  # same tick, same value
    assert abs(quiet.navdata_report().vx_m_s) < 1e-4  # no noise: what is left of the takeoff


def test_battery_drains_and_raises_the_low_flag(config):
    low = config.sim.sensors.battery_low_pct
    world = airborne_world(config, start_battery_pct=low + 1.5)
    assert not world.navdata_report().state_word & DroneState.BATTERY_LOW
    run(world, 1.0 / config.sim.sensors.battery_flying_drain_pct_s)
    report = world.navdata_report()
    assert report.battery_pct < low and report.state_word & DroneState.BATTERY_LOW
    grounded = make_world(config, start_battery_pct=low - 1.0)
    grounded.command(FlightAction.TAKEOFF)
    run(grounded, 3.0)
    assert grounded.truth.mode is Mode.LANDED  # the firmware refuses to take off


def test_wind_carries_a_drone_that_does_not_lean_into_it(config):
    world = airborne_world(config, noise_scale=0.0, wind_mean_g_m_s=(0.5, 0.0))
    world.pcmd(PilotCommand(hover=False))  # level, ignoring the wind
    run(world, 10.0)
    assert world.truth.velocity_g_m_s[0] == pytest.approx(0.5, rel=0.05)


def test_set_config_changes_the_maxima_and_rejects_nonsense(config):
    world = airborne_world(config, noise_scale=0.0, start_yaw_rad=0.0)
    assert world.set_config("control:euler_angle_max", "0.1")
    world.pcmd(PilotCommand(hover=False, pitch=-1.0))
    run(world, 12.0)
    expected = config.sim.dynamics.velocity_per_sin_tilt_m_s * math.sin(0.1)
    assert world.truth.velocity_g_m_s[0] == pytest.approx(expected, rel=0.02)
    assert not world.set_config("control:euler_angle_max", "fast")
    assert not world.set_config("control:euler_angle_max", "3.0")
    assert world.euler_angle_max_rad == 0.1
    assert world.set_config("control:control_vz_max", "1000") and world.control_vz_max_m_s == 1.0
    assert world.set_config("video:video_channel", "1") and world.video_channel == 1
    assert not world.set_config("general:navdata_demo", "TRUE")  # remembered, not the world's business
    assert world.config_values["general:navdata_demo"] == "TRUE"


def test_flat_trim_only_on_the_floor_and_removes_the_level_error(config):
    world = make_world(config, seed=5, noise_scale=3.0)
    world.flat_trim()
    run(world, 0.2)
    assert world.flat_trims == 1
    world.command(FlightAction.TAKEOFF)
    run(world, 5.0)
    world.flat_trim()
    run(world, 0.2)
    assert world.flat_trims == 1  # ignored in flight
    # Trimmed and told to stay level, it does not accelerate.
    world.pcmd(PilotCommand(hover=False))
    run(world, 1.0)
    before = horizontal_speed(world)
    run(world, 4.0)
    assert horizontal_speed(world) < before + 0.05


def test_untrimmed_drone_flies_off_level(config):
    untrimmed = airborne_world(config, seed=5, noise_scale=3.0)
    untrimmed.pcmd(PilotCommand(hover=False))
    run(untrimmed, 8.0)
    assert horizontal_speed(untrimmed) > 0.1  # its IMU believes level when it is not


def test_same_seed_same_flight_and_rendering_does_not_change_it(config):
    def fly(seed, render):
        world = make_world(config, seed, gust_std_m_s=0.3)
        world.command(FlightAction.TAKEOFF)
        frames = []
        for i in range(int(7.0 / 0.01)):
            if i == 600:
                world.pcmd(PilotCommand(hover=False, pitch=-0.2))
            world.step(0.01)
            if render and i % 50 == 0:
                frames.append(world.render_bottom())
        return world.navdata_report(), world.truth.position_g_m, frames

    a_report, a_position, a_frames = fly(7, render=True)
    b_report, b_position, b_frames = fly(7, render=True)
    c_report, c_position, _ = fly(7, render=False)
    d_report, _, d_frames = fly(8, render=True)
    assert a_report == b_report and np.array_equal(a_position, b_position)
    assert all(np.array_equal(x, y) for x, y in zip(a_frames, b_frames, strict=True))
    assert a_report == c_report and np.array_equal(a_position, c_position)
    assert a_report != d_report
    assert not np.array_equal(a_frames[-1], d_frames[-1])


def test_bottom_frame_is_the_pose_of_the_video_delay_ago(config):
    world = airborne_world(config, start_position_g_m=(0.0, 0.0, 0.0), noise_scale=0.0)
    world.pcmd(PilotCommand(hover=False, roll=0.5, yaw=0.5))
    run(world, 1.0)
    frame = world.bottom_frame()
    assert frame.gray.shape == (config.camera.height_px, config.camera.width_px) and frame.gray.dtype == np.uint8
    assert frame.t_capture_s == pytest.approx(world.t_s - world.scenario.video_delay_s)
    r_gb, position = world.pose_at(frame.t_capture_s)
    assert np.array_equal(frame.gray, world.renderer.render(r_gb, position, None)) is False  # noise on
    clean = world.renderer.render(r_gb, position, None)
    assert np.mean(np.abs(frame.gray.astype(float) - clean)) < 5.0  # only the sensor noise differs
    now_pose = world.renderer.render(world.truth.ground_from_body, world.truth.position_g_m, None)
    assert np.mean(np.abs(now_pose.astype(float) - clean)) > np.mean(np.abs(frame.gray.astype(float) - clean))


def test_scenario_marker_offset_matches_the_control_default(config):
    assert config.sim.scenario.marker_offset_from_takeoff_m() == pytest.approx(config.control.marker_guess_m, abs=1e-4)
    world = make_world(config, start_position_g_m=(-0.5, 0.0, 0.0), start_yaw_rad=0.0)
    assert world.scenario.marker_offset_from_takeoff_m() == pytest.approx((0.5, 0.0))


def test_bad_inputs_are_refused_clearly(config):
    world = make_world(config)
    with pytest.raises(ValueError, match="dt_s"):
        world.step(-0.1)
    with pytest.raises(ValueError, match="dt_s"):
        world.step(float("nan"))
    with pytest.raises(TypeError):
        world.command("takeoff")
    with pytest.raises(ValueError, match="start_position_g_m"):
        make_world(config, start_position_g_m=(0.0, 0.0, -1.0))
    world.pcmd(PilotCommand(hover=False, pitch=float("nan")))  # from the wire: dropped, never applied
    world.command(FlightAction.TAKEOFF)
    run(world, 6.0)
    assert np.all(np.isfinite(world.truth.position_g_m))


def test_history_and_command_queue_stay_bounded(config):
    world = make_world(config)
    for _ in range(5000):
        world.pcmd(PilotCommand(hover=False, pitch=-0.1))
    assert len(world._pending) <= world_module._PENDING_MAX and world.commands_dropped > 0
    for _ in range(3000):
        world.step(0.0002)
    assert len(world._history) <= world_module._HISTORY_MAX_SAMPLES
    run(world, 3.0)
    span = world._history[-1].t - world._history[0].t
    assert span <= world._history_s + config.sim.dynamics.max_substep_s + 1e-9


# -- wire-fed inputs never take the world down -------------------------------------------------


_CONFIG_KEYS = st.sampled_from(
    ["control:euler_angle_max", "control:control_vz_max", "control:control_yaw", "control:altitude_max",
     "control:altitude_min", "video:video_channel", "general:navdata_demo"]
) | st.text(max_size=40)
_CONFIG_VALUES = st.text(max_size=30) | st.floats(allow_nan=True, allow_infinity=True).map(str) | st.integers().map(str)


@settings(max_examples=150, deadline=None)
@given(pairs=st.lists(st.tuples(_CONFIG_KEYS, _CONFIG_VALUES), max_size=8))
def test_set_config_takes_any_text_and_keeps_the_maxima_sane(config, pairs):
    world = make_world(config)
    for key, value in pairs:
        assert world.set_config(key, value) in (True, False)
    assert 0.0 < world.euler_angle_max_rad <= 0.52 and math.isfinite(world.control_vz_max_m_s)
    assert 0.0 < world.control_yaw_rad_s and world.altitude_min_m <= world.altitude_max_m
    assert world.video_channel in (0, 1)
    assert len(world.config_values) <= world_module._CONFIG_MAX_KEYS


_FRACTIONS = st.floats(allow_nan=True, allow_infinity=True, width=32)


@pytest.fixture(scope="module")
def hovering_world(config):
    return airborne_world(config)


@settings(max_examples=40, deadline=None)
@given(commands=st.lists(st.tuples(st.booleans(), _FRACTIONS, _FRACTIONS, _FRACTIONS, _FRACTIONS),
                         min_size=1, max_size=6))
def test_any_pcmd_leaves_the_state_finite_and_the_tilt_bounded(config, hovering_world, commands):
    world = copy.deepcopy(hovering_world)
    for hover, roll, pitch, gaz, yaw in commands:
        world.pcmd(PilotCommand(hover=hover, roll=roll, pitch=pitch, gaz=gaz, yaw=yaw))
        run(world, 0.3, dt=0.01)
    truth = world.truth
    assert np.all(np.isfinite(truth.position_g_m)) and np.all(np.isfinite(truth.velocity_g_m_s))
    limit = config.sim.euler_angle_max_rad + 0.05
    assert abs(truth.roll_rad) <= limit and abs(truth.pitch_rad) <= limit
    assert 0.0 <= truth.height_m <= config.sim.flight.altitude_max_m + 0.1
