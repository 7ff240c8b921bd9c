"""Navdata codec: real captures field by field, errors with offsets, round trips, fuzzing."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone import navdata as nd
from autoland.ardrone.navdata import DemoOption, Navdata, NavdataError, RawOption
from autoland.ardrone.states import CtrlState, DroneState, state_flag_names
from conftest import fixture_file

# Deterministic (house rule): the same 200 examples every run, nothing stored between runs.
FAST = settings(max_examples=200, deadline=None, derandomize=True, database=None)

FULL = "felixge_node-ar-drone__navdata.bin"
FULL_ORIG = "felixge_node-ar-drone__navdata_orig_86005e8.bin"
FULL_FW247 = "felixge_node-ar-drone__navdata_fw247_2cef874.bin"
INFLIGHT_DEMO = "frezik_UAV-Pilot__nav_data_dump_js_inflight_demo_500B.bin"
BOOTSTRAP = "bklang_ARbDrone__bootup_packet.bin"
DRONE1_FLYING = "bklang_ARbDrone__flying_packet.bin"
NAVDATA_CAPTURES = [FULL, FULL_ORIG, FULL_FW247, INFLIGHT_DEMO, BOOTSTRAP, DRONE1_FLYING]


def read(name: str) -> bytes:
    return fixture_file(name).read_bytes()


# Real captures ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAVDATA_CAPTURES)
def test_every_real_capture_decodes_and_re_encodes_byte_for_byte(name):
    data = read(name)
    navdata = nd.parse_navdata(data)
    assert navdata.checksum_ok
    assert nd.encode_navdata(navdata) == data


def test_captures_folder_holds_no_navdata_we_do_not_test(ardrone_fixtures):
    for path in ardrone_fixtures.glob("*.bin"):
        if path.read_bytes()[:4] == struct.pack("<I", nd.NAVDATA_MAGIC):
            assert path.name in NAVDATA_CAPTURES


def test_node_ar_drone_full_packet_field_by_field():
    navdata = nd.parse_navdata(read(FULL))
    assert navdata.state == 0x4F8000D0
    assert isinstance(navdata.state, DroneState)
    assert navdata.sequence == 300711
    assert navdata.vision_flag == 1
    assert navdata.tags == list(range(28))

    demo = navdata.demo
    assert demo.ctrl_state_major == CtrlState.LANDED == 2
    assert demo.ctrl_state_minor == 0
    assert demo.battery_pct == 50
    assert (demo.theta_mdeg, demo.phi_mdeg, demo.psi_mdeg) == (2974.0, 550.0, 1933.0)
    assert demo.theta_rad == pytest.approx(math.radians(2.974))
    assert demo.phi_rad == pytest.approx(math.radians(0.550))
    assert demo.psi_rad == pytest.approx(math.radians(1.933))
    assert demo.altitude_mm == 0 and demo.altitude_m == 0.0
    assert demo.vy_mm_s == pytest.approx(-0.8818, abs=1e-4)
    assert demo.vy_m_s == pytest.approx(-0.8818e-3, abs=1e-7)

    raw = navdata.option(nd.RawMeasuresOption)
    assert raw.vbat_raw_mv == 11686
    assert raw.battery_v == pytest.approx(11.686)
    assert raw.raw_accs == (2040, 2036, 2528)
    assert raw.alt_temp_raw_mm == 243

    pressure = navdata.option(nd.OptionTag.PRESSURE_RAW)
    assert isinstance(pressure, nd.PressureRawOption)
    assert pressure.pressure_meas_pa == 101586
    assert pressure.pressure_pa == 101586.0
    assert pressure.temperature_c == pytest.approx(43.5)
    assert navdata.option(nd.KalmanPressureOption).offset_pressure == pytest.approx(101580.0)

    time = navdata.option(nd.TimeOption)
    assert time.time_packed == 760148149
    assert time.seconds == 760148149 >> 21 and time.microseconds == 760148149 & 0x1FFFFF
    assert navdata.option(nd.AltitudeOption).altitude_raw_mm == 243
    assert navdata.option(nd.AltitudeOption).altitude_raw_m == pytest.approx(0.243)
    magneto = navdata.option(nd.MagnetoOption)
    assert magneto.heading_fusion_unwrapped_deg == pytest.approx(1.9334, abs=1e-3)  # = demo psi
    assert magneto.magneto_calibration_ok == 1
    phys = navdata.option(nd.PhysMeasuresOption)
    assert phys.accs_m_s2[2] == pytest.approx(-0.9425 * 9.80665, abs=1e-3)  # landed: -1 g on z
    assert navdata.option(nd.WatchdogOption).watchdog == 4822
    assert navdata.option(nd.VideoStreamOption).frame_size == 4597
    gps = navdata.option(nd.GpsOption)
    assert type(gps) is nd.GpsOption
    assert gps.latitude_deg == pytest.approx(34.0905016)
    assert gps.longitude_deg == pytest.approx(-118.2766877)
    assert gps.elevation_m == pytest.approx(122.64)
    assert gps.nb_satellites == 9 and gps.gps_plugged == 1
    assert state_flag_names(navdata.state) == [
        "ALTITUDE", "COMMAND_ACK", "CAMERA_READY", "PIC_VERSION_OK", "ATCODEC_THREAD", "NAVDATA_THREAD",
        "VIDEO_THREAD", "ACQUISITION_THREAD", "COM_WATCHDOG",
    ]  # fmt: skip
    assert DroneState.EMERGENCY not in navdata.state


def test_every_option_of_the_full_packet_decodes_to_a_typed_record():
    navdata = nd.parse_navdata(read(FULL))
    names = [opt.NAME for opt in navdata.options]
    assert not any(isinstance(opt, RawOption) for opt in navdata.options)
    for wanted in (
        "demo time raw_measures phys_measures euler_angles references trims pwm altitude vision_raw vision "
        "vision_detect watchdog video_stream pressure_raw magneto wind_speed kalman_pressure wifi gps"
    ).split():
        assert wanted in names


def test_tag_27_variants_decode_by_size():
    assert isinstance(nd.parse_navdata(read(FULL_ORIG)).option(27), nd.Zimmu3000Option)
    gps = nd.parse_navdata(read(FULL_FW247)).option(27)
    assert isinstance(gps, nd.GpsExtendedOption)
    # This capture has 4 bytes of every 16 overwritten by a counter; fields clear of it read true.
    assert gps.latitude_deg == pytest.approx(34.0903478)
    assert gps.elevation_m == pytest.approx(130.39)
    assert gps.nb_satellites == 5 and gps.gps_plugged == 1


def test_inflight_demo_packet():
    navdata = nd.parse_navdata(read(INFLIGHT_DEMO))
    assert navdata.sequence == 6069
    assert navdata.tags == [0, 16]
    demo = navdata.demo
    assert demo.ctrl_state_major == CtrlState.FLYING
    assert demo.battery_pct == 76
    assert demo.altitude_mm == 534 and demo.altitude_m == pytest.approx(0.534)
    assert demo.vx_m_s == pytest.approx(0.2685, abs=1e-4)
    assert DroneState.FLYING in navdata.state and DroneState.NAVDATA_DEMO in navdata.state


def test_bootstrap_packet_is_header_and_checksum_and_matches_the_builder():
    data = read(BOOTSTRAP)
    navdata = nd.parse_navdata(data)
    assert len(data) == 24 and navdata.options == ()
    assert DroneState.NAVDATA_BOOTSTRAP in navdata.state
    assert nd.bootstrap_navdata_bytes(navdata.state, navdata.sequence, vision_flag=0) == data


def test_ar_drone_1_packet_keeps_options_of_other_sizes_raw():
    navdata = nd.parse_navdata(read(DRONE1_FLYING))
    assert navdata.sequence == 2621
    raw = {opt.tag: len(opt.data) + 4 for opt in navdata.options if isinstance(opt, RawOption)}
    # Sizes that differ from the 2.0 layouts: kept raw rather than mis-decoded.
    assert raw == {2: 40, 6: 36, 9: 68, 16: 120, 19: 29}
    assert navdata.demo.ctrl_state_major == CtrlState.LANDED
    assert navdata.demo.altitude_mm == 261
    assert isinstance(navdata.option(nd.OptionTag.ALTITUDE), nd.AltitudeOption)


# Errors -----------------------------------------------------------------------------------------


def test_incrementing_any_byte_under_the_checksum_is_a_bad_checksum():
    data = read(FULL)
    checksum_at = len(data) - 8
    positions = [*range(4, checksum_at), *range(checksum_at + 4, len(data))]
    for position in positions:
        corrupted = bytearray(data)
        corrupted[position] = (corrupted[position] + 1) & 0xFF
        with pytest.raises(nd.BadChecksum) as info:
            nd.parse_navdata(bytes(corrupted))
        assert info.value.offset == checksum_at


def test_without_verification_a_bad_checksum_is_reported_not_raised():
    corrupted = bytearray(read(INFLIGHT_DEMO))
    corrupted[30] ^= 0x40
    navdata = nd.parse_navdata(bytes(corrupted), verify_checksum=False)
    assert navdata.checksum_ok is False
    assert navdata.demo is not None


def test_bad_magic_names_offset_zero():
    data = bytearray(read(BOOTSTRAP))
    data[0] = 0
    with pytest.raises(nd.BadMagic, match="magic") as info:
        nd.parse_navdata(bytes(data))
    assert info.value.offset == 0


@pytest.mark.parametrize("name", [FULL, INFLIGHT_DEMO, DRONE1_FLYING, BOOTSTRAP])
def test_every_truncation_is_an_error(name):
    data = read(name)
    for length in range(len(data)):
        with pytest.raises((nd.Truncated, nd.OptionOverrun)) as info:
            nd.parse_navdata(data[:length])
        assert info.value.offset is not None and 0 <= info.value.offset <= length


def test_option_running_past_the_end():
    header = struct.pack("<IIII", nd.NAVDATA_MAGIC, 0, 1, 0)
    data = header + struct.pack("<HH", 0, 148) + bytes(40)
    with pytest.raises(nd.OptionOverrun, match="tag 0 of 148 bytes") as info:
        nd.parse_navdata(data)
    assert info.value.offset == 16


def test_option_size_below_its_header_and_trailing_bytes():
    header = struct.pack("<IIII", nd.NAVDATA_MAGIC, 0, 1, 0)
    with pytest.raises(nd.BadOptionSize) as info:
        nd.parse_navdata(header + struct.pack("<HH", 3, 2) + bytes(8))
    assert info.value.offset == 16
    valid = nd.bootstrap_navdata_bytes(0, 1)
    with pytest.raises(nd.TrailingData) as info:
        nd.parse_navdata(valid + b"\x00\x00")
    assert info.value.offset == 24


def test_missing_checksum_is_truncated_unless_unverified():
    data = nd.encode_navdata(Navdata(DroneState(0), 5, 1, (nd.WifiOption(link_quality=3),)))[:-8]
    with pytest.raises(nd.Truncated, match="checksum"):
        nd.parse_navdata(data)
    navdata = nd.parse_navdata(data, verify_checksum=False)
    assert navdata.checksum_ok is False and navdata.option(nd.WifiOption).link_quality == 3


def test_errors_are_value_errors_with_offsets():
    for cls in (nd.BadMagic, nd.Truncated, nd.OptionOverrun, nd.BadChecksum, nd.BadOptionSize):
        assert issubclass(cls, NavdataError) and issubclass(cls, ValueError)
    assert "(byte 7)" in str(nd.Truncated("x", 7))


def test_stream_of_datagrams_back_to_back():
    blobs = [read(INFLIGHT_DEMO), read(BOOTSTRAP), read(FULL)]
    parsed = nd.parse_navdata_stream(b"".join(blobs))
    assert [p.sequence for p in parsed] == [6069, 1, 300711]
    with pytest.raises(nd.BadMagic) as info:
        nd.parse_navdata_stream(blobs[0] + b"garbage-garbage-garbage")
    assert info.value.offset == len(blobs[0])


# Builders ---------------------------------------------------------------------------------------


def test_demo_from_si_round_trips_through_the_wire():
    demo = DemoOption.from_si(
        ctrl_state_major=CtrlState.HOVERING,
        ctrl_state_minor=1,
        battery_pct=87.4,
        theta_rad=0.05,
        phi_rad=-0.1,
        psi_rad=2.5,
        altitude_m=1.234,
        vx_m_s=0.3,
        vy_m_s=-0.2,
        vz_m_s=0.05,
        num_frames=12,
    )
    data = nd.demo_navdata_bytes(int(DroneState.FLYING | DroneState.NAVDATA_DEMO), 42, demo)
    navdata = nd.parse_navdata(data)
    assert navdata.demo == demo
    assert navdata.vision_flag == 1 and navdata.sequence == 42
    assert demo.ctrl_state_major == 4 and demo.ctrl_state_minor == 1
    assert demo.battery_pct == 87
    assert demo.theta_rad == pytest.approx(0.05, rel=1e-6)
    assert demo.psi_rad == pytest.approx(2.5, rel=1e-6)
    assert demo.altitude_mm == 1234 and demo.altitude_m == pytest.approx(1.234)
    assert (demo.vx_m_s, demo.vy_m_s, demo.vz_m_s) == pytest.approx((0.3, -0.2, 0.05), rel=1e-6)
    assert len(data) == 16 + 148 + 8


def test_demo_bytes_with_extra_options():
    demo = DemoOption.from_si(3, 0, 50, 0, 0, 0, 1.0, 0, 0, 0)
    extra = (nd.VisionDetectOption(nb_detected=1), RawOption(28, b"\x01\x02"))
    navdata = nd.parse_navdata(nd.demo_navdata_bytes(0, 7, demo, extra_options=extra))
    assert navdata.options == (demo, *extra)


def test_encode_refuses_bad_values_naming_the_field():
    with pytest.raises(NavdataError, match="battery_pct"):
        nd.encode_navdata(Navdata(DroneState(0), 1, 1, (DemoOption(battery_pct=-1),)))
    with pytest.raises(NavdataError, match="motors"):
        nd.encode_navdata(Navdata(DroneState(0), 1, 1, (nd.PwmOption(motors=(1, 2)),)))
    with pytest.raises(NavdataError, match="sequence"):
        nd.encode_navdata(Navdata(DroneState(0), -1, 1))
    with pytest.raises(NavdataError, match="4096"):
        nd.encode_navdata(Navdata(DroneState(0), 1, 1, (RawOption(30, bytes(5000)),)))
    with pytest.raises(NavdataError, match="ctrl_state_major"):
        DemoOption.from_si(70000, 0, 50, 0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(NavdataError, match="finite"):
        DemoOption.from_si(2, 0, 50, float("nan"), 0, 0, 0, 0, 0, 0)


def test_layout_table_matches_the_documented_sizes():
    documented = {0: 148, 1: 8, 2: 52, 3: 46, 4: 16, 5: 12, 6: 88, 7: 16, 8: 24, 9: 76, 10: 56, 11: 16, 12: 44,
             13: 92, 14: 108, 15: 364, 16: 328, 17: 8, 18: 40, 19: 65, 20: 12, 21: 18, 22: 75, 23: 56, 24: 72,
             25: 32, 26: 8}  # fmt: skip
    layouts = nd.option_layouts()
    for tag, size in documented.items():
        assert (tag, size) in layouts
    assert {size for (tag, size) in layouts if tag == 27} == {12, 216, 480}


# Round trips over generated values --------------------------------------------------------------

_INT_RANGES = {
    "B": (0, 255),
    "H": (0, 0xFFFF),
    "h": (-0x8000, 0x7FFF),
    "I": (0, 0xFFFFFFFF),
    "i": (-(2**31), 2**31 - 1),
}


def _value_strategy(code: str, count: int):
    if code == "s":
        return st.binary(min_size=count, max_size=count)
    if code == "f":
        one = st.floats(width=32, allow_nan=False)
    elif code == "d":
        one = st.floats(allow_nan=False)
    else:
        one = st.integers(*_INT_RANGES[code])
    return one if count == 1 else st.tuples(*[one] * count)


def _option_strategy(cls):
    return st.builds(cls, **{name: _value_strategy(code, count) for name, code, count in cls._SPECS})


_known = sorted(nd.option_layouts().items())
raw_options = st.builds(
    RawOption,
    tag=st.integers(0, 0xFFFE),
    data=st.binary(max_size=64),
).filter(lambda o: (o.tag, len(o.data) + 4) not in nd.option_layouts())
options = st.one_of(*[_option_strategy(cls) for _, cls in _known], raw_options)
navdatas = st.builds(
    Navdata,
    state=st.integers(0, 0xFFFFFFFF).map(DroneState),
    sequence=st.integers(0, 0xFFFFFFFF),
    vision_flag=st.integers(0, 0xFFFFFFFF),
    options=st.lists(options, max_size=6).map(tuple),
)


@FAST
@given(navdatas)
def test_round_trip_parse_of_encode(navdata):
    data = nd.encode_navdata(navdata)
    assert nd.parse_navdata(data) == navdata
    assert nd.encode_navdata(nd.parse_navdata(data)) == data


@FAST
@given(
    st.integers(0, 9), st.integers(0, 0xFFFF), st.floats(0, 100),
    *[st.floats(-math.pi, math.pi)] * 3, st.floats(0, 5), *[st.floats(-5, 5)] * 3, st.integers(0, 2**32 - 1),
)  # fmt: skip
def test_round_trip_demo_from_si(major, minor, battery, theta, phi, psi, altitude, vx, vy, vz, frames):
    demo = DemoOption.from_si(major, minor, battery, theta, phi, psi, altitude, vx, vy, vz, frames)
    assert nd.parse_navdata(nd.demo_navdata_bytes(0, 1, demo)).demo == demo
    assert demo.theta_rad == pytest.approx(theta, rel=1e-6, abs=1e-12)  # float32 on the wire
    assert demo.altitude_m == pytest.approx(altitude, abs=5e-4)  # whole millimetres
    assert demo.vz_m_s == pytest.approx(vz, rel=1e-6, abs=1e-12)


# Fuzzing: nothing but NavdataError, ever ---------------------------------------------------------


def _parse_or_navdata_error(data: bytes, verify: bool = True) -> None:
    try:
        result = nd.parse_navdata(data, verify_checksum=verify)
    except NavdataError as exc:
        assert exc.offset is None or 0 <= exc.offset <= len(data)
        return
    assert isinstance(result, Navdata)


@FAST
@given(st.binary(max_size=600), st.booleans())
def test_random_bytes_raise_only_navdata_errors(data, with_magic):
    if with_magic:
        data = struct.pack("<I", nd.NAVDATA_MAGIC) + data
    _parse_or_navdata_error(data)
    _parse_or_navdata_error(data, verify=False)


@FAST
@given(st.sampled_from(NAVDATA_CAPTURES), st.data())
def test_bit_flips_and_truncations_of_real_captures_raise_only_navdata_errors(name, draw):
    data = bytearray(read(name))
    for _ in range(draw.draw(st.integers(1, 8))):
        data[draw.draw(st.integers(0, len(data) - 1))] ^= 1 << draw.draw(st.integers(0, 7))
    cut = draw.draw(st.integers(0, len(data)))
    for candidate in (bytes(data), bytes(data[:cut])):
        _parse_or_navdata_error(candidate)
        _parse_or_navdata_error(candidate, verify=False)


def test_option_to_dict_gives_wire_fields_and_raw_hex():
    navdata = nd.parse_navdata(read(DRONE1_FLYING))
    time_fields = nd.option_to_dict(navdata.option(nd.TimeOption))
    assert time_fields["name"] == "time" and time_fields["tag"] == 1 and "time_packed" in time_fields
    raw = nd.option_to_dict(navdata.option(2))
    assert raw == {"tag": 2, "name": "raw_measures", "raw": navdata.option(2).data.hex()}
    adc = nd.option_to_dict(navdata.option(nd.AdcDataFrameOption))
    assert isinstance(adc["data_frame"], str) and len(adc["data_frame"]) == 64


def test_option_records_are_frozen():
    demo = DemoOption()
    with pytest.raises(dataclasses.FrozenInstanceError):
        demo.battery_pct = 3
