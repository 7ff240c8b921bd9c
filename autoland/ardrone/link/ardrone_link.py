"""ArDroneLink: the station's door to an AR.Drone 2.0, real or simulated (a DroneLink).

A thin adapter over the pure codecs (at, navdata, pave, h264): sockets, threads and the clock
live here and nowhere below. One object per thread (autoland.ardrone.link.*):

- AtSender (UDP 5556): REF + PCMD every `at_interval_s`, queued commands at once;
- NavdataReceiver (UDP 5554): wake-up, the sequence rules, COM_WATCHDOG answers, re-wake;
- VideoReceiver (TCP 5555): connects and reconnects, splits PaVE frames; decodes H.264 on a
  second thread, jumping to the newest IDR when behind (latest frame wins).

This facade holds the protocol's handshakes: connect (navdata, then out of bootstrap through the
config ACK), takeoff, land, emergency and CONFIG, each waiting for navdata to confirm. Every time
comes from the injected `clock` (monotonic by default). Nothing a drone (or anyone on its
network) sends can raise out of a thread: malformed input is counted.

The takeoff bit is set only by `takeoff()`. The link clears it by itself (the drone lands, and a
drone that restarts stays on the floor) when no navdata is accepted for `link_lost_s`, when the
drone is seen restarting (bootstrap navdata or a new numbering), when it is seen landed outside
`takeoff()`, when `takeoff()` fails, and at `close()`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import socket
import threading
import time
from collections.abc import Callable

from autoland.ardrone import at
from autoland.ardrone.config_file import ConfigFileError, parse_config_file
from autoland.ardrone.drone_link import (
    FrameCallback,
    LinkError,
    LinkHealth,
    LinkTimeout,
    NavdataCallback,
    RawTap,
    VideoFrame,
    describe_navdata,
    navdata_airborne,
    navdata_emergency,
    navdata_landed,
)
from autoland.ardrone.link.at_sender import AtSender
from autoland.ardrone.link.common import RawTaps, Tally
from autoland.ardrone.link.config_reader import fetch_config_file
from autoland.ardrone.link.navdata_receiver import NavdataReceiver
from autoland.ardrone.link.video_receiver import VideoReceiver
from autoland.ardrone.navdata import Navdata
from autoland.ardrone.params import LinkParams
from autoland.ardrone.states import DroneState
from autoland.types import PilotCommand

log = logging.getLogger(__name__)

CAMERA_CHANNELS = {"front": 0, "bottom": 1}  # video:video_channel on the 2.0 (docs/protocol.md, section 3)
_JOIN_TIMEOUT_S = 2.0


def _config_value_text(value: object) -> str:
    if isinstance(value, bool):
        return "TRUE" if value else "FALSE"
    if isinstance(value, float):
        return repr(value)
    return str(value)


class ArDroneLink:
    """Context-managed link to one drone; see the module docstring for its threads.

    `with ArDroneLink(params=...) as link:` connects and on exit stops the threads. Leaving the
    block clears the takeoff bit (one REF that tells a flying drone to land) but does not wait for
    the landing: call land() first.
    """

    def __init__(
        self,
        host: str | None = None,
        at_port: int | None = None,
        navdata_port: int | None = None,
        video_port: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        *,
        params: LinkParams,
        video: bool = True,
        control_port: int | None = None,
    ) -> None:
        self.params = params
        self.host = params.host if host is None else host
        self.at_port = params.at_port if at_port is None else at_port
        self.navdata_port = params.navdata_port if navdata_port is None else navdata_port
        self.video_port = params.video_port if video_port is None else video_port
        self.control_port = params.control_port if control_port is None else control_port
        self._drone_ip: str | None = None
        self._clock = clock
        self._video_enabled = video
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._rebootstrapping = False
        self._taking_off = False  # inside takeoff(): a landed drone with the takeoff bit set is expected
        self._tally = Tally()
        self._raw_taps = RawTaps(self._tally)
        self._at = AtSender(params.at_interval_s, clock, self._tally, self._raw_taps, self._stop)
        self._navdata = NavdataReceiver(params, clock, self._tally, self._raw_taps, self._stop,
                                        on_com_watchdog=self._at.request_comwdg, on_bootstrap=self._bootstrap_seen,
                                        on_link_lost=self._link_lost, on_restart=self._restart_seen)
        self._navdata.subscribers = (self._watch_landed,)
        self._video = VideoReceiver(params, clock, self._tally, self._raw_taps, self._stop)
        self._config_lock = threading.Lock()  # one blocking CONFIG in flight (docs/protocol.md, section 1)
        self._config_ack_s: float | None = None

    def clock(self) -> float:
        """The link's time (the injected clock): every receive time is on it."""
        return self._clock()

    # ---------------------------------------------------------------- lifecycle

    def __enter__(self) -> ArDroneLink:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def start(self) -> None:
        """Open the sockets, start the threads, wait for navdata and leave bootstrap."""
        if self._started:
            raise LinkError("link already started")
        self._started = True
        try:
            drone_ip = socket.gethostbyname(self.host)
        except OSError as exc:
            raise LinkError(f"cannot resolve drone host {self.host!r}: {exc}") from None
        self._drone_ip = drone_ip
        self._at.open((drone_ip, self.at_port))
        self._navdata.open((drone_ip, self.navdata_port))
        workers: list[tuple[str, Callable[[], None]]] = [("at-sender", self._at.run), ("navdata", self._navdata.run)]
        if self._video_enabled:
            self._video.open((drone_ip, self.video_port))
            workers += [("video-rx", self._video.receive_loop), ("video-decode", self._video.decode_loop)]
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
        navdata = self._expect(lambda nav: True, timeout,
                               f"no navdata from {self.host}:{self.navdata_port} within {timeout} s")
        if not self._in_configured_mode(navdata):
            self.set_config("general:navdata_demo", self.params.navdata_demo)
            self._expect(self._in_configured_mode, timeout,
                         f"navdata still in bootstrap {timeout} s after general:navdata_demo")
        self._navdata.connected = True

    def _in_configured_mode(self, navdata: Navdata) -> bool:
        want = DroneState.NAVDATA_DEMO if self.params.navdata_demo else DroneState(0)
        return not (navdata.state & DroneState.NAVDATA_BOOTSTRAP) and (navdata.state & DroneState.NAVDATA_DEMO) == want

    def _bootstrap_seen(self) -> None:
        """The drone rebooted into bootstrap while connected: configure navdata again, off the navdata thread."""
        if self._rebootstrapping:
            return
        self._rebootstrapping = True
        threading.Thread(target=self._leave_bootstrap_again, name="ardrone-rebootstrap", daemon=True).start()

    def _link_lost(self) -> None:
        """No navdata for link_lost_s (navdata thread): land, by REF without the takeoff bit."""
        if self._at.disarm_takeoff():
            log.warning("no navdata for %.1f s: takeoff bit cleared (the drone lands)", self.params.link_lost_s)

    def _restart_seen(self) -> None:
        """The drone restarted (navdata thread): it must not take off again unless takeoff() is called."""
        with self._tally as c:
            c.drone_restarts_seen += 1
        if self._at.disarm_takeoff():
            log.warning("the drone restarted: takeoff bit cleared")

    def _watch_landed(self, navdata: Navdata, t_recv_s: float) -> None:
        """A drone landed by itself (its watchdog, a restart) with our takeoff bit still set would
        take off again when it re-arms: clear the bit."""
        if not self._taking_off and navdata_landed(navdata) and self._at.disarm_takeoff():
            log.warning("the drone is landed: takeoff bit cleared")

    def _leave_bootstrap_again(self) -> None:
        try:
            self.set_config("general:navdata_demo", self.params.navdata_demo)
            with self._tally as c:
                c.navdata_rebootstraps += 1
        except LinkError as exc:
            log.warning("could not leave bootstrap again: %s", exc)
        finally:
            self._rebootstrapping = False

    def close(self) -> None:
        """Clear the takeoff bit, stop the threads and close the sockets (idempotent)."""
        if self._started and not self._stop.is_set():
            self._at.disarm_takeoff()
            try:
                self._at.flush(wait=True)  # the REF without the takeoff bit leaves before the sender stops
            except LinkError as exc:
                log.debug("last REF not sent: %s", exc)
        self._stop.set()
        self._at.wake()
        self._video.wake()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=_JOIN_TIMEOUT_S)
        self._threads.clear()
        self._at.close()
        self._navdata.close()

    @property
    def navdata_local_port(self) -> int:
        """The UDP port navdata arrives on (the drone answers the wake-up's source)."""
        port = self._navdata.local_port
        if port is None:
            raise LinkError("link not started")
        return port

    # ---------------------------------------------------------------- subscriptions

    def on_navdata(self, callback: NavdataCallback) -> None:
        """callback(navdata, t_recv_s) on the navdata thread for every accepted packet; keep it short."""
        self._navdata.subscribers = self._navdata.subscribers + (callback,)

    def on_frame(self, callback: FrameCallback) -> None:
        """callback(frame) on the decoder thread for every published frame; a slow one drops frames."""
        self._video.subscribers = self._video.subscribers + (callback,)

    def add_raw_tap(self, callback: RawTap) -> None:
        """callback(channel, t_s, data) for every "navdata_in", "video_in" chunk and "at_out" datagram."""
        self._raw_taps.add(callback)

    def latest_navdata(self) -> tuple[Navdata, float] | None:
        return self._navdata.latest()

    def latest_frame(self) -> VideoFrame | None:
        return self._video.latest()

    def wait_frame(self, timeout_s: float, after_t_recv_s: float | None = None) -> VideoFrame:
        """Block until a frame (received after `after_t_recv_s`, if given) is published."""
        self._refuse_in_callback("wait_frame")
        return self._video.wait(timeout_s, after_t_recv_s,
                                f"no video frame from {self.host}:{self.video_port} within {timeout_s} s")

    @property
    def health(self) -> LinkHealth:
        latest = self._navdata.latest()
        latency, latency_max, fps = self._video.latencies()
        return LinkHealth(
            **dataclasses.asdict(self._tally.snapshot()),
            navdata_age_s=None if latest is None else self._clock() - latest[1],
            navdata_interval_s=self._navdata.interval_s(),
            config_ack_s=self._config_ack_s,
            video_latency_s=latency,
            video_latency_max_s=latency_max,
            video_fps=fps,
            ref_takeoff=self._at.takeoff_bit,
            at_last_sequence=self._at.last_sequence,
        )

    # ---------------------------------------------------------------- guards and waits

    def _refuse_in_callback(self, what: str) -> None:
        # A subscriber calling a blocking command would wait for the very thread it is running on.
        if threading.current_thread() in self._threads:
            raise LinkError(f"{what}: blocking link calls cannot be made from a navdata or frame callback")

    def _require_started(self) -> None:
        if not self._started or self._stop.is_set():
            raise LinkError("link not running: use it inside `with ArDroneLink(...)` (or call start())")

    def _require_navdata(self, what: str) -> Navdata:
        self._require_started()
        navdata = self._navdata.latest_navdata()
        if navdata is None:
            raise LinkError(f"{what}: no navdata from {self.host}:{self.navdata_port} yet")
        return navdata

    def _expect(self, predicate: Callable[[Navdata], bool], timeout_s: float, what: str,
                after_index: int | None = None) -> Navdata:
        """The first accepted packet meeting predicate (the latest one counts unless `after_index`
        is given), else LinkTimeout(what, with the last navdata described)."""
        self._refuse_in_callback("waiting for navdata")
        return self._navdata.wait(predicate, timeout_s, what, after_index)

    def _set_control(self, takeoff: bool | None = None, emergency: bool | None = None,
                     pilot: PilotCommand | None = None) -> None:
        self._require_started()
        self._at.set_control(takeoff, emergency, pilot)

    def _send_queued(self, commands: list[at.AtCommand], wait: bool = True) -> None:
        self._require_started()
        self._at.send_queued(commands, wait)

    # ---------------------------------------------------------------- commands

    def takeoff(self, timeout_s: float | None = None) -> None:
        """Hold REF bit 9 until navdata says airborne; on timeout, land and raise."""
        self._refuse_in_callback("takeoff")
        timeout_s = self.params.takeoff_timeout_s if timeout_s is None else timeout_s
        navdata = self._require_navdata("takeoff")
        if navdata_emergency(navdata):
            raise LinkError("takeoff: the drone is in emergency (navdata state bit 31); call reset_emergency() first")
        if navdata_airborne(navdata):
            return
        self._taking_off = True
        try:
            self._set_control(takeoff=True, emergency=False, pilot=PilotCommand.hovering())
            self._expect(lambda nav: navdata_airborne(nav) or navdata_emergency(nav), timeout_s,
                         f"takeoff: not flying within {timeout_s} s")
        except BaseException:
            self._at.disarm_takeoff()
            raise
        finally:
            self._taking_off = False
        navdata = self._require_navdata("takeoff")
        if navdata_emergency(navdata):
            self._set_control(takeoff=False)
            raise LinkError(f"takeoff: the drone went into emergency ({describe_navdata(navdata)})")

    def land(self, timeout_s: float | None = None) -> None:
        """Clear REF bit 9 (hovering meanwhile) and wait until navdata says landed."""
        self._refuse_in_callback("land")
        timeout_s = self.params.land_timeout_s if timeout_s is None else timeout_s
        self._set_control(takeoff=False, pilot=PilotCommand.hovering())
        self._expect(navdata_landed, timeout_s, f"land: not landed within {timeout_s} s")

    def emergency(self, timeout_s: float | None = None) -> None:
        """Cut the motors: REF bit 8 until navdata shows emergency (bit 31), then release it."""
        timeout_s = self.params.emergency_timeout_s if timeout_s is None else timeout_s
        self._toggle_emergency(want=True, timeout_s=timeout_s, what="emergency")

    def reset_emergency(self, timeout_s: float | None = None) -> None:
        """Leave emergency: REF bit 8 until navdata bit 31 clears, then release it."""
        timeout_s = self.params.emergency_timeout_s if timeout_s is None else timeout_s
        self._toggle_emergency(want=False, timeout_s=timeout_s, what="reset_emergency")

    def _toggle_emergency(self, want: bool, timeout_s: float, what: str) -> None:
        self._refuse_in_callback(what)
        navdata = self._require_navdata(what)
        if navdata_emergency(navdata) == want:
            return
        self._set_control(takeoff=False, emergency=True, pilot=PilotCommand.hovering())
        try:
            self._expect(lambda nav: navdata_emergency(nav) == want, timeout_s,
                         f"{what}: navdata emergency bit not {'set' if want else 'cleared'} within {timeout_s} s")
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
        """FTRIM: only when landed (docs/protocol.md, section 1)."""
        navdata = self._require_navdata("flat_trim")
        if not navdata_landed(navdata):
            raise LinkError(f"flat_trim: only when landed ({describe_navdata(navdata)})")
        self._send_queued([at.ftrim()])

    def select_camera(self, camera: str) -> None:
        """"bottom" or "front": video:video_channel, acknowledged."""
        if camera not in CAMERA_CHANNELS:
            raise ValueError(f"camera must be one of {', '.join(CAMERA_CHANNELS)}, got {camera!r}")
        self.set_config("video:video_channel", CAMERA_CHANNELS[camera])

    def set_config(self, key: str, value: object, timeout_s: float | None = None) -> float:
        """AT*CONFIG with the ACK handshake; returns its duration in seconds.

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
        retries = self.params.config_retries
        commands = []
        if self.params.config_ids is not None:
            commands.append(at.config_ids(*self.params.config_ids))
        commands.append(at.config(key, text))
        with self._config_lock:
            started = self._clock()
            self._clear_ack(timeout_s * retries, key)
            for _ in range(retries):
                after = self._navdata.index
                self._send_queued(commands, wait=False)
                try:
                    self._expect(lambda nav: bool(nav.state & DroneState.COMMAND_ACK), timeout_s, "", after_index=after)
                except LinkTimeout:
                    continue
                self._clear_ack(timeout_s * retries, key)
                duration = self._clock() - started
                self._config_ack_s = duration
                with self._tally as c:
                    c.config_acks += 1
                return duration
            raise LinkTimeout(
                f"set_config {key}={text}: no command ACK (navdata state bit 6) after "
                f"{retries} tries of {timeout_s} s ({describe_navdata(self._navdata.latest_navdata())})"
            )

    def _clear_ack(self, timeout_s: float, key: str) -> None:
        """CTRL 5 every ctrl_ack_interval_s until a fresh packet shows bit 6 clear."""
        deadline = self._clock() + timeout_s
        latest = self._navdata.latest_navdata()
        if latest is not None and not (latest.state & DroneState.COMMAND_ACK):
            return
        while True:
            after = self._navdata.index
            self._send_queued([at.ctrl(at.CTRL_ACK)], wait=False)
            try:
                self._expect(lambda nav: not (nav.state & DroneState.COMMAND_ACK), self.params.ctrl_ack_interval_s, "",
                             after_index=after)
                return
            except LinkTimeout:
                if self._clock() > deadline:
                    raise LinkTimeout(
                        f"set_config {key}: command ACK bit 6 did not clear within {timeout_s} s of CTRL 5"
                    ) from None

    def read_config(self, timeout_s: float | None = None) -> dict[str, str]:
        """The configuration file (TCP control port after AT*CTRL=seq,4,0), parsed; no CONFIG is in
        flight meanwhile. Raises LinkTimeout / LinkError when the drone does not serve it, or
        serves something that is not a configuration file."""
        self._refuse_in_callback("read_config")
        self._require_started()
        params = self.params
        timeout_s = params.config_read_timeout_s if timeout_s is None else timeout_s
        assert self._drone_ip is not None, "started links know the drone's address"
        with self._config_lock:
            text = fetch_config_file(
                (self._drone_ip, self.control_port),
                lambda: self._send_queued([at.ctrl(at.CTRL_GET_CONFIG)], wait=False),
                timeout_s=timeout_s, retry_s=min(params.config_read_retry_s, timeout_s),
                idle_s=params.config_read_idle_s, max_bytes=params.config_read_max_bytes, clock=self._clock,
            )
        try:
            return parse_config_file(text)
        except ConfigFileError as exc:
            raise LinkError(f"the drone's configuration file from {self.host}:{self.control_port}: {exc}") from None
