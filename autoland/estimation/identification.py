"""The drone identified in flight, from what the station receives anyway. Pure: time is passed in.

Three fits, each an output-error fit over a grid of the time constants and delays (the gains are
linear in the model, solved by least squares at each grid point), refined by a parabola through the
best point and its neighbours:

- **command -> tilt**: the PCMD roll/pitch sent (zero-order hold) through a dead time and a
  first-order lag, times a gain, against the navdata roll/pitch at their *receive* times. The delay
  found is the whole loop, command sent to navdata received; the command dead time is that minus
  the configured navdata delay (the same convention the station uses to date navdata, so the
  controller's prediction is consistent with the estimator's clock). Samples near a hover command
  (flag 0: the firmware's own hover tilts against its flow) are left out.
- **video delay**: the marker centre's direction in the image (atan of its offset over the focal
  length) turns with the drone's tilt, with its translation over the height and, about the
  optical axis, with its yaw. Band-passed (a centred mean over ±1 frame minus one over ±0.1 s:
  the translation, a double integral of the tilt, is mostly stopped), it is regressed on the
  navdata roll and pitch, on the translation that tilt drives (g sin(tilt) through the drag's lag,
  integrated twice, over the height) and on the navdata yaw times the marker's offset, band-passed
  the same way and taken `lag` earlier. The lag with the least residual (a parabola through its
  neighbours) is the video's delay relative to navdata; the video delay is that plus the
  configured navdata delay (again the station's convention).
- **tilt -> velocity**: the navdata velocity (heading frame) against the first-order response of
  the tilt's horizontal thrust, K sin(tilt) through tau_v, with a constant per axis (wind, flow
  bias): gives the flow-measured K (flow scale times K) and tau_v. The flow scale is the
  flow-integrated displacement over the vision-measured one, between fixes ~1 s apart.

Every value has its uncertainty (1 sigma: least-squares covariance or the residual's curvature,
inflated for the residual's correlation), a sanity range and a minimum excitation; a value not
identified keeps the configured one and says why (`IdentifiedValue.reason`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autoland.types import MarkerFix, NavSample, PilotCommand

if TYPE_CHECKING:
    from autoland.estimation.params import IdentificationParams

_GRID_STEP_S = 0.005  # the command's zero-order hold is simulated on this grid
_MIN_SAMPLES = 30  # fewer samples in a fit: not identified
# The video fit's band (the same for image and navdata): a centred mean over ±1 frame at 30 fps
# (the attitude noise) minus one over ±0.1 s (the translation: its image motion, a double integral
# of the tilt, is ω² below the tilt's at short periods). Measured on the drawn drones of the tuning
# seeds 1001-1020 (tests/test_identification.py's lock-step worlds): a plain high-pass over ±0.25 s
# let the translation through (3x the tilt's image motion there) and put the delay 30 ms low on
# average (median error 25 ms); this band: all 20 identified, median error 5.0 ms, mean +2.2 ms,
# largest 11.8 ms.
_LOW_PASS_HALF_WINDOW_S = 0.035
_HIGH_PASS_HALF_WINDOW_S = 0.1
_GRAVITY_M_S2 = 9.81
_SEGMENT_GAP_S = 0.4  # fixes further apart start a new segment

_STATUS_FIELDS = (("dead_time_s", "dead", 1000.0, "ms"), ("tilt_gain_rad", "gain", 180.0 / math.pi, "deg"),
                  ("tilt_time_constant_s", "lag", 1000.0, "ms"), ("video_delay_s", "video", 1000.0, "ms"),
                  ("velocity_gain_m_s", "K", 1.0, ""), ("velocity_time_constant_s", "tau_v", 1.0, "s"),
                  ("flow_scale", "flow", 1.0, ""))
NAMES = ("dead_time_s", "tilt_gain_rad", "tilt_time_constant_s", "video_delay_s", "velocity_gain_m_s",
         "velocity_time_constant_s", "flow_scale")


@dataclass(frozen=True)
class IdentifiedValue:
    """One constant of the drone: `value` is what to use (the estimate if identified, else the
    configured one); `estimate` and `std` are the fit's, even when the value was refused."""

    value: float
    configured: float
    identified: bool
    std: float | None = None
    estimate: float | None = None
    reason: str = ""

    def to_dict(self, digits: int = 4) -> dict:
        def r(v: float | None) -> float | None:
            return None if v is None or not math.isfinite(v) else round(float(v), digits)

        return {"value": r(self.value), "std": r(self.std), "configured": r(self.configured),
                "identified": self.identified, "estimate": r(self.estimate), "reason": self.reason}


