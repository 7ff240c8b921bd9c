"""What the link's threads share: the counters behind one lock, windows of recent samples, and
the rule that a subscriber's exception is counted, never raised into a link thread."""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Callable
from dataclasses import replace

from autoland.ardrone.drone_link import LinkCounters, RawTap

log = logging.getLogger(__name__)


class Tally:
    """LinkCounters written by several threads: `with tally as c: c.navdata_packets += 1`."""

    def __init__(self) -> None:
        self._counters = LinkCounters()
        self._lock = threading.Lock()

    def __enter__(self) -> LinkCounters:
        self._lock.acquire()
        return self._counters

    def __exit__(self, *exc_info: object) -> None:
        self._lock.release()

    def snapshot(self) -> LinkCounters:
        with self as counters:
            return replace(counters)


class RecentWindow:
    """The last n samples of a float, for means without unbounded memory."""

    def __init__(self, n: int = 60) -> None:
        self._values: collections.deque[float] = collections.deque(maxlen=n)

    def add(self, value: float) -> None:
        self._values.append(value)

    def values(self) -> list[float]:
        return list(self._values)

    def mean(self) -> float | None:
        return sum(self._values) / len(self._values) if self._values else None

    def max(self) -> float | None:
        return max(self._values) if self._values else None


class RawTaps:
    """The raw-byte subscribers ("navdata_in", "video_in", "at_out")."""

    def __init__(self, tally: Tally) -> None:
        self._tally = tally
        self._taps: tuple[RawTap, ...] = ()

    def add(self, callback: RawTap) -> None:
        self._taps = self._taps + (callback,)

    def __call__(self, channel: str, t_s: float, data: bytes) -> None:
        for callback in self._taps:
            try:
                callback(channel, t_s, data)
            except Exception:
                with self._tally as c:
                    c.callback_errors += 1
                log.exception("raw tap %r failed on %s", callback, channel)


def call_subscribers(callbacks: tuple[Callable[..., None], ...], tally: Tally, what: str, *args: object) -> None:
    """Each callback(*args); an exception is logged and counted in callback_errors."""
    for callback in callbacks:
        try:
            callback(*args)
        except Exception:
            with tally as c:
                c.callback_errors += 1
            log.exception("%s subscriber %r failed", what, callback)
