"""`autoland fly --sim` and `autoland check --sim` as a user runs them: a separate process, the
simulated drone on loopback ephemeral ports, real sockets, real time."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autoland.cli import UserFacingError
from autoland.cli.fly import open_link
from autoland.params import load_config
from autoland.record.replay_link import ReplayDrone

SUMMARY_FIELDS = {"landed", "on_marker", "final_error_m", "yaw_error_deg", "duration_s", "states", "frames_processed",
                  "vision_hz", "latency_ms_p50", "latency_ms_p95", "counters", "identified"}
STATUS_LINE = re.compile(r"^\S+\s+h \S+ (m|)\s+marker (yes|no )")


def _autoland(*args):
    return [sys.executable, "-m", "autoland", *args]


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_fly_sim_lands_on_the_marker_from_the_papers_start(tmp_path):
    summary_path = tmp_path / "summary.json"
    run = subprocess.run(_autoland("fly", "--sim", "--strategy", "predictive", "--summary-json", str(summary_path),
                                   "--record-dir", str(tmp_path)), capture_output=True, text=True, timeout=170)
    assert run.returncode in (0, 7), run.stderr[-3000:]
    summary = json.loads(summary_path.read_text())
    assert set(summary) >= SUMMARY_FIELDS | {"sim_truth", "recording"}
    recording = summary["recording"]
    assert recording["complete"] and recording["error"] is None and recording["path"].startswith(str(tmp_path))
    # The station's own belief, by the criteria trials judge the truth with (control.outcome:
    # 5 cm, 5 deg), and exit 0 only then. Below the blind height it dead-reckons on the flow,
    # whose near-floor spikes can move the estimate a few cm in the last 0.2 s (a CI flight:
    # 3.4 -> 5.7 cm between 0.20 and 0.13 m), so the estimate may say 7 where the truth is on it.
    assert summary["landed"]
    believed = summary["final_error_m"] <= 0.05 and summary["yaw_error_deg"] <= 5.0
    assert summary["on_marker"] == believed and (run.returncode == 0) == believed
    assert summary["final_error_m"] <= 0.065 and summary["yaw_error_deg"] <= 5.0
    states = [s["state"] for s in summary["states"]]
    assert states[0] == "IDLE" and states[-3:] == ["TOUCHDOWN", "LANDED", "DONE"]
    assert all(s["reason"] for s in summary["states"])
    assert summary["frames_processed"] > 200 and summary["vision_hz"] > 20
    assert 0 < summary["latency_ms_p50"] <= summary["latency_ms_p95"] < 200
    # Where the simulated world says it touched down (the station cannot know the truth).
    truth = re.search(r"sim truth: touchdown ([\d.]+) cm from the marker centre, yaw ([\d.]+) deg", run.stderr)
    assert truth, run.stderr[-2000:]
    assert float(truth.group(1)) <= 5.0 and float(truth.group(2)) <= 5.0
    assert summary["sim_truth"]["distance_m"] * 100 == pytest.approx(float(truth.group(1)), abs=0.051)
    assert summary["sim_truth"]["cause"] in ("emergency", "land")


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_ctrl_c_lands_where_it_is_and_the_exit_code_says_aborted(tmp_path):
    summary_path = tmp_path / "summary.json"
    command = _autoland("fly", "--sim", "--summary-json", str(summary_path), "--record-dir", str(tmp_path))
    process = subprocess.Popen(command,
                               stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines = []
    started = time.monotonic()
    try:
        for line in process.stderr:  # stderr is a pipe here: plain status lines
            lines.append(line.rstrip("\n"))
            if line.startswith("CLIMB:"):
                process.send_signal(signal.SIGINT)
                break
        lines.extend(line.rstrip("\n") for line in process.stderr)
        code = process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    elapsed = time.monotonic() - started
    assert code == 5, "\n".join(lines[-30:])
    summary = json.loads(summary_path.read_text())
    states = [s["state"] for s in summary["states"]]
    assert "LAND_HERE" in states and "abort" in summary["states"][states.index("LAND_HERE")]["reason"]
    assert summary["landed"] and not summary["on_marker"]
    assert any("abort: landing" in line for line in lines)
    assert len(list(tmp_path.glob("*.mcap"))) == 1  # the recording was closed, not left half-written
    # Not a TTY: the status is a plain line every status_plain_period_s (2 s) plus one per
    # state change, not 24 lines a second.
    status = [line for line in lines if STATUS_LINE.match(line)]
    assert status and len(status) <= elapsed / 2.0 + len(states) + 2


@pytest.mark.slow
@pytest.mark.timeout(90)
def test_dry_run_does_everything_but_take_off(tmp_path):
    config = tmp_path / "short.yaml"
    config.write_text("station:\n  dry_run_s: 1.5\n")
    summary_path = tmp_path / "summary.json"
    run = subprocess.run(_autoland("fly", "--sim", "--dry-run", "--no-record", "--config", str(config),
                                   "--summary-json", str(summary_path)), capture_output=True, text=True, timeout=80)
    assert run.returncode == 0, run.stderr[-2000:]
    summary = json.loads(summary_path.read_text())
    states = [s["state"] for s in summary["states"]]
    assert states == ["IDLE", "DRY_RUN", "DONE"]
    assert not summary["landed"] and summary["frames_processed"] > 10
    assert "sim truth: no touchdown" in run.stderr


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_check_reports_a_ready_simulated_drone():
    run = subprocess.run(_autoland("check", "--sim"), capture_output=True, text=True, timeout=50)
    assert run.returncode == 0, run.stderr
    assert "battery     100 %" in run.stdout and "state       landed" in run.stdout
    assert "ready to fly" in run.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    "text, expected",
    [
        ("control:\n  slicing:\n    kpp: 1\n", "control.slicing.kpp: unknown key"),
        ("control:\n  climb_height_m: '1.3 m'\n", "control.climb_height_m: expected a number, got '1.3 m'"),
        ("control:\n  descent: {kp: -0.5}\n", "control.descent.kp: must be >= 0, got -0.5"),
    ],
)
def test_config_mistakes_stop_fly_with_one_line(tmp_path, text, expected):
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    command = _autoland("fly", "--sim", "--no-record", "--config", str(path))
    run = subprocess.run(command, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 1
    assert run.stderr.strip().count("\n") == 0 and "Traceback" not in run.stderr
    assert expected in run.stderr and str(path) in run.stderr


def test_a_drone_uri_names_the_link():
    config = load_config()
    with pytest.raises(UserFacingError, match="scheme must be one of udp, sim, replay"):
        with open_link("tcp://192.168.1.1", config):
            pass
    with pytest.raises(UserFacingError, match="seed must be an integer"):
        with open_link("sim://?seed=x", config):
            pass
    flight = Path(__file__).parent / "data" / "clean.mcap"
    with open_link(f"replay://{flight}", config) as (drone, server):
        assert isinstance(drone, ReplayDrone) and server is None
        assert drone.start_t_s <= drone.clock() < drone.end_t_s
    with pytest.raises(UserFacingError, match="cannot read"):
        with open_link("replay:///nonexistent/flight.mcap", config):
            pass


@pytest.mark.timeout(60)
def test_a_sim_uri_starts_a_simulated_drone_on_loopback():
    with open_link("sim://?seed=4", load_config()) as (link, server):
        assert server is not None and server.world.truth.ctrl_state_major == 2  # landed
        assert link.latest_navdata() is not None
