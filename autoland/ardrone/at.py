"""AT commands (UDP 5556): build, encode, pack into datagrams, and parse them back.

Wire format (docs/protocol.md, section 1): ``AT*NAME=<seq>[,arg...]\\r``; arguments are decimal
int32 or double-quoted strings; floats travel as the decimal of their IEEE-754 single bit pattern
read as a signed int32. Several commands share a datagram of at most 1024 bytes; a command is
never split. Pure: no sockets, no clock. The simulated drone uses the parser.
"""

from __future__ import annotations

import math
import re
import struct
import threading
from collections.abc import Iterable
from dataclasses import dataclass

from autoland.errors import AutolandError
from autoland.types import PilotCommand

INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
MAX_DATAGRAM_BYTES = 1024  # docs/protocol.md: a longer datagram is dropped whole by the drone

# REF: bits 18, 20, 22, 24 and 28 always set; bit 9 start (take off / stay flying), bit 8 select
# (emergency toggle).
REF_BASE = 290717696  # 0x11540000
REF_TAKEOFF_BIT = 1 << 9
REF_EMERGENCY_BIT = 1 << 8

# PCMD flag bits.
PCMD_PROGRESSIVE = 1 << 0  # 1 = use the values, 0 = hover on the drone's own optical flow
PCMD_COMBINED_YAW = 1 << 1
PCMD_ABSOLUTE_CONTROL = 1 << 2  # magnetometer (absolute heading) control, PCMD_MAG only

# CTRL modes.
CTRL_GET_CONFIG = 4  # send the config file on TCP 5559
CTRL_ACK = 5  # acknowledge a CONFIG (clears navdata state bit 6)

_NAME_RE = re.compile(r"[A-Z][A-Z0-9_]*")
_CONFIG_KEY_RE = re.compile(r"[A-Za-z0-9_]+:[A-Za-z0-9_]+")
_CONFIG_ID_RE = re.compile(r"[0-9a-f]{8}")
# One command without its terminator. The argument grammar is unambiguous, so matching is linear.
_COMMAND_RE = re.compile(rb'AT\*([A-Z][A-Z0-9_]*)=([0-9]+)((?:,(?:"[^"\r\n]*"|-?[0-9]+))*)')
_ARG_RE = re.compile(rb',(?:"([^"\r\n]*)"|(-?[0-9]+))')
_MAX_DIGITS = 10  # int32 has at most 10 digits: longer runs are refused before int() sees them


class AtError(AutolandError, ValueError):
    """A command that cannot be built, encoded or parsed; the message names the problem."""


def encode_float(x: float) -> int:
    """The IEEE-754 single bit pattern of `x` read as a signed int32 (0.5 -> 1056964608)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise AtError(f"float argument must be a number, got {x!r}")
    if not math.isfinite(x):
        raise AtError(f"float argument must be finite, got {x!r}")
    try:
        return struct.unpack("<i", struct.pack("<f", x))[0]
    except OverflowError:
        raise AtError(f"float argument {x!r} does not fit a 32-bit float") from None


def decode_float(i: int) -> float:
    """Inverse of `encode_float`: the float32 whose bit pattern is the int32 `i`."""
    if isinstance(i, bool) or not isinstance(i, int) or not INT32_MIN <= i <= INT32_MAX:
        raise AtError(f"float bit pattern must be an int32, got {i!r}")
    return struct.unpack("<f", struct.pack("<i", i))[0]


class SequenceCounter:
    """The one AT sequence counter of a link, safe across threads: 1, 2, 3, ...

    The drone ignores a command whose seq is not above the last one it saw, and seq 1 resets its
    counter; so after INT32_MAX the counter wraps to 1.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last = 0

    def next(self) -> int:
        with self._lock:
            self._last = 1 if self._last >= INT32_MAX else self._last + 1
            return self._last

    def reset(self) -> None:
        """The next call to `next()` returns 1 (the drone resets its own counter on seq 1)."""
        with self._lock:
            self._last = 0

    @property
    def last(self) -> int:
        """The last value handed out (0 before the first)."""
        with self._lock:
            return self._last


def _check_int32(value: int, what: str) -> None:
    if not INT32_MIN <= value <= INT32_MAX:
        raise AtError(f"{what} {value} is outside int32")


def _check_string(value: str, what: str) -> None:
    if any(c in value for c in '"\r\n'):
        raise AtError(f"{what} {value!r} contains a quote or a line break")
    if not value.isascii() or not value.isprintable():
        raise AtError(f"{what} {value!r} is not printable ASCII")


