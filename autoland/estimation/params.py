"""Config section of the estimator (the paper's equations 1-10 and 23, made delay-aware)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from autoland.config import NON_NEGATIVE, POSITIVE


@dataclass(frozen=True)
class NominalDroneParams:
    """The drone the station assumes until it has identified its own (docs/control.md)."""

    tilt_gain_rad: float = field(metadata={**POSITIVE, "max": 1.5708})  # tilt per unit PCMD roll/pitch
    tilt_limit_rad: float = field(metadata={**POSITIVE, "max": 1.5708})  # control:euler_angle_max: no more tilt
    tilt_time_constant_s: float = field(metadata={**POSITIVE, "max": 10})
    velocity_gain_m_s: float = field(metadata={**POSITIVE, "max": 1000})  # K: steady speed per unit sin(tilt)
    velocity_time_constant_s: float = field(metadata={**POSITIVE, "max": 100})  # tau_v
    flow_scale: float = field(metadata={**POSITIVE, "max": 10})  # optical-flow speed per true speed


_RANGE = {"min": 0, "max": 1000}


@dataclass(frozen=True)
class IdentificationParams:
    """Identification in flight (estimation/identification.py): sanity ranges, minimum excitation,
    maximum uncertainty (1 sigma) of a value that is used."""

    enabled: bool
    # The station dates frames with the identified video delay (station/core.py). Off: a replay
    # keys recorded frames by the configured delay and cannot yet follow a delay changed in flight.
    apply_video_delay: bool
    update_period_s: float = field(metadata={**POSITIVE, "max": 3600})  # a new fit this often in flight
    max_samples: int = field(metadata={"min": 100})  # of each input kept (a flight's worth)
    min_height_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # navdata lower than this: not flying
    loop_delay_range_s: tuple[float, float] = field(metadata=_RANGE)  # searched: command sent -> navdata received
    relative_video_delay_range_s: tuple[float, float] = field(metadata={"min": -1, "max": 10})  # video - navdata
    dead_time_range_s: tuple[float, float] = field(metadata=_RANGE)
    tilt_gain_range_rad: tuple[float, float] = field(metadata=_RANGE)
    tilt_time_constant_range_s: tuple[float, float] = field(metadata=_RANGE)
    video_delay_range_s: tuple[float, float] = field(metadata=_RANGE)
    velocity_gain_range_m_s: tuple[float, float] = field(metadata=_RANGE)
    velocity_time_constant_range_s: tuple[float, float] = field(metadata=_RANGE)
    flow_scale_range: tuple[float, float] = field(metadata=_RANGE)
    max_delay_std_s: float = field(metadata={**POSITIVE, "max": 10})
    max_relative_std: float = field(metadata={**POSITIVE, "max": 10})  # of the nominal value
    min_tilt_excitation_rad: float = field(metadata={**NON_NEGATIVE, "max": 1})  # std of the commanded tilt
    min_video_excitation_rad: float = field(metadata={**NON_NEGATIVE, "max": 1})  # image motion the tilt explains, rms
    min_velocity_excitation: float = field(metadata={**NON_NEGATIVE, "max": 1})  # std of sin(tilt)
    min_flow_excitation_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # rms vision displacement
    flow_window_s: float = field(metadata={**POSITIVE, "max": 100})  # fixes this far apart are compared
    nominal: NominalDroneParams

    def validate(self) -> str | None:
        for name in ("loop_delay_range_s", "relative_video_delay_range_s", "dead_time_range_s", "tilt_gain_range_rad",
                     "tilt_time_constant_range_s", "video_delay_range_s", "velocity_gain_range_m_s",
                     "velocity_time_constant_range_s", "flow_scale_range"):
            low, high = getattr(self, name)
            if not low < high:
                return f"{name}: the low end must be below the high end, got [{low:g}, {high:g}]"
        if self.tilt_time_constant_range_s[0] <= 0 or self.velocity_time_constant_range_s[0] <= 0:
            return "tilt_time_constant_range_s: time constants must be positive"
        return None


@dataclass(frozen=True)
class DisturbanceParams:
    """The horizontal disturbance (wind, gusts, a trim error) the estimator learns beside its
    filter: per axis of G, v' = (K f(tilt) + d - v) / tau_v with f the thrust direction of the
    navdata attitude, K and tau_v the nominal (or identified) drone, and d an air velocity that
    wanders (a random walk, slowly pulled back to zero); the optical flow measures flow_scale v
    (kalman.py, `DisturbanceState`)."""

    enabled: bool
    time_constant_s: float = field(metadata={**POSITIVE, "max": 1e6})  # d pulled back to zero this slowly
    process_std_m_s: float = field(metadata={**POSITIVE, "max": 100})  # d's random walk, m/s per sqrt(s)
    initial_std_m_s: float = field(metadata={**POSITIVE, "max": 100})  # d's std when learning starts
    velocity_process_std_m_s2: float = field(metadata={**POSITIVE, "max": 100})  # model velocity error /sqrt(s)
    measurement_std_m_s: float = field(metadata={**POSITIVE, "max": 100})  # one navdata velocity's noise
    min_height_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # lower: ground effect, not learnt
    identified_model: bool  # K, tau_v and the flow scale from identification (False: the nominal drone's)
    # The strategies cancel the estimated disturbance (command -gain d / K); off: it is only reported.
    feed_forward: bool
    feed_forward_gain: float = field(metadata={"min": 0, "max": 1})  # the fraction of d cancelled


@dataclass(frozen=True)
class EstimatorParams:
    # Eq. 7: Q = diag(q_position I3, q_velocity I3) per step of eq. 4's dt; scaled by the real
    # interval / q_reference_dt_s so that one long step and many short ones agree.
    q_position: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    q_velocity: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    q_reference_dt_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Eq. 7: R = diag(0.1 I2, 0.05 I2) over the measurement [z vx vy vz] of eq. 10.
    r_navdata: tuple[float, float, float, float] = field(metadata={**POSITIVE, "max": 1000})
    # Vision position noise (std) grows with height: max(min, per_m * height) (docs/vision.md).
    vision_lateral_std_per_m: float = field(metadata={**POSITIVE, "max": 1})
    vision_height_std_per_m: float = field(metadata={**POSITIVE, "max": 1})
    vision_min_std_m: float = field(metadata={**POSITIVE, "max": 100})
    # "paper_eq23": the navdata height is z = w1 z_ultrasound + w2 z_vision (eq. 23), vision
    # updates x, y; "fused": ultrasound and vision heights are separate updates with their variances.
    height_mode: Literal["paper_eq23", "fused"]
    # Eq. 23: z = w_ultrasound * z_sensor + w_vision * z_vision.
    height_weight_ultrasound: float = field(metadata={"min": 0, "max": 1})
    height_weight_vision: float = field(metadata={"min": 0, "max": 1})
    eq23_max_vision_age_s: float = field(metadata={**POSITIVE, "max": 3600})  # older vision heights: ultrasound alone
    # Capture-to-arrival delays (the runtime subtracts them from receive times) and the
    # command-to-effect delay the controller's prediction looks ahead by.
    video_delay_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    navdata_delay_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    command_delay_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    # True: a late measurement is fused at its capture time and the filter re-propagated;
    # False: fused when it arrives, as if it were current (the baseline it is measured against).
    delay_compensation: bool
    history_s: float = field(metadata={**POSITIVE, "max": 3600})  # how late a measurement may be
    history_max_entries: int = field(metadata={"min": 8})
    # Innovation gates (chi-square of the normalised innovation); rejections are counted.
    gate_chi2_navdata: float = field(metadata={**POSITIVE, "max": 10000})
    gate_chi2_vision: float = field(metadata={**POSITIVE, "max": 10000})
    # So many rejected fixes in a row: dead reckoning drifted, snap to vision again.
    resnap_after_rejections: int = field(metadata={"min": 1})
    # Yaw in G = navdata yaw + offset; each fix pulls the offset by this fraction (first fix: all).
    yaw_offset_gain: float = field(metadata={"min": 0, "max": 1, "min_exclusive": True})
    yaw_gate_rad: float = field(metadata={**POSITIVE, "max": 3.1416})
    marker_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})  # marker_visible turns false after this
    initial_position_std_m: float = field(metadata={**POSITIVE, "max": 100})  # at takeoff, around the guess
    initial_velocity_std_m_s: float = field(metadata={**POSITIVE, "max": 100})
    identification: IdentificationParams
    disturbance: DisturbanceParams

    def validate(self) -> str | None:
        total = self.height_weight_ultrasound + self.height_weight_vision
        if abs(total - 1.0) > 1e-9:
            return f"height_weight_vision: weights must sum to 1, got {total:g}"
        return None
