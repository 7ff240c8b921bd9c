"""PaVE, Parrot's video encapsulation on TCP 5555: a streaming splitter and the encoder.

Every H.264 access unit is preceded by a little-endian header starting with "PaVE" (protocol
docs/protocol.md, section 3); `header_size` (64, or 68 on firmware 2.4) says where the payload starts and is
always honoured. TCP gives no boundaries, so `PaveSplitter.feed` takes arbitrary chunks and
returns whole frames. Corruption is survived, never raised:

* bytes that do not start a plausible header are skipped up to the next "PaVE" signature
  (counted in `bytes_skipped`; each run of skipped bytes is one of `resyncs`);
* a header is plausible when `header_size` is within [64, max_header_bytes] and `payload_size`
  within `max_payload_bytes`, so a corrupted size is never allocated (memory stays bounded);
* a frame whose claimed payload contains another plausible header (its payload_size grew) is
  dropped and the stream resumes at that header, so the frame after the damage is not lost.

Pure: no sockets, no clock.
"""

from __future__ import annotations

import dataclasses
import struct
from dataclasses import dataclass
from typing import Any

from autoland.ardrone._annexb import parameter_set_sizes
from autoland.errors import AutolandError

SIGNATURE = b"PaVE"
PAVE_VERSION = 2
CODEC_H264 = 4  # Parrot's CODEC_MPEG4_AVC
FRAME_TYPE_IDR = 1
FRAME_TYPE_I = 2
FRAME_TYPE_P = 3
FRAME_TYPE_HEADERS = 4
CONTROL_ADVERTISEMENT = 1 << 0  # header only: the frame itself is not in this stream
CONTROL_LAST_FRAME = 1 << 1

MIN_HEADER_BYTES = 64
MAX_HEADER_BYTES = 128  # firmware sends 64 or 68; more is treated as corruption
DEFAULT_MAX_PAYLOAD_BYTES = 1 << 20  # a 640x360 IDR is ~10-60 KiB
MAX_CANDIDATES_PER_FEED = 64  # false "PaVE" signatures judged per chunk before it counts as a flood

# Offsets 0..51; 46..47 are reserved (always zero on real streams); 52..header_size reserved.
_FIXED = struct.Struct("<4sBBHIHHHHIIBBBBIIHBBBB2xI")
_PLAUSIBLE_PREFIX = 12  # signature, version, codec, header_size, payload_size
_SIZES = struct.Struct("<HI")  # header_size, payload_size at offset 6


class PaveError(AutolandError, ValueError):
    """A frame that cannot be encoded (a field out of range); the splitter never raises."""


@dataclass(frozen=True)
class PaveFrame:
    """One PaVE frame: every header field and the payload (an H.264 access unit, Annex-B)."""

    version: int = PAVE_VERSION
    codec: int = CODEC_H264
    header_size: int = MIN_HEADER_BYTES
    payload_size: int = 0
    encoded_width: int = 640
    encoded_height: int = 368
    display_width: int = 640
    display_height: int = 360
    frame_number: int = 0
    timestamp_ms: int = 0
    total_chunks: int = 1
    chunk_index: int = 0
    frame_type: int = FRAME_TYPE_P
    control: int = 0
    stream_bytes_position: int = 0  # the two u32 words at 32 and 36 as one u64
    stream_id: int = 0
    total_slices: int = 1
    slice_index: int = 0
    sps_size: int = 0  # bytes of the SPS NAL at the payload start, start code included
    pps_size: int = 0
    advertised_size: int = 0
    payload: bytes = b""
    # Header bytes 52..header_size (reserved; firmware 2.4's 68-byte header fills them);
    # empty = zeros.
    reserved: bytes = b""

    @property
    def is_idr(self) -> bool:
        return self.frame_type == FRAME_TYPE_IDR

    @property
    def is_advertisement(self) -> bool:
        return bool(self.control & CONTROL_ADVERTISEMENT)

    def header_fields(self) -> dict[str, Any]:
        """Every header field (no payload), for JSON and logs."""
        fields = dataclasses.asdict(self)
        del fields["payload"]
        fields["reserved"] = self.reserved.hex()
        return fields


_FIELD_WIDTHS = {
    "version": 8, "codec": 8, "header_size": 16, "payload_size": 32, "encoded_width": 16,
    "encoded_height": 16, "display_width": 16, "display_height": 16, "frame_number": 32,
    "timestamp_ms": 32, "total_chunks": 8, "chunk_index": 8, "frame_type": 8, "control": 8,
    "stream_bytes_position": 64, "stream_id": 16, "total_slices": 8, "slice_index": 8, "sps_size": 8,
    "pps_size": 8, "advertised_size": 32,
}  # fmt: skip


