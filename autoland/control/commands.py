"""Ground-frame demands to one AT*PCMD in the drone's own sign conventions.

The controller thinks in frame G (autoland/frames.py): a horizontal demand (x_G, y_G), a climb
demand and a yaw-rate demand counter-clockwise positive, each a fraction of the drone's maximum.
The drone obeys its body frame with its own signs (docs/protocol.md, section 1): roll > 0 moves
right, pitch < 0 (nose down) moves forward, gaz > 0 climbs, yaw > 0 turns clockwise from above.
"""

from __future__ import annotations

import math

import numpy as np

from autoland.frames import rotate_xy
from autoland.types import PilotCommand


def _clamp(value: float, limit: float = 1.0) -> float:
    return float(min(limit, max(-limit, value)))


def _clamp1(value: float) -> float:
    """_clamp(value) for a float, NaN included (-1.0): min/max return one of their arguments."""
    return 1.0 if value > 1.0 else value if value >= -1.0 else -1.0


def body_from_ground_xy(demand_g: np.ndarray, yaw_rad: float) -> tuple[float, float]:
    """(forward, left) in the body frame FLU of a horizontal ground-frame vector, given the yaw:
    rot_z(yaw).T @ (x, y, 0); + 0.0 turns a -0.0 into 0.0, as numpy's product with the zero z does."""
    forward, left = rotate_xy(float(demand_g[0]), float(demand_g[1]), -yaw_rad)
    return forward + 0.0, left + 0.0


def finite_demand(demand_g_xy: np.ndarray, climb: float, yaw_rate_ccw: float, yaw_rad: float) -> bool:
    """Every number of a demand is finite (a NaN or an infinity is a fault upstream)."""
    values = (float(demand_g_xy[0]), float(demand_g_xy[1]), float(climb), float(yaw_rate_ccw), float(yaw_rad))
    return all(math.isfinite(v) for v in values)


def pilot_command(demand_g_xy: np.ndarray, climb: float, yaw_rate_ccw: float, yaw_rad: float) -> PilotCommand:
    """PCMD (flag 1) from ground-frame fractions, using the estimated yaw of the body in G; a
    demand with a NaN or an infinity anywhere is a hover (flag 0), never a full deflection."""
    if not finite_demand(demand_g_xy, climb, yaw_rate_ccw, yaw_rad):
        return PilotCommand.hovering()
    forward, left = body_from_ground_xy(demand_g_xy, yaw_rad)
    return PilotCommand(
        hover=False,
        roll=_clamp1(-left),  # moving left is a negative roll
        pitch=_clamp1(-forward),  # moving forward is nose down, a negative pitch
        gaz=_clamp(climb),
        yaw=_clamp(-yaw_rate_ccw),  # counter-clockwise in G is anticlockwise, negative for the drone
    )
