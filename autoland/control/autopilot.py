"""The autolanding state machine: the paper's Figures 8-9, clock-injected.

    IDLE -> TAKEOFF -> CLIMB -> EXCITE -> APPROACH -> ACQUIRE -> CENTRE <-> ALIGN
                                                                  |  ^
                                                                  v  | re-centre
                                                                DESCEND -> TOUCHDOWN -> LANDED
    EXCITE: small tilt steps that identify the drone (our strategies; docs/control.md)
    failsafes: HOLD -> REACQUIRE (marker lost, retried), LAND_HERE (battery, abort, timeout,
    retries exhausted), LINK_LOST (no navdata: land), EMERGENCY (second abort), LOST_CONTROL
    (the drone fell, went into an emergency not ordered, or stopped obeying: land, report it)

Pure: inputs come in through `on_navdata` and `on_frame` with their capture times, `step(now_s)`
returns what to send. What it knows each tick is perception.py's `Percept`; DESCEND is
descent.py's; how it centres is the strategy's (strategy.py).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from autoland.ardrone.states import DroneState
from autoland.control.approach import ApproachController
from autoland.control.commands import finite_demand, pilot_command
from autoland.control.descent import DescentCommand, DescentController, MarkerLost
from autoland.control.failsafe import Failsafes
from autoland.control.limits import FlightLimits
from autoland.control.machine import Go, StateMachine, StateSpec, Transition
from autoland.control.operator import Operator, OperatorCommand
from autoland.control.outcome import ControlOutput, Outcome
from autoland.control.perception import Percept, Perception
from autoland.control.pid import Pid
from autoland.control.scheduling import command_scale, extra_loop_delay_s
from autoland.control.states import AIRBORNE, State
from autoland.control.strategies import make_strategy
from autoland.estimation.identification import FlightIdentifier, Identification
from autoland.estimation.kalman import LandingEstimator
from autoland.types import FlightAction, MarkerFix, NavSample, PilotCommand
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


# States in which the identifier refits every update_period_s (and once more when the flight ends).
_IDENTIFY_IN = frozenset({State.CLIMB, State.APPROACH, State.ACQUIRE, State.CENTRE, State.ALIGN, State.DESCEND,
                          State.HOLD, State.REACQUIRE})


def _identifier(config: AutolandConfig) -> FlightIdentifier:
    matrix = CameraModel.from_params(config.camera).camera_matrix
    return FlightIdentifier(
        config.estimator.identification, dead_time_s=config.control.command_delay_s,
        video_delay_s=config.estimator.video_delay_s, navdata_delay_s=config.estimator.navdata_delay_s,
        camera_intrinsics=(float(matrix[0, 0]), float(matrix[1, 1]), float(matrix[0, 2]), float(matrix[1, 2])),
    )


class Autopilot:
    def __init__(self, config: AutolandConfig, strategy: str | None = None, *, estimator: Any = None,
                 dry_run: bool = False):
        self.config = config
        self.control = config.control
        self.phases = config.control.phases
        self.failsafe = config.control.failsafe
        self.strategy = make_strategy(strategy or config.control.strategy, config.control)
        traits = self.strategy.traits
        if estimator is None:
            estimator = LandingEstimator(config.estimator, config.control.marker_guess_m)
        self.estimator = estimator
        self.dry_run = dry_run
        self.perception = Perception(config, estimator, traits.prediction_horizon_s)
        self.descent = DescentController(config.control, self.strategy)

        adaptation = config.control.adaptation
        if adaptation.enabled and traits.adapts_to_drone:
            nominal = config.estimator.identification.nominal  # the speed per unit demand of the nominal drone
            self.approach = ApproachController(
                config.control.approach, traits.approach_limit, adaptation.approach_velocity_gain,
                adaptation.approach_speed_m_s, adaptation.approach_time_constant_s,
                nominal.velocity_gain_m_s * math.sin(nominal.tilt_gain_rad))
        else:
            self.approach = ApproachController(config.control.approach, traits.approach_limit)
        self._yaw_pid = Pid(traits.yaw_gains, angle=True)  # eq. 26

        self._p: Percept = self.perception.sense(0.0)  # this tick's knowledge
        self.failsafes = Failsafes(self.failsafe, self.phases, dry_run, config.control.evidence)
        self.nonfinite_demands = 0  # demands with a NaN or an infinity, sent as a hover instead
        self._retries = 0
        self._resume_state = State.CENTRE
        self._align_given_up = False
        self._aligned_since: float | None = None
        self._climb_since_ok: float | None = None
        self._cut_used = False
        self._climb_target_m = config.control.climb_height_m
        self._hold_target_m = config.control.climb_height_m
        self._excited = False
        self._hold_xy = np.zeros(2)
        self._started_s: float | None = None
        self._touchdown: tuple[float, float | None, float] | None = None  # (t_s, error_m, yaw_error_rad)
        self.finished = False
        self.outcome: Outcome | None = None
        # Field operation: the flight envelope (limits.py) and the operator's commands (operator.py).
        self.limits = FlightLimits(config.control.limits)
        self.operator = Operator(config.control.operator)
        self.reset_attempts = 0  # emergency resets ordered after the motor cut
        self._machine = StateMachine(self._specs(), State.IDLE)
        self.identifier = _identifier(config)
        self._identified_at_s: float | None = None
        self.command_scale = 1.0  # horizontal demand -> PCMD: nominal / identified tilt gain (adaptation)
        # The identified video delay for the station to date frames with (None: the configured one).
        self.video_delay_s: float | None = None
        self._identified_final = False

    # ------------------------------------------------------------------ inputs

    def on_navdata(self, sample: NavSample) -> None:
        self.perception.on_navdata(sample)
        self.limits.on_navdata(sample)
        self.identifier.on_navdata(sample)

    def on_frame(self, t_capture_s: float, fix: MarkerFix | None) -> None:
        """Every processed frame, so that "marker unseen" is known as well as "seen"."""
        self.perception.on_frame(fix)
        self.limits.on_frame(t_capture_s)
        if fix is not None:
            self.identifier.on_fix(fix)

    def request_abort(self, now_s: float) -> None:
        """Ctrl-C: land where it is; a second request cuts the motors."""
        self.failsafes.request_abort()

    def operator_command(self, command: OperatorCommand, now_s: float) -> str:
        """A key of the operator (land, cut, pause, nudge, resume): one line saying what it does."""
        return self.operator.command(command, now_s, self._machine.state)

    # ----------------------------------------------------------------- outputs

    @property
    def identification(self) -> Identification:
        """The drone as identified so far (configured values where not identified)."""
        return self.identifier.result

    @property
    def transitions(self) -> list[Transition]:
        return self._machine.transitions

    @property
    def state(self) -> State | None:
        return self._machine.state

    @property
    def estimate(self) -> Any:
        """The estimator's estimate used by the last step (None before navdata)."""
        return self._p.estimate

    @property
    def frames_processed(self) -> int:
        return self.perception.frames

    @property
    def retries(self) -> int:
        return self._retries

    @property
    def counters(self) -> dict[str, int]:
        """What the evidence rules dropped or refused this flight (for the station's summary)."""
        counts = self.perception.plausibility.counts
        return {
            "navdata_rejected": counts.rejected,
            "cuts_refused": self.descent.cuts_refused,
            "nonfinite_demands": self.nonfinite_demands,
            "emergency_resets": self.reset_attempts,
        }

    def time_in_state(self, now_s: float) -> float:
        return self._machine.time_in_state(now_s)

    def step(self, now_s: float) -> ControlOutput:
        if self.finished:
            return ControlOutput(FlightAction.NONE, PilotCommand.hovering(), self._machine.state or State.IDLE)
        self._p = self.perception.sense(now_s)
        held = self.operator.hold(now_s, self._machine, self._failsafe_guard, self._p.acquired)
        action, command = held if held is not None else self._machine.step(now_s, self._failsafe_guard)
        assert self._machine.state is not None
        self.failsafes.watch.sent(now_s, action, command)
        self._identify(now_s, command)
        p = self._p
        return ControlOutput(action, command, self._machine.state, p.height_m, self._error_m(), p.marker_seen,
                             p.yaw_error_rad)

    def _identify(self, now_s: float, command: PilotCommand) -> None:
        """Feed the identifier what was sent; fit every update_period_s in flight, and at the end."""
        identifier = self.identifier
        identifier.on_command(now_s, command)
        if not identifier.params.enabled:
            return
        state = self._machine.state
        due = self._identified_at_s is None or now_s - self._identified_at_s >= identifier.params.update_period_s
        final = state is State.DONE and not self._identified_final
        if (due and state in _IDENTIFY_IN) or final:
            self._adapt(identifier.update(now_s))
            self._identified_at_s = now_s
            self._identified_final = final

    def _adapt(self, identification: Identification) -> None:
        """Our strategies on the identified drone (control.adaptation; docs/control.md)."""
        adaptation = self.control.adaptation
        if hasattr(self.estimator, "adapt_to_drone"):  # the disturbance's model (estimation/kalman.py)
            self.estimator.adapt_to_drone(identification.velocity_gain_m_s.value,
                                          identification.velocity_time_constant_s.value,
                                          identification.flow_scale.value)
        if not (adaptation.enabled and self.strategy.traits.adapts_to_drone):
            return
        nominal = self.config.estimator.identification.nominal
        self.command_scale = command_scale(nominal.tilt_gain_rad, identification.tilt_gain_rad.value,
                                           adaptation.command_scale_range)
        # Configured values where not identified: those differences are then zero.
        extra = extra_loop_delay_s(identification.dead_time_s.value, identification.tilt_time_constant_s.value,
                                   self.control.command_delay_s, nominal.tilt_time_constant_s,
                                   adaptation.max_extra_delay_s)
        model = None
        configured_model = self.control.predictive.velocity_model
        if len(configured_model) == 2:
            low, high = adaptation.velocity_gain_ratio_range
            ratio = identification.velocity_gain_m_s.value / nominal.velocity_gain_m_s
            tau_v = identification.velocity_time_constant_s.value
            model = (configured_model[0] * min(high, max(low, ratio)),
                     tau_v if identification.velocity_time_constant_s.identified else configured_model[1])
        self.strategy.adapt(extra, model, self.control.command_delay_s + nominal.tilt_time_constant_s)
        self.perception.extend_prediction(extra)
        if identification.video_delay_s.identified and self.identifier.params.apply_video_delay:
            self.video_delay_s = identification.video_delay_s.value

    # ------------------------------------------------------------- knowledge

    def _blind(self) -> bool:
        """Dead reckoning instead of vision (descent.py's rule while descending)."""
        if self._machine.state is State.DESCEND:
            return self.descent.blind(self._p)
        return self._p.below_blind_height

    def _error_m(self) -> float | None:
        return self._p.error_m(self._blind())

    def _speed(self) -> float:
        return float(np.hypot(*self._p.velocity_xy(self._blind())))

    def _yaw_error(self) -> float:
        assert self._p.yaw_error_rad is not None, "an estimate is needed"
        return self._p.yaw_error_rad

    def _height(self) -> float:
        assert self._p.height_m is not None, "navdata is needed"
        return self._p.height_m

    # ------------------------------------------------------------- commands

    def _command(self, demand_g: np.ndarray, climb: float = 0.0, yaw_rate_ccw: float = 0.0) -> PilotCommand:
        demand_g = demand_g * self.command_scale
        if not finite_demand(demand_g, climb, yaw_rate_ccw, self._p.yaw_rad):
            self.nonfinite_demands += 1
        return pilot_command(demand_g, climb, yaw_rate_ccw, self._p.yaw_rad)

    def _approach_command(self, now_s: float, target_xy: np.ndarray, target_z: float) -> PilotCommand:
        xy, velocity, _ = self._p.view(self._blind())
        assert xy is not None
        demand, climb = self.approach.update(now_s, xy, velocity, self._height(), self._p.vz_m_s, target_xy, target_z)
        return self._command(demand, climb)

    def _yaw_command(self, now_s: float) -> float:
        return self._yaw_pid.update(self.control.yaw_target_rad, self._p.yaw_rad, now_s)

    def _vertical_brake(self) -> float:
        """Hold the height while centring: oppose the vertical speed (gaz 0 would coast on)."""
        return -self.phases.vertical_brake * self._p.vz_m_s

    def _lost(self, state: State) -> Go:
        self._resume_state = State.ACQUIRE if state == State.ACQUIRE else State.CENTRE
        return Go(State.HOLD, f"marker lost in {state} (no fix for {self.failsafe.marker_lost_s:g} s)")

    def _result(self) -> str:
        return self.failsafes.result or "landed"

    def _failsafe_guard(self, now_s: float) -> Go | None:
        go = self.failsafes.guard(now_s, self._machine.state, self._p, self.perception.nav_count)
        return go if go is not None else self._field_guard(now_s)

    def _field_guard(self, now_s: float) -> Go | None:
        """The operator's land or cut, then the flight envelope (limits.py)."""
        state = self._machine.state
        go = self.operator.guard(now_s, state, self.failsafes)
        if go is None and state in AIRBORNE and state is not State.LAND_HERE:
            nav = self._p.nav
            xy = self._p.camera_xy(self._blind())
            breach = self.limits.check(now_s, takeoff_s=self.failsafes.mission_start_s, height_m=self._p.height_m,
                                       battery_pct=None if nav is None else nav.battery_pct,
                                       position_xy_m=None if xy is None else (float(xy[0]), float(xy[1])))
            if breach is not None:
                go = self.failsafes.land_here("limit", str(breach))
        return go

    # ---------------------------------------------------------------- states

    def _specs(self) -> dict[State, StateSpec]:
        ph, fs, land_here, finish = self.phases, self.failsafe, self.failsafes.land_here, self.failsafes.finish

        def none(now_s: float) -> FlightAction:
            return FlightAction.NONE

        def hover(now_s: float) -> PilotCommand:
            return PilotCommand.hovering()

        return {
            State.IDLE: StateSpec(none, self._step_idle, ph.takeoff_timeout_s, self._idle_timeout),
            State.DRY_RUN: StateSpec(none, hover),
            State.TAKEOFF: StateSpec(
                self._enter_takeoff, self._step_takeoff, ph.takeoff_timeout_s,
                lambda now: land_here("takeoff_failed", f"not flying after {ph.takeoff_timeout_s:g} s"),
            ),
            State.CLIMB: StateSpec(self._enter_climb, self._step_climb, ph.climb_timeout_s, self._climb_timeout),
            State.EXCITE: StateSpec(self._enter_excite, self._step_excite),
            State.APPROACH: StateSpec(
                self._enter_approach, self._step_approach, ph.approach_timeout_s,
                lambda now: Go(State.REACQUIRE, f"approach timeout ({ph.approach_timeout_s:g} s) without the marker"),
            ),
            State.ACQUIRE: StateSpec(
                self._enter_acquire, self._step_acquire, ph.acquire_timeout_s,
                lambda now: Go(State.CENTRE, f"acquire timeout, speed {self._speed():.2f} m/s"),
            ),
            State.CENTRE: StateSpec(
                self._enter_centre, self._step_centre, ph.centre_timeout_s,
                lambda now: land_here(
                    "timeout", f"not centred within {ph.centre_timeout_s:g} s (error {self._error_m():.3f} m)"),
            ),
            State.ALIGN: StateSpec(self._enter_align, self._step_align, ph.align_timeout_s, self._align_timeout),
            State.DESCEND: StateSpec(self._enter_descend, self._step_descend),
            State.TOUCHDOWN: StateSpec(
                self._enter_touchdown, self._step_touchdown, ph.touchdown_timeout_s,
                lambda now: Go(State.LANDED, "touchdown: no landed state seen, assuming down"),
            ),
            State.LANDED: StateSpec(
                self._enter_landed, self._step_landed, ph.landed_timeout_s,
                self._landed_timeout,
            ),
            State.HOLD: StateSpec(
                self._enter_hold, self._step_hold, fs.hold_s,
                lambda now: Go(State.REACQUIRE, f"marker not back after {fs.hold_s:g} s"),
            ),
            State.REACQUIRE: StateSpec(
                self._enter_reacquire, self._step_reacquire, fs.reacquire_timeout_s,
                lambda now: Go(State.REACQUIRE,
                               f"no marker within {fs.reacquire_timeout_s:g} s at {self._height():.2f} m"),
            ),
            State.LAND_HERE: StateSpec(
                lambda now: FlightAction.LAND, self._step_land_here, ph.touchdown_timeout_s + 10.0,
                lambda now: finish(self._result(), "land: no landed state seen"),
            ),
            State.LINK_LOST: StateSpec(
                lambda now: FlightAction.LAND, self._step_link_lost, fs.link_lost_timeout_s,
                lambda now: finish("link_lost", f"navdata did not come back within {fs.link_lost_timeout_s:g} s"),
            ),
            State.LOST_CONTROL: StateSpec(
                lambda now: FlightAction.LAND, self._step_lost_control, self.control.evidence.lost_control_timeout_s,
                lambda now: finish(self._result(), "lost control: the drone not seen down"),
            ),
            State.EMERGENCY: StateSpec(
                lambda now: FlightAction.EMERGENCY, hover, fs.emergency_s,
                lambda now: finish("emergency", "motors cut"),
            ),
            State.DONE: StateSpec(self._enter_done, hover, terminal=True),
        }

    def _step_idle(self, now_s: float) -> PilotCommand | Go:
        nav = self._p.nav
        if nav is None:
            return PilotCommand.hovering()
        if self.dry_run:
            return Go(State.DRY_RUN, "dry run: everything but takeoff")
        if nav.emergency:
            return self.failsafes.finish("refused", "the drone is in emergency; reset it first")
        if nav.battery_pct < self.failsafe.battery_land_pct:
            return self.failsafes.finish("refused", f"battery {nav.battery_pct:.0f} % too low to take off")
        if nav.airborne:
            return Go(State.CLIMB, "already airborne")
        if nav.landed:
            return Go(State.TAKEOFF, f"on the ground, battery {nav.battery_pct:.0f} %")
        return PilotCommand.hovering()  # taking off or landing by itself: wait

    def _idle_timeout(self, now_s: float) -> Go:
        nav = self._p.nav
        if nav is None:
            return self.failsafes.finish("link_lost", "no navdata from the drone")
        reason = f"the drone stayed in ctrl_state {nav.ctrl_state_major}, neither landed nor flying"
        return self.failsafes.finish("refused", reason)

    def _enter_takeoff(self, now_s: float) -> FlightAction:
        self.failsafes.mission_start_s = now_s
        return FlightAction.TAKEOFF

    def _step_takeoff(self, now_s: float) -> PilotCommand | Go:
        if self._p.nav is not None and self._p.nav.airborne:
            return Go(State.CLIMB, f"flying at {self._height():.2f} m")
        return PilotCommand.hovering()

    def _enter_climb(self, now_s: float) -> FlightAction:
        if self.failsafes.mission_start_s is None:
            self.failsafes.mission_start_s = now_s
        self.approach.reset()
        xy = self._p.camera_xy(self._blind())
        self._hold_xy = np.zeros(2) if xy is None else xy.copy()
        self._climb_since_ok = None
        return FlightAction.NONE

    def _step_climb(self, now_s: float) -> PilotCommand | Go:
        if abs(self._height() - self.control.climb_height_m) <= self.phases.climb_tolerance_m:
            if self._climb_since_ok is None:
                self._climb_since_ok = now_s
            if now_s - self._climb_since_ok >= self.phases.still_dwell_s:
                return self._after_climb(f"at {self._height():.2f} m")
        else:
            self._climb_since_ok = None
        return self._approach_command(now_s, self._hold_xy, self.control.climb_height_m)

    def _climb_timeout(self, now_s: float) -> Go:
        return self._after_climb(f"climb timeout at {self._height():.2f} m")

    def _after_climb(self, reason: str) -> Go:
        adaptation = self.control.adaptation
        if (adaptation.enabled and adaptation.excitation and self.strategy.traits.adapts_to_drone
                and self.identifier.params.enabled and not self._excited):
            self._excited = True
            return Go(State.EXCITE, f"{reason}; identifying the drone")
        if self._p.acquired:
            return Go(State.ACQUIRE, f"{reason}; marker already in view")
        return Go(State.APPROACH, f"{reason}; flying to the guessed marker position")

    def _enter_excite(self, now_s: float) -> FlightAction:
        self.approach.reset()
        return FlightAction.NONE

    def _step_excite(self, now_s: float) -> PilotCommand | Go:
        """Steps of +-excitation_command on roll, then pitch (drone frame), holding the height."""
        a = self.control.adaptation
        t = self.time_in_state(now_s)
        step = int(t // a.excitation_step_s)
        if step >= a.excitation_steps and t >= a.excitation_steps * a.excitation_step_s + a.excitation_settle_s:
            self._adapt(self.identifier.update(now_s))
            self._identified_at_s = now_s
            return self._after_climb(f"identified: {self.identification.summary_line()}")
        _, climb = self.approach.update(now_s, *self._approach_inputs(self.control.climb_height_m))
        roll = pitch = 0.0
        if step < a.excitation_steps:
            sign = 1.0 if step % 2 == 0 else -1.0
            if (step // 2) % 2 == 0:
                roll = sign * a.excitation_command
            else:
                pitch = sign * a.excitation_command
        # In the drone's own axes (PCMD), scaled as any demand of ours is.
        return PilotCommand(hover=False, roll=roll * self.command_scale, pitch=pitch * self.command_scale,
                            gaz=max(-1.0, min(1.0, climb)))

    def _approach_inputs(self, target_z: float):
        xy, velocity, _ = self._p.view(self._blind())
        assert xy is not None
        return xy, velocity, self._height(), self._p.vz_m_s, self._hold_xy, target_z

    def _enter_approach(self, now_s: float) -> FlightAction:
        if self._started_s is None:
            self._started_s = now_s
        self.approach.reset()
        return FlightAction.NONE

    def _step_approach(self, now_s: float) -> PilotCommand | Go:
        if self._p.acquired:
            return Go(State.ACQUIRE, f"marker in view ({self._p.consecutive_fixes} frames)")
        error = self._error_m()
        assert error is not None
        if error <= self.phases.approach_arrival_radius_m:
            self._resume_state = State.ACQUIRE
            return Go(State.HOLD, "at the guessed position without seeing the marker: hovering to look")
        return self._approach_command(now_s, np.zeros(2), self._climb_target_m)

    def _enter_acquire(self, now_s: float) -> FlightAction:
        self.strategy.on_acquire(now_s)
        return FlightAction.NONE

    def _step_acquire(self, now_s: float) -> PilotCommand | Go:
        if self._started_s is None:
            self._started_s = now_s
        if self._p.marker_lost:
            return self._lost(State.ACQUIRE)
        if not self.strategy.traits.halts_on_acquire:
            return Go(State.CENTRE, f"marker in view, error {self._error_m():.3f} m")
        speed = self._p.nav_speed_m_s
        if speed < self.phases.still_speed_m_s and self.time_in_state(now_s) >= self.phases.still_dwell_s:
            return Go(State.CENTRE, f"still ({speed:.3f} m/s), error {self._error_m():.3f} m")
        return PilotCommand.hovering()

    def _enter_centre(self, now_s: float) -> FlightAction:
        self.strategy.reset(now_s)
        self._yaw_pid.reset()
        return FlightAction.NONE

    def _aligned(self) -> bool:
        return self._align_given_up or abs(self._yaw_error()) <= self.strategy.traits.yaw_tolerance_to_descend_rad

    def _step_centre(self, now_s: float) -> PilotCommand | Go:
        p = self._p
        if p.marker_lost:
            return self._lost(State.CENTRE)
        horizontal = self.strategy.centre(p.situation(self._blind()))
        # Centred on a prediction but beyond DESCEND's re-centring radius now: DESCEND would hand
        # straight back (the machine does not settle within the tick); keep centring.
        recentre_m = self.control.phases.recentre_radius_m * p.scale
        if horizontal.centred and (self._blind() or (self._error_m() or 0.0) <= recentre_m):
            yaw_deg = math.degrees(self._yaw_error())
            if self._aligned():
                return Go(State.DESCEND, f"centred ({self._error_m():.3f} m) and aligned ({yaw_deg:.1f} deg)")
            if p.reference_point_valid:  # else keep centring: Figure 7 forbids turning
                return Go(State.ALIGN, f"centred ({self._error_m():.3f} m), yaw error {yaw_deg:.1f} deg")
        if horizontal.hover:
            return PilotCommand.hovering()
        yaw_rate = 0.0
        if self.strategy.traits.concurrent_align and p.reference_point_valid:
            yaw_rate = self._yaw_command(now_s)
        return self._command(horizontal.demand_g, self._vertical_brake(), yaw_rate)

    def _enter_align(self, now_s: float) -> FlightAction:
        self.strategy.reset(now_s)
        self._yaw_pid.reset()
        self._aligned_since = None
        return FlightAction.NONE

    def _step_align(self, now_s: float) -> PilotCommand | Go:
        p = self._p
        if p.marker_lost:
            return self._lost(State.ALIGN)
        if not p.reference_point_valid:
            assert p.last_fix is not None
            u, v = p.last_fix.center_px
            return Go(State.CENTRE, f"marker centre image ({u:.0f}, {v:.0f}) px left the valid region: re-centring")
        if abs(self._yaw_error()) <= self.phases.align_tolerance_rad:
            if self._aligned_since is None:
                self._aligned_since = now_s
            if now_s - self._aligned_since >= self.phases.still_dwell_s:
                yaw_deg = math.degrees(self._yaw_error())
                return Go(State.CENTRE, f"aligned (yaw error {yaw_deg:.1f} deg): re-centring")
        else:
            self._aligned_since = None
        demand = self.strategy.hold(p.situation(self._blind()))
        return self._command(demand, self._vertical_brake(), self._yaw_command(now_s))

    def _align_timeout(self, now_s: float) -> Go:
        self._align_given_up = True
        yaw_deg = math.degrees(self._yaw_error())
        return Go(State.CENTRE, f"align timeout, yaw error {yaw_deg:.1f} deg: landing unaligned")

    def _enter_descend(self, now_s: float) -> FlightAction:
        self.strategy.reset(now_s)
        self._yaw_pid.reset()
        self.descent.enter(now_s, self._p.height_m)
        return FlightAction.NONE

    def _step_descend(self, now_s: float) -> PilotCommand | Go:
        step = self.descent.step(now_s, self._p)
        if isinstance(step, MarkerLost):
            return self._lost(State.DESCEND)
        if not isinstance(step, DescentCommand):
            return step
        yaw_rate = self._yaw_command(now_s) if step.steer_yaw else 0.0
        return self._command(step.demand_g, step.climb, yaw_rate)

    def _enter_touchdown(self, now_s: float) -> FlightAction:
        self._record_touchdown(now_s)
        if self.control.touchdown == "cut":
            self._cut_used = True
            return FlightAction.EMERGENCY
        return FlightAction.LAND

    def _record_touchdown(self, now_s: float) -> None:
        yaw_error = self._p.yaw_error_rad
        self._touchdown = (now_s, self._error_m(), 0.0 if yaw_error is None else yaw_error)

    def _step_touchdown(self, now_s: float) -> PilotCommand | Go:
        nav = self._p.nav
        if self._cut_used and (nav is None or nav.emergency or not nav.airborne) and self._down():
            return Go(State.LANDED, "motors cut")
        if not self._cut_used and nav is not None and nav.landed:
            return Go(State.LANDED, "the drone reports landed")
        return PilotCommand.hovering()

    def _down(self) -> bool:
        """The last ultrasound reading is near the floor: a cut far above it has had the time to
        show as the fall it is (failsafe.py's crash verdict) before the flight ends."""
        received = self._p.received_heights
        return not received or received[-1][1] < self.control.evidence.fall_drop_m

    def _enter_landed(self, now_s: float) -> FlightAction:
        if self._touchdown is None:
            self._record_touchdown(now_s)
        if self._cut_used:
            self.reset_attempts += 1
            return FlightAction.RESET_EMERGENCY  # leave the drone ready for the next flight
        return FlightAction.NONE

    def _landed_timeout(self, now_s: float) -> Go:
        attempts = self.config.control.outcome.reset_attempts
        if not self._cut_used:
            return self.failsafes.finish(self._result(), "landed (emergency flag still set at timeout)")
        if self.reset_attempts < attempts:
            return Go(State.LANDED, f"emergency flag still set: reset again ({self.reset_attempts + 1}/{attempts})")
        return self.failsafes.finish("reset_failed", f"emergency flag still set after {attempts} resets: "
                                                     "reset the drone (autoland check --reset-emergency)")

    def _step_landed(self, now_s: float) -> PilotCommand | Go:
        nav = self._p.nav
        if not self._cut_used or (nav is not None and not nav.emergency):
            return self.failsafes.finish(self._result(), "motors off" + (", emergency reset" if self._cut_used else ""))
        return PilotCommand.hovering()

    def _enter_hold(self, now_s: float) -> FlightAction:
        self.approach.reset()
        height = self._p.height_m or self.control.climb_height_m
        self._hold_target_m = min(self.failsafe.reacquire_max_height_m, height + self.failsafe.hold_climb_m)
        return FlightAction.NONE

    def _step_hold(self, now_s: float) -> PilotCommand | Go:
        if self._p.acquired:
            return Go(self._resume_state, "marker back in view")
        steer = self.failsafe.hold_mode == "steer" and self.strategy.traits.adapts_to_drone  # baselines: as before
        if steer and self._p.height_m is not None and self._error_m() is not None:
            return self._approach_command(now_s, np.zeros(2), self._hold_target_m)
        return PilotCommand.hovering()

    def _enter_reacquire(self, now_s: float) -> FlightAction:
        self._retries += 1
        self.approach.reset()
        height = self._p.height_m or self.control.climb_height_m
        self._climb_target_m = min(self.failsafe.reacquire_max_height_m, height + self.failsafe.reacquire_climb_m)
        return FlightAction.NONE

    def _step_reacquire(self, now_s: float) -> PilotCommand | Go:
        if self._retries > self.failsafe.max_retries:
            reason = f"marker not reacquired after {self.failsafe.max_retries} retries: landing here"
            return self.failsafes.land_here("marker_lost", reason)
        if self._p.acquired:
            return Go(State.ACQUIRE, f"marker reacquired at {self._height():.2f} m (retry {self._retries})")
        return self._approach_command(now_s, self._search_target(now_s), self._climb_target_m)

    def _search_target(self, now_s: float) -> np.ndarray:
        """Where REACQUIRE looks: the estimate first, then around it (failsafe.search_radius_m)."""
        fs = self.failsafe
        if fs.search_radius_m <= 0.0 or not self.strategy.traits.adapts_to_drone:
            return np.zeros(2)
        slot = int(self.time_in_state(now_s) // fs.search_dwell_s)
        if slot == 0:
            return np.zeros(2)
        radius = fs.search_radius_m * max(1, self._retries)
        side = (slot - 1) % 4
        return radius * np.array([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][side])

    def _step_land_here(self, now_s: float) -> PilotCommand | Go:
        if self._p.nav is not None and self._p.nav.landed:
            self._record_touchdown(now_s)
            return Go(State.LANDED, "the drone reports landed")
        return PilotCommand.hovering()

    def _step_link_lost(self, now_s: float) -> PilotCommand | Go:
        # LAND (entered with it, the link repeats REF with the takeoff bit clear): if our commands
        # still get through the drone lands; if not, its own 2 s com watchdog lands it. A drone
        # that comes back on the ground (restarted, or landed) is never taken off again.
        p = self._p
        navdata_back = self.perception.nav_count > self.failsafes.link_lost_at_count
        if navdata_back and p.navdata_age_s <= self.failsafe.link_lost_s and p.nav is not None:
            if p.nav.airborne:
                return self.failsafes.land_here("link_lost", "navdata back; flying: landing where it is")
            if p.nav.state_flags & DroneState.NAVDATA_BOOTSTRAP:
                return self.failsafes.finish("link_lost", "navdata back in bootstrap: the drone restarted; "
                                                          "not taking off again")
            if p.nav.landed:
                return self.failsafes.finish("link_lost", "navdata back, the drone is on the ground; "
                                                          "not taking off again")
            # Neither flying nor landed: still taking off (or in a state not known), motors on. It
            # is landed, never left to finish a takeoff nobody watches.
            return self.failsafes.land_here("link_lost", f"navdata back; {p.nav.ctrl_state.name.lower()}, "
                                                         "not on the ground: landing where it is")
        return PilotCommand.hovering()

    def _step_lost_control(self, now_s: float) -> PilotCommand | Go:
        nav = self._p.nav
        if nav is not None and (nav.landed or (nav.emergency and not nav.airborne)):
            return self.failsafes.finish(self._result(), f"{self.failsafes.reason}: the drone is down")
        return PilotCommand.hovering()

    def _enter_done(self, now_s: float) -> FlightAction:
        self.finished = True
        self.outcome = Outcome.of(self._result(), self._touchdown, self._started_s,
                                  self._machine.transitions[-1].reason, self.config.control.outcome)
        return FlightAction.NONE

