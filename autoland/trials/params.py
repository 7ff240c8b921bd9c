"""Config section `trials:` of `autoland trials`: what is randomised per trial, and how much.

Each profile is a set of ranges [low, high]; every trial draws each value uniformly inside its
range (a range with low == high fixes the value). Sources are in config/default.yaml.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from autoland.config import NON_NEGATIVE, POSITIVE

_DELAY = {"min": 0, "max": 0.5}  # each delay stays below the world's 1 s bound with jitter added

# The flight-model constants a profile may draw per trial (sim.dynamics / sim.sensors keys). A profile
# that leaves one out (None) flies the configured `sim:` value; one it draws is the world's exactly
# (that constant's own per-flight spread in the world is switched off), so a trial's record carries
# the drone's true constants.
FLIGHT_MODEL_KEYS = (
    "tilt_gain_rad_per_unit", "tilt_time_constant_s", "command_dead_time_s", "velocity_per_sin_tilt_m_s",
    "velocity_time_constant_s", "climb_rate_per_gaz_m_s", "hover_brake_time_constant_s", "flow_scale",
    "yaw_drift_rad_s",
)


@dataclass(frozen=True)
class TrialProfile:
    """Ranges of one profile. Angles in rad; "error" values are relative (0.01 = 1 %)."""

    # Start offset and heading: the marker lies `start_distance_m` from the takeoff point, at
    # `start_bearing_rad` from the nose (0 = straight ahead, counter-clockwise positive).
    start_distance_m: tuple[float, float] = field(metadata={**NON_NEGATIVE, "max": 100})
    start_bearing_rad: tuple[float, float] = field(metadata={"min": -3.1416, "max": 3.1416})
    # The drone's own heading reading at takeoff (its arbitrary IMU reference).
    start_heading_rad: tuple[float, float] = field(metadata={"min": -3.1416, "max": 3.1416})
    # Marker yaw: the drone's start heading in the marker frame G (the paper's "angle of 90°").
    marker_yaw_rad: tuple[float, float] = field(metadata={"min": -3.1416, "max": 3.1416})
    # Sensor noise and bias: multiplies every `sim.sensors` noise and per-flight bias std (the
    # world draws the biases themselves from the trial's seed), and the camera image noise.
    noise_scale: tuple[float, float] = field(metadata={**NON_NEGATIVE, "max": 100})
    image_noise_scale: tuple[float, float] = field(metadata={**NON_NEGATIVE, "max": 100})
    # True delays of this flight (the station keeps assuming the configured ones) ...
    command_delay_s: tuple[float, float] = field(metadata=_DELAY)
    navdata_delay_s: tuple[float, float] = field(metadata=_DELAY)
    video_delay_s: tuple[float, float] = field(metadata=_DELAY)
    # ... and the bound of each message's extra random delay (uniform in [0, jitter]).
    command_jitter_s: tuple[float, float] = field(metadata=_DELAY)
    navdata_jitter_s: tuple[float, float] = field(metadata=_DELAY)
    video_jitter_s: tuple[float, float] = field(metadata=_DELAY)
    # Wind: mean speed in a uniformly random direction, and the gusts' std (sim Ornstein-Uhlenbeck).
    wind_speed_m_s: tuple[float, float] = field(metadata={**NON_NEGATIVE, "max": 100})
    gust_std_m_s: tuple[float, float] = field(metadata={**NON_NEGATIVE, "max": 100})
    # Camera calibration error: the true camera differs from the configured one by these.
    focal_error: tuple[float, float] = field(metadata={"min": -0.5, "max": 0.5})  # fx and fy, each
    principal_point_error_px: tuple[float, float] = field(metadata={"min": -100, "max": 100})  # cx and cy, each
    mount_tilt_error_rad: tuple[float, float] = field(metadata={"min": -0.2, "max": 0.2})  # roll and pitch, each
    # Marker print-size error: true size = configured size x (1 + error).
    marker_size_error: tuple[float, float] = field(metadata={"min": -0.5, "max": 0.5})
    # The drone itself (docs/simulator.md has each constant's real spread); None = the sim default.
    tilt_gain_rad_per_unit: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 3.1416})
    tilt_time_constant_s: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 10})
    # The firmware's dead time, on top of command_delay_s (the link's).
    command_dead_time_s: tuple[float, float] | None = field(default=None, metadata={**NON_NEGATIVE, "max": 0.5})
    velocity_per_sin_tilt_m_s: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 100})
    velocity_time_constant_s: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 100})
    climb_rate_per_gaz_m_s: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 100})
    hover_brake_time_constant_s: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 100})
    flow_scale: tuple[float, float] | None = field(default=None, metadata={**POSITIVE, "max": 2})
    # The gyro's heading drift rate, signed (rad/s).
    yaw_drift_rad_s: tuple[float, float] | None = field(default=None, metadata={"min": -1, "max": 1})

    def validate(self) -> str | None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) is None:
                continue
            low, high = getattr(self, f.name)
            if low > high:
                return f"{f.name}: inverted range [{low:g}, {high:g}] (low must be <= high)"
        return None


@dataclass(frozen=True)
class TrialsParams:
    strategies: tuple[str, ...]  # the ones `autoland trials` flies when --strategy is not given
    # A trial's success: landed on the marker with final error <= this and yaw error <= that.
    success_error_m: float = field(metadata={**POSITIVE, "max": 100})
    success_yaw_deg: float = field(metadata={**POSITIVE, "max": 180})
    profiles: dict[str, TrialProfile] = field(default_factory=dict)

    def validate(self) -> str | None:
        if not self.strategies:
            return "strategies: at least one"
        if len(set(self.strategies)) != len(self.strategies):
            return f"strategies: listed twice in {list(self.strategies)}"
        if "default" not in self.profiles:
            return "profiles: a 'default' profile is required"
        return None
