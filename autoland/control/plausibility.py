"""Navdata as physics allows it: a sample whose height, attitude or velocity moved from the last
accepted one by more than the drone can move in the time between them is rejected before it
reaches the estimator, and counted.

One glitching ultrasound reading (5 cm while the drone is at 1.3 m) or one forged datagram is
dropped. The allowed change grows with the time since the last accepted sample (free fall for
the height, the fastest turn for the attitude), so a new level that stays (a step of the floor
under the drone, a yaw reset) is believed once that much time has passed, and navdata coming
back after a link loss is taken as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autoland.control.params import EvidenceParams
from autoland.frames import wrap_angle
from autoland.types import NavSample

MIN_PERIOD_S = 0.005  # the firmware's fastest navdata (200 Hz): jitter never shrinks the allowance below it


@dataclass
class PlausibilityCounts:
    accepted: int = 0
    rejected: int = 0
    last_reason: str = ""


class NavdataPlausibility:
    def __init__(self, params: EvidenceParams):
        self.params = params
        self.counts = PlausibilityCounts()
        self._last: NavSample | None = None  # the last accepted sample

    def accept(self, sample: NavSample, vz_m_s: float = 0.0) -> bool:
        """Whether `sample` is physics; `vz_m_s` is the estimated vertical speed (up) now."""
        reason = self.implausible(sample, self._last, vz_m_s)
        if reason is not None:
            self.counts.rejected += 1
            self.counts.last_reason = reason
            return False
        self.counts.accepted += 1
        self._last = sample
        return True

    def implausible(self, sample: NavSample, reference: NavSample | None, vz_m_s: float = 0.0) -> str | None:
        """Why `sample` cannot follow `reference` (None: it can)."""
        if not_finite(sample):
            return "a non-finite field"
        if reference is None:
            return None
        e = self.params
        dt = max(MIN_PERIOD_S, sample.t_capture_s - reference.t_capture_s)
        if not dt < math.inf:
            return None
        # The change beyond noise and what the estimated vertical speed and free fall explain.
        change_m = sample.height_m - reference.height_m
        allowed_m = e.height_noise_m + abs(vz_m_s) * dt + 0.5 * e.max_vertical_accel_m_s2 * dt * dt
        if abs(change_m) > allowed_m:
            return f"height {reference.height_m:.2f} -> {sample.height_m:.2f} m in {dt:.3f} s"
        attitude_limit = e.attitude_noise_rad + e.max_attitude_rate_rad_s * dt
        for name, before, after in (("roll", reference.roll_rad, sample.roll_rad),
                                    ("pitch", reference.pitch_rad, sample.pitch_rad),
                                    ("yaw", reference.yaw_rad, sample.yaw_rad)):
            if abs(wrap_angle(after - before)) > attitude_limit:
                return f"{name} {before:.2f} -> {after:.2f} rad in {dt:.3f} s"
        velocity_limit = e.velocity_noise_m_s + e.max_accel_m_s2 * dt
        for axis, before, after in zip("xyz", reference.velocity_body_m_s, sample.velocity_body_m_s, strict=True):
            if abs(after - before) > velocity_limit:
                return f"v{axis} {before:.2f} -> {after:.2f} m/s in {dt:.3f} s"
        return None


def not_finite(sample: NavSample) -> bool:
    values = (sample.t_capture_s, sample.height_m, sample.roll_rad, sample.pitch_rad, sample.yaw_rad,
              *sample.velocity_body_m_s)
    return not all(math.isfinite(v) for v in values)
