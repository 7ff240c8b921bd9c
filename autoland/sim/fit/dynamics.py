"""Per-axis fits of the flight model: the pure model's response to the recorded commands (or to the
measured tilt), simulated on the grid, against what the drone did. Pure: arrays in, results out.

Each loop of the simulated drone is a first-order lag, integrated exactly over a grid step:
    tilt      roll -> clip(gain * pcmd.roll), pitch -> -clip(gain * pcmd.pitch), lag tau_tilt,
              the command `dead time` late
    drag      dv_G/dt = (K f_xy(roll, pitch, yaw) - v_G) / tau_v
    vertical  vz -> climb rate * gaz, lag tau_z, dead time
    yaw       yaw rate -> -yaw rate max * pcmd.yaw, lag tau_yaw, dead time
    own hover (flag 0) pitch -> asin(-k v_x), roll -> asin(k v_y) of the measured body velocity,
              lag tau_tilt; the true speed then decays with the loop's slower pole
Each fit simulates only where its loop is in charge (airborne, the flag steady for SETTLE_S), is
restarted from the measurement at the start of each such stretch, and scores the residual there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autoland.sim.fit.leastsq import LeastSquaresResult, least_squares
from autoland.sim.fit.signals import CommandGrid, MotionGrid
from autoland.sim.flight_model import GAZ_RELEASED

MIN_ACTIVE_S = 2.0  # chosen: an axis needs this much data where its loop is in charge
MAX_RELATIVE_STD = 0.25  # chosen: a constant known worse than this is not reported as identified
MAX_DEAD_TIME_STD_S = 0.05  # chosen: the same for a dead time (it may be near 0)
MIN_VARIANCE_EXPLAINED = 0.3  # chosen: a worse axis fit identifies nothing
_DEAD_TIME_STARTS_S = (0.05, 0.15, 0.3)  # the dead-time fits start from each, keep the best
_MAX_DEAD_TIME_S = 0.8
VERTICAL_SUBSTEPS = 4
MIN_RELEASES = 3  # chosen: gaz released this often inside the flag-1 stretches fits the altitude hold
HOVER_SETTLE_S = 0.06  # chosen: three grid steps after the hover flag takes effect


@dataclass(frozen=True)
class Estimate:
    """One fitted constant."""

    name: str  # e.g. "tilt_time_constant_s"
    value: float
    std: float  # 1-sigma
    identified: bool
    note: str = ""

    @property
    def relative_std(self) -> float:
        return self.std / abs(self.value) if self.value else math.inf


@dataclass
class AxisFit:
    """One loop's fit: its constants, how much better than doing nothing it explains the data."""

    axis: str  # "tilt", "horizontal", "vertical", "yaw", "hover"
    identified: bool
    reason: str  # why not, or what the data held
    active_s: float = 0.0
    variance_explained: float | None = None  # 1 - SSR(model) / SSR(do nothing)
    rms_residual: float | None = None
    rms_do_nothing: float | None = None
    unit: str = ""
    estimates: list[Estimate] = field(default_factory=list)
    # for the plots: time, measured, fitted (nan outside the fitted stretches), of the first output
    t_s: np.ndarray | None = None
    measured: np.ndarray | None = None
    fitted: np.ndarray | None = None

    def estimate(self, name: str) -> Estimate | None:
        return next((e for e in self.estimates if e.name == name), None)


@dataclass(frozen=True)
class Assumptions:
    """What the fits take as known when the data do not give it (the configured model's values)."""

    tilt_gain_rad: float  # per unit roll/pitch command
    tilt_limit_rad: float
    tilt_time_constant_s: float
    dead_time_s: float  # the whole: the link's command delay and the firmware's dead time
    link_delay_s: float  # the link's part (scenario.command_delay_s)
    velocity_per_sin_tilt_m_s: float
    velocity_time_constant_s: float
    climb_rate_m_s: float  # per unit gaz
    vertical_time_constant_s: float
    altitude_hold_gain_1_s: float  # gaz released (flag 1): climb rate per metre below the held height
    yaw_rate_rad_s: float  # per unit yaw command
    yaw_rate_time_constant_s: float
    hover_brake_gain: float  # flag 0: tilt per measured speed, in units of the drag
    flow_scale: float  # the optical flow's reading / the true velocity


