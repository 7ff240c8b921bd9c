"""SimDroneServer behaviour: garbage, the com watchdog, fault knobs, the camera channel."""

from __future__ import annotations

import dataclasses
import random
import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone import at
from autoland.ardrone.h264 import H264Decoder
from autoland.ardrone.navdata import parse_navdata
from autoland.ardrone.pave import PaveSplitter
from autoland.ardrone.states import DroneState
from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.server_video import FrontView
from autoland.sim.world import SimWorld
from autoland.types import PilotCommand

CONFIG = load_config()


def serve(seed: int = 5, **param_changes) -> SimDroneServer:
    params = dataclasses.replace(CONFIG.server, **param_changes)
    return SimDroneServer(SimWorld(CONFIG, seed=seed), params=params)


class Client:
    """A raw client using the project's AT and navdata codecs (conformance without them is in
    test_protocol_conformance.py)."""

    def __init__(self, server: SimDroneServer) -> None:
        self.ports = server.ports
        self.at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav.bind(("127.0.0.1", 0))
        self.nav.settimeout(0.2)
        self.seq = at.SequenceCounter()

    def send(self, *commands: at.AtCommand) -> None:
        data = b"".join(c.encode(self.seq.next()) for c in commands)
        self.at.sendto(data, ("127.0.0.1", self.ports["at"]))

    def navdata(self):
        while True:
            try:
                data, _ = self.nav.recvfrom(65536)
                return parse_navdata(data)
            except TimeoutError:
                self.nav.sendto(b"\x01\x00\x00\x00", ("127.0.0.1", self.ports["navdata"]))

    def close(self) -> None:
        self.at.close()
        self.nav.close()


