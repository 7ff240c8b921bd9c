"""The simulated drone logs malformed AT commands in one rate-limited line each."""

from __future__ import annotations

import logging
import socket
import time

import pytest

from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld

LOGGER = "autoland.sim.server"


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture()
def config():
    return load_config()


def _server(config, clock) -> SimDroneServer:
    return SimDroneServer(SimWorld(config, seed=0), params=config.server, clock=clock, video=False)


def _malformed_lines(caplog) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == LOGGER and "malformed AT command" in r.getMessage()]


def test_a_bad_argument_is_one_line_without_a_traceback(config, caplog):
    server = _server(config, FakeClock())
    caplog.set_level(logging.INFO, logger=LOGGER)
    server._handle_at_datagram(b'AT*REF=1,"takeoff"\r')  # the handler refuses a string argument
    (record,) = _malformed_lines(caplog)
    assert record.exc_info is None and "\n" not in record.getMessage()
    assert record.levelno == logging.WARNING
    assert "AT*REF=1" in record.getMessage() and "AtError" in record.getMessage()
    assert server.stats.at_malformed == 1


def test_malformed_commands_are_rate_limited_and_the_rest_counted(config, caplog):
    clock = FakeClock()
    server = _server(config, clock)
    caplog.set_level(logging.INFO, logger=LOGGER)
    seq = 1
    for _ in range(50):  # 50 bad CONFIGs and 50 unparsable commands within 0.5 s
        server._handle_at_datagram(f'AT*CONFIG={seq},"only one"\r'.encode() + b"AT*PCMD=x,y\r")
        seq += 1
        clock.t += 0.01
    assert len(_malformed_lines(caplog)) == 1
    clock.t += 1.0
    server._handle_at_datagram(b"AT*REF=oops\r")
    lines = _malformed_lines(caplog)
    assert len(lines) == 2
    assert lines[1].getMessage().endswith("(99 more since the last line)")
    assert server.stats.at_malformed == 101
    assert all(r.exc_info is None for r in caplog.records)


def test_a_flood_of_malformed_commands_over_loopback_logs_a_line_a_second(config, caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    with SimDroneServer(SimWorld(config, seed=0), params=config.server, video=False) as server:
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            started = time.monotonic()
            for seq in range(1, 301):
                sender.sendto(f'AT*REF={seq},"{seq}"\r'.encode(), ("127.0.0.1", server.ports["at"]))
                if seq % 20 == 0:
                    time.sleep(0.01)  # the socket buffer would drop some: all should arrive
            deadline = time.monotonic() + 5.0
            while server.stats.at_datagrams < 300 and time.monotonic() < deadline:
                time.sleep(0.02)
            elapsed = time.monotonic() - started
        finally:
            sender.close()
        stats = server.stats
    assert stats.at_datagrams > 200 and stats.at_malformed == stats.at_datagrams
    assert 1 <= len(_malformed_lines(caplog)) <= 1 + int(elapsed)
    assert all(r.exc_info is None for r in caplog.records if r.name == LOGGER)
