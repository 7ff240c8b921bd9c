"""The failsafes every state is guarded by (abort, link lost, a drone that crashed or no longer
obeys, mission timeout, battery), and the mission's result as the failsafes and the landing
decide it."""

from __future__ import annotations

import math

from autoland.ardrone.states import AIRBORNE_CTRL_STATES, CtrlState
from autoland.control.machine import Go
from autoland.control.params import EvidenceParams, FailsafeParams, PhaseParams
from autoland.control.perception import HeightPoint, Percept
from autoland.control.states import AIRBORNE, State
from autoland.types import FlightAction, PilotCommand

# Flying under our commands (PCMD flag 1 or our hover): the drone landing here was not ordered.
COMMANDED_FLIGHT = frozenset({
    State.CLIMB, State.EXCITE, State.APPROACH, State.ACQUIRE, State.CENTRE, State.ALIGN, State.DESCEND, State.HOLD,
    State.REACQUIRE,
})
# Where a LAND was ordered and the drone must follow it.
LANDING_ORDERED = frozenset({State.LAND_HERE, State.TOUCHDOWN})


# A fall is a run of consecutive steps down, each faster than the fall speed, between readings
# at least FALL_STEP_S apart (at 200 Hz the ultrasound's noise alone makes single steps fast): at
# least FALL_MIN_STEPS of them, none more than FALL_MAX_STEP_FRACTION of the run. A glitch, or a
# stuck sensor's new level, is one step, however fast the descent around it (a 0.9 m/s descent
# and a reading of 0 is no fall); a cut at 0.45 m falls through 3 steps at 15 Hz.
FALL_STEP_S = 0.06
FALL_MIN_STEPS = 3
FALL_MAX_STEP_FRACTION = 0.6


def fall(heights: tuple[HeightPoint, ...], drop_m: float, speed_m_s: float) -> tuple[float, float] | None:
    """(drop m, mean speed m/s) of the largest fall among the readings, None without one: a run of
    steps down faster than `speed_m_s` adding up to `drop_m` or more."""
    spaced: list[HeightPoint] = []
    for point in heights:
        if not spaced or point[0] - spaced[-1][0] >= FALL_STEP_S:
            spaced.append(point)
    worst: tuple[float, float] | None = None
    run_start_s, run_drop_m, run_steps, run_largest_m = 0.0, 0.0, 0, 0.0
    for (t0, h0), (t1, h1) in zip(spaced, spaced[1:], strict=False):  # pairs of neighbours
        step_m = h0 - h1
        if step_m < speed_m_s * (t1 - t0):
            run_drop_m, run_steps, run_largest_m = 0.0, 0, 0.0
            continue
        if run_steps == 0:
            run_start_s = t0
        run_drop_m, run_steps, run_largest_m = run_drop_m + step_m, run_steps + 1, max(run_largest_m, step_m)
        spread = run_largest_m <= FALL_MAX_STEP_FRACTION * run_drop_m
        if run_steps >= FALL_MIN_STEPS and run_drop_m >= drop_m and spread and (worst is None or run_drop_m > worst[0]):
            worst = (run_drop_m, run_drop_m / (t1 - run_start_s))
    return worst


class DroneWatch:
    """What the drone reports against what the station ordered, every step: a fall, an emergency
    not ordered, a landing not ordered, a LAND or TAKEOFF not followed, the height going against
    the commanded climb. Fed each step's output by `sent`."""

    def __init__(self, evidence: EvidenceParams):
        self.evidence = evidence
        self.emergency_ordered = False
        self.takeoff_at: float | None = None
        self.land_at: float | None = None  # the last LAND ordered
        self.seen_taking_off = False
        self.command: PilotCommand = PilotCommand.hovering()  # the last PCMD sent
        self._against: tuple[float, float, int] | None = None  # (since, height then, climb sign)

    def sent(self, now_s: float, action: FlightAction, command: PilotCommand) -> None:
        if action is FlightAction.EMERGENCY:
            self.emergency_ordered = True
        elif action is FlightAction.TAKEOFF:
            self.takeoff_at = now_s
        elif action is FlightAction.LAND:
            self.land_at = now_s
        self.command = command

    def check(self, now_s: float, state: State | None, p: Percept, fresh: bool) -> tuple[str, str] | None:
        """(result, reason) of a crash or a loss of control seen now, else None."""
        e, nav = self.evidence, p.nav
        if nav is None or not fresh or state is None:
            return None
        if nav.ctrl_state is CtrlState.TAKING_OFF:
            self.seen_taking_off = True
        dropped = fall(p.received_heights, e.fall_drop_m, e.fall_speed_m_s)
        if dropped is not None and (state in AIRBORNE or state in (State.TOUCHDOWN, State.LANDED)):
            return "crashed", f"a fall: {dropped[0]:.2f} m at {dropped[1]:.1f} m/s"
        if nav.emergency and not self.emergency_ordered and state in AIRBORNE:
            return "crashed", f"an emergency the station did not order (state word 0x{nav.state_flags:08x})"
        if state in COMMANDED_FLIGHT:
            believed_m = max([p.height_m or 0.0, *(h for _, h in p.heights_since(nav.t_capture_s - 1.0))])
            if nav.landed and (state is not State.DESCEND or believed_m > e.crash_height_m):
                return "crashed", f"the drone reports landed while flying at {believed_m:.2f} m"
            if nav.ctrl_state is CtrlState.LANDING and state is not State.DESCEND:
                return "lost_control", "the drone is landing by itself"
        if (state in LANDING_ORDERED and self.land_at is not None and now_s - self.land_at > e.land_follow_s
                and nav.ctrl_state in AIRBORNE_CTRL_STATES):
            late_s = now_s - self.land_at
            return "lost_control", f"the drone ignores the LAND ({nav.ctrl_state.label} {late_s:.1f} s after it)"
        return self._against_command(now_s, state, p)

    def _against_command(self, now_s: float, state: State, p: Percept) -> tuple[str, str] | None:
        e, command = self.evidence, self.command
        sign = 0
        if state in COMMANDED_FLIGHT and not command.hover and abs(command.gaz) >= e.disobey_gaz:
            sign = 1 if command.gaz > 0 else -1
        height = p.height_m
        if sign == 0 or height is None or not math.isfinite(height):
            self._against = None
            return None
        if self._against is None or self._against[2] != sign:
            self._against = (now_s, height, sign)
            return None
        since, start_m, _ = self._against
        moved_m = (height - start_m) * sign  # > 0 along the command
        if now_s - since >= e.disobey_s and moved_m <= -e.disobey_m:
            direction = "climb" if sign > 0 else "descent"
            return "lost_control", (f"the height went {abs(moved_m):.2f} m against the commanded {direction} "
                                    f"in {now_s - since:.1f} s")
        return None

    def takeoff_refusal(self, now_s: float, p: Percept) -> str | None:
        """Why the drone is not following the TAKEOFF (None: it is, or it is too early to say)."""
        nav = p.nav
        if nav is None or self.takeoff_at is None:
            return None
        if self.seen_taking_off and nav.landed:
            return "the drone is back on the ground during the takeoff"
        if not self.seen_taking_off and not nav.airborne and now_s - self.takeoff_at > self.evidence.takeoff_follow_s:
            late_s = now_s - self.takeoff_at
            return f"the drone did not start taking off ({nav.ctrl_state.label} {late_s:.1f} s after it)"
        return None


