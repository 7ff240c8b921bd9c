"""What the autopilot knows, one tick at a time: the estimate plus what the controller learns itself.

`Perception` takes navdata and marker fixes (and hands them on to the estimator), learns the
optical flow's bias against vision (bias.py), dead-reckons from the last fix on the flow, and once
per tick builds a `Percept`: immutable, everything the states and the descent read. A strategy
sees a `Situation`, the percept as seen with or without vision (`Percept.situation`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from autoland.control.bias import VelocityBiasObserver
from autoland.control.plausibility import NavdataPlausibility
from autoland.frames import rotate_xy, wrap_angle
from autoland.types import MarkerFix, NavSample

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

FixPoint = tuple[float, float, float]  # (t_capture_s, x, y) of the camera centre in G at a fix
HeightPoint = tuple[float, float]  # (t_capture_s, ultrasound height m) of an accepted navdata sample
HEIGHT_HISTORY_S = 2.0  # the accepted ultrasound readings a percept carries (touchdown and fall evidence)


def fixes_since(fixes: tuple[FixPoint, ...], t_s: float, in_order: bool = True) -> tuple[FixPoint, ...]:
    """The fix points captured at or after `t_s`, oldest first. `in_order`: capture times never
    decreased, so they are a suffix."""
    if not in_order:
        return tuple(p for p in fixes if p[0] >= t_s)
    first = len(fixes)
    while first > 0 and fixes[first - 1][0] >= t_s:
        first -= 1
    return fixes[first:]


@dataclass(frozen=True)
class Situation:
    """What a strategy sees in one tick: the camera centre's estimate in G (the point to put over
    the marker). Pure data: strategies get the time and everything else from here."""

    now_s: float
    camera_xy_g_m: np.ndarray  # (2,) estimated now
    velocity_xy_g_m_s: np.ndarray  # (2,)
    height_m: float  # fused, eq. 23
    yaw_rad: float
    marker_seen: bool
    # The drone's own optical-flow speed (navdata): what "still" is judged on, as in the paper.
    nav_speed_m_s: float = 0.0
    flow_speed_m_s: float = 0.0  # the same minus the learnt flow bias
    # The acceptance and no-descent radii at this height (they grow with height, as vision's error).
    radius_m: float = 0.025
    hold_radius_m: float = 0.05
    # Below blind_height_m: the position is dead-reckoned from the last fix on the (biased)
    # optical flow; strategies may prefer to hold velocity only.
    blind: bool = False
    fix_age_s: float = 0.0  # since the capture of the last marker fix (video delay included)
    fixes: tuple[FixPoint, ...] = field(default=(), repr=False)  # the recent fixes, oldest first
    fixes_in_order: bool = True
    # (camera_xy, velocity_xy) the delay-aware estimator predicts for now + the strategy's
    # prediction horizon (StrategyTraits.prediction_horizon_s), None without one.
    predicted: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    # The estimator's horizontal disturbance in G (an air velocity, m/s) for the strategies to
    # cancel; None without one or with estimator.disturbance.feed_forward off.
    disturbance_g_m_s: np.ndarray | None = None

    @property
    def speed_m_s(self) -> float:
        return float(np.hypot(*self.velocity_xy_g_m_s))

    @property
    def error_m(self) -> float:
        return float(np.hypot(*self.camera_xy_g_m))

    def fixes_since(self, t_s: float) -> tuple[FixPoint, ...]:
        """(t_capture, x, y) camera positions of the fixes captured at or after `t_s`."""
        return fixes_since(self.fixes, t_s, self.fixes_in_order)


class View(NamedTuple):
    """Where the camera centre is and how it moves, as known one way (vision, or dead reckoning)."""

    camera_xy_g_m: np.ndarray | None  # None before any estimate
    velocity_xy_g_m_s: np.ndarray
    predicted: tuple[np.ndarray, np.ndarray] | None  # at now + the prediction horizon


@dataclass(frozen=True)
class Percept:
    """One tick's knowledge: immutable, built by `Perception.sense`."""

    now_s: float
    nav: NavSample | None
    estimate: Any  # the estimator's Estimate (None before navdata)
    height_m: float | None
    yaw_rad: float
    yaw_error_rad: float | None  # eq. 25
    vz_m_s: float  # the estimate's vertical speed (0 without one)
    last_fix: MarkerFix | None
    consecutive_fixes: int
    marker_lost: bool
    marker_seen: bool
    acquired: bool
    reference_point_valid: bool  # Figure 7: the marker centre's image in the valid region
    scale: float  # radii grow with height as vision's lateral error does
    nav_speed_m_s: float
    flow_speed_m_s: float
    radius_m: float
    hold_radius_m: float
    navdata_age_s: float
    below_blind_height: bool  # the marker no longer fits in the image (a fix was seen before)
    fixes: tuple[FixPoint, ...]
    fixes_in_order: bool
    sighted: View  # the estimate, its bias drift taken back while the marker is lost
    dead_reckoned: View | None  # the last fix plus the optical flow since (None without a fix)
    # The accepted ultrasound readings of the last HEIGHT_HISTORY_S, oldest first; and every
    # finite reading received, accepted or not (what a fall is judged on: plausibility.py may
    # reject the fastest part of one).
    heights: tuple[HeightPoint, ...] = ()
    received_heights: tuple[HeightPoint, ...] = ()
    navdata_rejected: int = 0  # samples dropped as impossible physics (plausibility.py), this flight
    disturbance_g_m_s: np.ndarray | None = None  # the estimate's, when fed forward (Situation)

    def heights_since(self, t_s: float) -> tuple[HeightPoint, ...]:
        return tuple(point for point in self.heights if point[0] >= t_s)

    def view(self, blind: bool) -> View:
        if blind and self.dead_reckoned is not None:
            return self.dead_reckoned
        return self.sighted

    def camera_xy(self, blind: bool) -> np.ndarray | None:
        return self.view(blind).camera_xy_g_m

    def velocity_xy(self, blind: bool) -> np.ndarray:
        return self.view(blind).velocity_xy_g_m_s

    def error_m(self, blind: bool) -> float | None:
        xy = self.camera_xy(blind)
        return None if xy is None else math.hypot(*xy.tolist())

    def situation(self, blind: bool) -> Situation:
        view = self.view(blind)
        assert view.camera_xy_g_m is not None and self.height_m is not None, "a situation needs an estimate"
        return Situation(
            now_s=self.now_s,
            camera_xy_g_m=view.camera_xy_g_m,
            velocity_xy_g_m_s=view.velocity_xy_g_m_s,
            height_m=self.height_m,
            yaw_rad=self.yaw_rad,
            marker_seen=self.marker_seen,
            nav_speed_m_s=self.nav_speed_m_s,
            flow_speed_m_s=self.flow_speed_m_s,
            radius_m=self.radius_m,
            hold_radius_m=self.hold_radius_m,
            blind=blind,
            fix_age_s=math.inf if self.last_fix is None else self.now_s - self.last_fix.t_capture_s,
            fixes=self.fixes,
            fixes_in_order=self.fixes_in_order,
            predicted=view.predicted,
            disturbance_g_m_s=self.disturbance_g_m_s,
        )


