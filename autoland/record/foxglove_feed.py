"""FoxgloveFeed: the station's records turned into Foxglove messages on a thread of their own.

The station's threads (link receive threads, the control loop) call `raw()` / `derived()` as they
call the FlightRecorder's: a tuple goes on a bounded queue and the caller returns; a full queue drops
the input and counts it (`.dropped`), so no caller ever waits for the conversion, the disk or a
viewer. One worker thread runs `FoxgloveChannels` on each input and hands every message it makes to
the sinks, in order.

The worker converts in batches, each ended by a `/control` message (the control loop records it
just after sending the command: the quiet part of the cycle, before the next frame arrives) or
`max_delay_s` after the batch's first input (no control loop: replay, after the flight). Converting
while a frame is on its way from the socket to the command would hold the interpreter's lock
against it (up to its 5 ms switch interval); after the command it costs the control path nothing.
The sinks: the FlightRecorder (`recorder.foxglove`, which queues it again for its own writer)
and the live WebSocket server (autoland.station.live). A sink that raises is counted and left out from
then on; the others go on.

`RecorderFanout` gives the station one object with the recorder's interface over several of them
(the recorder and the feed), so the station's code does not change.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from autoland.record.foxglove_channels import FoxgloveChannels, FoxgloveMessage
from autoland.record.recorder import encode_json
from autoland.record.schemas import derived_schema, derived_topic

log = logging.getLogger(__name__)

Sink = Callable[[FoxgloveMessage], None]


@dataclasses.dataclass
class FeedStats:
    queued: int = 0
    dropped: int = 0  # inputs refused: `queue_max_messages` were waiting already
    messages: int = 0  # Foxglove messages handed to the sinks
    sink_errors: int = 0
    first_sink_error: str = ""
    busy_s: float = 0.0  # worker time spent converting and handing over
    queue_high_water: int = 0


class FoxgloveFeed:
    """Converts on its own thread; thread-safe, never blocks the caller."""

    def __init__(self, channels: FoxgloveChannels, sinks: list[Sink], *, queue_max_messages: int = 20000,
                 batch_on: frozenset[str] = frozenset({"control", "/control"}), max_delay_s: float = 0.1,
                 derived_sinks: list[Sink] | None = None) -> None:
        """`sinks` get the Foxglove messages; `derived_sinks` (the live server) also get each derived
        input itself, JSON-encoded as the recorder writes it, on its own topic (/navdata, /estimate ...)."""
        self.channels = channels
        self._derived_sinks = list(derived_sinks or [])
        self.batch_on = batch_on
        self.max_delay_s = max_delay_s
        self._sinks = list(sinks)
        self._max_items = queue_max_messages
        self._items: collections.deque[tuple] = collections.deque()  # the next batch, under _lock
        self._wake = threading.Event()  # set by a batch's end (a /control message) and by close()
        self._lock = threading.Lock()
        self._stats = FeedStats()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="foxglove-feed", daemon=True)
        self._thread.start()

    # -- callers' side ----------------------------------------------------------------------

    def raw(self, channel: str, t_s: float, data: bytes) -> None:
        if channel == "video_in":  # the only raw channel the conversion reads
            self._put(("raw", channel, t_s, bytes(data)))

    def derived(self, topic: str, t_s: float, message: Mapping) -> None:
        self._put(("derived", topic, t_s, message), ends_batch=topic in self.batch_on)

    def log(self, t_s: float, text: str, level: str = "info") -> None:
        """A line of the station's own for /log (preflight, warnings, the recording's path)."""
        self._put(("log", level, t_s, text))

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """The recorder's interface; metadata has no Foxglove channel."""

    @property
    def error(self) -> str | None:
        return None  # the feed never stops the flight; sink failures are in stats

    def _put(self, item: tuple, *, ends_batch: bool = False) -> None:
        """Queue without waking the worker (a wake-up would take the interpreter's lock now), unless
        the item ends a batch."""
        with self._lock:
            if self._closed:
                return
            if len(self._items) >= self._max_items:
                self._stats.dropped += 1
                return
            self._items.append(item)
            self._stats.queued += 1
            self._stats.queue_high_water = max(self._stats.queue_high_water, len(self._items))
        if ends_batch:
            self._wake.set()

    @property
    def stats(self) -> FeedStats:
        with self._lock:
            return dataclasses.replace(self._stats)

    def close(self, timeout_s: float = 10.0) -> FeedStats:
        """Convert what is queued, then stop. Idempotent."""
        with self._lock:
            self._closed = True
        self._wake.set()
        self._thread.join(timeout_s)
        return self.stats

    # -- worker -----------------------------------------------------------------------------

    def _convert(self, item: tuple) -> list[FoxgloveMessage]:
        kind, name, t_s, payload = item
        if kind == "raw":
            return self.channels.raw(name, t_s, payload)
        if kind == "log":
            return self.channels.log(t_s, payload, level=name)
        return self.channels.derived(name, t_s, payload)

    @staticmethod
    def _as_json(item: tuple) -> FoxgloveMessage:
        _, topic, t_s, message = item
        schema_name, _ = derived_schema(topic)
        return FoxgloveMessage(derived_topic(topic), schema_name, max(0, int(round(t_s * 1e9))), encode_json(message))

    def _run(self) -> None:
        while True:
            self._wake.wait(self.max_delay_s)
            self._wake.clear()
            with self._lock:
                batch = list(self._items)
                self._items.clear()
                closing = self._closed
            for item in batch:
                self._hand_over(item)
            if closing:
                with self._lock:
                    if not self._items:
                        return

    def _hand_over(self, item: tuple) -> None:
        started = time.perf_counter()
        messages = [(message, self._sinks) for message in self._convert(item)]
        if self._derived_sinks and item[0] == "derived":
            messages.append((self._as_json(item), self._derived_sinks))
        for message, sinks in messages:
            for sink in list(sinks):
                try:
                    sink(message)
                except Exception as exc:  # noqa: BLE001 - a failing viewer must not stop the recording
                    log.warning("foxglove sink failed: %s", exc)
                    with self._lock:
                        self._stats.sink_errors += 1
                        if not self._stats.first_sink_error:
                            self._stats.first_sink_error = f"{type(exc).__name__}: {exc}"
                    sinks.remove(sink)
        with self._lock:
            self._stats.messages += len(messages)
            self._stats.busy_s += time.perf_counter() - started


class RecorderFanout:
    """The recorder's interface (raw, derived, add_metadata, error) over several recorders and feeds."""

    def __init__(self, *targets: Any) -> None:
        self.targets = [t for t in targets if t is not None]

    def raw(self, channel: str, t_s: float, data: bytes) -> None:
        for target in self.targets:
            target.raw(channel, t_s, data)

    def derived(self, topic: str, t_s: float, message: Mapping) -> None:
        for target in self.targets:
            target.derived(topic, t_s, message)

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        for target in self.targets:
            target.add_metadata(name, values)

    @property
    def error(self) -> str | None:
        for target in self.targets:
            error = getattr(target, "error", None)
            if error is not None:
                return error
        return None
