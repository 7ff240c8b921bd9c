"""Flight data from files: an autoland recording (MCAP), a CSV of commands beside motion capture,
and a navdata CSV with a motion-capture CSV (ardrone_autonomy's conventions). Each error is one
line naming the file, the field and the value (FitDataError).

CSV files: comma-separated, `#` lines are comments, the first other line names the columns (extra
columns are ignored, order is free). Columns (docs/simulator.md, "Fitting the model to flight data"):

flight CSV (commands beside motion capture), frames of autoland.frames:
    t_s, flag, roll, pitch, gaz, yaw          the PCMD sent (flag 1 = fly the values, 0 = hover)
    x_m, y_m, z_m                             body origin in G (z up)
    roll_rad, pitch_rad, yaw_rad              FLU attitude, R_GB = Rz(yaw) Ry(pitch) Rx(roll)
navdata CSV: t_s, altd_mm, vx_mm_s, vy_mm_s, rotX_deg, rotY_deg, rotZ_deg (ardrone_autonomy: frame B,
    degrees; altd_mm 0 = on the floor), optional vz_mm_s
mocap CSV: t_s, x_m, y_m, z_m, qx, qy, qz, qw (the quaternion of R_GB, G z up)
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from autoland.ardrone.states import CtrlState
from autoland.record.commands import recorded_at_timeline
from autoland.record.reader import RecordingError, read_recording
from autoland.sim.fit.data import CommandSeries, FitDataError, FlightData, NavdataSeries, PoseSeries

FLIGHT_COLUMNS = ("t_s", "flag", "roll", "pitch", "gaz", "yaw", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad",
                  "yaw_rad")
NAVDATA_COLUMNS = ("t_s", "altd_mm", "vx_mm_s", "vy_mm_s", "rotX_deg", "rotY_deg", "rotZ_deg")
MOCAP_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
_PCMD_FIELDS = ("roll", "pitch", "gaz", "yaw")
_AIRBORNE_MAJORS = (int(CtrlState.FLYING), int(CtrlState.HOVERING), int(CtrlState.GOTO_FIX))
_MAX_ROWS = 5_000_000  # chosen: hours of 200 Hz navdata; a bigger file is not a flight


def _rows(path: Path) -> Iterable[tuple[int, list[str]]]:
    try:
        with open(path, encoding="utf-8", newline="") as file:
            for number, row in enumerate(csv.reader(file), start=1):
                if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                    continue
                yield number, row
    except OSError as exc:
        raise FitDataError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise FitDataError(f"{path}: not a CSV text file ({type(exc).__name__})") from None


def read_columns(path: str | Path, required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """The named columns of a CSV file as float arrays; every value must be a finite number."""
    path = Path(path)
    rows = iter(_rows(path))
    header_row = next(rows, None)
    if header_row is None:
        raise FitDataError(f"{path}: empty: expected a header naming the columns {', '.join(required)}")
    header_line, header = header_row
    names = [name.strip() for name in header]
    missing = [name for name in required if name not in names]
    if missing:
        raise FitDataError(f"{path}: line {header_line}: missing column(s) {', '.join(missing)}")
    wanted = [name for name in (*required, *optional) if name in names]
    index = {name: names.index(name) for name in wanted}
    values: dict[str, list[float]] = {name: [] for name in wanted}
    for number, row in rows:
        if len(values[wanted[0]]) >= _MAX_ROWS:
            raise FitDataError(f"{path}: more than {_MAX_ROWS} rows")
        for name in wanted:
            column = index[name]
            if column >= len(row):
                raise FitDataError(f"{path}: line {number}: field {name}: missing (the row has {len(row)} fields)")
            text = row[column].strip()
            try:
                value = float(text)
            except ValueError:
                raise FitDataError(f"{path}: line {number}: field {name}: {text[:40]!r} is not a number") from None
            if not math.isfinite(value):
                raise FitDataError(f"{path}: line {number}: field {name}: {text[:40]!r} is not finite")
            values[name].append(value)
    if not values[wanted[0]]:
        raise FitDataError(f"{path}: no data rows")
    columns = {name: np.asarray(v, dtype=float) for name, v in values.items()}
    _check_increasing(path, columns["t_s"])
    return _first_of_each_time(columns)


def _data_lines(path: Path) -> list[int]:
    return [number for number, _ in list(_rows(path))[1:]]


def _check_increasing(path: Path, t_s: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(t_s) < 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FitDataError(
            f"{path}: line {_data_lines(path)[i]}: field t_s: {float(t_s[i])!r} goes back in time "
            f"(after {float(t_s[i - 1])!r})"
        )


def _first_of_each_time(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Rows stamped with the time of the row before them left out (a logger's repeated stamps)."""
    t = columns["t_s"]
    keep = np.concatenate(([True], np.diff(t) > 0.0))
    return {name: values[keep] for name, values in columns.items()}


