"""Touchdown on evidence, the crash verdict, a drone that stays ours, no surprise takeoff: the
navdata plausibility rules alone, and the autopilot on the kinematic stand-in of
test_autopilot.py with scripted navdata (glitches, foreign emergencies, restarts, hijacks)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autoland.control.autopilot import Autopilot
from autoland.control.failsafe import fall
from autoland.control.plausibility import NavdataPlausibility
from autoland.params import load_config
from autoland.station.summary import EXIT_CRASHED, EXIT_LOST_CONTROL, exit_code
from autoland.types import FlightAction, NavSample, PilotCommand
from test_autopilot import DT, KinematicDrone, TruthEstimator, fly, states_of

NAV_PERIOD_S = 1.0 / 15.0  # demo navdata


@pytest.fixture(scope="module")
def config():
    return load_config()


def sample(t_s, height_m=1.3, *, roll=0.0, pitch=0.0, yaw=0.0, velocity=(0.0, 0.0, 0.0), flags=1, major=4):
    return NavSample(t_s, flags, major, 80.0, roll, pitch, yaw, height_m, velocity)


def with_evidence(config, **changes):
    evidence = dataclasses.replace(config.control.evidence, **changes)
    return dataclasses.replace(config, control=dataclasses.replace(config.control, evidence=evidence))


# ---------------------------------------------------------------- navdata plausibility


def test_a_height_glitch_is_rejected_and_counted_and_the_next_reading_taken(config):
    gate = NavdataPlausibility(config.control.evidence)
    assert gate.accept(sample(0.0)) and gate.accept(sample(NAV_PERIOD_S))
    assert not gate.accept(sample(2 * NAV_PERIOD_S, 0.05))  # 5 cm while at 1.3 m
    assert gate.counts.rejected == 1 and "height" in gate.counts.last_reason
    assert gate.accept(sample(3 * NAV_PERIOD_S, 1.29))
    assert gate.counts.accepted == 3


@pytest.mark.parametrize("field, value", [
    ("roll", 0.9), ("pitch", -0.9), ("yaw", 2.0), ("velocity", (4.0, 0.0, 0.0)), ("velocity", (0.0, 0.0, -3.0)),
])
def test_an_attitude_or_velocity_jump_is_rejected(config, field, value):
    gate = NavdataPlausibility(config.control.evidence)
    assert gate.accept(sample(0.0))
    assert not gate.accept(sample(NAV_PERIOD_S, **{field: value}))
    assert gate.counts.rejected == 1


def test_a_non_finite_reading_is_rejected_and_never_believed(config):
    gate = NavdataPlausibility(config.control.evidence)
    assert gate.accept(sample(0.0))
    for k in range(1, 20):
        assert not gate.accept(sample(k * NAV_PERIOD_S, math.nan))
    assert not gate.accept(sample(21 * NAV_PERIOD_S, velocity=(math.inf, 0.0, 0.0)))


def test_a_level_that_stays_is_believed_once_free_fall_could_have_reached_it(config):
    e = config.control.evidence
    gate = NavdataPlausibility(e)
    assert gate.accept(sample(0.0, 1.3))
    t, accepted_at = 0.0, None
    while accepted_at is None and t < 2.0:
        t += NAV_PERIOD_S
        if gate.accept(sample(t, 0.05)):  # a stuck sensor, or a step of the floor under the drone
            accepted_at = t
    free_fall_s = math.sqrt(2 * (1.25 - e.height_noise_m) / e.max_vertical_accel_m_s2)
    assert accepted_at is not None and free_fall_s <= accepted_at <= free_fall_s + NAV_PERIOD_S
    assert gate.counts.rejected == round(accepted_at / NAV_PERIOD_S) - 1


def test_a_free_fall_and_navdata_back_after_a_gap_are_physics(config):
    gate = NavdataPlausibility(config.control.evidence)
    t, z, v = 0.0, 1.3, 0.0
    assert gate.accept(sample(t, z))
    while z > 0.0:  # motors cut at 1.3 m: the estimate's vertical speed one reading behind the truth
        previous_v = v
        t, v = t + NAV_PERIOD_S, v - 9.81 * NAV_PERIOD_S
        z = max(0.0, z + (v + previous_v) / 2 * NAV_PERIOD_S)
        assert gate.accept(sample(t, z), vz_m_s=previous_v), gate.counts.last_reason
    assert gate.accept(sample(t + 3.0, 0.0, yaw=2.5, flags=0, major=2))  # back, restarted, after 3 s
    assert gate.counts.rejected == 0


def test_a_fall_passes_through_the_heights_between_a_glitch_does_not():
    falling = tuple((0.07 * k, 1.3 - 0.5 * 9.81 * (0.07 * k) ** 2) for k in range(8))
    assert fall(falling, 0.3, 1.2) is not None
    glitch = ((0.0, 1.3), (0.07, 1.3), (0.14, 1.3), (0.21, 0.05), (0.28, 0.05))
    assert fall(glitch, 0.3, 1.2) is None
    descent = tuple((0.07 * k, 1.3 - 0.05 * k) for k in range(20))  # 0.7 m/s, the fastest commanded
    assert fall(descent, 0.3, 1.2) is None
    # A fast descent (0.9 m/s) and one reading of 0 at 0.52 m: no fall (a baseline's descent under glitches).
    glitch_in_descent = tuple((0.067 * k, 1.0 - 0.06 * k) for k in range(9)) + ((0.6, 0.0),)
    assert fall(glitch_in_descent, 0.3, 1.2) is None
    cut_at_45_cm = tuple((t, max(0.0, 0.45 - 0.5 * 9.81 * t * t)) for t in (0.0, 0.067, 0.133, 0.2, 0.267, 0.333))
    assert fall(cut_at_45_cm, 0.3, 1.2) is not None
    noisy_200_hz = tuple((0.005 * k, max(0.0, 1.3 - 0.5 * 9.81 * (0.005 * k) ** 2) + 0.01 * (-1) ** k)
                         for k in range(110))
    assert fall(noisy_200_hz, 0.3, 1.2) is not None


# ---------------------------------------------------------------- stand-ins


class GlitchyDrone(KinematicDrone):
    """The stand-in whose ultrasound reads `glitch_m` for `duration_s` every `every_s` in the air."""

    def __init__(self, every_s=2.0, glitch_m=0.05, duration_s=0.0, **kwargs):
        super().__init__(**kwargs)
        self.every_s, self.glitch_m, self.duration_s = every_s, glitch_m, duration_s
        self.next_glitch_s = every_s
        self.glitch_until = -1.0
        self.glitches = 0

    def nav(self):
        sample = super().nav()
        if self.position[2] > 0.0 and self.major in (3, 4) and self.t >= self.next_glitch_s:
            self.next_glitch_s += self.every_s
            self.glitch_until = self.t + self.duration_s
            self.glitches += 1
        if self.t <= self.glitch_until:
            return dataclasses.replace(sample, height_m=self.glitch_m)
        return sample


class FallingDrone(KinematicDrone):
    """The stand-in whose cut motors let it fall (the plain stand-in drops to the floor at once);
    an emergency reset in the air is ignored, as the simulated drone does."""

    def apply(self, action, command):
        if action is FlightAction.RESET_EMERGENCY and self.position[2] > 0.0:
            action = FlightAction.NONE
        super().apply(action, command)

    def step(self, dt):
        if self.major == 0 and self.position[2] > 0.0:
            self.t += dt
            self.velocity[:2] = 0.0
            self.velocity[2] -= 9.81 * dt
            self.position[2] = max(0.0, self.position[2] + self.velocity[2] * dt)
            return
        super().step(dt)


def transition_to(pilot, state):
    return next(tr for tr in pilot.transitions if tr.state == state)


def fly_until(config, drone, state, event, **kwargs):
    """fly() with `event(pilot, drone, t)` called once, at the first tick in `state`."""
    fired = {}

    def watch(t, pilot):
        if "t" not in fired and pilot.state == state:
            fired["t"] = t
            event(pilot, drone, t)
        return False

    pilot, drone, log = fly(config, drone=drone, hide_marker=watch, **kwargs)
    return pilot, drone, log, fired.get("t")


# ---------------------------------------------------------------- touchdown on evidence


@pytest.mark.parametrize("strategy", ["slicing", "pid", "predictive"])
def test_a_5_cm_glitch_every_2_s_never_cuts_the_motors_in_the_air(config, strategy):
    drone = GlitchyDrone(every_s=2.0, glitch_m=0.05)
    pilot, drone, log = fly(config, strategy, drone=drone)
    assert drone.glitches >= 5
    assert drone.touchdown is not None and drone.touchdown[2] < 0.2, pilot.transitions
    assert pilot.outcome.result == "landed" and pilot.outcome.on_marker, pilot.transitions
    assert pilot.counters["navdata_rejected"] >= drone.glitches - 1  # the last may come after the cut


def test_a_held_glitch_believed_in_the_end_is_refused_by_the_vision_height(config):
    drone = GlitchyDrone(every_s=1000.0, glitch_m=0.05, duration_s=0.8)

    def arm(pilot, drone, t):
        drone.next_glitch_s = t  # the glitch starts as the descent does, at 1.3 m

    pilot, drone, log, t_descend = fly_until(config, drone, "DESCEND", arm)
    assert t_descend is not None and drone.glitches == 1
    assert pilot.counters["navdata_rejected"] >= 2  # rejected until free fall could explain it...
    assert pilot.counters["cuts_refused"] >= 1  # ... but the marker was seen from high up
    assert "vision saw the marker" in pilot.descent.refusal
    assert drone.touchdown is not None and drone.touchdown[2] < 0.2
    assert pilot.outcome.result == "landed"


def test_no_cut_sooner_than_the_fastest_descent_reaches_the_floor(config):
    pilot = Autopilot(config, "slicing", estimator=TruthEstimator(KinematicDrone()))
    drone = pilot.estimator.drone
    drone.major, drone.position[2] = 4, 1.3
    pilot.on_navdata(drone.nav())
    pilot.descent.enter(0.0, 1.3)
    for k in range(3):  # readings of 5 cm, accepted (free fall could explain them), 0.5 s into the descent
        pilot.on_navdata(dataclasses.replace(drone.nav(), t_capture_s=0.45 + 0.02 * k, height_m=0.05))
    p = pilot.perception.sense(0.5)
    assert p.navdata_rejected == 0 and len(p.heights) == 4
    assert pilot.descent.touchdown(0.5, p, ultrasound=True) is None
    assert "since the descent began" in pilot.descent.refusal


def test_one_reading_below_the_cut_height_cuts_only_continuous_with_the_one_before(config):
    pilot = Autopilot(config, "slicing", estimator=TruthEstimator(KinematicDrone()))
    drone = pilot.estimator.drone
    drone.major, drone.position[2] = 4, 0.27  # truth (and the fused height) above the cut height
    pilot.descent.enter(-10.0, 1.3)
    margin = config.control.evidence.confirm_margin_m
    pilot.on_navdata(dataclasses.replace(drone.nav(), t_capture_s=0.0, height_m=0.15 + margin + 0.02))
    pilot.on_navdata(dataclasses.replace(drone.nav(), t_capture_s=0.067, height_m=0.10))  # a glitch low down
    p = pilot.perception.sense(0.07)
    assert p.navdata_rejected == 0 and pilot.descent.touchdown(0.07, p, ultrasound=True) is None
    pilot.on_navdata(dataclasses.replace(drone.nav(), t_capture_s=0.133, height_m=0.12))
    p = pilot.perception.sense(0.14)
    cut = pilot.descent.touchdown(0.14, p, ultrasound=True)
    assert cut is not None and cut.state == "TOUCHDOWN" and "0.120 m" in cut.reason


# ---------------------------------------------------------------- the crash verdict


def test_a_cut_far_above_the_floor_is_a_crash_with_its_own_exit_code(config):
    # Cut at 0.9 m with the evidence rules relaxed: the station's own cut, then the fall.
    high = with_evidence(config, ground_effect_height_m=2.0, vision_margin_m=2.0, max_descent_speed_m_s=100.0)
    high = dataclasses.replace(high, control=dataclasses.replace(high.control, cut_height_m=0.9))
    pilot, drone, log = fly(high, drone=FallingDrone())
    assert "TOUCHDOWN" in states_of(pilot) and drone.touchdown[2] > 0.8
    assert pilot.outcome.result == "crashed" and not pilot.outcome.landed and not pilot.outcome.on_marker
    assert "a fall" in pilot.failsafes.reason
    assert exit_code(pilot.outcome) == EXIT_CRASHED == 9


def test_an_emergency_the_station_did_not_order_is_a_crash_seen_within_half_a_second(config):
    def cut(pilot, drone, t):
        drone.apply(FlightAction.EMERGENCY, PilotCommand.hovering())
        cut.t = t

    pilot, drone, log, t_centre = fly_until(config, FallingDrone(), "CENTRE", cut)
    lost = transition_to(pilot, "LOST_CONTROL")
    assert 0.0 < lost.t_s - cut.t <= 0.5, lost
    assert "emergency the station did not order" in lost.reason
    assert pilot.outcome.result == "crashed" and exit_code(pilot.outcome) == EXIT_CRASHED
    assert FlightAction.TAKEOFF not in [out.action for t, out in log if t > cut.t]


def test_the_drone_landed_while_flying_high_is_a_crash(config):
    def restart(pilot, drone, t):
        drone.position[2], drone.velocity[:] = 0.0, 0.0  # rebooted on the floor, navdata uninterrupted
        drone.major = 2
        restart.t = t

    pilot, drone, log, _ = fly_until(config, KinematicDrone(), "ACQUIRE", restart)
    lost = transition_to(pilot, "LOST_CONTROL")
    e = config.control.evidence
    # The 1.3 m step is rejected as no physics until a free fall could have made it; then 0.5 s.
    believed_s = math.sqrt(2 * (1.3 - e.height_noise_m) / e.max_vertical_accel_m_s2)
    assert believed_s < lost.t_s - restart.t <= believed_s + 0.5, lost
    assert "reports landed while flying" in lost.reason
    assert pilot.outcome.result == "crashed"
    actions = [out.action for _, out in log if out.action is not FlightAction.NONE]
    assert actions.count(FlightAction.TAKEOFF) == 1 and actions[-1] is FlightAction.LAND


# ---------------------------------------------------------------- the drone stays ours


class DeafDrone(KinematicDrone):
    """The stand-in that ignores LAND (another controller holds it)."""

    def apply(self, action, command):
        if action is not FlightAction.LAND:
            super().apply(action, command)


def test_a_land_that_the_drone_does_not_follow_is_a_declared_loss_of_control(config):
    events = {8.0: lambda pilot, drone, t: setattr(drone, "battery", 10.0)}
    pilot, drone, log = fly(config, drone=DeafDrone(), events=events, duration_s=40)
    land = transition_to(pilot, "LAND_HERE")
    lost = transition_to(pilot, "LOST_CONTROL")
    follow_s = config.control.evidence.land_follow_s
    assert follow_s < lost.t_s - land.t_s <= follow_s + 0.5, (land, lost)
    assert "ignores the LAND" in lost.reason
    assert pilot.outcome is not None and pilot.outcome.result == "lost_control"
    assert exit_code(pilot.outcome) == EXIT_LOST_CONTROL


class HijackedDrone(KinematicDrone):
    """The stand-in flown by someone else from `at_s` on: it climbs at 0.5 m/s whatever we send."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.at_s = math.inf

    def apply(self, action, command):
        super().apply(action, command)
        if self.t >= self.at_s:
            self.hovering = False
            self.target_velocity[:] = (0.0, 0.0, 0.5)


