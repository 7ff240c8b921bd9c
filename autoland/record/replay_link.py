"""ReplayDrone: a recording that answers as a drone link does.

The recorded navdata datagrams and video TCP bytes go through the same codecs (parse_navdata,
PaveSplitter, H264Decoder) and reach `on_navdata` / `on_frame` subscribers with their recorded
receive times; its `clock` is the recording's. Commands the station gives it (takeoff, land,
set_pilot ...) are logged, never sent, and `compare_commands()` holds them against the AT
datagrams the original flight sent (autoland.record.commands).

It runs at the recorded speed (`realtime=True`: `start()` plays the file on a thread, as a drone
would send it) or as fast as possible, driven by `advance_to(t)` so that the replay is exactly
reproducible. Unlike the link, it decodes every video frame (no "latest frame wins"): which frames
the original station processed is in the /marker channel, and the replay runtime
(autoland.station.replay) processes those.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass

from autoland.ardrone.acceptor import NavdataAcceptor
from autoland.ardrone.drone_link import (
    ConfigUnavailable,
    FrameCallback,
    LinkCounters,
    LinkHealth,
    LinkTimeout,
    NavdataCallback,
    RawTap,
    VideoFrame,
)
from autoland.ardrone.navdata import BadChecksum, Navdata, NavdataError, parse_navdata
from autoland.ardrone.params import LinkParams
from autoland.ardrone.states import DroneState
from autoland.ardrone.video_stream import VideoStream
from autoland.record.commands import CommandComparison, ReceivedCommand, compare_commands, recorded_at_timeline
from autoland.record.reader import RecordedMessage, Recording
from autoland.record.schemas import raw_topic
from autoland.types import PilotCommand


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


class ReplayDrone:
    """A DroneLink over a recording (see the module docstring)."""

    def __init__(self, recording: Recording, *, params: LinkParams, realtime: bool = False, speed: float = 1.0,
                 video: bool = True) -> None:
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
        self._acceptor = NavdataAcceptor(params.navdata_resync_count, params.navdata_sequence_window)
        self._video_stream = VideoStream(params.video_max_payload_bytes)  # one recorded connection
        self._navdata_taps: tuple[NavdataCallback, ...] = ()
        self._frame_taps: tuple[FrameCallback, ...] = ()
        self._raw_taps: tuple[RawTap, ...] = ()
        self._latest_navdata: tuple[Navdata, float] | None = None
        self._latest_frame: VideoFrame | None = None
        self.counters = ReplayCounters()
        self.commands: list[ReceivedCommand] = []
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wall_start: float | None = None
        self._started = False

    # -- lifecycle ------------------------------------------------------------------------

    def __enter__(self) -> ReplayDrone:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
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
        verdict = self._acceptor.accept(navdata.sequence, bool(navdata.state & DroneState.COM_WATCHDOG),
                                        bool(navdata.state & DroneState.NAVDATA_BOOTSTRAP))
        if not verdict.accepted:
            c.navdata_stale += 1
            return
        c.navdata_lost += verdict.lost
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
        c = self.counters
        stream = self._video_stream
        c.video_chunks += 1
        c.video_bytes += len(chunk)
        frames = stream.split(chunk)
        c.pave_resyncs = stream.splitter.resyncs
        c.pave_bytes_skipped = stream.splitter.bytes_skipped
        for frame in frames:
            c.pave_frames += 1
            images, errors = stream.decode(frame, stream.generation)
            c.decode_errors += errors
            c.skipped_before_idr = stream.skipped_before_idr
            for gray in images:
                c.frames_decoded += 1
                video_frame = VideoFrame(gray, t_s, t_s, int(frame.frame_number), int(frame.timestamp_ms),
                                         bool(frame.is_idr))
                with self._cond:
                    self._latest_frame = video_frame
                    self._cond.notify_all()
                for callback in self._frame_taps:
                    try:
                        callback(video_frame)
                    except Exception:  # noqa: BLE001
                        c.callback_errors += 1

    # -- the DroneLink interface ----------------------------------------------------------

    def on_navdata(self, callback: NavdataCallback) -> None:
        self._navdata_taps = self._navdata_taps + (callback,)
        if self.realtime and self._started:
            self._begin_playing()

    def on_frame(self, callback: FrameCallback) -> None:
        self._frame_taps = self._frame_taps + (callback,)

    def add_raw_tap(self, callback: RawTap) -> None:
        """Replayed "navdata_in" and "video_in" bytes; nothing is sent, so there is no "at_out"."""
        self._raw_taps = self._raw_taps + (callback,)

    def latest_navdata(self) -> tuple[Navdata, float] | None:
        with self._lock:
            return self._latest_navdata

    def latest_frame(self) -> VideoFrame | None:
        with self._lock:
            return self._latest_frame

    def wait_frame(self, timeout_s: float, after_t_recv_s: float | None = None) -> VideoFrame:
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
    def health(self) -> LinkHealth:
        c = self.counters
        counted = LinkCounters(
            navdata_packets=c.navdata_accepted,
            navdata_lost=c.navdata_lost,
            navdata_stale=c.navdata_stale,
            navdata_checksum_failures=c.navdata_checksum_failures,
            navdata_malformed=c.navdata_malformed,
            video_connects=1 if c.video_bytes else 0,
            video_bytes=c.video_bytes,
            video_frames_received=c.pave_frames,
            video_frames_decoded=c.frames_decoded,
            video_decode_errors=c.decode_errors,
            video_resyncs=c.pave_resyncs,
            callback_errors=c.callback_errors,
        )
        latest = self._latest_navdata
        age_s = None if latest is None else self.clock() - latest[1]
        return LinkHealth(**dataclasses.asdict(counted), navdata_age_s=age_s)

    def _log(self, name: str, value: object = None) -> None:
        self.commands.append(ReceivedCommand(self.clock(), name, value))

    def _latest_nav(self) -> Navdata | None:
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

    def read_config(self, timeout_s: float | None = None) -> dict[str, str]:
        raise ConfigUnavailable("a recording has no configuration channel (TCP 5559): nothing to read back")

    # -- commands: received vs recorded ---------------------------------------------------

    def compare_commands(self) -> CommandComparison:
        return compare_commands(self.commands, recorded_at_timeline(self._recorded_at))
