"""Config section of the landing controller (the paper's equations 18-29, Figures 6-9).

Every controller output is a fraction in [-1, 1] of the drone's configured maxima, exactly what
AT*PCMD carries (tilt of `control:euler_angle_max`, climb rate of `control:control_vz_max`, yaw
rate of `control:control_yaw`): the paper's "velocities" V of eqs. 18-22, 26 and 28 are these
normalised commands, as its drivers send them. Errors are in metres and radians (frame G).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from autoland.config import FRACTION, NON_NEGATIVE, POSITIVE
from autoland.control.baseline_params import ArduPilotParams, Px4Params
from autoland.control.limits import LimitsParams
from autoland.control.operator import OperatorParams
from autoland.control.outcome import OutcomeParams

# The landing strategies (autoland/control/strategies.py registers a class for each, in this order).
StrategyName = Literal["slicing", "pid", "predictive", "px4", "ardupilot"]
STRATEGY_NAMES: tuple[str, ...] = get_args(StrategyName)



@dataclass(frozen=True)
class PidGains:
    kp: float = field(metadata={"min": 0, "max": 1000})
    ki: float = field(metadata={"min": 0, "max": 1000})
    kd: float = field(metadata={"min": 0, "max": 1000})
    # Output clamp (fraction of the drone's maximum) and the anti-windup bound of the integral
    # term's contribution to the output.
    output_limit: float = field(default=1.0, metadata={"min": 0, "min_exclusive": True, "max": 1})
    integral_limit: float = field(default=0.2, metadata={"min": 0, "max": 1})


@dataclass(frozen=True)
class PhaseParams:
    """Guards and timeouts of the landing states (Figures 8-9)."""

    takeoff_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    climb_tolerance_m: float = field(metadata={**POSITIVE, "max": 100})
    climb_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    approach_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Arrived at the guessed position without a sighting: look around from higher up.
    approach_arrival_radius_m: float = field(metadata={**POSITIVE, "max": 100})
    acquire_fixes: int = field(metadata={"min": 1})  # consecutive frames with the marker
    acquire_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    # "Still" (section 4.2: the unwanted slips have disappeared): speed below this for the dwell.
    still_speed_m_s: float = field(metadata={**POSITIVE, "max": 100})
    still_dwell_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    # The optical-flow velocity is averaged over this window first (it is noisy sample by sample).
    still_window_s: float = field(metadata={**POSITIVE, "max": 3600})
    centre_radius_m: float = field(metadata={**POSITIVE, "max": 100})  # acceptance radius, camera over marker
    # Vision's lateral error grows with height, so every radius below is multiplied by
    # max(1, height / precision_height_m) ** radius_height_exponent; slicing stops at
    # `precision_height_m` to re-centre where vision is precise before the final, blind, part.
    precision_height_m: float = field(metadata={**POSITIVE, "max": 100})
    radius_height_exponent: float = field(metadata={"min": 0, "max": 3})
    centre_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    align_tolerance_rad: float = field(metadata={**POSITIVE, "max": 3.1416})
    align_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Figure 7: the marker centre's image must lie in this central part of the image (fractions
    # of width and height) for the yaw PID to run, so the marker stays in view while turning.
    valid_region_fraction: tuple[float, float] = field(metadata={"min": 0, "min_exclusive": True, "max": 1})
    # Descent: no height change beyond `descent_hold_radius_m`, back to CENTRE beyond
    # `recentre_radius_m`; below `blind_height_m` the marker no longer fits in the image and a
    # lost marker is expected, not a failsafe.
    descent_hold_radius_m: float = field(metadata={**POSITIVE, "max": 100})
    recentre_radius_m: float = field(metadata={**POSITIVE, "max": 100})
    blind_height_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    # Lost below precision_height_m within this of the centre: on blind; further off: HOLD.
    blind_early_radius_m: float = field(metadata={**POSITIVE, "max": 100})
    # Below it the descent is this fixed gaz fraction (short blind time), and the horizontal
    # position is the last fix plus the navdata optical flow integrated since its capture.
    blind_descent_command: float = field(metadata=FRACTION)
    # Between precision_height_m and blind_height_m the descent is capped at this gaz fraction:
    # vision is at its best there, and the blind part should start centred (slicing and pid;
    # predictive has its own, control.predictive.precision_descent_command).
    precision_descent_command: float = field(metadata=FRACTION)
    # Paper, section 4.4: "near ground effect" below 20 cm; the flow is wild there, so the last
    # centimetres before the cut are flown level rather than corrected on it.
    level_below_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    level_keeps_trim: bool  # the level flight keeps the strategy's learnt trim (feed-forward)
    # DESCEND without losing height_progress_m for this long (held off-centre between the hold
    # and re-centre radii): back to CENTRE to measure and re-centre.
    descend_stall_s: float = field(metadata={**POSITIVE, "max": 3600})
    descend_progress_m: float = field(metadata={**POSITIVE, "max": 100})
    # While centring or aligning, gaz = -vertical_brake * vz (m/s): height is held, not coasted.
    vertical_brake: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    touchdown_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    landed_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    mission_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})

    def validate(self) -> str | None:
        for value in self.valid_region_fraction:
            if not 0 < value <= 1:
                return f"valid_region_fraction: each must be in (0, 1], got {value!r}"
        if self.recentre_radius_m < self.descent_hold_radius_m:
            return "recentre_radius_m: must be >= descent_hold_radius_m"
        if self.precision_height_m <= self.blind_height_m:
            return "precision_height_m: must be above blind_height_m"
        return None


@dataclass(frozen=True)
class SlicingParams:
    """Movement slicing, eqs. 22 and 24 (Figure 6): move at V = kp e for T = kpt e, then halt."""

    kp: float = field(metadata={**POSITIVE, "max": 1000})  # eq. 22, command fraction per metre
    kpt: float = field(metadata={**POSITIVE, "max": 1000})  # eq. 24, seconds of move per metre
    min_command: float = field(metadata=FRACTION)  # below this the drone does not move at all
    max_command: float = field(metadata=FRACTION)
    min_move_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    max_move_s: float = field(metadata={**POSITIVE, "max": 3600})
    axis_tolerance_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # an axis inside this does not move
    measure_fixes: int = field(metadata={"min": 1})  # fixes fitted in the still part of a halt
    # The drift measured during the halt (a line through its fixes) is aimed off for this long
    # after the move, at most max_drift_m_s.
    drift_horizon_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    max_drift_m_s: float = field(metadata={**NON_NEGATIVE, "max": 100})
    halt_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Gentle hold while descending (eq. 22's proportional law plus damping on the estimate).
    descent_kp: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    descent_kd: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    descent_limit: float = field(metadata=FRACTION)
    # Wind trim: an integral of the hold's error (command per metre second), kept in frame G for
    # the whole flight (a draught is steady; the P-D hold alone parks kd-free offsets of cm),
    # bounded to trim_limit and only integrated within trim_zone_m of the marker.
    descent_ki: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    trim_limit: float = field(metadata=FRACTION)
    trim_zone_m: float = field(metadata={**POSITIVE, "max": 100})
    # The halt slot: False, the drone's own hover (flag 0, the paper's); True, a hold of our own
    # (flag 1): trim - halt_kv * velocity, the trim learnt by halt_ki * the velocity's integral.
    active_halt: bool
    halt_kv: float = field(metadata={**NON_NEGATIVE, "max": 1000})  # command per m/s
    halt_ki: float = field(metadata={**NON_NEGATIVE, "max": 1000})  # command per m (of drift)
    halt_settle_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # no trim learning this early in a halt

    def validate(self) -> str | None:
        if self.min_command > self.max_command:
            return "min_command: must be <= max_command"
        if self.min_move_s > self.max_move_s:
            return "min_move_s: must be <= max_move_s"
        return None


@dataclass(frozen=True)
class ContinuousPidParams:
    """The `pid` strategy: continuous vision PID with no slicing (the paper's Figure 12)."""

    gains: PidGains


@dataclass(frozen=True)
class PredictiveParams:
    """The `predictive` strategy: PD on the state predicted to now + command delay."""

    kp: float = field(metadata={**POSITIVE, "max": 1000})  # command fraction per metre of predicted error
    kd: float = field(metadata={**NON_NEGATIVE, "max": 1000})  # command fraction per m/s of predicted velocity
    # Integral of the predicted error: removes the offset a biased velocity estimate leaves.
    ki: float = field(metadata={**NON_NEGATIVE, "max": 1000})
    integral_limit: float = field(metadata=FRACTION)
    output_limit: float = field(metadata=FRACTION)
    lookahead_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # added to control.command_delay_s
    # DESCEND's full-speed and no-descent radii below phases.precision_height_m (at most the
    # phases' own): the blind end starts from whatever offset is left at the blind height.
    precision_radii_m: tuple[float, float] = field(metadata={"min": 0, "max": 100})
    # Low-pass of the estimate's velocity used to damp and to extrapolate (0: none).
    velocity_time_constant_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    # (K m/s per unit command, tau_v s) of the identified response the low-pass follows between
    # measurements; empty: a plain low-pass.
    velocity_model: tuple[float, ...] = field(metadata={"min": 0, "min_exclusive": True, "max": 1000})
    # The observer's steady disturbance (a draught) is learnt with this time constant (0: none).
    disturbance_time_constant_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    disturbance_feed_forward: bool  # command -d / K against the observed draught (bounded)
    # The integral runs within this multiple of the (height-scaled) hold radius.
    integral_zone: float = field(metadata={**POSITIVE, "max": 100})
    # Blind: the position term fades with the last fix's age (dead reckoning drifts at the bias).
    blind_position_time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})
    # height setpoint of the descent PID (below the floor: keeps sinking)
    descent_target_m: float = field(metadata={"min": -100, "max": 100})
    descent_limit: float = field(metadata=FRACTION)
    # Its cap between phases.precision_height_m and phases.blind_height_m (the phases' own
    # precision_descent_command for the other strategies).
    precision_descent_command: float = field(metadata=FRACTION)
    # CENTRE hands over to DESCEND inside the (height-scaled) hold radius with this yaw error
    # left: the yaw keeps being aligned while descending.
    descend_yaw_tolerance_rad: float = field(metadata={**POSITIVE, "max": 3.1416})
    yaw: PidGains  # aligns while centring and descending, so faster than eq. 27
    approach_limit: float = field(metadata=FRACTION)  # the approach may be faster: it brakes on vision
    # DESCEND: a marker lost above lost_high_height_m, or above phases.blind_height_m farther off
    # than lost_high_radius_m (its edge left the view), is steered back to on dead reckoning
    # while climbing (gaz lost_high_climb_command) to phases.precision_height_m, once per
    # descent, for up to lost_high_recover_s; not back by then, or 0 s: descend blind as the
    # phases' rule does.
    lost_high_height_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    lost_high_radius_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    lost_high_recover_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})
    lost_high_climb_command: float = field(metadata=FRACTION)


