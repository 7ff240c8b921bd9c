"""The approach controller (the paper's eqs. 18-20): one PID per axis on the camera centre's
position in G and on the height, for CLIMB, APPROACH and REACQUIRE."""

from __future__ import annotations

import dataclasses

import numpy as np

from autoland.control.params import PidGains
from autoland.control.pid import Pid


class ApproachController:
    """`velocity_gain` (demand per m/s of the estimate's velocity, 0: the paper's PID alone) damps
    the approach so that it arrives slowly enough to stop with the marker still in view."""

    def __init__(self, gains: PidGains, xy_output_limit: float, velocity_gain: float = 0.0,
                 speed_limit_m_s: float = 0.0, time_constant_s: float = 1.0, velocity_per_command_m_s: float = 1.0):
        xy = dataclasses.replace(gains, output_limit=xy_output_limit)
        self.x, self.y, self.z = Pid(xy), Pid(xy), Pid(gains)
        self.velocity_gain = velocity_gain
        self.xy_output_limit = xy_output_limit
        # With a speed limit: a velocity setpoint towards the target (distance / time constant, at
        # most the limit), flown by feed-forward (the model's speed per unit command) plus damping.
        self.speed_limit_m_s = speed_limit_m_s
        self.time_constant_s = time_constant_s
        self.velocity_per_command_m_s = velocity_per_command_m_s

    def reset(self) -> None:
        for pid in (self.x, self.y, self.z):
            pid.reset()

    def update(self, now_s: float, xy: np.ndarray, velocity_xy: np.ndarray, height_m: float, vz_m_s: float,
               target_xy: np.ndarray, target_z_m: float) -> tuple[np.ndarray, float]:
        """(horizontal demand in G, climb), fractions of the maxima."""
        if self.speed_limit_m_s > 0.0:
            error = np.asarray(target_xy, dtype=float) - np.asarray(xy, dtype=float)
            setpoint = error / self.time_constant_s
            speed = float(np.hypot(*setpoint))
            if speed > self.speed_limit_m_s:
                setpoint *= self.speed_limit_m_s / speed
            velocity = np.asarray(velocity_xy, dtype=float)
            demand = setpoint / self.velocity_per_command_m_s + self.velocity_gain * (setpoint - velocity)
            norm = float(np.hypot(*demand))
            if norm > self.xy_output_limit:
                demand *= self.xy_output_limit / norm
            return demand, self.z.update(target_z_m, height_m, now_s, vz_m_s)
        demand = np.array([
            self.x.update(float(target_xy[0]), float(xy[0]), now_s, float(velocity_xy[0])),
            self.y.update(float(target_xy[1]), float(xy[1]), now_s, float(velocity_xy[1])),
        ])
        if self.velocity_gain > 0.0:
            demand = np.clip(demand - self.velocity_gain * np.asarray(velocity_xy, dtype=float),
                             -self.xy_output_limit, self.xy_output_limit)
        return demand, self.z.update(target_z_m, height_m, now_s, vz_m_s)
