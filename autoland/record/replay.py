"""Replay a recorded flight through the station's own code.

`ReplayDrone` has ArDroneLink's interface, backed by a recording: the recorded navdata datagrams
and video TCP bytes go through the same codecs (parse_navdata, PaveSplitter, H264Decoder) and
reach `on_navdata` / `on_frame` subscribers with their recorded receive times; its `clock` is the
recording's. Commands the station gives it (takeoff, land, set_pilot ...) are logged, never sent,
and `compare_commands()` holds them against the AT datagrams the original flight sent.

It runs at the recorded speed (`realtime=True`: `start()` plays the file on a thread, as a drone
would send it) or as fast as possible, driven by `advance_to(t)` so that the replay is exactly
reproducible. Unlike the link, it decodes every video frame (no "latest frame wins"): which frames
the original station processed is in the /marker channel, and `replay_recording` processes those.

`replay_recording(recording, config)` re-runs vision, estimation and the autopilot over the raw
channels (the same NavSample conversion, VisionPipeline and Autopilot the station uses, stepped at
the recorded control instants) and reports how the result differs from what was recorded.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from autoland.errors import AutolandError
from autoland.params import load_config
from autoland.record.reader import RecordedMessage, Recording
from autoland.record.schemas import raw_topic
from autoland.types import FlightAction, PilotCommand


class ReplayError(AutolandError, ValueError):
    """The recording cannot be replayed (nothing in it to replay); one line."""


@dataclass(frozen=True)
class ReceivedCommand:
    """What the station asked of the ReplayDrone, at replay time t_s."""

    t_s: float
    name: str  # takeoff land emergency reset_emergency pilot flat_trim set_config select_camera
    value: object = None  # the PilotCommand, (key, value), camera name; for actions the Navdata then


@dataclass
class ReplayCounters:
    navdata_datagrams: int = 0
    navdata_accepted: int = 0
    navdata_checksum_failures: int = 0
    navdata_malformed: int = 0
    navdata_stale: int = 0
    navdata_lost: int = 0  # sequence gaps between accepted packets
    video_bytes: int = 0
    video_chunks: int = 0
    pave_frames: int = 0
    frames_decoded: int = 0
    decode_errors: int = 0
    skipped_before_idr: int = 0
    pave_resyncs: int = 0
    pave_bytes_skipped: int = 0
    callback_errors: int = 0


@dataclass(frozen=True)
class ReplayFrame:
    """ArDroneLink.VideoFrame's fields, for subscribers that read them by name."""

    gray: np.ndarray
    t_recv_s: float
    t_decoded_s: float
    frame_number: int
    timestamp_ms: int
    is_idr: bool


