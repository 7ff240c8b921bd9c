"""The strategies of the paper and ours, and the registry of every strategy (baselines included).

- `slicing` (the paper, section 4.2, Figure 6): a move slot at V = Kp e for T = Kpt e (eqs. 22,
  24), then a halt slot (PCMD flag 0, the drone's own hover) until still, measuring during the
  halt; repeated until inside the acceptance radius.
- `pid`: the approach PID kept running on the vision-fused estimate, no slicing: the paper's
  Figure 12 baseline, which oscillates because of the command and video delays.
- `predictive` (ours): PD on the state the delay-aware estimator predicts for now + the command
  delay, so the command acts on where the drone will be when it takes effect.

The interface they implement is strategy.py's; `make_strategy` builds any of STRATEGIES by name.
"""

from __future__ import annotations

import math

import numpy as np

from autoland.control.baseline_ardupilot import ArduPilotPrecLand
from autoland.control.baseline_px4 import Px4PrecLand
from autoland.control.params import STRATEGY_NAMES, ControlParams
from autoland.control.perception import CommandedVelocityObserver, Situation
from autoland.control.pid import Pid
from autoland.control.scheduling import gain_factor
from autoland.control.strategy import Horizontal, Strategy


def _xy(vector: np.ndarray) -> tuple[float, float]:
    x, y = vector.tolist()
    return x, y


def _norm_within(x: float, y: float, limit: float) -> bool:
    """float(np.hypot(x, y)) <= limit, the same answer: well inside (|x| + |y| <= 0.99 limit)
    it is known without np.hypot (~3.7 us on two floats): hypot <= |x| + |y|, and the sum's and
    hypot's roundings (< 1 ulp each) are far below the 1 % margin. NaN, inf and limits <= 0
    take np.hypot."""
    if abs(x) + abs(y) <= 0.99 * limit:
        return True
    return float(np.hypot(x, y)) <= limit


def _clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    x, y = vector
    if abs(x) + abs(y) <= 0.99 * limit:  # norm <= limit for certain (see _norm_within)
        return vector
    norm = float(np.hypot(x, y))
    return vector if norm <= limit or norm == 0.0 else vector * (limit / norm)


def _clip_norm_xy(x: float, y: float, limit: float) -> tuple[float, float]:
    """_clip_norm on two floats (math.hypot for np.hypot: the same to rounding)."""
    if abs(x) + abs(y) <= 0.99 * limit:
        return x, y
    norm = math.hypot(x, y)
    if norm <= limit or norm == 0.0:
        return x, y
    scale = limit / norm
    return x * scale, y * scale


