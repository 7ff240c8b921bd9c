"""`autoland bench latency`: frame arrival -> AT datagram sent, in the real-time station, against
the simulated drone over loopback (what `autoland fly --sim` flies), in real time.

Per processed frame the station itself measures arrival (the link's receive time of the frame's
last PaVE byte) to the return of `link.set_pilot` with the command computed from it, which
returns once the AT sender has put a datagram carrying it on the socket. This bench reads those
figures and splits each one, with timestamps taken on the station's own clock around its own
objects (the station's code is not changed):

  decode + hand-off   arrival -> vision starts on it (H.264 decode in the link, queueing)
  vision              detect + pose (VisionPipeline.process)
  wait for the step   vision done -> the control loop hands the result to the autopilot
                      (woken by it with `station.control_trigger: frame`; up to one period with
                      `period`, the paper's fixed rate)
  step + send         autopilot step, PCMD handed to the sender, datagram sent
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np

from autoland.ardrone.link import ArDroneLink
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld
from autoland.station.preflight import run_preflight
from autoland.station.realtime import RealtimeStation
from autoland.vision.pipeline import VisionPipeline

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

PARTS = ("decode_handoff", "vision", "wait_tick", "step_send")


@dataclass
class _FrameTimes:
    t_recv: float
    vision_start: float
    vision_end: float


@dataclass
class FlightLatency:
    totals_s: list[float]
    parts_s: dict[str, list[float]]
    summary: dict
    frames_dropped: int
    sim_truth: dict | None = None
    extra: dict = field(default_factory=dict)


class _TimedVision:
    """The station's VisionPipeline, each process() call timestamped on the station's clock."""

    def __init__(self, vision, clock, video_delay_s: float, frames: dict):
        self._vision, self._clock, self._delay, self._frames = vision, clock, video_delay_s, frames

    def __getattr__(self, name):
        return getattr(self._vision, name)

    def process(self, gray, t_capture_s, attitude_hint=None):
        start = self._clock()
        fix = self._vision.process(gray, t_capture_s, attitude_hint)
        record = _FrameTimes(t_recv=t_capture_s + self._delay, vision_start=start, vision_end=self._clock())
        self._frames[t_capture_s] = record
        if len(self._frames) > 100000:  # bounded: hours of frames
            self._frames.pop(next(iter(self._frames)))
        return fix


def fly_once(config: AutolandConfig, *, strategy: str | None, seed: int, max_s: float | None = None,
             dry_run_s: float | None = None) -> FlightLatency:
    """One real-time flight of the station against a SimDroneServer on loopback ephemeral ports
    (`dry_run_s`: the station's dry run instead, everything but the takeoff, for this long)."""
    world = SimWorld(config, seed)
    server = SimDroneServer(world, host="127.0.0.1", params=config.server)
    server.start()
    try:
        ports = server.ports
        link = ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], ports["video"], params=config.link,
                           control_port=ports["control"])
        link.start()
        try:
            report = run_preflight(link, config)
            if not report.ok:
                raise RuntimeError("preflight refused the simulated drone: " + "; ".join(report.problems))
            if report.ctrl_state == "landed" and dry_run_s is None:
                link.flat_trim()
            station = RealtimeStation(config, link, strategy=strategy, dry_run=dry_run_s is not None)
            frames: dict[float, _FrameTimes] = {}
            # A timing wrapper with the pipeline's interface (it delegates everything else).
            station.vision = cast(
                VisionPipeline, _TimedVision(station.vision, station.clock, config.estimator.video_delay_s, frames)
            )
            ticks: list[tuple[float, float]] = []  # (t_capture, tick time) as the loop hands frames over
            on_frame = station.autopilot.on_frame

            def timed_on_frame(t_capture_s, fix):
                ticks.append((t_capture_s, station.clock()))
                on_frame(t_capture_s, fix)

            station.autopilot.on_frame = timed_on_frame
            result = station.run(max_s=max_s, dry_run_s=dry_run_s)
        finally:
            link.close()
    finally:
        server.stop()
    # The station appends one latency per frame handed over, in hand-over order.
    totals = list(result.latencies_s)
    parts: dict[str, list[float]] = {name: [] for name in PARTS}
    for (t_capture, tick), total in zip(ticks, totals, strict=False):
        times = frames.get(t_capture)
        if times is None:
            continue
        sent = times.t_recv + total
        parts["decode_handoff"].append(times.vision_start - times.t_recv)
        parts["vision"].append(times.vision_end - times.vision_start)
        parts["wait_tick"].append(tick - times.vision_end)
        parts["step_send"].append(sent - tick)
    touchdown = world.touchdown
    truth = None
    if touchdown is not None:
        truth = {"final_error_m": round(touchdown.distance_to_marker_m, 4),
                 "yaw_error_deg": round(abs(math.degrees(touchdown.yaw_error_rad)), 2)}
    return FlightLatency(totals, parts, result.summary, result.frames_dropped, truth)


