"""Predictive's gains on the identified drone, and the margins its horizontal loop keeps.

Pure: numbers in, numbers out. The autopilot (`Autopilot._adapt`: command scale, extra delay) and
the predictive strategy (`Predictive.adapt`: gain factor) take the schedule from here;
docs/control.md ("Margins") and scripts/loop_margins.py take the margins.

The loop model (per axis of G, linear, docs/control.md):

    L(s) = (kp + kd s) · b · e^(−s Δ) / (s (τ_v s + 1))

with b the drone's velocity per unit demand in m/s (3.73 on the nominal drone: K sin 12°), τ_v its
velocity time constant, Δ the delay the prediction leaves uncovered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def command_scale(nominal_tilt_gain_rad: float, identified_tilt_gain_rad: float,
                  scale_range: tuple[float, float]) -> float:
    """Horizontal demand → PCMD: nominal / identified tilt gain, clipped to `scale_range`, so a unit
    of demand tilts the drone as it tilted the nominal one."""
    low, high = scale_range
    return min(high, max(low, nominal_tilt_gain_rad / identified_tilt_gain_rad))


def extra_loop_delay_s(dead_time_s: float, tilt_time_constant_s: float, command_delay_s: float,
                       nominal_tilt_time_constant_s: float, max_extra_delay_s: float) -> float:
    """The identified delay beyond the configured one: dead time + tilt lag − (configured command
    delay + nominal tilt lag), clipped to [−command delay, max_extra_delay_s]."""
    extra = dead_time_s - command_delay_s + tilt_time_constant_s - nominal_tilt_time_constant_s
    return min(max_extra_delay_s, max(-command_delay_s, extra))


def gain_factor(extra_delay_s: float, nominal_delay_s: float, floor: float, schedule: bool = True) -> float:
    """f = nominal / (nominal + extra), within [floor, 1] (1 without scheduling): the crossover
    falls with f when kd × f and kp × f² (docs/control.md)."""
    if not schedule:
        return 1.0
    return min(1.0, max(floor, nominal_delay_s / max(1e-3, nominal_delay_s + extra_delay_s)))


@dataclass(frozen=True)
class LoopMargins:
    crossover_rad_s: float  # where |L| = 1
    phase_margin_deg: float  # 180° + arg L there (<= 0: unstable)
    gain_margin_db: float  # −20 log10 |L| where arg L = −180° (inf: never)

    @property
    def stable(self) -> bool:
        return self.phase_margin_deg > 0.0 and self.gain_margin_db > 0.0


def pd_loop_margins(kp: float, kd: float, plant_gain_m_s: float, velocity_time_constant_s: float,
                    uncovered_delay_s: float, points: int = 100_000) -> LoopMargins:
    """The margins of L(s) above, on a logarithmic grid from 0.001 to 10^5 rad/s refined between
    its two nearest points (linear interpolation: far below the table's rounding)."""
    w = np.logspace(-3.0, 5.0, points)
    s = 1j * w
    loop = (kp + kd * s) * plant_gain_m_s * np.exp(-s * uncovered_delay_s) / (s * (velocity_time_constant_s * s + 1))
    magnitude = np.abs(loop)
    # arg L: −90° (integrator) − atan(τ_v w) + atan(kd w / kp) − w Δ, continuous in w.
    phase = -math.pi / 2 - np.arctan(velocity_time_constant_s * w) + np.arctan2(kd * w, kp) - w * uncovered_delay_s
    below = np.flatnonzero(magnitude < 1.0)
    if below.size == 0 or below[0] == 0:
        raise ValueError(f"|L| does not cross 1 between 0.001 and 10^5 rad/s (kp {kp}, kd {kd}, b {plant_gain_m_s})")
    i = int(below[0])
    t = (1.0 - magnitude[i - 1]) / (magnitude[i] - magnitude[i - 1])
    crossover = float(w[i - 1] + t * (w[i] - w[i - 1]))
    phase_at_crossover = float(phase[i - 1] + t * (phase[i] - phase[i - 1]))
    past = np.flatnonzero(phase < -math.pi)
    if past.size == 0:
        gain_margin = math.inf
    else:
        j = int(past[0])
        t = (-math.pi - phase[j - 1]) / (phase[j] - phase[j - 1])
        magnitude_there = float(magnitude[j - 1] + t * (magnitude[j] - magnitude[j - 1]))
        gain_margin = -20.0 * math.log10(magnitude_there)
    return LoopMargins(crossover, math.degrees(math.pi + phase_at_crossover), gain_margin)
