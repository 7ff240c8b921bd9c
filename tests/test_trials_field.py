"""The `field` trials profile: drones drawn over the real spread, deterministic per (seed, index),
carried in the trial record; `autoland sim` and `autoland fly --sim` fly one of them."""

from __future__ import annotations

import dataclasses
import re
import signal
import subprocess
import sys

import pytest

from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.trials.params import FLIGHT_MODEL_KEYS
from autoland.trials.randomise import draw_conditions, profile_configs, trial_configs

# The real spread each constant is drawn over (docs/simulator.md), SI.
FIELD_RANGES = {
    "tilt_gain_rad_per_unit": (0.2094, 0.6981),  # 12-40 deg/unit
    "tilt_time_constant_s": (0.1, 0.2),
    "command_dead_time_s": (0.0, 0.25),  # the firmware's part, on top of command_delay_s 0.1-0.12
    "velocity_per_sin_tilt_m_s": (17.0, 25.0),
    "velocity_time_constant_s": (1.5, 2.6),
    "climb_rate_per_gaz_m_s": (0.55, 0.9),
    "hover_brake_time_constant_s": (0.45, 0.9),
    "flow_scale": (0.75, 1.03),
    "yaw_drift_rad_s": (-0.0035, 0.0035),  # up to 0.2 deg/s either way
}


@pytest.fixture(scope="module")
def config():
    return load_config()


def test_field_draws_every_constant_within_its_real_range(config):
    profile = config.trials.profiles["field"]
    draws = [draw_conditions(profile, 0, index).flight_model_dict() for index in range(200)]
    assert set(FIELD_RANGES) == set(FLIGHT_MODEL_KEYS)
    for name, (low, high) in FIELD_RANGES.items():
        values = [d[name] for d in draws]
        assert all(low <= v <= high for v in values), name
        # Uniform over the range: both ends are reached within a tenth of it.
        assert min(values) < low + 0.1 * (high - low) and max(values) > high - 0.1 * (high - low), name


def test_field_draws_are_deterministic_per_seed_and_index(config):
    profile = config.trials.profiles["field"]
    assert draw_conditions(profile, 7, 3) == draw_conditions(profile, 7, 3)
    assert draw_conditions(profile, 7, 3) != draw_conditions(profile, 7, 4)
    assert draw_conditions(profile, 7, 3) != draw_conditions(profile, 8, 3)


def test_the_drone_is_drawn_after_the_rest_so_the_other_conditions_match_the_default(config):
    field_profile, default = config.trials.profiles["field"], config.trials.profiles["default"]
    field_names = {f.name for f in dataclasses.fields(field_profile)} - set(FLIGHT_MODEL_KEYS)
    assert all(getattr(field_profile, n) == getattr(default, n) for n in field_names)  # same ranges ...
    a, b = draw_conditions(field_profile, 0, 5), draw_conditions(default, 0, 5)
    assert dataclasses.replace(a, **{name: None for name in FLIGHT_MODEL_KEYS}) == b  # ... same draws
    assert b.flight_model_dict() == {}


def test_other_profiles_keep_the_sim_defaults_and_load_without_the_new_keys(config, tmp_path):
    for name in ("default", "harsh"):
        world_config, _ = trial_configs(config, draw_conditions(config.trials.profiles[name], 0, 0))
        assert world_config.sim.dynamics == config.sim.dynamics
        assert world_config.sim.sensors == config.sim.sensors
    overlay = tmp_path / "mine.yaml"
    overlay.write_text(
        "trials:\n  profiles:\n    mine:\n"
        + "".join(f"      {f.name}: {list(getattr(config.trials.profiles['default'], f.name))}\n"
                  for f in dataclasses.fields(config.trials.profiles["default"])
                  if getattr(config.trials.profiles["default"], f.name) is not None)
    )
    mine = load_config(overlay).trials.profiles["mine"]
    assert all(getattr(mine, name) is None for name in FLIGHT_MODEL_KEYS)


def test_the_world_flies_the_drawn_drone_and_the_station_keeps_its_assumptions(config):
    world_config, station_config, conditions = profile_configs(config, "field", 3)
    drawn = conditions.flight_model_dict()
    dyn, sensors = world_config.sim.dynamics, world_config.sim.sensors
    for name in ("tilt_gain_rad_per_unit", "tilt_time_constant_s", "command_dead_time_s", "velocity_per_sin_tilt_m_s",
                 "velocity_time_constant_s", "climb_rate_per_gaz_m_s", "hover_brake_time_constant_s"):
        assert getattr(dyn, name) == drawn[name]
    assert sensors.flow_scale == drawn["flow_scale"] and sensors.flow_scale_error == 0.0
    assert sensors.yaw_drift_offset_rad_s == drawn["yaw_drift_rad_s"] and sensors.yaw_drift_rad_s == 0.0
    world = SimWorld(world_config, seed=1)
    assert world._flow_scale == [drawn["flow_scale"]] * 2  # exactly the drawn scale, both axes
    assert station_config.sim == config.sim and station_config.control.predictive == config.control.predictive
    assert station_config.estimator == config.estimator
    record = conditions.to_dict()  # what the trial record carries under "parameters"
    assert all(record[name] == pytest.approx(drawn[name], abs=1e-6) for name in FLIGHT_MODEL_KEYS)
    with pytest.raises(KeyError, match="unknown trials profile 'nope'"):
        profile_configs(config, "nope", 0)


def _autoland(*args):
    return [sys.executable, "-m", "autoland", *args]


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_autoland_sim_serves_a_drawn_drone():
    process = subprocess.Popen(
        _autoland("sim", "--profile", "field", "--seed", "3", "--at-port", "0", "--navdata-port", "0",
                  "--video-port", "0"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        first, second = process.stdout.readline(), process.stdout.readline()
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
    assert first.startswith("profile field, trial 3: tilt_gain_rad_per_unit 0.")
    assert re.search(r"AT udp/\d+, navdata udp/\d+, video tcp/\d+", second)
    assert process.returncode == 0, err
    bad = subprocess.run(_autoland("sim", "--profile", "nope"), capture_output=True, text=True, timeout=30)
    assert bad.returncode == 1 and "unknown trials profile 'nope'" in bad.stderr and bad.stderr.count("\n") == 1


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_autoland_fly_sim_dry_run_flies_a_drawn_drone(tmp_path):
    short = tmp_path / "short.yaml"
    short.write_text("station:\n  dry_run_s: 0.5\n")
    run = subprocess.run(
        _autoland("fly", "--sim", "--profile", "field", "--seed", "3", "--dry-run", "--no-record", "--config",
                  str(short)),
        capture_output=True, text=True, timeout=50,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    refused = subprocess.run(_autoland("fly", "--profile", "field"), capture_output=True, text=True, timeout=30)
    assert refused.returncode == 1 and "--profile and --seed need --sim" in refused.stderr
