"""FlightRecorder: every byte to and from the drone, and what the station made of it, in one MCAP file.

Callers (the link's threads, the control loop) only put tuples on a bounded queue; one writer
thread owns the mcap Writer, so nothing here ever blocks them. A full queue drops the message and
counts it (`.dropped`). The writer closes a chunk at least every `flush_interval_s`, so a process
killed mid-flight leaves a file readable up to its last written chunk. After every record it
writes, the writer seals the file (a data end, a footer without a summary and the closing magic)
and steps back over the seal, which the next record overwrites: a killed file is a valid MCAP
file that the `mcap` package's readers read too, not only autoland.record.reader. `close()` (or
leaving the `with` block, including on Ctrl-C) drains the queue and writes the summary and footer.

Channels (see docs/recording.md):
- raw, schema-less, encoding "application/octet-stream": /raw/navdata_in (one UDP datagram per
  message), /raw/video_in (TCP bytes exactly as received, PaVE framing intact), /raw/at_out (one
  UDP datagram per message);
- derived, JSON with a JSON Schema: /navdata, /marker, /estimate, /control, /transition, /summary
  (autoland.record.messages builds them), and any other topic with a permissive schema;
- Foxglove's well-known messages, protobuf with foxglove-sdk's schemas: /camera/bottom/video,
  /camera/bottom/calibration, /camera/bottom/annotations, /tf, /scene, /log, built from the two
  above by autoland.record.foxglove_channels on a FoxgloveFeed's thread and given to `foxglove()`.
Every message's log_time (and publish_time) is the caller's monotonic time in nanoseconds.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import queue
import struct
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from mcap.opcode import Opcode
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from autoland.record.foxglove_channels import FoxgloveMessage, foxglove_schema
from autoland.record.metadata import flight_metadata, software_versions
from autoland.record.schemas import (
    FOXGLOVE_ENCODING,
    RAW_CHANNELS,
    RAW_ENCODING,
    derived_schema,
    derived_topic,
    raw_topic,
)

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_STOP = object()
_MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
# DataEnd (data section CRC 0: not computed) and a Footer without a summary (summary start 0), then
# the closing magic: what the file ends with between records, so that a killed file is a whole MCAP.
_SEAL = struct.pack("<BQI", Opcode.DATA_END, 4, 0) + struct.pack("<BQQQI", Opcode.FOOTER, 20, 0, 0, 0) + _MAGIC


def _json_default(value: Any) -> Any:
    """What json.dumps does not know: numpy values, enums, dataclasses, tuples of those."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, enum.Enum):
        return value.value if isinstance(value.value, (str, int, float)) else value.name
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    if isinstance(value, bytes):
        return value.hex()
    raise TypeError(f"cannot record a {type(value).__name__} as JSON")


def _finite(value: Any) -> Any:
    # JSON has no NaN/inf; null keeps the column and says "no value".
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def encode_json(message: Any) -> bytes:
    text = json.dumps(message, default=_json_default, separators=(",", ":"), allow_nan=True)
    if "NaN" in text or "Infinity" in text:
        text = json.dumps(_finite(json.loads(text)), separators=(",", ":"), allow_nan=False)
    return text.encode("utf-8")