def test_the_height_going_against_the_commanded_descent_is_a_loss_of_control(config):
    def hijack(pilot, drone, t):
        drone.at_s = drone.t
        hijack.t = t

    pilot, drone, log, _ = fly_until(config, HijackedDrone(), "DESCEND", hijack)
    lost = transition_to(pilot, "LOST_CONTROL")
    e = config.control.evidence
    assert "against the commanded descent" in lost.reason
    # The evidence: the height 0.3 m the wrong way (0.6 s at 0.5 m/s, after the stand-in's lag).
    assert e.disobey_s <= lost.t_s - hijack.t <= e.disobey_m / 0.5 + 0.25 + 0.5, lost
    assert pilot.outcome.result == "lost_control"


def test_a_drone_landing_by_itself_while_flown_is_a_loss_of_control_and_landed(config):
    def landing(pilot, drone, t):
        drone.major = 8
        landing.t = t

    pilot, drone, log, _ = fly_until(config, KinematicDrone(), "CENTRE", landing)
    lost = transition_to(pilot, "LOST_CONTROL")
    assert 0.0 < lost.t_s - landing.t <= 0.5 and "landing by itself" in lost.reason
    assert pilot.outcome.result == "lost_control" and drone.major == 2


def test_a_takeoff_the_drone_does_not_follow_fails_early(config):
    class Stuck(KinematicDrone):
        def apply(self, action, command):
            if action is not FlightAction.TAKEOFF:
                super().apply(action, command)

    pilot, drone, log = fly(config, drone=Stuck(), duration_s=20)
    takeoff, land = transition_to(pilot, "TAKEOFF"), transition_to(pilot, "LAND_HERE")
    follow_s = config.control.evidence.takeoff_follow_s
    assert follow_s < land.t_s - takeoff.t_s <= follow_s + 0.5 and "did not start taking off" in land.reason
    assert pilot.outcome.result == "takeoff_failed"


