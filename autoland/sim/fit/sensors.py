"""Fits of the drone's sensors against a pose (motion capture, or the simulator's truth). Pure.

    ultrasound   height = z through a first-order lag + offset + noise, with outliers beyond 5 sigma
    optical flow v_flow(t) = scale * R_GB^T v_G(t - lag) + bias + noise, per body axis x and y, the
                 bias constant over each BIAS_SEGMENT_S
    yaw          yaw_navdata - yaw_pose drifts at a constant rate
Uncertainties come from the spread of the same fit over five consecutive blocks of the data
(the std of the block estimates over sqrt(5)): the residuals are far from white. The ultrasound lag's
comes from the residuals' slope in the lag instead (autoland.sim.fit.leastsq.parameter_std, with
its correction for correlated residuals): only the climbs and descents tell the lag.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from autoland.sim.fit.data import NavdataSeries, PoseSeries
from autoland.sim.fit.dynamics import AxisFit, Estimate
from autoland.sim.fit.leastsq import parameter_std
from autoland.sim.fit.signals import AIRBORNE_HEIGHT_M, body_from_ground_rows, pose_velocity_g

OUTLIER_SIGMAS = 5.0  # the shared real-flight figures count outliers beyond 5 sigma
LAG_STEP_S = 0.005  # the lag search's grid
FINE_LAG_STEP_S = 0.001  # the ultrasound lag's second search, about the first's best
MAX_LAG_S = 0.3
BLOCKS = 5
MIN_SAMPLES = 200  # chosen: fewer airborne navdata samples beside the pose fit nothing
MIN_SPEED_STD_M_S = 0.03  # chosen: flow with less motion than this cannot give a scale
_MAX_RELATIVE_STD = 0.25  # as the dynamics fits
BIAS_SEGMENT_S = 5.0  # chosen: the flow's bias wanders (a random walk in the simulator); held this long


def robust_std(residuals: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(std, mean, inliers) of residuals after iteratively leaving out those beyond OUTLIER_SIGMAS."""
    keep = np.ones(residuals.shape, dtype=bool)
    mean = float(np.median(residuals))
    std = float(np.std(residuals))
    for _ in range(20):
        new_keep = np.abs(residuals - mean) <= OUTLIER_SIGMAS * max(std, 1e-12)
        if new_keep.sum() < 3:
            break
        mean = float(residuals[new_keep].mean())
        std = float(residuals[new_keep].std())
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return std, mean, keep


def _refine_minimum(lags: np.ndarray, costs: np.ndarray) -> float:
    """The lag of the smallest cost, refined by a parabola through it and its neighbours."""
    i = int(np.argmin(costs))
    if 0 < i < len(lags) - 1:
        c0, c1, c2 = costs[i - 1], costs[i], costs[i + 1]
        curvature = c0 - 2.0 * c1 + c2
        if curvature > 0.0:
            return float(lags[i] + 0.5 * (c0 - c2) / curvature * (lags[1] - lags[0]))
    return float(lags[i])


def _blocks(n: int) -> list[np.ndarray]:
    return [b for b in np.array_split(np.arange(n), BLOCKS) if b.size >= 10]


def _block_std(estimates: list[float]) -> float:
    if len(estimates) < 2:
        return math.nan
    return float(np.std(estimates, ddof=1) / math.sqrt(len(estimates)))


def _airborne_navdata(nav: NavdataSeries, pose: PoseSeries) -> np.ndarray:
    """Navdata samples inside the pose's span (with room for the lag search), airborne by both."""
    inside = (nav.t_s >= pose.t_s[0] + MAX_LAG_S) & (nav.t_s <= pose.t_s[-1])
    z = np.interp(nav.t_s, pose.t_s, pose.position_g_m[:, 2])
    return inside & nav.airborne & (z > AIRBORNE_HEIGHT_M) & (nav.height_m > 0.0)


def _identified(value: float, std: float) -> bool:
    return bool(math.isfinite(std) and value != 0.0 and std / abs(value) <= _MAX_RELATIVE_STD)


def _lag_search(cost: Callable[[float, np.ndarray], float], index: np.ndarray) -> float:
    lags = np.arange(0.0, MAX_LAG_S + 1e-9, LAG_STEP_S)
    return _refine_minimum(lags, np.array([cost(lag, index) for lag in lags]))


