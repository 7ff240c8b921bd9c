"""Config of the two baseline strategies (`control.px4`, `control.ardupilot`): the published
defaults of PX4's and ArduPilot's precision landing, and the AR.Drone limits their speed and
acceleration demands are mapped onto. Sources in config/default.yaml.

Kept apart from baseline_px4.py / baseline_ardupilot.py so that control/params.py can import
these shapes without importing the strategies (which import control/params.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from autoland.config import NON_NEGATIVE, POSITIVE


@dataclass(frozen=True)
class DroneLimits:
    """How a speed or acceleration demand becomes a PCMD fraction on the AR.Drone."""

    tilt_max_rad: float = field(metadata={**POSITIVE, "max": 1.5708})  # control:euler_angle_max (PCMD roll/pitch 1.0)
    vz_max_m_s: float = field(metadata={**POSITIVE, "max": 100})  # control:control_vz_max (PCMD gaz 1.0)
    gravity_m_s2: float = field(metadata={**POSITIVE, "max": 100})


@dataclass(frozen=True)
class Px4Params:
    """PX4 navigator PrecLand (precland.cpp, precland_params.c) and mc_pos_control defaults."""

    # PLD_HACC_RAD: start descending inside this, per axis
    hacc_rad_m: float = field(metadata={**POSITIVE, "max": 100})
    hacc_dwell_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # precland.cpp: ... for this long (2 s)
    final_approach_alt_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # PLD_FAPPR_ALT
    # PLD_BTOUT: target lost after no update for this
    target_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    land_speed_m_s: float = field(metadata={**POSITIVE, "max": 100})  # MPC_LAND_SPEED
    xy_p: float = field(metadata={**POSITIVE, "max": 1000})  # MPC_XY_P: velocity setpoint per metre of error, 1/s
    # MPC_XY_VEL_P_ACC: acceleration per m/s of velocity error, 1/s
    xy_vel_p: float = field(metadata={**POSITIVE, "max": 1000})
    # MPC_XY_CRUISE: horizontal speed limit of the setpoint
    xy_vel_max_m_s: float = field(metadata={**POSITIVE, "max": 100})
    drone: DroneLimits


@dataclass(frozen=True)
class ArduPilotParams:
    """ArduCopter LAND mode with precision landing (mode.cpp land_run_*_control, AC_PrecLand)."""

    land_speed_m_s: float = field(metadata={**POSITIVE, "max": 100})  # LAND_SPEED (50 cm/s)
    # PLND_XY_DIST_MAX: no descent farther (0: always)
    xy_dist_max_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    # mode.cpp: precise slow-down band on the rangefinder ...
    slow_alt_min_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    slow_alt_max_m: float = field(metadata={**POSITIVE, "max": 100})  # ... between 35 cm and 2 m
    acceptable_error_m: float = field(metadata={**POSITIVE, "max": 100})  # mode.cpp precland_acceptable_error_cm
    min_descent_speed_m_s: float = field(metadata={**POSITIVE, "max": 100})  # mode.cpp precland_min_descent_speed_cms
    target_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})  # AC_PrecLand LANDING_TARGET_TIMEOUT_MS
    # PLND_TIMEOUT: keeps descending this long after a loss
    retry_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    # PLND_ALT_MIN: below it a loss never retries
    retry_alt_min_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    pos_p: float = field(metadata={**POSITIVE, "max": 1000})  # PSC_POSXY_P, 1/s
    vel_p: float = field(metadata={**POSITIVE, "max": 1000})  # PSC_VELXY_P, 1/s
    vel_max_m_s: float = field(metadata={**POSITIVE, "max": 100})  # LOIT_SPEED: the position controller's speed limit
    drone: DroneLimits

    def validate(self) -> str | None:
        if self.slow_alt_min_m >= self.slow_alt_max_m:
            return "slow_alt_min_m: must be below slow_alt_max_m"
        return None