def metadata_strings(values: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata is str -> str: strings stay, everything else becomes JSON."""
    return {str(k): v if isinstance(v, str) else encode_json(v).decode() for k, v in values.items()}


@dataclasses.dataclass
class RecorderStats:
    queued: int = 0
    written: int = 0
    dropped: int = 0
    after_close: int = 0
    bytes_raw: int = 0
    chunks_flushed: int = 0
    queue_high_water: int = 0
    write_errors: int = 0  # messages that could not be encoded (first one in first_write_error)
    first_write_error: str = ""
    writer_busy_s: float = 0.0  # time the writer thread spent encoding and writing


class FlightRecorder:
    """Record one flight to `path` (an .mcap file). Thread-safe; never blocks the caller.

    `metadata` goes in the file's "autoland" metadata record, next to the software versions
    (autoland.record.metadata.flight_metadata builds it from the config).
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Any] | None = None,
        *,
        queue_max_messages: int = 20000,
        chunk_size_bytes: int = 256 * 1024,
        flush_interval_s: float = 1.0,
        compression: str = "zstd",
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression: expected one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by the writer thread
        self._writer = Writer(self._file, chunk_size=chunk_size_bytes, compression=_COMPRESSION[compression])
        self._writer.start(profile="", library="autoland-recorder")

        self._writer.add_metadata("autoland", metadata_strings({**software_versions(), **(metadata or {})}))
        self._sealed_at = -1
        self._seal()
        self._queue: queue.Queue = queue.Queue(maxsize=queue_max_messages)
        self._flush_interval_s = flush_interval_s
        self._lock = threading.Lock()
        self._stats = RecorderStats()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._closed = False
        self._error: BaseException | None = None
        self._error_text: str | None = None  # kept after close() has raised _error
        self._thread = threading.Thread(target=self._run, name="flight-recorder", daemon=True)
        self._thread.start()

    @classmethod
    def from_params(cls, path: str | Path, metadata: Mapping[str, Any] | None, params) -> FlightRecorder:
        """Build from a RecordParams (config `record:`)."""
        return cls(
            path,
            metadata,
            queue_max_messages=params.queue_max_messages,
            chunk_size_bytes=params.chunk_size_bytes,
            flush_interval_s=params.flush_interval_s,
            compression=params.compression,
        )

    # -- callers' side: enqueue only ------------------------------------------------------

    def raw(self, channel: str, t_s: float, data: bytes) -> None:
        """A raw tap: "navdata_in", "video_in" or "at_out" bytes at monotonic time t_s."""
        if channel not in RAW_CHANNELS:
            raise ValueError(f"unknown raw channel {channel!r} (known: {', '.join(RAW_CHANNELS)})")
        self._put(("raw", channel, t_s, bytes(data)))

    def derived(self, topic: str, t_s: float, message: Mapping) -> None:
        """A JSON message; encoded on the writer thread, so don't mutate `message` afterwards."""
        self._put(("json", topic, t_s, message))

    def foxglove(self, message: FoxgloveMessage) -> None:
        """An encoded Foxglove message (autoland.record.foxglove_feed hands them over); its own log time."""
        self._put(("foxglove", message.topic, message.log_time_ns / 1e9, message))

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """Another metadata record, e.g. the drone's versions once the link learns them."""
        self._put(("meta", name, 0.0, values))

    def _put(self, item: tuple) -> None:
        with self._lock:
            if self._closed:
                self._stats.after_close += 1
                return
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self._stats.dropped += 1
                return
            self._stats.queued += 1
            depth = self._queue.qsize()
            if depth > self._stats.queue_high_water:
                self._stats.queue_high_water = depth

    @property
    def dropped(self) -> int:
        with self._lock:
            return self._stats.dropped

    @property
    def stats(self) -> RecorderStats:
        with self._lock:
            return dataclasses.replace(self._stats)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def error(self) -> str | None:
        """Why the writer stopped (disk full, ...) as soon as it did, in one line; None while it records.
        The recording ends there; close() raises it as an OSError."""
        return self._error_text

    def close(self, timeout_s: float = 10.0) -> RecorderStats:
        """Drain the queue, write the summary and footer, close the file. Idempotent."""
        with self._lock:
            already = self._closed
            self._closed = True
        deadline = time.monotonic() + timeout_s
        while not already and self._thread.is_alive() and time.monotonic() < deadline:
            try:  # the queue may be full; the writer keeps draining it
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join(max(0.0, deadline - time.monotonic()))
        if self._error is not None:
            error, self._error = self._error, None
            raise OSError(f"{self.path}: recording failed: {error}") from error
        return self.stats

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- writer thread --------------------------------------------------------------------

    def _foxglove_schema_id(self, schema_name: str) -> int:
        schema_id = self._schemas.get(schema_name)
        if schema_id is None:
            schema = foxglove_schema(schema_name)
            schema_id = self._writer.register_schema(schema.name, schema.encoding, schema.data)
            self._schemas[schema_name] = schema_id
        return schema_id

    def _channel_id(self, kind: str, name: str, foxglove_schema_name: str = "") -> int:
        key = f"{kind}:{name}"
        channel_id = self._channels.get(key)
        if channel_id is None:
            if kind == "raw":
                channel_id = self._writer.register_channel(
                    raw_topic(name), RAW_ENCODING, schema_id=0, metadata=RAW_CHANNELS[name]
                )
            elif kind == "foxglove":
                channel_id = self._writer.register_channel(
                    name, FOXGLOVE_ENCODING, self._foxglove_schema_id(foxglove_schema_name)
                )
            else:
                schema_name, schema = derived_schema(name)
                schema_id = self._schemas.get(schema_name)
                if schema_id is None:
                    schema_id = self._writer.register_schema(
                        schema_name, SchemaEncoding.JSONSchema, json.dumps(schema).encode()
                    )
                    self._schemas[schema_name] = schema_id
                channel_id = self._writer.register_channel(derived_topic(name), MessageEncoding.JSON, schema_id)
            self._channels[key] = channel_id
        return channel_id

    def _seal(self) -> None:
        """End the file with _SEAL and step back over it, if anything was written since the last seal.

        The file then always ends in a footer: a process killed between two records leaves a file that
        any MCAP reader reads (a kill in the middle of writing one leaves it cut inside that record)."""
        end = self._file.tell()
        if end == self._sealed_at or not self._file.seekable():
            return
        self._file.write(_SEAL)
        self._file.flush()  # chunk and seal handed to the OS together: what a SIGKILL cannot take away
        self._file.seek(end)
        self._sealed_at = end

    def _write(self, item: tuple) -> None:
        kind, name, t_s, payload = item
        if kind == "meta":
            self._writer.add_metadata(name, metadata_strings(payload))
            return
        if kind == "foxglove":
            channel_id, data, t_ns = self._channel_id(kind, name, payload.schema), payload.data, payload.log_time_ns
        else:
            data = payload if kind == "raw" else encode_json(payload)
            t_ns = max(0, int(round(t_s * 1e9)))
            channel_id = self._channel_id(kind, name)
        self._writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns)
        with self._lock:
            self._stats.written += 1
            if kind == "raw":
                self._stats.bytes_raw += len(data)

    def _run(self) -> None:
        last_flush = time.monotonic()
        pending = False
        try:
            while True:
                timeout = max(0.0, self._flush_interval_s - (time.monotonic() - last_flush))
                try:
                    item = self._queue.get(timeout=timeout if pending else None)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    started = time.perf_counter()
                    try:
                        self._write(item)
                        self._seal()  # when the message closed a full chunk, or was metadata
                        pending = True
                    except (TypeError, ValueError) as exc:  # one unencodable message, not the flight
                        with self._lock:
                            self._stats.write_errors += 1
                            if not self._stats.first_write_error:
                                self._stats.first_write_error = f"{item[1]}: {exc}"
                    with self._lock:
                        self._stats.writer_busy_s += time.perf_counter() - started
                if pending and time.monotonic() - last_flush >= self._flush_interval_s:
                    self._writer.flush()  # ends the chunk
                    self._seal()
                    with self._lock:
                        self._stats.chunks_flushed += 1
                    last_flush = time.monotonic()
                    pending = False
            stats = self.stats
            self._writer.add_metadata("recorder", metadata_strings(dataclasses.asdict(stats)))
            self._writer.finish()
            self._file.truncate()  # the summary and footer are longer than the seal; never leave its end
        except BaseException as exc:  # disk full, closed file ...: surface it from close()
            self._error_text = f"{type(exc).__name__}: {exc}"
            self._error = exc
            with self._lock:
                self._closed = True
        finally:
            try:
                self._file.close()
            except OSError:
                pass


def flight_file_path(directory: str | Path, when: float | None = None) -> Path:
    """<directory>/flight-YYYYmmdd-HHMMSS.mcap (UTC), with -2, -3 ... if that name is taken."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if when is None else when))
    directory = Path(directory)
    path = directory / f"flight-{stamp}.mcap"
    n = 2
    while path.exists():
        path = directory / f"flight-{stamp}-{n}.mcap"
        n += 1
    return path


def open_flight_recorder(config: AutolandConfig, *, record_dir: str | Path | None = None, enabled: bool | None = None,
                         drone: Mapping[str, Any] | None = None, **metadata: Any) -> FlightRecorder | None:
    """The recorder `autoland fly` uses: None when recording is off (--no-record or config
    record.enabled false), else a FlightRecorder on a new timestamped file in record_dir (default
    config record.directory, relative to the working directory), with the flight's metadata."""
    params = config.record
    if not (params.enabled if enabled is None else enabled):
        return None
    directory = Path(record_dir if record_dir is not None else params.directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"{directory}: cannot create the recording directory: {exc.strerror or exc}") from None
    return FlightRecorder.from_params(
        flight_file_path(directory), flight_metadata(config, drone=drone, **metadata), params
    )
