"""Fault knobs of the simulated drone: ultrasound glitches, a restart, the lines
`autoland sim` prints and the truth `autoland fly --sim` reports."""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import subprocess
import sys
import time

import pytest

from autoland.ardrone import at
from autoland.ardrone.navdata import TimeOption, parse_navdata
from autoland.ardrone.states import DroneState
from autoland.cli.sim import FlightEvents
from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import Mode, SimWorld
from autoland.station.summary import sim_truth
from autoland.types import FlightAction, PilotCommand

CONFIG = load_config()
STEP_S = 0.005


def with_faults(**changes):
    faults = dataclasses.replace(CONFIG.server.faults, **changes)
    return dataclasses.replace(CONFIG, server=dataclasses.replace(CONFIG.server, faults=faults))


def hovering_world(config=CONFIG, seed: int = 7, height_m: float = 1.0) -> SimWorld:
    base = SimWorld(config, seed=seed)
    return SimWorld(config, seed=seed, scenario=base.with_scenario(start_position_g_m=(0.0, 0.0, height_m)))


# -- ultrasound glitches, in the world (so in lock-step too) -------------------------------------


def test_a_glitch_is_one_ultrasound_reading_at_the_set_period_and_size():
    clean = hovering_world()
    glitchy = hovering_world(with_faults(altitude_glitch_every_s=2.0, altitude_glitch_m=0.05))
    glitched_at = []
    for _ in range(int(7.0 / STEP_S)):
        clean.step(STEP_S)
        glitchy.step(STEP_S)
        a, b = clean.navdata_report(), glitchy.navdata_report()
        assert dataclasses.replace(b, altitude_m=a.altitude_m) == a  # nothing else differs, draw for draw
        if b.altitude_m != a.altitude_m:
            assert b.altitude_m == 0.05
            glitched_at.append(b.t_capture_s)
        assert clean.truth.position_g_m.tolist() == glitchy.truth.position_g_m.tolist()
    episodes = [t for i, t in enumerate(glitched_at) if i == 0 or t - glitched_at[i - 1] > 0.1]
    assert episodes == pytest.approx([2.0, 4.0, 6.0], abs=STEP_S + 1e-9)
    for start in episodes:  # each lasts one reading: 40 ms of 5 ms samples (the last one by rounding)
        assert sum(1 for t in glitched_at if start <= t < start + 0.1) in (8, 9)
    assert glitchy.altitude_glitches == 3


def test_glitches_off_by_default_and_only_in_the_air():
    assert CONFIG.server.faults.altitude_glitch_every_s == 0.0
    world = hovering_world(with_faults(altitude_glitch_every_s=0.5, altitude_glitch_m=0.0))
    lowest = math.inf
    for _ in range(int(1.2 / STEP_S)):
        world.step(STEP_S)
        lowest = min(lowest, world.navdata_report().altitude_m)
    assert lowest == 0.0 and world.altitude_glitches == 2
    landed = SimWorld(with_faults(altitude_glitch_every_s=0.5, altitude_glitch_m=0.3), seed=7)  # on the floor
    for _ in range(int(1.2 / STEP_S)):
        landed.step(STEP_S)
        assert landed.navdata_report().altitude_m == 0.0
    assert landed.altitude_glitches == 0


# -- over loopback ------------------------------------------------------------------------------


class Client:
    def __init__(self, server: SimDroneServer) -> None:
        self.ports = server.ports
        self.at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nav.bind(("127.0.0.1", 0))
        self.nav.settimeout(0.1)
        self.seq = at.SequenceCounter()

    def send(self, *commands: at.AtCommand) -> None:
        self.at.sendto(b"".join(c.encode(self.seq.next()) for c in commands), ("127.0.0.1", self.ports["at"]))

    def wake(self) -> None:
        self.nav.sendto(b"\x01\x00\x00\x00", ("127.0.0.1", self.ports["navdata"]))

    def receive(self, timeout_s: float, wake: bool = True):
        """(receive time, Navdata) of every datagram for `timeout_s`, waking the drone when silent and
        keeping its link up (a COMWDG every 0.5 s: a silent controller has its drone land)."""
        got = []
        deadline = time.monotonic() + timeout_s
        next_keepalive = time.monotonic()
        while time.monotonic() < deadline:
            if wake and time.monotonic() >= next_keepalive:
                self.send(at.comwdg())
                next_keepalive = time.monotonic() + 0.5
            try:
                data, _ = self.nav.recvfrom(65536)
                got.append((time.monotonic(), parse_navdata(data)))
            except TimeoutError:
                if wake:
                    self.wake()
        return got

    def close(self) -> None:
        self.at.close()
        self.nav.close()


