"""The paper's PID (eqs. 18-21, 26, 28): derivative on the measurement, clamped output, anti-windup.

    u = Kp e - Kd d(measurement)/dt + Ki integral(e dt),   e = setpoint - measurement

The derivative acts on the measurement, not the error, so a setpoint change gives no kick (the
paper: "the error may not be differentiable"). When the caller has the measurement's rate (the
estimator's velocity) it passes it in instead of a finite difference. The integral's contribution
is clamped to `integral_limit` and frozen while the output saturates in the error's direction.
Time is passed in.
"""

from __future__ import annotations

import math

from autoland.control.params import PidGains
from autoland.frames import wrap_angle


class Pid:
    def __init__(self, gains: PidGains, *, angle: bool = False):
        self.gains = gains
        self.angle = angle  # errors and differences wrap to [-pi, pi)
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0  # of the error, seconds x units
        self._last_t_s: float | None = None
        self._last_measurement: float | None = None
        self.last_output = 0.0
        self.saturated = False

    def _difference(self, value: float) -> float:
        return wrap_angle(value) if self.angle else value

    def update(self, setpoint: float, measurement: float, t_s: float, measurement_rate: float | None = None) -> float:
        g = self.gains
        error = self._difference(setpoint - measurement)
        dt = 0.0 if self._last_t_s is None else max(0.0, t_s - self._last_t_s)
        if measurement_rate is None:
            if self._last_measurement is None or dt <= 0.0:
                measurement_rate = 0.0
            else:
                measurement_rate = self._difference(measurement - self._last_measurement) / dt
        proportional = g.kp * error
        derivative = -g.kd * measurement_rate
        integral_term = g.ki * self._integral
        unclamped = proportional + derivative + integral_term
        # Anti-windup: integrate only if that does not push a saturated output further out.
        pushing_out = abs(unclamped) >= g.output_limit and math.copysign(1.0, error) == math.copysign(1.0, unclamped)
        if dt > 0.0 and g.ki > 0.0 and not pushing_out:
            self._integral += error * dt
            bound = g.integral_limit / g.ki
            self._integral = min(bound, max(-bound, self._integral))
            integral_term = g.ki * self._integral
        output = proportional + derivative + integral_term
        self.saturated = abs(output) > g.output_limit
        output = min(g.output_limit, max(-g.output_limit, output))
        self._last_t_s = t_s
        self._last_measurement = measurement
        self.last_output = output
        return output