def wait_until(predicate, timeout_s: float, poll_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def test_garbage_to_every_port_never_stops_the_server():
    rng = random.Random(11)
    with serve() as server:
        ports = server.ports
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for index in range(300):
                size = rng.choice([0, 1, 3, 4, 7, 50, 600, 1023, 1024, 1025, 3000])
                data = rng.randbytes(size)
                if index % 3 == 0:  # almost-AT: the parser's edge cases, not only noise
                    prefix = rng.choice([b"AT*REF=", b"AT*PCMD=5,1,", b"AT*CONFIG=9,\"", b"AT*X=1\r", b"\r\r"])
                    data = prefix + data[:40]
                junk.sendto(data, ("127.0.0.1", ports["at"] if index % 2 else ports["navdata"]))
                if index % 20 == 0:
                    time.sleep(0.002)
        finally:
            junk.close()
        for _ in range(5):  # viewers that send garbage, or hang up at once
            with socket.create_connection(("127.0.0.1", ports["video"])) as viewer:
                viewer.sendall(rng.randbytes(5000))
        assert wait_until(lambda: server.stats.at_datagrams >= 100, 2.0)
        stats = server.stats
        assert stats.at_malformed > 50 and stats.navdata_garbage > 10
        assert all(thread.is_alive() for thread in server._threads)
        # Still a drone: navdata answers, CONFIG is acknowledged, video decodes.
        client = Client(server)
        try:
            client.send(at.config("general:navdata_demo", True))
            assert wait_until(lambda: client.navdata().state & DroneState.COMMAND_ACK, 2.0)
        finally:
            client.close()
        with socket.create_connection(("127.0.0.1", ports["video"]), timeout=2.0) as viewer:
            viewer.settimeout(2.0)
            splitter, decoder, images = PaveSplitter(), H264Decoder(), []
            while not images:
                for frame in splitter.feed(viewer.recv(65536)):
                    images += decoder.decode(frame.payload)
        assert images[0].shape == (360, 640)


@pytest.mark.slow
def test_no_at_for_2_s_hovers_then_lands():
    world = SimWorld(CONFIG, seed=5)
    world = SimWorld(CONFIG, seed=5, scenario=world.with_scenario(start_position_g_m=(0.0, 0.0, 0.4)))
    params = dataclasses.replace(CONFIG.server, lost_com_land_after_s=0.3)
    with SimDroneServer(world, params=params) as server:
        client = Client(server)
        try:
            assert server.truth.motors_on and server.truth.height_m > 0.3  # starts hovering
            client.send(at.config("general:navdata_demo", True), at.ref(takeoff=True), at.pcmd(PilotCommand.hovering()))
            last_command = time.monotonic()  # silence from here on
            com_lost_at = landing_at = None
            while time.monotonic() - last_command < 6.0:
                navdata = client.navdata()
                now = time.monotonic()
                if navdata.demo is None:
                    continue  # still the bootstrap packet in flight
                if com_lost_at is None and navdata.state & DroneState.COM_LOST:
                    com_lost_at = now
                if landing_at is None and navdata.demo.ctrl_state_major == 8:
                    landing_at = now
                if not navdata.state & DroneState.FLYING and server.touchdown is not None:
                    break
            assert navdata.state & DroneState.COM_WATCHDOG, "silence > 50 ms shows bit 30"
            assert com_lost_at is not None and com_lost_at - last_command >= CONFIG.server.com_watchdog_s - 0.05
            assert landing_at is not None and landing_at - last_command >= CONFIG.server.com_watchdog_s + 0.3 - 0.05
            assert server.touchdown is not None and server.touchdown.cause == "land"
            stats = server.stats
            assert stats.com_watchdog_hovers == 1 and stats.com_watchdog_landings == 1
            # Commands again, bit 9 still held: no surprise takeoff until it is released once.
            for _ in range(20):
                client.send(at.ref(takeoff=True))
                time.sleep(0.03)
            assert not server.truth.motors_on
            # Released once, bit 9 takes off again: the link is back in charge.
            for takeoff in [False] * 3 + [True] * 10:
                client.send(at.ref(takeoff=takeoff), at.pcmd(PilotCommand.hovering()))
                time.sleep(0.03)
            assert server.truth.motors_on
        finally:
            client.close()


@pytest.mark.slow
def test_navdata_and_at_loss_are_seeded_and_counted():
    faults = dataclasses.replace(CONFIG.server.faults, seed=42, navdata_loss=0.5, at_loss=0.5)

    def run() -> tuple[int, int, int]:
        with serve(faults=faults) as server:
            client = Client(server)
            try:
                client.navdata()
                for _ in range(60):
                    client.send(at.ctrl(5))
                    time.sleep(0.005)
                time.sleep(0.5)
                stats = server.stats
            finally:
                client.close()
        return stats.at_lost_fault, stats.at_datagrams, stats.navdata_lost_fault

    lost_at, received_at, lost_navdata = run()
    assert received_at == 60 and 15 < lost_at < 45
    assert lost_navdata >= 2
    assert run()[0] == lost_at, "the same seed drops the same AT datagrams"


def test_navdata_latency_fault_delays_packets():
    faults = dataclasses.replace(CONFIG.server.faults, navdata_latency_s=0.3)
    with serve(faults=faults) as server:
        client = Client(server)
        try:
            client.navdata()
            client.send(at.config("general:navdata_demo", True))
            sent = time.monotonic()
            while not client.navdata().state & DroneState.COMMAND_ACK:
                pass
            assert time.monotonic() - sent >= 0.3
        finally:
            client.close()


def test_front_and_bottom_channels_and_video_stall():
    with serve() as server:
        ports = server.ports
        client = Client(server)
        try:
            with socket.create_connection(("127.0.0.1", ports["video"]), timeout=2.0) as viewer:
                viewer.settimeout(2.0)
                splitter, decoder = PaveSplitter(), H264Decoder()

                def next_image():
                    while True:
                        for frame in splitter.feed(viewer.recv(65536)):
                            images = decoder.decode(frame.payload)
                            if images:
                                return frame, images[-1]

                frame, front = next_image()
                assert frame.stream_id == 0 and server.video_channel == 0
                client.send(at.config("video:video_channel", 1))
                assert wait_until(lambda: server.video_channel == 1, 1.0)
                while frame.stream_id != 1:
                    frame, bottom = next_image()
                assert server.world.video_channel == 1
                # The front view is sky over floor (bright top), the bottom one the textured floor.
                assert front[:60].mean() > front[-60:].mean() + 40
                assert abs(float(bottom[:60].mean()) - float(bottom[-60:].mean())) < 40
                server.stall_video(0.5)
                time.sleep(0.05)
                before = server.stats.video_frames
                time.sleep(0.3)
                assert server.stats.video_frames == before, "a stall sends nothing"
                assert wait_until(lambda: server.stats.video_frames > before, 1.0)
        finally:
            client.close()


def test_front_view_moves_with_attitude():
    view = FrontView(640, 360)
    level = view.render(0.0, 0.0, 0.0)
    nose_down = view.render(0.0, 0.2, 0.0)
    assert level.shape == (360, 640) and level.dtype == np.uint8
    # Nose down: the horizon rises, more of the image is (darker) floor.
    assert nose_down.mean() < level.mean() - 5


_AT_PIECES = st.sampled_from([b"AT*REF=", b"AT*PCMD=", b",", b"\r", b'"', b"1", b"-"])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=80), _AT_PIECES), max_size=20))
def test_at_handler_survives_any_datagram(pieces):
    world = SimWorld(CONFIG, seed=0)
    server = SimDroneServer(world, params=CONFIG.server)  # not started: the parser path alone
    datagram = b"".join(pieces)
    server._handle_at_datagram(datagram)
    stats = server.stats
    # Every piece is accounted for once: a command (unknown ones included), stale, or malformed;
    # an unterminated tail is malformed; an oversize datagram is dropped whole, as one malformed.
    if len(datagram) > at.MAX_DATAGRAM_BYTES:
        expected = 1
    else:
        *terminated, tail = datagram.split(b"\r")
        expected = sum(1 for piece in terminated if piece) + (1 if tail else 0)
    handled_then_failed = stats.at_commands + stats.at_stale + stats.at_malformed - expected
    assert 0 <= handled_then_failed <= stats.at_commands, "a handler's failure adds one malformed to its command"
    assert stats.at_unknown <= stats.at_commands
    assert world.truth.ctrl_state_major in (0, 2, 3, 4, 6, 8)


def test_ports_ephemeral_and_refused_when_taken():
    with serve() as server:
        ports = server.ports
        assert len({ports["at"], ports["navdata"], ports["video"]}) == 3 and 0 not in ports.values()
        for port in ("at", "navdata", "video"):
            taken = SimDroneServer(SimWorld(CONFIG, seed=1), **{f"{port}_port": ports[port]}, params=CONFIG.server)
            with pytest.raises(OSError):
                taken.start()
            taken.stop()


@pytest.mark.slow
def test_video_latency_and_scheduled_drops():
    faults = dataclasses.replace(CONFIG.server.faults, video_latency_s=0.4, video_drop_every_s=1.5)
    with serve(faults=faults) as server:
        started = time.monotonic()
        with socket.create_connection(("127.0.0.1", server.ports["video"]), timeout=2.0) as viewer:
            viewer.settimeout(3.0)
            first = viewer.recv(65536)
            first_at = time.monotonic()
            while viewer.recv(65536):  # until the scheduled drop closes it
                pass
            closed_at = time.monotonic()
        assert first[:4] == b"PaVE"
        assert first_at - started >= 0.4, "every frame waits the extra latency"
        assert closed_at - started < 3.0 and server.stats.video_connections_dropped >= 1
