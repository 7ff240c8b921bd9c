"""Read a flight recording, whole or not.

A file cut short (SIGKILL, full disk, a partial copy) is read up to its last complete record; a
damaged chunk is skipped; messages on undefined channels or that don't decode are counted. All
of that lands in `Recording.problems` as one line each, instead of exceptions. Only a file that
is not MCAP at all (or cannot be read) raises RecordingError, again with a one-line message.

The file is read one record at a time; a chunk is decompressed as a stream, at most the size it
declares and never more than `max_chunk_bytes` (config `record.max_chunk_bytes`), so a small
hostile file cannot make the reader allocate gigabytes. The messages read are kept in memory.
"""

from __future__ import annotations

import io
import json
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Metadata, Schema
from mcap.records import Message as McapMessage

from autoland.errors import AutolandError
from autoland.record.schemas import KNOWN_TOPICS, RAW_ENCODING, RAW_PREFIX, derived_topic, raw_topic, topic_name

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
DEFAULT_MAX_CHUNK_BYTES = 32 * 1024 * 1024  # config record.max_chunk_bytes: 128 times the recorder's chunks
_CHUNK_OPCODES = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)  # all a chunk may hold (MCAP spec)
_SKIPPED_OPCODES = (Opcode.ATTACHMENT, Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                    Opcode.STATISTICS, Opcode.METADATA_INDEX, Opcode.SUMMARY_OFFSET)  # not read, skipped over
_DECOMPRESS_STEP_BYTES = 1024 * 1024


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


class _ChunkTooLarge(Exception):
    pass


def _decompress(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed as a stream: never more than the size the chunk declares."""
    declared = chunk.uncompressed_size
    # The codecs come with mcap's optional extras; each is imported when a chunk needs it.
    if chunk.compression == "":
        data = bytes(chunk.data)
    elif chunk.compression == "zstd":
        import zstandard

        parts = []
        total = 0
        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as reader:
            while total <= declared:
                part = reader.read(min(_DECOMPRESS_STEP_BYTES, declared + 1 - total))
                if not part:
                    break
                parts.append(part)
                total += len(part)
        data = b"".join(parts)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=declared + 1)
    else:
        raise ValueError(f"unsupported compression {chunk.compression!r}")
    if len(data) > declared:
        raise _ChunkTooLarge(f"decompresses to more than the {declared} bytes it declares")
    if len(data) < declared:
        raise _ChunkTooLarge(f"decompresses to {len(data)} bytes, not the {declared} it declares")
    return data


class _Parser:
    def __init__(self, recording: Recording, max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES) -> None:
        self.rec = recording
        self.max_chunk_bytes = max_chunk_bytes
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
        if chunk.uncompressed_size > self.max_chunk_bytes:
            self.rec.problems.append(
                f"chunk at byte {offset}: declares {chunk.uncompressed_size} bytes uncompressed, more than the "
                f"{self.max_chunk_bytes} allowed (record.max_chunk_bytes); skipped"
            )
            return
        try:
            data = _decompress(chunk)
        except _ChunkTooLarge as exc:
            self.rec.problems.append(f"chunk at byte {offset}: {exc}; skipped")
            return
        except Exception as exc:  # noqa: BLE001 - any codec failure means "this chunk is damaged"
            self.rec.problems.append(f"chunk at byte {offset}: cannot decompress ({exc}); skipped")
            return
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            self.rec.problems.append(f"chunk at byte {offset}: CRC mismatch; skipped")
            return
        view = memoryview(data)
        try:
            for _, opcode, _, body in _records(view, 0, len(view)):
                if opcode not in _CHUNK_OPCODES:
                    raise ValueError(f"opcode {opcode:#x} inside a chunk")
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


def _file_records(file: IO[bytes], start: int, size: int) -> Iterator[tuple[int, int, int, memoryview | None]]:
    """(offset, opcode, end offset, body) of each whole record from `start`, read one at a time; the
    body of a record nothing here reads (indexes, attachments, statistics) is skipped over: None."""
    pos = start
    while pos < size:
        header = file.read(9)
        if len(header) < 9:
            raise _Truncated(pos)
        opcode, length = struct.unpack("<BQ", header)
        body_start = pos + 9
        if length > size - body_start:
            raise _Truncated(pos)
        if opcode in _SKIPPED_OPCODES:
            file.seek(length, os.SEEK_CUR)
            body = None
        else:
            data = file.read(length)
            if len(data) < length:
                raise _Truncated(pos)
            body = memoryview(data)
        yield pos, opcode, body_start + length, body
        pos = body_start + length


def read_recording(path: str | Path, *, max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES) -> Recording:
    """Everything that can be read from `path`; RecordingError only if it is not MCAP at all.

    A chunk declaring more than `max_chunk_bytes` uncompressed (config `record.max_chunk_bytes`) is
    skipped, one line in `problems`."""
    path = Path(path)
    try:
        file = open(path, "rb")  # noqa: SIM115 - closed below, after the records are read
    except IsADirectoryError:
        raise RecordingError(f"{path}: is a directory, not a recording") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    with file:
        try:
            size = os.fstat(file.fileno()).st_size
            head = file.read(len(MAGIC))
        except OSError as exc:
            raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
        if len(head) < len(MAGIC) or head != MAGIC:
            raise RecordingError(f"{path}: not an MCAP recording (no MCAP magic at the start)")
        recording = Recording(path=path, file_size=size)
        _read_records(file, recording, _Parser(recording, max_chunk_bytes))
    return recording


def _read_records(file: IO[bytes], recording: Recording, parser: _Parser) -> None:
    size = recording.file_size
    recording.bytes_read = len(MAGIC)
    try:
        for offset, opcode, end, body in _file_records(file, len(MAGIC), size):
            if body is not None:
                try:
                    parser.record(opcode, body, offset)
                except Exception as exc:  # noqa: BLE001 - struct, codec, mcap's EndOfFile ...: all "damaged"
                    recording.problems.append(
                        f"record at byte {offset} (opcode {opcode:#x}) is damaged ({type(exc).__name__}); skipped"
                    )
            recording.bytes_read = end
            if opcode == Opcode.FOOTER:
                closed = file.read(len(MAGIC) + 1) == MAGIC
                if not closed:
                    recording.problems.append("footer present but the closing MCAP magic is missing or damaged")
                elif _summary_start(body) == 0:
                    # What the recorder leaves after every chunk (autoland/record/recorder.py): readable by
                    # any MCAP reader, but the recorder did not get to write its summary.
                    recording.problems.append(
                        "footer without a summary: the recorder was not closed (killed, or still writing); "
                        "read what was written"
                    )
                else:
                    recording.complete = True
                break
    except _Truncated as cut:
        recording.problems.append(
            f"file ends inside a record at byte {cut.args[0]} of {size}: recording was cut short "
            "(killed or still being written); read what came before"
        )
    except OSError as exc:
        recording.problems.append(f"cannot read past byte {recording.bytes_read}: {exc.strerror or exc}")
    if not recording.complete and not recording.problems:
        recording.problems.append("no footer: the recorder was not closed; read what was written")
    parser.finish()


def _summary_start(body: memoryview | None) -> int | None:
    try:
        return Footer.read(_stream(body)).summary_start if body is not None else None
    except Exception:  # noqa: BLE001 - a damaged footer: treated as one with a summary
        return None


def iter_time_ordered(messages: Iterable[RecordedMessage]) -> list[RecordedMessage]:
    """Messages by log time; equal times keep file order (threads may interleave slightly)."""
    return sorted(messages, key=lambda m: m.t_s)
