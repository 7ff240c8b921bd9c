"""Recorder load measurement: the traffic of a real flight, at real rates, from real threads.

    python -m autoland.bench.recorder_load [--seconds 20] [--out FILE.mcap] [--no-foxglove]

Three producer threads play the link and the station: navdata at 200 Hz (a 500-byte datagram
on /raw/navdata_in plus its /navdata message), video at 30 fps (a PaVE+H.264 frame of ~6 KB,
cut into TCP reads of at most 1460 bytes, on /raw/video_in, plus a /marker message), and the
control loop at 33 Hz (/raw/at_out, /control, /estimate). It prints drops, queue depth, CPU
load of the writer and the cost of one call on the caller's side (docs/recording.md has the
figures). Payloads are fresh random bytes: they don't compress, the worst case for the writer.
The video frames are PaVE frames around one H.264 NAL unit each (an IDR with SPS and PPS every
30th), so that, as in `autoland fly`, a FoxgloveFeed turns them, the /marker, /estimate and
/transition messages into Foxglove's well-known channels in the same file (`--no-foxglove`: not).

`synthetic_flight()` writes the same channels with a plausible flight in them, at no real
time, for tests of the plot and export code.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from autoland.ardrone.pave import FRAME_TYPE_IDR, FRAME_TYPE_P, encode_pave
from autoland.params import load_config
from autoland.record.foxglove_channels import FoxgloveChannels
from autoland.record.foxglove_feed import FoxgloveFeed, RecorderFanout
from autoland.record.recorder import FlightRecorder
from autoland.station.live import flight_view

NAVDATA_HZ = 200.0
VIDEO_FPS = 30.0
CONTROL_HZ = 1 / 0.03
NAVDATA_BYTES = 500  # demo (148) + vision_detect (328) + header + checksum
VIDEO_FRAME_BYTES = 6000  # ~1.4 Mbit/s at 30 fps, the drone's 360p stream
TCP_READ_BYTES = 1460


def _pace(period_s: float, stop: threading.Event, body, calls: list) -> None:
    next_t = time.monotonic()
    while not stop.is_set():
        body(next_t, calls)
        next_t += period_s
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


_SPS_PPS = b"\x00\x00\x00\x01\x67" + bytes(12) + b"\x00\x00\x00\x01\x68" + bytes(4)


def _video_frame(number: int) -> bytes:
    """A PaVE frame of ~VIDEO_FRAME_BYTES: one NAL unit of fresh random bytes (an IDR every 30th)."""
    idr = number % 30 == 0
    nal = (b"\x00\x00\x00\x01\x65" if idr else b"\x00\x00\x00\x01\x41") + os.urandom(VIDEO_FRAME_BYTES)
    payload = (_SPS_PPS + nal) if idr else nal
    return encode_pave(payload=payload, frame_number=number, frame_type=FRAME_TYPE_IDR if idr else FRAME_TYPE_P)


def measure_load(path: str | Path, seconds: float = 20.0, *, foxglove: bool = True, **recorder_kwargs) -> dict:
    # Fresh OS random bytes for every message: nothing for zstd to find.
    at_payload = b"AT*REF=1,290718208\rAT*PCMD=2,1,0,-1110651699,0,0\r"
    call_costs: list[float] = []
    stop = threading.Event()
    frames = [0]

    with FlightRecorder(path, {"purpose": "load test"}, **recorder_kwargs) as file_recorder:
        feed = FoxgloveFeed(FoxgloveChannels(flight_view(load_config(None))), [file_recorder.foxglove]) \
            if foxglove else None
        recorder = RecorderFanout(file_recorder, feed)

        def timed(calls, fn, *args):
            started = time.perf_counter()
            fn(*args)
            calls.append(time.perf_counter() - started)

        def navdata(t, calls):
            timed(calls, recorder.raw, "navdata_in", t, os.urandom(NAVDATA_BYTES))
            timed(calls, recorder.derived, "navdata", t, {
                "t_recv_s": t, "t_capture_s": t - 0.04, "sequence": int(t * 200), "state_flags": 1,
                "ctrl_state_major": 3, "battery_pct": 80.0, "roll_rad": 0.01, "pitch_rad": -0.02,
                "yaw_rad": 0.1, "height_m": 1.3, "velocity_body_m_s": [0.1, 0.0, 0.0]})

        def video(t, calls):
            frame_payload = _video_frame(frames[0])
            for start in range(0, len(frame_payload), TCP_READ_BYTES):
                timed(calls, recorder.raw, "video_in", t, frame_payload[start : start + TCP_READ_BYTES])
            timed(calls, recorder.derived, "marker", t, {"t_capture_s": t - 0.1, "seen": True,
                  "frame_number": frames[0], "position_g_m": [0.1, 0.2, 1.3], "roll_rad": 0.01, "pitch_rad": 0.0,
                  "yaw_rad": 0.05, "center_px": [320.0, 180.0],
                  "corners_px": [[290.0, 150.0], [350.0, 150.0], [350.0, 210.0], [290.0, 210.0]]})
            frames[0] += 1

        def control(t, calls):
            timed(calls, recorder.raw, "at_out", t, at_payload)
            position = [0.5 * math.cos(0.3 * t), 0.5 * math.sin(0.3 * t), 1.3]  # a path that keeps growing
            timed(calls, recorder.derived, "estimate", t, {"t_s": t, "position_g_m": position,
                  "velocity_g_m_s": [0.0, 0.0, 0.0], "yaw_rad": 0.05, "covariance": [[0.01] * 6] * 6})
            timed(calls, recorder.derived, "control", t, {"t_s": t, "state": "approach", "action": "none",
                  "command": {"hover": False, "roll": 0.0, "pitch": -0.1, "gaz": 0.0, "yaw": 0.0}})

        per_thread: list[list[float]] = [[], [], []]
        threads = [
            threading.Thread(target=_pace, args=(1 / NAVDATA_HZ, stop, navdata, per_thread[0])),
            threading.Thread(target=_pace, args=(1 / VIDEO_FPS, stop, video, per_thread[1])),
            threading.Thread(target=_pace, args=(1 / CONTROL_HZ, stop, control, per_thread[2])),
        ]
        cpu0, wall0 = time.process_time(), time.monotonic()
        for thread in threads:
            thread.start()
        time.sleep(seconds)
        stop.set()
        for thread in threads:
            thread.join()
        wall = time.monotonic() - wall0
        feed_stats = feed.close() if feed is not None else None
        stats = file_recorder.close()
        cpu = time.process_time() - cpu0
    for calls in per_thread:
        call_costs.extend(calls)
    call_costs.sort()
    size = Path(path).stat().st_size
    return {
        "seconds": wall,
        "messages": stats.written,
        "messages_per_s": stats.written / wall,
        "raw_mb_per_s": stats.bytes_raw / wall / 1e6,
        "dropped": stats.dropped,
        "queue_high_water": stats.queue_high_water,
        "writer_busy_fraction": stats.writer_busy_s / wall,
        "process_cpu_fraction": cpu / wall,
        "caller_call_median_us": call_costs[len(call_costs) // 2] * 1e6,
        "caller_call_p99_us": call_costs[int(len(call_costs) * 0.99)] * 1e6,
        "caller_call_max_us": call_costs[-1] * 1e6,
        "file_mb": size / 1e6,
        "file_mb_per_min": size / 1e6 / wall * 60,
        "foxglove_messages": feed_stats.messages if feed_stats else 0,
        "foxglove_dropped": feed_stats.dropped if feed_stats else 0,
        "foxglove_busy_fraction": feed_stats.busy_s / wall if feed_stats else 0.0,
    }


def measure_throughput(path: str | Path, messages: int = 50000, **recorder_kwargs) -> dict:
    """How fast the writer drains: one producer, as fast as it can, video-sized messages mixed in."""
    payload_small, payload_big = bytes(500), random.Random(2).randbytes(TCP_READ_BYTES)
    recorder_kwargs.setdefault("queue_max_messages", messages + 10)
    recorder = FlightRecorder(path, {"purpose": "throughput"}, **recorder_kwargs)
    started = time.perf_counter()
    for i in range(messages):
        if i % 3 == 0:
            recorder.raw("video_in", i * 1e-3, payload_big)
        else:
            recorder.raw("navdata_in", i * 1e-3, payload_small)
    stats = recorder.close()
    elapsed = time.perf_counter() - started
    return {
        "messages": stats.written,
        "seconds": elapsed,
        "messages_per_s": stats.written / elapsed,
        "dropped": stats.dropped,
    }


def synthetic_flight(recorder: FlightRecorder, duration_s: float = 20.0, t0_s: float = 1000.0, seed: int = 0) -> dict:
    """A plausible flight on every channel, no real time involved: climb at the takeoff point 1 m
    from the marker, fly over it, yaw onto it, descend. Returns what was written, for tests."""
    rng = random.Random(seed)
    states = [(0.0, "takeoff"), (3.0, "climb"), (5.0, "search"), (9.0, "approach"), (13.0, "align"),
              (15.0, "descend"), (duration_s - 1.0, "landed")]
    for t, state in states:
        recorder.derived("transition", t0_s + t, {"t_s": t0_s + t, "state": state, "reason": f"synthetic {state}"})

    def truth(t: float) -> tuple[float, float, float, float]:
        f = min(max((t - 5.0) / 8.0, 0.0), 1.0)  # 5..13 s: move from (-1, 0.2) to (0, 0)
        x, y = -1.0 + f, 0.2 * (1 - f)
        z = min(t / 3.0, 1.0) * 1.3 if t < 15.0 else max(1.3 * (1 - (t - 15.0) / (duration_s - 16.0)), 0.0)
        yaw = 0.3 * (1 - min(max((t - 13.0) / 2.0, 0.0), 1.0))
        return x, y, z, yaw

    written = {"navdata": 0, "marker": 0, "estimate": 0, "control": 0}
    n = int(duration_s * NAVDATA_HZ)
    for i in range(n):
        t = i / NAVDATA_HZ
        x, y, z, yaw = truth(t)
        x2, y2, _, _ = truth(t + 0.01)
        vx, vy = (x2 - x) / 0.01, (y2 - y) / 0.01
        c, s = math.cos(yaw), math.sin(yaw)
        v_body = [c * vx + s * vy, -s * vx + c * vy, 0.0]
        recorder.raw("navdata_in", t0_s + t, rng.randbytes(60))
        recorder.derived("navdata", t0_s + t, {"t_recv_s": t0_s + t, "t_capture_s": t0_s + t - 0.04, "sequence": i,
                         "state_flags": 1, "ctrl_state_major": 3, "battery_pct": 80.0, "roll_rad": 0.0,
                         "pitch_rad": 0.0, "yaw_rad": yaw, "height_m": z, "velocity_body_m_s": v_body})
        written["navdata"] += 1
        if i % 7 == 0:
            seen = 8.0 < t < duration_s - 2.0 and not 11.0 < t < 11.8
            fix: dict[str, Any] = {"t_capture_s": t0_s + t, "seen": seen}
            if seen:
                fix.update(position_g_m=[x + rng.gauss(0, 0.01), y + rng.gauss(0, 0.01), z + rng.gauss(0, 0.01)],
                           yaw_rad=yaw + rng.gauss(0, 0.01))
            recorder.raw("video_in", t0_s + t, rng.randbytes(200))
            recorder.derived("marker", t0_s + t, fix)
            written["marker"] += 1
        if i % 6 == 0:
            recorder.derived(
                "estimate",
                t0_s + t,
                {
                    "t_s": t0_s + t,
                    "position_g_m": [x, y, z],
                    "velocity_g_m_s": [vx, vy, 0.0],
                    "yaw_rad": yaw,
                    "marker_visible": True,
                },
            )
            state = [s_ for t_, s_ in states if t_ <= t][-1]
            recorder.raw("at_out", t0_s + t, b"AT*PCMD=1,1,0,0,0,0\r")
            recorder.derived(
                "control",
                t0_s + t,
                {
                    "t_s": t0_s + t,
                    "state": state,
                    "action": "none",
                    "command": {"hover": False, "roll": -0.1 * vy, "pitch": -0.2 * vx, "gaz": 0.0, "yaw": 0.0},
                },
            )
            written["estimate"] += 1
            written["control"] += 1
    recorder.derived("summary", t0_s + duration_s, {"t_s": t0_s + duration_s, "outcome": "landed"})
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "autoland-recorder-load.mcap"))
    parser.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    parser.add_argument("--no-foxglove", action="store_true", help="without the Foxglove channels")
    args = parser.parse_args()
    result = measure_load(args.out, args.seconds, foxglove=not args.no_foxglove, compression=args.compression)
    for key, value in result.items():
        print(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")
    tp = measure_throughput(args.out + ".throughput", compression=args.compression)
    print(
        f"throughput: {tp['messages_per_s']:.0f} messages/s ({tp['messages']} in {tp['seconds']:.2f} s, dropped "
        f"{tp['dropped']})"
    )


if __name__ == "__main__":
    main()
