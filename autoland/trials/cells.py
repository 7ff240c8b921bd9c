"""The cells of the Table 1 reports (trials and field campaigns): a value and its unit, or a dash."""

from __future__ import annotations

DASH = "–"


def cm(value_m: float | None) -> str:
    return DASH if value_m is None else f"{100 * value_m:.1f} cm"


def seconds(value_s: float | None) -> str:
    return DASH if value_s is None else f"{value_s:.1f} s"


def percent(fraction: float | None) -> str:
    return DASH if fraction is None else f"{100 * fraction:.1f} %"


def degrees(value_deg: float | None) -> str:
    return DASH if value_deg is None else f"{value_deg:.1f}°"


def hertz(value_hz: float | None) -> str:
    return DASH if value_hz is None else f"{value_hz:.0f} Hz"
