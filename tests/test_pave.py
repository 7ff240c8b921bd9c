"""PaVE splitter and encoder: real captures, resync, bounds, chunking, round trips, fuzzing."""

from __future__ import annotations

import dataclasses
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone import pave
from autoland.ardrone.pave import SIGNATURE, PaveError, PaveFrame, PaveSplitter, encode_pave
from conftest import fixture_file

# Deterministic (house rule): the same 200 examples every run, nothing stored between runs.
FAST = settings(max_examples=200, deadline=None, derandomize=True, database=None)

PAVE_64 = "felixge_node-ar-drone__pave.bin"
PAVE_68 = "felixge_node-ar-drone__pave-68.bin"
DUMP = "frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump.bin"
DUMP_BAD = "frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump_bad_pave.bin"
VIDEO_CAPTURES = [PAVE_64, PAVE_68, DUMP, DUMP_BAD]


def read(name: str) -> bytes:
    return fixture_file(name).read_bytes()


def split(data: bytes, chunk: int = 1460, **kwargs) -> tuple[list[PaveFrame], PaveSplitter]:
    splitter = PaveSplitter(**kwargs)
    frames: list[PaveFrame] = []
    for start in range(0, len(data), chunk):
        frames += splitter.feed(data[start : start + chunk])
    return frames, splitter


def assert_accounted(splitter: PaveSplitter, frames: list[PaveFrame]) -> None:
    """Every byte fed is in a frame, skipped, or held for the frame in progress."""
    consumed = sum(f.header_size + len(f.payload) for f in frames)
    assert splitter.bytes_fed == consumed + splitter.bytes_skipped + splitter.buffered


# Real captures ----------------------------------------------------------------------------------


def test_64_byte_header_capture_starts_on_p_frames():
    data = read(PAVE_64)
    frames, splitter = split(data)
    assert len(frames) == 20 == splitter.frames
    assert (splitter.resyncs, splitter.bytes_skipped, splitter.buffered) == (0, 0, 0)
    assert all(f.header_size == 64 and f.codec == pave.CODEC_H264 and f.version == 2 for f in frames)
    assert [f.frame_type for f in frames[:4]] == [3, 3, 3, 1]
    idr = frames[3]
    assert idr.is_idr and (idr.sps_size, idr.pps_size) == (14, 10) and idr.payload_size == 18800
    assert (idr.encoded_width, idr.encoded_height, idr.display_width, idr.display_height) == (640, 368, 640, 360)
    assert idr.frame_number == 17565 and idr.stream_id == 5
    assert all(len(f.payload) == f.payload_size == f.advertised_size for f in frames)
    assert b"".join(encode_pave(f) for f in frames) == data


def test_68_byte_header_capture_keeps_its_extra_header_bytes():
    data = read(PAVE_68)
    frames, splitter = split(data)
    assert len(frames) == 5 and splitter.resyncs == 0
    assert frames[0].is_idr and all(not f.is_idr for f in frames[1:])
    assert all(f.header_size == 68 and len(f.reserved) == 16 for f in frames)
    assert frames[0].reserved[:4] == b"\x02\x00\x00\x00"
    assert [f.frame_number for f in frames] == list(range(245401, 245406))
    assert frames[0].stream_bytes_position == 1009151980
    assert b"".join(encode_pave(f) for f in frames) == data


def test_raw_tcp_dump_holds_the_truncated_last_frame():
    data = read(DUMP)
    frames, splitter = split(data)
    assert len(frames) == 24
    assert splitter.buffered == len(data) - sum(f.header_size + f.payload_size for f in frames) == 273
    assert [f.is_idr for f in frames].count(True) == 2
    assert_accounted(splitter, frames)


def test_corrupted_header_is_resynchronised_and_every_intact_frame_recovered():
    clean, _ = split(read(DUMP))
    data = read(DUMP_BAD)
    frames, splitter = split(data)
    # Byte 8 (payload_size) of the first frame is damaged: that frame is dropped, all others kept.
    assert frames == clean[1:]
    assert splitter.resyncs == 1
    assert splitter.bytes_skipped == clean[0].header_size + clean[0].payload_size
    assert_accounted(splitter, frames)


@pytest.mark.parametrize(
    "name, chunk", [(PAVE_68, 1), *[(name, chunk) for name in VIDEO_CAPTURES for chunk in (97, 4096, 1 << 20)]]
)
def test_chunking_does_not_change_the_frames(name, chunk):
    data = read(name)
    reference, reference_splitter = split(data, chunk=len(data))
    frames, splitter = split(data, chunk=chunk)
    assert frames == reference
    assert (splitter.resyncs, splitter.bytes_skipped) == (reference_splitter.resyncs, reference_splitter.bytes_skipped)


