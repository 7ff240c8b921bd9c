"""The slowly varying bias of a velocity source, learnt against vision. Pure (times passed in).

The AR.Drone's optical-flow velocity carries a bias of a few cm/s (sheet, section 3; simulated
per flight), and a filter fusing it (the paper's eq. 7 has no bias state) inherits it. For a
controller that damps on velocity, kd * bias is a steady push: the drone parks kd * bias / kp
off the marker, and below the blind height dead reckoning walks off at the bias.

While the marker is seen, vision positions (millimetre-precise near the marker) give the true
velocity over a short window; the difference to the source's mean over the same interval is the
bias, smoothed with a time constant. It is kept in the body frame: the bias is the sensor's, and
the drone turns by up to 90 degrees while aligning.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from autoland.frames import rot_z

_rotation_xy_cache: tuple = (None, None)  # (yaw key, rot_z(yaw)[:2, :2]), replaced whole


def rotation_xy(yaw_rad: float) -> np.ndarray:
    """rot_z(yaw)[:2, :2], the same view of the same 3x3 array, built once per yaw (the two
    observers and the autopilot ask at the same yaw several times a step). Keyed by the float's
    bits (-0.0 is not 0.0: its sine's sign reaches the products); read-only, shared. The cache is
    one tuple swapped in a single assignment, so two autopilots in two threads never pair a key
    with another yaw's matrix."""
    global _rotation_xy_cache
    key = (yaw_rad, math.copysign(1.0, yaw_rad))
    cached_key, rotation = _rotation_xy_cache
    if cached_key != key:
        rotation = rot_z(yaw_rad)[:2, :2]
        rotation.flags.writeable = False
        _rotation_xy_cache = (key, rotation)
    return rotation


class VelocityBiasObserver:
    def __init__(self, window_s: float, time_constant_s: float, max_bias_m_s: float):
        self.window_s = window_s
        self.time_constant_s = time_constant_s
        self.max_bias_m_s = max_bias_m_s
        self._samples: deque[tuple[float, float, float]] = deque(maxlen=2048)  # (t, vx_G, vy_G)
        self._fixes: deque[tuple[float, float, float]] = deque(maxlen=256)  # (t, x_G, y_G)
        self._bias_body = np.zeros(2)
        self._last_update_t: float | None = None
        self._bias_g_cache: tuple[tuple[float, int], np.ndarray] | None = None  # ((yaw, updates), bias_g)
        self.updates = 0

    def add_velocity(self, t_s: float, velocity_g_xy: np.ndarray) -> None:
        self._samples.append((t_s, float(velocity_g_xy[0]), float(velocity_g_xy[1])))

    def add_fix(self, t_s: float, xy_g: np.ndarray, yaw_rad: float) -> None:
        """A vision position; once one lies a window earlier, update the bias."""
        fixes, samples = self._fixes, self._samples
        fixes.append((t_s, float(xy_g[0]), float(xy_g[1])))
        # Fix times increase: a fix older than 1.5 windows is never a start again, and a sample
        # older than the oldest remaining fix is never inside a window again (keeps this O(window)).
        while len(fixes) > 1 and t_s - fixes[0][0] > self.window_s * 1.5:
            fixes.popleft()
        while samples and samples[0][0] < fixes[0][0]:
            samples.popleft()
        start = None
        for fix in fixes:
            if t_s - fix[0] <= self.window_s * 1.5 and t_s - fix[0] >= self.window_s * 0.8:
                start = fix
                break
        if start is None:
            return
        t0, x0, y0 = start
        n, sx, sy = 0, 0.0, 0.0
        for t, vx, vy in samples:  # summed in order on floats, as np.mean(axis=0) adds the rows
            if t0 <= t <= t_s:
                n, sx, sy = n + 1, sx + vx, sy + vy
        if n < 3:
            return
        # On floats, the same operations as the numpy 2-vectors they replace (building those was
        # a third of the observer's time): source - vision, then rot_z(yaw)[:2, :2].T @ it, which
        # numpy computes as a dot product per row from +0.0, each product rounded, added in order
        # (bit for bit, signed zeros included, on 300 000 random cases).
        dt = t_s - t0
        d0 = sx / n - (float(xy_g[0]) - x0) / dt
        d1 = sy / n - (float(xy_g[1]) - y0) / dt
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        m0, m1 = 0.0 + c * d0 + s * d1, 0.0 + -s * d0 + c * d1
        since = dt if self._last_update_t is None else max(0.0, t_s - self._last_update_t)
        gain = 1.0 - math.exp(-since / self.time_constant_s)
        b0, b1 = self._bias_body.tolist()
        b0, b1 = b0 + gain * (m0 - b0), b1 + gain * (m1 - b1)
        # np.hypot only when the clamp may apply: hypot <= |b0| + |b1|, rounding far below 1 %.
        if abs(b0) + abs(b1) > 0.99 * self.max_bias_m_s and (norm := float(np.hypot(b0, b1))) > self.max_bias_m_s:
            scale = self.max_bias_m_s / norm
            b0, b1 = b0 * scale, b1 * scale
        self._bias_body = np.array([b0, b1])
        self._last_update_t = t_s
        self.updates += 1

    def bias_g(self, yaw_rad: float) -> np.ndarray:
        """The bias to subtract from the source's velocity, in frame G at this yaw."""
        key = (yaw_rad, self.updates)  # asked several times per step at the same yaw
        if self._bias_g_cache is None or self._bias_g_cache[0] != key:
            self._bias_g_cache = (key, rotation_xy(yaw_rad) @ self._bias_body)
        return self._bias_g_cache[1].copy()
