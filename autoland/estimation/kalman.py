"""The IMU-vision Kalman filter of the paper's section 3.1, delay-aware. Pure: time is passed in.

State (eq. 1) [x y z vx vy vz] of the body in G, constant velocity (eq. 4), Q of eq. 7 scaled by
the real interval. Navdata updates [z vx vy vz] (eq. 10, the body velocity rotated by eq. 9,
the height by eq. 23 in `paper_eq23` mode); marker fixes update the position and learn the yaw
offset. Late measurements are inserted at their capture time and the later ones re-applied.
The updates are the closed form of filterpy's for this model's block-diagonal P
(tests/test_kalman_equivalence.py compares both).

With `disturbance.enabled`, a horizontal disturbance d (wind, gusts, a trim error: an air
velocity in G) is learnt beside the filter from the mismatch between the tilt model and the
optical flow (`DisturbanceState`); disabled, none of it runs and the filter is as before.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import NamedTuple, cast

import numpy as np
from filterpy.kalman import KalmanFilter

from autoland.estimation.params import DisturbanceParams, EstimatorParams
from autoland.frames import wrap_angle
from autoland.types import MarkerFix, NavSample

# Eq. 10: the navdata measures [z vx vy vz]; vision [x y] or [x y z]. Each H selects components.
_H_NAVDATA = np.hstack([np.zeros((4, 2)), np.eye(4)])  # eq. 4: H = [O_4x2 I_4]
_H_VISION_XY = np.hstack([np.eye(2), np.zeros((2, 4))])
_H_VISION_XYZ = np.hstack([np.eye(3), np.zeros((3, 3))])

# The state tuple: x (6) | the (x, y, vx, vy) block's upper triangle (10) | the (z, vz) block's (3).
# Local indices in the xy block: 0 x, 1 y, 2 vx, 3 vy; in the z block: 0 z, 1 vz.
_XY_INDEX = (0, 1, 3, 4)  # the xy block's rows in the 6-state
_UPPER4 = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))


def state_from_filter(x: np.ndarray, cov: np.ndarray) -> tuple:
    """The state tuple of a filter's (x, P), which must have the block structure (see above)."""
    x = np.asarray(x, dtype=np.float64).reshape(6)
    cov = np.asarray(cov, dtype=np.float64).reshape(6, 6)
    mask = np.zeros((6, 6), dtype=bool)
    for a in _XY_INDEX:
        for b in _XY_INDEX:
            mask[a, b] = True
    mask[np.ix_((2, 5), (2, 5))] = True
    if np.any(cov[~mask] != 0.0):
        raise ValueError("P couples (x, y, vx, vy) with (z, vz)")
    xy = tuple(float(cov[_XY_INDEX[a], _XY_INDEX[b]]) for a, b in _UPPER4)
    return (*map(float, x), *xy, float(cov[2, 2]), float(cov[2, 5]), float(cov[5, 5]))


# Where each of P's 36 entries comes from in the state tuple + (0.0,): index 19 is the zero.
_COVARIANCE_FROM_STATE = np.array([
    6, 7, 19, 8, 9, 19,
    7, 10, 19, 11, 12, 19,
    19, 19, 16, 19, 19, 17,
    8, 11, 19, 13, 14, 19,
    9, 12, 19, 14, 15, 19,
    19, 19, 17, 19, 19, 18,
])


_COVARIANCE_INDEX = _COVARIANCE_FROM_STATE.reshape(6, 6)  # take() with it gives P's shape at once


def filter_from_state(s: tuple) -> tuple[np.ndarray, np.ndarray]:
    """(x (6,), P (6, 6)) of a state tuple (x a view of a fresh array, P a fresh array)."""
    values = np.array(s + (0.0,))
    return values[:6], values.take(_COVARIANCE_INDEX)


def predict_state(s: tuple, dt: float, q_position: float, q_velocity: float) -> tuple:
    """filterpy's predict with eq. 4's F(dt) and Q = diag(q_position I3, q_velocity I3):
    x' = F x, P' = F P F^T + Q, written out per block."""
    px, py, pz, vx, vy, vz, a00, a01, a02, a03, a11, a12, a13, a22, a23, a33, z00, z01, z11 = s
    return (
        px + dt * vx, py + dt * vy, pz + dt * vz, vx, vy, vz,
        a00 + dt * a02 + dt * (a02 + dt * a22) + q_position,
        a01 + dt * a12 + dt * (a03 + dt * a23),
        a02 + dt * a22,
        a03 + dt * a23,
        a11 + dt * a13 + dt * (a13 + dt * a33) + q_position,
        a12 + dt * a23,
        a13 + dt * a33,
        a22 + q_velocity, a23, a33 + q_velocity,
        z00 + dt * z01 + dt * (z01 + dt * z11) + q_position,
        z01 + dt * z11,
        z11 + q_velocity,
    )


