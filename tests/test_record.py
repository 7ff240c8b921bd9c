"""The flight recorder and the truncation-tolerant reader, on real MCAP files."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from autoland.ardrone.navdata import DemoOption, demo_navdata_bytes
from autoland.cli import UserFacingError, main
from autoland.cli.fly import _open_recorder
from autoland.config import section_to_dict
from autoland.params import load_config
from autoland.record.metadata import flight_metadata
from autoland.record.reader import MAGIC, RecordingError, read_recording
from autoland.record.recorder import FlightRecorder, open_flight_recorder


def _small_flight(path, n=300, seed=3, **kwargs):
    """Raw messages with known bytes and times on all three raw channels, plus derived ones."""
    rng = random.Random(seed)
    sent = []
    metadata = flight_metadata(load_config(), drone={"firmware": "2.4.8"}, mode="test")
    with FlightRecorder(path, metadata, **kwargs) as rec:
        for i in range(n):
            t = 50.0 + i * 0.005
            channel = ("navdata_in", "video_in", "at_out")[i % 3]
            data = rng.randbytes(rng.randint(1, 900))
            rec.raw(channel, t, data)
            rec.derived("estimate", t, {"t_s": t, "i": i, "position_g_m": np.array([i, -i, 0.5]),
                                        "velocity_g_m_s": [0, 0, 0]})
            sent.append((channel, t, data))
    return sent


def test_round_trip_keeps_bytes_times_and_metadata(tmp_path):
    path = tmp_path / "f.mcap"
    sent = _small_flight(path)
    rec = read_recording(path)
    assert rec.complete and rec.problems == []
    raw = [m for m in rec.messages if m.topic.startswith("/raw/")]
    assert [(m.name, m.data) for m in raw] == [(c, d) for c, _, d in sent]
    assert all(abs(m.t_s - t) < 1e-9 for m, (_, t, _) in zip(raw, sent, strict=False))
    estimates = rec.values("estimate")
    assert [v["i"] for _, v in estimates] == list(range(len(sent)))
    assert estimates[7][1]["position_g_m"] == [7.0, -7.0, 0.5]
    # Metadata: effective config, versions, the drone.
    assert rec.metadata_json("autoland", "config")["marker"]["id"] == load_config().marker.id
    assert rec.metadata["autoland"]["opencv_version"] and rec.metadata["autoland"]["pyav_version"]
    assert rec.metadata_json("autoland", "drone") == {"firmware": "2.4.8"}
    assert rec.config() == section_to_dict(load_config())  # the mapping, as recorded
    assert load_config(base=rec.config()) == load_config()
    recorder_stats = rec.metadata["recorder"]
    assert json.loads(recorder_stats["dropped"]) == 0 and json.loads(recorder_stats["written"]) == 2 * len(sent)
    assert rec.channels["/raw/video_in"].message_encoding == "application/octet-stream"
    assert rec.channels["/estimate"].message_encoding == "json"
    assert rec.channels["/estimate"].schema_name == "autoland.Estimate"


def test_the_official_mcap_reader_agrees(tmp_path):
    # What Foxglove and the mcap CLI see: indexed, with a summary, log times in nanoseconds.
    path = tmp_path / "f.mcap"
    sent = _small_flight(path, n=90)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/raw/navdata_in", "/raw/video_in", "/raw/at_out", "/estimate"}
        schema = next(s for s in summary.schemas.values() if s.name == "autoland.Estimate")
        assert schema.encoding == "jsonschema" and json.loads(schema.data)["type"] == "object"
        messages = list(reader.iter_messages(topics=["/raw/at_out"]))
        assert [m.data for _, _, m in messages] == [d for c, _, d in sent if c == "at_out"]
        assert messages[0][2].log_time == round(sent[2][1] * 1e9)
        assert summary.statistics.message_count == 2 * len(sent)


def test_a_full_queue_drops_and_counts_without_blocking(tmp_path):
    gate = threading.Event()
    rec = FlightRecorder(tmp_path / "f.mcap", {}, queue_max_messages=16)
    original = rec._write

    def slow_write(item):  # the writer thread stalls, as on a slow disk
        gate.wait(10)
        original(item)

    rec._write = slow_write
    started = time.perf_counter()
    for i in range(100):
        rec.raw("navdata_in", i * 0.005, b"x" * 100)
    elapsed = time.perf_counter() - started
    stats = rec.stats
    assert elapsed < 1.0  # nothing waited for the stalled writer
    assert stats.queued + stats.dropped == 100
    assert 16 <= stats.queued <= 17 and stats.dropped == 100 - stats.queued
    gate.set()
    final = rec.close()
    assert final.written == stats.queued and final.dropped == stats.dropped
    assert len(read_recording(tmp_path / "f.mcap").messages) == stats.queued


def test_after_close_calls_are_counted_not_raised_and_close_is_idempotent(tmp_path):
    rec = FlightRecorder(tmp_path / "f.mcap", {})
    rec.raw("at_out", 1.0, b"AT*COMWDG=1\r")
    rec.close()
    rec.raw("at_out", 2.0, b"AT*COMWDG=2\r")
    rec.derived("control", 2.0, {"t_s": 2.0})
    assert rec.close().after_close == 2
    assert len(read_recording(tmp_path / "f.mcap").messages) == 1


def test_bad_input_to_the_recorder(tmp_path):
    with FlightRecorder(tmp_path / "f.mcap", {}) as rec:
        with pytest.raises(ValueError, match="unknown raw channel 'video_out'"):
            rec.raw("video_out", 0.0, b"")
        rec.derived("control", 1.0, {"t_s": 1.0, "thing": object()})  # cannot be JSON
        rec.derived("control", 2.0, {"t_s": 2.0, "x": float("nan"), "v": [float("inf"), 1.0]})
        rec.derived("custom_channel", 3.0, {"anything": 1})
    stats = rec.stats
    assert stats.write_errors == 1 and "control" in stats.first_write_error
    recording = read_recording(tmp_path / "f.mcap")
    assert recording.values("control") == [(2.0, {"t_s": 2.0, "x": None, "v": [None, 1.0]})]
    assert recording.values("custom_channel") == [(3.0, {"anything": 1})]
    assert any("unknown channel /custom_channel" in p for p in recording.problems)


_CHILD = textwrap.dedent(
    """
    import sys, time
    from autoland.record.recorder import FlightRecorder
    rec = FlightRecorder(sys.argv[1], {"purpose": "kill test"}, flush_interval_s=0.1)
    with rec:
        i = 0
        while True:
            rec.raw("navdata_in", 10.0 + i * 0.002, i.to_bytes(4, "little") * 100)
            rec.derived("navdata", 10.0 + i * 0.002, {"i": i})
            if i % 100 == 0:
                print(i, flush=True)
            i += 1
            time.sleep(0.002)
    """
)


def _run_child_until(path, min_seq):
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    seen = -1
    while seen < min_seq:
        line = child.stdout.readline()
        assert line, "the recording child died"
        seen = int(line)
    return child, seen


def test_sigkilled_recording_is_readable_up_to_its_last_chunk(tmp_path):
    path = tmp_path / "killed.mcap"
    child, seen = _run_child_until(path, 300)
    time.sleep(0.6)  # > flush_interval_s: what was enqueued by `seen` is in a written chunk
    child.send_signal(signal.SIGKILL)
    child.wait(10)
    rec = read_recording(path)
    assert not rec.complete
    assert rec.problems and len(rec.problems) == 1  # one line saying why
    raw = [int.from_bytes(m.data[:4], "little") for m in rec.topic("navdata_in")]
    assert raw == list(range(len(raw)))  # a prefix, no holes
    assert len(raw) > seen
    assert rec.metadata["autoland"]["purpose"] == "kill test"


def test_ctrl_c_closes_the_file_properly(tmp_path):
    path = tmp_path / "interrupted.mcap"
    child, _ = _run_child_until(path, 100)
    child.send_signal(signal.SIGINT)
    child.wait(10)
    rec = read_recording(path)
    assert rec.complete and rec.problems == []
    assert len(rec.topic("navdata_in")) >= 100


@pytest.fixture(scope="module")
def flight_bytes(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "f.mcap"
    _small_flight(path, n=120, chunk_size_bytes=4096)  # many chunks: cuts land everywhere
    full = read_recording(path)
    return path.read_bytes(), [(m.topic, m.t_s, m.data) for m in full.messages]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0.0, 1.0))
def test_truncated_anywhere_reads_a_prefix(tmp_path, flight_bytes, fraction):
    data, full = flight_bytes
    cut = int(len(MAGIC) + fraction * (len(data) - len(MAGIC)))
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    rec = read_recording(path)
    got = [(m.topic, m.t_s, m.data) for m in rec.messages]
    assert got == full[: len(got)]
    if cut < len(data):
        assert not rec.complete and rec.problems
        assert all("\n" not in p for p in rec.problems)
    # A cut late in the file loses at most the chunk that was being written.
    if cut > len(data) * 0.9:
        assert len(got) > len(full) // 2


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=8))
def test_damaged_bytes_never_raise_past_one_line(tmp_path, flight_bytes, flips):
    data = bytearray(flight_bytes[0])
    for where, xor in flips:
        data[int(where * (len(data) - 1))] ^= xor
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    try:
        rec = read_recording(path)
    except RecordingError as exc:
        assert "\n" not in str(exc) and "not an MCAP recording" in str(exc)
        return
    assert all("\n" not in p for p in rec.problems)
    rec.describe()


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=400))
def test_arbitrary_bytes_after_the_magic(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("blob") / "x.mcap"
    path.write_bytes(MAGIC + blob)
    rec = read_recording(path)
    assert all("\n" not in p for p in rec.problems)


def test_not_mcap_missing_and_directory_are_one_line_errors(tmp_path):
    (tmp_path / "a.mcap").write_text("hello, I am a text file\n")
    for target, expected in [
        (tmp_path / "a.mcap", "not an MCAP recording"),
        (tmp_path / "missing.mcap", "cannot read"),
        (tmp_path, "is a directory"),
    ]:
        with pytest.raises(RecordingError) as info:
            read_recording(target)
        assert expected in str(info.value) and str(target) in str(info.value) and "\n" not in str(info.value)


def test_foreign_channels_undefined_channels_and_bad_messages_are_reported(tmp_path):
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        good = writer.register_channel("/navdata", "json", 0)
        foreign = writer.register_channel("/camera/image", "cdr", 0)
        writer.add_message(good, log_time=1_000_000_000, data=b'{"t_capture_s": 1.0}', publish_time=0)
        writer.add_message(good, log_time=2_000_000_000, data=b"{not json", publish_time=0)
        writer.add_message(good, log_time=3_000_000_000, data=b"[1, 2]", publish_time=0)
        writer.add_message(foreign, log_time=4_000_000_000, data=b"\x00\x01", publish_time=0)
        writer.add_message(42, log_time=5_000_000_000, data=b"orphan", publish_time=0)
        writer.finish()
    rec = read_recording(path)
    assert rec.values("navdata") == [(1.0, {"t_capture_s": 1.0})]
    problems = "\n".join(rec.problems)
    assert "/navdata: 2 bad message(s), first at t=2.000 s" in problems
    assert "1 message(s) on undefined channel id 42" in problems
    assert "unknown channel /camera/image (1 messages)" in problems
    assert len(rec.problems) == 3


def test_fly_opens_a_timestamped_recording_in_the_configured_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = load_config()
    first = open_flight_recorder(config, mode="sim")
    second = open_flight_recorder(config, mode="sim")
    first.close(), second.close()
    assert (tmp_path / first.path).parent == tmp_path / "flights" == (tmp_path / second.path).parent
    assert first.path.name.startswith("flight-") and first.path.suffix == ".mcap" and first.path != second.path
    assert read_recording(tmp_path / first.path).metadata["autoland"]["mode"] == "sim"
    elsewhere = open_flight_recorder(config, record_dir=tmp_path / "trials")
    elsewhere.close()
    assert elsewhere.path.parent == tmp_path / "trials"
    assert open_flight_recorder(config, enabled=False) is None


def test_fly_records_unless_told_not_to(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = load_config()
    assert _open_recorder(config, {"no_record": True}) is None
    recorder = _open_recorder(config, {"mode": "sim", "drone": {"simulated": True, "seed": 4}})
    recorder.close()
    assert (tmp_path / recorder.path).parent == tmp_path / "flights"
    recording = read_recording(tmp_path / recorder.path)
    assert recording.metadata["autoland"]["mode"] == "sim" and recording.metadata_json("autoland", "drone")["seed"] == 4
    (tmp_path / "a_file").write_text("")
    with pytest.raises(UserFacingError) as info:
        _open_recorder(config, {"record_dir": str(tmp_path / "a_file" / "flights")})
    assert "cannot create the recording directory" in info.value.format_message()


def test_commands_report_corrupted_files_in_one_line_each(tmp_path):
    """Not MCAP, an unknown channel, a bad message: each is one line from every command."""
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        raw = writer.register_channel("/raw/navdata_in", "application/octet-stream", 0)
        nav = writer.register_channel("/navdata", "json", 0)
        foreign = writer.register_channel("/lidar/points", "cdr", 0)
        for i in range(30):
            demo = DemoOption.from_si(2, 0, 90.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            t = 10_000_000_000 + i * 66_000_000
            writer.add_message(raw, log_time=t, data=demo_navdata_bytes(1 << 10, i + 1, demo), publish_time=t)
            data = b'{"t_capture_s": 1.0, "height_m": 0.0, "yaw_rad": 0.0}' if i else b"{oops"
            writer.add_message(nav, log_time=t, data=data, publish_time=t)
        writer.add_message(foreign, log_time=11_000_000_000, data=b"\x01", publish_time=0)
        writer.add_message(99, log_time=11_000_000_000, data=b"?", publish_time=0)
        writer.finish()
    runner = CliRunner()
    for args in (["replay", str(path), "--fast"], ["plot", str(path), "-o", str(tmp_path / "p.png")],
                 ["export", str(path), "-o", str(tmp_path / "out")]):
        result = runner.invoke(main, args)
        assert "Traceback" not in result.output
        assert result.exit_code == 0 and (result.exception is None or isinstance(result.exception, SystemExit))
        warnings = [line for line in result.output.splitlines() if line.startswith("autoland: warning:")]
        assert any("/navdata: 1 bad message(s)" in w for w in warnings), result.output
        assert any("unknown channel /lidar/points" in w for w in warnings)
        assert any("undefined channel id 99" in w for w in warnings)
    replay = runner.invoke(main, ["replay", str(path), "--fast"])
    assert replay.exit_code == 0 and "30 datagrams, 30 accepted" in replay.output
