"""The time series a fit takes: commands as sent, a pose from motion capture, navdata as reported.

Frames as in autoland.frames: positions in G (z up), attitudes as FLU roll/pitch/yaw of R_GB,
navdata velocities in B (FLU). PCMD values keep the drone's own signs (PilotCommand).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autoland.errors import AutolandError


class FitDataError(AutolandError, ValueError):
    """Flight data that cannot be used; str() is one line naming the file, the field and the value."""


def _check_times(name: str, t_s: np.ndarray, length: int) -> None:
    if t_s.ndim != 1 or t_s.shape[0] != length:
        raise FitDataError(f"{name}: time and values differ in length ({t_s.shape} vs {length})")
    if length and not np.all(np.isfinite(t_s)):
        raise FitDataError(f"{name}: times must be finite")
    if length > 1 and np.any(np.diff(t_s) <= 0.0):
        raise FitDataError(f"{name}: times must increase strictly")


@dataclass(frozen=True)
class CommandSeries:
    """PCMDs as the drone was sent them; each holds until the next (zero-order hold)."""

    t_s: np.ndarray  # (N,) send time
    hover: np.ndarray  # (N,) bool: True = flag 0, the drone's own hover (values ignored)
    roll: np.ndarray  # (N,) > 0 bank right
    pitch: np.ndarray  # (N,) < 0 nose down
    gaz: np.ndarray  # (N,) > 0 climb
    yaw: np.ndarray  # (N,) > 0 clockwise from above

    def __post_init__(self) -> None:
        _check_times("commands", self.t_s, len(self.roll))
        for name in ("hover", "pitch", "gaz", "yaw"):
            if len(getattr(self, name)) != len(self.roll):
                raise FitDataError(f"commands: {name} differs in length from roll")


@dataclass(frozen=True)
class PoseSeries:
    """Where the drone was (motion capture, or the simulator's truth)."""

    t_s: np.ndarray  # (N,)
    position_g_m: np.ndarray  # (N, 3) body origin in G, z up
    roll_rad: np.ndarray  # (N,) FLU, > 0 right side down
    pitch_rad: np.ndarray  # (N,) FLU, > 0 nose down
    yaw_rad: np.ndarray  # (N,) > 0 counter-clockwise from above

    def __post_init__(self) -> None:
        _check_times("pose", self.t_s, len(self.roll_rad))
        if self.position_g_m.shape != (len(self.roll_rad), 3):
            raise FitDataError(f"pose: position must be (N, 3), got {self.position_g_m.shape}")


@dataclass(frozen=True)
class NavdataSeries:
    """What the drone reported, converted to frame B and SI."""

    t_s: np.ndarray  # (N,) capture time
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray  # the drone's own (drifting) heading reference
    height_m: np.ndarray  # ultrasound
    velocity_body_m_s: np.ndarray  # (N, 3) optical flow, FLU
    airborne: np.ndarray  # (N,) bool: the firmware says it flies

    def __post_init__(self) -> None:
        _check_times("navdata", self.t_s, len(self.roll_rad))
        if self.velocity_body_m_s.shape != (len(self.roll_rad), 3):
            raise FitDataError(f"navdata: velocity must be (N, 3), got {self.velocity_body_m_s.shape}")


@dataclass(frozen=True)
class FlightData:
    """One flight's data, whatever parts the files gave. `source` names them in reports."""

    source: str
    commands: CommandSeries | None = None
    pose: PoseSeries | None = None
    navdata: NavdataSeries | None = None
