"""Config section `server:` of the simulated drone's network adapter (sources in config/default.yaml)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from autoland.config import FRACTION, NON_NEGATIVE, PORT, POSITIVE


@dataclass(frozen=True)
class SimFaults:
    """Network faults the server injects, all off by default; every random draw comes from `seed`."""

    seed: int
    navdata_loss: float = field(metadata=FRACTION)  # fraction of navdata datagrams not sent
    at_loss: float = field(metadata=FRACTION)  # fraction of AT datagrams discarded on arrival
    navdata_latency_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # extra, on top of the world's own delay
    navdata_jitter_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # uniform in [0, jitter] added to each
    video_latency_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    video_jitter_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    video_stall_every_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # 0 = never; a stall sends no frames
    video_stall_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    video_drop_every_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # 0 = never; closes video connections
    # Ultrasound glitches, in the world's sensor model (autoland/sim/world.py), so lock-step flights
    # have them too: every `altitude_glitch_every_s` of simulated time (0 = never) one ultrasound
    # reading (40 ms) reports `altitude_glitch_m` instead of the altitude (a spurious echo) while
    # airborne. Demo navdata (15 Hz) may fall between the glitch's samples, full (200 Hz) not.
    altitude_glitch_every_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    altitude_glitch_m: float = field(metadata={**NON_NEGATIVE, "max": 10})
    # The drone reboots `restart_at_s` after the server started (0 = never): motors off, navdata and
    # AT silent for `restart_downtime_s`, then back landed in bootstrap with its sequence reset.
    restart_at_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    restart_downtime_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})


@dataclass(frozen=True)
class ServerParams:
    # Where `autoland sim` listens by default (a library user passes 0 for ephemeral ports).
    host: str
    at_port: int = field(metadata=PORT)
    navdata_port: int = field(metadata=PORT)
    video_port: int = field(metadata=PORT)
    control_port: int = field(metadata=PORT)  # the configuration file (TCP 5559)
    # The world is stepped in fixed steps catching up with the wall clock; a longer stall of the
    # stepping thread is not caught up (simulated time then runs behind the wall clock).
    world_step_s: float = field(metadata={"min": 0.001, "max": 0.05})
    max_catch_up_s: float = field(metadata={**POSITIVE, "max": 3600})
    navdata_bootstrap_hz: float = field(metadata={**POSITIVE, "max": 1000})
    navdata_demo_hz: float = field(metadata={**POSITIVE, "max": 1000})
    navdata_full_hz: float = field(metadata={**POSITIVE, "max": 1000})
    # Demo mode's options while general:navdata_options is unset (full mode then sends every
    # option, tags 0-27: autoland/sim/server_navdata.py FULL_MODE_OPTIONS).
    navdata_options_default: int = field(metadata={"min": 0, "max": 0xFFFFFFFF})
    com_watchdog_flag_after_s: float = field(metadata={**POSITIVE, "max": 3600})  # state bit 30
    com_watchdog_s: float = field(metadata={**POSITIVE, "max": 3600})  # general:com_watchdog: hover
    lost_com_land_after_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # then land this much later
    video_channel_default: Literal[0, 1]  # 0 front, 1 bottom
    video_fps: float = field(metadata={**POSITIVE, "max": 1000})
    video_gop: int = field(metadata={"min": 1})
    video_client_queue_frames: int = field(metadata={"min": 1})
    faults: SimFaults

    def validate(self) -> str | None:
        if self.com_watchdog_flag_after_s >= self.com_watchdog_s:
            return "com_watchdog_flag_after_s: must be shorter than com_watchdog_s"
        return None
