"""The live view: the recording's Foxglove channels served over the Foxglove WebSocket protocol.

`autoland fly --live [HOST:PORT]` opens a `LiveServer` (the Foxglove WebSocket protocol,
`foxglove.websocket.v1`) and a `FoxgloveFeed` that the station feeds like its recorder; the feed's
thread converts (autoland.record.foxglove_channels) and logs every message to the server, and to
the recorder. The station's threads only put a tuple on the feed's bounded queue: a viewer, slow or
not, never makes the control loop wait (the server keeps at most `message_backlog` messages per
client and drops the oldest for a slow one).

`play_recording` plays a recording to a LiveServer at its recorded speed (`autoland replay --live`):
the recorded raw video and derived channels go through the same conversion, so old recordings,
made before the well-known channels existed, play the same as new ones.
"""

from __future__ import annotations

import asyncio
import base64
import collections
import concurrent.futures
import json
import re
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.typing import Subprotocol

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
from autoland.record.schemas import (
    DERIVED_SCHEMAS,
    FOXGLOVE_ENCODING,
    FOXGLOVE_TOPICS,
    RAW_PREFIX,
    derived_schema,
    derived_topic,
    topic_name,
)
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

DEFAULT_LIVE_ADDRESS = "127.0.0.1:8765"
# The Foxglove WebSocket protocol under its first name and under the one foxglove-sdk gave it (identical).
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
_OP_MESSAGE_DATA = 0x01
_OP_ID = struct.Struct("<BI")  # a message-data frame: opcode, subscription id ...
_LOG_TIME = struct.Struct("<Q")  # ... the log time (ns), then the payload; little-endian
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
    elif re.fullmatch(r"[0-9]+", text):
        host, port_text = "", text
    elif ":" in text:
        raise LiveError(f"live address {text!r}: an IPv6 host goes in brackets, [::1]:8765")
    else:
        host, port_text = text, None
    host = host or DEFAULT_LIVE_ADDRESS.split(":")[0]
    if port_text is None or port_text == "":
        port_text = DEFAULT_LIVE_ADDRESS.split(":")[1]
    if not re.fullmatch(r"[0-9]{1,5}", port_text) or not 0 <= int(port_text) <= 65535:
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
    """A Foxglove WebSocket server (subprotocol `foxglove.websocket.v1`, or its new name `foxglove.sdk.v1`,
    the same protocol) with the recording's Foxglove channels advertised from the start.

    foxglove-sdk 0.30's own server accepts only `foxglove.sdk.v1`, which older Foxglove and Lichtblick
    releases and the ws-protocol client libraries do not offer; this one, on the `websockets` package,
    speaks both names. It runs an asyncio loop on a daemon thread. `publish` (a FoxgloveFeed
    sink) may be called from any thread: it returns at once when nobody subscribed to the topic, and
    otherwise hands the frame to the loop, which queues it for each subscriber (at most `message_backlog`
    per client: the oldest is dropped for a slow one, counted in `dropped`).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *, name: str = "autoland",
                 message_backlog: int = 1024) -> None:
        self.name = name
        self.message_backlog = message_backlog
        self._channels: list[dict] = []
        self._channel_ids: dict[str, int] = {}
        for topic, schema_name in FOXGLOVE_TOPICS.items():
            schema = foxglove_schema(schema_name)
            self._advertise(topic, FOXGLOVE_ENCODING, schema.name, schema.encoding,
                            base64.b64encode(schema.data).decode("ascii"))
        for name, json_schema in DERIVED_SCHEMAS.items():  # the derived JSON channels, for the plots
            self._advertise(derived_topic(name), "json", json_schema["title"], "jsonschema", json.dumps(json_schema))
        # channel id -> subscriptions, read by publish() on the caller's thread
        self._subscribed: collections.Counter[int] = collections.Counter()
        self._clients: set[_LiveClient] = set()
        self._lock = threading.Lock()
        self.published = 0
        self.dropped = 0
        self.clients_served = 0
        self._loop = asyncio.new_event_loop()
        self._server: Any = None
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(host, port), name="live-server", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._failure is not None:
            self._thread.join()
            raise LiveError(f"live view: cannot serve on {host}:{port}: {self._failure}")
        self.host = host
        server: Any = self._server
        self.port = int(next(iter(server.sockets)).getsockname()[1])

    def _advertise(self, topic: str, encoding: str, schema_name: str, schema_encoding: str, schema: str) -> None:
        channel_id = len(self._channels) + 1
        self._channels.append({"id": channel_id, "topic": topic, "encoding": encoding, "schemaName": schema_name,
                               "schemaEncoding": schema_encoding, "schema": schema})
        self._channel_ids[topic] = channel_id

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    @property
    def topics(self) -> set[str]:
        """Every advertised topic: the Foxglove channels and the derived JSON ones."""
        return set(self._channel_ids)

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def subscribed_topics(self) -> set[str]:
        """The topics some client is subscribed to now."""
        with self._lock:
            return {topic for topic, channel_id in self._channel_ids.items() if self._subscribed[channel_id]}

    # -- any thread -------------------------------------------------------------------------

    def publish(self, message: FoxgloveMessage) -> None:
        channel_id = self._channel_ids.get(message.topic)
        if channel_id is None:  # a derived channel without a schema of its own: not advertised
            return
        with self._lock:
            self.published += 1
            if not self._subscribed[channel_id]:
                return
        try:
            self._loop.call_soon_threadsafe(self._deliver, channel_id, _LOG_TIME.pack(message.log_time_ns),
                                            message.data)
        except RuntimeError:  # the loop has stopped: the server is closing
            pass

    def close(self) -> None:
        if self._loop.is_closed():
            return
        try:
            asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop).result(timeout=5.0)
        except (RuntimeError, TimeoutError, concurrent.futures.TimeoutError):
            pass
        try:
            self._loop.call_soon_threadsafe(self._loop.stop)
        except RuntimeError:  # already closed
            pass
        self._thread.join(timeout=5.0)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop's thread ------------------------------------------------------------------

    def _run(self, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(self._start(host, port))
        except Exception as exc:  # noqa: BLE001 - address in use, bad host ...: reported by __init__
            self._failure = exc
            self._ready.set()
            self._loop.close()
            return
        self._ready.set()
        try:
            self._loop.run_forever()
        finally:
            self._loop.close()

    async def _start(self, host: str, port: int) -> Any:
        return await serve(self._handle, host, port, subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
                           compression=None, max_size=1 << 20)

    async def _shutdown(self) -> None:
        self._server.close()
        await self._server.wait_closed()

    def _deliver(self, channel_id: int, time_header: bytes, data: bytes) -> None:
        for client in list(self._clients):
            for subscription_id in client.subscriptions.get(channel_id, ()):
                if len(client.outbox) == client.outbox.maxlen:
                    with self._lock:
                        self.dropped += 1
                client.outbox.append(_OP_ID.pack(_OP_MESSAGE_DATA, subscription_id) + time_header + data)
                client.wake.set()

    async def _handle(self, connection: ServerConnection) -> None:
        client = _LiveClient(connection, self.message_backlog)
        await connection.send(json.dumps({
            "op": "serverInfo", "name": self.name, "capabilities": [], "supportedEncodings": [], "metadata": {},
            "sessionId": f"autoland-{id(self):x}",
        }))
        await connection.send(json.dumps({"op": "advertise", "channels": self._channels}))
        with self._lock:
            self._clients.add(client)
            self.clients_served += 1
        sender = asyncio.ensure_future(client.send_loop())
        try:
            async for frame in connection:
                if isinstance(frame, str):
                    self._control(client, frame)
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            with self._lock:
                self._clients.discard(client)
                for channel_id, subscription_ids in client.subscriptions.items():
                    self._subscribed[channel_id] -= len(subscription_ids)

    def _control(self, client: _LiveClient, frame: str) -> None:
        """subscribe / unsubscribe; anything else (or malformed) is ignored, as the protocol allows."""
        try:
            request = json.loads(frame)
        except ValueError:
            return
        if not isinstance(request, dict):
            return
        op = request.get("op")
        entries = request.get("subscriptions" if op == "subscribe" else "subscriptionIds")
        if not isinstance(entries, list):
            return
        with self._lock:
            if op == "subscribe":
                for subscription in entries:
                    if not isinstance(subscription, dict):
                        continue
                    if not (_is_id(subscription.get("id")) and _is_id(subscription.get("channelId"))):
                        continue
                    subscription_id, channel_id = int(subscription["id"]), int(subscription["channelId"])
                    if channel_id in self._channel_ids.values() and subscription_id not in client.channel_of:
                        client.subscriptions.setdefault(channel_id, []).append(subscription_id)
                        client.channel_of[subscription_id] = channel_id
                        self._subscribed[channel_id] += 1
            elif op == "unsubscribe":
                for subscription_id in entries:
                    if _is_id(subscription_id) and subscription_id in client.channel_of:
                        channel_id = client.channel_of.pop(subscription_id)
                        client.subscriptions[channel_id].remove(subscription_id)
                        self._subscribed[channel_id] -= 1


def _is_id(value: Any) -> bool:
    """A protocol id: an unsigned 32-bit integer (JSON true is not one)."""
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 1 << 32


class _LiveClient:
    def __init__(self, connection: ServerConnection, backlog: int) -> None:
        self.connection = connection
        self.subscriptions: dict[int, list[int]] = {}  # channel id -> subscription ids
        self.channel_of: dict[int, int] = {}  # subscription id -> channel id
        self.outbox: collections.deque[bytes] = collections.deque(maxlen=backlog)
        self.wake = asyncio.Event()

    async def send_loop(self) -> None:
        try:
            while True:
                await self.wake.wait()
                self.wake.clear()
                while self.outbox:
                    await self.connection.send(self.outbox.popleft())
        except ConnectionClosed:
            pass


class LiveSession:
    """`fly --live`: a LiveServer and the FoxgloveFeed that fills it (and the recorder, if any)."""

    def __init__(self, config: AutolandConfig, host: str, port: int, *, recorder=None) -> None:
        self.server = LiveServer(host, port, message_backlog=config.record.foxglove_live_backlog)
        sinks: list[Callable[[FoxgloveMessage], None]] = [self.server.publish]
        if recorder is not None and config.record.foxglove_channels:
            sinks.insert(0, recorder.foxglove)
        self.feed = FoxgloveFeed(FoxgloveChannels(flight_view(config)), sinks,
                                 queue_max_messages=config.record.queue_max_messages,
                                 derived_sinks=[self.server.publish])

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
                   sleep: Callable[[float], None] = time.sleep, stop: threading.Event | None = None,
                   derived: bool = False) -> PlayResult:
    """Every recorded input (raw video, derived channels) through `channels`, to `publish`, at
    `speed` times the recorded pace (log times kept as recorded); with `derived`, each derived
    message itself too, as recorded. The recording's own well-known channels, if it has them, are
    not replayed: the conversion makes them again, alike for any file."""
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
            if derived:
                out.append(FoxgloveMessage(message.topic, derived_schema(message.topic)[0],
                                           int(round(message.t_s * 1e9)), message.data))
        else:
            continue
        result.inputs += 1
        for item in out:
            publish(item)
            result.published += 1
    result.duration_s = messages[-1].t_s - t0_recorded
    result.wall_s = clock() - t0_wall
    return result