# ---------------------------------------------------------------- no surprise takeoff


def test_link_lost_lands_and_a_drone_back_restarted_is_never_taken_off_again(config):
    drone = KinematicDrone()
    gap = {}

    def restarted_nav():
        sample = KinematicDrone.nav(drone)
        if "from" in gap and drone.t < gap["from"] + 2.0:
            return None
        return sample

    def lose(pilot, d, t):
        gap["from"] = d.t
        d.position[2], d.velocity[:], d.major = 0.0, 0.0, 2  # it rebooted: back landed, in bootstrap
        d.flags |= 1 << 11

    pilot = Autopilot(config, "slicing", estimator=TruthEstimator(drone))
    log, t = [], 0.0
    while t < 40.0 and not pilot.finished:
        if "from" not in gap and pilot.state == "CENTRE":
            lose(pilot, drone, t)
        sample = restarted_nav()
        if sample is not None:
            pilot.on_navdata(sample)
        pilot.on_frame(drone.t, drone.fix())
        out = pilot.step(t)
        drone.apply(out.action, out.command)
        log.append((t, out))
        drone.step(DT)
        t += DT
    lost = transition_to(pilot, "LINK_LOST")
    assert [out.action for tt, out in log if abs(tt - lost.t_s) < 1e-9] == [FlightAction.LAND]
    assert pilot.outcome.result == "link_lost" and "restarted" in pilot.outcome.reason
    actions = [out.action for _, out in log if out.action is not FlightAction.NONE]
    assert actions == [FlightAction.TAKEOFF, FlightAction.LAND], actions
    assert drone.major == 2 and drone.position[2] == 0.0  # still on the floor