class ReplayDrone:
    """ArDroneLink's interface over a recording (see the module docstring)."""

    def __init__(self, recording: Recording, *, params=None, realtime: bool = False, speed: float = 1.0, video: bool = True):
        from autoland.ardrone import navdata as _navdata_codec  # noqa: F401 - imported before playback:
        from autoland.ardrone.pave import PaveSplitter  # a first-call import would lag the clock

        if video:
            from autoland.ardrone import h264 as _h264  # noqa: F401
        if params is None:
            params = load_config(base=recording.config(), base_name=f"{recording.path} (recorded config)").link
        if speed <= 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.params = params
        self.recording = recording
        self.realtime = realtime
        self.speed = speed
        topics = {raw_topic("navdata_in")} | ({raw_topic("video_in")} if video else set())
        self._events: list[RecordedMessage] = sorted(
            (m for m in recording.messages if m.topic in topics), key=lambda m: m.t_s
        )
        at_topic = raw_topic("at_out")
        self._recorded_at = [m for m in recording.messages if m.topic == at_topic]
        self.start_t_s = self._events[0].t_s if self._events else 0.0
        self.end_t_s = self._events[-1].t_s if self._events else 0.0
        self._index = 0
        self._now = self.start_t_s
        self._splitter = PaveSplitter(max_payload_bytes=params.video_max_payload_bytes)
        self._decoder = None
        self._last_sequence = 0
        self._stale_streak = 0
        self._navdata_taps: tuple[Callable, ...] = ()
        self._frame_taps: tuple[Callable, ...] = ()
        self._raw_taps: tuple[Callable, ...] = ()
        self._latest_navdata = None
        self._latest_frame: ReplayFrame | None = None
        self.counters = ReplayCounters()
        self.commands: list[ReceivedCommand] = []
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wall_start: float | None = None
        self._started = False
        self._clock = self.clock  # where ArDroneLink keeps its clock: RealtimeStation reads it there

    # -- lifecycle ------------------------------------------------------------------------

    def __enter__(self) -> "ReplayDrone":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """At recorded speed: play the file on a thread, from now if someone listens to navdata,
        else from the first `on_navdata` subscription (a drone starts sending once a client
        wakes it). Fast: nothing to do; the caller drives it with advance_to()."""
        self._started = True
        if self.realtime and self._navdata_taps:
            self._begin_playing()

    def _begin_playing(self) -> None:
        with self._lock:
            if self._thread is not None:
                return
            self._wall_start = time.monotonic()
            self._thread = threading.Thread(target=self._play, name="replay-drone", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)

    def _play(self) -> None:
        while not self._stop.is_set() and not self.finished:
            self.advance_to(self._events[self._index].t_s)

    # -- the recording's clock ------------------------------------------------------------

    def clock(self) -> float:
        """Recorded time: the cursor (fast) or the wall clock mapped onto the recording (realtime)."""
        if self.realtime and self._wall_start is not None:
            return self.start_t_s + (time.monotonic() - self._wall_start) * self.speed
        with self._lock:
            return self._now

    @property
    def finished(self) -> bool:
        return self._index >= len(self._events)

    def advance_to(self, t_s: float) -> None:
        """Deliver every recorded event up to t_s (waiting for its time at recorded speed)."""
        while True:
            with self._lock:
                if self._index >= len(self._events) or self._events[self._index].t_s > t_s:
                    self._now = max(self._now, t_s)
                    return
                event = self._events[self._index]
                self._index += 1
            if self.realtime and self._wall_start is not None:
                delay = (event.t_s - self.start_t_s) / self.speed - (time.monotonic() - self._wall_start)
                if delay > 0 and self._stop.wait(delay):
                    return
            with self._lock:
                self._now = max(self._now, event.t_s)
            self._deliver(event)

    def _deliver(self, event: RecordedMessage) -> None:
        name = event.name
        for tap in self._raw_taps:
            try:
                tap(name, event.t_s, event.data)
            except Exception:  # noqa: BLE001 - a subscriber's bug must not stop the replay
                self.counters.callback_errors += 1
        if name == "navdata_in":
            self._navdata(event.data, event.t_s)
        else:
            self._video(event.data, event.t_s)

    # -- the link's receive path, synchronously -------------------------------------------

    def _navdata(self, data: bytes, t_s: float) -> None:
        from autoland.ardrone.navdata import BadChecksum, NavdataError, parse_navdata
        from autoland.ardrone.states import DroneState

        c = self.counters
        c.navdata_datagrams += 1
        try:
            navdata = parse_navdata(data)
        except BadChecksum:
            c.navdata_checksum_failures += 1
            return
        except NavdataError:
            c.navdata_malformed += 1
            return
        # The link's acceptance rules: newer sequence numbers only; COM_WATCHDOG restarts them.
        if navdata.state & DroneState.COM_WATCHDOG:
            self._last_sequence = 0
        if navdata.sequence <= self._last_sequence:
            self._stale_streak += 1
            if self._stale_streak < self.params.navdata_stale_restart_count:
                c.navdata_stale += 1
                return
        elif self._last_sequence > 0:
            c.navdata_lost += min(navdata.sequence - self._last_sequence - 1, 1000)
        self._stale_streak = 0
        self._last_sequence = navdata.sequence
        c.navdata_accepted += 1
        with self._cond:
            self._latest_navdata = (navdata, t_s)
            self._cond.notify_all()
        for callback in self._navdata_taps:
            try:
                callback(navdata, t_s)
            except Exception:  # noqa: BLE001
                c.callback_errors += 1

    def _video(self, chunk: bytes, t_s: float) -> None:
        from autoland.ardrone.h264 import H264Decoder

        c = self.counters
        c.video_chunks += 1
        c.video_bytes += len(chunk)
        frames = self._splitter.feed(chunk)
        c.pave_resyncs = self._splitter.resyncs
        c.pave_bytes_skipped = self._splitter.bytes_skipped
        for frame in frames:
            c.pave_frames += 1
            if not frame.payload:
                continue
            if self._decoder is None:
                self._decoder = H264Decoder()
            errors = self._decoder.errors
            images = self._decoder.decode(frame.payload)
            c.decode_errors += self._decoder.errors - errors
            c.skipped_before_idr = self._decoder.skipped_before_idr
            for gray in images:
                c.frames_decoded += 1
                video_frame = ReplayFrame(gray, t_s, t_s, int(frame.frame_number), int(frame.timestamp_ms), bool(frame.is_idr))
                with self._cond:
                    self._latest_frame = video_frame
                    self._cond.notify_all()
                for callback in self._frame_taps:
                    try:
                        callback(video_frame)
                    except Exception:  # noqa: BLE001
                        c.callback_errors += 1

    # -- ArDroneLink's interface ----------------------------------------------------------

    def on_navdata(self, callback) -> None:
        self._navdata_taps = self._navdata_taps + (callback,)
        if self.realtime and self._started:
            self._begin_playing()

    def on_frame(self, callback) -> None:
        self._frame_taps = self._frame_taps + (callback,)

    def add_raw_tap(self, callback) -> None:
        """Replayed "navdata_in" and "video_in" bytes; nothing is sent, so there is no "at_out"."""
        self._raw_taps = self._raw_taps + (callback,)

    def latest_navdata(self):
        with self._lock:
            return self._latest_navdata

    def latest_frame(self):
        with self._lock:
            return self._latest_frame

    def wait_frame(self, timeout_s: float, after_t_recv_s: float | None = None):
        from autoland.ardrone.link import LinkTimeout

        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                frame = self._latest_frame
                if frame is not None and (after_t_recv_s is None or frame.t_recv_s > after_t_recv_s):
                    return frame
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.finished and not self.realtime) or self._stop.is_set():
                    raise LinkTimeout(f"no video frame in the recording within {timeout_s} s")
                self._cond.wait(min(remaining, 0.05))

    @property
    def health(self):
        from dataclasses import fields

        from autoland.ardrone.link import LinkHealth

        c = self.counters
        known = {
            "navdata_packets": c.navdata_accepted,
            "navdata_lost": c.navdata_lost,
            "navdata_stale": c.navdata_stale,
            "navdata_checksum_failures": c.navdata_checksum_failures,
            "navdata_malformed": c.navdata_malformed,
            "video_bytes": c.video_bytes,
            "video_frames_received": c.pave_frames,
            "video_frames_decoded": c.frames_decoded,
            "video_decode_errors": c.decode_errors,
            "video_resyncs": c.pave_resyncs,
            "callback_errors": c.callback_errors,
            "video_connects": 1 if c.video_bytes else 0,
        }
        latest = self._latest_navdata
        values = {}
        for f in fields(LinkHealth):
            if f.name in known:
                values[f.name] = known[f.name]
            elif f.name == "navdata_age_s":
                values[f.name] = None if latest is None else self.clock() - latest[1]
            else:
                values[f.name] = None if "_s" in f.name or f.name.endswith("fps") else 0
        return LinkHealth(**values)

    def _log(self, name: str, value: object = None) -> None:
        self.commands.append(ReceivedCommand(self.clock(), name, value))

    def _latest_nav(self):
        latest = self._latest_navdata
        return None if latest is None else latest[0]

    def takeoff(self, timeout_s: float | None = None) -> None:
        self._log("takeoff", self._latest_nav())

    def land(self, timeout_s: float | None = None) -> None:
        self._log("land", self._latest_nav())

    def emergency(self, timeout_s: float | None = None) -> None:
        self._log("emergency", self._latest_nav())

    def reset_emergency(self, timeout_s: float | None = None) -> None:
        self._log("reset_emergency", self._latest_nav())

    def hover(self) -> None:
        self.set_pilot(PilotCommand.hovering())

    def move(self, roll: float, pitch: float, gaz: float, yaw: float) -> None:
        self.set_pilot(PilotCommand(hover=False, roll=roll, pitch=pitch, gaz=gaz, yaw=yaw))

    def set_pilot(self, command: PilotCommand) -> None:
        self._log("pilot", command)

    def flat_trim(self) -> None:
        self._log("flat_trim")

    def select_camera(self, camera: str) -> None:
        self._log("select_camera", camera)

    def set_config(self, key: str, value: object, timeout_s: float | None = None) -> float:
        self._log("set_config", (key, value))
        return 0.0

    # -- commands: received vs recorded ---------------------------------------------------

    def compare_commands(self) -> "CommandComparison":
        return compare_commands(self.commands, recorded_at_timeline(self._recorded_at))


