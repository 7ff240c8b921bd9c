"""The live status line and the flight summary: formats, rates, exit codes."""

from __future__ import annotations

import io
from types import SimpleNamespace

import pytest

from autoland.control.machine import Transition
from autoland.station import summary as codes
from autoland.station.status import StatusLine, format_status
from autoland.station.summary import exit_code, flight_summary, percentile


class _Tty(io.StringIO):
    def isatty(self):
        return True


def _feed(line, seconds, rate_hz=24.4, states=("APPROACH",)):
    t, n = 0.0, int(seconds * rate_hz)
    for i in range(n):
        state = states[min(len(states) - 1, i * len(states) // n)]
        line.update(t, state, format_status(state, 1.3, True, 0.01, 80, 30.0, 25.0))
        t += 1.0 / rate_hz


def test_a_pipe_gets_a_line_every_period_plus_one_per_state_change():
    stream = io.StringIO()
    line = StatusLine(stream, plain_period_s=2.0)
    assert not line.tty
    _feed(line, 20.0, states=("APPROACH", "CENTRE", "DESCEND"))
    lines = stream.getvalue().splitlines()
    assert 10 <= len(lines) <= 10 + 2 + 1  # 488 updates became ~one line per 2 s
    assert "\r" not in stream.getvalue()


def test_state_changes_never_make_more_than_two_lines_a_second():
    stream = io.StringIO()
    line = StatusLine(stream, plain_period_s=2.0)
    _feed(line, 5.0, states=tuple("ABABABABABABABABABAB"))  # a state flapping 4 times a second
    assert len(stream.getvalue().splitlines()) <= 2 * 5 + 1


def test_a_tty_gets_one_line_rewritten_in_place():
    stream = _Tty()
    line = StatusLine(stream, tty_period_s=0.2)
    assert line.tty
    _feed(line, 4.0)
    text = stream.getvalue()
    assert "\n" not in text and text.count("\r") == line.lines_written
    assert 15 <= line.lines_written <= 21
    line.message("CENTRE: still")
    line.close()
    assert stream.getvalue().endswith("CENTRE: still\n")


def test_the_status_shows_height_marker_error_battery_rates():
    text = format_status("DESCEND", 0.734, True, 0.0123, 76.0, 29.9, 23.4)
    for part in ("DESCEND", "h 0.73 m", "marker yes", "err 0.012 m", "batt 76%", "vision 29.9 Hz", "lat 23 ms"):
        assert part in text
    assert "h --" in format_status("IDLE", None, False, None, None, None, None)


def _outcome(result, on_marker=True):
    return SimpleNamespace(result=result, on_marker=on_marker, landed=True, final_error_m=0.012, yaw_error_deg=0.4,
                           duration_s=9.5)


@pytest.mark.parametrize(
    "result, on_marker, code",
    [
        ("landed", True, codes.EXIT_LANDED), ("landed", False, codes.EXIT_OFF_MARKER),
        ("refused", False, codes.EXIT_PREFLIGHT),
        ("link_lost", False, codes.EXIT_LINK_LOST), ("aborted", False, codes.EXIT_ABORTED),
        ("emergency", False, codes.EXIT_ABORTED), ("timeout", False, codes.EXIT_TIMEOUT),
        ("marker_lost", False, codes.EXIT_OFF_MARKER), ("battery_low", False, codes.EXIT_OFF_MARKER),
        ("takeoff_failed", False, codes.EXIT_TAKEOFF_FAILED), ("dry_run", False, codes.EXIT_LANDED),
    ],
)
def test_exit_codes(result, on_marker, code):
    assert exit_code(_outcome(result, on_marker)) == code
    assert code in codes.EXIT_CODE_TEXT


def test_percentiles_interpolate():
    assert percentile([], 50) is None
    assert percentile([10, 20, 30, 40], 50) == pytest.approx(25)
    assert percentile(range(101), 95) == pytest.approx(95)


def test_summary_has_exactly_the_documented_fields_and_relative_state_times():
    pilot = SimpleNamespace(outcome=_outcome("landed"), frames_processed=321,
                            counters={"navdata_rejected": 2, "cuts_refused": 1, "nonfinite_demands": 0},
                            transitions=[Transition("IDLE", 100.0, "start"),
                                         Transition("TAKEOFF", 100.5, "on the ground")])
    summary = flight_summary(pilot, t0_s=100.0, vision_hz=29.97, latencies_s=[0.02, 0.03, 0.04])
    assert set(summary) == {"landed", "on_marker", "final_error_m", "yaw_error_deg", "duration_s", "states",
                            "frames_processed", "vision_hz", "latency_ms_p50", "latency_ms_p95", "counters",
                            "identified"}
    assert summary["counters"] == {"navdata_rejected": 2, "cuts_refused": 1, "nonfinite_demands": 0}
    assert summary["states"][1] == {"state": "TAKEOFF", "t_s": 0.5, "reason": "on the ground"}
    assert summary["latency_ms_p50"] == pytest.approx(30.0)
    assert summary["frames_processed"] == 321 and summary["on_marker"]