class Failsafes:
    def __init__(self, failsafe: FailsafeParams, phases: PhaseParams, dry_run: bool, evidence: EvidenceParams):
        self.failsafe = failsafe
        self.phases = phases
        self.dry_run = dry_run
        self.watch = DroneWatch(evidence)
        self.result: str | None = None  # set when a failsafe takes over, else "landed"
        self.reason = ""
        self.mission_start_s: float | None = None  # takeoff (or CLIMB when already airborne)
        self.link_lost_at_count = 0  # navdata reports received when the link was lost
        self._abort_requests = 0
        self._abort_pending: str | None = None

    def request_abort(self) -> None:
        """Ctrl-C: land where it is; a second request cuts the motors."""
        self._abort_requests += 1
        self._abort_pending = "emergency" if self._abort_requests >= 2 else "abort"

    def land_here(self, result: str, reason: str) -> Go:
        if self.result is None:
            self.result, self.reason = result, reason
        return Go(State.LAND_HERE, reason)

    def finish(self, result: str, reason: str) -> Go:
        if self.result is None or result == "link_lost":
            self.result, self.reason = result, reason
        return Go(State.DONE, reason)

    def crashed(self, result: str, reason: str) -> None:
        """A crash or a loss of control overrides whatever the flight believed before."""
        if self.result not in ("crashed", "lost_control"):
            self.result, self.reason = result, reason

    def guard(self, now_s: float, state: State | None, p: Percept, nav_count: int) -> Go | None:
        """The failsafe that takes over in this tick, if any."""
        if self._abort_pending is not None:
            request, self._abort_pending = self._abort_pending, None
            if request == "emergency" and state != State.EMERGENCY:
                self.result, self.reason = "emergency", "second abort request: motors cut"
                return Go(State.EMERGENCY, "second abort request: cut the motors")
            if request == "abort":
                if state in (State.IDLE, State.DRY_RUN):
                    return self.finish("dry_run" if self.dry_run else "aborted", "abort requested before takeoff")
                if (state in AIRBORNE or state == State.LINK_LOST) and state != State.LAND_HERE:
                    self.result, self.reason = "aborted", "abort requested"
                    return Go(State.LAND_HERE, "abort requested: landing where it is")
        if state in AIRBORNE and p.navdata_age_s > self.failsafe.link_lost_s:
            self.link_lost_at_count = nav_count
            return Go(State.LINK_LOST, f"no navdata for {p.navdata_age_s:.2f} s")
        seen = self.watch.check(now_s, state, p, p.navdata_age_s <= self.failsafe.link_lost_s)
        if seen is not None:
            result, reason = seen
            self.crashed(result, reason)
            if state in AIRBORNE:
                return Go(State.LOST_CONTROL, reason)
            # After the cut: the landing sequence goes on, the verdict is a crash.
        if state is State.TAKEOFF:
            refusal = self.watch.takeoff_refusal(now_s, p)
            if refusal is not None:
                return self.land_here("takeoff_failed", refusal)
        if state in AIRBORNE and state != State.LAND_HERE and self.mission_start_s is not None:
            if now_s - self.mission_start_s > self.phases.mission_timeout_s:
                return self.land_here("timeout", f"mission timeout ({self.phases.mission_timeout_s:g} s)")
        battery = None if p.nav is None else p.nav.battery_pct
        if (
            battery is not None
            and battery < self.failsafe.battery_land_pct
            and state in AIRBORNE
            and state not in (State.LAND_HERE, State.DESCEND)
        ):
            return self.land_here("battery_low", f"battery {battery:.0f} % < {self.failsafe.battery_land_pct:g} %")
        return None