# -- what the original flight sent ---------------------------------------------------------


@dataclass(frozen=True)
class AtState:
    """The control state an AT datagram left the drone with."""

    t_s: float
    takeoff: bool
    emergency: bool
    pilot: PilotCommand | None  # the datagram's PCMD, None if it had none
    others: tuple[str, ...]  # the other commands' names (CONFIG, CTRL, FTRIM, COMWDG ...)


def recorded_at_timeline(messages: list[RecordedMessage]) -> tuple[list[AtState], int]:
    """Every recorded AT datagram as the state it sent; plus how many could not be parsed."""
    from autoland.ardrone.at import REF_EMERGENCY_BIT, REF_TAKEOFF_BIT, AtError, parse_at_datagram, parsed_pcmd

    states, bad = [], 0
    takeoff = emergency = False
    for message in messages:
        try:
            commands = parse_at_datagram(message.data)
        except AtError:
            bad += 1
            continue
        pilot, others = None, []
        for command in commands:
            try:
                if command.name == "REF" and command.args and isinstance(command.args[0], int):
                    takeoff = bool(command.args[0] & REF_TAKEOFF_BIT)
                    emergency = bool(command.args[0] & REF_EMERGENCY_BIT)
                elif command.name in ("PCMD", "PCMD_MAG"):
                    pilot = parsed_pcmd(command)[1]
                else:
                    others.append(command.name)
            except AtError:
                bad += 1
        states.append(AtState(message.t_s, takeoff, emergency, pilot, tuple(others)))
    return states, bad


