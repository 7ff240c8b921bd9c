"""Foxglove's well-known channels: conversion of recorded flights, the feed, the live server and replay --live."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import av
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from websockets.exceptions import InvalidHandshake, InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from autoland.ardrone._annexb import NAL_IDR, NAL_PPS, NAL_SPS, nal_units
from autoland.bench.live_client import LiveClient
from autoland.cli import main as cli_main
from autoland.frames import ground_from_body
from autoland.params import load_config
from autoland.record.foxglove_channels import FoxgloveChannels, FoxgloveMessage, quaternion_from_rotation
from autoland.record.foxglove_feed import FoxgloveFeed, RecorderFanout
from autoland.record.reader import read_recording
from autoland.record.recorder import FlightRecorder
from autoland.record.schemas import FOXGLOVE_TOPICS, TF_TOPIC, VIDEO_TOPIC
from autoland.station.live import LiveError, LiveServer, flight_view, parse_address, play_recording

DATA = Path(__file__).parent / "data"


def _channels_for(recording) -> FoxgloveChannels:
    return FoxgloveChannels(flight_view(load_config(None, base=recording.config())))


@pytest.fixture(scope="module")
def converted(tmp_path_factory) -> tuple[Path, object]:
    """tests/data/clean.mcap (recorded before the Foxglove channels existed) converted into a new file."""
    recording = read_recording(DATA / "clean.mcap")
    path = tmp_path_factory.mktemp("foxglove") / "clean-foxglove.mcap"
    channels = _channels_for(recording)
    with FlightRecorder(path) as recorder:
        play_recording(recording, channels, recorder.foxglove, speed=1e9)
    return path, recording


def decoded_messages(path: Path) -> list[tuple[str, str, int, object]]:
    """(topic, schema name, log time, decoded protobuf) of every Foxglove message, by mcap's own reader."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(channel.topic, schema.name if schema else "", message.log_time, proto)
                for schema, channel, message, proto in reader.iter_decoded_messages(topics=list(FOXGLOVE_TOPICS))]


def stamp_ns(proto) -> int:
    return proto.timestamp.seconds * 1_000_000_000 + proto.timestamp.nanos


def test_old_recording_converts_to_every_channel_with_its_schema(converted):
    path, recording = converted
    messages = decoded_messages(path)
    schemas = {topic: schema for topic, schema, _, _ in messages}
    assert schemas == FOXGLOVE_TOPICS
    counts = Counter(topic for topic, _, _, _ in messages)
    seen = sum(1 for _, value in recording.values("marker") if value["seen"])
    assert counts["/camera/bottom/annotations"] == len(recording.values("marker"))
    assert counts[TF_TOPIC] == len(recording.values("estimate")) + seen
    assert 0.9 * len(recording.values("marker")) < counts[VIDEO_TOPIC] <= len(recording.values("marker")) + 5
    assert counts["/log"] == len(recording.values("transition")) + 1  # and the summary


def test_keyframes_carry_parameter_sets_and_decode_to_640x360(converted):
    path, _ = converted
    videos = [proto for topic, _, _, proto in decoded_messages(path) if topic == VIDEO_TOPIC]
    first_types = {t for _, _, t in nal_units(videos[0].data)}
    assert NAL_IDR in first_types and NAL_SPS in first_types and NAL_PPS in first_types  # starts on a keyframe
    assert all(v.format == "h264" and v.frame_id == "bottom_camera" for v in videos)
    codec = av.CodecContext.create("h264", "r")
    pictures = []
    for video in videos[:10]:
        pictures.extend(codec.decode(av.Packet(video.data)))
    assert pictures and (pictures[0].width, pictures[0].height) == (640, 360)
    gray = pictures[0].to_ndarray(format="gray")
    assert gray.shape == (360, 640) and gray.std() > 1.0  # a picture, not a blank frame