def _gain2(s00: float, s01: float, s11: float, y0: float, y1: float):
    """For a 2x2 innovation covariance S and innovation y: y^T S^-1 y, S^-1 and S^-1 y."""
    det = s00 * s11 - s01 * s01
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    w0, w1 = i00 * y0 + i01 * y1, i01 * y0 + i11 * y1
    return y0 * w0 + y1 * w1, i00, i01, i11, w0, w1


def _xy_block_updated(s: tuple, ci: tuple, cj: tuple, gain: tuple, z_part: tuple) -> tuple:
    """filterpy's update restricted to the (x, y, vx, vy) block, two components measured:
    x += K y = P H^T S^-1 y, P -= K H P. ci, cj: the block's columns of the measured components
    (P H^T), which by symmetry are also its rows (H P). Returns the whole state tuple with
    z_part = (z, vz, and the z block's three entries) as given."""
    _, i00, i01, i11, w0, w1 = gain
    c0, c1, c2, c3 = ci
    d0, d1, d2, d3 = cj
    k00, k01 = c0 * i00 + d0 * i01, c0 * i01 + d0 * i11  # K's rows
    k10, k11 = c1 * i00 + d1 * i01, c1 * i01 + d1 * i11
    k20, k21 = c2 * i00 + d2 * i01, c2 * i01 + d2 * i11
    k30, k31 = c3 * i00 + d3 * i01, c3 * i01 + d3 * i11
    px, py, _, vx, vy, _, a00, a01, a02, a03, a11, a12, a13, a22, a23, a33 = s[:16]
    pz, vz, z00, z01, z11 = z_part
    return (
        px + c0 * w0 + d0 * w1, py + c1 * w0 + d1 * w1, pz, vx + c2 * w0 + d2 * w1, vy + c3 * w0 + d3 * w1, vz,
        a00 - (k00 * c0 + k01 * d0), a01 - (k00 * c1 + k01 * d1),
        a02 - (k00 * c2 + k01 * d2), a03 - (k00 * c3 + k01 * d3),
        a11 - (k10 * c1 + k11 * d1), a12 - (k10 * c2 + k11 * d2), a13 - (k10 * c3 + k11 * d3),
        a22 - (k20 * c2 + k21 * d2), a23 - (k20 * c3 + k21 * d3),
        a33 - (k30 * c3 + k31 * d3),
        z00, z01, z11,
    )


def update_navdata(s: tuple, z: tuple, r: tuple, gate: float) -> tuple | None:
    """Eq. 10's update with m = [z vx vy vz], R = diag(r); None when the chi-square exceeds `gate`.
    S is block-diagonal like P: the (z, vz) block's 2x2 and the (vx, vy) part of the xy block's."""
    a02, a03, a12, a13, a22, a23, a33 = s[8], s[9], s[11], s[12], s[13], s[14], s[15]
    z00, z01, z11 = s[16:19]
    gain_z = _gain2(z00 + r[0], z01, z11 + r[3], z[0] - s[2], z[3] - s[5])
    gain_xy = _gain2(a22 + r[1], a23, a33 + r[2], z[1] - s[3], z[2] - s[4])
    if gain_z[0] + gain_xy[0] > gate:
        return None
    _, i00, i01, i11, w0, w1 = gain_z
    k00, k01 = z00 * i00 + z01 * i01, z00 * i01 + z01 * i11
    k10, k11 = z01 * i00 + z11 * i01, z01 * i01 + z11 * i11
    z_part = (s[2] + z00 * w0 + z01 * w1, s[5] + z01 * w0 + z11 * w1,
              z00 - (k00 * z00 + k01 * z01), z01 - (k00 * z01 + k01 * z11), z11 - (k10 * z01 + k11 * z11))
    return _xy_block_updated(s, (a02, a12, a22, a23), (a03, a13, a23, a33), gain_xy, z_part)


