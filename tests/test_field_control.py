"""Field operation in the control layer, flown in lock-step on the simulated drone (seeded):
every limit of control.limits lands and names itself, the operator's commands, the one on-marker
verdict (the px4 baseline's 90 deg touchdown is not on it), the emergency reset retried."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autoland.control.autopilot import Autopilot
from autoland.control.limits import FlightLimits, LimitsParams
from autoland.control.operator import OperatorCommand
from autoland.control.outcome import OutcomeParams, on_marker_verdict
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime
from autoland.station.summary import EXIT_LIMIT, EXIT_OFF_MARKER, EXIT_RESET_FAILED, exit_code
from autoland.types import FlightAction, NavSample


def _config(**overrides):
    overrides.setdefault("station", {})["lockstep_frame_stride"] = 2
    return load_config(overrides=overrides)


def _fly(config, autopilot=None, world=None, strategy="predictive", seed=0, max_time_s=None):
    world = world if world is not None else SimWorld(config, seed)
    autopilot = autopilot if autopilot is not None else Autopilot(config, strategy)
    result = LockstepRuntime(config, world, autopilot).run(max_time_s=max_time_s)
    return result, autopilot


# ------------------------------------------------------------------------------------ limits

LIMIT_CASES = {
    "max_height_m": {"control": {"limits": {"max_height_m": 0.8}}},  # the climb goes to 1.3 m
    "max_distance_m": {"control": {"limits": {"max_distance_m": 0.4}}},  # the approach flies 1 m
    "max_flight_s": {"control": {"limits": {"max_flight_s": 6.0}}},
    "min_battery_pct": {"control": {"limits": {"min_battery_pct": 11.8}, "failsafe": {"battery_land_pct": 5.0}},
                        "sim": {"scenario": {"start_battery_pct": 12.0}, "sensors": {"battery_low_pct": 5.0}}},
    "min_navdata_hz": {"control": {"limits": {"min_navdata_hz": 20.0}}},  # demo navdata is 15 Hz
    "min_video_fps": {"control": {"limits": {"min_video_fps": 20.0}}},  # every 2nd frame: 15 fps
}


@pytest.mark.parametrize("limit", sorted(LIMIT_CASES))
def test_each_limit_breach_lands_and_names_the_limit(limit):
    result, autopilot = _fly(_config(**LIMIT_CASES[limit]))
    outcome = result.outcome
    assert outcome is not None and outcome.result == "limit"
    assert autopilot.limits.breach is not None and autopilot.limits.breach.limit == limit
    assert exit_code(outcome) == EXIT_LIMIT
    states = [s["state"] for s in result.summary["states"]]
    land = next(s for s in result.summary["states"] if s["state"] == "LAND_HERE")
    assert land["reason"].startswith(f"limit {limit}:")
    assert states[-2:] == ["LANDED", "DONE"]
    assert result.touchdown is not None  # the simulated drone is on the floor


def test_the_default_limits_let_the_papers_landing_through():
    result, autopilot = _fly(_config())
    assert result.outcome is not None and result.outcome.result == "landed" and result.outcome.on_marker
    assert autopilot.limits.breach is None


def _sample(t_s, vx=0.0, vy=0.0, yaw=0.0, airborne=True):
    # ctrl_state major 3 = FLYING, 2 = LANDED; state word bit 0 = flying
    return NavSample(t_capture_s=t_s, state_flags=1 if airborne else 0, ctrl_state_major=3 if airborne else 2,
                     battery_pct=80.0, roll_rad=0.0, pitch_rad=0.0, yaw_rad=yaw, height_m=1.0,
                     velocity_body_m_s=(vx, vy, 0.0), t_recv_s=t_s)


def _params(**changes):
    base = dict(enabled=True, max_height_m=0.0, max_distance_m=0.0, max_flight_s=0.0, min_battery_pct=0.0,
                min_navdata_hz=0.0, min_video_fps=0.0, link_window_s=1.0)
    base.update(changes)
    return LimitsParams(**base)


def test_the_odometry_turns_the_body_velocity_by_the_heading():
    limits = FlightLimits(_params(max_distance_m=0.9))
    for i in range(101):  # 1 s at 100 Hz, 1 m/s forward with the nose to +y
        limits.on_navdata(_sample(i * 0.01, vx=1.0, yaw=math.pi / 2))
    assert limits.distance_xy_m == pytest.approx((0.0, 1.0), abs=1e-9)
    breach = limits.check(1.0, takeoff_s=0.0, height_m=1.0, battery_pct=80.0)
    assert breach is not None and breach.limit == "max_distance_m" and "1.00 m" in breach.reason


def test_odometry_skips_the_ground_and_long_gaps():
    limits = FlightLimits(_params())
    limits.on_navdata(_sample(0.0, vx=1.0, airborne=False))
    limits.on_navdata(_sample(0.1, vx=1.0, airborne=False))
    limits.on_navdata(_sample(0.2, vx=1.0))
    limits.on_navdata(_sample(2.2, vx=1.0))  # a 2 s gap: not integrated
    assert limits.distance_m == 0.0


def test_link_rates_count_only_after_their_window_and_a_disabled_envelope_never_breaches():
    limits = FlightLimits(_params(min_navdata_hz=10.0))
    for i in range(5):
        limits.on_navdata(_sample(i * 0.2))  # 5 Hz
    assert limits.check(0.9, takeoff_s=0.0, height_m=1.0, battery_pct=80.0) is None  # window not full yet
    breach = limits.check(1.0, takeoff_s=0.0, height_m=1.0, battery_pct=80.0)
    assert breach is not None and breach.limit == "min_navdata_hz"
    off = FlightLimits(_params(enabled=False, max_height_m=0.5))
    assert off.check(1.0, takeoff_s=0.0, height_m=2.0, battery_pct=1.0) is None


# ---------------------------------------------------------------------------- the verdict


_CRITERIA = load_config().control.outcome


@given(st.floats(0, 0.2), st.floats(0, 180))
def test_the_verdict_is_distance_and_yaw_by_the_config(error_m, yaw_deg):
    criteria = _CRITERIA
    close, aligned = on_marker_verdict(error_m, yaw_deg, criteria)
    assert close == (error_m <= criteria.on_marker_error_m)
    assert aligned == (yaw_deg <= criteria.on_marker_yaw_deg)


def test_missing_values_are_never_on_the_marker():
    criteria = OutcomeParams(on_marker_error_m=0.05, on_marker_yaw_deg=5.0, reset_attempts=3)
    assert on_marker_verdict(None, None, criteria) == (False, False)
    assert on_marker_verdict(math.nan, math.inf, criteria) == (False, False)


def test_the_px4_baselines_unaligned_touchdown_is_not_on_the_marker():
    result, _ = _fly(_config(), strategy="px4")
    outcome = result.outcome
    assert outcome is not None and outcome.result == "landed"
    assert outcome.yaw_error_deg is not None and outcome.yaw_error_deg > 45.0  # it never turns (~90 deg)
    assert not outcome.on_marker and not result.summary["on_marker"]
    assert exit_code(outcome) == EXIT_OFF_MARKER


# ---------------------------------------------------------------------- the emergency reset


class _StubbornWorld:
    """A SimWorld that ignores the first `ignored` emergency resets."""

    def __init__(self, world, ignored):
        self._world = world
        self.ignored = ignored
        self.resets = 0

    def __getattr__(self, name):
        return getattr(self._world, name)

    def command(self, action):
        if action is FlightAction.RESET_EMERGENCY:
            self.resets += 1
            if self.resets <= self.ignored:
                return
        self._world.command(action)


@pytest.mark.parametrize("ignored, result", [(1, "landed"), (99, "reset_failed")])
def test_a_failed_emergency_reset_is_retried_and_reported(ignored, result):
    config = _config()
    world = _StubbornWorld(SimWorld(config, 0), ignored)
    outcome_result, autopilot = _fly(config, world=world)
    outcome = outcome_result.outcome
    assert outcome is not None and outcome.result == result
    attempts = config.control.outcome.reset_attempts
    assert world.resets == (ignored + 1 if result == "landed" else attempts)
    assert outcome_result.summary["counters"]["emergency_resets"] == world.resets
    if result == "reset_failed":
        assert exit_code(outcome) == EXIT_RESET_FAILED and outcome.landed
        assert any("reset again" in s["reason"] for s in outcome_result.summary["states"])


# ----------------------------------------------------------------------------- the operator


class _Scripted(Autopilot):
    """An Autopilot given operator commands at set (simulated) times, as the keys would."""

    def __init__(self, config, strategy, script):
        super().__init__(config, strategy)
        self.script = sorted(script, key=lambda item: item[0])
        self.notes: list[str] = []
        self.outputs: list[tuple[float, object]] = []

    def step(self, now_s):
        while self.script and now_s >= self.script[0][0]:
            _, command = self.script.pop(0)
            self.notes.append(self.operator_command(command, now_s))
        out = super().step(now_s)
        self.outputs.append((now_s, out))
        return out


def _state_at(autopilot, t_s):
    return [out.state for t, out in autopilot.outputs if t >= t_s][0]


def test_pause_holds_the_machine_nudges_push_one_axis_and_resume_goes_on():
    config = _config()
    nudge_s = config.control.operator.nudge_s
    script = [(7.0, OperatorCommand.PAUSE), (7.5, OperatorCommand.FORWARD), (8.5, OperatorCommand.UP),
              (9.5, OperatorCommand.TURN_RIGHT), (10.5, OperatorCommand.LEFT), (12.0, OperatorCommand.RESUME)]
    autopilot = _Scripted(config, "predictive", script)
    result, _ = _fly(config, autopilot=autopilot)
    paused_state = _state_at(autopilot, 7.0)
    assert autopilot.notes[0].startswith(f"paused in {paused_state}")
    held = [(t, out) for t, out in autopilot.outputs if 7.0 < t < 12.0]
    assert {out.state for _, out in held} == {paused_state}  # the machine does not move while paused
    step = config.control.operator.nudge_command

    def command_at(t_s):
        return [out.command for t, out in held if t >= t_s][0]

    assert command_at(7.55).pitch == pytest.approx(-step) and not command_at(7.55).hover
    assert command_at(8.55).gaz == pytest.approx(step) and command_at(8.55).pitch == 0.0
    assert command_at(9.55).yaw == pytest.approx(step)
    assert command_at(10.55).roll == pytest.approx(-step)
    assert command_at(7.5 + nudge_s + 0.1).hover  # a nudge lasts nudge_s, then the hover again
    assert any(s["reason"].startswith("operator: resumed after 5.0 s") for s in result.summary["states"])
    assert result.outcome is not None and result.outcome.result == "landed"  # it went on and landed


def test_nudges_without_a_pause_and_a_pause_on_the_ground_are_refused():
    config = _config()
    autopilot = _Scripted(config, "predictive", [(0.5, OperatorCommand.PAUSE), (0.6, OperatorCommand.FORWARD)])
    _fly(config, autopilot=autopilot, max_time_s=1.0)
    assert "only while the autopilot flies" in autopilot.notes[0] and autopilot.notes[1] == "ignored: pause first"


@pytest.mark.parametrize("command, result, state", [(OperatorCommand.LAND, "aborted", "LAND_HERE"),
                                                     (OperatorCommand.CUT, "emergency", "EMERGENCY")])
def test_land_and_cut_take_over_even_while_paused(command, result, state):
    config = _config()
    autopilot = _Scripted(config, "predictive", [(7.0, OperatorCommand.PAUSE), (8.0, command)])
    outcome_result, _ = _fly(config, autopilot=autopilot)
    assert outcome_result.outcome is not None and outcome_result.outcome.result == result
    entered = [s for s in outcome_result.summary["states"] if s["state"] == state]
    assert entered and entered[0]["reason"].startswith("operator:")
