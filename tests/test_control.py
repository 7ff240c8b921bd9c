"""PID, PCMD mapping and movement slicing: the pure building blocks of the controller."""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.config import ConfigError
from autoland.control.commands import pilot_command
from autoland.control.params import PidGains
from autoland.control.perception import Situation
from autoland.control.pid import Pid
from autoland.control.strategies import MovementSlicer, make_strategy
from autoland.params import load_config


@pytest.fixture(scope="module")
def config():
    return load_config()


# ---------------------------------------------------------------- PID (eqs. 18-21, 26, 28)


def test_pid_proportional_integral_and_derivative_on_the_measurement():
    pid = Pid(PidGains(kp=0.4, ki=0.1, kd=0.5, output_limit=1.0, integral_limit=1.0))
    assert pid.update(1.0, 0.0, 0.0) == pytest.approx(0.4)  # first call: P only
    # 0.1 s later the measurement moved by 0.1: D = -kd * 1 m/s, I = ki * 1 * 0.1
    out = pid.update(1.0, 0.1, 0.1)
    assert out == pytest.approx(0.4 * 0.9 - 0.5 * 1.0 + 0.1 * 0.09)


def test_setpoint_step_gives_no_derivative_kick():
    pid = Pid(PidGains(kp=0.0, ki=0.0, kd=10.0, output_limit=1.0))
    pid.update(0.0, 0.5, 0.0)
    assert pid.update(5.0, 0.5, 0.041) == 0.0  # measurement unchanged: no D, whatever the setpoint


def test_measurement_rate_replaces_the_difference():
    pid = Pid(PidGains(kp=0.0, ki=0.0, kd=0.2, output_limit=1.0))
    assert pid.update(0.0, 0.0, 0.0, measurement_rate=0.5) == pytest.approx(-0.1)


def test_output_is_clamped_and_the_integral_does_not_wind_up():
    gains = PidGains(kp=1.0, ki=1.0, kd=0.0, output_limit=0.3, integral_limit=0.2)
    pid = Pid(gains)
    for i in range(200):  # 8 s saturated by a 2 m error
        out = pid.update(2.0, 0.0, i * 0.041)
        assert abs(out) <= 0.3
    assert pid.saturated
    # The error vanishes: without anti-windup the stored integral would push on for seconds.
    out = pid.update(0.0, 0.0, 200 * 0.041)
    assert abs(out) < 0.05


def test_integral_contribution_is_bounded():
    pid = Pid(PidGains(kp=0.0, ki=1.0, kd=0.0, output_limit=1.0, integral_limit=0.2))
    for i in range(100):
        out = pid.update(0.05, 0.0, i * 0.1)
    assert out == pytest.approx(0.2)


def test_angle_pid_wraps_the_error():
    pid = Pid(PidGains(kp=1.0, ki=0.0, kd=0.0, output_limit=10.0), angle=True)
    # From 179 deg to -179 deg is +2 deg the short way, not -358.
    assert pid.update(math.radians(-179), math.radians(179), 0.0) == pytest.approx(math.radians(2))


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-5, 5), st.floats(-5, 5), st.floats(0.001, 0.5),
    st.floats(0, 2), st.floats(0, 1), st.floats(0, 1), st.floats(0.01, 1),
)
def test_pid_output_never_exceeds_its_limit(setpoint, measurement, dt, kp, ki, kd, limit):
    pid = Pid(PidGains(kp=kp, ki=ki, kd=kd, output_limit=limit, integral_limit=0.5))
    for i in range(5):
        assert abs(pid.update(setpoint, measurement + 0.1 * i, i * dt)) <= limit + 1e-12


# ------------------------------------------------------------- PCMD signs (docs/protocol.md, section 1)