def test_annotation_corners_match_the_marker_fixes(converted):
    path, recording = converted
    messages = decoded_messages(path)
    annotations = [proto for topic, _, _, proto in messages if topic == "/camera/bottom/annotations"]
    fixes = [value for _, value in recording.values("marker")]
    assert len(annotations) == len(fixes)
    videos = {stamp_ns(proto) for topic, _, _, proto in messages if topic == VIDEO_TOPIC}
    outlined = 0
    for fix, annotation in zip(fixes, annotations, strict=True):
        outlines = [p for p in annotation.points if p.thickness == 2.0]
        if not fix["seen"]:
            assert not outlines and not annotation.circles
            continue
        outlined += 1
        (outline,) = outlines
        corners = [(p.x, p.y) for p in outline.points]
        np.testing.assert_allclose(corners, fix["corners_px"], atol=1e-3)  # float32 on the wire
        (reference,) = annotation.circles
        np.testing.assert_allclose((reference.position.x, reference.position.y), fix["center_px"], atol=1e-3)
        assert annotation.texts[0].text == "id 586"
        # The same timestamp as the frame it was found in, and that is the fix's capture time.
        assert stamp_ns(annotation) in videos
        assert abs(stamp_ns(annotation) - fix["t_capture_s"] * 1e9) < 2
    assert outlined > 100


def test_transforms_follow_the_estimate_and_the_fix(converted):
    path, recording = converted
    transforms = [proto for topic, _, _, proto in decoded_messages(path) if topic == TF_TOPIC]
    estimated = [t for t in transforms if t.transforms[0].child_frame_id == "body"]
    assert len(estimated) == len(recording.values("estimate"))
    for proto, (_, estimate) in zip(estimated, recording.values("estimate"), strict=True):
        ground_body, body_camera = proto.transforms
        assert (ground_body.parent_frame_id, body_camera.parent_frame_id, body_camera.child_frame_id) == (
            "ground", "body", "bottom_camera")
        translation = ground_body.translation
        np.testing.assert_allclose((translation.x, translation.y, translation.z), estimate["position_g_m"], atol=1e-9)
        q = ground_body.rotation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        assert abs(math.remainder(yaw - estimate["yaw_rad"], 2 * math.pi)) < 1e-6
        # The bottom camera looks down: its z axis is the body's -z.
        c = body_camera.rotation
        assert abs((1 - 2 * (c.x * c.x + c.y * c.y)) - (-1.0)) < 1e-9
    vision = [t for t in transforms if t.transforms[0].child_frame_id == "vision_body"]
    assert len(vision) == sum(1 for _, value in recording.values("marker") if value["seen"])


def test_scene_has_the_marker_the_drone_its_path_and_the_touchdown(converted):
    path, recording = converted
    scenes = [proto for topic, _, _, proto in decoded_messages(path) if topic == "/scene"]
    last = {entity.id: entity for entity in scenes[-1].entities}
    assert set(last) == {"marker", "drone", "path", "touchdown"}
    assert last["drone"].frame_id == "body" and last["marker"].frame_id == "ground"
    marker_square = last["marker"].cubes[1]
    assert marker_square.size.x == pytest.approx(0.13) and marker_square.size.y == pytest.approx(0.13)
    path_points = last["path"].lines[0].points
    assert len(path_points) > 20
    estimates = [tuple(v["position_g_m"]) for _, v in recording.values("estimate")]
    points = [(p.x, p.y, p.z) for p in path_points]
    assert points[0] == pytest.approx(estimates[0], abs=1e-6)
    # Every point is an estimate, in order, at least 2 cm from the one before.
    assert all(min(math.dist(p, e) for e in estimates) < 1e-6 for p in points)
    assert all(math.dist(a, b) >= 0.02 - 1e-9 for a, b in zip(points, points[1:], strict=False))
    assert "touchdown" in last["touchdown"].texts[0].text
    assert not any(e.id == "touchdown" for s in scenes[:5] for e in s.entities)  # only once it landed


def test_log_has_every_transition(converted):
    path, recording = converted
    logs = [proto for topic, _, _, proto in decoded_messages(path) if topic == "/log"]
    expected = [f"{v['state']}: {v['reason']}" for _, v in recording.values("transition")]
    assert [entry.message for entry in logs[:-1]] == expected
    assert logs[-1].message.startswith("result: landed")