class MovementSlicer(Strategy):
    """Figure 6 in both axes at once: each axis moves for its own T, then one common halt."""

    name = "slicing"

    def __init__(self, control: ControlParams):
        super().__init__(control, verifies_at_precision_height=True)
        self.p = control.slicing
        self.slices = 0
        # The command that holds the drone still against a draught (frame G), learnt by the
        # hold's integral and kept across states: the wind does not change when the state does.
        self.trim = np.zeros(2)
        self._trim_t: float | None = None
        self.reset(0.0)

    def reset(self, now_s: float) -> None:
        self._halting = True
        self._halt_since = now_s
        self._still_since: float | None = None
        self._move_since = now_s
        self._velocity = np.zeros(2)
        self._duration = np.zeros(2)
        self.last_measured_error: float | None = None
        self.last_drift = np.zeros(2)
        self._trim_t = None  # no integration across the gap between two holds

    def plan(self, error_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eqs. 22 and 24 per axis: V = Kp e, T = Kpt e, clamped; inside the tolerance no move."""
        p = self.p
        velocity = np.zeros(2)
        duration = np.zeros(2)
        for axis in range(2):
            e = float(error_g[axis])
            if abs(e) <= p.axis_tolerance_m:
                continue
            magnitude = min(p.max_command, max(p.min_command, p.kp * abs(e)))
            velocity[axis] = np.copysign(magnitude, e)
            duration[axis] = min(p.max_move_s, max(p.min_move_s, p.kpt * abs(e)))
        return velocity, duration

    def _halt(self, s: Situation, centred: bool = False, note: str = "") -> Horizontal:
        """The halt slot: the drone's own hover (flag 0, the paper's), or with `active_halt` a
        hold of our own: flag 1, braking on the estimate's velocity plus the wind trim, whose
        integral of the velocity learns the trim (the own hover drifts with the draught and the
        flow bias, cm/s: enough to lose the marker at the precision height)."""
        if not self.p.active_halt:
            return Horizontal.halt(centred=centred, note=note)
        velocity = s.velocity_xy_g_m_s
        vx, vy = velocity.tolist()
        # Learn from the drift only, not from braking the move's momentum (which would teach
        # a trim against the last move): the halt's first half second and fast phases are out.
        slow = _norm_within(vx, vy, 2 * self.phases.still_speed_m_s)
        settled = s.now_s - self._halt_since >= self.p.halt_settle_s and slow
        near = _norm_within(*_xy(s.camera_xy_g_m), self.p.trim_zone_m)
        if self._trim_t is not None and settled and s.marker_seen and not s.blind and near:
            dt = min(0.1, max(0.0, s.now_s - self._trim_t))
            self.trim = _clip_norm(self.trim - self.p.halt_ki * velocity * dt, self.p.trim_limit)
        self._trim_t = s.now_s
        # trim - halt_kv velocity, clipped, on floats (numpy's element-wise products are the same).
        kv = self.p.halt_kv
        t0, t1 = (self.trim + self._wind_trim(s)).tolist()
        demand = _clip_norm_xy(t0 - kv * vx, t1 - kv * vy, self.p.max_command)
        return Horizontal(hover=False, demand_g=np.array(demand), centred=centred, note=note)

    def centre(self, s: Situation) -> Horizontal:
        if not self._halting:
            elapsed = s.now_s - self._move_since
            d0, d1 = self._duration.tolist()
            longest = max(d0, d1) if d0 == d0 and d1 == d1 else math.nan  # as ndarray.max(), NaN included
            if elapsed < longest:
                # np.where(elapsed < duration, velocity, 0.0) (+ trim) on floats: the same values.
                v0, v1 = self._velocity.tolist()
                x, y = (v0 if elapsed < d0 else 0.0), (v1 if elapsed < d1 else 0.0)
                if self.p.active_halt:
                    t0, t1 = (self.trim + self._wind_trim(s)).tolist()
                    x, y = x + t0, y + t1  # the slice as in still air
                self._trim_t = None
                return Horizontal(hover=False, demand_g=np.array((x, y)), note=f"move slot {self.slices}")
            self._halting = True
            self._halt_since = s.now_s
            self._still_since = None
        still = self._still_tracker(s, corrected=self.p.active_halt)
        timed_out = s.now_s - self._halt_since >= self.p.halt_timeout_s
        if not (still or timed_out):
            return self._halt(s, note="halt slot: waiting until still")
        # Measure during the still part of the halt (or the whole halt after its timeout).
        since = self._still_since if still and self._still_since is not None else self._halt_since
        fixes = s.fixes_since(since)
        if len(fixes) < self.p.measure_fixes:
            return self._halt(s, note="halt slot: measuring")
        camera_xy, drift = self._measure(np.asarray(fixes, dtype=float))
        error = -camera_xy  # the setpoint is the marker centre, (0, 0)
        self.last_measured_error = float(np.hypot(*error))
        self.last_drift = drift
        if self.last_measured_error <= s.radius_m:
            note = f"measured {self.last_measured_error:.3f} m inside {s.radius_m:.3f} m"
            return self._halt(s, centred=True, note=note)
        # The drone's own hover drifts (it holds the biased optical flow at zero): aim at where
        # the drift will have taken it by the end of the move and the next halt.
        self._velocity, self._duration = self.plan(error)
        horizon_s = float(self._duration.max()) + self.p.drift_horizon_s
        self._velocity, self._duration = self.plan(error - drift * horizon_s)
        if not self._duration.any():
            return self._halt(s, centred=True, note="every axis inside its tolerance")
        self._halting = False
        self._move_since = s.now_s
        self.slices += 1
        return self.centre(s)

    def _measure(self, fixes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position at the last fix and drift velocity: a line through the halt's fixes."""
        t, xy = fixes[:, 0], fixes[:, 1:3]
        span = float(t[-1] - t[0])
        if len(t) < 3 or span < 0.1:
            return xy.mean(axis=0), np.zeros(2)
        tc = t - t[-1]
        a = np.vstack([np.ones_like(tc), tc]).T
        (position, velocity), *_ = np.linalg.lstsq(a, xy, rcond=None)
        norm = float(np.hypot(*velocity))
        if norm > self.p.max_drift_m_s:
            velocity = velocity * (self.p.max_drift_m_s / norm)
        return position, velocity

    def _wind_trim(self, s: Situation) -> np.ndarray:
        """The command that cancels the estimator's disturbance (-d / K, bounded by trim_limit),
        when the situation carries one; the trim learns what it leaves."""
        model = self.control.predictive.velocity_model
        if s.disturbance_g_m_s is None or not model:
            return np.zeros(2)
        return _clip_norm(-s.disturbance_g_m_s / model[0], self.p.trim_limit)

    def feed_forward(self) -> np.ndarray:
        return self.trim.copy()

    def hold(self, s: Situation) -> np.ndarray:
        error = -s.camera_xy_g_m
        # Integrate on vision only (a dead-reckoned blind position drifts at the flow bias) and
        # only near the marker (far off, a slice or the re-centring does the work).
        if (
            self._trim_t is not None
            and self.p.descent_ki > 0
            and not s.blind
            and s.marker_seen
            and _norm_within(*_xy(error), self.p.trim_zone_m)
        ):
            dt = min(0.1, max(0.0, s.now_s - self._trim_t))
            self.trim = _clip_norm(self.trim + self.p.descent_ki * error * dt, self.p.trim_limit)
        self._trim_t = s.now_s
        demand = self.p.descent_kp * error - self.p.descent_kd * s.velocity_xy_g_m_s + self.trim + self._wind_trim(s)
        return _clip_norm(demand, self.p.descent_limit)


