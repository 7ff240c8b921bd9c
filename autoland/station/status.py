"""The live one-line status of a flight: rewritten in place on a TTY, plain lines at a low rate
otherwise (a log file or a pipe must not fill with 24 lines a second).

On a TTY the line never wraps: it is fitted to the terminal's width (`fit`), read on every
refresh, so a resized window follows. A stream that fails (a closed terminal after SIGHUP) is
given up quietly: the flight must go on without its status.
"""

from __future__ import annotations

import re
import shutil
import sys
from collections.abc import Callable
from typing import TextIO


def format_status(
    state: str,
    height_m: float | None,
    marker_seen: bool,
    error_m: float | None,
    battery_pct: float | None,
    vision_hz: float | None,
    latency_ms: float | None,
) -> str:
    def num(value, fmt, unit):
        return "--" if value is None else f"{value:{fmt}}{unit}"

    return (
        f"{state:<10} h {num(height_m, '.2f', ' m')}  marker {'yes' if marker_seen else 'no '}  "
        f"err {num(error_m, '.3f', ' m')}  batt {num(battery_pct, '.0f', '%')}  "
        f"vision {num(vision_hz, '.1f', ' Hz')}  lat {num(latency_ms, '.0f', ' ms')}"
    )


def fit(text: str, columns: int) -> str:
    """`text` in fewer than `columns` characters (the last column is left free so the cursor never
    wraps): runs of spaces squeezed to one first, then cut with a '>' at the end."""
    width = max(1, columns - 1)
    if len(text) <= width:
        return text
    text = re.sub(r" {2,}", " ", text)
    if len(text) <= width:
        return text
    return text[: width - 1] + ">" if width > 1 else text[:width]


def terminal_columns() -> int:
    return shutil.get_terminal_size(fallback=(80, 24)).columns


def format_identification(identification) -> str:
    """The identification's line (estimation.identification.Identification.summary_line):
    identified values plain, configured ones kept in brackets."""
    return identification.summary_line()


class StatusLine:
    def __init__(self, stream: TextIO | None = None, *, tty: bool | None = None, tty_period_s: float = 0.2,
                 plain_period_s: float = 2.0, columns: Callable[[], int] = terminal_columns):
        self.stream = stream if stream is not None else sys.stderr
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.period_s = tty_period_s if tty else plain_period_s
        self._last_s: float | None = None
        self._last_state: str | None = None
        self._width = 0
        self.lines_written = 0
        self.columns = columns  # the terminal's width, asked on every refresh
        self.broken = False  # the stream failed once: nothing more is written

    def _write(self, text: str) -> None:
        if self.broken:
            return
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # EIO after a hang-up, a closed pipe ...
            self.broken = True

    def update(self, now_s: float, state: str, text: str) -> None:
        """Show `text` if the period has passed (or, plainly, when the state changed)."""
        since = None if self._last_s is None else now_s - self._last_s
        due = since is None or since >= self.period_s
        # Plainly, a state change is worth a line, but never more than two a second.
        changed = not self.tty and state != self._last_state and since is not None and since >= min(0.5, self.period_s)
        if not (due or changed):
            return
        self._last_s, self._last_state = now_s, state
        if self.tty:
            text = fit(text, self.columns())
            pad = max(0, min(self._width, self.columns() - 1) - len(text))
            self._write("\r" + text + " " * pad)
            self._width = len(text)
        else:
            self._write(text + "\n")
        self.lines_written += 1

    def message(self, text: str) -> None:
        """A line of its own (a transition, a warning), not overwritten by the status."""
        if self.tty and self._width:
            self._write("\r" + " " * min(self._width, self.columns() - 1) + "\r")
            self._width = 0
        self._write(text + "\n")

    def close(self) -> None:
        if self.tty and self._width:
            self._write("\n")
            self._width = 0