@pytest.mark.parametrize(
    "yaw_deg, demand, expect",
    [
        (0, (1, 0), {"pitch": -1}),  # nose along +x_G: +x_G is forward = nose down
        (0, (0, 1), {"roll": -1}),  # +y_G is the drone's left: negative roll
        (90, (1, 0), {"roll": 1}),  # nose along +y_G: +x_G is to its right
        (90, (0, 1), {"pitch": -1}),
        (180, (1, 0), {"pitch": 1}),  # +x_G behind it: nose up
        (-90, (1, 0), {"roll": -1}),
    ],
)
def test_ground_demand_to_pcmd_uses_the_yaw_and_the_drone_signs(yaw_deg, demand, expect):
    command = pilot_command(np.array(demand, float) * 0.5, 0.0, 0.0, math.radians(yaw_deg))
    assert not command.hover
    for name in ("roll", "pitch"):
        assert getattr(command, name) == pytest.approx(0.5 * expect.get(name, 0), abs=1e-12)


def test_climb_and_counter_clockwise_yaw_map_to_gaz_and_negative_yaw():
    command = pilot_command(np.zeros(2), 0.3, 0.4, 0.0)
    assert command.gaz == pytest.approx(0.3)
    assert command.yaw == pytest.approx(-0.4)  # yaw > 0 is clockwise for the drone


def test_commands_are_clamped_to_one():
    command = pilot_command(np.array([3.0, 0.0]), 2.0, -5.0, 0.0)
    assert (command.pitch, command.gaz, command.yaw) == (-1.0, 1.0, 1.0)


@pytest.mark.parametrize("demand, climb, yaw_rate, yaw", [
    ((math.nan, 0.0), 0.0, 0.0, 0.0), ((0.0, math.inf), 0.0, 0.0, 0.0), ((0.1, 0.0), math.nan, 0.0, 0.0),
    ((0.1, 0.0), 0.0, -math.inf, 0.0), ((0.1, 0.0), 0.0, 0.0, math.nan),
])
def test_a_non_finite_demand_is_a_hover_not_a_full_deflection(demand, climb, yaw_rate, yaw):
    assert pilot_command(np.array(demand), climb, yaw_rate, yaw).hover


# ------------------------------------------------------------- slicing (eqs. 22, 24, Figure 6)


def test_slice_plan_follows_eqs_22_and_24_with_clamps(config):
    slicer = MovementSlicer(config.control)
    p = config.control.slicing
    velocity, duration = slicer.plan(np.array([0.2, -0.05]))
    assert velocity[0] == pytest.approx(min(p.max_command, max(p.min_command, p.kp * 0.2)))
    assert velocity[1] == pytest.approx(-min(p.max_command, max(p.min_command, p.kp * 0.05)))
    assert duration[0] == pytest.approx(min(p.max_move_s, max(p.min_move_s, p.kpt * 0.2)))
    assert duration[1] == pytest.approx(min(p.max_move_s, max(p.min_move_s, p.kpt * 0.05)))
    velocity, duration = slicer.plan(np.array([p.axis_tolerance_m / 2, 5.0]))
    assert velocity[0] == 0 and duration[0] == 0  # inside its tolerance the axis does not move
    assert duration[1] == p.max_move_s and abs(velocity[1]) == p.max_command


def _situation(t, xy, v=(0.0, 0.0), fixes=()):
    return Situation(
        now_s=t, camera_xy_g_m=np.array(xy, float), velocity_xy_g_m_s=np.array(v, float), height_m=1.3,
        yaw_rad=0.0, marker_seen=True, nav_speed_m_s=float(np.hypot(*v)), radius_m=0.02, hold_radius_m=0.05,
        fixes=tuple((f[0], *f[1]) for f in fixes),
    )


def _own_hover_halts(config):
    """The paper's halt slot: the drone's own hover (flag 0)."""
    control = config.control
    return dataclasses.replace(control, slicing=dataclasses.replace(control.slicing, active_halt=False))


