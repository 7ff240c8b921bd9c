"""How a mission ended: the autopilot's `Outcome` and the results it may carry."""

from __future__ import annotations

from dataclasses import dataclass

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
)

# Results in which the drone never touched down under the autopilot's landing.
NOT_LANDED = ("link_lost", "takeoff_failed", "refused", "dry_run")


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