def _ms_stats(values_s: list[float]) -> dict:
    if not values_s:
        return {"n": 0, "p50_ms": None, "p95_ms": None, "mean_ms": None, "max_ms": None}
    ms = np.asarray(values_s) * 1000.0
    return {
        "n": int(ms.size),
        "p50_ms": round(float(np.percentile(ms, 50)), 3),
        "p95_ms": round(float(np.percentile(ms, 95)), 3),
        "mean_ms": round(float(ms.mean()), 3),
        "max_ms": round(float(ms.max()), 3),
    }


def run_latency_bench(config: AutolandConfig, *, flights: int = 1, strategy: str | None = None, seed: int = 0,
                      dry_run_s: float | None = None, progress: Callable[[str], None] = lambda message: None) -> dict:
    totals: list[float] = []
    parts: dict[str, list[float]] = {name: [] for name in PARTS}
    runs = []
    start = time.perf_counter()
    for i in range(flights):
        progress(f"bench latency: flight {i + 1}/{flights} (real time, simulated drone on loopback)")
        flight = fly_once(config, strategy=strategy, seed=seed + i, dry_run_s=dry_run_s)
        totals.extend(flight.totals_s)
        for name in PARTS:
            parts[name].extend(flight.parts_s[name])
        summary = flight.summary
        runs.append({"seed": seed + i, "landed": summary["landed"], "on_marker": summary["on_marker"],
                     "duration_s": summary["duration_s"], "frames_processed": summary["frames_processed"],
                     "vision_hz": summary["vision_hz"], "latency_ms_p50": summary["latency_ms_p50"],
                     "latency_ms_p95": summary["latency_ms_p95"], "frames_dropped": flight.frames_dropped,
                     "sim_truth": flight.sim_truth})
    # What the same frames would see without the wait for the step (the processing alone).
    event_driven = [
        a + b + c for a, b, c in zip(parts["decode_handoff"], parts["vision"], parts["step_send"], strict=True)
    ]
    return {
        "flights": runs,
        "strategy": strategy or config.control.strategy,
        "dry_run_s": dry_run_s,
        "control_period_s": config.station.control_period_s,
        "control_trigger": config.station.control_trigger,
        "at_interval_s": config.link.at_interval_s,
        "latency": _ms_stats(totals),
        "parts": {name: _ms_stats(values) for name, values in parts.items()},
        "event_driven_bound": _ms_stats(event_driven),
        "wall_s": round(time.perf_counter() - start, 1),
    }


def markdown_report(result: dict) -> str:
    lat = result["latency"]
    lines = [
        f"Frame arrival -> AT datagram sent, real-time station vs the simulated drone on loopback, "
        f"strategy `{result['strategy']}`, control on `{result.get('control_trigger', 'period')}` "
        f"(period {1000 * result['control_period_s']:.0f} ms), "
        f"{len(result['flights'])} flight(s), {lat['n']} frames.",
        "",
        "| | p50 | p95 | mean | max |",
        "|---|---|---|---|---|",
    ]

    def row(name, s):
        cells = ["–" if s[k] is None else f"{s[k]:.2f} ms" for k in ("p50_ms", "p95_ms", "mean_ms", "max_ms")]
        return f"| {name} | " + " | ".join(cells) + " |"

    lines.append(row("**arrival → datagram sent**", lat))
    labels = {"decode_handoff": "arrival → vision starts (decode, hand-off)", "vision": "vision (detect + pose)",
              "wait_tick": "vision done → control step takes it", "step_send": "control step + send"}
    for name in PARTS:
        lines.append(row(labels[name], result["parts"][name]))
    lines.append(row("without that wait (processing alone)", result["event_driven_bound"]))
    lines.append("")
    for run in result["flights"]:
        truth = run["sim_truth"] or {}
        lines.append(
            f"- seed {run['seed']}: landed {run['landed']}, on marker {run['on_marker']}, "
            f"{run['frames_processed']} frames at {run['vision_hz']} Hz, {run['frames_dropped']} dropped by vision; "
            f"station's own p50/p95 {run['latency_ms_p50']} / {run['latency_ms_p95']} ms"
            + (f"; touchdown {100 * truth['final_error_m']:.1f} cm, yaw {truth['yaw_error_deg']:.1f}°" if truth else "")
        )
    return "\n".join(lines) + "\n"
