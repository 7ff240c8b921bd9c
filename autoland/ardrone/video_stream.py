"""The drone's video from TCP bytes to pictures, connection by connection.

Each TCP connection is a new stream: a new PaVE splitter for its bytes and a new H.264 decoder
for its frames (the decoder waits for the stream's first IDR). Pure: no sockets, threads or
clock. ArDroneLink splits on its receive thread and decodes on its decode thread (the two halves
share no state); ReplayDrone does both in turn.
"""

from __future__ import annotations

import numpy as np

from autoland.ardrone.h264 import H264Decoder
from autoland.ardrone.pave import PaveFrame, PaveSplitter


class VideoStream:
    def __init__(self, max_payload_bytes: int) -> None:
        self.max_payload_bytes = max_payload_bytes
        self.generation = 0  # connections so far; frames carry the one they came in on
        self.splitter = PaveSplitter(max_payload_bytes=max_payload_bytes)
        self._decoder: H264Decoder | None = None
        self._decoder_generation = 0
        self.frames_decoded = 0
        self.decode_errors = 0

    # -- the receive half ---------------------------------------------------------------------

    def connect(self) -> int:
        """A new connection: a fresh splitter. Returns the connection's generation."""
        self.generation += 1
        self.splitter = PaveSplitter(max_payload_bytes=self.max_payload_bytes)
        return self.generation

    def split(self, chunk: bytes) -> list[PaveFrame]:
        """The PaVE frames completed by `chunk` (the splitter resyncs on garbage by itself)."""
        return self.splitter.feed(chunk)

    # -- the decode half ----------------------------------------------------------------------

    def decode(self, frame: PaveFrame, generation: int) -> tuple[list[np.ndarray], int]:
        """The pictures `frame` completes and the decode errors it caused. A frame of another
        generation than the last one decoded starts a new decoder."""
        if self._decoder is None or generation != self._decoder_generation:
            self._decoder = H264Decoder()
            self._decoder_generation = generation
        if not frame.payload:
            return [], 0  # advertisement frames carry no data
        decoder = self._decoder
        errors_before = decoder.errors
        images = decoder.decode(frame.payload)
        errors = decoder.errors - errors_before
        self.decode_errors += errors
        self.frames_decoded += len(images)
        return images, errors

    @property
    def skipped_before_idr(self) -> int:
        """Frames the current decoder dropped while waiting for its first IDR."""
        return 0 if self._decoder is None else self._decoder.skipped_before_idr
