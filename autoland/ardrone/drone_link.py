"""What the station needs of a drone: the `DroneLink` interface and the values it hands out.

`ArDroneLink` (a real or simulated drone over Wi-Fi) and `ReplayDrone` (a recording) implement
it; the station, the preflight and the CLI see nothing else. The rules every implementation
applies to what it receives are shared code: `NavdataAcceptor` (autoland.ardrone.acceptor) and
`VideoStream` (autoland.ardrone.video_stream).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from autoland.ardrone.navdata import Navdata
from autoland.ardrone.states import CtrlState, ctrl_state_of, is_airborne, is_emergency, is_landed
from autoland.errors import AutolandError
from autoland.types import PilotCommand

RawTap = Callable[[str, float, bytes], None]  # (channel, t_s, data): "navdata_in", "video_in", "at_out"
NavdataCallback = Callable[[Navdata, float], None]  # (navdata, t_recv_s)


class LinkError(AutolandError, RuntimeError):
    """The drone did not do what was asked, or the link is not usable; the message says why."""


class LinkTimeout(LinkError, TimeoutError):
    """A blocking call ran out of time waiting for the drone."""


class ConfigUnavailable(LinkError):
    """This drone has no configuration channel (a recording, lock-step trials): nothing to read
    back; the message says why. Not a fault of the drone."""


@dataclass(frozen=True)
class VideoFrame:
    """One decoded picture of the drone's camera."""

    gray: np.ndarray  # uint8 (H, W), the Y plane
    t_recv_s: float  # when the last byte of its PaVE frame arrived (link clock)
    t_decoded_s: float
    frame_number: int  # PaVE frame_number
    timestamp_ms: int  # PaVE timestamp (the drone's clock)
    is_idr: bool


FrameCallback = Callable[[VideoFrame], None]


@dataclass
class LinkCounters:
    """What a link has counted since it started (monotonic)."""

    navdata_packets: int = 0  # accepted datagrams
    navdata_lost: int = 0  # gaps in the accepted sequence numbers
    navdata_stale: int = 0  # sequence not greater than the last: dropped
    navdata_checksum_failures: int = 0
    navdata_malformed: int = 0
    navdata_foreign: int = 0  # datagrams from another address or port than the drone's navdata port: ignored
    navdata_wakeups: int = 0  # wake-ups sent (the first one included)
    navdata_sequence_restarts: int = 0  # the drone restarted its numbering without COM_WATCHDOG
    navdata_rebootstraps: int = 0  # the drone fell back to bootstrap mid-flight and was configured again
    navdata_link_losses: int = 0  # times no navdata was accepted for link.link_lost_s
    drone_restarts_seen: int = 0  # bootstrap or a new numbering while connected: the drone restarted
    takeoff_disarms: int = 0  # the REF takeoff bit cleared by the link itself (link lost, restart, landed, close)
    at_datagrams: int = 0
    at_commands: int = 0
    at_send_errors: int = 0
    comwdg_sent: int = 0
    config_acks: int = 0  # completed CONFIG handshakes
    video_connects: int = 0
    video_disconnects: int = 0
    video_bytes: int = 0
    video_frames_received: int = 0  # PaVE frames split out of the stream
    video_frames_decoded: int = 0
    video_frames_dropped: int = 0  # never decoded: skipped to a newer IDR, or backlog overflow
    video_decode_errors: int = 0
    video_resyncs: int = 0
    video_silence_reconnects: int = 0  # no whole frame for video_silence_timeout_s: reconnected
    video_flood_discards: int = 0  # PaVE buffers dropped whole: too many false headers in one chunk
    callback_errors: int = 0


