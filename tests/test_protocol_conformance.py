"""The simulated drone against docs/protocol.md, through a minimal client written here.

The client uses raw sockets, hand-written AT text and `struct` only (PyAV for the video), none of
the project's codecs or link: the server must give exactly what docs/protocol.md says, not merely what
our own link happens to accept.
"""

from __future__ import annotations

import socket
import struct
import time

import av
import pytest

from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld

MAGIC = 0x55667788
WAKE_UP = b"\x01\x00\x00\x00"
BIT_FLYING, BIT_ACK, BIT_DEMO, BIT_BOOTSTRAP = 1 << 0, 1 << 6, 1 << 10, 1 << 11
REF_LAND, REF_TAKEOFF = 290717696, 290718208


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture
def server(config):
    with SimDroneServer(SimWorld(config, seed=3), params=config.server) as served:
        yield served


class RawClient:
    """What any AR.Drone client does, by hand."""

    def __init__(self, server: SimDroneServer) -> None:
        self.ports = server.ports
        self.at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav.bind(("127.0.0.1", 0))
        self.nav.settimeout(0.5)
        self.seq = 0

    def close(self) -> None:
        self.at.close()
        self.nav.close()

    def wake(self) -> None:
        self.nav.sendto(WAKE_UP, ("127.0.0.1", self.ports["navdata"]))

    def send_at(self, *commands: str, seq: int | None = None) -> None:
        text = b""
        for command in commands:
            if seq is None:
                self.seq += 1
                number = self.seq
            else:
                number = seq
            name, _, args = command.partition(",")
            text += f"AT*{name}={number}{',' + args if args else ''}\r".encode()
        self.at.sendto(text, ("127.0.0.1", self.ports["at"]))

    def packet(self) -> bytes:
        data, address = self.nav.recvfrom(65536)
        assert address[1] == self.ports["navdata"]
        return data

    def packets_until(self, predicate, timeout_s: float = 2.0, keep_alive: str | None = None) -> list[bytes]:
        """Packets until one satisfies predicate(state); keeps the AT link alive meanwhile."""
        received = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if keep_alive:
                self.send_at(keep_alive)
            try:
                data = self.packet()
            except TimeoutError:
                self.wake()
                continue
            received.append(data)
            if predicate(header(data)[1]):
                return received
        if not received:
            raise AssertionError("no navdata")
        raise AssertionError(f"no packet matching within {timeout_s} s; last state {header(received[-1])[1]:#x}")


def header(data: bytes) -> tuple[int, int, int, int]:
    return struct.unpack_from("<IIII", data)


def options(data: bytes) -> list[tuple[int, int, int]]:
    """(tag, size, offset) of every option, walking sizes as docs/protocol.md says."""
    found, offset = [], 16
    while offset < len(data):
        tag, size = struct.unpack_from("<HH", data, offset)
        assert size >= 4 and offset + size <= len(data), (tag, size, offset)
        found.append((tag, size, offset))
        offset += size
    return found


def assert_checksum(data: bytes) -> None:
    tag, size, offset = options(data)[-1]
    assert (tag, size) == (0xFFFF, 8)
    assert offset + 8 == len(data)
    assert struct.unpack_from("<I", data, offset + 4)[0] == sum(data[:offset]) & 0xFFFFFFFF


@pytest.fixture
def client(server):
    raw = RawClient(server)
    raw.wake()
    yield raw
    raw.close()


def configure_demo(client: RawClient) -> None:
    client.send_at('CONFIG,"general:navdata_demo","TRUE"')
    client.packets_until(lambda state: state & BIT_ACK)
    client.send_at("CTRL,5,0")
    client.packets_until(lambda state: not state & BIT_ACK, keep_alive="CTRL,5,0")


def test_24_byte_bootstrap_packets_after_the_wake_up(client):
    packets = [client.packet() for _ in range(4)]
    sequences = []
    for data in packets:
        magic, state, sequence, _ = header(data)
        assert len(data) == 24 and magic == MAGIC
        assert state & BIT_BOOTSTRAP and not state & BIT_DEMO
        assert_checksum(data)
        sequences.append(sequence)
    assert sequences == sorted(sequences) and len(set(sequences)) == 4


def test_demo_packets_with_valid_checksums_after_the_config(client):
    client.send_at('CONFIG,"general:navdata_demo","TRUE"')
    acked = client.packets_until(lambda state: state & BIT_ACK)[-1]
    assert header(acked)[1] & BIT_DEMO and not header(acked)[1] & BIT_BOOTSTRAP
    client.send_at("CTRL,5,0")
    client.packets_until(lambda state: not state & BIT_ACK, keep_alive="CTRL,5,0")
    started = time.monotonic()
    packets = [client.packet() for _ in range(15)]
    rate_hz = 14 / (time.monotonic() - started)
    for data in packets:
        tags = options(data)
        assert tags[0][:2] == (0, 148), "the demo option first, 148 bytes"
        assert (16, 328) in [t[:2] for t in tags], "default navdata_options: DEMO | VISION_DETECT"
        assert_checksum(data)
        assert header(data)[1] & BIT_DEMO
        major = struct.unpack_from("<I", data, 16 + 4)[0] >> 16
        battery = struct.unpack_from("<I", data, 16 + 8)[0]
        assert major == 2 and 0 < battery <= 100  # landed, percent
    assert 8 < rate_hz < 25  # "about 15 Hz"