class Perception:
    """The inputs, the bias observers and the windows behind each tick's `Percept`."""

    def __init__(self, config: AutolandConfig, estimator: Any, prediction_horizon_s: float | None = None):
        control = config.control
        self.estimator = estimator
        self.phases = control.phases
        self._yaw_target_rad = control.yaw_target_rad
        self._marker_lost_s = control.failsafe.marker_lost_s
        self._prediction_horizon_s = prediction_horizon_s
        self._disturbance = config.estimator.disturbance
        self._configured_horizon_s = prediction_horizon_s
        ox, oy = np.asarray(config.camera.mount_offset_body_m, dtype=float)[:2].tolist()
        self._camera_offset_xy: tuple[float, float] = (ox, oy)
        self._image_size = (config.camera.width_px, config.camera.height_px)
        vb = control.velocity_bias
        self._bias_enabled = vb.enabled
        # The same learnt bias, of the estimate's velocity and of the raw optical flow.
        self._estimate_bias = VelocityBiasObserver(vb.window_s, vb.time_constant_s, vb.max_m_s)
        self._flow_bias = VelocityBiasObserver(vb.window_s, vb.time_constant_s, vb.max_m_s)
        self.nav: NavSample | None = None
        self.nav_count = 0
        self._nav_window: deque[tuple[float, float, float]] = deque(maxlen=1024)  # (t, vx, vy) body, 5 s at 200 Hz
        self._fix_points: deque[FixPoint] = deque(maxlen=256)  # ~8 s of fixes at 30 fps
        self._fixes_in_order = True  # capture times never decreased (no NaN): fixes_since is a suffix
        self.consecutive_fixes = 0
        self.frames = 0
        self.last_fix: MarkerFix | None = None
        self._estimate_yaw: float | None = None  # the last tick's estimated yaw
        self._vz_m_s = 0.0  # the last tick's estimated vertical speed: what the next sample is judged by
        self.plausibility = NavdataPlausibility(control.evidence)
        self._heights: deque[HeightPoint] = deque()
        self._received_heights: deque[HeightPoint] = deque()

    # ------------------------------------------------------------------ inputs

    def extend_prediction(self, extra_s: float) -> None:
        """The prediction horizon: the configured one plus `extra_s` (the identified drone's extra delay)."""
        if self._configured_horizon_s is not None:
            self._prediction_horizon_s = max(0.0, self._configured_horizon_s + extra_s)

    def on_navdata(self, sample: NavSample) -> None:
        """A sample that physics allows goes on to the estimator; one that it does not is counted."""
        point = (sample.t_capture_s, sample.height_m)
        if math.isfinite(point[0]) and math.isfinite(point[1]):
            _append_recent(self._received_heights, point)
        if not self.plausibility.accept(sample, self._vz_m_s):
            return
        self.nav = sample
        _append_recent(self._heights, point)
        self.nav_count += 1
        vx, vy, _ = sample.velocity_body_m_s
        self._nav_window.append((sample.t_capture_s, vx, vy))
        self._flow_bias.add_velocity_xy(sample.t_capture_s, *rotate_xy(vx, vy, self._yaw()))
        self.estimator.add_navdata(sample)

    def on_frame(self, fix: MarkerFix | None) -> None:
        self.frames += 1
        if fix is None:
            self.consecutive_fixes = 0
            return
        self.consecutive_fixes += 1
        self.last_fix = fix
        self.estimator.add_marker_fix(fix)
        x, y = np.asarray(fix.camera_position_g_m, dtype=float)[:2].tolist()
        t = fix.t_capture_s
        if t != t or (self._fix_points and t < self._fix_points[-1][0]):  # a NaN time breaks the suffix too
            self._fixes_in_order = False
        self._fix_points.append((t, x, y))
        self._estimate_bias.add_fix_xy(t, x, y, fix.yaw_rad)
        self._flow_bias.add_fix_xy(t, x, y, fix.yaw_rad)

    # ------------------------------------------------------------------ a tick

    def sense(self, now_s: float) -> Percept:
        """The estimate at `now_s` and everything derived from it, for this tick."""
        nav, fix, phases = self.nav, self.last_fix, self.phases
        estimate = None if nav is None else self.estimator.estimate(now_s)
        if estimate is None:
            self._estimate_yaw = None
            height = None if nav is None else nav.height_m
            vz = 0.0
        else:
            height = float(estimate.position_g_m[2])
            vz = float(estimate.velocity_g_m_s[2])
            self._vz_m_s = vz if math.isfinite(vz) else 0.0
            vx, vy = np.asarray(estimate.velocity_g_m_s, dtype=float)[:2].tolist()
            self._estimate_yaw = float(estimate.yaw_rad)
            self._estimate_bias.add_velocity_xy(now_s, vx, vy)
        yaw = self._yaw()
        marker_lost = fix is None or now_s - fix.t_recv_s > self._marker_lost_s
        marker_seen = self.consecutive_fixes > 0 and not marker_lost
        scale = max(1.0, (height or 0.0) / phases.precision_height_m) ** phases.radius_height_exponent
        nav_speed, flow_speed = self._still_speeds(yaw)
        sighted = self._sighted(now_s, estimate, yaw, marker_lost)
        dead_reckoned = None if estimate is None or fix is None else self._dead_reckoned(now_s, fix, yaw)
        return Percept(
            now_s=now_s,
            nav=nav,
            estimate=estimate,
            height_m=height,
            yaw_rad=yaw,
            yaw_error_rad=None if estimate is None else wrap_angle(self._yaw_target_rad - yaw),
            vz_m_s=vz,
            last_fix=fix,
            consecutive_fixes=self.consecutive_fixes,
            marker_lost=marker_lost,
            marker_seen=marker_seen,
            acquired=self.consecutive_fixes >= phases.acquire_fixes and not marker_lost,
            reference_point_valid=marker_seen and fix is not None and self._in_valid_region(fix),
            scale=scale,
            nav_speed_m_s=nav_speed,
            flow_speed_m_s=flow_speed,
            radius_m=phases.centre_radius_m * scale,
            hold_radius_m=phases.descent_hold_radius_m * scale,
            navdata_age_s=math.inf if nav is None else now_s - nav.t_recv_s,
            below_blind_height=height is not None and fix is not None and height <= phases.blind_height_m,
            fixes=tuple(self._fix_points),
            fixes_in_order=self._fixes_in_order,
            sighted=sighted,
            dead_reckoned=dead_reckoned,
            heights=tuple(self._heights),
            received_heights=tuple(self._received_heights),
            navdata_rejected=self.plausibility.counts.rejected,
            disturbance_g_m_s=self._fed_forward_disturbance(estimate),
        )

    def _fed_forward_disturbance(self, estimate: Any) -> np.ndarray | None:
        """The estimate's disturbance times the feed-forward gain (None when not fed forward)."""
        disturbance = getattr(estimate, "disturbance_g_m_s", None)
        if disturbance is None or not self._disturbance.feed_forward:
            return None
        return self._disturbance.feed_forward_gain * disturbance

    # ------------------------------------------------------------- knowledge

    def _yaw(self) -> float:
        if self._estimate_yaw is not None:
            return self._estimate_yaw
        return 0.0 if self.nav is None else self.nav.yaw_rad

    def _bias_xy(self, observer: VelocityBiasObserver, yaw_rad: float) -> tuple[float, float]:
        return observer.bias_g_xy(yaw_rad) if self._bias_enabled else (0.0, 0.0)

    def _camera_xy(self, estimate: Any) -> tuple[float, float]:
        """The camera centre in G: the body position plus the mounting offset turned by the yaw."""
        px, py = np.asarray(estimate.position_g_m, dtype=float)[:2].tolist()
        ox, oy = rotate_xy(*self._camera_offset_xy, float(estimate.yaw_rad))
        return px + ox, py + oy

    def _velocity_xy(self, estimate: Any, yaw_rad: float) -> np.ndarray:
        vx, vy = np.asarray(estimate.velocity_g_m_s, dtype=float)[:2].tolist()
        bx, by = self._bias_xy(self._estimate_bias, yaw_rad)
        return np.array((vx - bx, vy - by))

    def _sighted(self, now_s: float, estimate: Any, yaw: float, marker_lost: bool) -> View:
        if estimate is None:
            return View(None, np.zeros(2), None)
        x, y = self._camera_xy(estimate)
        if self.last_fix is not None and marker_lost:
            # Without vision the filter dead-reckons on its biased velocity: take the drift back.
            unseen_s = max(0.0, now_s - self.last_fix.t_recv_s)
            bx, by = self._bias_xy(self._estimate_bias, yaw)
            x, y = x - bx * unseen_s, y - by * unseen_s
        predicted = None
        if self._prediction_horizon_s is not None:
            t_s = now_s + self._prediction_horizon_s
            ahead = self.estimator.predict(t_s)
            # The estimator extrapolated on its biased velocity: take the bias's share back.
            bias = np.array(self._bias_xy(self._estimate_bias, yaw))
            predicted = (np.array(self._camera_xy(ahead)) - bias * (t_s - now_s), self._velocity_xy(ahead, yaw))
        return View(np.array((x, y)), self._velocity_xy(estimate, yaw), predicted)

    def _dead_reckoned(self, now_s: float, fix: MarkerFix, yaw: float) -> View:
        """The last fix's camera position plus the optical flow integrated since its capture.

        Used below blind_height_m: the flow (a few cm/s of bias) drifts less over the last second
        than a filter velocity learnt from jittery vision."""
        x, y = np.asarray(fix.camera_position_g_m, dtype=float)[:2].tolist()
        bx, by = self._bias_xy(self._flow_bias, yaw)
        previous = fix.t_capture_s
        for t, vx, vy in self._nav_window:
            if t <= fix.t_capture_s:
                continue
            dt = t - previous
            gx, gy = rotate_xy(vx, vy, yaw)
            x += (gx - bx) * dt
            y += (gy - by) * dt
            previous = t
        xy = np.array((x, y))
        # The latest optical flow in G minus its learnt bias (averaging it over 0.2 s was
        # measured: no gain, docs/control.md).
        if self.nav is None:
            velocity = np.zeros(2)
        else:
            fx, fy = rotate_xy(*self.nav.velocity_body_m_s[:2], yaw)
            velocity = np.array((fx - bx, fy - by))
        predicted = None
        if self._prediction_horizon_s is not None:
            t_s = now_s + self._prediction_horizon_s
            predicted = (xy + velocity * (t_s - now_s), velocity)
        return View(xy, velocity, predicted)

    def _in_valid_region(self, fix: MarkerFix) -> bool:
        u, v = fix.center_px
        width, height = self._image_size
        fx, fy = self.phases.valid_region_fraction
        return abs(u - width / 2) <= fx * width / 2 and abs(v - height / 2) <= fy * height / 2

    def _still_speeds(self, yaw: float) -> tuple[float, float]:
        """The drone's own optical-flow speed averaged over `still_window_s`, raw and minus the
        learnt flow bias: "still" is judged on it (paper, section 5.2: "the drone waits until the
        speed is declined to almost zero"). The own hover zeroes the biased flow, so its "still"
        is the raw flow's; a hold of our own zeroes the true velocity."""
        if not self._nav_window:
            return 0.0, 0.0
        since = self._nav_window[-1][0] - self.phases.still_window_s
        recent = []
        for sample in reversed(self._nav_window):  # capture times increase along the window
            if not sample[0] >= since:  # a NaN time ends the window too
                break
            recent.append(sample)
        sx = sy = 0.0
        for _, vx, vy in reversed(recent):  # oldest first, as np.mean(axis=0) adds them
            sx, sy = sx + vx, sy + vy
        mx, my = sx / len(recent), sy / len(recent)
        # The bias turned into the body frame.
        b0, b1 = rotate_xy(*self._bias_xy(self._flow_bias, yaw), -yaw)
        return math.hypot(mx, my), math.hypot(mx - b0, my - b1)