# -- the pure model's loops ---------------------------------------------------------------------


def lag_response(target: np.ndarray, alpha: float, measured: np.ndarray, active: np.ndarray) -> np.ndarray:
    """y_k+1 = y_k + (target_k - y_k) * alpha where active[k+1] (and active[k]); elsewhere y = measured:
    each active stretch starts from the measurement."""
    y = measured.astype(float).tolist()
    tgt = target.tolist()
    act = active.tolist()
    for k in range(len(y) - 1):
        if act[k + 1] and act[k]:
            y[k + 1] = y[k] + (tgt[k] - y[k]) * alpha
    return np.asarray(y)


def _alpha(step_s: float, tau_s: float) -> float:
    return 1.0 - math.exp(-step_s / max(tau_s, 1e-6))


def stretch_starts(active: np.ndarray) -> np.ndarray:
    """(N,) the index of the first sample of the active stretch each sample is in (-1 outside)."""
    start = np.full(active.shape, -1)
    current = -1
    for k, flag in enumerate(active.tolist()):
        if flag and (k == 0 or not active[k - 1]):
            current = k
        start[k] = current if flag else -1
    return start


def _do_nothing(measured: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The measurement held at the start of each stretch: a model that predicts no response."""
    starts = stretch_starts(active)
    out = measured.astype(float).copy()
    inside = starts >= 0
    out[inside] = measured[starts[inside]]
    return out


def _scored(active: np.ndarray) -> np.ndarray:
    """The samples a residual is taken at: active and not the first of a stretch."""
    scored = active.copy()
    scored[1:] &= active[:-1]
    scored[0] = False
    return scored


# -- the fits -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Problem:
    residual: Callable[[np.ndarray], np.ndarray]
    x0: list[float]
    lower: list[float]
    upper: list[float]
    steps: list[float]
    dead_time_index: int | None  # which parameter is a dead time (multi-start), if any


def _solve(problem: _Problem) -> LeastSquaresResult:
    if problem.dead_time_index is None:
        return least_squares(problem.residual, problem.x0, problem.lower, problem.upper, problem.steps)
    best: LeastSquaresResult | None = None
    for start in _DEAD_TIME_STARTS_S:
        x0 = list(problem.x0)
        x0[problem.dead_time_index] = start
        result = least_squares(problem.residual, x0, problem.lower, problem.upper, problem.steps)
        if best is None or result.cost < best.cost:
            best = result
    assert best is not None  # _DEAD_TIME_STARTS_S is not empty
    return best


def _judge(
    fit: AxisFit,
    names: list[str],
    result: LeastSquaresResult,
    nothing_residuals: np.ndarray,
    kept: set[str],
    notes: dict[str, str] | None = None,
) -> None:
    """Fill `fit` from the solution: variance explained, and which constants count as identified."""
    ssr = result.cost
    ss0 = float(nothing_residuals @ nothing_residuals)
    n = max(1, result.residuals.size)
    fit.variance_explained = 1.0 - ssr / ss0 if ss0 > 0.0 else None
    fit.rms_residual = math.sqrt(ssr / n)
    fit.rms_do_nothing = math.sqrt(ss0 / n)
    good_fit = fit.variance_explained is not None and fit.variance_explained >= MIN_VARIANCE_EXPLAINED
    if not good_fit:
        fit.identified = False
        fit.reason = (
            f"the model explains {100 * (fit.variance_explained or 0.0):.0f} % of the variance "
            f"(< {100 * MIN_VARIANCE_EXPLAINED:.0f} %)"
        )
    for name, value, std in zip(names, result.x, result.std, strict=True):
        if name not in kept:
            continue
        if name.endswith("dead_time_s"):
            precise = bool(np.isfinite(std) and std <= MAX_DEAD_TIME_STD_S)
        else:
            precise = bool(np.isfinite(std) and value != 0.0 and std / abs(value) <= MAX_RELATIVE_STD)
        note = (notes or {}).get(name, "")
        if good_fit and not precise:
            note = (note + "; " if note else "") + "too uncertain"
        fit.estimates.append(Estimate(name, float(value), float(std), good_fit and precise, note))


def _not_enough(axis: str, active: np.ndarray, step_s: float, excitation: float, needed: float, what: str,
                unit: str) -> AxisFit | None:
    active_s = float(active.sum()) * step_s
    if active_s < MIN_ACTIVE_S:
        return AxisFit(axis, False, f"{active_s:.1f} s where this loop is in charge (< {MIN_ACTIVE_S:.0f} s)",
                       active_s=active_s, unit=unit)
    if not excitation >= needed:
        return AxisFit(axis, False, f"no excitation: {what} std {excitation:.3g} (< {needed:.3g})",
                       active_s=active_s, unit=unit)
    return None


def _std(values: np.ndarray, where: np.ndarray) -> float:
    return float(np.std(values[where])) if where.any() else 0.0


def _plot_series(fit: AxisFit, motion: MotionGrid, measured: np.ndarray, fitted: np.ndarray,
                 active: np.ndarray) -> None:
    fit.t_s = motion.t_s
    fit.measured = measured
    fit.fitted = np.where(active, fitted, np.nan)


def fit_tilt(commands: CommandGrid, motion: MotionGrid, assumed: Assumptions) -> AxisFit:
    """Gain per unit command, lag and dead time of roll and pitch (flag 1), with a level offset each."""
    step = float(motion.t_s[1] - motion.t_s[0])
    active = motion.airborne & commands.flag_steady(hover=False)
    flown = active[1:]
    excitation = max(_std(commands.delayed_mean("roll", 0.0), flown), _std(commands.delayed_mean("pitch", 0.0), flown))
    skip = _not_enough("tilt", active, step, excitation, 0.01, "roll/pitch command", "rad")
    if skip is not None:
        return skip
    scored = _scored(active)
    limit = assumed.tilt_limit_rad

    def simulate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        gain, tau, dead, roll0, pitch0 = x
        alpha = _alpha(step, tau)
        roll_t = np.clip(gain * commands.delayed_mean("roll", dead), -limit, limit) + roll0
        pitch_t = -np.clip(gain * commands.delayed_mean("pitch", dead), -limit, limit) + pitch0
        return (lag_response(roll_t, alpha, motion.roll_rad, active),
                lag_response(pitch_t, alpha, motion.pitch_rad, active))

    def residual(x: np.ndarray) -> np.ndarray:
        roll, pitch = simulate(x)
        return np.concatenate([(roll - motion.roll_rad)[scored], (pitch - motion.pitch_rad)[scored]])

    names = ["tilt_gain_rad", "tilt_time_constant_s", "dead_time_s", "roll_offset_rad", "pitch_offset_rad"]
    problem = _Problem(
        residual,
        [assumed.tilt_gain_rad, assumed.tilt_time_constant_s, assumed.dead_time_s, 0.0, 0.0],
        [1e-3, 0.005, 0.0, -0.2, -0.2],
        [1.5, 2.0, _MAX_DEAD_TIME_S, 0.2, 0.2],
        [1e-4, 1e-3, 2e-3, 1e-5, 1e-5],
        dead_time_index=2,
    )
    result = _solve(problem)
    nothing = np.concatenate([
        (_do_nothing(motion.roll_rad, active) - motion.roll_rad)[scored],
        (_do_nothing(motion.pitch_rad, active) - motion.pitch_rad)[scored],
    ])
    fit = AxisFit("tilt", True, "roll and pitch under PCMD flag 1", active_s=float(active.sum()) * step, unit="rad")
    _judge(fit, names, result, nothing, {"tilt_gain_rad", "tilt_time_constant_s", "dead_time_s"})
    roll, pitch = simulate(result.x)
    pitch_excited = _std(commands.delayed_mean("pitch", 0.0), flown) >= _std(commands.delayed_mean("roll", 0.0), flown)
    if pitch_excited:
        _plot_series(fit, motion, motion.pitch_rad, pitch, active)
    else:
        _plot_series(fit, motion, motion.roll_rad, roll, active)
    return fit


def horizontal_force_g(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 2) the thrust direction's horizontal part in G, R_GB e_z (the simulated drone's f_xy)."""
    cr, sr = np.cos(roll), np.sin(roll)
    sp = np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr], axis=1)