@dataclass(frozen=True)
class FailsafeParams:
    marker_lost_s: float = field(metadata={**POSITIVE, "max": 3600})  # no fix this long: the marker is lost
    hold_s: float = field(metadata={**POSITIVE, "max": 3600})  # hover this long waiting for it
    # "steer": meanwhile fly back over the marker's last estimate (dead reckoning) while climbing
    # hold_climb_m to widen the view; "hover": the drone's own hover (flag 0), drifting with the air.
    hold_mode: Literal["steer", "hover"]
    hold_climb_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    # REACQUIRE (our strategies): the target steps around the estimate, search_radius_m times the
    # retry out, to the four sides in turn, search_dwell_s each (0: the estimate only).
    search_radius_m: float = field(metadata={**NON_NEGATIVE, "max": 100})
    search_dwell_s: float = field(metadata={**POSITIVE, "max": 3600})
    reacquire_climb_m: float = field(metadata={**POSITIVE, "max": 100})  # then climb this much to see more floor
    reacquire_max_height_m: float = field(metadata={**POSITIVE, "max": 100})
    reacquire_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    max_retries: int = field(metadata={"min": 0})  # then land where it is
    link_lost_s: float = field(metadata={**POSITIVE, "max": 3600})  # no navdata this long: hover
    link_lost_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})  # then give up (drone's watchdog lands)
    battery_land_pct: float = field(metadata={"min": 0, "max": 100})
    emergency_s: float = field(metadata={**POSITIVE, "max": 3600})  # second Ctrl-C: cut, then end after this


