"""The simulated drone's navdata datagrams, from the world's report (pure; the server sends them).

Demo and time options carry the world's values; every other option the client selects through
general:navdata_options is sent with its firmware-2.x size and zero contents, so a client sees
the layout it asked for (option sizes: docs/protocol.md, section 2).
"""

from __future__ import annotations

import functools

from autoland.ardrone.navdata import (
    AnyOption,
    DemoOption,
    Navdata,
    OptionTag,
    RawOption,
    TimeOption,
    bootstrap_navdata_bytes,
    encode_navdata,
    option_layouts,
)
from autoland.ardrone.states import DroneState

VISION_FLAG = 1  # as real demo packets carry it
# Firmware 2.x sizes for tags with more than one known layout (docs/protocol.md, section 2: tag 27, gps).
_PREFERRED_SIZE = {int(OptionTag.GPS): 216}


def bootstrap_packet(state: int, sequence: int) -> bytes:
    """The 24-byte datagram of a drone in bootstrap mode."""
    return bootstrap_navdata_bytes(state, sequence)


def demo_option(report, num_frames: int = 0) -> DemoOption:
    """The demo option of a world report (frame D, SI)."""
    return DemoOption.from_si(
        report.ctrl_state_major,
        report.ctrl_state_minor,
        report.battery_pct,
        report.theta_rad,
        report.phi_rad,
        report.psi_rad,
        report.altitude_m,
        report.vx_m_s,
        report.vy_m_s,
        report.vz_m_s,
        num_frames,
    )


def time_option(t_s: float) -> TimeOption:
    """Tag 1: top 11 bits seconds, low 21 bits microseconds (the seconds wrap after 2048 s)."""
    seconds = int(t_s) & 0x7FF
    microseconds = min(int((t_s - int(t_s)) * 1e6), 999_999)
    return TimeOption(time_packed=(seconds << 21) | microseconds)


@functools.cache
def _zero_option(tag: int) -> RawOption | None:
    """The option `tag` with zero contents at its firmware-2.x size, or None if unknown."""
    sizes = sorted(size for (t, size) in option_layouts() if t == tag)
    if not sizes:
        return None
    size = _PREFERRED_SIZE.get(tag, sizes[0])
    return RawOption(tag, bytes(size - 4))


def options_packet(
    report, state: int, sequence: int, options_mask: int, demo_mode: bool, t_s: float = 0.0, num_frames: int = 0
) -> bytes:
    """A demo-mode (demo always first) or full-mode datagram with the options of `options_mask`
    (bit n = tag n), in tag order, then the checksum."""
    options: list[AnyOption] = []
    for tag in range(32):
        if tag == OptionTag.DEMO:
            if demo_mode or options_mask & 1:
                options.append(demo_option(report, num_frames))
            continue
        if not options_mask >> tag & 1:
            continue
        if tag == OptionTag.TIME:
            options.append(time_option(t_s))
            continue
        zero = _zero_option(tag)
        if zero is not None:
            options.append(zero)
    return encode_navdata(Navdata(DroneState(state), sequence, VISION_FLAG, tuple(options)))
