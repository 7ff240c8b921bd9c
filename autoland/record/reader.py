"""Read a flight recording, whole or not.

A file cut short (SIGKILL, full disk, a partial copy) is read up to its last complete record; a
damaged chunk is skipped; messages on undefined channels or that don't decode are counted. All
of that lands in `Recording.problems` as one line each, instead of exceptions. Only a file that
is not MCAP at all (or cannot be read) raises RecordingError, again with a one-line message.

The whole file is read into memory: a flight is megabytes, not gigabytes.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Metadata, Schema
from mcap.records import Message as McapMessage

from autoland.errors import AutolandError
from autoland.record.schemas import KNOWN_TOPICS, RAW_ENCODING, RAW_PREFIX, derived_topic, raw_topic, topic_name

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])


class RecordingError(AutolandError, ValueError):
    """The file cannot be read as a recording at all; str() is one line naming the file."""


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str  # the MCAP topic, e.g. "/raw/navdata_in", "/marker"
    t_s: float  # log time, seconds on the recording station's monotonic clock
    data: bytes
    value: Any = None  # the decoded JSON of a derived message

    @property
    def name(self) -> str:
        return topic_name(self.topic)


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    message_encoding: str
    schema_name: str
    metadata: dict[str, str]


@dataclass
class Recording:
    path: Path
    file_size: int
    bytes_read: int = 0  # up to the end of the last record that could be read
    complete: bool = False  # footer and closing magic present: the recorder was closed
    channels: dict[str, ChannelInfo] = field(default_factory=dict)  # by topic
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # by record name
    messages: list[RecordedMessage] = field(default_factory=list)  # in file order
    problems: list[str] = field(default_factory=list)
    bad_messages: dict[str, int] = field(default_factory=dict)  # by topic: undecodable JSON
    undefined_channel_messages: int = 0

    # -- access ---------------------------------------------------------------------------

    def topic(self, name: str) -> list[RecordedMessage]:
        """Messages of one channel, by MCAP topic or short name ("navdata_in", "marker")."""
        topics = _topics_for(name)
        return [m for m in self.messages if m.topic in topics]

    def values(self, name: str) -> list[tuple[float, dict]]:
        """(log time, decoded JSON) of a derived channel, in file order; bad messages left out."""
        return [(m.t_s, m.value) for m in self.topic(name) if m.value is not None]

    def counts(self) -> dict[str, int]:
        counts: dict[str, int] = {topic: 0 for topic in self.channels}
        for message in self.messages:
            counts[message.topic] = counts.get(message.topic, 0) + 1
        return counts

    def unknown_topics(self) -> list[str]:
        return sorted(t for t in self.channels if t not in KNOWN_TOPICS)

    def metadata_json(self, record: str, key: str, default: Any = None) -> Any:
        """A metadata value the recorder stored as JSON (strings come back as they are)."""
        text = self.metadata.get(record, {}).get(key)
        if text is None:
            return default
        try:
            return json.loads(text)
        except ValueError:
            return text

    def config(self) -> dict[str, Any]:
        """The config mapping the flight ran with, as recorded ({} when the recording has none).
        `load_config(path, base=recording.config())` builds an AutolandConfig from it."""
        recorded = self.metadata_json("autoland", "config")
        return recorded if isinstance(recorded, dict) else {}

    def duration_s(self) -> float:
        if not self.messages:
            return 0.0
        times = [m.t_s for m in self.messages]
        return max(times) - min(times)

    def describe(self) -> list[str]:
        """A few lines: what the file holds and what was wrong with it."""
        state = "complete" if self.complete else f"INCOMPLETE (read {self.bytes_read} of {self.file_size} bytes)"
        lines = [f"{self.path}: {state}, {len(self.messages)} messages over {self.duration_s():.2f} s"]
        for topic, count in sorted(self.counts().items()):
            lines.append(f"  {topic}: {count}")
        lines.extend(self.problems)
        return lines


def _topics_for(name: str) -> set[str]:
    if name.startswith("/"):
        return {name}
    return {raw_topic(name), derived_topic(name)}


# -- parsing ------------------------------------------------------------------------------


class _Truncated(Exception):
    pass


def _records(buf: memoryview, start: int, end: int) -> Iterator[tuple[int, int, int, memoryview]]:
    """(offset, opcode, end offset, body) of each whole record in buf[start:end]."""
    pos = start
    while pos < end:
        if end - pos < 9:
            raise _Truncated(pos)
        opcode, length = struct.unpack_from("<BQ", buf, pos)
        body_start = pos + 9
        if length > end - body_start:
            raise _Truncated(pos)
        yield pos, opcode, body_start + length, buf[body_start : body_start + length]
        pos = body_start + length


def _stream(body: memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(body)))


def _decompress(chunk: Chunk) -> bytes:
    # The codecs come with mcap's optional extras; each is imported when a chunk needs it.
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    raise ValueError(f"unsupported compression {chunk.compression!r}")


class _Parser:
    def __init__(self, recording: Recording) -> None:
        self.rec = recording
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.undefined: dict[int, int] = {}
        self.first_bad: dict[str, str] = {}
        self.in_summary = False

    def record(self, opcode: int, body: memoryview, offset: int) -> None:
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(_stream(body))
            self.schemas.setdefault(schema.id, schema)
        elif opcode == Opcode.CHANNEL:
            self.channel(Channel.read(_stream(body)))
        elif opcode == Opcode.MESSAGE:
            if not self.in_summary:
                self.message(McapMessage.read(_stream(body), len(body)))
        elif opcode == Opcode.CHUNK:
            self.chunk(Chunk.read(_stream(body)), offset)
        elif opcode == Opcode.METADATA:
            metadata = Metadata.read(_stream(body))
            self.rec.metadata[metadata.name] = dict(metadata.metadata)
        elif opcode == Opcode.DATA_END:
            self.in_summary = True
        # Header, indexes, statistics, summary offsets, attachments: nothing replay needs.

    def channel(self, channel: Channel) -> None:
        if channel.id in self.channels:
            return
        self.channels[channel.id] = channel
        schema = self.schemas.get(channel.schema_id)
        self.rec.channels[channel.topic] = ChannelInfo(
            topic=channel.topic,
            message_encoding=channel.message_encoding,
            schema_name=schema.name if schema else "",
            metadata=dict(channel.metadata),
        )

    def chunk(self, chunk: Chunk, offset: int) -> None:
        try:
            data = _decompress(chunk)
        except Exception as exc:  # noqa: BLE001 - any codec failure means "this chunk is damaged"
            self.rec.problems.append(f"chunk at byte {offset}: cannot decompress ({exc}); skipped")
            return
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            self.rec.problems.append(f"chunk at byte {offset}: CRC mismatch; skipped")
            return
        view = memoryview(data)
        try:
            for _, opcode, _, body in _records(view, 0, len(view)):
                self.record(opcode, body, offset)
        except (_Truncated, struct.error, ValueError, UnicodeDecodeError) as exc:
            self.rec.problems.append(
                f"chunk at byte {offset}: damaged inside ({type(exc).__name__}); rest of chunk skipped"
            )

    def message(self, message: McapMessage) -> None:
        channel = self.channels.get(message.channel_id)
        if channel is None:
            self.undefined[message.channel_id] = self.undefined.get(message.channel_id, 0) + 1
            return
        value = None
        data = bytes(message.data)
        if channel.message_encoding == "json":
            try:
                value = json.loads(data)
                if not isinstance(value, dict):
                    raise ValueError(f"expected a JSON object, got {type(value).__name__}")
            except ValueError as exc:
                self.rec.bad_messages[channel.topic] = self.rec.bad_messages.get(channel.topic, 0) + 1
                self.first_bad.setdefault(
                    channel.topic, f"at t={message.log_time / 1e9:.3f} s: {str(exc).splitlines()[0]}"
                )
                value = None
        self.rec.messages.append(RecordedMessage(channel.topic, message.log_time / 1e9, data, value))

    def finish(self) -> None:
        for channel_id, count in sorted(self.undefined.items()):
            self.rec.problems.append(f"{count} message(s) on undefined channel id {channel_id}; ignored")
            self.rec.undefined_channel_messages += count
        for topic, count in sorted(self.rec.bad_messages.items()):
            self.rec.problems.append(f"{topic}: {count} bad message(s), first {self.first_bad[topic]}; ignored")
        counts = self.rec.counts()
        for topic in self.rec.unknown_topics():
            self.rec.problems.append(f"unknown channel {topic} ({counts.get(topic, 0)} messages); ignored by replay")
        for topic, info in self.rec.channels.items():
            if topic.startswith(RAW_PREFIX) and topic in KNOWN_TOPICS and info.message_encoding != RAW_ENCODING:
                self.rec.problems.append(f"{topic}: unexpected encoding {info.message_encoding!r}")


def read_recording(path: str | Path) -> Recording:
    """Everything that can be read from `path`; RecordingError only if it is not MCAP at all."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise RecordingError(f"{path}: is a directory, not a recording") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        raise RecordingError(f"{path}: not an MCAP recording (no MCAP magic at the start)")
    recording = Recording(path=path, file_size=len(data))
    parser = _Parser(recording)
    view = memoryview(data)
    recording.bytes_read = len(MAGIC)
    try:
        for offset, opcode, end, body in _records(view, len(MAGIC), len(view)):
            try:
                parser.record(opcode, body, offset)
            except (struct.error, ValueError, UnicodeDecodeError, EOFError) as exc:
                recording.problems.append(
                    f"record at byte {offset} (opcode {opcode:#x}) is damaged ({type(exc).__name__}); skipped"
                )
            except Exception as exc:  # noqa: BLE001 - mcap's EndOfFile and friends: same as damaged
                recording.problems.append(
                    f"record at byte {offset} (opcode {opcode:#x}) is damaged ({type(exc).__name__}); skipped"
                )
            recording.bytes_read = end
            if opcode == Opcode.FOOTER:
                recording.complete = view[end:].tobytes() == MAGIC
                if not recording.complete:
                    recording.problems.append("footer present but the closing MCAP magic is missing or damaged")
                break
    except _Truncated as cut:
        recording.problems.append(
            f"file ends inside a record at byte {cut.args[0]} of {len(data)}: recording was cut short "
            "(killed or still being written); read what came before"
        )
    if not recording.complete and not recording.problems:
        recording.problems.append("no footer: the recorder was not closed; read what was written")
    parser.finish()
    return recording


def iter_time_ordered(messages: Iterable[RecordedMessage]) -> list[RecordedMessage]:
    """Messages by log time; equal times keep file order (threads may interleave slightly)."""
    return sorted(messages, key=lambda m: m.t_s)
