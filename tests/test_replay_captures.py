"""Real AR.Drone captures, recorded as a flight would be, replayed through the navdata and video path."""

from __future__ import annotations

import dataclasses
import random

import pytest

from autoland.ardrone.h264 import H264Decoder
from autoland.ardrone.pave import PaveSplitter
from autoland.params import load_config
from autoland.record.reader import read_recording
from autoland.record.recorder import FlightRecorder
from autoland.record.replay_link import ReplayDrone
from autoland.station.inputs import nav_sample_from_navdata
from autoland.station.replay import replay_recording
from conftest import fixture_file

# In increasing sequence order, as the link would accept them.
NAVDATA = [
    "bklang_ARbDrone__bootup_packet.bin",  # seq 1, bootstrap: no demo option
    "bklang_ARbDrone__flying_packet.bin",  # seq 2621, AR.Drone 1.0 sizes
    "frezik_UAV-Pilot__nav_data_dump_js_inflight_demo_500B.bin",  # seq 6069, in flight
    "felixge_node-ar-drone__navdata.bin",  # seq 300711, full options + GPS
]

VIDEO = [
    # (capture, PaVE frames the README promises)
    ("felixge_node-ar-drone__pave.bin", 20),
    ("felixge_node-ar-drone__pave-68.bin", 5),
    ("frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump.bin", 24),
    ("frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump_bad_pave.bin", None),
]


def _record_capture(path, navdata_names, video_name, seed=0):
    """The capture as the link's taps would hand it to the recorder: datagrams whole, TCP in
    arbitrary reads."""
    rng = random.Random(seed)
    t = 100.0
    with FlightRecorder(path, {"source": "real captures"}) as rec:
        for name in navdata_names:
            rec.raw("navdata_in", t, fixture_file(name).read_bytes())
            t += 0.005
        if video_name:
            stream = fixture_file(video_name).read_bytes()
            at = 0
            while at < len(stream):
                n = rng.randint(1, 3000)
                rec.raw("video_in", t, stream[at : at + n])
                at += n
                t += 0.001


def test_real_navdata_replays_as_the_link_would_decode_it(tmp_path):
    path = tmp_path / "nav.mcap"
    _record_capture(path, NAVDATA, None)
    recording = read_recording(path)
    link = load_config(base=recording.config()).link
    # The captures come from different drones: a window wide enough for their numbers to follow.
    drone = ReplayDrone(recording, params=dataclasses.replace(link, navdata_sequence_window=2**31), realtime=False)
    samples = []
    drone.on_navdata(lambda navdata, t: samples.append(nav_sample_from_navdata(navdata, t, 0.04)))
    drone.start()
    drone.advance_to(float("inf"))
    c = drone.counters
    assert (c.navdata_datagrams, c.navdata_accepted, c.navdata_malformed, c.navdata_checksum_failures) == (4, 4, 0, 0)
    assert [s is not None for s in samples] == [False, True, True, True]  # bootstrap has no demo
    flying = samples[2]
    assert flying.ctrl_state_major in (3, 4) and 0.0 < flying.height_m < 3.0


@pytest.mark.parametrize("name, promised", VIDEO)
def test_real_video_replays_frame_for_frame(tmp_path, name, promised):
    path = tmp_path / "video.mcap"
    _record_capture(path, [], name, seed=len(name))
    recording = read_recording(path)
    assert recording.complete
    drone = ReplayDrone(recording, params=load_config(base=recording.config()).link, realtime=False)
    frames = []
    drone.on_frame(frames.append)
    drone.start()
    drone.advance_to(float("inf"))
    # The same codecs fed the whole file at once: chunking and recording lost nothing.
    direct = PaveSplitter().feed(fixture_file(name).read_bytes())
    decoder = H264Decoder()
    decoded = sum(len(decoder.decode(f.payload)) for f in direct)
    c = drone.counters
    assert c.video_bytes == fixture_file(name).stat().st_size
    assert c.pave_frames == len(direct)
    if promised is not None:
        assert c.pave_frames == promised
    assert c.frames_decoded == decoded == len(frames) > 0
    assert frames[0].gray.shape == (360, 640)
    assert [f.frame_number for f in frames] == sorted(f.frame_number for f in frames)


def test_replay_command_reports_what_a_raw_only_capture_holds(tmp_path):
    path = tmp_path / "both.mcap"
    _record_capture(path, NAVDATA, "felixge_node-ar-drone__pave-68.bin")
    report = replay_recording(read_recording(path))
    # The last capture is 294 642 numbers ahead of the one before: outside the sequence window.
    assert report.counters.navdata_accepted == 3 and report.counters.navdata_stale == 1
    assert report.counters.frames_decoded == 5
    assert report.frames_processed == 5  # no /marker recorded: every decoded frame goes to vision
    text = "\n".join(report.lines())
    assert "3 accepted" in text and "5 decoded" in text and "nothing recorded to compare with" in text
