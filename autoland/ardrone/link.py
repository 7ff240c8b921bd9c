"""ArDroneLink: the station's only door to an AR.Drone 2.0, real or simulated.

A thin adapter over the pure codecs (at, navdata, pave, h264): sockets, threads and the wall
clock live here and nowhere below. Four threads:

- AT sender (UDP 5556): the current REF + PCMD every `at_interval_s`, queued commands flushed
  as soon as they are queued, all through one SequenceCounter, packed into <= 1024-byte datagrams.
- navdata receiver (UDP 5554): wake-up, stale-sequence filter, foreign-address filter, COMWDG
  answers, re-wake after silence; keeps the latest packet and calls subscribers.
- video receiver (TCP 5555): connects and reconnects, splits PaVE frames into a bounded backlog.
- video decoder: H.264 on its own thread; when behind it jumps to the newest IDR (latest wins).

Every receive time comes from the injected `clock` (monotonic by default). Nothing a drone (or
anyone on its network) sends can raise out of a thread: malformed input is counted.
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from autoland.ardrone import at
from autoland.ardrone.navdata import BadChecksum, Navdata, NavdataError, parse_navdata
from autoland.ardrone.params import LinkParams
from autoland.ardrone.states import CtrlState, DroneState, ctrl_state_of, is_airborne, is_emergency, is_landed
from autoland.errors import AutolandError
from autoland.types import PilotCommand

log = logging.getLogger(__name__)

WAKE_UP = b"\x01\x00\x00\x00"

CAMERA_CHANNELS = {"front": 0, "bottom": 1}  # video:video_channel on the 2.0 (sheet, section 3)

RawTap = Callable[[str, float, bytes], None]


class LinkError(AutolandError, RuntimeError):
    """The drone did not do what was asked, or the link is not usable; the message says why."""


class LinkTimeout(LinkError, TimeoutError):
    """A blocking call ran out of time waiting for the drone."""


@dataclass(frozen=True)
class VideoFrame:
    gray: np.ndarray  # uint8 (H, W), the Y plane
    t_recv_s: float  # when the last byte of its PaVE frame arrived (link clock)
    t_decoded_s: float
    frame_number: int  # PaVE frame_number
    timestamp_ms: int  # PaVE timestamp (the drone's clock)
    is_idr: bool


@dataclass(frozen=True)
class LinkHealth:
    """A snapshot of the link's counters (monotonic since start) and recent latencies."""

    navdata_packets: int  # accepted datagrams
    navdata_lost: int  # gaps in the accepted sequence numbers
    navdata_stale: int  # sequence not greater than the last: dropped
    navdata_checksum_failures: int
    navdata_malformed: int
    navdata_foreign: int  # datagrams from another address than the drone's: ignored
    navdata_wakeups: int  # wake-ups sent (the first one included)
    navdata_sequence_restarts: int  # the drone restarted its numbering without COM_WATCHDOG
    navdata_rebootstraps: int  # the drone fell back to bootstrap mid-session and was configured again
    navdata_age_s: float | None  # since the last accepted packet
    navdata_interval_s: float | None  # mean spacing of the last packets
    at_datagrams: int
    at_commands: int
    at_send_errors: int
    comwdg_sent: int
    config_acks: int  # completed CONFIG handshakes
    config_ack_s: float | None  # duration of the last handshake (CONFIG to ACK cleared)
    video_connects: int
    video_disconnects: int
    video_bytes: int
    video_frames_received: int  # PaVE frames split out of the stream
    video_frames_decoded: int
    video_frames_dropped: int  # never decoded: skipped to a newer IDR, or backlog overflow
    video_decode_errors: int
    video_resyncs: int
    video_latency_s: float | None  # mean receive-to-decoded of the last frames
    video_latency_max_s: float | None
    video_fps: float | None  # published frames per second over the last frames
    callback_errors: int


class _Window:
    """The last n samples of a float, for means without unbounded memory."""

    def __init__(self, n: int = 60) -> None:
        self._values: collections.deque[float] = collections.deque(maxlen=n)

    def add(self, value: float) -> None:
        self._values.append(value)

    def mean(self) -> float | None:
        return sum(self._values) / len(self._values) if self._values else None

    def max(self) -> float | None:
        return max(self._values) if self._values else None


