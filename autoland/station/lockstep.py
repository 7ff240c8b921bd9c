"""The Autopilot flown in lock-step with the simulated world: no threads, no sockets, simulated time.

The autopilot gets the same inputs as over the link, delayed as the world delays them:
- navdata: the world's report (already `navdata_delay_s` old) encoded by the real navdata codec,
  parsed back and converted by `station.inputs` exactly as the real-time station does, at the
  simulated server's rate (demo ~15 Hz, or full ~200 Hz when `link.navdata_demo` is false);
- video: `SimWorld.render_bottom()` at the camera rate (optionally through the real H.264 codec),
  then the VisionPipeline; its result reaches the autopilot after the configured vision latency.
  A frame that would show the floor alone (no texel of the marker sheet in it) is neither made nor
  looked at: it is counted and handed over as a frame without a fix, which is what the vision
  finds on it (the floor is never marker-like); the renderer's random draws are made all the same,
  so every result and every record is the one of rendering it (`skip_marker_free=False`);
- control: as the real-time station steps it (`station.control_trigger`): on every vision result
  and at the latest `station.control_period_s` after the previous step (`frame`), or every
  `control_period_s` (`period`); its command and action applied to the world at once (the world
  adds its own command delay).

Used by the trials, the tests and anyone tuning the controller without waiting in real time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from autoland.ardrone.h264 import H264Decoder, H264Encoder
from autoland.ardrone.navdata import DemoOption, demo_navdata_bytes, parse_navdata
from autoland.ardrone.states import DroneState
from autoland.control.outcome import Outcome
from autoland.record.messages import (
    control_message,
    identification_message,
    marker_message,
    navdata_message,
    summary_message,
    transition_message,
)
from autoland.station.core import StationCore, VisionResult
from autoland.station.summary import flight_summary
from autoland.types import FlightAction
from autoland.vision.pipeline import VisionPipeline

if TYPE_CHECKING:
    from autoland.sim.world import Touchdown


@dataclass
class TracePoint:
    t_s: float
    state: str
    position_g_m: tuple[float, float, float]  # truth
    yaw_rad: float  # truth
    command: tuple[bool, float, float, float, float]  # hover, roll, pitch, gaz, yaw


@dataclass
class LockstepResult:
    summary: dict  # the same fields as `autoland fly --summary-json`
    outcome: Outcome | None  # the autopilot's (None if the run hit the time limit first)
    touchdown: Touchdown | None  # the world's own scoring of where it touched down
    sim_time_s: float
    trace: list[TracePoint] = field(default_factory=list)

    @property
    def true_error_m(self) -> float | None:
        """Where the world says it touched down: camera centre (body origin + mounting offset) to marker."""
        if self.touchdown is None:
            return None
        return self.touchdown.distance_to_marker_m

    @property
    def true_yaw_error_deg(self) -> float | None:
        return None if self.touchdown is None else abs(math.degrees(self.touchdown.yaw_error_rad))


class LockstepRuntime:
    def __init__(
        self,
        config,
        world,
        autopilot,
        *,
        recorder=None,
        vision=None,
        frame_transform: Callable[[float, np.ndarray], np.ndarray] | None = None,
        navdata_gate: Callable[[float], bool] | None = None,
        trace: bool = False,
        flat_trim: bool = True,
        skip_marker_free: bool = True,
    ):
        self.config = config
        self.world = world
        self.autopilot = autopilot
        self.recorder = recorder
        station = config.station
        self.world_step_s = station.lockstep_world_step_s
        self.control_period_s = station.control_period_s
        self.step_on_frame = station.control_trigger == "frame"
        self.frame_stride = station.lockstep_frame_stride
        self.vision_latency_s = station.lockstep_vision_latency_s
        demo = config.link.navdata_demo
        self.navdata_period_s = 1.0 / (config.server.navdata_demo_hz if demo else config.server.navdata_full_hz)
        self.frame_period_s = 1.0 / config.server.video_fps
        self.core = StationCore(config, autopilot, vision if vision is not None else VisionPipeline(config))
        if recorder is not None:
            self.core.identification_listeners.append(
                lambda t_s, identification: recorder.derived("identification", t_s,
                                                             identification_message(t_s, identification)))
        self.frame_transform = frame_transform  # tests: hide the marker in the picture
        self.navdata_gate = navdata_gate  # tests: stop navdata
        self._codec = None
        if station.lockstep_h264:
            width, height = config.camera.width_px, config.camera.height_px
            encoder = H264Encoder(
                width, height, fps=int(round(config.server.video_fps)), gop=config.server.video_gop,
                bitrate_kbps=config.sim.render.video_bitrate_kbps,
            )
            self._codec = (encoder, H264Decoder())
        # Skipping marker-free frames needs the simulated world's renderer and the plain pipeline: a
        # frame through the H.264 codec changes its state, a test's transform or vision sees every frame.
        self.skip_marker_free = (
            skip_marker_free and self._codec is None and frame_transform is None
            and hasattr(world, "render_bottom_with_marker")
        )
        self.frames_skipped = 0  # marker-free frames neither rendered nor looked at
        self._trace_enabled = trace
        self.flat_trim = flat_trim
        self.trace: list[TracePoint] = []
        self._sequence = 0
        self._frames_seen = 0
        self._frame_times: deque[float] = deque(maxlen=64)
        self._vision_queue: deque[tuple[float, VisionResult]] = deque()  # (due, result)
        self._latencies: list[float] = []
        self._pending_arrivals: list[float] = []

    @property
    def vision(self) -> VisionPipeline:
        """The vision pipeline the core runs."""
        return self.core.vision

    @vision.setter
    def vision(self, vision: VisionPipeline) -> None:
        self.core.vision = vision

    # ------------------------------------------------------------------ inputs

    def _deliver_navdata(self, t_s: float) -> None:
        if self.navdata_gate is not None and not self.navdata_gate(t_s):
            return
        report = self.world.navdata_report()
        self._sequence += 1
        demo = DemoOption.from_si(**report.demo_kwargs())
        # The firmware's bits plus the link-layer ones the server adds once in demo mode.
        state = int(report.state_word) | int(DroneState.NAVDATA_DEMO)
        data = demo_navdata_bytes(state, self._sequence, demo)
        if self.recorder is not None:
            self.recorder.raw("navdata_in", t_s, data)
        sample = self.core.navdata_in(parse_navdata(data), t_s)
        if sample is None:
            return
        self.core.hand_over(samples=(sample,))
        if self.recorder is not None:
            self.recorder.derived("navdata", t_s, navdata_message(sample, t_recv_s=t_s, sequence=self._sequence))

    def _capture_frame(self, t_s: float) -> None:
        self._frames_seen += 1
        if (self._frames_seen - 1) % self.frame_stride:
            return
        if self.skip_marker_free and type(self.core.vision) is VisionPipeline:
            gray = self.world.render_bottom_with_marker()
            if gray is None:
                self._marker_free_frame(t_s)
                return
        else:
            gray = self.world.render_bottom()
        if self._codec is not None:
            encoder, decoder = self._codec
            decoded = []
            for payload, _ in encoder.encode(gray):
                decoded.extend(decoder.decode(payload))
            if not decoded:
                return  # the decoder waits for its first IDR, as the link's does
            gray = decoded[-1]
        if self.frame_transform is not None:
            gray = self.frame_transform(t_s, gray)
        result = self.core.process_frame(gray, t_s)  # the frame "arrives" as it is rendered
        self._vision_queue.append((t_s + self.vision_latency_s, result))

    def _marker_free_frame(self, t_s: float) -> None:
        """What `core.process_frame` gives a frame of the floor alone: counted, no fix."""
        camera = self.world.config.camera  # the world's camera makes the frames (the stream's size)
        self.core.vision.skip_marker_free(camera.width_px, camera.height_px)
        self.frames_skipped += 1
        result = VisionResult(self.core.capture_time(t_s), None, t_s)
        self._vision_queue.append((t_s + self.vision_latency_s, result))

    def _deliver_vision(self, t_s: float) -> bool:
        due = []
        while self._vision_queue and self._vision_queue[0][0] <= t_s + 1e-9:
            due.append(self._vision_queue.popleft()[1])
        self.core.hand_over(results=due)
        for result in due:
            self._frame_times.append(result.t_recv_s)
            self._pending_arrivals.append(result.t_recv_s)
            if self.recorder is not None:
                self.recorder.derived("marker", t_s, marker_message(result.t_capture_s, result.fix))
        return bool(due)

    # ------------------------------------------------------------------ loop

    def _apply(self, t_s: float, out) -> None:
        if out.action is not FlightAction.NONE:
            self.world.command(out.action)
        self.world.pcmd(out.command)
        # The frames this command was computed from: arrival -> command sent.
        self._latencies.extend(t_s - arrival for arrival in self._pending_arrivals)
        self._pending_arrivals.clear()
        if self.recorder is not None:
            self.recorder.derived("control", t_s, control_message(t_s, out, height_m=out.height_m, error_m=out.error_m,
                                                                  marker_seen=out.marker_seen))

    def vision_hz(self) -> float | None:
        times = self._frame_times
        if len(times) < 2 or times[-1] <= times[0]:
            return None
        return (len(times) - 1) / (times[-1] - times[0])

    def run(self, max_time_s: float | None = None) -> LockstepResult:
        phases = self.config.control.phases
        limit = max_time_s
        if limit is None:
            limit = phases.mission_timeout_s + self.config.station.run_margin_s + 20.0
        t0 = self.world.t_s
        if self.flat_trim and not self.world.truth.airborne:
            self.world.flat_trim()  # the preflight's AT*FTRIM, as the real-time station sends it
        next_nav = t0
        next_frame = t0
        next_control = t0
        transitions_seen = 0
        while not self.autopilot.finished and self.world.t_s - t0 < limit:
            t = self.world.t_s
            if t + 1e-9 >= next_nav:
                self._deliver_navdata(t)
                next_nav += self.navdata_period_s
            if t + 1e-9 >= next_frame:
                self._capture_frame(t)
                next_frame += self.frame_period_s
            vision_arrived = self._deliver_vision(t)
            if t + 1e-9 >= next_control or (vision_arrived and self.step_on_frame):
                out = self.core.step(t)
                self._apply(t, out)
                next_control = t + self.control_period_s if self.step_on_frame else next_control + self.control_period_s
                if self._trace_enabled:
                    truth = self.world.truth
                    c = out.command
                    x, y, z = map(float, truth.position_g_m)
                    self.trace.append(TracePoint(t, out.state, (x, y, z), float(truth.yaw_rad),
                                                 (c.hover, c.roll, c.pitch, c.gaz, c.yaw)))
                if self.recorder is not None:
                    for tr in self.autopilot.transitions[transitions_seen:]:
                        self.recorder.derived("transition", tr.t_s, transition_message(tr.t_s, tr.state, tr.reason))
                    transitions_seen = len(self.autopilot.transitions)
            step_to = min(next_nav, next_frame, next_control, t + self.world_step_s)
            if self._vision_queue:
                step_to = min(step_to, max(self._vision_queue[0][0], t + 1e-6))  # step at its hand-over
            self.world.step(max(1e-6, step_to - t))
        # Let the world finish a motor cut's fall so its touchdown is scored.
        settle_until = self.world.t_s + 1.0
        while getattr(self.world, "touchdown", None) is None and self.world.t_s < settle_until:
            self.world.step(self.world_step_s)
        summary = flight_summary(self.autopilot, t0_s=t0, vision_hz=self.vision_hz(), latencies_s=self._latencies)
        if self.recorder is not None:
            outcome = self.autopilot.outcome
            result = outcome.result if outcome else None
            self.recorder.derived("summary", self.world.t_s, summary_message(self.world.t_s, result, **summary))
        return LockstepResult(
            summary=summary,
            outcome=self.autopilot.outcome,
            touchdown=getattr(self.world, "touchdown", None),
            sim_time_s=self.world.t_s - t0,
            trace=self.trace,
        )
