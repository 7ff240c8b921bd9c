"""The slowly varying bias of a velocity source (the optical flow, the filter fusing it), learnt
against vision. Pure (times passed in).

While the marker is seen, vision positions over a short window give the true velocity; the
difference to the source's mean over the same interval is the bias, smoothed with a time
constant. It is kept in the body frame (the bias is the sensor's; the drone turns while aligning).
A damping controller would otherwise park kd * bias / kp off the marker, and dead reckoning below
the blind height walk off at the bias.
"""

from __future__ import annotations

import math
from collections import deque

from autoland.frames import rotate_xy


class VelocityBiasObserver:
    def __init__(self, window_s: float, time_constant_s: float, max_bias_m_s: float):
        self.window_s = window_s
        self.time_constant_s = time_constant_s
        self.max_bias_m_s = max_bias_m_s
        # (t, vx_G, vy_G, and the sums of vx_G, vy_G over every sample appended before this one):
        # a window's sum is the difference of two running sums (rounding ~1e-16 of the running
        # sum, not the window's own sum in order) while the sample times increase.
        self._samples: deque[tuple[float, float, float, float, float]] = deque(maxlen=2048)
        self._samples_in_order = True  # times never decreased, all finite (else: the windows are summed by a scan)
        self._fixes: deque[tuple[float, float, float]] = deque(maxlen=256)  # (t, x_G, y_G)
        self._bias = (0.0, 0.0)  # body frame
        self._last_update_t: float | None = None
        self.updates = 0

    def add_velocity_xy(self, t_s: float, vx: float, vy: float) -> None:
        samples = self._samples
        if not (math.isfinite(t_s) and math.isfinite(vx) and math.isfinite(vy)):
            # A NaN or inf would spoil every later running sum (a scan only sums it while it is
            # inside the window) and the contiguous run: scan from now on.
            self._samples_in_order = False
        if samples:
            t, px, py, sx, sy = samples[-1]
            if t_s < t:
                self._samples_in_order = False
            samples.append((t_s, vx, vy, sx + px, sy + py))
        else:
            samples.append((t_s, vx, vy, 0.0, 0.0))

    def add_fix_xy(self, t_s: float, x: float, y: float, yaw_rad: float) -> None:
        """A vision position in G; once one lies a window earlier, update the bias."""
        fixes, samples = self._fixes, self._samples
        fixes.append((t_s, x, y))
        # Fix times increase: a fix older than 1.5 windows is never a start again, and a sample
        # older than the oldest remaining fix is never inside a window again (keeps this O(window)).
        longest, shortest = self.window_s * 1.5, self.window_s * 0.8
        while len(fixes) > 1 and t_s - fixes[0][0] > longest:
            fixes.popleft()
        while samples and samples[0][0] < fixes[0][0]:
            samples.popleft()
        start = None
        for fix in fixes:
            if t_s - fix[0] <= longest and t_s - fix[0] >= shortest:
                start = fix
                break
        if start is None:
            return
        t0, x0, y0 = start
        if self._samples_in_order:  # the samples in [t0, t_s]: one contiguous run
            first, end = 0, len(samples)
            while first < end and samples[first][0] < t0:
                first += 1
            while end > first and samples[end - 1][0] > t_s:
                end -= 1
            n = end - first
            if n < 3:
                return
            _, vx, vy, sx, sy = samples[end - 1]
            _, _, _, bx, by = samples[first]
            sx, sy = (sx + vx) - bx, (sy + vy) - by
        else:
            n, sx, sy = 0, 0.0, 0.0
            for t, vx, vy, _, _ in samples:
                if t0 <= t <= t_s:
                    n, sx, sy = n + 1, sx + vx, sy + vy
            if n < 3:
                return
        # source - vision, turned into the body frame.
        dt = t_s - t0
        d0 = sx / n - (x - x0) / dt
        d1 = sy / n - (y - y0) / dt
        m0, m1 = rotate_xy(d0, d1, -yaw_rad)
        since = dt if self._last_update_t is None else max(0.0, t_s - self._last_update_t)
        gain = 1.0 - math.exp(-since / self.time_constant_s)
        b0, b1 = self._bias
        b0, b1 = b0 + gain * (m0 - b0), b1 + gain * (m1 - b1)
        # The norm only when the clamp may apply: hypot <= |b0| + |b1|, rounding far below 1 %.
        if abs(b0) + abs(b1) > 0.99 * self.max_bias_m_s and (norm := math.hypot(b0, b1)) > self.max_bias_m_s:
            scale = self.max_bias_m_s / norm
            b0, b1 = b0 * scale, b1 * scale
        self._bias = (b0, b1)
        self._last_update_t = t_s
        self.updates += 1

    def bias_g_xy(self, yaw_rad: float) -> tuple[float, float]:
        """The bias to subtract from the source's velocity, in frame G at this yaw: rot_z(yaw) b."""
        return rotate_xy(*self._bias, yaw_rad)