@dataclass(frozen=True)
class AtCommand:
    """One AT command without its sequence number, which is only known when it is sent.

    `args` holds ints (int32, floats already converted by `encode_float`) and strings (sent
    quoted). Built by the constructors below; validated here so `encode` cannot fail on them.
    """

    name: str
    args: tuple[int | str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.fullmatch(self.name):
            raise AtError(f"command name must be upper-case letters, digits, underscores, got {self.name!r}")
        if not isinstance(self.args, tuple):
            raise AtError(f"AT*{self.name}: args must be a tuple, got {type(self.args).__name__}")
        for index, arg in enumerate(self.args):
            what = f"AT*{self.name} argument {index + 1}"
            if isinstance(arg, bool) or not isinstance(arg, (int, str)):
                raise AtError(f"{what} must be an int or a str (floats via encode_float), got {arg!r}")
            if isinstance(arg, int):
                _check_int32(arg, what)
            else:
                _check_string(arg, what)

    def encode(self, seq: int) -> bytes:
        """``AT*NAME=seq,args\\r`` as ASCII bytes."""
        if isinstance(seq, bool) or not isinstance(seq, int) or not 1 <= seq <= INT32_MAX:
            raise AtError(f"AT*{self.name}: sequence number must be in 1..{INT32_MAX}, got {seq!r}")
        parts = [f"AT*{self.name}={seq}"]
        parts.extend(f'"{arg}"' if isinstance(arg, str) else str(arg) for arg in self.args)
        data = (",".join(parts) + "\r").encode("ascii")
        if len(data) > MAX_DATAGRAM_BYTES:
            raise AtError(f"AT*{self.name}: {len(data)} bytes, longer than a {MAX_DATAGRAM_BYTES}-byte datagram")
        return data


def _fraction(value: float, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AtError(f"{what} must be a number, got {value!r}")
    if not -1.0 <= value <= 1.0:  # also refuses NaN
        raise AtError(f"{what} must be a fraction in [-1, 1], got {value!r}")
    return encode_float(float(value))


def ref(takeoff: bool, emergency: bool = False) -> AtCommand:
    """AT*REF: bit 9 = take off / stay flying (0 = land), bit 8 = emergency toggle."""
    bits = REF_BASE | (REF_TAKEOFF_BIT if takeoff else 0) | (REF_EMERGENCY_BIT if emergency else 0)
    return AtCommand("REF", (bits,))


def _pcmd_values(command: PilotCommand) -> tuple[int, int, int, int, int]:
    if command.hover:
        # Flag 0: the drone ignores the values and holds position; send zeros like the SDK.
        return (0, 0, 0, 0, 0)
    return (
        PCMD_PROGRESSIVE,
        _fraction(command.roll, "PCMD roll"),
        _fraction(command.pitch, "PCMD pitch"),
        _fraction(command.gaz, "PCMD gaz"),
        _fraction(command.yaw, "PCMD yaw"),
    )


def pcmd(command: PilotCommand) -> AtCommand:
    """AT*PCMD=seq,flag,roll,pitch,gaz,yaw: fractions of the configured maxima, drone's signs."""
    return AtCommand("PCMD", _pcmd_values(command))


def pcmd_mag(
    command: PilotCommand, psi: float = 0.0, psi_accuracy: float = 0.0, absolute_control: bool = False
) -> AtCommand:
    """AT*PCMD_MAG: PCMD plus the magnetometer heading `psi` and its accuracy, both in [-1, 1]."""
    flag, *values = _pcmd_values(command)
    if absolute_control:
        flag |= PCMD_ABSOLUTE_CONTROL
    return AtCommand(
        "PCMD_MAG", (flag, *values, _fraction(psi, "PCMD_MAG psi"), _fraction(psi_accuracy, "PCMD_MAG psi_accuracy"))
    )


def ftrim() -> AtCommand:
    """AT*FTRIM: flat trim; only when landed on a level floor."""
    return AtCommand("FTRIM")


def calib(device: int = 0) -> AtCommand:
    """AT*CALIB=seq,device (0 = magnetometer)."""
    return AtCommand("CALIB", (device,))


def _config_value(value: object) -> str:
    if isinstance(value, bool):
        return "TRUE" if value else "FALSE"
    if isinstance(value, (int, float, str)):
        return str(value)
    raise AtError(f"config value must be a bool, number or string, got {value!r}")


def config(key: str, value: object) -> AtCommand:
    """AT*CONFIG=seq,"section:key","value"; booleans become "TRUE"/"FALSE"."""
    if not isinstance(key, str) or not _CONFIG_KEY_RE.fullmatch(key):
        raise AtError(f'config key must look like "section:key", got {key!r}')
    return AtCommand("CONFIG", (key, _config_value(value)))


def config_ids(session: str, profile: str, application: str) -> AtCommand:
    """AT*CONFIG_IDS=seq,"session","profile","application" (8 lower-case hex digits each)."""
    for what, value in (("session", session), ("profile", profile), ("application", application)):
        if not isinstance(value, str) or not _CONFIG_ID_RE.fullmatch(value):
            raise AtError(f"CONFIG_IDS {what} must be 8 lower-case hex digits, got {value!r}")
    return AtCommand("CONFIG_IDS", (session, profile, application))


def ctrl(mode: int) -> AtCommand:
    """AT*CTRL=seq,mode,0 (4 = send the config file, 5 = ACK a config)."""
    return AtCommand("CTRL", (mode, 0))


def comwdg() -> AtCommand:
    """AT*COMWDG: answers the COM_WATCHDOG state bit."""
    return AtCommand("COMWDG")


def pack_datagrams(encoded: Iterable[bytes], limit: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """Concatenate encoded commands, in order, into as few datagrams of <= `limit` bytes as a
    greedy fill gives; a command is never split, and one longer than `limit` is refused."""
    if limit < 1:
        raise AtError(f"datagram limit must be positive, got {limit}")
    datagrams: list[bytes] = []
    current = bytearray()
    for index, command in enumerate(encoded):
        if len(command) > limit:
            raise AtError(f"command {index + 1} is {len(command)} bytes, longer than the {limit}-byte datagram limit")
        if len(current) + len(command) > limit:
            datagrams.append(bytes(current))
            current.clear()
        current += command
    if current:
        datagrams.append(bytes(current))
    return datagrams


@dataclass(frozen=True)
class ParsedAtCommand:
    """One command as received: name, sequence number, arguments (ints and unquoted strings)."""

    name: str
    seq: int
    args: tuple[int | str, ...]

    @property
    def command(self) -> AtCommand:
        return AtCommand(self.name, self.args)


def _parse_int(digits: bytes, what: str) -> int:
    if len(digits.lstrip(b"-").lstrip(b"0")) > _MAX_DIGITS:
        raise AtError(f"{what} {digits[:16].decode()}... has too many digits for an int32")
    value = int(digits)
    _check_int32(value, what)
    return value


def parse_at_datagram(data: bytes) -> list[ParsedAtCommand]:
    """Every command of one datagram, in order. Raises AtError (and only AtError) naming the first
    malformed command; a datagram the drone would drop (over 1024 bytes) is refused whole."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise AtError(f"AT datagram must be bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) > MAX_DATAGRAM_BYTES:
        raise AtError(f"AT datagram of {len(data)} bytes exceeds {MAX_DATAGRAM_BYTES}")
    if not data:
        return []
    pieces = data.split(b"\r")
    if pieces[-1]:
        raise AtError(f"AT datagram does not end with \\r: ...{pieces[-1][-24:]!r}")
    commands = []
    offset = 0
    for index, piece in enumerate(pieces[:-1]):
        where = f"AT command {index + 1} (byte {offset})"
        match = _COMMAND_RE.fullmatch(piece)
        if match is None:
            raise AtError(f"{where} is malformed: {piece[:48]!r}")
        name, seq_digits, arg_text = match.groups()
        seq = _parse_int(seq_digits, f"{where}: sequence number")
        args: list[int | str] = []
        for arg in _ARG_RE.finditer(arg_text):
            text, digits = arg.groups()
            if digits is not None:
                args.append(_parse_int(digits, f"{where}: argument {len(args) + 1}"))
            else:
                try:
                    args.append(text.decode("ascii"))
                except UnicodeDecodeError:
                    raise AtError(f"{where}: argument {len(args) + 1} is not ASCII") from None
        commands.append(ParsedAtCommand(name.decode("ascii"), seq, tuple(args)))
        offset += len(piece) + 1
    return commands


def parsed_pcmd(cmd: ParsedAtCommand) -> tuple[int, PilotCommand]:
    """(flag, PilotCommand) of a received PCMD or PCMD_MAG; values must be finite, in [-1, 1]."""
    expected = {"PCMD": 5, "PCMD_MAG": 7}.get(cmd.name)
    if expected is None:
        raise AtError(f"AT*{cmd.name} is not a PCMD")
    args = [a for a in cmd.args if isinstance(a, int)]
    if len(args) != expected or len(args) != len(cmd.args):
        raise AtError(f"AT*{cmd.name} (seq {cmd.seq}) needs {expected} integer arguments, got {cmd.args!r}")
    flag = args[0]
    if not 0 <= flag <= 7:
        raise AtError(f"AT*{cmd.name} (seq {cmd.seq}): flag must be in 0..7, got {flag}")
    values = []
    for name, bits in zip(("roll", "pitch", "gaz", "yaw"), args[1:5], strict=True):
        value = decode_float(bits)
        if not -1.0 <= value <= 1.0:  # also refuses NaN
            raise AtError(f"AT*{cmd.name} (seq {cmd.seq}): {name} {value!r} is not a fraction in [-1, 1]")
        values.append(value)
    roll, pitch, gaz, yaw = values
    return flag, PilotCommand(hover=not flag & PCMD_PROGRESSIVE, roll=roll, pitch=pitch, gaz=gaz, yaw=yaw)