@dataclass(frozen=True)
class Identification:
    """The drone as identified at `t_s` (None: before the first fit)."""

    t_s: float | None
    dead_time_s: IdentifiedValue  # command sent -> tilt starts, with navdata dated by its configured delay
    tilt_gain_rad: IdentifiedValue  # tilt per unit PCMD roll/pitch (small commands)
    tilt_time_constant_s: IdentifiedValue
    video_delay_s: IdentifiedValue  # frame capture -> receive, with navdata dated by its configured delay
    velocity_gain_m_s: IdentifiedValue  # K: steady speed per unit sin(tilt)
    velocity_time_constant_s: IdentifiedValue  # tau_v
    flow_scale: IdentifiedValue  # optical-flow speed per true speed

    def values(self) -> dict[str, IdentifiedValue]:
        return {name: getattr(self, name) for name in NAMES}

    def to_dict(self) -> dict:
        out: dict = {"t_s": None if self.t_s is None else round(self.t_s, 3)}
        out.update({name: value.to_dict() for name, value in self.values().items()})
        return out

    @property
    def command_velocity_model(self) -> tuple[float, float]:
        """(steady speed per unit command m/s, tau_v s): the strategies' model of the drone."""
        gain = self.velocity_gain_m_s.value * math.sin(self.tilt_gain_rad.value)
        return gain, self.velocity_time_constant_s.value

    def summary_line(self) -> str:
        """One line for the status output: identified values, configured ones in brackets."""
        parts = []
        for name, short, scale, unit in _STATUS_FIELDS:
            v = getattr(self, name)
            text = f"{v.value * scale:.3g}{unit}"
            parts.append(f"{short} {text}" if v.identified else f"{short} [{text}]")
        return "id " + " ".join(parts)


def configured_identification(params: IdentificationParams, *, dead_time_s: float, video_delay_s: float,
                              reason: str = "not identified yet") -> Identification:
    """Every value the configured one."""
    n = params.nominal
    configured = {
        "dead_time_s": dead_time_s, "tilt_gain_rad": n.tilt_gain_rad, "tilt_time_constant_s": n.tilt_time_constant_s,
        "video_delay_s": video_delay_s, "velocity_gain_m_s": n.velocity_gain_m_s,
        "velocity_time_constant_s": n.velocity_time_constant_s, "flow_scale": n.flow_scale,
    }
    return Identification(None, **{k: IdentifiedValue(v, v, False, reason=reason) for k, v in configured.items()})


# ----------------------------------------------------------------------------- fitting helpers


@dataclass(frozen=True)
class Fit:
    """One fit's estimates (by name) with their standard deviations, and the sample count."""

    estimates: dict[str, float]
    stds: dict[str, float]
    samples: int
    excitation: float  # what the fit had to go on (its own unit, compared to a minimum)
    note: str = ""


def _correlation_inflation(residual: np.ndarray) -> float:
    """sqrt((1 + rho) / (1 - rho)), rho the lag-1 autocorrelation: samples that are not independent."""
    if residual.size < 3:
        return 1.0
    r = residual - residual.mean()
    denominator = float(r @ r)
    if denominator <= 0.0:
        return 1.0
    rho = min(0.95, max(0.0, float(r[1:] @ r[:-1]) / denominator))
    return math.sqrt((1.0 + rho) / (1.0 - rho))


def _window_correlation_inflation(residual: np.ndarray, max_lag: int) -> float:
    """sqrt(1 + 2 sum_k rho_k), k = 1..max_lag, per column and averaged: a residual filtered over
    a window of samples is correlated over the whole window, not only from one sample to the next."""
    if residual.shape[0] <= 2 * max_lag + 2:
        return 1.0
    factors = []
    for column in residual.T:
        r = column - column.mean()
        denominator = float(r @ r)
        if denominator <= 0.0:
            continue
        rho = [float(r[k:] @ r[:-k]) / denominator for k in range(1, max_lag + 1)]
        factors.append(max(1.0, 1.0 + 2.0 * sum(rho)))
    return math.sqrt(float(np.mean(factors))) if factors else 1.0


def _parabola_minimum(grid: np.ndarray, cost: np.ndarray, index: int, sigma2: float) -> tuple[float, float]:
    """The minimum through the best grid point and its neighbours, and its 1-sigma half-width (Δ cost = sigma2)."""
    if index <= 0 or index >= grid.size - 1:
        return float(grid[index]), math.inf  # at the end of the searched range: no minimum found
    x0, x1, x2 = grid[index - 1: index + 2]
    y0, y1, y2 = cost[index - 1: index + 2]
    # Through three (possibly unevenly spaced) points.
    denominator = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denominator
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / denominator
    if a <= 0.0:
        return float(x1), float(x2 - x0)
    x_min = float(min(max(-b / (2.0 * a), x0), x2))
    return x_min, math.sqrt(max(sigma2, 1e-30) / a)


def _lag(x: np.ndarray, dt_s: float, tau_s: float, initial: float | None = None) -> np.ndarray:
    """First-order lag of a sampled signal on a uniform grid (exact for a zero-order-held input)."""
    a = math.exp(-dt_s / tau_s)
    y = np.empty_like(x)
    state = float(x[0]) if initial is None else initial
    # Written as a cumulative sum to stay vectorised: y_k = a^k (y_0 + sum_j (1-a) x_j a^-j), in
    # blocks short enough that a^-j stays finite.
    block = max(1, int(20.0 * tau_s / dt_s))
    for start in range(0, x.size, block):
        chunk = x[start: start + block]
        powers = a ** np.arange(1, chunk.size + 1)
        y_chunk = powers * (state + np.cumsum((1.0 - a) * chunk / powers))
        y[start: start + chunk.size] = y_chunk
        state = float(y_chunk[-1])
    return y


