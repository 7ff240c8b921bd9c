"""Baseline `px4`: PX4's precision landing (navigator PrecLand) re-implemented as a strategy.

PX4's state machine (precland.cpp) mapped onto ours:
- Start (fly to the landing point at the current altitude)  -> our APPROACH to the marker guess;
- HorizontalApproach: track the target at the approach altitude until it is within PLD_HACC_RAD
  on each axis for 2 s                                       -> CENTRE (`centre`), no halts;
- DescendAboveTarget: descend at MPC_LAND_SPEED while tracking the target, never stopping
  the descent for an offset                                  -> DESCEND (`descend`);
- target not updated for PLD_BTOUT: below PLD_FAPPR_ALT the FinalApproach (descend, no
  horizontal correction); above it back to Start/Search, at most PLD_MAX_SRCH times, then the
  fallback landing                                           -> our HOLD / REACQUIRE (retries) /
                                                                LAND_HERE failsafe;
- no yaw alignment at any point.
"Tracking the target" is PX4's multicopter position controller: a velocity setpoint
MPC_XY_P x error (limited to MPC_XY_CRUISE), an acceleration MPC_XY_VEL_P_ACC x velocity error,
and the tilt that gives that acceleration, as a fraction of the AR.Drone's maximum tilt. The
integral and derivative of PX4's velocity loop are left out (deviation): ours is its P-P core.
What is not PX4's is everything around it (takeoff, approach, touchdown cut at
`control.cut_height_m`), which every strategy shares.
"""

from __future__ import annotations

import numpy as np

from autoland.control.baseline import FirmwareBaseline, position_control
from autoland.control.baseline_params import Px4Params
from autoland.control.params import ControlParams
from autoland.control.perception import Situation
from autoland.control.strategy import Descent, Horizontal


class Px4PrecLand(FirmwareBaseline):
    name = "px4"

    def __init__(self, control: ControlParams):
        if control.px4 is None:
            raise ValueError("control.px4: missing (the px4 strategy's parameters)")
        self.p: Px4Params = control.px4
        super().__init__(control, self.p.target_timeout_s)

    def reset(self, now_s: float) -> None:
        self._inside_since: float | None = None

    def track(self, s: Situation) -> np.ndarray:
        p = self.p
        return position_control(-s.camera_xy_g_m, s.velocity_xy_g_m_s, p.xy_p, p.xy_vel_p, p.xy_vel_max_m_s, p.drone)

    def centre(self, s: Situation) -> Horizontal:
        """HorizontalApproach: track; descend once within PLD_HACC_RAD per axis for 2 s."""
        x, y = (abs(float(v)) for v in s.camera_xy_g_m)
        if x < self.p.hacc_rad_m and y < self.p.hacc_rad_m:
            if self._inside_since is None:
                self._inside_since = s.now_s
        else:
            self._inside_since = None
        centred = self._inside_since is not None and s.now_s - self._inside_since > self.p.hacc_dwell_s
        return Horizontal(hover=False, demand_g=self.track(s), centred=centred, note="horizontal approach")

    def descend(self, s: Situation) -> Descent:
        """DescendAboveTarget at MPC_LAND_SPEED while tracking; FinalApproach or Start on a loss."""
        climb = -min(1.0, self.p.land_speed_m_s / self.p.drone.vz_max_m_s)
        if self.target_valid(s):
            # Once the marker no longer fits in the image (below ~0.4 m) the target stays valid
            # for PLD_BTOUT: PX4's landing-target estimator predicts it, ours is the autopilot's
            # last fix dead-reckoned on the optical flow (its Situation).
            return Descent(self.track(s), climb, note="descend above target")
        if s.height_m < self.p.final_approach_alt_m:
            return Descent(np.zeros(2), climb, note="final approach")
        return Descent(np.zeros(2), 0.0, lost=True, note=f"target lost for {self.p.target_timeout_s:g} s")
