"""The operator's keys during `autoland fly` on a terminal: one key press, one command to the
autopilot (autoland/control/operator.py), read without Enter.

`KeyReader` puts the terminal in cbreak mode (no echo, no line buffering; Ctrl-C still raises
SIGINT) for the flight and restores its settings on exit, whatever ends the flight. A stdin that
is not a terminal (a pipe, /dev/null, a service) disables the keys: nothing is read from it.
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import threading
import tty
from collections.abc import Callable
from typing import TextIO

from autoland.control.operator import OperatorCommand

# One key per command; letters in either case.
KEYS: dict[str, OperatorCommand] = {
    "l": OperatorCommand.LAND,
    "x": OperatorCommand.CUT,
    "p": OperatorCommand.PAUSE,
    " ": OperatorCommand.PAUSE,
    "r": OperatorCommand.RESUME,
    "w": OperatorCommand.FORWARD,
    "s": OperatorCommand.BACK,
    "a": OperatorCommand.LEFT,
    "d": OperatorCommand.RIGHT,
    "q": OperatorCommand.TURN_LEFT,
    "e": OperatorCommand.TURN_RIGHT,
    "i": OperatorCommand.UP,
    "k": OperatorCommand.DOWN,
}

# What `fly --help` and the status line say about them.
KEYS_HELP = ("keys on a terminal: l land now, x cut the motors, p/space pause (hover), while paused "
             "w/s forward/back, a/d left/right, q/e turn left/right, i/k up/down, r resume")
KEYS_HINT = "[l]and [x]cut [p]ause"
PAUSED_HINT = "PAUSED wasd qe ik [r]esume"


def command_of(key: str) -> OperatorCommand | None:
    """The command of one key (None: not an operator key)."""
    return KEYS.get(key.lower())


class KeyReader:
    """Reads keys from `stream` on a thread while entered and calls `on_command` for each
    operator key. `active` is False when the stream is not a terminal (the keys are off)."""

    def __init__(self, on_command: Callable[[OperatorCommand], None], stream: TextIO | None = None):
        self.on_command = on_command
        self.stream = stream
        self.active = False
        self._fd: int | None = None
        self._saved: list | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @staticmethod
    def usable(stream: TextIO | None) -> bool:
        if stream is None:
            return False
        try:
            return os.isatty(stream.fileno())
        except (OSError, ValueError, AttributeError):  # closed, or no file descriptor (a test's StringIO)
            return False

    def __enter__(self) -> KeyReader:
        if not self.usable(self.stream):
            return self
        assert self.stream is not None
        fd = self.stream.fileno()
        try:
            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        except (termios.error, OSError):  # not a real terminal after all: the keys stay off
            self._saved = None
            return self
        self._fd, self.active = fd, True
        self._thread = threading.Thread(target=self._read_loop, name="station-keys", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._fd is not None and self._saved is not None:
            with contextlib.suppress(termios.error, OSError):  # the terminal may be gone (SIGHUP)
                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        self._fd, self._saved, self.active = None, None, False

    def _read_loop(self) -> None:
        fd = self._fd
        assert fd is not None
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(fd, 64)
            except (OSError, ValueError):  # the terminal went away (a hang-up): no more keys
                return
            if not data:
                return  # end of input
            for key in data.decode("utf-8", errors="ignore"):
                command = command_of(key)
                if command is not None:
                    self.on_command(command)
