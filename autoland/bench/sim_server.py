"""Measure the link against the simulated drone over loopback: `python -m autoland.bench.sim_server`.

Prints the figures docs/simulator.md quotes (handshake times, video rate and latency, navdata
spacing, CPU load). Wall-clock numbers of this machine, not properties of the code: run it again
on yours.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import threading
import time

from autoland.ardrone.link import ArDroneLink
from autoland.params import load_config
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def measure(seconds: float, seed: int) -> dict[str, float | None]:
    config = load_config()
    world = SimWorld(config, seed=seed)
    ages: list[float] = []  # world time now minus the frame's capture time, at decode
    lock = threading.Lock()
    results: dict[str, float | None] = {}
    with SimDroneServer(world, params=config.server) as server:
        ports = server.ports

        def on_frame(frame) -> None:
            with lock:
                ages.append(server.truth.t_s - frame.timestamp_ms / 1000.0)

        started = time.monotonic()
        link = ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], ports["video"], params=config.link)
        link.on_frame(on_frame)
        with link:
            results["connect_to_demo_s"] = time.monotonic() - started
            results["handshake_navdata_demo_s"] = link.health.config_ack_s
            results["handshake_video_channel_s"] = link.set_config("video:video_channel", 1)
            started = time.monotonic()
            link.takeoff()
            results["takeoff_s"] = time.monotonic() - started
            with lock:
                ages.clear()
            cpu0, wall0, frames0 = _cpu_s(), time.monotonic(), link.health.video_frames_decoded
            time.sleep(seconds)  # hovering: the drone's own hover, REF + PCMD flag 0 every 30 ms
            cpu1, wall1, health = _cpu_s(), time.monotonic(), link.health
            results["video_fps"] = (health.video_frames_decoded - frames0) / (wall1 - wall0)
            results["video_decode_latency_mean_s"] = health.video_latency_s
            results["video_decode_latency_max_s"] = health.video_latency_max_s
            with lock:
                results["video_capture_to_decoded_median_s"] = statistics.median(ages)
                results["video_capture_to_decoded_max_s"] = max(ages)
            results["navdata_interval_s"] = health.navdata_interval_s
            results["cpu_server_and_link_pct_of_one_core"] = 100.0 * (cpu1 - cpu0) / (wall1 - wall0)
            started = time.monotonic()
            link.land()
            results["land_s"] = time.monotonic() - started
            results["at_datagrams_per_s"] = server.stats.at_datagrams / max(server.truth.t_s, 1e-9)
            results["world_behind_s"] = server.stats.world_behind_s
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="hover time measured")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for key, value in measure(args.seconds, args.seed).items():
        print(f"{key:40s} {value:.4f}")


if __name__ == "__main__":
    main()