def test_slicing_halts_until_still_measures_during_the_halt_then_moves_for_T(config):
    slicer = MovementSlicer(_own_hover_halts(config))
    p, ph = config.control.slicing, config.control.phases
    slicer.reset(0.0)
    # Moving: halt (flag 0), no measurement yet.
    assert slicer.centre(_situation(0.0, (0.3, 0.0), v=(0.3, 0))).hover
    # Still from t = 1.0; a fix before that is ignored (taken while moving), those after it count.
    fixes = [(0.5, (9.0, 9.0))] + [(1.0 + 0.03 * (i + 1), (0.3, 0.0)) for i in range(p.measure_fixes)]
    assert slicer.centre(_situation(1.0, (0.3, 0.0), fixes=fixes)).hover
    out = slicer.centre(_situation(1.0 + ph.still_dwell_s + 0.01, (0.3, 0.0), fixes=fixes))
    assert not out.hover
    # Setpoint is the marker: error -0.3 in x, so V = -kp e clamped, for T = kpt e.
    expected_v = -min(p.max_command, max(p.min_command, p.kp * 0.3))
    assert out.demand_g[0] == pytest.approx(expected_v) and out.demand_g[1] == 0
    t_move = min(p.max_move_s, max(p.min_move_s, p.kpt * 0.3))
    start = 1.0 + ph.still_dwell_s + 0.01
    assert not slicer.centre(_situation(start + t_move - 0.01, (0.2, 0))).hover
    assert slicer.centre(_situation(start + t_move + 0.01, (0.2, 0), v=(0.2, 0))).hover  # the next halt


def test_slicing_aims_off_for_the_drift_measured_in_the_halt(config):
    p = config.control.slicing
    slicer = MovementSlicer(_own_hover_halts(config))
    slicer.reset(0.0)
    # Still (per the drone's own flow), but vision sees it drift +x at 4 cm/s, now at x = 0.10 m.
    fixes = [(0.5 + 0.033 * i, (0.10 - 0.04 * 0.033 * (p.measure_fixes - 1 - i), 0.0)) for i in range(p.measure_fixes)]
    now = fixes[-1][0]
    slicer.centre(_situation(now - 0.2, (0.1, 0.0), fixes=fixes))
    out = slicer.centre(_situation(now, (0.1, 0.0), fixes=fixes))
    assert not out.hover
    assert slicer.last_drift[0] == pytest.approx(0.04, abs=1e-6)
    without_drift, _ = slicer.plan(np.array([-0.10, 0.0]))
    assert out.demand_g[0] < without_drift[0] < 0  # it pushes harder against the drift


def test_slicing_reports_centred_from_a_halt_measurement(config):
    slicer = MovementSlicer(_own_hover_halts(config))
    slicer.reset(0.0)
    fixes = [(0.1 * i, (0.005, -0.004)) for i in range(10)]
    assert not slicer.centre(_situation(0.2, (0.005, -0.004), fixes=fixes)).centred  # still, dwell not over
    out = slicer.centre(_situation(0.5, (0.005, -0.004), fixes=fixes))
    assert out.hover and out.centred


def test_active_halt_brakes_on_velocity_and_learns_a_trim_against_the_drift(config):
    p = config.control.slicing
    assert p.active_halt and p.halt_kv > 0 and p.halt_ki > 0
    slicer = MovementSlicer(config.control)
    slicer.reset(0.0)
    # A draught pushes +x at 3 cm/s during the halt: flag 1, braking on it, the trim growing against it.
    first = slicer.centre(_situation(0.0, (0.01, 0.0), v=(0.03, 0.0)))
    assert not first.hover and first.demand_g[0] == pytest.approx(-p.halt_kv * 0.03)
    # Braking the move's momentum (fast, or early in the halt) teaches nothing.
    slicer.centre(_situation(0.05, (0.01, 0.0), v=(0.3, 0.0)))
    assert not slicer.trim.any()
    for i in range(2, 21):
        out = slicer.centre(_situation(0.05 * i, (0.01, 0.0), v=(0.03, 0.0)))
    step = p.halt_ki * 0.03 * 0.05  # the first settled step integrates from the previous one
    assert slicer.trim[0] == pytest.approx(-p.halt_ki * 0.03 * (1.0 - p.halt_settle_s), abs=step + 1e-9)
    assert slicer.trim[0] < 0 and slicer.trim[1] == 0
    assert out.demand_g[0] == pytest.approx(slicer.trim[0] - p.halt_kv * 0.03)
    # The next move slot carries the trim, so the slice moves as it would in still air.
    fixes = [(1.0 + 0.03 * i, (0.2, 0.0)) for i in range(p.measure_fixes + 2)]
    t = fixes[-1][0]
    slicer.centre(_situation(t - 0.2, (0.2, 0.0), fixes=fixes))
    move = slicer.centre(_situation(t, (0.2, 0.0), fixes=fixes))
    planned, _ = slicer.plan(np.array([-0.2, 0.0]))
    assert move.demand_g[0] == pytest.approx(planned[0] + slicer.trim[0], abs=0.02)
    assert move.demand_g[0] < planned[0] < 0


