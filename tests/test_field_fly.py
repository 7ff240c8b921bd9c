"""`autoland fly` operated as in the field, on the simulated drone: SIGTERM and SIGHUP land, the
operator's keys through a pseudo-terminal, a wrong marker id named, mistakes caught before the
takeoff in one line, the takeoff confirmation of a real drone, the status line's width."""

from __future__ import annotations

import io
import json
import os
import queue
import signal
import subprocess
import sys
import termios
import threading
import time
from types import SimpleNamespace

import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from autoland.cli import fly as fly_module
from autoland.cli import main
from autoland.control.operator import OperatorCommand
from autoland.params import load_config
from autoland.record.reader import read_recording
from autoland.station.keys import KEYS, KeyReader, command_of
from autoland.station.preflight import PreflightReport, check_link_rates
from autoland.station.realtime import wrong_marker_message
from autoland.station.status import StatusLine, fit


def _autoland(*args):
    return [sys.executable, "-m", "autoland", *args]


class _Flight:
    """`autoland fly --sim ...` in its own process; stderr lines gathered on a thread."""

    def __init__(self, *args, stdin=subprocess.DEVNULL):
        self.process = subprocess.Popen(_autoland("fly", "--sim", *args), stdin=stdin, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def wait_for(self, text: str, timeout_s: float = 40.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            if line is None:
                break
            self.lines.append(line)
            if text in line:
                return line
        raise AssertionError(f"no {text!r} in:\n" + "\n".join(self.lines[-30:]))

    def finish(self, timeout_s: float = 60.0) -> int:
        try:
            code = self.process.wait(timeout=timeout_s)
        finally:
            if self.process.poll() is None:
                self.process.kill()
        while True:
            try:
                line = self._queue.get(timeout=2.0)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
        return code


# ------------------------------------------------------------------------- signals


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_land_write_the_summary_and_close_the_recording(tmp_path, signum):
    summary_path = tmp_path / "summary.json"
    flight = _Flight("--summary-json", str(summary_path), "--record-dir", str(tmp_path))
    flight.wait_for("CLIMB:")
    flight.process.send_signal(signum)
    flight.process.send_signal(signum)  # repeated: still a landing, never a cut
    code = flight.finish()
    assert code == 5, "\n".join(flight.lines[-30:])
    summary = json.loads(summary_path.read_text())
    states = [s["state"] for s in summary["states"]]
    assert "LAND_HERE" in states and "EMERGENCY" not in states
    assert summary["landed"] and summary["result"] == "aborted"
    assert any(f"{signal.Signals(signum).name}: landing where it is" in line for line in flight.lines)
    recording = summary["recording"]
    assert recording["complete"] and recording["error"] is None
    assert read_recording(recording["path"]).complete  # closed, its summary written


# --------------------------------------------------------------------------- the keys


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_every_key_through_a_terminal_pause_nudge_resume_land(tmp_path):
    primary, secondary = os.openpty()
    before = termios.tcgetattr(secondary)
    summary_path = tmp_path / "summary.json"
    try:
        flight = _Flight("--no-record", "--summary-json", str(summary_path), stdin=secondary)
        flight.wait_for("keys on a terminal:")
        flight.wait_for("CLIMB:")

        def press(key: str, echo: str) -> str:
            os.write(primary, key.encode())
            return flight.wait_for(echo, timeout_s=10.0)

        assert "paused in" in press("p", "key pause:")
        for key in "wsadqeik":
            line = press(key, f"key {KEYS[key].value}:")
            assert "nudge" in line, line
        press("r", "key resume: resuming the autopilot")
        flight.wait_for("operator: resumed after")
        press("l", "key land: landing where it is")
        code = flight.finish()
        after = termios.tcgetattr(secondary)
    finally:
        os.close(primary)
        os.close(secondary)
    assert code == 5, "\n".join(flight.lines[-30:])
    assert after[3] == before[3]  # lflag (echo, canonical mode): restored on exit
    summary = json.loads(summary_path.read_text())
    commands = [event["command"] for event in summary["operator"]]
    assert commands == ["pause", "forward", "back", "left", "right", "turn_left", "turn_right", "up", "down",
                        "resume", "land"]
    assert summary["result"] == "aborted" and summary["result_reason"] == "operator: land now"
    assert any(s["state"] == "LAND_HERE" and s["reason"] == "operator: land now" for s in summary["states"])


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_the_cut_key_stops_the_motors(tmp_path):
    primary, secondary = os.openpty()
    summary_path = tmp_path / "summary.json"
    try:
        flight = _Flight("--no-record", "--summary-json", str(summary_path), stdin=secondary)
        flight.wait_for("CLIMB:")
        os.write(primary, b"x")
        flight.wait_for("key cut: cutting the motors")
        code = flight.finish()
    finally:
        os.close(primary)
        os.close(secondary)
    assert code == 5, "\n".join(flight.lines[-30:])
    summary = json.loads(summary_path.read_text())
    assert summary["result"] == "emergency"
    assert any(s["state"] == "EMERGENCY" for s in summary["states"])


def test_a_non_terminal_stdin_leaves_the_keys_off():
    got = []
    with KeyReader(got.append, io.StringIO("lxp")) as keys:
        assert not keys.active
    with open(os.devnull) as devnull, KeyReader(got.append, devnull) as keys:
        assert not keys.active
    assert got == []


def test_a_terminal_is_read_in_cbreak_mode_and_restored():
    primary, secondary = os.openpty()
    got: list[OperatorCommand] = []
    stream = os.fdopen(secondary, "r", closefd=False)
    before = termios.tcgetattr(secondary)
    try:
        with KeyReader(got.append, stream) as keys:
            assert keys.active
            assert not termios.tcgetattr(secondary)[3] & termios.ICANON
            os.write(primary, b"pZr")
            deadline = time.monotonic() + 5.0
            while len(got) < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
        assert termios.tcgetattr(secondary)[3] == before[3]
    finally:
        stream.close()
        os.close(primary)
        os.close(secondary)
    assert got == [OperatorCommand.PAUSE, OperatorCommand.RESUME]  # Z is no key


@given(st.text(max_size=4))
def test_only_the_documented_keys_are_commands(text):
    for key in text:
        command = command_of(key)
        assert (command is None) == (key.lower() not in KEYS)


def test_the_keys_are_in_fly_help():
    result = CliRunner().invoke(main, ["fly", "--help"])
    assert result.exit_code == 0
    for words in ("l land now", "x cut the motors", "p or space pause", "r resume", "--yes", "--sim-marker-id",
                  "AUTOLAND_HOST"):
        assert words in result.output, words


# ---------------------------------------------------------------------- the wrong marker


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_a_wrong_marker_id_names_the_ids_in_view_and_stops_searching(tmp_path):
    summary_path = tmp_path / "summary.json"
    flight = _Flight("--marker-id", "7", "--no-record", "--summary-json", str(summary_path))
    code = flight.finish(timeout_s=90)
    assert code == 7, "\n".join(flight.lines[-30:])
    assert any("marker 7 not in view, but marker 586 is" in line for line in flight.lines)
    summary = json.loads(summary_path.read_text())
    assert summary["result"] == "wrong_marker" and "586" in summary["other_marker_ids"]
    assert "REACQUIRE" not in [s["state"] for s in summary["states"]]  # no climbing search in vain
    assert any("other ids seen" in line and "586" in line for line in flight.lines)


def test_the_wrong_marker_rule():
    assert wrong_marker_message(7, {586: 20}, 0, 15) is not None
    assert "586" in wrong_marker_message(7, {586: 20, 3: 16}, 0, 15)
    assert wrong_marker_message(7, {586: 20}, 1, 15) is None  # ours was seen: not the wrong one
    assert wrong_marker_message(7, {586: 14}, 0, 15) is None
    assert wrong_marker_message(7, {586: 99}, 0, 0) is None  # 0: never stop


# ------------------------------------------------------------------- before the takeoff


def _one_line_error(args, expected):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1, result.output
    assert result.output.strip().count("\n") == 0 and "Traceback" not in result.output
    assert expected in result.output, result.output


def test_a_summary_into_a_missing_folder_fails_before_connecting(tmp_path):
    missing = tmp_path / "nope" / "summary.json"
    _one_line_error(["fly", "--sim", "--no-record", "--summary-json", str(missing)],
                    f"--summary-json {missing}: no folder")


def test_a_recording_folder_that_cannot_be_made_fails_before_connecting(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _one_line_error(["fly", "--sim", "--record-dir", str(blocker / "flights")], "recording folder")


@pytest.mark.parametrize("command", ["fly", "check"])
def test_a_bad_calibration_file_fails_in_one_line(tmp_path, command):
    calibration = tmp_path / "camera.yaml"
    calibration.write_text("camera_matrix: [1, 2\n")
    config = tmp_path / "mine.yaml"
    config.write_text(f"camera:\n  calibration_file: {calibration}\n")
    _one_line_error([command, "--sim", "--config", str(config)] + (["--no-record"] if command == "fly" else []),
                    f"camera.calibration_file {calibration}:")


def test_a_marker_id_outside_its_dictionary_fails_in_one_line():
    _one_line_error(["fly", "--sim", "--no-record", "--marker-id", "5000"],
                    "marker.id: DICT_ARUCO_ORIGINAL has ids 0..1023, got 5000")


def test_a_real_drone_without_a_terminal_or_yes_is_refused_in_one_line(monkeypatch):
    monkeypatch.setenv("AUTOLAND_HOST", "192.0.2.1")  # TEST-NET: never contacted, refused before
    _one_line_error(["fly", "--no-record"], "a real drone takes off only when confirmed")


def test_the_confirmation_takes_only_yes(monkeypatch):
    config = load_config()
    status = StatusLine(io.StringIO(), tty=False)
    for answer, confirmed in (("y\n", True), ("yes\n", True), ("\n", False), ("n\n", False), ("", False)):
        monkeypatch.setattr(sys, "stdin", io.StringIO(answer))
        assert fly_module._confirm_takeoff(config, "192.0.2.1", status) is confirmed
    assert "climbs to 1.3 m" in status.stream.getvalue() and "15 cm" in status.stream.getvalue()


def test_the_host_defaults_to_autoland_host(monkeypatch):
    config = load_config()
    monkeypatch.delenv("AUTOLAND_HOST", raising=False)
    assert fly_module._real_host(config, None) == config.link.host
    monkeypatch.setenv("AUTOLAND_HOST", "10.0.0.7")
    assert fly_module._real_host(config, None) == "10.0.0.7"
    assert fly_module._real_host(config, "10.0.0.9") == "10.0.0.9"


def test_the_simulated_marker_keeps_its_own_id():
    config = load_config(overrides={"marker": {"id": 7}})
    with fly_module.open_link("sim://", config, sim_marker_id=586) as (_link, server):
        assert server.world.config.marker.id == 586


# ------------------------------------------------------------------------ the status line


@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=200), st.integers(2, 200))
def test_the_fitted_line_never_reaches_the_last_column(text, columns):
    fitted = fit(text, columns)
    assert len(fitted) <= columns - 1
    if len(text) <= columns - 1:
        assert fitted == text


def test_the_status_line_does_not_wrap_at_60_columns():
    stream = io.StringIO()
    status = StatusLine(stream, tty=True, tty_period_s=0.0, columns=lambda: 60)
    long = "APPROACH   h 1.22 m  marker no   err 1.034 m  batt 99%  vision 30.0 Hz  lat 2 ms  [l]and [x]cut [p]ause"
    for i in range(5):
        status.update(float(i), "APPROACH", long)
    status.message("CENTRE: marker in view")
    status.update(10.0, "CENTRE", "CENTRE h 1.2 m")
    for segment in stream.getvalue().replace("\n", "\r").split("\r"):
        assert len(segment) < 60, segment
    assert "\n" not in stream.getvalue().split("CENTRE: marker in view\n")[0]  # refreshes stay on one line


def test_a_dead_stream_does_not_stop_the_flight():
    class Dead(io.StringIO):
        def write(self, text):
            raise OSError(5, "Input/output error")

    status = StatusLine(Dead(), tty=True, columns=lambda: 80)
    status.update(0.0, "CLIMB", "CLIMB h 1 m")
    status.message("a line")
    status.close()
    assert status.broken


# ------------------------------------------------------------------------ the link's rates


class _Link:
    """A link whose video rate is unknown until `fps_after` frames were waited for."""

    def __init__(self, fps, navdata_interval_s=1 / 15, fps_after=3):
        self.fps, self.fps_after, self.waited = fps, fps_after, 0
        self.navdata_interval_s = navdata_interval_s

    @property
    def health(self):
        fps = self.fps if self.waited >= self.fps_after else None
        return SimpleNamespace(video_fps=fps, navdata_interval_s=self.navdata_interval_s)

    def wait_frame(self, timeout_s, after_t_recv_s=None):
        self.waited += 1
        return SimpleNamespace(t_recv_s=float(self.waited))


def _report():
    return PreflightReport(battery_pct=90.0, ctrl_state="landed", frame_size=(640, 360))


@pytest.mark.parametrize("fps, navdata_interval_s, problem", [
    (30.0, 1 / 15, None),
    (1.0, 1 / 15, "video 1.0 fps below control.limits.min_video_fps 2 fps"),
    (None, 1 / 15, "video rate unknown"),
    (30.0, None, "navdata rate unknown"),
])
def test_a_link_rate_unknown_or_too_low_is_not_ready_to_fly(fps, navdata_interval_s, problem):
    report = _report()
    check_link_rates(_Link(fps, navdata_interval_s), load_config(), report)
    if problem is None:
        assert report.ok and report.video_fps == 30.0 and report.navdata_hz == pytest.approx(15.0)
    else:
        assert not report.ok and any(problem in p for p in report.problems), report.problems
        assert "not ready" in report.lines()[-1]
