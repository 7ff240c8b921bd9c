"""`autoland trials`: config errors, randomisation, determinism across workers, outputs."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from autoland.cli import main
from autoland.config import ConfigError
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.trials import report
from autoland.trials.params import TrialProfile
from autoland.trials.progress import Progress
from autoland.trials.randomise import JitteredWorld, draw_conditions, start_pose_g, trial_configs, trial_seed
from autoland.trials.runner import run_trials
from autoland.types import FlightAction, PilotCommand


@pytest.fixture(scope="module")
def config():
    return load_config()


def _yaml(tmp_path, text: str):
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            "trials:\n  profiles:\n    default:\n      start_distance_m: [1.2, 0.8]\n",
            "trials.profiles.default.start_distance_m: inverted range [1.2, 0.8]",
        ),
        (
            "trials:\n  profiles:\n    harsh:\n      wind_sped_m_s: [0, 1]\n",
            "trials.profiles.harsh.wind_sped_m_s: unknown key",
        ),
        ("trials:\n  colour: red\n", "trials.colour: unknown key"),
        ("control:\n  outcome:\n    on_marker_error_m: -0.05\n", "control.outcome.on_marker_error_m: must be > 0"),
        (
            "trials:\n  profiles:\n    default:\n      video_delay_s: [0.1, 0.9]\n",
            "trials.profiles.default.video_delay_s: must be <= 0.5",
        ),
    ],
)
def test_bad_trials_section_is_one_line(tmp_path, text, expected):
    path = _yaml(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {expected}") and "\n" not in message
    result = CliRunner().invoke(main, ["trials", "--trials", "1", "--config", str(path)])
    assert result.exit_code == 1 and result.output.count("\n") == 1
    assert result.output.startswith("autoland: error: ") and expected in result.output


def test_cli_refuses_unknown_strategy_and_profile():
    result = CliRunner().invoke(main, ["trials", "--strategy", "slicing,hover"])
    assert result.exit_code == 1 and "--strategy" in result.output and "hover" in result.output
    result = CliRunner().invoke(main, ["trials", "--profile", "windy"])
    assert result.exit_code == 1 and "--profile" in result.output and "harsh" in result.output


def test_harsh_profile_doubles_delays_and_noise_and_adds_gusts(config):
    default, harsh = config.trials.profiles["default"], config.trials.profiles["harsh"]
    doubled = ("noise_scale", "image_noise_scale", "command_delay_s", "navdata_delay_s", "video_delay_s",
               "command_jitter_s", "navdata_jitter_s", "video_jitter_s")
    for name in doubled:
        assert getattr(harsh, name) == pytest.approx(tuple(2 * v for v in getattr(default, name))), name
    assert default.gust_std_m_s == (0.0, 0.0) and harsh.gust_std_m_s[0] > 0
    for f in dataclasses.fields(TrialProfile):  # everything else is the paper's start, unchanged
        if f.name not in doubled + ("gust_std_m_s",):
            assert getattr(harsh, f.name) == getattr(default, f.name), f.name


# ---------------------------------------------------------------------------------- randomisation


def test_conditions_stay_in_their_ranges_and_depend_on_seed_and_index_only(config):
    profile = config.trials.profiles["default"]
    drawn = [draw_conditions(profile, 3, i) for i in range(50)]
    assert draw_conditions(profile, 3, 7) == drawn[7]
    assert draw_conditions(profile, 4, 7) != drawn[7]
    assert len({c.start_distance_m for c in drawn}) == 50
    for c in drawn:
        for name in ("start_distance_m", "start_bearing_rad", "marker_yaw_rad", "noise_scale", "command_delay_s",
                     "navdata_delay_s", "video_delay_s", "video_jitter_s", "marker_size_error"):
            low, high = getattr(profile, name)
            assert low <= getattr(c, name) <= high, name
        for name in ("focal_error", "principal_point_error_px", "mount_tilt_error_rad"):
            low, high = getattr(profile, name)
            assert all(low <= v <= high for v in getattr(c, name)), name
        assert math.hypot(*c.wind_g_m_s) <= profile.wind_speed_m_s[1] + 1e-12


def test_a_fixed_range_fixes_the_value(config):
    profile = dataclasses.replace(
        config.trials.profiles["default"], start_distance_m=(1.0, 1.0), gust_std_m_s=(0.0, 0.0)
    )
    assert {draw_conditions(profile, 0, i).start_distance_m for i in range(5)} == {1.0}


def test_trial_seed_differs_per_strategy_and_index_and_is_stable_across_processes():
    seeds = {trial_seed(0, s, i) for s in ("slicing", "pid", "predictive") for i in range(20)}
    assert len(seeds) == 60
    code = "from autoland.trials.randomise import trial_seed; print(trial_seed(5, 'slicing', 3))"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={"PYTHONHASHSEED": "123", "PATH": ""})
    assert int(other.stdout) == trial_seed(5, "slicing", 3)


def test_trial_configs_give_the_world_the_true_camera_and_the_station_the_configured_one(config):
    conditions = draw_conditions(config.trials.profiles["harsh"], 1, 2)
    world_config, station_config = trial_configs(config, conditions)
    assert world_config.camera.fx_px == pytest.approx(config.camera.fx_px * (1 + conditions.focal_error[0]))
    assert world_config.camera.cy_px == pytest.approx(config.camera.cy_px + conditions.principal_point_error_px[1])
    assert world_config.marker.size_m == pytest.approx(config.marker.size_m * (1 + conditions.marker_size_error))
    scenario = world_config.sim.scenario
    assert (scenario.command_delay_s, scenario.video_delay_s) == (conditions.command_delay_s, conditions.video_delay_s)
    assert scenario.gust_std_m_s == pytest.approx(conditions.gust_std_m_s)
    assert math.hypot(*scenario.start_position_g_m[:2]) == pytest.approx(conditions.start_distance_m)
    assert station_config.camera == config.camera and station_config.marker == config.marker
    assert station_config.estimator == config.estimator and station_config.sim == config.sim
    # The operator's "1 m ahead" guess, in the IMU's heading frame, is near the true marker offset.
    true_offset = np.array(scenario.marker_offset_from_takeoff_m())
    guess = np.array(station_config.control.marker_guess_m)
    bearing = conditions.start_bearing_rad
    assert np.linalg.norm(true_offset - guess) <= abs(conditions.start_distance_m - 1) + abs(bearing) * 1.1 + 1e-9


def test_start_pose_puts_the_marker_ahead_of_the_nose_at_the_bearing(config):
    conditions = dataclasses.replace(draw_conditions(config.trials.profiles["default"], 0, 0), start_bearing_rad=0.0,
                                     marker_yaw_rad=math.pi / 2, start_distance_m=1.0)
    position, heading = start_pose_g(conditions)
    assert position == pytest.approx((0.0, -1.0, 0.0)) and heading == pytest.approx(math.pi / 2)


def test_jittered_world_delays_messages_within_the_bound_and_in_order(config):
    world = SimWorld(config, seed=0)
    jittered = JitteredWorld(world, 11, command_jitter_s=0.02, navdata_jitter_s=0.02, video_jitter_s=0.0)
    delivered = []
    original = world.pcmd
    world.pcmd = lambda command: (delivered.append((world.t_s, command.roll)), original(command))
    sent = []
    for i in range(40):
        roll = i / 100
        sent.append((jittered.t_s, roll))
        jittered.pcmd(PilotCommand(hover=False, roll=roll))
        jittered.step(0.005)
    jittered.step(0.05)
    assert [r for _, r in delivered] == [r for _, r in sent]  # all, in order
    lateness = [d - s for (d, _), (s, _) in zip(delivered, sent, strict=True)]
    assert min(lateness) >= 0 and max(lateness) <= 0.02 + 0.005 + 1e-9 and max(lateness) > 0.005
    jittered.command(FlightAction.TAKEOFF)
    jittered.step(0.1)
    captures = []
    for _ in range(50):
        jittered.step(0.005)
        captures.append(jittered.navdata_report().t_capture_s)
    assert captures == sorted(captures)
    ages = [world.t_s - c for c in captures[-1:]]
    assert all(
        world.scenario.navdata_delay_s - 1e-9 <= a <= world.scenario.navdata_delay_s + 0.02 + 0.005 for a in ages
    )


# ---------------------------------------------------------------------------------- runs


@pytest.mark.slow
def test_per_trial_results_are_identical_with_one_and_two_workers(config):
    # 2 simulated seconds per trial (the takeoff, every camera frame through the vision):
    # enough for the noise, jitter and vision to shape the record, short enough for a test.
    one = run_trials(config, ("pid", "slicing"), 2, seed=9, workers=1, max_sim_time_s=2.0)
    two = run_trials(config, ("pid", "slicing"), 2, seed=9, workers=2, max_sim_time_s=2.0)
    assert [(r["strategy"], r["index"]) for r in one] == [("pid", 0), ("pid", 1), ("slicing", 0), ("slicing", 1)]
    assert report.strip_wall_times(one) == report.strip_wall_times(two)
    # Same conditions for trial i whatever the strategy, different worlds (seeds).
    assert one[0]["parameters"] == one[2]["parameters"] and one[0]["seed"] != one[2]["seed"]
    assert one[0]["outcome"]["end_position_g_m"] != one[1]["outcome"]["end_position_g_m"]
    assert all(r["outcome"]["end_position_g_m"][2] > 0.2 for r in one)  # they did take off


def _record(strategy, index, *, success, error, yaw, time_s, failure=None, ignoring_yaw=None):
    return {
        "strategy": strategy,
        "index": index,
        "seed": index,
        "parameters": {},
        "outcome": {
            "success": success,
            "success_ignoring_yaw": success if ignoring_yaw is None else ignoring_yaw,
            "failure": failure,
            "final_error_m": error,
            "yaw_error_deg": yaw,
            "landing_time_s": time_s,
            "final_position_g_m": None if error is None else [error, 0.0],
            "vision_hz": 30.0,
            "sim_time_s": 20.0,
        },
        "wall_s": 5.0,
    }


def test_report_has_exactly_the_documented_keys_and_paper_definitions():
    records = [
        _record("slicing", 0, success=True, error=0.02, yaw=1.0, time_s=10.0),
        _record("slicing", 1, success=True, error=0.04, yaw=3.0, time_s=14.0),
        _record("slicing", 2, success=False, error=0.09, yaw=2.0, time_s=30.0, failure="final error > 5 cm"),
        _record(
            "px4", 0, success=False, error=0.03, yaw=80.0, time_s=8.0, failure="yaw error > 5 deg", ignoring_yaw=True
        ),
        _record("px4", 1, success=False, error=None, yaw=None, time_s=None, failure="marker_lost"),
    ]
    document = report.build_report(records, ("slicing", "px4"), {"profile": "default", "seed": 0})
    assert set(document) >= {"strategies", "trials"}
    for name in ("slicing", "px4"):
        assert set(document["strategies"][name]) == set(report.STRATEGY_KEYS)
    s = document["strategies"]["slicing"]
    assert s["success_rate"] == pytest.approx(2 / 3, abs=1e-4)
    assert s["final_error_m_mean"] == pytest.approx(0.03)  # successes only, as Table 1 row 5
    assert s["landing_time_s_mean"] == pytest.approx(12.0)
    assert s["failures"] == {"final error > 5 cm": 1}
    assert s["sim_speedup"] == pytest.approx(4.0) and s["wall_s"] == pytest.approx(15.0)
    assert document["details"]["slicing"]["final_error_m_mean_all"] == pytest.approx(0.05)
    p = document["strategies"]["px4"]
    assert p["success_rate"] == 0 and p["final_error_m_mean"] is None
    assert document["details"]["px4"]["success_rate_ignoring_yaw"] == pytest.approx(0.5)
    table = report.markdown_table(document)
    assert "| Paper (real, slicing) | `slicing` | `px4` |" in table
    assert "| 3 | The percentage of successful landings | 85.0 % | 66.7 % | 0.0 % |" in table
    assert (
        "| 5 | The average distance, camera centre to marker centre, after successful landing | 2.9 cm | 3.0 cm | – |"
        in table
    )
    assert "success not counting the yaw error | – | 66.7 % | 50.0 % |" in table


def test_plot_writes_a_png(tmp_path):
    records = [_record("slicing", i, success=i % 2 == 0, error=0.01 * i, yaw=1.0, time_s=10.0) for i in range(6)]
    document = report.build_report(records, ("slicing",), {})
    path = tmp_path / "scatter.png"
    report.plot_final_positions(document, str(path), 0.13, 0.05)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_progress_is_plain_and_sparse_off_a_terminal():
    stream = io.StringIO()
    progress = Progress(100, stream, tty=False, clock=lambda: 0.0)
    for i in range(100):
        progress.update({"outcome": {"success": i % 2 == 0}})
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in stream.getvalue()
    assert lines[-1].startswith("trials: 100/100 trials (100 %), 50 successes")
    stream = io.StringIO()
    progress = Progress(3, stream, tty=True, clock=lambda: 0.0)
    for _ in range(3):
        progress.update({"outcome": {"success": True}})
    assert stream.getvalue().count("\r") == 3 and stream.getvalue().endswith("\n")


def test_cli_writes_json_markdown_and_plot(tmp_path):
    # A mission timeout of 3 s: the trial ends quickly (landing where it is) and is a failure.
    path = _yaml(tmp_path, "control:\n  phases:\n    mission_timeout_s: 3.0\n")
    out = tmp_path / "t.json"
    result = CliRunner().invoke(
        main,
        [
            "trials",
            "--trials",
            "1",
            "--strategy",
            "pid",
            "--workers",
            "1",
            "--config",
            str(path),
            "--json",
            str(out),
            "--markdown",
            str(tmp_path / "t.md"),
            "--plot",
            str(tmp_path / "t.png"),
        ],
    )
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    assert set(document["strategies"]["pid"]) == set(report.STRATEGY_KEYS)
    trial = document["trials"][0]
    assert {"seed", "parameters", "outcome"} <= set(trial) and trial["outcome"]["success"] is False
    assert document["strategies"]["pid"]["failures"] == {trial["outcome"]["failure"]: 1}
    assert (tmp_path / "t.md").read_text().startswith("| # | Test topic | Paper (real, slicing) | `pid` |")
    assert (tmp_path / "t.png").stat().st_size > 1000
    assert document["run"]["machine"]["nproc"] >= 1