def test_slicing_hold_integrates_a_wind_trim_that_removes_the_steady_offset(config):
    """The descent hold's P-D law parks a draught's offset; its integral (the trim) takes it away."""
    p = config.control.slicing
    slicer = MovementSlicer(config.control)
    slicer.reset(0.0)
    # Identified model (docs/simulator.md): v' = (3.73 u + wind - v) / 1.72 s, a 9 cm/s draught.
    x, v, wind, dt = np.zeros(2), np.zeros(2), np.array([0.09, 0.0]), 0.041
    for i in range(int(40 / dt)):
        u = slicer.hold(_situation(i * dt, x, v=v))
        v = v + (3.73 * u + wind - v) / 1.72 * dt
        x = x + v * dt
    assert float(np.hypot(*x)) < 0.003
    assert slicer.trim[0] == pytest.approx(-0.09 / 3.73, rel=0.05)
    without = dataclasses.replace(config.control, slicing=dataclasses.replace(p, descent_ki=0.0))
    plain = MovementSlicer(without)
    x, v = np.zeros(2), np.zeros(2)
    for i in range(int(40 / dt)):
        u = plain.hold(_situation(i * dt, x, v=v))
        v = v + (3.73 * u + wind - v) / 1.72 * dt
        x = x + v * dt
    assert float(np.hypot(*x)) > 0.03  # the offset the stall came from


def test_unknown_strategy_is_refused(config):
    with pytest.raises(ValueError, match="unknown strategy"):
        make_strategy("teleport", config.control)


# ---------------------------------------------------------------- config