# ---------------------------------------------------------------- non-finite demands


def test_a_non_finite_demand_is_a_hover_and_counted(config):
    pilot = Autopilot(config, "slicing", estimator=TruthEstimator(KinematicDrone()))
    pilot.on_navdata(KinematicDrone().nav())
    pilot.step(0.0)
    for demand, climb in ((np.array([math.nan, 0.0]), 0.0), (np.zeros(2), math.inf), (np.array([0.1, -math.inf]), 0.2)):
        assert pilot._command(demand, climb).hover
    assert pilot.counters["nonfinite_demands"] == 3
    assert not pilot._command(np.array([0.1, 0.0]), 0.2).hover
    assert pilot.counters["nonfinite_demands"] == 3


def test_navdata_back_during_a_takeoff_lands_the_drone_and_never_leaves_it_flying(config):
    # Navdata stops just after the takeoff command and comes back while the drone is still taking
    # off (ctrl state 6, motors on): the drone is landed, not left to finish a takeoff nobody watches.
    class FinishesItsTakeoff(KinematicDrone):
        """Like the firmware: a land asked during the takeoff waits until the climb is done."""

        land_asked = False

        def apply(self, action, command):
            if action is FlightAction.LAND and self.major == 6:
                self.land_asked = True
                return
            super().apply(action, command)

        def step(self, dt):
            super().step(dt)
            if self.land_asked and self.major == 4:
                self.land_asked = False
                super().apply(FlightAction.LAND, PilotCommand.hovering())

    drone = FinishesItsTakeoff()
    pilot = Autopilot(config, "slicing", estimator=TruthEstimator(drone))
    gap = {}
    t = 0.0
    while t < 20.0 and not pilot.finished:
        if "from" not in gap and pilot.state == "TAKEOFF" and drone.major == 6:
            gap["from"] = t
        in_gap = "from" in gap and t < gap["from"] + config.control.failsafe.link_lost_s + 0.3
        if not in_gap:
            pilot.on_navdata(drone.nav())
        out = pilot.step(t)
        drone.apply(out.action, out.command)
        drone.step(DT)
        t += DT
    lost = transition_to(pilot, "LINK_LOST")
    land_here = transition_to(pilot, "LAND_HERE")
    assert land_here.t_s > lost.t_s and "taking_off, not on the ground" in land_here.reason
    assert pilot.outcome.result == "link_lost"
    assert drone.major == 2 and drone.position[2] == 0.0  # landed, not hovering unwatched
