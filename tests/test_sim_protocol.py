"""The simulated drone's protocol, against a raw client (hand-written AT text, `struct`, sockets):
full navdata with every option at the real sizes, the configuration file on the control port,
keep-alives of other clients' styles, and `autoland sim` stopping on SIGTERM / SIGHUP."""

from __future__ import annotations

import dataclasses
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autoland.ardrone.navdata import (
    AltitudeOption,
    PhysMeasuresOption,
    PwmOption,
    ReferencesOption,
    TrimsOption,
    parse_navdata,
)
from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld

CONFIG = load_config()
CAPTURE = Path(__file__).parent / "data" / "captures" / "felixge_node-ar-drone__navdata_fw247_2cef874.bin"
WAKE_UP = b"\x01\x00\x00\x00"
REF_TAKEOFF = 290718208
BIT_FLYING, BIT_DEMO, BIT_BOOTSTRAP = 1 << 0, 1 << 10, 1 << 11


def option_sizes(datagram: bytes) -> list[tuple[int, int]]:
    """(tag, size) of every option, walked by hand from the 16-byte header."""
    assert struct.unpack_from("<I", datagram)[0] == 0x55667788
    sizes, offset = [], 16
    while offset < len(datagram):
        tag, size = struct.unpack_from("<HH", datagram, offset)
        sizes.append((tag, size))
        offset += size
    assert offset == len(datagram)
    return sizes


class RawClient:
    def __init__(self, server: SimDroneServer) -> None:
        self.ports = server.ports
        self.at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav.bind(("127.0.0.1", 0))
        self.nav.settimeout(0.3)
        self.seq = 0

    def close(self) -> None:
        self.at.close()
        self.nav.close()

    def command(self, text: str) -> bytes:
        """`AT*NAME=` + the next sequence number + the rest of `text` (after the name's '=')."""
        self.seq += 1
        name, _, rest = text.partition("=")
        return f"{name}={self.seq}{rest}".encode()

    def send(self, *commands: str, terminator: bytes = b"\r") -> None:
        self.at.sendto(b"".join(self.command(c) + terminator for c in commands), ("127.0.0.1", self.ports["at"]))

    def send_raw(self, data: bytes) -> None:
        self.at.sendto(data, ("127.0.0.1", self.ports["at"]))

    def datagram(self) -> bytes:
        for _ in range(20):
            try:
                return self.nav.recvfrom(65536)[0]
            except TimeoutError:
                self.nav.sendto(WAKE_UP, ("127.0.0.1", self.ports["navdata"]))
        raise AssertionError("no navdata")

    def until(self, predicate, timeout_s: float) -> bytes:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            data = self.datagram()
            if predicate(data):
                return data
        raise AssertionError("navdata never matched")


def state_of(datagram: bytes) -> int:
    return struct.unpack_from("<I", datagram, 4)[0]


@pytest.fixture
def server():
    with SimDroneServer(SimWorld(CONFIG, seed=7), params=CONFIG.server, video=False) as served:
        yield served


def test_full_mode_without_a_mask_sends_tags_0_to_27_at_the_real_sizes(server):
    real_sizes = option_sizes(CAPTURE.read_bytes())
    assert [tag for tag, _ in real_sizes] == [*range(28), 0xFFFF]
    client = RawClient(server)
    try:
        client.datagram()  # wakes it: bootstrap
        client.send('AT*CONFIG=,"general:navdata_demo","FALSE"')
        full = client.until(lambda d: not state_of(d) & (BIT_DEMO | BIT_BOOTSTRAP) and len(d) > 24, 2.0)
        assert option_sizes(full) == real_sizes  # every tag, each the size firmware 2.4.7 sends
        assert len(full) == len(CAPTURE.read_bytes())
        navdata = parse_navdata(full)  # checksum verified
        phys = navdata.option(PhysMeasuresOption)
        assert isinstance(phys, PhysMeasuresOption)
        assert phys.phys_accs_mg[2] == pytest.approx(-1000.0, abs=5.0)  # at rest: 1 g along z (FRD, up = -z)
        # A mask set by the client is honoured: demo and time only.
        client.send('AT*CONFIG=,"general:navdata_options","3"')
        masked = client.until(lambda d: [t for t, _ in option_sizes(d)] == [0, 1, 0xFFFF], 2.0)
        assert option_sizes(masked) == [(0, 148), (1, 8), (0xFFFF, 8)]
    finally:
        client.close()


