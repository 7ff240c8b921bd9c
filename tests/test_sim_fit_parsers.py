"""The fit's file readers: every CSV column parsed as written, every bad value one line naming the
file, the line, the field and the value; and the pure pieces the fits are built of."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.sim.fit.data import FitDataError
from autoland.sim.fit.dynamics import lag_response
from autoland.sim.fit.leastsq import least_squares
from autoland.sim.fit.readers import (
    FLIGHT_COLUMNS,
    MOCAP_COLUMNS,
    NAVDATA_COLUMNS,
    euler_from_quaternion,
    read_columns,
    read_flight_csv,
    read_mocap_csv,
    read_navdata_csv,
)
from autoland.sim.fit.signals import zoh_integral

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
fraction = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)


def _write(path, header, rows, comment="# a comment line\n"):
    path.write_text(comment + ",".join(header) + "\n" + "".join(",".join(repr(v) for v in row) + "\n" for row in rows))
    return path


@settings(max_examples=40, deadline=None)
@given(rows=st.lists(st.tuples(fraction, fraction, fraction, fraction, st.sampled_from([0, 1]),
                               finite, finite, finite, finite, finite, finite), min_size=2, max_size=12),
       order=st.permutations(list(FLIGHT_COLUMNS)))
def test_flight_csv_columns_read_as_written_in_any_order(tmp_path_factory, rows, order):
    path = tmp_path_factory.mktemp("flight") / "flight.csv"
    table = []
    for i, (roll, pitch, gaz, yaw, flag, x, y, z, phi, theta, psi) in enumerate(rows):
        values = {"t_s": 0.03 * i, "flag": flag, "roll": roll, "pitch": pitch, "gaz": gaz, "yaw": yaw,
                  "x_m": x, "y_m": y, "z_m": z, "roll_rad": phi, "pitch_rad": theta, "yaw_rad": psi}
        table.append([values[name] for name in order])
    data = read_flight_csv(_write(path, order, table))
    assert data.commands is not None and data.pose is not None
    assert data.commands.hover.tolist() == [r[4] == 0 for r in rows]
    assert data.commands.pitch.tolist() == [r[1] for r in rows]
    assert data.commands.yaw.tolist() == [r[3] for r in rows]
    assert data.pose.position_g_m[:, 2].tolist() == [r[7] for r in rows]
    assert data.pose.yaw_rad.tolist() == [r[10] for r in rows]


@settings(max_examples=40, deadline=None)
@given(column=st.sampled_from(FLIGHT_COLUMNS), bad=st.sampled_from(["x", "nan", "inf", "", "1.2.3", "--1"]))
def test_a_bad_flight_value_is_one_line_naming_file_line_field_value(tmp_path_factory, column, bad):
    path = tmp_path_factory.mktemp("bad") / "flight.csv"
    good = {"t_s": "0.1", "flag": "1", "roll": "0.1", "pitch": "0", "gaz": "0", "yaw": "0", "x_m": "1",
            "y_m": "2", "z_m": "1", "roll_rad": "0", "pitch_rad": "0", "yaw_rad": "0"}
    second = dict(good, t_s="0.2")
    second[column] = bad
    path.write_text(",".join(FLIGHT_COLUMNS) + "\n" + ",".join(good.values()) + "\n"
                    + ",".join(second[c] for c in FLIGHT_COLUMNS) + "\n")
    with pytest.raises(FitDataError) as error:
        read_flight_csv(path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: line 3: field {column}: ")
    assert repr(bad) in message


@settings(max_examples=30, deadline=None)
@given(column=st.sampled_from(["roll", "pitch", "gaz", "yaw"]),
       value=st.floats(min_value=1.0001, max_value=1e9) | st.floats(max_value=-1.0001, min_value=-1e9))
def test_a_pcmd_value_beyond_one_is_refused(tmp_path_factory, column, value):
    path = tmp_path_factory.mktemp("pcmd") / "flight.csv"
    row = {name: 0.0 for name in FLIGHT_COLUMNS}
    row[column] = value
    _write(path, FLIGHT_COLUMNS, [[row[c] for c in FLIGHT_COLUMNS]])
    with pytest.raises(FitDataError, match=rf"line 3: field {column}: .* is not a PCMD fraction in \[-1, 1\]"):
        read_flight_csv(path)


@settings(max_examples=30, deadline=None)
@given(flag=st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: f not in (0.0, 1.0)))
def test_a_flag_other_than_0_or_1_is_refused(tmp_path_factory, flag):
    path = tmp_path_factory.mktemp("flag") / "flight.csv"
    row = {name: 0.0 for name in FLIGHT_COLUMNS}
    row["flag"] = flag
    _write(path, FLIGHT_COLUMNS, [[row[c] for c in FLIGHT_COLUMNS]])
    with pytest.raises(FitDataError, match=r"field flag: .* is not 0 \(hover\) or 1"):
        read_flight_csv(path)


@settings(max_examples=30, deadline=None)
@given(missing=st.sampled_from(NAVDATA_COLUMNS))
def test_a_missing_navdata_column_is_named(tmp_path_factory, missing):
    path = tmp_path_factory.mktemp("nav") / "nav.csv"
    header = [c for c in NAVDATA_COLUMNS if c != missing]
    _write(path, header, [[0.0] * len(header)])
    with pytest.raises(FitDataError, match=rf"^{path}: line 2: missing column\(s\) {missing}$"):
        read_navdata_csv(path)


@settings(max_examples=30, deadline=None)
@given(rows=st.lists(st.tuples(st.floats(0, 5000), finite, finite, st.floats(-180, 180), st.floats(-180, 180),
                               st.floats(-180, 180)), min_size=2, max_size=10))
def test_navdata_csv_in_si_and_frame_b(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("nav") / "nav.csv"
    table = [[0.005 * i, *row] for i, row in enumerate(rows)]
    nav = read_navdata_csv(_write(path, NAVDATA_COLUMNS, table))
    assert nav.height_m.tolist() == pytest.approx([r[0] / 1000 for r in rows])
    assert nav.velocity_body_m_s[:, 1].tolist() == pytest.approx([r[2] / 1000 for r in rows])
    assert nav.pitch_rad.tolist() == pytest.approx([math.radians(r[4]) for r in rows])
    assert nav.airborne.tolist() == [r[0] / 1000 > 0 for r in rows]


def test_times_going_back_are_refused_and_repeated_stamps_dropped(tmp_path):
    path = _write(tmp_path / "m.csv", MOCAP_COLUMNS, [[0.0, 0, 0, 1, 0, 0, 0, 1], [0.1, 0, 0, 1, 0, 0, 0, 1],
                                                      [0.1, 5, 5, 5, 0, 0, 0, 1], [0.2, 0, 0, 1, 0, 0, 0, 1]])
    pose = read_mocap_csv(path)
    assert pose.t_s.tolist() == [0.0, 0.1, 0.2] and pose.position_g_m[1, 0] == 0.0  # the first of a stamp
    back = _write(tmp_path / "b.csv", MOCAP_COLUMNS, [[0.0, 0, 0, 1, 0, 0, 0, 1], [0.2, 0, 0, 1, 0, 0, 0, 1],
                                                      [0.1, 0, 0, 1, 0, 0, 0, 1]])
    with pytest.raises(FitDataError, match=rf"^{back}: line 5: field t_s: 0.1 goes back in time \(after 0.2\)$"):
        read_mocap_csv(back)


def test_a_zero_quaternion_and_a_missing_file_are_one_line(tmp_path):
    path = _write(tmp_path / "q.csv", MOCAP_COLUMNS, [[0.0, 0, 0, 1, 0, 0, 0, 0]])
    with pytest.raises(FitDataError, match=r"line 3: field qw: quaternion norm 0.0 is not a rotation"):
        read_mocap_csv(path)
    with pytest.raises(FitDataError, match=r"nope.csv: cannot read"):
        read_columns(tmp_path / "nope.csv", ("t_s",))
    empty = tmp_path / "empty.csv"
    empty.write_text("# only a comment\n")
    with pytest.raises(FitDataError, match=r"empty.csv: empty"):
        read_columns(empty, ("t_s",))


@settings(max_examples=50, deadline=None)
@given(roll=st.floats(-1.5, 1.5), pitch=st.floats(-1.5, 1.5), yaw=st.floats(-3.1, 3.1), sign=st.sampled_from([1, -1]))
def test_quaternion_to_euler_round_trip(roll, pitch, yaw, sign):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
         cr * cp * cy + sr * sp * sy]
    r, p, y = euler_from_quaternion(*(np.array([sign * v]) for v in q))
    assert (float(r[0]), float(p[0]), float(y[0])) == pytest.approx((roll, pitch, yaw), abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(values=st.lists(st.floats(-10, 10), min_size=2, max_size=20), t=st.floats(0, 5))
def test_zoh_integral_is_the_area_under_the_held_values(values, t):
    knots = np.arange(len(values)) * 0.25
    expected = sum(v * max(0.0, min(t, knots[i + 1] if i + 1 < len(values) else math.inf) - knots[i])
                   for i, v in enumerate(values))
    assert float(zoh_integral(knots, np.array(values), np.array([t]))[0]) == pytest.approx(expected, abs=1e-9)


def test_lag_response_is_the_exact_first_order_step_and_restarts_at_each_stretch():
    n = 50
    active = np.ones(n, dtype=bool)
    active[25] = False
    measured = np.full(n, 0.3)
    y = lag_response(np.ones(n - 1), 1.0 - math.exp(-0.02 / 0.1), measured, active)
    assert y[10] == pytest.approx(1.0 - 0.7 * math.exp(-0.2 / 0.1))
    assert y[25] == 0.3 and y[26] == 0.3  # outside a stretch, and a stretch's first sample: the measurement


def test_least_squares_finds_a_known_minimum_with_honest_errors():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 5.0, 400)
    truth = (2.0, 0.7)
    noise = 0.01
    y = truth[0] * np.exp(-t / truth[1]) + noise * rng.standard_normal(t.size)
    result = least_squares(lambda x: x[0] * np.exp(-t / x[1]) - y, [1.0, 2.0], [0.1, 0.05], [10.0, 10.0],
                           [1e-6, 1e-6])
    assert result.x == pytest.approx(truth, rel=0.02)
    assert np.all(np.abs(result.x - truth) < 4 * result.std)
    assert np.all(result.std < 0.02)


pcmd_value = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, width=32)
navdata_value = st.one_of(st.none(), st.floats(min_value=-10.0, max_value=10.0, allow_nan=False))


@settings(max_examples=15, deadline=None)
@given(
    commands=st.lists(st.tuples(st.booleans(), pcmd_value, pcmd_value, pcmd_value, pcmd_value), min_size=2,
                      max_size=8),
    samples=st.lists(st.tuples(navdata_value, navdata_value, st.sampled_from([2, 3, 4, 6])), min_size=2, max_size=8),
)
def test_recording_reader_takes_every_pcmd_sent_and_every_whole_navdata_sample(tmp_path_factory, commands, samples):
    from autoland.ardrone.at import pcmd, ref
    from autoland.record.recorder import FlightRecorder
    from autoland.sim.fit.readers import read_recording_flight
    from autoland.types import PilotCommand

    path = tmp_path_factory.mktemp("rec") / "flight.mcap"
    with FlightRecorder(path) as recorder:
        for i, (hover, roll, pitch, gaz, yaw) in enumerate(commands):
            command = PilotCommand(hover=hover, roll=roll, pitch=pitch, gaz=gaz, yaw=yaw)
            datagram = ref(True).encode(2 * i + 1) + pcmd(command).encode(2 * i + 2)
            recorder.raw("at_out", 0.03 * i, datagram)
        for i, (height, roll, major) in enumerate(samples):
            recorder.derived("navdata", 0.05 * i, {
                "t_capture_s": 0.05 * i, "roll_rad": roll, "pitch_rad": 0.0, "yaw_rad": 0.1, "height_m": height,
                "velocity_body_m_s": [0.1, 0.2, 0.0], "ctrl_state_major": major, "state_flags": 0,
            })
    whole = [(h, r, m) for h, r, m in samples if h is not None and r is not None]
    if len(whole) < 2:
        return  # too few whole samples: the reader gives no navdata (or refuses), checked below
    data = read_recording_flight(path)
    assert data.commands is not None and data.navdata is not None
    assert data.commands.hover.tolist() == [c[0] for c in commands]
    for k, name in enumerate(("roll", "pitch", "gaz", "yaw"), start=1):
        expected = [0.0 if c[0] else c[k] for c in commands]  # a hover PCMD is sent with zeros
        assert getattr(data.commands, name).tolist() == pytest.approx(expected, abs=1e-7)
    assert data.navdata.height_m.tolist() == pytest.approx([w[0] for w in whole])
    assert data.navdata.roll_rad.tolist() == pytest.approx([w[1] for w in whole])
    assert data.navdata.airborne.tolist() == [w[2] in (3, 4) for w in whole]


def test_a_recording_with_nothing_to_fit_and_a_file_that_is_not_one_are_one_line(tmp_path):
    from autoland.record.recorder import FlightRecorder
    from autoland.sim.fit.readers import read_recording_flight

    empty = tmp_path / "empty.mcap"
    with FlightRecorder(empty):
        pass
    with pytest.raises(FitDataError, match=r"empty.mcap: no PCMD in /raw/at_out and no /navdata samples"):
        read_recording_flight(empty)
    text = tmp_path / "text.mcap"
    text.write_text("hello")
    with pytest.raises(FitDataError, match=r"text.mcap: not an MCAP recording"):
        read_recording_flight(text)


@settings(max_examples=25, deadline=None)
@given(
    rows=st.lists(st.tuples(st.booleans(), fraction, fraction, fraction, fraction, finite, finite, finite,
                            st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)), min_size=2,
                  max_size=10),
)
def test_write_flight_csv_then_read_gives_the_same_flight(tmp_path_factory, rows):
    from autoland.sim.fit.data import CommandSeries, FlightData, PoseSeries
    from autoland.sim.fit.readers import write_flight_csv

    t = np.arange(len(rows)) * 0.01
    table = np.array([[float(v) for v in row] for row in rows])
    hover = table[:, 0] > 0.5
    commands = CommandSeries(t, hover, table[:, 1], table[:, 2], table[:, 3], table[:, 4])
    pose = PoseSeries(t, table[:, 5:8], table[:, 8], table[:, 9], table[:, 10])
    path = tmp_path_factory.mktemp("w") / "flight.csv"
    assert write_flight_csv(FlightData("test", commands=commands, pose=pose), path) == len(rows)
    back = read_flight_csv(path)
    assert back.commands is not None and back.pose is not None
    assert back.commands.hover.tolist() == hover.tolist()
    assert back.commands.roll.tolist() == np.where(hover, 0.0, table[:, 1]).tolist()  # a hover's values: 0
    assert back.pose.position_g_m.tolist() == table[:, 5:8].tolist()
    assert back.pose.yaw_rad.tolist() == table[:, 10].tolist()


def test_outlier_mixture_recovers_a_known_share_and_size():
    from autoland.sim.fit.sensors import outlier_mixture

    rng = np.random.default_rng(11)
    n = 20000
    noise = 0.0075 * rng.standard_normal(n)
    outlier = rng.random(n) < 0.02
    residuals = noise + np.where(outlier, 0.06 * rng.standard_normal(n), 0.0)
    share, size = outlier_mixture(residuals, 0.0075)
    assert share == pytest.approx(0.02, rel=0.15)
    assert size == pytest.approx(0.06, rel=0.1)
    assert outlier_mixture(0.0075 * rng.standard_normal(n), 0.0075)[0] < 0.005  # no outliers: hardly any share


_READERS = {"navdata": (read_navdata_csv, NAVDATA_COLUMNS), "mocap": (read_mocap_csv, MOCAP_COLUMNS)}


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(sorted(_READERS)), data=st.data(),
       bad=st.sampled_from(["x", "nan", "-inf", "", "0x1p", "1e999"]))
def test_a_bad_navdata_or_mocap_value_is_one_line_naming_file_line_field_value(tmp_path_factory, kind, data, bad):
    reader, columns = _READERS[kind]
    column = data.draw(st.sampled_from(columns))
    path = tmp_path_factory.mktemp(kind) / f"{kind}.csv"
    good = {name: "0.5" for name in columns}
    good["qw"] = "1"
    rows = [dict(good, t_s="0.0"), dict(good, t_s="0.1"), dict(good, t_s="0.2")]
    rows[2][column] = bad
    path.write_text("# a comment\n" + ",".join(columns) + "\n"
                    + "".join(",".join(row[c] for c in columns) + "\n" for row in rows))
    with pytest.raises(FitDataError) as error:
        reader(path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: line 5: field {column}: {bad!r} is not ")
