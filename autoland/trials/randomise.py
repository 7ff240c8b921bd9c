"""Per-trial conditions drawn from a `trials:` profile, and the configs and world they make. Pure.

Seeds (deterministic for a seed whatever the worker count):
- a trial's *conditions* come from (seed, index) only, so trial i flies the same start, delays,
  wind and calibration errors with every strategy: the strategies are compared pairwise;
- the trial's *seed* (the world's sensor noise and biases, the message jitter) comes from
  (seed, strategy, index). Neither depends on which worker runs the trial or when.

The station side keeps the configured (nominal) camera, marker size and delays; only the world
gets the true, perturbed ones, as a real flight would.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from autoland.trials.params import FLIGHT_MODEL_KEYS, TrialProfile
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

_CONDITIONS_STREAM = 0x7C0D  # SeedSequence keys: distinct streams from one user seed
_TRIAL_STREAM = 0x7E1A
_JITTER_STREAM = 0x717E


def strategy_key(strategy: str) -> int:
    """A stable integer for a strategy name (Python's hash() of a str changes per process)."""
    return zlib.crc32(strategy.encode("utf-8"))


def trial_seed(seed: int, strategy: str, index: int) -> int:
    """The world's seed for trial `index` of `strategy`: from (seed, strategy, index) only."""
    sequence = np.random.SeedSequence([_TRIAL_STREAM, int(seed), strategy_key(strategy), int(index)])
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class TrialConditions:
    index: int
    start_distance_m: float
    start_bearing_rad: float
    start_heading_rad: float
    marker_yaw_rad: float
    noise_scale: float
    image_noise_scale: float
    command_delay_s: float
    navdata_delay_s: float
    video_delay_s: float
    command_jitter_s: float
    navdata_jitter_s: float
    video_jitter_s: float
    wind_g_m_s: tuple[float, float]
    gust_std_m_s: float
    focal_error: tuple[float, float]  # fx, fy
    principal_point_error_px: tuple[float, float]  # cx, cy
    mount_tilt_error_rad: tuple[float, float]  # roll, pitch
    marker_size_error: float
    # The drone's flight-model constants (trials.params.FLIGHT_MODEL_KEYS); None = the sim default.
    tilt_gain_rad_per_unit: float | None = None
    tilt_time_constant_s: float | None = None
    command_dead_time_s: float | None = None  # the firmware's, on top of command_delay_s
    velocity_per_sin_tilt_m_s: float | None = None
    velocity_time_constant_s: float | None = None
    climb_rate_per_gaz_m_s: float | None = None
    hover_brake_time_constant_s: float | None = None
    flow_scale: float | None = None
    yaw_drift_rad_s: float | None = None  # signed

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = [round(float(v), 6) for v in value]
            elif isinstance(value, float):
                value = round(value, 6) if f.name != "yaw_drift_rad_s" else round(value, 8)
            out[f.name] = value
        return out

    def flight_model_dict(self) -> dict[str, float]:
        """The flight-model constants this trial drew (those left at the sim default are not in it)."""
        return {name: getattr(self, name) for name in FLIGHT_MODEL_KEYS if getattr(self, name) is not None}


def draw_conditions(profile: TrialProfile, seed: int, index: int) -> TrialConditions:
    """Trial `index`'s conditions: every value uniform in its profile range, from (seed, index)."""
    rng = np.random.default_rng(np.random.SeedSequence([_CONDITIONS_STREAM, int(seed), int(index)]))

    def uniform(name: str) -> float:
        low, high = getattr(profile, name)
        return float(rng.uniform(low, high)) if high > low else float(low)

    # Always the same number of draws in the same order, whatever the ranges.
    values: dict[str, Any] = {
        name: uniform(name)
        for name in (
            "start_distance_m", "start_bearing_rad", "start_heading_rad", "marker_yaw_rad", "noise_scale",
            "image_noise_scale", "command_delay_s", "navdata_delay_s", "video_delay_s", "command_jitter_s",
            "navdata_jitter_s", "video_jitter_s", "gust_std_m_s", "marker_size_error",
        )
    }
    wind_speed = uniform("wind_speed_m_s")
    wind_direction = float(rng.uniform(-math.pi, math.pi))
    pairs: dict[str, Any] = {
        name: (uniform(name), uniform(name))
        for name in ("focal_error", "principal_point_error_px", "mount_tilt_error_rad")
    }
    # The drone, after everything else (so a profile without it draws the rest as before): one draw
    # per constant whether the profile sets its range or not.
    drone: dict[str, Any] = {}
    for name in FLIGHT_MODEL_KEYS:
        u = float(rng.uniform(0.0, 1.0))
        bounds = getattr(profile, name)
        drone[name] = None if bounds is None else float(bounds[0] + u * (bounds[1] - bounds[0]))
    return TrialConditions(
        index=int(index),
        wind_g_m_s=(wind_speed * math.cos(wind_direction), wind_speed * math.sin(wind_direction)),
        **values,
        **pairs,
        **drone,
    )


def profile_configs(config: AutolandConfig, profile_name: str, index: int, seed: int = 0):
    """(world_config, station_config, conditions) of trial `index` of `autoland trials --profile
    profile_name --seed seed`: one drawn drone to fly in real time (`autoland sim`, `fly --sim`).

    A KeyError names the profile and the known ones."""
    profiles = config.trials.profiles
    if profile_name not in profiles:
        raise KeyError(f"unknown trials profile {profile_name!r} (known: {', '.join(sorted(profiles))})")
    conditions = draw_conditions(profiles[profile_name], seed, index)
    world_config, station_config = trial_configs(config, conditions)
    return world_config, station_config, conditions


def _drone_sim(sim, c: TrialConditions):
    """The `sim:` section with the trial's drawn flight-model constants (the rest as configured)."""
    dynamics_changes = {
        name: getattr(c, name)
        for name in ("tilt_gain_rad_per_unit", "tilt_time_constant_s", "command_dead_time_s",
                     "velocity_per_sin_tilt_m_s", "velocity_time_constant_s", "climb_rate_per_gaz_m_s",
                     "hover_brake_time_constant_s")
        if getattr(c, name) is not None
    }
    sensor_changes: dict[str, float] = {}
    if c.flow_scale is not None:  # exactly this scale on both axes
        sensor_changes.update(flow_scale=c.flow_scale, flow_scale_error=0.0)
    if c.yaw_drift_rad_s is not None:  # exactly this drift rate
        sensor_changes.update(yaw_drift_rad_s=0.0, yaw_drift_offset_rad_s=c.yaw_drift_rad_s)
    return dataclasses.replace(
        sim,
        dynamics=dataclasses.replace(sim.dynamics, **dynamics_changes),
        sensors=dataclasses.replace(sim.sensors, **sensor_changes),
    )


def _camera_numbers(camera_params):
    """The camera with a calibration file resolved into numbers (so that errors can be applied)."""
    if camera_params.calibration_file is None:
        return camera_params

    model = CameraModel.from_params(camera_params)
    k, d = model.camera_matrix, [float(v) for v in model.distortion]
    if len(d) != 5:
        raise ValueError(f"camera.calibration_file: trials perturb 5 distortion coefficients, the file has {len(d)}")
    return dataclasses.replace(
        camera_params, width_px=model.width_px, height_px=model.height_px, fx_px=float(k[0, 0]), fy_px=float(k[1, 1]),
        cx_px=float(k[0, 2]), cy_px=float(k[1, 2]), distortion=tuple(d), calibration_file=None,
    )


def start_pose_g(conditions: TrialConditions) -> tuple[tuple[float, float, float], float]:
    """The takeoff point in the marker frame G and the true heading there."""
    heading_g = conditions.marker_yaw_rad
    towards_marker = heading_g + conditions.start_bearing_rad
    d = conditions.start_distance_m
    return (-d * math.cos(towards_marker), -d * math.sin(towards_marker), 0.0), heading_g


def trial_configs(config: AutolandConfig, conditions: TrialConditions):
    """(world_config, station_config) for one trial.

    The world's config carries the true camera, marker, scenario and drone; the station's is the
    configured one, except the operator's marker guess turned into the IMU's heading frame
    (the operator says "1 m ahead of the nose"; the IMU's x axis is its heading reading 0).
    """
    c = conditions
    camera = _camera_numbers(config.camera)
    roll, pitch, yaw = camera.mount_correction_rpy_rad
    true_camera = dataclasses.replace(
        camera,
        fx_px=camera.fx_px * (1.0 + c.focal_error[0]),
        fy_px=camera.fy_px * (1.0 + c.focal_error[1]),
        cx_px=camera.cx_px + c.principal_point_error_px[0],
        cy_px=camera.cy_px + c.principal_point_error_px[1],
        mount_correction_rpy_rad=(roll + c.mount_tilt_error_rad[0], pitch + c.mount_tilt_error_rad[1], yaw),
    )
    true_marker = dataclasses.replace(config.marker, size_m=config.marker.size_m * (1.0 + c.marker_size_error))
    sim = _drone_sim(config.sim, c)
    position, heading_g = start_pose_g(c)
    base = sim.scenario
    scenario = dataclasses.replace(
        base,
        start_position_g_m=position,
        start_yaw_rad=heading_g,
        reported_yaw_at_start_rad=c.start_heading_rad,
        command_delay_s=c.command_delay_s,
        navdata_delay_s=c.navdata_delay_s,
        video_delay_s=c.video_delay_s,
        noise_scale=base.noise_scale * c.noise_scale,
        wind_mean_g_m_s=(base.wind_mean_g_m_s[0] + c.wind_g_m_s[0], base.wind_mean_g_m_s[1] + c.wind_g_m_s[1]),
        gust_std_m_s=base.gust_std_m_s + c.gust_std_m_s,
    )
    render = dataclasses.replace(sim.render, noise_std=sim.render.noise_std * c.image_noise_scale)
    world_config = dataclasses.replace(
        config, camera=true_camera, marker=true_marker, sim=dataclasses.replace(sim, scenario=scenario, render=render)
    )
    gx, gy = config.control.marker_guess_m
    ch, sh = math.cos(c.start_heading_rad), math.sin(c.start_heading_rad)
    guess = (ch * gx - sh * gy, sh * gx + ch * gy)
    station_config = dataclasses.replace(config, control=dataclasses.replace(config.control, marker_guess_m=guess))
    return world_config, station_config


class JitteredWorld:
    """A SimWorld whose messages each take a little longer, at random (Wi-Fi jitter).

    Navdata and video are delivered as captured `delay + U(0, jitter)` ago (capture times never
    go backwards: the video is one TCP stream, navdata sequence numbers drop older datagrams);
    commands reach the world `U(0, jitter)` late, in order. Everything else is the world's.
    """

    def __init__(self, world, seed: int, *, command_jitter_s: float, navdata_jitter_s: float, video_jitter_s: float):
        self._world = world
        self._rng = np.random.default_rng(np.random.SeedSequence([_JITTER_STREAM, int(seed)]))
        self.command_jitter_s = command_jitter_s
        self.navdata_jitter_s = navdata_jitter_s
        self.video_jitter_s = video_jitter_s
        self._last_nav_t = -math.inf
        self._last_video_t = -math.inf
        self._pending: list[tuple[float, str, object]] = []  # (due, kind, payload), in order
        self._last_due = -math.inf

    def __getattr__(self, name):
        return getattr(self._world, name)

    def _late(self, jitter_s: float, last_t: float) -> float:
        extra = float(self._rng.uniform(0.0, jitter_s)) if jitter_s > 0.0 else 0.0
        return max(last_t, self._world.t_s - extra)

    def navdata_report(self, t_s: float | None = None):
        if t_s is not None or self.navdata_jitter_s <= 0.0:
            return self._world.navdata_report(t_s)
        self._last_nav_t = self._late(self.navdata_jitter_s, self._last_nav_t)
        return self._world.navdata_report(self._last_nav_t)

    def render_bottom(self, t_s: float | None = None):
        if t_s is not None or self.video_jitter_s <= 0.0:
            return self._world.render_bottom(t_s)
        self._last_video_t = self._late(self.video_jitter_s, self._last_video_t)
        return self._world.render_bottom(self._last_video_t)

    def _send(self, kind: str, payload) -> None:
        if self.command_jitter_s <= 0.0:
            getattr(self._world, kind)(payload)
            return
        due = max(self._last_due, self._world.t_s + float(self._rng.uniform(0.0, self.command_jitter_s)))
        self._last_due = due
        self._pending.append((due, kind, payload))

    def command(self, action) -> None:
        self._send("command", action)

    def pcmd(self, command) -> None:
        self._send("pcmd", command)

    def _deliver_due(self) -> None:
        world = self._world
        while self._pending and self._pending[0][0] <= world.t_s + 1e-12:
            _, kind, payload = self._pending.pop(0)
            getattr(world, kind)(payload)

    def step(self, dt_s: float) -> None:
        world = self._world
        t_end = world.t_s + dt_s
        self._deliver_due()
        while self._pending and self._pending[0][0] < t_end:
            world.step(max(0.0, self._pending[0][0] - world.t_s))
            self._deliver_due()
        world.step(max(0.0, t_end - world.t_s))
        self._deliver_due()