@dataclass(frozen=True)
class EvidenceParams:
    """What the autopilot believes of the drone (docs/control.md, "Evidence"): which navdata
    samples are physics, what a touchdown needs, what a crash and a disobeying drone look like."""

    # A sample is rejected (and counted) when a field moved from the last accepted one by more
    # than physics allows over the time between them, plus the sensor's noise.
    # The height's allowance beyond the estimated vertical speed times the time.
    max_vertical_accel_m_s2: float = field(metadata={"min": 0, "min_exclusive": True, "max": 100})
    height_noise_m: float = field(metadata={"min": 0, "max": 3})
    max_attitude_rate_rad_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 100})
    attitude_noise_rad: float = field(metadata={"min": 0, "max": 3.15})
    max_accel_m_s2: float = field(metadata={"min": 0, "min_exclusive": True, "max": 100})  # the optical-flow velocity
    velocity_noise_m_s: float = field(metadata={"min": 0, "max": 10})
    # The motor cut: the fused height below the cut height, or the last accepted ultrasound
    # reading below it and the one before within `confirm_margin_m` above it (one reading alone
    # never cuts); the readings of the last `ground_effect_window_s` all inside the ground-effect
    # zone, the time since the descent began enough at `max_descent_speed_m_s`, and a recent
    # marker fix no higher than that speed allows plus `vision_margin_m`.
    confirm_margin_m: float = field(metadata={"min": 0, "max": 1})
    ground_effect_height_m: float = field(metadata={"min": 0, "min_exclusive": True, "max": 3})
    ground_effect_window_s: float = field(metadata={"min": 0, "max": 5})
    max_descent_speed_m_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 10})
    vision_margin_m: float = field(metadata={"min": 0, "max": 3})
    # A crash: the ultrasound dropping `fall_drop_m` faster than `fall_speed_m_s`, or the drone
    # reporting landed while the estimate is above `crash_height_m`.
    fall_speed_m_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 10})
    fall_drop_m: float = field(metadata={"min": 0, "min_exclusive": True, "max": 3})
    crash_height_m: float = field(metadata={"min": 0, "min_exclusive": True, "max": 3})
    # A drone that no longer obeys: the height moving `disobey_m` against a climb command of at
    # least `disobey_gaz` held for `disobey_s` or longer; the control state not
    # following a LAND within `land_follow_s`, a TAKEOFF within `takeoff_follow_s`.
    disobey_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 60})
    disobey_m: float = field(metadata={"min": 0, "min_exclusive": True, "max": 3})
    disobey_gaz: float = field(metadata={"min": 0, "max": 1})
    land_follow_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 60})
    takeoff_follow_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 60})
    # LOST_CONTROL: landing, then give up after this.
    lost_control_timeout_s: float = field(metadata={"min": 0, "min_exclusive": True, "max": 600})


