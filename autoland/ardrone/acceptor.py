"""Which navdata packets a link accepts: the sequence rules of the protocol (docs/protocol.md).

Pure: sequence numbers and state bits in, a verdict out. ArDroneLink and ReplayDrone both decide
with it, so a replay accepts (and counts) exactly what the link did.
"""

from __future__ import annotations

from dataclasses import dataclass

_MAX_LOST_PER_GAP = 1000  # a wild jump (a restart mid-gap) does not count as a thousand losses


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    lost: int = 0  # sequence numbers missing between the last accepted packet and this one
    restart: bool = False  # accepted although not within the window: the drone restarted its numbering


STALE = Verdict(accepted=False)


class NavdataAcceptor:
    """A packet is accepted when its sequence number lies within `window` ahead of the last
    accepted one. A packet outside the window (behind, equal, or far ahead) is suspicious and
    dropped, so one bad datagram (sequence 0xFFFFFFFF, a replayed old one) blanks nothing: the
    next good packet is accepted as usual.

    The numbering starts again, and is accepted at once, when the drone says so: a packet with
    COM_WATCHDOG (the drone missed our commands) or NAVDATA_BOOTSTRAP (it booted) whose number
    is within the window of the start. A restart it does not announce is accepted after
    `resync_count` suspicious packets in a row that follow each other (each within the window
    of the one before); the last of them is accepted. Losses count against the last accepted
    number."""

    def __init__(self, resync_count: int, window: int) -> None:
        if resync_count < 1:
            raise ValueError(f"resync_count must be >= 1, got {resync_count}")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.resync_count = resync_count
        self.window = window
        self._last_accepted: int | None = None
        self._suspect_last: int | None = None  # the last suspicious number of the current run
        self._suspect_run = 0  # suspicious packets in a row, each following the one before

    def _follows(self, sequence: int, last: int) -> bool:
        return last < sequence <= last + self.window

    def accept(self, sequence: int, com_watchdog: bool, bootstrap: bool = False) -> Verdict:
        last = self._last_accepted
        announced_restart = (com_watchdog or bootstrap) and 0 < sequence <= self.window
        if last is None or self._follows(sequence, last):
            return self._take(sequence, restart=False)
        if announced_restart:
            return self._take(sequence, restart=False)
        suspect = self._suspect_last
        if suspect is not None and self._follows(sequence, suspect):
            self._suspect_run += 1
        else:
            self._suspect_run = 1
        self._suspect_last = sequence
        if self._suspect_run < self.resync_count:
            return STALE
        return self._take(sequence, restart=True)

    def _take(self, sequence: int, restart: bool) -> Verdict:
        last = self._last_accepted
        lost = 0
        if last is not None and not restart and sequence > last + 1:
            lost = min(sequence - last - 1, _MAX_LOST_PER_GAP)
        self._last_accepted = sequence
        self._suspect_last = None
        self._suspect_run = 0
        return Verdict(accepted=True, lost=lost, restart=restart)
