"""The bottom camera's pictures in a recording: the raw video bytes through the PaVE splitter and
the H.264 decoder, as the station received them. Pure: a Recording in, gray frames out."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from autoland.ardrone.video_stream import VideoStream
from autoland.record.reader import Recording


@dataclass(frozen=True)
class RecordedFrame:
    index: int  # decoded pictures before this one in the recording
    t_recv_s: float  # log time of the video bytes that completed it
    frame_number: int  # the PaVE header's
    gray: np.ndarray  # (height, width) uint8


def recorded_frames(recording: Recording, max_payload_bytes: int) -> Iterator[RecordedFrame]:
    """Every picture the recorded video bytes decode to, in order (`max_payload_bytes`: config
    link.video_max_payload_bytes, the largest access unit accepted)."""
    stream = VideoStream(max_payload_bytes)
    index = 0
    for message in recording.topic("video_in"):
        for frame in stream.split(message.data):
            images, _errors = stream.decode(frame, stream.generation)
            for gray in images:
                yield RecordedFrame(index, message.t_s, int(frame.frame_number), gray)
                index += 1
