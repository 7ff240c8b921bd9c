"""The navdata receiver thread (UDP 5554): wake-up, the sender filter (the drone's address and
navdata port only), the sequence rules of NavdataAcceptor, COM_WATCHDOG answers, re-wake after
silence, the link-lost and restart signals; keeps the latest packet, calls the subscribers, and
lets the other threads wait for a packet that meets a condition."""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable

from autoland.ardrone.acceptor import NavdataAcceptor
from autoland.ardrone.drone_link import LinkTimeout, NavdataCallback, describe_navdata
from autoland.ardrone.link.common import RawTaps, RecentWindow, Tally, call_subscribers
from autoland.ardrone.navdata import BadChecksum, Navdata, NavdataError, parse_navdata
from autoland.ardrone.params import LinkParams
from autoland.ardrone.states import DroneState

log = logging.getLogger(__name__)

WAKE_UP = b"\x01\x00\x00\x00"
_RECEIVE_TIMEOUT_S = 0.02  # the loop wakes this often to check for silence and stop
_WAIT_SLICE_S = 0.05  # waits re-check stop this often


class NavdataReceiver:
    def __init__(self, params: LinkParams, clock: Callable[[], float], tally: Tally, taps: RawTaps,
                 stop: threading.Event, on_com_watchdog: Callable[[], None],
                 on_bootstrap: Callable[[], None], on_link_lost: Callable[[], None],
                 on_restart: Callable[[], None]) -> None:
        self._params = params
        self._clock = clock
        self._tally = tally
        self._taps = taps
        self._stop = stop
        self._on_com_watchdog = on_com_watchdog
        self._on_bootstrap = on_bootstrap  # called for a bootstrap packet once `connected`
        self._on_link_lost = on_link_lost  # no packet accepted for link_lost_s (once per silence)
        self._on_restart = on_restart  # the drone restarted: bootstrap, or a new numbering
        self.connected = False
        self.subscribers: tuple[NavdataCallback, ...] = ()
        self._sock: socket.socket | None = None
        self._address: tuple[str, int] | None = None
        # Guarded by _cond.
        self._cond = threading.Condition()
        self._acceptor = NavdataAcceptor(params.navdata_resync_count, params.navdata_sequence_window)
        self._last_accepted_t: float | None = None
        self._last_bootstrap = False  # the last accepted packet was a bootstrap one
        self._latest: tuple[Navdata, float] | None = None
        self.index = 0  # accepted packets so far; waits compare against it
        self._intervals = RecentWindow()

    def open(self, address: tuple[str, int]) -> None:
        """Bind the local socket; the drone answers the wake-up's source port from `address`."""
        self._address = address
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("0.0.0.0", 0))
        self._sock.settimeout(_RECEIVE_TIMEOUT_S)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()

    @property
    def local_port(self) -> int | None:
        return None if self._sock is None else self._sock.getsockname()[1]

    # -- what the other threads read ----------------------------------------------------------

    def latest(self) -> tuple[Navdata, float] | None:
        with self._cond:
            return self._latest

    def latest_navdata(self) -> Navdata | None:
        with self._cond:
            return None if self._latest is None else self._latest[0]

    def interval_s(self) -> float | None:
        with self._cond:
            return self._intervals.mean()

    def wait(self, predicate: Callable[[Navdata], bool], timeout_s: float, what: str,
             after_index: int | None = None) -> Navdata:
        """The first accepted packet (after `after_index`, else the latest one too) meeting
        predicate; LinkTimeout("what (last navdata ...)") when none does within timeout_s."""
        deadline = self._clock() + timeout_s
        with self._cond:
            seen = self.index if after_index is None else after_index
            if after_index is None and self._latest is not None:
                seen -= 1  # the latest packet counts
            while True:
                if self.index > seen and self._latest is not None:
                    seen = self.index
                    navdata = self._latest[0]
                    if predicate(navdata):
                        return navdata
                remaining = deadline - self._clock()
                if remaining <= 0 or self._stop.is_set():
                    latest = None if self._latest is None else self._latest[0]
                    raise LinkTimeout(f"{what} ({describe_navdata(latest)})")
                self._cond.wait(min(remaining, _WAIT_SLICE_S))

    # -- the thread ---------------------------------------------------------------------------

    def run(self) -> None:
        sock = self._sock
        assert sock is not None and self._address is not None, "run() before open()"
        drone = self._address
        last_heard = self._send_wake_up()
        started = self._clock()
        link_lost = False
        while not self._stop.is_set():
            try:
                data, address = sock.recvfrom(65536)
            except TimeoutError:
                data = None
            except OSError:
                if self._stop.is_set():
                    return
                data = None
                time.sleep(0.01)
            now = self._clock()
            if data is not None:
                if address[:2] != drone:  # another host, or another port of the drone's
                    with self._tally as c:
                        c.navdata_foreign += 1
                else:
                    last_heard = now
                    try:
                        self.handle(data, now)
                    except Exception:  # a subscriber or a codec bug must not stop navdata
                        with self._tally as c:
                            c.navdata_malformed += 1
                        log.exception("navdata handling failed")
            if now - last_heard >= self._params.navdata_wake_after_s:
                last_heard = self._send_wake_up()
            with self._cond:
                last_accepted = started if self._last_accepted_t is None else self._last_accepted_t
            silent = now - last_accepted >= self._params.link_lost_s
            if silent and not link_lost:
                with self._tally as c:
                    c.navdata_link_losses += 1
                self._safe_call(self._on_link_lost, "link-lost handling")
            link_lost = silent

    def _safe_call(self, callback: Callable[[], None], what: str) -> None:
        try:
            callback()
        except Exception:  # a bug there must not stop navdata
            with self._tally as c:
                c.callback_errors += 1
            log.exception("%s failed", what)

    def _send_wake_up(self) -> float:
        assert self._sock is not None and self._address is not None
        try:
            self._sock.sendto(WAKE_UP, self._address)
        except OSError as exc:
            log.debug("navdata wake-up failed: %s", exc)
        with self._tally as c:
            c.navdata_wakeups += 1
        return self._clock()

    def handle(self, data: bytes, now: float) -> None:
        """One datagram from the drone, received at `now`."""
        self._taps("navdata_in", now, data)
        try:
            navdata = parse_navdata(data)
        except BadChecksum:
            with self._tally as c:
                c.navdata_checksum_failures += 1
            return
        except NavdataError:
            with self._tally as c:
                c.navdata_malformed += 1
            return
        com_watchdog = bool(navdata.state & DroneState.COM_WATCHDOG)
        bootstrap = bool(navdata.state & DroneState.NAVDATA_BOOTSTRAP)
        with self._cond:
            verdict = self._acceptor.accept(navdata.sequence, com_watchdog, bootstrap)
            if verdict.accepted:
                self._last_accepted_t = now
                if self._latest is not None:
                    self._intervals.add(now - self._latest[1])
                self._latest = (navdata, now)
                self.index += 1
                self._cond.notify_all()
        with self._tally as c:
            if not verdict.accepted:
                c.navdata_stale += 1
                return
            c.navdata_lost += verdict.lost
            c.navdata_sequence_restarts += verdict.restart
            c.navdata_packets += 1
        if com_watchdog:
            self._on_com_watchdog()  # the drone missed our commands: answer with COMWDG
        booted = bootstrap and not self._last_bootstrap  # a restart shows once, at its first bootstrap packet
        self._last_bootstrap = bootstrap
        if self.connected and (booted or verdict.restart):
            self._on_restart()
        if self.connected and bootstrap:
            self._on_bootstrap()
        call_subscribers(self.subscribers, self._tally, "navdata", navdata, now)