@dataclass
class LinkHealth(LinkCounters):
    """A snapshot of a link's counters and recent latencies (None: nothing measured yet)."""

    navdata_age_s: float | None = None  # since the last accepted packet
    navdata_interval_s: float | None = None  # mean spacing of the last packets
    config_ack_s: float | None = None  # duration of the last handshake (CONFIG to ACK cleared)
    video_latency_s: float | None = None  # mean receive-to-decoded of the last frames
    video_latency_max_s: float | None = None
    video_fps: float | None = None  # published frames per second over the last frames
    ref_takeoff: bool = False  # the REF the link repeats carries the takeoff bit
    at_last_sequence: int = 0  # the sequence number of the last AT command sent


def navdata_ctrl_state(navdata: Navdata) -> CtrlState | None:
    """The demo option's control state, None for a packet without one (bootstrap)."""
    demo = navdata.demo
    return None if demo is None else ctrl_state_of(int(demo.ctrl_state_major))


def navdata_airborne(navdata: Navdata) -> bool:
    """autoland.ardrone.states.is_airborne of a parsed packet."""
    return is_airborne(int(navdata.state), navdata_ctrl_state(navdata))


def navdata_landed(navdata: Navdata) -> bool:
    """autoland.ardrone.states.is_landed of a parsed packet."""
    return is_landed(int(navdata.state), navdata_ctrl_state(navdata))


def navdata_emergency(navdata: Navdata) -> bool:
    """autoland.ardrone.states.is_emergency of a parsed packet."""
    return is_emergency(int(navdata.state))


def describe_navdata(navdata: Navdata | None) -> str:
    """One line for an error message: the control state and the state word."""
    if navdata is None:
        return "no navdata received"
    ctrl = navdata_ctrl_state(navdata)
    if ctrl is None or navdata.demo is None:
        text = "no demo option"
    else:
        text = f"ctrl_state {int(navdata.demo.ctrl_state_major)} ({ctrl.label})"
    return f"last navdata: {text}, state 0x{int(navdata.state):08x}"


class DroneLink(Protocol):
    """A drone as the station sees it. Callbacks run on the link's own threads (keep them short);
    the blocking calls wait for navdata to confirm and raise LinkError (LinkTimeout) if it does not."""

    def clock(self) -> float:
        """The link's time: every receive time it hands out is on this clock."""
        ...

    def on_navdata(self, callback: NavdataCallback) -> None:
        """callback(navdata, t_recv_s) for every accepted navdata packet."""
        ...

    def on_frame(self, callback: FrameCallback) -> None:
        """callback(frame) for every published video frame."""
        ...

    def add_raw_tap(self, callback: RawTap) -> None:
        """callback(channel, t_s, data) for the raw bytes in and out."""
        ...

    def latest_navdata(self) -> tuple[Navdata, float] | None: ...

    def latest_frame(self) -> VideoFrame | None: ...

    def wait_frame(self, timeout_s: float, after_t_recv_s: float | None = None) -> VideoFrame:
        """Block until a frame (received after `after_t_recv_s`, if given) is published."""
        ...

    def takeoff(self, timeout_s: float | None = None) -> None: ...

    def land(self, timeout_s: float | None = None) -> None: ...

    def emergency(self, timeout_s: float | None = None) -> None: ...

    def reset_emergency(self, timeout_s: float | None = None) -> None: ...

    def set_pilot(self, command: PilotCommand) -> None:
        """The PCMD repeated from now on."""
        ...

    def flat_trim(self) -> None: ...

    def select_camera(self, camera: str) -> None: ...

    def set_config(self, key: str, value: object, timeout_s: float | None = None) -> float:
        """AT*CONFIG, acknowledged; returns the handshake's duration in seconds."""
        ...

    def read_config(self, timeout_s: float | None = None) -> dict[str, str]:
        """The drone's configuration file (TCP 5559 after AT*CTRL=seq,4,0) as {"section:key": value
        text}, in file order. Raises ConfigUnavailable (the reason in its message) when this link
        has no configuration channel, LinkTimeout / LinkError when the drone does not serve it."""
        ...

    @property
    def health(self) -> LinkHealth: ...