@dataclass(frozen=True)
class VelocityBiasParams:
    """The optical-flow bias learnt against vision (autoland/control/bias.py)."""

    enabled: bool
    window_s: float = field(metadata={**POSITIVE, "max": 3600})  # vision velocity over this interval
    time_constant_s: float = field(metadata={**POSITIVE, "max": 3600})
    max_m_s: float = field(metadata={**POSITIVE, "max": 100})


@dataclass(frozen=True)
class AdaptationParams:
    """Our strategies flown on the identified drone (docs/control.md, "Identification"): commands
    scaled so that a unit of demand tilts as on the nominal drone, the prediction horizon and the
    observer's delay and model from the identified dead time, tilt lag, K and tau_v. The px4 and
    ardupilot baselines fly as their firmware would, on the configured drone."""

    enabled: bool
    command_scale_range: tuple[float, float] = field(metadata={**POSITIVE, "max": 10})  # nominal / identified gain
    max_extra_delay_s: float = field(metadata={**NON_NEGATIVE, "max": 10})  # added horizon, at most
    velocity_gain_ratio_range: tuple[float, float] = field(metadata={**POSITIVE, "max": 10})  # identified K / nominal
    schedule_gains: bool  # predictive's gains fall with the identified delay
    approach_velocity_gain: float = field(metadata={**NON_NEGATIVE, "max": 10})  # approach damping, per m/s
    approach_speed_m_s: float = field(metadata={**NON_NEGATIVE, "max": 10})  # approach speed limit (0: eq. 21's PID)
    approach_time_constant_s: float = field(metadata={**POSITIVE, "max": 100})  # setpoint = distance / this
    min_gain_factor: float = field(metadata={**POSITIVE, "max": 1})

    # EXCITE, after the climb: `excitation_steps` steps of +-`excitation_command` (roll, then pitch,
    # each held `excitation_step_s`), then `excitation_settle_s` level; the drone is identified at its end.
    excitation: bool
    excitation_command: float = field(metadata={**POSITIVE, "max": 0.2})  # nominal units (x the nominal tilt gain)
    excitation_step_s: float = field(metadata={**POSITIVE, "max": 2})
    excitation_steps: int = field(metadata={"min": 2, "max": 8})
    excitation_settle_s: float = field(metadata={**NON_NEGATIVE, "max": 5})

    def validate(self) -> str | None:
        for name in ("command_scale_range", "velocity_gain_ratio_range"):
            low, high = getattr(self, name)
            if not low <= 1.0 <= high:
                return f"{name}: must contain 1, got [{low:g}, {high:g}]"
        return None