class _Counters:
    def __init__(self) -> None:
        self.__dict__.update(
            dict.fromkeys(
                (
                    "navdata_packets navdata_lost navdata_stale navdata_checksum_failures "
                    "navdata_malformed navdata_foreign navdata_wakeups navdata_sequence_restarts navdata_rebootstraps "
                    "at_datagrams at_commands at_send_errors comwdg_sent config_acks "
                    "video_connects video_disconnects video_bytes video_frames_received "
                    "video_frames_decoded video_frames_dropped video_decode_errors video_resyncs "
                    "callback_errors"
                ).split(),
                0,
            )
        )


def navdata_ctrl_state(navdata: Navdata) -> CtrlState | None:
    """The demo option's control state, None for a packet without one (bootstrap)."""
    demo = navdata.demo
    return None if demo is None else ctrl_state_of(int(demo.ctrl_state_major))


def navdata_airborne(navdata: Navdata) -> bool:
    return is_airborne(int(navdata.state), navdata_ctrl_state(navdata))


def navdata_landed(navdata: Navdata) -> bool:
    return is_landed(int(navdata.state), navdata_ctrl_state(navdata))


def navdata_emergency(navdata: Navdata) -> bool:
    return is_emergency(int(navdata.state))


def _describe(navdata: Navdata | None) -> str:
    if navdata is None:
        return "no navdata received"
    ctrl = navdata_ctrl_state(navdata)
    major = None if navdata.demo is None else int(navdata.demo.ctrl_state_major)
    text = "no demo option" if ctrl is None else f"ctrl_state {major} ({ctrl.label})"
    return f"last navdata: {text}, state 0x{int(navdata.state):08x}"


def _config_value_text(value: object) -> str:
    if isinstance(value, bool):
        return "TRUE" if value else "FALSE"
    if isinstance(value, float):
        return repr(value)
    return str(value)


