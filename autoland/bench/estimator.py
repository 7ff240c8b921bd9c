"""`autoland bench estimator`: the filter on scripted lock-step flights, against the truth.

Measures, for the paper's trial flight (autoland.bench.flight_script.landing_flight) with the
configured video and navdata delays: position RMSE while the marker is seen, delay-aware vs
fusing on arrival, for both height modes; the error of the prediction the controller gets (now +
command delay); yaw error; and the dead-reckoning drift over 10 s without the marker. Marker
fixes come from a source the caller supplies (the CLI renders frames through the simulator's
renderer and the vision pipeline), so this module depends on neither.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autoland.bench.flight_script import FixSource, NavdataModel, dead_reckoning_flight, fly, landing_flight
from autoland.estimation.kalman import LandingEstimator
from autoland.frames import wrap_angle
from autoland.types import MarkerFix

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


def _summary(record, command_delay_s: float) -> dict:
    seen = record.marker_seen
    yaw_error = np.array(
        [wrap_angle(a - b) for a, b in zip(record.estimate_yaw_rad, record.truth_yaw_rad, strict=True)]
    )
    ahead = record.command_estimate_position_g_m[seen] - record.command_truth_position_g_m[seen]
    return {
        "ticks_marker_seen": int(seen.sum()),
        "frames": record.frames,
        "fixes": record.fixes,
        "rmse_seen_m": record.rmse_m(),
        "rmse_seen_lateral_m": record.rmse_m(axes=slice(0, 2)),
        "rmse_seen_height_m": record.rmse_m(axes=slice(2, 3)),
        "rmse_seen_command_ahead_m": float(np.sqrt(np.mean(np.sum(ahead**2, axis=1)))) if ahead.size else None,
        "yaw_rmse_seen_deg": float(np.degrees(np.sqrt(np.mean(yaw_error[seen] ** 2)))) if seen.any() else None,
    }


def run_estimator_bench(config: AutolandConfig, fix_source_factory: Callable[[int], FixSource],
                        seeds=(0, 1, 2)) -> dict:
    """RMSEs per (height mode, delay handling), averaged over seeds, and the drift figures."""
    est = config.estimator
    s = config.sim.sensors  # the simulator's sensor figures, so both benches see the same drone
    navdata = NavdataModel(
        flow_noise_m_s=s.flow_noise_m_s,
        flow_bias_m_s=s.flow_bias_m_s,
        height_noise_m=s.height_noise_m,
        attitude_noise_rad=s.attitude_noise_rad,
        yaw_noise_rad=s.yaw_noise_rad,
        yaw_drift_rad_s=s.yaw_drift_rad_s,
        reported_yaw_at_start_rad=0.0,
    )
    flight = landing_flight()
    rows = []
    for mode in ("paper_eq23", "fused"):
        for aware in (True, False):
            params = dataclasses.replace(est, height_mode=mode, delay_compensation=aware)
            per_seed = []
            for seed in seeds:
                estimator = LandingEstimator(params, config.control.marker_guess_m)
                record = fly(estimator, flight, fix_source_factory(seed), seed=seed, navdata=navdata,
                             video_delay_s=est.video_delay_s, navdata_delay_s=est.navdata_delay_s,
                             command_delay_s=est.command_delay_s, marker_timeout_s=est.marker_timeout_s)
                per_seed.append(
                    {**_summary(record, est.command_delay_s), "counters": dataclasses.asdict(estimator.counters)}
                )
            keys = [k for k, v in per_seed[0].items() if isinstance(v, (int, float)) and v is not None]
            mean = {k: float(np.mean([s[k] for s in per_seed])) for k in keys}
            rows.append({"height_mode": mode, "delay_compensation": aware, "mean": mean, "per_seed": per_seed})
    drift = []
    for seed in seeds:
        # The guess is exact (the takeoff point seen from the marker in the drone's heading frame),
        # so the final error is the integrated optical-flow error alone.
        control = dataclasses.replace(config.control, marker_guess_m=(2.0, 2.0))
        estimator = LandingEstimator(est, control.marker_guess_m)
        record = fly(estimator, dead_reckoning_flight(10.0), lambda truth, nav: None, seed=seed, navdata=navdata,
                     video_delay_s=est.video_delay_s, navdata_delay_s=est.navdata_delay_s)
        error = record.estimate_position_g_m - record.truth_position_g_m
        drift.append(
            {
                "seed": seed,
                "final_horizontal_m": float(np.hypot(*error[-1, :2])),
                "final_height_m": float(error[-1, 2]),
                "max_horizontal_m": float(np.max(np.hypot(error[:, 0], error[:, 1]))),
            }
        )
    return {
        "flight_s": flight.duration_s,
        "seeds": list(seeds),
        "video_delay_s": est.video_delay_s,
        "navdata_delay_s": est.navdata_delay_s,
        "navdata_hz": navdata.rate_hz,
        "command_delay_s": est.command_delay_s,
        "rows": rows,
        "dead_reckoning_10s": drift,
    }


def markdown_report(result: dict) -> str:
    lines = [
        "## Estimator benchmark",
        "",
        f"Scripted lock-step flight ({result['flight_s']:.0f} s: the paper's trial, 1 m from the marker at 90 "
        "deg, marker in "
        f"view from ~6 s), navdata {result['navdata_hz']:.0f} Hz delayed {1000 * result['navdata_delay_s']:.0f} "
        "ms, video "
        f"30 fps delayed {1000 * result['video_delay_s']:.0f} ms, seeds {result['seeds']} (means shown). RMSE over the "
        "control ticks (30 ms) at which a fix had arrived within the marker timeout.",
        "",
        "| height mode | late measurements | RMSE 3-D cm | lateral cm | height cm | at now + command delay cm "
        "| yaw deg | fixes rejected |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        m = row["mean"]
        rejected = np.mean([s["counters"]["rejected_fixes"] for s in row["per_seed"]])
        lines.append(
            f"| {row['height_mode']} | "
            f"{'at capture time, re-propagated' if row['delay_compensation'] else 'fused on arrival'} | "
            f"{100 * m['rmse_seen_m']:.2f} | {100 * m['rmse_seen_lateral_m']:.2f} | "
            f"{100 * m['rmse_seen_height_m']:.2f} | "
            f"{100 * m['rmse_seen_command_ahead_m']:.2f} | {m['yaw_rmse_seen_deg']:.2f} | {rejected:.1f} |"
        )
    drift = result["dead_reckoning_10s"]
    finals = [d["final_horizontal_m"] for d in drift]
    lines += [
        "",
        "Dead reckoning without the marker, 10 s (climb and a square): horizontal drift at 10 s "
        + ", ".join(f"{100 * v:.1f}" for v in finals)
        + f" cm (mean {100 * float(np.mean(finals)):.1f} cm); height error "
        + ", ".join(f"{100 * d['final_height_m']:.1f}" for d in drift)
        + " cm.",
    ]
    return "\n".join(lines) + "\n"


def synthetic_fix_source(seed: int, lateral_std_per_m: float = 0.005, height_std_per_m: float = 0.008):
    """Fixes = truth + noise growing with height, when the marker is roughly under the drone."""
    rng = np.random.default_rng(seed + 100)

    def source(truth, nav):
        z = truth.position_g_m[2]
        if z < 0.3 or math.hypot(*truth.position_g_m[:2]) > 0.35 * z:
            return None
        position = truth.position_g_m + rng.normal(
            0.0, [lateral_std_per_m * z, lateral_std_per_m * z, height_std_per_m * z]
        )
        return MarkerFix(truth.t_s, position, position, truth.roll_rad, truth.pitch_rad,
                         wrap_angle(truth.yaw_rad + rng.normal(0.0, 0.01)), np.zeros((4, 2)), 0.1, (320.0, 180.0))

    return source