def fit_horizontal(motion: MotionGrid, assumed: Assumptions) -> AxisFit:
    """K and tau_v of dv_G/dt = (K f_xy - v_G)/tau_v from the measured attitude, with a level
    offset per axis (an IMU's trim error, a draught)."""
    step = float(motion.t_s[1] - motion.t_s[0])
    active = motion.airborne.copy()
    force0 = horizontal_force_g(motion.roll_rad, motion.pitch_rad, motion.yaw_rad)
    excitation = float(np.max(np.std(force0[active], axis=0))) if active.any() else 0.0
    skip = _not_enough("horizontal", active, step, excitation, 0.005, "sin(tilt)", "m/s")
    if skip is not None:
        return skip
    scored = _scored(active)
    vx, vy = motion.velocity_g_m_s[:, 0], motion.velocity_g_m_s[:, 1]

    def simulate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        gain, tau, roll0, pitch0 = x
        force = horizontal_force_g(motion.roll_rad + roll0, motion.pitch_rad + pitch0, motion.yaw_rad)
        mean_force = 0.5 * (force[1:] + force[:-1])  # over each step: the attitude is measured at both ends
        alpha = _alpha(step, tau)
        return (lag_response(gain * mean_force[:, 0], alpha, vx, active),
                lag_response(gain * mean_force[:, 1], alpha, vy, active))

    def residual(x: np.ndarray) -> np.ndarray:
        sx, sy = simulate(x)
        return np.concatenate([(sx - vx)[scored], (sy - vy)[scored]])

    names = ["velocity_per_sin_tilt_m_s", "velocity_time_constant_s", "roll_offset_rad", "pitch_offset_rad"]
    problem = _Problem(
        residual,
        [assumed.velocity_per_sin_tilt_m_s, assumed.velocity_time_constant_s, 0.0, 0.0],
        [0.5, 0.05, -0.2, -0.2],
        [100.0, 30.0, 0.2, 0.2],
        [1e-3, 1e-3, 1e-5, 1e-5],
        dead_time_index=None,
    )
    result = _solve(problem)
    nothing = np.concatenate([
        (_do_nothing(vx, active) - vx)[scored], (_do_nothing(vy, active) - vy)[scored],
    ])
    fit = AxisFit("horizontal", True, f"velocity in G against the {motion.attitude_source}'s tilt",
                  active_s=float(active.sum()) * step, unit="m/s")
    _judge(fit, names, result, nothing, {"velocity_per_sin_tilt_m_s", "velocity_time_constant_s"})
    sx, sy = simulate(result.x)
    if np.std(vx[active]) >= np.std(vy[active]):
        _plot_series(fit, motion, vx, sx, active)
    else:
        _plot_series(fit, motion, vy, sy, active)
    return fit


