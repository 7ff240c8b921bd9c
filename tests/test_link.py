"""ArDroneLink against a scripted drone made of raw loopback sockets in the test.

The scripted drone decides exactly what the link receives (sequence numbers, state bits, garbage,
foreign senders), so each rule of docs/protocol.md the link must follow is checked on its own.
The end-to-end flights against the simulated drone are in test_e2e.py.
"""

from __future__ import annotations

import random
import socket
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone import at
from autoland.ardrone.acceptor import NavdataAcceptor, Verdict
from autoland.ardrone.link import ArDroneLink, LinkError, LinkTimeout
from autoland.ardrone.navdata import DemoOption, bootstrap_navdata_bytes, demo_navdata_bytes
from autoland.ardrone.states import DroneState
from autoland.params import load_config
from autoland.types import PilotCommand

HEALTHY = DroneState.NAVDATA_DEMO | DroneState.CAMERA_READY


def demo_packet(state: int, sequence: int, major: int = 2) -> bytes:
    demo = DemoOption.from_si(major, 0, 80, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return demo_navdata_bytes(int(state), sequence, demo)


class ScriptedDrone:
    """UDP AT and navdata endpoints on 127.0.0.1; records every AT command the link sends."""

    def __init__(self, answer_wakeups: bool = True, state: int = int(HEALTHY)) -> None:
        self.at_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.at_sock.bind(("127.0.0.1", 0))
        self.at_sock.settimeout(0.05)
        self.nav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav_sock.bind(("127.0.0.1", 0))
        self.nav_sock.settimeout(0.05)
        self.answer_wakeups = answer_wakeups
        self.state = state
        self.sequence = 0
        self.client = None
        self.wakeups: list[float] = []
        self.at_datagrams: list[tuple[float, bytes]] = []
        self.commands: list[at.ParsedAtCommand] = []
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._at_loop, daemon=True),
                         threading.Thread(target=self._nav_loop, daemon=True)]
        for thread in self._threads:
            thread.start()

    @property
    def at_port(self) -> int:
        return self.at_sock.getsockname()[1]

    @property
    def navdata_port(self) -> int:
        return self.nav_sock.getsockname()[1]

    def send(self, data: bytes) -> None:
        assert self.client is not None, "no navdata client has woken the drone yet"
        self.nav_sock.sendto(data, self.client)

    def send_demo(self, state: int | None = None, sequence: int | None = None, major: int = 2) -> int:
        if sequence is None:
            self.sequence += 1
            sequence = self.sequence
        self.send(demo_packet(self.state if state is None else state, sequence, major))
        return sequence

    def names(self) -> list[str]:
        with self.lock:
            return [c.name for c in self.commands]

    def _at_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.at_sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            with self.lock:
                self.at_datagrams.append((time.monotonic(), data))
                self.commands.extend(at.parse_at_datagram(data))

    def _nav_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, address = self.nav_sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            if data == b"\x01\x00\x00\x00":
                self.client = address
                self.wakeups.append(time.monotonic())
                if self.answer_wakeups:
                    self.send_demo()

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join()
        self.at_sock.close()
        self.nav_sock.close()


@pytest.fixture
def params():
    return load_config().link


@pytest.fixture
def drone():
    scripted = ScriptedDrone()
    yield scripted
    scripted.close()


def open_link(drone: ScriptedDrone, params) -> ArDroneLink:
    return ArDroneLink("127.0.0.1", drone.at_port, drone.navdata_port, video_port=1, params=params, video=False)


