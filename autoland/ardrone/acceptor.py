"""Which navdata packets a link accepts: the sequence rules of the protocol (docs/protocol.md).

Pure: sequence numbers and the COM_WATCHDOG bit in, a verdict out. ArDroneLink and ReplayDrone
both decide with it, so a replay accepts (and counts) exactly what the link did.
"""

from __future__ import annotations

from dataclasses import dataclass

_MAX_LOST_PER_GAP = 1000  # a wild jump (a restart mid-gap) does not count as a thousand losses


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    lost: int = 0  # sequence numbers missing between the last accepted packet and this one
    restart: bool = False  # accepted although not newer: the drone restarted its numbering


STALE = Verdict(accepted=False)


class NavdataAcceptor:
    """Newer sequence numbers only. COM_WATCHDOG resets the numbering (the drone restarts it once
    it has missed our commands); `stale_restart_count` stale packets in a row mean it restarted
    without saying so, and the last of them is accepted. Losses count against the last accepted
    number, across COM_WATCHDOG resets too."""

    def __init__(self, stale_restart_count: int) -> None:
        if stale_restart_count < 1:
            raise ValueError(f"stale_restart_count must be >= 1, got {stale_restart_count}")
        self.stale_restart_count = stale_restart_count
        self._last_sequence = 0  # what the next packet must exceed (0 after COM_WATCHDOG)
        self._last_accepted = 0  # what losses count against
        self._stale_streak = 0

    def accept(self, sequence: int, com_watchdog: bool) -> Verdict:
        if com_watchdog:
            self._last_sequence = 0
        restart = False
        if sequence <= self._last_sequence:
            self._stale_streak += 1
            if self._stale_streak < self.stale_restart_count:
                return STALE
            restart = True
        lost = 0
        if self._last_accepted > 0 and sequence > self._last_accepted:
            lost = min(sequence - self._last_accepted - 1, _MAX_LOST_PER_GAP)
        self._stale_streak = 0
        self._last_sequence = sequence
        self._last_accepted = sequence
        return Verdict(accepted=True, lost=lost, restart=restart)
