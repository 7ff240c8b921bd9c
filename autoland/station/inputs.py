"""Decoded drone reports to the controller's inputs. The one place navdata goes from frame D
(the drone's FRD, theta > 0 nose up, psi clockwise) to frame B (FLU); the real-time station,
the lock-step runtime and replay all call it, so they feed the autopilot identical samples.
"""

from __future__ import annotations

import math

from autoland.frames import body_from_drone_attitude, body_from_drone_vector
from autoland.types import NavSample


def nav_sample_from_navdata(navdata, t_recv_s: float, navdata_delay_s: float) -> NavSample | None:
    """A NavSample (received at `t_recv_s`, captured `navdata_delay_s` before) from a parsed
    `Navdata`, or None when it carries no demo option (bootstrap packets) or its values are not
    finite."""
    demo = navdata.demo
    if demo is None:
        return None
    values = (demo.theta_rad, demo.phi_rad, demo.psi_rad, demo.altitude_m, demo.vx_m_s, demo.vy_m_s, demo.vz_m_s)
    if not all(math.isfinite(v) for v in values):
        return None  # a malformed report never reaches the estimator
    roll, pitch, yaw = body_from_drone_attitude(demo.theta_rad, demo.phi_rad, demo.psi_rad)
    velocity = body_from_drone_vector(demo.vx_m_s, demo.vy_m_s, demo.vz_m_s)
    return NavSample(
        t_capture_s=t_recv_s - navdata_delay_s,
        state_flags=int(navdata.state),
        ctrl_state_major=demo.ctrl_state_major,
        battery_pct=float(demo.battery_pct),
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        height_m=demo.altitude_m,
        velocity_body_m_s=velocity,
        t_recv_s=t_recv_s,
    )
