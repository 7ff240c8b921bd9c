"""The autolanding controller: the paper's Figures 8-9 as a clock-injected state machine.

    IDLE -> TAKEOFF -> CLIMB -> APPROACH -> ACQUIRE -> CENTRE <-> ALIGN
                                                        |  ^
                                                        v  | re-centre
                                                      DESCEND -> TOUCHDOWN -> LANDED
    failsafes: HOLD -> REACQUIRE (marker lost, retried), LAND_HERE (battery, abort, timeout,
    retries exhausted), LINK_LOST (no navdata), EMERGENCY (second abort)

Pure: inputs come in through `on_navdata` and `on_frame` with their capture times, `step(now_s)`
returns what to send. The same object flies the real drone (station/realtime.py) and the
simulated world in lock-step (station/lockstep.py).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from autoland.control.bias import VelocityBiasObserver
from autoland.control.commands import pilot_command
from autoland.control.outcome import NOT_LANDED, Outcome
from autoland.control.states import AIRBORNE, State
from autoland.control.machine import Go, StateMachine, StateSpec, Transition
from autoland.control.pid import Pid
from autoland.control.strategies import Horizontal, Situation, make_strategy, situation
from autoland.frames import wrap_angle
from autoland.types import FlightAction, MarkerFix, NavSample, PilotCommand, build_frozen

# Navdata state word bits and ctrl_state majors (protocol sheet, section 2).
_FLYING_BIT = 1 << 0
_EMERGENCY_BIT = 1 << 31
_MAJOR_LANDED, _MAJOR_FLYING, _MAJOR_HOVERING, _MAJOR_TAKING_OFF, _MAJOR_GOTO_FIX, _MAJOR_LANDING = 2, 3, 4, 6, 7, 8



@dataclass(frozen=True)
class ControlOutput:
    action: FlightAction
    command: PilotCommand
    state: State
    # For the status line and the recorder.
    height_m: float | None = None
    error_m: float | None = None  # horizontal, camera centre to marker centre (estimate)
    marker_seen: bool = False
    yaw_error_rad: float | None = None




class Autopilot:
    def __init__(self, config, strategy: str | None = None, *, estimator=None, dry_run: bool = False):
        self.config = config
        self.control = config.control
        self.phases = config.control.phases
        self.failsafe = config.control.failsafe
        self.strategy = make_strategy(strategy or config.control.strategy, config.control)
        if estimator is None:
            from autoland.estimation.kalman import LandingEstimator

            estimator = LandingEstimator(config.estimator, config.control)
        self.estimator = estimator
        self.dry_run = dry_run
        self._navdata_delay_s = config.estimator.navdata_delay_s
        self._video_delay_s = config.estimator.video_delay_s
        self._camera_offset_xy = tuple(np.asarray(config.camera.mount_offset_body_m, dtype=float)[:2].tolist())
        self._image_size = (config.camera.width_px, config.camera.height_px)

        gains = config.control.approach
        approach_xy = dataclasses.replace(gains, output_limit=self.strategy.approach_limit())
        self._approach_pids = (Pid(approach_xy), Pid(approach_xy), Pid(gains))  # eqs. 18-20, x y z
        self._yaw_pid = Pid(self.strategy.yaw_gains(), angle=True)  # eq. 26
        # Eq. 28; clamped at the strategy's own descent limit (the paper's output_limit for
        # slicing and pid; predictive descends faster high up).
        self._descent_pid = Pid(dataclasses.replace(config.control.descent, output_limit=self.strategy.descent_limit()))

        self._nav: NavSample | None = None
        self._estimate = None
        self._current: tuple[float, ...] | None = None  # the step's estimate as floats: x, y, z, vx, vy, vz, yaw
        self._now = 0.0
        vb = config.control.velocity_bias
        self._bias_enabled = vb.enabled
        # The same learnt bias, of the estimate's velocity and of the raw optical flow.
        self._estimate_bias = VelocityBiasObserver(vb.window_s, vb.time_constant_s, vb.max_m_s)
        self._flow_bias = VelocityBiasObserver(vb.window_s, vb.time_constant_s, vb.max_m_s)
        self._nav_count = 0
        self._nav_mean_cache: tuple[int, tuple[float, float], float] | None = None  # (_nav_count, the still window's mean, its norm)
        self._offset_cache: tuple[float, tuple[float, float]] | None = None  # (yaw, the camera offset in G at that yaw)
        self._nav_window: deque[tuple[float, float, float]] = deque(maxlen=1024)  # bounded: 5 s at 200 Hz
        self._fixes: deque[MarkerFix] = deque(maxlen=256)  # bounded: ~8 s of fixes at 30 fps
        self._fix_points: deque[tuple[float, float, float]] = deque(maxlen=256)  # (t_capture, x, y) of each fix's camera
        self._fixes_in_order = True  # capture times never decreased (no NaN): fixes_since is a suffix
        self._consecutive_fixes = 0
        self._frames = 0
        self._last_fix: MarkerFix | None = None
        self._abort_requests = 0
        self._abort_pending: str | None = None
        self._result: str | None = None  # set when a failsafe takes over, else "landed"
        self._result_reason = ""
        self._retries = 0
        self._resume_state = State.CENTRE
        self._align_given_up = False
        self._precision_done = False  # the descent's stop at precision_height_m happened
        self._blind_early = False  # lost below the precision height, centred: descending blind
        self._recover_since: float | None = None  # lost high and off-centre at this time: steering back
        self._recovered = False
        self._cut_used = False
        self._levelled = False  # below level_below_m in this descent: flown level to the cut
        self._progress = (0.0, math.inf)
        self._climb_target_m = config.control.climb_height_m
        self._hold_xy = np.zeros(2)
        self._started_s: float | None = None
        self._mission_start_s: float | None = None  # takeoff (or CLIMB when already airborne)
        self._touchdown: tuple[float, float, float] | None = None  # (t_s, error_m, yaw_error_rad)
        self._link_lost_since_count = 0
        self._last: ControlOutput | None = None
        self.finished = False
        self.outcome: Outcome | None = None
        self._machine = StateMachine(self._specs(), State.IDLE)

    # ------------------------------------------------------------------ inputs

    def on_navdata(self, sample: NavSample) -> None:
        self._nav = sample
        self._nav_count += 1
        vx, vy, _ = sample.velocity_body_m_s
        self._nav_window.append((sample.t_capture_s, vx, vy))
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)  # rot_z(yaw)[:2, :2] @ (vx, vy) on floats
        self._flow_bias.add_velocity_xy(sample.t_capture_s, c * vx - s * vy, s * vx + c * vy)
        self.estimator.add_navdata(sample)

    def on_frame(self, t_capture_s: float, fix: MarkerFix | None) -> None:
        """Every processed frame, so that "marker unseen" is known as well as "seen"."""
        self._frames += 1
        if fix is None:
            self._consecutive_fixes = 0
            return
        self._consecutive_fixes += 1
        self._last_fix = fix
        self._fixes.append(fix)
        self.estimator.add_marker_fix(fix)
        x, y = np.asarray(fix.camera_position_g_m, dtype=float)[:2].tolist()
        points, t = self._fix_points, fix.t_capture_s
        if t != t or (points and t < points[-1][0]):  # a NaN time breaks the suffix too
            self._fixes_in_order = False
        points.append((t, x, y))
        self._estimate_bias.add_fix_xy(fix.t_capture_s, x, y, fix.yaw_rad)
        self._flow_bias.add_fix_xy(fix.t_capture_s, x, y, fix.yaw_rad)

    def request_abort(self, now_s: float) -> None:
        """Ctrl-C: land where it is; a second request cuts the motors."""
        self._abort_requests += 1
        self._abort_pending = "emergency" if self._abort_requests >= 2 else "abort"

    # ----------------------------------------------------------------- outputs

    @property
    def transitions(self) -> list[Transition]:
        return self._machine.transitions

    @property
    def state(self) -> State | None:
        return self._machine.state

    @property
    def estimate(self):
        """The estimator's estimate used by the last step (None before navdata)."""
        return self._estimate

    @property
    def frames_processed(self) -> int:
        return self._frames

    @property
    def retries(self) -> int:
        return self._retries

    def step(self, now_s: float) -> ControlOutput:
        if self.finished:
            return ControlOutput(FlightAction.NONE, PilotCommand.hovering(), self._machine.state or State.IDLE)
        self._now = now_s
        self._estimate = estimate = self._estimate_now(now_s)
        if estimate is not None:
            px, py, pz = np.asarray(estimate.position_g_m, dtype=float)[:3].tolist()
            vx, vy, vz = np.asarray(estimate.velocity_g_m_s, dtype=float)[:3].tolist()
            self._current = (px, py, pz, vx, vy, vz, float(estimate.yaw_rad))
            self._estimate_bias.add_velocity_xy(now_s, vx, vy)
        else:
            self._current = None
        action, command = self._machine.step(now_s, self._failsafe_guard)
        self._last = build_frozen(ControlOutput, (
            action,
            command,
            self._machine.state,
            self._height(),
            self._error_m(),
            self._marker_seen(now_s),
            self._yaw_error(),
        ))
        return self._last

    # ------------------------------------------------------------- knowledge

    def _estimate_now(self, now_s: float):
        if self._nav is None:
            return None
        return self.estimator.estimate(now_s)

    def _blind(self) -> bool:
        """Below blind_height_m the marker no longer fits in the image; below the precision
        height a marker lost while descending centred is taken as the same (its edge left the
        view a little early), not as a failsafe."""
        height = self._height()
        if height is None or self._last_fix is None:
            return False
        if height <= self.phases.blind_height_m:
            return True
        return (
            self._machine.state == State.DESCEND
            and (height <= self.phases.precision_height_m or self._recovered)  # a recovery may climb past it
            and self._marker_lost(self._now)
            and self._blind_early
        )

    def _dead_reckoned_xy(self) -> np.ndarray:
        """The last fix's camera position plus the optical flow integrated since its capture.

        Used below blind_height_m: the flow (a few cm/s of bias) drifts less over the last second
        than a filter velocity learnt from jittery vision."""
        fix = self._last_fix
        x, y = np.asarray(fix.camera_position_g_m, dtype=float)[:2].tolist()
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)  # rot_z(yaw)[:2, :2] on floats
        bx, by = self._bias_xy(self._flow_bias)
        previous = fix.t_capture_s
        for t, vx, vy in self._nav_window:
            if t <= fix.t_capture_s:
                continue
            dt = t - previous
            x += (c * vx - s * vy - bx) * dt
            y += (s * vx + c * vy - by) * dt
            previous = t
        return np.array((x, y))

    def _bias(self, observer: VelocityBiasObserver) -> np.ndarray:
        return np.array(self._bias_xy(observer))

    def _bias_xy(self, observer: VelocityBiasObserver) -> tuple[float, float]:
        return observer.bias_g_xy(self._yaw()) if self._bias_enabled else (0.0, 0.0)

    def _flow_velocity_xy(self) -> np.ndarray:
        """The latest optical flow in G minus its learnt bias (averaging it over 0.2 s was
        measured: no gain, docs/control.md)."""
        if self._nav is None:
            return np.zeros(2)
        vx, vy, _ = self._nav.velocity_body_m_s
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)  # rot_z(yaw)[:2, :2] on floats
        bx, by = self._bias_xy(self._flow_bias)
        return np.array((c * vx - s * vy - bx, s * vx + c * vy - by))

    def _camera_xy(self, estimate=None) -> np.ndarray | None:
        xy = self._camera_xy_pair(estimate)
        return None if xy is None else np.array(xy)

    def _camera_xy_pair(self, estimate=None) -> tuple[float, float] | None:
        """_camera_xy as two floats."""
        if estimate is None and self._estimate is not None and self._blind():
            return tuple(self._dead_reckoned_xy().tolist())
        current = estimate is None
        if current:
            if self._current is None:
                return None
            px, py, _, _, _, _, yaw = self._current
        else:
            px, py = np.asarray(estimate.position_g_m, dtype=float)[:2].tolist()
            yaw = float(estimate.yaw_rad)
        cache = self._offset_cache
        if cache is None or cache[0] != yaw:  # asked twice or more per step
            c, s = math.cos(yaw), math.sin(yaw)  # rot_z(yaw)[:2, :2] @ offset on floats
            ox, oy = self._camera_offset_xy
            cache = self._offset_cache = (yaw, (c * ox - s * oy, s * ox + c * oy))
        x, y = px + cache[1][0], py + cache[1][1]
        if current and self._last_fix is not None and self._marker_lost(self._now):
            # Without vision the filter dead-reckons on its biased velocity: take the drift back.
            unseen_s = max(0.0, self._now - self._video_delay_s - self._last_fix.t_capture_s)
            bx, by = self._bias_xy(self._estimate_bias)
            x, y = x - bx * unseen_s, y - by * unseen_s
        return x, y

    def _velocity_xy(self, estimate=None) -> np.ndarray:
        if estimate is None and self._estimate is not None and self._blind():
            return self._flow_velocity_xy()
        if estimate is None:
            if self._current is None:
                return np.zeros(2)
            vx, vy = self._current[3:5]
        else:
            vx, vy = np.asarray(estimate.velocity_g_m_s, dtype=float)[:2].tolist()
        bx, by = self._bias_xy(self._estimate_bias)
        return np.array((vx - bx, vy - by))

    def _height(self) -> float | None:
        if self._current is not None:
            return self._current[2]
        return None if self._nav is None else self._nav.height_m

    def _error_m(self) -> float | None:
        xy = self._camera_xy_pair()
        return None if xy is None else math.hypot(*xy)

    def _yaw(self) -> float:
        if self._current is not None:
            return self._current[6]
        return 0.0 if self._nav is None else self._nav.yaw_rad

    def _yaw_error(self) -> float | None:
        if self._estimate is None:
            return None
        return wrap_angle(self.control.yaw_target_rad - self._yaw())  # eq. 25

    def _marker_lost(self, now_s: float) -> bool:
        if self._last_fix is None:
            return True
        return now_s - self._video_delay_s - self._last_fix.t_capture_s > self.failsafe.marker_lost_s

    def _marker_seen(self, now_s: float) -> bool:
        return self._consecutive_fixes > 0 and not self._marker_lost(now_s)

    def _acquired(self, now_s: float) -> bool:
        return self._consecutive_fixes >= self.phases.acquire_fixes and not self._marker_lost(now_s)

    def _reference_point_valid(self, now_s: float) -> bool:
        """Figure 7: the marker centre's image is inside the valid central region."""
        if not self._marker_seen(now_s):
            return False
        u, v = self._last_fix.center_px
        width, height = self._image_size
        fx, fy = self.phases.valid_region_fraction
        return abs(u - width / 2) <= fx * width / 2 and abs(v - height / 2) <= fy * height / 2

    def _scale(self) -> float:
        """Radii grow with height as vision's lateral error does (docs/control.md)."""
        height = self._height() or 0.0
        return max(1.0, height / self.phases.precision_height_m) ** self.phases.radius_height_exponent

    def _nav_speed(self, corrected: bool = False) -> float:
        """The drone's own optical-flow speed, averaged over `still_window_s`: "still" is judged
        on it (paper, section 5.2: "the drone waits until the speed is declined to almost zero").
        `corrected`: minus the learnt flow bias (the own hover zeroes the biased flow, so its
        "still" is the raw flow's; a hold of our own zeroes the true velocity)."""
        if not self._nav_window:
            return 0.0
        if self._nav_mean_cache is None or self._nav_mean_cache[0] != self._nav_count:
            # Once per report (asked several times a step); capture times increase along the window.
            since = self._nav_window[-1][0] - self.phases.still_window_s
            recent = list(itertools.takewhile(lambda s: s[0] >= since, reversed(self._nav_window)))
            sx = sy = 0.0
            for _, vx, vy in reversed(recent):  # oldest first, as np.mean(axis=0) adds them
                sx, sy = sx + vx, sy + vy
            mx, my = sx / len(recent), sy / len(recent)
            self._nav_mean_cache = (self._nav_count, (mx, my), math.hypot(mx, my))
        _, (mx, my), speed = self._nav_mean_cache
        if not corrected:
            return speed
        # mean - rot_z(yaw)[:2, :2].T @ bias (the bias turned into the body frame), on floats.
        b0, b1 = self._bias_xy(self._flow_bias)
        yaw = self._yaw()
        c, s = math.cos(yaw), math.sin(yaw)
        return math.hypot(mx - (0.0 + c * b0 + s * b1), my - (0.0 + -s * b0 + c * b1))

    def _navdata_age(self, now_s: float) -> float:
        if self._nav is None:
            return math.inf
        return now_s - (self._nav.t_capture_s + self._navdata_delay_s)

    def _flying(self) -> bool:
        nav = self._nav
        return nav is not None and (
            nav.ctrl_state_major in (_MAJOR_FLYING, _MAJOR_HOVERING, _MAJOR_GOTO_FIX) or bool(nav.state_flags & _FLYING_BIT)
        ) and nav.ctrl_state_major not in (_MAJOR_LANDED, _MAJOR_TAKING_OFF)

    def _on_ground(self) -> bool:
        nav = self._nav
        return nav is not None and nav.ctrl_state_major == _MAJOR_LANDED and not nav.state_flags & _FLYING_BIT

    def _emergency_flag(self) -> bool:
        return self._nav is not None and bool(self._nav.state_flags & _EMERGENCY_BIT)

    def _situation(self, now_s: float) -> Situation:
        def fixes_since(t_s: float) -> list[tuple[float, float, float]]:
            points = self._fix_points
            if not self._fixes_in_order:
                return [p for p in points if p[0] >= t_s]
            since = []  # the newest ones, a suffix: read from the end
            for p in reversed(points):
                if p[0] < t_s:
                    break
                since.append(p)
            since.reverse()
            return since

        def predict(t_s: float):
            if self._blind():
                xy, velocity = self._dead_reckoned_xy(), self._flow_velocity_xy()
                return xy + velocity * (t_s - now_s), velocity
            estimate = self.estimator.predict(t_s)
            # The estimator extrapolated on its biased velocity: take the bias's share back.
            return self._camera_xy(estimate) - self._bias(self._estimate_bias) * (t_s - now_s), self._velocity_xy(estimate)

        camera_xy, velocity_xy, height, yaw = self._camera_xy(), self._velocity_xy(), self._height(), self._yaw()
        marker_seen, nav_speed, flow_speed, scale = self._marker_seen(now_s), self._nav_speed(), self._nav_speed(corrected=True), self._scale()
        return situation(  # the values in the fields' order, as before
            now_s,
            camera_xy,
            velocity_xy,
            height,
            yaw,
            marker_seen,
            nav_speed,
            flow_speed,
            self.phases.centre_radius_m * scale,
            self.phases.descent_hold_radius_m * scale,
            self._blind(),
            math.inf if self._last_fix is None else now_s - self._last_fix.t_capture_s,
            fixes_since,
            predict,
        )

    # ------------------------------------------------------------- commands

    def _command(self, demand_g: np.ndarray, climb: float = 0.0, yaw_rate_ccw: float = 0.0) -> PilotCommand:
        return pilot_command(demand_g, climb, yaw_rate_ccw, self._yaw())

    def _approach_command(self, now_s: float, target_xy: np.ndarray, target_z: float) -> PilotCommand:
        xy, velocity = self._camera_xy(), self._velocity_xy()
        vz = float(self._estimate.velocity_g_m_s[2])
        px, py, pz = self._approach_pids
        demand = np.array(
            [
                px.update(float(target_xy[0]), float(xy[0]), now_s, float(velocity[0])),
                py.update(float(target_xy[1]), float(xy[1]), now_s, float(velocity[1])),
            ]
        )
        climb = pz.update(target_z, self._height(), now_s, vz)
        return self._command(demand, climb)

    def _yaw_command(self, now_s: float) -> float:
        return self._yaw_pid.update(self.control.yaw_target_rad, self._yaw(), now_s)

    def _reset_pids(self, *pids: Pid) -> None:
        for pid in pids:
            pid.reset()

    # ------------------------------------------------------------- failsafes

    def _land_here(self, result: str, reason: str) -> Go:
        if self._result is None:
            self._result, self._result_reason = result, reason
        return Go(State.LAND_HERE, reason)

    def _failsafe_guard(self, now_s: float) -> Go | None:
        state = self._machine.state
        if self._abort_pending is not None:
            request, self._abort_pending = self._abort_pending, None
            if request == "emergency" and state != State.EMERGENCY:
                self._result, self._result_reason = "emergency", "second abort request: motors cut"
                return Go(State.EMERGENCY, "second abort request: cut the motors")
            if request == "abort":
                if state in (State.IDLE, State.DRY_RUN):
                    return self._finish_go("dry_run" if self.dry_run else "aborted", "abort requested before takeoff")
                if (state in AIRBORNE or state == State.LINK_LOST) and state != State.LAND_HERE:
                    self._result, self._result_reason = "aborted", "abort requested"
                    return Go(State.LAND_HERE, "abort requested: landing where it is")
        if state in AIRBORNE and state != State.LINK_LOST and self._navdata_age(now_s) > self.failsafe.link_lost_s:
            self._link_lost_since_count = self._nav_count
            return Go(State.LINK_LOST, f"no navdata for {self._navdata_age(now_s):.2f} s")
        if state in AIRBORNE and state != State.LAND_HERE and self._mission_start_s is not None:
            if now_s - self._mission_start_s > self.phases.mission_timeout_s:
                return self._land_here("timeout", f"mission timeout ({self.phases.mission_timeout_s:g} s)")
        battery = None if self._nav is None else self._nav.battery_pct
        if (
            battery is not None
            and battery < self.failsafe.battery_land_pct
            and state in AIRBORNE
            and state not in (State.LAND_HERE, State.DESCEND)
        ):
            return self._land_here("battery_low", f"battery {battery:.0f} % < {self.failsafe.battery_land_pct:g} %")
        return None

    def _finish_go(self, result: str, reason: str) -> Go:
        if self._result is None or result in ("link_lost",):
            self._result, self._result_reason = result, reason
        return Go(State.DONE, reason)

    # ---------------------------------------------------------------- states

    def _specs(self) -> dict[State, StateSpec]:
        ph, fs = self.phases, self.failsafe
        none = lambda now_s: FlightAction.NONE  # noqa: E731
        return {
            State.IDLE: StateSpec(none, self._step_idle, ph.takeoff_timeout_s, self._idle_timeout),
            State.DRY_RUN: StateSpec(none, lambda now: PilotCommand.hovering()),
            State.TAKEOFF: StateSpec(
                self._enter_takeoff,
                self._step_takeoff,
                ph.takeoff_timeout_s,
                lambda now: self._land_here("takeoff_failed", f"not flying after {ph.takeoff_timeout_s:g} s"),
            ),
            State.CLIMB: StateSpec(self._enter_climb, self._step_climb, ph.climb_timeout_s, self._climb_timeout),
            State.APPROACH: StateSpec(
                self._enter_approach,
                self._step_approach,
                ph.approach_timeout_s,
                lambda now: Go(State.REACQUIRE, f"approach timeout ({ph.approach_timeout_s:g} s) without the marker"),
            ),
            State.ACQUIRE: StateSpec(
                self._enter_acquire, self._step_acquire, ph.acquire_timeout_s,
                lambda now: Go(State.CENTRE, f"acquire timeout, speed {self._speed():.2f} m/s"),
            ),
            State.CENTRE: StateSpec(
                self._enter_centre, self._step_centre, ph.centre_timeout_s,
                lambda now: self._land_here("timeout", f"not centred within {ph.centre_timeout_s:g} s (error {self._error_m():.3f} m)"),
            ),
            State.ALIGN: StateSpec(self._enter_align, self._step_align, ph.align_timeout_s, self._align_timeout),
            State.DESCEND: StateSpec(self._enter_descend, self._step_descend),
            State.TOUCHDOWN: StateSpec(
                self._enter_touchdown, self._step_touchdown, ph.touchdown_timeout_s,
                lambda now: Go(State.LANDED, "touchdown: no landed state seen, assuming down"),
            ),
            State.LANDED: StateSpec(
                self._enter_landed, self._step_landed, ph.landed_timeout_s,
                lambda now: self._finish_go(self._result or "landed", "landed (emergency flag still set at timeout)"),
            ),
            State.HOLD: StateSpec(none, self._step_hold, fs.hold_s, lambda now: Go(State.REACQUIRE, f"marker not back after {fs.hold_s:g} s")),
            State.REACQUIRE: StateSpec(
                self._enter_reacquire, self._step_reacquire, fs.reacquire_timeout_s,
                lambda now: Go(State.REACQUIRE, f"no marker within {fs.reacquire_timeout_s:g} s at {self._height():.2f} m"),
            ),
            State.LAND_HERE: StateSpec(
                lambda now: FlightAction.LAND, self._step_land_here, ph.touchdown_timeout_s + 10.0,
                lambda now: self._finish_go(self._result or "landed", "land: no landed state seen"),
            ),
            State.LINK_LOST: StateSpec(
                none, self._step_link_lost, fs.link_lost_timeout_s,
                lambda now: self._finish_go("link_lost", f"navdata did not come back within {fs.link_lost_timeout_s:g} s"),
            ),
            State.EMERGENCY: StateSpec(
                lambda now: FlightAction.EMERGENCY, lambda now: PilotCommand.hovering(), fs.emergency_s,
                lambda now: self._finish_go("emergency", "motors cut"),
            ),
            State.DONE: StateSpec(self._enter_done, lambda now: PilotCommand.hovering(), terminal=True),
        }

    def _speed(self) -> float:
        return float(np.hypot(*self._velocity_xy()))

    def _step_idle(self, now_s: float) -> PilotCommand | Go:
        if self._nav is None:
            return PilotCommand.hovering()
        if self.dry_run:
            return Go(State.DRY_RUN, "dry run: everything but takeoff")
        if self._emergency_flag():
            return self._finish_go("refused", "the drone is in emergency; reset it first")
        if self._nav.battery_pct < self.failsafe.battery_land_pct:
            return self._finish_go("refused", f"battery {self._nav.battery_pct:.0f} % too low to take off")
        if self._flying():
            return Go(State.CLIMB, "already airborne")
        if self._on_ground():
            return Go(State.TAKEOFF, f"on the ground, battery {self._nav.battery_pct:.0f} %")
        return PilotCommand.hovering()  # taking off or landing by itself: wait

    def _idle_timeout(self, now_s: float) -> Go:
        if self._nav is None:
            return self._finish_go("link_lost", "no navdata from the drone")
        return self._finish_go("refused", f"the drone stayed in ctrl_state {self._nav.ctrl_state_major}, neither landed nor flying")

    def _enter_takeoff(self, now_s: float) -> FlightAction:
        self._mission_start_s = now_s
        return FlightAction.TAKEOFF

    def _step_takeoff(self, now_s: float) -> PilotCommand | Go:
        if self._flying():
            return Go(State.CLIMB, f"flying at {self._height():.2f} m")
        return PilotCommand.hovering()

    def _enter_climb(self, now_s: float) -> FlightAction:
        if self._mission_start_s is None:
            self._mission_start_s = now_s
        self._reset_pids(*self._approach_pids)
        xy = self._camera_xy()
        self._hold_xy = np.zeros(2) if xy is None else xy.copy()
        self._climb_since_ok: float | None = None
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
        if self._acquired(self._now):
            return Go(State.ACQUIRE, f"{reason}; marker already in view")
        return Go(State.APPROACH, f"{reason}; flying to the guessed marker position")

    def _enter_approach(self, now_s: float) -> FlightAction:
        if self._started_s is None:
            self._started_s = now_s
        self._reset_pids(*self._approach_pids)
        return FlightAction.NONE

    def _step_approach(self, now_s: float) -> PilotCommand | Go:
        if self._acquired(now_s):
            return Go(State.ACQUIRE, f"marker in view ({self._consecutive_fixes} frames)")
        if self._error_m() <= self.phases.approach_arrival_radius_m:
            self._resume_state = State.ACQUIRE
            return Go(State.HOLD, "at the guessed position without seeing the marker: hovering to look")
        return self._approach_command(now_s, np.zeros(2), self._climb_target_m)

    def _enter_acquire(self, now_s: float) -> FlightAction:
        self.strategy.on_acquire(now_s)
        return FlightAction.NONE

    def _step_acquire(self, now_s: float) -> PilotCommand | Go:
        if self._started_s is None:
            self._started_s = now_s
        if self._marker_lost(now_s):
            return self._lost(State.ACQUIRE)
        if not self.strategy.halts_on_acquire:
            return Go(State.CENTRE, f"marker in view, error {self._error_m():.3f} m")
        if self._nav_speed() < self.phases.still_speed_m_s and self.time_in_state(now_s) >= self.phases.still_dwell_s:
            return Go(State.CENTRE, f"still ({self._nav_speed():.3f} m/s), error {self._error_m():.3f} m")
        return PilotCommand.hovering()

    def time_in_state(self, now_s: float) -> float:
        return self._machine.time_in_state(now_s)

    def _lost(self, state: State) -> Go:
        self._resume_state = State.ACQUIRE if state == State.ACQUIRE else State.CENTRE
        return Go(State.HOLD, f"marker lost in {state} (no fix for {self.failsafe.marker_lost_s:g} s)")

    def _enter_centre(self, now_s: float) -> FlightAction:
        self.strategy.reset(now_s)
        self._reset_pids(self._yaw_pid)
        return FlightAction.NONE

    def _aligned(self) -> bool:
        return self._align_given_up or abs(self._yaw_error()) <= self.strategy.yaw_tolerance_to_descend()

    def _step_centre(self, now_s: float) -> PilotCommand | Go:
        if self._marker_lost(now_s):
            return self._lost(State.CENTRE)
        horizontal: Horizontal = self.strategy.centre(self._situation(now_s))
        if horizontal.centred:
            if self._aligned():
                return Go(State.DESCEND, f"centred ({self._error_m():.3f} m) and aligned ({math.degrees(self._yaw_error()):.1f} deg)")
            if self._reference_point_valid(now_s):  # else keep centring: Figure 7 forbids turning
                return Go(State.ALIGN, f"centred ({self._error_m():.3f} m), yaw error {math.degrees(self._yaw_error()):.1f} deg")
        if horizontal.hover:
            return PilotCommand.hovering()
        yaw_rate = 0.0
        if self.strategy.concurrent_align and self._reference_point_valid(now_s):
            yaw_rate = self._yaw_command(now_s)
        return self._command(horizontal.demand_g, self._vertical_brake(), yaw_rate)

    def _vertical_brake(self) -> float:
        """Hold the height while centring: oppose the vertical speed (gaz 0 would coast on)."""
        return -self.phases.vertical_brake * self._current[5]

    def _enter_align(self, now_s: float) -> FlightAction:
        self.strategy.reset(now_s)
        self._reset_pids(self._yaw_pid)
        self._aligned_since: float | None = None
        return FlightAction.NONE

    def _step_align(self, now_s: float) -> PilotCommand | Go:
        if self._marker_lost(now_s):
            return self._lost(State.ALIGN)
        if not self._reference_point_valid(now_s):
            u, v = self._last_fix.center_px
            return Go(State.CENTRE, f"marker centre image ({u:.0f}, {v:.0f}) px left the valid region: re-centring")
        if abs(self._yaw_error()) <= self.phases.align_tolerance_rad:
            if self._aligned_since is None:
                self._aligned_since = now_s
            if now_s - self._aligned_since >= self.phases.still_dwell_s:
                return Go(State.CENTRE, f"aligned (yaw error {math.degrees(self._yaw_error()):.1f} deg): re-centring")
        else:
            self._aligned_since = None
        demand = self.strategy.hold(self._situation(now_s))
        return self._command(demand, self._vertical_brake(), self._yaw_command(now_s))

    def _align_timeout(self, now_s: float) -> Go:
        self._align_given_up = True
        return Go(State.CENTRE, f"align timeout, yaw error {math.degrees(self._yaw_error()):.1f} deg: landing unaligned")

    def _enter_descend(self, now_s: float) -> FlightAction:
        self.strategy.reset(now_s)
        self._reset_pids(self._descent_pid, self._yaw_pid)
        self._progress = (now_s, self._height())  # last time the descent sank descend_progress_m
        self._levelled = False
        self._recover_since = None
        self._recovered = False  # one recovery per descent
        return FlightAction.NONE

    def _step_descend(self, now_s: float) -> PilotCommand | Go:
        height = self._height()
        own = self.strategy.descend(self._situation(now_s))  # the px4 / ardupilot baselines' own descent
        if own is not None:
            if height < self.control.cut_height_m:
                return Go(State.TOUCHDOWN, f"height {height:.3f} m < {self.control.cut_height_m:g} m")
            if own.lost:
                return self._lost(State.DESCEND)
            return self._command(own.demand_g, own.climb, 0.0)
        if not self._marker_lost(now_s):
            self._blind_early = False
            self._recover_since = None
        elif not self._blind_early and height <= self.phases.precision_height_m:
            # Lost low down: go on blind if the last fix had it centred.
            self._blind_early = self._error_m() <= self.phases.blind_early_radius_m
            strategy = self.strategy
            if self._blind_early and strategy.lost_high_recover_s > 0 and not self._recovered and (
                    height > strategy.lost_high_height_m
                    or (height > self.phases.blind_height_m and self._error_m() > strategy.lost_high_radius_m)):
                # Lost this high, or off-centre, the marker's edge left the view: descending
                # blind from here drifts for a second or more (the misses of docs/results.md);
                # steer back and climb to see it whole again (once: then blind as before).
                self._recover_since = now_s
                self._recovered = True
        blind = self._blind()
        if not blind and self._marker_lost(now_s):
            return self._lost(State.DESCEND)
        if self._recover_since is not None and now_s - self._recover_since > self.strategy.lost_high_recover_s:
            self._recover_since = None  # not seen again: descend blind after all
        recovering = blind and self._recover_since is not None
        lowest = min(height, self._nav.height_m)  # the fused height lags the ultrasound near the floor
        if lowest < self.control.cut_height_m:
            return Go(State.TOUCHDOWN, f"height {lowest:.3f} m < {self.control.cut_height_m:g} m")
        error = self._error_m()
        scale = self._scale()
        if not self._precision_done and height <= self.phases.precision_height_m:
            self._precision_done = True
            if self.strategy.verifies_at_precision_height:
                return Go(State.CENTRE, f"precision centring at {height:.2f} m (error {error:.3f} m)")
        if error > self.phases.recentre_radius_m * scale and not blind:
            return Go(State.CENTRE, f"off-centre {error:.3f} m > {self.phases.recentre_radius_m * scale:.3f} m: re-centring")
        if height <= self._progress[1] - self.phases.descend_progress_m:
            self._progress = (now_s, height)
        elif now_s - self._progress[0] > self.phases.descend_stall_s and not blind:
            # Held between the no-descent and the re-centre radii (a draught against the hold):
            # measure and re-centre rather than wait for the mission timeout.
            return Go(State.CENTRE, f"descent stalled at {height:.2f} m for {self.phases.descend_stall_s:g} s (error {error:.3f} m): re-centring")
        demand = self.strategy.hold(self._situation(now_s))
        climb = 0.0
        if recovering:
            # Back up towards the precision height (the wider view), easing off over its last 10 cm.
            climb = self.strategy.lost_high_climb_command * max(0.0, min(1.0, (self.phases.precision_height_m - height) / 0.1))
        elif blind:
            climb = -self.phases.blind_descent_command
        elif error > self._hold_radius(height, scale):  # no descent while off-centre
            climb = self._vertical_brake()
        else:
            vz = float(self._estimate.velocity_g_m_s[2])
            climb = self._descent_pid.update(self.strategy.descent_target_m(), height, now_s, vz)
            # Slow down smoothly between the acceptance radius and the no-descent radius.
            radius, hold = self.phases.centre_radius_m * scale, self.phases.descent_hold_radius_m * scale
            if height <= self.phases.precision_height_m:
                radius, hold = self.strategy.precision_radii_m(radius, hold)
            slow = 1.0 if error <= radius or hold <= radius else (hold - error) / (hold - radius)
            limit = self.strategy.descent_limit() * slow
            if height <= self.phases.precision_height_m:
                limit = min(limit, self.phases.precision_descent_command)
            climb = max(-limit, min(limit, climb))
        yaw_rate = self._yaw_command(now_s) if self._reference_point_valid(now_s) else 0.0
        self._levelled = self._levelled or lowest < self.phases.level_below_m  # latched: the ultrasound is noisy there
        if self._levelled:
            # Level, but still trimmed: dropping a learnt trim of a few hundredths accelerates
            # the drone by cm/s within the last half second (measured).
            demand = self.strategy.feed_forward() if self.phases.level_keeps_trim else np.zeros(2)
        return self._command(demand, climb, yaw_rate)

    def _hold_radius(self, height: float, scale: float) -> float:
        hold = self.phases.descent_hold_radius_m * scale
        if height <= self.phases.precision_height_m:
            hold = self.strategy.precision_radii_m(self.phases.centre_radius_m * scale, hold)[1]
        return hold

    def _enter_touchdown(self, now_s: float) -> FlightAction:
        self._record_touchdown(now_s)
        if self.control.touchdown == "cut":
            self._cut_used = True
            return FlightAction.EMERGENCY
        return FlightAction.LAND

    def _record_touchdown(self, now_s: float) -> None:
        yaw_error = self._yaw_error()
        self._touchdown = (now_s, self._error_m(), 0.0 if yaw_error is None else yaw_error)

    def _step_touchdown(self, now_s: float) -> PilotCommand | Go:
        if self._cut_used and (self._emergency_flag() or not self._flying()):
            return Go(State.LANDED, "motors cut")
        if not self._cut_used and self._on_ground():
            return Go(State.LANDED, "the drone reports landed")
        return PilotCommand.hovering()

    def _enter_landed(self, now_s: float) -> FlightAction:
        if self._touchdown is None:
            self._record_touchdown(now_s)
        if self._cut_used:
            return FlightAction.RESET_EMERGENCY  # leave the drone ready for the next flight
        return FlightAction.NONE

    def _step_landed(self, now_s: float) -> PilotCommand | Go:
        if not self._cut_used or (self._nav is not None and not self._emergency_flag()):
            return self._finish_go(self._result or "landed", "motors off" + (", emergency reset" if self._cut_used else ""))
        return PilotCommand.hovering()

    def _step_hold(self, now_s: float) -> PilotCommand | Go:
        if self._acquired(now_s):
            return Go(self._resume_state, "marker back in view")
        return PilotCommand.hovering()

    def _enter_reacquire(self, now_s: float) -> FlightAction:
        self._retries += 1
        self._reset_pids(*self._approach_pids)
        height = self._height() or self.control.climb_height_m
        self._climb_target_m = min(self.failsafe.reacquire_max_height_m, height + self.failsafe.reacquire_climb_m)
        return FlightAction.NONE

    def _step_reacquire(self, now_s: float) -> PilotCommand | Go:
        if self._retries > self.failsafe.max_retries:
            return self._land_here("marker_lost", f"marker not reacquired after {self.failsafe.max_retries} retries: landing here")
        if self._acquired(now_s):
            return Go(State.ACQUIRE, f"marker reacquired at {self._height():.2f} m (retry {self._retries})")
        return self._approach_command(now_s, np.zeros(2), self._climb_target_m)

    def _step_land_here(self, now_s: float) -> PilotCommand | Go:
        if self._on_ground():
            self._record_touchdown(now_s)
            return Go(State.LANDED, "the drone reports landed")
        return PilotCommand.hovering()

    def _step_link_lost(self, now_s: float) -> PilotCommand | Go:
        # Hover: if our commands still get through the drone holds; if not, its own 2 s
        # com watchdog lands it. Either way we report it.
        if self._nav_count > self._link_lost_since_count and self._navdata_age(now_s) <= self.failsafe.link_lost_s:
            if self._flying():
                self._resume_state = State.CENTRE
                return Go(State.HOLD, "navdata back; flying: holding to re-establish the marker")
            return self._finish_go("link_lost", "navdata back, the drone is no longer flying")
        return PilotCommand.hovering()

    def _enter_done(self, now_s: float) -> FlightAction:
        self.finished = True
        result = self._result or "landed"
        touchdown = self._touchdown
        landed = result not in NOT_LANDED and touchdown is not None
        error = touchdown[1] if touchdown else None
        yaw_error = touchdown[2] if touchdown else None
        on_marker = bool(landed and error is not None and error <= self.failsafe.on_marker_radius_m)
        self.outcome = Outcome(
            result=result,
            landed=landed,
            on_marker=on_marker,
            final_error_m=error,
            yaw_error_deg=None if yaw_error is None else abs(math.degrees(yaw_error)),
            started_s=self._started_s,
            touchdown_s=touchdown[0] if touchdown else None,
            reason=self._machine.transitions[-1].reason,
        )
        return FlightAction.NONE
