"""Failsafes on the simulated world in lock-step: the same Autopilot, SimWorld and vision path as
every landing, with the fault injected where the real one would come from (the picture, the
navdata stream, the battery)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autoland.control.autopilot import Autopilot
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime


@pytest.fixture(scope="module")
def config():
    return load_config()


def _run(config, *, seed=2, strategy="predictive", hide=None, navdata_until=None, max_time_s=None):
    pilot = Autopilot(config, strategy)
    world = SimWorld(config, seed)

    def frame_transform(t_s, gray):
        if hide is not None and hide(t_s, pilot):
            return np.full_like(gray, 120)  # something covers the marker: plain floor
        return gray

    gate = None if navdata_until is None else (lambda t_s: not navdata_until(t_s, pilot))
    runtime = LockstepRuntime(config, world, pilot, frame_transform=frame_transform, navdata_gate=gate, trace=True)
    return pilot, world, runtime.run(max_time_s=max_time_s)


def _states(pilot):
    return [tr.state for tr in pilot.transitions]


def test_marker_hidden_mid_descent_is_retried_then_the_drone_lands_where_it_is(config):
    def hide(t_s, pilot):
        hide.on = hide.on or pilot.state == "DESCEND"
        return hide.on

    hide.on = False
    pilot, world, result = _run(config, hide=hide)
    states = _states(pilot)
    assert states[states.index("DESCEND") + 1] == "HOLD"
    retries = config.control.failsafe.max_retries
    assert states.count("REACQUIRE") == retries + 1  # every retry climbs to look again
    climbs = [tp.position_g_m[2] for tp in result.trace if tp.state == "REACQUIRE"]
    assert max(climbs) > min(climbs) + 0.3
    assert states[-3:] == ["LAND_HERE", "LANDED", "DONE"]
    assert result.outcome.result == "marker_lost" and result.outcome.landed
    assert world.touchdown is not None and world.touchdown.cause == "land"  # the drone's own landing


def test_marker_hidden_for_a_moment_is_held_for_and_the_landing_goes_on(config):
    def hide(t_s, pilot):
        if hide.start is None and pilot.state == "DESCEND":
            hide.start = t_s
        return hide.start is not None and t_s < hide.start + 0.9

    hide.start = None
    pilot, world, result = _run(config, hide=hide)
    states = _states(pilot)
    assert "HOLD" in states and "REACQUIRE" not in states
    assert result.outcome.result == "landed" and result.outcome.on_marker
    assert result.true_error_m < 0.065


def test_navdata_stopping_commands_a_land_and_reports_the_link_lost(config):
    def stopped(t_s, pilot):
        stopped.at = stopped.at or (t_s if pilot.state == "CENTRE" else None)
        return stopped.at is not None

    stopped.at = None
    pilot, world, result = _run(config, navdata_until=stopped)
    lost = next(tr for tr in pilot.transitions if tr.state == "LINK_LOST")
    limit = config.control.failsafe.link_lost_s
    navdata_period = 1.0 / config.server.navdata_demo_hz  # the last packet came up to one period earlier
    assert limit - navdata_period <= lost.t_s - stopped.at <= limit + config.station.control_period_s
    assert lost.reason.startswith("no navdata for")
    after = [tp for tp in result.trace if tp.t_s >= lost.t_s]
    assert after and all(tp.command[0] for tp in after)  # PCMD flag 0 beside the LAND: no stale demand
    assert result.outcome.result == "link_lost" and not result.outcome.landed
    # The LAND got through (the loss was of navdata only): the drone landed, nobody's watchdog needed.
    assert not world.truth.airborne
    assert world.touchdown is not None and world.touchdown.cause == "land"


def test_low_battery_lands_where_it_is(config):
    # A pack that drains fast, so the threshold is crossed during the approach.
    sensors = dataclasses.replace(config.sim.sensors, battery_flying_drain_pct_s=1.5)
    scenario = dataclasses.replace(config.sim.scenario, start_battery_pct=30.0)
    low = dataclasses.replace(config, sim=dataclasses.replace(config.sim, sensors=sensors, scenario=scenario))
    pilot, world, result = _run(low)
    land = next(tr for tr in pilot.transitions if tr.state == "LAND_HERE")
    assert "battery" in land.reason
    assert result.outcome.result == "battery_low" and result.outcome.landed
    assert world.touchdown is not None and world.touchdown.cause == "land"
    assert "DESCEND" not in _states(pilot)[: _states(pilot).index("LAND_HERE")]


# ---------------------------------------------------------------- faults of the drone itself


def _glitching(config, every_s, reading_m):
    faults = dataclasses.replace(config.server.faults, altitude_glitch_every_s=every_s, altitude_glitch_m=reading_m)
    return dataclasses.replace(config, server=dataclasses.replace(config.server, faults=faults))


def _cut_height_m(result):
    """The true height when the autopilot entered TOUCHDOWN (the cut)."""
    return next(tp.position_g_m[2] for tp in result.trace if tp.state == "TOUCHDOWN")


def _cut_heights_m(result) -> list[float]:
    """The true height at every entry into TOUCHDOWN (a cut), in the flight's order."""
    heights, previous = [], None
    for tp in result.trace:
        if tp.state == "TOUCHDOWN" and previous != "TOUCHDOWN":
            heights.append(tp.position_g_m[2])
        previous = tp.state
    return heights


