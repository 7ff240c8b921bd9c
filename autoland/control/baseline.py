"""What the two firmware baselines (baseline_px4.py, baseline_ardupilot.py) share: a multicopter
position controller mapped onto the AR.Drone's tilt, and the "target valid" rule of a precision
landing, a target measurement within a timeout."""

from __future__ import annotations

import math

import numpy as np

from autoland.control.baseline_params import DroneLimits
from autoland.control.params import ControlParams
from autoland.control.perception import Situation
from autoland.control.strategy import Horizontal, Strategy


def tilt_demand(acceleration_g: np.ndarray, drone: DroneLimits) -> np.ndarray:
    """The horizontal demand (fractions of the maximum tilt, frame G) for this acceleration."""
    magnitude = float(np.hypot(*acceleration_g))
    if magnitude == 0.0:
        return np.zeros(2)
    tilt = math.atan(magnitude / drone.gravity_m_s2)
    return acceleration_g / magnitude * min(1.0, tilt / drone.tilt_max_rad)


def position_control(error_g: np.ndarray, velocity_g: np.ndarray, pos_p: float, vel_p: float, vel_max: float,
                     drone: DroneLimits) -> np.ndarray:
    """Cascaded P position -> P velocity control of a multicopter, as a tilt demand."""
    velocity_setpoint = pos_p * error_g
    speed = float(np.hypot(*velocity_setpoint))
    if speed > vel_max:
        velocity_setpoint = velocity_setpoint * (vel_max / speed)
    return tilt_demand(vel_p * (velocity_setpoint - velocity_g), drone)


class FirmwareBaseline(Strategy):
    """A published firmware's precision landing: no halt on acquisition, no yaw alignment (it
    keeps the heading it had), tracking the target in CENTRE and in its own DESCEND."""

    def __init__(self, control: ControlParams, target_timeout_s: float):
        super().__init__(control, halts_on_acquire=False, yaw_tolerance_to_descend_rad=math.inf,
                         adapts_to_drone=False)
        self._target_timeout_s = target_timeout_s
        self.reset(0.0)

    def target_valid(self, s: Situation) -> bool:
        """A target measurement within the firmware's timeout (capture times)."""
        return bool(s.fixes_since(s.now_s - self._target_timeout_s))

    def track(self, s: Situation) -> np.ndarray:
        """The firmware's position controller's demand towards the target."""
        raise NotImplementedError

    def centre(self, s: Situation) -> Horizontal:
        raise NotImplementedError

    def hold(self, s: Situation) -> np.ndarray:
        return self.track(s)
