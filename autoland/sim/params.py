"""Config section `sim:` of the simulated AR.Drone 2.0 (sources of every constant: docs/simulator.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from autoland.config import FRACTION, NON_NEGATIVE, POSITIVE

_PERCENT = {"min": 0, "max": 100}
_GRAY = {"min": 0, "max": 255}


RenderDetail = Literal["sensor", "stream"]

@dataclass(frozen=True)
class DynamicsParams:
    """The flight model's constants (autoland/sim/flight_model.py), fitted to real AR.Drone 2.0 flights.

    The tilt gain and the climb rate are the figures at the section's `euler_angle_max_rad` and
    `control_vz_max_m_s`; AT*CONFIG values scale them (a PCMD is a fraction of the configured maxima).
    """

    # Command -> tilt: tilt = clip(gain * command, +-euler_angle_max), then a first-order lag.
    tilt_gain_rad_per_unit: float = field(metadata={**POSITIVE, "max": 3.1416})  # small commands
    tilt_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})  # roll/pitch follow the command
    # A PCMD received -> the loops answer (on top of scenario.command_delay_s, the link's).
    command_dead_time_s: float = field(metadata={**NON_NEGATIVE, "max": 0.5})
    # horizontal speed follows the tilt force
    velocity_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})
    velocity_per_sin_tilt_m_s: float = field(metadata={**POSITIVE, "max": 100})  # steady speed per unit sin(tilt)
    yaw_rate_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})
    climb_rate_per_gaz_m_s: float = field(metadata={**POSITIVE, "max": 100})  # vertical speed per unit gaz
    vertical_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})  # vertical speed follows gaz
    # The firmware's own hover (PCMD flag 0): it tilts against the optical-flow velocity so that the
    # true speed decays with this time constant (the flow's scale included).
    hover_brake_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Internal integration step; a caller's step is split into pieces no longer than this.
    max_substep_s: float = field(metadata={"min": 0.0005, "max": 0.02})


@dataclass(frozen=True)
class FlightParams:
    """Takeoff, landing, the ground and the firmware's altitude limits."""

    takeoff_spinup_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # motors start before the climb
    takeoff_height_m: float = field(metadata={**POSITIVE, "max": 100})
    takeoff_climb_speed_m_s: float = field(metadata={**POSITIVE, "max": 100})
    land_descent_speed_m_s: float = field(metadata={**POSITIVE, "max": 100})
    altitude_min_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # gaz < 0 descends no lower
    altitude_max_m: float = field(metadata={**POSITIVE, "max": 100})  # control:altitude_max
    # The firmware's altitude loop (own hover, gaz released with flag 1, end of takeoff, altitude
    # limits): climb rate per metre of height error.
    altitude_hold_gain_1_s: float = field(metadata={**POSITIVE, "max": 1000})
    ground_effect_height_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    ground_effect_lift_m_s: float = field(metadata={**NON_NEGATIVE, "max": 100})  # cushion on the floor itself
    ground_effect_turbulence_m_s_sqrt_s: float = field(metadata={**NON_NEGATIVE, "max": 10})  # on the floor itself
    gravity_m_s2: float = field(metadata={**POSITIVE, "max": 100})

    def validate(self) -> str | None:
        if self.altitude_max_m <= max(self.altitude_min_m, self.takeoff_height_m):
            return "altitude_max_m: must be above altitude_min_m and takeoff_height_m"
        return None


@dataclass(frozen=True)
class SensorParams:
    """What the firmware measures and reports.

    scenario.noise_scale multiplies every noise, bias, random spread and outlier size here; the flow
    scale's mean, the ultrasound lag and the known drift offset are the drone's, not noise.
    """

    flow_noise_m_s: float = field(metadata={**NON_NEGATIVE, "max": 100})  # white, per sample and axis
    flow_bias_m_s: float = field(metadata={**NON_NEGATIVE, "max": 100})  # std of the per-flight bias per axis
    flow_bias_walk_m_s_sqrt_s: float = field(metadata={**NON_NEGATIVE, "max": 10})  # its random walk
    flow_scale: float = field(metadata={**POSITIVE, "max": 2})  # mean velocity reading / true velocity
    flow_scale_error: float = field(metadata={**NON_NEGATIVE, "max": 1})  # relative std of its per-flight spread
    height_noise_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # ultrasound, white
    height_lag_s: float = field(metadata={**NON_NEGATIVE, "max": 1})  # ultrasound: first-order lag of the reading
    height_outlier_fraction: float = field(metadata=FRACTION)  # of the ultrasound readings
    height_outlier_m: float = field(metadata={**NON_NEGATIVE, "max": 10})  # std of an outlier's offset
    ground_effect_noise_factor: float = field(metadata={"min": 1, "max": 100})  # sensor noise on the floor itself
    attitude_noise_rad: float = field(metadata={**NON_NEGATIVE, "max": 3.1416})  # reported roll/pitch, white
    yaw_noise_rad: float = field(metadata={**NON_NEGATIVE, "max": 3.1416})
    yaw_drift_rad_s: float = field(metadata={**NON_NEGATIVE, "max": 10})  # std of the per-flight gyro drift rate
    # A known part of the drift rate (not scaled by noise_scale): a trial profile fixes one drone's.
    yaw_drift_offset_rad_s: float = field(metadata={"min": -10, "max": 10})
    trim_error_rad: float = field(metadata={**NON_NEGATIVE, "max": 3.1416})  # std of the level error FTRIM removes
    battery_flying_drain_pct_s: float = field(metadata={**NON_NEGATIVE, "max": 100})
    battery_idle_drain_pct_s: float = field(metadata={**NON_NEGATIVE, "max": 100})
    battery_low_pct: float = field(metadata=_PERCENT)  # state bit 15 below this; takeoff refused