@pytest.mark.parametrize("strategy, seed, lands", [("predictive", 2, True), ("slicing", 5, True), ("pid", 7, False)])
def test_an_ultrasound_glitch_every_2_s_never_cuts_the_motors_in_the_air(config, strategy, seed, lands):
    # Every 2 s one reading of the ultrasound says 5 cm, whatever the height. The paper's pid
    # baseline (Figure 12) swings about the marker and need not land: it must still never be cut
    # in the air, nor crash.
    pilot, world, result = _run(_glitching(config, 2.0, 0.05), seed=seed, strategy=strategy)
    assert world.altitude_glitches >= 5
    assert pilot.counters["navdata_rejected"] >= 1
    assert all(height < 0.2 for height in _cut_heights_m(result)), pilot.transitions
    assert result.outcome.result not in ("crashed", "lost_control"), pilot.transitions
    if not lands:
        return
    assert _cut_height_m(result) < 0.2, pilot.transitions
    assert result.outcome.result == "landed" and result.outcome.on_marker, pilot.transitions
    assert world.touchdown is not None and world.touchdown.cause == "emergency"
    assert world.touchdown.distance_to_marker_m < 0.05


def test_an_emergency_the_station_did_not_order_is_reported_as_a_crash_within_half_a_second(config):
    from autoland.station.summary import EXIT_CRASHED, exit_code
    from autoland.types import FlightAction

    def cut(t_s, pilot):
        if cut.at is None and pilot.state == "CENTRE":
            cut.at = t_s
            cut.world.command(FlightAction.EMERGENCY)  # another sender's REF: motors cut at ~1.3 m
        return False

    cut.at, pilot = None, Autopilot(config, "predictive")
    cut.world = world = SimWorld(config, 2)
    runtime = LockstepRuntime(config, world, pilot, frame_transform=lambda t, g: (cut(t, pilot), g)[1], trace=True)
    result = runtime.run()
    lost = next(tr for tr in pilot.transitions if tr.state == "LOST_CONTROL")
    assert 0.0 < lost.t_s - cut.at <= 0.5, lost
    assert "emergency the station did not order" in lost.reason
    assert result.outcome.result == "crashed" and exit_code(result.outcome) == EXIT_CRASHED
    assert "TOUCHDOWN" not in _states(pilot) and world.touchdown.cause == "emergency"


@pytest.mark.parametrize("downtime_s", [0.0, 2.0])
def test_a_drone_restarted_in_flight_is_never_taken_off_again(config, downtime_s):
    def reboot(t_s, pilot):
        if reboot.at is None and pilot.state == "CENTRE":
            reboot.at = t_s
            reboot.world.reboot()  # the firmware restarts in the air: motors off, it falls
        return reboot.at is not None and t_s < reboot.at + downtime_s  # and is silent while it boots

    reboot.at, pilot = None, Autopilot(config, "predictive")
    reboot.world = world = SimWorld(config, 2)
    runtime = LockstepRuntime(config, world, pilot, navdata_gate=lambda t: not reboot(t, pilot), trace=True)
    result = runtime.run()
    assert world.reboots == 1 and world.touchdown.cause == "restart"
    assert len(world.takeoffs) == 1  # the one of the flight: nothing after the restart
    assert not world.truth.airborne
    assert not [tp for tp in result.trace if tp.t_s > reboot.at and tp.position_g_m[2] > 1.5]
    if downtime_s:
        assert "LINK_LOST" in _states(pilot) and result.outcome.result == "link_lost"
    else:
        lost = next(tr for tr in pilot.transitions if tr.state == "LOST_CONTROL")
        assert lost.t_s - reboot.at <= 0.5 + 0.1, lost  # the fall seen as it happens
        assert result.outcome.result == "crashed"
