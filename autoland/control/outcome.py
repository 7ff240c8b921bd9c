"""What the autopilot reports: each step's `ControlOutput`, and how the mission ended (`Outcome`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autoland.config import POSITIVE
from autoland.control.states import State
from autoland.types import FlightAction, PilotCommand


@dataclass(frozen=True)
class ControlOutput:
    action: FlightAction
    command: PilotCommand
    state: State
    # For the status line and the recorder.
    height_m: float | None = None
    error_m: float | None = None  # horizontal, camera centre to marker centre (estimate)
    marker_seen: bool = False
    yaw_error_rad: float | None = None


RESULTS = (
    "landed",  # touched down by the landing sequence (on_marker says where)
    "marker_lost",  # retries exhausted, landed where it was
    "battery_low",
    "aborted",  # Ctrl-C: landed where it was
    "emergency",  # second Ctrl-C: motors cut
    "link_lost",
    "timeout",
    "takeoff_failed",
    "refused",  # the drone was not in a state to take off
    "dry_run",
    "crashed",  # the drone fell, was cut far above the floor, or went into an emergency not ordered
    "lost_control",  # the drone stopped obeying (landing by itself, ignoring a LAND, climbing against us)
    "limit",  # a limit of control.limits was breached: landed where it was
    "wrong_marker",  # only other marker ids in view: landed where it was
    "reset_failed",  # landed, but the emergency reset after the motor cut failed every attempt
)

# Results in which the drone never touched down under the autopilot's landing.
NOT_LANDED = ("link_lost", "takeoff_failed", "refused", "dry_run", "crashed", "lost_control")


@dataclass(frozen=True)
class OutcomeParams:
    """What "on the marker" means, for `autoland fly` (the estimate) and `autoland trials` (the
    simulated truth) alike; and how hard the emergency reset after the motor cut is tried."""

    on_marker_error_m: float = field(metadata={**POSITIVE, "max": 100})  # camera centre to marker centre
    on_marker_yaw_deg: float = field(metadata={**POSITIVE, "max": 180})  # heading against the marker's x_G axis
    reset_attempts: int = field(metadata={"min": 1, "max": 100})  # emergency resets tried before giving up


def on_marker_verdict(error_m: float | None, yaw_deg: float | None, params: OutcomeParams) -> tuple[bool, bool]:
    """(close enough, aligned enough) by the configured criteria (a missing value fails)."""
    close = error_m is not None and math.isfinite(error_m) and error_m <= params.on_marker_error_m
    aligned = yaw_deg is not None and math.isfinite(yaw_deg) and abs(yaw_deg) <= params.on_marker_yaw_deg
    return close, aligned


@dataclass(frozen=True)
class Outcome:
    """How the mission ended. `result` is one of RESULTS."""

    result: str
    landed: bool
    on_marker: bool
    final_error_m: float | None  # estimated camera centre to marker centre at touchdown
    yaw_error_deg: float | None
    started_s: float | None  # start of the autoland proper (APPROACH, the paper's t = 10 s)
    touchdown_s: float | None
    reason: str

    @property
    def duration_s(self) -> float | None:
        if self.started_s is None or self.touchdown_s is None:
            return None
        return self.touchdown_s - self.started_s

    @classmethod
    def of(cls, result: str, touchdown: tuple[float, float | None, float] | None, started_s: float | None,
           reason: str, criteria: OutcomeParams) -> Outcome:
        """The outcome of a mission with this result and touchdown (t_s, error_m, yaw_error_rad),
        on the marker by `criteria` (distance and yaw)."""
        landed = result not in NOT_LANDED and touchdown is not None
        error = touchdown[1] if touchdown else None
        yaw_error = touchdown[2] if touchdown else None
        yaw_error_deg = None if yaw_error is None else abs(math.degrees(yaw_error))
        close, aligned = on_marker_verdict(error, yaw_error_deg, criteria)
        return cls(
            result=result,
            landed=landed,
            on_marker=bool(landed and close and aligned),
            final_error_m=error,
            yaw_error_deg=yaw_error_deg,
            started_s=started_s,
            touchdown_s=touchdown[0] if touchdown else None,
            reason=reason,
        )
