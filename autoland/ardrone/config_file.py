"""The drone's configuration file (TCP 5559, sent after `AT*CTRL=seq,4,0`): text <-> values. Pure.

Layout (docs/protocol.md, section 1, "Config file"): one `section:key = value` line per key, in
the firmware's order. Floats are printed as `%.7e` of the stored float32 (`2.0943952e-01`),
booleans as `TRUE` / `FALSE`, vectors between braces (`{ 1.0e+00 2.0e+00 }`) that may go on over
the next lines; an empty value is allowed (`network:passkey =`). The simulated drone ends the
dump with one NUL byte; a real drone's end is only the silence after it, so a reader also stops
on a short idle time (autoland/ardrone/link/config_reader.py).
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterable

from autoland.errors import AutolandError

MAX_CONFIG_FILE_BYTES = 65536  # a real dump is ~4-5 KiB; anything far longer is not a config file
_LINE_RE = re.compile(r"([A-Za-z0-9_]+:[A-Za-z0-9_]+)[ \t]*=[ \t]?(.*)")
_KEY_RE = re.compile(r"[A-Za-z0-9_]+:[A-Za-z0-9_]+")
_FLOAT32_REL_TOL = 1e-6  # float32 keeps ~7 significant digits, the file prints 8


class ConfigFileError(AutolandError, ValueError):
    """Text that is not a configuration file; the message names the line."""


def parse_config_file(text: str) -> dict[str, str]:
    """{"section:key": value text} of a dump, in file order (a repeated key: the last wins).

    Blank lines, `\\r\\n` line ends and a trailing NUL are accepted; a vector value keeps its
    continuation lines joined by single spaces. Raises ConfigFileError naming the first line that
    is neither `section:key = value` nor the continuation of an open brace.
    """
    if not isinstance(text, str):
        raise ConfigFileError(f"a configuration file is text, got {type(text).__name__}")
    values: dict[str, str] = {}
    open_key: str | None = None  # a vector value whose closing brace is still to come
    for number, raw_line in enumerate(text.replace("\x00", "").split("\n"), start=1):
        line = raw_line.strip()
        if open_key is not None:
            values[open_key] = f"{values[open_key]} {line}".strip()
            if "}" in line:
                open_key = None
            continue
        if not line:
            continue
        match = _LINE_RE.fullmatch(line)
        if match is None:
            shown = line if len(line) <= 60 else line[:60] + "..."
            raise ConfigFileError(f"configuration file line {number} is not 'section:key = value': {shown!r}")
        key, value = match.group(1), match.group(2).strip()
        values[key] = value
        if value.startswith("{") and "}" not in value:
            open_key = key
    if open_key is not None:
        raise ConfigFileError(f"configuration file ends inside the vector value of {open_key}")
    return values


def format_config_file(items: Iterable[tuple[str, str]]) -> str:
    """The dump of `(key, value text)` pairs, one `key = value` line each, newline-terminated."""
    lines = []
    for key, value in items:
        if not _KEY_RE.fullmatch(key):
            raise ConfigFileError(f"config key must look like 'section:key', got {key!r}")
        if any(c in value for c in "\n\r\x00") or value != value.strip():
            raise ConfigFileError(f"config value of {key} must be one line without outer blanks, got {value!r}")
        if value.startswith("{") and "}" not in value:
            raise ConfigFileError(f"config value of {key} opens a vector it does not close: {value!r}")
        lines.append(f"{key} = {value}" if value else f"{key} =")
    return "".join(line + "\n" for line in lines)


def float32(x: float) -> float:
    """`x` rounded to the float32 the firmware stores."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def format_float(x: float) -> str:
    """A float as the firmware prints it: `%.7e` of its float32 (0.2094 -> '2.0940000e-01')."""
    return f"{float32(x):.7e}"


def format_bool(flag: bool) -> str:
    return "TRUE" if flag else "FALSE"


def values_match(expected: str, read: str) -> bool:
    """Whether a value read back is the one written: numbers as float32 (the firmware's storage,
    printed with 8 digits), booleans without case, anything else as the same text."""
    expected, read = expected.strip().strip('"'), read.strip().strip('"')
    if expected.upper() in ("TRUE", "FALSE") or read.upper() in ("TRUE", "FALSE"):
        return expected.upper() == read.upper()
    try:
        want, got = float(expected), float(read)
    except ValueError:
        return expected == read
    if not (math.isfinite(want) and math.isfinite(got)):
        return want == got
    want, got = float32(want), float32(got)
    return math.isclose(want, got, rel_tol=_FLOAT32_REL_TOL, abs_tol=1e-12)
