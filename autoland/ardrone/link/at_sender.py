"""The AT sender thread (UDP 5556): the current REF + PCMD every `at_interval_s`, queued
commands flushed as soon as they are queued, all through one SequenceCounter, packed into
<= 1024-byte datagrams."""

from __future__ import annotations

import collections
import logging
import socket
import threading
from collections.abc import Callable

from autoland.ardrone import at
from autoland.ardrone.drone_link import LinkError
from autoland.ardrone.link.common import RawTaps, Tally
from autoland.types import PilotCommand

log = logging.getLogger(__name__)

_MAX_QUEUED = 256  # commands waiting for the sender; more means it is not running
_FLUSH_TIMEOUT_S = 1.0  # flush(wait=True) gives up after this long without a sent cycle


class AtSender:
    def __init__(self, interval_s: float, clock: Callable[[], float], tally: Tally, taps: RawTaps,
                 stop: threading.Event) -> None:
        self._interval_s = interval_s
        self._clock = clock
        self._tally = tally
        self._taps = taps
        self._stop = stop
        self._sock: socket.socket | None = None
        self._address: tuple[str, int] | None = None
        # Everything below is guarded by _cond.
        self._cond = threading.Condition()
        self._seq = at.SequenceCounter()
        self._ref_takeoff = False
        self._ref_emergency = False
        self._pilot = PilotCommand.hovering()
        self._queued: collections.deque[at.AtCommand] = collections.deque()
        self._flush_requested = False
        self._sent_cycles = 0  # completed cycles, for flush(wait=True)
        self._comwdg_pending = False

    def open(self, address: tuple[str, int]) -> None:
        self._address = address
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def close(self) -> None:
        self.wake()
        if self._sock is not None:
            self._sock.close()

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # -- what the other threads ask -----------------------------------------------------------

    def set_control(self, takeoff: bool | None = None, emergency: bool | None = None,
                    pilot: PilotCommand | None = None) -> None:
        """Change the repeated REF bits and PCMD; returns once a datagram carrying them has left."""
        with self._cond:
            if takeoff is not None:
                self._ref_takeoff = takeoff
            if emergency is not None:
                self._ref_emergency = emergency
            if pilot is not None:
                self._pilot = pilot
        self.flush(wait=True)

    def disarm_takeoff(self) -> bool:
        """Clear the REF takeoff bit (the drone lands) without waiting for the datagram; whether it
        was set. Safe from any thread, the navdata thread included."""
        with self._cond:
            was_set, self._ref_takeoff = self._ref_takeoff, False
        if was_set:
            with self._tally as c:
                c.takeoff_disarms += 1
            self.flush(wait=False)
        return was_set

    @property
    def takeoff_bit(self) -> bool:
        """Whether the repeated REF carries the takeoff bit."""
        with self._cond:
            return self._ref_takeoff

    @property
    def last_sequence(self) -> int:
        """The sequence number of the last AT command sent (0: none yet)."""
        return self._seq.last

    def send_queued(self, commands: list[at.AtCommand], wait: bool = True) -> None:
        with self._cond:
            if len(self._queued) > _MAX_QUEUED:
                raise LinkError("AT queue full: the sender thread is not running")
            self._queued.extend(commands)
        self.flush(wait=wait)

    def request_comwdg(self) -> None:
        """The drone missed our commands: send COMWDG with the next cycle, now."""
        with self._cond:
            if not self._comwdg_pending:
                self._comwdg_pending = True
                self._flush_requested = True
                self._cond.notify_all()

    def flush(self, wait: bool) -> None:
        """Wake the sender now; with wait, return once it has sent a cycle started after this call."""
        with self._cond:
            target = self._sent_cycles + 1
            self._flush_requested = True
            self._cond.notify_all()
            if not wait:
                return
            deadline = self._clock() + _FLUSH_TIMEOUT_S
            while self._sent_cycles < target and not self._stop.is_set():
                remaining = deadline - self._clock()
                if remaining <= 0:
                    raise LinkError("AT sender thread not responding")
                self._cond.wait(remaining)

    # -- the thread ---------------------------------------------------------------------------

    def run(self) -> None:
        interval = self._interval_s
        next_periodic = self._clock()
        while not self._stop.is_set():
            with self._cond:
                while not self._flush_requested and not self._stop.is_set():
                    remaining = next_periodic - self._clock()
                    if remaining <= 0:
                        break
                    self._cond.wait(min(remaining, interval))
                if self._stop.is_set():
                    return
                self._flush_requested = False
                commands: list[at.AtCommand] = []
                if self._comwdg_pending:
                    self._comwdg_pending = False
                    commands.append(at.comwdg())
                    with self._tally as c:
                        c.comwdg_sent += 1
                commands.extend(self._queued)
                self._queued.clear()
                now = self._clock()
                # Queued commands go out at once; REF + PCMD ride with them and on the period.
                commands.append(at.ref(self._ref_takeoff, self._ref_emergency))
                commands.append(at.pcmd(self._pilot))
                if now >= next_periodic:
                    next_periodic += interval
                    if next_periodic <= now:  # fell behind (a stall): restart the period from now
                        next_periodic = now + interval
                # One sender thread, so sequence numbers leave in order.
                encoded = [command.encode(self._seq.next()) for command in commands]
            self._send_datagrams(encoded)
            with self._cond:
                self._sent_cycles += 1
                self._cond.notify_all()

    def _send_datagrams(self, encoded: list[bytes]) -> None:
        try:
            datagrams = at.pack_datagrams(encoded)
        except Exception:
            log.exception("AT packing failed for %r", encoded)
            with self._tally as c:
                c.at_send_errors += 1
            return
        assert self._sock is not None and self._address is not None, "run() before open()"
        for datagram in datagrams:
            try:
                self._sock.sendto(datagram, self._address)
            except OSError as exc:
                with self._tally as c:
                    c.at_send_errors += 1
                log.debug("AT send failed: %s", exc)
                continue
            with self._tally as c:
                c.at_datagrams += 1
            self._taps("at_out", self._clock(), datagram)
        with self._tally as c:
            c.at_commands += len(encoded)
