"""H.264 decoder and encoder on real PyAV/libx264: real captures, IDR gating, corruption, round trip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone._annexb import NAL_IDR, NAL_PPS, NAL_SPS, nal_units
from autoland.ardrone.h264 import H264Decoder, H264Encoder
from autoland.ardrone.pave import PaveSplitter
from conftest import fixture_file

PAVE_64 = "felixge_node-ar-drone__pave.bin"
PAVE_68 = "felixge_node-ar-drone__pave-68.bin"
DUMP = "frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump.bin"
DUMP_BAD = "frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump_bad_pave.bin"


def frames_of(name: str):
    return PaveSplitter().feed(fixture_file(name).read_bytes())


def decode_all(frames, decoder=None):
    decoder = decoder or H264Decoder()
    images = [image for frame in frames for image in decoder.decode(frame.payload)]
    return images, decoder


def scene(t: int, width: int = 640, height: int = 360) -> np.ndarray:
    """A smooth moving test picture: gradient floor and a dark square (a marker stand-in)."""
    y, x = np.mgrid[0:height, 0:width]
    image = (96 + 64 * np.sin((x + 4 * t) / 57.0) * np.cos(y / 41.0)).astype(np.uint8)
    left = 200 + 3 * t
    image[120:220, left : left + 100] = 20
    image[150:190, left + 30 : left + 70] = 235
    return image


# Real captures ----------------------------------------------------------------------------------


def test_68_byte_header_capture_decodes_to_640x360_gray_frames():
    images, decoder = decode_all(frames_of(PAVE_68))
    assert len(images) == 5 == decoder.decoded
    for image in images:
        assert image.dtype == np.uint8 and image.shape == (360, 640)
    assert decoder.errors == 0 and decoder.skipped_before_idr == 0
    assert 20 < float(images[0].mean()) < 235 and float(images[0].std()) > 5  # a picture, not a blank


def test_capture_starting_on_p_frames_skips_until_the_first_idr():
    images, decoder = decode_all(frames_of(PAVE_64))
    assert decoder.skipped_before_idr == 3
    assert len(images) == 17 and decoder.errors == 0
    assert all(image.shape == (360, 640) for image in images)


def test_every_frame_comes_out_as_soon_as_its_access_unit_goes_in():
    decoder = H264Decoder()
    counts = [len(decoder.decode(frame.payload)) for frame in frames_of(DUMP)]
    assert counts == [1] * 24  # low delay: no frame is held back


def test_corrupted_header_capture_decodes_the_intact_frames_identically():
    clean_frames = frames_of(DUMP)
    clean_images, _ = decode_all(clean_frames)
    bad_images, decoder = decode_all(frames_of(DUMP_BAD))
    # The damaged frame was the first IDR: P-frames are skipped until the next IDR, then the
    # pictures are bit-identical to the clean capture's.
    next_idr = next(i for i, f in enumerate(clean_frames) if f.is_idr and i > 0)
    assert decoder.skipped_before_idr == next_idr - 1
    assert len(bad_images) == len(clean_images) - next_idr
    for bad, clean in zip(bad_images, clean_images[next_idr:], strict=True):
        assert np.array_equal(bad, clean)


def test_decode_errors_are_counted_and_the_decoder_recovers_at_the_next_idr():
    frames = frames_of(DUMP)
    decoder = H264Decoder()
    decoder.decode(frames[0].payload)
    broken = bytearray(frames[1].payload)
    broken[4:] = bytes(len(broken) - 4)  # keep the start code, zero the NAL
    assert decoder.decode(bytes(broken)) == []
    assert decoder.errors >= 1
    after = [decoder.decode(f.payload) for f in frames[2:]]
    next_idr = next(i for i, f in enumerate(frames[2:]) if f.is_idr)
    assert all(out == [] for out in after[:next_idr])
    assert decoder.skipped_after_error == next_idr
    assert all(len(out) == 1 for out in after[next_idr:])


@settings(max_examples=60, deadline=None, derandomize=True, database=None)  # decoding is the slow part
@given(st.data())
def test_corrupt_payloads_never_raise(draw):
    frames = frames_of(PAVE_68)
    decoder = H264Decoder()
    for frame in frames:
        payload = bytearray(frame.payload)
        for _ in range(draw.draw(st.integers(0, 6))):
            payload[draw.draw(st.integers(0, len(payload) - 1))] ^= 1 << draw.draw(st.integers(0, 7))
        payload = payload[: draw.draw(st.integers(0, len(payload)))]
        for image in decoder.decode(bytes(payload)):
            assert image.shape == (360, 640) and image.dtype == np.uint8
    for junk in (draw.draw(st.binary(max_size=2000)), b"\x00\x00\x00\x01\x65" + draw.draw(st.binary(max_size=500))):
        decoder.decode(junk)
    assert decoder.decoded + decoder.errors + decoder.skipped_before_idr + decoder.skipped_after_error >= 1


# Encoder ----------------------------------------------------------------------------------------


def test_encoder_makes_annex_b_baseline_with_an_idr_every_gop_frames():
    encoder = H264Encoder(640, 360, fps=30, gop=15)
    outputs = [encoder.encode(scene(t)) for t in range(46)]
    assert all(len(out) == 1 for out in outputs)  # zerolatency: one access unit per frame, at once
    assert encoder.flush() == []
    idr_at = [t for t, ((_, is_idr),) in enumerate(outputs) if is_idr]
    assert idr_at == [0, 15, 30, 45]
    for ((unit, is_idr),) in outputs:
        assert unit.startswith(b"\x00\x00\x00\x01") or unit.startswith(b"\x00\x00\x01")
        types = [nal_type for _, _, nal_type in nal_units(unit)]
        assert (NAL_IDR in types) == is_idr
        if is_idr:  # parameter sets in front of every IDR
            assert types.index(NAL_SPS) < types.index(NAL_PPS) < types.index(NAL_IDR)
            start, _, _ = next(u for u in nal_units(unit) if u[2] == NAL_SPS)
            sps = unit[start:].lstrip(b"\x00")[1:]
            assert sps[1] == 66  # profile_idc: Baseline
    with pytest.raises(ValueError, match="after flush"):
        encoder.encode(scene(0))


def test_encode_decode_round_trip_returns_the_gray_picture():
    encoder = H264Encoder(640, 360, gop=15)
    decoder = H264Decoder()
    for t in range(20):
        original = scene(t)
        ((unit, _),) = encoder.encode(original)
        (decoded,) = decoder.decode(unit)
        assert decoded.shape == original.shape
        error = np.abs(decoded.astype(int) - original.astype(int))
        assert error.mean() < 3.0, f"frame {t}: mean error {error.mean():.2f}"
    assert decoder.errors == 0


def test_a_viewer_joining_mid_stream_starts_at_the_next_idr():
    encoder = H264Encoder(320, 240, gop=10)
    units = [encoder.encode(scene(t, 320, 240))[0][0] for t in range(25)]
    decoder = H264Decoder()
    outputs = [decoder.decode(unit) for unit in units[3:]]
    assert decoder.skipped_before_idr == 7
    assert [len(out) for out in outputs] == [0] * 7 + [1] * 15


@pytest.mark.parametrize("size", [(641, 360), (640, 0), (0, 2)])
def test_encoder_refuses_odd_or_empty_sizes(size):
    with pytest.raises(ValueError, match="even"):
        H264Encoder(*size)


def test_encoder_refuses_wrong_input():
    encoder = H264Encoder(64, 48)
    with pytest.raises(ValueError, match="uint8"):
        encoder.encode(np.zeros((48, 64), np.float32))
    with pytest.raises(ValueError, match="uint8"):
        encoder.encode(np.zeros((64, 48), np.uint8))