def first_order_lag(t_s: np.ndarray, values: np.ndarray, tau_s: float) -> np.ndarray:
    """The samples passed through a first-order lag tau_s, exact for values linear between samples
    (the lag starts settled on the first sample); tau_s 0 returns them unchanged."""
    if tau_s <= 0.0:
        return values.astype(float)
    out = np.empty(len(values))
    y = float(values[0])
    out[0] = y
    dt = np.diff(t_s).tolist()
    u = values.tolist()
    for k, h in enumerate(dt):
        decay = math.exp(-h / tau_s)
        slope_tau = (u[k + 1] - u[k]) / h * tau_s
        y = u[k + 1] - slope_tau + (y - u[k] + slope_tau) * decay
        out[k + 1] = y
    return out


def outlier_mixture(residuals: np.ndarray, noise: float, iterations: int = 200) -> tuple[float, float]:
    """(share, size) of the outliers among zero-mean residuals with white noise `noise`: the mixture
    (1 - share) N(0, noise^2) + share N(0, noise^2 + size^2) by expectation-maximisation, `noise` held.
    The simulator draws each outlier's offset N(0, height_outlier_m^2)."""
    r2 = residuals * residuals
    share, size = 0.01, 10.0 * noise
    for _ in range(iterations):
        wide = noise * noise + size * size
        narrow_density = (1.0 - share) * np.exp(-r2 / (2.0 * noise * noise)) / noise
        wide_density = share * np.exp(-r2 / (2.0 * wide)) / math.sqrt(wide)
        weight = wide_density / np.maximum(narrow_density + wide_density, 1e-300)
        total = float(weight.sum())
        if total <= 0.0:
            return 0.0, 0.0
        share = total / residuals.size
        size = math.sqrt(max(float((weight * r2).sum()) / total - noise * noise, 1e-12))
    return share, size


def fit_altitude(nav: NavdataSeries, pose: PoseSeries) -> AxisFit:
    """Ultrasound noise (outliers left out), outlier share, first-order lag and offset against the
    pose's height."""
    use = np.flatnonzero(_airborne_navdata(nav, pose))
    if use.size < MIN_SAMPLES:
        return AxisFit("altitude", False, f"{use.size} airborne navdata samples beside the pose (< {MIN_SAMPLES})",
                       unit="m")
    t = nav.t_s[use]
    height = nav.height_m[use]
    z_pose = pose.position_g_m[:, 2]
    lags = np.arange(0.0, MAX_LAG_S + 1e-9, 2 * LAG_STEP_S)
    lagged = {float(tau): np.interp(t, pose.t_s, first_order_lag(pose.t_s, z_pose, float(tau))) for tau in lags}

    def residuals(tau: float, index: np.ndarray) -> np.ndarray:
        if tau in lagged:
            return height[index] - lagged[tau][index]
        return height[index] - np.interp(t[index], pose.t_s, first_order_lag(pose.t_s, z_pose, tau))

    def search(index: np.ndarray) -> float:
        """The coarse grid, then 1 ms steps within a coarse step of its best."""
        costs = np.array([robust_std(residuals(float(tau), index))[0] for tau in lags])
        best = float(lags[int(np.argmin(costs))])
        fine = np.arange(max(0.0, best - 2 * LAG_STEP_S), best + 2 * LAG_STEP_S + 1e-9, FINE_LAG_STEP_S)
        fine_costs = np.array([robust_std(residuals(float(tau), index))[0] for tau in fine])
        return max(0.0, _refine_minimum(fine, fine_costs))

    everything = np.arange(use.size)
    lag = search(everything)
    noise, offset, inliers = robust_std(residuals(lag, everything))
    outliers = 1.0 - float(inliers.mean())
    blocks = _blocks(use.size)
    per_block = [(block_lag, robust_std(residuals(block_lag, block))[0])
                 for block_lag, block in ((search(b), b) for b in blocks)]
    noise_std = _block_std([b[1] for b in per_block])
    # The lag's 1-sigma from the residuals' slope in the lag (the lag is seen only where the height
    # changes: blocks without a climb would say nothing about it).
    delta = 0.005
    slope = (residuals(lag + delta, everything) - residuals(max(0.0, lag - delta), everything)) / (
        lag + delta - max(0.0, lag - delta))
    lag_std = float(parameter_std((residuals(lag, everything) - offset)[inliers], slope[inliers, None])[0])
    centred = residuals(lag, everything) - offset
    share, size = outlier_mixture(centred, noise)
    mixtures = [outlier_mixture(residuals(lag, b) - offset, noise) for b in blocks]
    size_std = _block_std([m[1] for m in mixtures])
    share_std = _block_std([m[0] for m in mixtures])
    fit = AxisFit("altitude", True, "ultrasound height against the pose's z", active_s=float(t[-1] - t[0]),
                  unit="m")
    spread = float(np.std(z_pose[(pose.t_s >= t[0]) & (pose.t_s <= t[-1])]))
    fit.rms_residual = noise
    fit.rms_do_nothing = spread
    fit.variance_explained = 1.0 - (noise / spread) ** 2 if spread > 0.0 else None
    fit.estimates = [
        Estimate("height_noise_m", noise, noise_std, _identified(noise, noise_std)),
        Estimate("height_lag_s", lag, lag_std, _identified(lag, lag_std), "a first-order lag"),
        Estimate("height_outliers_beyond_5_sigma", outliers, math.sqrt(outliers * (1 - outliers) / use.size), False,
                 f"the share of readings beyond {OUTLIER_SIGMAS:.0f} sigma, as the real-flight figures count them"),
        Estimate("height_outlier_m", size, size_std, False,
                 "the outliers' offset std, of a two-Gaussian mixture with the share below; reported only"),
        Estimate("height_outlier_share", share, share_std, False,
                 "the share of readings in an outlier (the mixture); reported only: the simulator's 5 ms ticks "
                 "hold each outlier longer than its height_outlier_fraction says"),
        Estimate("height_offset_m", offset, _block_std([float(np.median(residuals(lag, b))) for b in blocks]),
                 False, "sensor mounting: not a simulator constant"),
    ]
    fit.t_s = t
    fit.measured = height
    fit.fitted = height - residuals(lag, everything) + offset
    return fit


