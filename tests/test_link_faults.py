"""The link and the simulated drone under hostile senders and a drone restart, over loopback:
the navdata stream stays with its first client, AT commands count only from the first
controller's address, and a drone that restarts under the link does not take off again."""

from __future__ import annotations

import socket
import time

from autoland.ardrone import at
from autoland.ardrone.link import ArDroneLink
from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld
from autoland.types import PilotCommand

CONFIG = load_config()
WAKE_UP = b"\x01\x00\x00\x00"


def connect(server: SimDroneServer) -> ArDroneLink:
    ports = server.ports
    return ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], params=CONFIG.link, video=False)


def serve(seed: int) -> SimDroneServer:
    return SimDroneServer(SimWorld(CONFIG, seed=seed), params=CONFIG.server, video=False)


def wait_until(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_wake_ups_from_other_addresses_do_not_steal_the_navdata_stream():
    with serve(31) as server, connect(server) as link:
        thieves = []
        for host in ("127.0.0.1", "127.0.0.2"):  # another port of the station's host, and another host
            thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            thief.bind((host, 0))
            thief.setblocking(False)
            thieves.append(thief)
        try:
            before = link.health.navdata_packets
            for _ in range(20):  # a wake-up every 50 ms for 1 s from each
                for thief in thieves:
                    thief.sendto(WAKE_UP, ("127.0.0.1", server.ports["navdata"]))
                time.sleep(0.05)
            stolen = 0
            for thief in thieves:
                while True:
                    try:
                        thief.recv(65536)
                    except BlockingIOError:
                        break
                    stolen += 1
        finally:
            for thief in thieves:
                thief.close()
        health = link.health
        assert stolen == 0
        assert health.navdata_packets - before >= 10  # ~15 Hz demo navdata kept coming
        assert health.navdata_age_s is not None and health.navdata_age_s < 0.3
        assert server.stats.navdata_wakeups_refused == 40


def test_at_commands_from_another_address_are_ignored_and_counted():
    with serve(32) as server, connect(server):
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        intruder.bind(("127.0.0.2", 0))
        try:
            seq = at.SequenceCounter()
            for _ in range(10):  # an emergency, a takeoff and a sequence hijack
                for command in (at.ref(takeoff=False, emergency=True), at.ref(takeoff=True),
                                at.pcmd(PilotCommand(hover=False, pitch=-1.0))):
                    intruder.sendto(command.encode(seq.next()), ("127.0.0.1", server.ports["at"]))
                intruder.sendto(at.ref(takeoff=True).encode(2**31 - 1000), ("127.0.0.1", server.ports["at"]))
                time.sleep(0.03)
            assert wait_until(lambda: server.stats.at_foreign == 40, 2.0)
        finally:
            intruder.close()
        time.sleep(0.3)
        truth = server.truth
        assert not truth.emergency and not truth.motors_on and not server.takeoffs


def test_a_drone_restarted_under_the_link_does_not_take_off_again():
    with serve(33) as server, connect(server) as link:
        link.takeoff()
        assert wait_until(lambda: server.truth.height_m > 0.3, 5.0)
        server.restart(downtime_s=1.5)  # longer than link.link_lost_s, as a real reboot is
        # Back in bootstrap: the link reconfigures navdata, and never sets the takeoff bit again.
        assert wait_until(lambda: server.navdata_mode == "demo", 6.0)
        time.sleep(1.5)
        health = link.health
        assert len(server.takeoffs) == 1
        assert server.truth.height_m < 0.05 and not server.truth.motors_on
        assert not health.ref_takeoff and health.takeoff_disarms >= 1 and health.drone_restarts_seen >= 1