def _append_recent(heights: deque[HeightPoint], point: HeightPoint) -> None:
    """Append, dropping the readings older than HEIGHT_HISTORY_S before it."""
    heights.append(point)
    while heights and not heights[0][0] >= point[0] - HEIGHT_HISTORY_S:
        heights.popleft()


class CommandedVelocityObserver:
    """The estimate's velocity low-passed, for a strategy that damps and extrapolates on it.

    With `velocity_model` (K m/s per unit command, tau_v s), the identified response to the
    strategy's own commands (v' = (K u - v) / tau_v after the command delay, tum_ardrone's c1, c2)
    carries the filtered velocity through what was commanded, so the low-pass lags only the noise
    and the draught; the draught (any steady push) is a slow disturbance state, so the observer
    is not biased by it. Updated when the strategy asks, with the demands it reports sending."""

    def __init__(self, time_constant_s: float, command_delay_s: float, velocity_model: tuple[float, ...],
                 disturbance_time_constant_s: float):
        self.time_constant_s = time_constant_s
        self.command_delay_s = command_delay_s
        self.velocity_model = velocity_model
        self.disturbance_time_constant_s = disturbance_time_constant_s
        self.reset()

    def reset(self) -> None:
        self.velocity: np.ndarray | None = None  # the filtered velocity, m/s
        self._t_s: float | None = None
        self._demands: deque[tuple[float, np.ndarray]] = deque(maxlen=64)  # (t, demand sent), ~2 s
        self.disturbance = np.zeros(2)  # m/s: the draught

    def command_sent(self, t_s: float, demand_g: np.ndarray) -> None:
        self._demands.append((t_s, demand_g))

    def update(self, now_s: float, velocity: np.ndarray) -> np.ndarray:
        """The filtered velocity at `now_s`, given the estimate's."""
        tau = self.time_constant_s
        if self.velocity is None or self._t_s is None:
            self.velocity = np.asarray(velocity, dtype=float).copy()
        else:
            dt = min(0.1, max(0.0, now_s - self._t_s))
            if self.velocity_model:
                applied = np.zeros(2)
                for t, demand in self._demands:
                    if t <= now_s - self.command_delay_s:
                        applied = demand
                gain, time_constant = self.velocity_model
                innovation = velocity - self.velocity
                response = (gain * applied + self.disturbance - self.velocity) / time_constant
                self.velocity = self.velocity + dt * (response + innovation / tau)
                if self.disturbance_time_constant_s > 0:
                    self.disturbance = self.disturbance + innovation * dt / self.disturbance_time_constant_s
            else:
                self.velocity = self.velocity + (velocity - self.velocity) * (1.0 - np.exp(-dt / tau))
        self._t_s = now_s
        return self.velocity