def _check_range(path: Path, columns: dict[str, np.ndarray], name: str, lo: float, hi: float,
                 what: str) -> None:
    bad = np.flatnonzero((columns[name] < lo) | (columns[name] > hi))
    if bad.size:
        i = int(bad[0])
        raise FitDataError(
            f"{path}: line {_data_lines(path)[i]}: field {name}: {float(columns[name][i])!r} is not {what}"
        )


def read_flight_csv(path: str | Path) -> FlightData:
    """Commands beside motion capture (FLIGHT_COLUMNS)."""
    path = Path(path)
    columns = read_columns(path, FLIGHT_COLUMNS)
    flag = columns["flag"]
    bad = np.flatnonzero((flag != 0.0) & (flag != 1.0))
    if bad.size:
        i = int(bad[0])
        raise FitDataError(f"{path}: line {_data_lines(path)[i]}: field flag: {float(flag[i])!r} is not 0 (hover) or 1")
    for name in _PCMD_FIELDS:
        _check_range(path, columns, name, -1.0, 1.0, "a PCMD fraction in [-1, 1]")
    t = columns["t_s"]
    commands = CommandSeries(t, flag == 0.0, columns["roll"], columns["pitch"], columns["gaz"], columns["yaw"])
    position = np.stack([columns["x_m"], columns["y_m"], columns["z_m"]], axis=1)
    pose = PoseSeries(t, position, columns["roll_rad"], columns["pitch_rad"], columns["yaw_rad"])
    return FlightData(source=str(path), commands=commands, pose=pose)


def read_navdata_csv(path: str | Path) -> NavdataSeries:
    """Navdata in ardrone_autonomy's conventions (NAVDATA_COLUMNS): frame B, mm, mm/s, degrees."""
    path = Path(path)
    columns = read_columns(path, NAVDATA_COLUMNS, ("vz_mm_s",))
    _check_range(path, columns, "altd_mm", 0.0, 1e5, "a height in mm (0 to 100000)")
    vz = columns.get("vz_mm_s", np.zeros_like(columns["t_s"]))
    velocity = np.stack([columns["vx_mm_s"], columns["vy_mm_s"], vz], axis=1) / 1000.0
    height = columns["altd_mm"] / 1000.0
    return NavdataSeries(
        t_s=columns["t_s"],
        roll_rad=np.radians(columns["rotX_deg"]),
        pitch_rad=np.radians(columns["rotY_deg"]),
        yaw_rad=np.radians(columns["rotZ_deg"]),
        height_m=height,
        velocity_body_m_s=velocity,
        airborne=height > 0.0,
    )


def euler_from_quaternion(qx: np.ndarray, qy: np.ndarray, qz: np.ndarray, qw: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) of R_GB = Rz(yaw) Ry(pitch) Rx(roll) from its unit quaternion (any sign)."""
    norm = np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    roll = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def read_mocap_csv(path: str | Path) -> PoseSeries:
    """Motion capture (MOCAP_COLUMNS): position in G, the attitude as the quaternion of R_GB."""
    path = Path(path)
    columns = read_columns(path, MOCAP_COLUMNS)
    q = [columns[name] for name in ("qx", "qy", "qz", "qw")]
    norm = np.sqrt(sum(c * c for c in q))
    bad = np.flatnonzero(norm < 0.5)
    if bad.size:
        i = int(bad[0])
        raise FitDataError(f"{path}: line {_data_lines(path)[i]}: field qw: quaternion norm {float(norm[i])!r} "
                           "is not a rotation")
    roll, pitch, yaw = euler_from_quaternion(*q)
    position = np.stack([columns["x_m"], columns["y_m"], columns["z_m"]], axis=1)
    return PoseSeries(columns["t_s"], position, roll, pitch, yaw)


def read_recording_flight(path: str | Path) -> FlightData:
    """The PCMDs of a recording's /raw/at_out and its /navdata samples (frame B, capture times)."""
    return read_recording_flight_and_config(path)[0]


