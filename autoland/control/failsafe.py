"""The failsafes every state is guarded by (abort, link lost, mission timeout, battery), and the
mission's result as the failsafes and the landing decide it."""

from __future__ import annotations

from autoland.control.machine import Go
from autoland.control.params import FailsafeParams, PhaseParams
from autoland.control.perception import Percept
from autoland.control.states import AIRBORNE, State


class Failsafes:
    def __init__(self, failsafe: FailsafeParams, phases: PhaseParams, dry_run: bool):
        self.failsafe = failsafe
        self.phases = phases
        self.dry_run = dry_run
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