class ContinuousPid(Strategy):
    """Per-axis PID on the estimate, no halts (Figure 12's controller)."""

    name = "pid"

    def __init__(self, control: ControlParams):
        super().__init__(control, halts_on_acquire=False)
        self._pids = (Pid(control.pid.gains), Pid(control.pid.gains))

    def reset(self, now_s: float) -> None:
        for pid in self._pids:
            pid.reset()
        self._still_since = None

    def _demand(self, s: Situation) -> np.ndarray:
        return np.array(
            [
                pid.update(0.0, float(s.camera_xy_g_m[axis]), s.now_s, float(s.velocity_xy_g_m_s[axis]))
                for axis, pid in enumerate(self._pids)
            ]
        )

    def centre(self, s: Situation) -> Horizontal:
        demand = self._demand(s)
        still = self._still_tracker(s)
        centred = still and s.error_m <= s.radius_m
        return Horizontal(hover=False, demand_g=demand, centred=centred)

    def hold(self, s: Situation) -> np.ndarray:
        return self._demand(s)


class Predictive(Strategy):
    """PD on the predicted state; aligns while centring, no halt on acquisition."""

    name = "predictive"

    def __init__(self, control: ControlParams):
        p = control.predictive
        super().__init__(
            control,
            yaw_gains=p.yaw,
            approach_limit=p.approach_limit,
            descent_target_m=p.descent_target_m,
            descent_limit=p.descent_limit,
            precision_descent_command=p.precision_descent_command,
            yaw_tolerance_to_descend_rad=p.descend_yaw_tolerance_rad,
            halts_on_acquire=False,
            concurrent_align=True,
            # Vision is at its best there and the blind end keeps whatever offset it starts with.
            precision_radii_cap_m=p.precision_radii_m,
            lost_high_height_m=p.lost_high_height_m,
            lost_high_radius_m=p.lost_high_radius_m,
            lost_high_recover_s=p.lost_high_recover_s,
            lost_high_climb_command=p.lost_high_climb_command,
            prediction_horizon_s=control.command_delay_s + p.lookahead_s,
        )
        self.p = p
        self.horizon_s = control.command_delay_s + p.lookahead_s
        self.kp, self.kd, self.ki = p.kp, p.kd, p.ki  # scheduled on the identified delay (adapt)
        self._estimated_disturbance: np.ndarray | None = None  # the last situation's (estimator)
        # The estimate's velocity carries the flow's noise (~4 cm/s a report): low-passed, it
        # damps and extrapolates without shaking the drone (kd * noise is a random push).
        self.observer = CommandedVelocityObserver(
            p.velocity_time_constant_s, control.command_delay_s, p.velocity_model, p.disturbance_time_constant_s
        )
        self.on_acquire(0.0)

    def reset(self, now_s: float) -> None:
        self._still_since = None

    def adapt(self, extra_delay_s: float, velocity_model: tuple[float, float] | None,
              nominal_delay_s: float = 0.0) -> None:
        # Gains scheduled on the loop's delay: the crossover falls as 1 / delay (kd x f, kp x f^2
        # keep the PD's shape, so the phase margin, docs/control.md), never below floor; ki x f
        # only: the integral is there for slow offsets (the flow's bias), not for the crossover.
        adaptation = self.control.adaptation
        f = gain_factor(extra_delay_s, nominal_delay_s, adaptation.min_gain_factor, adaptation.schedule_gains)
        self.kp, self.kd, self.ki = self.p.kp * f * f, self.p.kd * f, self.p.ki * f
        self.horizon_s = self.control.command_delay_s + self.p.lookahead_s + extra_delay_s
        self.observer.command_delay_s = self.control.command_delay_s + extra_delay_s
        if velocity_model is not None and self.p.velocity_model:
            self.observer.velocity_model = velocity_model

    def on_acquire(self, now_s: float) -> None:
        self._integral = np.zeros(2)  # of the predicted error, m s
        self._integral_t: float | None = None
        self.observer.reset()

    def _predicted(self, s: Situation) -> tuple[np.ndarray, np.ndarray]:
        if s.predicted is None:
            return s.camera_xy_g_m, s.velocity_xy_g_m_s
        xy, velocity = s.predicted
        if self.p.velocity_time_constant_s <= 0:
            return xy, velocity
        filtered = self.observer.update(s.now_s, velocity)
        return xy - (velocity - filtered) * self.horizon_s, filtered

    def _demand(self, s: Situation) -> tuple[np.ndarray, float, float]:
        demand, error, speed = self._demand_raw(s)
        self.observer.command_sent(s.now_s, demand)
        return demand, error, speed

    def _demand_raw(self, s: Situation) -> tuple[np.ndarray, float, float]:
        self._estimated_disturbance = s.disturbance_g_m_s
        camera_xy, velocity = self._predicted(s)
        error = -camera_xy  # the setpoint is the marker centre
        if s.blind:
            # Holding a position dead-reckoned on biased flow walks off at the bias; the
            # integral learnt while vision saw the marker already cancels it: damp, keep it,
            # and trust the dead-reckoned position only while the last fix is fresh.
            trust = float(np.exp(-max(0.0, s.fix_age_s) / self.p.blind_position_time_constant_s))
            demand = (trust * self.kp * error - self.kd * velocity + self.ki * self._integral
                      + self._disturbance_trim())
            return _clip_norm(demand, self.p.output_limit), float(np.hypot(*camera_xy)), float(np.hypot(*velocity))
        # Integrate only near the marker: far off, the P term does the work and an integral
        # wound up during the acquisition would push the drone past it later.
        if self._integral_t is not None and self.ki > 0:
            dt = min(0.1, max(0.0, s.now_s - self._integral_t))
            step = error * dt
            if not _norm_within(*_xy(error), self.p.integral_zone * s.hold_radius_m):
                # Outside the zone it may only unwind: an integral frozen at a wrong value holds
                # the drone outside the zone by kp e = ki I (measured: 3 cm, then blind).
                step = np.where(step * self._integral < 0, step, 0.0)
            bound = self.p.integral_limit / self.ki
            self._integral = np.clip(self._integral + step, -bound, bound)
        self._integral_t = s.now_s
        demand = self.kp * error - self.kd * velocity + self.ki * self._integral + self._disturbance_trim()
        return _clip_norm(demand, self.p.output_limit), float(np.hypot(*camera_xy)), float(np.hypot(*velocity))

    def _disturbance_trim(self) -> np.ndarray:
        """The command that cancels the draught (-d / K): the estimator's disturbance when the
        situation carries one, else the observer's when enabled."""
        if self._estimated_disturbance is not None and self.p.velocity_model:
            gain = self.observer.velocity_model[0]
            return _clip_norm(-self._estimated_disturbance / gain, self.p.integral_limit)
        if not (self.p.disturbance_feed_forward and self.p.velocity_model):
            return np.zeros(2)
        return _clip_norm(-self.observer.disturbance / self.p.velocity_model[0], self.p.integral_limit)

    def centre(self, s: Situation) -> Horizontal:
        # Hand over to DESCEND as soon as the predicted error is inside the acceptance radius:
        # the descent keeps centring (and aligning), so nothing waits for stillness.
        demand, error, speed = self._demand(s)
        centred = error <= s.radius_m and speed < 2 * self.phases.still_speed_m_s
        return Horizontal(hover=False, demand_g=demand, centred=centred)

    def feed_forward(self) -> np.ndarray:
        return self.ki * self._integral + self._disturbance_trim()

    def hold(self, s: Situation) -> np.ndarray:
        return self._demand(s)[0]


# Every strategy by name: the config's and the CLI's choices (params.StrategyName) and construction.
STRATEGIES: dict[str, type[Strategy]] = {
    cls.name: cls for cls in (MovementSlicer, ContinuousPid, Predictive, Px4PrecLand, ArduPilotPrecLand)
}
if tuple(STRATEGIES) != STRATEGY_NAMES:
    raise ImportError(f"control.params.StrategyName lists {STRATEGY_NAMES}, the registry {tuple(STRATEGIES)}")


def strategy_names() -> tuple[str, ...]:
    return tuple(STRATEGIES)


def make_strategy(name: str, control: ControlParams) -> Strategy:
    try:
        cls = STRATEGIES[name]
    except KeyError:
        raise ValueError(f"unknown strategy {name!r} (known: {', '.join(strategy_names())})") from None
    return cls(control)
