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

With `live=True` (`autoland bench latency --live`) every flight is flown twice, alike (same seed),
once as above and once with the live view on: the station feeds a FoxgloveFeed as it would a
recorder, the feed's thread converts and hands every message to a LiveServer, and a viewer in a
process of its own (autoland.bench.live_client, as Foxglove would be) is subscribed to every channel
before the takeoff. The two are reported side by side.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np

from autoland.ardrone.link import ArDroneLink
from autoland.record.foxglove_channels import FoxgloveChannels
from autoland.record.foxglove_feed import FoxgloveFeed
from autoland.sim.server import SimDroneServer
from autoland.sim.world import SimWorld
from autoland.station.live import LiveServer, flight_view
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


class _LiveViewer:
    """A LiveServer on a free loopback port, the FoxgloveFeed that fills it, and a viewer process
    subscribed to every channel (started, and connected, before the flight)."""

    def __init__(self, config: AutolandConfig, *, connect_timeout_s: float = 20.0) -> None:
        self.server = LiveServer("127.0.0.1", 0, message_backlog=config.record.foxglove_live_backlog)
        self.feed = FoxgloveFeed(FoxgloveChannels(flight_view(config)), [self.server.publish],
                                 queue_max_messages=config.record.queue_max_messages,
                                 derived_sinks=[self.server.publish])
        self.viewer = subprocess.Popen([sys.executable, "-m", "autoland.bench.live_client", self.server.url],
                                       stdout=subprocess.PIPE, text=True)
        assert self.viewer.stdout is not None
        line = self.viewer.stdout.readline()  # {"event": "subscribed", ...} once its subscriptions are sent
        if not line:
            self.close()
            raise RuntimeError("the live viewer did not connect")
        deadline = time.monotonic() + connect_timeout_s
        while self.server.subscribed_topics() != self.server.topics:
            if time.monotonic() > deadline:
                self.close()
                raise RuntimeError("the live viewer did not subscribe")
            time.sleep(0.01)

    def close(self) -> dict:
        """Stop; what the viewer received and what the feed and the server counted."""
        feed = self.feed.close()
        self.server.close()  # the viewer sees the connection end and reports
        try:
            out, _ = self.viewer.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.viewer.kill()
            out, _ = self.viewer.communicate()
        report: dict = next((json.loads(line) for line in out.splitlines() if '"done"' in line), {})
        topics = report.get("topics", {})
        return {"viewer_messages": sum(t["messages"] for t in topics.values()),
                "viewer_bytes": sum(t["bytes"] for t in topics.values()),
                "viewer_subprotocol": report.get("subprotocol"),
                "feed_messages": feed.messages, "feed_dropped": feed.dropped,
                "feed_busy_s": round(feed.busy_s, 3), "server_dropped": self.server.dropped}


def fly_once(config: AutolandConfig, *, strategy: str | None, seed: int, max_s: float | None = None,
             dry_run_s: float | None = None, live: bool = False) -> FlightLatency:
    """One real-time flight of the station against a SimDroneServer on loopback ephemeral ports
    (`dry_run_s`: the station's dry run instead, everything but the takeoff, for this long; `live`:
    with the live view on and a viewer subscribed to every channel)."""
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
            viewer = _LiveViewer(config) if live else None
            station = RealtimeStation(config, link, strategy=strategy, dry_run=dry_run_s is not None,
                                      recorder=None if viewer is None else viewer.feed)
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
            try:
                result = station.run(max_s=max_s, dry_run_s=dry_run_s)
            finally:
                live_stats = viewer.close() if viewer is not None else {}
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
    return FlightLatency(totals, parts, result.summary, result.frames_dropped, truth, live_stats)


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


def _flight_record(flight: FlightLatency, seed: int) -> dict:
    summary = flight.summary
    return {"seed": seed, "landed": summary["landed"], "on_marker": summary["on_marker"],
            "duration_s": summary["duration_s"], "frames_processed": summary["frames_processed"],
            "vision_hz": summary["vision_hz"], "latency_ms_p50": summary["latency_ms_p50"],
            "latency_ms_p95": summary["latency_ms_p95"], "frames_dropped": flight.frames_dropped,
            "sim_truth": flight.sim_truth, **({"live": flight.extra} if flight.extra else {})}


def _aggregate(flights: list[FlightLatency]) -> dict:
    totals: list[float] = []
    parts: dict[str, list[float]] = {name: [] for name in PARTS}
    for flight in flights:
        totals.extend(flight.totals_s)
        for name in PARTS:
            parts[name].extend(flight.parts_s[name])
    # What the same frames would see without the wait for the step (the processing alone).
    event_driven = [
        a + b + c for a, b, c in zip(parts["decode_handoff"], parts["vision"], parts["step_send"], strict=True)
    ]
    return {"latency": _ms_stats(totals), "parts": {name: _ms_stats(values) for name, values in parts.items()},
            "event_driven_bound": _ms_stats(event_driven)}


