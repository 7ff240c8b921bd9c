"""The recorded test flights (tests/data/, made by scripts/make_test_flights.py from the simulated
drone over real sockets) replayed fast through the station's vision, estimator and autopilot.

Tolerance: the station logs each navdata sample and vision result at the instant its control loop
hands it to the autopilot, and hints vision with the newest navdata received before the frame, so
a replay re-delivers the same inputs at the same instants: the replayed estimator track must stay
within ESTIMATE_TOLERANCE_M of the recorded one at every recorded estimate (measured: within
7e-7 m, the recorded JSON's rounding), the state sequence must be the same, 99 % of the PCMDs
within 0.01 of those sent (measured: all) and at most 1 % of the control steps in another state
than recorded (measured: none).
"""

from __future__ import annotations

import math
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from autoland.cli import main
from autoland.params import load_config
from autoland.record.reader import read_recording
from autoland.record.recorder import FlightRecorder
from autoland.record.replay_link import ReplayDrone
from autoland.station.realtime import RealtimeStation
from autoland.station.replay import replay_recording

DATA = Path(__file__).resolve().parent / "data"
FLIGHTS = ("clean", "marker_lost", "navdata_loss")
ESTIMATE_TOLERANCE_M = 0.001
REGENERATE = ("the replay no longer matches the recording: if vision, the estimator or the autopilot changed "
              "on purpose, regenerate tests/data with scripts/make_test_flights.py")
YAW_TOLERANCE_RAD = math.radians(0.5)
PCMD_TOLERANCE = 0.01  # 99 % of the replayed PCMDs within this of those sent ...
STEP_TOLERANCE = 0.01  # ... and at most 1 % of the steps in another state (measured: 0 of ~850)


def _flight(name: str) -> Path:
    path = DATA / f"{name}.mcap"
    assert path.is_file(), f"{path} missing: run scripts/make_test_flights.py"
    return path


@pytest.fixture(scope="module")
def replays():
    cache = {}

    def get(name):
        if name not in cache:
            recording = read_recording(_flight(name))
            cache[name] = (recording, replay_recording(recording))
        return cache[name]

    return get


@pytest.mark.parametrize("name", FLIGHTS)
def test_replay_reproduces_the_recorded_flight(replays, name):
    recording, report = replays(name)
    assert recording.complete and recording.problems == []
    assert _flight(name).stat().st_size <= 2_000_000
    c = report.counters
    # Decoded packet counts: every datagram the station accepted, every frame it could decode.
    assert c.navdata_datagrams == len(recording.topic("navdata_in"))
    assert report.nav_samples == len(recording.topic("/navdata")) <= c.navdata_accepted
    assert c.navdata_malformed == c.navdata_checksum_failures == 0
    assert c.video_bytes == sum(len(m.data) for m in recording.topic("video_in"))
    # The recording starts when the station does, after the link connected: the frames before
    # the first IDR in it cannot be decoded (at most one GOP).
    assert c.decode_errors == 0 and c.skipped_before_idr < 30
    assert c.frames_decoded + c.skipped_before_idr >= report.recorded_frames > 100
    # Marker detections: the same frames processed, the marker seen in the same ones, same fixes.
    assert report.frames_processed == report.recorded_frames - c.skipped_before_idr
    assert report.fixes == report.recorded_fixes > 50
    assert report.fix_diff.compared == report.recorded_fixes and report.fix_diff.max_m < ESTIMATE_TOLERANCE_M
    # The estimator track, within tolerance at every recorded estimate.
    assert report.estimate_diff.compared >= len(recording.topic("/estimate")) - 5
    assert report.estimate_diff.max_m < ESTIMATE_TOLERANCE_M, REGENERATE
    assert report.estimate_diff.max_yaw_rad < YAW_TOLERANCE_RAD, REGENERATE
    # The state sequence, and the commands the drone would have been sent.
    assert report.same_states and report.replayed_states[-1] == "DONE", REGENERATE
    # The station's threads hand inputs over at its next step: one that arrived right at a step
    # may have gone either way, and a condition close to its threshold (yaw aligned ...) can then
    # flip some steps later. The recorded drone, not the replayed commands, flies on, so the
    # replay falls back in step: tolerances on steps, not identity.
    assert report.control_state_mismatches <= STEP_TOLERANCE * report.control_steps, REGENERATE
    cc = report.commands
    assert cc.pilot_compared > 100 and cc.pilot_unmatched <= 2, REGENERATE
    assert cc.fraction_within(PCMD_TOLERANCE) >= 1 - STEP_TOLERANCE, REGENERATE
    assert cc.actions_agree and [a for _, a in cc.recorded_actions][:1] == ["takeoff"]
    assert report.outcome == "landed"


