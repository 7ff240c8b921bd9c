"""The live view: the recording's Foxglove channels served over the Foxglove WebSocket protocol.

`autoland fly --live [HOST:PORT]` opens a `LiveServer` (foxglove-sdk's WebSocket server, protocol
`foxglove.websocket.v1`) and a `FoxgloveFeed` that the station feeds like its recorder; the feed's
thread converts (autoland.record.foxglove_channels) and logs every message to the server, and to
the recorder. The station's threads only put a tuple on the feed's bounded queue: a viewer, slow or
not, never makes the control loop wait (the server itself keeps at most `message_backlog` messages
per client and drops the oldest for a slow one).

`play_recording` plays a recording to a LiveServer at its recorded speed (`autoland replay --live`):
the recorded raw video and derived channels go through the same conversion, so old recordings,
made before the well-known channels existed, play the same as new ones.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import foxglove

from autoland.control.states import State
from autoland.errors import AutolandError
from autoland.record.foxglove_channels import (
    CameraView,
    FlightView,
    FoxgloveChannels,
    FoxgloveMessage,
    foxglove_schema,
)
from autoland.record.foxglove_feed import FoxgloveFeed
from autoland.record.reader import Recording, iter_time_ordered
from autoland.record.schemas import FOXGLOVE_ENCODING, FOXGLOVE_TOPICS, RAW_PREFIX, topic_name
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

DEFAULT_LIVE_ADDRESS = "127.0.0.1:8765"
_STATE_NAMES = frozenset(state.value for state in State)


class LiveError(AutolandError, ValueError):
    """A live address that cannot be used, or a server that cannot start; one line."""


def parse_address(text: str) -> tuple[str, int]:
    """"HOST:PORT", ":PORT", "PORT" or "HOST" (port 8765); "[::1]:PORT" for IPv6. Port 0 = any free one."""
    text = text.strip()
    match = re.fullmatch(r"\[([0-9A-Fa-f:.]+)\](?::(\d+))?", text)
    if match:
        host, port_text = match.group(1), match.group(2)
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    elif text.isdigit():
        host, port_text = "", text
    elif ":" in text:
        raise LiveError(f"live address {text!r}: an IPv6 host goes in brackets, [::1]:8765")
    else:
        host, port_text = text, None
    host = host or DEFAULT_LIVE_ADDRESS.split(":")[0]
    if port_text is None or port_text == "":
        port_text = DEFAULT_LIVE_ADDRESS.split(":")[1]
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LiveError(f"live address {text!r}: the port must be a number in 0..65535")
    if not re.fullmatch(r"[A-Za-z0-9.:_-]+", host):
        raise LiveError(f"live address {text!r}: not a host name or address")
    return host, int(port_text)


def flight_view(config: AutolandConfig) -> FlightView:
    """What the Foxglove channels draw, from the effective config (the camera with its calibration file)."""
    region = config.control.phases.valid_region_fraction
    return FlightView(
        camera=CameraView.from_model(CameraModel.from_params(config.camera)),
        marker_id=int(config.marker.id),
        marker_size_m=float(config.marker.size_m),
        valid_region_fraction=(float(region[0]), float(region[1])),
        video_delay_s=float(config.estimator.video_delay_s),
        max_payload_bytes=int(config.link.video_max_payload_bytes),
    )


class LiveServer:
    """foxglove-sdk's WebSocket server with the recording's Foxglove channels advertised from the start.

    Its own foxglove Context, so nothing else logged through the SDK in this process reaches it.
    `publish` is a FoxgloveFeed sink: it hands the encoded bytes to the SDK, which queues them per
    subscribed client and returns.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *, name: str = "autoland",
                 message_backlog: int = 1024) -> None:
        self.context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        for topic, schema_name in FOXGLOVE_TOPICS.items():
            self._channels[topic] = foxglove.Channel(topic, schema=foxglove_schema(schema_name),
                                                     message_encoding=FOXGLOVE_ENCODING, context=self.context)
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                message_backlog_size=message_backlog)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types (address in use ...)
            raise LiveError(f"live view: cannot serve on {host}:{port}: {exc}") from None
        self.host = host
        self.port = int(self.server.port)
        self.published = 0

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def publish(self, message: FoxgloveMessage) -> None:
        self._channels[message.topic].log(message.data, log_time=message.log_time_ns)
        self.published += 1

    def close(self) -> None:
        self.server.stop()
        for channel in self._channels.values():
            channel.close()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LiveSession:
    """`fly --live`: a LiveServer and the FoxgloveFeed that fills it (and the recorder, if any)."""

    def __init__(self, config: AutolandConfig, host: str, port: int, *, recorder=None) -> None:
        self.server = LiveServer(host, port, message_backlog=config.record.foxglove_live_backlog)
        sinks: list[Callable[[FoxgloveMessage], None]] = [self.server.publish]
        if recorder is not None and config.record.foxglove_channels:
            sinks.insert(0, recorder.foxglove)
        self.feed = FoxgloveFeed(FoxgloveChannels(flight_view(config)), sinks,
                                 queue_max_messages=config.record.queue_max_messages)

    def close(self) -> None:
        self.feed.close()
        self.server.close()