def fit_command_to_tilt(commands: np.ndarray, navdata: np.ndarray, p: IdentificationParams) -> Fit | str:
    """Dead time (whole loop: command sent -> navdata received), gain and lag of the tilt.

    commands: rows (t_sent, hover 0/1, roll, pitch) in time order; navdata: rows (t_recv, roll_rad,
    pitch_rad FLU, flying 0/1). Returns a Fit, or the reason it could not.
    """
    if commands.shape[0] < 2 or navdata.shape[0] < _MIN_SAMPLES:
        return "too few commands or navdata"
    t0, t1 = float(commands[0, 0]), float(navdata[-1, 0])
    grid_t = np.arange(t0, t1 + _GRID_STEP_S, _GRID_STEP_S)
    held = np.searchsorted(commands[:, 0], grid_t, side="right") - 1
    hover = commands[held, 1]
    u_roll = np.where(hover > 0.5, 0.0, np.clip(commands[held, 2], -1.0, 1.0))
    u_pitch = np.where(hover > 0.5, 0.0, -np.clip(commands[held, 3], -1.0, 1.0))  # PCMD pitch < 0: FLU pitch > 0

    delays = np.arange(p.loop_delay_range_s[0], p.loop_delay_range_s[1] + 1e-9, 0.01)
    taus = np.geomspace(p.tilt_time_constant_range_s[0], p.tilt_time_constant_range_s[1], 14)

    limit = p.nominal.tilt_limit_rad
    # Below the tilt limit (the firmware clips the target there): a measured tilt near it is left out.
    unclipped = (np.abs(navdata[:, 1]) < 0.85 * limit) & (np.abs(navdata[:, 2]) < 0.85 * limit)

    def mask_for(delay_low: float, delay_high: float, tau_high: float, excluded: np.ndarray = hover) -> np.ndarray:
        """Navdata samples with no excluded grid point (hover commands, clipped targets) within
        [t - delay_high - 4 tau_high, t - delay_low]."""
        excluded_cum = np.concatenate([[0.0], np.cumsum(excluded)])
        start = np.searchsorted(grid_t, navdata[:, 0] - delay_high - 4.0 * tau_high)
        end = np.searchsorted(grid_t, navdata[:, 0] - delay_low, side="right")
        inside = (start > 0) & (end > start)
        hits = excluded_cum[np.clip(end, 0, grid_t.size)] - excluded_cum[np.clip(start, 0, grid_t.size)]
        return inside & (hits == 0) & (navdata[:, 3] > 0.5) & unclipped

    def cost_grid(mask: np.ndarray, delay_grid: np.ndarray, tau_grid: np.ndarray):
        t_nav = navdata[mask, 0]
        roll, pitch = navdata[mask, 1], navdata[mask, 2]
        roll_c, pitch_c = roll - roll.mean(), pitch - pitch.mean()
        syy = float(roll_c @ roll_c + pitch_c @ pitch_c)
        costs = np.full((tau_grid.size, delay_grid.size), np.inf)
        gains = np.zeros_like(costs)
        shifted = t_nav[None, :] - delay_grid[:, None]  # (delays, samples)
        for i, tau in enumerate(tau_grid):
            y_roll, y_pitch = _lag(u_roll, _GRID_STEP_S, tau, 0.0), _lag(u_pitch, _GRID_STEP_S, tau, 0.0)
            # Least squares of [x, 1 (roll rows), 1 (pitch rows)] in closed form: centred per axis.
            x_roll = np.interp(shifted, grid_t, y_roll)
            x_pitch = np.interp(shifted, grid_t, y_pitch)
            x_roll -= x_roll.mean(axis=1, keepdims=True)
            x_pitch -= x_pitch.mean(axis=1, keepdims=True)
            sxx = np.sum(x_roll * x_roll, axis=1) + np.sum(x_pitch * x_pitch, axis=1)
            sxy = x_roll @ roll_c + x_pitch @ pitch_c
            gain = np.where(sxx > 0, sxy / np.maximum(sxx, 1e-30), 0.0)
            costs[i] = syy - gain * sxy
            gains[i] = gain
        return costs, gains

    mask = mask_for(delays[0], delays[-1], taus[-1])
    if int(mask.sum()) < _MIN_SAMPLES:
        mask = mask_for(delays[0], delays[-1], taus[len(taus) // 2])
        if int(mask.sum()) < _MIN_SAMPLES:
            return f"only {int(mask.sum())} navdata samples away from hover commands"
    costs, _ = cost_grid(mask, delays, taus)
    i, j = np.unravel_index(int(np.argmin(costs)), costs.shape)
    # Second pass: the mask around the first estimate (more samples), a finer delay grid.
    d1, tau1 = float(delays[j]), float(taus[i])
    costs_first, gains_first = cost_grid(mask, delays[j: j + 1], taus[i: i + 1])
    clipped = np.abs(gains_first[0, 0]) * np.maximum(np.abs(u_roll), np.abs(u_pitch)) > 0.95 * limit
    mask2 = mask_for(max(0.0, d1 - 0.05), d1 + 0.05, min(taus[-1], 1.5 * tau1), np.maximum(hover, clipped))
    if int(mask2.sum()) >= int(mask.sum()):
        mask = mask2
    fine_delays = np.arange(max(delays[0], d1 - 0.06), min(delays[-1], d1 + 0.06) + 1e-9, 0.005)
    fine_taus = np.geomspace(max(taus[0], tau1 / 1.8), min(taus[-1], tau1 * 1.8), 11)
    costs, gains = cost_grid(mask, fine_delays, fine_taus)
    i, j = np.unravel_index(int(np.argmin(costs)), costs.shape)
    n = int(mask.sum())
    sigma2 = costs[i, j] / max(1, 2 * n - 3)
    # The residual's correlation at the best point, for the inflation of every std.
    t_nav = navdata[mask, 0]
    y_roll = _lag(u_roll, _GRID_STEP_S, float(fine_taus[i]), 0.0)
    x_roll = np.interp(t_nav - fine_delays[j], grid_t, y_roll)
    residual_roll = navdata[mask, 1] - gains[i, j] * x_roll
    inflation2 = _correlation_inflation(residual_roll - residual_roll.mean()) ** 2
    delay, delay_std = _parabola_minimum(fine_delays, costs[i, :], int(j), sigma2 * inflation2)
    tau, tau_std = _parabola_minimum(fine_taus, costs[:, j], int(i), sigma2 * inflation2)
    gain = float(gains[i, j])
    excitation = float(np.std(x_roll)) * abs(gain)
    x_pitch = np.interp(t_nav - fine_delays[j], grid_t, _lag(u_pitch, _GRID_STEP_S, float(fine_taus[i]), 0.0))
    excitation = math.hypot(excitation, float(np.std(x_pitch)) * abs(gain))
    sxx = float(np.sum((x_roll - x_roll.mean()) ** 2) + np.sum((x_pitch - x_pitch.mean()) ** 2))
    gain_std = math.sqrt(sigma2 * inflation2 / sxx) if sxx > 0 else math.inf
    return Fit({"loop_delay_s": delay, "tilt_gain_rad": gain, "tilt_time_constant_s": tau},
               {"loop_delay_s": delay_std, "tilt_gain_rad": gain_std, "tilt_time_constant_s": tau_std},
               n, excitation)


def _moving_mean(times: np.ndarray, values: np.ndarray, half_window_s: float) -> np.ndarray:
    """The mean over ±half_window_s (of the same rows), per column: centred, no delay."""
    cumulative = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    low = np.searchsorted(times, times - half_window_s)
    high = np.searchsorted(times, times + half_window_s, side="right")
    return (cumulative[high] - cumulative[low]) / (high - low)[:, None]


def _band_pass(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The video fit's filter, the same for the image and the navdata: a centred mean over
    ±_LOW_PASS_HALF_WINDOW_S (the attitude noise) minus one over ±_HIGH_PASS_HALF_WINDOW_S."""
    return (_moving_mean(times, values, _LOW_PASS_HALF_WINDOW_S)
            - _moving_mean(times, values, _HIGH_PASS_HALF_WINDOW_S))


def tilt_driven_translation(navdata: np.ndarray, velocity_time_constant_s: float) -> np.ndarray:
    """The horizontal displacement (body axes, m, up to a constant gain) the navdata tilt drives:
    acceleration g sin(tilt) (FLU: pitch > 0 forward, roll > 0 to the right, -y), through the drag's
    lag, integrated twice. navdata rows (t, roll, pitch), in time order; a gap longer than
    _SEGMENT_GAP_S restarts the integration. Returns rows (x, y)."""
    t = navdata[:, 0]
    acceleration = _GRAVITY_M_S2 * np.column_stack([np.sin(navdata[:, 2]), -np.sin(navdata[:, 1])])
    velocity = np.zeros_like(acceleration)
    position = np.zeros_like(acceleration)
    for k in range(1, t.size):
        dt = float(t[k] - t[k - 1])
        if dt > _SEGMENT_GAP_S:
            continue  # a new piece of flight: start again at rest, from zero
        decay = math.exp(-dt / velocity_time_constant_s)
        mean_acceleration = 0.5 * (acceleration[k] + acceleration[k - 1])
        velocity[k] = decay * velocity[k - 1] + (1.0 - decay) * velocity_time_constant_s * mean_acceleration
        position[k] = position[k - 1] + 0.5 * dt * (velocity[k] + velocity[k - 1])
    return position


def _smoothed_on_grid(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """values (rows at `times`, in order) linearly interpolated on a _GRID_STEP_S grid and averaged
    over ±half their median sample period there (centred: no delay). Returns (grid, rows)."""
    grid = np.arange(times[0], times[-1] + 0.5 * _GRID_STEP_S, _GRID_STEP_S)
    on_grid = np.column_stack([np.interp(grid, times, values[:, c]) for c in range(values.shape[1])])
    half_period_s = 0.5 * float(np.median(np.diff(times))) if times.size > 1 else 0.0
    return grid, _moving_mean(grid, on_grid, half_period_s)


def fit_video_delay(fixes: np.ndarray, navdata: np.ndarray, p: IdentificationParams) -> Fit | str:
    """The video's delay relative to navdata: fixes rows (t_recv, angle_u, angle_v) (image direction
    of the marker centre, rad); navdata rows (t_recv, roll, pitch, height_m[, yaw_rad]) in flight, in
    time order.

    The marker's direction turns with the tilt, with the drone's translation over the height (the
    tilt's own double integral, tilt_driven_translation, its gain free) and with the yaw (times the
    marker's offset in the image). Both sides are band-passed the same way (_band_pass over the fix
    times): the band passes the tilt and stops most of the translation (a double integral: ω²
    lower), so what is left of it and its model's error cannot pull the delay towards the earlier
    tilt the translation integrates. The lag with the least residual, with a parabola through its
    neighbours (sub-sample), is the video's delay relative to navdata.
    """
    if fixes.shape[0] < _MIN_SAMPLES or navdata.shape[0] < _MIN_SAMPLES:
        return "too few fixes"
    lags = np.arange(p.relative_video_delay_range_s[0], p.relative_video_delay_range_s[1] + 1e-9, 0.005)
    # Segments of fixes seen without a gap; high-pass within each.
    breaks = np.flatnonzero(np.diff(fixes[:, 0]) > _SEGMENT_GAP_S) + 1
    segments = [s for s in np.split(np.arange(fixes.shape[0]), breaks) if s.size >= 8]
    if not segments:
        return "no run of fixes long enough"
    rows = np.concatenate(segments)
    t_fix = fixes[rows, 0]
    inside = (t_fix - lags[-1] >= navdata[0, 0]) & (t_fix - lags[0] <= navdata[-1, 0])
    target = np.vstack([_band_pass(fixes[s, 0], fixes[s, 1:3]) for s in segments])
    target, t_fix = target[inside], t_fix[inside]
    seg_of_row = np.concatenate([np.full(s.size, k) for k, s in enumerate(segments)])[inside]
    n = t_fix.size
    if n < _MIN_SAMPLES:
        return f"only {n} fixes inside the navdata"
    translation = tilt_driven_translation(navdata[:, :3], p.nominal.velocity_time_constant_s)
    # The navdata on a fine grid, averaged over one navdata period: linear interpolation alone halves
    # the attitude noise between samples and keeps it whole at them, so the residual would prefer
    # the lags that put the fixes between navdata samples (a ripple of half the navdata period).
    columns = [navdata[:, 1:4], translation]
    if navdata.shape[1] > 4:
        columns.append(np.unwrap(navdata[:, 4])[:, None])
    t_nav, signals = _smoothed_on_grid(navdata[:, 0], np.column_stack(columns))
    height = np.maximum(signals[:, 2], 0.1)
    signals = np.delete(signals, 2, axis=1)  # roll, pitch, translation x, y[, yaw]
    # A yaw turns the image about the optical axis: the marker moves across its offset, by the
    # turn times (-angle_v, angle_u) (the segment's own offset, slow next to the band).
    offsets = np.vstack([_moving_mean(fixes[s, 0], fixes[s, 1:3], _HIGH_PASS_HALF_WINDOW_S) for s in segments])[inside]

    def regressors_at(lag: float) -> np.ndarray:
        shifted = np.column_stack([np.interp(t_fix - lag, t_nav, signals[:, c]) for c in range(signals.shape[1])])
        passed = np.vstack([_band_pass(t_fix[seg_of_row == s], shifted[seg_of_row == s])
                            for s in np.unique(seg_of_row)])
        passed[:, 2:4] /= np.interp(t_fix - lag, t_nav, height)[:, None]  # image angle: translation over height
        if passed.shape[1] > 4:
            turn = passed[:, 4]
            passed = np.column_stack([passed[:, :4], -turn * offsets[:, 1], turn * offsets[:, 0]])
        return passed

    costs = np.empty(lags.size)
    for k, lag in enumerate(lags):
        regressors = regressors_at(float(lag))
        coef, *_ = np.linalg.lstsq(regressors, target, rcond=None)
        residual = target - regressors @ coef
        costs[k] = float(np.sum(residual * residual))
    best = int(np.argmin(costs))
    regressors = regressors_at(float(lags[best]))
    coef, *_ = np.linalg.lstsq(regressors, target, rcond=None)
    residual = target - regressors @ coef
    sigma2 = costs[best] / max(1, 2 * n - 2 * regressors.shape[1])
    frame_period_s = float(np.median(np.diff(t_fix))) if n > 1 else 1.0
    window_samples = max(1, int(round(_HIGH_PASS_HALF_WINDOW_S / max(frame_period_s, 1e-3))))
    inflation2 = _window_correlation_inflation(residual, 2 * window_samples) ** 2
    lag, lag_std = _parabola_minimum(lags, costs, best, sigma2 * inflation2)
    # What the fit had to go on: the image motion the high-passed navdata tilt explains (rad rms);
    # the tilt's own rms would count its noise (0.001 rad at 15 Hz gives 0.0008 rad through the window).
    explained = regressors[:, :2] @ coef[:2]
    excitation = float(np.sqrt(np.mean(np.sum(explained * explained, axis=1))))
    return Fit({"relative_video_delay_s": lag}, {"relative_video_delay_s": lag_std}, n, excitation)


def fit_tilt_to_velocity(navdata: np.ndarray, p: IdentificationParams) -> Fit | str:
    """K (as the flow measures it) and tau_v: navdata rows (t_recv, roll, pitch, yaw, vx_body, vy_body,
    flying 0/1), one flight in order."""
    rows = navdata[navdata[:, 6] > 0.5]
    if rows.shape[0] < 2 * _MIN_SAMPLES:
        return "too few navdata samples in flight"
    # One uniform grid (the navdata's own spacing varies with the link): resample.
    t = rows[:, 0]
    breaks = np.flatnonzero(np.diff(t) > 0.5) + 1
    pieces = [s for s in np.split(np.arange(t.size), breaks) if s.size >= _MIN_SAMPLES]
    if not pieces:
        return "no stretch of flight long enough"
    dt = float(np.median(np.diff(t)))
    taus = np.geomspace(p.velocity_time_constant_range_s[0], p.velocity_time_constant_range_s[1], 30)
    prepared = []
    for piece in pieces:
        tp = np.arange(t[piece[0]], t[piece[-1]], dt)
        roll, pitch, yaw = (np.interp(tp, t[piece], rows[piece, c]) for c in (1, 2, 3))
        vx, vy = (np.interp(tp, t[piece], rows[piece, c]) for c in (4, 5))
        cy, sy = np.cos(yaw), np.sin(yaw)
        force = np.column_stack([cy * np.sin(pitch) * np.cos(roll) + sy * np.sin(roll),
                                 sy * np.sin(pitch) * np.cos(roll) - cy * np.sin(roll)])
        velocity = np.column_stack([cy * vx - sy * vy, sy * vx + cy * vy])  # heading frame
        prepared.append((tp, force, velocity))

    def design_for(tau: float):
        blocks, targets = [], []
        columns = 1 + 2 * len(prepared) * 2  # gain; per piece and axis: constant, initial transient
        for k, (tp, force, velocity) in enumerate(prepared):
            decay = np.exp(-(tp - tp[0]) / tau)
            for axis in range(2):
                block = np.zeros((tp.size, columns))
                block[:, 0] = _lag(force[:, axis], dt, tau, 0.0)
                base = 1 + 4 * k + 2 * axis
                block[:, base] = 1.0 - decay  # a constant (wind, bias) the lag reaches from zero
                block[:, base + 1] = decay  # the initial velocity decaying
                blocks.append(block)
                targets.append(velocity[:, axis])
        return np.vstack(blocks), np.concatenate(targets)

    costs = np.empty(taus.size)
    gains = np.empty(taus.size)
    for k, tau in enumerate(taus):
        design, target = design_for(float(tau))
        coef, *_ = np.linalg.lstsq(design, target, rcond=None)
        residual = target - design @ coef
        costs[k], gains[k] = float(residual @ residual), coef[0]
    best = int(np.argmin(costs))
    design, target = design_for(float(taus[best]))
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    residual = target - design @ coef
    n = target.size
    sigma2 = costs[best] / max(1, n - design.shape[1])
    inflation2 = _correlation_inflation(residual) ** 2
    tau, tau_std = _parabola_minimum(taus, costs, best, sigma2 * inflation2)
    try:
        covariance = np.linalg.inv(design.T @ design) * sigma2 * inflation2
        gain_std = math.sqrt(max(0.0, float(covariance[0, 0])))
    except np.linalg.LinAlgError:
        gain_std = math.inf
    forces = np.concatenate([f for _, f, _ in prepared])
    excitation = float(np.std(forces))  # sin(tilt) spread
    return Fit({"velocity_gain_flow_m_s": float(gains[best]), "velocity_time_constant_s": tau},
               {"velocity_gain_flow_m_s": gain_std, "velocity_time_constant_s": tau_std}, n // 2, excitation)


def fit_flow_scale(fixes: np.ndarray, navdata: np.ndarray, window_s: float) -> Fit | str:
    """Flow displacement over vision displacement. fixes rows (t_capture, x_g, y_g, yaw_g); navdata
    rows (t_capture, vx_body, vy_body, yaw)."""
    if fixes.shape[0] < _MIN_SAMPLES or navdata.shape[0] < _MIN_SAMPLES:
        return "too few fixes"
    t_nav = navdata[:, 0]
    # Navdata heading -> G: the median offset between vision's yaw and navdata's.
    offsets = wrap_angle_array(fixes[:, 3] - np.interp(fixes[:, 0], t_nav, np.unwrap(navdata[:, 3])))
    offset = float(np.arctan2(np.median(np.sin(offsets)), np.median(np.cos(offsets))))
    yaw_g = np.unwrap(navdata[:, 3]) + offset
    cy, sy = np.cos(yaw_g), np.sin(yaw_g)
    vg = np.column_stack([cy * navdata[:, 1] - sy * navdata[:, 2], sy * navdata[:, 1] + cy * navdata[:, 2]])
    # Integrated flow position (trapezoid) at the navdata times.
    steps = 0.5 * (vg[1:] + vg[:-1]) * np.diff(t_nav)[:, None]
    position = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    t_fix = fixes[:, 0]
    pairs = []
    j = 0
    for i in range(t_fix.size):
        while j < t_fix.size and t_fix[j] < t_fix[i] + window_s:
            j += 1
        if j >= t_fix.size:
            break
        if t_fix[j] - t_fix[i] > 1.5 * window_s or t_fix[i] < t_nav[0] or t_fix[j] > t_nav[-1]:
            continue
        pairs.append((i, j))
    pairs = pairs[:: max(1, len(pairs) // 400)]
    if len(pairs) < 10:
        return f"only {len(pairs)} pairs of fixes {window_s:g} s apart"
    i_idx = np.array([a for a, _ in pairs])
    j_idx = np.array([b for _, b in pairs])
    d_vision = fixes[j_idx, 1:3] - fixes[i_idx, 1:3]
    d_flow = np.column_stack([np.interp(t_fix[j_idx], t_nav, position[:, c]) - np.interp(t_fix[i_idx], t_nav,
                                                                                         position[:, c])
                              for c in (0, 1)])
    dt = (t_fix[j_idx] - t_fix[i_idx])[:, None]
    # d_flow = s d_vision + bias dt, per axis the same s.
    m = len(pairs)
    design = np.zeros((2 * m, 3))
    design[:m, 0], design[m:, 0] = d_vision[:, 0], d_vision[:, 1]
    design[:m, 1], design[m:, 2] = dt[:, 0], dt[:, 0]
    target = np.concatenate([d_flow[:, 0], d_flow[:, 1]])
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    # Both displacements are noisy (vision ~1 cm a fix, the integrated flow about as much): least
    # squares would shrink the scale towards zero; an orthogonal regression through the origin, with
    # the flow bias from least squares, does not.
    x = design[:, 0]
    for _ in range(3):
        y = target - design[:, 1:] @ coef[1:]
        sxx, sxy, syy = float(x @ x), float(x @ y), float(y @ y)
        if sxy == 0.0:
            break
        scale = (syy - sxx + math.sqrt((syy - sxx) ** 2 + 4.0 * sxy * sxy)) / (2.0 * sxy)
        bias, *_ = np.linalg.lstsq(design[:, 1:], target - scale * x, rcond=None)
        coef = np.concatenate([[scale], bias])
    residual = target - design @ coef
    sigma2 = float(residual @ residual) / max(1, 2 * m - 3)
    # Overlapping windows: the pairs are not independent (one window holds ~window/spacing of them).
    spacing = float(np.median(np.diff(t_fix[i_idx]))) if m > 1 else window_s
    inflation2 = max(1.0, window_s / max(spacing, 1e-3))
    sxx = float(x @ x)
    std = math.sqrt(sigma2 * inflation2 * (1.0 + coef[0] ** 2) / sxx) if sxx > 0 else math.inf
    excitation = float(np.sqrt(np.mean(np.sum(d_vision * d_vision, axis=1))))  # m moved per window
    return Fit({"flow_scale": float(coef[0])}, {"flow_scale": std}, m, excitation)


def wrap_angle_array(angles: np.ndarray) -> np.ndarray:
    return (angles + math.pi) % (2.0 * math.pi) - math.pi


# ----------------------------------------------------------------------------- the accumulator


class FlightIdentifier:
    """Collects commands, navdata and fixes over one flight and fits them on request (`update`).

    `dead_time_s` and `video_delay_s` are the configured delays (the values kept when not identified);
    `navdata_delay_s` the configured navdata delay both identified delays are relative to.
    """

    def __init__(self, params: IdentificationParams, *, dead_time_s: float, video_delay_s: float,
                 navdata_delay_s: float, camera_intrinsics: tuple[float, float, float, float]):
        self.params = params
        self.navdata_delay_s = navdata_delay_s
        self._configured_dead_time_s = dead_time_s
        self._configured_video_delay_s = video_delay_s
        self._fx, self._fy, self._cx, self._cy = camera_intrinsics
        limit = params.max_samples
        self._commands: deque[tuple[float, float, float, float]] = deque(maxlen=limit)
        self._navdata: deque[tuple[float, ...]] = deque(maxlen=limit)
        self._fixes: deque[tuple[float, ...]] = deque(maxlen=limit)
        self._last_command: tuple[float, float, float] | None = None
        self.result = configured_identification(params, dead_time_s=dead_time_s, video_delay_s=video_delay_s)
        self.updates = 0

    # -- inputs

    def on_command(self, t_s: float, command: PilotCommand) -> None:
        key = (1.0 if command.hover else 0.0, float(command.roll), float(command.pitch))
        if key != self._last_command:  # a zero-order hold: only changes matter
            self._commands.append((t_s, *key))
            self._last_command = key

    def on_navdata(self, sample: NavSample) -> None:
        t = sample.t_recv_s if math.isfinite(sample.t_recv_s) else sample.t_capture_s + self.navdata_delay_s
        flying = 1.0 if sample.airborne and sample.height_m >= self.params.min_height_m else 0.0
        vx, vy, _ = sample.velocity_body_m_s
        self._navdata.append((t, sample.roll_rad, sample.pitch_rad, sample.yaw_rad, vx, vy, flying, sample.height_m))

    def on_fix(self, fix: MarkerFix) -> None:
        u, v = fix.center_px
        t_recv = fix.t_recv_s if math.isfinite(fix.t_recv_s) else fix.t_capture_s + self._configured_video_delay_s
        x, y = float(fix.position_g_m[0]), float(fix.position_g_m[1])
        self._fixes.append((t_recv, math.atan((u - self._cx) / self._fx), math.atan((v - self._cy) / self._fy),
                            x, y, fix.yaw_rad))

    # -- the fits

    def _judge(self, configured: float, fit: Fit | str, key: str, *, offset: float = 0.0,
               value_range: tuple[float, float], max_std: float, min_excitation: float) -> IdentifiedValue:
        if isinstance(fit, str):
            return IdentifiedValue(configured, configured, False, reason=fit)
        estimate = fit.estimates[key] + offset
        std = fit.stds[key]
        low, high = value_range
        reason = ""
        if not math.isfinite(estimate) or not low <= estimate <= high:
            reason = f"estimate {estimate:.4g} outside the sanity range [{low:g}, {high:g}]"
        elif fit.excitation < min_excitation:
            reason = f"excitation {fit.excitation:.3g} below {min_excitation:g}"
        elif not math.isfinite(std) or std > max_std:
            reason = f"uncertainty {std:.3g} above {max_std:g}"
        if reason:
            return IdentifiedValue(configured, configured, False, std, estimate, reason)
        return IdentifiedValue(estimate, configured, True, std, estimate, f"{fit.samples} samples")

    def update(self, now_s: float) -> Identification:
        """Fit everything collected so far; the result is also kept in `self.result`."""
        p, n = self.params, self.params.nominal
        commands = np.array(self._commands, dtype=float).reshape(-1, 4)
        navdata = np.array(self._navdata, dtype=float).reshape(-1, 8)
        fixes = np.array(self._fixes, dtype=float).reshape(-1, 6)
        if navdata.shape[0]:
            navdata = navdata[np.argsort(navdata[:, 0], kind="stable")]
        tilt_fit = fit_command_to_tilt(commands, navdata[:, [0, 1, 2, 6]], p)
        dead = self._judge(self._configured_dead_time_s, tilt_fit, "loop_delay_s",
                           offset=-self.navdata_delay_s, value_range=p.dead_time_range_s, max_std=p.max_delay_std_s,
                           min_excitation=p.min_tilt_excitation_rad)
        gain = self._judge(n.tilt_gain_rad, tilt_fit, "tilt_gain_rad",
                           value_range=p.tilt_gain_range_rad, max_std=p.max_relative_std * n.tilt_gain_rad,
                           min_excitation=p.min_tilt_excitation_rad)
        lag = self._judge(n.tilt_time_constant_s, tilt_fit, "tilt_time_constant_s",
                          value_range=p.tilt_time_constant_range_s,
                          max_std=2.0 * p.max_relative_std * n.tilt_time_constant_s,
                          min_excitation=p.min_tilt_excitation_rad)

        in_flight = navdata[navdata[:, 6] > 0.5] if navdata.shape[0] else navdata
        video_fit: Fit | str = "no fixes"
        if fixes.shape[0] and in_flight.shape[0] > 1:
            video_fit = fit_video_delay(fixes[:, :3], in_flight[:, [0, 1, 2, 7, 3]], p)
        video = self._judge(self._configured_video_delay_s, video_fit, "relative_video_delay_s",
                            offset=self.navdata_delay_s, value_range=p.video_delay_range_s,
                            max_std=p.max_delay_std_s, min_excitation=p.min_video_excitation_rad)

        velocity_fit = fit_tilt_to_velocity(navdata, p)
        # Vision positions dated by the (identified) video delay, navdata by its configured delay.
        flow_fit: Fit | str = "no fixes"
        if fixes.shape[0] and navdata.shape[0]:
            fix_rows = np.column_stack([fixes[:, 0] - video.value, fixes[:, 3:6]])
            nav_rows = np.column_stack([in_flight[:, 0] - self.navdata_delay_s, in_flight[:, [4, 5, 3]]])
            flow_fit = fit_flow_scale(fix_rows, nav_rows, p.flow_window_s)
        flow = self._judge(n.flow_scale, flow_fit, "flow_scale", value_range=p.flow_scale_range,
                           max_std=p.max_relative_std * n.flow_scale, min_excitation=p.min_flow_excitation_m)
        velocity: Fit | str = velocity_fit
        if isinstance(velocity_fit, Fit):
            # The flow measures s K: the true K is that over the flow scale (identified or configured).
            e, d = velocity_fit.estimates, velocity_fit.stds
            velocity = Fit({"velocity_gain_m_s": e["velocity_gain_flow_m_s"] / flow.value,
                            "velocity_time_constant_s": e["velocity_time_constant_s"]},
                           {"velocity_gain_m_s": d["velocity_gain_flow_m_s"] / flow.value,
                            "velocity_time_constant_s": d["velocity_time_constant_s"]},
                           velocity_fit.samples, velocity_fit.excitation)
        k_value = self._judge(n.velocity_gain_m_s, velocity, "velocity_gain_m_s",
                              value_range=p.velocity_gain_range_m_s, max_std=p.max_relative_std * n.velocity_gain_m_s,
                              min_excitation=p.min_velocity_excitation)
        tau_v = self._judge(n.velocity_time_constant_s, velocity, "velocity_time_constant_s",
                            value_range=p.velocity_time_constant_range_s,
                            max_std=p.max_relative_std * n.velocity_time_constant_s,
                            min_excitation=p.min_velocity_excitation)
        self.result = Identification(now_s, dead, gain, lag, video, k_value, tau_v, flow)
        self.updates += 1
        return self.result

