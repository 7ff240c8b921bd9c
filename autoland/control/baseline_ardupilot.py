"""Baseline `ardupilot`: ArduCopter's LAND mode with precision landing, re-implemented as a strategy.

ArduCopter (mode.cpp land_run_horizontal_control / land_run_vertical_control, AC_PrecLand):
- horizontally, while the target is acquired (a measurement within 2 s), the position
  controller tracks it continuously; without one it holds position;
- vertically it descends at LAND_SPEED, not at all while the target is farther than
  PLD_XY_DIST_MAX, and between 35 cm and 2 m (rangefinder) at half LAND_SPEED reduced by the
  horizontal error: -max(0.1 m/s, 0.25 m/s - error x 0.25 / 0.15) (precland slow-down);
- a target lost for PLD_TIMEOUT above PLD_ALT_MIN makes it retry (PLND_STRICT 1), which maps onto
  our HOLD / REACQUIRE failsafe; below PLD_ALT_MIN it keeps landing;
- no yaw alignment (the stable releases; ArduPilot master has since added PLND_YAW_* options).
There is no separate centring phase: LAND descends from the start, so `centre` hands over to
DESCEND at once. The position controller is PSC_POSXY_P -> PSC_VELXY_P (P-P core, its I and D left
out), as a tilt fraction of the AR.Drone's maximum.
"""

from __future__ import annotations

import numpy as np

from autoland.control.baseline import FirmwareBaseline, position_control, tilt_demand
from autoland.control.baseline_params import ArduPilotParams
from autoland.control.params import ControlParams
from autoland.control.perception import Situation
from autoland.control.strategy import Descent, Horizontal


class ArduPilotPrecLand(FirmwareBaseline):
    """AC_PrecLand::target_acquired() is `target_valid`: a measurement within LANDING_TARGET_TIMEOUT_MS."""

    name = "ardupilot"

    def __init__(self, control: ControlParams):
        if control.ardupilot is None:
            raise ValueError("control.ardupilot: missing (the ardupilot strategy's parameters)")
        self.p: ArduPilotParams = control.ardupilot
        super().__init__(control, self.p.target_timeout_s)

    def reset(self, now_s: float) -> None:
        self._lost_since: float | None = None

    def track(self, s: Situation) -> np.ndarray:
        p = self.p
        if self.target_valid(s):
            return position_control(-s.camera_xy_g_m, s.velocity_xy_g_m_s, p.pos_p, p.vel_p, p.vel_max_m_s, p.drone)
        return tilt_demand(-p.vel_p * s.velocity_xy_g_m_s, p.drone)  # hold: brake to a stop

    def centre(self, s: Situation) -> Horizontal:
        return Horizontal(hover=False, demand_g=self.track(s), centred=True, note="LAND descends at once")

    def _descent_speed(self, s: Situation) -> float:
        p = self.p
        if not self.target_valid(s):
            return p.land_speed_m_s
        error = s.error_m
        if p.xy_dist_max_m > 0 and error > p.xy_dist_max_m:
            return 0.0
        if p.slow_alt_min_m < s.height_m < p.slow_alt_max_m:
            slowest = p.land_speed_m_s / 2
            return max(p.min_descent_speed_m_s, slowest - error * slowest / p.acceptable_error_m)
        return p.land_speed_m_s

    def descend(self, s: Situation) -> Descent:
        p = self.p
        if self.target_valid(s):
            self._lost_since = None
        elif self._lost_since is None:
            self._lost_since = s.now_s
        if (self._lost_since is not None and s.now_s - self._lost_since >= p.retry_timeout_s
                and s.height_m > p.retry_alt_min_m):
            return Descent(np.zeros(2), 0.0, lost=True, note=f"target lost for {p.retry_timeout_s:g} s: retry")
        climb = -min(1.0, self._descent_speed(s) / p.drone.vz_max_m_s)
        return Descent(self.track(s), climb, note="land with precision landing")