def make_pave_frame(payload: bytes = b"", **fields: Any) -> PaveFrame:
    """A frame for `payload` with sensible defaults: payload_size and advertised_size from the
    payload, sps_size/pps_size from its leading parameter sets when not given."""
    payload = bytes(payload)
    fields.setdefault("payload_size", len(payload))
    fields.setdefault("advertised_size", fields["payload_size"])
    if "sps_size" not in fields and "pps_size" not in fields:
        fields["sps_size"], fields["pps_size"] = parameter_set_sizes(payload[:1024])
    try:
        return PaveFrame(payload=payload, **fields)
    except TypeError as exc:
        raise PaveError(f"PaVE frame: {exc}") from None


def encode_pave(frame: PaveFrame | None = None, /, **fields: Any) -> bytes:
    """Header + payload of `frame`, or of `make_pave_frame(**fields)`; fields given with a frame
    replace its own. 64-byte header by default; `header_size=68` adds the firmware 2.4 bytes."""
    if frame is None:
        frame = make_pave_frame(**fields)
    elif fields:
        try:
            frame = dataclasses.replace(frame, **fields)
        except TypeError as exc:
            raise PaveError(f"PaVE frame: {exc}") from None
    for name, bits in _FIELD_WIDTHS.items():
        value = getattr(frame, name)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 1 << bits:
            raise PaveError(f"PaVE {name} must be an unsigned {bits}-bit integer, got {value!r}")
    if not MIN_HEADER_BYTES <= frame.header_size <= MAX_HEADER_BYTES:
        raise PaveError(f"PaVE header_size must be in {MIN_HEADER_BYTES}..{MAX_HEADER_BYTES}, got {frame.header_size}")
    reserved_size = frame.header_size - _FIXED.size
    if len(frame.reserved) not in (0, reserved_size):
        raise PaveError(f"PaVE reserved must be empty or {reserved_size} bytes, got {len(frame.reserved)}")
    if frame.is_advertisement:
        if frame.payload:
            raise PaveError("PaVE advertisement frames carry no payload")
    elif frame.payload_size != len(frame.payload):
        raise PaveError(f"PaVE payload_size {frame.payload_size} != payload length {len(frame.payload)}")
    header = _FIXED.pack(
        SIGNATURE, frame.version, frame.codec, frame.header_size, frame.payload_size,
        frame.encoded_width, frame.encoded_height, frame.display_width, frame.display_height,
        frame.frame_number, frame.timestamp_ms, frame.total_chunks, frame.chunk_index,
        frame.frame_type, frame.control, frame.stream_bytes_position & 0xFFFFFFFF,
        frame.stream_bytes_position >> 32, frame.stream_id, frame.total_slices, frame.slice_index,
        frame.sps_size, frame.pps_size, frame.advertised_size,
    )  # fmt: skip
    return header + (frame.reserved or bytes(reserved_size)) + bytes(frame.payload)


def parse_pave_header(header: bytes, payload: bytes = b"") -> PaveFrame:
    """A frame from one whole header (header_size bytes) and its payload."""
    if len(header) < _FIXED.size or header[:4] != SIGNATURE:
        raise PaveError("not a PaVE header")
    (
        _, version, codec, header_size, payload_size, encoded_width, encoded_height, display_width,
        display_height, frame_number, timestamp_ms, total_chunks, chunk_index, frame_type, control,
        position_low, position_high, stream_id, total_slices, slice_index, sps_size, pps_size,
        advertised_size,
    ) = _FIXED.unpack_from(header)  # fmt: skip
    return PaveFrame(
        version=version, codec=codec, header_size=header_size, payload_size=payload_size,
        encoded_width=encoded_width, encoded_height=encoded_height, display_width=display_width,
        display_height=display_height, frame_number=frame_number, timestamp_ms=timestamp_ms,
        total_chunks=total_chunks, chunk_index=chunk_index, frame_type=frame_type, control=control,
        stream_bytes_position=position_low | position_high << 32, stream_id=stream_id, total_slices=total_slices,
        slice_index=slice_index, sps_size=sps_size, pps_size=pps_size, advertised_size=advertised_size,
        payload=bytes(payload), reserved=bytes(header[_FIXED.size : header_size]),
    )


