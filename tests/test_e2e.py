"""The link flying the simulated drone over loopback: both sides of the protocol together."""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import pytest

from autoland.ardrone.link import ArDroneLink, LinkError
from autoland.ardrone.states import DroneState
from autoland.frames import body_from_drone_vector
from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld
from autoland.vision.detector import MarkerDetector

CONFIG = load_config()


def world_at(x_m: float, y_m: float, seed: int) -> SimWorld:
    base = SimWorld(CONFIG, seed=seed)
    return SimWorld(CONFIG, seed=seed, scenario=base.with_scenario(start_position_g_m=(x_m, y_m, 0.0)))


def connect(server: SimDroneServer) -> ArDroneLink:
    ports = server.ports
    return ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], ports["video"], params=CONFIG.link)


def fresh_frame(link: ArDroneLink):
    """The next frame received from now on (its capture is ~ the world's video delay earlier)."""
    return link.wait_frame(2.0, after_t_recv_s=time.monotonic())


class FrameCounter:
    def __init__(self) -> None:
        self.times: list[float] = []
        self.lock = threading.Lock()

    def __call__(self, frame) -> None:
        with self.lock:
            self.times.append(frame.t_decoded_s)

    def fps_since(self, t0: float) -> float:
        with self.lock:
            times = [t for t in self.times if t >= t0]
        return (len(times) - 1) / (times[-1] - times[0])


@pytest.mark.slow
def test_flight_over_loopback_matches_the_world():
    detector = MarkerDetector(CONFIG.marker, CONFIG.vision)
    frames = FrameCounter()
    # Start 0.6 m short of the marker, nose towards it (the default scenario's yaw, +y_G).
    with SimDroneServer(world_at(0.0, -0.6, seed=21), params=CONFIG.server) as server:
        link = connect(server)
        link.on_frame(frames)
        with link:
            navdata, _ = link.latest_navdata()
            assert navdata.state & DroneState.NAVDATA_DEMO and not navdata.state & DroneState.NAVDATA_BOOTSTRAP
            assert server.navdata_mode == "demo" and link.health.config_acks == 1
            link.select_camera("bottom")
            assert server.video_channel == 1 and link.health.config_acks == 2

            link.takeoff()
            truth = server.truth
            navdata, _ = link.latest_navdata()
            assert navdata.state & DroneState.FLYING and navdata.demo.ctrl_state_major in (3, 4)
            assert truth.ctrl_state_major in (3, 4) and truth.height_m > 0.7
            assert navdata.demo.altitude_m == pytest.approx(truth.height_m, abs=0.1)
            assert not detector.detect(fresh_frame(link).gray), "0.6 m short: the marker is out of view"

            # Forward (nose down, pitch < 0) with PCMD across the marker, then the own hover.
            t_move = time.monotonic()
            link.move(0.0, -0.15, 0.0, 0.0)
            samples = []  # (distance to the marker, marker detected, reported forward, true forward)
            while server.truth.position_g_m[1] < 0.1 and time.monotonic() - t_move < 6.0:
                frame = fresh_frame(link)
                truth = server.truth
                navdata, _ = link.latest_navdata()
                reported, _, _ = body_from_drone_vector(navdata.demo.vx_m_s, navdata.demo.vy_m_s, navdata.demo.vz_m_s)
                vx_g, vy_g = truth.velocity_g_m_s[0], truth.velocity_g_m_s[1]
                true = vx_g * math.cos(truth.yaw_rad) + vy_g * math.sin(truth.yaw_rad)
                distance = math.hypot(*truth.position_g_m[:2])
                samples.append((distance, bool(detector.detect(frame.gray)), reported, true))
            link.hover()
            assert server.truth.position_g_m[1] >= 0.1, "PCMD moved the drone forward"
            fast = [(reported, true) for _, _, reported, true in samples if true > 0.2]
            assert fast, "it picked up speed"
            # The real drone's optical flow reads low (sim.sensors.flow_scale, with its per-flight spread).
            scale = CONFIG.sim.sensors.flow_scale
            assert all(abs(reported - scale * true) < 0.15 for reported, true in fast), "optical flow reads the speed"
            seen = [distance for distance, detected, _, _ in samples if detected]
            assert seen and min(seen) < 0.35, "over the marker the bottom camera shows it"
            assert max(seen) < 0.6, "and only near it"
            assert frames.fps_since(t_move) >= 25.0

            link.land()
            truth = server.truth
            assert truth.ctrl_state_major == 2 and not truth.motors_on and server.touchdown.cause == "land"
            health = link.health
            assert health.navdata_checksum_failures == 0 and health.navdata_malformed == 0
            assert health.video_decode_errors == 0 and health.video_frames_decoded > 100