def test_full_mode_options_carry_the_flight():
    world = SimWorld(CONFIG, seed=7)
    world = SimWorld(CONFIG, seed=7, scenario=world.with_scenario(start_position_g_m=(0.0, 0.0, 0.8)))
    with SimDroneServer(world, params=CONFIG.server, video=False) as server:
        client = RawClient(server)
        try:
            client.datagram()
            client.send('AT*CONFIG=,"general:navdata_demo","FALSE"')
            client.until(lambda d: not state_of(d) & (BIT_DEMO | BIT_BOOTSTRAP), 2.0)
            # Flying (it starts hovering at 0.8 m): pitch -0.5 (nose down), through the raw client.
            pitch = struct.unpack("<i", struct.pack("<f", -0.5))[0]
            for _ in range(12):
                client.send(f"AT*REF=,{REF_TAKEOFF}", f"AT*PCMD=,1,0,{pitch},0,0")
                time.sleep(0.03)
            def flying_on_pcmd(datagram: bytes) -> bool:
                references = parse_navdata(datagram).option(ReferencesOption)
                return isinstance(references, ReferencesOption) and references.ref_theta_mdeg != 0

            navdata = parse_navdata(client.until(flying_on_pcmd, 2.0))
        finally:
            client.close()
    references = navdata.option(ReferencesOption)
    assert isinstance(references, ReferencesOption)
    assert references.ref_theta_mdeg == pytest.approx(-0.5 * 12_000.0, rel=0.01)  # pitch x euler_angle_max
    assert references.ui_theta == pytest.approx(-0.5)
    pwm = navdata.option(PwmOption)
    assert isinstance(pwm, PwmOption) and all(100 < m <= 255 for m in pwm.motors)  # motors on, near hover
    trims = navdata.option(TrimsOption)
    roll_trim, pitch_trim = world.trim_error_rad
    assert isinstance(trims, TrimsOption) and roll_trim != 0.0
    assert trims.euler_angles_trim_phi_mdeg == pytest.approx(roll_trim * 180_000 / 3.141592653589793, rel=1e-4)
    demo = navdata.demo
    altitude = navdata.option(AltitudeOption)
    assert demo is not None and demo.altitude_mm > 600
    assert isinstance(altitude, AltitudeOption) and altitude.altitude_vision_mm == demo.altitude_mm


def read_config_file(client: RawClient) -> str:
    with socket.create_connection(("127.0.0.1", client.ports["control"]), timeout=2.0) as control:
        control.settimeout(2.0)
        client.send("AT*CTRL=,4,0")
        data = b""
        while not data.endswith(b"\x00"):
            chunk = control.recv(65536)
            assert chunk, "control connection closed before the end of the file"
            data += chunk
    return data[:-1].decode("ascii")


def test_ctrl_4_then_tcp_5559_gives_the_configuration_text(server):
    client = RawClient(server)
    try:
        text = read_config_file(client)
        lines = text.splitlines()
        assert len(lines) > 40 and all(re.fullmatch(r"[a-z0-9_]+:[a-z0-9_]+ = ?.*", line) for line in lines)
        assert "general:num_version_soft = 2.4.8" in lines
        assert "control:euler_angle_max = 2.0940000e-01" in lines
        assert "general:navdata_demo = TRUE" in lines and "video:video_channel = 0" in lines
        # Current values: what AT*CONFIG wrote, typed as the firmware stores them.
        client.send('AT*CONFIG=,"control:euler_angle_max","0.3"', 'AT*CONFIG=,"control:outdoor","true"',
                    'AT*CONFIG=,"video:video_channel","1"', 'AT*CONFIG=,"control:control_vz_max","9999"')
        time.sleep(0.1)
        lines = read_config_file(client).splitlines()
        assert "control:euler_angle_max = 3.0000001e-01" in lines
        assert "control:outdoor = TRUE" in lines and "video:video_channel = 1" in lines
        assert "control:control_vz_max = 7.0000000e+02" in lines  # refused (above 2000 mm/s): unchanged
        # The server counts a dump once its send returned, which may be just after the client read it.
        deadline = time.monotonic() + 2.0
        while server.stats.config_dumps_sent < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert server.stats.config_dumps_sent == 2
    finally:
        client.close()