@dataclass
class CommandComparison:
    pilot_compared: int = 0
    pilot_unmatched: int = 0  # no recorded AT datagram near the replayed command
    hover_mismatches: int = 0
    max_value_diff: float = 0.0  # largest |replayed - recorded| of roll/pitch/gaz/yaw
    value_diffs: list[float] = field(default_factory=list, repr=False)  # one per PCMD compared (0 for hovers)
    replayed_actions: list[tuple[float, str]] = field(default_factory=list)
    recorded_actions: list[tuple[float, str]] = field(default_factory=list)  # REF bit edges
    recorded_datagrams: int = 0
    unparsable_datagrams: int = 0

    def fraction_within(self, tolerance: float) -> float:
        """Share of the compared PCMDs that agree (same hover flag, values within tolerance)."""
        if not self.value_diffs:
            return 1.0
        return sum(1 for d in self.value_diffs if d <= tolerance) / len(self.value_diffs)

    @property
    def actions_agree(self) -> bool:
        return [a for _, a in self.replayed_actions] == [a for _, a in self.recorded_actions]


def expected_ref_edges(received: list[ReceivedCommand]) -> list[tuple[float, str]]:
    """The REF bit edges ArDroneLink would have sent for these calls, by its own rules: takeoff
    raises bit 9 unless already airborne; land and emergency drop it; emergency pulses bit 8
    unless navdata already shows emergency, reset_emergency only if it does."""
    from autoland.ardrone.link import _is_airborne
    from autoland.ardrone.states import DroneState

    edges: list[tuple[float, str]] = []
    takeoff_bit = False
    for call in received:
        if call.name not in ("takeoff", "land", "emergency", "reset_emergency"):
            continue
        navdata = call.value
        in_emergency = navdata is not None and bool(navdata.state & DroneState.EMERGENCY)
        if call.name == "takeoff":
            if in_emergency or (navdata is not None and _is_airborne(navdata)):
                continue
            if not takeoff_bit:
                edges.append((call.t_s, "takeoff"))
                takeoff_bit = True
        elif call.name == "land":
            if takeoff_bit:
                edges.append((call.t_s, "land"))
                takeoff_bit = False
        elif call.name in ("emergency", "reset_emergency"):
            if in_emergency == (call.name == "emergency"):
                continue  # already where it was asked to be: the link sends nothing
            if takeoff_bit:
                edges.append((call.t_s, "land"))
                takeoff_bit = False
            edges.append((call.t_s, "emergency"))
    return edges