@dataclass(frozen=True)
class ControlParams:
    strategy: StrategyName
    climb_height_m: float = field(metadata={"min": 0, "min_exclusive": True, "max": 100})
    # Approximate marker position in the ground frame, as the operator knows it before takeoff,
    # expressed relative to the takeoff point (the IMU frame's origin).
    marker_guess_m: tuple[float, float] = field(metadata={"min": -100, "max": 100})
    approach: PidGains  # eq. 18-21
    yaw: PidGains  # eq. 25-27
    descent: PidGains  # eq. 28-29
    cut_height_m: float = field(metadata={"min": 0, "max": 100})  # paper: motors off below 15 cm
    # What touchdown does: "cut" the motors (paper, section 4.4) or "land" (the drone's own).
    touchdown: Literal["cut", "land"]
    # Command to effect (docs/protocol.md, section 3); the predictive strategy looks this far ahead.
    command_delay_s: float = field(metadata={"min": 0, "max": 3600})
    # eq. 25 psi_d: nose along the marker's x_G axis
    yaw_target_rad: float = field(metadata={"min": -6.2832, "max": 6.2832})
    descent_target_m: float = field(metadata={"min": -100, "max": 100})  # height setpoint of eq. 28 for slicing and pid
    phases: PhaseParams
    slicing: SlicingParams
    pid: ContinuousPidParams
    predictive: PredictiveParams
    failsafe: FailsafeParams
    evidence: EvidenceParams
    velocity_bias: VelocityBiasParams
    # Field operation: the flight envelope (limits.py), the operator's keys (operator.py), and
    # what "on the marker" means for fly and trials alike (outcome.py).
    limits: LimitsParams
    operator: OperatorParams
    outcome: OutcomeParams
    adaptation: AdaptationParams
    # The baselines' parameters (autoland/control/baseline_params.py).
    px4: Px4Params | None = None
    ardupilot: ArduPilotParams | None = None

    def validate(self) -> str | None:
        if self.cut_height_m >= self.climb_height_m:
            return "cut_height_m: must be below climb_height_m"
        if self.phases.blind_height_m >= self.climb_height_m:
            return "phases.blind_height_m: must be below climb_height_m"
        return None
