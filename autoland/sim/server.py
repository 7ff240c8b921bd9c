"""SimDroneServer: the simulated AR.Drone 2.0 on the network, a thin real-time adapter over SimWorld.

The world is pure and knows nothing of time passing; this adapter steps it with the wall clock on
its own thread and speaks the drone's protocol (docs/protocol.md) on three sockets:

- AT (UDP): taken only from the first controller's IP address (as the real drone does; others
  are counted and ignored); commands parsed one by one with the sequence rules (a seq not above
  the last is ignored, seq 1 resets); REF, PCMD, PCMD_MAG, FTRIM, CONFIG (+ command ACK bit, CTRL 5),
  CONFIG_IDS, COMWDG. Silence sets state bit 30 after 50 ms and, after `com_watchdog_s`, the
  drone hovers and then lands by itself.
- navdata (UDP): a short datagram is a wake-up and names the client, which keeps the stream: a
  wake-up from another address takes it over only while no controller is commanding the drone
  (no AT for `com_watchdog_s`); 24-byte bootstrap packets
  until general:navdata_demo is configured, then demo (~15 Hz) or full (~200 Hz, honouring
  general:navdata_options) packets, each with the true state word and checksum.
- video (TCP): the camera chosen by video:video_channel encoded as real H.264 (libx264 baseline,
  zero latency, an IDR every `video_gop` frames) behind 64-byte PaVE headers.

Faults (`SimFaults`, seeded): navdata and AT loss, extra navdata and video latency with jitter,
video stalls and dropped video connections, ultrasound glitches (handed to the world's sensor
model) and a drone restart (`restart()` or `restart_at_s`). Nothing received can stop a thread.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import queue
import random
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TypeVar, cast

from autoland.ardrone import at
from autoland.ardrone.h264 import H264Encoder
from autoland.ardrone.pave import FRAME_TYPE_IDR, FRAME_TYPE_P, encode_pave
from autoland.ardrone.states import AIRBORNE_CTRL_STATES, CtrlState, DroneState, ctrl_state_of
from autoland.sim import server_navdata
from autoland.sim.server_config import config_file_text
from autoland.sim.server_params import ServerParams, SimFaults
from autoland.sim.server_video import FrontView, macroblock_ceil
from autoland.types import FlightAction, PilotCommand

log = logging.getLogger(__name__)

# Control states in which the firmware's motors hold it up: a REF without bit 9, or a lost link, lands it.
_MOTORS_UP = AIRBORNE_CTRL_STATES | {CtrlState.TAKING_OFF}

# Bits a healthy firmware always shows (real captures: 0x0f800000 plus camera ready).
_HEALTHY_BITS = (
    DroneState.CAMERA_READY
    | DroneState.PIC_VERSION_OK
    | DroneState.ATCODEC_THREAD
    | DroneState.NAVDATA_THREAD
    | DroneState.VIDEO_THREAD
    | DroneState.ACQUISITION_THREAD
)
_PROTOCOL_BITS = (
    DroneState.COMMAND_ACK
    | DroneState.NAVDATA_DEMO
    | DroneState.NAVDATA_BOOTSTRAP
    | DroneState.COM_LOST
    | DroneState.COM_WATCHDOG
)
_ACTION_REPEAT_S = 1.0
_MALFORMED_LOG_INTERVAL_S = 1.0  # at most one log line per second for malformed AT commands
_MALFORMED_LOG_BYTES = 60  # of the offending command, in that line
_CONTROL_MAX_CLIENTS = 8
MAX_WAKE_UP_BYTES = 8  # longer datagrams to the navdata port are garbage, not wake-ups


@dataclass
class ServerStats:
    """Counters since start (read a copy through `SimDroneServer.stats`)."""

    at_datagrams: int = 0
    at_keepalives: int = 0  # datagrams from the controller that kept the link alive, well-formed or not
    at_commands: int = 0
    at_stale: int = 0  # seq not above the last: ignored
    at_malformed: int = 0  # commands that did not parse
    at_unknown: int = 0  # well-formed commands this drone does not implement
    at_lost_fault: int = 0  # datagrams dropped by the at_loss fault
    configs: int = 0
    navdata_wakeups: int = 0
    navdata_wakeups_refused: int = 0  # from another address than the client's while it is in control
    at_foreign: int = 0  # AT datagrams from another IP than the first controller's: ignored
    navdata_garbage: int = 0
    navdata_sent: int = 0
    navdata_lost_fault: int = 0
    navdata_send_errors: int = 0
    video_clients: int = 0  # connections accepted
    video_frames: int = 0  # access units encoded
    video_frames_dropped: int = 0  # not sent to a slow client (dropped to the next IDR)
    video_stalls: int = 0
    video_connections_dropped: int = 0
    com_watchdog_hovers: int = 0
    com_watchdog_landings: int = 0
    world_steps: int = 0
    thread_restarts: int = 0  # a thread's loop raised (a bug) and was started again
    drone_restarts: int = 0  # the simulated firmware rebooted (restart() or the restart_at_s fault)
    at_while_restarting: int = 0  # AT datagrams that arrived while it was rebooting: ignored
    control_clients: int = 0  # TCP connections accepted on the control port (config file)
    config_requests: int = 0  # AT*CTRL=seq,4,0
    config_dumps_sent: int = 0  # configuration files written to a control connection
    world_behind_s: float = 0.0  # simulated time not caught up after stalls of the stepping thread


class _DelayLine:
    """Sends callables at their due time on one thread (extra latency and jitter)."""

    def __init__(self, name: str, clock: Callable[[], float]) -> None:
        self._clock = clock
        self._heap: list = []
        self._order = itertools.count()
        self._cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, due_s: float, action: Callable[[], None]) -> None:
        with self._cond:
            if len(self._heap) > 10000:  # bounded: a client that stopped reading loses data
                return
            heapq.heappush(self._heap, (due_s, next(self._order), action))
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._stop and (not self._heap or self._heap[0][0] > self._clock()):
                    timeout = 0.05 if not self._heap else min(0.05, self._heap[0][0] - self._clock())
                    self._cond.wait(max(timeout, 0.0))
                if self._stop:
                    return
                _, _, action = heapq.heappop(self._heap)
            try:
                action()
            except Exception:
                log.exception("delayed send failed")


class _VideoClient:
    """One TCP viewer: a bounded queue of PaVE frames and a thread writing them."""

    def __init__(self, sock: socket.socket, address, server: SimDroneServer) -> None:
        self.sock = sock
        self.address = address
        self._server = server
        self._queue: queue.Queue = queue.Queue(maxsize=server.params.video_client_queue_frames)
        self._waiting_for_idr = True  # a viewer starts on an IDR, and restarts on one after drops
        self._last_due = 0.0
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"sim-video-client-{address}", daemon=True)
        self._thread.start()

    def offer(self, data: bytes, is_idr: bool, due_s: float) -> None:
        if self.closed.is_set():
            return
        if self._waiting_for_idr and not is_idr:
            return
        due_s = max(due_s, self._last_due)  # a TCP stream keeps its order whatever the jitter
        try:
            self._queue.put_nowait((due_s, data))
            self._last_due = due_s
            self._waiting_for_idr = False
        except queue.Full:
            self._waiting_for_idr = True
            self._server._bump("video_frames_dropped")

    def close(self) -> None:
        if not self.closed.is_set():
            self.closed.set()
            try:
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()

    def _run(self) -> None:
        clock = self._server._clock
        try:
            while not self.closed.is_set():
                try:
                    due_s, data = self._queue.get(timeout=0.1)
                except queue.Empty:
                    continue
                delay = due_s - clock()
                if delay > 0 and self.closed.wait(delay):
                    return
                self.sock.sendall(data)
        except OSError as exc:
            log.debug("video client %s gone: %s", self.address, exc)
        finally:
            self.close()


_T = TypeVar("_T")


def _started(part: _T | None) -> _T:
    """A socket or delay line that exists once the server is started."""
    if part is None:
        raise RuntimeError("server not started")
    return part


class SimDroneServer:
    """Serve `world` as an AR.Drone 2.0 on `host` (ports 0 = ephemeral; `.ports` tells the real ones).

    Context-managed (`with SimDroneServer(world, params=config.server) as server:`) or `start()` / `stop()`.
    """

    def __init__(
        self,
        world,
        host: str = "127.0.0.1",
        at_port: int = 0,
        navdata_port: int = 0,
        video_port: int = 0,
        *,
        control_port: int = 0,
        params: ServerParams,
        faults: SimFaults | None = None,
        clock: Callable[[], float] = time.monotonic,
        video: bool = True,
    ) -> None:
        config = getattr(world, "config", None)
        self.world = world
        self.params = params
        self.host = host
        self._requested_ports = (at_port, navdata_port, video_port)
        self._requested_control_port = control_port
        self._clock = clock
        self._video_enabled = video
        self._camera_width_px = getattr(getattr(config, "camera", None), "width_px", 640)
        self._camera_height_px = getattr(getattr(config, "camera", None), "height_px", 360)
        self._faults = params.faults if faults is None else faults
        self._seed_faults(self._faults)
        self.world.set_sensor_faults(self._faults.altitude_glitch_every_s, self._faults.altitude_glitch_m)
        self._restart_due = math.inf  # clock time of the restart_at_s fault
        self._down_until = -math.inf  # rebooting until then: no navdata, AT ignored

        self._lock = threading.RLock()  # the world and the protocol state below
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._stats = ServerStats()
        self._stats_lock = threading.Lock()
        self._started = False

        self._reset_protocol()
        self._nav_client = None
        self._controller_ip: str | None = None  # the first AT sender's address; AT from others is ignored
        self._malformed_logged_t = -math.inf  # AT thread only
        self._malformed_suppressed = 0
        self._stall_until = 0.0
        self._frames_encoded = 0
        self._last_frame_bytes = 0
        self._at_sock: socket.socket | None = None
        self._nav_sock: socket.socket | None = None
        self._video_sock: socket.socket | None = None
        self._control_sock: socket.socket | None = None
        self._config_dump: bytes | None = None  # the file asked for by the last CTRL 4
        self._config_dump_serial = 0  # counts CTRL 4 requests (under _lock)
        self._navdata_builder = server_navdata.FullNavdataBuilder()
        self._video_clients: list[_VideoClient] = []
        self._clients_lock = threading.Lock()
        self._nav_delay: _DelayLine | None = None

    def _reset_protocol(self) -> None:
        """The firmware's protocol state as it boots (the server's start and a drone restart)."""
        params = self.params
        self._last_at_seq = 0
        self._last_command_t: float | None = None
        self._command_ack = False
        self._bootstrap = True
        self._navdata_demo = True
        self._navdata_options: int | None = None  # general:navdata_options, None until a client sets it
        self._last_pcmd: tuple[int, PilotCommand, float] | None = None  # (seq, command, clock time)
        self._last_ref_seq = 0
        self._video_channel: int = params.video_channel_default
        self._config_ids: tuple[str, ...] | None = None
        self._config_values: dict[str, str] = {}
        self._ref_emergency_level = False
        self._takeoff_armed = True  # bit 9 must be released after a watchdog landing or emergency
        self._com_watchdog = True  # state bit 30: latched by silence, cleared by COMWDG
        self._lost_com_since: float | None = None
        self._lost_com_landing = False
        self._nav_sequence = 0
        self._last_action: tuple[FlightAction, float] = (FlightAction.NONE, -math.inf)

    # ---------------------------------------------------------------- lifecycle

    def __enter__(self) -> SimDroneServer:
        self.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()

    def start(self) -> None:
        if self._started:
            raise RuntimeError("server already started")
        self._started = True
        at_port, navdata_port, video_port = self._requested_ports
        try:
            self._at_sock = self._udp(at_port)
            self._nav_sock = self._udp(navdata_port)
            if self._video_enabled:
                self._video_sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                self._video_sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self._video_sock.bind((self.host, video_port))
                self._video_sock.listen(4)
                self._video_sock.settimeout(0.1)
            self._control_sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._control_sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._control_sock.bind((self.host, self._requested_control_port))
            self._control_sock.listen(4)
            self._control_sock.settimeout(0.1)
        except OSError:
            self._close_sockets()
            raise
        if self._video_enabled:
            _ = self.world.renderer  # built now (~0.3 s), not under the lock when a client picks the bottom camera
        self._nav_delay = _DelayLine("sim-navdata-delay", self._clock)
        self._restart_due = self._schedule(self._faults.restart_at_s)
        workers = [("at", self._at_loop), ("navdata-rx", self._navdata_rx_loop), ("world", self._world_loop),
                   ("control", self._control_loop)]
        if self._video_enabled:
            workers += [("video-accept", self._accept_loop), ("video", self._video_loop)]
        for name, target in workers:
            thread = threading.Thread(target=self._guard(target), name=f"sim-{name}", daemon=True)
            self._threads.append(thread)
            thread.start()

    def _udp(self, port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # no SO_REUSEADDR: a taken port is an error
        sock.bind((self.host, port))
        sock.settimeout(0.1)
        return sock

    def _guard(self, target: Callable[[], None]) -> Callable[[], None]:
        """Run `target` until stop; a bug that escapes it restarts it rather than silence the drone."""

        def run() -> None:
            while not self._stop.is_set():
                try:
                    target()
                    return
                except Exception:
                    if self._stop.is_set():
                        return
                    log.exception("simulated drone thread %s failed: restarting it", threading.current_thread().name)
                    self._bump("thread_restarts")
                    self._stop.wait(0.1)

        return run

    def stop(self) -> None:
        self._stop.set()
        with self._clients_lock:
            clients, self._video_clients = self._video_clients, []
        for client in clients:
            client.close()
        for thread in self._threads:
            thread.join(timeout=3.0)
        self._threads.clear()
        if self._nav_delay is not None:
            self._nav_delay.close()
        self._close_sockets()

    def _close_sockets(self) -> None:
        for sock in (self._at_sock, self._nav_sock, self._video_sock, self._control_sock):
            if sock is not None:
                sock.close()

    @property
    def ports(self) -> dict[str, int]:
        """{"at": .., "navdata": .., "video": .., "control": ..}: the bound ports (after start())."""
        ports = {"at": _started(self._at_sock).getsockname()[1], "navdata": _started(self._nav_sock).getsockname()[1]}
        ports["video"] = self._video_sock.getsockname()[1] if self._video_sock is not None else 0
        ports["control"] = _started(self._control_sock).getsockname()[1]
        return ports

    @property
    def stats(self) -> ServerStats:
        with self._stats_lock:
            return replace(self._stats)

    def _bump(self, name: str, by: int = 1) -> None:
        with self._stats_lock:
            setattr(self._stats, name, getattr(self._stats, name) + by)

    # ---------------------------------------------------------------- faults

    def _seed_faults(self, faults: SimFaults) -> None:
        # One stream per use, so turning one fault on does not change another's draws.
        self._rng_navdata = random.Random(f"{faults.seed}:navdata")
        self._rng_at = random.Random(f"{faults.seed}:at")
        self._rng_video = random.Random(f"{faults.seed}:video")

    @property
    def faults(self) -> SimFaults:
        return self._faults

    def set_faults(self, faults: SimFaults) -> None:
        """Change the fault knobs while serving (the draws restart from the new seed; restart_at_s
        and the glitch period count from now)."""
        with self._lock:
            self._faults = faults
            self._seed_faults(faults)
            self.world.set_sensor_faults(faults.altitude_glitch_every_s, faults.altitude_glitch_m)
            if self._started:
                self._restart_due = self._schedule(faults.restart_at_s)

    def restart(self, downtime_s: float | None = None) -> None:
        """The drone reboots, as after a brown-out: the motors stop at once (in the air it falls), no
        navdata and no AT handling for `downtime_s` (default: the restart_downtime_s fault), then it
        is back landed, in bootstrap navdata, with its sequence numbers, config and navdata client
        reset: a wake-up is needed again, and a REF with the takeoff bit set takes it off."""
        downtime_s = self._faults.restart_downtime_s if downtime_s is None else downtime_s
        if not (math.isfinite(downtime_s) and downtime_s >= 0.0):
            raise ValueError(f"restart: downtime_s must be a finite number >= 0, got {downtime_s!r}")
        with self._lock:
            self.world.reboot()
            self._reset_protocol()
            self._nav_client = None
            self._controller_ip = None
            self._down_until = self._clock() + downtime_s
            self._stall_until = max(self._stall_until, self._down_until)
        self._bump("drone_restarts")
        self.drop_video_connections()
        log.info("simulated drone restarting: silent for %.1f s", downtime_s)

    @property
    def restarting(self) -> bool:
        """True while the simulated firmware reboots."""
        return self._clock() < self._down_until

    def stall_video(self, duration_s: float) -> None:
        """Send no video for `duration_s` (the connection stays open)."""
        with self._lock:
            self._stall_until = max(self._stall_until, self._clock() + duration_s)
        self._bump("video_stalls")

    def drop_video_connections(self) -> int:
        """Close every video connection, as a flaky Wi-Fi would; returns how many."""
        with self._clients_lock:
            clients, self._video_clients = self._video_clients, []
        self._bump("video_connections_dropped", len(clients))
        for client in clients:
            client.close()
        return len(clients)

    # ---------------------------------------------------------------- protocol views

    @property
    def video_channel(self) -> int:
        with self._lock:
            return self._video_channel

    @property
    def navdata_mode(self) -> str:
        """"bootstrap", "demo" or "full"."""
        with self._lock:
            if self._bootstrap:
                return "bootstrap"
            return "demo" if self._navdata_demo else "full"

    @property
    def truth(self):
        """The world's SimTruth now, read under the server's lock (the world is not thread-safe)."""
        with self._lock:
            return self.world.truth

    @property
    def touchdown(self):
        with self._lock:
            return self.world.touchdown

    @property
    def takeoffs(self) -> list[float]:
        """World times at which the motors started for a takeoff."""
        with self._lock:
            return list(self.world.takeoffs)

    @property
    def touchdowns(self) -> list:
        """Every Touchdown of the world so far, oldest first."""
        with self._lock:
            return list(self.world.touchdowns)

    @property
    def config_values(self) -> dict[str, str]:
        """Every CONFIG received, last value per key."""
        with self._lock:
            return dict(self._config_values)

    # ---------------------------------------------------------------- AT

    def _at_loop(self) -> None:
        sock = _started(self._at_sock)
        while not self._stop.is_set():
            try:
                data, (sender_ip, _) = sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            self._bump("at_datagrams")
            if self.restarting:
                self._bump("at_while_restarting")
                continue
            with self._lock:
                if self._controller_ip is None:
                    self._controller_ip = sender_ip
                foreign = sender_ip != self._controller_ip
            if foreign:
                self._bump("at_foreign")
                continue
            with self._lock:
                lost = self._faults.at_loss > 0 and self._rng_at.random() < self._faults.at_loss
            if lost:
                self._bump("at_lost_fault")
                continue
            self._keep_link_alive()
            self._handle_at_datagram(data)

    def _keep_link_alive(self) -> None:
        """Any datagram from the controller refreshes the com watchdog, whether its commands parse
        or not (a keep-alive like `AT*COMWDG=5,` or a stale sequence still shows the link is up)."""
        with self._lock:
            self._last_command_t = self._clock()
            if self._lost_com_since is not None:  # the link is back
                self._lost_com_since = None
                self._lost_com_landing = False
        self._bump("at_keepalives")

    def _handle_at_datagram(self, data: bytes) -> None:
        if len(data) > at.MAX_DATAGRAM_BYTES:
            self._bump("at_malformed")  # the drone drops an oversize datagram whole
            return
        pieces = data.split(b"\r")
        if pieces[-1]:
            self._bump("at_malformed")  # an unterminated tail is not a command
            self._log_malformed(pieces[-1], at.AtError("no \\r terminator"))
        for piece in pieces[:-1]:
            if not piece:
                continue
            try:
                (command,) = at.parse_at_datagram(piece + b"\r")
            except (at.AtError, ValueError) as exc:
                self._bump("at_malformed")
                self._log_malformed(piece, exc)
                continue
            try:
                self._handle_command(command)
            except Exception as exc:  # a bad argument, whatever the handler made of it: one line, not a traceback
                self._bump("at_malformed")
                self._log_malformed(piece, exc)

    def _log_malformed(self, piece: bytes, exc: Exception) -> None:
        """One line per malformed command, at most one a second; the line counts the ones left out."""
        now = self._clock()
        if now - self._malformed_logged_t < _MALFORMED_LOG_INTERVAL_S:
            self._malformed_suppressed += 1
            return
        suppressed, self._malformed_suppressed = self._malformed_suppressed, 0
        self._malformed_logged_t = now
        shown = piece[:_MALFORMED_LOG_BYTES] + (b"..." if len(piece) > _MALFORMED_LOG_BYTES else b"")
        since = f" ({suppressed} more since the last line)" if suppressed else ""
        log.warning("malformed AT command %r ignored: %s: %s%s", shown, type(exc).__name__, exc, since)

    def _handle_command(self, command: at.ParsedAtCommand) -> None:
        with self._lock:
            if command.seq == 1:
                self._last_at_seq = 0  # seq 1 resets the drone's counter
            if command.seq <= self._last_at_seq:
                self._bump("at_stale")
                return
            self._last_at_seq = command.seq
            self._bump("at_commands")
            handler = getattr(self, f"_at_{command.name.lower()}", None)
            if handler is None:
                self._bump("at_unknown")
                return
            handler(command)

    def _in_control(self) -> bool:
        """Whether a controller is commanding the drone (an AT command within com_watchdog_s). Under _lock."""
        last = self._last_command_t
        return last is not None and self._clock() - last <= self.params.com_watchdog_s

    def _int_args(self, command: at.ParsedAtCommand, count: int) -> tuple[int, ...]:
        if len(command.args) < count or not all(isinstance(a, int) for a in command.args[:count]):
            raise at.AtError(f"AT*{command.name} needs {count} integer arguments, got {command.args!r}")
        return cast(tuple[int, ...], command.args[:count])

    def _at_ref(self, command: at.ParsedAtCommand) -> None:
        (bits,) = self._int_args(command, 1)
        self._last_ref_seq = command.seq
        takeoff = bool(bits & at.REF_TAKEOFF_BIT)
        emergency = bool(bits & at.REF_EMERGENCY_BIT)
        in_emergency, ctrl = self._world_state()
        rising = emergency and not self._ref_emergency_level
        self._ref_emergency_level = emergency
        if rising:
            # Bit 8 toggles on its rising edge (docs/protocol.md: hold it until bit 31 changes).
            self._act(FlightAction.RESET_EMERGENCY if in_emergency else FlightAction.EMERGENCY, force=True)
            self._takeoff_armed = False
            return
        if not takeoff:
            self._takeoff_armed = True
            if ctrl in _MOTORS_UP:
                self._act(FlightAction.LAND)
        elif (self._takeoff_armed and not emergency and not in_emergency
              and ctrl in (CtrlState.LANDED, CtrlState.LANDING)):
            self._act(FlightAction.TAKEOFF)  # while landing, the world climbs back to a hover

    def _act(self, action: FlightAction, force: bool = False) -> None:
        """world.command(action) once: REF repeats every 30 ms but the world reacts only after its
        command delay, so the same action is not re-issued within `_ACTION_REPEAT_S`."""
        now = self._clock()
        last_action, last_t = self._last_action
        if not force and action == last_action and now - last_t < _ACTION_REPEAT_S:
            return
        self._last_action = (action, now)
        self.world.command(action)

    def _at_pcmd(self, command: at.ParsedAtCommand) -> None:
        _, pilot = at.parsed_pcmd(command)
        self._last_pcmd = (command.seq, pilot, self._clock())
        self.world.pcmd(pilot)

    _at_pcmd_mag = _at_pcmd  # heading arguments are not simulated

    def _at_ftrim(self, command: at.ParsedAtCommand) -> None:
        self.world.flat_trim()

    def _at_calib(self, command: at.ParsedAtCommand) -> None:
        pass  # no magnetometer is simulated: accepted and ignored

    def _at_comwdg(self, command: at.ParsedAtCommand) -> None:
        self._com_watchdog = False

    def _at_config_ids(self, command: at.ParsedAtCommand) -> None:
        self._config_ids = tuple(str(a) for a in command.args)

    def _at_ctrl(self, command: at.ParsedAtCommand) -> None:
        (mode,) = self._int_args(command, 1)
        if mode == at.CTRL_ACK:
            self._command_ack = False
        elif mode == at.CTRL_GET_CONFIG:
            # The file as the firmware holds it now, for the control port's connections.
            text = config_file_text(self.world, self._config_values, self._protocol_config())
            self._config_dump = text.encode("ascii", "replace") + b"\x00"
            self._config_dump_serial += 1
            self._bump("config_requests")

    def _at_config(self, command: at.ParsedAtCommand) -> None:
        key, value = command.args if len(command.args) == 2 else (None, None)
        if not isinstance(key, str) or not isinstance(value, str):
            raise at.AtError(f"AT*CONFIG needs two strings, got {command.args!r}")
        self._bump("configs")
        self._config_values[key] = value
        self._command_ack = True  # the firmware acknowledges every CONFIG (state bit 6)
        if key == "general:navdata_demo":
            self._navdata_demo = value.upper() == "TRUE"
            self._bootstrap = False
        elif key == "general:navdata_options":
            try:
                self._navdata_options = int(value) & 0xFFFFFFFF
            except ValueError:
                log.info("ignored general:navdata_options %r", value)
        elif key == "video:video_channel":
            if value in ("0", "1"):
                self._video_channel = int(value)
        if not self.world.set_config(key, value) and key in server_navdata.FLOWN_CONFIG_KEYS:
            log.info("the simulated firmware refused %s=%s", key, value)

    def _protocol_config(self) -> dict[str, str]:
        """The config keys the server itself holds (under _lock)."""
        return {
            "general:navdata_demo": "TRUE" if self._navdata_demo else "FALSE",
            "general:navdata_options": str(self._options_mask()),
            "video:video_channel": str(self._video_channel),
        }

    def _options_mask(self) -> int:
        """general:navdata_options in effect: the client's, else the firmware's default for the mode
        (demo: DEMO | VISION_DETECT; full: every option, tags 0-27; docs/protocol.md, section 2)."""
        if self._navdata_options is not None:
            return self._navdata_options
        return self.params.navdata_options_default if self._navdata_demo else server_navdata.FULL_MODE_OPTIONS

    # ---------------------------------------------------------------- world and navdata

    def _world_state(self) -> tuple[bool, CtrlState]:
        """(in emergency, control state) as the firmware knows them now (not as reported)."""
        truth = self.world.truth
        return bool(truth.emergency), ctrl_state_of(int(truth.ctrl_state_major))

    def _world_loop(self) -> None:
        params = self.params
        dt = params.world_step_s
        wall_anchor = self._clock()
        sim_anchor = self.world.t_s
        next_navdata = wall_anchor
        while not self._stop.is_set():
            now = self._clock()
            if now >= self._restart_due:  # the restart_at_s fault
                self._restart_due = math.inf
                self.restart()
            with self._lock:
                target = sim_anchor + (now - wall_anchor)
                behind = target - self.world.t_s
                if behind > params.max_catch_up_s:
                    # The thread was starved: let simulated time fall behind rather than jump.
                    skipped = behind - params.max_catch_up_s
                    wall_anchor += skipped
                    target -= skipped
                    with self._stats_lock:
                        self._stats.world_behind_s += skipped
                steps = 0
                while self.world.t_s + dt <= target + 1e-9:
                    self.world.step(dt)
                    steps += 1
                down = now < self._down_until
                if not down:
                    self._check_com_watchdog(now)
                packet = None
                if now >= next_navdata and not down:
                    rate = self._navdata_rate_hz()
                    next_navdata += 1.0 / rate
                    if next_navdata < now - 1.0 / rate:
                        next_navdata = now  # after a stall: no burst of back-dated packets
                    packet = self._navdata_packet()
                client = self._nav_client
            if steps:
                self._bump("world_steps", steps)
            if packet is not None and client is not None:
                self._send_navdata(packet, client, now)
            wait = min(next_navdata, self._clock() + dt) - self._clock()
            if wait > 0:
                self._stop.wait(wait)

    def _navdata_rate_hz(self) -> float:
        if self._bootstrap:
            return self.params.navdata_bootstrap_hz
        return self.params.navdata_demo_hz if self._navdata_demo else self.params.navdata_full_hz

    def _check_com_watchdog(self, now: float) -> None:
        last = self._last_command_t
        silence = math.inf if last is None else now - last
        if silence > self.params.com_watchdog_flag_after_s:
            self._com_watchdog = True
        if last is None or silence <= self.params.com_watchdog_s:
            return
        _, ctrl = self._world_state()
        if self._lost_com_since is None:
            if ctrl in _MOTORS_UP:
                # Link lost: the firmware hovers on its own, then lands.
                self._lost_com_since = now
                self._lost_com_landing = False
                self._takeoff_armed = False
                self.world.pcmd(PilotCommand.hovering())
                self._bump("com_watchdog_hovers")
        elif not self._lost_com_landing and now - self._lost_com_since >= self.params.lost_com_land_after_s:
            self._lost_com_landing = True
            if ctrl in _MOTORS_UP:
                self._act(FlightAction.LAND, force=True)
                self._bump("com_watchdog_landings")

    def _state_word(self, world_state: int) -> int:
        state = (int(world_state) & ~int(_PROTOCOL_BITS)) | int(_HEALTHY_BITS)
        if self._bootstrap:
            state |= DroneState.NAVDATA_BOOTSTRAP
        elif self._navdata_demo:
            state |= DroneState.NAVDATA_DEMO
        if self._command_ack:
            state |= DroneState.COMMAND_ACK
        if self._com_watchdog:
            state |= DroneState.COM_WATCHDOG
        if self._lost_com_since is not None:
            state |= DroneState.COM_LOST
        return int(state) & 0xFFFFFFFF

    def _navdata_packet(self) -> bytes:
        report = self.world.navdata_report()
        self._nav_sequence += 1
        state = self._state_word(int(report.state_word))
        if self._bootstrap:
            return server_navdata.bootstrap_packet(state, self._nav_sequence)
        pcmd = self._last_pcmd
        firmware = server_navdata.FirmwareView(
            t_s=self.world.t_s,
            truth=self.world.truth,
            report=report,
            euler_angle_max_rad=self.world.euler_angle_max_rad,
            control_vz_max_m_s=self.world.control_vz_max_m_s,
            control_yaw_rad_s=self.world.control_yaw_rad_s,
            trim_error_rad=self.world.trim_error_rad,
            hold_height_m=self.world.hold_height_m,
            ground_effect_height_m=self.world.params.flight.ground_effect_height_m,
            pcmd=None if pcmd is None else pcmd[1],
            pcmd_seq=0 if pcmd is None else pcmd[0],
            ref_seq=self._last_ref_seq,
            frames_encoded=self._frames_encoded,
            last_frame_bytes=self._last_frame_bytes,
            gravity_m_s2=self.world.params.flight.gravity_m_s2,
        )
        return self._navdata_builder.packet(
            firmware, state, self._nav_sequence, self._options_mask(), demo_mode=self._navdata_demo
        )

    def _send_navdata(self, packet: bytes, client, now: float) -> None:
        faults = self._faults
        if faults.navdata_loss > 0 and self._rng_navdata.random() < faults.navdata_loss:
            self._bump("navdata_lost_fault")
            return
        delay = faults.navdata_latency_s
        if faults.navdata_jitter_s > 0:
            delay += self._rng_navdata.uniform(0.0, faults.navdata_jitter_s)
        if delay > 0:
            _started(self._nav_delay).put(now + delay, lambda: self._sendto_navdata(packet, client))
        else:
            self._sendto_navdata(packet, client)

    def _sendto_navdata(self, packet: bytes, client) -> None:
        try:
            _started(self._nav_sock).sendto(packet, client)
            self._bump("navdata_sent")
        except OSError as exc:
            self._bump("navdata_send_errors")
            log.debug("navdata send to %s failed: %s", client, exc)

    def _navdata_rx_loop(self) -> None:
        sock = _started(self._nav_sock)
        while not self._stop.is_set():
            try:
                data, address = sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if 0 < len(data) <= MAX_WAKE_UP_BYTES:
                if self.restarting:
                    continue  # nobody listens while the firmware boots
                # A short datagram wakes the drone up; it answers to its source (docs/protocol.md, section 2).
                with self._lock:
                    taken = self._nav_client is not None and address != self._nav_client and self._in_control()
                    if not taken:
                        self._nav_client = address
                self._bump("navdata_wakeups_refused" if taken else "navdata_wakeups")
            else:
                self._bump("navdata_garbage")

    # ---------------------------------------------------------------- control (TCP 5559)

    def _control_loop(self) -> None:
        """Accept control connections and write the configuration file to each open one when
        AT*CTRL=seq,4,0 asks for it (a client connects first, then asks; one whose request came
        before its connection was accepted asks again). What a client writes is read and ignored."""
        listener = _started(self._control_sock)
        listener.settimeout(0.02)  # also the latency of a dump after its request
        clients: list[socket.socket] = []
        served = 0
        try:
            while not self._stop.is_set():
                with self._lock:
                    dump, serial = self._config_dump, self._config_dump_serial
                if serial != served and dump is not None:
                    served = serial
                    clients = [c for c in clients if self._send_config(c, dump)]
                try:
                    sock, _ = listener.accept()
                except TimeoutError:
                    sock = None
                except OSError:
                    if self._stop.is_set():
                        return
                    self._stop.wait(0.05)
                    sock = None
                if sock is not None:
                    self._bump("control_clients")
                    sock.settimeout(1.0)  # a client that does not read for 1 s loses the dump
                    if len(clients) >= _CONTROL_MAX_CLIENTS:
                        clients.pop(0).close()
                    clients.append(sock)
                clients = self._drain(clients)
        finally:
            for client in clients:
                client.close()

    def _send_config(self, sock: socket.socket, data: bytes) -> bool:
        """Write the file; False (the connection closed) if the client is gone."""
        try:
            sock.sendall(data)
        except OSError as exc:
            log.debug("control client gone: %s", exc)
            sock.close()
            return False
        self._bump("config_dumps_sent")
        return True

    @staticmethod
    def _drain(clients: list[socket.socket]) -> list[socket.socket]:
        """Read and drop what the clients sent; the ones that hung up are closed and left out."""
        if not clients:
            return clients
        try:
            readable, _, _ = select.select(clients, [], [], 0.0)
        except (OSError, ValueError):
            readable = clients
        alive = []
        for sock in clients:
            if sock in readable:
                try:
                    data = sock.recv(4096)
                except OSError:
                    data = b""
                if not data:
                    sock.close()
                    continue
            alive.append(sock)
        return alive

    # ---------------------------------------------------------------- video

    def _accept_loop(self) -> None:
        listener = _started(self._video_sock)
        while not self._stop.is_set():
            try:
                sock, address = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(2.0)  # a viewer that stops reading for 2 s is dropped
            client = _VideoClient(sock, address, self)
            with self._clients_lock:
                self._video_clients = [c for c in self._video_clients if not c.closed.is_set()] + [client]
            self._bump("video_clients")

    def _video_loop(self) -> None:
        params = self.params
        width, height = self._camera_width_px, self._camera_height_px
        encoder = H264Encoder(
            width, height, fps=int(round(params.video_fps)), gop=params.video_gop,
            bitrate_kbps=self.world.params.render.video_bitrate_kbps,
        )
        front = FrontView(width, height)
        period = 1.0 / params.video_fps
        frame_number = 0
        next_frame = self._clock()
        next_drop = self._schedule(self._faults.video_drop_every_s)
        next_stall = self._schedule(self._faults.video_stall_every_s)
        while not self._stop.is_set():
            now = self._clock()
            if now < next_frame:
                self._stop.wait(next_frame - now)
                continue
            next_frame += period
            if next_frame < now:  # fell behind: the camera skips frames rather than bunching them
                next_frame = now + period
            faults = self._faults
            if faults.video_drop_every_s > 0 and now >= next_drop:
                self.drop_video_connections()
                next_drop = now + faults.video_drop_every_s
            if faults.video_stall_every_s > 0 and now >= next_stall:
                self.stall_video(faults.video_stall_s)
                next_stall = now + faults.video_stall_every_s
            with self._lock:
                stalled = now < self._stall_until
                channel = self._video_channel
                if not stalled:
                    if channel == 1:
                        frame = self.world.bottom_frame()  # captured video_delay_s ago
                        gray, t_capture_s = frame.gray, frame.t_capture_s
                    else:
                        truth = self.world.truth
                        gray, t_capture_s = front.render(truth.roll_rad, truth.pitch_rad, truth.yaw_rad), truth.t_s
            if stalled:
                continue
            with self._clients_lock:
                clients = [c for c in self._video_clients if not c.closed.is_set()]
            for payload, is_idr in encoder.encode(gray):
                frame_number += 1
                header_fields = dict(
                    payload_size=len(payload),
                    encoded_width=macroblock_ceil(width),
                    encoded_height=macroblock_ceil(height),
                    display_width=width,
                    display_height=height,
                    frame_number=frame_number,
                    timestamp_ms=int(t_capture_s * 1000.0) & 0xFFFFFFFF,
                    frame_type=FRAME_TYPE_IDR if is_idr else FRAME_TYPE_P,
                    stream_id=channel,
                )
                data = encode_pave(payload=payload, **header_fields)
                self._frames_encoded = frame_number
                self._last_frame_bytes = len(payload)
                self._bump("video_frames")
                due = self._clock() + faults.video_latency_s
                if faults.video_jitter_s > 0:
                    due += self._rng_video.uniform(0.0, faults.video_jitter_s)
                for client in clients:
                    client.offer(data, is_idr, due)

    def _schedule(self, every_s: float) -> float:
        return self._clock() + every_s if every_s > 0 else math.inf