# Resync and bounds ------------------------------------------------------------------------------


def _frame(number: int, payload: bytes = b"\x00\x00\x00\x01\x61abc", **fields) -> bytes:
    return encode_pave(payload=payload, frame_number=number, **fields)


def test_garbage_between_frames_is_skipped_and_counted_once_per_run():
    data = b"junkjunk" + _frame(1) + b"PaV" + b"x" * 20 + _frame(2) + _frame(3)
    frames, splitter = split(data, chunk=5)
    assert [f.frame_number for f in frames] == [1, 2, 3]
    assert splitter.resyncs == 2
    assert splitter.bytes_skipped == 8 + 23
    assert_accounted(splitter, frames)


def test_signature_split_across_chunks():
    data = _frame(1) + _frame(2)
    splitter = PaveSplitter()
    frames = splitter.feed(data[:-len(_frame(2)) + 2])  # ends in "Pa"
    frames += splitter.feed(data[-len(_frame(2)) + 2 :])
    assert [f.frame_number for f in frames] == [1, 2] and splitter.bytes_skipped == 0


def test_payload_size_above_the_bound_is_corruption_not_an_allocation():
    huge = bytearray(_frame(1))
    struct.pack_into("<I", huge, 8, 0x7FFFFFFF)
    data = bytes(huge) + _frame(2) + _frame(3)
    frames, splitter = split(data, chunk=3, max_payload_bytes=4096)
    assert [f.frame_number for f in frames] == [2, 3]
    assert splitter.resyncs == 1
    assert splitter.buffered == 0


@pytest.mark.parametrize("header_size", [0, 12, 63, 129, 0xFFFF])
def test_implausible_header_size_is_corruption(header_size):
    bad = bytearray(_frame(1))
    struct.pack_into("<H", bad, 6, header_size)
    frames, splitter = split(bytes(bad) + _frame(2))
    assert [f.frame_number for f in frames] == [2] and splitter.resyncs == 1


def test_a_grown_payload_size_drops_only_the_damaged_frame():
    damaged = bytearray(_frame(1, payload=bytes(100)))
    struct.pack_into("<I", damaged, 8, 100 + 90)  # swallows the next header and more
    data = bytes(damaged) + _frame(2, payload=bytes(200)) + _frame(3)
    for chunk in (1, 13, len(data)):
        frames, splitter = split(data, chunk=chunk)
        assert [f.frame_number for f in frames] == [2, 3]
        assert splitter.bytes_skipped == 64 + 100


def test_advertisement_frames_are_header_only():
    advert = encode_pave(payload=b"", payload_size=5000, control=pave.CONTROL_ADVERTISEMENT, frame_number=9)
    assert len(advert) == 64
    frames, _ = split(advert + _frame(10))
    assert frames[0].is_advertisement and frames[0].payload == b"" and frames[0].payload_size == 5000
    assert frames[1].frame_number == 10


# Encoder ----------------------------------------------------------------------------------------


def test_encoder_defaults_and_parameter_set_sizes_from_the_payload():
    idr = split(read(PAVE_68))[0][0]
    rebuilt = pave.make_pave_frame(idr.payload, frame_type=pave.FRAME_TYPE_IDR)
    assert (rebuilt.sps_size, rebuilt.pps_size) == (14, 10)
    assert rebuilt.payload_size == rebuilt.advertised_size == len(idr.payload)
    data = encode_pave(payload=b"abc", frame_number=7)
    assert data[:4] == b"PaVE" and len(data) == 64 + 3
    assert encode_pave(payload=b"abc", header_size=68)[6:8] == b"\x44\x00"
    frame = split(data)[0][0]
    assert encode_pave(frame, frame_number=8) == encode_pave(dataclasses.replace(frame, frame_number=8))


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"frame_number": -1}, "frame_number"),
        ({"encoded_width": 1 << 16}, "encoded_width"),
        ({"header_size": 63}, "header_size"),
        ({"header_size": 200}, "header_size"),
        ({"payload_size": 99}, "payload_size"),
        ({"reserved": b"12"}, "reserved"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_encoder_refuses_bad_fields(fields, match):
    with pytest.raises(PaveError, match=match):
        encode_pave(payload=b"abc", **fields)


# Round trips ------------------------------------------------------------------------------------

u8, u16, u32 = st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)