def run_latency_bench(config: AutolandConfig, *, flights: int = 1, strategy: str | None = None, seed: int = 0,
                      dry_run_s: float | None = None, live: bool = False,
                      progress: Callable[[str], None] = lambda message: None) -> dict:
    """`flights` real-time flights; with `live`, each flown again with a live viewer connected (the
    two alternate, which one first changing every flight, so a drift of the machine's load shows in
    both alike)."""
    plain: list[FlightLatency] = []
    viewed: list[FlightLatency] = []
    runs: list[dict] = []
    live_runs: list[dict] = []
    start = time.perf_counter()
    for i in range(flights):
        order = ([False, True] if i % 2 == 0 else [True, False]) if live else [False]
        for with_live in order:
            what = "with a live viewer" if with_live else "real time"
            progress(f"bench latency: flight {i + 1}/{flights} ({what}, simulated drone on loopback)")
            flight = fly_once(config, strategy=strategy, seed=seed + i, dry_run_s=dry_run_s, live=with_live)
            (viewed if with_live else plain).append(flight)
            (live_runs if with_live else runs).append(_flight_record(flight, seed + i))
    result = {
        "flights": runs,
        "strategy": strategy or config.control.strategy,
        "dry_run_s": dry_run_s,
        "control_period_s": config.station.control_period_s,
        "control_trigger": config.station.control_trigger,
        "at_interval_s": config.link.at_interval_s,
        **_aggregate(plain),
    }
    if live:
        result["live"] = {"flights": live_runs, **_aggregate(viewed)}
    result["wall_s"] = round(time.perf_counter() - start, 1)
    return result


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
    if "live" in result:
        lines += ["", *_live_table(result)]
    for run in result["flights"] + result.get("live", {}).get("flights", []):
        truth = run["sim_truth"] or {}
        lines.append(
            f"- seed {run['seed']}: landed {run['landed']}, on marker {run['on_marker']}, "
            f"{run['frames_processed']} frames at {run['vision_hz']} Hz, {run['frames_dropped']} dropped by vision; "
            f"station's own p50/p95 {run['latency_ms_p50']} / {run['latency_ms_p95']} ms"
            + (f"; touchdown {100 * truth['final_error_m']:.1f} cm, yaw {truth['yaw_error_deg']:.1f}°" if truth else "")
            + (_live_note(run["live"]) if "live" in run else "")
        )
    return "\n".join(lines) + "\n"


def _live_note(stats: dict) -> str:
    return (f"; live viewer got {stats['viewer_messages']} messages ({stats['viewer_bytes'] / 1e6:.1f} MB, "
            f"{stats['viewer_subprotocol']}), feed busy {stats['feed_busy_s']:.2f} s, "
            f"{stats['feed_dropped']} dropped by the feed, {stats['server_dropped']} by the server")


def _live_table(result: dict) -> list[str]:
    """Without and with a live viewer, side by side (the same seeds, flown in the same run)."""
    live = result["live"]
    lines = [f"Without and with a live viewer subscribed to every channel ({len(result['flights'])} + "
             f"{len(live['flights'])} flights, {result['latency']['n']} + {live['latency']['n']} frames):", "",
             "| | p50 without | p50 with viewer | p95 without | p95 with viewer |", "|---|---|---|---|---|"]

    def cell(stats: dict, key: str) -> str:
        return "–" if stats[key] is None else f"{stats[key]:.2f} ms"

    def row(name: str, without: dict, with_viewer: dict) -> str:
        return (f"| {name} | {cell(without, 'p50_ms')} | {cell(with_viewer, 'p50_ms')} | {cell(without, 'p95_ms')} | "
                f"{cell(with_viewer, 'p95_ms')} |")

    lines.append(row("**arrival → datagram sent**", result["latency"], live["latency"]))
    labels = {"decode_handoff": "arrival → vision starts", "vision": "vision (detect + pose)",
              "wait_tick": "vision done → control step", "step_send": "control step + send"}
    for name in PARTS:
        lines.append(row(labels[name], result["parts"][name], live["parts"][name]))
    p95, p95_live = result["latency"]["p95_ms"], live["latency"]["p95_ms"]
    if p95 is not None and p95_live is not None:
        lines += ["", f"p95 with the viewer minus without: {p95_live - p95:+.2f} ms."]
    return lines
