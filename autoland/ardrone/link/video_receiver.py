"""The video threads (TCP 5555): the receiver connects and reconnects and splits PaVE frames into
a bounded backlog; the decoder decodes H.264 on its own thread and, when behind, jumps to the
newest IDR (latest frame wins). Both halves of one VideoStream."""

from __future__ import annotations

import collections
import logging
import socket
import threading
from collections.abc import Callable

import numpy as np

from autoland.ardrone.drone_link import FrameCallback, LinkTimeout, VideoFrame
from autoland.ardrone.link.common import RawTaps, RecentWindow, Tally, call_subscribers
from autoland.ardrone.params import LinkParams
from autoland.ardrone.pave import PaveFrame
from autoland.ardrone.video_stream import VideoStream

log = logging.getLogger(__name__)

_RECEIVE_TIMEOUT_S = 0.1  # the receive and decode loops wake this often to check for silence and stop


class VideoReceiver:
    def __init__(self, params: LinkParams, clock: Callable[[], float], tally: Tally, taps: RawTaps,
                 stop: threading.Event) -> None:
        self._params = params
        self._clock = clock
        self._tally = tally
        self._taps = taps
        self._stop = stop
        self._address: tuple[str, int] | None = None
        self._stream = VideoStream(params.video_max_payload_bytes)
        self.subscribers: tuple[FrameCallback, ...] = ()
        # Guarded by _cond.
        self._cond = threading.Condition()
        self._pending: collections.deque[tuple[PaveFrame, float, int]] = collections.deque()
        self._latest: VideoFrame | None = None
        self._latency = RecentWindow()
        self._frame_times = RecentWindow(31)

    def open(self, address: tuple[str, int]) -> None:
        self._address = address

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # -- what the other threads read ----------------------------------------------------------

    def latest(self) -> VideoFrame | None:
        with self._cond:
            return self._latest

    def wait(self, timeout_s: float, after_t_recv_s: float | None, what: str) -> VideoFrame:
        deadline = self._clock() + timeout_s
        with self._cond:
            while True:
                frame = self._latest
                if frame is not None and (after_t_recv_s is None or frame.t_recv_s > after_t_recv_s):
                    return frame
                remaining = deadline - self._clock()
                if remaining <= 0 or self._stop.is_set():
                    raise LinkTimeout(what)
                self._cond.wait(min(remaining, _RECEIVE_TIMEOUT_S))

    def latencies(self) -> tuple[float | None, float | None, float | None]:
        """(mean, max) receive-to-decoded latency and the published frame rate, None if unknown."""
        with self._cond:
            latency, latency_max = self._latency.mean(), self._latency.max()
            times = self._frame_times.values()
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 and times[-1] > times[0] else None
        return latency, latency_max, fps

    # -- the receive thread -------------------------------------------------------------------

    def receive_loop(self) -> None:
        assert self._address is not None, "receive_loop() before open()"
        params = self._params
        while not self._stop.is_set():
            try:
                sock = socket.create_connection(self._address, timeout=params.video_connect_timeout_s)
            except OSError as exc:
                log.debug("video connect failed: %s", exc)
                self._stop.wait(max(params.video_reconnect_delay_s, 0.05))
                continue
            with self._tally as c:
                c.video_connects += 1
            generation = self._stream.connect()
            try:
                self._receive(sock, generation)
            finally:
                sock.close()
                with self._tally as c:
                    c.video_resyncs += self._stream.splitter.resyncs
                    c.video_flood_discards += self._stream.splitter.flood_discards
                    c.video_disconnects += 1
            self._stop.wait(params.video_reconnect_delay_s)

    def _receive(self, sock: socket.socket, generation: int) -> None:
        """Until the connection ends, or no whole frame arrived for video_silence_timeout_s (bytes
        that never complete a frame, a trickle or garbage, do not keep a dead stream alive)."""
        sock.settimeout(_RECEIVE_TIMEOUT_S)
        silence_s = self._params.video_silence_timeout_s
        last_frame = self._clock()
        while not self._stop.is_set():
            if self._clock() - last_frame > silence_s:
                log.info("no whole video frame for %.1f s: reconnecting", silence_s)
                with self._tally as c:
                    c.video_silence_reconnects += 1
                return
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return  # the drone closed the connection
            now = self._clock()
            with self._tally as c:
                c.video_bytes += len(chunk)
            self._taps("video_in", now, chunk)
            try:
                frames = self._stream.split(chunk)
            except Exception:  # the splitter resyncs by itself; this is a codec bug: keep going
                log.exception("PaVE splitter failed")
                return
            if frames:
                last_frame = now
                self._queue(frames, now, generation)

    def _queue(self, frames: list[PaveFrame], t_recv_s: float, generation: int) -> None:
        dropped = 0
        with self._cond:
            pending = self._pending
            for frame in frames:
                pending.append((frame, t_recv_s, generation))
            # Bounded backlog: drop whole frames from the front up to the next IDR.
            while len(pending) > self._params.video_max_pending_frames:
                pending.popleft()
                dropped += 1
                while pending and not pending[0][0].is_idr:
                    pending.popleft()
                    dropped += 1
            self._cond.notify_all()
        with self._tally as c:
            c.video_frames_received += len(frames)
            c.video_frames_dropped += dropped

    # -- the decode thread --------------------------------------------------------------------

    def decode_loop(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                while not self._pending and not self._stop.is_set():
                    self._cond.wait(_RECEIVE_TIMEOUT_S)
                if self._stop.is_set():
                    break
                batch = list(self._pending)
                self._pending.clear()
            # Latest frame wins: several frames waiting means we are behind; start at the newest IDR.
            newest_idr = max((i for i, (frame, _, _) in enumerate(batch) if frame.is_idr), default=0)
            if newest_idr > 0:
                with self._tally as c:
                    c.video_frames_dropped += newest_idr
                batch = batch[newest_idr:]
            published = None
            for frame, t_recv_s, generation in batch:
                images, errors = self._stream.decode(frame, generation)
                with self._tally as c:
                    c.video_decode_errors += errors
                    c.video_frames_decoded += len(images)
                if images:
                    published = (images[-1], frame, t_recv_s)
            if published is not None:
                self._publish(*published)

    def _publish(self, gray: np.ndarray, frame: PaveFrame, t_recv_s: float) -> None:
        now = self._clock()
        video_frame = VideoFrame(
            gray=gray,
            t_recv_s=t_recv_s,
            t_decoded_s=now,
            frame_number=int(frame.frame_number),
            timestamp_ms=int(frame.timestamp_ms),
            is_idr=bool(frame.is_idr),
        )
        with self._cond:
            self._latest = video_frame
            self._latency.add(now - t_recv_s)
            self._frame_times.add(now)
            self._cond.notify_all()
        call_subscribers(self.subscribers, self._tally, "frame", video_frame)