def compare_commands(received: list[ReceivedCommand], recorded: tuple[list[AtState], int]) -> CommandComparison:
    """Replayed calls against the recorded AT datagrams: each replayed PCMD against the PCMD the
    drone was last sent before the next replayed one (what it flew with in between), and the
    REF edges the calls imply against those recorded."""
    states, bad = recorded
    result = CommandComparison(recorded_datagrams=len(states), unparsable_datagrams=bad)
    takeoff = emergency = False
    for state in states:
        if state.takeoff != takeoff:
            result.recorded_actions.append((state.t_s, "takeoff" if state.takeoff else "land"))
            takeoff = state.takeoff
        if state.emergency and not emergency:
            result.recorded_actions.append((state.t_s, "emergency"))
        emergency = state.emergency
    result.replayed_actions = expected_ref_edges(received)
    with_pilot = [s for s in states if s.pilot is not None]
    times = [s.t_s for s in with_pilot]
    pilots = [c for c in received if c.name == "pilot"]
    for k, command in enumerate(pilots):
        until = pilots[k + 1].t_s if k + 1 < len(pilots) else command.t_s + 0.1
        first = bisect.bisect_left(times, command.t_s - 1e-6)
        last = bisect.bisect_left(times, until - 1e-6) - 1
        if last < first:
            result.pilot_unmatched += 1  # nothing sent in between (AT loss, or the end)
            continue
        sent, got = with_pilot[last].pilot, command.value
        result.pilot_compared += 1
        if sent.hover != got.hover:
            result.hover_mismatches += 1
            result.value_diffs.append(math.inf)
        elif not got.hover:
            diff = max(abs(a - b) for a, b in zip((sent.roll, sent.pitch, sent.gaz, sent.yaw), (got.roll, got.pitch, got.gaz, got.yaw)))
            result.max_value_diff = max(result.max_value_diff, diff)
            result.value_diffs.append(diff)
        else:
            result.value_diffs.append(0.0)
    return result


# -- the replay itself ---------------------------------------------------------------------


@dataclass
class TrackDiff:
    compared: int = 0
    max_m: float = 0.0
    rms_m: float = 0.0
    max_yaw_rad: float = 0.0

    def add_all(self, diffs: list[float], yaw_diffs: list[float]) -> None:
        self.compared = len(diffs)
        if diffs:
            self.max_m = float(max(diffs))
            self.rms_m = float(math.sqrt(sum(d * d for d in diffs) / len(diffs)))
        if yaw_diffs:
            self.max_yaw_rad = float(max(yaw_diffs))