def test_reader_knows_the_new_channels(converted):
    path, _ = converted
    recording = read_recording(path)
    assert recording.complete and recording.problems == []
    assert {t: c.schema_name for t, c in recording.channels.items()} == FOXGLOVE_TOPICS
    assert all(c.message_encoding == "protobuf" for c in recording.channels.values())


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))
def test_quaternion_from_rotation_round_trips(roll, pitch, yaw):
    rotation = ground_from_body(roll, pitch, yaw)
    x, y, z, w = quaternion_from_rotation(rotation)
    back = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    np.testing.assert_allclose(back, rotation, atol=1e-9)


@pytest.fixture(scope="module")
def channels_factory():
    config = load_config(None)
    return lambda: FoxgloveChannels(flight_view(config))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=8))
def test_video_conversion_never_raises_on_garbage(channels_factory, chunks):
    channels = channels_factory()
    out = []
    for i, chunk in enumerate(chunks):
        out.extend(channels.raw("video_in", 10.0 + i, b"PaVE" + chunk if i % 2 else chunk))
    assert all(m.topic in FOXGLOVE_TOPICS for m in out)


_JSONISH = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner,
                                                                                     max_size=4), max_leaves=12)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["marker", "estimate", "navdata", "transition", "summary", "control"]),
       st.dictionaries(st.sampled_from(["seen", "corners_px", "center_px", "position_g_m", "yaw_rad", "roll_rad",
                                        "state", "reason", "t_s", "frame_number", "final_error_m"]), _JSONISH))
def test_odd_derived_messages_are_counted_not_raised(channels_factory, name, message):
    channels = channels_factory()
    out = channels.derived(name, 5.0, message)
    assert all(isinstance(m, FoxgloveMessage) for m in out)


@pytest.mark.parametrize(("text", "expected"), [
    ("127.0.0.1:8765", ("127.0.0.1", 8765)), ("localhost:0", ("localhost", 0)), (":9000", ("127.0.0.1", 9000)),
    ("9001", ("127.0.0.1", 9001)), ("0.0.0.0", ("0.0.0.0", 8765)), ("[::1]:8766", ("::1", 8766)),
])
def test_parse_address(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["host:port", "1.2.3.4:70000", "::1:80", "a b:1", "h:-1"])
def test_parse_address_refuses(text):
    with pytest.raises(LiveError, match="live address"):
        parse_address(text)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=30))
def test_parse_address_returns_a_port_or_a_live_error(text):
    try:
        host, port = parse_address(text)
    except LiveError as exc:
        assert str(exc).startswith("live address")
    else:
        assert 0 <= port <= 65535 and host


def test_feed_never_blocks_and_counts_what_it_drops(channels_factory):
    release = threading.Event()
    received: list[FoxgloveMessage] = []

    def slow_sink(message):
        release.wait(5.0)
        received.append(message)

    feed = FoxgloveFeed(channels_factory(), [slow_sink], queue_max_messages=4)
    started = time.perf_counter()
    for i in range(50):
        feed.derived("transition", 1.0 + i, {"t_s": 1.0 + i, "state": "HOLD", "reason": "test"})
    assert time.perf_counter() - started < 0.5
    release.set()
    stats = feed.close()
    assert stats.dropped > 0 and stats.queued + stats.dropped == 50
    assert len(received) == stats.queued == stats.messages


def test_the_feed_hands_derived_inputs_to_its_derived_sinks_as_json(channels_factory):
    wellknown: list[FoxgloveMessage] = []
    derived: list[FoxgloveMessage] = []
    feed = FoxgloveFeed(channels_factory(), [wellknown.append], derived_sinks=[derived.append])
    message = {"t_s": 3.0, "state": "ALIGN", "reason": "centred"}
    feed.derived("transition", 3.0, message)
    feed.close()
    assert [m.topic for m in wellknown] == ["/log"]
    assert [(m.topic, m.schema, m.log_time_ns, json.loads(m.data)) for m in derived] == [
        ("/transition", "autoland.Transition", 3_000_000_000, message)]