def open_feed(config: AutolandConfig, recorder) -> FoxgloveFeed | None:
    """The feed that writes the well-known channels into a recording (no live view), or None."""
    if recorder is None or not config.record.foxglove_channels:
        return None
    return FoxgloveFeed(FoxgloveChannels(flight_view(config)), [recorder.foxglove],
                        queue_max_messages=config.record.queue_max_messages)


class StatusLog:
    """A StatusLine that also sends its messages to a feed's /log (clock: the station's).

    Transitions ("CENTRE: ...") are left out: /log has them from /transition already."""

    def __init__(self, status, feed: FoxgloveFeed, clock: Callable[[], float]) -> None:
        self.status, self.feed, self.clock = status, feed, clock

    def update(self, now_s: float, state: str, text: str) -> None:
        self.status.update(now_s, state, text)

    def message(self, text: str) -> None:
        self.status.message(text)
        if text.split(":", 1)[0] not in _STATE_NAMES:
            self.feed.log(self.clock(), text, level="warning" if text.startswith("warning") else "info")

    def close(self) -> None:
        self.status.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.status, name)


@dataclass
class PlayResult:
    inputs: int = 0
    published: int = 0
    duration_s: float = 0.0
    wall_s: float = 0.0


def play_recording(recording: Recording, channels: FoxgloveChannels, publish: Callable[[FoxgloveMessage], None], *,
                   speed: float = 1.0, clock: Callable[[], float] = time.monotonic,
                   sleep: Callable[[float], None] = time.sleep, stop: threading.Event | None = None) -> PlayResult:
    """Every recorded input (raw video, derived channels) through `channels`, to `publish`, at
    `speed` times the recorded pace (log times kept as recorded). The recording's own well-known
    channels, if it has them, are not replayed: the conversion makes them again, alike for any file."""
    result = PlayResult()
    messages = [m for m in iter_time_ordered(recording.messages) if m.topic not in FOXGLOVE_TOPICS]
    if not messages:
        return result
    t0_recorded, t0_wall = messages[0].t_s, clock()
    for message in messages:
        if stop is not None and stop.is_set():
            break
        due = t0_wall + (message.t_s - t0_recorded) / speed
        delay = due - clock()
        if delay > 0:
            sleep(delay)
        if message.topic.startswith(RAW_PREFIX):
            out = channels.raw(topic_name(message.topic), message.t_s, message.data)
        elif message.value is not None:
            out = channels.derived(message.topic, message.t_s, message.value)
        else:
            continue
        result.inputs += 1
        for item in out:
            publish(item)
            result.published += 1
    result.duration_s = messages[-1].t_s - t0_recorded
    result.wall_s = clock() - t0_wall
    return result