@dataclass
class ReplayReport:
    path: str
    complete: bool
    problems: list[str]
    duration_s: float
    counters: ReplayCounters
    nav_samples: int = 0  # accepted datagrams with a demo report (bootstrap packets have none)
    frames_processed: int = 0
    fixes: int = 0
    recorded_frames: int = 0
    recorded_fixes: int = 0
    fix_diff: TrackDiff = field(default_factory=TrackDiff)
    estimate_diff: TrackDiff = field(default_factory=TrackDiff)
    height_diff: TrackDiff = field(default_factory=TrackDiff)  # /control height_m, when recorded
    control_steps: int = 0
    recorded_states: list[str] = field(default_factory=list)
    replayed_states: list[str] = field(default_factory=list)
    control_state_mismatches: int = 0  # steps whose state differs from the recorded step's (a transition a step early or late)
    commands: CommandComparison = field(default_factory=CommandComparison)
    replayed_estimates: list[tuple[float, np.ndarray]] = field(default_factory=list)
    replayed_fixes: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (t_capture, position)
    wall_s: float = 0.0
    outcome: str | None = None

    @property
    def same_states(self) -> bool:
        return self.recorded_states == self.replayed_states

    def lines(self) -> list[str]:
        c = self.counters
        state = "complete" if self.complete else "INCOMPLETE (cut short: replayed what could be read)"
        out = [f"{self.path}: {state}, {self.duration_s:.2f} s replayed in {self.wall_s:.2f} s"]
        out += [f"  problem: {p}" for p in self.problems]
        out.append(
            f"navdata: {c.navdata_datagrams} datagrams, {c.navdata_accepted} accepted, {c.navdata_checksum_failures} bad checksum, "
            f"{c.navdata_malformed} malformed, {c.navdata_stale} stale, {c.navdata_lost} lost in sequence; "
            f"{self.nav_samples} demo reports"
        )
        out.append(
            f"video: {c.video_bytes} bytes in {c.video_chunks} reads, {c.pave_frames} PaVE frames, {c.frames_decoded} decoded, "
            f"{c.decode_errors} decode errors, {c.skipped_before_idr} skipped before the first IDR, {c.pave_resyncs} resyncs"
        )
        out.append(
            f"vision: {self.frames_processed} frames processed (recorded {self.recorded_frames}), marker seen in "
            f"{self.fixes} (recorded {self.recorded_fixes})"
            + (f"; fixes differ by max {self.fix_diff.max_m * 100:.2f} cm, rms {self.fix_diff.rms_m * 100:.2f} cm over {self.fix_diff.compared}"
               if self.fix_diff.compared else "")
        )
        if self.estimate_diff.compared:
            d = self.estimate_diff
            out.append(f"estimate: {d.compared} compared, position differs by max {d.max_m * 100:.2f} cm, rms {d.rms_m * 100:.2f} cm; "
                       f"yaw by max {math.degrees(d.max_yaw_rad):.2f} deg")
        elif self.height_diff.compared:
            d = self.height_diff
            out.append(f"estimate: no /estimate recorded; control height differs by max {d.max_m * 100:.2f} cm, "
                       f"rms {d.rms_m * 100:.2f} cm over {d.compared} steps")
        else:
            out.append("estimate: nothing recorded to compare with")
        if self.recorded_states or self.replayed_states:
            verdict = "same state sequence" if self.same_states else "state sequence DIFFERS"
            steps = f" ({self.control_state_mismatches} of {self.control_steps} steps in another state)" if self.control_steps else ""
            out.append(f"states: {verdict}{steps}: recorded {' > '.join(self.recorded_states) or '-'}")
            if not self.same_states:
                out.append(f"        replayed {' > '.join(self.replayed_states) or '-'}")
        cc = self.commands
        if cc.recorded_datagrams:
            out.append(
                f"commands: {cc.pilot_compared} PCMDs compared with the {cc.recorded_datagrams} recorded AT datagrams, "
                f"{cc.fraction_within(0.01) * 100:.1f} % within 0.01, max difference {cc.max_value_diff:.4f}, "
                f"{cc.hover_mismatches} hover/move mismatches, {cc.pilot_unmatched} unmatched; "
                f"takeoff/land {'agree' if cc.actions_agree else 'DIFFER'} "
                f"(recorded {[a for _, a in cc.recorded_actions]}, replayed {[a for _, a in cc.replayed_actions]})"
            )
        if self.outcome:
            out.append(f"outcome: {self.outcome}")
        return out