def vertical_response(gaz: np.ndarray, climb_rate: float, tau_s: float, hold_gain: float, step_s: float,
                      climb_meas: np.ndarray, height_meas: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The climb rate under flag 1 (autoland.sim.flight_model): climb_rate * gaz, or with gaz released
    (0) the hold of the height the drone had when it was released; a first-order lag; restarted from
    the measurement at each active stretch. The hold is a loop through the height: it is integrated
    in the substeps of `gaz` ((N - 1, substeps): when gaz is released matters to a few ms)."""
    substeps = gaz.shape[1]
    h = step_s / substeps
    alpha = _alpha(h, tau_s)
    vz = climb_meas.astype(float).tolist()
    height = height_meas.tolist()
    g = gaz.tolist()
    act = active.tolist()
    z = height[0]
    held = z
    released = False
    for k in range(len(vz) - 1):
        if not (act[k + 1] and act[k]):
            released = False
            continue
        if k == 0 or not act[k - 1]:
            z = height[k]  # a stretch starts from the measurement
        v = vz[k]
        for gaz_now in g[k]:
            hold = abs(gaz_now) <= GAZ_RELEASED
            if hold and not released:
                held = z
            released = hold
            target = hold_gain * (held - z) if hold else climb_rate * gaz_now
            before = v
            v += (target - v) * alpha
            z += 0.5 * (before + v) * h
        vz[k + 1] = v
    return np.asarray(vz)


def _releases(gaz: np.ndarray, active: np.ndarray) -> int:  # gaz: (N - 1,) grid means
    """How often gaz goes to 0 inside an active stretch."""
    released = np.abs(gaz) <= GAZ_RELEASED
    inside = active[1:-1] & active[2:]
    return int(np.sum(released[1:] & ~released[:-1] & inside))


def fit_vertical(commands: CommandGrid, motion: MotionGrid, assumed: Assumptions,
                 dead_time_start_s: float | None = None) -> AxisFit:
    """Climb rate per unit gaz, its lag and dead time (flag 1), and the altitude hold after gaz is
    released when the data release it often enough (else the configured hold gain). The dead time
    starts from `dead_time_start_s` (the tilt's, if known) or from each of _DEAD_TIME_STARTS_S."""
    step = float(motion.t_s[1] - motion.t_s[0])
    active = motion.airborne & commands.flag_steady(hover=False)
    gaz = commands.delayed_mean("gaz", 0.0)
    excitation = _std(gaz, active[1:])
    skip = _not_enough("vertical", active, step, excitation, 0.02, "gaz", "m/s")
    if skip is not None:
        return skip
    scored = _scored(active)
    vz = motion.climb_rate_m_s
    fit_hold = _releases(gaz, active) >= MIN_RELEASES

    def simulate(x: np.ndarray) -> np.ndarray:
        rate, tau, dead = x[:3]
        hold = x[3] if fit_hold else assumed.altitude_hold_gain_1_s
        gaz_fine = commands.delayed_substep_means("gaz", dead, VERTICAL_SUBSTEPS)
        return vertical_response(gaz_fine, rate, tau, hold, step, vz, motion.height_m, active)

    def residual(x: np.ndarray) -> np.ndarray:
        return (simulate(x) - vz)[scored]

    names = ["climb_rate_m_s", "vertical_time_constant_s", "vertical_dead_time_s"]
    x0 = [assumed.climb_rate_m_s, assumed.vertical_time_constant_s,
          assumed.dead_time_s if dead_time_start_s is None else dead_time_start_s]
    lower, upper, steps = [0.01, 0.005, 0.0], [10.0, 10.0, _MAX_DEAD_TIME_S], [1e-4, 1e-3, 2e-3]
    if fit_hold:
        names.append("altitude_hold_gain_1_s")
        x0.append(assumed.altitude_hold_gain_1_s)
        lower.append(0.0)
        upper.append(50.0)
        steps.append(1e-3)
    result = _solve(_Problem(residual, x0, lower, upper, steps,
                             dead_time_index=2 if dead_time_start_s is None else None))
    nothing = (_do_nothing(vz, active) - vz)[scored]
    fit = AxisFit("vertical", True, "climb rate under PCMD flag 1" + (", gaz released" if fit_hold else ""),
                  active_s=float(active.sum()) * step, unit="m/s")
    _judge(fit, names, result, nothing, set(names))
    if not fit_hold:
        fit.estimates.append(Estimate("altitude_hold_gain_1_s", assumed.altitude_hold_gain_1_s, math.nan, False,
                                      f"gaz released {_releases(gaz, active)} times (< {MIN_RELEASES}): "
                                      "the configured hold"))
    _plot_series(fit, motion, vz, simulate(result.x), active)
    return fit


def fit_yaw(commands: CommandGrid, motion: MotionGrid, assumed: Assumptions,
            dead_time_start_s: float | None = None) -> AxisFit:
    """Yaw rate per unit yaw command, its lag and dead time (flag 1); the dead time starts as in
    `fit_vertical`."""
    step = float(motion.t_s[1] - motion.t_s[0])
    active = motion.airborne & commands.flag_steady(hover=False)
    yaw_cmd = commands.delayed_mean("yaw", 0.0)
    excitation = _std(yaw_cmd, active[1:])
    skip = _not_enough("yaw", active, step, excitation, 0.02, "yaw command", "rad/s")
    if skip is not None:
        return skip
    # Scored on the yaw turned over each grid step against the model's mean rate over that step
    # (exact for a first-order lag): a yaw rate from differences over several samples would add lag.
    steps = active[:-1] & active[1:]
    rate_meas = motion.yaw_rate_rad_s
    turned = motion.yaw_step_rate_rad_s

    def simulate(x: np.ndarray) -> np.ndarray:
        rate, tau, dead = x
        target = -rate * commands.delayed_mean("yaw", dead)
        at_points = lag_response(target, _alpha(step, tau), rate_meas, active)
        return target + (at_points[:-1] - target) * (tau / step) * _alpha(step, tau)

    def residual(x: np.ndarray) -> np.ndarray:
        return (simulate(x) - turned)[steps]

    names = ["yaw_rate_rad_s", "yaw_rate_time_constant_s", "yaw_dead_time_s"]
    problem = _Problem(
        residual,
        [assumed.yaw_rate_rad_s, assumed.yaw_rate_time_constant_s,
         assumed.dead_time_s if dead_time_start_s is None else dead_time_start_s],
        [0.01, 0.005, 0.0],
        [20.0, 5.0, _MAX_DEAD_TIME_S],
        [1e-4, 1e-3, 2e-3],
        dead_time_index=2 if dead_time_start_s is None else None,
    )
    result = _solve(problem)
    nothing = (_do_nothing(rate_meas, active)[:-1] - turned)[steps]
    fit = AxisFit("yaw", True, "yaw rate under PCMD flag 1", active_s=float(active.sum()) * step, unit="rad/s")
    _judge(fit, names, result, nothing, set(names))
    _plot_series(fit, motion, rate_meas, np.append(simulate(result.x), np.nan), active)
    return fit


def brake_time_constant_s(loop_gain: float, velocity_time_constant_s: float, tilt_time_constant_s: float) -> float:
    """The own hover's braking time constant: the slower pole of tau_v tau_t p^2 + (tau_v + tau_t) p + 1 + L
    (L the braking gain on the true speed, autoland.sim.flight_model.FlightModel.hover_brake_gain);
    nan when the poles are complex (the speed rings, no single time constant)."""
    tau_v, tau_t = velocity_time_constant_s, tilt_time_constant_s
    discriminant = (tau_v + tau_t) ** 2 - 4.0 * (1.0 + loop_gain) * tau_v * tau_t
    if discriminant < 0.0:
        return math.nan
    return ((tau_v + tau_t) + math.sqrt(discriminant)) / (2.0 * (1.0 + loop_gain))


def fit_hover(commands: CommandGrid, motion: MotionGrid, assumed: Assumptions, tilt_time_constant_s: float,
              velocity_per_sin_tilt_m_s: float, velocity_time_constant_s: float, dead_time_s: float,
              flow_scale: float) -> AxisFit:
    """The own hover's braking (flag 0): the tilt it commands per unit measured velocity, k, from the
    tilt's response (lag `tilt_time_constant_s`, fitted or assumed); hover_brake_gain = k K. The
    braking is over within a second: the fit starts HOVER_SETTLE_S after the flag's dead time."""
    step = float(motion.t_s[1] - motion.t_s[0])
    active = motion.airborne & commands.flag_steady(hover=True, window_s=dead_time_s + HOVER_SETTLE_S)
    v_body = motion.braked_velocity_body_m_s
    excitation = float(np.max(np.std(v_body[active[1:], :2], axis=0))) if active[1:].any() else 0.0
    skip = _not_enough("hover", active, step, excitation, 0.03, "measured speed (m/s)", "rad")
    if skip is not None:
        return skip
    scored = _scored(active)
    alpha = _alpha(step, tilt_time_constant_s)
    smax = math.sin(assumed.tilt_limit_rad)

    def simulate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, roll0, pitch0 = x
        pitch_t = np.arcsin(np.clip(-k * v_body[:, 0], -smax, smax)) + pitch0
        roll_t = np.arcsin(np.clip(k * v_body[:, 1], -smax, smax)) + roll0
        return (lag_response(roll_t, alpha, motion.roll_rad, active),
                lag_response(pitch_t, alpha, motion.pitch_rad, active))

    def residual(x: np.ndarray) -> np.ndarray:
        roll, pitch = simulate(x)
        return np.concatenate([(roll - motion.roll_rad)[scored], (pitch - motion.pitch_rad)[scored]])

    k0 = assumed.hover_brake_gain / assumed.velocity_per_sin_tilt_m_s
    result = _solve(_Problem(residual, [k0, 0.0, 0.0], [0.0, -0.2, -0.2], [10.0, 0.2, 0.2], [1e-4, 1e-5, 1e-5],
                             dead_time_index=None))
    nothing = np.concatenate([
        (_do_nothing(motion.roll_rad, active) - motion.roll_rad)[scored],
        (_do_nothing(motion.pitch_rad, active) - motion.pitch_rad)[scored],
    ])
    fit = AxisFit("hover", True, "tilt of the own hover (flag 0) against the measured velocity",
                  active_s=float(active.sum()) * step, unit="rad")
    _judge(fit, ["tilt_per_velocity_rad_s_m", "roll_offset_rad", "pitch_offset_rad"], result, nothing,
           {"tilt_per_velocity_rad_s_m"})
    k_est = fit.estimate("tilt_per_velocity_rad_s_m")
    if k_est is not None:
        # The loop's gain on the true speed: the hover brakes on the flow, which reads `flow_scale` of it.
        on_truth = flow_scale if motion.braked_source == "navdata" else 1.0
        gain = k_est.value * velocity_per_sin_tilt_m_s
        fit.estimates.append(Estimate("hover_brake_gain", gain, k_est.std * velocity_per_sin_tilt_m_s, False,
                                      f"k K, K = {velocity_per_sin_tilt_m_s:.3g} m/s, on the measured speed"))

        def braking(k: float) -> float:
            return brake_time_constant_s(k * velocity_per_sin_tilt_m_s * on_truth, velocity_time_constant_s,
                                         tilt_time_constant_s)

        tau = braking(k_est.value)
        slope = (braking(k_est.value * 1.001) - tau) / (k_est.value * 0.001) if k_est.value > 0 else math.nan
        tau_std = abs(slope) * k_est.std
        fit.estimates.append(Estimate("hover_brake_time_constant_s", tau, tau_std, k_est.identified and
                                      math.isfinite(tau), "the true speed's decay: the slower pole of the loop"))
    roll, pitch = simulate(result.x)
    if np.std(v_body[active[1:], 0]) >= np.std(v_body[active[1:], 1]):
        _plot_series(fit, motion, motion.pitch_rad, pitch, active)
    else:
        _plot_series(fit, motion, motion.roll_rad, roll, active)
    return fit
