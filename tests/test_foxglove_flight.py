"""`autoland fly --sim --live`: a short simulated flight served to a WebSocket viewer and recorded.

One flight (the predictive strategy, ~10 s in real time) for every test here: a client speaking
`foxglove.websocket.v1` connects to the live port printed by fly, subscribes to the video and the
transforms and counts what arrives while the drone flies; the recording is then opened with mcap's
own reader.
"""

from __future__ import annotations

import base64
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import av
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from autoland.bench.live_client import LiveClient
from autoland.record.reader import read_recording
from autoland.record.schemas import ANNOTATIONS_TOPIC, FOXGLOVE_TOPICS, TF_TOPIC, VIDEO_TOPIC

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


class _Viewer(threading.Thread):
    """Connects once fly prints its live address; subscribes; counts until the server goes away."""

    def __init__(self, stderr_lines: list[str], ready: threading.Event):
        super().__init__(daemon=True)
        self.lines, self.ready = stderr_lines, ready
        self.client: LiveClient | None = None
        self.error: BaseException | None = None
        self.receive_window: tuple[float, float] | None = None

    def run(self) -> None:
        try:
            if not self.ready.wait(60):
                raise TimeoutError("fly never printed its live address")
            url = next(m.group(0) for line in self.lines if (m := re.search(r"ws://127\.0\.0\.1:\d+", line)))
            client = LiveClient(url, keep=3)
            client.wait_for_channels([VIDEO_TOPIC, TF_TOPIC])
            client.subscribe([VIDEO_TOPIC, TF_TOPIC])
            self.client = client
            started = time.monotonic()
            while client.receive(1.0):
                pass
            self.receive_window = (started, time.monotonic())
        except BaseException as exc:  # noqa: BLE001 - reported by the tests
            self.error = exc


@pytest.fixture(scope="module")
def live_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("live-flight")
    summary = out / "summary.json"
    command = [sys.executable, "-m", "autoland", "fly", "--sim", "--strategy", "predictive", "--live", "127.0.0.1:0",
               "--record-dir", str(out), "--summary-json", str(summary)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(command, cwd=out, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                               text=True)
    lines: list[str] = []
    ready = threading.Event()
    viewer = _Viewer(lines, ready)
    viewer.start()
    assert process.stderr is not None
    for line in process.stderr:
        lines.append(line)
        if line.startswith("live: serving"):
            ready.set()
    code = process.wait(timeout=120)
    viewer.join(timeout=10)
    recordings = sorted(out.glob("flight-*.mcap"))
    return {"code": code, "stderr": "".join(lines), "summary": json.loads(summary.read_text()), "viewer": viewer,
            "recording": recordings[0] if recordings else None}


def test_the_flight_still_lands(live_flight):
    assert live_flight["code"] == 0, live_flight["stderr"][-2000:]
    summary = live_flight["summary"]
    assert summary["landed"] and summary["on_marker"]
    assert summary["recording"]["complete"]


def test_a_websocket_client_receives_video_and_transforms_while_it_flies(live_flight):
    viewer = live_flight["viewer"]
    assert viewer.error is None, repr(viewer.error)
    client = viewer.client
    assert client is not None and client.subprotocol == "foxglove.websocket.v1"
    video, tf = client.tallies[VIDEO_TOPIC], client.tallies[TF_TOPIC]
    duration_s = live_flight["summary"]["duration_s"]
    # Most of the flight's frames (15 fps or more) and control steps arrive, spread over the flight.
    assert video.messages > 5 * duration_s and tf.messages > 10 * duration_s
    assert video.last_log_time_ns - video.first_log_time_ns > 0.6 * duration_s * 1e9
    # What arrives decodes with the schema the server advertised: CompressedVideo of the bottom camera.
    video_class = _message_class(client.channels[VIDEO_TOPIC])
    for sample in video.samples:
        frame = video_class.FromString(sample)
        assert frame.format == "h264" and frame.frame_id == "bottom_camera" and frame.data.count(b"\x00\x00\x01")


def _message_class(channel: dict):
    """The protobuf class of an advertised channel, from its base64 FileDescriptorSet."""
    descriptors = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in descriptors.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def _decoded(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(channel.topic, schema.name if schema else "", proto)
                for schema, channel, _, proto in reader.iter_decoded_messages(topics=list(FOXGLOVE_TOPICS))]


def test_the_recording_has_the_channels_a_picture_and_the_annotations_of_the_fixes(live_flight):
    path = live_flight["recording"]
    assert path is not None
    messages = _decoded(path)
    assert {topic: schema for topic, schema, _ in messages} == FOXGLOVE_TOPICS
    codec = av.CodecContext.create("h264", "r")
    picture = None
    for topic, _, proto in messages:
        if topic == VIDEO_TOPIC and picture is None:
            frames = codec.decode(av.Packet(proto.data))
            picture = frames[0] if frames else None
    assert picture is not None and (picture.width, picture.height) == (640, 360)

    recording = read_recording(path)
    assert recording.complete and not recording.problems
    fixes = [value for _, value in recording.values("marker")]
    annotations = [proto for topic, _, proto in messages if topic == ANNOTATIONS_TOPIC]
    assert len(annotations) == len(fixes)
    matched = 0
    for fix, annotation in zip(fixes, annotations, strict=True):
        outlines = [p for p in annotation.points if p.thickness == 2.0]
        if fix["seen"]:
            np.testing.assert_allclose([(p.x, p.y) for p in outlines[0].points], fix["corners_px"], atol=1e-3)
            matched += 1
        else:
            assert not outlines
    assert matched > 20


def test_replay_works_on_the_new_recording(live_flight):
    result = subprocess.run([sys.executable, "-m", "autoland", "replay", str(live_flight["recording"]), "--fast"],
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "same state sequence" in result.stdout and "outcome: landed" in result.stdout