def _position(value) -> np.ndarray | None:
    if not isinstance(value, list) or len(value) != 3 or any(v is None for v in value):
        return None
    return np.asarray(value, dtype=float)


def replay_recording(recording: Recording, config=None, *, realtime: bool = False, speed: float = 1.0,
                     drone_factory: Callable[..., ReplayDrone] | None = None) -> ReplayReport:
    """Re-run vision, estimation and the autopilot over `recording`'s raw channels with `config`
    (default: the recorded one) and compare with what was recorded."""
    from autoland.control.autopilot import Autopilot
    from autoland.frames import wrap_angle
    from autoland.station.inputs import nav_sample_from_navdata
    from autoland.vision.pipeline import VisionPipeline

    recorded_config = load_config(base=recording.config(), base_name=f"{recording.path} (recorded config)")
    if config is None:
        config = recorded_config
    if not recording.topic("navdata_in") and not recording.topic("video_in"):
        raise ReplayError(f"{recording.path}: no raw navdata or video to replay ({len(recording.messages)} messages in other channels)")

    drone = (drone_factory or ReplayDrone)(recording, params=config.link, realtime=False, speed=speed)
    autopilot = Autopilot(config)
    estimator = autopilot.estimator
    vision = VisionPipeline(config)
    navdata_delay_s = config.estimator.navdata_delay_s
    video_delay_s = config.estimator.video_delay_s

    # What the original station did, and when.
    recorded_markers = recording.values("marker")
    marker_at: dict[float, float] = {}  # frame key (recorded capture time) -> when the fix reached the autopilot
    recorded_fix: dict[float, np.ndarray] = {}
    for t_log, v in recorded_markers:
        if isinstance(v.get("t_capture_s"), (int, float)):
            key = round(float(v["t_capture_s"]), 6)
            marker_at[key] = t_log
            position = _position(v.get("position_g_m"))
            if v.get("seen") and position is not None:
                recorded_fix[key] = position
    process_all_frames = not marker_at
    recorded_video_delay_s = recorded_config.estimator.video_delay_s
    recorded_navdata_delay_s = recorded_config.estimator.navdata_delay_s
    # When each navdata sample reached the autopilot (a threaded station takes a lock first).
    navdata_at = {round(float(v["t_capture_s"]), 6): t_log for t_log, v in recording.values("navdata")
                  if isinstance(v.get("t_capture_s"), (int, float))}
    controls = [(float(v.get("t_s", t)), v) for t, v in recording.values("control")]
    controls.sort(key=lambda p: p[0])
    recorded_estimates = sorted(((float(v.get("t_s", t)), v) for t, v in recording.values("estimate")), key=lambda p: p[0])

    report = ReplayReport(
        path=str(recording.path),
        complete=recording.complete,
        problems=list(recording.problems),
        duration_s=recording.duration_s(),
        counters=drone.counters,
        recorded_frames=len(recorded_markers),
        recorded_fixes=sum(1 for _, v in recorded_markers if v.get("seen")),
        recorded_states=[str(v.get("state")) for _, v in sorted(recording.values("transition"), key=lambda p: p[1].get("t_s", p[0]))],
    )

    latest_sample = [None]  # the newest sample delivered to the autopilot
    latest_received = [None]  # the newest sample received: the station's attitude hint for vision
    # Inputs wait here until the time the original station delivered them: (due, order, kind, value).
    pending: list[tuple[float, int, str, object]] = []
    order = iter(range(1 << 62))
    fix_diffs: list[float] = []

    def deliver_inputs(until_s: float) -> None:
        while pending and pending[0][0] <= until_s:
            _, _, kind, value = pending.pop(0)
            if kind == "nav":
                latest_sample[0] = value
                autopilot.on_navdata(value)
            else:
                autopilot.on_frame(*value)

    def on_navdata(navdata, t_recv_s):
        sample = nav_sample_from_navdata(navdata, t_recv_s, navdata_delay_s)
        if sample is not None:
            report.nav_samples += 1
            latest_received[0] = sample
            due = navdata_at.get(round(t_recv_s - recorded_navdata_delay_s, 6), t_recv_s)
            bisect.insort(pending, (max(due, t_recv_s), next(order), "nav", sample))

    def on_frame(frame):
        key = round(frame.t_recv_s - recorded_video_delay_s, 6)
        if not process_all_frames and key not in marker_at:
            return  # the original station never processed this frame (it was behind)
        t_capture = frame.t_recv_s - video_delay_s
        deliver_inputs(frame.t_recv_s)
        sample = latest_received[0]  # the station hints vision with the newest navdata received
        hint = None if sample is None else (sample.roll_rad, sample.pitch_rad)
        fix = vision.process(frame.gray, t_capture, hint)
        report.frames_processed += 1
        if fix is not None:
            report.fixes += 1
            position = np.asarray(fix.position_g_m, dtype=float)
            report.replayed_fixes.append((t_capture, position))
            if key in recorded_fix:
                fix_diffs.append(float(np.linalg.norm(position - recorded_fix[key])))
        due = marker_at.get(key, frame.t_recv_s)
        bisect.insort(pending, (max(due, frame.t_recv_s), next(order), "fix", (t_capture, fix)))

    drone.on_navdata(on_navdata)
    drone.on_frame(on_frame)

    # The instants at which the original stepped its autopilot and recorded its estimate.
    if controls:
        ticks = [("control", t, v) for t, v in controls]
    else:
        period = config.station.control_period_s
        n = int((drone.end_t_s - drone.start_t_s) / period) + 1
        ticks = [("control", drone.start_t_s + i * period, None) for i in range(n)]
    ticks += [("estimate", t, v) for t, v in recorded_estimates]
    ticks.sort(key=lambda item: (item[1], item[0] != "estimate"))

    est_diffs: list[float] = []
    yaw_diffs: list[float] = []
    height_diffs: list[float] = []
    wall0 = time.monotonic()

    for kind, t, recorded in ticks:
        if realtime:
            delay = (t - drone.start_t_s) / speed - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        drone.advance_to(t)
        deliver_inputs(t)
        if kind == "estimate":
            if latest_sample[0] is None:
                continue
            estimate = estimator.estimate(t)
            position = _position(recorded.get("position_g_m"))
            if position is not None:
                est_diffs.append(float(np.linalg.norm(np.asarray(estimate.position_g_m, dtype=float) - position)))
            if isinstance(recorded.get("yaw_rad"), (int, float)):
                yaw_diffs.append(abs(wrap_angle(float(estimate.yaw_rad) - float(recorded["yaw_rad"]))))
            report.replayed_estimates.append((t, np.asarray(estimate.position_g_m, dtype=float).copy()))
            continue
        if autopilot.finished:
            continue
        out = autopilot.step(t)
        report.control_steps += 1
        _apply(drone, out)
        if recorded is not None:
            if str(recorded.get("state")) != out.state:
                report.control_state_mismatches += 1
            if isinstance(recorded.get("height_m"), (int, float)) and out.height_m is not None:
                height_diffs.append(abs(float(out.height_m) - float(recorded["height_m"])))
    drone.advance_to(math.inf)
    deliver_inputs(math.inf)

    report.replayed_states = [tr.state for tr in autopilot.transitions]
    report.fix_diff.add_all(fix_diffs, [])
    report.estimate_diff.add_all(est_diffs, yaw_diffs)
    report.height_diff.add_all(height_diffs, [])
    report.commands = drone.compare_commands()
    report.wall_s = time.monotonic() - wall0
    report.outcome = autopilot.outcome.result if autopilot.outcome else None
    return report


def _apply(drone: ReplayDrone, out) -> None:
    """What the station does with an autopilot output, sent to the ReplayDrone instead of a drone."""
    action = out.action
    if action is FlightAction.TAKEOFF:
        drone.takeoff()
    elif action is FlightAction.LAND:
        drone.land()
    elif action is FlightAction.EMERGENCY:
        drone.emergency()
    elif action is FlightAction.RESET_EMERGENCY:
        drone.reset_emergency()
    drone.set_pilot(out.command)