@dataclass(frozen=True)
class RenderParams:
    """The bottom camera renderer (autoland/sim/render.py)."""

    # "sensor": render at the 320-pixel-wide sensor's detail and upscale x2 to the stream, as the
    # firmware does; "stream": render every stream pixel.
    detail: RenderDetail
    blur_sigma_px: float = field(metadata={**NON_NEGATIVE, "max": 100})  # optics, in rendered pixels
    noise_std: float = field(metadata={**NON_NEGATIVE, "max": 255})  # gray levels, in rendered pixels
    vignetting: float = field(metadata=FRACTION)  # brightness lost in the image corners
    floor_mean: float = field(metadata=_GRAY)
    floor_contrast: float = field(metadata={"min": 0, "max": 64})  # std of the floor texture
    floor_texel_m: float = field(metadata={"min": 0.0005, "max": 0.05})
    floor_tile_px: Literal[256, 512, 1024, 2048]  # periodic tile
    floor_seed: int = field(metadata=NON_NEGATIVE)  # the same floor in every world
    marker_border_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # white paper around the black square
    marker_white: float = field(metadata=_GRAY)
    marker_black: float = field(metadata=_GRAY)

    def validate(self) -> str | None:
        if self.marker_black >= self.marker_white:
            return "marker_black: must be darker than marker_white"
        return None


@dataclass(frozen=True)
class ScenarioParams:
    """One flight's starting conditions, delays, noise and wind. `SimWorld` takes it as `Scenario`."""

    # body origin in G (z = 0: on the floor)
    start_position_g_m: tuple[float, float, float] = field(metadata={"min": -100, "max": 100})
    start_yaw_rad: float = field(metadata={"min": -6.2832, "max": 6.2832})  # true heading in G
    # the drone's own (arbitrary) heading reference, frame B sign
    reported_yaw_at_start_rad: float = field(metadata={"min": -6.2832, "max": 6.2832})
    start_battery_pct: float = field(metadata=_PERCENT)
    command_delay_s: float = field(metadata={"min": 0, "max": 1})  # AT command to effect
    navdata_delay_s: float = field(metadata={"min": 0, "max": 1})  # capture to report
    video_delay_s: float = field(metadata={"min": 0, "max": 1})  # capture to frame
    noise_scale: float = field(metadata={**NON_NEGATIVE, "max": 100})  # multiplies every sensor noise and bias
    wind_mean_g_m_s: tuple[float, float] = field(metadata={"min": -100, "max": 100})
    gust_std_m_s: float = field(metadata={**NON_NEGATIVE, "max": 100})
    gust_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})

    def validate(self) -> str | None:
        if self.start_position_g_m[2] < 0:
            return f"start_position_g_m: must not be below the floor, got z = {self.start_position_g_m[2]!r}"
        return None

    def marker_offset_from_takeoff_m(self) -> tuple[float, float]:
        """Where the marker lies from the takeoff point, in the drone's own heading frame.

        That frame (x along reported yaw 0, y to its left) is the one the IMU dead-reckons in, so
        this is the exact `control.marker_guess_m` for this scenario.
        """
        turn = self.reported_yaw_at_start_rad - self.start_yaw_rad  # G -> drone heading frame
        dx, dy = -self.start_position_g_m[0], -self.start_position_g_m[1]
        c, s = math.cos(turn), math.sin(turn)
        return (c * dx - s * dy, s * dx + c * dy)


@dataclass(frozen=True)
class SimParams:
    # Drone configuration values the world honours (docs/protocol.md, section 1); AT*CONFIG
    # changes them in flight.
    euler_angle_max_rad: float = field(metadata={**POSITIVE, "max": 1.5708})
    control_vz_max_m_s: float = field(metadata={**POSITIVE, "max": 100})
    control_yaw_rad_s: float = field(metadata={**POSITIVE, "max": 10})
    camera_fps: float = field(metadata={**POSITIVE, "max": 1000})
    dynamics: DynamicsParams
    flight: FlightParams
    sensors: SensorParams
    render: RenderParams
    scenario: ScenarioParams