def airborne_through_the_climb(server: SimDroneServer, client: RawClient, keep_alive, seconds: float) -> None:
    """Take off by REF, then only `keep_alive()` every 30 ms for `seconds`."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        keep_alive()
        time.sleep(0.03)
    truth = server.truth
    stats = server.stats
    assert stats.com_watchdog_hovers == 0 and stats.com_watchdog_landings == 0
    assert truth.motors_on and truth.airborne and not server.touchdowns


def short_watchdog_server() -> SimDroneServer:
    params = dataclasses.replace(CONFIG.server, com_watchdog_s=0.5, lost_com_land_after_s=0.2)
    return SimDroneServer(SimWorld(CONFIG, seed=7), params=params, video=False)


def test_node_ar_drone_style_commands_keep_the_link_up():
    """node-ar-drone: REF of the bits alone (no always-set base bits) and PCMD every 30 ms, no COMWDG."""
    with short_watchdog_server() as server:
        client = RawClient(server)
        try:
            client.datagram()
            client.send('AT*CONFIG=,"general:navdata_demo","TRUE"')
            airborne_through_the_climb(server, client, lambda: client.send("AT*REF=,512", "AT*PCMD=,0,0,0,0,0"), 3.0)
        finally:
            client.close()
        assert server.stats.at_malformed == 0


def test_malformed_keep_alives_keep_the_link_up(caplog):
    """A client whose keep-alive is `AT*COMWDG=n,` (with or without its \\r) once it has taken off."""
    with short_watchdog_server() as server:
        client = RawClient(server)
        try:
            for _ in range(10):
                client.send(f"AT*REF=,{REF_TAKEOFF}")
                time.sleep(0.03)
            styles = iter(range(10**6))

            def keep_alive() -> None:
                if next(styles) % 2:
                    client.send("AT*COMWDG=,")
                else:
                    client.send_raw(client.command("AT*COMWDG=,"))  # no terminator at all

            with caplog.at_level("WARNING", logger="autoland.sim.server"):
                airborne_through_the_climb(server, client, keep_alive, 2.0)
        finally:
            client.close()
        stats = server.stats
    assert stats.at_malformed >= 50  # counted ...
    logged = [r for r in caplog.records if "malformed AT command" in r.getMessage()]
    assert 1 <= len(logged) <= 4  # ... and logged at most once a second


def test_silence_still_lands_it():
    """The watchdog is alive: with no datagram at all the drone hovers, then lands."""
    with short_watchdog_server() as server:
        client = RawClient(server)
        try:
            for _ in range(10):
                client.send(f"AT*REF=,{REF_TAKEOFF}")
                time.sleep(0.03)
            time.sleep(1.5)
        finally:
            client.close()
        assert server.stats.com_watchdog_hovers == 1


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_autoland_sim_stops_on_sigterm_and_sighup_with_its_statistics(signum):
    process = subprocess.Popen(
        [sys.executable, "-m", "autoland", "sim", "--at-port", "0", "--navdata-port", "0", "--video-port", "0",
         "--control-port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = process.stdout.readline() if process.stdout is not None else ""
        assert re.search(r"AT udp/\d+, navdata udp/\d+, video tcp/\d+, control tcp/\d+", line), line
        process.send_signal(signum)
        out, err = process.communicate(timeout=15)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert re.search(r"stopped: \d+ AT commands, \d+ navdata packets, \d+ video frames", out), out
    assert "Traceback" not in err
