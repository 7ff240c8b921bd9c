"""The operator's flight envelope (config `control.limits`): altitude ceiling, distance from the
takeoff point, flight time, battery floor and link quality, checked on every control step.

Pure: navdata samples and processed frames come in with their own times, `check(now_s, ...)` is
given the time. A breach is a `Breach` naming the limit; the autopilot lands where it is with
the result "limit" (docs/control.md, failure table).

The distance from the takeoff point is the optical-flow odometry of the navdata alone (the body
velocity turned into the takeoff frame by the drone's heading, integrated while airborne): it does
not jump when vision first sees the marker and the estimate re-snaps to it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from autoland.config import NON_NEGATIVE, POSITIVE
from autoland.types import NavSample

_MAX_ODOMETRY_GAP_S = 0.5  # a longer gap between samples is not integrated (link lost: its own failsafe)


@dataclass(frozen=True)
class LimitsParams:
    """Every limit of the envelope; a limit of 0 is off (sources in config/default.yaml)."""

    enabled: bool
    max_height_m: float = field(metadata={**NON_NEGATIVE, "max": 100})  # altitude ceiling (fused height)
    max_distance_m: float = field(metadata={**NON_NEGATIVE, "max": 1000})  # from the takeoff point, horizontal
    max_flight_s: float = field(metadata={**NON_NEGATIVE, "max": 3600})  # since the takeoff was ordered
    min_battery_pct: float = field(metadata={"min": 0, "max": 100})  # battery floor (even while descending)
    min_navdata_hz: float = field(metadata={**NON_NEGATIVE, "max": 1000})  # link quality: navdata rate ...
    min_video_fps: float = field(metadata={**NON_NEGATIVE, "max": 1000})  # ... and processed frames per second
    link_window_s: float = field(metadata={**POSITIVE, "max": 60})  # the rates are averaged over this window


@dataclass(frozen=True)
class Breach:
    limit: str  # the config key breached, e.g. "max_height_m"
    reason: str  # one line: the value against the limit

    def __str__(self) -> str:
        return f"limit {self.limit}: {self.reason}"


class FlightLimits:
    """The envelope's state over one flight: odometry from the takeoff point and the input rates."""

    def __init__(self, params: LimitsParams):
        self.params = params
        self.breach: Breach | None = None  # the first breach of the flight
        self.distance_xy_m = (0.0, 0.0)  # takeoff frame: x along the heading read at takeoff
        self._last_nav: NavSample | None = None
        self._nav_times: deque[float] = deque(maxlen=4096)
        self._frame_times: deque[float] = deque(maxlen=4096)
        self._first_nav_s: float | None = None
        self._first_frame_s: float | None = None

    @property
    def distance_m(self) -> float:
        return math.hypot(*self.distance_xy_m)

    def on_navdata(self, sample: NavSample) -> None:
        self._nav_times.append(sample.t_capture_s)
        if self._first_nav_s is None:
            self._first_nav_s = sample.t_capture_s
        last, self._last_nav = self._last_nav, sample
        if last is None or not (sample.airborne and last.airborne):
            return
        dt = sample.t_capture_s - last.t_capture_s
        if not 0.0 < dt <= _MAX_ODOMETRY_GAP_S:
            return
        vx, vy = sample.velocity_body_m_s[0], sample.velocity_body_m_s[1]
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(sample.yaw_rad)):
            return
        c, s = math.cos(sample.yaw_rad), math.sin(sample.yaw_rad)
        x, y = self.distance_xy_m
        self.distance_xy_m = (x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt)

    def on_frame(self, t_capture_s: float) -> None:
        self._frame_times.append(t_capture_s)
        if self._first_frame_s is None:
            self._first_frame_s = t_capture_s

    @staticmethod
    def _rate(times: deque[float], now_s: float, window_s: float) -> float:
        newest = times[-1] if times else None
        if newest is None:
            return 0.0
        # Capture times lag the clock by the input's delay: count the window ending at the newest.
        end = max(newest, now_s - window_s)
        return sum(1 for t in times if end - window_s < t <= end) / window_s

    def check(self, now_s: float, *, takeoff_s: float | None, height_m: float | None,
              battery_pct: float | None) -> Breach | None:
        """The first limit breached now (None: within the envelope). `takeoff_s`: when the flight
        began (the takeoff order, or the start of an already airborne flight)."""
        p = self.params
        if not p.enabled or self.breach is not None:
            return None
        breach = None
        if p.max_height_m > 0 and height_m is not None and height_m > p.max_height_m:
            breach = Breach("max_height_m", f"height {height_m:.2f} m above the {p.max_height_m:g} m ceiling")
        elif p.max_distance_m > 0 and self.distance_m > p.max_distance_m:
            breach = Breach("max_distance_m",
                            f"{self.distance_m:.2f} m from the takeoff point, beyond {p.max_distance_m:g} m")
        elif p.max_flight_s > 0 and takeoff_s is not None and now_s - takeoff_s > p.max_flight_s:
            breach = Breach("max_flight_s", f"flying {now_s - takeoff_s:.1f} s, longer than {p.max_flight_s:g} s")
        elif p.min_battery_pct > 0 and battery_pct is not None and battery_pct < p.min_battery_pct:
            breach = Breach("min_battery_pct", f"battery {battery_pct:.0f} % below the {p.min_battery_pct:g} % floor")
        elif takeoff_s is not None:
            # A rate counts once its window is full: from the takeoff, or from the input's first
            # arrival if later (a stream starts at its first key frame). An input never received
            # is not rated (the preflight refuses a flight without navdata and video).
            for limit, minimum, times, first, what in (
                ("min_navdata_hz", p.min_navdata_hz, self._nav_times, self._first_nav_s, "navdata {:.1f} Hz"),
                ("min_video_fps", p.min_video_fps, self._frame_times, self._first_frame_s, "video {:.1f} fps"),
            ):
                if minimum <= 0 or first is None or now_s - max(takeoff_s, first) < p.link_window_s:
                    continue
                rate = self._rate(times, now_s, p.link_window_s)
                if rate < minimum:
                    unit = what.rsplit(" ", 1)[1]
                    breach = Breach(limit, f"{what.format(rate)} below {minimum:g} {unit}")
                    break
        self.breach = breach
        return breach
