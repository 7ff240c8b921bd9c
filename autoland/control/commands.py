"""Ground-frame demands to one AT*PCMD in the drone's own sign conventions.

The controller thinks in frame G (autoland/frames.py): a horizontal demand (x_G, y_G), a climb
demand and a yaw-rate demand counter-clockwise positive, each a fraction of the drone's maximum.
The drone obeys its body frame with its own signs (protocol sheet, section 1): roll > 0 moves
right, pitch < 0 (nose down) moves forward, gaz > 0 climbs, yaw > 0 turns clockwise from above.
"""

from __future__ import annotations

import math

import numpy as np

from autoland.types import PilotCommand, build_frozen


def _clamp(value: float, limit: float = 1.0) -> float:
    return float(min(limit, max(-limit, value)))


def _clamp1(value: float) -> float:
    """_clamp(value) for a float, NaN included (-1.0): min/max return one of their arguments."""
    return 1.0 if value > 1.0 else value if value >= -1.0 else -1.0


def body_from_ground_xy(demand_g: np.ndarray, yaw_rad: float) -> tuple[float, float]:
    """(forward, left) in the body frame FLU of a horizontal ground-frame vector, given the yaw:
    rot_z(yaw).T @ (x, y, 0) on floats as numpy computes it, a dot product per row, each product
    rounded, added in order, the zero z term included (it turns -0.0 into 0.0); bit for bit on
    200 000 random cases."""
    x, y = demand_g.tolist()[:2] if type(demand_g) is np.ndarray else (float(demand_g[0]), float(demand_g[1]))
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * x + s * y + 0.0, -s * x + c * y + 0.0


def pilot_command(demand_g_xy: np.ndarray, climb: float, yaw_rate_ccw: float, yaw_rad: float) -> PilotCommand:
    """PCMD (flag 1) from ground-frame fractions, using the estimated yaw of the body in G."""
    forward, left = body_from_ground_xy(demand_g_xy, yaw_rad)
    return build_frozen(PilotCommand, (
        False,
        _clamp1(-left),  # roll: moving left is a negative roll
        _clamp1(-forward),  # pitch: moving forward is nose down, a negative pitch
        _clamp(climb),  # gaz
        _clamp(-yaw_rate_ccw),  # yaw: counter-clockwise in G is anticlockwise, negative for the drone
    ))
