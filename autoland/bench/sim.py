"""Measure the simulator: renderer time per frame and the lock-step speed of a flight.

    taskset -c 0 python -m autoland.bench.sim [--seconds 60] [--config FILE]

Prints the figures docs/simulator.md quotes. Single-threaded OpenCV, one core (taskset), so
the numbers are what one lock-step trial costs on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import time
from typing import TYPE_CHECKING

import cv2
import numpy as np

from autoland.frames import ground_from_body
from autoland.params import load_config
from autoland.sim.params import RenderDetail
from autoland.sim.render import FloorRenderer
from autoland.sim.world import SimWorld
from autoland.types import FlightAction, PilotCommand
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


def render_times_ms(config: AutolandConfig, detail: RenderDetail, frames: int = 300) -> dict[str, float]:
    camera = CameraModel.from_params(config.camera)
    renderer = FloorRenderer(camera, config.marker, dataclasses.replace(config.sim.render, detail=detail))
    rng = np.random.default_rng(0)
    out = {}
    for name, position in (
        ("marker, 0.5 m", (0.05, 0.02, 0.5)),
        ("marker, 1.3 m", (0.05, 0.02, 1.3)),
        ("marker, 3.0 m", (0.05, 0.02, 3.0)),
        ("floor only, 1.3 m", (2.0, 2.0, 1.3)),
    ):
        times = []
        for i in range(frames):
            r_gb = ground_from_body(0.05 * math.sin(i / 7), 0.05 * math.cos(i / 9), i / 50)
            start = time.perf_counter()
            renderer.render(r_gb, np.array(position), rng)
            times.append(time.perf_counter() - start)
        out[name] = 1e3 * statistics.median(times)
    return out


def lockstep_flight(config: AutolandConfig, seconds: float, render: bool) -> tuple[float, int]:
    """Wall seconds to fly `seconds` of simulated time: 5 ms world steps, PCMD every 30 ms,
    demo navdata at 15 Hz, and (if `render`) every 30 fps camera frame."""
    world = SimWorld(config, seed=1)
    step = 0.005
    pcmd_every, nav_every = 6, 13
    frame_period = 1.0 / config.sim.camera_fps
    next_frame = 0.0
    frames = 0
    world.command(FlightAction.TAKEOFF)
    start = time.perf_counter()
    for i in range(int(round(seconds / step))):
        t = world.t_s
        if i % pcmd_every == 0 and t > 5.0:
            phase = 0.3 * t
            world.pcmd(PilotCommand(hover=False, roll=0.2 * math.sin(phase), pitch=0.2 * math.cos(phase), yaw=0.1))
        if i % nav_every == 0:
            world.navdata_report()
        if render and t >= next_frame:
            world.render_bottom()
            frames += 1
            next_frame += frame_period
        world.step(step)
    return time.perf_counter() - start, frames


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--config", default=None)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    config = load_config(args.config)
    for detail in ("sensor", "stream"):
        for name, ms in render_times_ms(config, detail).items():
            print(f"render {detail:6s} {name:18s} {ms:6.2f} ms/frame (median)")
    wall, _ = lockstep_flight(config, args.seconds, render=False)
    print(
        f"lock-step, world only:        {args.seconds:.0f} s simulated in {wall:.2f} s wall = "
        f"x{args.seconds / wall:.0f} real time"
    )
    wall, frames = lockstep_flight(config, args.seconds, render=True)
    print(
        f"lock-step, world + {frames} frames: {args.seconds:.0f} s simulated in {wall:.2f} s wall"
        f" = x{args.seconds / wall:.1f} real time"
    )


if __name__ == "__main__":
    main()