def test_a_failing_sink_is_left_out_and_the_others_go_on(channels_factory):
    received: list[FoxgloveMessage] = []

    def broken(message):
        raise ConnectionError("viewer gone")

    feed = FoxgloveFeed(channels_factory(), [broken, received.append])
    fanout = RecorderFanout(None, feed)
    for i in range(3):
        fanout.derived("transition", 1.0 + i, {"t_s": 1.0 + i, "state": "CENTRE", "reason": f"r{i}"})
    stats = feed.close()
    assert stats.sink_errors == 1 and "viewer gone" in stats.first_sink_error
    assert len(received) == 3 and fanout.error is None


def _message(topic: str, t_ns: int, data: bytes) -> FoxgloveMessage:
    return FoxgloveMessage(topic, FOXGLOVE_TOPICS[topic], t_ns, data)


def test_live_server_sends_only_what_is_subscribed():
    with LiveServer("127.0.0.1", 0) as server:
        client = LiveClient(server.url, keep=10)
        assert client.subprotocol == "foxglove.websocket.v1"
        client.wait_for_channels(list(FOXGLOVE_TOPICS))
        advertised = {topic: channel["schemaName"] for topic, channel in client.channels.items()}
        assert {t: advertised[t] for t in FOXGLOVE_TOPICS} == FOXGLOVE_TOPICS
        assert all(client.channels[t]["encoding"] == "protobuf" for t in FOXGLOVE_TOPICS)
        # The derived JSON channels too, with their JSON Schemas, for the layout's plots.
        assert advertised["/estimate"] == "autoland.Estimate" and client.channels["/estimate"]["encoding"] == "json"
        assert json.loads(client.channels["/marker"]["schema"])["title"] == "autoland.MarkerFix"
        client.subscribe([TF_TOPIC])
        deadline = time.monotonic() + 5
        while server.subscribed_topics() != {TF_TOPIC} and time.monotonic() < deadline:
            time.sleep(0.01)
        for i in range(5):
            server.publish(_message(TF_TOPIC, 1_000 + i, b"tf%d" % i))
            server.publish(_message("/scene", 2_000 + i, b"scene"))
        client.receive(0.5)
        tally = client.tallies[TF_TOPIC]
        assert tally.samples == [b"tf%d" % i for i in range(5)]
        assert (tally.first_log_time_ns, tally.last_log_time_ns) == (1_000, 1_004)
        assert set(client.tallies) == {TF_TOPIC}
        client.close()


def test_live_server_accepts_the_new_subprotocol_name_and_refuses_none():
    with LiveServer("127.0.0.1", 0) as server:
        with connect(server.url, subprotocols=[Subprotocol("foxglove.sdk.v1")]) as connection:
            assert connection.subprotocol == "foxglove.sdk.v1"
        with pytest.raises((InvalidStatus, InvalidHandshake)), connect(server.url):
            pass


def test_live_server_port_in_use_is_one_line():
    with LiveServer("127.0.0.1", 0) as server:
        with pytest.raises(LiveError, match=r"cannot serve on 127\.0\.0\.1:\d+"):
            LiveServer("127.0.0.1", server.port)


def test_play_recording_keeps_the_recorded_pace():
    recording = read_recording(DATA / "navdata_loss.mcap")
    now = [100.0]
    sleeps: list[float] = []

    def sleep(seconds):
        sleeps.append(seconds)
        now[0] += seconds

    published: list[FoxgloveMessage] = []
    result = play_recording(recording, _channels_for(recording), published.append, clock=lambda: now[0], sleep=sleep,
                            derived=True)
    assert result.wall_s == pytest.approx(result.duration_s, abs=1e-6)
    assert result.duration_s > 20 and published
    derived = {"/navdata", "/marker", "/estimate", "/control", "/transition", "/summary"}
    assert {m.topic for m in published} == set(FOXGLOVE_TOPICS) | derived
    estimates = [m for m in published if m.topic == "/estimate"]
    assert [json.loads(m.data) for m in estimates] == [v for _, v in recording.values("estimate")]
    assert all(m.schema == "autoland.Estimate" for m in estimates)
    assert all(s > 0 for s in sleeps)


