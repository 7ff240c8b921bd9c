"""Config section of the flight recorder (autoland/record/recorder.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from autoland.config import POSITIVE


@dataclass(frozen=True)
class RecordParams:
    # `autoland fly` records unless --no-record; files go to <directory>/flight-<UTC stamp>.mcap,
    # a relative directory being taken from the working directory.
    enabled: bool
    directory: str
    # Bounded queue between the callers (link threads, control loop) and the writer thread;
    # when it is full a message is dropped and counted, the caller never waits.
    queue_max_messages: int = field(metadata={"min": 16})
    # An MCAP chunk is compressed and written once it holds this many bytes ...
    chunk_size_bytes: int = field(metadata={"min": 1024})
    # ... or once its oldest message is this old: a killed process loses at most this much.
    flush_interval_s: float = field(metadata={**POSITIVE, "max": 3600})
    compression: Literal["zstd", "lz4", "none"]
    # Reading: a chunk declaring more than this uncompressed is skipped (autoland/record/reader.py),
    # so a small hostile file cannot make the reader allocate gigabytes.
    max_chunk_bytes: int = field(metadata={"min": 1024, "max": 2**32})
    # Foxglove's well-known channels (video, annotations, transforms, scene, log) beside the raw and
    # JSON ones, converted on a thread of their own (autoland/record/foxglove_feed.py).
    foxglove_channels: bool = True
    # `fly --live`: messages the WebSocket server keeps per client before dropping the oldest.
    foxglove_live_backlog: int = field(default=1024, metadata={"min": 16, "max": 1_000_000})