def wait_until(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_at_sender_repeats_ref_and_pcmd_every_30_ms_in_sequence(drone, params):
    with open_link(drone, params) as link:
        time.sleep(0.5)
        link.move(0.1, -0.2, 0.3, -0.4)
        time.sleep(0.3)
    with drone.lock:
        commands = list(drone.commands)
        datagrams = list(drone.at_datagrams)
    seqs = [c.seq for c in commands]
    assert seqs[0] == 1 and seqs == list(range(1, len(seqs) + 1)), "one counter, from 1, no gaps"
    assert all(len(d) <= 1024 for _, d in datagrams)
    refs = [t for (t, d) in datagrams if b"AT*REF" in d]
    gaps = [b - a for a, b in zip(refs, refs[1:], strict=False)]
    assert len(refs) >= 20
    assert sorted(gaps)[len(gaps) // 2] == pytest.approx(params.at_interval_s, abs=0.01)
    assert max(gaps) < 0.1
    pcmds = [c for c in commands if c.name == "PCMD"]
    flag, last = at.parsed_pcmd(pcmds[-1])
    assert flag == 1 and (last.roll, last.pitch, last.gaz, last.yaw) == pytest.approx((0.1, -0.2, 0.3, -0.4))
    assert at.parsed_pcmd(pcmds[0])[1].hover
    assert all(c.args == (at.REF_BASE,) for c in commands if c.name == "REF")


def test_stale_sequences_dropped_and_com_watchdog_resets_and_is_answered(drone, params):
    with open_link(drone, params) as link:
        drone.send_demo(sequence=100)
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 100)
        lost_before = link.health.navdata_lost
        drone.send_demo(sequence=50)  # stale: ignored
        drone.send_demo(sequence=100)  # not greater: ignored
        assert wait_until(lambda: link.health.navdata_stale == 2)
        assert link.latest_navdata()[0].sequence == 100
        drone.send_demo(sequence=104)  # 101..103 lost
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 104)
        assert link.health.navdata_lost - lost_before == 3
        # COM_WATCHDOG: the drone restarts its numbering; the link accepts it and answers COMWDG.
        drone.send_demo(state=int(HEALTHY | DroneState.COM_WATCHDOG), sequence=1)
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 1)
        assert wait_until(lambda: "COMWDG" in drone.names())
        assert link.health.comwdg_sent >= 1


def test_foreign_address_ignored_and_counted(drone, params):
    with open_link(drone, params) as link:
        before = link.latest_navdata()[0].sequence
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        intruder.bind(("127.0.0.2", 0))  # the whole 127/8 is loopback on Linux
        try:
            for seq in range(1000, 1005):
                packet = demo_packet(int(HEALTHY | DroneState.FLYING), seq, major=3)
                intruder.sendto(packet, ("127.0.0.1", link.navdata_local_port))
            assert wait_until(lambda: link.health.navdata_foreign == 5)
        finally:
            intruder.close()
        assert link.latest_navdata()[0].sequence == before
        assert link.health.navdata_packets == 1


def test_rewakes_after_100_ms_of_silence(params):
    drone = ScriptedDrone(answer_wakeups=True)
    try:
        with open_link(drone, params):
            time.sleep(0.6)  # the scripted drone answers each wake-up once, then falls silent
            times = list(drone.wakeups)
    finally:
        drone.close()
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert len(times) >= 4
    assert min(gaps) >= params.navdata_wake_after_s * 0.9
    assert max(gaps) < params.navdata_wake_after_s + 0.08


def test_malformed_and_bad_checksum_navdata_never_stops_the_link(drone, params):
    rng = random.Random(7)
    with open_link(drone, params) as link:
        good = bytearray(demo_packet(int(HEALTHY), 5000))
        good[20] ^= 0xFF  # inside the demo option: the checksum no longer matches
        drone.send(bytes(good))
        for index in range(100):
            drone.send(rng.randbytes(rng.randrange(0, 600)))
            if index % 10 == 0:
                time.sleep(0.005)  # stay within the socket's receive buffer
        drone.send(b"\x88\x77\x66\x55" + rng.randbytes(40))
        assert wait_until(lambda: link.health.navdata_malformed + link.health.navdata_checksum_failures >= 102)
        assert link.health.navdata_checksum_failures >= 1
        drone.send_demo(sequence=6000)
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 6000)


def test_leaves_bootstrap_through_the_config_ack_handshake(params):
    drone = ScriptedDrone(answer_wakeups=False)
    state = {"ack": False, "demo": False}
    stop = threading.Event()

    def firmware() -> None:
        # A minimal firmware: bootstrap until general:navdata_demo, bit 6 until CTRL 5.
        seen = 0
        while not stop.is_set():
            with drone.lock:
                new = drone.commands[seen:]
                seen = len(drone.commands)
            for command in new:
                if command.name == "CONFIG" and command.args == ("general:navdata_demo", "TRUE"):
                    state["ack"] = state["demo"] = True
                if command.name == "CTRL" and command.args[0] == 5:
                    state["ack"] = False
            if drone.client is not None:
                bits = DroneState.CAMERA_READY | (DroneState.COMMAND_ACK if state["ack"] else 0)
                drone.sequence += 1
                if state["demo"]:
                    drone.send_demo(state=int(bits | DroneState.NAVDATA_DEMO))
                else:
                    drone.send(bootstrap_navdata_bytes(int(bits | DroneState.NAVDATA_BOOTSTRAP), drone.sequence))
            time.sleep(1 / 15)

    thread = threading.Thread(target=firmware, daemon=True)
    thread.start()
    try:
        with open_link(drone, params) as link:
            navdata, _ = link.latest_navdata()
            assert navdata.state & DroneState.NAVDATA_DEMO and not navdata.state & DroneState.COMMAND_ACK
            assert link.health.config_acks == 1 and link.health.config_ack_s < 1.0
            state["demo"] = False  # the drone rebooted: bootstrap again; the link configures it again
            assert wait_until(lambda: link.health.navdata_rebootstraps == 1, 3.0)
            assert link.latest_navdata()[0].state & DroneState.NAVDATA_DEMO
        names = drone.names()
        assert names.index("CONFIG") < names.index("CTRL")
    finally:
        stop.set()
        thread.join()
        drone.close()


