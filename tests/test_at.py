"""AT command codec: docs/protocol.md's vectors, validation, packing, parsing, round trips, fuzzing."""

from __future__ import annotations

import threading
from itertools import pairwise

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.ardrone import at
from autoland.ardrone.at import AtCommand, AtError, ParsedAtCommand
from autoland.types import PilotCommand

# Deterministic (house rule): the same 200 examples every run, nothing stored between runs.
FAST = settings(max_examples=200, deadline=None, derandomize=True, database=None)

# docs/protocol.md, section 1.
FLOAT_VECTORS = [
    (0.0, 0),
    (0.1, 1036831949),
    (-0.1, -1110651699),
    (0.5, 1056964608),
    (-0.5, -1090519040),
    (0.75, 1061158912),
    (-0.8, -1085485875),
    (1.0, 1065353216),
    (-1.0, -1082130432),
]


@pytest.mark.parametrize("value, bits", FLOAT_VECTORS)
def test_float_vectors_from_the_protocol_page(value, bits):
    assert at.encode_float(value) == bits
    assert at.decode_float(bits) == pytest.approx(value, abs=1e-7)


def test_ref_vectors_from_the_protocol_page():
    assert at.ref(takeoff=True).encode(1) == b"AT*REF=1,290718208\r"
    assert at.ref(takeoff=False).encode(7) == b"AT*REF=7,290717696\r"
    assert at.ref(takeoff=False, emergency=True).encode(2) == b"AT*REF=2,290717952\r"
    assert at.REF_BASE == 0x11540000
    assert at.REF_BASE | at.REF_TAKEOFF_BIT == 290718208


def test_pcmd_encodes_flag_and_float_bits():
    cmd = at.pcmd(PilotCommand(hover=False, roll=0.1, pitch=-0.1, gaz=0.5, yaw=-1.0))
    assert cmd.encode(5) == b"AT*PCMD=5,1,1036831949,-1110651699,1056964608,-1082130432\r"
    assert at.pcmd(PilotCommand.hovering()).encode(6) == b"AT*PCMD=6,0,0,0,0,0\r"


def test_pcmd_mag_appends_psi_and_accuracy():
    cmd = at.pcmd_mag(PilotCommand(hover=False, roll=0.75), psi=-0.8, psi_accuracy=0.5, absolute_control=True)
    assert cmd.encode(9) == b"AT*PCMD_MAG=9,5,1061158912,0,0,0,-1085485875,1056964608\r"


def test_other_commands_exactly_as_documented():
    assert at.ftrim().encode(3) == b"AT*FTRIM=3\r"
    assert at.calib().encode(4) == b"AT*CALIB=4,0\r"
    assert at.config("general:navdata_demo", True).encode(10) == b'AT*CONFIG=10,"general:navdata_demo","TRUE"\r'
    assert at.config("control:altitude_max", 3000).encode(11) == b'AT*CONFIG=11,"control:altitude_max","3000"\r'
    assert (
        at.config_ids("0a1b2c3d", "00000000", "ffffffff").encode(12)
        == b'AT*CONFIG_IDS=12,"0a1b2c3d","00000000","ffffffff"\r'
    )
    assert at.ctrl(5).encode(13) == b"AT*CTRL=13,5,0\r"
    assert at.comwdg().encode(14) == b"AT*COMWDG=14\r"


@pytest.mark.parametrize("bad", [1.0001, -1.5, float("nan"), float("inf"), "0.5", None])
def test_pcmd_values_outside_minus_one_one_are_refused(bad):
    with pytest.raises(AtError, match="roll"):
        at.pcmd(PilotCommand(hover=False, roll=bad))


@pytest.mark.parametrize("value", ['say "hi"', "two\nlines", "cr\r", "caf\u00e9"])
def test_strings_with_quotes_line_breaks_or_non_ascii_are_refused(value):
    with pytest.raises(AtError):
        at.config("video:video_channel", value)


@pytest.mark.parametrize("key", ["navdata_demo", "a:b:c", 'x:"y"', ""])
def test_config_key_must_be_section_colon_key(key):
    with pytest.raises(AtError, match="section:key"):
        at.config(key, 1)