def brisk_world(seed: int) -> SimWorld:
    """Default physics but a quicker takeoff and landing: the protocol, not the climb, is under test."""
    flight = dataclasses.replace(
        CONFIG.sim.flight, takeoff_spinup_s=0.3, takeoff_climb_speed_m_s=1.5, land_descent_speed_m_s=1.0
    )
    return SimWorld(dataclasses.replace(CONFIG, sim=dataclasses.replace(CONFIG.sim, flight=flight)), seed=seed)


@pytest.mark.slow
def test_twenty_percent_navdata_loss_and_ten_percent_at_loss_still_flies():
    faults = dataclasses.replace(CONFIG.server.faults, seed=9, navdata_loss=0.2, at_loss=0.1)
    with SimDroneServer(brisk_world(seed=22), params=CONFIG.server, faults=faults, video=False) as server:
        link = ArDroneLink("127.0.0.1", server.ports["at"], server.ports["navdata"], params=CONFIG.link, video=False)
        with link:
            link.takeoff()
            assert server.truth.height_m > 0.7
            link.move(0.2, 0.0, 0.0, 0.0)
            time.sleep(0.5)
            link.hover()
            link.land()
            assert server.touchdown is not None and server.touchdown.cause == "land"
            health = link.health
            stats = server.stats
    assert stats.navdata_lost_fault > 5 and stats.at_lost_fault > 5
    assert health.navdata_lost >= stats.navdata_lost_fault * 0.8  # the link saw the gaps


def test_dropped_video_connection_is_back_within_2_s():
    with SimDroneServer(world_at(0.0, 0.0, seed=23), params=CONFIG.server) as server:
        with connect(server) as link:
            link.wait_frame(2.0)
            assert server.drop_video_connections() == 1
            dropped = time.monotonic()
            frame = link.wait_frame(2.0, after_t_recv_s=dropped + 0.05)
            back_s = frame.t_recv_s - dropped
            assert back_s < 2.0
            health = link.health
            assert health.video_connects == 2 and health.video_disconnects == 1


@pytest.mark.slow
def test_a_slow_subscriber_makes_the_decoder_jump_to_the_newest_idr():
    """Behind (frames queued while the decoder thread was busy), the link skips to the newest
    IDR rather than decode stale frames, and counts what it dropped."""
    slow_once = threading.Event()

    def slow_subscriber(frame) -> None:
        if slow_once.is_set():
            slow_once.clear()
            time.sleep(1.2)  # 36 frames arrive meanwhile

    with SimDroneServer(world_at(0.0, 0.0, seed=24), params=CONFIG.server) as server:
        link = connect(server)
        link.on_frame(slow_subscriber)
        with link:
            link.wait_frame(2.0)
            slow_once.set()
            time.sleep(1.5)
            health = link.health
            frame = link.wait_frame(2.0, after_t_recv_s=time.monotonic())
    assert health.video_frames_dropped >= 15
    assert health.video_frames_received - health.video_frames_decoded >= 15
    assert frame.t_decoded_s - frame.t_recv_s < 0.2, "caught up: the frame published is a fresh one"


def test_emergency_reset_and_flat_trim_on_the_ground():
    with SimDroneServer(world_at(0.0, 0.0, seed=25), params=CONFIG.server, video=False) as server:
        link = ArDroneLink("127.0.0.1", server.ports["at"], server.ports["navdata"], params=CONFIG.link, video=False)
        with link:
            link.flat_trim()
            assert wait_for(lambda: server.world.flat_trims == 1)
            link.emergency()
            assert link.latest_navdata()[0].state & DroneState.EMERGENCY and server.truth.emergency
            with pytest.raises(LinkError, match="reset_emergency"):
                link.takeoff()
            link.reset_emergency()
            assert not link.latest_navdata()[0].state & DroneState.EMERGENCY and not server.truth.emergency
            link.set_config("control:euler_angle_max", 0.15)
            assert server.world.euler_angle_max_rad == pytest.approx(0.15)


def wait_for(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.02)
    return predicate()
