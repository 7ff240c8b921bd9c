"""What a recording says about itself: the effective config and the versions of everything involved."""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
import sys
import time
from collections.abc import Mapping
from importlib import metadata as _importlib_metadata
from pathlib import Path
from typing import Any

from autoland import __version__
from autoland.config import section_to_dict


def _distribution_version(*names: str) -> str:
    for name in names:
        try:
            return _importlib_metadata.version(name)
        except _importlib_metadata.PackageNotFoundError:
            continue
    return "not installed"


def _git_commit() -> str | None:
    """The checkout's commit (plus "-dirty"), when running from one: replay results depend on it."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                                text=True, timeout=2).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", "autoland"],
            capture_output=True,
            text=True,
            timeout=2,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (commit + ("-dirty" if dirty else "")) or None


def software_versions() -> dict[str, str]:
    """Versions of autoland and the libraries whose behaviour shapes a recording."""
    opencv = sys.modules.get("cv2")
    return {
        "autoland_version": __version__,
        "python_version": platform.python_version(),
        # cv2 reports the OpenCV build itself; the wheel's version is the fallback (no import).
        "opencv_version": getattr(opencv, "__version__", None)
        or _distribution_version(
            "opencv-python-headless", "opencv-python", "opencv-contrib-python-headless", "opencv-contrib-python"
        ),
        "pyav_version": _distribution_version("av"),
        "numpy_version": _distribution_version("numpy"),
        "mcap_version": _distribution_version("mcap"),
        "platform": platform.platform(),
        "autoland_git": _git_commit() or "unknown",
    }


def flight_metadata(config=None, *, drone: Mapping[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    """The "autoland" metadata record of a flight.

    `config` is the effective AutolandConfig (recorded whole, as JSON, so replay can rebuild it);
    `drone` what is known of the drone (firmware version, serial, "simulated" ...); `extra` e.g.
    mode="sim", strategy=..., command_line=...
    """
    values: dict[str, Any] = {
        "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds"),
        # log_time is monotonic; this pair maps it to wall-clock time.
        "monotonic_at_start_s": time.monotonic(),
        "clock": "monotonic",
    }
    if config is not None:
        values["config"] = section_to_dict(config)
    values["drone"] = dict(drone) if drone else {"known": False}
    values.update(extra)
    return values