def update_vision(s: tuple, position: tuple, variances: tuple, gate: float) -> tuple | None:
    """A marker fix's update: [x y] (two variances) or [x y z] (three); None when gated out."""
    a00, a01, a02, a03, a11, a12, a13 = s[6:13]
    gain = _gain2(a00 + variances[0], a01, a11 + variances[1], position[0] - s[0], position[1] - s[1])
    chi = gain[0]
    if len(variances) == 3:
        z00, z01, z11 = s[16:19]
        sz = z00 + variances[2]
        y = position[2] - s[2]
        chi += y * y / sz
    if chi > gate:
        return None
    if len(variances) == 2:
        z_part = (s[2], s[5], *s[16:19])
    else:
        k0, k1 = z00 / sz, z01 / sz  # the scalar update of z on the (z, vz) block
        z_part = (s[2] + k0 * y, s[5] + k1 * y, z00 - k0 * z00, z01 - k0 * z01, z11 - k1 * z01)
    return _xy_block_updated(s, (a00, a01, a02, a03), (a01, a11, a12, a13), gain, z_part)


def turn_velocity(s: tuple, angle_rad: float) -> tuple:
    """(vx, vy) and their covariance re-expressed after G turned by `angle_rad` about z:
    x' = T x, P' = T P T^T with T = diag(I3, rot_z)."""
    c, si = math.cos(angle_rad), math.sin(angle_rad)
    px, py, pz, vx, vy, vz, a00, a01, a02, a03, a11, a12, a13, a22, a23, a33 = s[:16]
    m00, m01 = c * a22 - si * a23, c * a23 - si * a33  # rot_z B_vv
    m10, m11 = si * a22 + c * a23, si * a23 + c * a33
    return (
        px, py, pz, c * vx - si * vy, si * vx + c * vy, vz,
        a00, a01, c * a02 - si * a03, si * a02 + c * a03, a11, c * a12 - si * a13, si * a12 + c * a13,
        m00 * c - m01 * si, m00 * si + m01 * c, m10 * si + m11 * c,
        *s[16:19],
    )


class DisturbanceState(NamedTuple):
    """Per axis of G, the velocity v and the disturbance d of v' = (K f + d - v) / tau_v, f the
    horizontal thrust direction (sin of the tilt, navdata's attitude), d' = -d / tau_d + noise
    (a random walk slowly pulled back to zero: an Ornstein-Uhlenbeck's pull would bias a steady wind).
    Both axes share one covariance ([[p_vv, p_vd], [p_vd, p_dd]]): their models are the same."""

    t_s: float
    velocity_g_m_s: tuple[float, float]
    disturbance_g_m_s: tuple[float, float]
    p_vv: float
    p_vd: float
    p_dd: float
    thrust_g: tuple[float, float]  # f at t_s (held half of the next interval, trapezoid)


def thrust_direction_g(roll_rad: float, pitch_rad: float, yaw_g_rad: float) -> tuple[float, float]:
    """The thrust's horizontal direction in G of an FLU attitude (pitch > 0 nose down): per unit
    thrust, what K multiplies (autoland/sim/flight_model.py's force)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    forward, left = math.sin(pitch_rad) * cr, -sr
    c, s = math.cos(yaw_g_rad), math.sin(yaw_g_rad)
    return c * forward - s * left, s * forward + c * left


def predict_disturbance(d: DisturbanceState, t_s: float, thrust_g: tuple[float, float], model: tuple[float, float],
                        params: DisturbanceParams) -> DisturbanceState:
    """The disturbance state carried to `t_s` (exact first-order lags; the thrust the mean of its
    two ends, d constant over the step). model = (K m/s per unit sin(tilt), tau_v s)."""
    dt = t_s - d.t_s
    if dt <= 0:
        return d._replace(thrust_g=thrust_g)
    gain, tau_v = model
    a = math.exp(-dt / tau_v)
    b = math.exp(-dt / params.time_constant_s)
    (vx, vy), (dx, dy) = d.velocity_g_m_s, d.disturbance_g_m_s
    fx = 0.5 * (d.thrust_g[0] + thrust_g[0])
    fy = 0.5 * (d.thrust_g[1] + thrust_g[1])
    velocity = (a * vx + (1 - a) * (gain * fx + dx), a * vy + (1 - a) * (gain * fy + dy))
    p_vv = (a * a * d.p_vv + 2 * a * (1 - a) * d.p_vd + (1 - a) ** 2 * d.p_dd
            + params.velocity_process_std_m_s2**2 * dt)
    p_vd = b * (a * d.p_vd + (1 - a) * d.p_dd)
    p_dd = b * b * d.p_dd + params.process_std_m_s**2 * dt
    return DisturbanceState(t_s, velocity, (b * dx, b * dy), p_vv, p_vd, p_dd, thrust_g)


def update_disturbance(d: DisturbanceState, flow_g_m_s: tuple[float, float], flow_scale: float,
                       variance: float) -> DisturbanceState:
    """The optical flow's update: it measures flow_scale v per axis, with `variance`."""
    s = flow_scale
    innovation_variance = s * s * d.p_vv + variance
    k_v, k_d = s * d.p_vv / innovation_variance, s * d.p_vd / innovation_variance
    (vx, vy), (dx, dy) = d.velocity_g_m_s, d.disturbance_g_m_s
    ex, ey = flow_g_m_s[0] - s * vx, flow_g_m_s[1] - s * vy
    return d._replace(
        velocity_g_m_s=(vx + k_v * ex, vy + k_v * ey),
        disturbance_g_m_s=(dx + k_d * ex, dy + k_d * ey),
        p_vv=d.p_vv - k_v * s * d.p_vv,
        p_vd=d.p_vd - k_v * s * d.p_vd,
        p_dd=d.p_dd - k_d * s * d.p_vd,
    )