@pytest.mark.parametrize("ident", ["0A1B2C3D", "1234567", "123456789", "zzzzzzzz"])
def test_config_ids_must_be_8_lowercase_hex(ident):
    with pytest.raises(AtError, match="8 lower-case hex"):
        at.config_ids(ident, "00000000", "00000000")


def test_command_validation():
    with pytest.raises(AtError):
        AtCommand("ref", (1,))
    with pytest.raises(AtError, match="int32"):
        AtCommand("REF", (1 << 31,))
    with pytest.raises(AtError, match="encode_float"):
        AtCommand("PCMD", (0.5,))
    with pytest.raises(AtError, match="sequence"):
        at.ftrim().encode(0)
    with pytest.raises(AtError, match="datagram"):
        at.config("custom:key", "x" * 1100).encode(1)
    with pytest.raises(AtError):
        at.encode_float(1e39)
    with pytest.raises(AtError):
        at.decode_float(1 << 31)


def test_sequence_counter_starts_at_one_resets_and_is_thread_safe():
    counter = at.SequenceCounter()
    assert [counter.next() for _ in range(3)] == [1, 2, 3]
    counter.reset()
    assert counter.next() == 1

    counter = at.SequenceCounter()
    seen: list[int] = []
    lock = threading.Lock()

    def worker():
        local = [counter.next() for _ in range(2000)]
        with lock:
            seen.extend(local)

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(seen) == list(range(1, 8001))


def test_sequence_counter_wraps_to_one_after_int32_max():
    counter = at.SequenceCounter()
    counter._last = at.INT32_MAX - 1
    assert counter.next() == at.INT32_MAX
    assert counter.next() == 1


def test_pack_datagrams_respects_the_1024_byte_limit_and_order():
    commands = [at.pcmd(PilotCommand(hover=False, roll=0.1 * (i % 10))).encode(i + 1) for i in range(100)]
    datagrams = at.pack_datagrams(commands)
    assert all(len(d) <= 1024 for d in datagrams)
    assert b"".join(datagrams) == b"".join(commands)
    # Greedy: a datagram is closed only when the next command would not fit.
    for datagram, following in pairwise(datagrams):
        assert len(datagram) + following.index(b"\r") + 1 > 1024
    # No command straddles two datagrams: each datagram parses on its own.
    parsed = [c for d in datagrams for c in at.parse_at_datagram(d)]
    assert [c.seq for c in parsed] == list(range(1, 101))


def test_pack_datagrams_fills_exactly_to_the_limit():
    command = b"A" * 511 + b"\r"  # 512 bytes
    assert at.pack_datagrams([command] * 4) == [command * 2, command * 2]
    with pytest.raises(AtError, match="1024"):
        at.pack_datagrams([b"x" * 1025])
    assert at.pack_datagrams([]) == []


def test_parse_several_commands_with_strings_containing_commas():
    data = b'AT*REF=1,290718208\rAT*CONFIG=2,"video:codec","a,b c"\rAT*COMWDG=3\r'
    assert at.parse_at_datagram(data) == [
        ParsedAtCommand("REF", 1, (290718208,)),
        ParsedAtCommand("CONFIG", 2, ("video:codec", "a,b c")),
        ParsedAtCommand("COMWDG", 3, ()),
    ]


@pytest.mark.parametrize(
    "data, match",
    [
        (b"AT*REF=1,290718208", "does not end"),
        (b"AT*REF=,1\r", "malformed"),
        (b"AT*REF 1\r", "malformed"),
        (b'AT*CONFIG=1,"unterminated\r', "malformed"),
        (b"AT*REF=1,99999999999\r", "int32"),
        (b"AT*REF=1,2147483648\r", "int32"),
        (b"AT*REF=1,290718208\r\r", "malformed"),
        (b"AT*REF=1\rgarbage\r", "command 2"),
        (b"AT*X=1\r" * 200, "1024"),
    ],
)
def test_malformed_datagrams_raise_at_error_naming_the_problem(data, match):
    with pytest.raises(AtError, match=match):
        at.parse_at_datagram(data)


