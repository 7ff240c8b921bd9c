"""Flight data on one uniform time grid: the commands as the drone held them, the motion measured.

Commands are zero-order held; `CommandGrid.delayed_mean` gives each grid interval's mean of a
command delayed by a dead time, which is smooth in the dead time (so a least-squares fit can move
it by less than a grid step). Motion comes from the pose (motion capture) where there is one, else
from navdata.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autoland.sim.fit.data import CommandSeries, FitDataError, FlightData, NavdataSeries, PoseSeries

GRID_STEP_S = 0.02  # chosen: 50 Hz resolves the 0.1-0.2 s lags and keeps the fits fast
AIRBORNE_HEIGHT_M = 0.2  # chosen: below this the ground effect and the takeoff dominate
SETTLE_S = 0.5  # chosen: a stretch starts this long after the last change of the PCMD flag
_VELOCITY_WINDOW_S = 0.04  # central difference over +-this for velocities from positions
_HEIGHT_RATE_WINDOW_S = 0.1  # +-this for the climb rate from navdata heights (ultrasound noise)


def zoh_integral(t_knots: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The integral from t_knots[0] to t of the zero-order hold of `values` (the first value held
    before the first knot, the last after the last)."""
    values = np.asarray(values, dtype=float)
    cumulative = np.concatenate(([0.0], np.cumsum(values[:-1] * np.diff(t_knots))))
    index = np.clip(np.searchsorted(t_knots, t, side="right") - 1, 0, len(t_knots) - 1)
    return cumulative[index] + values[index] * (t - t_knots[index])