class PaveSplitter:
    """Whole frames out of arbitrary chunks of a PaVE byte stream. Never raises on the data.

    Memory is bounded: between calls it holds less than max_header_bytes + max_payload_bytes + 12
    bytes (one frame in progress, plus the start of a header it cannot judge yet). So is the work
    of one call: it judges at most `max_candidates_per_feed` "PaVE" signatures that turn out not to
    start a frame; past that the data is a flood, and everything buffered is dropped
    (`flood_discards`), a frame in progress included.
    """

    def __init__(self, max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES, max_header_bytes: int = MAX_HEADER_BYTES,
                 max_candidates_per_feed: int = MAX_CANDIDATES_PER_FEED):
        if max_payload_bytes < 0 or not MIN_HEADER_BYTES <= max_header_bytes <= 0xFFFF:
            raise ValueError(f"bad PaveSplitter bounds: payload {max_payload_bytes}, header {max_header_bytes}")
        if max_candidates_per_feed < 1:
            raise ValueError(f"max_candidates_per_feed must be >= 1, got {max_candidates_per_feed}")
        self.max_payload_bytes = max_payload_bytes
        self.max_header_bytes = max_header_bytes
        self.max_candidates_per_feed = max_candidates_per_feed
        self.flood_discards = 0
        self._candidates_left = max_candidates_per_feed
        self.frames = 0
        self.bytes_skipped = 0
        self.resyncs = 0
        self.bytes_fed = 0
        self._buffer = bytearray()
        self._scanned_to = 0  # payload bytes of the pending frame already searched for a header
        self._skipping = False  # inside a run of skipped bytes (one resync per run)

    @property
    def buffered(self) -> int:
        """Bytes held for the frame in progress."""
        return len(self._buffer)

    def feed(self, chunk: bytes) -> list[PaveFrame]:
        """Append a chunk; every frame completed by it, in stream order."""
        self._buffer += chunk
        self.bytes_fed += len(chunk)
        self._candidates_left = self.max_candidates_per_feed
        frames = []
        while (frame := self._next_frame()) is not None:
            frames.append(frame)
        return frames

    def _skip(self, count: int) -> None:
        del self._buffer[:count]
        self._scanned_to = 0
        self.bytes_skipped += count
        if not self._skipping:
            self.resyncs += 1
            self._skipping = True

    def _false_header(self) -> bool:
        """Count one signature that did not start a frame; True when this call's budget is spent."""
        self._candidates_left -= 1
        return self._candidates_left <= 0

    def _discard_flood(self) -> None:
        self._skip(len(self._buffer))
        self.flood_discards += 1

    def _plausible(self, at: int) -> bool | None:
        """Whether a plausible header starts at `at` (None: not enough bytes yet to tell)."""
        buf = self._buffer
        if len(buf) - at < _PLAUSIBLE_PREFIX:
            return None
        header_size, payload_size = _SIZES.unpack_from(buf, at + 6)
        return MIN_HEADER_BYTES <= header_size <= self.max_header_bytes and payload_size <= self.max_payload_bytes

    def _embedded_header(self, start: int, stop: int) -> tuple[int, bool | None] | None:
        """The first "PaVE" in buffer[start:stop] that is plausible (True) or cannot be judged
        yet (None); None when there is none."""
        at = self._buffer.find(SIGNATURE, start, stop)
        while at >= 0:
            verdict = self._plausible(at)
            if verdict is None or verdict:
                return at, verdict
            if self._false_header():
                return -1, False  # a flood
            at = self._buffer.find(SIGNATURE, at + 1, stop)
        return None

    def _next_frame(self) -> PaveFrame | None:
        buf = self._buffer
        if not buf:  # the usual state after a frame: chunks end where frames do
            return None
        while True:
            if not buf.startswith(SIGNATURE):
                found = buf.find(SIGNATURE, 1)
                if found < 0:
                    # Keep a tail that may be the start of a signature split across chunks.
                    keep = next((k for k in (3, 2, 1) if buf.endswith(SIGNATURE[:k])), 0)
                    if len(buf) > keep:
                        self._skip(len(buf) - keep)
                    return None
                self._skip(found)
                continue
            plausible = self._plausible(0)
            if plausible is None:
                return None
            if not plausible:
                if self._false_header():
                    self._discard_flood()
                    return None
                self._skip(1)
                continue
            header_size, payload_size = _SIZES.unpack_from(buf, 6)
            if len(buf) < header_size:
                return None
            advertisement = bool(buf[31] & CONTROL_ADVERTISEMENT)
            end = header_size if advertisement else header_size + payload_size
            # A plausible header inside the claimed payload means this header's size is corrupt.
            search_to = min(len(buf), end)
            hit = self._embedded_header(max(header_size, self._scanned_to), search_to)
            if hit is not None:
                at, verdict = hit
                if at < 0:
                    self._discard_flood()
                    return None
                if verdict:
                    self._skip(at)
                    continue
                self._scanned_to = at  # too few bytes after it to judge yet
                return None
            self._scanned_to = max(header_size, search_to - len(SIGNATURE) + 1)
            if len(buf) < end:
                return None
            with memoryview(buf) as view:  # one copy of each part (released before the del)
                frame = parse_pave_header(bytes(view[:header_size]), bytes(view[header_size:end]))
            del buf[:end]
            self._scanned_to = 0
            self._skipping = False
            self.frames += 1
            return frame
