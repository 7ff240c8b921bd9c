"""Config section `station:` of the ground-station runtimes (sources in config/default.yaml)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from autoland.config import NON_NEGATIVE, POSITIVE


@dataclass(frozen=True)
class StationParams:
    # The control loop's period, real time and lock-step alike (paper eq. 4: dt = 0.041 s): its
    # fixed rate with `control_trigger: period`; with `frame` the loop steps on every vision
    # result and at the latest this long after its previous step.
    control_period_s: float = field(metadata={"min": 0.005, "max": 0.5})
    control_trigger: Literal["frame", "period"]
    # Live status: rewritten in place this often on a TTY, a plain line this often otherwise.
    status_tty_period_s: float = field(metadata={**POSITIVE, "max": 3600})
    status_plain_period_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Preflight (`autoland check`, and `autoland fly` before takeoff).
    preflight_min_battery_pct: float = field(metadata={"min": 0, "max": 100})
    preflight_video_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    dry_run_s: float = field(metadata={**POSITIVE, "max": 3600})  # --dry-run: how long to run everything but takeoff
    # After the mission's own timeout, the runtime gives up this much later whatever happens.
    run_margin_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    # Lock-step: the world's step, the vision every n-th camera frame (1 = all, like real time),
    # and the optional H.264 round trip of every frame (the real codec, as the link decodes it).
    lockstep_world_step_s: float = field(metadata={"min": 0.001, "max": 0.05})
    lockstep_frame_stride: int = field(metadata={"min": 1})
    lockstep_h264: bool
    lockstep_vision_latency_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # detect + pose time, simulated
    # The configured marker never seen, another id of its dictionary in this many frames while
    # searching: say which, and land where it is (result wrong_marker); 0 = keep searching.
    wrong_marker_frames: int = field(metadata={"min": 0})

    def validate(self) -> str | None:
        if self.lockstep_world_step_s > self.control_period_s:
            return "lockstep_world_step_s: must not exceed control_period_s"
        return None