def test_blocking_calls_time_out_with_clear_errors(drone, params):
    with open_link(drone, params) as link:
        with pytest.raises(LinkTimeout, match="no command ACK"):
            link.set_config("control:altitude_max", 2000, timeout_s=0.1)
        with pytest.raises(LinkTimeout, match="takeoff: not flying within 0.2 s"):
            link.takeoff(timeout_s=0.2)
        # After a failed takeoff the link releases bit 9 (no late takeoff).
        assert wait_until(lambda: drone.commands[-2].name == "REF" and drone.commands[-2].args == (at.REF_BASE,))
        with pytest.raises(ValueError, match="roll"):
            link.move(1.5, 0, 0, 0)
        with pytest.raises(ValueError, match="camera"):
            link.select_camera("left")
    with pytest.raises(LinkError, match="not running"):
        link.hover()


def test_no_drone_is_a_clear_timeout(params):
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    short = type(params)(**{**params.__dict__, "connect_timeout_s": 0.3})
    try:
        with pytest.raises(LinkTimeout, match=r"no navdata from 127.0.0.1:\d+ within 0.3 s"):
            with ArDroneLink("127.0.0.1", 1, silent.getsockname()[1], 1, params=short, video=False):
                pass
    finally:
        silent.close()


def test_raw_taps_see_every_channel_and_a_failing_tap_is_counted(drone, params):
    seen: dict[str, int] = {}

    def tap(channel: str, t_s: float, data: bytes) -> None:
        seen[channel] = seen.get(channel, 0) + 1

    def broken(channel: str, t_s: float, data: bytes) -> None:
        raise RuntimeError("recorder bug")

    link = open_link(drone, params)
    link.add_raw_tap(tap)
    link.add_raw_tap(broken)
    with link:
        drone.send_demo()
        assert wait_until(lambda: seen.get("navdata_in", 0) >= 2 and seen.get("at_out", 0) >= 3)
        assert link.health.callback_errors > 0
        link.set_pilot(PilotCommand(hover=False, pitch=-0.1))


LINK_PARAMS = load_config().link


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_navdata_handler_survives_any_bytes(data):
    link = ArDroneLink("127.0.0.1", 1, 1, 1, params=LINK_PARAMS, video=False)
    link._navdata.handle(data, 0.0)  # no sockets needed: the parser path alone
    health = link.health
    dropped = health.navdata_malformed + health.navdata_checksum_failures + health.navdata_stale
    assert health.navdata_packets + dropped == 1


def test_blocking_call_from_a_callback_is_refused_not_a_deadlock(drone, params):
    errors = []

    def impatient(navdata, t_recv_s) -> None:
        try:
            link.takeoff(timeout_s=0.2)
        except LinkError as exc:
            errors.append(str(exc))

    link = open_link(drone, params)
    link.on_navdata(impatient)
    with link:
        drone.send_demo()
        assert wait_until(lambda: errors)
        time.sleep(0.1)
        refs = [c for c in list(drone.commands) if c.name == "REF"]
        assert not any(c.args[0] & at.REF_TAKEOFF_BIT for c in refs), "refused before any REF change"
    assert errors[0].startswith("takeoff: blocking link calls cannot be made from a navdata or frame callback")


# -- the sequence rules alone (NavdataAcceptor, shared with ReplayDrone) ----------------------


def test_acceptor_drops_an_equal_sequence_number_as_stale():
    acceptor = NavdataAcceptor(resync_count=5, window=10000)
    assert acceptor.accept(7, com_watchdog=False).accepted
    assert not acceptor.accept(7, com_watchdog=False).accepted, "equal is not newer"
    assert not acceptor.accept(6, com_watchdog=False).accepted
    assert acceptor.accept(8, com_watchdog=False) == Verdict(accepted=True, lost=0)