def central_rate(t: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """d values / dt by a central difference over about +-window_s (one-sided at the ends)."""
    n = len(t)
    if n < 2:
        return np.zeros_like(values)
    step = float(np.median(np.diff(t)))
    half = max(1, int(round(window_s / step)))
    index = np.arange(n)
    ahead = np.minimum(index + half, n - 1)
    behind = np.maximum(index - half, 0)
    dt = (t[ahead] - t[behind]).reshape((-1,) + (1,) * (values.ndim - 1))
    return (values[ahead] - values[behind]) / dt


@dataclass(frozen=True)
class CommandGrid:
    """The PCMD stream on the grid."""

    commands: CommandSeries
    t_s: np.ndarray  # the grid

    def delayed_mean(self, channel: str, dead_time_s: float) -> np.ndarray:
        """(N - 1,) mean over each grid interval [t_k, t_k+1] of the command `dead_time_s` earlier;
        0 while the flag is hover (those values are not flown)."""
        values = np.where(self.commands.hover, 0.0, getattr(self.commands, channel))
        t = self.t_s - dead_time_s
        integral = zoh_integral(self.commands.t_s, values, t)
        return np.diff(integral) / np.diff(self.t_s)

    def delayed_substep_means(self, channel: str, dead_time_s: float, substeps: int) -> np.ndarray:
        """(N - 1, substeps) as `delayed_mean`, over each of `substeps` equal parts of each grid interval."""
        values = np.where(self.commands.hover, 0.0, getattr(self.commands, channel))
        fine = np.linspace(self.t_s[0], self.t_s[-1], (len(self.t_s) - 1) * substeps + 1)
        integral = zoh_integral(self.commands.t_s, values, fine - dead_time_s)
        return (np.diff(integral) / np.diff(fine)).reshape(len(self.t_s) - 1, substeps)

    def flag_steady(self, hover: bool, window_s: float = SETTLE_S) -> np.ndarray:
        """(N,) the flag has been `hover` for the whole of the last `window_s`."""
        indicator = self.commands.hover.astype(float) if hover else (~self.commands.hover).astype(float)
        inside = zoh_integral(self.commands.t_s, indicator, self.t_s) - zoh_integral(
            self.commands.t_s, indicator, self.t_s - window_s
        )
        steady = inside >= window_s - 1e-9
        return steady & (self.t_s - window_s >= self.commands.t_s[0])


@dataclass(frozen=True)
class MotionGrid:
    """What the drone did, on the grid (frames as in autoland.frames)."""

    t_s: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray  # unwrapped
    velocity_g_m_s: np.ndarray  # (N, 3)
    height_m: np.ndarray
    climb_rate_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    yaw_step_rate_rad_s: np.ndarray  # (N - 1,) the yaw turned over each grid step, per second
    # the velocity the firmware's own hover brakes (optical flow when there is navdata), frame B,
    # the mean over each grid step (the tilt integrates it: averaging takes out the sensor noise)
    braked_velocity_body_m_s: np.ndarray  # (N - 1, 3)
    airborne: np.ndarray  # (N,) bool
    attitude_source: str  # "pose" or "navdata"
    braked_source: str  # "navdata" (the optical flow) or "pose"


def step_mean(t: np.ndarray, t_src: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(N - 1, ...) the mean over each interval of t of the samples (t_src, values), linearly interpolated."""
    values = np.asarray(values, dtype=float)
    area = np.concatenate([np.zeros((1,) + values.shape[1:]),
                           np.cumsum(0.5 * (values[1:] + values[:-1]) * _column(np.diff(t_src), values), axis=0)])
    ends = _interp(t, t_src, area)
    return np.diff(ends, axis=0) / _column(np.diff(t), values)


def _column(dt: np.ndarray, values: np.ndarray) -> np.ndarray:
    return dt.reshape((-1,) + (1,) * (values.ndim - 1))


def _interp(t: np.ndarray, t_src: np.ndarray, values: np.ndarray) -> np.ndarray:
    if values.ndim == 1:
        return np.interp(t, t_src, values)
    return np.stack([np.interp(t, t_src, values[:, i]) for i in range(values.shape[1])], axis=1)


def ground_from_body_rows(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray, v_body: np.ndarray) -> np.ndarray:
    """R_GB v for each row, R_GB = Rz(yaw) Ry(pitch) Rx(roll) (autoland.frames.ground_from_body)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    x, y, z = v_body[:, 0], v_body[:, 1], v_body[:, 2]
    y1, z1 = cr * y - sr * z, sr * y + cr * z  # Rx
    x2, z2 = cp * x + sp * z1, -sp * x + cp * z1  # Ry
    return np.stack([cy * x2 - sy * y1, sy * x2 + cy * y1, z2], axis=1)


def body_from_ground_rows(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray, v_g: np.ndarray) -> np.ndarray:
    """R_GB^T v for each row."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    x, y, z = v_g[:, 0], v_g[:, 1], v_g[:, 2]
    x1, y1 = cy * x + sy * y, -sy * x + cy * y  # Rz^T
    x2, z2 = cp * x1 - sp * z, sp * x1 + cp * z  # Ry^T
    return np.stack([x2, cr * y1 + sr * z2, -sr * y1 + cr * z2], axis=1)


def pose_velocity_g(pose: PoseSeries) -> np.ndarray:
    """(N, 3) velocity in G from the pose's positions."""
    return central_rate(pose.t_s, pose.position_g_m, _VELOCITY_WINDOW_S)


def motion_grid(data: FlightData, t_start_s: float, t_end_s: float, step_s: float = GRID_STEP_S) -> MotionGrid:
    """The motion on a grid over [t_start_s, t_end_s], from the pose if any, else from navdata."""
    t = np.arange(t_start_s, t_end_s + 1e-9, step_s)
    pose, nav = data.pose, data.navdata
    if pose is not None and len(pose.t_s) >= 2:
        yaw = np.unwrap(pose.yaw_rad)
        roll = _interp(t, pose.t_s, pose.roll_rad)
        pitch = _interp(t, pose.t_s, pose.pitch_rad)
        yaw_g = _interp(t, pose.t_s, yaw)
        velocity = _interp(t, pose.t_s, pose_velocity_g(pose))
        height = _interp(t, pose.t_s, pose.position_g_m[:, 2])
        yaw_rate = _interp(t, pose.t_s, central_rate(pose.t_s, yaw, _VELOCITY_WINDOW_S))
        airborne = height > AIRBORNE_HEIGHT_M
        source = braked_source = "pose"
        body = body_from_ground_rows(roll, pitch, yaw_g, velocity)
        braked = 0.5 * (body[1:] + body[:-1])
        if nav is not None and len(nav.t_s) >= 2:
            braked = step_mean(t, nav.t_s, nav.velocity_body_m_s)
            braked_source = "navdata"
            airborne &= _interp(t, nav.t_s, nav.airborne.astype(float)) > 0.999
    elif nav is not None and len(nav.t_s) >= 2:
        yaw_nav = np.unwrap(nav.yaw_rad)
        v_g_nav = ground_from_body_rows(nav.roll_rad, nav.pitch_rad, yaw_nav, nav.velocity_body_m_s)
        roll = _interp(t, nav.t_s, nav.roll_rad)
        pitch = _interp(t, nav.t_s, nav.pitch_rad)
        yaw_g = _interp(t, nav.t_s, yaw_nav)
        velocity = _interp(t, nav.t_s, v_g_nav)
        height = _interp(t, nav.t_s, nav.height_m)
        velocity[:, 2] = _interp(t, nav.t_s, central_rate(nav.t_s, nav.height_m, _HEIGHT_RATE_WINDOW_S))
        yaw_rate = _interp(t, nav.t_s, central_rate(nav.t_s, yaw_nav, _VELOCITY_WINDOW_S))
        airborne = (_interp(t, nav.t_s, nav.airborne.astype(float)) > 0.999) & (height > AIRBORNE_HEIGHT_M)
        source = braked_source = "navdata"
        braked = step_mean(t, nav.t_s, nav.velocity_body_m_s)
    else:
        raise FitDataError(f"{data.source}: no pose and no navdata: nothing to fit the motion to")
    return MotionGrid(
        t_s=t, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw_g, velocity_g_m_s=velocity, height_m=height,
        climb_rate_m_s=velocity[:, 2], yaw_rate_rad_s=yaw_rate,
        yaw_step_rate_rad_s=np.diff(yaw_g) / np.diff(t), braked_velocity_body_m_s=braked,
        airborne=airborne, attitude_source=source, braked_source=braked_source,
    )


def overlap(data: FlightData) -> tuple[float, float]:
    """The time span the commands and the motion share."""
    if data.commands is None or len(data.commands.t_s) < 2:
        raise FitDataError(f"{data.source}: no commands: the flight model cannot be fitted")
    motion: PoseSeries | NavdataSeries | None = data.pose if data.pose is not None else data.navdata
    if motion is None or len(motion.t_s) < 2:
        raise FitDataError(f"{data.source}: no pose and no navdata: nothing to fit the motion to")
    start = max(float(data.commands.t_s[0]), float(motion.t_s[0]))
    end = min(float(data.commands.t_s[-1]), float(motion.t_s[-1]))
    if not end - start > 2.0 * SETTLE_S or not math.isfinite(end - start):
        raise FitDataError(f"{data.source}: commands and motion overlap for {max(0.0, end - start):.2f} s only")
    return start, end