def test_parsed_pcmd_gives_flag_and_command():
    sent = PilotCommand(hover=False, roll=0.5, pitch=-0.5, gaz=0.75, yaw=-1.0)
    (parsed,) = at.parse_at_datagram(at.pcmd(sent).encode(1))
    assert at.parsed_pcmd(parsed) == (1, sent)
    (hover,) = at.parse_at_datagram(b"AT*PCMD=2,0,0,0,0,0\r")
    assert at.parsed_pcmd(hover) == (0, PilotCommand.hovering())
    with pytest.raises(AtError, match="fraction"):
        at.parsed_pcmd(ParsedAtCommand("PCMD", 3, (1, at.encode_float(2.0), 0, 0, 0)))
    with pytest.raises(AtError, match="not a PCMD"):
        at.parsed_pcmd(ParsedAtCommand("REF", 3, (0,)))
    with pytest.raises(AtError, match="5 integer"):
        at.parsed_pcmd(ParsedAtCommand("PCMD", 3, (1, 0)))


# Round trips ------------------------------------------------------------------------------------

fractions = st.floats(min_value=-1.0, max_value=1.0, width=32, allow_nan=False)
pilot_commands = st.one_of(
    st.just(PilotCommand.hovering()),
    st.builds(PilotCommand, hover=st.just(False), roll=fractions, pitch=fractions, gaz=fractions, yaw=fractions),
)
safe_text = st.text(st.characters(min_codepoint=32, max_codepoint=126, exclude_characters='"'), max_size=40)
config_keys = st.from_regex(r"[a-z_]{1,12}:[a-z0-9_]{1,20}", fullmatch=True)
hex_ids = st.from_regex(r"[0-9a-f]{8}", fullmatch=True)
commands = st.one_of(
    st.builds(at.ref, st.booleans(), st.booleans()),
    st.builds(at.pcmd, pilot_commands),
    st.builds(at.pcmd_mag, pilot_commands, fractions, fractions, st.booleans()),
    st.just(at.ftrim()),
    st.builds(at.calib, st.integers(0, 3)),
    st.builds(at.config, config_keys, st.one_of(safe_text, st.booleans(), st.integers(-(10**6), 10**6))),
    st.builds(at.config_ids, hex_ids, hex_ids, hex_ids),
    st.builds(at.ctrl, st.sampled_from([at.CTRL_GET_CONFIG, at.CTRL_ACK])),
    st.just(at.comwdg()),
)


@FAST
@given(st.lists(commands, max_size=30), st.integers(1, at.INT32_MAX - 40))
def test_round_trip_parse_of_encode(cmds, first_seq):
    encoded = [c.encode(first_seq + i) for i, c in enumerate(cmds)]
    parsed = [p for d in at.pack_datagrams(encoded) for p in at.parse_at_datagram(d)]
    assert parsed == [ParsedAtCommand(c.name, first_seq + i, c.args) for i, c in enumerate(cmds)]
    assert [p.command for p in parsed] == cmds


@FAST
@given(pilot_commands)
def test_round_trip_pilot_command(command):
    (parsed,) = at.parse_at_datagram(at.pcmd(command).encode(1))
    flag, back = at.parsed_pcmd(parsed)
    assert back == command
    assert flag == (0 if command.hover else 1)


@FAST
@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_round_trip_float_bits(value):
    assert at.decode_float(at.encode_float(value)) == value


# Fuzzing: only AtError, ever ------------------------------------------------------------------

@FAST
@given(st.binary(max_size=1100))
def test_random_bytes_raise_only_at_error(data):
    try:
        parsed = at.parse_at_datagram(data)
    except AtError:
        return
    assert all(isinstance(p, ParsedAtCommand) for p in parsed)


@FAST
@given(st.lists(commands, min_size=1, max_size=8), st.data())
def test_mutated_datagrams_raise_only_at_error(cmds, data):
    datagram = bytearray(b"".join(c.encode(i + 1) for i, c in enumerate(cmds)))
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(0, len(datagram) - 1))
        datagram[position] ^= 1 << data.draw(st.integers(0, 7))
    cut = data.draw(st.integers(0, len(datagram)))
    for candidate in (bytes(datagram), bytes(datagram[:cut])):
        try:
            parsed = at.parse_at_datagram(candidate)
        except AtError:
            continue
        for p in parsed:
            if p.name in ("PCMD", "PCMD_MAG"):
                try:
                    at.parsed_pcmd(p)
                except AtError:
                    pass