def test_acceptor_counts_losses_against_the_last_accepted_number_across_com_watchdog():
    acceptor = NavdataAcceptor(resync_count=5, window=10000)
    acceptor.accept(10, com_watchdog=False)
    assert acceptor.accept(14, com_watchdog=False).lost == 3
    restarted = acceptor.accept(1, com_watchdog=True)  # the drone restarted its numbering
    assert restarted.accepted and restarted.lost == 0 and not restarted.restart
    assert acceptor.accept(3, com_watchdog=False).lost == 1


def test_acceptor_takes_a_silent_restart_after_enough_packets_in_order():
    acceptor = NavdataAcceptor(resync_count=3, window=10000)
    acceptor.accept(500, com_watchdog=False)
    assert [acceptor.accept(s, com_watchdog=False).accepted for s in (1, 2)] == [False, False]
    third = acceptor.accept(3, com_watchdog=False)
    assert third.accepted and third.restart and third.lost == 0
    assert acceptor.accept(4, com_watchdog=False) == Verdict(accepted=True, lost=0)


def test_acceptor_one_far_ahead_sequence_blanks_nothing():
    acceptor = NavdataAcceptor(resync_count=3, window=10000)
    assert acceptor.accept(500, com_watchdog=False).accepted
    assert not acceptor.accept(0xFFFFFFFF, com_watchdog=False).accepted
    assert acceptor.accept(501, com_watchdog=False) == Verdict(accepted=True, lost=0)
    # Six of them among good packets: each dropped, every good one taken.
    verdicts = []
    for good in range(502, 508):
        verdicts.append(acceptor.accept(0xFFFFFFFF, com_watchdog=True).accepted)
        verdicts.append(acceptor.accept(good, com_watchdog=False).accepted)
    assert verdicts == [False, True] * 6
    # Within the window a jump is a loss, not a suspicion; beyond it, suspicious.
    assert acceptor.accept(507 + 10000, com_watchdog=False) == Verdict(accepted=True, lost=1000)  # capped
    assert not acceptor.accept(507 + 10000 + 10001, com_watchdog=False).accepted


def test_acceptor_suspicious_packets_must_follow_each_other_to_resync():
    acceptor = NavdataAcceptor(resync_count=3, window=10000)
    acceptor.accept(50_000, com_watchdog=False)
    # Scattered numbers far behind and far ahead never add up to a resync.
    scattered = [7, 900_000, 3, 2_000_000, 5, 1]
    assert not any(acceptor.accept(s, com_watchdog=False).accepted for s in scattered)
    assert acceptor.accept(50_001, com_watchdog=False).accepted


def test_acceptor_takes_a_restart_the_drone_announces_at_once():
    acceptor = NavdataAcceptor(resync_count=3, window=10000)
    acceptor.accept(123_456, com_watchdog=False)
    booted = acceptor.accept(1, com_watchdog=False, bootstrap=True)
    assert booted.accepted and not booted.restart and booted.lost == 0
    assert acceptor.accept(2, com_watchdog=False).accepted
    # A bootstrap or COM_WATCHDOG packet far from the start is no announcement.
    assert not acceptor.accept(0xFFFFFFFF, com_watchdog=True, bootstrap=True).accepted


# -- hostile senders and lost drones -----------------------------------------------------------


FLYING = int(HEALTHY | DroneState.FLYING)


def test_navdata_from_another_port_of_the_drone_is_ignored_and_counted(drone, params):
    with open_link(drone, params) as link:
        drone.send_demo(sequence=100)
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 100)
        spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        spoofer.bind(("127.0.0.1", 0))  # the drone's address, not its navdata port
        try:
            spoofer.sendto(demo_packet(FLYING, 101, major=3), ("127.0.0.1", link.navdata_local_port))
            assert wait_until(lambda: link.health.navdata_foreign == 1)
        finally:
            spoofer.close()
        assert link.latest_navdata()[0].sequence == 100
        drone.send_demo(sequence=101)  # the drone's own 101 is still new
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 101)


def test_one_datagram_with_sequence_0xffffffff_blanks_nothing(drone, params):
    with open_link(drone, params) as link:
        drone.send_demo(sequence=200)
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 200)
        drone.send_demo(sequence=0xFFFFFFFF)
        assert wait_until(lambda: link.health.navdata_stale == 1)
        for sequence in range(201, 206):
            drone.send_demo(sequence=sequence)
            time.sleep(0.005)
        assert wait_until(lambda: link.latest_navdata()[0].sequence == 205)
        assert link.health.navdata_stale == 1 and link.health.navdata_sequence_restarts == 0


