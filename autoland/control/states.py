"""The landing states (the paper's Figures 8-9 plus the failsafes), named as they are recorded."""

from __future__ import annotations

from enum import Enum


class State(str, Enum):
    """A state of the autopilot. A str: it compares, formats and serialises as its name, the one
    recorded in transitions and trial records (enum.StrEnum is Python 3.11+)."""

    def __str__(self) -> str:
        return str.__str__(self)

    def __format__(self, spec: str) -> str:
        return str.__format__(self, spec)

    IDLE = "IDLE"
    DRY_RUN = "DRY_RUN"
    TAKEOFF = "TAKEOFF"
    CLIMB = "CLIMB"
    EXCITE = "EXCITE"  # a few small tilt steps at the climb height: the drone identified
    APPROACH = "APPROACH"
    ACQUIRE = "ACQUIRE"
    CENTRE = "CENTRE"
    ALIGN = "ALIGN"
    DESCEND = "DESCEND"
    TOUCHDOWN = "TOUCHDOWN"
    LANDED = "LANDED"
    HOLD = "HOLD"  # marker lost: hover, waiting for it
    REACQUIRE = "REACQUIRE"  # then climb to see more floor
    LAND_HERE = "LAND_HERE"  # battery, abort, timeout, retries exhausted
    LINK_LOST = "LINK_LOST"  # no navdata
    EMERGENCY = "EMERGENCY"  # second abort: motors cut
    LOST_CONTROL = "LOST_CONTROL"  # the drone no longer obeys, or crashed: land, report it
    DONE = "DONE"


# The states in which the drone is in the air under the autopilot's control.
AIRBORNE = frozenset({
    State.TAKEOFF, State.CLIMB, State.EXCITE, State.APPROACH, State.ACQUIRE, State.CENTRE, State.ALIGN, State.DESCEND,
    State.HOLD, State.REACQUIRE, State.LAND_HERE,
})