def test_the_marker_lost_flight_loses_and_regains_the_marker(replays):
    recording, report = replays("marker_lost")
    assert {"HOLD", "REACQUIRE"} & set(report.recorded_states)
    times = [m.t_s for m in recording.topic("/marker")]
    assert max(b - a for a, b in zip(times, times[1:], strict=False)) > 1.0  # the video stalled
    states = report.recorded_states
    assert states.index("ACQUIRE") < max(i for i, s in enumerate(states) if s in ("HOLD", "REACQUIRE"))
    assert report.replayed_states[-1] == "DONE"


def test_the_navdata_loss_flight_shows_the_loss(replays):
    _, lossy = replays("navdata_loss")
    _, clean = replays("clean")
    assert lossy.counters.navdata_lost > 20  # sequence gaps, as the link counted them
    assert clean.counters.navdata_lost == 0


def _cut(path: Path, fraction: float, out: Path) -> Path:
    data = path.read_bytes()
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


def test_a_truncated_flight_replays_what_it_could_read(replays, tmp_path):
    _, full = replays("clean")
    cut = _cut(_flight("clean"), random.Random(6).uniform(0.3, 0.6), tmp_path / "cut.mcap")
    recording = read_recording(cut)
    assert not recording.complete and any("cut short" in p for p in recording.problems)
    report = replay_recording(recording)
    assert 0 < report.counters.navdata_datagrams < full.counters.navdata_datagrams
    assert report.replayed_states == full.replayed_states[: len(report.replayed_states)]
    assert report.estimate_diff.compared > 50 and report.estimate_diff.max_m < ESTIMATE_TOLERANCE_M
    assert "INCOMPLETE" in report.lines()[0] and any("cut short" in line for line in report.lines())


_RERECORD = textwrap.dedent(
    """
    import sys, time
    from autoland.record.reader import read_recording
    from autoland.record.recorder import FlightRecorder
    source = read_recording(sys.argv[1])
    metadata = {k: v for k, v in source.metadata["autoland"].items()}
    with FlightRecorder(sys.argv[2], metadata, flush_interval_s=0.2) as rec:
        start, wall = source.messages[0].t_s, time.monotonic()
        for i, m in enumerate(sorted(source.messages, key=lambda m: m.t_s)):
            delay = (m.t_s - start) / 8 - (time.monotonic() - wall)  # the flight at 8x speed
            if delay > 0:
                time.sleep(delay)
            if m.name in ("navdata_in", "video_in", "at_out"):
                rec.raw(m.name, m.t_s, m.data)
            else:
                rec.derived(m.name, m.t_s, m.value)
            if i == 300:
                print("flying", flush=True)
    """
)


@pytest.mark.slow
def test_a_flight_killed_mid_recording_still_replays(tmp_path):
    killed = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", _RERECORD, str(_flight("clean")), str(killed)],
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "flying"
    time.sleep(1.0)
    child.send_signal(signal.SIGKILL)
    child.wait(10)
    result = CliRunner().invoke(main, ["replay", str(killed), "--fast"])
    assert result.exit_code == 0, result.output
    assert "INCOMPLETE" in result.output and "navdata:" in result.output and "states:" in result.output
    recording = read_recording(killed)
    assert not recording.complete and len(recording.topic("navdata_in")) > 20


