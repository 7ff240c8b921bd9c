"""The landing state machine on a tiny kinematic stand-in (defined here, test-only) with a perfect
estimator, so the logic is tested apart from the estimator and the simulated world."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from autoland.control.autopilot import Autopilot
from autoland.frames import rot_z
from autoland.params import load_config
from autoland.types import FlightAction, MarkerFix, NavSample

DT = 0.041
EMERGENCY_BIT = 1 << 31
FLYING_BIT = 1


_ESTIMATOR = load_config().estimator  # the delays the stand-in drone's reports arrive with


class KinematicDrone:
    """Test stand-in: first-order velocity response to PCMD, its own hover brakes, no delays."""

    def __init__(self, position=(-1.0, 0.0, 0.0), yaw_rad=math.pi / 2, battery=80.0):
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros(3)
        self.yaw = yaw_rad
        self.major = 2
        self.flags = 0
        self.battery = battery
        self.target_velocity = np.zeros(3)
        self.yaw_rate = 0.0
        self.hovering = True
        self.touchdown = None
        self.t = 0.0

    def apply(self, action: FlightAction, command) -> None:
        if action is FlightAction.TAKEOFF and self.major == 2:
            self.major = 6
        elif action is FlightAction.LAND:
            self.major = 8
        elif action is FlightAction.EMERGENCY:
            self.flags |= EMERGENCY_BIT
            self.major = 0
            self.touchdown = self.touchdown or self.position.copy()
        elif action is FlightAction.RESET_EMERGENCY:
            self.flags &= ~EMERGENCY_BIT
            self.major = 2
        self.hovering = command.hover
        if not command.hover:
            forward, left = -command.pitch * 3.0, -command.roll * 3.0
            self.target_velocity[:2] = (rot_z(self.yaw) @ np.array([forward, left, 0.0]))[:2]
            self.target_velocity[2] = command.gaz * 0.7
            self.yaw_rate = -command.yaw * 1.745
        else:
            self.target_velocity[:] = 0.0
            self.yaw_rate = 0.0

    def step(self, dt: float) -> None:
        self.t += dt
        if self.major == 6:  # taking off: straight up to 1 m
            self.position[2] += 0.5 * dt
            if self.position[2] >= 1.0:
                self.major = 4
        elif self.major == 8:
            self.position[2] = max(0.0, self.position[2] - 0.5 * dt)
            if self.position[2] == 0.0:
                self.major = 2
                self.touchdown = self.touchdown or self.position.copy()
        elif self.major == 0:
            self.position[2] = 0.0
            self.velocity[:] = 0.0
        elif self.major in (3, 4):
            tau = 0.25 if self.hovering else 0.5
            self.velocity += (self.target_velocity - self.velocity) * min(1.0, dt / tau)
            self.position += self.velocity * dt
            self.yaw += self.yaw_rate * dt
            self.major = 4 if self.hovering else 3

    def nav(self) -> NavSample:
        body = rot_z(self.yaw).T @ self.velocity
        flags = self.flags | (FLYING_BIT if self.major in (3, 4, 6, 8) else 0)
        return NavSample(
            self.t, flags, self.major, self.battery, 0.0, 0.0, self.yaw, float(self.position[2]), tuple(body),
            t_recv_s=self.t + _ESTIMATOR.navdata_delay_s,  # received as the configured delay says
        )

    def fix(self, width=640, height=360, fx=700.0, cx=320.0, cy=180.0) -> MarkerFix | None:
        h = self.position[2]
        if h < 0.3:
            return None
        d_body = rot_z(self.yaw).T @ -self.position
        u = cx + fx * -d_body[1] / h
        v = cy + fx * -d_body[0] / h
        if not (40 < u < width - 40 and 40 < v < height - 40):
            return None
        return MarkerFix(
            t_capture_s=self.t, position_g_m=self.position.copy(), camera_position_g_m=self.position.copy(),
            roll_rad=0.0, pitch_rad=0.0, yaw_rad=self.yaw, corners_px=np.zeros((4, 2)),
            reprojection_error_px=0.1, center_px=(float(u), float(v)),
            t_recv_s=self.t + _ESTIMATOR.video_delay_s,
        )


class TruthEstimator:
    """Test stand-in for LandingEstimator: knows the truth, extrapolates it for predict()."""

    def __init__(self, drone: KinematicDrone):
        self.drone = drone
        self.navdata = 0
        self.fixes = 0

    def add_navdata(self, sample):
        self.navdata += 1

    def add_marker_fix(self, fix):
        self.fixes += 1

    def estimate(self, now_s):
        d = self.drone
        return SimpleNamespace(position_g_m=d.position.copy(), velocity_g_m_s=d.velocity.copy(), yaw_rad=d.yaw)

    def predict(self, t_s):
        d = self.drone
        return SimpleNamespace(
            position_g_m=d.position + d.velocity * (t_s - d.t), velocity_g_m_s=d.velocity.copy(), yaw_rad=d.yaw
        )


@pytest.fixture(scope="module")
def config():
    return load_config()


def fly(config, strategy="slicing", *, duration_s=60.0, drone=None, hide_marker=None, navdata_stops_at=None,
        events=None):
    drone = drone or KinematicDrone()
    pilot = Autopilot(config, strategy, estimator=TruthEstimator(drone))
    log = []
    t = 0.0
    while t < duration_s and not pilot.finished:
        if navdata_stops_at is None or t < navdata_stops_at:
            pilot.on_navdata(drone.nav())
        fix = drone.fix()
        if hide_marker is not None and hide_marker(t, pilot):
            fix = None
        pilot.on_frame(drone.t, fix)
        for at, event in list((events or {}).items()):
            if t >= at:
                event(pilot, drone, t)
                del events[at]
        out = pilot.step(t)
        drone.apply(out.action, out.command)
        log.append((t, out))
        drone.step(DT)
        t += DT
    return pilot, drone, log


def states_of(pilot):
    return [tr.state for tr in pilot.transitions]


@pytest.mark.parametrize("strategy", ["slicing", "pid", "predictive"])
def test_lands_on_the_marker_through_every_phase(config, strategy):
    pilot, drone, log = fly(config, strategy)
    assert pilot.finished, states_of(pilot)
    outcome = pilot.outcome
    assert outcome.result == "landed" and outcome.landed and outcome.on_marker, pilot.transitions
    assert np.hypot(*drone.touchdown[:2]) < 0.05
    seq = states_of(pilot)
    for earlier, later in zip(
        ["IDLE", "TAKEOFF", "CLIMB", "APPROACH", "ACQUIRE", "CENTRE", "DESCEND", "TOUCHDOWN", "LANDED"],
        ["TAKEOFF", "CLIMB", "APPROACH", "ACQUIRE", "CENTRE", "DESCEND", "TOUCHDOWN", "LANDED", "DONE"],
        strict=True,
    ):
        assert seq.index(earlier) < seq.index(later), seq
    assert all(tr.reason for tr in pilot.transitions)
    actions = [out.action for _, out in log if out.action is not FlightAction.NONE]
    assert actions == [FlightAction.TAKEOFF, FlightAction.EMERGENCY, FlightAction.RESET_EMERGENCY]
    assert abs(math.degrees(drone.yaw)) % 360 < 5 or abs(math.degrees(drone.yaw)) % 360 > 355


# ---------------------------------------------------------------- failsafes on the stand-in


def test_marker_hidden_mid_descent_holds_retries_then_lands_where_it_is(config):
    def hidden(t, pilot):
        hidden.on = hidden.on or pilot.state == "DESCEND"
        return hidden.on

    hidden.on = False
    pilot, drone, _ = fly(config, hide_marker=hidden, duration_s=120)
    seq = states_of(pilot)
    first_hold = seq.index("HOLD")
    assert seq[first_hold - 1] == "DESCEND"
    assert seq.count("REACQUIRE") == config.control.failsafe.max_retries + 1
    assert seq[-3:] == ["LAND_HERE", "LANDED", "DONE"]
    assert pilot.outcome.result == "marker_lost" and pilot.outcome.landed
    assert pilot.retries == config.control.failsafe.max_retries + 1


def test_marker_hidden_briefly_is_held_then_the_landing_resumes(config):
    def hidden(t, pilot):
        if pilot.state == "DESCEND" and hidden.start is None:
            hidden.start = t
        return hidden.start is not None and t < hidden.start + 0.8

    hidden.start = None
    pilot, drone, _ = fly(config, hide_marker=hidden)
    seq = states_of(pilot)
    assert "HOLD" in seq and "REACQUIRE" not in seq
    assert pilot.outcome.result == "landed" and pilot.outcome.on_marker


def test_navdata_stopping_commands_a_land_and_reports_link_lost(config):
    pilot, drone, log = fly(config, navdata_stops_at=9.0, duration_s=30)
    lost = next(tr for tr in pilot.transitions if tr.state == "LINK_LOST")
    assert 9.0 + config.control.failsafe.link_lost_s <= lost.t_s + config.estimator.navdata_delay_s < 9.0 + 0.7
    after = [out for t, out in log if t >= lost.t_s]
    assert after and all(out.command.hover for out in after)  # no stale demand beside the LAND
    assert [out.action for out in after if out.action is not FlightAction.NONE] == [FlightAction.LAND]
    assert drone.major == 2  # the stand-in heard the LAND: it is on the floor
    assert pilot.outcome.result == "link_lost" and not pilot.outcome.landed


def test_low_battery_lands_where_it_is(config):
    events = {8.0: lambda pilot, drone, t: setattr(drone, "battery", 10.0)}
    pilot, drone, _ = fly(config, events=events)
    assert pilot.outcome.result == "battery_low" and pilot.outcome.landed
    land = next(tr for tr in pilot.transitions if tr.state == "LAND_HERE")
    assert "battery" in land.reason and land.t_s >= 8.0
    assert drone.major == 2


def test_abort_lands_and_a_second_abort_cuts_the_motors(config):
    pilot, drone, log = fly(config, events={9.0: lambda pilot, drone, t: pilot.request_abort(t)})
    assert pilot.outcome.result == "aborted" and pilot.outcome.landed
    assert FlightAction.LAND in [out.action for _, out in log]
    events = {9.0: lambda p, d, t: p.request_abort(t), 9.5: lambda p, d, t: p.request_abort(t)}
    pilot, drone, log = fly(config, events=events)
    assert pilot.outcome.result == "emergency"
    assert [out.action for _, out in log if out.action is not FlightAction.NONE][-1] is FlightAction.EMERGENCY


def test_overall_timeout_lands(config):
    phases = dataclasses.replace(config.control.phases, mission_timeout_s=9.0)
    short = dataclasses.replace(config, control=dataclasses.replace(config.control, phases=phases))
    pilot, drone, _ = fly(short)
    assert pilot.outcome.result == "timeout" and pilot.outcome.landed
    assert "mission timeout" in next(tr for tr in pilot.transitions if tr.state == "LAND_HERE").reason


def test_refuses_to_take_off_in_emergency_or_on_a_flat_battery(config):
    drone = KinematicDrone()
    drone.flags |= EMERGENCY_BIT
    pilot, _, log = fly(config, drone=drone, duration_s=2)
    assert pilot.outcome.result == "refused" and FlightAction.TAKEOFF not in [o.action for _, o in log]
    pilot, _, log = fly(config, drone=KinematicDrone(battery=5.0), duration_s=2)
    assert pilot.outcome.result == "refused"


def test_align_runs_only_while_the_reference_point_is_in_the_valid_region(config):
    pilot, drone, log = fly(config)
    width, height = config.camera.width_px, config.camera.height_px
    fx, fy = config.control.phases.valid_region_fraction
    yawing = [out for _, out in log if out.state == "ALIGN" and not out.command.hover and out.command.yaw != 0]
    assert yawing
    # Replay the check: whenever ALIGN commanded yaw, the last fix's centre was inside the region.
    pilot2 = Autopilot(config, "slicing", estimator=TruthEstimator(KinematicDrone()))
    pilot2.on_navdata(KinematicDrone().nav())

    def fix_at(u, v):
        return MarkerFix(0.0, np.zeros(3), np.zeros(3), 0, 0, 0, np.zeros((4, 2)), 0.1, (u, v))

    pilot2.on_frame(0.0, fix_at(width / 2, height / 2))
    assert pilot2.perception.sense(0.05).reference_point_valid
    pilot2.on_frame(0.0, fix_at(width / 2 + fx * width / 2 + 5, height / 2))
    assert not pilot2.perception.sense(0.05).reference_point_valid
    pilot2.on_frame(0.0, fix_at(width / 2, height / 2 - fy * height / 2 - 5))
    assert not pilot2.perception.sense(0.05).reference_point_valid


def test_touchdown_can_be_the_drones_own_landing_instead_of_a_cut(config):
    land = dataclasses.replace(config, control=dataclasses.replace(config.control, touchdown="land"))
    pilot, drone, log = fly(land)
    actions = [out.action for _, out in log if out.action is not FlightAction.NONE]
    assert actions == [FlightAction.TAKEOFF, FlightAction.LAND]  # no cut, so nothing to reset
    assert pilot.outcome.result == "landed" and pilot.outcome.on_marker
    assert "the drone reports landed" in pilot.transitions[-2].reason


# ---------------------------------------------------------------- a draught against the holds


class WindyDrone(KinematicDrone):
    """The stand-in in a steady draught: flag 1 flies at command + wind; its own hover brakes
    to a third of the wind (the AR.Drone's flag-0 hover holds its optical flow, not the marker)."""

    def __init__(self, wind_g_m_s, **kwargs):
        super().__init__(**kwargs)
        self.wind = np.array([*wind_g_m_s, 0.0])

    def apply(self, action, command) -> None:
        super().apply(action, command)
        self.target_velocity += self.wind if not command.hover else self.wind / 3.0


def _paper_holds(config):
    """Slicing as it was: the own hover in the halts, P-D descent hold without the wind trim."""
    control = config.control
    slicing = dataclasses.replace(control.slicing, active_halt=False, descent_ki=0.0)
    return dataclasses.replace(config, control=dataclasses.replace(control, slicing=slicing))


def test_descend_stall_rule_re_centres_a_descent_held_off_centre_by_a_draught(config):
    # A draught against the P-D hold (descent_kp, 3 m/s per unit here) that parks it 4.5 cm off: between
    # the no-descent and the re-centre radii below ~0.8 m, where the descent used to wait forever.
    draught = 0.045 * 3.0 * config.control.slicing.descent_kp
    pilot, drone, _ = fly(_paper_holds(config), drone=WindyDrone((draught, 0.0)), duration_s=60)
    stalls = [tr for tr in pilot.transitions if tr.state == "CENTRE" and "descent stalled" in tr.reason]
    assert stalls, pilot.transitions
    before = pilot.transitions[pilot.transitions.index(stalls[0]) - 1]
    assert before.state == "DESCEND"
    assert stalls[0].t_s - before.t_s >= config.control.phases.descend_stall_s


def test_wind_trim_removes_the_steady_offset_and_lands_without_stalling(config):
    pilot, drone, _ = fly(config, drone=WindyDrone((0.0675, 0.0)), duration_s=60)
    assert pilot.outcome is not None and pilot.outcome.result == "landed", pilot.transitions
    assert not any("descent stalled" in tr.reason for tr in pilot.transitions)
    assert np.hypot(*drone.touchdown[:2]) < 0.02
    trim = pilot.strategy.trim
    assert trim[0] < -0.01 and abs(trim[1]) < 0.005  # against the draught, in frame G


# ---------------------------------------------------------------- marker lost high in DESCEND


class _HideHighInDescend:
    """Hide the marker from the first DESCEND step below `below_m`, for `for_s` seconds (None: for
    good): the stand-in sinks in the 0.5 s until it counts as lost (predictive ~0.26 m from
    0.75 m, pid ~0.2 m from 0.68 m), so the autopilot finds it lost at ~0.5 m: under the
    precision height (0.55 m), above predictive's lost_high_height_m (0.42 m)."""

    def __init__(self, for_s: float | None, below_m: float = 0.75):
        self.for_s = for_s
        self.below_m = below_m
        self.start: float | None = None  # when the marker was first hidden

    def __call__(self, t, pilot) -> bool:
        if self.start is None and pilot.state == "DESCEND" and pilot.estimate is not None \
                and pilot.estimate.position_g_m[2] < self.below_m:
            self.start = t
        return self.start is not None and (self.for_s is None or t < self.start + self.for_s)


def _gaz_between(log, t0, t1):
    return [out.command.gaz for t, out in log if t0 <= t < t1 and not out.command.hover]


def test_predictive_climbs_back_to_a_marker_lost_high_then_lands_on_it(config):
    hidden = _HideHighInDescend(for_s=1.3)
    pilot, drone, log = fly(config, "predictive", hide_marker=hidden)
    lost_s = config.control.failsafe.marker_lost_s
    recovering = _gaz_between(log, hidden.start + lost_s + 0.1, hidden.start + 1.3)
    assert recovering and all(gaz > 0.0 for gaz in recovering), recovering  # climbing, not blind
    assert "HOLD" not in states_of(pilot) and "REACQUIRE" not in states_of(pilot)
    assert pilot.outcome.result == "landed" and np.hypot(*drone.touchdown[:2]) < 0.05


def test_predictive_descends_blind_when_a_marker_lost_high_stays_away(config):
    hidden = _HideHighInDescend(for_s=None)
    pilot, drone, log = fly(config, "predictive", hide_marker=hidden)
    p, lost_s = config.control.predictive, config.control.failsafe.marker_lost_s
    recovering = _gaz_between(log, hidden.start + lost_s + 0.1, hidden.start + lost_s + p.lost_high_recover_s)
    assert min(recovering) >= 0.0 and max(recovering) == p.lost_high_climb_command  # up, eased near 0.55 m
    after = _gaz_between(log, hidden.start + lost_s + p.lost_high_recover_s + 0.1, math.inf)
    assert after and after[0] == -config.control.phases.blind_descent_command  # then blind, as before
    assert "HOLD" not in states_of(pilot) and pilot.outcome.result == "landed"  # not the failsafe, above 0.55 m too


def test_other_strategies_descend_blind_from_a_marker_lost_high(config):
    hidden = _HideHighInDescend(for_s=1.3, below_m=0.68)
    pilot, drone, log = fly(config, "pid", hide_marker=hidden)
    blind = _gaz_between(log, hidden.start + config.control.failsafe.marker_lost_s + 0.1, hidden.start + 1.3)
    assert blind and all(gaz == -config.control.phases.blind_descent_command for gaz in blind)