def turn_disturbance(d: DisturbanceState, angle_rad: float) -> DisturbanceState:
    """The disturbance state re-expressed after G turned by `angle_rad` about z (P is isotropic)."""
    c, si = math.cos(angle_rad), math.sin(angle_rad)
    (vx, vy), (dx, dy), (fx, fy) = d.velocity_g_m_s, d.disturbance_g_m_s, d.thrust_g
    return d._replace(velocity_g_m_s=(c * vx - si * vy, si * vx + c * vy),
                      disturbance_g_m_s=(c * dx - si * dy, si * dx + c * dy),
                      thrust_g=(c * fx - si * fy, si * fx + c * fy))


@dataclass(frozen=True)
class Estimate:
    t_s: float
    position_g_m: np.ndarray  # (3,) body origin in G
    velocity_g_m_s: np.ndarray  # (3,)
    yaw_rad: float  # body yaw in G (navdata yaw + vision-learnt offset)
    covariance: np.ndarray  # (6, 6) of [x y z vx vy vz]
    marker_visible: bool  # a fix within marker_timeout_s of t_s
    last_fix_t_s: float | None
    vision_locked: bool  # G known from vision; False: dead reckoning in the assumed G
    frame_resets: int  # snaps to vision so far (the first fix, and re-snaps after drift)
    roll_rad: float = 0.0  # latest navdata attitude (gravity-referenced)
    pitch_rad: float = 0.0
    # The learnt horizontal disturbance in G (an air velocity: the drone drifts at it when it does
    # not tilt) and its std per axis; None when disabled or not yet learning.
    disturbance_g_m_s: np.ndarray | None = None
    disturbance_std_m_s: float | None = None

    @property
    def height_m(self) -> float:
        return float(self.position_g_m[2])






@dataclass
class EstimatorCounters:
    navdata: int = 0
    fixes: int = 0
    fixes_fused: int = 0
    rejected_navdata: int = 0  # innovation gate
    rejected_fixes: int = 0  # innovation gate (position)
    rejected_yaw: int = 0  # yaw innovation beyond yaw_gate_rad
    too_late: int = 0  # older than the history: dropped
    replays: int = 0  # late measurements inserted in the past
    snaps: int = 0  # first fix + re-snaps


class _Aux(NamedTuple):
    """Filter state beside x and P that a replay must restore (immutable: snapshots share it)."""

    yaw_offset_rad: float = 0.0
    vision_locked: bool = False
    last_fix_t_s: float | None = None
    vision_height: tuple[float, float] | None = None  # (t, z) of the last accepted fix
    rejections_in_row: int = 0
    frame_resets: int = 0
    last_nav: NavSample | None = None  # last: _apply_navdata replaces it by position
    disturbance: DisturbanceState | None = None  # None: disabled, or not flying yet


class _Entry:
    __slots__ = ("t_s", "kind", "payload", "key", "outcome", "snapshot", "level_velocity")

    def __init__(self, t_s: float, order: int, kind: str, payload: NavSample | MarkerFix):
        self.t_s = t_s
        self.kind = kind  # "nav" | "fix"
        self.payload = payload
        # Equal capture times: navdata first, then arrival order, whatever order they arrive in.
        self.key = (t_s, 0 if kind == "nav" else 1, order)
        self.outcome: str | None = None  # what applying it did last time (for the counters)
        self.snapshot: tuple | None = None  # (t, state, aux) after it
        self.level_velocity: tuple[float, float, float] | None = None  # navdata: R(theta) R(phi) V_B


