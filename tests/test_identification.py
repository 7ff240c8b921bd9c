"""Identification in flight: the fits on synthetic data with known constants, the refusals, and
seeded lock-step flights of drawn drones (dead time, tilt gain, tilt lag, video delay)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from autoland.control.autopilot import Autopilot
from autoland.estimation.identification import (
    FlightIdentifier,
    fit_command_to_tilt,
    fit_tilt_to_velocity,
    fit_video_delay,
)
from autoland.params import load_config
from autoland.record.reader import read_recording
from autoland.record.recorder import FlightRecorder
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime
from autoland.station.replay import replay_recording
from autoland.station.status import format_identification
from autoland.trials.randomise import draw_conditions
from autoland.trials.report import aggregate_identification
from autoland.trials.runner import TrialTask, run_trial
from autoland.types import PilotCommand


@pytest.fixture(scope="module")
def config():
    return load_config(overrides={"station": {"lockstep_frame_stride": 2}})


def _first_order(t: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    y = np.zeros_like(u)
    for k in range(1, t.size):
        a = math.exp(-(t[k] - t[k - 1]) / tau)
        y[k] = a * y[k - 1] + (1.0 - a) * u[k - 1]
    return y


def _synthetic_flight(seed: int, *, loop_delay: float, gain: float, tau: float, relative_video_delay: float):
    """Commands held 0.2-0.8 s at random values, tilt = gain * lag(command delayed), navdata at
    15 Hz with attitude noise, marker angles = tilt + a slow translation term, at 15 Hz."""
    rng = np.random.default_rng(seed)
    t_fine = np.arange(0.0, 30.0, 0.001)
    change = np.cumsum(rng.uniform(0.2, 0.8, 80))
    values = rng.uniform(-0.3, 0.3, (80, 2))
    index = np.searchsorted(change, t_fine)
    commands_roll = np.where(index < 80, values[np.minimum(index, 79), 0], 0.0)
    commands_pitch = np.where(index < 80, values[np.minimum(index, 79), 1], 0.0)
    delayed = np.searchsorted(t_fine, t_fine - loop_delay)
    roll = gain * _first_order(t_fine, commands_roll[delayed], tau) + 0.01
    pitch = -gain * _first_order(t_fine, commands_pitch[delayed], tau) - 0.005
    # Held from t: values[0] from 0, values[k] from change[k - 1] (the index's searchsorted rule).
    t_cmd = np.concatenate([[0.0], change[:-1]])
    keep = t_cmd < 30.0
    cmd_rows = np.column_stack([t_cmd[keep], np.zeros(int(keep.sum())), values[keep, 0], values[keep, 1]])
    t_nav = np.arange(1.0, 30.0, 1.0 / 15.0)
    t_nav = t_nav + rng.uniform(0.0, 0.01, t_nav.size)  # link jitter
    nav_roll = np.interp(t_nav, t_fine, roll) + rng.normal(0, 0.002, t_nav.size)
    nav_pitch = np.interp(t_nav, t_fine, pitch) + rng.normal(0, 0.002, t_nav.size)
    nav_rows = np.column_stack([t_nav, nav_roll, nav_pitch, np.ones(t_nav.size)])
    t_fix = np.arange(10.0, 29.0, 1.0 / 15.0)
    drift = 0.05 * np.sin(0.4 * t_fix)  # the translation's slow part of the marker's direction
    u = -np.interp(t_fix - relative_video_delay, t_fine, roll) + drift + rng.normal(0, 0.003, t_fix.size)
    v = -np.interp(t_fix - relative_video_delay, t_fine, pitch) - drift + rng.normal(0, 0.003, t_fix.size)
    fix_rows = np.column_stack([t_fix, u, v])
    return cmd_rows, nav_rows, fix_rows


@pytest.mark.parametrize("seed, loop_delay, gain, tau, video", [
    (1, 0.14, 0.21, 0.10, 0.06), (2, 0.35, 0.63, 0.18, 0.12), (3, 0.25, 0.45, 0.14, 0.02)])
def test_synthetic_fits_recover_the_constants(config, seed, loop_delay, gain, tau, video):
    p = config.estimator.identification
    cmd_rows, nav_rows, fix_rows = _synthetic_flight(seed, loop_delay=loop_delay, gain=gain, tau=tau,
                                                     relative_video_delay=video)
    tilt = fit_command_to_tilt(cmd_rows, nav_rows, p)
    assert not isinstance(tilt, str), tilt
    assert abs(tilt.estimates["loop_delay_s"] - loop_delay) < 0.015
    assert abs(tilt.estimates["tilt_gain_rad"] / gain - 1.0) < 0.05
    assert abs(tilt.estimates["tilt_time_constant_s"] / tau - 1.0) < 0.15
    assert 0.0 < tilt.stds["loop_delay_s"] < 0.02
    fit = fit_video_delay(fix_rows, np.column_stack([nav_rows[:, :3], np.full(nav_rows.shape[0], 1.3)]), p)
    assert not isinstance(fit, str), fit
    assert abs(fit.estimates["relative_video_delay_s"] - video) < 0.015


def _video_flight(seed: int, relative_video_delay: float, height_m: float = 0.8):
    """A centring drone seen from above: tilt steps (held 0.5-1.5 s, through a 0.3 s lag) and the
    translation they drive (g sin(tilt), drag 1.7 s, integrated twice, in body axes). The marker's
    direction in the image turns with both (tilt, translation over the height), seen
    `relative_video_delay` after the navdata saw the tilt. Navdata at 15 Hz with jitter and
    0.001 rad attitude noise; fixes at 30 Hz with 0.0003 rad (0.2 px) noise."""
    rng = np.random.default_rng(seed)
    dt = 0.002
    t = np.arange(0.0, 12.0, dt)
    step_index = np.searchsorted(np.cumsum(rng.uniform(0.5, 1.5, 40)), t)
    tilt = _first_order(t, rng.uniform(-0.03, 0.03, (41, 2))[step_index], 0.3)  # (roll, pitch) FLU, rad
    acceleration = 9.81 * np.column_stack([np.sin(tilt[:, 1]), -np.sin(tilt[:, 0])])
    velocity = 1.7 * np.column_stack([_first_order(t, acceleration[:, c], 1.7) for c in (0, 1)])
    position = np.cumsum(velocity, axis=0) * dt  # body axes, m
    t_nav = np.arange(0.0, 12.0, 1.0 / 15.0) + rng.uniform(0.0, 0.01, 180)
    nav_rows = np.column_stack([t_nav] + [np.interp(t_nav, t, tilt[:, c]) + rng.normal(0.0, 0.001, t_nav.size)
                                          for c in (0, 1)] + [np.full(t_nav.size, height_m)])
    t_fix = np.arange(3.0, 11.0, 1.0 / 30.0)
    seen = t_fix - relative_video_delay
    u = -np.interp(seen, t, tilt[:, 0]) - np.interp(seen, t, position[:, 1]) / height_m
    v = -np.interp(seen, t, tilt[:, 1]) + np.interp(seen, t, position[:, 0]) / height_m
    noise = rng.normal(0.0, 3e-4, (t_fix.size, 2))
    return np.column_stack([t_fix, u + noise[:, 0], v + noise[:, 1]]), nav_rows


def test_the_video_delay_fit_is_unbiased_by_the_translation_the_tilt_drives(config):
    """Seeded synthetic flights with known delays: neither the translation's image motion (larger
    than the tilt's at periods of a second) nor the navdata's interpolated noise pulls the delay.
    Bias (median error) within 5 ms, median |error| within 8 ms, every one with an uncertainty."""
    p = config.estimator.identification
    errors = []
    for seed in range(8):
        for delay in (0.04, 0.1, 0.16):
            fit = fit_video_delay(*_video_flight(seed, delay), p)
            assert not isinstance(fit, str), fit
            assert fit.excitation > p.min_video_excitation_rad
            assert 0.0 < fit.stds["relative_video_delay_s"] < p.max_delay_std_s
            errors.append(fit.estimates["relative_video_delay_s"] - delay)
    assert abs(float(np.median(errors))) < 0.005, errors
    assert float(np.median(np.abs(errors))) < 0.008, errors


def test_a_video_delay_without_tilt_to_see_keeps_the_configured_one(config):
    """Navdata noise alone, the marker still: the video fit finds no excitation, the identifier
    keeps the configured video delay and says why."""
    p = config.estimator.identification
    rng = np.random.default_rng(3)
    identifier = FlightIdentifier(p, dead_time_s=0.1, video_delay_s=0.1, navdata_delay_s=0.04,
                                  camera_intrinsics=(700.0, 700.0, 320.0, 180.0))
    for t in np.arange(0.0, 12.0, 1.0 / 15.0):
        roll, pitch = rng.normal(0.0, 0.001, 2)
        identifier._navdata.append((t, roll, pitch, 0.0, 0.0, 0.0, 1.0, 1.2))
    for t in np.arange(3.0, 11.0, 1.0 / 30.0):
        identifier._fixes.append((t, *rng.normal(0.0, 3e-4, 2), 0.0, 0.0, 0.0))
    video = identifier.update(12.0).video_delay_s
    assert not video.identified and video.value == 0.1
    assert "excitation" in video.reason


def test_tilt_to_velocity_recovers_k_and_tau_v(config):
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 40.0, 1.0 / 15.0)
    roll = np.repeat(rng.uniform(-0.08, 0.08, t.size // 15 + 1), 15)[: t.size]
    pitch = np.repeat(rng.uniform(-0.08, 0.08, t.size // 15 + 1), 15)[: t.size]
    k, tau_v, scale = 22.0, 2.2, 0.8
    force_x, force_y = np.sin(pitch) * np.cos(roll), -np.sin(roll)
    vx = scale * _first_order(t, k * force_x, tau_v) + 0.02 + rng.normal(0, 0.02, t.size)
    vy = scale * _first_order(t, k * force_y, tau_v) - 0.01 + rng.normal(0, 0.02, t.size)
    rows = np.column_stack([t, roll, pitch, np.zeros(t.size), vx, vy, np.ones(t.size)])
    fit = fit_tilt_to_velocity(rows, config.estimator.identification)
    assert not isinstance(fit, str), fit
    assert abs(fit.estimates["velocity_gain_flow_m_s"] / (scale * k) - 1.0) < 0.1
    assert abs(fit.estimates["velocity_time_constant_s"] / tau_v - 1.0) < 0.15


def test_nothing_to_fit_keeps_the_configured_values(config):
    p = config.estimator.identification
    identifier = FlightIdentifier(p, dead_time_s=0.1, video_delay_s=0.1, navdata_delay_s=0.04,
                                  camera_intrinsics=(700.0, 700.0, 320.0, 180.0))
    for k in range(50):
        identifier.on_command(0.05 * k, PilotCommand.hovering())  # only hover: nothing commanded
    result = identifier.update(3.0)
    for name, value in result.values().items():
        assert not value.identified, name
        assert value.value == value.configured
        assert value.reason
    assert result.dead_time_s.value == 0.1
    assert result.tilt_gain_rad.value == p.nominal.tilt_gain_rad
    assert "[" in result.summary_line()


def test_an_estimate_outside_its_sanity_range_is_refused(config):
    p = dataclasses.replace(config.estimator.identification, tilt_gain_range_rad=(0.5, 1.0))
    cmd_rows, nav_rows, _ = _synthetic_flight(4, loop_delay=0.15, gain=0.21, tau=0.1, relative_video_delay=0.05)
    identifier = FlightIdentifier(p, dead_time_s=0.1, video_delay_s=0.1, navdata_delay_s=0.04,
                                  camera_intrinsics=(700.0, 700.0, 320.0, 180.0))
    identifier._commands.extend(tuple(r) for r in cmd_rows)
    identifier._navdata.extend((r[0], r[1], r[2], 0.0, 0.0, 0.0, 1.0, 1.3) for r in nav_rows)
    result = identifier.update(30.0)
    assert result.dead_time_s.identified and abs(result.dead_time_s.value - 0.11) < 0.015
    gain = result.tilt_gain_rad
    assert not gain.identified and gain.value == p.nominal.tilt_gain_rad
    assert gain.estimate is not None and abs(gain.estimate - 0.21) < 0.01
    assert "sanity range" in gain.reason


def _drawn_world(config, seed: int):
    """A drone drawn over the real spread: tilt gain 1-3x nominal, dead time, tilt lag, video delay."""
    rng = np.random.default_rng(seed)
    gain_factor, dead, tau, video = rng.uniform(1.0, 3.0), rng.uniform(0.1, 0.3), rng.uniform(0.1, 0.2), \
        rng.uniform(0.075, 0.2)
    sim = config.sim
    world_config = dataclasses.replace(config, sim=dataclasses.replace(
        sim, dynamics=dataclasses.replace(sim.dynamics, tilt_gain_rad_per_unit=sim.euler_angle_max_rad * gain_factor,
                                          tilt_time_constant_s=tau, command_dead_time_s=0.0),
        scenario=dataclasses.replace(sim.scenario, command_delay_s=dead, video_delay_s=video,
                                     navdata_delay_s=config.estimator.navdata_delay_s)))
    return world_config, {"dead_time_s": dead, "tilt_gain_rad": world_config.sim.dynamics.tilt_gain_rad_per_unit,
                          "tilt_time_constant_s": tau, "video_delay_s": video}


def _identify_drawn_drones():
    """Five seeded flights (40 s each at most) of drawn drones: their identification errors."""
    config = load_config()  # every frame through the vision, as the trials fly
    errors: dict[str, list[float]] = {"dead_time_s": [], "tilt_gain_rad": [], "video_delay_s": []}
    for seed in (1001, 1002, 1003, 1004, 1005):
        world_config, truth = _drawn_world(config, seed)
        autopilot = Autopilot(config, "predictive")
        runtime = LockstepRuntime(config, SimWorld(world_config, seed), autopilot)
        result = runtime.run(max_time_s=40.0)
        identified = autopilot.identifier.update(result.sim_time_s)
        assert identified.dead_time_s.identified and identified.tilt_gain_rad.identified
        errors["dead_time_s"].append(abs(identified.dead_time_s.value - truth["dead_time_s"]))
        errors["tilt_gain_rad"].append(abs(identified.tilt_gain_rad.value / truth["tilt_gain_rad"] - 1.0))
        video = identified.video_delay_s
        if video.identified:
            errors["video_delay_s"].append(abs(video.value - truth["video_delay_s"]))
        else:
            assert video.value == config.estimator.video_delay_s and video.reason
    return errors


@pytest.fixture(scope="module")
def drawn_drone_errors():
    return _identify_drawn_drones()


@pytest.mark.slow
def test_lockstep_flights_identify_the_dead_time_and_tilt_gain_of_drawn_drones(drawn_drone_errors):
    """The dead time and the tilt gain identified in every flight, within 30 ms and 15 % (medians)."""
    errors = drawn_drone_errors
    assert float(np.median(errors["dead_time_s"])) < 0.03, errors
    assert float(np.median(errors["tilt_gain_rad"])) < 0.15, errors


@pytest.mark.slow
def test_lockstep_flights_identify_the_video_delay_of_drawn_drones(drawn_drone_errors):
    """The video delay identified in at least three flights, within 20 ms (median of those); a
    flight that does not identify it keeps the configured value and says why."""
    errors = drawn_drone_errors
    assert len(errors["video_delay_s"]) >= 3, errors
    assert float(np.median(errors["video_delay_s"])) < 0.02, errors


def test_a_recorded_lockstep_flight_reports_its_identification(config, tmp_path):
    """The summary's `identified`, the recording's /identification channel (read back, no unknown
    topic), the status line: all from one short landing of the nominal drone."""

    autopilot = Autopilot(config, "predictive")
    with FlightRecorder(tmp_path / "f.mcap", {}) as recorder:
        result = LockstepRuntime(config, SimWorld(config, 5), autopilot, recorder=recorder).run(max_time_s=40.0)
    identified = result.summary["identified"]
    assert set(identified) >= {"t_s", "dead_time_s", "tilt_gain_rad", "video_delay_s", "flow_scale"}
    dead = identified["dead_time_s"]
    assert dead["identified"] and dead["configured"] == config.control.command_delay_s
    true_dead = config.sim.scenario.command_delay_s + config.sim.dynamics.command_dead_time_s
    assert abs(dead["value"] - true_dead) < 0.03 and 0 < dead["std"] < 0.04
    true_gain = config.sim.dynamics.tilt_gain_rad_per_unit
    assert abs(identified["tilt_gain_rad"]["value"] / true_gain - 1.0) < 0.1
    recording = read_recording(tmp_path / "f.mcap")
    messages = recording.values("identification")
    assert len(messages) == autopilot.identifier.updates >= 2
    assert messages[-1][1]["dead_time_s"]["value"] == dead["value"]
    assert "/identification" not in recording.unknown_topics()
    line = format_identification(autopilot.identification)
    assert line.startswith("id dead ") and f"gain {math.degrees(true_gain):.2g}" in line


def test_trial_records_carry_the_identification_error(config):

    record = run_trial(config, "default", TrialTask("predictive", 0, 1000), max_sim_time_s=30.0)
    ident = record["identification"]
    assert set(ident) == {"dead_time_s", "tilt_gain_rad", "tilt_time_constant_s", "video_delay_s",
                          "velocity_gain_m_s", "velocity_time_constant_s", "flow_scale"}
    dead = ident["dead_time_s"]
    assert dead["truth"] is not None and dead["error"] == pytest.approx(dead["value"] - dead["truth"], abs=1e-4)
    assert abs(dead["error"]) < 0.03
    summary = aggregate_identification([record])
    assert summary["dead_time_s"]["error_median"] == pytest.approx(abs(dead["error"]), abs=1e-5)


def test_a_drone_with_three_times_the_tilt_gain_and_0_3_s_dead_time_lands(config):
    """Lock-step: 3x the nominal tilt gain (36 deg per unit), 0.3 s command dead time, tilt lag
    0.18 s: identified in the climb, flown with scaled commands and a longer prediction."""
    sim = config.sim
    world_config = dataclasses.replace(config, sim=dataclasses.replace(
        sim, dynamics=dataclasses.replace(sim.dynamics, tilt_gain_rad_per_unit=3.0 * sim.euler_angle_max_rad,
                                          tilt_time_constant_s=0.18, command_dead_time_s=0.0),
        scenario=dataclasses.replace(sim.scenario, command_delay_s=0.3)))
    autopilot = Autopilot(config, "predictive")
    result = LockstepRuntime(config, SimWorld(world_config, 4), autopilot).run(max_time_s=60.0)
    assert result.outcome is not None and result.outcome.result == "landed"
    assert result.outcome.on_marker and result.true_error_m is not None and result.true_error_m < 0.065
    assert autopilot.command_scale == pytest.approx(1.0 / 3.0, rel=0.05)
    assert autopilot.identification.dead_time_s.identified


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_three_times_gain_0_36_s_dead_time_drone_lands_over_loopback_in_real_time(tmp_path, config):
    """`autoland fly --sim --profile field --seed 1016`: trial 1016's drone (tilt gain 3.0x nominal,
    36 deg/unit; command delay plus firmware dead time 0.36 s) flown in real time over loopback;
    exit 0 (on the marker), the summary's `identified` near the drawn constants."""
    drawn = draw_conditions(config.trials.profiles["field"], 0, 1016)
    assert drawn.tilt_gain_rad_per_unit == pytest.approx(3.0 * 0.2094, rel=0.02)
    # Real time on a shared machine: a flight's timing is not the lock-step's. Every flight must land
    # (no crash, no loss of control); one of four on the marker. Measured on an idle machine, 3 of 5
    # flights on the marker (the others 5.1-5.3 cm off; at the gain floor of 0.75, 2 of 3); loaded CI
    # runs once put both of two flights 6.1 and 6.3 cm off, and another one 8.6 cm off.
    for attempt in range(4):
        summary_path = tmp_path / f"summary{attempt}.json"
        run = subprocess.run(
            [sys.executable, "-m", "autoland", "fly", "--sim", "--profile", "field", "--seed", "1016", "--strategy",
             "predictive", "--no-record", "--summary-json", str(summary_path)],
            capture_output=True, text=True, timeout=220,
        )
        summary = json.loads(summary_path.read_text())
        assert summary["landed"] and run.returncode in (0, 7), run.stderr[-2000:]
        if run.returncode == 0:
            break
    assert run.returncode == 0, run.stderr[-2000:]
    identified = summary["identified"]
    assert identified["tilt_gain_rad"]["identified"]
    assert abs(identified["tilt_gain_rad"]["value"] / drawn.tilt_gain_rad_per_unit - 1.0) < 0.15
    assert identified["dead_time_s"]["identified"] and identified["dead_time_s"]["value"] > 0.25
    assert "id dead " in run.stderr


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_flight_that_applied_its_identified_video_delay_replays(tmp_path):
    """`autoland fly --sim` with `apply_video_delay: true` (frames dated by the identified delay from
    its first fit on) over loopback, recorded; its replay processes the same frames (keyed by their
    frame numbers, not by a capture time the changed delay moved) and reproduces the flight."""
    config_path = tmp_path / "apply.yaml"
    config_path.write_text("estimator:\n  identification:\n    apply_video_delay: true\n")
    summary_path = tmp_path / "summary.json"
    run = subprocess.run(
        [sys.executable, "-m", "autoland", "fly", "--sim", "--strategy", "predictive", "--config", str(config_path),
         "--record-dir", str(tmp_path), "--summary-json", str(summary_path)],
        capture_output=True, text=True, timeout=220,
    )
    summary = json.loads(summary_path.read_text())
    assert summary["landed"] and run.returncode in (0, 7), run.stderr[-2000:]
    video = summary["identified"]["video_delay_s"]
    assert video["identified"] and video["value"] != video["configured"]  # the frames' dating changed
    (flight,) = tmp_path.glob("*.mcap")
    recording = read_recording(flight)
    report = replay_recording(recording)
    skipped = report.counters.skipped_before_idr
    assert report.frames_processed == report.recorded_frames - skipped
    assert report.fixes == report.recorded_fixes > 50 and report.fix_diff.max_m < 0.01
    assert report.same_states and report.commands.fraction_within(0.01) >= 0.95
