"""A progress bar on stderr: redrawn in place on a terminal, a few plain lines otherwise."""

from __future__ import annotations

import sys
import time


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
    if seconds >= 60:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds}s"


class Progress:
    def __init__(self, total: int, stream=None, *, tty: bool | None = None, clock=time.monotonic,
                 plain_every_fraction: float = 0.1, plain_every_s: float = 60.0, width: int = 30):
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.clock = clock
        self.start = clock()
        self.done = 0
        self.successes = 0
        self.width = width
        self._plain_step = max(1, int(total * plain_every_fraction))
        self._plain_every_s = plain_every_s
        self._last_plain_t = self.start
        self._last_plain_done = 0

    def line(self) -> str:
        elapsed = self.clock() - self.start
        fraction = self.done / self.total if self.total else 1.0
        eta = elapsed / self.done * (self.total - self.done) if self.done else None
        text = (
            f"{self.done}/{self.total} trials ({100 * fraction:.0f} %), {self.successes} successes, "
            f"{_duration(elapsed)}"
        )
        if eta is not None and self.done < self.total:
            text += f", ETA {_duration(eta)}"
        return text

    def update(self, record: dict) -> None:
        self.done += 1
        self.successes += bool(record["outcome"]["success"])
        if self.tty:
            filled = int(self.width * self.done / self.total) if self.total else self.width
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r[{bar}] {self.line()}\x1b[K")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
            return
        now = self.clock()
        due = (self.done - self._last_plain_done >= self._plain_step or now - self._last_plain_t >= self._plain_every_s
               or self.done >= self.total)
        if due:
            self.stream.write(f"trials: {self.line()}\n")
            self.stream.flush()
            self._last_plain_t, self._last_plain_done = now, self.done