@st.composite
def pave_frames(draw):
    header_size = draw(st.sampled_from([64, 68, 64 + draw(st.integers(0, 64))]))
    control = draw(u8)
    payload = b"" if control & pave.CONTROL_ADVERTISEMENT else draw(st.binary(max_size=300))
    payload_size = draw(st.integers(0, 4096)) if control & pave.CONTROL_ADVERTISEMENT else len(payload)
    return PaveFrame(
        version=draw(u8), codec=draw(u8), header_size=header_size, payload_size=payload_size,
        encoded_width=draw(u16), encoded_height=draw(u16), display_width=draw(u16), display_height=draw(u16),
        frame_number=draw(u32), timestamp_ms=draw(u32), total_chunks=draw(u8), chunk_index=draw(u8),
        frame_type=draw(u8), control=control, stream_bytes_position=draw(st.integers(0, 2**64 - 1)),
        stream_id=draw(u16), total_slices=draw(u8), slice_index=draw(u8), sps_size=draw(u8), pps_size=draw(u8),
        advertised_size=draw(u32), payload=payload,
        reserved=draw(st.binary(min_size=header_size - 52, max_size=header_size - 52)),
    )  # fmt: skip


@FAST
@given(st.lists(pave_frames(), min_size=1, max_size=5), st.lists(st.integers(1, 400), min_size=1, max_size=20))
def test_round_trip_split_of_encode_over_any_chunking(frames, cuts):
    # Payloads that hold "PaVE" + a plausible header would be taken for corruption, by design.
    data = b"".join(encode_pave(f) for f in frames)
    splitter = PaveSplitter(max_payload_bytes=4096)
    got: list[PaveFrame] = []
    position, index = 0, 0
    while position < len(data):
        step = cuts[index % len(cuts)]
        got += splitter.feed(data[position : position + step])
        position += step
        index += 1
    if any(pave.SIGNATURE in f.payload for f in frames):
        assert_accounted(splitter, got)
        return
    assert got == frames
    assert (splitter.resyncs, splitter.bytes_skipped, splitter.buffered) == (0, 0, 0)


# Fuzzing: never raises, never holds more than the bound -----------------------------------------

BOUND_PAYLOAD = 64 * 1024


def _fuzz_split(data: bytes, chunk: int) -> None:
    splitter = PaveSplitter(max_payload_bytes=BOUND_PAYLOAD)
    frames: list[PaveFrame] = []
    for start in range(0, len(data), chunk):
        frames += splitter.feed(data[start : start + chunk])
        assert splitter.buffered < pave.MAX_HEADER_BYTES + BOUND_PAYLOAD + 12
    for frame in frames:
        assert isinstance(frame, PaveFrame)
        assert frame.payload_size <= BOUND_PAYLOAD
        assert len(frame.payload) == (0 if frame.is_advertisement else frame.payload_size)
    assert_accounted(splitter, frames)


@FAST
@given(st.binary(max_size=3000), st.integers(1, 700))
def test_random_bytes_never_raise_and_stay_bounded(data, chunk):
    _fuzz_split(data, chunk)
    _fuzz_split(b"PaVE" + data, chunk)


@FAST
@given(st.sampled_from([PAVE_68, DUMP]), st.data())
def test_bit_flips_and_truncations_of_real_captures_never_raise(name, draw):
    data = bytearray(read(name))
    for _ in range(draw.draw(st.integers(1, 16))):
        # Mostly in headers, where a flip changes the framing.
        if draw.draw(st.booleans()):
            position = data.find(b"PaVE", draw.draw(st.integers(0, len(data) - 1)))
            position = max(position, 0) + draw.draw(st.integers(0, 67))
        else:
            position = draw.draw(st.integers(0, len(data) - 1))
        data[min(position, len(data) - 1)] ^= 1 << draw.draw(st.integers(0, 7))
    cut = draw.draw(st.integers(0, len(data)))
    _fuzz_split(bytes(data[:cut]), draw.draw(st.sampled_from([1000, 1460, 65536])))


def test_a_flood_of_false_signatures_costs_bounded_cpu_and_the_stream_recovers():
    false_header = SIGNATURE + b"\x02\x04" + struct.pack("<HI", 5, 0)  # header size 5: never a frame
    floods = {"false headers": false_header * 5000, "signatures only": SIGNATURE * 16384}
    frame = encode_pave(payload=b"\x00\x00\x00\x01" + bytes(200), frame_number=9)
    for name, chunk in floods.items():
        splitter = PaveSplitter()
        started = time.process_time()
        for _ in range(128):  # 5-8 MiB of garbage
            assert splitter.feed(chunk[:65536]) == []
        cpu_s = time.process_time() - started
        assert cpu_s < 0.5, f"{name}: {cpu_s:.2f} s of CPU"  # ~10 ms; judged one by one it was ~2 s
        assert splitter.flood_discards == 128 and splitter.buffered <= 3
        frames = splitter.feed(frame)
        assert [f.frame_number for f in frames] == [9], name