def take_off(link: ArDroneLink, drone: ScriptedDrone) -> None:
    """link.takeoff() against the scripted drone: it reports flying once bit 9 arrives."""
    done = threading.Event()

    def take_off_now() -> None:
        link.takeoff(timeout_s=2.0)
        done.set()

    thread = threading.Thread(target=take_off_now, daemon=True)
    thread.start()
    assert wait_until(lambda: link.health.ref_takeoff)
    while not done.is_set():
        drone.send_demo(state=FLYING, major=3)
        time.sleep(0.02)
    thread.join()


def last_ref(drone: ScriptedDrone) -> at.ParsedAtCommand:
    with drone.lock:
        return [c for c in drone.commands if c.name == "REF"][-1]


def test_link_loss_clears_the_takeoff_bit(drone, params):
    params = type(params)(**{**params.__dict__, "link_lost_s": 0.3})
    with open_link(drone, params) as link:
        take_off(link, drone)
        drone.answer_wakeups = False  # silent from now on
        silent_since = time.monotonic()
        assert last_ref(drone).args[0] & at.REF_TAKEOFF_BIT
        assert wait_until(lambda: not link.health.ref_takeoff, 2.0)
        assert time.monotonic() - silent_since < 0.3 + 0.3
        assert wait_until(lambda: not last_ref(drone).args[0] & at.REF_TAKEOFF_BIT)
        assert link.health.navdata_link_losses >= 1 and link.health.takeoff_disarms == 1


def test_close_sends_a_ref_without_the_takeoff_bit(drone, params):
    with open_link(drone, params) as link:
        take_off(link, drone)
        assert last_ref(drone).args[0] & at.REF_TAKEOFF_BIT
    assert not last_ref(drone).args[0] & at.REF_TAKEOFF_BIT


def test_a_drone_seen_landed_or_restarting_is_not_re_armed(drone, params):
    with open_link(drone, params) as link:
        take_off(link, drone)
        drone.send_demo(state=int(HEALTHY), major=2)  # landed by itself (its watchdog)
        assert wait_until(lambda: not link.health.ref_takeoff)
        take_off(link, drone)
        for sequence in (1, 2, 3):  # booted: bootstrap packets, numbered from 1
            drone.send(bootstrap_navdata_bytes(int(DroneState.NAVDATA_BOOTSTRAP | DroneState.COM_WATCHDOG), sequence))
        assert wait_until(lambda: not link.health.ref_takeoff)
        assert wait_until(lambda: link.health.navdata_packets >= 3)
        assert link.health.drone_restarts_seen == 1 and link.health.takeoff_disarms == 2
        time.sleep(0.2)
        assert not last_ref(drone).args[0] & at.REF_TAKEOFF_BIT


class TricklingCamera:
    """A TCP video port that sends one byte every `every_s` to each connection, never a frame."""

    def __init__(self, every_s: float) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(4)
        self.listener.settimeout(0.05)
        self.every_s = every_s
        self.connections = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.listener.getsockname()[1]

    def _run(self) -> None:
        clients: list[socket.socket] = []
        next_byte = time.monotonic()
        while not self._stop.is_set():
            try:
                client, _ = self.listener.accept()
                clients.append(client)
                self.connections += 1
            except TimeoutError:
                pass
            if time.monotonic() >= next_byte:
                next_byte += self.every_s
                for client in list(clients):
                    try:
                        client.sendall(b"P")
                    except OSError:
                        clients.remove(client)
        for client in clients:
            client.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.listener.close()


def test_video_reconnects_when_no_whole_frame_arrives_for_the_silence_timeout(drone, params):
    params = type(params)(**{**params.__dict__, "video_silence_timeout_s": 0.6, "video_reconnect_delay_s": 0.05})
    camera = TricklingCamera(every_s=0.2)  # a byte every third of the timeout: the stream never looks silent
    try:
        with ArDroneLink("127.0.0.1", drone.at_port, drone.navdata_port, camera.port, params=params) as link:
            assert wait_until(lambda: link.health.video_silence_reconnects >= 2, 3.0)
            assert wait_until(lambda: camera.connections >= 3, 1.0) and link.health.video_bytes > 0
    finally:
        camera.close()