def test_glitches_reach_full_navdata_at_their_period():
    # The episodes are timed by the navdata's own TIME option (simulated time): on a starved machine
    # the world falls behind the wall clock, and a stall of the stepping thread may step over one
    # 40 ms glitch without a datagram, so the test reads until four episodes or 12 s of wall time.
    config = with_faults(altitude_glitch_every_s=1.0, altitude_glitch_m=0.6)
    demo: list[tuple[float, float]] = []
    with SimDroneServer(hovering_world(config), params=config.server, video=False) as server:
        client = Client(server)
        try:
            client.wake()
            client.send(at.config("general:navdata_demo", False))
            client.receive(0.3)
            wall_deadline = time.monotonic() + 12.0
            while time.monotonic() < wall_deadline and len(_glitch_episodes(demo)) < 4:
                for _, packet in client.receive(0.5):
                    clock = packet.option(TimeOption)
                    if packet.demo is not None and isinstance(clock, TimeOption):
                        demo.append((clock.time_s, packet.demo.altitude_mm / 1000.0))
        finally:
            client.close()
    assert len(demo) > 400  # full navdata, ~200 Hz
    assert all(altitude == 0.6 for _, altitude in demo if altitude < 0.8)  # the glitch's reading, in mm
    episodes = _glitch_episodes(demo)
    assert len(episodes) >= 3
    for first, later in zip(episodes[:-1], episodes[1:], strict=True):
        periods = later - first
        assert round(periods) >= 1 and abs(periods - round(periods)) < 0.15  # on the 1 s grid


def _glitch_episodes(demo: list[tuple[float, float]]) -> list[float]:
    """Simulated start times of the runs of glitched readings (below 0.8 m) in (time, altitude)."""
    low = [t for t, altitude in demo if altitude < 0.8]
    return [t for i, t in enumerate(low) if i == 0 or t - low[i - 1] > 0.3]


def test_a_restart_silences_the_drone_and_brings_it_back_landed_in_bootstrap():
    base = SimWorld(CONFIG, seed=3)
    with SimDroneServer(base, params=CONFIG.server, video=False) as server:
        client = Client(server)
        try:
            client.wake()
            client.send(at.config("general:navdata_demo", True))
            before = client.receive(1.0)
            assert before[-1][1].sequence > 10 and not before[-1][1].state & DroneState.NAVDATA_BOOTSTRAP
            server.restart(downtime_s=0.6)
            assert server.restarting and server.navdata_mode == "bootstrap"
            started = time.monotonic()
            after = client.receive(1.5)
        finally:
            client.close()
        stats = server.stats
    assert after, "navdata came back"
    first_t, first = after[0]
    assert first_t - started > 0.5  # silent while it booted
    assert first.sequence < 10 < before[-1][1].sequence  # its numbering started again at boot
    assert first.state & DroneState.NAVDATA_BOOTSTRAP and not first.state & DroneState.FLYING
    assert stats.drone_restarts == 1 and not server.restarting


def test_a_restart_in_the_air_is_a_fall_and_ignores_commands_while_it_boots():
    world = hovering_world(height_m=1.3)
    with SimDroneServer(world, params=CONFIG.server, video=False) as server:
        client = Client(server)
        try:
            server.restart(downtime_s=1.0)
            for _ in range(10):
                client.send(at.ref(takeoff=True), at.pcmd(PilotCommand.hovering()))
                time.sleep(0.03)
            deadline = time.monotonic() + 2.0
            while server.touchdown is None and time.monotonic() < deadline:
                time.sleep(0.02)
            touchdown = server.touchdown
            assert touchdown is not None and touchdown.cause == "restart"
            assert touchdown.descent_speed_m_s > 4.0  # 1.3 m of free fall: ~5 m/s
            assert server.stats.at_while_restarting >= 10
            assert server.truth.mode is Mode.LANDED and not server.truth.motors_on
        finally:
            client.close()