def read_recording_flight_and_config(path: str | Path) -> tuple[FlightData, dict]:
    """`read_recording_flight` and the config mapping the flight ran with ({} if none recorded)."""
    path = Path(path)
    try:
        recording = read_recording(path)
    except RecordingError as exc:
        raise FitDataError(str(exc)) from None
    states, _ = recorded_at_timeline(recording.topic("at_out"))
    sent = [s for s in states if s.pilot is not None]
    commands = None
    if len(sent) >= 2:
        t = np.array([s.t_s for s in sent])
        keep = np.append(np.diff(t) > 0.0, True)  # two datagrams at one log time: the later wins
        pilots = [s.pilot for s in sent]
        commands = CommandSeries(
            t[keep],
            np.array([p.hover for p in pilots if p is not None])[keep],
            *(np.array([getattr(p, name) for p in pilots if p is not None])[keep] for name in _PCMD_FIELDS),
        )
    rows: list[tuple[float, ...]] = []
    for _log_t_s, value in recording.values("navdata"):
        try:
            row = (float(value["t_capture_s"]), float(value["roll_rad"]), float(value["pitch_rad"]),
                   float(value["yaw_rad"]), float(value["height_m"]), *map(float, value["velocity_body_m_s"]),
                   float(int(value.get("ctrl_state_major", -1)) in _AIRBORNE_MAJORS))
        except (KeyError, TypeError, ValueError):
            continue  # a sample without the fields (None for non-finite values): left out
        if len(row) == 9 and all(math.isfinite(v) for v in row) and (not rows or row[0] > rows[-1][0]):
            rows.append(row)
    navdata = None
    if len(rows) >= 2:
        n = np.array(rows)
        navdata = NavdataSeries(n[:, 0], n[:, 1], n[:, 2], n[:, 3], n[:, 4], n[:, 5:8], n[:, 8] > 0.5)
    if commands is None and navdata is None:
        raise FitDataError(f"{path}: no PCMD in /raw/at_out and no /navdata samples: nothing to fit")
    return FlightData(source=str(path), commands=commands, navdata=navdata), recording.config()


def write_flight_csv(data: FlightData, path: str | Path) -> int:
    """Write `data`'s commands beside its pose as a flight CSV (FLIGHT_COLUMNS), one row per pose
    sample with the PCMD last sent by then; the rows written (none before the first command)."""
    if data.commands is None or data.pose is None:
        raise FitDataError(f"{data.source}: a flight CSV needs commands and a pose")
    commands, pose = data.commands, data.pose
    index = np.searchsorted(commands.t_s, pose.t_s, side="right") - 1
    rows = 0
    with open(path, "w", encoding="utf-8", newline="") as file:
        file.write(f"# flight CSV (autoland sim fit --flight): {data.source}\n")
        writer = csv.writer(file, lineterminator="\n")
        writer.writerow(FLIGHT_COLUMNS)
        for k, i in enumerate(index.tolist()):
            if i < 0:
                continue
            hover = bool(commands.hover[i])
            values = [0.0] * 4 if hover else [float(getattr(commands, name)[i]) for name in _PCMD_FIELDS]
            attitude = (pose.roll_rad[k], pose.pitch_rad[k], pose.yaw_rad[k])
            writer.writerow([repr(float(pose.t_s[k])), 0 if hover else 1, *map(repr, values),
                             *map(repr, pose.position_g_m[k].tolist()), *(repr(float(a)) for a in attitude)])
            rows += 1
    return rows
