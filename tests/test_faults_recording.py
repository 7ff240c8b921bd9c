"""Hostile and killed recordings: bounded chunks, and files the mcap package reads too."""

from __future__ import annotations

import io
import signal
import struct
import subprocess
import sys
import textwrap
import time
import tracemalloc
import zlib
from pathlib import Path

import lz4.frame
import pytest
import zstandard
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, SeekingReader, make_reader

from autoland.params import load_config
from autoland.record.reader import DEFAULT_MAX_CHUNK_BYTES, MAGIC, read_recording
from autoland.record.recorder import FlightRecorder

GIB = 1024**3


# -- hostile chunks ---------------------------------------------------------------------------


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def _chunk_file(path: Path, compression: str, compressed: bytes, declared: int, crc: int = 0) -> Path:
    header = _record(Opcode.HEADER, _string("") + _string("hostile"))
    chunk = struct.pack("<QQQI", 0, 0, declared, crc) + _string(compression) + struct.pack("<Q", len(compressed))
    path.write_bytes(MAGIC + header + _record(Opcode.CHUNK, chunk + compressed))
    return path


def _zstd_zeros(size: int) -> bytes:
    """`size` zero bytes, zstd-compressed in a stream (the compressor never holds them all)."""
    compressor = zstandard.ZstdCompressor(level=3).compressobj()
    block = bytes(1024 * 1024)
    parts = [compressor.compress(block) for _ in range(size // len(block))]
    return b"".join(parts) + compressor.flush()


def _read_bounded(path: Path, **kwargs):
    tracemalloc.start()
    started = time.perf_counter()
    try:
        recording = read_recording(path, **kwargs)
        elapsed = time.perf_counter() - started
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return recording, elapsed, peak


@pytest.fixture(scope="module")
def gigabyte_of_zeros() -> bytes:
    return _zstd_zeros(GIB)


def test_a_small_file_declaring_a_huge_chunk_fails_fast_with_bounded_memory(tmp_path, gigabyte_of_zeros):
    bomb = _chunk_file(tmp_path / "bomb.mcap", "zstd", gigabyte_of_zeros, declared=GIB)
    assert bomb.stat().st_size < 64 * 1024  # about 32 KB of zstd frames
    recording, elapsed, peak = _read_bounded(bomb)
    assert elapsed < 5.0 and peak < 16 * 1024 * 1024
    assert recording.messages == []
    (problem,) = [p for p in recording.problems if "chunk at byte" in p]
    assert problem == (
        f"chunk at byte {len(MAGIC) + 9 + 4 + 4 + 7}: declares {GIB} bytes uncompressed, more than the "
        f"{DEFAULT_MAX_CHUNK_BYTES} allowed (record.max_chunk_bytes); skipped"
    )


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_chunk_that_lies_about_its_size_is_decompressed_no_further(tmp_path, gigabyte_of_zeros, compression):
    if compression == "zstd":
        data = gigabyte_of_zeros
    else:
        compressor = lz4.frame.LZ4FrameCompressor()
        block = bytes(1024 * 1024)
        data = compressor.begin() + b"".join(compressor.compress(block) for _ in range(256)) + compressor.flush()
    liar = _chunk_file(tmp_path / "liar.mcap", compression, data, declared=4096)
    recording, elapsed, peak = _read_bounded(liar)
    assert elapsed < 5.0 and peak < 16 * 1024 * 1024
    assert any("decompresses to more than the 4096 bytes it declares; skipped" in p for p in recording.problems)


def test_a_chunk_of_zeros_within_the_bound_is_damaged_not_millions_of_records(tmp_path):
    size = 16 * 1024 * 1024
    path = _chunk_file(tmp_path / "zeros.mcap", "zstd", _zstd_zeros(size), declared=size, crc=zlib.crc32(bytes(size)))
    recording, elapsed, _ = _read_bounded(path)
    assert elapsed < 5.0
    assert any("damaged inside (ValueError)" in p for p in recording.problems)


def test_the_bound_is_the_config_key_and_can_be_lowered(tmp_path):
    assert load_config().record.max_chunk_bytes == DEFAULT_MAX_CHUNK_BYTES
    path = tmp_path / "f.mcap"
    with FlightRecorder(path, {}, chunk_size_bytes=64 * 1024) as recorder:
        for i in range(200):
            recorder.raw("navdata_in", i * 0.005, bytes([i % 256]) * 500)
    assert len(read_recording(path).messages) == 200
    bounded = read_recording(path, max_chunk_bytes=4096)
    assert bounded.messages == [] and any("allowed (record.max_chunk_bytes)" in p for p in bounded.problems)


# -- killed recordings --------------------------------------------------------------------------

_WRITER = textwrap.dedent(
    """
    import sys, time
    from autoland.record.recorder import FlightRecorder
    recorder = FlightRecorder(sys.argv[1], {"purpose": "kill test"}, flush_interval_s=0.05, chunk_size_bytes=8192)
    i = 0
    while True:
        recorder.raw("navdata_in", i * 0.005, i.to_bytes(4, "little") + bytes(200))
        recorder.derived("navdata", i * 0.005, {"seq": i})
        if i == 400:
            print("flying", flush=True)
        i += 1
        time.sleep(0.001)
    """
)


class _Unseekable(io.RawIOBase):
    """A pipe-like stream: reads only, cannot seek (what `mcap cat < file` would see)."""

    def __init__(self, data: bytes) -> None:
        self._data = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readinto(self, buffer) -> int:
        chunk = self._data.read(len(buffer))
        buffer[: len(chunk)] = chunk
        return len(chunk)


@pytest.fixture(scope="module")
def killed_recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("killed") / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    try:
        assert child.stdout.readline().strip() == "flying"
        time.sleep(0.5)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(10)
    return path


def _mcap_navdata_seqs(reader) -> list[int]:
    return [
        int.from_bytes(message.data[:4], "little")
        for _, channel, message in reader.iter_messages()
        if channel.topic == "/raw/navdata_in"
    ]


def test_a_killed_recording_is_read_by_autoland_and_by_both_mcap_readers(killed_recording):
    ours = read_recording(killed_recording)
    assert not ours.complete
    assert ours.problems == [
        "footer without a summary: the recorder was not closed (killed, or still writing); read what was written"
    ]
    seqs = [int.from_bytes(m.data[:4], "little") for m in ours.topic("navdata_in")]
    assert len(seqs) > 400 and seqs == list(range(len(seqs)))
    assert ours.metadata["autoland"]["purpose"] == "kill test"

    with open(killed_recording, "rb") as file:
        seeking = make_reader(file)
        assert isinstance(seeking, SeekingReader)
        assert _mcap_navdata_seqs(seeking) == seqs
    streamed = make_reader(_Unseekable(killed_recording.read_bytes()))
    assert isinstance(streamed, NonSeekingReader)
    assert _mcap_navdata_seqs(streamed) == seqs


def _mcap_prefix(data: bytes) -> list[int]:
    """docs/recording.md's recipe for a file cut inside a record: file order, stop at the cut."""
    seqs: list[int] = []
    reader = NonSeekingReader(io.BufferedReader(_Unseekable(data)))
    try:
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == "/raw/navdata_in":
                seqs.append(int.from_bytes(message.data[:4], "little"))
    except (EndOfFile, struct.error):  # the cut: a record ends early
        pass
    return seqs


@pytest.mark.parametrize("dropped_bytes", [100, 3000, 9000])
def test_a_recording_cut_inside_a_record_reads_with_mcap_as_documented(killed_recording, tmp_path, dropped_bytes):
    data = killed_recording.read_bytes()[:-dropped_bytes]  # killed while writing its last records
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data)
    ours = [int.from_bytes(m.data[:4], "little") for m in read_recording(cut).topic("navdata_in")]
    assert len(ours) > 300
    with pytest.raises((EndOfFile, struct.error)):
        list(NonSeekingReader(io.BufferedReader(_Unseekable(data))).iter_messages())  # sorting by time needs the end
    assert _mcap_prefix(data) == ours


def test_a_closed_recording_is_complete_and_ends_in_its_own_footer(tmp_path):
    path = tmp_path / "closed.mcap"
    with FlightRecorder(path, {}, flush_interval_s=0.01, chunk_size_bytes=2048) as recorder:
        for i in range(300):
            recorder.raw("navdata_in", i * 0.005, i.to_bytes(4, "little") + bytes(100))
    recording = read_recording(path)
    assert recording.complete and recording.problems == []
    assert recording.bytes_read + len(MAGIC) == path.stat().st_size
    with open(path, "rb") as file:
        summary = make_reader(file).get_summary()
        assert summary is not None and summary.statistics.message_count == 300
