"""The px4 and ardupilot baselines: their firmware's published logic and defaults, in our framework."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autoland.control.autopilot import Autopilot
from autoland.control.baseline import position_control, tilt_demand
from autoland.control.perception import Situation
from autoland.control.strategies import make_strategy, strategy_names
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime


@pytest.fixture(scope="module")
def config():
    return load_config()


def situation(now, xy, *, velocity=(0.0, 0.0), height=1.3, fix_times=(), yaw=0.0):
    fix_times = tuple(fix_times)
    return Situation(
        now_s=now, camera_xy_g_m=np.asarray(xy, dtype=float), velocity_xy_g_m_s=np.asarray(velocity, dtype=float),
        height_m=height, yaw_rad=yaw, marker_seen=bool(fix_times),
        fixes=tuple((t, *map(float, xy)) for t in sorted(fix_times)),
    )


def test_registered_beside_ours():
    assert {"slicing", "pid", "predictive", "px4", "ardupilot"} <= set(strategy_names())


def test_tilt_demand_maps_acceleration_onto_the_drones_maximum_tilt(config):
    drone = config.control.px4.drone
    full = drone.gravity_m_s2 * math.tan(drone.tilt_max_rad)
    assert tilt_demand(np.array([full, 0.0]), drone) == pytest.approx([1.0, 0.0])
    assert tilt_demand(np.array([0.0, -full / 2]), drone)[1] == pytest.approx(
        -math.atan(math.tan(drone.tilt_max_rad) / 2) / drone.tilt_max_rad
    )
    assert np.hypot(*tilt_demand(np.array([10 * full, 10 * full]), drone)) == pytest.approx(1.0)
    # P on position -> P on velocity: towards the target, braking when already moving there.
    towards = position_control(np.array([0.5, 0.0]), np.zeros(2), 0.95, 1.8, 5.0, drone)
    braking = position_control(np.array([0.5, 0.0]), np.array([1.0, 0.0]), 0.95, 1.8, 5.0, drone)
    assert towards[0] > 0 and braking[0] < 0


def test_px4_descends_only_after_two_seconds_inside_the_acceptance_radius(config):
    px4 = make_strategy("px4", config.control)
    p = config.control.px4
    assert px4.traits.yaw_tolerance_to_descend_rad == math.inf and not px4.traits.halts_on_acquire
    out = px4.centre(situation(0.0, (0.3, 0.0), fix_times=[0.0]))
    assert not out.centred and out.demand_g[0] < 0  # moves towards the marker (camera at +x)
    inside = (p.hacc_rad_m * 0.9, -p.hacc_rad_m * 0.9)
    assert not px4.centre(situation(1.0, inside, fix_times=[1.0])).centred
    assert not px4.centre(situation(1.0 + p.hacc_dwell_s, inside, fix_times=[3.0])).centred
    assert px4.centre(situation(1.1 + p.hacc_dwell_s, inside, fix_times=[3.1])).centred
    px4.reset(0.0)
    px4.centre(situation(0.0, inside, fix_times=[0.0]))
    px4.centre(situation(1.5, (p.hacc_rad_m * 1.1, 0.0), fix_times=[1.5]))  # left on one axis: restart
    assert not px4.centre(situation(2.5, inside, fix_times=[2.5])).centred


def test_px4_descends_at_land_speed_while_tracking_and_handles_target_loss(config):
    px4 = make_strategy("px4", config.control)
    p = config.control.px4
    gaz = -min(1.0, p.land_speed_m_s / p.drone.vz_max_m_s)
    step = px4.descend(situation(10.0, (0.1, 0.0), height=1.0, fix_times=[9.9]))
    assert step.climb == pytest.approx(gaz) and step.demand_g[0] < 0 and not step.lost
    # Off-centre it keeps descending (DescendAboveTarget does not stop for an offset).
    assert px4.descend(situation(10.0, (0.5, 0.0), height=1.0, fix_times=[9.9])).climb == pytest.approx(gaz)
    # No fix for less than PLD_BTOUT: still tracking the prediction; beyond it: lost (-> Start).
    assert not px4.descend(situation(10.0, (0.1, 0.0), height=1.0, fix_times=[10.0 - 0.9 * p.target_timeout_s])).lost
    assert px4.descend(situation(10.0, (0.1, 0.0), height=1.0, fix_times=[10.0 - 1.1 * p.target_timeout_s])).lost
    final = px4.descend(situation(10.0, (0.1, 0.0), height=0.5 * p.final_approach_alt_m, fix_times=[0.0]))
    assert not final.lost and np.all(final.demand_g == 0) and final.climb == pytest.approx(gaz)


def test_ardupilot_descends_at_once_slowing_with_the_error_in_the_precision_band(config):
    ap = make_strategy("ardupilot", config.control)
    p = config.control.ardupilot
    assert ap.centre(situation(0.0, (0.4, 0.0), fix_times=[0.0])).centred
    assert ap.traits.yaw_tolerance_to_descend_rad == math.inf

    def speed(xy, height, fixes=(9.95,), now=10.0):
        return -ap.descend(situation(now, xy, height=height, fix_times=fixes)).climb * p.drone.vz_max_m_s

    assert speed((0.0, 0.0), 2.5) == pytest.approx(p.land_speed_m_s)  # above the band
    assert speed((0.0, 0.0), 1.0) == pytest.approx(p.land_speed_m_s / 2)  # in it, on target
    assert speed((0.06, 0.0), 1.0) == pytest.approx(p.land_speed_m_s / 2 * (1 - 0.06 / p.acceptable_error_m))
    assert speed((0.3, 0.0), 1.0) == pytest.approx(p.min_descent_speed_m_s)
    assert speed((0.0, 0.0), 0.3) == pytest.approx(p.land_speed_m_s)  # below 35 cm: LAND_SPEED again
    assert speed((3.0, 0.0), 1.0) == 0.0  # beyond PLND_XY_DIST_MAX: no descent
    # Target lost: holds position (brakes), keeps descending, retries after PLND_TIMEOUT above PLND_ALT_MIN.
    ap.reset(0.0)
    held = ap.descend(situation(20.0, (0.2, 0.0), velocity=(0.1, 0.0), height=1.0, fix_times=[0.0]))
    assert not held.lost and held.demand_g[0] < 0 and held.climb < 0
    assert not ap.descend(situation(20.0 + 0.9 * p.retry_timeout_s, (0.2, 0.0), height=1.0, fix_times=[0.0])).lost
    assert ap.descend(situation(20.0 + 1.1 * p.retry_timeout_s, (0.2, 0.0), height=1.0, fix_times=[0.0])).lost
    ap.reset(0.0)
    ap.descend(situation(30.0, (0.2, 0.0), height=0.5, fix_times=[0.0]))
    assert not ap.descend(situation(30.0 + 2 * p.retry_timeout_s, (0.2, 0.0), height=0.5, fix_times=[0.0])).lost


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["px4", "ardupilot"])
def test_baseline_lands_near_the_marker_without_aligning(config, strategy):
    world = SimWorld(config, seed=3)
    autopilot = Autopilot(config, strategy)
    result = LockstepRuntime(config, world, autopilot).run()
    states = [t.state for t in autopilot.transitions]
    assert autopilot.outcome.result == "landed" and "ALIGN" not in states
    assert states.index("CENTRE") < states.index("DESCEND") < states.index("TOUCHDOWN")
    assert result.true_error_m < 0.065  # on the 13 cm marker
    # The paper's start is 90 deg off the marker's axis: a baseline lands that far off.
    assert 80 < result.true_yaw_error_deg < 100