def _counted(outcome: str | None) -> tuple[str, ...]:
    """The counters an outcome ("nav_fused", "yaw_rejected+fix_fused", ...) adds one to."""
    names: list[str] = []
    for part in (outcome or "").split("+"):
        names += {"nav_rejected": ["rejected_navdata"], "fix_rejected": ["rejected_fixes"],
                  "fix_fused": ["fixes_fused"], "snap": ["snaps", "fixes_fused"],
                  "yaw_rejected": ["rejected_yaw"]}.get(part, [])
    return tuple(names)


_COUNTED: dict[str | None, tuple[str, ...]] = {}  # outcome -> _counted(outcome), filled as they occur


def _level_velocity(nav: NavSample) -> tuple[float, float, float]:
    """R(theta) R(phi) V_B of eq. 9: the body velocity in the yaw-aligned level frame."""
    vx, vy, vz = nav.velocity_body_m_s
    cr, sr = math.cos(nav.roll_rad), math.sin(nav.roll_rad)
    cp, sp = math.cos(nav.pitch_rad), math.sin(nav.pitch_rad)
    uy, uz = cr * vy - sr * vz, sr * vy + cr * vz  # R(phi) V_B
    return cp * vx + sp * uz, uy, -sp * vx + cp * uz  # R(theta) ...


