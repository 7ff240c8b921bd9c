"""`autoland bench pipeline`: where the per-frame time goes, one thread, over a synthetic stream.

The stream: a simulated AR.Drone (SimWorld, airborne over the marker) flown by a scripted pilot
(wandering a few cm around the marker, turning, descending from 1.3 m to 0.5 m); its camera frames
come from the simulator's renderer, are encoded by the real libx264 encoder (gop 15, as the
server streams) and framed in PaVE, then cut into TCP-sized reads. Its navdata reports go through
the navdata codec into NavSamples. All of this is made before the clock starts.

Timed per frame, exactly the objects the station uses:
  PaVE split (PaveSplitter.feed) -> H.264 decode (H264Decoder.decode) -> gray (its Y plane, timed
  inside decode) -> detect (MarkerDetector.detect, timed inside VisionPipeline.process) -> pose
  (the rest of VisionPipeline.process) -> estimator update (Autopilot.on_navdata / on_frame, which
  feed the LandingEstimator) -> controller step (Autopilot.step, the estimator's estimate included).

The floor is a bare pass over the same access units: a fresh H264Decoder and MarkerDetector, no
PaVE, no pose, no estimator, no controller. The whole pipeline's time comes from a pass timed like
the floor (one clock read before and after each frame); the stage split from a third pass with a
timer around each stage (those timers cost ~0.03 ms per frame, so that pass's totals are reported
beside). Passes alternate (floor, timed whole, untimed whole, floor ...) and each frame keeps its
fastest round, so another process's burst on a shared core is not counted.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import cv2
import numpy as np

from autoland.ardrone import h264
from autoland.ardrone.h264 import H264Decoder, H264Encoder
from autoland.ardrone.navdata import DemoOption, demo_navdata_bytes, parse_navdata
from autoland.ardrone.pave import FRAME_TYPE_IDR, FRAME_TYPE_P, PaveSplitter, encode_pave
from autoland.ardrone.states import DroneState
from autoland.control.autopilot import Autopilot
from autoland.control.commands import pilot_command
from autoland.sim.server_video import macroblock_ceil
from autoland.sim.world import SimWorld
from autoland.station.inputs import nav_sample_from_navdata
from autoland.vision.detector import MarkerDetector
from autoland.vision.pipeline import VisionPipeline

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

STAGES = ("pave", "decode", "gray", "detect", "pose", "estimator", "controller")
SIZES = ((320, 240), (640, 360))
_TCP_READ_BYTES = 1448  # one Ethernet/Wi-Fi segment of payload: the link sees frames in such pieces


@dataclass
class SyntheticStream:
    width: int
    height: int
    reads: list[list[bytes]]  # per frame, the PaVE bytes as successive TCP reads
    access_units: list[bytes]  # per frame, the H.264 access unit (for the floor pass)
    navdata: list[list]  # per frame, the NavSamples received since the previous frame
    t_s: list[float]  # per frame, arrival time (stream clock)
    video_delay_s: float


def camera_params_at(camera_params, width: int, height: int):
    """The same sensor delivered at another size (the formula of CameraModel.scaled_to)."""
    sx, sy = width / camera_params.width_px, height / camera_params.height_px
    return dataclasses.replace(
        camera_params, width_px=width, height_px=height, fx_px=camera_params.fx_px * sx, fy_px=camera_params.fy_px * sy,
        cx_px=(camera_params.cx_px + 0.5) * sx - 0.5, cy_px=(camera_params.cy_px + 0.5) * sy - 0.5,
    )


def _script(t: float, truth, duration_s: float):
    """PCMD of the scripted flight: wander a few cm around the marker while turning slowly and
    descending from 1.3 m to 0.5 m over the stream (a PD on the world's truth: the script is
    the stream's pilot, not the system under test)."""
    target = np.array([0.08 * math.sin(0.5 * t), 0.06 * math.sin(0.37 * t)])
    position, velocity = truth.position_g_m, truth.velocity_g_m_s
    demand = 0.6 * (target - position[:2]) - 0.8 * velocity[:2]
    height = 1.3 - 0.8 * min(1.0, t / duration_s)
    climb = 1.5 * (height - position[2]) - 0.5 * velocity[2]
    return pilot_command(
        np.clip(demand, -0.3, 0.3), float(np.clip(climb, -0.5, 0.5)), 0.1 * math.sin(0.3 * t), truth.yaw_rad
    )


def make_stream(config: AutolandConfig, width: int, height: int, frames: int, seed: int = 0) -> SyntheticStream:
    sim = config.sim
    scenario = dataclasses.replace(sim.scenario, start_position_g_m=(0.12, -0.08, 1.3), start_yaw_rad=0.6,
                                   reported_yaw_at_start_rad=0.0)
    render = dataclasses.replace(sim.render, detail="stream" if width < config.camera.width_px else sim.render.detail)
    world_config = dataclasses.replace(config, camera=camera_params_at(config.camera, width, height),
                                       sim=dataclasses.replace(sim, scenario=scenario, render=render))
    world = SimWorld(world_config, seed=seed, scenario=scenario)
    fps = config.server.video_fps
    encoder = H264Encoder(width, height, fps=int(round(fps)), gop=config.server.video_gop)
    frame_period, nav_period, step = 1.0 / fps, 1.0 / config.server.navdata_demo_hz, 0.005
    navdata_delay = config.estimator.navdata_delay_s
    stream = SyntheticStream(width, height, [], [], [], [], config.estimator.video_delay_s)
    next_frame = next_nav = next_pcmd = 0.0
    pending_nav: list = []
    sequence = number = 0
    while len(stream.reads) < frames:
        t = world.t_s
        if t + 1e-9 >= next_pcmd:
            world.pcmd(_script(t, world.truth, frames / fps))
            next_pcmd += 0.03
        if t + 1e-9 >= next_nav:
            report = world.navdata_report()
            sequence += 1
            state = int(report.state_word) | int(DroneState.NAVDATA_DEMO)
            data = demo_navdata_bytes(state, sequence, DemoOption.from_si(**report.demo_kwargs()))
            sample = nav_sample_from_navdata(parse_navdata(data), t, navdata_delay)
            if sample is not None:
                pending_nav.append(sample)
            next_nav += nav_period
        if t + 1e-9 >= next_frame:
            frame = world.bottom_frame()
            for payload, is_idr in encoder.encode(frame.gray):
                number += 1
                data = encode_pave(
                    payload=payload, encoded_width=macroblock_ceil(width), encoded_height=macroblock_ceil(height),
                    display_width=width, display_height=height, frame_number=number,
                    timestamp_ms=int(frame.t_capture_s * 1000.0) & 0xFFFFFFFF,
                    frame_type=FRAME_TYPE_IDR if is_idr else FRAME_TYPE_P, stream_id=1,
                )
                stream.reads.append([data[i:i + _TCP_READ_BYTES] for i in range(0, len(data), _TCP_READ_BYTES)])
                stream.access_units.append(payload)
                stream.navdata.append(pending_nav)
                stream.t_s.append(t)
                pending_nav = []
            next_frame += frame_period
        world.step(min(next_frame, next_nav, next_pcmd, t + step) - t)
    return stream


@contextmanager
def _timed_y_plane(sink: list, clock):
    """Time the decoder's gray extraction (its Y plane view) inside H264Decoder.decode."""
    original = h264._y_plane

    def timed(frame):
        start = clock()
        image = original(frame)
        sink.append(clock() - start)
        return image

    h264._y_plane = timed
    try:
        yield
    finally:
        h264._y_plane = original


class _TimedDetector:
    """The pipeline's own detector, its detect() timed (so pose = process() minus detect)."""

    def __init__(self, detector, sink: list, clock):
        self._detector, self._sink, self._clock = detector, sink, clock

    def __getattr__(self, name):
        return getattr(self._detector, name)

    def detect(self, gray):
        start = self._clock()
        found = self._detector.detect(gray)
        self._sink.append(self._clock() - start)
        return found


def run_whole(
    config, stream: SyntheticStream, clock=time.thread_time_ns
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(per-frame total ns (frames,), per-stage ns (frames, stages), per-frame wall ns, fixes)."""
    splitter = PaveSplitter(max_payload_bytes=config.link.video_max_payload_bytes)
    decoder = H264Decoder()
    vision = VisionPipeline(config)
    detect_ns: list[int] = []
    gray_ns: list[int] = []
    # A timing wrapper with the detector's interface (it delegates everything else).
    vision.detector = cast(MarkerDetector, _TimedDetector(vision.detector, detect_ns, clock))
    autopilot = Autopilot(config)
    n = len(stream.reads)
    totals = np.zeros(n, dtype=np.int64)
    stages = np.zeros((n, len(STAGES)), dtype=np.int64)
    walls = np.zeros(n, dtype=np.int64)
    fixes = 0
    wall_clock = time.perf_counter_ns
    last_sample = None
    with _timed_y_plane(gray_ns, clock):
        for i in range(n):
            reads, navdata, t = stream.reads[i], stream.navdata[i], stream.t_s[i]
            detect_ns.clear()
            gray_ns.clear()
            w0 = wall_clock()
            t0 = clock()
            pave_frames = []
            for chunk in reads:
                pave_frames.extend(splitter.feed(chunk))
            t1 = clock()
            images = []
            for frame in pave_frames:
                images.extend(decoder.decode(frame.payload))
            t2 = clock()
            fix = None
            t_capture = t - stream.video_delay_s
            if images:
                hint = None if last_sample is None else (last_sample.roll_rad, last_sample.pitch_rad)
                fix = vision.process(images[-1], t_capture, hint)
            t3 = clock()
            for sample in navdata:
                autopilot.on_navdata(sample)
                last_sample = sample
            if images:
                autopilot.on_frame(t_capture, fix)
            t4 = clock()
            autopilot.step(t)
            t5 = clock()
            walls[i] = wall_clock() - w0
            fixes += fix is not None
            gray = sum(gray_ns)
            detect = sum(detect_ns)
            totals[i] = t5 - t0
            stages[i] = (t1 - t0, t2 - t1 - gray, gray, detect, t3 - t2 - detect, t4 - t3, t5 - t4)
    return totals, stages, walls, fixes


def run_whole_untimed(
    config, stream: SyntheticStream, clock=time.thread_time_ns, outputs: list | None = None
) -> np.ndarray:
    """Per-frame ns of run_whole's pipeline with only the per-frame clock, as the floor is timed.

    run_whole's stage timers (eight more CPU-clock reads per frame, each a system call, and the
    wrappers around the detector and the Y plane) cost the whole pass ~0.03 ms per frame that
    neither the floor pass nor the station pays; this pass gives the totals, run_whole the
    split. The same objects and calls as run_whole, in the same order (`outputs`, if given,
    collects every ControlOutput, outside the timed part)."""
    splitter = PaveSplitter(max_payload_bytes=config.link.video_max_payload_bytes)
    decoder = H264Decoder()
    vision = VisionPipeline(config)
    autopilot = Autopilot(config)
    n = len(stream.reads)
    totals = np.zeros(n, dtype=np.int64)
    last_sample = None
    for i in range(n):
        reads, navdata, t = stream.reads[i], stream.navdata[i], stream.t_s[i]
        t0 = clock()
        pave_frames = []
        for chunk in reads:
            pave_frames.extend(splitter.feed(chunk))
        images = []
        for frame in pave_frames:
            images.extend(decoder.decode(frame.payload))
        fix = None
        t_capture = t - stream.video_delay_s
        if images:
            hint = None if last_sample is None else (last_sample.roll_rad, last_sample.pitch_rad)
            fix = vision.process(images[-1], t_capture, hint)
        for sample in navdata:
            autopilot.on_navdata(sample)
            last_sample = sample
        if images:
            autopilot.on_frame(t_capture, fix)
        output = autopilot.step(t)
        totals[i] = clock() - t0
        if outputs is not None:
            outputs.append(output)
    return totals


def run_floor(config: AutolandConfig, stream: SyntheticStream, clock=time.thread_time_ns) -> np.ndarray:
    """Per-frame ns of the bare floor: H.264 decode + marker detection, nothing else."""
    decoder = H264Decoder()
    detector = MarkerDetector(config.marker, config.vision)
    out = np.zeros(len(stream.access_units), dtype=np.int64)
    for i, unit in enumerate(stream.access_units):
        t0 = clock()
        for image in decoder.decode(unit):
            detector.detect(image)
        out[i] = clock() - t0
    return out


def _ms(ns) -> float:
    return float(ns) / 1e6


def bench_size(
    config, width: int, height: int, frames: int, rounds: int, seed: int, progress: Callable[[str], None]
) -> dict:
    """One stream size: per-frame CPU time of this thread (time.thread_time_ns: what the frame
    costs one core, however busy the machine), each frame's fastest round; wall time beside it."""
    progress(f"bench pipeline: {width}x{height}: making {frames} frames (render + libx264)")
    stream = make_stream(config, width, height, frames, seed)
    best_total: np.ndarray | None = None
    best_stages = best_floor = best_wall = best_untimed = np.zeros(0)
    fixes = 0
    for r in range(rounds):
        progress(f"bench pipeline: {width}x{height}: round {r + 1}/{rounds}")
        floor = run_floor(config, stream)
        totals, stages, walls, fixes = run_whole(config, stream)
        untimed = run_whole_untimed(config, stream)
        if best_total is None:
            best_total, best_stages, best_floor, best_wall, best_untimed = totals, stages, floor, walls, untimed
            continue
        faster = totals < best_total
        best_total = np.where(faster, totals, best_total)
        best_stages = np.where(faster[:, None], stages, best_stages)
        best_floor = np.minimum(best_floor, floor)
        best_wall = np.minimum(best_wall, walls)
        best_untimed = np.minimum(best_untimed, untimed)
    assert best_total is not None, "rounds >= 1"
    # The whole pipeline's time is the untimed pass's (timed like the floor); the stage split is
    # the timed pass's, its totals reported beside as timed_whole_*.
    whole_ms, floor_ms, wall_ms, timed_ms = best_untimed / 1e6, best_floor / 1e6, best_wall / 1e6, best_total / 1e6
    stage_sum = best_stages.sum(axis=0)
    k = {name: i for i, name in enumerate(STAGES)}
    in_run_floor = (best_stages[:, k["decode"]] + best_stages[:, k["gray"]] + best_stages[:, k["detect"]]) / 1e6

    def r4(v):
        return round(float(v), 4)

    return {
        "width": width,
        "height": height,
        "frames": len(stream.reads),
        "rounds": rounds,
        "fixes": fixes,
        "stream_bytes": int(sum(len(u) for u in stream.access_units)),
        "whole_ms_median": r4(np.median(whole_ms)),
        "whole_ms_p95": r4(np.percentile(whole_ms, 95)),
        "whole_ms_mean": r4(whole_ms.mean()),
        "fps": round(1000.0 / float(whole_ms.mean()), 1),
        "floor_ms_median": r4(np.median(floor_ms)),
        "floor_ms_p95": r4(np.percentile(floor_ms, 95)),
        "floor_ms_mean": r4(floor_ms.mean()),
        "floor_fps": round(1000.0 / float(floor_ms.mean()), 1),
        "ratio_median": round(float(np.median(whole_ms) / np.median(floor_ms)), 3),
        "ratio_mean": round(float(whole_ms.mean() / floor_ms.mean()), 3),
        # The stage-timed pass's own totals (its timers included) and their ratio to the floor.
        "timed_whole_ms_median": r4(np.median(timed_ms)),
        "timed_whole_ms_mean": r4(timed_ms.mean()),
        "timed_ratio_median": round(float(np.median(timed_ms) / np.median(floor_ms)), 3),
        # The floor's stages counted inside the whole pass (decode + gray + detect).
        "in_run_floor_ms_median": r4(np.median(in_run_floor)),
        "wall_ms_median": r4(np.median(wall_ms)),
        "wall_ms_p95": r4(np.percentile(wall_ms, 95)),
        "wall_fps": round(1000.0 / float(wall_ms.mean()), 1),
        "stage_ms_median": {name: r4(np.median(best_stages[:, i]) / 1e6) for name, i in k.items()},
        "stage_ms_mean": {name: r4(best_stages[:, i].mean() / 1e6) for name, i in k.items()},
        "stage_share": {name: r4(stage_sum[i] / best_total.sum()) for name, i in k.items()},
    }


def run_pipeline_bench(config: AutolandConfig, sizes=SIZES, frames: int = 300, rounds: int = 3, seed: int = 0,
                       progress: Callable[[str], None] = lambda message: None) -> dict:
    cv2.setNumThreads(1)
    results = [bench_size(config, w, h, frames, rounds, seed, progress) for w, h in sizes]
    return {"sizes": results, "frames": frames, "rounds": rounds, "seed": seed, "opencv_threads": cv2.getNumThreads()}


def markdown_report(result: dict) -> str:
    lines = [
        "| stream | frames (fixes) | whole median | whole p95 | fps | floor median (decode+detect) | floor fps "
        "| whole / floor | wall median, fps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["sizes"]:
        lines.append(
            f"| {r['width']}×{r['height']} | {r['frames']} ({r['fixes']}) | {r['whole_ms_median']:.2f} ms | "
            f"{r['whole_ms_p95']:.2f} ms | {r['fps']:.0f} | {r['floor_ms_median']:.2f} ms | {r['floor_fps']:.0f} | "
            f"×{r['ratio_median']:.2f} (mean ×{r['ratio_mean']:.2f}) | {r['wall_ms_median']:.2f} ms, "
            f"{r['wall_fps']:.0f} |"
        )
    lines += [
        "",
        "| stage | " + " | ".join(f"{r['width']}×{r['height']} median / mean, share" for r in result["sizes"]) + " |",
        "|---|" + "---|" * len(result["sizes"]),
    ]
    for name in STAGES:
        cells = [
            f"{r['stage_ms_median'][name]:.3f} / {r['stage_ms_mean'][name]:.3f} ms, "
            f"{100 * r['stage_share'][name]:.1f} %"
            for r in result["sizes"]
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        f"CPU time of the one benchmark thread (OpenCV threads: {result['opencv_threads']}), each frame's fastest "
        f"of {result['rounds']} rounds; fps = 1 / mean frame time. The whole pipeline is timed per frame only, as "
        f"the floor is; the stages come from a pass with a timer around each, whose totals are "
        + ", ".join(
            f"{r['timed_whole_ms_median']:.2f} ms median (×{r['timed_ratio_median']:.2f}) at {r['width']}×{r['height']}"
            for r in result["sizes"]
        )
        + "; shares are of that pass's total."
    )
    return "\n".join(lines) + "\n"