def test_restart_at_s_restarts_the_drone_once_and_a_set_takeoff_bit_takes_it_off():
    faults = dataclasses.replace(CONFIG.server.faults, restart_at_s=0.3, restart_downtime_s=0.2)
    with SimDroneServer(SimWorld(CONFIG, seed=4), params=CONFIG.server, faults=faults, video=False) as server:
        client = Client(server)
        try:
            deadline = time.monotonic() + 3.0
            while server.stats.drone_restarts == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
            assert server.stats.drone_restarts == 1
            time.sleep(0.3)  # booted
            client.send(at.ref(takeoff=True))  # a station that kept its takeoff bit set
            deadline = time.monotonic() + 3.0
            while not server.takeoffs and time.monotonic() < deadline:
                client.send(at.ref(takeoff=True))
                time.sleep(0.03)
            assert len(server.takeoffs) == 1  # the restarted drone takes off: nobody re-armed it
            time.sleep(0.3)
            assert server.stats.drone_restarts == 1
        finally:
            client.close()


# -- what `autoland sim` prints and `fly --sim` reports ------------------------------------------


def test_autoland_sim_prints_a_line_per_takeoff_and_per_touchdown():
    world = SimWorld(CONFIG, seed=5)
    server = SimDroneServer(world, params=CONFIG.server, video=False)  # not started: the world alone
    events = FlightEvents()
    assert events.new_lines(server) == []
    world.command(FlightAction.TAKEOFF)
    for _ in range(int(8.0 / STEP_S)):
        world.step(STEP_S)
    (line,) = events.new_lines(server)
    assert line == f"takeoff at t={world.takeoffs[0]:.2f} s"
    assert events.new_lines(server) == []
    world.command(FlightAction.LAND)
    while world.touchdown is None:
        world.step(STEP_S)
    (line,) = events.new_lines(server)
    td = world.touchdown
    assert line == (
        f"touchdown at t={td.t_s:.2f} s (land): descent {td.descent_speed_m_s:.2f} m/s, "
        f"{td.distance_to_marker_m * 100:.1f} cm from the marker, yaw {abs(math.degrees(td.yaw_error_rad)):.1f} deg"
    )
    assert 0.1 < td.descent_speed_m_s < 0.6
    world.command(FlightAction.TAKEOFF)
    world.step(4.0)  # spun up and climbing
    world.command(FlightAction.EMERGENCY)
    for _ in range(int(3.0 / STEP_S)):
        world.step(STEP_S)
    lines = events.new_lines(server)
    assert lines[0].startswith("takeoff at") and len(lines) == 2


def test_sim_truth_of_the_summary():
    assert sim_truth(None) == {"distance_m": None, "yaw_deg": None, "descent_speed_m_s": None, "cause": None}
    world = hovering_world(height_m=0.5)
    world.command(FlightAction.EMERGENCY)
    while world.touchdown is None:
        world.step(STEP_S)
    td = world.touchdown
    assert sim_truth(td) == {
        "distance_m": round(td.distance_to_marker_m, 4),
        "yaw_deg": round(abs(math.degrees(td.yaw_error_rad)), 2),
        "descent_speed_m_s": round(td.descent_speed_m_s, 3),
        "cause": "emergency",
    }
    assert td.descent_speed_m_s > 2.5


@pytest.mark.timeout(90)
def test_fly_sim_summary_carries_sim_truth(tmp_path):
    config = tmp_path / "short.yaml"
    config.write_text("station:\n  dry_run_s: 1.0\n")
    summary_path = tmp_path / "summary.json"
    run = subprocess.run([sys.executable, "-m", "autoland", "fly", "--sim", "--dry-run", "--no-record", "--config",
                          str(config), "--summary-json", str(summary_path)], capture_output=True, text=True, timeout=80)
    assert run.returncode == 0, run.stderr[-2000:]
    summary = json.loads(summary_path.read_text())
    assert summary["sim_truth"] == sim_truth(None)  # a dry run never touched down
