"""A minimal Foxglove WebSocket viewer: connects, subscribes, counts what arrives.

    python -m autoland.bench.live_client ws://127.0.0.1:8765 [--topics /tf,/camera/bottom/video] [--seconds S]

It speaks the client side of the `foxglove.websocket.v1` subprotocol (the JSON `serverInfo`,
`advertise` and `subscribe` operations and the binary message-data frames, opcode 1: subscription
id u32, log time u64, payload; little-endian) with the `websockets` package, and prints one JSON
object: messages and bytes per topic and the first log time. `autoland bench latency --live` runs it
in a process of its own, as Foxglove would be, and the tests use `LiveClient` to check the stream.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import struct
import sys
import time
from dataclasses import dataclass, field

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOL = "foxglove.websocket.v1"
_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time (ns)


@dataclass
class TopicTally:
    messages: int = 0
    payload_bytes: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    samples: list[bytes] = field(default_factory=list)  # the first `keep` payloads


class LiveClient:
    """One connection; `subscribe()` after the advertisements, then `receive()` until done."""

    def __init__(self, url: str, *, open_timeout_s: float = 10.0, keep: int = 0) -> None:
        self._exit = contextlib.ExitStack()
        self.connection: ClientConnection = self._exit.enter_context(
            connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=open_timeout_s, max_size=None)
        )
        self.keep = keep
        self.server_info: dict = {}
        self.channels: dict[str, dict] = {}  # topic -> the advertised channel
        self.tallies: dict[str, TopicTally] = {}
        self._by_subscription: dict[int, str] = {}

    @property
    def subprotocol(self) -> str | None:
        return self.connection.subprotocol

    def wait_for_channels(self, topics: list[str], timeout_s: float = 10.0) -> None:
        """Read control messages until every topic in `topics` is advertised."""
        deadline = time.monotonic() + timeout_s
        while not all(topic in self.channels for topic in topics):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                missing = sorted(set(topics) - set(self.channels))
                raise TimeoutError(f"not advertised within {timeout_s:g} s: {', '.join(missing)}")
            self._handle(self.connection.recv(timeout=remaining))

    def subscribe(self, topics: list[str]) -> None:
        subscriptions = []
        for topic in topics:
            subscription_id = len(self._by_subscription) + 1
            self._by_subscription[subscription_id] = topic
            self.tallies.setdefault(topic, TopicTally())
            subscriptions.append({"id": subscription_id, "channelId": self.channels[topic]["id"]})
        self.connection.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def receive(self, seconds: float) -> bool:
        """Count messages for `seconds` (or until the server closes: returns False then)."""
        deadline = time.monotonic() + seconds
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return True
            try:
                frame = self.connection.recv(timeout=remaining)
            except TimeoutError:
                return True
            except ConnectionClosed:
                return False
            self._handle(frame)

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            message = json.loads(frame)
            op = message.get("op")
            if op == "serverInfo":
                self.server_info = message
            elif op == "advertise":
                for channel in message.get("channels", []):
                    self.channels[channel["topic"]] = channel
            return
        if len(frame) < _HEADER.size or frame[0] != _MESSAGE_DATA:
            return
        _, subscription_id, log_time_ns = _HEADER.unpack_from(frame)
        topic = self._by_subscription.get(subscription_id)
        if topic is None:
            return
        tally = self.tallies[topic]
        payload = bytes(frame[_HEADER.size:])
        tally.messages += 1
        tally.payload_bytes += len(payload)
        if tally.first_log_time_ns is None:
            tally.first_log_time_ns = log_time_ns
        tally.last_log_time_ns = log_time_ns
        if len(tally.samples) < self.keep:
            tally.samples.append(payload)

    def close(self) -> None:
        self._exit.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("--topics", default="all", help="comma-separated topics, or all (default)")
    parser.add_argument("--seconds", type=float, default=3600.0, help="stop after this long (or when the server ends)")
    parser.add_argument("--connect-timeout", type=float, default=10.0)
    args = parser.parse_args(argv)
    deadline = time.monotonic() + args.connect_timeout
    while True:  # the server may still be starting
        try:
            client = LiveClient(args.url)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    started = time.monotonic()
    if args.topics == "all":
        client.receive(0.5)  # the advertisements come first
        topics = sorted(client.channels)
    else:
        topics = args.topics.split(",")
        client.wait_for_channels(topics)
    client.subscribe(topics)
    print(json.dumps({"event": "subscribed", "topics": topics}), flush=True)
    client.receive(args.seconds)
    client.close()
    report = {"event": "done", "subprotocol": client.subprotocol, "seconds": round(time.monotonic() - started, 2),
              "topics": {topic: {"messages": tally.messages, "bytes": tally.payload_bytes}
                         for topic, tally in client.tallies.items()}}
    print(json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
