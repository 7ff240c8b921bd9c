"""A scripted flight in lock-step simulated time, to measure the estimator against the truth.

Pure and deterministic: a smooth trajectory through waypoints gives the truth; a sensor model
gives navdata as the AR.Drone reports it (optical-flow velocity with noise and a per-flight bias,
ultrasound height, attitude, a drifting yaw with an arbitrary zero); marker fixes come from a
caller-supplied source (rendered frames through the vision pipeline, or a synthetic one), so this
module knows nothing of cameras or renderers. Each measurement reaches the estimator at its
capture time + its delay, in arrival order, as in the real station.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from autoland.frames import ground_from_body, rot_z, wrap_angle
from autoland.types import MarkerFix, NavSample

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class TruthState:
    t_s: float
    position_g_m: np.ndarray
    velocity_g_m_s: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float

    @property
    def ground_from_body(self) -> np.ndarray:
        return ground_from_body(self.roll_rad, self.pitch_rad, self.yaw_rad)


class ScriptedFlight:
    """Waypoints (t, x, y, z, yaw) in G joined by minimum-jerk segments; attitude follows the
    horizontal acceleration as a quadrotor's must (pitch forward to accelerate forward)."""

    def __init__(self, waypoints: list[tuple[float, float, float, float, float]]):
        if len(waypoints) < 2 or any(b[0] <= a[0] for a, b in pairwise(waypoints)):
            raise ValueError("waypoints need at least two entries with increasing times")
        self.waypoints = [tuple(map(float, w)) for w in waypoints]

    @property
    def duration_s(self) -> float:
        return self.waypoints[-1][0]

    def _segment(self, t_s: float):
        w = self.waypoints
        if t_s <= w[0][0]:
            return w[0], w[0], 0.0, 1.0
        for a, b in pairwise(w):
            if t_s <= b[0]:
                return a, b, t_s - a[0], b[0] - a[0]
        return w[-1], w[-1], 0.0, 1.0

    def _kinematics(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        a, b, tau, span = self._segment(t_s)
        s = min(max(tau / span, 0.0), 1.0)
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk: zero velocity and acceleration at the ends
        d_blend = (30 * s**2 - 60 * s**3 + 30 * s**4) / span
        dd_blend = (60 * s - 180 * s**2 + 120 * s**3) / span**2
        start, end = np.array(a[1:4]), np.array(b[1:4])
        yaw = a[4] + wrap_angle(b[4] - a[4]) * blend
        return start + (end - start) * blend, (end - start) * d_blend, (end - start) * dd_blend, yaw

    def truth(self, t_s: float) -> TruthState:
        position, velocity, acceleration, yaw = self._kinematics(t_s)
        heading_acc = rot_z(-yaw) @ acceleration  # in the yaw-only frame
        pitch = math.atan2(heading_acc[0], GRAVITY_M_S2)  # > 0 nose down accelerates forward
        roll = math.atan2(-heading_acc[1], GRAVITY_M_S2)  # > 0 right side down accelerates right
        return TruthState(t_s, position, velocity, roll, pitch, yaw)


@dataclass(frozen=True)
class NavdataModel:
    """The firmware's reports; defaults follow the simulator's `sim.sensors` (docs/simulator.md)."""

    rate_hz: float = 15.0  # navdata_demo
    flow_noise_m_s: float = 0.03
    flow_bias_m_s: float = 0.02  # std of the per-flight bias, per axis
    height_noise_m: float = 0.01
    attitude_noise_rad: float = 0.001
    yaw_noise_rad: float = 0.002
    yaw_drift_rad_s: float = 0.001  # the gyro heading drifts at this rate
    reported_yaw_at_start_rad: float = 0.0  # the drone's heading reads this at takeoff


def navdata_sample(truth: TruthState, model: NavdataModel, start_yaw_rad: float, bias_b: np.ndarray,
                   rng: np.random.Generator) -> NavSample:
    """One NavSample (frame B, capture time = truth time) from the truth."""
    velocity_b = truth.ground_from_body.T @ truth.velocity_g_m_s + bias_b + rng.normal(0.0, model.flow_noise_m_s, 3)
    yaw = truth.yaw_rad - start_yaw_rad + model.reported_yaw_at_start_rad + model.yaw_drift_rad_s * truth.t_s
    return NavSample(
        t_capture_s=truth.t_s,
        state_flags=1,
        ctrl_state_major=3,
        battery_pct=90.0,
        roll_rad=truth.roll_rad + rng.normal(0.0, model.attitude_noise_rad),
        pitch_rad=truth.pitch_rad + rng.normal(0.0, model.attitude_noise_rad),
        yaw_rad=wrap_angle(yaw + rng.normal(0.0, model.yaw_noise_rad)),
        height_m=max(0.0, truth.position_g_m[2] + rng.normal(0.0, model.height_noise_m)),
        velocity_body_m_s=(float(velocity_b[0]), float(velocity_b[1]), float(velocity_b[2])),
    )


FixSource = Callable[[TruthState, NavSample | None], "MarkerFix | None"]


@dataclass
class FlightRecord:
    """Estimate vs truth at every control tick."""

    t_s: np.ndarray  # tick times ("now")
    truth_position_g_m: np.ndarray  # (n, 3)
    estimate_position_g_m: np.ndarray  # (n, 3)
    command_truth_position_g_m: np.ndarray  # truth at now + command delay
    command_estimate_position_g_m: np.ndarray  # estimator's prediction for now + command delay
    truth_yaw_rad: np.ndarray
    estimate_yaw_rad: np.ndarray
    marker_seen: np.ndarray  # bool: a fix captured within the estimator's marker timeout
    frames: int
    fixes: int

    def rmse_m(self, mask: np.ndarray | None = None, axes=slice(0, 3)) -> float:
        mask = self.marker_seen if mask is None else mask
        error = self.estimate_position_g_m[mask, axes] - self.truth_position_g_m[mask, axes]
        return float(np.sqrt(np.mean(np.sum(error**2, axis=1)))) if error.size else float("nan")


def fly(
    estimator,
    flight: ScriptedFlight,
    fix_source: FixSource,
    *,
    seed: int,
    navdata: NavdataModel = NavdataModel(),
    fps: float = 30.0,
    video_delay_s: float = 0.1,
    navdata_delay_s: float = 0.04,
    command_delay_s: float = 0.1,
    tick_s: float = 0.03,
    marker_timeout_s: float = 0.5,
) -> FlightRecord:
    """Run `flight` through `estimator` (a LandingEstimator) in simulated time."""
    rng = np.random.default_rng(seed)
    bias_b = np.append(rng.normal(0.0, navdata.flow_bias_m_s, 2), 0.0)
    start_yaw = flight.truth(0.0).yaw_rad
    events: list[tuple[float, int, str, object]] = []  # (arrival time, order, kind, payload)
    order = 0
    latest_nav: NavSample | None = None
    frames = fixes = 0
    # Captures in time order; the navdata hint a frame gets is the latest navdata captured before it.
    captures = [(i / navdata.rate_hz, "nav") for i in range(int(flight.duration_s * navdata.rate_hz) + 1)]
    captures += [(i / fps, "frame") for i in range(int(flight.duration_s * fps) + 1)]
    captures.sort()
    fix_times: list[float] = []
    for t_capture, kind in captures:
        truth = flight.truth(t_capture)
        order += 1
        if kind == "nav":
            latest_nav = navdata_sample(truth, navdata, start_yaw, bias_b, rng)
            heapq.heappush(events, (t_capture + navdata_delay_s, order, "nav", latest_nav))
        else:
            frames += 1
            fix = fix_source(truth, latest_nav)
            if fix is not None:
                fixes += 1
                fix_times.append(t_capture)
                heapq.heappush(events, (t_capture + video_delay_s, order, "fix", fix))
    ticks = np.arange(0.0, flight.duration_s, tick_s)
    record: dict[str, list] = {k: [] for k in ("truth", "est", "ctruth", "cest", "tyaw", "eyaw", "seen")}
    fix_times_arr = np.array(fix_times)
    for now in ticks:
        while events and events[0][0] <= now:
            _, _, kind, payload = heapq.heappop(events)
            if kind == "nav":
                estimator.add_navdata(payload)
            else:
                estimator.add_marker_fix(payload)
        estimate = estimator.estimate(now)
        ahead = estimator.predict(now + command_delay_s)
        truth = flight.truth(now)
        record["truth"].append(truth.position_g_m)
        record["est"].append(estimate.position_g_m)
        record["ctruth"].append(flight.truth(now + command_delay_s).position_g_m)
        record["cest"].append(ahead.position_g_m)
        record["tyaw"].append(truth.yaw_rad)
        record["eyaw"].append(estimate.yaw_rad)
        # "Seen" as the estimator can know it: a fix captured within the timeout and already arrived.
        arrived = fix_times_arr[(fix_times_arr + video_delay_s <= now)]
        record["seen"].append(bool(arrived.size and now - arrived.max() <= marker_timeout_s))
    return FlightRecord(
        t_s=ticks,
        truth_position_g_m=np.array(record["truth"]),
        estimate_position_g_m=np.array(record["est"]),
        command_truth_position_g_m=np.array(record["ctruth"]),
        command_estimate_position_g_m=np.array(record["cest"]),
        truth_yaw_rad=np.array(record["tyaw"]),
        estimate_yaw_rad=np.array(record["eyaw"]),
        marker_seen=np.array(record["seen"], dtype=bool),
        frames=frames,
        fixes=fixes,
    )


def landing_flight(start_g_m=(0.0, -1.0), start_yaw_rad=math.pi / 2, climb_m: float = 1.3) -> ScriptedFlight:
    """The paper's trial (section 5.2): take off 1 m from the marker at 90 deg to it, climb and fly
    towards it without seeing it, then, with the marker in view: slices of quick lateral moves
    (up to ~0.5 m/s), the yaw alignment, more slices and the descent."""
    sx, sy = start_g_m
    return ScriptedFlight(
        [
            (0.0, sx, sy, 0.0, start_yaw_rad),
            (3.0, sx, sy, climb_m, start_yaw_rad),
            (7.0, sx * 0.4, sy * 0.4, climb_m, start_yaw_rad),  # marker not yet in view
            (9.0, 0.1, 0.1, climb_m, start_yaw_rad),
            (10.5, -0.2, 0.1, climb_m, start_yaw_rad),  # slices
            (12.0, 0.15, -0.1, climb_m, start_yaw_rad),
            (13.5, -0.1, -0.15, 1.2, start_yaw_rad),
            (16.0, 0.0, 0.0, 1.2, 0.0),  # yaw alignment
            (17.5, 0.2, 0.05, 1.1, 0.0),
            (19.0, -0.15, -0.05, 1.0, 0.0),
            (20.5, 0.0, 0.0, 0.9, 0.0),
            (24.0, 0.0, 0.0, 0.35, 0.0),  # descent
        ]
    )


def dead_reckoning_flight(duration_s: float = 10.0) -> ScriptedFlight:
    """Ten seconds without the marker: climb and fly a square, back near the takeoff point."""
    return ScriptedFlight(
        [
            (0.0, -2.0, -2.0, 0.0, 0.0),
            (2.0, -2.0, -2.0, 1.2, 0.0),
            (4.5, -1.2, -2.0, 1.2, 0.0),
            (7.0, -1.2, -1.2, 1.2, 1.0),
            (duration_s, -2.0, -1.6, 1.0, 1.0),
        ]
    )