def fit_flow(nav: NavdataSeries, pose: PoseSeries) -> list[AxisFit]:
    """Optical-flow scale, bias and noise per body axis (x, y), one lag for both, against the pose."""
    use = np.flatnonzero(_airborne_navdata(nav, pose))
    if use.size < MIN_SAMPLES:
        reason = f"{use.size} airborne navdata samples beside the pose (< {MIN_SAMPLES})"
        return [AxisFit("flow x", False, reason, unit="m/s"), AxisFit("flow y", False, reason, unit="m/s")]
    t = nav.t_s[use]
    flow = nav.velocity_body_m_s[use, :2]
    v_g = pose_velocity_g(pose)
    yaw = np.unwrap(pose.yaw_rad)
    v_body = body_from_ground_rows(pose.roll_rad, pose.pitch_rad, yaw, v_g)

    def truth(lag: float, index: np.ndarray, axis: int) -> np.ndarray:
        return np.interp(t[index] - lag, pose.t_s, v_body[:, axis])

    def line(lag: float, index: np.ndarray, axis: int, segment_s: float = BIAS_SEGMENT_S
             ) -> tuple[float, float, float, np.ndarray]:
        """(scale, mean bias, noise, inliers) of flow = scale * truth + bias, the bias constant over
        each BIAS_SEGMENT_S (it wanders), outliers left out."""
        x = truth(lag, index, axis)
        y = flow[index, axis]
        segment = np.floor((t[index] - t[index[0]]) / segment_s).astype(int)
        segments = np.unique(segment)
        design = np.column_stack([x] + [(segment == s).astype(float) for s in segments])
        keep = np.ones(x.shape, dtype=bool)
        coef = np.full(design.shape[1], math.nan)
        noise = math.nan
        for _ in range(5):
            coef, *_ = np.linalg.lstsq(design[keep], y[keep], rcond=None)
            noise, _, new_keep = robust_std(y - design @ coef)
            if np.array_equal(new_keep, keep):
                break
            keep = new_keep
        return float(coef[0]), float(np.mean(coef[1:])), float(noise), keep

    def cost(lag: float, index: np.ndarray) -> float:
        # one bias for the search (fast); the wandering bias changes the noise, not where the lag is
        return sum(line(lag, index, axis, segment_s=math.inf)[2] ** 2 for axis in (0, 1))

    everything = np.arange(use.size)
    lag = _lag_search(cost, everything)
    block_lags = [_lag_search(cost, b) for b in _blocks(use.size)]
    lag_std = _block_std(block_lags)
    fits = []
    for axis, name in ((0, "flow x"), (1, "flow y")):
        speed_std = float(np.std(truth(lag, everything, axis)))
        if speed_std < MIN_SPEED_STD_M_S:
            fits.append(AxisFit(name, False, f"no excitation: true speed std {speed_std:.3f} m/s "
                                             f"(< {MIN_SPEED_STD_M_S} m/s)", unit="m/s"))
            continue
        scale, bias, noise, keep = line(lag, everything, axis)
        one_bias_noise = line(lag, everything, axis, segment_s=math.inf)[2]
        per_block = [line(lag, b, axis) for b in _blocks(use.size)]
        scale_std = _block_std([p[0] for p in per_block])
        bias_std = _block_std([p[1] for p in per_block])
        noise_std = _block_std([p[2] for p in per_block])
        fit = AxisFit(name, True, f"optical flow, body {name[-1]}, against the pose's velocity",
                      active_s=float(t[-1] - t[0]), unit="m/s")
        fit.rms_residual = noise
        fit.rms_do_nothing = float(np.std(flow[keep, axis]))
        fit.variance_explained = 1.0 - (noise / fit.rms_do_nothing) ** 2 if fit.rms_do_nothing > 0 else None
        suffix = name[-1]
        fit.estimates = [
            Estimate(f"flow_scale_{suffix}", scale, scale_std, _identified(scale, scale_std)),
            Estimate(f"flow_noise_{suffix}_m_s", noise, noise_std, _identified(noise, noise_std)),
            Estimate(f"flow_bias_{suffix}_m_s", bias, bias_std, False, "this flight's bias, drawn per flight"),
            Estimate(f"flow_residual_one_bias_{suffix}_m_s", one_bias_noise, math.nan, False,
                     "the residual with one bias for the whole flight (a wandering bias included)"),
            Estimate("flow_lag_s", lag, lag_std, False, "both axes; the simulator has no flow lag"),
        ]
        fit.t_s = t
        fit.measured = flow[:, axis]
        fit.fitted = scale * truth(lag, everything, axis) + bias
        fits.append(fit)
    return fits


