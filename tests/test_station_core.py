"""StationCore: the hand-over the real-time, lock-step and replay runtimes share."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from autoland.ardrone.navdata import DemoOption, bootstrap_navdata_bytes, demo_navdata_bytes, parse_navdata
from autoland.station.core import ACTION_CALLS, StationCore, VisionResult, perform
from autoland.types import FlightAction, MarkerFix

CONFIG = SimpleNamespace(estimator=SimpleNamespace(navdata_delay_s=0.04, video_delay_s=0.1))


def _navdata(phi_rad: float, sequence: int = 1):
    demo = DemoOption.from_si(3, 0, 80, 0.0, phi_rad, 0.0, 1.0, 0.0, 0.0, 0.0)
    return parse_navdata(demo_navdata_bytes(1, sequence, demo))


class RecordingAutopilot:
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def on_navdata(self, sample) -> None:
        self.calls.append(("navdata", sample.t_recv_s))

    def on_frame(self, t_capture_s, fix) -> None:
        self.calls.append(("frame", t_capture_s, fix))

    def step(self, now_s):
        self.calls.append(("step", now_s))
        return "out"


class HintVision:
    """Sees the marker in every frame and remembers the hint and capture time it was given."""

    def __init__(self) -> None:
        self.seen: list[tuple] = []

    def process(self, gray, t_capture_s, attitude_hint=None):
        self.seen.append((t_capture_s, attitude_hint))
        return MarkerFix(t_capture_s, np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, np.zeros((4, 2)), 0.1, (0.0, 0.0))


def _core():
    autopilot, vision = RecordingAutopilot(), HintVision()
    return StationCore(CONFIG, autopilot, vision), autopilot, vision


def test_receive_times_are_carried_and_the_delays_applied_once():
    core, _, _ = _core()
    sample = core.navdata_in(_navdata(0.1), t_recv_s=5.0)
    assert sample.t_recv_s == 5.0 and sample.t_capture_s == pytest.approx(4.96)
    result = core.process_frame(np.zeros((4, 4), np.uint8), t_recv_s=6.0, frame_number=12)
    assert result.t_capture_s == pytest.approx(5.9) and result.t_recv_s == 6.0 and result.frame_number == 12
    assert result.fix.t_recv_s == 6.0 and result.fix.t_capture_s == pytest.approx(5.9)


def test_vision_is_hinted_with_the_newest_navdata_received_before_the_frame():
    core, _, vision = _core()
    gray = np.zeros((4, 4), np.uint8)
    core.process_frame(gray, t_recv_s=1.0)  # no navdata yet
    core.navdata_in(_navdata(0.1, 1), t_recv_s=2.0)
    core.navdata_in(_navdata(0.2, 2), t_recv_s=3.0)
    core.process_frame(gray, t_recv_s=2.5)  # received before the second sample: the first one's attitude
    core.process_frame(gray, t_recv_s=3.0)  # received with it: counts
    hints = [hint for _, hint in vision.seen]
    assert hints[0] is None
    assert hints[1][0] == pytest.approx(0.1, abs=1e-6) and hints[2][0] == pytest.approx(0.2, abs=1e-6)


def test_navdata_is_handed_over_before_vision_then_the_step():
    core, autopilot, _ = _core()
    sample = core.navdata_in(_navdata(0.0), t_recv_s=1.0)
    result = VisionResult(0.8, None, 0.9)
    core.hand_over([sample], [result])
    assert core.step(1.1) == "out"
    assert autopilot.calls == [("navdata", 1.0), ("frame", 0.8, None), ("step", 1.1)]


def test_a_packet_without_a_demo_report_never_reaches_the_hint():
    core, _, _ = _core()
    assert core.navdata_in(parse_navdata(bootstrap_navdata_bytes(1, 1)), t_recv_s=1.0) is None
    assert core.latest_received() is None and core.attitude_hint(2.0) is None


def test_every_action_but_none_is_one_link_call():
    class Link:
        def __init__(self) -> None:
            self.called: list[str] = []

        def __getattr__(self, name):
            return lambda: self.called.append(name)

    link = Link()
    for action in FlightAction:
        perform(link, action)
    assert link.called == ["takeoff", "land", "emergency", "reset_emergency"]
    assert set(ACTION_CALLS) == set(FlightAction) - {FlightAction.NONE}