def test_replay_with_another_config_reports_the_difference(tmp_path):
    cut = _cut(_flight("clean"), 0.6, tmp_path / "part.mcap")  # past EXCITE: the marker seen
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text("camera:\n  fx_px: 770.0\n  fy_px: 770.0\n")  # another calibration: fixes scale by 10 %
    result = CliRunner().invoke(main, ["replay", str(cut), "--fast", "--config", str(tuned)])
    assert result.exit_code == 0, result.output
    line = next(text for text in result.output.splitlines() if text.startswith("estimate:"))
    max_cm = float(line.split("max ")[1].split(" cm")[0])
    assert max_cm > 0.5  # the new estimates differ, and it says by how much
    bad = tmp_path / "bad.yaml"
    bad.write_text("estimator:\n  q_velocity: fast\n")
    result = CliRunner().invoke(main, ["replay", str(_flight("clean")), "--fast", "--config", str(bad)])
    assert result.exit_code == 1 and result.output.strip().count("\n") == 0
    assert "estimator.q_velocity: expected a number, got 'fast'" in result.output


def test_replay_of_a_file_that_is_not_a_flight_is_one_line(tmp_path):
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"PK\x03\x04 a zip, not a flight")
    result = CliRunner().invoke(main, ["replay", str(not_mcap)])
    assert result.exit_code == 1 and result.output.strip().count("\n") == 0 and "not an MCAP recording" in result.output
    derived_only = tmp_path / "derived.mcap"

    with FlightRecorder(derived_only, {}) as rec:
        rec.derived("control", 1.0, {"t_s": 1.0, "state": "IDLE"})
    result = CliRunner().invoke(main, ["replay", str(derived_only), "--fast"])
    assert result.exit_code == 1 and "no raw navdata or video to replay" in result.output


def test_replay_drone_at_recorded_speed_keeps_the_recorded_clock():
    recording = read_recording(_flight("clean"))
    config = load_config(base=recording.config())
    drone = ReplayDrone(recording, params=config.link, realtime=True, speed=40.0, video=False)
    received = []
    drone.on_navdata(lambda navdata, t: received.append((t, drone.clock())))
    with drone:
        deadline = time.monotonic() + 10
        while not drone.finished and time.monotonic() < deadline:
            time.sleep(0.05)
    assert drone.finished and len(received) == drone.counters.navdata_accepted >= len(recording.topic("navdata_in")) - 2
    # Each datagram arrives when the clock (wall time mapped onto the recording) reaches its time.
    lags = [clock - t for t, clock in received]
    assert min(lags) >= -1e-3 and sorted(lags)[len(lags) // 2] < 0.2
    span = received[-1][0] - received[0][0]
    assert span > 20.0


@pytest.mark.slow
def test_the_real_time_station_flies_unchanged_on_a_replay_drone():
    """RealtimeStation (autoland fly's own) on a ReplayDrone at 3x the recorded speed: its threads,
    clock and blocking calls run as over the link; the commands it gives are logged, not sent.
    Navdata only: decoding video at 3x on a loaded machine could lag the replayed clock."""
    recording = read_recording(_flight("clean"))
    config = load_config(base=recording.config())
    drone = ReplayDrone(recording, params=config.link, realtime=True, speed=3.0, video=False)
    station = RealtimeStation(config, drone)
    assert station.clock == drone.clock
    timer = threading.Timer(3.5, station.stop)  # 10.5 s of the flight: takeoff, climb, approach
    with drone:
        timer.start()
        station.run(max_s=60.0)
    recorded = [v["state"] for _, v in recording.values("transition")]
    replayed = [tr.state for tr in station.autopilot.transitions]
    # Without video the marker is never seen, so it follows the recording up to the excitation steps.
    assert replayed[:4] == recorded[:4] == ["IDLE", "TAKEOFF", "CLIMB", "EXCITE"]
    received = [c.name for c in drone.commands]
    assert "takeoff" in received and received.count("pilot") > 20
    comparison = drone.compare_commands()  # at 3x its steps fall elsewhere: only the actions line up
    assert comparison.replayed_actions[0][1] == comparison.recorded_actions[0][1] == "takeoff"
    assert abs(comparison.replayed_actions[0][0] - comparison.recorded_actions[0][0]) < 0.5