def fit_yaw_drift(nav: NavdataSeries, pose: PoseSeries) -> AxisFit:
    """The rate at which the drone's heading drifts from the pose's."""
    use = np.flatnonzero(_airborne_navdata(nav, pose))
    if use.size < MIN_SAMPLES:
        return AxisFit("yaw drift", False, f"{use.size} airborne navdata samples beside the pose (< {MIN_SAMPLES})",
                       unit="rad")
    t = nav.t_s[use]
    difference = np.unwrap(nav.yaw_rad[use]) - np.interp(t, pose.t_s, np.unwrap(pose.yaw_rad))

    def slope(index: np.ndarray) -> float:
        return float(np.polyfit(t[index], difference[index], 1)[0])

    rate = slope(np.arange(use.size))
    rate_std = _block_std([slope(b) for b in _blocks(use.size)])
    fit = AxisFit("yaw drift", True, "navdata heading minus the pose's", active_s=float(t[-1] - t[0]), unit="rad")
    fitted = np.polyval(np.polyfit(t, difference, 1), t)
    fit.rms_residual = float(np.std(difference - fitted))
    fit.rms_do_nothing = float(np.std(difference))
    fit.variance_explained = 1.0 - (fit.rms_residual / fit.rms_do_nothing) ** 2 if fit.rms_do_nothing > 0 else None
    fit.estimates = [Estimate("yaw_drift_rad_s", rate, rate_std, _identified(rate, rate_std),
                              "this drone's drift rate in this flight (the simulator's known drift offset)")]
    fit.t_s, fit.measured, fit.fitted = t, difference, fitted
    return fit
