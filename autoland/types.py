"""Values that cross layers: what the drone reports, what vision sees, what the pilot commands.

All SI, frames as in autoland.frames. Times are seconds on one monotonic clock chosen by the
runtime (wall monotonic in real time, simulated time in lock-step): the core never reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from autoland.ardrone.states import CtrlState, ctrl_state_of, is_airborne, is_emergency, is_landed


@dataclass(frozen=True)
class NavSample:
    """One navdata demo report in SI, body frame FLU (converted from the drone's frame D).

    The drone's state is decoded once, here, by the rules of autoland.ardrone.states: `ctrl_state`,
    `airborne`, `landed` and `emergency` are what every consumer reads."""

    t_capture_s: float  # receive time minus the configured navdata delay
    state_flags: int  # the raw 32-bit state word (autoland.ardrone.states.DroneState)
    ctrl_state_major: int  # the demo option's major value as received
    battery_pct: float
    roll_rad: float
    pitch_rad: float  # > 0 nose down (FLU)
    yaw_rad: float  # > 0 counter-clockwise from above; the drone's own (drifting) heading
    height_m: float  # ultrasound altitude above the floor
    velocity_body_m_s: tuple[float, float, float]  # FLU, from the drone's optical flow
    t_recv_s: float = field(default=math.nan, kw_only=True)  # link clock
    ctrl_state: CtrlState = field(init=False)
    airborne: bool = field(init=False)
    landed: bool = field(init=False)
    emergency: bool = field(init=False)

    def __post_init__(self) -> None:
        ctrl = ctrl_state_of(self.ctrl_state_major)
        object.__setattr__(self, "ctrl_state", ctrl)
        object.__setattr__(self, "airborne", is_airborne(self.state_flags, ctrl))
        object.__setattr__(self, "landed", is_landed(self.state_flags, ctrl))
        object.__setattr__(self, "emergency", is_emergency(self.state_flags))


@dataclass(frozen=True)
class MarkerFix:
    """The drone's pose in the ground (marker) frame from one detected marker.

    `t_capture_s` is when the camera took the frame (vision's time); `t_recv_s` when its last
    byte reached the station (the link's clock), set by the station (station.core). A fix from
    a picture that never crossed a link (offline, synthetic) has t_recv_s NaN."""

    t_capture_s: float
    position_g_m: np.ndarray  # (3,) body origin in G, mounting offset removed
    camera_position_g_m: np.ndarray  # (3,) camera optical centre in G (eq. 16)
    roll_rad: float  # body attitude in G (eqs. 16-17)
    pitch_rad: float
    yaw_rad: float
    corners_px: np.ndarray  # (4, 2) distorted image corners as detected
    reprojection_error_px: float
    center_px: tuple[float, float]  # the marker centre's image (Figure 7's reference point)
    flip_avoided: bool = False  # IMU disambiguation chose the other planar solution
    t_recv_s: float = field(default=math.nan, kw_only=True)  # link clock


@dataclass(frozen=True)
class PilotCommand:
    """One AT*PCMD in the drone's own conventions: fractions of the configured maxima."""

    hover: bool  # True = flag 0: the drone's own optical-flow hover, values ignored
    roll: float = 0.0  # > 0 bank right, moves right
    pitch: float = 0.0  # < 0 nose down, moves forward
    gaz: float = 0.0  # > 0 climbs
    yaw: float = 0.0  # > 0 turns clockwise seen from above

    @classmethod
    def hovering(cls) -> PilotCommand:
        return cls(hover=True)


class FlightAction(Enum):
    """What the autopilot asks of the drone beside the PCMD stream."""

    NONE = "none"
    TAKEOFF = "takeoff"
    LAND = "land"  # the drone's own landing
    EMERGENCY = "emergency"  # motors cut
    RESET_EMERGENCY = "reset_emergency"