class ArDroneLink:
    """Context-managed link to one drone; see the module docstring for its threads.

    `with ArDroneLink(...) as link:` connects (first navdata, then leaves bootstrap through the
    config ACK handshake) and on exit stops the threads. Leaving the block does not land a
    flying drone: its own 2 s com watchdog then hovers and lands it; call land() first.
    """

    def __init__(
        self,
        host: str | None = None,
        at_port: int | None = None,
        navdata_port: int | None = None,
        video_port: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        params: LinkParams | None = None,
        video: bool = True,
    ) -> None:
        if params is None:
            from autoland.config import load_config

            params = load_config().link
        self.params = params
        self.host = params.host if host is None else host
        self.at_port = params.at_port if at_port is None else at_port
        self.navdata_port = params.navdata_port if navdata_port is None else navdata_port
        self.video_port = params.video_port if video_port is None else video_port
        self._clock = clock
        self._video_enabled = video

        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._connected = False  # start() finished: navdata in the configured mode
        self._rebootstrapping = False
        self._count = _Counters()
        self._count_lock = threading.Lock()
        self._navdata_taps: tuple[Callable[[Navdata, float], None], ...] = ()
        self._frame_taps: tuple[Callable[[VideoFrame], None], ...] = ()
        self._raw_taps: tuple[RawTap, ...] = ()

        # AT sender state (guarded by _at_lock).
        self._seq = at.SequenceCounter()
        self._at_lock = threading.Condition()
        self._ref_takeoff = False
        self._ref_emergency = False
        self._pilot = PilotCommand.hovering()
        self._queued: collections.deque[at.AtCommand] = collections.deque()
        self._flush_requested = False
        self._sent_cycles = 0  # completed sender cycles, for flush(wait=True)
        self._comwdg_pending = False

        # Navdata state (guarded by _nav_cond).
        self._nav_cond = threading.Condition()
        self._latest_navdata: tuple[Navdata, float] | None = None
        self._nav_index = 0  # accepted packets so far; waits compare against it
        self._last_sequence = 0
        self._last_counted = 0
        self._stale_streak = 0
        self._nav_intervals = _Window()
        self._drone_ip: str | None = None

        # Video state.
        self._video_cond = threading.Condition()
        self._pending_frames: collections.deque = collections.deque()
        self._video_generation = 0  # one per TCP connection: a new decoder for each
        self._latest_frame: VideoFrame | None = None
        self._video_latency = _Window()
        self._frame_times = _Window(31)

        self._config_lock = threading.Lock()  # one blocking CONFIG in flight (sheet, section 1)
        self._config_ack_s: float | None = None

        self._at_sock: socket.socket | None = None
        self._nav_sock: socket.socket | None = None

    # ---------------------------------------------------------------- lifecycle

    def __enter__(self) -> "ArDroneLink":
        self.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def start(self) -> None:
        """Open the sockets, start the threads, wait for navdata and leave bootstrap."""
        if self._started:
            raise LinkError("link already started")
        self._started = True
        try:
            self._drone_ip = socket.gethostbyname(self.host)
        except OSError as exc:
            raise LinkError(f"cannot resolve drone host {self.host!r}: {exc}") from None
        self._at_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nav_sock.bind(("0.0.0.0", 0))
        self._nav_sock.settimeout(0.02)
        workers = [("at-sender", self._at_loop), ("navdata", self._navdata_loop)]
        if self._video_enabled:
            workers += [("video-rx", self._video_loop), ("video-decode", self._decode_loop)]
        for name, target in workers:
            thread = threading.Thread(target=target, name=f"ardrone-{name}", daemon=True)
            self._threads.append(thread)
            thread.start()
        try:
            self._connect()
        except BaseException:
            self.close()
            raise

    def _connect(self) -> None:
        timeout = self.params.connect_timeout_s
        navdata = self._wait_navdata(
            lambda nav: True, timeout, f"no navdata from {self.host}:{self.navdata_port} within {timeout} s"
        )
        want = DroneState.NAVDATA_DEMO if self.params.navdata_demo else DroneState(0)
        in_mode = not (navdata.state & DroneState.NAVDATA_BOOTSTRAP) and (navdata.state & DroneState.NAVDATA_DEMO) == want
        if not in_mode:
            self.set_config("general:navdata_demo", self.params.navdata_demo)
            self._wait_navdata(
                lambda nav: not (nav.state & DroneState.NAVDATA_BOOTSTRAP)
                and (nav.state & DroneState.NAVDATA_DEMO) == want,
                timeout,
                f"navdata still in bootstrap {timeout} s after general:navdata_demo",
            )
        self._connected = True

    def _leave_bootstrap_again(self) -> None:
        """The drone rebooted into bootstrap mid-session: configure navdata again, off-thread."""
        try:
            self.set_config("general:navdata_demo", self.params.navdata_demo)
            self._bump("navdata_rebootstraps")
        except LinkError as exc:
            log.warning("could not leave bootstrap again: %s", exc)
        finally:
            self._rebootstrapping = False

    def close(self) -> None:
        """Stop the threads and close the sockets (idempotent)."""
        self._stop.set()
        with self._at_lock:
            self._at_lock.notify_all()
        with self._video_cond:
            self._video_cond.notify_all()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        self._threads.clear()
        for sock in (self._at_sock, self._nav_sock):
            if sock is not None:
                sock.close()

    @property
    def navdata_local_port(self) -> int:
        """The UDP port navdata arrives on (the drone answers the wake-up's source)."""
        if self._nav_sock is None:
            raise LinkError("link not started")
        return self._nav_sock.getsockname()[1]

    # ---------------------------------------------------------------- subscriptions

    def on_navdata(self, callback: Callable[[Navdata, float], None]) -> None:
        """callback(navdata, t_recv_s) on the navdata thread for every accepted packet; keep it short."""
        self._navdata_taps = self._navdata_taps + (callback,)

    def on_frame(self, callback: Callable[[VideoFrame], None]) -> None:
        """callback(frame) on the decoder thread for every published frame; a slow one drops frames."""
        self._frame_taps = self._frame_taps + (callback,)

    def add_raw_tap(self, callback: RawTap) -> None:
        """callback(channel, t_s, data) for every "navdata_in", "video_in" chunk and "at_out" datagram."""
        self._raw_taps = self._raw_taps + (callback,)

    def latest_navdata(self) -> tuple[Navdata, float] | None:
        with self._nav_cond:
            return self._latest_navdata

    def latest_frame(self) -> VideoFrame | None:
        with self._video_cond:
            return self._latest_frame

    def wait_frame(self, timeout_s: float, after_t_recv_s: float | None = None) -> VideoFrame:
        """Block until a frame (received after `after_t_recv_s`, if given) is published."""
        self._refuse_in_callback("wait_frame")
        deadline = self._clock() + timeout_s
        with self._video_cond:
            while True:
                frame = self._latest_frame
                if frame is not None and (after_t_recv_s is None or frame.t_recv_s > after_t_recv_s):
                    return frame
                remaining = deadline - self._clock()
                if remaining <= 0 or self._stop.is_set():
                    raise LinkTimeout(f"no video frame from {self.host}:{self.video_port} within {timeout_s} s")
                self._video_cond.wait(min(remaining, 0.1))

    @property
    def health(self) -> LinkHealth:
        now = self._clock()
        with self._nav_cond:
            latest = self._latest_navdata
            interval = self._nav_intervals.mean()
        with self._video_cond:
            latency, latency_max = self._video_latency.mean(), self._video_latency.max()
            times = list(self._frame_times._values)
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 and times[-1] > times[0] else None
        c = self._count
        with self._count_lock:
            return LinkHealth(
                navdata_packets=c.navdata_packets,
                navdata_lost=c.navdata_lost,
                navdata_stale=c.navdata_stale,
                navdata_checksum_failures=c.navdata_checksum_failures,
                navdata_malformed=c.navdata_malformed,
                navdata_foreign=c.navdata_foreign,
                navdata_wakeups=c.navdata_wakeups,
                navdata_sequence_restarts=c.navdata_sequence_restarts,
                navdata_rebootstraps=c.navdata_rebootstraps,
                navdata_age_s=None if latest is None else now - latest[1],
                navdata_interval_s=interval,
                at_datagrams=c.at_datagrams,
                at_commands=c.at_commands,
                at_send_errors=c.at_send_errors,
                comwdg_sent=c.comwdg_sent,
                config_acks=c.config_acks,
                config_ack_s=self._config_ack_s,
                video_connects=c.video_connects,
                video_disconnects=c.video_disconnects,
                video_bytes=c.video_bytes,
                video_frames_received=c.video_frames_received,
                video_frames_decoded=c.video_frames_decoded,
                video_frames_dropped=c.video_frames_dropped,
                video_decode_errors=c.video_decode_errors,
                video_resyncs=c.video_resyncs,
                video_latency_s=latency,
                video_latency_max_s=latency_max,
                video_fps=fps,
                callback_errors=c.callback_errors,
            )

    def _bump(self, name: str, by: int = 1) -> None:
        with self._count_lock:
            setattr(self._count, name, getattr(self._count, name) + by)

    def _tap(self, channel: str, t_s: float, data: bytes) -> None:
        for callback in self._raw_taps:
            try:
                callback(channel, t_s, data)
            except Exception:
                self._bump("callback_errors")
                log.exception("raw tap %r failed on %s", callback, channel)

    # ---------------------------------------------------------------- commands

    def takeoff(self, timeout_s: float | None = None) -> None:
        """Hold REF bit 9 until navdata says flying or hovering; on timeout, land and raise."""
        self._refuse_in_callback("takeoff")
        timeout_s = self.params.takeoff_timeout_s if timeout_s is None else timeout_s
        navdata = self._require_navdata("takeoff")
        if navdata_emergency(navdata):
            raise LinkError("takeoff: the drone is in emergency (navdata state bit 31); call reset_emergency() first")
        if navdata_airborne(navdata):
            return
        self._set_control(takeoff=True, emergency=False, pilot=PilotCommand.hovering())
        try:
            self._wait_navdata(
                lambda nav: navdata_airborne(nav) or navdata_emergency(nav),
                timeout_s,
                f"takeoff: not flying within {timeout_s} s",
            )
        except LinkTimeout:
            self._set_control(takeoff=False)
            raise
        navdata = self._require_navdata("takeoff")
        if navdata_emergency(navdata):
            self._set_control(takeoff=False)
            raise LinkError(f"takeoff: the drone went into emergency ({_describe(navdata)})")

    def land(self, timeout_s: float | None = None) -> None:
        """Clear REF bit 9 (hovering meanwhile) and wait until navdata says landed."""
        self._refuse_in_callback("land")
        timeout_s = self.params.land_timeout_s if timeout_s is None else timeout_s
        self._set_control(takeoff=False, pilot=PilotCommand.hovering())
        self._wait_navdata(navdata_landed, timeout_s, f"land: not landed within {timeout_s} s")

    def emergency(self, timeout_s: float | None = None) -> None:
        """Cut the motors: REF bit 8 until navdata shows emergency (bit 31), then release it."""
        timeout_s = self.params.emergency_timeout_s if timeout_s is None else timeout_s
        self._toggle_emergency(want=True, timeout_s=timeout_s, what="emergency")

    def reset_emergency(self, timeout_s: float | None = None) -> None:
        """Leave emergency: REF bit 8 until navdata bit 31 clears, then release it (sheet, REF bits)."""
        timeout_s = self.params.emergency_timeout_s if timeout_s is None else timeout_s
        self._toggle_emergency(want=False, timeout_s=timeout_s, what="reset_emergency")

    def _toggle_emergency(self, want: bool, timeout_s: float, what: str) -> None:
        self._refuse_in_callback(what)
        navdata = self._require_navdata(what)
        if navdata_emergency(navdata) == want:
            return
        self._set_control(takeoff=False, emergency=True, pilot=PilotCommand.hovering())
        try:
            self._wait_navdata(
                lambda nav: navdata_emergency(nav) == want,
                timeout_s,
                f"{what}: navdata emergency bit not {'set' if want else 'cleared'} within {timeout_s} s",
            )
        finally:
            self._set_control(emergency=False)

    def hover(self) -> None:
        """PCMD flag 0: the drone's own optical-flow hover. Returns once it has been sent."""
        self.set_pilot(PilotCommand.hovering())

    def move(self, roll: float, pitch: float, gaz: float, yaw: float) -> None:
        """PCMD flag 1 with fractions in [-1, 1] of the configured maxima (the drone's own signs)."""
        self.set_pilot(PilotCommand(hover=False, roll=roll, pitch=pitch, gaz=gaz, yaw=yaw))

    def set_pilot(self, command: PilotCommand) -> None:
        """The PCMD repeated from now on; returns once a datagram carrying it has been sent."""
        if not command.hover:
            for name in ("roll", "pitch", "gaz", "yaw"):
                value = getattr(command, name)
                if not isinstance(value, (int, float)) or not math.isfinite(value) or abs(value) > 1.0:
                    raise ValueError(f"PCMD {name} must be a finite fraction in [-1, 1], got {value!r}")
        self._set_control(pilot=command)

    def flat_trim(self) -> None:
        """FTRIM: only when landed (sheet, section 1)."""
        navdata = self._require_navdata("flat_trim")
        if not navdata_landed(navdata):
            raise LinkError(f"flat_trim: only when landed ({_describe(navdata)})")
        self._send_queued([at.ftrim()])

    def select_camera(self, camera: str) -> None:
        """"bottom" or "front": video:video_channel, acknowledged."""
        if camera not in CAMERA_CHANNELS:
            raise ValueError(f"camera must be one of {', '.join(CAMERA_CHANNELS)}, got {camera!r}")
        self.set_config("video:video_channel", CAMERA_CHANNELS[camera])

    def set_config(self, key: str, value: object, timeout_s: float | None = None) -> float:
        """AT*CONFIG with the ACK handshake of the protocol sheet; returns its duration in seconds.

        CONFIG (after CONFIG_IDS when configured) -> navdata with bit 6 set -> CTRL 5 until bit 6
        clears. Each try waits `timeout_s` (default config_ack_timeout_s); `config_retries` tries.
        """
        self._refuse_in_callback(f"set_config {key}")
        if ":" not in key or '"' in key:
            raise ValueError(f"config key must look like 'section:name', got {key!r}")
        text = _config_value_text(value)
        if '"' in text:
            raise ValueError(f"config value must not contain '\"', got {text!r}")
        timeout_s = self.params.config_ack_timeout_s if timeout_s is None else timeout_s
        commands = []
        if self.params.config_ids is not None:
            commands.append(at.config_ids(*self.params.config_ids))
        commands.append(at.config(key, text))
        with self._config_lock:
            started = self._clock()
            self._clear_ack(timeout_s * self.params.config_retries, key)
            for _ in range(self.params.config_retries):
                after = self._nav_index
                self._send_queued(commands, wait=False)
                try:
                    self._wait_navdata(
                        lambda nav: bool(nav.state & DroneState.COMMAND_ACK), timeout_s, "", after_index=after
                    )
                except LinkTimeout:
                    continue
                self._clear_ack(timeout_s * self.params.config_retries, key)
                duration = self._clock() - started
                self._config_ack_s = duration
                self._bump("config_acks")
                return duration
            raise LinkTimeout(
                f"set_config {key}={text}: no command ACK (navdata state bit 6) after "
                f"{self.params.config_retries} tries of {timeout_s} s ({_describe(self._latest_nav())})"
            )

    def _clear_ack(self, timeout_s: float, key: str) -> None:
        """CTRL 5 every ctrl_ack_interval_s until a fresh packet shows bit 6 clear."""
        deadline = self._clock() + timeout_s
        latest = self._latest_nav()
        if latest is not None and not (latest.state & DroneState.COMMAND_ACK):
            return
        while True:
            after = self._nav_index
            self._send_queued([at.ctrl(5)], wait=False)
            try:
                self._wait_navdata(
                    lambda nav: not (nav.state & DroneState.COMMAND_ACK),
                    self.params.ctrl_ack_interval_s,
                    "",
                    after_index=after,
                )
                return
            except LinkTimeout:
                if self._clock() > deadline:
                    raise LinkTimeout(
                        f"set_config {key}: command ACK bit 6 did not clear within {timeout_s} s of CTRL 5"
                    ) from None

    # ---------------------------------------------------------------- AT sender

    def _set_control(self, takeoff: bool | None = None, emergency: bool | None = None, pilot: PilotCommand | None = None) -> None:
        with self._at_lock:
            if takeoff is not None:
                self._ref_takeoff = takeoff
            if emergency is not None:
                self._ref_emergency = emergency
            if pilot is not None:
                self._pilot = pilot
        self._flush(wait=True)

    def _send_queued(self, commands: list, wait: bool = True) -> None:
        with self._at_lock:
            if len(self._queued) > 256:
                raise LinkError("AT queue full: the sender thread is not running")
            self._queued.extend(commands)
        self._flush(wait=wait)

    def _flush(self, wait: bool) -> None:
        """Wake the sender now; with wait, return once it has sent a cycle started after this call."""
        self._require_started()
        with self._at_lock:
            target = self._sent_cycles + 1
            self._flush_requested = True
            self._at_lock.notify_all()
            if not wait:
                return
            deadline = time.monotonic() + 1.0
            while self._sent_cycles < target and not self._stop.is_set():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise LinkError("AT sender thread not responding")
                self._at_lock.wait(remaining)

    def _at_loop(self) -> None:
        interval = self.params.at_interval_s
        next_periodic = self._clock()
        while not self._stop.is_set():
            with self._at_lock:
                while not self._flush_requested and not self._stop.is_set():
                    remaining = next_periodic - self._clock()
                    if remaining <= 0:
                        break
                    self._at_lock.wait(min(remaining, interval))
                if self._stop.is_set():
                    return
                self._flush_requested = False
                commands: list[at.AtCommand] = []
                if self._comwdg_pending:
                    self._comwdg_pending = False
                    commands.append(at.comwdg())
                    self._bump("comwdg_sent")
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
            with self._at_lock:
                self._sent_cycles += 1
                self._at_lock.notify_all()

    def _send_datagrams(self, encoded: list[bytes]) -> None:
        try:
            datagrams = at.pack_datagrams(encoded)
        except Exception:
            log.exception("AT packing failed for %r", encoded)
            self._bump("at_send_errors")
            return
        for datagram in datagrams:
            try:
                self._at_sock.sendto(datagram, (self._drone_ip, self.at_port))
            except OSError as exc:
                self._bump("at_send_errors")
                log.debug("AT send failed: %s", exc)
                continue
            self._bump("at_datagrams")
            self._tap("at_out", self._clock(), datagram)
        self._bump("at_commands", len(encoded))

    # ---------------------------------------------------------------- navdata

    def _latest_nav(self) -> Navdata | None:
        with self._nav_cond:
            return None if self._latest_navdata is None else self._latest_navdata[0]

    def _refuse_in_callback(self, what: str) -> None:
        # A subscriber calling a blocking command would wait for the very thread it is running on.
        if threading.current_thread() in self._threads:
            raise LinkError(f"{what}: blocking link calls cannot be made from a navdata or frame callback")

    def _require_started(self) -> None:
        if not self._started or self._stop.is_set():
            raise LinkError("link not running: use it inside `with ArDroneLink(...)` (or call start())")

    def _require_navdata(self, what: str) -> Navdata:
        self._require_started()
        navdata = self._latest_nav()
        if navdata is None:
            raise LinkError(f"{what}: no navdata from {self.host}:{self.navdata_port} yet")
        return navdata

    def _wait_navdata(
        self,
        predicate: Callable[[Navdata], bool],
        timeout_s: float,
        message: str,
        after_index: int | None = None,
    ) -> Navdata:
        """The first accepted packet (after `after_index`, else the latest one too) meeting predicate."""
        self._refuse_in_callback("waiting for navdata")
        deadline = self._clock() + timeout_s
        with self._nav_cond:
            seen = self._nav_index if after_index is None else after_index
            if after_index is None and self._latest_navdata is not None:
                seen -= 1  # the latest packet counts
            while True:
                if self._nav_index > seen and self._latest_navdata is not None:
                    seen = self._nav_index
                    navdata = self._latest_navdata[0]
                    if predicate(navdata):
                        return navdata
                remaining = deadline - self._clock()
                if remaining <= 0 or self._stop.is_set():
                    raise LinkTimeout(f"{message} ({_describe(self._latest_navdata and self._latest_navdata[0])})")
                self._nav_cond.wait(min(remaining, 0.05))

    def _navdata_loop(self) -> None:
        sock = self._nav_sock
        last_heard = self._send_wake_up()
        while not self._stop.is_set():
            try:
                data, address = sock.recvfrom(65536)
            except socket.timeout:
                data = None
            except OSError:
                if self._stop.is_set():
                    return
                data = None
                time.sleep(0.01)
            now = self._clock()
            if data is not None:
                if address[0] != self._drone_ip:
                    self._bump("navdata_foreign")
                else:
                    last_heard = now
                    try:
                        self._handle_navdata(data, now)
                    except Exception:  # a subscriber or a codec bug must not stop navdata
                        self._bump("navdata_malformed")
                        log.exception("navdata handling failed")
            if now - last_heard >= self.params.navdata_wake_after_s:
                last_heard = self._send_wake_up()

    def _send_wake_up(self) -> float:
        try:
            self._nav_sock.sendto(WAKE_UP, (self._drone_ip, self.navdata_port))
        except OSError as exc:
            log.debug("navdata wake-up failed: %s", exc)
        self._bump("navdata_wakeups")
        return self._clock()

    def _handle_navdata(self, data: bytes, now: float) -> None:
        self._tap("navdata_in", now, data)
        try:
            navdata = parse_navdata(data)
        except BadChecksum:
            self._bump("navdata_checksum_failures")
            return
        except NavdataError:
            self._bump("navdata_malformed")
            return
        if navdata.state & DroneState.COM_WATCHDOG:
            # The drone missed our commands: it may restart its numbering; answer with COMWDG.
            with self._nav_cond:
                self._last_sequence = 0
            with self._at_lock:
                if not self._comwdg_pending:
                    self._comwdg_pending = True
                    self._flush_requested = True
                    self._at_lock.notify_all()
        with self._nav_cond:
            sequence = navdata.sequence
            if sequence <= self._last_sequence:
                self._stale_streak += 1
                if self._stale_streak < self.params.navdata_stale_restart_count:
                    stale = True
                else:
                    stale = False
                    self._bump("navdata_sequence_restarts")
            else:
                stale = False
            if stale:
                self._bump("navdata_stale")
                return
            # Losses count against the last accepted number, across COM_WATCHDOG resets too.
            if self._last_counted > 0 and sequence > self._last_counted:
                self._bump("navdata_lost", min(sequence - self._last_counted - 1, 1000))
            self._stale_streak = 0
            self._last_sequence = sequence
            self._last_counted = sequence
            if self._latest_navdata is not None:
                self._nav_intervals.add(now - self._latest_navdata[1])
            self._latest_navdata = (navdata, now)
            self._nav_index += 1
            self._nav_cond.notify_all()
        self._bump("navdata_packets")
        if self._connected and navdata.state & DroneState.NAVDATA_BOOTSTRAP and not self._rebootstrapping:
            self._rebootstrapping = True
            threading.Thread(target=self._leave_bootstrap_again, name="ardrone-rebootstrap", daemon=True).start()
        for callback in self._navdata_taps:
            try:
                callback(navdata, now)
            except Exception:
                self._bump("callback_errors")
                log.exception("navdata subscriber %r failed", callback)

    # ---------------------------------------------------------------- video

    def _video_loop(self) -> None:
        from autoland.ardrone.pave import PaveSplitter

        params = self.params
        while not self._stop.is_set():
            try:
                sock = socket.create_connection((self._drone_ip, self.video_port), timeout=params.video_connect_timeout_s)
            except OSError as exc:
                log.debug("video connect failed: %s", exc)
                self._stop.wait(max(params.video_reconnect_delay_s, 0.05))
                continue
            self._bump("video_connects")
            with self._video_cond:
                self._video_generation += 1
                generation = self._video_generation
            splitter = PaveSplitter(max_payload_bytes=params.video_max_payload_bytes)
            try:
                self._receive_video(sock, splitter, generation)
            finally:
                sock.close()
                self._bump("video_resyncs", splitter.resyncs)
                self._bump("video_disconnects")
            self._stop.wait(params.video_reconnect_delay_s)

    def _receive_video(self, sock: socket.socket, splitter, generation: int) -> None:
        sock.settimeout(0.1)
        last_data = self._clock()
        while not self._stop.is_set():
            try:
                chunk = sock.recv(65536)
            except socket.timeout:
                if self._clock() - last_data > self.params.video_silence_timeout_s:
                    log.info("video silent for %.1f s: reconnecting", self.params.video_silence_timeout_s)
                    return
                continue
            except OSError:
                return
            if not chunk:
                return  # the drone closed the connection
            now = self._clock()
            last_data = now
            self._bump("video_bytes", len(chunk))
            self._tap("video_in", now, chunk)
            try:
                frames = splitter.feed(chunk)
            except Exception:  # the splitter resyncs by itself; this is a codec bug: keep going
                log.exception("PaVE splitter failed")
                return
            if frames:
                self._queue_frames(frames, now, generation)

    def _queue_frames(self, frames: list, t_recv_s: float, generation: int) -> None:
        dropped = 0
        with self._video_cond:
            pending = self._pending_frames
            for frame in frames:
                pending.append((frame, t_recv_s, generation))
            # Bounded backlog: drop whole frames from the front up to the next IDR.
            while len(pending) > self.params.video_max_pending_frames:
                pending.popleft()
                dropped += 1
                while pending and not pending[0][0].is_idr:
                    pending.popleft()
                    dropped += 1
            self._video_cond.notify_all()
        self._bump("video_frames_received", len(frames))
        if dropped:
            self._bump("video_frames_dropped", dropped)

    def _decode_loop(self) -> None:
        from autoland.ardrone.h264 import H264Decoder

        decoder = None
        generation = 0
        while not self._stop.is_set():
            with self._video_cond:
                while not self._pending_frames and not self._stop.is_set():
                    self._video_cond.wait(0.1)
                if self._stop.is_set():
                    break
                batch = list(self._pending_frames)
                self._pending_frames.clear()
            # Latest frame wins: several frames waiting means we are behind; start at the newest IDR.
            newest_idr = max((i for i, (frame, _, _) in enumerate(batch) if frame.is_idr), default=0)
            if newest_idr > 0:
                self._bump("video_frames_dropped", newest_idr)
                batch = batch[newest_idr:]
            published = None
            for frame, t_recv_s, frame_generation in batch:
                if frame_generation != generation or decoder is None:
                    decoder = H264Decoder()  # a new connection is a new stream
                    generation = frame_generation
                if not frame.payload:
                    continue  # advertisement frames carry no data
                errors_before = decoder.errors
                images = decoder.decode(frame.payload)
                if decoder.errors != errors_before:
                    self._bump("video_decode_errors", decoder.errors - errors_before)
                if images:
                    self._bump("video_frames_decoded", len(images))
                    published = (images[-1], frame, t_recv_s)
            if published is not None:
                self._publish_frame(*published)

    def _publish_frame(self, gray: np.ndarray, frame, t_recv_s: float) -> None:
        now = self._clock()
        video_frame = VideoFrame(
            gray=gray,
            t_recv_s=t_recv_s,
            t_decoded_s=now,
            frame_number=int(frame.frame_number),
            timestamp_ms=int(frame.timestamp_ms),
            is_idr=bool(frame.is_idr),
        )
        with self._video_cond:
            self._latest_frame = video_frame
            self._video_latency.add(now - t_recv_s)
            self._frame_times.add(now)
            self._video_cond.notify_all()
        for callback in self._frame_taps:
            try:
                callback(video_frame)
            except Exception:
                self._bump("callback_errors")
                log.exception("frame subscriber %r failed", callback)