@pytest.mark.parametrize(
    "text, expected",
    [
        ("control:\n  slicing:\n    warp: 1\n", "control.slicing.warp: unknown key"),
        ("control:\n  slicing:\n    kpt: soon\n", "control.slicing.kpt: expected a number, got 'soon'"),
        ("control:\n  yaw: {kd: -0.001}\n", "control.yaw.kd: must be >= 0, got -0.001"),
        ("control:\n  strategy: hope\n", "control.strategy: expected one of"),
        ("control:\n  touchdown: bounce\n", "control.touchdown: expected one of"),
        ("control:\n  cut_height_m: 2.0\n", "control.cut_height_m: must be below climb_height_m"),
        ("control:\n  phases:\n    valid_region_fraction: [0.5, 1.5]\n", "valid_region_fraction"),
        ("control:\n  failsafe:\n    max_retries: 1.5\n", "control.failsafe.max_retries: expected an integer"),
    ],
)
def test_control_config_errors_are_one_line(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert expected in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_defaults_carry_the_papers_values(config):
    c = config.control
    assert (c.approach.kp, c.approach.ki, c.approach.kd) == (0.4, 0.001, 0.01)  # eq. 21
    assert (c.yaw.kp, c.yaw.ki, c.yaw.kd) == (0.5, 0.001, 0.001)  # eq. 27
    assert (c.descent.kp, c.descent.ki, c.descent.kd) == (0.5, 0.01, 0.001)  # eq. 29
    assert c.climb_height_m == 1.3 and c.cut_height_m == 0.15
    baseline = c.pid.gains  # the Figure 12 baseline keeps eq. 21's gains
    assert (baseline.kp, baseline.ki, baseline.kd) == (c.approach.kp, c.approach.ki, c.approach.kd)


# ------------------------------------------------------------- predictive's velocity observer


def _predictive_loop(control, seed=3, duration_s=10.0, noise_m_s=0.04, wind=(0.0, 0.0)):
    """Predictive centring a drone of the identified model (docs/simulator.md: v' = (3.73 u -
    v) / 1.72 s, 0.1 s command delay) that starts 10 cm off, its velocity measured with white
    noise as the optical flow is. Returns (true velocity, the strategy's velocity, positions)."""
    strategy = make_strategy("predictive", control)
    rng = np.random.default_rng(seed)
    dt, delay = 1 / 30, 0.1
    x, v = np.array([0.1, -0.05]), np.zeros(2)
    pending = deque([np.zeros(2)] * int(round(delay / dt)))
    truth, seen, positions, demands = [], [], [], []
    for i in range(int(duration_s / dt)):
        t = i * dt
        measured = v + rng.normal(0.0, noise_m_s, 2)
        s = Situation(
            now_s=t, camera_xy_g_m=x.copy(), velocity_xy_g_m_s=measured, height_m=0.5, yaw_rad=0.0,
            marker_seen=True, radius_m=0.02, hold_radius_m=0.03,
            predicted=(x + measured * strategy.traits.prediction_horizon_s, measured),
        )
        demand = strategy.hold(s)
        if strategy.observer.velocity is not None:
            truth.append(v.copy())
            seen.append(strategy.observer.velocity.copy())
        demands.append(demand.copy())
        pending.append(demand)
        applied = pending.popleft()
        v = v + (3.73 * applied + np.asarray(wind) - v) / 1.72 * dt
        x = x + v * dt
        positions.append(x.copy())
    return np.array(truth), np.array(seen), np.array(positions), np.array(demands)


def test_predictive_velocity_observer_follows_the_commanded_response_and_rejects_the_flow_noise(config):
    p = config.control.predictive
    assert p.velocity_time_constant_s > 0 and p.velocity_model
    truth, seen, positions, demands = _predictive_loop(config.control)
    rms = float(np.sqrt(np.mean((seen - truth) ** 2)))
    assert rms < 0.4 * 0.04  # well under the 4 cm/s of one measurement
    assert float(np.hypot(*positions[-1])) < 0.01  # centred
    raw = dataclasses.replace(config.control, predictive=dataclasses.replace(p, velocity_time_constant_s=0.0))
    _, _, raw_positions, raw_demands = _predictive_loop(raw)
    assert float(np.hypot(*raw_positions[-1])) < 0.01
    # The flow's noise no longer shakes the commands (kd x noise was a random push).
    assert np.std(np.diff(demands, axis=0)) < 0.5 * np.std(np.diff(raw_demands, axis=0))
    # A plain low-pass of the same time constant lags the commanded motion instead.
    plain = dataclasses.replace(config.control, predictive=dataclasses.replace(p, velocity_model=()))
    plain_truth, plain_seen, _, _ = _predictive_loop(plain, noise_m_s=0.0)
    model_truth, model_seen, _, _ = _predictive_loop(config.control, noise_m_s=0.0)
    assert np.abs(model_seen - model_truth).max() < 0.5 * np.abs(plain_seen - plain_truth).max()


def test_predictive_observer_learns_the_draught_and_its_feed_forward_cancels_it(config):
    p = config.control.predictive
    assert p.disturbance_time_constant_s > 0
    # No integral: only the observed draught can hold the drone on the marker against 8 cm/s.
    no_integral = dataclasses.replace(
        config.control, predictive=dataclasses.replace(p, ki=0.0, disturbance_feed_forward=True)
    )
    wind = (0.08, -0.03)
    # (The disturbance state learns through the observer's innovation: ~10 s time constant.)
    strategy_positions = _predictive_loop(no_integral, duration_s=40.0, noise_m_s=0.0, wind=wind)[2]
    assert float(np.hypot(*strategy_positions[-1])) < 0.004
    without = dataclasses.replace(no_integral.predictive, disturbance_feed_forward=False)
    parked = _predictive_loop(
        dataclasses.replace(no_integral, predictive=without), duration_s=40.0, noise_m_s=0.0, wind=wind
    )[2]
    # P-D alone parks it wind / (3.73 kp) downwind.
    assert float(np.hypot(*parked[-1])) == pytest.approx(np.hypot(*wind) / (3.73 * p.kp), rel=0.15)
