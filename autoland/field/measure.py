"""A flight's measured touchdown: what the operator measured on the floor after the landing (or,
for a simulated flight, the simulated world's own touchdown), stored beside the recording.

FLIGHT.mcap gets FLIGHT.measure.json:

    {"distance_cm": 2.5, "yaw_deg": 3.0, "note": "...", "source": "operator", "measured_utc": "..."}

`distance_cm` is the horizontal distance from the drone's bottom camera (its optical centre, the
lens on the hull's underside) to the marker centre, as the paper's Table 1 measures it; `yaw_deg`
the angle between the drone's nose and the marker's x axis (its right edge), either sign.
Centimetres and degrees because that is what a tape measure and a protractor give; the report
converts to metres. Every value is checked on the way in and on the way out: a bad one is one
line naming the file (or the option), the field and the value.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autoland.errors import AutolandError

MEASURE_SUFFIX = ".measure.json"
SOURCES = ("operator", "sim_truth")  # measured on the floor / the simulated world's touchdown
MAX_DISTANCE_CM = 10000.0  # 100 m: farther is a typing mistake, not a landing
MAX_YAW_DEG = 180.0
MAX_NOTE_CHARS = 500


class MeasurementError(AutolandError, ValueError):
    """A bad measurement; str() is one line naming the file or option, the field and the value."""


@dataclass(frozen=True)
class Measurement:
    distance_cm: float  # bottom camera's optical centre to the marker centre, horizontal
    yaw_deg: float  # nose against the marker's x axis; either sign
    note: str = ""
    source: str = "operator"  # one of SOURCES
    measured_utc: str = ""

    @property
    def distance_m(self) -> float:
        return self.distance_cm / 100.0

    def to_dict(self) -> dict[str, Any]:
        return {"distance_cm": self.distance_cm, "yaw_deg": self.yaw_deg, "note": self.note, "source": self.source,
                "measured_utc": self.measured_utc}


def measure_path(recording: str | Path) -> Path:
    """FLIGHT.mcap -> FLIGHT.measure.json, beside it."""
    recording = Path(recording)
    return recording.with_name(recording.stem + MEASURE_SUFFIX)


def parse_number(text: Any, field: str, where: str) -> float:
    """A finite number from what was typed (or read): '2.5', ' 3 ', 2.5; else a one-line error."""
    if isinstance(text, bool):
        raise MeasurementError(f"{where}: {field}: expected a number, got {text!r}")
    if isinstance(text, (int, float)):
        value = float(text)
    elif isinstance(text, str):
        try:
            value = float(text.strip())
        except ValueError:
            raise MeasurementError(f"{where}: {field}: expected a number, got {text!r}") from None
    else:
        raise MeasurementError(f"{where}: {field}: expected a number, got {text!r}")
    if not math.isfinite(value):
        raise MeasurementError(f"{where}: {field}: expected a finite number, got {text!r}")
    return value


def checked(distance_cm: Any, yaw_deg: Any, *, note: Any = "", source: Any = "operator", measured_utc: Any = "",
            where: str = "measurement", names: tuple[str, str] = ("distance_cm", "yaw_deg")) -> Measurement:
    """A Measurement from raw values, each checked; `names` are the fields (or options) named in errors."""
    distance = parse_number(distance_cm, names[0], where)
    if not 0.0 <= distance <= MAX_DISTANCE_CM:
        raise MeasurementError(f"{where}: {names[0]}: expected 0 to {MAX_DISTANCE_CM:g} cm, got {distance_cm!r}")
    yaw = parse_number(yaw_deg, names[1], where)
    if not -MAX_YAW_DEG <= yaw <= MAX_YAW_DEG:
        raise MeasurementError(f"{where}: {names[1]}: expected -180 to 180 deg, got {yaw_deg!r}")
    if not isinstance(note, str):
        raise MeasurementError(f"{where}: note: expected text, got {note!r}")
    if len(note) > MAX_NOTE_CHARS or any(ord(c) < 32 and c != "\t" for c in note):
        raise MeasurementError(f"{where}: note: expected one line of at most {MAX_NOTE_CHARS} characters, "
                               f"got {note[:40]!r}{'...' if len(note) > 40 else ''}")
    if source not in SOURCES:
        raise MeasurementError(f"{where}: source: expected one of {', '.join(SOURCES)}, got {source!r}")
    if not isinstance(measured_utc, str):
        raise MeasurementError(f"{where}: measured_utc: expected text, got {measured_utc!r}")
    return Measurement(distance, yaw, note, source, measured_utc)


def now_utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def write_measurement(recording: str | Path, measurement: Measurement) -> Path:
    """Store `measurement` beside `recording` (replacing an earlier one); the path written."""
    path = measure_path(recording)
    try:
        path.write_text(json.dumps(measurement.to_dict(), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise MeasurementError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return path


def read_measurement(path: str | Path) -> Measurement:
    """A stored measurement, checked field by field."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MeasurementError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise MeasurementError(f"{path}: not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise MeasurementError(f"{path}: expected a JSON object, got {type(data).__name__}")
    for key in ("distance_cm", "yaw_deg"):
        if key not in data:
            raise MeasurementError(f"{path}: {key}: missing")
    unknown = sorted(set(data) - {"distance_cm", "yaw_deg", "note", "source", "measured_utc"})
    if unknown:
        raise MeasurementError(f"{path}: {unknown[0]}: unknown field")
    return checked(data["distance_cm"], data["yaw_deg"], note=data.get("note", ""),
                   source=data.get("source", "operator"), measured_utc=data.get("measured_utc", ""), where=str(path))


def from_sim_truth(sim_truth: Any) -> Measurement | None:
    """The measurement a simulated flight's `sim_truth` gives (None when it never touched down)."""
    if not isinstance(sim_truth, dict) or sim_truth.get("distance_m") is None or sim_truth.get("yaw_deg") is None:
        return None
    return checked(round(100.0 * float(sim_truth["distance_m"]), 2), float(sim_truth["yaw_deg"]),
                   note=f"simulated touchdown ({sim_truth.get('cause')})", source="sim_truth",
                   measured_utc=now_utc(), where="sim_truth")


def prompt_measurement(ask, tell, *, where: str) -> Measurement | None:
    """Ask the operator for the touchdown after a landing: `ask(question)` returns the line typed
    (None at the end of input), `tell(text)` shows a line. An empty distance skips (None: measure
    later); a bad value is said and asked again."""
    questions = (("distance", "touchdown distance, bottom camera to marker centre, in cm (Enter: measure later): "),
                 ("yaw", "yaw, nose against the marker's x axis (its right edge), in deg: "))
    values: dict[str, float] = {}
    for key, question in questions:
        while True:
            answer = ask(question)
            if answer is None or (key == "distance" and not answer.strip()):
                return None
            try:
                value = parse_number(answer, key, where)
                checked(value if key == "distance" else 0.0, value if key == "yaw" else 0.0, where=where,
                        names=("distance", "yaw"))
            except MeasurementError as exc:
                tell(str(exc))
                continue
            values[key] = value
            break
    while True:
        note = ask("note (Enter: none): ")
        try:
            return checked(values["distance"], values["yaw"], note="" if note is None else note.strip(),
                           measured_utc=now_utc(), where=where, names=("distance", "yaw"))
        except MeasurementError as exc:
            tell(str(exc))
