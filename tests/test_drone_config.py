"""The drone's configuration file: the text codec, the TCP reader, and the preflight that writes
what the station assumes and refuses to fly when the drone reads back something else."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone.config_file import (
    ConfigFileError,
    float32,
    format_config_file,
    format_float,
    parse_config_file,
    values_match,
)
from autoland.ardrone.drone_link import LinkError, LinkTimeout
from autoland.ardrone.link import ArDroneLink
from autoland.ardrone.link.config_reader import fetch_config_file
from autoland.params import load_config
from autoland.record.reader import read_recording
from autoland.record.replay_link import ReplayDrone
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld
from autoland.station.preflight import PreflightReport, check_drone_config

CONFIG = load_config()
FLIGHT = Path(__file__).parent / "data" / "clean.mcap"

# A real dump's shape (an AR.Drone 1.0 file published with a public client): vectors over lines.
REAL_STYLE = """general:num_version_config = 1
general:num_version_soft = 1.7.4
general:navdata_demo = TRUE
control:accs_gains = { 1.0109735e+00 2.3000900e-02 4.1132037e-02
-4.2992691e-03 -9.9152333e-01 2.8609591e-02
1.2049361e-02 -6.9085114e-02 -9.8430282e-01 }
control:euler_angle_max = 1.5000001e-01
network:passkey =
custom:application_desc = at.tugraz.ist.catroid:1.7.4
"""


# -- the text ---------------------------------------------------------------------------------


def test_parse_a_real_style_dump():
    values = parse_config_file(REAL_STYLE + "\x00")
    assert values["general:num_version_soft"] == "1.7.4"
    assert values["control:accs_gains"].startswith("{ 1.0109735e+00") and values["control:accs_gains"].endswith("}")
    assert values["control:accs_gains"].count("e") == 9
    assert values["network:passkey"] == ""
    assert values["custom:application_desc"] == "at.tugraz.ist.catroid:1.7.4"
    assert list(values)[:2] == ["general:num_version_config", "general:num_version_soft"]


@pytest.mark.parametrize("text, where", [
    ("general:a = 1\nnot a config line\n", "line 2"),
    ("control:v = { 1 2\n", "control:v"),
    ("=1\n", "line 1"),
])
def test_parse_errors_name_the_line(text, where):
    with pytest.raises(ConfigFileError, match=where):
        parse_config_file(text)


_NAME = st.text("abcxyz019_", min_size=1, max_size=10)
_KEY = st.builds(lambda section, name: f"{section}:{name}", _NAME, _NAME)
_VALUE = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=30).map(str.strip).filter(
    lambda v: not (v.startswith("{") and "}" not in v))


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(_KEY, _VALUE, max_size=12))
def test_format_then_parse_round_trips(values):
    assert parse_config_file(format_config_file(values.items())) == values


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=300))
def test_parse_any_text_raises_only_config_file_error(text):
    try:
        values = parse_config_file(text)
    except ConfigFileError:
        return
    assert all(":" in key for key in values)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False).filter(lambda x: abs(x) > 1e-30 or x == 0))
def test_a_float_written_matches_its_firmware_print(x):
    printed = format_float(x)
    assert values_match(repr(x), printed)
    assert float(printed) == pytest.approx(float32(x), rel=1e-6, abs=1e-30)
    assert not values_match(repr(x), format_float(x + max(abs(x) * 1e-3, 1e-3)))  # 0.1 % off: a mismatch


def test_values_match_booleans_and_text():
    assert values_match("FALSE", "false") and not values_match("TRUE", "FALSE")
    assert values_match("700", "7.0000000e+02") and not values_match("700", "1.0000000e+03")
    assert values_match("My ARDrone", "My ARDrone") and not values_match("a", "b")
    assert not values_match("TRUE", "1")


# -- the reader -------------------------------------------------------------------------------


class FakeControlPort:
    """A TCP control port answering each request (the callable given to the reader) as told."""

    def __init__(self, reply: bytes, *, close_after: bool = False, answer_request: int = 1,
                 hold_open_s: float = 0.6) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.address = self.listener.getsockname()
        self.reply, self.close_after, self.answer_request = reply, close_after, answer_request
        self.hold_open_s = hold_open_s
        self._closing = threading.Event()
        self.requests = 0
        self._wanted = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def request(self) -> None:
        self.requests += 1
        if self.requests == self.answer_request:
            self._wanted.set()

    def _serve(self) -> None:
        conn, _ = self.listener.accept()
        with conn:
            if self._wanted.wait(5.0) and self.reply:
                conn.sendall(self.reply)
            if not self.close_after:
                self._closing.wait(self.hold_open_s)  # open, silent: the reader must end on its own

    def close(self) -> None:
        self._closing.set()
        self.listener.close()
        self._thread.join(timeout=3.0)


def fetch(port: FakeControlPort, timeout_s: float = 1.0, max_bytes: int = 65536) -> str:
    return fetch_config_file(port.address, port.request, timeout_s=timeout_s, retry_s=0.2, idle_s=0.15,
                             max_bytes=max_bytes, clock=time.monotonic)


def test_reader_ends_at_the_nul_without_waiting():
    # The other end stays open and silent for 6 s and the reader's silence limit is 5 s: a reader
    # that missed the NUL would take 5 s; it returns long before (a wide margin for a loaded machine).
    port = FakeControlPort(b"general:a = 1\n\x00trailing", hold_open_s=6.0)
    try:
        started = time.monotonic()
        text = fetch_config_file(port.address, port.request, timeout_s=10.0, retry_s=0.2, idle_s=5.0,
                                 max_bytes=65536, clock=time.monotonic)
        assert text == "general:a = 1\n"
        assert time.monotonic() - started < 2.5
    finally:
        port.close()


def test_reader_ends_on_silence_and_asks_again_when_nothing_came():
    port = FakeControlPort(b"general:a = 1\ncontrol:b = TRUE\n", answer_request=2)  # the first request is lost
    try:
        assert parse_config_file(fetch(port)) == {"general:a": "1", "control:b": "TRUE"}
        assert port.requests == 2
    finally:
        port.close()


def test_reader_times_out_and_bounds_the_size():
    silent = FakeControlPort(b"")
    try:
        with pytest.raises(LinkTimeout, match="no configuration file"):
            fetch(silent, timeout_s=0.5)
        assert silent.requests >= 2
    finally:
        silent.close()
    flood = FakeControlPort(b"x" * 5000)
    try:
        with pytest.raises(LinkError, match="longer than 2048 bytes"):
            fetch(flood, max_bytes=2048)
    finally:
        flood.close()
    with socket.create_server(("127.0.0.1", 0)) as taken:
        address = taken.getsockname()
    with pytest.raises(LinkError, match="cannot connect to the control port"):
        fetch_config_file(address, lambda: None, timeout_s=0.5, retry_s=0.2, idle_s=0.1, max_bytes=1024,
                          clock=time.monotonic)


# -- the preflight ----------------------------------------------------------------------------


class StubbornWorld(SimWorld):
    """A simulated drone whose firmware keeps its own euler_angle_max whatever is written."""

    def set_config(self, key: str, value) -> bool:
        if key == "control:euler_angle_max":
            return False
        return super().set_config(key, value)


def preflight_config(world: SimWorld, config=CONFIG) -> PreflightReport:
    with SimDroneServer(world, params=config.server, video=False) as server:
        ports = server.ports
        with ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], params=config.link, video=False,
                         control_port=ports["control"]) as link:
            report = PreflightReport()
            check_drone_config(link, config, report)
        written = server.config_values
    assert {key: written[key] for key in config.link.drone.config_values()} == config.link.drone.config_values()
    return report


def test_preflight_passes_when_the_drone_reads_back_what_was_written():
    drone = dataclasses.replace(CONFIG.link.drone, euler_angle_max_rad=0.3, outdoor=True)
    config = dataclasses.replace(CONFIG, link=dataclasses.replace(CONFIG.link, drone=drone))
    report = preflight_config(SimWorld(config, seed=2), config)
    assert report.ok, report.problems
    assert report.firmware_version == "2.4.8"
    assert report.drone_config is not None
    assert report.drone_config["control:euler_angle_max"] == "3.0000001e-01"
    assert report.drone_config["control:outdoor"] == "TRUE"
    assert set(report.drone_config) == set(drone.config_values())


def test_preflight_refuses_a_drone_whose_configuration_differs():
    drone = dataclasses.replace(CONFIG.link.drone, euler_angle_max_rad=0.3)
    config = dataclasses.replace(CONFIG, link=dataclasses.replace(CONFIG.link, drone=drone))
    report = preflight_config(StubbornWorld(config, seed=2), config)
    assert not report.ok
    assert report.problems == ["drone configuration control:euler_angle_max: expected 0.3, read 2.0940000e-01"]


def test_a_recording_has_no_configuration_channel():
    drone = ReplayDrone(read_recording(FLIGHT), params=CONFIG.link)
    report = PreflightReport()
    check_drone_config(drone, CONFIG, report)
    assert report.ok and report.drone_config is None
    assert report.notes == ["drone configuration not read back: a recording has no configuration channel "
                            "(TCP 5559): nothing to read back"]


def test_a_drone_without_a_control_port_is_refused():
    with SimDroneServer(SimWorld(CONFIG, seed=2), params=CONFIG.server, video=False) as server:
        ports = server.ports
        with socket.create_server(("127.0.0.1", 0)) as closed:
            dead_port = closed.getsockname()[1]
        link = ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], params=CONFIG.link, video=False,
                           control_port=dead_port)
        with link:
            report = PreflightReport()
            check_drone_config(link, CONFIG, report)
    assert len(report.problems) == 1
    assert report.problems[0].startswith("cannot read the drone's configuration back: cannot connect to the control")