def test_state_bit_0_after_a_takeoff_ref(client, server):
    configure_demo(client)
    assert not header(client.packet())[1] & BIT_FLYING
    client.packets_until(lambda state: state & BIT_FLYING, timeout_s=3.0, keep_alive=f"REF,{REF_TAKEOFF}")
    assert server.world.truth.motors_on
    client.packets_until(lambda state: not state & BIT_FLYING, timeout_s=3.0, keep_alive=f"REF,{REF_LAND}")


def test_stale_at_sequence_ignored_and_seq_1_resets(client, server):
    client.send_at('CONFIG,"general:navdata_demo","TRUE"', seq=10)
    client.packets_until(lambda state: state & BIT_ACK)
    client.send_at("CTRL,5,0", seq=5)  # not above 10: ignored, the ACK bit stays
    time.sleep(0.2)
    client.packets_until(lambda state: True)
    assert header(client.packets_until(lambda state: True)[-1])[1] & BIT_ACK
    assert server.stats.at_stale >= 1
    client.send_at("CTRL,5,0", seq=1)  # seq 1 resets the counter: accepted
    client.packets_until(lambda state: not state & BIT_ACK)


def test_full_navdata_at_about_200_hz_with_the_selected_options(client):
    options_mask = (1 << 0) | (1 << 1) | (1 << 10)  # demo, time, altitude
    client.send_at(f'CONFIG,"general:navdata_options","{options_mask:d}"')
    client.packets_until(lambda state: state & BIT_ACK)
    client.send_at("CTRL,5,0")
    client.packets_until(lambda state: not state & BIT_ACK, keep_alive="CTRL,5,0")
    client.send_at('CONFIG,"general:navdata_demo","FALSE"')
    client.packets_until(lambda state: state & BIT_ACK and not state & BIT_BOOTSTRAP)
    client.send_at("CTRL,5,0")
    client.packets_until(lambda state: not state & BIT_ACK, keep_alive="CTRL,5,0")
    started = time.monotonic()
    packets = [client.packet() for _ in range(100)]
    rate_hz = 99 / (time.monotonic() - started)
    for data in packets:
        assert not header(data)[1] & (BIT_DEMO | BIT_BOOTSTRAP)
        assert [t[:2] for t in options(data)] == [(0, 148), (1, 8), (10, 56), (0xFFFF, 8)]
        assert_checksum(data)
    assert rate_hz > 100  # "about 200 Hz" on a loaded machine


def read_pave_stream(port: int, seconds: float) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=2.0) as sock:
        sock.settimeout(0.2)
        data = bytearray()
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                break
            data += chunk
    return bytes(data)


def test_pave_frames_that_pyav_decodes(server):
    stream = read_pave_stream(server.ports["video"], 1.6)  # up to 0.5 s waiting for the first IDR
    decoder = av.CodecContext.create("h264", "r")
    offset, headers, pictures = 0, [], []
    while offset + 64 <= len(stream):
        assert stream[offset : offset + 4] == b"PaVE"
        version, codec, header_size, payload_size = struct.unpack_from("<BBHI", stream, offset + 4)
        fields = struct.unpack_from("<HHHHII4B", stream, offset + 12)
        if offset + header_size + payload_size > len(stream):
            break  # the last frame was cut by the end of the read
        assert (version, codec, header_size) == (2, 4, 64)
        assert fields[:4] == (640, 368, 640, 360)
        headers.append(fields)
        payload = stream[offset + header_size : offset + header_size + payload_size]
        pictures += decoder.decode(av.Packet(payload))
        offset += header_size + payload_size
    frame_types = [f[8] for f in headers]
    numbers = [f[4] for f in headers]
    assert frame_types[0] == 1, "a viewer starts on an IDR"
    assert set(frame_types) <= {1, 3}
    idrs = [i for i, t in enumerate(frame_types) if t == 1]
    gaps = [b - a for a, b in zip(idrs, idrs[1:], strict=False)]
    assert len(idrs) >= 2 and all(gap == 15 for gap in gaps), f"an IDR every 15 frames: {frame_types}"
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert len(pictures) >= len(headers) - 1, "every access unit decodes (zero latency: one out per one in)"
    assert (pictures[0].width, pictures[0].height) == (640, 360)