class LandingEstimator:
    """Position and velocity of the drone in G from navdata and marker fixes (times = capture times)."""

    def __init__(self, params: EstimatorParams, marker_guess_m: tuple[float, float]):
        self.params = params
        p = params
        # The model (F, Q, H, R; navdata updates, eq. 10); its x and P are synced only when it is
        # asked for (`kalman_filter`): the closed forms below work on the state tuple.
        self._kf = KalmanFilter(dim_x=6, dim_z=4)
        guess_x, guess_y = marker_guess_m
        # The takeoff point relative to the marker, in the assumed G.
        self._kf.x = np.array([-guess_x, -guess_y, 0.0, 0.0, 0.0, 0.0])
        self._kf.P = np.diag([p.initial_position_std_m**2] * 3 + [p.initial_velocity_std_m_s**2] * 3)
        self._kf.F = _transition(p.q_reference_dt_s)
        self._kf.Q = self._process_noise(p.q_reference_dt_s)
        self._kf.H = _H_NAVDATA
        self._kf.R = np.diag(p.r_navdata)
        self._r_navdata = tuple(float(r) for r in p.r_navdata)
        self._state = state_from_filter(self._kf.x, self._kf.P)
        self._t: float | None = None
        self._aux = _Aux()
        self._base: tuple = (None, self._state, self._aux)
        self._entries: list[_Entry] = []
        self._order = 0
        self._nav_yaw: list[tuple[float, float]] = []  # (t, navdata yaw), sorted, bounded
        self.counters = EstimatorCounters()
        nominal = p.identification.nominal
        # The disturbance's drone model: K per unit sin(tilt), tau_v, the flow scale (adapt_to_drone).
        self._drone_model = (nominal.velocity_gain_m_s, nominal.velocity_time_constant_s, nominal.flow_scale)

    def adapt_to_drone(self, velocity_gain_m_s: float, velocity_time_constant_s: float, flow_scale: float) -> None:
        """The disturbance's model from the identified drone (from the next measurement applied on)."""
        values = (velocity_gain_m_s, velocity_time_constant_s, flow_scale)
        if self.params.disturbance.identified_model and all(math.isfinite(v) and v > 0 for v in values):
            self._drone_model = values

    # -- inputs -----------------------------------------------------------------------------------

    def add_navdata(self, sample: NavSample) -> None:
        values = (sample.t_capture_s, sample.roll_rad, sample.pitch_rad, sample.yaw_rad, sample.height_m,
                  *sample.velocity_body_m_s)
        if not all(map(math.isfinite, values)):
            return
        self.counters.navdata += 1
        bisect.insort(self._nav_yaw, (sample.t_capture_s, sample.yaw_rad))
        if len(self._nav_yaw) > self.params.history_max_entries:
            del self._nav_yaw[0]
        self._add(sample.t_capture_s, "nav", sample)

    def add_marker_fix(self, fix: MarkerFix) -> None:
        values = (fix.t_capture_s, fix.yaw_rad, *np.asarray(fix.position_g_m, dtype=float).tolist())
        if not all(map(math.isfinite, values)):
            return
        self.counters.fixes += 1
        self._add(fix.t_capture_s, "fix", fix)

    # -- outputs ----------------------------------------------------------------------------------

    def predict(self, t_s: float) -> Estimate:
        """The estimate extrapolated to `t_s` (the filter itself is unchanged)."""
        state = self._state
        if self._t is not None and t_s != self._t:
            dt = t_s - self._t
            if dt > 0:
                scale = dt / self.params.q_reference_dt_s
                state = predict_state(state, dt, self.params.q_position * scale, self.params.q_velocity * scale)
            else:  # back in time: the position moves back, the covariance stays
                px, py, pz, vx, vy, vz = state[:6]
                state = (px + dt * vx, py + dt * vy, pz + dt * vz, *state[3:])
        x, cov = filter_from_state(state)
        aux = self._aux
        nav = aux.last_nav
        yaw_nav = nav.yaw_rad if nav is not None else 0.0
        if nav is not None:
            yaw_nav += self._nav_yaw_rate() * min(max(t_s - nav.t_capture_s, 0.0), self.params.marker_timeout_s)
        visible = aux.last_fix_t_s is not None and t_s - aux.last_fix_t_s <= self.params.marker_timeout_s
        disturbance = std = None
        if aux.disturbance is not None:
            disturbance, std = np.array(aux.disturbance.disturbance_g_m_s), math.sqrt(aux.disturbance.p_dd)
        return Estimate(
            t_s=float(t_s),
            position_g_m=x[:3],
            velocity_g_m_s=x[3:],
            yaw_rad=wrap_angle(yaw_nav + aux.yaw_offset_rad),
            covariance=cov,
            marker_visible=bool(visible),
            last_fix_t_s=aux.last_fix_t_s,
            vision_locked=aux.vision_locked,
            frame_resets=aux.frame_resets,
            roll_rad=nav.roll_rad if nav is not None else 0.0,
            pitch_rad=nav.pitch_rad if nav is not None else 0.0,
            disturbance_g_m_s=disturbance,
            disturbance_std_m_s=std,
        )

    def estimate(self, now_s: float) -> Estimate:
        """The estimate at `now_s` (the newest capture time is older than now by the navdata delay)."""
        return self.predict(now_s)

    def estimate_for_command(self, now_s: float) -> Estimate:
        """Where the drone will be when a command sent now takes effect."""
        return self.predict(now_s + self.params.command_delay_s)

    @property
    def t_s(self) -> float | None:
        """Time of the filter's state (the newest measurement's capture time)."""
        return self._t

    @property
    def kalman_filter(self) -> KalmanFilter:
        """The filterpy model with x and P of the current state."""
        self._kf.x, self._kf.P = filter_from_state(self._state)
        return self._kf

    @property
    def yaw_offset_rad(self) -> float:
        return self._aux.yaw_offset_rad

    @property
    def vision_locked(self) -> bool:
        return self._aux.vision_locked

    # -- history ----------------------------------------------------------------------------------

    def _add(self, t_s: float, kind: str, payload) -> None:
        self._order += 1
        if not self.params.delay_compensation:
            # The baseline: each measurement stamped with its arrival time, as if it were current.
            t_s += self.params.video_delay_s if kind == "fix" else self.params.navdata_delay_s
            if self._t is not None:
                t_s = max(t_s, self._t)
        entry = _Entry(t_s, self._order, kind, payload)
        key = entry.key
        entries = self._entries
        if not entries or key > entries[-1].key:
            entries.append(entry)
            self._apply(entry)
        else:
            base_t = self._base[0]
            if base_t is not None and t_s < base_t:
                self.counters.too_late += 1
                return
            index = len(entries) - 1  # late ones land near the end: search from there
            while index > 0 and entries[index - 1].key > key:
                index -= 1
            entries.insert(index, entry)
            self.counters.replays += 1
            self._restore(entries[index - 1].snapshot if index > 0 else self._base)
            for later in entries[index:]:
                self._apply(later)
        self._trim()

    def _restore(self, snapshot: tuple | None) -> None:
        assert snapshot is not None, "every applied entry has a snapshot"
        self._t, self._state, self._aux = snapshot

    def _trim(self) -> None:
        entries = self._entries
        newest = entries[-1].t_s
        limit = self.params.history_max_entries
        drop = 0
        oldest_s = newest - self.params.history_s
        while len(entries) - drop > limit or (len(entries) - drop > 1 and entries[drop].t_s < oldest_s):
            drop += 1
        if drop:
            snapshot = entries[drop - 1].snapshot
            assert snapshot is not None, "every applied entry has a snapshot"
            self._base = snapshot
            del entries[:drop]

    # -- the filter -------------------------------------------------------------------------------

    def _process_noise(self, dt: float) -> np.ndarray:
        scale = dt / self.params.q_reference_dt_s
        return np.diag([self.params.q_position] * 3 + [self.params.q_velocity] * 3) * scale

    def _predict_to(self, t_s: float) -> None:
        if self._t is None:
            self._t = t_s
            return
        dt = t_s - self._t
        if dt > 0:
            scale = dt / self.params.q_reference_dt_s
            self._state = predict_state(self._state, dt, self.params.q_position * scale, self.params.q_velocity * scale)
            self._t = t_s

    def _apply(self, entry: _Entry) -> None:
        self._predict_to(entry.t_s)
        if entry.kind == "nav":
            outcome = self._apply_navdata(entry)
        else:
            outcome = self._apply_fix(cast(MarkerFix, entry.payload))
        if entry.outcome != outcome:
            self._count(entry.outcome, outcome)
            entry.outcome = outcome
        entry.snapshot = (self._t, self._state, self._aux)

    def _count(self, before: str | None, after: str) -> None:
        c = self.counters
        for outcome, sign in ((before, -1), (after, +1)):
            counted = _COUNTED.get(outcome)
            if counted is None:
                counted = _COUNTED[outcome] = _counted(outcome)
            for name in counted:
                setattr(c, name, getattr(c, name) + sign)

    def _apply_navdata(self, entry: _Entry) -> str:
        p = self.params
        nav = cast(NavSample, entry.payload)
        aux = self._aux
        if entry.level_velocity is None:
            entry.level_velocity = _level_velocity(nav)
        lx, ly, lz = entry.level_velocity
        yaw_g = nav.yaw_rad + aux.yaw_offset_rad
        c, s = math.cos(yaw_g), math.sin(yaw_g)
        velocity_g = (c * lx - s * ly, s * lx + c * ly, lz)  # eq. 9: R(psi) R(theta) R(phi) V_B
        height = nav.height_m
        if p.height_mode == "paper_eq23" and aux.vision_height is not None:
            t_v, z_v = aux.vision_height
            if nav.t_capture_s - t_v <= p.eq23_max_vision_age_s:
                height = p.height_weight_ultrasound * nav.height_m + p.height_weight_vision * z_v  # eq. 23
        self._aux = aux._replace(last_nav=nav)
        updated = update_navdata(self._state, (height, *velocity_g), self._r_navdata, p.gate_chi2_navdata)
        if updated is None:
            return "nav_rejected"
        self._state = updated
        if p.disturbance.enabled:
            self._learn_disturbance(nav, yaw_g, velocity_g)
        return "nav_fused"

    def _learn_disturbance(self, nav: NavSample, yaw_g_rad: float, flow_g: tuple[float, float, float]) -> None:
        """The disturbance state carried to the sample on its attitude, then updated by its flow;
        started when the drone flies above min_height_m, frozen below (the floor holds it)."""
        p = self.params.disturbance
        d = self._aux.disturbance
        if not (nav.airborne and nav.height_m >= p.min_height_m):
            return
        gain, tau_v, flow_scale = self._drone_model
        thrust = thrust_direction_g(nav.roll_rad, nav.pitch_rad, yaw_g_rad)
        variance = p.measurement_std_m_s**2
        if d is None:
            velocity = (flow_g[0] / flow_scale, flow_g[1] / flow_scale)
            d = DisturbanceState(nav.t_capture_s, velocity, (0.0, 0.0), variance / flow_scale**2, 0.0,
                                 p.initial_std_m_s**2, thrust)
        else:
            d = predict_disturbance(d, nav.t_capture_s, thrust, (gain, tau_v), p)
            d = update_disturbance(d, (flow_g[0], flow_g[1]), flow_scale, variance)
        self._aux = self._aux._replace(disturbance=d)

    def _nav_yaw_at(self, t_s: float) -> float:
        """Navdata yaw at a fix's capture time, from the reports captured up to it only (so the
        answer does not depend on whether later reports arrived first), extrapolated by their rate."""
        samples = self._nav_yaw
        i = bisect.bisect_right(samples, (t_s, math.inf))
        if i == 0:
            return samples[0][1] if samples else 0.0
        t1, y1 = samples[i - 1]
        if i < 2:
            return y1
        t0, y0 = samples[i - 2]
        rate = wrap_angle(y1 - y0) / (t1 - t0) if t1 > t0 else 0.0
        return y1 + rate * min(t_s - t1, self.params.marker_timeout_s)

    def _nav_yaw_rate(self) -> float:
        """The heading's rate over the last two navdata reports (to extrapolate yaw to now)."""
        if len(self._nav_yaw) < 2:
            return 0.0
        (t0, y0), (t1, y1) = self._nav_yaw[-2], self._nav_yaw[-1]
        return wrap_angle(y1 - y0) / (t1 - t0) if t1 > t0 else 0.0

    def _vision_noise(self, height_m: float) -> tuple[float, float]:
        p = self.params
        h = max(height_m, 0.0)
        lateral = max(p.vision_min_std_m, p.vision_lateral_std_per_m * h)
        return lateral, max(p.vision_min_std_m, p.vision_height_std_per_m * h)

    def _turn_velocity(self, angle_rad: float) -> None:
        """Re-express the velocity after the assumed G turned by `angle_rad` about z."""
        if angle_rad == 0.0:
            return
        self._state = turn_velocity(self._state, angle_rad)
        if self._aux.disturbance is not None:
            self._aux = self._aux._replace(disturbance=turn_disturbance(self._aux.disturbance, angle_rad))

    def _apply_fix(self, fix: MarkerFix) -> str:
        p = self.params
        aux = self._aux
        px, py, pz = np.asarray(fix.position_g_m, dtype=np.float64).tolist()
        sigma_lateral, sigma_height = self._vision_noise(pz)
        yaw_nav = self._nav_yaw_at(fix.t_capture_s)
        if not aux.vision_locked or aux.rejections_in_row >= p.resnap_after_rejections:
            return self._snap(fix, (px, py, pz), yaw_nav, sigma_lateral, sigma_height)
        yaw_offset = aux.yaw_offset_rad
        yaw_error = wrap_angle(fix.yaw_rad - yaw_nav - yaw_offset)
        yaw_rejected = abs(yaw_error) > p.yaw_gate_rad
        if not yaw_rejected:
            step = p.yaw_offset_gain * yaw_error
            self._turn_velocity(step)
            aux = self._aux  # the disturbance turned with the velocity
            yaw_offset = wrap_angle(yaw_offset + step)
        lateral = sigma_lateral**2
        if p.height_mode == "fused":
            updated = update_vision(self._state, (px, py, pz), (lateral, lateral, sigma_height**2), p.gate_chi2_vision)
        else:
            updated = update_vision(self._state, (px, py), (lateral, lateral), p.gate_chi2_vision)
        if updated is not None:
            self._state = updated
            self._aux = aux._replace(yaw_offset_rad=yaw_offset, last_fix_t_s=fix.t_capture_s,
                                     vision_height=(fix.t_capture_s, pz), rejections_in_row=0)
            outcome = "fix_fused"
        else:
            self._aux = aux._replace(yaw_offset_rad=yaw_offset, rejections_in_row=aux.rejections_in_row + 1)
            outcome = "fix_rejected"
        return "yaw_rejected+" + outcome if yaw_rejected else outcome

    def _snap(self, fix: MarkerFix, position: tuple, yaw_nav: float, sigma_lateral: float, sigma_height: float) -> str:
        """Adopt the fix as the truth about G: position reset, velocity turned, no transient."""
        aux = self._aux
        offset = wrap_angle(fix.yaw_rad - yaw_nav)
        self._turn_velocity(wrap_angle(offset - aux.yaw_offset_rad))
        aux = self._aux  # the disturbance turned with the velocity
        s = self._state
        lateral = sigma_lateral**2
        # Rows and columns of x, y (and z when fused) zeroed, their variances the fix's.
        xy = (lateral, 0.0, 0.0, 0.0, lateral, 0.0, 0.0, *s[13:16])
        if self.params.height_mode == "fused":
            self._state = (*position, *s[3:6], *xy, sigma_height**2, 0.0, s[18])
        else:
            self._state = (position[0], position[1], *s[2:6], *xy, *s[16:19])
        self._aux = aux._replace(
            yaw_offset_rad=offset,
            vision_locked=True,
            last_fix_t_s=fix.t_capture_s,
            vision_height=(fix.t_capture_s, position[2]),
            rejections_in_row=0,
            frame_resets=aux.frame_resets + 1,
        )
        return "snap"


def _transition(dt: float) -> np.ndarray:
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)  # eq. 4
    return f
