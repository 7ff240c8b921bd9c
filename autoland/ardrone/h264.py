"""H.264 on PyAV: a lowest-latency decoder to gray images, and the libx264 encoder of the sim.

The decoder runs without frame threading (frame threads buffer one frame per thread) and with
the low-delay flag, and hands out the Y plane as is: a gray uint8 (H, W) array, no colour
conversion. It never raises on corrupt data: it waits for the first IDR, counts what it skips
and every decode error, and after an error waits for the next IDR rather than hand out frames
predicted from a broken reference (the drone sends an IDR every 15 frames, 0.5 s).

The encoder is libx264 Baseline with tune zerolatency (no lookahead, no B-frames: one access
unit out per frame in), an IDR every `gop` frames, SPS/PPS repeated before each IDR, Annex-B.
Gray goes in as the Y plane with neutral chroma, so the decoder's gray is the encoder's input up
to compression loss.
"""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np
from av.codec.context import Flags, Flags2, ThreadType
from av.video.codeccontext import VideoCodecContext

from autoland.ardrone._annexb import contains_idr


class H264Decoder:
    """Annex-B access units in, gray frames out. Counters: decoded, errors, skipped_before_idr,
    skipped_after_error."""

    def __init__(self, wait_for_idr_after_error: bool = True) -> None:
        self.wait_for_idr_after_error = wait_for_idr_after_error
        self.decoded = 0
        self.errors = 0
        self.skipped_before_idr = 0
        self.skipped_after_error = 0
        self._seen_idr = False
        self._waiting_for_idr = True
        self._context = self._open()

    @staticmethod
    def _open() -> VideoCodecContext:
        context = av.CodecContext.create("h264", "r")
        context.thread_type = ThreadType.NONE
        context.thread_count = 1
        context.flags = int(Flags.low_delay)
        context.flags2 = int(Flags2.fast)
        return context

    def decode(self, payload: bytes) -> list[np.ndarray]:
        """Every picture this access unit completes (normally one); [] while skipping or on error."""
        if not payload:
            return []
        if self._waiting_for_idr:
            if not contains_idr(payload):
                if self._seen_idr:
                    self.skipped_after_error += 1
                else:
                    self.skipped_before_idr += 1
                return []
            self._waiting_for_idr = False
            self._seen_idr = True
        try:
            frames = self._context.decode(av.Packet(bytes(payload)))
        except (av.FFmpegError, ValueError, OSError):
            self._on_error()
            return []
        images = []
        for frame in frames:
            if frame.is_corrupt:
                self._on_error()
                continue
            images.append(_y_plane(frame))
        self.decoded += len(images)
        return images

    def _on_error(self) -> None:
        self.errors += 1
        if self.wait_for_idr_after_error:
            self._waiting_for_idr = True
            try:
                self._context.flush_buffers()
            except (av.FFmpegError, ValueError, OSError):
                self._context = self._open()


def _y_plane(frame: av.VideoFrame) -> np.ndarray:
    """The luma plane as (height, width) uint8, without a copy when rows are not padded."""
    plane = frame.planes[0]
    rows = np.frombuffer(memoryview(plane), dtype=np.uint8)[: plane.line_size * frame.height]
    image = rows.reshape(frame.height, plane.line_size)
    if plane.line_size == frame.width:
        return image
    return np.ascontiguousarray(image[:, : frame.width])


class H264Encoder:
    """Gray frames in, Annex-B access units out: `encode(gray) -> [(access_unit, is_idr)]`."""

    def __init__(self, width: int, height: int, fps: int = 30, gop: int = 15, bitrate_kbps: int = 0) -> None:
        if width <= 0 or height <= 0 or width % 2 or height % 2:
            raise ValueError(f"H.264 4:2:0 needs even positive dimensions, got {width}x{height}")
        if fps <= 0 or gop <= 0:
            raise ValueError(f"fps and gop must be positive, got fps={fps} gop={gop}")
        self.width, self.height, self.fps, self.gop = width, height, int(fps), int(gop)
        context = av.CodecContext.create("libx264", "w")
        context.width = width
        context.height = height
        context.pix_fmt = "yuv420p"
        context.time_base = Fraction(1, self.fps)
        context.framerate = Fraction(self.fps, 1)
        context.gop_size = self.gop
        context.max_b_frames = 0
        context.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "profile": "baseline",
            "level": "3.0",  # what the drone streams (docs/protocol.md, section 3)
            # A fixed IDR cadence (no scene-cut IDRs), one thread so output is deterministic,
            # parameter sets before every IDR so a viewer can join at any IDR.
            "x264-params": f"keyint={self.gop}:min-keyint={self.gop}:scenecut=0:threads=1:repeat-headers=1",
        }
        if bitrate_kbps < 0:
            raise ValueError(f"bitrate_kbps must be >= 0, got {bitrate_kbps}")
        if bitrate_kbps:
            # Average bitrate with a one-second VBV buffer, as a streaming drone encodes (0: constant quality).
            context.bit_rate = int(bitrate_kbps) * 1000
            context.options["x264-params"] += f":vbv-maxrate={int(bitrate_kbps)}:vbv-bufsize={int(bitrate_kbps)}"
        self._context = context
        # Y rows, then the U and V planes at neutral 128 (no colour).
        self._yuv = np.full((height * 3 // 2, width), 128, dtype=np.uint8)
        self._pts = 0
        self._flushed = False
        self.frames = 0

    def encode(self, gray: np.ndarray) -> list[tuple[bytes, bool]]:
        if self._flushed:
            raise ValueError("H264Encoder: encode after flush")
        gray = np.asarray(gray)
        if gray.dtype != np.uint8 or gray.shape != (self.height, self.width):
            raise ValueError(
                f"H264Encoder: expected uint8 ({self.height}, {self.width}), got {gray.dtype} {gray.shape}"
            )
        self._yuv[: self.height] = gray
        frame = av.VideoFrame.from_ndarray(self._yuv, format="yuv420p")
        frame.pts = self._pts
        self._pts += 1
        self.frames += 1
        return [(bytes(packet), bool(packet.is_keyframe)) for packet in self._context.encode(frame)]

    def flush(self) -> list[tuple[bytes, bool]]:
        """Whatever the encoder still holds (nothing, with zerolatency); no encode afterwards."""
        if self._flushed:
            return []
        self._flushed = True
        return [(bytes(packet), bool(packet.is_keyframe)) for packet in self._context.encode(None)]