def test_replay_live_refuses_fast():
    result = CliRunner().invoke(cli_main, ["replay", str(DATA / "clean.mcap"), "--live", "--fast"])
    assert result.exit_code != 0 and "excludes --fast" in result.output


def test_the_feed_converts_after_the_control_step_not_before(channels_factory):
    received: list[FoxgloveMessage] = []
    feed = FoxgloveFeed(channels_factory(), [received.append], max_delay_s=30.0)
    feed.derived("transition", 1.0, {"t_s": 1.0, "state": "CENTRE", "reason": "in view"})
    time.sleep(0.3)
    assert received == []  # waits for the batch's end: the control loop has a frame in hand
    feed.derived("control", 1.01, {"t_s": 1.01, "state": "CENTRE", "action": "none", "command": {}})
    deadline = time.monotonic() + 5
    while not received and time.monotonic() < deadline:
        time.sleep(0.01)
    assert [m.topic for m in received] == ["/log"]
    feed.derived("transition", 2.0, {"t_s": 2.0, "state": "DESCEND", "reason": "centred"})
    feed.close()  # what is queued goes out on close
    assert len(received) == 2


def test_fly_refuses_a_bad_live_address_before_connecting():
    result = CliRunner().invoke(cli_main, ["fly", "--sim", "--live", "somewhere:99999"])
    assert result.exit_code == 2 and "the port must be a number in 0..65535" in result.output


@settings(max_examples=200, deadline=None)
@given(st.one_of(
    st.text(max_size=80),
    st.builds(json.dumps, st.fixed_dictionaries({"op": st.sampled_from(["subscribe", "unsubscribe", "advertise"])},
                                                optional={"subscriptions": _JSONISH, "subscriptionIds": _JSONISH})),
    st.builds(lambda ids: json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c} for i, c in ids]}),
              st.lists(st.tuples(st.integers(-2, 40), st.integers(-2, 40)), max_size=5)),
))
def test_live_server_control_messages_never_raise(live_server, frame):
    client = _LiveClientForTest()
    live_server._control(client, frame)  # what a client sends: the server must shrug anything off
    live_server._control(client, json.dumps({"op": "unsubscribe", "subscriptionIds": list(client.channel_of)}))
    assert client.channel_of == {} and all(not ids for ids in client.subscriptions.values())
    assert live_server.subscribed_topics() == set()


class _LiveClientForTest:
    def __init__(self):
        self.subscriptions: dict[int, list[int]] = {}
        self.channel_of: dict[int, int] = {}


@pytest.fixture(scope="module")
def live_server():
    with LiveServer("127.0.0.1", 0) as server:
        yield server


def test_replay_live_plays_an_old_recording_to_a_viewer():
    root = Path(__file__).resolve().parents[1]
    process = subprocess.Popen(
        [sys.executable, "-m", "autoland", "replay", str(DATA / "navdata_loss.mcap"), "--live", "127.0.0.1:0"],
        env={**os.environ, "PYTHONPATH": str(root)}, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert process.stderr is not None
        line = process.stderr.readline()
        url = re.search(r"ws://127\.0\.0\.1:\d+", line)
        assert url, line
        client = LiveClient(url.group(0))
        client.wait_for_channels([VIDEO_TOPIC, "/estimate"])
        client.subscribe([VIDEO_TOPIC, "/estimate"])
        client.receive(4.0)  # playback starts half a second after the connection, at the recorded pace
        assert "playing" in process.stderr.readline()
        video, estimate = client.tallies[VIDEO_TOPIC], client.tallies["/estimate"]
        assert 10 < video.messages < 5 * 15 and 30 < estimate.messages < 5 * 35  # real time, not all at once
        client.close()
    finally:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=20)
    assert process.returncode == 0
