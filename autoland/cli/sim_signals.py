"""`autoland sim` stops on SIGTERM and SIGHUP as on Ctrl-C: the serving loop sees a
KeyboardInterrupt, stops the server and prints its statistics, and the command exits 0."""

from __future__ import annotations

import signal
from collections.abc import Iterable
from types import FrameType

STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def install_stop_signals(signals: Iterable[signal.Signals] = STOP_SIGNALS) -> dict[signal.Signals, object]:
    """Make each of `signals` raise KeyboardInterrupt in the main thread; returns the previous
    handlers (for `signal.signal` to put back)."""
    return {signum: signal.signal(signum, _interrupt) for signum in signals}
